//! `softspin-record hand --rig RIG.toml --deltas-deg a,b,c,d,e,f [--hold-s T]`: moves the
//! hand by the deltas from neutral, holds, moves back to neutral, and reports what the servos
//! reached, for bring-up of a new hand or a new rig file.

use std::time::{Duration, Instant};

use softspin_schemas::action::SERVO_COUNT;

use crate::hand::driver::DynamixelHand;
use crate::hand::error::HandError;

/// What a bring-up move saw.
#[derive(Debug, Clone, PartialEq)]
pub struct BringUpReport {
    /// The deltas asked for, degrees from neutral.
    pub targets_deg: [f64; SERVO_COUNT],
    /// Present positions at the end of the hold, degrees from neutral.
    pub reached_deg: [f64; SERVO_COUNT],
    /// Present positions after moving back and settling, degrees from neutral.
    pub returned_deg: [f64; SERVO_COUNT],
    /// State reads made.
    pub reads: usize,
}

impl BringUpReport {
    /// One line per servo: target, reached, back.
    pub fn lines(&self, ids: &[u8]) -> Vec<String> {
        (0..SERVO_COUNT)
            .map(|i| {
                format!(
                    "servo {}: target {:+.1} deg, reached {:+.1} deg, back at {:+.1} deg",
                    ids.get(i).copied().unwrap_or(i as u8),
                    self.targets_deg[i],
                    self.reached_deg[i],
                    self.returned_deg[i]
                )
            })
            .collect()
    }
}

fn hold(hand: &mut DynamixelHand, duration: Duration, reads: &mut usize) -> Result<(), HandError> {
    let until = Instant::now() + duration;
    while Instant::now() < until {
        if hand.poll_state()?.is_some() {
            *reads += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

/// Checks both goals, moves to `deltas_deg`, holds `hold_time` (reading state), moves back
/// to neutral, settles for `settle_time`, and turns torque off. Nothing moves when a delta is
/// beyond a limit.
pub fn move_and_return(
    hand: &mut DynamixelHand,
    deltas_deg: &[f64; SERVO_COUNT],
    hold_time: Duration,
    settle_time: Duration,
) -> Result<BringUpReport, HandError> {
    let neutral = [0.0; SERVO_COUNT];
    hand.check_targets(deltas_deg)?;
    hand.check_targets(&neutral)?;
    let mut reads = 0;
    hand.send_goals(deltas_deg)?;
    hold(hand, hold_time, &mut reads)?;
    let reached = hand.latest_samples();
    hand.send_goals(&neutral)?;
    hold(hand, settle_time, &mut reads)?;
    let returned = hand.latest_samples();
    hand.torque_off()?;
    Ok(BringUpReport {
        targets_deg: *deltas_deg,
        reached_deg: reached.map(|s| s.position_deg),
        returned_deg: returned.map(|s| s.position_deg),
        reads,
    })
}
