//! `bridge`: carries one run's iceoryx2 services between hosts (see the library's docs).
//! Usually started by `launch --listen` / `launch --join`; by hand:
//!
//! ```text
//! bridge --run demo --listen tcp/0.0.0.0:7447 --local-actors 1 --remote-actors 4   # learner's host
//! bridge --run demo --join tcp/gpu-box:7447 --actors 4                            # other host
//! ```

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use proxima_bridge::{exit_code, run_bridge, BridgeExit, BridgeOptions, Pacing, Role, TlsFiles};

#[derive(Debug, Parser)]
#[command(
    name = "bridge",
    version,
    about = "Carry one proxima run's iceoryx2 services between hosts over iceoryx2's Zenoh tunnel.",
    long_about = "Carry one proxima run's iceoryx2 services between hosts over iceoryx2's Zenoh tunnel.\n\n\
        On the learner's host: --listen ENDPOINT --local-actors N --remote-actors M. On every other host: \
        --join ENDPOINT --actors K. Both sides need the same --run and the same build. Exit code: 0 stopped \
        or the run ended, 2 bad arguments or refused (another run or protocol version), 4 the learner's host \
        was lost (joining side), 1 failure."
)]
struct Args {
    /// Run name (the same on every host)
    #[arg(long)]
    run: String,
    /// Learner's host: Zenoh endpoint(s) to listen on (tcp/HOST:PORT or tls/HOST:PORT)
    #[arg(long, num_args = 1.., conflicts_with = "join", required_unless_present = "join")]
    listen: Vec<String>,
    /// Another host: the learner host's endpoint(s) to connect to
    #[arg(long, num_args = 1..)]
    join: Vec<String>,
    /// Learner's host: its own actors (ids 0..N)
    #[arg(long, default_value_t = 0)]
    local_actors: u32,
    /// Learner's host: actors the other hosts bring (ids N..N+M)
    #[arg(long, default_value_t = 0)]
    remote_actors: u32,
    /// Joining host: its actors
    #[arg(long, default_value_t = 0)]
    actors: u32,
    /// Joining host: first actor id (default: the learner's host picks the next free ones)
    #[arg(long)]
    actor_id_base: Option<u32>,
    /// This host's name (default: the machine's host name)
    #[arg(long)]
    host: Option<String>,
    /// This host's iceoryx2 domain of the run (for two "hosts" on one machine; sets PROXIMA_DOMAIN)
    #[arg(long)]
    domain: Option<String>,
    /// TLS: root CA certificate (PEM) that signed the other side's certificate
    #[arg(long)]
    tls_ca: Option<PathBuf>,
    /// TLS: this side's certificate (PEM)
    #[arg(long)]
    tls_cert: Option<PathBuf>,
    /// TLS: this side's private key (PEM)
    #[arg(long)]
    tls_key: Option<PathBuf>,
    /// Mutual TLS: both sides present a certificate signed by --tls-ca
    #[arg(long)]
    mtls: bool,
    /// Propagate every N ms instead of waking on events (0: event-driven, the default)
    #[arg(long, default_value_t = 0)]
    poll_ms: u64,
    /// Learner's host: resend the newest spec, weights and control message every N ms
    #[arg(long, default_value_t = 500)]
    resend_ms: u64,
    /// Joining host: give up after this many seconds without the learner's host
    #[arg(long, default_value_t = 60.0)]
    learner_timeout: f64,
    /// Learner's host: on stop, keep carrying until the other hosts left, at most this many seconds
    #[arg(long, default_value_t = 3.0)]
    linger: f64,
    /// Print the rollouts per host every N seconds (0: never)
    #[arg(long, default_value_t = 0.0)]
    report_secs: f64,
    /// Learner's host: write the per-host counts (JSON) here at the end
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Joining host: who started this bridge (launch passes one; a restarted bridge of the same instance gets its ids back at once)
    #[arg(long)]
    instance: Option<String>,
    /// Print only errors
    #[arg(long)]
    quiet: bool,
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s.max(0.0))
}

fn main() {
    let args = Args::parse();
    // SAFETY: umask only changes this process's file-creation mask.
    unsafe {
        libc::umask(0o077);
    }
    if let Some(d) = &args.domain {
        // Before any thread exists: the run's files of this domain are this process's too.
        std::env::set_var(proxima_protocol::DOMAIN_ENV, d);
    }
    let role = if args.join.is_empty() {
        Role::Listen {
            endpoints: args.listen.clone(),
            local_actors: args.local_actors,
            remote_actors: args.remote_actors,
        }
    } else {
        Role::Join {
            endpoints: args.join.clone(),
            num_actors: args.actors,
            actor_id_base: args.actor_id_base,
        }
    };
    let mut opts = BridgeOptions::new(&args.run, role);
    if let Some(h) = &args.host {
        opts.host = h.clone();
    }
    opts.tls = TlsFiles {
        root_ca: args.tls_ca.clone(),
        certificate: args.tls_cert.clone(),
        private_key: args.tls_key.clone(),
        mutual: args.mtls,
    };
    if args.poll_ms > 0 {
        opts.pacing = Pacing::Poll(Duration::from_millis(args.poll_ms));
    }
    opts.resend_every = Duration::from_millis(args.resend_ms.max(10));
    opts.learner_timeout = secs(args.learner_timeout);
    opts.linger = secs(args.linger);
    opts.report_every = (args.report_secs > 0.0).then(|| secs(args.report_secs));
    opts.stats_file = args.stats.clone();
    opts.quiet = args.quiet;
    if let Some(i) = &args.instance {
        opts.instance = i.clone();
    }

    // One line per panic: the tunnel's Zenoh relay panics on a sample shorter than its
    // header (the loop catches it, counts it as malformed and goes on).
    std::panic::set_hook(Box::new(|info| {
        let location = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        eprintln!("bridge: panic{location}: {info}");
    }));
    proxima_protocol::shutdown::install();
    let code = match run_bridge(&opts) {
        Ok(BridgeExit::Stopped) => exit_code::STOPPED,
        Ok(BridgeExit::Refused(why)) => {
            eprintln!("bridge: error: {why}");
            exit_code::REFUSED
        }
        Ok(BridgeExit::LearnerLost(why)) => {
            eprintln!("bridge: error: {why}");
            exit_code::LEARNER_LOST
        }
        Err(e) => {
            eprintln!("bridge: error: {e:#}");
            exit_code::FAILED
        }
    };
    // The last process of the run on this host removes the run's files here.
    if let Err(e) = proxima_protocol::leave_run(&args.run) {
        eprintln!("bridge: {e}");
    }
    // Zenoh's runtime threads need not be joined: the session is closed.
    std::process::exit(code);
}
