//! The run check of a joining bridge ([`proxima_bridge::preflight`]) against stand-ins of the
//! learner's host: a plain Zenoh session on 127.0.0.1 that holds the liveliness token a
//! learner's bridge of another run, or of another protocol version, would hold.

use std::time::Duration;

use proxima_bridge::{preflight, BridgeOptions, Preflight, Role};
use proxima_protocol::PROTOCOL_VERSION;
use zenoh::Wait;

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

/// A Zenoh peer listening on `port` and holding `token` (no namespace, as the learner's
/// bridge's token looks from outside its run).
fn stand_in(port: u16, token: &str) -> (zenoh::Session, zenoh::liveliness::LivelinessToken) {
    let cfg = zenoh::Config::from_json5(&format!(
        r#"{{ mode: "peer", listen: {{ endpoints: ["tcp/127.0.0.1:{port}"] }},
             scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
             transport: {{ shared_memory: {{ enabled: false }} }} }}"#
    ))
    .unwrap();
    let session = zenoh::open(cfg).wait().unwrap();
    let t = session
        .liveliness()
        .declare_token(token.to_string())
        .wait()
        .unwrap();
    (session, t)
}

fn joiner(run: &str, port: u16) -> BridgeOptions {
    let mut o = BridgeOptions::new(
        run,
        Role::Join {
            endpoints: vec![format!("tcp/127.0.0.1:{port}")],
            num_actors: 1,
            actor_id_base: None,
        },
    );
    o.host = "joiner".into();
    o
}

#[test]
fn another_protocol_version_is_refused_with_both_versions() {
    let port = free_port();
    let other = PROTOCOL_VERSION + 7;
    let (_s, _t) = stand_in(
        port,
        &format!("proxima/rc1/p{other}/bridge/learner/gpu/abc"),
    );
    let got = preflight(&joiner("rc1", port), Duration::from_secs(20)).unwrap();
    let Preflight::Refused(why) = got else {
        panic!("not refused: {got:?}");
    };
    assert!(
        why.contains(&format!("protocol {other}"))
            && why.contains(&format!("protocol {PROTOCOL_VERSION}")),
        "{why}"
    );
}

#[test]
fn another_run_is_refused_with_both_names() {
    let port = free_port();
    let (_s, _t) = stand_in(
        port,
        &format!("proxima/theirs/p{PROTOCOL_VERSION}/bridge/learner/gpu/abc"),
    );
    let got = preflight(&joiner("ours", port), Duration::from_secs(20)).unwrap();
    let Preflight::Refused(why) = got else {
        panic!("not refused: {got:?}");
    };
    assert!(
        why.contains("serves run 'theirs'") && why.contains("run 'ours'"),
        "{why}"
    );
}

#[test]
fn the_right_run_matches_and_nothing_is_unreachable() {
    let port = free_port();
    let (_s, _t) = stand_in(
        port,
        &format!("proxima/rc3/p{PROTOCOL_VERSION}/bridge/learner/gpu/abc"),
    );
    let got = preflight(&joiner("rc3", port), Duration::from_secs(20)).unwrap();
    assert_eq!(
        got,
        Preflight::Matched {
            learner_host: "gpu".into()
        }
    );
    let nobody = free_port();
    let got = preflight(&joiner("rc3", nobody), Duration::from_secs(2)).unwrap();
    assert!(matches!(got, Preflight::Unreachable(_)), "{got:?}");
}
