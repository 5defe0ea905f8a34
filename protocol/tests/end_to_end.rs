//! End to end in one process: a "learner" node and "actor" nodes of one isolated run over
//! `ipc::Service` (real shared memory), exercising every service.

mod common;

use std::time::{Duration, Instant};

use common::{spec, unique_run, RunFiles};
use proxima_protocol::*;

const T: u32 = 64;
const E: u32 = 16;
const OBS: u32 = 4;
const NUM_PARAMS: usize = 4_610; // 4-64-2 actor + 4-64-1 critic, say

/// Writes a valid rollout with `num_episodes` finished episodes into `s`; values depend on
/// `salt` so two rollouts differ.
fn fill(s: &mut RolloutSectionsMut<'_>, layout: RolloutLayout, num_episodes: u32, salt: f32) {
    for (i, v) in s.observations.iter_mut().enumerate() {
        *v = (i as f32).sin() + salt;
    }
    for (i, v) in s.actions.iter_mut().enumerate() {
        *v = ((i + salt as usize) % 2) as f32;
    }
    for (i, v) in s.behavior_log_probs.iter_mut().enumerate() {
        *v = -0.1 - (i % 7) as f32 * 0.05;
    }
    for (i, v) in s.behavior_values.iter_mut().enumerate() {
        *v = i as f32 * 0.01 + salt;
    }
    s.rewards.fill(1.0);
    s.terminated.fill(0.0);
    s.truncated.fill(0.0);
    s.final_observations.fill(0.0);
    let d = layout.obs_dim() as usize;
    for k in 0..num_episodes as usize {
        // Episode k ends at step 10 + k in env k: terminated for even k, truncated for odd.
        let idx = (10 + k) * layout.num_envs() as usize + k;
        if k % 2 == 0 {
            s.terminated[idx] = 1.0;
        } else {
            s.truncated[idx] = 1.0;
        }
        for j in 0..d {
            s.final_observations[idx * d + j] = 0.5 + j as f32 + salt;
        }
        s.episode_returns[k] = 20.0 + k as f32;
        s.episode_lengths[k] = 20.0 + k as f32;
    }
}

/// `(name, apparent size, allocated bytes)` of the run's /dev/shm files, and the two totals.
#[allow(clippy::type_complexity)]
fn shm_listing(run: &str) -> (Vec<(String, u64, u64)>, u64, u64) {
    use std::os::unix::fs::MetadataExt;
    let prefix = shm_prefix(run);
    let mut files: Vec<(String, u64, u64)> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| {
            let m = e.metadata().unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                m.len(),
                m.blocks() * 512,
            )
        })
        .collect();
    files.sort();
    let total = files.iter().map(|f| f.1).sum();
    let allocated = files.iter().map(|f| f.2).sum();
    (files, total, allocated)
}

