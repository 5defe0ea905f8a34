//! [`ProtocolError`]: everything that can go wrong while talking the protocol, each message
//! saying what was wrong and what to do about it.

use std::path::PathBuf;

/// Errors of this crate. iceoryx2's own error values are kept as their `Debug` text in
/// `detail` (their types differ per call and they carry no further data).
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// A run name outside `1..=MAX_RUN_NAME_LEN` characters of `[A-Za-z0-9_-]`.
    #[error(
        "bad run name {name:?}: {problem}; a run name must be 1 to {max} characters, \
         each an ASCII letter, digit, '_' or '-'",
        max = crate::run::MAX_RUN_NAME_LEN
    )]
    BadRunName {
        /// The name as given.
        name: String,
        /// What is wrong with it.
        problem: String,
    },

    /// A node name iceoryx2 does not accept.
    #[error("bad iceoryx2 node name {name:?} for run {run:?}: {detail}")]
    BadNodeName {
        /// Run name.
        run: String,
        /// The node name as given.
        name: String,
        /// iceoryx2's complaint.
        detail: String,
    },

    /// The iceoryx2 configuration for the run could not be built.
    #[error("cannot build the iceoryx2 config of run {run:?}: {detail}")]
    Config {
        /// Run name.
        run: String,
        /// What failed.
        detail: String,
    },

    /// iceoryx2 refused to create the node.
    #[error(
        "cannot create iceoryx2 node {node:?} of run {run:?}: {detail}; check that {root} and \
         /dev/shm are writable by this user and that /dev/shm has free space",
        root = crate::run::run_root(run).display()
    )]
    Node {
        /// Run name.
        run: String,
        /// Node name.
        node: String,
        /// iceoryx2's error.
        detail: String,
    },

    /// A service could not be opened or created.
    #[error(
        "cannot open or create iceoryx2 service {service:?} of run {run:?}: {detail}; every \
         process of a run must be built from the same proxima-protocol (PROTOCOL_VERSION {v}, \
         iceoryx2 0.9.3). A process of another version, or stale files of an earlier run with \
         the same name, may hold the service: stop the run's processes and remove its files \
         (proxima_protocol::remove_run_files, which launch calls), or use a new run name",
        v = crate::PROTOCOL_VERSION
    )]
    ServiceOpen {
        /// Run name.
        run: String,
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        detail: String,
    },

    /// A publisher, subscriber, notifier or listener could not be created.
    #[error(
        "cannot create the {port} port of service {service:?} of run {run:?}: {detail}; if this \
         says ExceedsMax..., the service is full: either more processes than the limits in \
         proxima_protocol::services::settings were started (at most MAX_ACTORS = {max} actors), \
         or a crashed process still holds a slot until its node is cleaned up (the parent must \
         reap dead children); retry after a moment"
        , max = crate::MAX_ACTORS
    )]
    PortCreate {
        /// Run name.
        run: String,
        /// Service name.
        service: &'static str,
        /// Which port kind.
        port: &'static str,
        /// iceoryx2's error.
        detail: String,
    },

    /// Loaning shared memory for a sample failed.
    #[error("cannot loan a sample on service {service:?} of run {run:?}: {detail}")]
    Loan {
        /// Run name.
        run: String,
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        detail: String,
    },

    /// Sending a sample failed.
    #[error("cannot send on service {service:?} of run {run:?}: {detail}")]
    Send {
        /// Run name.
        run: String,
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        detail: String,
    },

    /// Receiving a sample failed.
    #[error("cannot receive on service {service:?} of run {run:?}: {detail}")]
    Receive {
        /// Run name.
        run: String,
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        detail: String,
    },

    /// The caller holds as many samples of every publisher as the service lets it borrow.
    #[error(
        "service {service:?} of run {run:?}: every publisher with pending data already has \
         {limit} samples borrowed by this subscriber; drop some received samples (e.g. \
         ValidRollout) before receiving more"
    )]
    BorrowLimit {
        /// Run name.
        run: String,
        /// Service name.
        service: &'static str,
        /// Samples one subscriber may hold per publisher.
        limit: usize,
    },

    /// Sending or waiting for an event notification failed.
    #[error("event service {service:?} of run {run:?}: {detail}")]
    Event {
        /// Run name.
        run: String,
        /// Service name.
        service: &'static str,
        /// What failed.
        detail: String,
    },

    /// A message of another protocol version arrived.
    #[error(
        "protocol version mismatch: this process speaks proxima protocol {ours}, the peer sent \
         {theirs}; rebuild all binaries of the run from the same source"
    )]
    VersionMismatch {
        /// [`crate::PROTOCOL_VERSION`] of this build.
        ours: u32,
        /// The version found in the message.
        theirs: u32,
    },

    /// A [`crate::RunSpec`] field is out of range.
    #[error("invalid run spec: {field} {problem}")]
    BadRunSpec {
        /// Field name.
        field: &'static str,
        /// What is wrong with it.
        problem: String,
    },

    /// A [`crate::RunSpec`] could not be encoded (or is too large for the service).
    #[error("cannot encode the run spec: {detail}")]
    RunSpecEncode {
        /// What failed.
        detail: String,
    },

    /// Received run-spec bytes could not be decoded.
    #[error(
        "cannot decode a received run spec ({len} bytes): {detail}; the learner may be of \
         another build"
    )]
    RunSpecDecode {
        /// Length of the received bytes.
        len: usize,
        /// What failed.
        detail: String,
    },

    /// A [`crate::RolloutLayout`] with zero or oversized dimensions.
    #[error(
        "invalid rollout layout (num_steps {num_steps}, num_envs {num_envs}, obs_dim {obs_dim}): \
         {problem}"
    )]
    BadLayout {
        /// T.
        num_steps: u32,
        /// E.
        num_envs: u32,
        /// Observation size.
        obs_dim: u32,
        /// What is wrong.
        problem: String,
    },

    /// A rollout loan asked for more episodes than the layout allows (T * E).
    #[error("a rollout can carry at most {max} finished episodes (T * E), {requested} requested")]
    TooManyEpisodes {
        /// Requested number of episodes.
        requested: u32,
        /// T * E.
        max: u32,
    },

    /// A weights vector of the wrong length was given (publish) or received (subscribe).
    #[error(
        "weights length mismatch: expected {expected} parameters, got {got}; learner and actor \
         must build the same policy architecture (compare RunSpec::policy_json and num_params)"
    )]
    WeightsLength {
        /// Length the caller's side expects.
        expected: u64,
        /// Length found.
        got: u64,
    },

    /// Weights contain NaN or infinity.
    #[error(
        "weights version {version} contain a non-finite value at index {index}; the learner \
         diverged (lower the learning rate or check the loss)"
    )]
    NonFiniteWeights {
        /// Weights version.
        version: u64,
        /// First bad index.
        index: usize,
    },

    /// An evaluator sent a result that does not follow the format of
    /// [`crate::EvalResultHeader`].
    #[error("a malformed evaluation result: {0}")]
    BadEvalResult(String),

    /// Processes of a run with this name are still alive.
    #[error(
        "run {run:?} is in use by live processes ({nodes}); stop them first or choose another \
         run name"
    )]
    RunInUse {
        /// Run name.
        run: String,
        /// The live nodes, as "name (executable)".
        nodes: String,
    },

    /// A file-system operation on the run's files failed.
    #[error("{what} {path}: {source}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// Path involved.
        path: PathBuf,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
}
