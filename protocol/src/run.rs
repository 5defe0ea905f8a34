//! Isolation of one training run.
//!
//! Every process of a run builds its iceoryx2 [`Config`] with [`iceoryx_config`] from the
//! same run name: a shared-memory prefix ([`shm_prefix`]) and a root path ([`run_root`]) that
//! are unique to the run, so two runs (or two tests) never see each other's services, nodes or
//! dead-node clean-up. [`leave_run`], called by every process as it exits, deletes what the
//! run leaves behind once its last process is gone ([`remove_run_files`] does it unconditionally).
//!
//! **Domains.** One run may span several hosts (the bridge carries its services between them);
//! each host has its own iceoryx2 domain of the run. On separate machines the default domain
//! serves. Two "hosts" on one machine (tests, trying the bridge out) need two domains of the same
//! run: set [`DOMAIN_ENV`] (`PROXIMA_DOMAIN=<name>`) for every process of the second one, and its
//! prefix becomes `px_<run>+<domain>.` and its root `/tmp/px/<run>+<domain>/` ([`shm_prefix_in`],
//! [`run_root_in`], [`iceoryx_config_in`]). `+` occurs in no run or domain name, so no domain's
//! files are ever matched by another's clean-up.

use std::io;
use std::path::{Path as StdPath, PathBuf};
use std::sync::Once;

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::{
    ipc, CallbackProgression, FileName, LogLevel, NodeBuilder, NodeName, NodeState, Path,
    SemanticString, SignalHandlingMode,
};

use crate::error::ProtocolError;
use crate::Node;

/// Longest accepted run name, in characters.
///
/// iceoryx2 puts each event listener's unix datagram socket at
/// `<root>/<prefix><listener id>.event`, and `sockaddr_un` allows 107 bytes of path. With
/// root `/tmp/px/<run>/`, prefix `px_<run>.`, a listener id of up to 39 decimal digits (a u128)
/// and the 6-byte suffix, that is `58 + 2 * len(run)` bytes: at most 24 characters fit.
pub const MAX_RUN_NAME_LEN: usize = 24;

/// Longest accepted node name, in characters.
pub const MAX_NODE_NAME_LEN: usize = 64;

/// Directory under which every run gets its iceoryx2 root (`<RUNS_ROOT>/<run>/`). Short on
/// purpose, see [`MAX_RUN_NAME_LEN`].
pub const RUNS_ROOT: &str = "/tmp/px";

/// Longest unix-socket path (`sockaddr_un::sun_path` holds 108 bytes with the NUL).
const MAX_SOCKET_PATH: usize = 107;

// root "/tmp/px/<run>/" + prefix "px_<run>." + 39-digit id + ".event" must fit.
const _: () = assert!(
    RUNS_ROOT.len() + 1 + MAX_RUN_NAME_LEN + 1 + 3 + MAX_RUN_NAME_LEN + 1 + 39 + 6
        <= MAX_SOCKET_PATH
);

/// Directory that holds POSIX shared memory on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// Checks a run name: 1 to [`MAX_RUN_NAME_LEN`] characters, each `[A-Za-z0-9_-]`.
pub fn validate_run_name(run_name: &str) -> Result<(), ProtocolError> {
    let bad = |problem: String| ProtocolError::BadRunName {
        name: run_name.to_string(),
        problem,
    };
    if run_name.is_empty() {
        return Err(bad("it is empty".into()));
    }
    if run_name.chars().count() > MAX_RUN_NAME_LEN {
        return Err(bad(format!(
            "it has {} characters",
            run_name.chars().count()
        )));
    }
    if let Some(c) = run_name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(bad(format!("it contains {c:?}")));
    }
    Ok(())
}

/// Environment variable naming this process's domain of the run (see the module docs):
/// unset or empty = the default domain.
pub const DOMAIN_ENV: &str = "PROXIMA_DOMAIN";

/// The domain named by [`DOMAIN_ENV`], if set and not empty (unchecked; [`iceoryx_config`]
/// and [`validate_domain`] check it).
pub fn domain_from_env() -> Option<String> {
    std::env::var(DOMAIN_ENV).ok().filter(|d| !d.is_empty())
}

