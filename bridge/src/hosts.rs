//! The hosts of a run, as the bridges tell each other about them.
//!
//! - **Liveliness tokens** (Zenoh's own presence mechanism, in the run's namespace): the
//!   learner's bridge holds `bridge/learner/<host>/<zid>`, each joined bridge
//!   `bridge/remote/<host>/<base>/<count>/<zid>`. A token vanishes when its bridge ends or its
//!   link lease runs out ([`crate::zenoh_config::LEASE_MS`]), so every bridge knows who is there.
//! - **Actor ids**: the learner's bridge owns the [`HostTable`]: ids `0..local_actors` are its
//!   own host's, the rest up to the learner's `--actors` are handed out to joining hosts by the
//!   query `bridge/ids` (the same range again when a host's bridge rejoins), so ids never
//!   collide across hosts, and a rollout from the network must carry an id of a joined host.
//! - **The run check** ([`preflight`]): before a joining bridge starts its tunnel, a plain Zenoh
//!   session (no namespace) looks for the learner's token of *any* run and protocol version at
//!   the given endpoints, so that a wrong run name or a stale build is refused with a message
//!   that names both sides. The refused side leaves a short-lived token in the learner's
//!   namespace so that the learner's bridge says so too.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use zenoh::handlers::FifoChannelHandler;
use zenoh::sample::{Sample, SampleKind};
use zenoh::Wait;

use crate::options::{BridgeOptions, Role};
use crate::zenoh_config::zenoh_config;
use proxima_protocol::PROTOCOL_VERSION;

/// The actor ids of one joined host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostEntry {
    /// Its name.
    pub host: String,
    /// First actor id.
    pub base: u32,
    /// Number of actors.
    pub count: u32,
    /// Zenoh id of its bridge.
    pub zid: String,
    /// Whose bridge it is: stays the same when `launch --join` restarts its bridge.
    pub instance: String,
    /// Whether its bridge's token is there now.
    pub present: bool,
}

/// Answer "try again": the host's name is held by a bridge that may be this host's own
/// previous one, whose token has not expired yet.
pub const BUSY: &str = "busy: ";

/// Who holds which actor ids (kept by the learner's bridge; empty elsewhere).
#[derive(Debug, Clone, Default)]
pub struct HostTable {
    /// The learner's host.
    pub learner_host: String,
    /// Actors of the learner's host: ids `0..local_actors`.
    pub local_actors: u32,
    /// The learner's `--actors` (all hosts together).
    pub total_actors: u32,
    /// The joined hosts, in the order they first joined.
    pub remote: Vec<HostEntry>,
}

impl HostTable {
    /// The table of a learner's host with `local_actors` of its own and room for
    /// `remote_actors` more.
    pub fn learner(host: &str, local_actors: u32, remote_actors: u32) -> Self {
        HostTable {
            learner_host: host.to_string(),
            local_actors,
            total_actors: local_actors + remote_actors,
            remote: Vec::new(),
        }
    }

    /// Whether `actor_id` belongs to a joined host.
    pub fn is_remote_id(&self, actor_id: u32) -> bool {
        self.remote
            .iter()
            .any(|h| actor_id >= h.base && actor_id < h.base + h.count)
    }

    /// The host of `actor_id` (the learner's host for its own ids).
    pub fn host_of(&self, actor_id: u32) -> Option<&str> {
        if actor_id < self.local_actors {
            return Some(&self.learner_host);
        }
        self.remote
            .iter()
            .find(|h| actor_id >= h.base && actor_id < h.base + h.count)
            .map(|h| h.host.as_str())
    }

    fn overlaps(&self, base: u32, count: u32, except: &str) -> Option<&HostEntry> {
        self.remote
            .iter()
            .filter(|h| h.host != except)
            .find(|h| base < h.base + h.count && h.base < base + count)
    }

    fn describe_taken(&self) -> String {
        let mut parts = vec![format!(
            "ids 0..{} on the learner's host '{}'",
            self.local_actors, self.learner_host
        )];
        for h in &self.remote {
            parts.push(format!(
                "ids {}..{} on host '{}'",
                h.base,
                h.base + h.count,
                h.host
            ));
        }
        parts.join(", ")
    }

