//! [`run_bridge`]: one bridge from start to end.
//!
//! 1. A joining bridge checks the learner's host first ([`crate::preflight`]): another run or
//!    protocol version there is refused before anything of this host is touched.
//! 2. The bridge opens a node in this host's domain of the run, creates its discovery service
//!    ([`LocalDiscovery`]) and the tunnel, whose Zenoh session ([`crate::zenoh_config`]) works
//!    in the run's namespace.
//! 3. A joining bridge asks the learner's bridge for its actor ids and prints
//!    [`crate::READY_LINE`]; every bridge declares its liveliness token.
//! 4. The loop: discovery (every 100 ms for 3 s after the start or a host's arrival, then every
//!    500 ms), `propagate()` whenever something arrived ([`Wake`]), the keeper's resends, the
//!    hosts' comings and goings, the report.
//! 5. On SIGINT/SIGTERM, or once the learner has sent its stop, the learner's bridge lingers
//!    until every other host has left (at most `linger`), so that the stop reaches them.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::prelude::{ipc, BackpressureStrategy, NodeBuilder, NodeName, SignalHandlingMode};
use iceoryx2_services_tunnel::{Config as TunnelConfig, Tunnel};
use zenoh::Wait;

use crate::backend::{refusal, BackendConfig, RunBackend, Shared, Side};
use crate::hosts::{
    answer_ids_request, preflight, request_ids, HostTable, IdsAnswer, Preflight, Presence, Token,
    IDS_KEY,
};
use crate::keeper::Keeper;
use crate::local::{LocalDiscovery, DISCOVERY_SERVICE};
use crate::options::{validate_host, BridgeOptions, Role};
use crate::stats::{host_rows, report_line, write_stats};
use crate::wake::Wake;
use crate::zenoh_config::{check_endpoints, namespace, zenoh_config};
use proxima_protocol::PROTOCOL_VERSION;

/// How a bridge ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BridgeExit {
    /// Stopped by a signal, or its run ended.
    Stopped,
    /// The peer belongs to another run or protocol version, or refused this host's actors.
    Refused(String),
    /// A joining bridge lost (or never found) the learner's host for longer than its deadline.
    LearnerLost(String),
}

/// Whether SIGINT/SIGTERM arrived ([`proxima_protocol::shutdown`]).
pub fn stop_requested() -> bool {
    proxima_protocol::shutdown::requested()
}

/// Logs a recurring error at most once per 5 s per kind.
#[derive(Default)]
struct Throttle(HashMap<&'static str, Instant>);

impl Throttle {
    fn warn(&mut self, kind: &'static str, msg: impl FnOnce() -> String) {
        let now = Instant::now();
        let due = self
            .0
            .get(kind)
            .is_none_or(|t| now.duration_since(*t) > Duration::from_secs(5));
        if due {
            self.0.insert(kind, now);
            eprintln!("bridge: {}", msg());
        }
    }
}

fn check(opts: &BridgeOptions) -> Result<()> {
    proxima_protocol::iceoryx_config_in(&opts.run, opts.domain.as_deref())?;
    validate_host(&opts.host).map_err(|e| anyhow!(e))?;
    check_endpoints(opts.role.endpoints()).map_err(|e| anyhow!(e))?;
    match opts.role {
        Role::Listen {
            local_actors,
            remote_actors,
            ..
        } => {
            if remote_actors == 0 {
                bail!("the learner's host needs --remote-actors N (N > 0): the actors the other hosts will bring");
            }
            if local_actors + remote_actors > proxima_protocol::MAX_ACTORS {
                bail!(
                    "{local_actors} local + {remote_actors} remote actors exceed the most a run may have ({})",
                    proxima_protocol::MAX_ACTORS
                );
            }
        }
        Role::Join { num_actors, .. } => {
            if num_actors == 0 || num_actors > proxima_protocol::MAX_ACTORS {
                bail!(
                    "a joining host needs 1 to {} actors, not {num_actors}",
                    proxima_protocol::MAX_ACTORS
                );
            }
        }
    }
    Ok(())
}

fn say(opts: &BridgeOptions, msg: impl AsRef<str>) {
    if !opts.quiet {
        eprintln!("bridge: {}", msg.as_ref());
    }
}

fn lock(shared: &Shared) -> std::sync::MutexGuard<'_, HostTable> {
    shared.hosts.lock().unwrap_or_else(|p| p.into_inner())
}

