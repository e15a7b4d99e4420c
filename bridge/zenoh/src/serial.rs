//! Serial links (a radio modem as the link): Zenoh's `serial/DEVICE#baudrate=N` endpoints,
//! checked, and the user/password credentials that authenticate a serial link at open.
//!
//! Zenoh runs no TLS over a serial line. What it does there is its user/password
//! authentication: the side that opens the link proves it knows its password (an HMAC of
//! the other side's random nonce), and the side that accepts checks it against its
//! dictionary and knows the opener by that user name, which the access control maps to a
//! role. Only the accepting side learns who the other one is: the opener is told nothing
//! it could check. After the open, nothing of the link is encrypted or integrity-protected
//! by Zenoh: that is the modem's job (its own encryption, e.g. AES).

use std::path::{Path, PathBuf};
use std::str::FromStr;

use anyhow::{Context, bail};

/// The protocol of a serial endpoint.
pub const PROTOCOL: &str = "serial";
/// The key of the baud rate in a serial endpoint's configuration (after `#`).
const BAUDRATE: &str = "baudrate";

/// The file of a host's own credentials in a certificate directory: one line
/// `HOST:PASSWORD`.
pub fn password_file(dir: &Path, host: &str) -> PathBuf {
    dir.join(format!("{host}.password"))
}

/// The dictionary a host checks its peers' credentials against: one line `PEER:PASSWORD`
/// per other host of the set-up.
pub fn peers_file(dir: &Path, host: &str) -> PathBuf {
    dir.join(format!("{host}.peers"))
}

/// Whether an endpoint is a serial one.
pub fn is_serial(e: &str) -> bool {
    e.strip_prefix(PROTOCOL).is_some_and(|r| r.starts_with('/'))
}

/// Checks a serial endpoint `serial/DEVICE#baudrate=N` (e.g.
/// `serial//dev/ttyUSB0#baudrate=57600`): a device, and a baud rate (Zenoh would take an
/// unreadable one silently as 9600).
pub fn check_endpoint(flag: &str, e: &str) -> anyhow::Result<()> {
    let form = "serial/DEVICE#baudrate=N, e.g. serial//dev/ttyUSB0#baudrate=57600";
    let rest = e.strip_prefix(PROTOCOL).and_then(|r| r.strip_prefix('/'));
    if rest.is_none_or(|r| r.split(['?', '#']).next().is_none_or(str::is_empty)) {
        bail!("{flag} {e:?}: no serial device ({form})");
    }
    let parsed = zenoh::config::EndPoint::from_str(e)
        .map_err(|err| anyhow::anyhow!("{flag} {e:?}: not a Zenoh endpoint ({err}; {form})"))?;
    let config = parsed.config();
    let Some(baud) = config.get(BAUDRATE) else {
        bail!("{flag} {e:?}: no baud rate ({form})");
    };
    match baud.parse::<u32>() {
        Ok(b) if b > 0 => Ok(()),
        _ => bail!("{flag} {e:?}: baud rate {baud:?} is not a whole number above 0 ({form})"),
    }
}

/// One host's user/password credentials: what it proves when it opens a link, and the
/// dictionary it checks the peers that open a link to it against.
#[derive(Clone)]
pub struct Credentials {
    /// The user name (the host's name).
    pub user: String,
    /// Its password.
    pub password: String,
    /// The dictionary of the peers' credentials (`PEER:PASSWORD` lines).
    pub peers: PathBuf,
}

/// Shows all but the password.
impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials")
            .field("user", &self.user)
            .field("password", &"***")
            .field("peers", &self.peers)
            .finish()
    }
}

impl Credentials {
    /// The credentials of `host` in `dir`, as `rop link certs` writes them (`None`: the
    /// directory has none, e.g. made by an older rop).
    pub fn from_dir(dir: &Path, host: &str) -> anyhow::Result<Option<Self>> {
        let (own, peers) = (password_file(dir, host), peers_file(dir, host));
        if !own.exists() && !peers.exists() {
            return Ok(None);
        }
        let text =
            std::fs::read_to_string(&own).with_context(|| format!("reading {}", own.display()))?;
        let (user, password) = text
            .trim()
            .split_once(':')
            .with_context(|| format!("{}: not one line USER:PASSWORD", own.display()))?;
        if user != host || password.is_empty() {
            bail!(
                "{}: not {host}'s credentials (one line {host}:PASSWORD)",
                own.display()
            );
        }
        if !peers.is_file() {
            bail!(
                "--certs {}: no {} (`rop link certs` makes it)",
                dir.display(),
                peers.display()
            );
        }
        Ok(Some(Self {
            user: user.to_owned(),
            password: password.to_owned(),
            peers,
        }))
    }
}