#[test]
fn every_service_between_two_nodes() {
    let run = unique_run("e2e");
    let _cleanup = RunFiles(run.clone());
    let learner = open_node(&run, "learner").unwrap();
    let actor = open_node(&run, "actor-0").unwrap();
    let layout = RolloutLayout::new(T, E, OBS, 1).unwrap();
    let spec = spec(&run, (T, E, OBS), NUM_PARAMS as u64);

    // ---- run spec: published before the subscriber exists, delivered by republish ----
    let mut spec_pub = RunSpecPublisher::new(&learner).unwrap();
    assert_eq!(spec_pub.publish(&spec).unwrap(), 0);
    let mut spec_sub = RunSpecSubscriber::new(&actor).unwrap();
    assert_eq!(
        spec_sub.latest().unwrap(),
        None,
        "history arrives only on republish"
    );
    spec_pub.republish().unwrap();
    let got = spec_sub.latest().unwrap().expect("spec after republish");
    assert_eq!(got, spec);
    assert_eq!(got.layout().unwrap(), layout);
    // Cached: still there on the next call.
    assert_eq!(spec_sub.latest().unwrap(), Some(spec.clone()));

    // ---- weights: subscriber created after the publish, gets it after republish ----
    let mut weights_ready = WeightsReadyListener::new(&actor).unwrap();
    let mut wpub = WeightsPublisher::new(&learner, NUM_PARAMS, spec.learner_start_unix_ms).unwrap();
    let w0: Vec<f32> = (0..NUM_PARAMS).map(|i| i as f32 * 1e-3).collect();
    wpub.publish(0, &w0).unwrap();
    assert!(
        weights_ready.wait(Duration::from_secs(2)).unwrap(),
        "publish notifies"
    );
    let mut wsub = WeightsSubscriber::new(&actor).unwrap();
    let mut local = vec![0.0f32; NUM_PARAMS];
    assert_eq!(wsub.receive_newer(None, &mut local).unwrap(), None);
    wpub.republish().unwrap();
    assert_eq!(wsub.receive_newer(None, &mut local).unwrap(), Some(0));
    assert_eq!(local, w0);
    assert_eq!(
        wsub.learner_start_unix_ms(),
        Some(spec.learner_start_unix_ms)
    );
    // Two more versions: the drain ends at the newest.
    let w1: Vec<f32> = w0.iter().map(|v| v + 1.0).collect();
    let w2: Vec<f32> = w0.iter().map(|v| v + 2.0).collect();
    assert_eq!(wpub.publish(1, &w1).unwrap(), 1);
    assert_eq!(wpub.publish(2, &w2).unwrap(), 1);
    assert_eq!(wsub.receive_newer(Some(0), &mut local).unwrap(), Some(2));
    assert_eq!(local, w2);
    assert_eq!(wsub.receive_newer(Some(2), &mut local).unwrap(), None);
    // Not newer than what the actor holds: dst untouched.
    wpub.publish(3, &w1).unwrap();
    assert_eq!(wsub.receive_newer(Some(5), &mut local).unwrap(), None);
    assert_eq!(local, w2);
    // Publisher refuses a wrong length and NaN; subscriber refuses a wrong dst length.
    assert!(matches!(
        wpub.publish(4, &w0[1..]),
        Err(ProtocolError::WeightsLength { .. })
    ));
    let mut bad = w0.clone();
    bad[17] = f32::NAN;
    assert!(matches!(
        wpub.publish(4, &bad),
        Err(ProtocolError::NonFiniteWeights { index: 17, .. })
    ));
    wpub.publish(4, &w0).unwrap();
    let mut short = vec![0.0f32; NUM_PARAMS - 1];
    assert!(matches!(
        wsub.receive_newer(None, &mut short),
        Err(ProtocolError::WeightsLength { .. })
    ));

    // ---- rollouts ----
    let mut rsub = RolloutSubscriber::new(&learner).unwrap();
    let mut ready = RolloutReadyListener::new(&learner).unwrap();
    let mut rpub = RolloutPublisher::new(&actor, layout).unwrap();
    let ctx = ValidationContext {
        layout,
        action: spec.action,
        num_actors: spec.num_actors,
        current_policy_version: 4,
        learner_start_unix_ms: spec.learner_start_unix_ms,
        bounds: proxima_protocol::ValueBounds::unbounded(layout.obs_dim() as usize),
    };
    let started = Instant::now();
    assert!(
        !ready.wait(Duration::from_millis(50)).unwrap(),
        "nothing sent yet"
    );
    assert!(
        started.elapsed() >= Duration::from_millis(45),
        "wait honoured its timeout"
    );
    assert!(rsub.receive(&ctx).unwrap().is_none());
    assert_eq!(rpub.connected_subscribers(), 1);

    // Written like an actor does: loan first, learn the episode count at the end.
    let num_episodes = 3;
    let mut loan = rpub.loan_full().unwrap();
    assert_eq!(loan.header().num_episodes, 0);
    assert_eq!(loan.header().protocol_version, PROTOCOL_VERSION);
    {
        let h = loan.header_mut();
        h.actor_id = 1;
        h.seq = 0;
        h.policy_version = 4;
        h.learner_start_unix_ms = spec.learner_start_unix_ms;
    }
    let mut sections = loan.sections_mut();
    assert!(sections.rewards.iter().all(|r| r.is_nan()), "NaN sentinel");
    assert!(sections.final_observations.iter().all(|v| *v == 0.0));
    fill(&mut sections, layout, 0, 0.25);
    // fill() wrote no episodes (0 capacity yet); mark three ended steps, then report them.
    for k in 0..num_episodes as usize {
        let idx = (10 + k) * E as usize + k;
        sections.terminated[idx] = if k % 2 == 0 { 1.0 } else { 0.0 };
        sections.truncated[idx] = if k % 2 == 1 { 1.0 } else { 0.0 };
        for j in 0..OBS as usize {
            sections.final_observations[idx * OBS as usize + j] = 0.5 + j as f32;
        }
    }
    let episodes = (0..num_episodes).map(|k| (20.0 + k as f32, 20.0 + k as f32));
    assert_eq!(loan.set_episodes(episodes).unwrap(), num_episodes);
    assert_eq!(loan.header().num_episodes, num_episodes);
    let expected: Vec<Vec<f32>> = {
        let s = loan.sections();
        [
            s.observations,
            s.actions,
            s.behavior_log_probs,
            s.behavior_values,
            s.rewards,
            s.terminated,
            s.truncated,
            s.final_observations,
            s.episode_returns,
            s.episode_lengths,
        ]
        .iter()
        .map(|x| x.to_vec())
        .collect()
    };
    assert_eq!(expected[8], vec![20.0, 21.0, 22.0]);
    assert_eq!(loan.send().unwrap(), 1);
    assert!(ready.wait(Duration::from_secs(2)).unwrap(), "send notifies");
    assert!(
        !ready.wait(Duration::from_millis(10)).unwrap(),
        "wait drained it"
    );

    let valid = match rsub.receive(&ctx).unwrap() {
        Some(Received::Valid(v)) => v,
        other => panic!("expected a valid rollout, got {other:?}"),
    };
    assert_eq!(valid.header().actor_id, 1);
    assert_eq!(valid.header().num_episodes, num_episodes);
    assert_eq!(valid.payload().len(), layout.payload_len());
    let s = valid.sections();
    let got: Vec<Vec<f32>> = [
        s.observations,
        s.actions,
        s.behavior_log_probs,
        s.behavior_values,
        s.rewards,
        s.terminated,
        s.truncated,
        s.final_observations,
        s.episode_returns,
        s.episode_lengths,
    ]
    .iter()
    .map(|x| x.to_vec())
    .collect();
    assert_eq!(got, expected);
    assert_eq!(s.observations.len(), ((T + 1) * E * OBS) as usize);
    assert_eq!(s.actions.len(), (T * E) as usize);
    assert_eq!(s.episode_returns, &[20.0, 21.0, 22.0]);
    assert_eq!(s.truncated[11 * E as usize + 1], 1.0);
    // Zero-copy: the sections live inside the received payload, not in a copy.
    let base = valid.payload().as_ptr_range();
    assert!(base.contains(&s.rewards.as_ptr()));
    drop(valid);

    // A rollout loaned with a known episode count, filled by fill().
    let mut loan = rpub.loan(2).unwrap();
    fill(&mut loan.sections_mut(), layout, 2, 0.5);
    loan.header_mut().learner_start_unix_ms = spec.learner_start_unix_ms;
    assert_eq!(loan.send().unwrap(), 1);
    match rsub.receive(&ctx).unwrap() {
        Some(Received::Valid(v)) => assert_eq!(v.sections().episode_lengths, &[20.0, 21.0]),
        other => panic!("expected valid, got {other:?}"),
    }

    // A NaN reward is rejected with its reason; the header stays available for the log.
    let mut loan = rpub.loan(0).unwrap();
    loan.header_mut().actor_id = 0;
    loan.header_mut().seq = 1;
    loan.header_mut().learner_start_unix_ms = spec.learner_start_unix_ms;
    let mut s = loan.sections_mut();
    fill(&mut s, layout, 0, 1.0);
    s.rewards[5] = f32::NAN;
    assert_eq!(loan.send().unwrap(), 1);
    match rsub.receive(&ctx).unwrap() {
        Some(Received::Rejected(r)) => assert_eq!(r, Rejection::NonFinite),
        other => panic!("expected Rejected(NonFinite), got {other:?}"),
    }
    assert_eq!(rsub.last_rejected_header().map(|h| h.seq), Some(1));

    // An untouched loan is NaN-filled: rejected, never mistaken for data.
    let mut loan = rpub.loan(0).unwrap();
    loan.header_mut().learner_start_unix_ms = spec.learner_start_unix_ms;
    loan.send().unwrap();
    match rsub.receive(&ctx).unwrap() {
        Some(Received::Rejected(Rejection::NonFinite)) => {}
        other => panic!("expected Rejected(NonFinite), got {other:?}"),
    }
    // A wrong incarnation is rejected before any content check.
    let mut loan = rpub.loan(0).unwrap();
    fill(&mut loan.sections_mut(), layout, 0, 0.0);
    loan.header_mut().learner_start_unix_ms = 1;
    loan.send().unwrap();
    assert!(matches!(
        rsub.receive(&ctx).unwrap(),
        Some(Received::Rejected(Rejection::WrongLearnerIncarnation))
    ));
    assert!(matches!(
        rpub.loan(layout.max_episodes() + 1),
        Err(ProtocolError::TooManyEpisodes { .. })
    ));
    let mut loan = rpub.loan_full().unwrap();
    let too_many = (0..=layout.max_episodes()).map(|_| (1.0, 1.0));
    assert!(matches!(
        loan.set_episodes(too_many),
        Err(ProtocolError::TooManyEpisodes { .. })
    ));
    drop(loan);
    assert!(rsub.receive(&ctx).unwrap().is_none());

    // ---- control: stop, and it wakes weights_ready listeners ----
    let mut control_sub = ControlSubscriber::new(&actor).unwrap();
    let mut control_pub = ControlPublisher::new(&learner, spec.learner_start_unix_ms).unwrap();
    assert!(!control_sub.stop_requested().unwrap());
    while weights_ready.wait(Duration::ZERO).unwrap() {}
    assert_eq!(control_pub.send_stop(stop_reason::SOLVED).unwrap(), 1);
    assert!(control_sub.stop_requested().unwrap());
    assert!(control_sub.stop_requested().unwrap(), "sticky");
    let msg = control_sub.stop_message().unwrap();
    assert_eq!(msg.reason, stop_reason::SOLVED);
    assert_eq!(msg.learner_start_unix_ms, spec.learner_start_unix_ms);
    assert!(
        weights_ready.wait(Duration::from_secs(2)).unwrap(),
        "stop notifies"
    );
    // An actor that starts after the stop sees it once the publisher republishes.
    let late = open_node(&run, "actor-late").unwrap();
    let mut late_sub = ControlSubscriber::new(&late).unwrap();
    control_pub.republish().unwrap();
    assert!(late_sub.stop_requested().unwrap());

    // ---- explicit notifier for other senders ----
    let extra = WeightsReadyNotifier::new(&learner).unwrap();
    assert!(extra.notify().unwrap() >= 1);
    assert!(weights_ready.wait(Duration::from_secs(2)).unwrap());

    // ---- footprint with 2 actors (T=64, E=16, obs_dim=4) ----
    let actor1 = open_node(&run, "actor-1").unwrap();
    let _rpub1 = RolloutPublisher::new(&actor1, layout).unwrap();
    let _wsub1 = WeightsSubscriber::new(&actor1).unwrap();
    let _spec_sub1 = RunSpecSubscriber::new(&actor1).unwrap();
    let _control_sub1 = ControlSubscriber::new(&actor1).unwrap();
    let _ready1 = WeightsReadyListener::new(&actor1).unwrap();
    let (files, total, allocated) = shm_listing(&run);
    eprintln!(
        "/dev/shm of run {run} (2 actors, T={T} E={E} obs_dim={OBS}, {NUM_PARAMS} params): \
         size, allocated, name"
    );
    for (name, len, alloc) in &files {
        eprintln!("  {len:>10} {alloc:>10}  {name}");
    }
    eprintln!(
        "  {total:>10} {allocated:>10}  total ({} files)",
        files.len()
    );
    let root_files = leftover_files(&run).len() - files.len();
    eprintln!("  {root_files} entries under {}", run_root(&run).display());
    assert!(total > 0);

    // launch's claim_run refuses a run whose processes are alive.
    match claim_run(&run) {
        Err(ProtocolError::RunInUse { nodes, .. }) => assert!(nodes.contains("learner"), "{nodes}"),
        other => panic!("expected RunInUse, got {other:?}"),
    }

    // ---- teardown: drop every port and node, then nothing may remain after clean-up ----
    drop((_rpub1, _wsub1, _spec_sub1, _control_sub1, _ready1, actor1));
    drop((late_sub, late, control_pub, control_sub, extra));
    drop((
        rpub,
        rsub,
        ready,
        wpub,
        wsub,
        weights_ready,
        spec_pub,
        spec_sub,
    ));
    drop((learner, actor));
    let left = leftover_files(&run);
    eprintln!("after dropping everything: {left:?}");
    assert!(
        !left.is_empty(),
        "a clean shutdown still leaves the global_mgmt file and dirs"
    );
    assert!(
        claim_run(&run).unwrap() >= left.len(),
        "claim_run cleans a dead run's files"
    );
    assert_eq!(leftover_files(&run), Vec::<std::path::PathBuf>::new());
    assert!(!run_root(&run).exists());
}

