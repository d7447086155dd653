//! Command-line flags shared by every node and tool: how to reach the Zenoh network.

use std::path::PathBuf;

use anyhow::{bail, Context};

use crate::keystore::{Keystore, TOOL_IDENTITY};
use crate::topic::{KeyLayout, Namespace, DEFAULT_NAMESPACE};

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
    /// Key layout: `ugrasp` (`<namespace>/<topic>`) or `ros2` (rmw_zenoh's keys, liveliness
    /// tokens and attachments, so ROS 2 nodes and tools on rmw_zenoh share the graph).
    #[cfg_attr(feature = "clap", arg(long, env = "UGRASP_KEY_LAYOUT", default_value = "ugrasp"))]
    pub key_layout: String,
    /// ROS 2 domain (`ROS_DOMAIN_ID`): the first chunk of every key in the `ros2` layout.
    #[cfg_attr(feature = "clap", arg(long, env = "ROS_DOMAIN_ID", default_value_t = 0))]
    pub domain_id: u32,
    /// A topic or service published and read under another absolute ROS name, as ROS 2's
    /// `-r FROM:=TO` (repeatable), e.g. `camera/color/image_raw:=/camera/color/image_raw`.
    #[cfg_attr(feature = "clap", arg(long = "remap", value_name = "FROM:=TO"))]
    pub remaps: Vec<String>,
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
    /// Keystore of a secured graph (`ugrasp security create-keystore`): every link is QUIC
    /// (TLS 1.3) with this keystore's certificates on both ends; every endpoint must be `quic/…`.
    #[cfg_attr(feature = "clap", arg(long, env = "UGRASP_KEYSTORE"))]
    pub keystore: Option<PathBuf>,
    /// Whose certificate in the keystore to present, the name the router's access control
    /// knows (default: the node's name; `operator` for tools).
    #[cfg_attr(feature = "clap", arg(long, env = "UGRASP_IDENTITY"))]
    pub identity: Option<String>,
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
            key_layout: KeyLayout::Ugrasp.name().to_owned(),
            domain_id: 0,
            remaps: Vec::new(),
            config: None,
            mode: None,
            connect: Vec::new(),
            listen: Vec::new(),
            no_multicast_scouting: false,
            cfg: Vec::new(),
            keystore: None,
            identity: None,
        }
    }
}

impl BusArgs {
    /// The default flags with `ns`'s namespace, key layout and remaps: a session that joins
    /// the graph `ns` names, as [`BusArgs::namespace`] reads it back.
    pub fn in_namespace(ns: &Namespace) -> Self {
        Self {
            namespace: ns.as_str().to_owned(),
            key_layout: ns.layout().name().to_owned(),
            domain_id: ns.layout().domain_id().unwrap_or_default(),
            remaps: ns.remaps().iter().map(|(path, to)| format!("{path}:={to}")).collect(),
            ..Self::default()
        }
    }

    /// The namespace in its key layout with its remaps, checked.
    pub fn namespace(&self) -> anyhow::Result<Namespace> {
        let layout =
            KeyLayout::parse(&self.key_layout, self.domain_id).map_err(|e| anyhow::anyhow!("--key-layout: {e}"))?;
        Namespace::new(&self.namespace)
            .map_err(|e| anyhow::anyhow!("--namespace: {e}"))?
            .with_layout(layout)
            .with_remaps(self.remaps.iter().map(String::as_str))
            .map_err(|e| anyhow::anyhow!("--remap: {e}"))
    }

    /// The Zenoh configuration these flags describe.
    ///
    /// Without a file: client mode, connecting to [`DEFAULT_ROUTER_ENDPOINT`] unless `--connect`
    /// or `--listen` is given, multicast scouting off. Flags override the file. With a keystore:
    /// QUIC (TLS 1.3) with mutual certificates, the default endpoint on `quic/`, and every
    /// endpoint checked to be QUIC.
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
                    insert(&mut c, "connect/endpoints", &format!("[\"{}\"]", self.default_endpoint()))?;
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
        if let Some(dir) = &self.keystore {
            let identity = match (&self.identity, role) {
                (Some(identity), _) => identity.as_str(),
                (None, Role::Tool) => TOOL_IDENTITY,
                (None, Role::Node) => bail!("--keystore {}: a node needs --identity", dir.display()),
            };
            secure(&mut config, &Keystore::new(dir), identity)?;
        }
        Ok(config)
    }

    /// The router endpoint tools and nodes use when nothing names one: QUIC with a keystore.
    fn default_endpoint(&self) -> String {
        match &self.keystore {
            Some(_) => DEFAULT_ROUTER_ENDPOINT.replacen("tcp/", SECURE_LINK, 1),
            None => DEFAULT_ROUTER_ENDPOINT.to_owned(),
        }
    }

    /// Where the session will connect, for error messages.
    pub fn describe_endpoints(&self) -> String {
        if !self.connect.is_empty() {
            self.connect.join(", ")
        } else if let Some(path) = &self.config {
            format!("the endpoints of {}", path.display())
        } else {
            self.default_endpoint()
        }
    }
}