/// Checks a domain name for `run_name`: `[A-Za-z0-9_-]`, and run name + `+` + domain at most
/// [`MAX_RUN_NAME_LEN`] characters (the event-socket path limit applies to both together).
pub fn validate_domain(run_name: &str, domain: &str) -> Result<(), ProtocolError> {
    let bad = |problem: String| ProtocolError::BadRunName {
        name: format!("{run_name}+{domain}"),
        problem: format!("domain {domain:?} ({DOMAIN_ENV}): {problem}"),
    };
    if domain.is_empty() {
        return Err(bad("it is empty".into()));
    }
    if let Some(c) = domain
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        return Err(bad(format!(
            "it contains {c:?}; a domain is made of [A-Za-z0-9_-]"
        )));
    }
    let len = run_name.chars().count() + 1 + domain.chars().count();
    if len > MAX_RUN_NAME_LEN {
        return Err(bad(format!(
            "run name + '+' + domain is {len} characters, at most {MAX_RUN_NAME_LEN} fit"
        )));
    }
    Ok(())
}

/// The run's name on disk in `domain`: `<run>` or `<run>+<domain>`.
fn domain_name(run_name: &str, domain: Option<&str>) -> String {
    match domain {
        Some(d) => format!("{run_name}+{d}"),
        None => run_name.to_string(),
    }
}

/// Shared-memory file prefix of a run in this process's domain ([`DOMAIN_ENV`]): `px_<run>.`
/// (default domain) or `px_<run>+<domain>.`.
///
/// The prefix ends in `.`, which run names cannot contain, so the prefix of run `a` is never a
/// prefix of run `a_b`'s files (with `px_<run>_` it would be, and [`remove_run_files`] of `a`
/// would delete `a_b`'s memory); likewise `px_a.` and `px_a+h.` never prefix each other.
pub fn shm_prefix(run_name: &str) -> String {
    shm_prefix_in(run_name, domain_from_env().as_deref())
}

/// [`shm_prefix`] in an explicit domain (`None`: the default one).
pub fn shm_prefix_in(run_name: &str, domain: Option<&str>) -> String {
    format!("px_{}.", domain_name(run_name, domain))
}

/// iceoryx2 root path of a run in this process's domain (static service configs, node files,
/// event sockets): `/tmp/px/<run>/` or `/tmp/px/<run>+<domain>/`.
pub fn run_root(run_name: &str) -> PathBuf {
    run_root_in(run_name, domain_from_env().as_deref())
}

/// [`run_root`] in an explicit domain (`None`: the default one).
pub fn run_root_in(run_name: &str, domain: Option<&str>) -> PathBuf {
    StdPath::new(RUNS_ROOT).join(domain_name(run_name, domain))
}

/// The iceoryx2 configuration of a run in this process's domain ([`DOMAIN_ENV`]):
/// [`Config::default()`] (no config-file lookup) with `global.prefix` = [`shm_prefix`] and the
/// root path = [`run_root`]. All other values are iceoryx2 0.9.3's defaults (dead-node clean-up
/// on node creation and service open included).
pub fn iceoryx_config(run_name: &str) -> Result<Config, ProtocolError> {
    iceoryx_config_in(run_name, domain_from_env().as_deref())
}

/// [`iceoryx_config`] in an explicit domain (`None`: the default one).
pub fn iceoryx_config_in(run_name: &str, domain: Option<&str>) -> Result<Config, ProtocolError> {
    validate_run_name(run_name)?;
    if let Some(d) = domain {
        validate_domain(run_name, d)?;
    }
    let cfg_err = |detail: String| ProtocolError::Config {
        run: run_name.to_string(),
        detail,
    };
    let mut cfg = Config::default();
    let prefix = shm_prefix_in(run_name, domain);
    cfg.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| cfg_err(format!("prefix {prefix:?} rejected: {e:?}")))?;
    // iceoryx2 wants a trailing separator on the root path.
    let root = format!("{}/", run_root_in(run_name, domain).display());
    let root_path = Path::new(root.as_bytes())
        .map_err(|e| cfg_err(format!("root {root:?} rejected: {e:?}")))?;
    cfg.global.set_root_path(&root_path);
    Ok(cfg)
}

