//! What one bridge is asked to do.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

/// The bridge's part in the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Role {
    /// On the learner's host: listen on `endpoints` (Zenoh locators such as
    /// `tcp/0.0.0.0:7447`) for the other hosts of the run.
    Listen {
        /// Where to listen (at least one).
        endpoints: Vec<String>,
        /// Actors started on this host: ids `0..local_actors`.
        local_actors: u32,
        /// Actors expected from other hosts: ids `local_actors..local_actors + remote_actors`,
        /// handed out to the joining hosts in the order they ask.
        remote_actors: u32,
    },
    /// On another host: connect to the learner's host at `endpoints`.
    Join {
        /// Where the learner's host listens (at least one).
        endpoints: Vec<String>,
        /// Actors this host will start.
        num_actors: u32,
        /// First actor id of this host; `None`: the learner's host picks the next free ids.
        actor_id_base: Option<u32>,
    },
}

impl Role {
    /// The Zenoh endpoints of this role.
    pub fn endpoints(&self) -> &[String] {
        match self {
            Role::Listen { endpoints, .. } | Role::Join { endpoints, .. } => endpoints,
        }
    }
}

/// TLS between the hosts (endpoints `tls/HOST:PORT`). PEM files.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TlsFiles {
    /// The certificate authority that signed the other side's certificate. The joining side
    /// needs it to check the learner's host; the learner's host needs it with `mutual`.
    pub root_ca: Option<PathBuf>,
    /// This side's certificate (the learner's host always; a joining host with `mutual`).
    pub certificate: Option<PathBuf>,
    /// This side's private key (with `certificate`).
    pub private_key: Option<PathBuf>,
    /// Mutual TLS: the learner's host accepts only hosts with a certificate signed by
    /// `root_ca`.
    pub mutual: bool,
}

/// How the bridge's loop paces itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Sleep until something arrives: an iceoryx2 event of the run (an actor's rollout_ready
    /// on a joining host, the learner's weights_ready on the learner's host) or a sample from
    /// Zenoh; at the latest after `fallback`. The default.
    Events {
        /// The longest sleep (so services without an event are carried too).
        fallback: Duration,
    },
    /// Propagate every `interval`, as the stock tunnel CLI does (`--poll`).
    Poll(Duration),
}

impl Default for Pacing {
    fn default() -> Self {
        Pacing::Events {
            fallback: Duration::from_millis(20),
        }
    }
}

/// Everything one bridge process needs.
#[derive(Debug, Clone)]
pub struct BridgeOptions {
    /// The run (same on every host).
    pub run: String,
    /// This host's iceoryx2 domain of the run (`PROXIMA_DOMAIN`); `None`: the default one.
    pub domain: Option<String>,
    /// Listen (learner's host) or join.
    pub role: Role,
    /// This host's name in logs, the actor-id table and the stats (`[A-Za-z0-9_.-]`, at most
    /// 64 characters).
    pub host: String,
    /// TLS files, for `tls/` endpoints.
    pub tls: TlsFiles,
    /// How the loop paces itself.
    pub pacing: Pacing,
    /// How often the newest run spec, weights and control message are resent to the other
    /// hosts (learner's host), also right after a host joins.
    pub resend_every: Duration,
    /// A joining bridge gives up (exit code 4) after this long without the learner's host.
    pub learner_timeout: Duration,
    /// On SIGINT/SIGTERM the learner's bridge goes on carrying (the learner's stop message
    /// above all) until every other host has left, at most this long.
    pub linger: Duration,
    /// Print a line of rollouts per host this often (`None`: never).
    pub report_every: Option<Duration>,
    /// Write the per-host counts (JSON) here when the bridge ends (learner's host).
    pub stats_file: Option<PathBuf>,
    /// Who started this bridge (`launch --join` passes one per launch, so that a bridge it
    /// restarts gets its host's actor ids back at once); default: this process.
    pub instance: String,
    /// Print only errors and the ready line.
    pub quiet: bool,
    /// Set to stop this bridge (besides SIGINT/SIGTERM): for bridges run on a thread.
    pub stop: Arc<AtomicBool>,
}

impl BridgeOptions {
    /// Options with the defaults for everything but the run and the role.
    pub fn new(run: &str, role: Role) -> Self {
        BridgeOptions {
            run: run.to_string(),
            domain: proxima_protocol::domain_from_env(),
            role,
            host: default_host_name(),
            tls: TlsFiles::default(),
            pacing: Pacing::default(),
            resend_every: Duration::from_millis(500),
            learner_timeout: Duration::from_secs(60),
            linger: Duration::from_secs(3),
            report_every: None,
            stats_file: None,
            instance: format!("{}-{}", std::process::id(), proxima_protocol::unix_ms_now()),
            quiet: false,
            stop: Arc::new(AtomicBool::new(false)),
        }
    }

    /// Whether this bridge serves the learner's host.
    pub fn is_listener(&self) -> bool {
        matches!(self.role, Role::Listen { .. })
    }
}

/// The machine's host name, reduced to `[A-Za-z0-9_.-]` (other characters become `_`), plus
/// `+<domain>` when `PROXIMA_DOMAIN` is set, so two domains of one machine have two names.
pub fn default_host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into buf.
    let raw = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    let name = if raw == 0 {
        let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
        String::from_utf8_lossy(&buf[..end]).into_owned()
    } else {
        "host".to_string()
    };
    let mut name = sanitize_host(&name);
    if let Some(d) = proxima_protocol::domain_from_env() {
        name = sanitize_host(&format!("{name}-{d}"));
    }
    name
}

/// `[A-Za-z0-9_.-]` only (others become `_`), 1 to 64 characters.
pub fn sanitize_host(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-') {
                c
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    if s.is_empty() {
        "host".into()
    } else {
        s
    }
}

/// Checks a host name given on the command line.
pub fn validate_host(name: &str) -> Result<(), String> {
    if name.is_empty() || name.chars().count() > 64 {
        return Err(format!(
            "host name {name:?} must be 1 to 64 characters of [A-Za-z0-9_.-]"
        ));
    }
    if sanitize_host(name) != name {
        return Err(format!(
            "host name {name:?} may contain only [A-Za-z0-9_.-]"
        ));
    }
    Ok(())
}
