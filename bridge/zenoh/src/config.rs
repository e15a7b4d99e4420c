//! The Zenoh configuration of one bridge: a peer with no scouting, its endpoints, mutual
//! TLS with the link's CA, user/password authentication where a link is serial, the access
//! control by certificate common name or user name, and the lease that supervises each
//! link.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde_json::{Value, json};

use crate::keys::{Role, prefix, role_keys};
use crate::serial::{self, Credentials};

/// How a bridge authenticates its peers.
#[derive(Clone, Debug)]
pub enum Security {
    /// Mutual TLS: this host's certificate and key, the link's CA, and the common names of
    /// each role's certificates.
    Tls {
        /// The CA that signed every host's certificate (PEM).
        ca: PathBuf,
        /// This host's certificate (PEM).
        cert: PathBuf,
        /// Its private key (PEM).
        key: PathBuf,
        /// Common names of the ground's certificates (and their users on serial links).
        ground: Vec<String>,
        /// Common names of the aircraft's certificates (and their users on serial links).
        aircraft: Vec<String>,
        /// This host's user/password credentials and its peers' dictionary (`None`: the
        /// certificate directory has none; then no serial link).
        credentials: Option<Credentials>,
    },
    /// Plain TCP: no authentication, no access control, nothing encrypted.
    Insecure,
}

impl Security {
    /// The IP endpoint protocols a bridge of this security may use: mutual TLS over TCP
    /// (`tls/`) or QUIC (`quic/`, the same certificates and access control), else plain
    /// `tcp/`. Either may also use `serial/` endpoints ([`serial`]).
    pub fn protocols(insecure: bool) -> &'static [&'static str] {
        if insecure { &["tcp"] } else { &["tls", "quic"] }
    }

    /// The certificate files and credentials of host `host` in `dir` (as `rop link certs`
    /// writes them).
    pub fn from_dir(
        dir: &Path,
        host: &str,
        ground: Vec<String>,
        aircraft: Vec<String>,
    ) -> anyhow::Result<Self> {
        let s = Self::Tls {
            ca: dir.join(crate::certs::CA_CERT),
            cert: dir.join(format!("{host}.pem")),
            key: dir.join(format!("{host}.key")),
            ground,
            aircraft,
            credentials: Credentials::from_dir(dir, host)?,
        };
        if let Self::Tls { ca, cert, key, .. } = &s {
            for f in [ca, cert, key] {
                if !f.is_file() {
                    bail!(
                        "--certs {}: no {} (`rop link certs --out DIR --hosts ...` makes them)",
                        dir.display(),
                        f.display()
                    );
                }
            }
        }
        Ok(s)
    }
}

/// The socket address of an endpoint `proto/ADDR` (`None`: not `proto`, or no address).
pub fn endpoint_addr(proto: &str, e: &str) -> Option<SocketAddr> {
    let rest = e.strip_prefix(proto)?.strip_prefix('/')?;
    let addr = rest.split(['?', '#']).next()?;
    addr.parse().ok()
}

/// Checks one `--listen`/`--connect` endpoint: `PROTO/IP:PORT` or `PROTO/HOST:PORT`, for
/// one of `protos`, or a serial one (`serial/DEVICE#baudrate=N`).
pub fn check_endpoint(flag: &str, protos: &[&str], e: &str) -> anyhow::Result<()> {
    if serial::is_serial(e) {
        return serial::check_endpoint(flag, e);
    }
    let Some(rest) = protos
        .iter()
        .find_map(|p| e.strip_prefix(p).and_then(|r| r.strip_prefix('/')))
    else {
        let hint = if protos.contains(&"tcp") {
            "--insecure links are tcp/"
        } else {
            "plain tcp/ only with --insecure"
        };
        bail!(
            "{flag} {e:?}: not a {}/ADDRESS:PORT endpoint, nor serial/DEVICE#baudrate=N ({hint})",
            protos.join("/ or ")
        );
    };
    let addr = rest.split(['?', '#']).next().unwrap_or("");
    match addr.rsplit_once(':') {
        Some((h, p)) if !h.is_empty() && p.parse::<u16>().is_ok() => Ok(()),
        _ => bail!("{flag} {e:?}: {addr:?} is not ADDRESS:PORT"),
    }
}

