//! The real rigs' shared trial mechanics: a real-time clock whose 0 is the trial's start, and
//! the hand's part of starting a trial and polling its state, used alike by
//! [`crate::HandOnlyRig`] and [`crate::RealRig`].

use std::time::{Duration, Instant};

use softspin_recorder::rig::{HandState, RigError};
use softspin_recorder::schedule::Step;
use softspin_schemas::action::SERVO_COUNT;

use crate::hand::driver::DynamixelHand;

/// Real time, nanoseconds from the current trial's start (or from the rig's opening before the
/// first trial).
#[derive(Debug, Clone, Copy)]
pub(crate) struct TrialClock {
    epoch: Instant,
}

impl TrialClock {
    /// A clock whose 0 is now.
    pub(crate) fn new() -> TrialClock {
        TrialClock {
            epoch: Instant::now(),
        }
    }

    /// `at` as nanoseconds on this clock (0 before its start).
    pub(crate) fn ns_at(&self, at: Instant) -> u64 {
        u64::try_from(at.saturating_duration_since(self.epoch).as_nanos()).unwrap_or(u64::MAX)
    }

    /// Now, nanoseconds on this clock.
    pub(crate) fn now_ns(&self) -> u64 {
        self.ns_at(Instant::now())
    }

    /// Sleeps until `time_ns` on this clock (returns at once when it has passed).
    pub(crate) fn sleep_until_ns(&self, time_ns: u64) {
        let at = self.epoch + Duration::from_nanos(time_ns);
        if let Some(wait) = at.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }

    /// Starts a trial: checks its goals against the servo limits, sets the clock's 0 to now,
    /// and keeps the bus free for the goals' times.
    pub(crate) fn start_trial(
        &mut self,
        hand: &mut DynamixelHand,
        steps: &[Step],
    ) -> Result<(), RigError> {
        hand.check_steps(steps).map_err(RigError::from)?;
        self.epoch = Instant::now();
        hand.reserve_schedule(self.epoch, steps);
        Ok(())
    }

    /// A bus read when one is due at the servo-state rate and fits before the next goal,
    /// stamped on this clock when its instruction was sent; only the servos that answered it.
    pub(crate) fn poll_hand(
        &self,
        hand: &mut DynamixelHand,
    ) -> Result<Option<HandState>, RigError> {
        let Some(reading) = hand.poll_state().map_err(RigError::from)? else {
            return Ok(None);
        };
        let mut samples = [None; SERVO_COUNT];
        for (i, sample) in samples.iter_mut().enumerate() {
            if reading.fresh[i] {
                *sample = Some(reading.samples[i]);
            }
        }
        Ok(Some(HandState {
            time_ns: self.ns_at(reading.sent_at),
            samples,
        }))
    }
}