/// Asks the learner's bridge for this host's actor ids until it answers (or refuses, or the
/// deadline passes).
fn obtain_ids(
    opts: &BridgeOptions,
    session: &zenoh::Session,
    num_actors: u32,
    want: Option<u32>,
) -> Result<std::result::Result<(u32, u32), BridgeExit>> {
    let started = Instant::now();
    let mut told = false;
    loop {
        match request_ids(session, &opts.host, num_actors, want, &opts.instance) {
            Ok(IdsAnswer::Granted(base, total)) => return Ok(Ok((base, total))),
            Ok(IdsAnswer::NotYet(why)) => {
                if let (Some(why), false) = (why, told) {
                    say(opts, format!("waiting for actor ids: {why}"));
                    told = true;
                }
            }
            Err(why) => {
                return Ok(Err(BridgeExit::Refused(format!(
                    "the learner's host refused this host's actors: {why}"
                ))))
            }
        }
        if stop_requested() || opts.stop.load(std::sync::atomic::Ordering::Relaxed) {
            return Ok(Err(BridgeExit::Stopped));
        }
        if started.elapsed() > opts.learner_timeout {
            return Ok(Err(BridgeExit::LearnerLost(format!(
                "the learner's host did not hand out actor ids within {:?}",
                opts.learner_timeout
            ))));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Runs one bridge until it is stopped, its run ends, or (joining) the learner's host is
/// lost. Does not remove the run's files: the binary does that as it exits
/// ([`proxima_protocol::leave_run`]).
pub fn run_bridge(opts: &BridgeOptions) -> Result<BridgeExit> {
    check(opts)?;
    let side = if opts.is_listener() {
        Side::Learner
    } else {
        Side::Remote
    };
    if let Role::Join { .. } = opts.role {
        match preflight(opts, opts.learner_timeout).map_err(|e| anyhow!(e))? {
            Preflight::Matched { learner_host } => say(
                opts,
                format!(
                    "the learner's host '{learner_host}' serves run '{}' (protocol {PROTOCOL_VERSION})",
                    opts.run
                ),
            ),
            Preflight::Refused(why) => return Ok(BridgeExit::Refused(why)),
            Preflight::Unreachable(_) if stop_requested() => return Ok(BridgeExit::Stopped),
            Preflight::Unreachable(why) => return Ok(BridgeExit::LearnerLost(why)),
        }
    }

    // The run's domain on this host.
    proxima_protocol::run::init_iceoryx_logging();
    let cfg = proxima_protocol::iceoryx_config_in(&opts.run, opts.domain.as_deref())?;
    let node_name = NodeName::new("bridge").map_err(|e| anyhow!("{e:?}"))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot open the bridge's node in run '{}': {e:?}", opts.run))?;
    {
        use std::os::unix::fs::PermissionsExt;
        let root = proxima_protocol::run_root_in(&opts.run, opts.domain.as_deref());
        let _ = std::fs::set_permissions(root, std::fs::Permissions::from_mode(0o700));
    }
    let mut local = LocalDiscovery::new(&node, &cfg).map_err(|e| anyhow!(e))?;
    let table = match &opts.role {
        Role::Listen {
            local_actors,
            remote_actors,
            ..
        } => HostTable::learner(&opts.host, *local_actors, *remote_actors),
        Role::Join { .. } => HostTable::default(),
    };
    let shared = Shared::new(side, table);

    // The tunnel. Its ingesting publishers never block the loop: a full queue drops (the
    // queues are sized for it, see proxima_protocol::services::settings::ROLLOUT_BUFFER).
    let mut tunnel_cfg = cfg.clone();
    tunnel_cfg.defaults.publish_subscribe.backpressure_strategy = BackpressureStrategy::DiscardData;
    let zcfg = zenoh_config(&opts.role, &opts.tls, Some(&namespace(&opts.run)), false)
        .map_err(|e| anyhow!(e))?;
    let tunnel = Tunnel::<ipc::Service, RunBackend>::create(
        &TunnelConfig {
            discovery_service: Some(DISCOVERY_SERVICE.to_string()),
        },
        &tunnel_cfg,
        &BackendConfig {
            zenoh: zcfg,
            shared: Some(shared.clone()),
        },
    );
    let mut tunnel = match tunnel {
        Ok(t) => t,
        Err(e) => {
            let why = shared
                .creation_error
                .lock()
                .ok()
                .and_then(|g| g.clone())
                .unwrap_or_else(|| e.to_string());
            bail!("cannot start the tunnel: {why}");
        }
    };
    let session = shared
        .session
        .get()
        .cloned()
        .context("the tunnel's backend has no Zenoh session")?;
    // All six services exist, and are tunneled, before anything of the run flows: a service
    // the tunnel found only later would lose what was sent on it meanwhile (an actor's first
    // rollouts, which it does not send again, would leave the learner waiting for ever).
    let run_services = RunServices::open(&node)?;
    local.sync().map_err(|e| anyhow!(e))?;
    tunnel
        .discover()
        .map_err(|e| anyhow!("tunnel discovery: {e}"))?;
    let tunneled = tunnel.tunneled_services().len();
    if tunneled < crate::services::RunService::ALL.len() {
        bail!("the tunnel carries {tunneled} of the run's 6 services after its first discovery");
    }
    let zid = session.zid().to_string();

    // Actor ids and presence.
    let own = match &opts.role {
        Role::Listen { .. } => Token::Learner {
            host: opts.host.clone(),
            zid: zid.clone(),
        },
        Role::Join {
            num_actors,
            actor_id_base,
            ..
        } => {
            let (base, total) = match obtain_ids(opts, &session, *num_actors, *actor_id_base)? {
                Ok(ids) => ids,
                Err(exit) => return Ok(exit),
            };
            println!(
                "{} actor_id_base={base} total_actors={total}",
                crate::READY_LINE
            );
            use std::io::Write;
            let _ = std::io::stdout().flush();
            say(
                opts,
                format!(
                    "joined run '{}' as host '{}': actor ids {base}..{} of the learner's {total}",
                    opts.run,
                    opts.host,
                    base + num_actors
                ),
            );
            Token::Remote {
                host: opts.host.clone(),
                base,
                count: *num_actors,
                zid: zid.clone(),
            }
        }
    };
    let _queryable = match side {
        Side::Learner => {
            let shared = shared.clone();
            Some(
                session
                    .declare_queryable(IDS_KEY)
                    .callback(move |query| {
                        let request = query
                            .payload()
                            .and_then(|p| p.try_to_string().ok().map(|s| s.into_owned()))
                            .unwrap_or_default();
                        let answer = answer_ids_request(&mut lock(&shared), &request);
                        let _ = query.reply(query.key_expr().clone(), answer).wait();
                    })
                    .wait()
                    .map_err(|e| anyhow!("cannot declare the actor-id queryable: {e}"))?,
            )
        }
        Side::Remote => None,
    };
    let presence = Presence::start(&session, &own).map_err(|e| anyhow!(e))?;
    if let Role::Listen {
        endpoints,
        local_actors,
        remote_actors,
    } = &opts.role
    {
        say(
            opts,
            format!(
                "run '{}' (protocol {PROTOCOL_VERSION}) listening on {}: actor ids {local_actors}..{} for other hosts",
                opts.run,
                endpoints.join(", "),
                local_actors + remote_actors
            ),
        );
    }
    let mut keeper = match side {
        Side::Learner => Some(Keeper::new(&node, opts.resend_every).map_err(|e| anyhow!(e))?),
        Side::Remote => None,
    };
    let wake = Wake::new(&node, &session, side, opts.pacing).map_err(|e| anyhow!(e))?;

    let exit = drive(
        opts,
        side,
        &session,
        &shared,
        &mut tunnel,
        &mut local,
        keeper.as_mut(),
        &presence,
        &wake,
    );
    if let Some(path) = &opts.stats_file {
        let table = lock(&shared).clone();
        if let Err(e) = write_stats(path, &table, &shared.snapshot()) {
            eprintln!("bridge: cannot write {}: {e}", path.display());
        }
    }
    drop(wake);
    drop(keeper);
    drop(presence);
    drop(_queryable);
    drop(tunnel);
    drop(local);
    drop(run_services);
    let _ = session.close().wait();
    drop(node);
    Ok(exit)
}

#[allow(clippy::too_many_arguments)]
fn drive(
    opts: &BridgeOptions,
    side: Side,
    session: &zenoh::Session,
    shared: &Arc<Shared>,
    tunnel: &mut Tunnel<ipc::Service, RunBackend>,
    local: &mut LocalDiscovery,
    mut keeper: Option<&mut Keeper>,
    presence: &Presence,
    wake: &Wake,
) -> BridgeExit {
    let start = Instant::now();
    let mut throttle = Throttle::default();
    let mut next_discover = start;
    let mut fast_until = start + Duration::from_secs(3);
    let mut stopping_since: Option<Instant> = None;
    let mut learner_present = false;
    let mut learner_gone_since = Some(start);
    let mut peers_seen: HashMap<String, Instant> = HashMap::new();
    let mut peers_told: HashSet<String> = HashSet::new();
    let mut next_peer_check = start + Duration::from_secs(2);
    let mut next_report = opts.report_every.map(|d| start + d);
    let mut report_base: BTreeMap<String, u64> = BTreeMap::new();
    let mut recheck = false;
    if let Some(k) = keeper.as_deref_mut() {
        for s in crate::services::RunService::ALL {
            if let Some(c) = local.config(s) {
                if let Err(e) = k.attach(session, s, c) {
                    throttle.warn("keeper", || e);
                }
            }
        }
    }
    loop {
        let now = Instant::now();
        let hosts_present = lock(shared).present().count();
        let run_ended = keeper.as_ref().is_some_and(|k| k.saw_stop());
        let stop = stop_requested() || opts.stop.load(std::sync::atomic::Ordering::Relaxed);
        if (stop || run_ended) && stopping_since.is_none() {
            stopping_since = Some(now);
            if side == Side::Learner && hosts_present > 0 {
                say(
                    opts,
                    format!(
                        "stopping: carrying the learner's last messages until the other hosts have left (at most {:?})",
                        opts.linger
                    ),
                );
            }
        }
        if let Some(t) = stopping_since {
            let done =
                side == Side::Remote || hosts_present == 0 || now.duration_since(t) > opts.linger;
            if done {
                return BridgeExit::Stopped;
            }
        }

        if now >= next_discover {
            match local.sync() {
                Ok(found) => {
                    if let Some(k) = keeper.as_deref_mut() {
                        for s in found {
                            if let Some(c) = local.config(s) {
                                if let Err(e) = k.attach(session, s, c) {
                                    throttle.warn("keeper", || e);
                                }
                            }
                        }
                    }
                }
                Err(e) => throttle.warn("local discovery", || e),
            }
            if let Err(e) = tunnel.discover() {
                throttle.warn("discover", || format!("tunnel discovery: {e}"));
            }
            next_discover = now
                + if now < fast_until {
                    Duration::from_millis(100)
                } else {
                    Duration::from_millis(500)
                };
        }

        shared.new_round();
        match std::panic::catch_unwind(AssertUnwindSafe(|| tunnel.propagate())) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => throttle.warn("propagate", || format!("tunnel propagation: {e}")),
            // The Zenoh relay panics on a sample shorter than its header; it has consumed it.
            Err(_) => shared.refuse(refusal::MALFORMED),
        }

        if let Some(k) = keeper.as_deref_mut() {
            k.take_newest(shared);
            k.tick(now, hosts_present > 0);
        }

        for (token, up) in presence.events() {
            match token {
                Token::Learner { host, .. } if side == Side::Remote => {
                    if up && !learner_present {
                        say(opts, format!("the learner's host '{host}' is there"));
                    } else if !up && learner_present {
                        say(
                            opts,
                            format!(
                                "lost the learner's host '{host}'; waiting for it (at most {:?})",
                                opts.learner_timeout
                            ),
                        );
                    }
                    learner_present = up;
                    learner_gone_since = if up { None } else { Some(now) };
                }
                Token::Remote {
                    host,
                    base,
                    count,
                    zid,
                } if side == Side::Learner => {
                    let end = base + count;
                    if up {
                        lock(shared).restore(&host, base, count, &zid);
                        if let Some(k) = keeper.as_deref_mut() {
                            k.host_joined(now);
                        }
                        fast_until = now + Duration::from_secs(3);
                        next_discover = now;
                        say(opts, format!("host '{host}' joined: actors {base}..{end}"));
                    } else {
                        lock(shared).mark_left(&host, &zid);
                        say(
                            opts,
                            format!(
                                "host '{host}' left: its actors {base}..{end} no longer send; the learner goes on with the others"
                            ),
                        );
                    }
                }
                Token::Refused {
                    host,
                    run,
                    protocol,
                } if up && side == Side::Learner => {
                    eprintln!(
                        "bridge: refused host '{host}': it was started for run '{run}' ({protocol}); this is run '{}' (p{PROTOCOL_VERSION}). Nothing of it is carried",
                        opts.run
                    );
                }
                _ => {}
            }
        }

        if side == Side::Remote {
            if let Some(since) = learner_gone_since {
                if now.duration_since(since) > opts.learner_timeout {
                    return BridgeExit::LearnerLost(format!(
                        "the learner's host of run '{}' has been gone for {:?}",
                        opts.run, opts.learner_timeout
                    ));
                }
            }
        }

        if side == Side::Learner && now >= next_peer_check {
            next_peer_check = now + Duration::from_secs(2);
            let known: HashSet<String> = lock(shared).present().map(|h| h.zid.clone()).collect();
            let peers: Vec<String> = session
                .info()
                .peers_zid()
                .wait()
                .map(|z| z.to_string())
                .collect();
            peers_seen.retain(|z, _| peers.contains(z));
            for z in peers {
                if known.contains(&z) {
                    continue;
                }
                let first = *peers_seen.entry(z.clone()).or_insert(now);
                if now.duration_since(first) > Duration::from_secs(6)
                    && peers_told.insert(z.clone())
                {
                    eprintln!(
                        "bridge: a peer (Zenoh id {z}) is connected but has not joined run '{}' (protocol {PROTOCOL_VERSION}): another run, another protocol version or no proxima bridge. Nothing of it is carried",
                        opts.run
                    );
                }
            }
        }

        if let Some(at) = next_report {
            if now >= at {
                let counters = shared.snapshot();
                let rows = host_rows(&lock(shared), &counters);
                if side == Side::Remote {
                    let mine: u64 = counters.per_actor.values().map(|c| c.rollouts).sum();
                    say(
                        opts,
                        format!(
                            "sent {} samples ({mine} rollouts of this host's actors), received {}, refused {:?}",
                            counters.sent, counters.received, counters.refused
                        ),
                    );
                }
                say(
                    opts,
                    format!(
                        "rollouts in the last {:?}: {}",
                        opts.report_every.unwrap_or_default(),
                        report_line(&rows, Some(&report_base))
                    ),
                );
                report_base = rows.iter().map(|r| (r.host.clone(), r.rollouts)).collect();
                next_report = opts.report_every.map(|d| now + d);
            }
        }

        let mut timeout = next_discover.saturating_duration_since(now);
        if let Some(t) = keeper.as_ref().and_then(|k| k.next_due()) {
            timeout = timeout.min(t.saturating_duration_since(now));
        }
        if stopping_since.is_some() {
            timeout = timeout.min(Duration::from_millis(20));
        }
        if recheck {
            // A wake-up's sample may still have been on its way into the tunnel's queue.
            timeout = timeout.min(Duration::from_millis(1));
        }
        if shared
            .more_pending
            .load(std::sync::atomic::Ordering::Relaxed)
        {
            // A relay stopped at its round's budget: the receivers have been woken by this
            // round's events; go on after a moment in which they can drain.
            timeout = timeout.min(Duration::from_micros(200));
        }
        recheck = wake.wait(timeout);
    }
}

/// The run's six services, opened (created if need be) by the bridge itself with the
/// protocol's settings and held for its lifetime.
struct RunServices {
    _factories: (
        proxima_protocol::services::RunSpecService,
        proxima_protocol::services::WeightsService,
        proxima_protocol::services::ControlService,
        proxima_protocol::services::RolloutsService,
        proxima_protocol::services::EventService,
        proxima_protocol::services::EventService,
    ),
}

impl RunServices {
    fn open(node: &proxima_protocol::Node) -> Result<Self> {
        use proxima_protocol::services::*;
        Ok(RunServices {
            _factories: (
                open_run_spec_service(node)?,
                open_weights_service(node)?,
                open_control_service(node)?,
                open_rollouts_service(node)?,
                open_rollout_ready_service(node)?,
                open_weights_ready_service(node)?,
            ),
        })
    }
}