/// What the configuration is made of.
pub struct Plan<'a> {
    /// The link's name.
    pub link: &'a str,
    /// This host's name.
    pub host: &'a str,
    /// Endpoints to listen on.
    pub listen: &'a [String],
    /// Endpoints to connect to.
    pub connect: &'a [String],
    /// Authentication.
    pub security: &'a Security,
    /// Link lease, ms: a peer unheard for this long is lost.
    pub lease_ms: u64,
    /// Present and check user/password credentials on every link (always, where an
    /// endpoint is serial).
    pub usrpwd: bool,
    /// This host is a ground host: the peer at the end of its serial `--connect` gets the
    /// aircraft's rights.
    pub ground_host: bool,
}

impl Plan<'_> {
    /// Whether any endpoint is serial.
    pub fn serial(&self) -> bool {
        self.listen
            .iter()
            .chain(self.connect)
            .any(|e| serial::is_serial(e))
    }

    /// Whether the links present and check user/password credentials.
    pub fn uses_usrpwd(&self) -> bool {
        self.usrpwd || self.serial()
    }
}

/// How long a bridge that connects over a serial line waits for one attempt to open a link,
/// ms, before the next: the handshake is a few hundred bytes, a fraction of a second at
/// 9600 baud.
pub const SERIAL_OPEN_TIMEOUT_MS: u64 = 3000;