static LOG_LEVEL: Once = Once::new();

/// Sets iceoryx2's log level once per process: `IOX2_LOG_LEVEL` (trace|debug|info|warn|error|
/// fatal) if set, else `Error`. Called by [`open_node`].
///
/// Why not `Warn`: iceoryx2 0.9.3 logs a multi-kilobyte warning for every notification that
/// finds its listener's socket queue full (`/proc/sys/net/unix/max_dgram_qlen`, often 10),
/// which is routine here (a learner busy training while actors keep sending, an actor busy
/// stepping while weights arrive) and harmless: a wake-up is already pending. Its failures
/// that matter come back as errors from the calls. Set `IOX2_LOG_LEVEL=warn` to see them all.
pub fn init_iceoryx_logging() {
    LOG_LEVEL.call_once(|| iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error));
}

/// Opens an iceoryx2 node of the run with the run's isolated [`iceoryx_config`].
///
/// Signal handling is [`SignalHandlingMode::Disabled`]: iceoryx2 installs no SIGINT/SIGTERM
/// handlers, the binaries own their signal handling. (In 0.9.3 the mode is set on
/// `NodeBuilder` for `Node::wait` and separately on `WaitSetBuilder`; this crate never creates
/// a WaitSet, its waits use `poll(2)` on the listener's file descriptor.)
pub fn open_node(run_name: &str, node_name: &str) -> Result<Node, ProtocolError> {
    init_iceoryx_logging();
    let cfg = iceoryx_config(run_name)?;
    let bad_node = |detail: String| ProtocolError::BadNodeName {
        run: run_name.to_string(),
        name: node_name.to_string(),
        detail,
    };
    if node_name.is_empty()
        || node_name.chars().count() > MAX_NODE_NAME_LEN
        || !node_name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
    {
        return Err(bad_node(format!(
            "a node name must be 1 to {MAX_NODE_NAME_LEN} characters of [A-Za-z0-9_.-]"
        )));
    }
    let name = NodeName::new(node_name).map_err(|e| bad_node(format!("{e:?}")))?;
    let node = NodeBuilder::new()
        .name(&name)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| ProtocolError::Node {
            run: run_name.to_string(),
            node: node_name.to_string(),
            detail: format!("{e:?}"),
        })?;
    // iceoryx2 makes its folders group-readable (0750); the run's root is closed to
    // everyone but its user, so no other account can even list the run's services.
    // Best effort: a folder of another user (which then fails elsewhere) is left as it is.
    use std::os::unix::fs::PermissionsExt;
    let _ = std::fs::set_permissions(run_root(run_name), std::fs::Permissions::from_mode(0o700));
    Ok(node)
}

/// Run name of a node opened with [`open_node`] (recovered from its shm prefix), for error
/// messages. Falls back to the raw prefix for nodes opened otherwise.
pub(crate) fn run_name_of(node: &Node) -> String {
    let prefix = node.config().global.prefix.to_string();
    prefix
        .strip_prefix("px_")
        .and_then(|p| p.strip_suffix('.'))
        .map(|p| p.split('+').next().unwrap_or(p).to_string())
        .unwrap_or(prefix)
}

/// Milliseconds since the Unix epoch now (0 if the clock is before 1970). Used for
/// `learner_start_unix_ms`, which tells learner incarnations apart.
pub fn unix_ms_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

fn shm_files(run_name: &str) -> Vec<PathBuf> {
    let prefix = shm_prefix(run_name);
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    let mut out: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    out.sort();
    out
}

fn walk(dir: &StdPath, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.filter_map(Result::ok) {
        let path = entry.path();
        // file_type() does not follow symlinks, so a link is listed, never walked.
        if entry.file_type().map(|t| t.is_dir()).unwrap_or(false) {
            walk(&path, out);
        }
        out.push(path);
    }
}