/// A new random password: 32 bytes of the operating system's randomness, in hex.
pub fn new_password() -> String {
    let bytes: [u8; 32] = rand::random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Writes a file only its owner may read (mode 0600), created so from the start.
pub fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    #[cfg(unix)]
    use std::os::unix::fs::OpenOptionsExt;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    #[cfg(unix)]
    o.mode(0o600);
    let mut f = o
        .open(path)
        .with_context(|| format!("writing {}", path.display()))?;
    // An existing file keeps its mode on open: set it.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        f.set_permissions(std::fs::Permissions::from_mode(0o600))
            .with_context(|| format!("making {} private", path.display()))?;
    }
    f.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// Writes every host's credentials (`HOST.password`) and the dictionary each checks its
/// peers against (`HOST.peers`: every other host's) into `dir`; returns the files written.
pub fn write_credentials(dir: &Path, hosts: &[String]) -> anyhow::Result<Vec<PathBuf>> {
    let passwords: Vec<(&String, String)> = hosts.iter().map(|h| (h, new_password())).collect();
    let mut written = Vec::new();
    for (h, pw) in &passwords {
        let own = password_file(dir, h);
        write_private(&own, &format!("{h}:{pw}\n"))?;
        written.push(own);
        let dict: String = passwords
            .iter()
            .filter(|(o, _)| o != h)
            .map(|(o, p)| format!("{o}:{p}\n"))
            .collect();
        let peers = peers_file(dir, h);
        write_private(&peers, &dict)?;
        written.push(peers);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(e: &str) -> String {
        check_endpoint("--listen", e)
            .err()
            .map_or(String::new(), |e| format!("{e:#}"))
    }

    #[test]
    fn serial_endpoints_are_checked() {
        assert!(is_serial("serial//dev/ttyUSB0#baudrate=57600"));
        assert!(!is_serial("serialx/a"));
        assert!(!is_serial("tls/127.0.0.1:7447"));
        assert_eq!(refused("serial//dev/ttyUSB0#baudrate=57600"), "");
        assert_eq!(refused("serial/COM3#baudrate=115200"), "");
        for (e, want) in [
            ("serial/#baudrate=57600", "no serial device"),
            ("serial//dev/ttyUSB0", "no baud rate"),
            ("serial//dev/ttyUSB0#baudrate=fast", "baud rate \"fast\""),
            ("serial//dev/ttyUSB0#baudrate=0", "baud rate \"0\""),
            ("serial//dev/ttyUSB0#baudrate=-9600", "baud rate \"-9600\""),
            ("serial//dev/ttyUSB0#baudrate=99999999999", "baud rate"),
        ] {
            let got = refused(e);
            assert!(got.contains(want), "{e}: {got:?}");
        }
    }

    #[test]
    fn credentials_are_written_private_and_read_back() {
        let dir = std::env::temp_dir().join(format!("rop-serial-creds-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert!(std::fs::create_dir_all(&dir).is_ok());
        let hosts: Vec<String> = ["gcs", "onboard1", "onboard2"].map(String::from).to_vec();
        let files = write_credentials(&dir, &hosts).unwrap_or_default();
        assert_eq!(files.len(), 6);
        #[cfg(unix)]
        for f in &files {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(f).map(|m| m.permissions().mode() & 0o777);
            assert_eq!(mode.ok(), Some(0o600), "{}", f.display());
        }
        let gcs = Credentials::from_dir(&dir, "gcs").ok().flatten();
        let ob1 = Credentials::from_dir(&dir, "onboard1").ok().flatten();
        let (Some(gcs), Some(ob1)) = (gcs, ob1) else {
            panic!("no credentials read back");
        };
        assert_eq!(gcs.user, "gcs");
        assert_eq!(gcs.password.len(), 64);
        assert!(!format!("{gcs:?}").contains(&gcs.password));
        assert_ne!(gcs.password, ob1.password);
        // Each host's dictionary has every other host's password, not its own.
        let dict = std::fs::read_to_string(&ob1.peers).unwrap_or_default();
        assert!(dict.contains(&format!("gcs:{}\n", gcs.password)), "{dict}");
        assert!(dict.contains("onboard2:"), "{dict}");
        assert!(!dict.contains("onboard1:"), "{dict}");
        // A directory without them has none; a foreign file is refused.
        assert!(matches!(Credentials::from_dir(&dir, "other"), Ok(None)));
        let _ = std::fs::copy(password_file(&dir, "gcs"), password_file(&dir, "onboard2"));
        let e = Credentials::from_dir(&dir, "onboard2").err();
        assert!(
            format!("{e:?}").contains("not onboard2's credentials"),
            "{e:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