    /// Hands `count` actor ids to `host` (its bridge's Zenoh id `zid`, started by `instance`):
    /// the ids it held before when it rejoins with the same count, `want..want + count` when
    /// asked for, else the lowest free ones. Returns the first id, or why not ([`BUSY`] first:
    /// try again once the old bridge's token is gone).
    pub fn assign(
        &mut self,
        host: &str,
        count: u32,
        want: Option<u32>,
        zid: &str,
        instance: &str,
    ) -> Result<u32, String> {
        if count == 0 {
            return Err("a joining host needs at least one actor".into());
        }
        let total = self.total_actors;
        if let Some(i) = self.remote.iter().position(|h| h.host == host) {
            let h = &self.remote[i];
            if h.present && h.zid != zid && h.instance != instance {
                return Err(format!(
                    "{BUSY}host name '{host}' is already in the run (ids {}..{}); if that is another machine, give this one another name with --host",
                    h.base,
                    h.base + h.count
                ));
            }
            if h.count == count && want.is_none_or(|w| w == h.base) {
                let base = h.base;
                self.remote[i].zid = zid.to_string();
                self.remote[i].instance = instance.to_string();
                self.remote[i].present = true;
                return Ok(base);
            }
            self.remote.remove(i);
        }
        let fits =
            |b: u32| b >= self.local_actors && b.checked_add(count).is_some_and(|e| e <= total);
        let base = match want {
            Some(b) => {
                if !fits(b) {
                    return Err(format!(
                        "actor ids {b}..{} are outside the learner's range {}..{total} for other hosts (the learner was started for {total} actors, {} on its own host)",
                        b.saturating_add(count),
                        self.local_actors,
                        self.local_actors
                    ));
                }
                if let Some(o) = self.overlaps(b, count, host) {
                    return Err(format!(
                        "actor ids {b}..{} overlap host '{}' (ids {}..{})",
                        b + count,
                        o.host,
                        o.base,
                        o.base + o.count
                    ));
                }
                b
            }
            None => {
                let free = (self.local_actors..=total.saturating_sub(count))
                    .find(|&b| fits(b) && self.overlaps(b, count, host).is_none());
                match free {
                    Some(b) => b,
                    None => {
                        return Err(format!(
                            "no room for {count} more actors: the learner expects {total} actors in all and {} are taken; start the learner's host with a larger --remote-actors",
                            self.describe_taken()
                        ))
                    }
                }
            }
        };
        self.remote.push(HostEntry {
            host: host.to_string(),
            base,
            count,
            zid: zid.to_string(),
            instance: instance.to_string(),
            present: true,
        });
        Ok(base)
    }

    /// Takes a joined host's token into the table (after the learner's bridge restarted).
    pub fn restore(&mut self, host: &str, base: u32, count: u32, zid: &str) {
        if let Some(h) = self.remote.iter_mut().find(|h| h.host == host) {
            if h.zid == zid || !h.present {
                h.present = true;
                h.zid = zid.to_string();
            }
            return;
        }
        if self.overlaps(base, count, host).is_none() {
            self.remote.push(HostEntry {
                host: host.to_string(),
                base,
                count,
                zid: zid.to_string(),
                instance: String::new(),
                present: true,
            });
        }
    }

    /// Marks a host's bridge gone (its ids stay reserved for its return).
    pub fn mark_left(&mut self, host: &str, zid: &str) {
        if let Some(h) = self
            .remote
            .iter_mut()
            .find(|h| h.host == host && h.zid == zid)
        {
            h.present = false;
        }
    }

    /// Hosts whose bridge is there now.
    pub fn present(&self) -> impl Iterator<Item = &HostEntry> {
        self.remote.iter().filter(|h| h.present)
    }
}

/// What a liveliness token says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Token {
    /// The learner's bridge on `host`.
    Learner {
        /// Host name.
        host: String,
        /// Zenoh id of the bridge.
        zid: String,
    },
    /// A joined host's bridge.
    Remote {
        /// Host name.
        host: String,
        /// First actor id.
        base: u32,
        /// Number of actors.
        count: u32,
        /// Zenoh id of the bridge.
        zid: String,
    },
    /// A host that was refused (another run or protocol version), for the learner's log.
    Refused {
        /// Host name.
        host: String,
        /// The run it was started for.
        run: String,
        /// Its protocol version.
        protocol: String,
    },
}

