//! The key expressions of a link: where each service, each bridge's liveliness and each
//! schema lives in Zenoh's key space, and which role may publish what.
//!
//! A link named `L` (`--link`, default [`DEFAULT_LINK`]) carries rop service `rop/X` on key
//! `rop/L/X` (`rop/vehicle/extman0` on `rop/demo/vehicle/extman0`). Under the same prefix:
//!
//! - `rop/L/alive/<host>/<addr>`: the liveliness token of host `<host>`'s bridge, `<addr>`
//!   the address it listens on (`-` if it only connects);
//! - `rop/L/hears/<host>/<peer>`: the token host `<host>` holds while it hears `<peer>`;
//! - `rop/L/schema/X`: a queryable answering the ROS 2 message definition (`ros2msg`) of
//!   the sample type service `rop/X` carries, the same text `run.mcap` holds;
//! - `rop/L/ping/<host>`: a queryable of host `<host>`'s bridge answering at once (empty):
//!   the peers' round-trip probe.

use anyhow::bail;

/// The link name when none is given.
pub const DEFAULT_LINK: &str = "demo";
/// Key chunks under a link that are the bridges' own, not services.
pub const RESERVED: [&str; 4] = ["alive", "hears", "schema", "ping"];

/// What a host's certificate lets it publish on the link.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// The ground station: commands only.
    Ground,
    /// The aircraft's computers: state, trajectories and status.
    Aircraft,
}

/// Services (names or `/`-ended prefixes) the ground may publish: the operator's commands
/// and edits of the world.
pub const GROUND_PUBLISHES: [&str; 2] = ["rop/gcs/", "rop/world/edits"];
/// Services the aircraft may publish: its state, trajectories, world database and status.
pub const AIRCRAFT_PUBLISHES: [&str; 6] = [
    "rop/vehicle/",
    "rop/plan/",
    "rop/world/events",
    "rop/world/map",
    "rop/world/map_request",
    "rop/health/",
];

/// Checks a link or host name: one key chunk of letters, digits, `-` and `_`.
pub fn check_chunk(what: &str, s: &str) -> anyhow::Result<()> {
    if s.is_empty()
        || s.len() > 64
        || !s
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    {
        bail!("{what} {s:?}: 1 to 64 letters, digits, '-' or '_'");
    }
    Ok(())
}

/// The key prefix of a link: `rop/<link>`.
pub fn prefix(link: &str) -> String {
    format!("rop/{link}")
}

/// The key of service `name` on `link`, or why it cannot cross.
pub fn key_of(link: &str, name: &str) -> anyhow::Result<String> {
    let Some(rest) = name.strip_prefix("rop/") else {
        bail!("{name:?}: only rop's services (rop/...) cross a link");
    };
    check_rest(name, rest)?;
    Ok(format!("rop/{link}/{rest}"))
}

fn check_rest(name: &str, rest: &str) -> anyhow::Result<()> {
    let first = rest.split('/').next().unwrap_or("");
    if RESERVED.contains(&first) {
        bail!("{name:?}: rop/{first}/ is the bridges' own key space on a link");
    }
    if rest.is_empty()
        || rest.starts_with('/')
        || rest.contains("//")
        || rest.bytes().any(|b| matches!(b, b'*' | b'$' | b'?' | b'#'))
    {
        bail!("{name:?} is not a Zenoh key (no empty chunks, no '*', '$', '?' or '#')");
    }
    Ok(())
}

/// The key expression a `--receive` or `--send` pattern covers on `link`: an exact name's
/// key, or `prefix/**` for a name ending in `/`.
pub fn pattern_key(link: &str, pattern: &str) -> anyhow::Result<String> {
    match pattern.strip_suffix('/') {
        Some("rop") => Ok(format!("rop/{link}/**")),
        Some(stem) => Ok(format!("{}/**", key_of(link, stem)?)),
        None => key_of(link, pattern),
    }
}

/// The service a data key on `link` names (`None`: not a service key of this link).
pub fn service_of(link: &str, key: &str) -> Option<String> {
    let rest = key
        .strip_prefix("rop/")?
        .strip_prefix(link)?
        .strip_prefix('/')?;
    let first = rest.split('/').next().unwrap_or("");
    (!RESERVED.contains(&first)).then(|| format!("rop/{rest}"))
}

/// The key expressions a role may publish on `link` (for the access control).
pub fn role_keys(link: &str, role: Role) -> Vec<String> {
    let list: &[&str] = match role {
        Role::Ground => &GROUND_PUBLISHES,
        Role::Aircraft => &AIRCRAFT_PUBLISHES,
    };
    list.iter()
        .filter_map(|p| pattern_key(link, p).ok())
        .collect()
}

/// Whether `role` may publish service `name`.
pub fn role_allows(role: Role, name: &str) -> bool {
    let list: &[&str] = match role {
        Role::Ground => &GROUND_PUBLISHES,
        Role::Aircraft => &AIRCRAFT_PUBLISHES,
    };
    rop_record::recorder::matches(
        &list.iter().map(|s| (*s).to_owned()).collect::<Vec<_>>(),
        name,
    )
}

