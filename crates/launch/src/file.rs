//! Launch files: which nodes make a graph, with what parameters, on which host.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;
use toml::Spanned;
use ugrasp_bus::{KeyLayout, Namespace, DEFAULT_NAMESPACE};

use crate::kinds::NodeKind;

/// A launch file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLaunch {
    /// Namespace of every key of the graph.
    namespace: Option<Spanned<String>>,
    /// Key layout of the graph: `ugrasp` or `ros2` (rmw_zenoh's).
    key_layout: Option<Spanned<String>>,
    /// ROS 2 domain of the `ros2` layout.
    #[serde(default)]
    domain_id: u32,
    /// Zenoh settings of every node that has none of its own.
    #[serde(default)]
    zenoh: RawZenoh,
    /// Environment for every node.
    #[serde(default)]
    env: BTreeMap<String, String>,
    /// Every node reads simulated time from the `clock` topic (ROS 2's `use_sim_time`).
    #[serde(default)]
    sim_time: bool,
    /// The keystore of a secured graph: every node on TLS with its own certificate.
    keystore: Option<String>,
    /// The nodes, in start order.
    #[serde(rename = "node", default)]
    nodes: Vec<RawNode>,
}

#[derive(Debug, Default, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawZenoh {
    config: Option<Spanned<String>>,
    #[serde(default)]
    connect: Vec<String>,
    #[serde(default)]
    listen: Vec<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNode {
    name: Spanned<String>,
    kind: Spanned<String>,
    #[serde(default)]
    args: Vec<String>,
    #[serde(default)]
    params: toml::Table,
    #[serde(default)]
    env: BTreeMap<String, String>,
    #[serde(default)]
    restart: Option<Spanned<Restart>>,
    host: Option<String>,
    zenoh: Option<RawZenoh>,
    #[serde(default)]
    required: bool,
    /// Topics and services of this node under other ROS names, `FROM:=TO`.
    #[serde(default)]
    remap: Vec<Spanned<String>>,
}

/// What the launcher does when a node exits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "policy", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Restart {
    /// Leave it down.
    Never,
    /// Start it again after a failure (non-zero exit or a signal), up to `max` times.
    OnFailure {
        /// Most restarts.
        max: u32,
        /// Wait before each restart (s).
        #[serde(default = "default_delay")]
        delay_s: f64,
    },
}

fn default_delay() -> f64 {
    1.0
}

/// How a node reaches the Zenoh network.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ZenohSettings {
    /// JSON5 config file, resolved against the launch file's folder.
    pub config: Option<PathBuf>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// The graph's keystore (the file's `keystore`), resolved against the launch file's folder:
    /// the node presents the certificate of its name.
    pub keystore: Option<PathBuf>,
}

/// One node of a checked launch file.
#[derive(Debug, Clone)]
pub struct NodeSpec {
    /// Unique name.
    pub name: String,
    /// What it runs.
    pub kind: NodeKind,
    /// Extra command-line arguments.
    pub args: Vec<String>,
    /// Parameters, passed as `--param KEY=VALUE`.
    pub params: toml::Table,
    /// Environment, over the file's.
    pub env: BTreeMap<String, String>,
    /// Restart policy.
    pub restart: Restart,
    /// Host label, if the graph spans machines.
    pub host: Option<String>,
    /// Network settings.
    pub zenoh: ZenohSettings,
    /// When it ends, the whole launch ends.
    pub required: bool,
    /// It reads simulated time from the `clock` topic.
    pub sim_time: bool,
    /// Its topics and services under other ROS names, `FROM:=TO` (ROS 2's `-r`).
    pub remaps: Vec<String>,
}

impl NodeSpec {
    /// A node of a graph on loopback at `port` that a command builds for itself (the
    /// evaluation, the load benchmark): the router listens there, the others connect; quiet
    /// logs, no restarts.
    pub fn on_loopback(name: &str, kind: NodeKind, params: toml::Table, port: u16, sim_time: bool) -> Self {
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let router = kind == NodeKind::Router;
        NodeSpec {
            name: name.into(),
            kind,
            args: Vec::new(),
            params,
            env: [("RUST_LOG".to_owned(), "warn".to_owned())].into(),
            restart: Restart::Never,
            host: None,
            zenoh: ZenohSettings {
                config: None,
                connect: if router { Vec::new() } else { vec![endpoint.clone()] },
                listen: if router { vec![endpoint] } else { Vec::new() },
                keystore: None,
            },
            required: false,
            sim_time: sim_time && !router,
            remaps: Vec::new(),
        }
    }

    /// The delay before a restart.
    pub fn restart_delay(&self) -> Duration {
        match self.restart {
            Restart::Never => Duration::ZERO,
            Restart::OnFailure { delay_s, .. } => Duration::from_secs_f64(delay_s),
        }
    }
}

