//! `launch --join ENDPOINT --actors N`: this host's part of a run whose learner runs on
//! another host. A bridge joins the learner's host (the run check, then this host's actor ids),
//! then N actors start with those ids; no learner. It ends when the run ends (the actors
//! receive the learner's stop through the bridge and exit), when the learner's host is gone
//! longer than `--learner-timeout`, or on Ctrl-C (which stops this host only). Crashed actors
//! and a killed bridge are restarted; this host's files and shared memory are removed here at
//! the end.

use anyhow::{Context, Result};
use proxima_protocol::shutdown;
use std::ffi::OsString;
use std::process::Child;
use std::time::{Duration, Instant};

use super::bridge::{bridge_exit, BridgeChild, BridgeEvent};
use super::{actor_binary, describe, exit_code, sibling_binary, signal, spawn, LaunchArgs};

struct Slot {
    id: u32,
    child: Option<Child>,
    restarts: u32,
    restart_at: Option<Instant>,
    done: bool,
}

/// The bridge's arguments shared by `--listen` and `--join`: host name, TLS, quiet.
pub(crate) fn common_bridge_args(args: &LaunchArgs, out: &mut Vec<OsString>) {
    if let Some(h) = &args.host {
        out.extend([OsString::from("--host"), h.into()]);
    }
    if let Some(p) = &args.tls_ca {
        out.extend([OsString::from("--tls-ca"), p.into()]);
    }
    if let Some(p) = &args.tls_cert {
        out.extend([OsString::from("--tls-cert"), p.into()]);
    }
    if let Some(p) = &args.tls_key {
        out.extend([OsString::from("--tls-key"), p.into()]);
    }
    if args.mtls {
        out.push("--mtls".into());
    }
    if let Some(ms) = args.bridge_poll_ms {
        out.extend([OsString::from("--poll-ms"), ms.to_string().into()]);
    }
    if args.quiet {
        out.push("--quiet".into());
    }
}