/// The liveliness token of `host`'s bridge, advertising `addr`.
pub fn alive_key(link: &str, host: &str, addr: Option<std::net::SocketAddr>) -> String {
    match addr {
        Some(a) => format!("rop/{link}/alive/{host}/{a}"),
        None => format!("rop/{link}/alive/{host}/-"),
    }
}

/// The round-trip probe `host`'s bridge answers.
pub fn ping_key(link: &str, host: &str) -> String {
    format!("rop/{link}/ping/{host}")
}

/// The token `host` holds while it hears `peer`.
pub fn hears_key(link: &str, host: &str, peer: &str) -> String {
    format!("rop/{link}/hears/{host}/{peer}")
}

/// A liveliness key of `link`, read back.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Token {
    /// `host`'s bridge is alive, listening on `addr`.
    Alive {
        /// The host.
        host: String,
        /// Its advertised address.
        addr: Option<std::net::SocketAddr>,
    },
    /// `host` hears `peer`.
    Hears {
        /// The host.
        host: String,
        /// The peer it hears.
        peer: String,
    },
}

/// Reads a liveliness key of `link` (`None`: not one of the bridges').
pub fn token_of(link: &str, key: &str) -> Option<Token> {
    let rest = key
        .strip_prefix("rop/")?
        .strip_prefix(link)?
        .strip_prefix('/')?;
    let parts: Vec<&str> = rest.split('/').collect();
    match parts.as_slice() {
        ["alive", host, addr] => Some(Token::Alive {
            host: (*host).to_owned(),
            addr: addr.parse().ok(),
        }),
        ["hears", host, peer] => Some(Token::Hears {
            host: (*host).to_owned(),
            peer: (*peer).to_owned(),
        }),
        _ => None,
    }
}

/// The schema key of service `name` on `link`.
pub fn schema_key(link: &str, name: &str) -> anyhow::Result<String> {
    let rest = name
        .strip_prefix("rop/")
        .ok_or_else(|| anyhow::anyhow!("{name:?}: not a rop service"))?;
    Ok(format!("rop/{link}/schema/{rest}"))
}

/// The service a schema query's key names.
pub fn schema_service(link: &str, key: &str) -> Option<String> {
    let rest = key
        .strip_prefix("rop/")?
        .strip_prefix(link)?
        .strip_prefix("/schema/")?;
    (!rest.is_empty()).then(|| format!("rop/{rest}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn services_map_to_keys_and_back() {
        assert_eq!(
            key_of("demo", "rop/vehicle/extman0").ok().as_deref(),
            Some("rop/demo/vehicle/extman0")
        );
        assert_eq!(
            service_of("demo", "rop/demo/vehicle/extman0").as_deref(),
            Some("rop/vehicle/extman0")
        );
        assert_eq!(service_of("demo", "rop/other/vehicle/extman0"), None);
        assert_eq!(service_of("demo", "rop/demo/alive/gcs/-"), None);
        assert!(key_of("demo", "other/x").is_err());
        assert!(key_of("demo", "rop/alive/x").is_err());
        assert!(key_of("demo", "rop/a/*").is_err());
        assert!(key_of("demo", "rop/a//b").is_err());
        assert_eq!(
            pattern_key("demo", "rop/vehicle/").ok().as_deref(),
            Some("rop/demo/vehicle/**")
        );
        assert_eq!(
            pattern_key("demo", "rop/").ok().as_deref(),
            Some("rop/demo/**")
        );
        assert_eq!(
            schema_service("demo", "rop/demo/schema/vehicle/extman0").as_deref(),
            Some("rop/vehicle/extman0")
        );
    }

    #[test]
    fn tokens_read_back() {
        let a = "127.0.0.1:7447".parse().ok();
        let k = alive_key("demo", "gcs", a);
        assert_eq!(
            token_of("demo", &k),
            Some(Token::Alive {
                host: "gcs".into(),
                addr: a
            })
        );
        assert_eq!(
            token_of("demo", &alive_key("demo", "gcs", None)),
            Some(Token::Alive {
                host: "gcs".into(),
                addr: None
            })
        );
        assert_eq!(
            token_of("demo", &hears_key("demo", "gcs", "onboard1")),
            Some(Token::Hears {
                host: "gcs".into(),
                peer: "onboard1".into()
            })
        );
        assert_eq!(token_of("demo", "rop/demo/vehicle/extman0"), None);
    }

    #[test]
    fn roles_publish_their_own_services_only() {
        assert!(role_allows(Role::Ground, "rop/gcs/commands"));
        assert!(!role_allows(Role::Ground, "rop/vehicle/extman0"));
        assert!(role_allows(Role::Aircraft, "rop/vehicle/extman0"));
        assert!(role_allows(Role::Aircraft, "rop/plan/segment"));
        assert!(!role_allows(Role::Aircraft, "rop/gcs/commands"));
        assert!(!role_allows(Role::Aircraft, "rop/world/edits"));
        assert!(check_chunk("--host", "onboard1").is_ok());
        assert!(check_chunk("--host", "a/b").is_err());
        assert!(check_chunk("--host", "").is_err());
    }
}
