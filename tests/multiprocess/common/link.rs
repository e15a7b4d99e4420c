//! Helpers of the datalink tests: free ports, the link's certificates, a Zenoh session of
//! the test's own (a peer that is not a rop bridge), and rop CDR messages.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use rop_contracts::msg::{Header, Message};
use zenoh::Wait;

/// A TCP port free on loopback right now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

/// A link name of one test (keys `rop/NAME/...`).
pub fn link_name(test: &str) -> String {
    format!("{test}{}", std::process::id())
}

/// Makes a CA and certificates for `hosts` in `dir` with `rop link certs`.
pub fn make_certs(dir: &Path, hosts: &str) -> PathBuf {
    let done = crate::common::spawn(
        "rop link certs",
        &[
            "link",
            "certs",
            "--out",
            dir.to_str().expect("utf8"),
            "--hosts",
            hosts,
        ],
    )
    .wait(Duration::from_secs(60))
    .ok("rop link certs");
    assert!(done.stdout.contains("ca.pem"), "{}", done.stdout);
    dir.to_owned()
}

/// A Zenoh session of the test's own that connects to `endpoint`: with `tls` = (CA,
/// certificate and key) over TLS (a certificate of `None` connects without one), else
/// plain TCP.
pub fn session(endpoint: &str, tls: Option<(&Path, Option<(&Path, &Path)>)>) -> zenoh::Session {
    let mut c = serde_json::json!({
        "mode": "peer",
        "connect": { "endpoints": [endpoint], "timeout_ms": -1, "exit_on_failure": false,
                     "retry": { "period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2 } },
        "listen": { "endpoints": [] },
        "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
        "transport": { "shared_memory": { "enabled": false } },
    });
    if let Some((ca, cert)) = tls {
        let mut t = serde_json::json!({
            "root_ca_certificate": ca.display().to_string(),
            "verify_name_on_connect": false,
        });
        if let Some((cert, key)) = cert {
            t["connect_certificate"] = cert.display().to_string().into();
            t["connect_private_key"] = key.display().to_string().into();
            t["enable_mtls"] = true.into();
        }
        c["transport"]["link"] = serde_json::json!({ "tls": t });
    }
    let config = zenoh::Config::from_json5(&c.to_string()).expect("a test session's config");
    zenoh::open(config).wait().expect("a test session")
}

/// The CDR message of one sample, as a bridge sends it.
pub fn cdr<T: Message>(header: &Header, v: &T) -> Vec<u8> {
    let mut out = vec![0x00, 0x01, 0x00, 0x00];
    out.extend_from_slice(bytemuck::bytes_of(header));
    out.extend_from_slice(bytemuck::bytes_of(v));
    out
}

/// The Zenoh encoding of a rop sample of `type_name`.
pub fn encoding(type_name: &str) -> zenoh::bytes::Encoding {
    zenoh::bytes::Encoding::APPLICATION_CDR.with_schema(type_name)
}

/// Waits (at most 60 s) until a publisher has a subscriber somewhere; false if it never
/// does within `limit`.
pub fn wait_matched(p: &zenoh::pubsub::Publisher<'_>, limit: Duration) -> bool {
    let clock = rop_bus::clock::Monotonic::start();
    while clock.elapsed() < limit {
        if p.matching_status().wait().is_ok_and(|m| m.matching()) {
            return true;
        }
        rop_bus::clock::sleep(Duration::from_millis(20));
    }
    false
}
