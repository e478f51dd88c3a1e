//! The trial procedure as a timeline (paper, Fig. 3): reset, grasp at offset g, pre-spin pose,
//! spin by s, wait d, catch with m1's inverse deltas, hold, release.

use softspin_schemas::softspin::TrialPhase;

use softspin_schemas::action::{Action, SERVO_COUNT};

/// Durations of the procedure's fixed parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeline {
    /// Time held in the pre-spin pose before the spin starts, seconds (the first frames show
    /// the object at rest, for the marker search).
    pub pre_spin_hold_secs: f64,
    /// Duration of the spin motion, seconds; the catch delay counts from its end.
    pub spin_secs: f64,
    /// Time from the catch to the end of the hold, at least, seconds.
    pub min_hold_secs: f64,
    /// Whole recorded trial, seconds.
    pub duration_secs: f64,
    /// Servo state and arm pose sampling period, seconds.
    pub control_period_secs: f64,
}

impl Default for Timeline {
    fn default() -> Self {
        Timeline {
            pre_spin_hold_secs: 0.5,
            spin_secs: 0.2,
            min_hold_secs: 1.0,
            duration_secs: 4.0,
            control_period_secs: 0.01,
        }
    }
}

/// One entry of the timeline: at `time_ns`, enter `phase` and (optionally) command servos.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Nanoseconds from the trial start.
    pub time_ns: u64,
    /// Phase entered.
    pub phase: TrialPhase,
    /// Servo goals to send, degrees relative to neutral.
    pub targets_deg: Option<[f64; SERVO_COUNT]>,
}

/// Converts seconds to nanoseconds (rounded; negative clamps to 0).
pub fn ns(secs: f64) -> u64 {
    (secs.max(0.0) * 1e9).round() as u64
}

/// The timeline of one trial. Pre-spin servo angles are the neutral 0 degrees; the spin adds
/// `s`; the catch moves only m1 by the inverse of its spin deltas.
pub fn schedule(action: &Action, timeline: &Timeline) -> Vec<Step> {
    let pre = [0.0; SERVO_COUNT];
    let spin = action.servo_deltas_deg;
    let mut catch = spin;
    catch[0] -= spin[0];
    catch[1] -= spin[1];
    let t_spin = timeline.pre_spin_hold_secs;
    let t_wait = t_spin + timeline.spin_secs;
    let t_catch = t_wait + action.catch_delay_secs;
    let t_hold = (t_catch + 0.2).min(timeline.duration_secs);
    vec![
        Step {
            time_ns: 0,
            phase: TrialPhase::Reset,
            targets_deg: None,
        },
        Step {
            time_ns: 0,
            phase: TrialPhase::Grasp,
            targets_deg: Some(pre),
        },
        Step {
            time_ns: 0,
            phase: TrialPhase::PreSpin,
            targets_deg: None,
        },
        Step {
            time_ns: ns(t_spin),
            phase: TrialPhase::Spin,
            targets_deg: Some(spin),
        },
        Step {
            time_ns: ns(t_wait),
            phase: TrialPhase::Wait,
            targets_deg: None,
        },
        Step {
            time_ns: ns(t_catch),
            phase: TrialPhase::Catch,
            targets_deg: Some(catch),
        },
        Step {
            time_ns: ns(t_hold),
            phase: TrialPhase::Hold,
            targets_deg: None,
        },
        Step {
            time_ns: ns(timeline.duration_secs),
            phase: TrialPhase::Release,
            targets_deg: None,
        },
    ]
}