impl Token {
    /// The token's key inside the run's namespace.
    pub fn key(&self) -> String {
        match self {
            Token::Learner { host, zid } => format!("bridge/learner/{host}/{zid}"),
            Token::Remote {
                host,
                base,
                count,
                zid,
            } => format!("bridge/remote/{host}/{base}/{count}/{zid}"),
            Token::Refused {
                host,
                run,
                protocol,
            } => format!("bridge/refused/{host}/{run}/{protocol}"),
        }
    }

    /// Parses a key made by [`Token::key`] (namespace already stripped).
    pub fn parse(key: &str) -> Option<Token> {
        let parts: Vec<&str> = key.split('/').collect();
        match parts.as_slice() {
            ["bridge", "learner", host, zid] => Some(Token::Learner {
                host: host.to_string(),
                zid: zid.to_string(),
            }),
            ["bridge", "remote", host, base, count, zid] => Some(Token::Remote {
                host: host.to_string(),
                base: base.parse().ok()?,
                count: count.parse().ok()?,
                zid: zid.to_string(),
            }),
            ["bridge", "refused", host, run, protocol] => Some(Token::Refused {
                host: host.to_string(),
                run: run.to_string(),
                protocol: protocol.to_string(),
            }),
            _ => None,
        }
    }
}

/// A token appeared (`true`) or vanished.
pub type TokenEvent = (Token, bool);

/// The liveliness side of a bridge: its own token and a subscriber to everybody's.
pub struct Presence {
    _token: zenoh::liveliness::LivelinessToken,
    subscriber: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
}

impl Presence {
    /// Declares `own` and subscribes to every bridge token of the run (with the ones already
    /// there).
    pub fn start(session: &zenoh::Session, own: &Token) -> Result<Self, String> {
        let token = session
            .liveliness()
            .declare_token(own.key())
            .wait()
            .map_err(|e| format!("cannot declare the bridge's liveliness token: {e}"))?;
        let subscriber = session
            .liveliness()
            .declare_subscriber("bridge/**")
            .history(true)
            .wait()
            .map_err(|e| format!("cannot subscribe to the run's bridges: {e}"))?;
        Ok(Presence {
            _token: token,
            subscriber,
        })
    }

    /// Token events since the last call.
    pub fn events(&self) -> Vec<TokenEvent> {
        let mut out = Vec::new();
        while let Ok(Some(sample)) = self.subscriber.try_recv() {
            if let Some(t) = Token::parse(sample.key_expr().as_str()) {
                out.push((t, sample.kind() == SampleKind::Put));
            }
        }
        out
    }
}

/// The key of the learner's actor-id query.
pub const IDS_KEY: &str = "bridge/ids";

/// A joining host's request for actor ids, as text:
/// `host=H count=N base=B|auto zid=Z instance=I`.
pub fn ids_request(host: &str, count: u32, base: Option<u32>, zid: &str, instance: &str) -> String {
    let base = base.map(|b| b.to_string()).unwrap_or_else(|| "auto".into());
    format!("host={host} count={count} base={base} zid={zid} instance={instance}")
}

/// Answers one request made by [`ids_request`]: `ok <base> <total>` or `err <why>`.
pub fn answer_ids_request(table: &mut HostTable, request: &str) -> String {
    let mut fields: BTreeMap<&str, &str> = BTreeMap::new();
    for part in request.split_whitespace() {
        if let Some((k, v)) = part.split_once('=') {
            fields.insert(k, v);
        }
    }
    let (Some(host), Some(count), Some(zid)) = (
        fields.get("host"),
        fields.get("count").and_then(|c| c.parse::<u32>().ok()),
        fields.get("zid"),
    ) else {
        return format!("err malformed request {request:?}");
    };
    let want = fields.get("base").and_then(|b| b.parse::<u32>().ok());
    let instance = fields.get("instance").copied().unwrap_or(zid);
    if crate::options::validate_host(host).is_err() {
        return format!("err bad host name {host:?}");
    }
    match table.assign(host, count, want, zid, instance) {
        Ok(base) => format!("ok {base} {}", table.total_actors),
        Err(why) => format!("err {why}"),
    }
}

