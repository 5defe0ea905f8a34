//! When the learner asks its actors for more rollouts of the version they hold.
//!
//! Every actor publishes a fixed number of rollouts per weights version (the run spec's
//! `segments_per_version`), sized so that all `num_actors` together fill a batch. When an
//! actor or a whole host is gone, or a rollout was lost on its way through the tunnel, the
//! actors that remain have published their share and wait for new weights, while the
//! learner waits for the rest of the batch: the run would hang. [`RefillClock`] notices the
//! batch has stopped filling (no rollout for several times the longest quiet gap of the last
//! gather that filled on its own) and says when to send a refill request
//! ([`proxima_protocol::COMMAND_REFILL`]); each one lets every waiting actor publish another
//! share of the version it holds.
//!
//! A refill is harmless when it was not needed: only actors that have published their whole
//! share of the current version act on it, and their extra rollouts are trained on (or
//! dropped as stale) like any other. Synchronous runs wait longer before asking, because a
//! refill lets a fast actor stand in for a slow one, and then the batch, and so the weights,
//! depend on timing.

use std::time::{Duration, Instant};

/// The longest wait before a refill, and the wait before the first batch is known.
pub const MAX_WAIT: Duration = Duration::from_secs(2);
/// The shortest wait before a refill in an asynchronous run.
pub const ASYNC_FLOOR: Duration = Duration::from_millis(100);
/// The shortest wait before a refill in a synchronous run.
pub const SYNC_FLOOR: Duration = Duration::from_millis(500);
/// How many times the usual longest gap a batch may stay quiet before the refill.
pub const GAP_FACTOR: u32 = 4;

/// Tracks the quiet gaps between rollouts while a batch is gathered.
#[derive(Debug, Clone)]
pub struct RefillClock {
    floor: Duration,
    /// The longest gap of the last gather that filled without a refill.
    usual_gap: Option<Duration>,
    /// The longest gap so far in this gather, before any refill.
    gather_max_gap: Duration,
    quiet_since: Instant,
    last_refill: Option<Instant>,
    refilled_this_gather: bool,
}

impl RefillClock {
    pub fn new(synchronous: bool, now: Instant) -> Self {
        Self {
            floor: if synchronous { SYNC_FLOOR } else { ASYNC_FLOOR },
            usual_gap: None,
            gather_max_gap: Duration::ZERO,
            quiet_since: now,
            last_refill: None,
            refilled_this_gather: false,
        }
    }

    /// How long a gather may stay quiet before a refill.
    pub fn wait(&self) -> Duration {
        match self.usual_gap {
            None => MAX_WAIT,
            Some(gap) => (gap * GAP_FACTOR).clamp(self.floor, MAX_WAIT),
        }
    }

    /// A batch starts to be gathered (the quiet gap counts from here, not from the last
    /// rollout, which came before the update).
    pub fn start_gather(&mut self, now: Instant) {
        self.quiet_since = now;
        self.gather_max_gap = Duration::ZERO;
        self.last_refill = None;
        self.refilled_this_gather = false;
    }

    /// A rollout (valid or not: its sender is alive) arrived.
    pub fn rollout_arrived(&mut self, now: Instant) {
        if !self.refilled_this_gather {
            self.gather_max_gap = self.gather_max_gap.max(now - self.quiet_since);
        }
        self.quiet_since = now;
    }

    /// Whether a refill is due now, the batch being short: quiet for [`Self::wait`] since
    /// the last rollout and since the last refill. When it is, the refill is taken as sent.
    pub fn refill_due(&mut self, now: Instant) -> bool {
        let wait = self.wait();
        let quiet = now - self.quiet_since >= wait;
        let spaced = self.last_refill.is_none_or(|t| now - t >= wait);
        if quiet && spaced {
            self.last_refill = Some(now);
            self.refilled_this_gather = true;
        }
        quiet && spaced
    }

    /// The batch is full: a gather that filled on its own teaches the usual gap; one that
    /// needed a refill keeps the previous one (its gaps include the waits for refills).
    pub fn end_gather(&mut self) {
        if !self.refilled_this_gather {
            self.usual_gap = Some(self.gather_max_gap);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn before_any_batch_the_wait_is_the_longest() {
        let t0 = Instant::now();
        let mut clock = RefillClock::new(false, t0);
        clock.start_gather(t0);
        assert!(!clock.refill_due(t0 + MAX_WAIT - MS));
        assert!(clock.refill_due(t0 + MAX_WAIT));
    }

    #[test]
    fn the_wait_is_four_usual_gaps_within_the_floor_and_the_ceiling() {
        let t0 = Instant::now();
        let mut clock = RefillClock::new(false, t0);
        clock.start_gather(t0);
        clock.rollout_arrived(t0 + 10 * MS);
        clock.rollout_arrived(t0 + 40 * MS); // the longest gap: 30 ms
        clock.rollout_arrived(t0 + 45 * MS);
        clock.end_gather();
        assert_eq!(clock.wait(), 120 * MS);

        let t1 = t0 + 500 * MS;
        clock.start_gather(t1);
        clock.rollout_arrived(t1 + MS);
        clock.end_gather();
        assert_eq!(clock.wait(), ASYNC_FLOOR, "4 ms is raised to the floor");

        let t2 = t1 + 500 * MS;
        clock.start_gather(t2);
        clock.rollout_arrived(t2 + 900 * MS);
        clock.end_gather();
        assert_eq!(clock.wait(), MAX_WAIT, "3.6 s is cut to the ceiling");
    }

    #[test]
    fn a_synchronous_run_waits_at_least_half_a_second() {
        let t0 = Instant::now();
        let mut clock = RefillClock::new(true, t0);
        clock.start_gather(t0);
        clock.rollout_arrived(t0 + MS);
        clock.end_gather();
        assert_eq!(clock.wait(), SYNC_FLOOR);
    }

    #[test]
    fn refills_repeat_only_after_another_wait_and_do_not_teach_the_gap() {
        let t0 = Instant::now();
        let mut clock = RefillClock::new(false, t0);
        clock.start_gather(t0);
        clock.rollout_arrived(t0 + 25 * MS);
        clock.end_gather();
        assert_eq!(clock.wait(), 100 * MS);

        let t1 = t0 + 200 * MS;
        clock.start_gather(t1);
        clock.rollout_arrived(t1 + 5 * MS);
        assert!(!clock.refill_due(t1 + 104 * MS), "quiet for 99 ms");
        assert!(clock.refill_due(t1 + 105 * MS));
        assert!(
            !clock.refill_due(t1 + 150 * MS),
            "a refill was sent 45 ms ago"
        );
        assert!(clock.refill_due(t1 + 205 * MS));
        // Rollouts after the refill: their long gap is not the usual one.
        clock.rollout_arrived(t1 + 300 * MS);
        clock.end_gather();
        assert_eq!(clock.wait(), 100 * MS);
    }

    #[test]
    fn the_gap_counts_from_the_start_of_the_gather() {
        let t0 = Instant::now();
        let mut clock = RefillClock::new(false, t0);
        clock.start_gather(t0);
        clock.rollout_arrived(t0 + 10 * MS);
        clock.end_gather();
        // The update takes a second; the new gather's quiet gap starts after it.
        let t1 = t0 + 1010 * MS;
        clock.start_gather(t1);
        assert!(!clock.refill_due(t1 + 50 * MS));
        assert!(clock.refill_due(t1 + 100 * MS));
    }
}