/// The link of a secured graph: QUIC, which is TLS 1.3 over UDP. Not Zenoh's `tls/` link: in
/// Zenoh 1.10 it reads and writes one rustls connection from two tasks at once (eclipse-zenoh/
/// zenoh#2557), which crashed our router within seconds of camera traffic.
pub const SECURE_LINK: &str = "quic/";

/// Turns on QUIC's TLS with mutual certificates from `keystore` as `identity`, and refuses an
/// endpoint that would bypass it.
fn secure(config: &mut zenoh::Config, keystore: &Keystore, identity: &str) -> anyhow::Result<()> {
    keystore.check(identity)?;
    let path = |p: PathBuf| serde_json::to_string(&p.to_string_lossy()).unwrap_or_default();
    let (ca, cert, key) =
        (path(keystore.ca_certificate()), path(keystore.certificate(identity)), path(keystore.private_key(identity)));
    for (k, v) in [
        ("root_ca_certificate", ca.as_str()),
        ("listen_certificate", cert.as_str()),
        ("listen_private_key", key.as_str()),
        ("connect_certificate", cert.as_str()),
        ("connect_private_key", key.as_str()),
        ("enable_mtls", "true"),
        ("verify_name_on_connect", "true"),
    ] {
        insert(config, &format!("transport/link/tls/{k}"), v)?;
    }
    let mode = config.get_json("mode").unwrap_or_default().trim_matches('"').to_owned();
    for field in ["connect/endpoints", "listen/endpoints"] {
        let value: serde_json::Value =
            serde_json::from_str(&config.get_json(field).unwrap_or_default()).unwrap_or(serde_json::Value::Null);
        // Zenoh's defaults are per mode ({router: [...], peer: [...]}); only this mode's count.
        let list = match &value {
            serde_json::Value::Object(per_mode) => per_mode.get(&mode).cloned().unwrap_or_default(),
            other => other.clone(),
        };
        for endpoint in list.as_array().into_iter().flatten().filter_map(|e| e.as_str()) {
            if !endpoint.starts_with(SECURE_LINK) {
                bail!(
                    "--keystore {}: {field} has '{endpoint}': a secured graph uses {SECURE_LINK} endpoints only \
                     (QUIC, TLS 1.3 with certificates on both ends)",
                    keystore.dir().display()
                );
            }
        }
    }
    Ok(())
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

    #[test]
    fn the_flags_of_a_namespace_read_back_as_that_namespace() {
        let ns = Namespace::new("lab/jaco2")
            .unwrap()
            .with_layout(KeyLayout::Ros2 { domain_id: 4 })
            .with_remaps(["camera/color/image_raw:=/camera/color/image_raw"])
            .unwrap();
        assert_eq!(BusArgs::in_namespace(&ns).namespace().unwrap(), ns);
        assert_eq!(BusArgs::in_namespace(&Namespace::default()).namespace().unwrap(), Namespace::default());
    }

    #[test]
    fn a_keystore_turns_on_mutual_tls_and_refuses_plain_endpoints() {
        let dir = tempfile::tempdir().unwrap();
        Keystore::new(dir.path()).create(&["arm".into(), TOOL_IDENTITY.into()], &[]).unwrap();
        let secured = |connect: &str, identity: Option<&str>| BusArgs {
            connect: if connect.is_empty() { Vec::new() } else { vec![connect.into()] },
            keystore: Some(dir.path().to_owned()),
            identity: identity.map(str::to_owned),
            ..Default::default()
        };
        let config = secured("", Some("arm")).zenoh_config(Role::Node).unwrap();
        assert_eq!(config.get_json("connect/endpoints").unwrap(), "[\"quic/127.0.0.1:7447\"]");
        assert_eq!(config.get_json("transport/link/tls/enable_mtls").unwrap(), "true");
        let cert = config.get_json("transport/link/tls/connect_certificate").unwrap();
        assert!(cert.ends_with("arm.pem\""), "{cert}");
        // A tool presents the operator's certificate unless told otherwise.
        let tool = secured("quic/10.0.0.1:7447", None).zenoh_config(Role::Tool).unwrap();
        assert!(tool.get_json("transport/link/tls/connect_private_key").unwrap().ends_with("operator.key\""));
        let plain = secured("tcp/10.0.0.1:7447", Some("arm")).zenoh_config(Role::Node).unwrap_err().to_string();
        assert!(plain.contains("'tcp/10.0.0.1:7447'") && plain.contains("quic/"), "{plain}");
        let unknown = secured("", Some("intruder")).zenoh_config(Role::Node).unwrap_err().to_string();
        assert!(unknown.contains("intruder.pem is missing"), "{unknown}");
        assert!(secured("", None).zenoh_config(Role::Node).unwrap_err().to_string().contains("--identity"));
    }
}