/// Everything a run has on disk: its `/dev/shm/px_<run>.*` files, and its root directory
/// with every file and directory below it (the root itself last). Empty for an invalid run
/// name, and after [`remove_run_files`].
pub fn leftover_files(run_name: &str) -> Vec<PathBuf> {
    if iceoryx_config(run_name).is_err() {
        return Vec::new();
    }
    let mut out = shm_files(run_name);
    let root = run_root(run_name);
    if root.symlink_metadata().is_ok() {
        let mut below = Vec::new();
        walk(&root, &mut below);
        below.sort();
        out.extend(below);
        out.push(root);
    }
    out
}

/// Prepares a run name for a new run (called by launch before it starts any process):
/// refuses with [`ProtocolError::RunInUse`] while a live process of a run with this name has an
/// iceoryx2 node (or one whose state cannot be read), else removes whatever an earlier run of
/// the same name left behind (crashed processes, missing clean-up) and returns how many files
/// and directories that was.
pub fn claim_run(run_name: &str) -> Result<usize, ProtocolError> {
    init_iceoryx_logging();
    let cfg = iceoryx_config(run_name)?;
    if run_root(run_name).join("nodes").is_dir() {
        let mut in_use: Vec<String> = Vec::new();
        let listed = iceoryx2::node::Node::<ipc::Service>::list(&cfg, |state| {
            match &state {
                NodeState::Alive(view) => in_use.push(match view.details() {
                    Some(d) => format!("{} ({})", d.name(), d.executable()),
                    None => format!("node {}", view.id().value()),
                }),
                NodeState::Inaccessible(id) => {
                    in_use.push(format!("node {} (not accessible to this user)", id.value()))
                }
                NodeState::Dead(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        });
        if let Err(e) = listed {
            return Err(ProtocolError::Config {
                run: run_name.to_string(),
                detail: format!("cannot list the run's iceoryx2 nodes: {e:?}"),
            });
        }
        if !in_use.is_empty() {
            return Err(ProtocolError::RunInUse {
                run: run_name.to_string(),
                nodes: in_use.join(", "),
            });
        }
    }
    remove_run_files(run_name).map_err(|source| ProtocolError::Io {
        what: "cannot remove the files of an earlier run under",
        path: run_root(run_name),
        source,
    })
}

/// What every process of a run calls after it has dropped its iceoryx2 node (and every port
/// of it): when no live node of the run remains, this process was the last one, and it
/// removes the run's files ([`remove_run_files`]). Returns whether it removed them.
///
/// So a run leaves nothing behind however it was started (by `launch`, by hand, by a script)
/// and whichever process ends last. Two processes that leave at the same moment are
/// serialised by an exclusive `flock` on the run's root directory: the one that takes the
/// lock second sees the first one's node gone, so one of them always cleans up. Dead nodes
/// (a SIGKILLed peer) do not count as live; a node this user cannot read does, and then
/// nothing is removed.
pub fn leave_run(run_name: &str) -> Result<bool, ProtocolError> {
    init_iceoryx_logging();
    let cfg = iceoryx_config(run_name)?;
    let root = run_root(run_name);
    let Ok(dir) = std::fs::File::open(&root) else {
        // Already removed by the process that left before this one.
        return Ok(false);
    };
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a file descriptor this function owns; released when `dir` closes.
    if unsafe { libc::flock(dir.as_raw_fd(), libc::LOCK_EX) } != 0 {
        return Err(ProtocolError::Io {
            what: "cannot lock the run's root directory",
            path: root,
            source: io::Error::last_os_error(),
        });
    }
    if !root.exists() {
        return Ok(false);
    }
    let mut live = 0usize;
    if root.join("nodes").is_dir() {
        iceoryx2::node::Node::<ipc::Service>::list(&cfg, |state| {
            if matches!(state, NodeState::Alive(_) | NodeState::Inaccessible(_)) {
                live += 1;
            }
            CallbackProgression::Continue
        })
        .map_err(|e| ProtocolError::Config {
            run: run_name.to_string(),
            detail: format!("cannot list the run's iceoryx2 nodes: {e:?}"),
        })?;
    }
    if live > 0 {
        return Ok(false);
    }
    remove_run_files(run_name).map_err(|source| ProtocolError::Io {
        what: "cannot remove the files of the finished run under",
        path: root,
        source,
    })?;
    Ok(true)
}

/// Deletes a run's files: `/dev/shm/px_<run>.*` and the run's root directory. Returns how many
/// files and directories were removed (a root with 3 files in 2 subdirectories counts 6).
///
/// Call it only once every process of the run has exited: iceoryx2's shm segments and its
/// root-path files belong together, removing them under a live process corrupts its state.
/// An invalid run name is refused (`InvalidInput`), so a bad name can never widen the match.
pub fn remove_run_files(run_name: &str) -> io::Result<usize> {
    iceoryx_config(run_name)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e.to_string()))?;
    let mut removed = 0;
    for path in shm_files(run_name) {
        match std::fs::remove_file(&path) {
            Ok(()) => removed += 1,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
    }
    let root = run_root(run_name);
    if root.symlink_metadata().is_ok() {
        let mut below = Vec::new();
        walk(&root, &mut below);
        let count = below.len() + 1;
        match std::fs::remove_dir_all(&root) {
            Ok(()) => removed += count,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_names() {
        assert!(validate_run_name("run_1-A").is_ok());
        assert!(validate_run_name(&"a".repeat(MAX_RUN_NAME_LEN)).is_ok());
        for bad in ["", "a b", "a/b", "a.b", "ä", "../x"] {
            let err = validate_run_name(bad).unwrap_err();
            assert!(matches!(err, ProtocolError::BadRunName { .. }), "{bad:?}");
            assert!(err.to_string().contains("[A-Za-z0-9_-]") || err.to_string().contains("'_'"));
        }
        assert!(validate_run_name(&"a".repeat(MAX_RUN_NAME_LEN + 1)).is_err());
        assert!(iceoryx_config("x y").is_err());
    }

    #[test]
    fn longest_event_socket_path_fits() {
        let run = "r".repeat(MAX_RUN_NAME_LEN);
        let worst = format!(
            "{}/{}{}.event",
            run_root(&run).display(),
            shm_prefix(&run),
            u128::MAX
        );
        assert!(
            worst.len() <= MAX_SOCKET_PATH,
            "{} bytes: {worst}",
            worst.len()
        );
    }

    #[test]
    fn config_is_isolated() {
        let a = iceoryx_config("alpha").unwrap();
        let b = iceoryx_config("alpha_b").unwrap();
        assert_eq!(a.global.prefix.to_string(), "px_alpha.");
        assert_ne!(a.global.prefix, b.global.prefix);
        assert!(!shm_prefix("alpha_b").starts_with(&shm_prefix("alpha")));
        assert_eq!(a.global.root_path().to_string(), "/tmp/px/alpha/");
    }

    #[test]
    fn domains_are_isolated() {
        let a = iceoryx_config_in("alpha", None).unwrap();
        let b = iceoryx_config_in("alpha", Some("h2")).unwrap();
        assert_eq!(b.global.prefix.to_string(), "px_alpha+h2.");
        assert_eq!(b.global.root_path().to_string(), "/tmp/px/alpha+h2/");
        assert_ne!(a.global.prefix, b.global.prefix);
        assert!(!shm_prefix_in("alpha", Some("h2")).starts_with(&shm_prefix_in("alpha", None)));
        assert!(!shm_prefix_in("alpha", None).starts_with(&shm_prefix_in("alpha", Some("h2"))));
        assert!(iceoryx_config_in("alpha", Some("a.b")).is_err());
        assert!(iceoryx_config_in("alpha", Some("")).is_err());
        let run = "r".repeat(MAX_RUN_NAME_LEN - 3);
        assert!(iceoryx_config_in(&run, Some("ab")).is_ok());
        assert!(iceoryx_config_in(&run, Some("abc")).is_err());
    }

    #[test]
    fn remove_refuses_bad_names() {
        assert_eq!(
            remove_run_files("").unwrap_err().kind(),
            io::ErrorKind::InvalidInput
        );
        assert!(leftover_files("*").is_empty());
    }
}