/// A checked launch file.
#[derive(Debug, Clone)]
pub struct LaunchFile {
    /// Where it was read from.
    pub path: PathBuf,
    /// Namespace of the graph.
    pub namespace: Namespace,
    /// Nodes in start order.
    pub nodes: Vec<NodeSpec>,
}

/// A launch file error, located in the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}:{line}:{column}: {message}\n{snippet}")]
pub struct LaunchError {
    /// The file.
    pub path: String,
    /// Line, from 1.
    pub line: usize,
    /// Column, from 1.
    pub column: usize,
    /// What is wrong, naming the field.
    pub message: String,
    /// The offending line with a caret under the column.
    pub snippet: String,
}

impl LaunchError {
    fn at(path: &Path, text: &str, offset: usize, message: String) -> Self {
        let offset = offset.min(text.len());
        let before = &text[..offset];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        let source_line = text[line_start..].lines().next().unwrap_or("");
        let snippet = format!("{line:>4} | {source_line}\n     | {}^", " ".repeat(column - 1));
        Self { path: path.display().to_string(), line, column, message, snippet }
    }
}

impl LaunchFile {
    /// Reads and checks a launch file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(Self::parse(path, &text)?)
    }

    /// Parses and checks launch file text; `path` locates relative paths and names the file in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, LaunchError> {
        let raw: RawLaunch = toml::from_str(text).map_err(|e| {
            let offset = e.span().map_or(0, |s| s.start);
            LaunchError::at(path, text, offset, e.message().to_owned())
        })?;
        let err = |offset: usize, message: String| LaunchError::at(path, text, offset, message);
        let base = path.parent().unwrap_or(Path::new("."));
        let namespace = match &raw.namespace {
            Some(ns) => {
                Namespace::new(ns.get_ref()).map_err(|e| err(ns.span().start, format!("field `namespace`: {e}")))?
            }
            None => Namespace::new(DEFAULT_NAMESPACE).map_err(|e| err(0, e))?,
        };
        let namespace = match &raw.key_layout {
            Some(layout) => namespace.with_layout(
                KeyLayout::parse(layout.get_ref(), raw.domain_id)
                    .map_err(|e| err(layout.span().start, format!("field `key_layout`: {e}")))?,
            ),
            None => namespace,
        };
        let file_zenoh = resolve_zenoh(&raw.zenoh, base, &err)?;
        // Checked when the graph starts, not here: a keystore is made per lab and kept out of git.
        let keystore = raw.keystore.as_ref().map(|k| base.join(k));
        if raw.nodes.is_empty() {
            return Err(err(0, "no nodes: add at least one [[node]] table".into()));
        }
        let mut nodes: Vec<NodeSpec> = Vec::with_capacity(raw.nodes.len());
        for node in raw.nodes {
            let name = node.name.get_ref().clone();
            let name_at = node.name.span().start;
            if name.is_empty() || name.contains(['/', '*', '$', '?', '#', ' ']) || name.starts_with('@') {
                return Err(err(
                    name_at,
                    format!(
                        "field `name`: '{name}' is not a valid node name (one key chunk: no '/', wildcards or spaces)"
                    ),
                ));
            }
            if nodes.iter().any(|n| n.name == name) {
                return Err(err(name_at, format!("field `name`: node '{name}' is defined twice")));
            }
            let kind = NodeKind::from_name(node.kind.get_ref()).ok_or_else(|| {
                err(
                    node.kind.span().start,
                    format!(
                        "node '{name}', field `kind`: unknown node kind '{}'; known kinds: {}",
                        node.kind.get_ref(),
                        NodeKind::names().join(", ")
                    ),
                )
            })?;
            let restart = match &node.restart {
                None => Restart::Never,
                Some(r) => {
                    if let Restart::OnFailure { delay_s, .. } = r.get_ref() {
                        if !(delay_s.is_finite() && *delay_s >= 0.0) {
                            return Err(err(r.span().start, format!("node '{name}', field `restart.delay_s`: {delay_s} is not a non-negative number of seconds")));
                        }
                    }
                    *r.get_ref()
                }
            };
            let mut zenoh = match &node.zenoh {
                Some(z) => resolve_zenoh(z, base, &err)?,
                None => file_zenoh.clone(),
            };
            zenoh.keystore = keystore.clone();
            let mut env = raw.env.clone();
            env.extend(node.env);
            for rule in &node.remap {
                namespace
                    .clone()
                    .with_remaps([rule.get_ref().as_str()])
                    .map_err(|e| err(rule.span().start, format!("node '{name}', field `remap`: {e}")))?;
            }
            nodes.push(NodeSpec {
                name,
                kind,
                args: node.args,
                params: node.params,
                env,
                restart,
                host: node.host,
                zenoh,
                required: node.required,
                sim_time: raw.sim_time && kind != NodeKind::Router,
                remaps: node.remap.into_iter().map(Spanned::into_inner).collect(),
            });
        }
        Ok(Self { path: path.to_owned(), namespace, nodes })
    }

    /// The nodes of one host; an unknown host is an error that lists the known ones.
    pub fn nodes_for_host(&self, host: Option<&str>) -> anyhow::Result<Vec<NodeSpec>> {
        let Some(host) = host else { return Ok(self.nodes.clone()) };
        let chosen: Vec<NodeSpec> = self.nodes.iter().filter(|n| n.host.as_deref() == Some(host)).cloned().collect();
        if chosen.is_empty() {
            let mut hosts: Vec<&str> = self.nodes.iter().filter_map(|n| n.host.as_deref()).collect();
            hosts.sort_unstable();
            hosts.dedup();
            anyhow::bail!(
                "{}: no node has host = \"{host}\"; hosts in this file: {}",
                self.path.display(),
                if hosts.is_empty() { "none".into() } else { hosts.join(", ") }
            );
        }
        Ok(chosen)
    }
}

