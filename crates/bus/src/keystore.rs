//! The keystore of a TLS graph: one certificate authority and, per identity, a certificate
//! whose common name is the identity, the name the router's access control grants rights to
//! (SROS 2's keystore, for Zenoh). Every link is TLS with certificates on both ends, so a peer
//! without a certificate of this CA cannot connect at all.
//!
//! Layout: `ca.pem` (the CA's certificate, which every member needs), `ca.key` (its key, which
//! only the machine that adds identities needs), and `<identity>.pem` / `<identity>.key`.
//! Keys are written readable by their owner only.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

/// The CA's certificate, in the keystore's folder.
pub const CA_CERTIFICATE: &str = "ca.pem";
/// The CA's private key, in the keystore's folder.
pub const CA_KEY: &str = "ca.key";
/// The names every certificate is valid for besides those asked for: a graph on one machine.
pub const LOCAL_NAMES: [&str; 2] = ["localhost", "127.0.0.1"];
/// The identity tools use when none is given.
pub const TOOL_IDENTITY: &str = "operator";

/// A keystore folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keystore {
    dir: PathBuf,
}

/// What [`Keystore::create`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Created {
    /// A new CA was made (else the existing one signed).
    pub new_ca: bool,
    /// Identities given a certificate now.
    pub added: Vec<String>,
    /// Identities that already had one, left as they were.
    pub kept: Vec<String>,
}

impl Keystore {
    /// The keystore in `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// Its folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The CA certificate every member verifies the others with.
    pub fn ca_certificate(&self) -> PathBuf {
        self.dir.join(CA_CERTIFICATE)
    }

    /// The certificate of `identity`.
    pub fn certificate(&self, identity: &str) -> PathBuf {
        self.dir.join(format!("{identity}.pem"))
    }

    /// The private key of `identity`.
    pub fn private_key(&self, identity: &str) -> PathBuf {
        self.dir.join(format!("{identity}.key"))
    }

    /// The identities that have a certificate and a key here, sorted.
    pub fn identities(&self) -> anyhow::Result<Vec<String>> {
        let entries =
            std::fs::read_dir(&self.dir).with_context(|| format!("reading keystore {}", self.dir.display()))?;
        let mut names: Vec<String> = entries
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter_map(|f| f.strip_suffix(".pem").map(str::to_owned))
            .filter(|n| n != "ca" && self.private_key(n).is_file())
            .collect();
        names.sort();
        Ok(names)
    }

    /// Checks that `identity` can join: the CA certificate, its certificate and its key are
    /// here. The error names the missing file and how to make it.
    pub fn check(&self, identity: &str) -> anyhow::Result<()> {
        check_identity_name(identity)?;
        if !self.dir.is_dir() {
            bail!(
                "keystore {}: no such folder; make one with `ugrasp security create-keystore {}`",
                self.dir.display(),
                self.dir.display()
            );
        }
        for path in [self.ca_certificate(), self.certificate(identity), self.private_key(identity)] {
            if !path.is_file() {
                bail!(
                    "keystore {}: {} is missing (identity '{identity}'); add it with \
                     `ugrasp security create-keystore {} --identities {identity}`",
                    self.dir.display(),
                    path.display(),
                    self.dir.display()
                );
            }
        }
        Ok(())
    }