/// What the run check found at the learner's endpoints.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Preflight {
    /// The learner's bridge of this run and protocol version is there.
    Matched {
        /// Its host name.
        learner_host: String,
    },
    /// Something else is there; the message says what and what to do.
    Refused(String),
    /// Nothing answered in time.
    Unreachable(String),
}

/// Parses `proxima/<run>/p<version>/bridge/learner/<host>/<zid>`.
fn parse_full_learner_key(key: &str) -> Option<(String, String, String)> {
    let parts: Vec<&str> = key.split('/').collect();
    match parts.as_slice() {
        ["proxima", run, version, "bridge", "learner", host, _zid] => {
            Some((run.to_string(), version.to_string(), host.to_string()))
        }
        _ => None,
    }
}

/// The run check of a joining bridge (see the module docs), for at most `timeout`.
pub fn preflight(opts: &BridgeOptions, timeout: Duration) -> Result<Preflight, String> {
    let Role::Join { endpoints, .. } = &opts.role else {
        return Ok(Preflight::Matched {
            learner_host: opts.host.clone(),
        });
    };
    let cfg = zenoh_config(&opts.role, &opts.tls, None, true)?;
    let session = zenoh::open(cfg)
        .wait()
        .map_err(|e| format!("cannot open a Zenoh session: {e}"))?;
    let ours = format!("p{PROTOCOL_VERSION}");
    let started = Instant::now();
    let mut connected_since: Option<Instant> = None;
    let result = loop {
        let replies = session
            .liveliness()
            .get("proxima/*/*/bridge/learner/**")
            .timeout(Duration::from_millis(500))
            .wait()
            .map_err(|e| format!("cannot query the learner's host: {e}"))?;
        let mut found: Vec<(String, String, String)> = Vec::new();
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                if let Some(t) = parse_full_learner_key(sample.key_expr().as_str()) {
                    found.push(t);
                }
            }
        }
        if let Some((_, _, host)) = found.iter().find(|(r, v, _)| *r == opts.run && *v == ours) {
            break Preflight::Matched {
                learner_host: host.clone(),
            };
        }
        if let Some((run, version, host)) = found.first() {
            let why = if *run != opts.run {
                format!(
                    "the learner's host '{host}' at {} serves run '{run}' ({version}), and this host was started for run '{}' ({ours}): refused. Start it with --run {run}",
                    endpoints.join(", "),
                    opts.run
                )
            } else {
                format!(
                    "the learner's host '{host}' at {} speaks protocol {} and this host protocol {}: refused. Run binaries of the same build on every host",
                    endpoints.join(", "),
                    version.trim_start_matches('p'),
                    PROTOCOL_VERSION
                )
            };
            // Leave word in the learner's namespace, so that its bridge logs the refusal.
            let note = Token::Refused {
                host: opts.host.clone(),
                run: opts.run.clone(),
                protocol: ours.clone(),
            };
            let key = format!("proxima/{run}/{version}/{}", note.key());
            if let Ok(token) = session.liveliness().declare_token(key).wait() {
                std::thread::sleep(Duration::from_millis(300));
                drop(token);
            }
            break Preflight::Refused(why);
        }
        let peers = session.info().peers_zid().wait().count();
        if peers > 0 {
            let since = *connected_since.get_or_insert_with(Instant::now);
            if since.elapsed() > Duration::from_secs(10) {
                break Preflight::Refused(format!(
                    "the peer at {} is connected but holds no proxima bridge token: it is not the learner's host of a proxima run (or an older build): refused",
                    endpoints.join(", ")
                ));
            }
        }
        if started.elapsed() > timeout {
            let tls = if endpoints.iter().any(|e| e.starts_with("tls/")) {
                " (over TLS: is the learner's host there, and do the certificates fit? with --mtls it admits only certificates signed by its --tls-ca)"
            } else {
                ""
            };
            break Preflight::Unreachable(format!(
                "no learner's host answered at {} within {timeout:?}{tls}",
                endpoints.join(", ")
            ));
        }
        if crate::run::stop_requested() {
            break Preflight::Unreachable("interrupted".into());
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let _ = session.close().wait();
    Ok(result)
}

/// What [`request_ids`] got.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IdsAnswer {
    /// The first actor id and the learner's total.
    Granted(u32, u32),
    /// Nobody answered, or "try again" (with why).
    NotYet(Option<String>),
}