#[test]
fn full_rollout_queue_drops_instead_of_blocking() {
    let run = unique_run("queue");
    let _cleanup = RunFiles(run.clone());
    let learner = open_node(&run, "learner").unwrap();
    let actor = open_node(&run, "actor-0").unwrap();
    let layout = RolloutLayout::new(4, 2, 3, 1).unwrap();
    let mut rsub = RolloutSubscriber::new(&learner).unwrap();
    let mut rpub = RolloutPublisher::new(&actor, layout).unwrap();

    let queue = services::settings::ROLLOUT_BUFFER;
    let mut delivered = Vec::new();
    for seq in 0..queue as u64 + 2 {
        let mut loan = rpub.loan(0).unwrap();
        loan.header_mut().seq = seq;
        fill(&mut loan.sections_mut(), layout, 0, 0.0);
        delivered.push(loan.send().unwrap());
    }
    let mut expected = vec![1; queue];
    expected.extend([0, 0]);
    assert_eq!(delivered, expected);

    // The queue holds the oldest ROLLOUT_BUFFER, in order; at most ROLLOUT_MAX_BORROWED may be
    // held at once.
    let ctx = ValidationContext {
        layout,
        action: proxima_protocol::ActionShape::Discrete { num_actions: 2 },
        num_actors: 1,
        current_policy_version: 0,
        learner_start_unix_ms: 0,
        bounds: proxima_protocol::ValueBounds::unbounded(layout.obs_dim() as usize),
    };
    let limit = services::settings::ROLLOUT_MAX_BORROWED;
    let mut held = Vec::new();
    for _ in 0..limit {
        match rsub.receive(&ctx).unwrap() {
            Some(Received::Valid(v)) => held.push(v),
            other => panic!("expected valid, got {other:?}"),
        }
    }
    let seqs: Vec<u64> = held.iter().map(|v| v.header().seq).collect();
    assert_eq!(seqs, (0..limit as u64).collect::<Vec<_>>());
    assert!(matches!(
        rsub.receive(&ctx),
        Err(ProtocolError::BorrowLimit { .. })
    ));
    held.clear();
    let mut rest = 0;
    while let Some(r) = rsub.receive(&ctx).unwrap() {
        assert!(matches!(r, Received::Valid(_)));
        rest += 1;
    }
    assert_eq!(rest, queue - limit);

    // With a send timeout, a full queue costs about that long, then drops.
    drop(rpub);
    let mut rpub =
        RolloutPublisher::with_send_timeout(&actor, layout, Duration::from_millis(30)).unwrap();
    // The subscriber attaches to a new publisher's connection on its next receive; until then
    // iceoryx2 treats a full queue as "no receiver" and drops without waiting.
    assert!(rsub.receive(&ctx).unwrap().is_none());
    for _ in 0..services::settings::ROLLOUT_BUFFER {
        let mut loan = rpub.loan(0).unwrap();
        fill(&mut loan.sections_mut(), layout, 0, 0.0);
        assert_eq!(loan.send().unwrap(), 1);
    }
    let mut loan = rpub.loan(0).unwrap();
    fill(&mut loan.sections_mut(), layout, 0, 0.0);
    let t0 = Instant::now();
    assert_eq!(loan.send().unwrap(), 0);
    let waited = t0.elapsed();
    assert!(waited >= Duration::from_millis(25), "waited {waited:?}");
    assert!(waited < Duration::from_secs(2), "waited {waited:?}");
}