    /// Makes the CA when there is none, and a certificate for each of `identities` that has
    /// none, valid for [`LOCAL_NAMES`] and `names` (the router host's names or addresses, which
    /// nodes on other machines connect to). Never overwrites a certificate or key.
    pub fn create(&self, identities: &[String], names: &[String]) -> anyhow::Result<Created> {
        for identity in identities {
            check_identity_name(identity)?;
        }
        std::fs::create_dir_all(&self.dir).with_context(|| format!("creating keystore {}", self.dir.display()))?;
        let (ca_cert, ca_key) = (self.ca_certificate(), self.dir.join(CA_KEY));
        let mut created = Created::default();
        let ca_key_pair = match (ca_cert.is_file(), ca_key.is_file()) {
            (true, true) => {
                let pem = std::fs::read_to_string(&ca_key).with_context(|| format!("reading {}", ca_key.display()))?;
                KeyPair::from_pem(&pem).with_context(|| format!("{}: not a private key", ca_key.display()))?
            }
            (false, false) => {
                let key = KeyPair::generate().context("generating the CA's key")?;
                let cert = ca_params().self_signed(&key).context("signing the CA's certificate")?;
                write_file(&ca_key, &key.serialize_pem(), true)?;
                write_file(&ca_cert, &cert.pem(), false)?;
                created.new_ca = true;
                key
            }
            (true, false) => bail!(
                "keystore {}: {} is here but {} is not: only the machine that holds the CA's key can add identities",
                self.dir.display(),
                ca_cert.display(),
                ca_key.display()
            ),
            (false, true) => {
                bail!("keystore {}: {} is here but {} is not", self.dir.display(), ca_key.display(), ca_cert.display())
            }
        };
        let issuer = Issuer::new(ca_params(), ca_key_pair);
        let mut all_names: Vec<String> = LOCAL_NAMES.iter().map(|n| n.to_string()).collect();
        all_names.extend(names.iter().filter(|n| !LOCAL_NAMES.contains(&n.as_str())).cloned());
        for identity in identities {
            let (cert_path, key_path) = (self.certificate(identity), self.private_key(identity));
            if cert_path.is_file() || key_path.is_file() {
                created.kept.push(identity.clone());
                continue;
            }
            let mut params = CertificateParams::new(all_names.clone())
                .with_context(|| format!("names {all_names:?}: not valid host names or addresses"))?;
            params.distinguished_name = DistinguishedName::new();
            params.distinguished_name.push(DnType::CommonName, identity.as_str());
            params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
            // A node connects (client) and a router listens (server) with the same identity.
            params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
            let key = KeyPair::generate().with_context(|| format!("generating the key of '{identity}'"))?;
            let cert =
                params.signed_by(&key, &issuer).with_context(|| format!("signing the certificate of '{identity}'"))?;
            write_file(&key_path, &key.serialize_pem(), true)?;
            write_file(&cert_path, &cert.pem(), false)?;
            created.added.push(identity.clone());
        }
        Ok(created)
    }
}

/// The CA's parameters. Signing with a reloaded key needs only its name, key usages and key
/// identifier method, so they are made the same way each time.
fn ca_params() -> CertificateParams {
    let mut params = CertificateParams::default();
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params.distinguished_name = DistinguishedName::new();
    params.distinguished_name.push(DnType::CommonName, "ugrasp keystore CA");
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    params
}

/// An identity is a file name and a certificate's common name: letters, digits, `-` and `_`.
fn check_identity_name(identity: &str) -> anyhow::Result<()> {
    let ok = !identity.is_empty()
        && identity != "ca"
        && identity.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if !ok {
        bail!("identity '{identity}': use letters, digits, '-' and '_' (and not 'ca')");
    }
    Ok(())
}

/// Writes a new file; a private key is readable by its owner only.
fn write_file(path: &Path, text: &str, private: bool) -> anyhow::Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true).mode(if private { 0o600 } else { 0o644 });
    let mut file = options.open(path).with_context(|| format!("creating {}", path.display()))?;
    file.write_all(text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn creates_a_ca_then_adds_identities_without_overwriting() {
        let dir = tempfile::tempdir().unwrap();
        let store = Keystore::new(dir.path().join("keys"));
        let first = store.create(&["arm".into(), "planner".into()], &["robot.lab".into()]).unwrap();
        assert!(first.new_ca);
        assert_eq!(first.added, ["arm", "planner"]);
        let arm_cert = std::fs::read_to_string(store.certificate("arm")).unwrap();
        let ca_cert = std::fs::read_to_string(store.ca_certificate()).unwrap();

        // A second run keeps the CA and the arm's certificate, and signs the new one with the same CA.
        let second = store.create(&["arm".into(), "operator".into()], &[]).unwrap();
        assert!(!second.new_ca);
        assert_eq!((second.added, second.kept), (vec!["operator".to_string()], vec!["arm".to_string()]));
        assert_eq!(std::fs::read_to_string(store.certificate("arm")).unwrap(), arm_cert);
        assert_eq!(std::fs::read_to_string(store.ca_certificate()).unwrap(), ca_cert);
        assert_eq!(store.identities().unwrap(), ["arm", "operator", "planner"]);

        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(store.private_key("arm")).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        store.check("planner").unwrap();
        let missing = store.check("perception").unwrap_err().to_string();
        assert!(missing.contains("perception.pem is missing"), "{missing}");
        assert!(store.create(&["../x".into()], &[]).is_err());
    }

    #[test]
    fn a_keystore_without_its_ca_key_cannot_add_identities() {
        let dir = tempfile::tempdir().unwrap();
        let store = Keystore::new(dir.path());
        store.create(&["arm".into()], &[]).unwrap();
        std::fs::remove_file(dir.path().join(CA_KEY)).unwrap();
        let err = store.create(&["planner".into()], &[]).unwrap_err().to_string();
        assert!(err.contains("ca.key is not"), "{err}");
    }
}
