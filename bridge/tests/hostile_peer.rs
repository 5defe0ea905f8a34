//! A peer inside the run's namespace that does not play by the rules (a stand-in for a host
//! that knows the run name, which TLS would keep out): the learner's bridge, run on a thread
//! in a domain of its own, must refuse every sample that is malformed, of the wrong size,
//! against a service's direction or for an actor id it did not hand out, survive a sample
//! shorter than its header, and pass on a well-formed rollout to be validated by the
//! receiver exactly as a local one is.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_tunnel_backend::keys;
use proxima_bridge::{namespace, run_bridge, BridgeExit, BridgeOptions, Role};
use proxima_protocol::services::{open_rollouts_service, open_weights_service};
use proxima_protocol::{
    ActionShape, Received, RolloutHeader, RolloutSubscriber, RunSpec, RunSpecPublisher,
    ValidationContext, ValueBounds, PROTOCOL_VERSION,
};
use zenoh::Wait;

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

fn bytes_of<T: Copy>(v: &T) -> Vec<u8> {
    // SAFETY: protocol headers are #[repr(C)] integers with explicit padding.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
        .to_vec()
}

#[test]
fn a_hostile_peer_gets_nothing_past_the_learners_bridge() {
    let run = format!("hp{}", std::process::id() % 100_000);
    let domain = "lh";
    let port = free_port();
    let stats = std::env::temp_dir().join(format!("proxima-{run}-hosts.json"));
    let mut opts = BridgeOptions::new(
        &run,
        Role::Listen {
            endpoints: vec![format!("tcp/127.0.0.1:{port}")],
            local_actors: 0,
            remote_actors: 1,
        },
    );
    opts.domain = Some(domain.into());
    opts.host = "gpu".into();
    opts.quiet = true;
    opts.stats_file = Some(stats.clone());
    let stop = opts.stop.clone();

    // The learner's side of the domain: its spec (T = 4, E = 2, CartPole's sizes).
    let cfg = proxima_protocol::iceoryx_config_in(&run, Some(domain)).unwrap();
    let node = NodeBuilder::new()
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let spec = RunSpec {
        protocol_version: PROTOCOL_VERSION,
        run_name: run.clone(),
        env_id: "CartPole-v1".into(),
        obs_dim: 4,
        action: ActionShape::Discrete { num_actions: 2 },
        policy_json: "{}".into(),
        num_params: 10,
        num_actors: 1,
        num_envs: 2,
        rollout_steps: 4,
        synchronous: false,
        segments_per_version: 1,
        seed: 0,
        learner_pid: std::process::id(),
        learner_start_unix_ms: 1000,
    };
    let layout = spec.layout().unwrap();
    let mut spec_pub = RunSpecPublisher::new(&node).unwrap();
    spec_pub.publish(&spec).unwrap();
    let mut rollouts = RolloutSubscriber::new(&node).unwrap();
    let rollouts_key =
        keys::publish_subscribe(open_rollouts_service(&node).unwrap().service_hash());
    let weights_key = keys::publish_subscribe(open_weights_service(&node).unwrap().service_hash());

    let bridge = std::thread::spawn(move || run_bridge(&opts));

    // The hostile peer, in the run's namespace.
    let zcfg = zenoh::Config::from_json5(&format!(
        r#"{{ mode: "peer", namespace: "{}", connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }},
             scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
             transport: {{ shared_memory: {{ enabled: false }} }} }}"#,
        namespace(&run)
    ))
    .unwrap();
    let peer = zenoh::open(zcfg).wait().unwrap();
    // It asks for actor ids like a joining host (and gets id 0).
    let started = Instant::now();
    let base = loop {
        let zid = peer.zid().to_string();
        match proxima_bridge::hosts::request_ids(&peer, "evil", 1, None, &zid).unwrap() {
            proxima_bridge::hosts::IdsAnswer::Granted(b, _) => break b,
            _ => {
                assert!(started.elapsed() < Duration::from_secs(20), "no actor ids");
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    };
    assert_eq!(base, 0);
    // Let the bridge's keeper learn the spec (and the rollout size): like the learner, hand
    // the spec's history to new subscribers now and then.
    for _ in 0..8 {
        spec_pub.republish().unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    let payload_bytes = layout.payload_len() * 4;
    let header = |actor_id: u32| RolloutHeader {
        protocol_version: PROTOCOL_VERSION,
        actor_id,
        seq: 0,
        policy_version: 0,
        num_steps: layout.num_steps(),
        num_envs: layout.num_envs(),
        obs_dim: layout.obs_dim(),
        num_episodes: 0,
        learner_start_unix_ms: 1000,
        action_dim: layout.action_dim(),
        reserved: 0,
    };
    let sample = |h: &RolloutHeader, payload: Vec<u8>| {
        let mut b = bytes_of(h);
        b.extend(payload);
        b
    };
    let put = |key: &str, bytes: Vec<u8>| peer.put(key.to_string(), bytes).wait().unwrap();
    // 1. the wrong size for the run's rollouts
    put(&rollouts_key, sample(&header(0), vec![0u8; 100]));
    // 2. not a whole number of f32
    put(
        &rollouts_key,
        sample(&header(0), vec![0u8; payload_bytes + 1]),
    );
    // 3. an actor id nobody was given
    put(&rollouts_key, sample(&header(7), vec![0u8; payload_bytes]));
    // 4. weights into the learner's host (against the service's direction)
    put(&weights_key, vec![0u8; 64]);
    // 5. shorter than a rollout header (the tunnel's relay cannot even split it)
    put(&rollouts_key, vec![1u8; 10]);
    // 6. well-formed but NaN everywhere: it arrives and the receiver's validation rejects it
    let nan: Vec<u8> = (0..layout.payload_len())
        .flat_map(|_| f32::NAN.to_ne_bytes())
        .collect();
    put(&rollouts_key, sample(&header(0), nan));

    let ctx = ValidationContext {
        layout,
        action: spec.action,
        num_actors: 1,
        current_policy_version: 0,
        learner_start_unix_ms: 1000,
        bounds: ValueBounds {
            obs_low: vec![f32::NEG_INFINITY; 4],
            obs_high: vec![f32::INFINITY; 4],
            reward_low: f32::NEG_INFINITY,
            reward_high: f32::INFINITY,
            max_episode_steps: 500,
        },
    };
    let mut got = Vec::new();
    let until = Instant::now() + Duration::from_secs(3);
    while Instant::now() < until {
        if let Some(r) = rollouts.receive(&ctx).unwrap() {
            got.push(r);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(
        got.len(),
        1,
        "exactly the well-formed rollout arrives: {got:?}"
    );
    assert!(
        matches!(
            got[0],
            Received::Rejected(proxima_protocol::Rejection::NonFinite)
        ),
        "and is rejected by the learner's validation: {:?}",
        got[0]
    );

    stop.store(true, Ordering::Relaxed);
    let exit = bridge.join().unwrap().unwrap();
    assert_eq!(exit, BridgeExit::Stopped);
    let text = std::fs::read_to_string(&stats).unwrap();
    let _ = std::fs::remove_file(&stats);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let refused = &v["refused"];
    assert_eq!(refused["rollout size"], 1, "{text}");
    assert_eq!(refused["size"], 1, "{text}");
    assert_eq!(refused["actor id"], 1, "{text}");
    assert_eq!(refused["direction"], 1, "{text}");
    assert_eq!(refused["malformed"], 1, "{text}");
    drop(rollouts);
    drop(spec_pub);
    drop(node);
    let _ = peer.close().wait();
    let _ = proxima_protocol::remove_run_files(&run);
    let root = proxima_protocol::run_root_in(&run, Some(domain));
    let _ = std::fs::remove_dir_all(root);
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if e.file_name()
            .to_string_lossy()
            .starts_with(&proxima_protocol::shm_prefix_in(&run, Some(domain)))
        {
            let _ = std::fs::remove_file(e.path());
        }
    }
}