/// Asks the learner's bridge for actor ids over the run's session (`instance`: who started
/// this bridge, see [`HostTable::assign`]); `Err(why)` when refused.
pub fn request_ids(
    session: &zenoh::Session,
    host: &str,
    count: u32,
    base: Option<u32>,
    instance: &str,
) -> Result<IdsAnswer, String> {
    let zid = session.zid().to_string();
    let replies = session
        .get(IDS_KEY)
        .payload(ids_request(host, count, base, &zid, instance))
        .timeout(Duration::from_millis(1000))
        .wait()
        .map_err(|e| format!("cannot ask the learner's host for actor ids: {e}"))?;
    while let Ok(reply) = replies.recv() {
        let Ok(sample) = reply.result() else {
            continue;
        };
        let text = sample
            .payload()
            .try_to_string()
            .map(|s| s.into_owned())
            .unwrap_or_default();
        let mut words = text.splitn(3, ' ');
        match words.next() {
            Some("ok") => {
                let base = words.next().and_then(|w| w.parse().ok());
                let total = words.next().and_then(|w| w.trim().parse().ok());
                if let (Some(b), Some(t)) = (base, total) {
                    return Ok(IdsAnswer::Granted(b, t));
                }
                return Err(format!("malformed answer {text:?} from the learner's host"));
            }
            Some("err") => {
                let why = text.trim_start_matches("err ");
                if let Some(busy) = why.strip_prefix(BUSY) {
                    return Ok(IdsAnswer::NotYet(Some(busy.to_string())));
                }
                return Err(why.to_string());
            }
            _ => return Err(format!("malformed answer {text:?} from the learner's host")),
        }
    }
    Ok(IdsAnswer::NotYet(None))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_handed_out_without_overlap() {
        let mut t = HostTable::learner("gpu", 1, 6);
        assert_eq!(t.assign("a", 2, None, "z1", "i1"), Ok(1));
        assert_eq!(t.assign("b", 3, None, "z2", "i2"), Ok(3));
        // a rejoin (its bridge restarted by the same launch) gets the same ids at once
        assert_eq!(t.assign("a", 2, None, "z3", "i1"), Ok(1));
        // another launch with the same host name, while the first one's bridge is there
        t.restore("a", 1, 2, "z3");
        let err = t.assign("a", 2, None, "z9", "i9").unwrap_err();
        assert!(
            err.starts_with(BUSY) && err.contains("another name"),
            "{err}"
        );
        // ... gets the ids once that bridge has left
        t.mark_left("a", "z3");
        assert_eq!(t.assign("a", 2, None, "z9", "i9"), Ok(1));
        let err = t.assign("c", 2, None, "z4", "i4").unwrap_err();
        assert!(err.contains("no room"), "{err}");
        assert_eq!(t.assign("c", 1, None, "z4", "i4"), Ok(6));
        assert!(t.assign("d", 1, Some(0), "z5", "i5").is_err());
        assert!(t.is_remote_id(1) && t.is_remote_id(6) && !t.is_remote_id(0));
        assert_eq!(t.host_of(0), Some("gpu"));
        assert_eq!(t.host_of(4), Some("b"));
        t.mark_left("b", "z2");
        assert_eq!(t.present().count(), 2);
    }

    #[test]
    fn requests_and_tokens_round_trip() {
        let mut t = HostTable::learner("gpu", 1, 4);
        let r = ids_request("robot", 4, None, "abc", "i");
        assert_eq!(answer_ids_request(&mut t, &r), "ok 1 5");
        assert!(answer_ids_request(&mut t, "nonsense").starts_with("err"));
        for tok in [
            Token::Learner {
                host: "gpu".into(),
                zid: "z".into(),
            },
            Token::Remote {
                host: "robot".into(),
                base: 1,
                count: 4,
                zid: "y".into(),
            },
            Token::Refused {
                host: "h".into(),
                run: "r".into(),
                protocol: "p3".into(),
            },
        ] {
            assert_eq!(Token::parse(&tok.key()), Some(tok.clone()));
        }
        assert_eq!(
            parse_full_learner_key("proxima/r1/p3/bridge/learner/gpu/abc"),
            Some(("r1".into(), "p3".into(), "gpu".into()))
        );
    }
}
