//! The Zenoh configuration of a bridge.
//!
//! Zenoh's defaults are made for demos: peer mode scouts for peers by UDP multicast and
//! gossip, listens on every interface, and connects to whatever it finds. A trainer must reach
//! exactly the hosts it was given, so every bridge here:
//!
//! - runs in peer mode with multicast **and** gossip scouting off: it connects only to the
//!   endpoints given (`--join`) and listens only where asked (`--listen`; a joining bridge
//!   listens nowhere);
//! - has no admin space and no Zenoh shared memory (which would put files of its own into
//!   `/dev/shm`), and accepts only the link protocols of its endpoints;
//! - works in the Zenoh **namespace** `proxima/<run>/p<PROTOCOL_VERSION>` ([`namespace`]):
//!   every key the tunnel uses lies under it, so a bridge of another run or protocol version
//!   can connect to the same port and still not exchange a single sample with this one;
//! - notices a vanished host within the link lease ([`LEASE_MS`]) and drops a sample only
//!   after the link has been congested for [`WAIT_BEFORE_DROP_US`] (Zenoh's default is 1 ms,
//!   which loses rollouts in bursts on a slow link);
//! - refuses messages over [`MAX_MESSAGE_BYTES`].

use crate::options::{Role, TlsFiles};
use proxima_protocol::PROTOCOL_VERSION;

/// Link lease (ms): a host whose link stays silent this long is gone (Zenoh's default: 10 s).
pub const LEASE_MS: u64 = 4_000;
/// Longest wait for room in a congested link's queue before a sample is dropped (µs).
pub const WAIT_BEFORE_DROP_US: u64 = 200_000;
/// Largest Zenoh message accepted (bytes): far above any rollout or weights sample.
pub const MAX_MESSAGE_BYTES: u64 = 64 << 20;

/// The Zenoh namespace of a run: `proxima/<run>/p<PROTOCOL_VERSION>`. Run names are
/// `[A-Za-z0-9_-]`, which are valid key-expression characters.
pub fn namespace(run: &str) -> String {
    format!("proxima/{run}/p{PROTOCOL_VERSION}")
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items
        .iter()
        .map(|s| serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into()))
        .collect();
    format!("[{}]", quoted.join(", "))
}

fn json_path(p: &std::path::Path) -> String {
    serde_json::to_string(&p.display().to_string()).unwrap_or_else(|_| "\"\"".into())
}

/// Checks endpoints: `tcp/HOST:PORT` or `tls/HOST:PORT` (what a trainer needs; Zenoh knows
/// more), all of one protocol.
pub fn check_endpoints(endpoints: &[String]) -> Result<(), String> {
    if endpoints.is_empty() {
        return Err("no endpoint given (for example tcp/127.0.0.1:7447)".into());
    }
    let mut protocol = None;
    for e in endpoints {
        let Some((proto, addr)) = e.split_once('/') else {
            return Err(format!(
                "endpoint {e:?} has no protocol: write tcp/HOST:PORT or tls/HOST:PORT"
            ));
        };
        if proto != "tcp" && proto != "tls" {
            return Err(format!(
                "endpoint {e:?}: protocol {proto:?} is not supported here (tcp or tls)"
            ));
        }
        if !addr.contains(':') {
            return Err(format!("endpoint {e:?} has no port (HOST:PORT)"));
        }
        if protocol.is_some_and(|p| p != proto) {
            return Err("all endpoints must use the same protocol".into());
        }
        protocol = Some(proto);
    }
    Ok(())
}

fn tls_section(role: &Role, tls: &TlsFiles) -> Result<String, String> {
    let mut fields: Vec<String> = Vec::new();
    let listening = matches!(role, Role::Listen { .. });
    let need = |what: &str, p: &Option<std::path::PathBuf>| -> Result<String, String> {
        match p {
            Some(p) if p.is_file() => Ok(json_path(p)),
            Some(p) => Err(format!("TLS {what} {} is not a readable file", p.display())),
            None => Err(format!("tls/ endpoints need the {what} file here")),
        }
    };
    if listening {
        fields.push(format!(
            "listen_certificate: {}",
            need("certificate (--tls-cert)", &tls.certificate)?
        ));
        fields.push(format!(
            "listen_private_key: {}",
            need("private key (--tls-key)", &tls.private_key)?
        ));
        if tls.mutual {
            fields.push(format!(
                "root_ca_certificate: {}",
                need("root CA (--tls-ca)", &tls.root_ca)?
            ));
        }
    } else {
        fields.push(format!(
            "root_ca_certificate: {}",
            need("root CA (--tls-ca)", &tls.root_ca)?
        ));
        if tls.mutual {
            fields.push(format!(
                "connect_certificate: {}",
                need("certificate (--tls-cert)", &tls.certificate)?
            ));
            fields.push(format!(
                "connect_private_key: {}",
                need("private key (--tls-key)", &tls.private_key)?
            ));
        }
    }
    fields.push(format!("enable_mtls: {}", tls.mutual));
    Ok(format!("tls: {{ {} }},", fields.join(", ")))
}