/// The configuration as JSON (valid JSON5, which Zenoh reads).
pub fn json(p: &Plan<'_>) -> anyhow::Result<Value> {
    let mut protocols = Security::protocols(matches!(p.security, Security::Insecure)).to_vec();
    if p.serial() {
        protocols.push(serial::PROTOCOL);
    }
    let mut c = json!({
        "mode": "peer",
        "metadata": { "name": p.host },
        "listen": { "endpoints": p.listen, "exit_on_failure": true, "timeout_ms": 0 },
        "connect": {
            "endpoints": p.connect,
            "timeout_ms": -1,
            "exit_on_failure": false,
            // Back within a second or so of a peer's restart.
            "retry": { "period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2 },
        },
        // Peers are the ones named: nothing found by multicast or gossip.
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "transport": {
            "link": {
                "protocols": protocols,
                "tx": { "lease": p.lease_ms, "keep_alive": 4 },
            },
            "shared_memory": { "enabled": false },
        },
    });
    if p.connect.iter().any(|e| serial::is_serial(e)) {
        // z-serial's opening frame waits for its answer without end, and the far side
        // clears its line when it (re)opens: an opening frame sent just before is lost and
        // the attempt hangs until Zenoh gives up (10 s by default), then retries.
        c["transport"]["unicast"] = json!({ "open_timeout": SERIAL_OPEN_TIMEOUT_MS });
    }
    if let Security::Tls {
        ca,
        cert,
        key,
        ground,
        aircraft,
        credentials,
    } = p.security
    {
        let path = |f: &PathBuf| f.display().to_string();
        c["transport"]["link"]["tls"] = json!({
            "root_ca_certificate": path(ca),
            "listen_private_key": path(key),
            "listen_certificate": path(cert),
            "enable_mtls": true,
            "connect_private_key": path(key),
            "connect_certificate": path(cert),
            // Peers are known by the CA and their certificate's common name (their role),
            // not by the address they are reached at.
            "verify_name_on_connect": false,
            "close_link_on_expiration": true,
        });
        if p.uses_usrpwd() {
            let Some(cr) = credentials else {
                bail!(
                    "no user/password credentials for {} in the certificate directory (a serial \
                     link is authenticated by them; `rop link certs` writes HOST.password and \
                     HOST.peers)",
                    p.host
                );
            };
            c["transport"]["auth"] = json!({ "usrpwd": {
                "user": cr.user,
                "password": cr.password,
                "dictionary_file": cr.peers.display().to_string(),
            }});
        }
        let serial_peer = p.ground_host && p.connect.iter().any(|e| serial::is_serial(e));
        c["access_control"] = access_control(p.link, ground, aircraft, serial_peer);
    }
    Ok(c)
}

/// The access control: everything denied but what each role may do, a peer known by its
/// certificate's common name (TLS, QUIC) or by its user name (a serial link it opened,
/// checked by its password). With `serial_peer`, the peer at the end of this ground
/// host's serial `--connect` has the aircraft's rights: it accepted this host's open, and
/// Zenoh tells the opener nothing that names it.
pub fn access_control(
    link: &str,
    ground: &[String],
    aircraft: &[String],
    serial_peer: bool,
) -> Value {
    let all = format!("{}/**", prefix(link));
    let mut subjects = vec![
        json!({ "id": "ground_certs", "cert_common_names": ground }),
        json!({ "id": "ground_users", "usernames": ground }),
        json!({ "id": "aircraft_certs", "cert_common_names": aircraft }),
        json!({ "id": "aircraft_users", "usernames": aircraft }),
    ];
    let mut aircraft_subjects = vec!["aircraft_certs", "aircraft_users"];
    if serial_peer {
        subjects.push(json!({ "id": "serial_peer", "link_protocols": [serial::PROTOCOL] }));
        aircraft_subjects.push("serial_peer");
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [
            { "id": "ground_publishes", "messages": ["put"], "flows": ["ingress"],
              "permission": "allow", "key_exprs": role_keys(link, Role::Ground) },
            { "id": "aircraft_publishes", "messages": ["put"], "flows": ["ingress"],
              "permission": "allow", "key_exprs": role_keys(link, Role::Aircraft) },
            { "id": "link", "messages": [
                "declare_subscriber", "declare_queryable", "query", "reply",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"],
              "flows": ["ingress", "egress"], "permission": "allow", "key_exprs": [all] },
            { "id": "out", "messages": ["put"], "flows": ["egress"],
              "permission": "allow", "key_exprs": [all] },
        ],
        "subjects": subjects,
        "policies": [
            { "rules": ["ground_publishes", "link", "out"],
              "subjects": ["ground_certs", "ground_users"] },
            { "rules": ["aircraft_publishes", "link", "out"], "subjects": aircraft_subjects },
        ],
    })
}

/// The Zenoh configuration.
pub fn config(p: &Plan<'_>) -> anyhow::Result<zenoh::Config> {
    let text = json(p)?.to_string();
    zenoh::Config::from_json5(&text)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("the bridge's Zenoh configuration")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked_and_read() {
        let (tls, tcp) = (Security::protocols(false), Security::protocols(true));
        assert!(check_endpoint("--listen", tls, "tls/127.0.0.1:7447").is_ok());
        assert!(check_endpoint("--listen", tls, "tls/gcs:7447").is_ok());
        assert!(check_endpoint("--listen", tls, "quic/127.0.0.1:7447").is_ok());
        assert!(check_endpoint("--listen", tcp, "quic/127.0.0.1:7447").is_err());
        let e = check_endpoint("--listen", tls, "tcp/127.0.0.1:7447");
        assert!(format!("{e:?}").contains("only with --insecure"), "{e:?}");
        assert!(check_endpoint("--connect", tcp, "tcp/127.0.0.1").is_err());
        assert_eq!(
            endpoint_addr("tls", "tls/127.0.0.1:7447"),
            "127.0.0.1:7447".parse().ok()
        );
        assert_eq!(endpoint_addr("tls", "tcp/127.0.0.1:7447"), None);
        let serial = "serial//dev/ttyUSB0#baudrate=57600";
        assert!(check_endpoint("--connect", tls, serial).is_ok());
        assert!(check_endpoint("--connect", tcp, serial).is_ok());
        let e = check_endpoint("--connect", tls, "serial//dev/ttyUSB0#baudrate=x");
        assert!(format!("{e:?}").contains("baud rate \"x\""), "{e:?}");
        assert_eq!(endpoint_addr("tls", serial), None);
    }

    #[test]
    fn the_configuration_is_one_zenoh_reads() {
        let sec = Security::Tls {
            ca: "ca.pem".into(),
            cert: "gcs.pem".into(),
            key: "gcs.key".into(),
            ground: vec!["gcs".into()],
            aircraft: vec!["onboard1".into(), "onboard2".into()],
            credentials: None,
        };
        let listen = ["tls/127.0.0.1:7447".to_owned()];
        let plan = Plan {
            link: "demo",
            host: "gcs",
            listen: &listen,
            connect: &[],
            security: &sec,
            lease_ms: 1000,
            usrpwd: false,
            ground_host: true,
        };
        let c = config(&plan);
        assert!(c.is_ok(), "{:?}", c.err());
        let v = json(&plan).unwrap_or_default();
        assert_eq!(v["access_control"]["default_permission"], "deny");
        assert_eq!(
            v["access_control"]["rules"][0]["key_exprs"][0],
            "rop/demo/gcs/**"
        );
        let open = Plan {
            security: &Security::Insecure,
            ..plan
        };
        assert!(config(&open).is_ok());
        assert!(
            json(&open)
                .unwrap_or_default()
                .get("access_control")
                .is_none()
        );
        assert!(
            json(&open).unwrap_or_default()["transport"]
                .get("auth")
                .is_none()
        );
    }

    #[test]
    fn a_serial_link_is_authenticated_by_password_and_its_users_have_their_roles() {
        let creds = Credentials {
            user: "gcs".into(),
            password: "secret".into(),
            peers: "gcs.peers".into(),
        };
        let sec = Security::Tls {
            ca: "ca.pem".into(),
            cert: "gcs.pem".into(),
            key: "gcs.key".into(),
            ground: vec!["gcs".into()],
            aircraft: vec!["onboard1".into()],
            credentials: Some(creds),
        };
        let connect = ["serial//dev/ttyUSB0#baudrate=57600".to_owned()];
        let plan = Plan {
            link: "demo",
            host: "gcs",
            listen: &[],
            connect: &connect,
            security: &sec,
            lease_ms: 1000,
            usrpwd: false,
            ground_host: true,
        };
        let c = config(&plan);
        assert!(c.is_ok(), "{:?}", c.err());
        let v = json(&plan).unwrap_or_default();
        assert_eq!(v["transport"]["auth"]["usrpwd"]["user"], "gcs");
        assert_eq!(v["transport"]["auth"]["usrpwd"]["password"], "secret");
        assert_eq!(
            v["transport"]["auth"]["usrpwd"]["dictionary_file"],
            "gcs.peers"
        );
        assert_eq!(v["transport"]["link"]["protocols"][2], "serial");
        assert_eq!(
            v["transport"]["unicast"]["open_timeout"],
            SERIAL_OPEN_TIMEOUT_MS
        );
        let acl = &v["access_control"];
        let subject = |id: &str| {
            acl["subjects"]
                .as_array()
                .and_then(|a| a.iter().find(|s| s["id"] == id).cloned())
                .unwrap_or_default()
        };
        assert_eq!(subject("ground_users")["usernames"][0], "gcs");
        assert_eq!(subject("aircraft_users")["usernames"][0], "onboard1");
        assert_eq!(
            subject("aircraft_certs")["cert_common_names"][0],
            "onboard1"
        );
        assert_eq!(subject("serial_peer")["link_protocols"][0], "serial");
        assert_eq!(
            acl["policies"][0]["subjects"],
            json!(["ground_certs", "ground_users"])
        );
        assert_eq!(
            acl["policies"][1]["subjects"],
            json!(["aircraft_certs", "aircraft_users", "serial_peer"])
        );
        // A listening host (the aircraft) knows its serial peers by user name only.
        let listen = ["serial//dev/ttyUSB0#baudrate=57600".to_owned()];
        let aboard = Plan {
            host: "onboard1",
            listen: &listen,
            connect: &[],
            ground_host: false,
            ..plan
        };
        assert!(config(&aboard).is_ok());
        let v = json(&aboard).unwrap_or_default();
        assert!(v["transport"].get("unicast").is_none());
        assert_eq!(
            v["access_control"]["policies"][1]["subjects"],
            json!(["aircraft_certs", "aircraft_users"])
        );
        // --usrpwd: the passwords on a TLS link too (the peer of a host with a serial one).
        let tls = ["tls/127.0.0.1:7447".to_owned()];
        let over_tls = Plan {
            host: "onboard2",
            listen: &tls,
            connect: &[],
            ground_host: false,
            ..plan
        };
        assert!(
            json(&over_tls).unwrap_or_default()["transport"]
                .get("auth")
                .is_none()
        );
        let v = json(&Plan {
            usrpwd: true,
            ..over_tls
        })
        .unwrap_or_default();
        assert_eq!(v["transport"]["auth"]["usrpwd"]["user"], "gcs");
        assert_eq!(v["transport"]["link"]["protocols"], json!(["tls", "quic"]));
        // A serial link without credentials is refused.
        let bare = Security::Tls {
            ca: "ca.pem".into(),
            cert: "gcs.pem".into(),
            key: "gcs.key".into(),
            ground: vec!["gcs".into()],
            aircraft: vec!["onboard1".into()],
            credentials: None,
        };
        let e = json(&Plan {
            security: &bare,
            ..plan
        })
        .err();
        assert!(
            format!("{e:?}").contains("no user/password credentials"),
            "{e:?}"
        );
        // Insecure: no authentication, no access control, serial allowed.
        let open = Plan {
            security: &Security::Insecure,
            ..plan
        };
        assert!(config(&open).is_ok());
        let v = json(&open).unwrap_or_default();
        assert!(v["transport"].get("auth").is_none());
        assert_eq!(
            v["transport"]["link"]["protocols"],
            json!(["tcp", "serial"])
        );
    }
}