/// A `zenoh` table with its config path resolved against the launch file's folder. A node's
/// table replaces the file's whole rather than merging with it, so what a node gets is what
/// its own table says.
fn resolve_zenoh(
    raw: &RawZenoh,
    base: &Path,
    err: &dyn Fn(usize, String) -> LaunchError,
) -> Result<ZenohSettings, LaunchError> {
    let config = match &raw.config {
        Some(config) => {
            let path = base.join(config.get_ref());
            if !path.is_file() {
                return Err(err(
                    config.span().start,
                    format!(
                        "field `zenoh.config`: {} does not exist (paths are relative to the launch file)",
                        path.display()
                    ),
                ));
            }
            Some(path)
        }
        None => None,
    };
    Ok(ZenohSettings { config, connect: raw.connect.clone(), listen: raw.listen.clone(), keystore: None })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<LaunchFile, LaunchError> {
        LaunchFile::parse(Path::new("launch/test.toml"), text)
    }

    #[test]
    fn a_good_file_parses_with_defaults() {
        let f = parse(
            r#"
namespace = "lab/jaco2"
env = { RUST_LOG = "info" }
[[node]]
name = "arm"
kind = "arm-driver"
params = { rate_hz = 50 }
restart = { policy = "on-failure", max = 3, delay_s = 0.5 }
host = "robot"
[[node]]
name = "planner"
kind = "planner"
env = { RUST_LOG = "debug" }
"#,
        )
        .unwrap();
        assert_eq!(f.namespace.as_str(), "lab/jaco2");
        assert_eq!(f.nodes.len(), 2);
        assert_eq!(f.nodes[0].restart, Restart::OnFailure { max: 3, delay_s: 0.5 });
        assert_eq!(f.nodes[1].restart, Restart::Never);
        assert_eq!(f.nodes[1].env["RUST_LOG"], "debug");
        assert_eq!(f.nodes[0].env["RUST_LOG"], "info");
        assert_eq!(f.nodes_for_host(Some("robot")).unwrap().len(), 1);
        let e = f.nodes_for_host(Some("gpu")).unwrap_err().to_string();
        assert!(e.contains("hosts in this file: robot"), "{e}");
    }

    #[test]
    fn errors_name_the_line_and_the_field() {
        let cases: &[(&str, usize, &str)] = &[
            ("[[node]]\nname = \"a\"\nkind = \"arm-drivr\"\n", 3, "field `kind`: unknown node kind 'arm-drivr'"),
            ("[[node]]\nname = \"a\"\nkind = \"planner\"\nrate = 3\n", 4, "unknown field `rate`"),
            ("[[node]]\nname = \"a\"\nkind = \"planner\"\n[[node]]\nname = \"a\"\nkind = \"planner\"\n", 5, "defined twice"),
            ("namespace = \"a//b\"\n[[node]]\nname = \"a\"\nkind = \"planner\"\n", 1, "field `namespace`"),
            ("[[node]]\nname = \"a\"\nkind = \"planner\"\nrestart = { policy = \"sometimes\" }\n", 4, "sometimes"),
            ("[[node]]\nname = \"a\"\nkind = \"planner\"\nrestart = { policy = \"on-failure\", max = 1, delay_s = -1.0 }\n", 4, "restart.delay_s"),
            ("[zenoh]\nconfig = \"nope.json5\"\n[[node]]\nname = \"a\"\nkind = \"planner\"\n", 2, "zenoh.config"),
            ("[[node]]\nname = \"a b\"\nkind = \"planner\"\n", 2, "field `name`"),
            ("namespace = 3\n", 1, "invalid type"),
        ];
        for (text, line, needle) in cases {
            let e = parse(text).unwrap_err();
            assert_eq!(e.line, *line, "{text}: {e}");
            assert!(e.to_string().contains(needle), "{text}: {e}");
            assert!(e.to_string().starts_with("launch/test.toml:"), "{e}");
        }
    }
}