/// Runs the joining side; returns the exit code: 0 the run ended (the learner stopped it), 2
/// refused (another run or protocol version, or no room for this host's actors), 130
/// interrupted, 1 failure (the learner's host lost, actors or the bridge failing).
pub(crate) fn run_join(args: &LaunchArgs) -> Result<i32> {
    let Some(run) = args.run.clone() else {
        eprintln!("launch: error: --join needs --run NAME, the run name of the learner's host");
        return Ok(exit_code::USAGE);
    };
    if let Err(e) = proxima_protocol::iceoryx_config(&run) {
        eprintln!("launch: error: {e}");
        return Ok(exit_code::USAGE);
    }
    if args.actors == 0 || args.actors > proxima_protocol::MAX_ACTORS {
        eprintln!(
            "launch: error: --actors must be in 1..={}, got {}",
            proxima_protocol::MAX_ACTORS,
            args.actors
        );
        return Ok(exit_code::USAGE);
    }
    if args.resume.is_some() || args.run_dir.is_some() {
        eprintln!("launch: error: --join starts no learner: --resume and --run-dir belong to the learner's host");
        return Ok(exit_code::USAGE);
    }
    let actor_bin = actor_binary(args)?;
    let bridge_bin = sibling_binary("bridge")?;

    shutdown::install();
    proxima_protocol::claim_run(&run).with_context(|| {
        format!("cannot join run '{run}' from this host (is this the learner's own host? then give this side its own domain: PROXIMA_DOMAIN=<name>)")
    })?;
    let mut bargs: Vec<OsString> = vec!["--run".into(), run.clone().into(), "--join".into()];
    bargs.extend(args.join.iter().map(OsString::from));
    bargs.extend([
        OsString::from("--actors"),
        args.actors.to_string().into(),
        "--learner-timeout".into(),
        args.learner_timeout.to_string().into(),
        "--instance".into(),
        format!(
            "launch-{}-{}",
            std::process::id(),
            proxima_protocol::unix_ms_now()
        )
        .into(),
    ]);
    if !args.quiet {
        bargs.extend([OsString::from("--report-secs"), "10".into()]);
    }
    if let Some(b) = args.actor_id_base {
        bargs.extend([OsString::from("--actor-id-base"), b.to_string().into()]);
    }
    common_bridge_args(args, &mut bargs);
    let mut bridge = BridgeChild::start(bridge_bin, bargs, args.max_bridge_restarts, args.quiet)?;
    if !args.quiet {
        println!(
            "launch: joining run '{run}' at {} with {} actors",
            args.join.join(", "),
            args.actors
        );
    }
    let actor_cmd = |id: u32| {
        let mut c = actor_bin.command();
        c.arg("--run")
            .arg(&run)
            .arg("--actor-id")
            .arg(id.to_string());
        if args.quiet {
            c.arg("--quiet");
        }
        c
    };

    let mut slots: Vec<Slot> = Vec::new();
    let mut base: Option<u32> = None;
    let mut forwarded_at: Option<Instant> = None;
    let mut ending: Option<(i32, Instant)> = None;
    let mut signalled = false;
    loop {
        let now = Instant::now();
        if shutdown::requested() && forwarded_at.is_none() {
            forwarded_at = Some(now);
            ending.get_or_insert((exit_code::INTERRUPTED, now));
        }
        let force = shutdown::count() >= 2
            || forwarded_at.is_some_and(|t| now.duration_since(t) > Duration::from_millis(1800))
            || ending.is_some_and(|(_, t)| now.duration_since(t) > Duration::from_secs(3));
        if force {
            for c in slots.iter().filter_map(|s| s.child.as_ref()) {
                signal(c, libc::SIGKILL);
            }
            bridge.kill();
        }

        match bridge.poll(now)? {
            BridgeEvent::Ready { base: b, total } => match base {
                None if ending.is_none() => {
                    base = Some(b);
                    if !args.quiet {
                        println!(
                            "launch: this host runs actors {b}..{} of the learner's {total}",
                            b + args.actors
                        );
                    }
                    for id in b..b + args.actors {
                        slots.push(Slot {
                            id,
                            child: Some(spawn(actor_cmd(id))?),
                            restarts: 0,
                            restart_at: None,
                            done: false,
                        });
                    }
                }
                Some(old) if old != b => {
                    eprintln!("launch: the restarted bridge got actor ids {b}.. instead of {old}..; stopping this host");
                    ending.get_or_insert((exit_code::FAILED, now));
                }
                _ => {}
            },
            BridgeEvent::Ended(code) => {
                if ending.is_none() {
                    let ours = match code {
                        bridge_exit::REFUSED => exit_code::USAGE,
                        bridge_exit::LEARNER_LOST => {
                            eprintln!("launch: the learner's host of run '{run}' is gone; stopping this host's actors");
                            exit_code::FAILED
                        }
                        bridge_exit::STOPPED => exit_code::SOLVED,
                        _ => exit_code::FAILED,
                    };
                    ending = Some((ours, now));
                }
            }
            BridgeEvent::GaveUp(why) => {
                eprintln!("launch: {why}; giving up on this host");
                ending.get_or_insert((exit_code::FAILED, now));
            }
            BridgeEvent::Nothing => {}
        }
        if ending.is_some() && !signalled {
            signalled = true;
            for c in slots.iter().filter_map(|s| s.child.as_ref()) {
                signal(c, libc::SIGTERM);
            }
            bridge.stop();
        }

        for slot in slots.iter_mut() {
            if let Some(c) = &mut slot.child {
                if let Some(status) = c.try_wait().context("waiting for an actor")? {
                    slot.child = None;
                    if status.success() || ending.is_some() {
                        slot.done = true;
                    } else if slot.restarts >= args.max_actor_restarts {
                        eprintln!(
                            "launch: actor {} failed {} times (last: {}); giving up on this host",
                            slot.id,
                            slot.restarts + 1,
                            describe(status)
                        );
                        slot.done = true;
                        ending.get_or_insert((exit_code::FAILED, now));
                    } else {
                        let backoff = Duration::from_millis(100u64 << slot.restarts.min(6));
                        eprintln!(
                            "launch: actor {} ended ({}); restarting it in {backoff:?}",
                            slot.id,
                            describe(status)
                        );
                        slot.restarts += 1;
                        slot.restart_at = Some(now + backoff);
                    }
                }
            } else if let Some(at) = slot.restart_at {
                if ending.is_some() {
                    slot.restart_at = None;
                    slot.done = true;
                } else if now >= at {
                    slot.child = Some(spawn(actor_cmd(slot.id))?);
                    slot.restart_at = None;
                }
            }
        }
        let actors_done = !slots.is_empty() && slots.iter().all(|s| s.done);
        if actors_done && ending.is_none() {
            // Every actor ended on its own: the learner stopped the run.
            ending = Some((exit_code::SOLVED, now));
            signalled = true;
            bridge.stop();
        }
        if ending.is_some() && slots.iter().all(|s| s.child.is_none()) && !bridge.is_active() {
            break;
        }
        crate::child_wait::until_one_exits(
            slots.iter().filter_map(|s| s.child.as_ref()),
            Duration::from_millis(5),
        );
    }
    proxima_protocol::leave_run(&run)
        .with_context(|| format!("removing the shared-memory files of run '{run}'"))?;
    let code = ending.map(|(c, _)| c).unwrap_or(exit_code::FAILED);
    if !args.quiet {
        println!("launch: this host's part of run '{run}' ended");
    }
    Ok(code)
}
