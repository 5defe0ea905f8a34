//! The bridge process of a run across hosts (`bridge` binary, `proxima-bridge`): started,
//! restarted when it dies (killed or crashed), stopped, and its stdout read for the line that
//! says which actor ids a joining host got.

use anyhow::Result;
use std::ffi::OsString;
use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::time::{Duration, Instant};

/// The ready line's marker (`proxima_bridge::READY_LINE`; launch does not link the bridge).
const READY_LINE: &str = "PROXIMA_BRIDGE_READY";

/// Exit codes of the bridge binary (`proxima_bridge::exit_code`).
pub mod bridge_exit {
    /// Stopped, or its run ended.
    pub const STOPPED: i32 = 0;
    /// Refused: another run or protocol version, or its actors were not admitted.
    pub const REFUSED: i32 = 2;
    /// A joining bridge lost the learner's host.
    pub const LEARNER_LOST: i32 = 4;
}

/// What happened to the bridge since the last [`BridgeChild::poll`].
#[derive(Debug, PartialEq, Eq)]
pub enum BridgeEvent {
    /// Nothing new.
    Nothing,
    /// A joining bridge got its actor ids: first id, the learner's total.
    Ready { base: u32, total: u32 },
    /// It ended with this exit code and will not be restarted (0, 2, 4, or any code once
    /// stopped).
    Ended(i32),
    /// It died and was restarted too often.
    GaveUp(String),
}

/// One supervised bridge process.
pub struct BridgeChild {
    bin: PathBuf,
    args: Vec<OsString>,
    child: Option<Child>,
    restarts: u32,
    max_restarts: u32,
    restart_at: Option<Instant>,
    lines_tx: Sender<String>,
    lines: Receiver<String>,
    stop_sent: Option<Instant>,
    quiet: bool,
}

impl BridgeChild {
    /// Starts `bin` with `args`.
    pub fn start(
        bin: PathBuf,
        args: Vec<OsString>,
        max_restarts: u32,
        quiet: bool,
    ) -> Result<Self> {
        let (lines_tx, lines) = channel();
        let mut b = BridgeChild {
            bin,
            args,
            child: None,
            restarts: 0,
            max_restarts,
            restart_at: None,
            lines_tx,
            lines,
            stop_sent: None,
            quiet,
        };
        b.spawn()?;
        Ok(b)
    }

    fn spawn(&mut self) -> Result<()> {
        let mut cmd = Command::new(&self.bin);
        cmd.args(&self.args).stdout(Stdio::piped());
        let mut child = super::spawn(cmd)?;
        if let Some(out) = child.stdout.take() {
            let tx = self.lines_tx.clone();
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(out).lines().map_while(|l| l.ok()) {
                    if line.starts_with(READY_LINE) {
                        let _ = tx.send(line);
                    } else {
                        println!("{line}");
                    }
                }
            });
        }
        self.child = Some(child);
        Ok(())
    }

    /// Whether its process runs now (or is about to be restarted).
    pub fn is_active(&self) -> bool {
        self.child.is_some() || self.restart_at.is_some()
    }

    /// Reaps, restarts and reads; call it every turn of launch's loop.
    pub fn poll(&mut self, now: Instant) -> Result<BridgeEvent> {
        if let Ok(line) = self.lines.try_recv() {
            let field = |name: &str| {
                line.split_whitespace()
                    .find_map(|w| w.strip_prefix(name))
                    .and_then(|v| v.parse::<u32>().ok())
            };
            if let (Some(base), Some(total)) = (field("actor_id_base="), field("total_actors=")) {
                return Ok(BridgeEvent::Ready { base, total });
            }
        }
        if let Some(c) = &mut self.child {
            if let Some(status) = c.try_wait()? {
                self.child = None;
                let code = status.code();
                let deliberate = matches!(
                    code,
                    Some(bridge_exit::STOPPED | bridge_exit::REFUSED | bridge_exit::LEARNER_LOST)
                ) || self.stop_sent.is_some();
                if deliberate {
                    return Ok(BridgeEvent::Ended(code.unwrap_or(1)));
                }
                let how = super::describe(status);
                if self.restarts >= self.max_restarts {
                    return Ok(BridgeEvent::GaveUp(format!(
                        "the bridge failed {} times (last: {how})",
                        self.restarts + 1
                    )));
                }
                self.restarts += 1;
                let backoff = Duration::from_millis(100u64 << self.restarts.min(5));
                eprintln!("launch: the bridge ended ({how}); restarting it in {backoff:?}");
                self.restart_at = Some(now + backoff);
            }
        } else if let Some(at) = self.restart_at {
            if now >= at {
                self.restart_at = None;
                self.spawn()?;
                if !self.quiet {
                    println!("launch: bridge restarted");
                }
            }
        }
        Ok(BridgeEvent::Nothing)
    }

    /// Asks it to stop (SIGTERM, once); it is not restarted afterwards.
    pub fn stop(&mut self) {
        self.restart_at = None;
        if self.stop_sent.is_none() {
            self.stop_sent = Some(Instant::now());
            if let Some(c) = &self.child {
                super::signal(c, libc::SIGTERM);
            }
        }
    }

    /// When it was asked to stop.
    pub fn stop_sent(&self) -> Option<Instant> {
        self.stop_sent
    }

    /// Kills it (SIGKILL).
    pub fn kill(&mut self) {
        self.restart_at = None;
        self.stop_sent.get_or_insert_with(Instant::now);
        if let Some(c) = &self.child {
            super::signal(c, libc::SIGKILL);
        }
    }
}