/// The Zenoh configuration of a bridge with `role`: in the run's [`namespace`] when
/// `namespace` is given (the tunnel's session), without it for the joining side's check of
/// the learner's host ([`crate::preflight`]), which must see other runs to name them.
/// `connect_only` (the check) never listens.
pub fn zenoh_config(
    role: &Role,
    tls: &TlsFiles,
    namespace: Option<&str>,
    connect_only: bool,
) -> Result<zenoh::Config, String> {
    let endpoints = role.endpoints().to_vec();
    check_endpoints(&endpoints)?;
    let uses_tls = endpoints.iter().any(|e| e.starts_with("tls/"));
    let (connect, listen) = match role {
        Role::Listen { .. } if !connect_only => (Vec::new(), endpoints.clone()),
        Role::Listen { .. } => (endpoints.clone(), Vec::new()),
        Role::Join { .. } => (endpoints.clone(), Vec::new()),
    };
    let protocol = if uses_tls { "tls" } else { "tcp" };
    let tls_part = if uses_tls {
        tls_section(role, tls)?
    } else {
        String::new()
    };
    let ns = match namespace {
        Some(ns) => format!(
            "namespace: {},",
            serde_json::to_string(ns).unwrap_or_default()
        ),
        None => String::new(),
    };
    let text = format!(
        r#"{{
  mode: "peer",
  {ns}
  connect: {{
    endpoints: {connect},
    exit_on_failure: false,
    retry: {{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }},
  }},
  listen: {{ endpoints: {listen}, exit_on_failure: true }},
  scouting: {{
    multicast: {{ enabled: false }},
    gossip: {{ enabled: false }},
  }},
  adminspace: {{ enabled: false }},
  qos: {{
    publication: [
      {{ key_exprs: ["iox2/publish_subscribe/**"], config: {{ congestion_control: "block" }} }},
    ],
  }},
  transport: {{
    shared_memory: {{ enabled: false }},
    link: {{
      protocols: ["{protocol}"],
      tx: {{
        lease: {LEASE_MS},
        keep_alive: 4,
        queue: {{
          congestion_control: {{
            drop: {{ wait_before_drop: {WAIT_BEFORE_DROP_US}, max_wait_before_drop_fragments: {frag} }},
          }},
        }},
      }},
      rx: {{ max_message_size: {MAX_MESSAGE_BYTES} }},
      {tls_part}
    }},
  }},
}}"#,
        connect = json_list(&connect),
        listen = json_list(&listen),
        frag = WAIT_BEFORE_DROP_US * 5,
    );
    zenoh::Config::from_json5(&text).map_err(|e| format!("Zenoh configuration: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked() {
        assert!(check_endpoints(&["tcp/127.0.0.1:7447".into()]).is_ok());
        assert!(check_endpoints(&["tls/host:1".into()]).is_ok());
        assert!(check_endpoints(&[]).is_err());
        assert!(check_endpoints(&["127.0.0.1:7447".into()]).is_err());
        assert!(check_endpoints(&["udp/127.0.0.1:7447".into()]).is_err());
        assert!(check_endpoints(&["tcp/127.0.0.1".into()]).is_err());
        assert!(check_endpoints(&["tcp/a:1".into(), "tls/b:2".into()]).is_err());
    }

    #[test]
    fn configs_parse() {
        let listen = Role::Listen {
            endpoints: vec!["tcp/127.0.0.1:7447".into()],
            local_actors: 1,
            remote_actors: 2,
        };
        let join = Role::Join {
            endpoints: vec!["tcp/127.0.0.1:7447".into()],
            num_actors: 2,
            actor_id_base: None,
        };
        let ns = namespace("r1");
        for role in [&listen, &join] {
            zenoh_config(role, &TlsFiles::default(), Some(&ns), false).unwrap();
            zenoh_config(role, &TlsFiles::default(), None, true).unwrap();
        }
        let tls_join = Role::Join {
            endpoints: vec!["tls/127.0.0.1:7447".into()],
            num_actors: 2,
            actor_id_base: None,
        };
        let err = zenoh_config(&tls_join, &TlsFiles::default(), Some(&ns), false).unwrap_err();
        assert!(err.contains("root CA"), "{err}");
        assert_eq!(namespace("r1"), format!("proxima/r1/p{PROTOCOL_VERSION}"));
    }
}
