//! Command-line flags shared by every node and tool: how to reach the Zenoh network.

use std::path::PathBuf;

use anyhow::{bail, Context};

use crate::topic::{Namespace, DEFAULT_NAMESPACE};

/// The endpoint of the router that `launch/sim.toml` starts, which tools connect to by default.
pub const DEFAULT_ROUTER_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Mode {
    /// Talk to peers directly and to routers.
    Peer,
    /// Talk only through a router.
    Client,
    /// Route for others.
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// How to open the Zenoh session (flags after the zenoh examples). With the `clap` feature it
/// is also the processes' command-line flags, so the two cannot drift apart.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct BusArgs {
    /// Namespace of the graph: every key is `<namespace>/<topic>`.
    #[cfg_attr(feature = "clap", arg(long, env = "UGRASP_NAMESPACE", default_value = DEFAULT_NAMESPACE))]
    pub namespace: String,
    /// Zenoh configuration file (JSON5), e.g. config/zenoh/client.json5.
    #[cfg_attr(feature = "clap", arg(short = 'c', long = "zenoh-config", env = "UGRASP_ZENOH_CONFIG"))]
    pub config: Option<PathBuf>,
    /// Session mode (overrides the file).
    #[cfg_attr(feature = "clap", arg(short = 'm', long, value_enum))]
    pub mode: Option<Mode>,
    /// Endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[cfg_attr(feature = "clap", arg(short = 'e', long = "connect"))]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[cfg_attr(feature = "clap", arg(short = 'l', long = "listen"))]
    pub listen: Vec<String>,
    /// Turn multicast scouting off (it is off by default unless a config file turns it on).
    #[cfg_attr(feature = "clap", arg(long))]
    pub no_multicast_scouting: bool,
    /// Any Zenoh setting as KEY:VALUE, VALUE in JSON5 (repeatable), e.g. `--cfg transport/shared_memory/enabled:true`.
    #[cfg_attr(feature = "clap", arg(long = "cfg", value_name = "KEY:VALUE"))]
    pub cfg: Vec<String>,
}

/// What the session is for, which sets its defaults when no file or flag says otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A long-running node: connect to the router, and wait for it as long as it takes.
    Node,
    /// A command-line tool: connect to the router and fail fast if it is not there.
    Tool,
}

impl Default for BusArgs {
    fn default() -> Self {
        Self {
            namespace: DEFAULT_NAMESPACE.to_owned(),
            config: None,
            mode: None,
            connect: Vec::new(),
            listen: Vec::new(),
            no_multicast_scouting: false,
            cfg: Vec::new(),
        }
    }
}

impl BusArgs {
    /// The namespace, checked.
    pub fn namespace(&self) -> anyhow::Result<Namespace> {
        Namespace::new(&self.namespace).map_err(|e| anyhow::anyhow!("--namespace: {e}"))
    }

    /// The Zenoh configuration these flags describe.
    ///
    /// Without a file: client mode, connecting to [`DEFAULT_ROUTER_ENDPOINT`] unless `--connect`
    /// or `--listen` is given, multicast scouting off. Flags override the file.
    pub fn zenoh_config(&self, role: Role) -> anyhow::Result<zenoh::Config> {
        let mut config = match &self.config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("reading Zenoh config {}", path.display()))?,
            None => {
                let mut c = zenoh::Config::default();
                let mode = self.mode.unwrap_or(Mode::Client);
                insert(&mut c, "mode", &format!("\"{}\"", mode.as_str()))?;
                insert(&mut c, "scouting/multicast/enabled", "false")?;
                if self.connect.is_empty() && self.listen.is_empty() && mode != Mode::Router {
                    insert(&mut c, "connect/endpoints", &format!("[\"{DEFAULT_ROUTER_ENDPOINT}\"]"))?;
                }
                let timeout = match role {
                    Role::Node => "-1",
                    Role::Tool => "3000",
                };
                insert(&mut c, "connect/timeout_ms", timeout)?;
                c
            }
        };
        if let Some(mode) = self.mode {
            insert(&mut config, "mode", &format!("\"{}\"", mode.as_str()))?;
        }
        if !self.connect.is_empty() {
            insert(&mut config, "connect/endpoints", &json_list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            insert(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        if self.no_multicast_scouting {
            insert(&mut config, "scouting/multicast/enabled", "false")?;
        }
        for kv in &self.cfg {
            let Some((key, value)) = kv.split_once(':') else {
                bail!("--cfg '{kv}': expected KEY:VALUE");
            };
            insert(&mut config, key, value).with_context(|| format!("--cfg '{kv}'"))?;
        }
        Ok(config)
    }

    /// Where the session will connect, for error messages.
    pub fn describe_endpoints(&self) -> String {
        if !self.connect.is_empty() {
            self.connect.join(", ")
        } else if let Some(path) = &self.config {
            format!("the endpoints of {}", path.display())
        } else {
            DEFAULT_ROUTER_ENDPOINT.to_owned()
        }
    }
}

fn insert(config: &mut zenoh::Config, key: &str, value: &str) -> anyhow::Result<()> {
    config.insert_json5(key, value).map_err(|e| anyhow::anyhow!("Zenoh setting {key} = {value}: {e}"))
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).unwrap_or_else(|_| "[]".into())
}

/// Opens a Zenoh session for a tool, with an error that says where it looked for the network.
pub async fn open_session(args: &BusArgs, role: Role) -> anyhow::Result<zenoh::Session> {
    let config = args.zenoh_config(role)?;
    zenoh::open(config).await.map_err(|e| {
        anyhow::anyhow!(
            "cannot reach the Zenoh network at {}: {e}\n  is a graph running (`ugrasp launch launch/sim.toml`) or a router (`ugrasp router`)?",
            args.describe_endpoints()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_override_defaults() {
        let args = BusArgs {
            namespace: "a/b".into(),
            mode: Some(Mode::Peer),
            connect: vec!["tcp/127.0.0.1:9000".into()],
            cfg: vec!["transport/shared_memory/enabled:false".into()],
            ..Default::default()
        };
        let config = args.zenoh_config(Role::Tool).unwrap();
        assert_eq!(config.get_json("mode").unwrap(), "\"peer\"");
        assert_eq!(config.get_json("connect/endpoints").unwrap(), "[\"tcp/127.0.0.1:9000\"]");
        assert_eq!(config.get_json("scouting/multicast/enabled").unwrap(), "false");
        let bad = BusArgs { cfg: vec!["nonsense".into()], ..Default::default() };
        assert!(bad.zenoh_config(Role::Tool).is_err());
    }
}
