//! `rop link certs`: the link's own small certificate authority, one certificate per host
//! whose common name is the host's name (the access control gives each name its role),
//! and each host's user/password credentials for serial links (the user is the host's
//! name, for the same roles).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

use crate::keys::check_chunk;

/// The CA's certificate in a certificate directory.
pub const CA_CERT: &str = "ca.pem";
/// The CA's key (keep it off the hosts: only `rop link certs` needs it).
pub const CA_KEY: &str = "ca.key";

/// Arguments of `rop link certs`.
#[derive(Debug, clap::Args)]
pub struct CertsArgs {
    /// Directory to write into: ca.pem and ca.key (the CA), and for every host HOST.pem and
    /// HOST.key (its certificate), HOST.password (its serial links' credentials) and
    /// HOST.peers (the other hosts' passwords, which it checks); the keys and passwords
    /// readable by their owner only.
    #[arg(long)]
    pub out: PathBuf,
    /// The hosts (comma separated), each a certificate whose common name is its name.
    #[arg(long, value_delimiter = ',', default_value = "gcs,onboard1,onboard2")]
    pub hosts: Vec<String>,
    /// The name of the CA (its common name).
    #[arg(long, default_value = "rop link CA")]
    pub ca_name: String,
}

/// The `rop link` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum LinkCommand {
    /// Make a link's CA and one certificate per host (for mutual TLS between bridges), and
    /// each host's password (for serial links).
    Certs(CertsArgs),
}

/// Runs `rop link ...`.
pub fn run_link(cmd: LinkCommand) -> anyhow::Result<()> {
    match cmd {
        LinkCommand::Certs(a) => {
            let files = make(&a.out, &a.hosts, &a.ca_name)?;
            for f in files {
                println!("{}", f.display());
            }
            Ok(())
        }
    }
}

fn pem_err(e: rcgen::Error) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// Writes the CA and one certificate per host into `dir`; returns the files written.
pub fn make(dir: &Path, hosts: &[String], ca_name: &str) -> anyhow::Result<Vec<PathBuf>> {
    if hosts.is_empty() {
        bail!("--hosts: no host");
    }
    for h in hosts {
        check_chunk("--hosts", h)?;
        if h == "ca" {
            bail!("--hosts: \"ca\" is the CA's own file name");
        }
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(d) = hosts.iter().find(|h| !seen.insert(h.as_str())) {
        bail!("--hosts: {d:?} twice");
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut params = CertificateParams::new(Vec::<String>::new()).map_err(pem_err)?;
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params.distinguished_name.push(DnType::CommonName, ca_name);
    params.key_usages = vec![
        KeyUsagePurpose::DigitalSignature,
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
    ];
    let ca_key = KeyPair::generate().map_err(pem_err)?;
    let ca = params.self_signed(&ca_key).map_err(pem_err)?;
    let mut written = Vec::new();
    // Keys readable by their owner only.
    let mut write = |name: String, text: String, private: bool| -> anyhow::Result<()> {
        let f = dir.join(name);
        if private {
            crate::serial::write_private(&f, &text)?;
        } else {
            std::fs::write(&f, text).with_context(|| format!("writing {}", f.display()))?;
        }
        written.push(f);
        Ok(())
    };
    write(CA_CERT.into(), ca.pem(), false)?;
    write(CA_KEY.into(), ca_key.serialize_pem(), true)?;
    let issuer = Issuer::new(params, ca_key);
    for h in hosts {
        let mut p = CertificateParams::new(vec![h.clone(), "localhost".into()]).map_err(pem_err)?;
        p.distinguished_name.push(DnType::CommonName, h.as_str());
        p.use_authority_key_identifier_extension = true;
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        // Each bridge both listens and connects: a server and a client of the others.
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        let key = KeyPair::generate().map_err(pem_err)?;
        let cert = p.signed_by(&key, &issuer).map_err(pem_err)?;
        write(format!("{h}.pem"), cert.pem(), false)?;
        write(format!("{h}.key"), key.serialize_pem(), true)?;
    }
    written.extend(crate::serial::write_credentials(dir, hosts)?);
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ca_and_one_certificate_per_host_are_written() {
        let dir = std::env::temp_dir().join(format!("rop-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let hosts: Vec<String> = ["gcs", "onboard1"].iter().map(|s| s.to_string()).collect();
        let files = make(&dir, &hosts, "test CA").unwrap_or_default();
        assert_eq!(files.len(), 10);
        for f in ["ca.pem", "gcs.pem", "gcs.key", "onboard1.pem"] {
            let text = std::fs::read_to_string(dir.join(f)).unwrap_or_default();
            assert!(text.starts_with("-----BEGIN "), "{f}: {text}");
        }
        let creds = crate::serial::Credentials::from_dir(&dir, "onboard1");
        assert!(
            matches!(creds, Ok(Some(ref c)) if c.user == "onboard1"),
            "{creds:?}"
        );
        assert!(make(&dir, &["a/b".into()], "x").is_err());
        assert!(make(&dir, &["gcs".into(), "gcs".into()], "x").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
