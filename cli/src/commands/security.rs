//! `ugrasp security …`: the keystore of a secured graph (TLS, certificates, access control).

use std::path::PathBuf;

use clap::{Args, Subcommand};
use ugrasp_bus::Keystore;

/// The identities of the launch files' nodes, the launcher's grasp loop and the tools: the
/// names `config/zenoh/secure-router.json5` grants rights to.
pub const GRAPH_IDENTITIES: &str = "router,world,arm,perception,normals,planner,supervisor,operator";

/// Keys and certificates for a graph over TLS.
#[derive(Debug, Args)]
pub struct SecurityArgs {
    /// What to do.
    #[command(subcommand)]
    pub what: SecurityCommand,
}

/// The security subcommands.
#[derive(Debug, Subcommand)]
pub enum SecurityCommand {
    /// Make a keystore (a CA, and a certificate per identity whose common name the router's
    /// access control names), or add identities to one; never overwrites.
    CreateKeystore {
        /// The keystore's folder (launch files name it with `keystore = "…"`).
        dir: PathBuf,
        /// Identities to give a certificate, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = GRAPH_IDENTITIES)]
        identities: Vec<String>,
        /// A host name or address the router is reached at from other machines (repeatable);
        /// localhost and 127.0.0.1 are always included.
        #[arg(long = "host-name")]
        host_names: Vec<String>,
    },
    /// List the identities of a keystore.
    List {
        /// The keystore's folder.
        dir: PathBuf,
    },
}

impl SecurityArgs {
    /// Runs the subcommand.
    pub fn execute(self) -> anyhow::Result<()> {
        match self.what {
            SecurityCommand::CreateKeystore { dir, identities, host_names } => {
                let store = Keystore::new(&dir);
                let created = store.create(&identities, &host_names)?;
                if created.new_ca {
                    println!("{}: a new CA (keep ca.key on this machine only)", dir.display());
                }
                for name in &created.added {
                    println!("  {name}: {} {}", store.certificate(name).display(), store.private_key(name).display());
                }
                if !created.kept.is_empty() {
                    println!("  kept as they were: {}", created.kept.join(", "));
                }
                Ok(())
            }
            SecurityCommand::List { dir } => {
                for name in Keystore::new(&dir).identities()? {
                    println!("{name}");
                }
                Ok(())
            }
        }
    }
}
