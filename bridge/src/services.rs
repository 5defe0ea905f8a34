//! The six services of a run, as the bridge sees them: what each is called, its pattern, and
//! which way its traffic may cross between hosts.

use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use iceoryx2::service::static_config::StaticConfig;
use proxima_protocol::services::names;

use crate::backend::Side;

/// One of the run's services (every one is publish-subscribe or event, which is what the
/// 0.9.3 tunnel carries).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum RunService {
    /// `proxima/run_spec` (pub-sub): learner → actors.
    RunSpec,
    /// `proxima/weights` (pub-sub): learner → actors.
    Weights,
    /// `proxima/control` (pub-sub): learner → actors.
    Control,
    /// `proxima/weights_ready` (event): learner → actors.
    WeightsReady,
    /// `proxima/rollouts` (pub-sub): actors → learner.
    Rollouts,
    /// `proxima/rollout_ready` (event): actors → learner.
    RolloutReady,
}

impl RunService {
    /// Every service of a run.
    pub const ALL: [RunService; 6] = [
        RunService::RunSpec,
        RunService::Weights,
        RunService::Control,
        RunService::WeightsReady,
        RunService::Rollouts,
        RunService::RolloutReady,
    ];

    /// The iceoryx2 service name.
    pub fn name(self) -> &'static str {
        match self {
            RunService::RunSpec => names::RUN_SPEC,
            RunService::Weights => names::WEIGHTS,
            RunService::Control => names::CONTROL,
            RunService::WeightsReady => names::WEIGHTS_READY,
            RunService::Rollouts => names::ROLLOUTS,
            RunService::RolloutReady => names::ROLLOUT_READY,
        }
    }

    /// Whether it is an event service (else publish-subscribe).
    pub fn is_event(self) -> bool {
        matches!(self, RunService::WeightsReady | RunService::RolloutReady)
    }

    /// Whether its traffic flows from the learner to the actors.
    pub fn from_learner(self) -> bool {
        !matches!(self, RunService::Rollouts | RunService::RolloutReady)
    }

    /// Whether a bridge on `side` sends this service's local traffic to the other hosts: the
    /// learner's host sends what the learner publishes, another host what its actors publish.
    /// The other direction is never carried (an actor's rollouts of the learner's host stay
    /// there; nobody on another host may publish weights into the learner's host).
    pub fn outgoing(self, side: Side) -> bool {
        match side {
            Side::Learner => self.from_learner(),
            Side::Remote => !self.from_learner(),
        }
    }

    /// Whether a bridge on `side` takes this service's traffic in from the other hosts.
    pub fn incoming(self, side: Side) -> bool {
        !self.outgoing(side)
    }

    /// The run service a static config describes: the name and the messaging pattern must
    /// both be one of the run's; anything else is `None` (and never tunneled).
    pub fn of(config: &StaticConfig) -> Option<RunService> {
        let name = config.name().as_str();
        let service = RunService::ALL.into_iter().find(|s| s.name() == name)?;
        let pattern_fits = match config.messaging_pattern() {
            MessagingPattern::PublishSubscribe(_) => !service.is_event(),
            MessagingPattern::Event(_) => service.is_event(),
            _ => false,
        };
        pattern_fits.then_some(service)
    }

    /// Short name for logs.
    pub fn short(self) -> &'static str {
        match self {
            RunService::RunSpec => "run_spec",
            RunService::Weights => "weights",
            RunService::Control => "control",
            RunService::WeightsReady => "weights_ready",
            RunService::Rollouts => "rollouts",
            RunService::RolloutReady => "rollout_ready",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_service_flows_one_way() {
        for s in RunService::ALL {
            assert_ne!(s.outgoing(Side::Learner), s.outgoing(Side::Remote), "{s:?}");
            assert_eq!(s.outgoing(Side::Learner), s.incoming(Side::Remote), "{s:?}");
        }
        assert!(RunService::Rollouts.incoming(Side::Learner));
        assert!(RunService::Weights.incoming(Side::Remote));
        assert!(!RunService::Weights.incoming(Side::Learner));
    }
}
