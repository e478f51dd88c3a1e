//! The paper's objective from the per-frame state: rotation about the camera z axis counted
//! while the object is held, the fall penalty, and the success label.
//!
//! The paper prints the same indicator `1[|p_t| > n]` in both terms, but its text says the
//! penalty is for frames where the object is away from the fingers, so here
//! `p_fall = (1/T) sum_t 1[|p_t| <= n]`: with the printed form, holding the object would be
//! penalised and dropping it rewarded.

use std::f64::consts::{PI, TAU};

/// What the pipeline knows of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameState {
    /// More than `n` box-filtered points.
    pub held: bool,
    /// Oriented axis angle about the camera z axis, radians in (-pi, pi], when estimated.
    pub theta_z_rad: Option<f64>,
}

/// The objective's terms for one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct RewardTerms {
    /// `r_rot`: counted rotation, turns.
    pub r_rot: f64,
    /// `p_fall`: fraction of frames not held.
    pub p_fall: f64,
    /// `r = r_rot - lambda * p_fall`.
    pub reward: f64,
    /// At least `success_min_turns` counted and held in the last frame.
    pub success: bool,
    /// theta_z unwrapped over the trial (from the first estimate), radians, per frame.
    pub theta_z_unwrapped_rad: Vec<Option<f64>>,
}

/// Wraps an angle difference into (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI { r + TAU } else { r }
}

/// Computes the terms. The increment of frame `t` is theta_z's wrapped change since the last
/// frame with an estimate; it counts towards `r_rot` when frame `t` is held.
pub fn reward(states: &[FrameState], lambda: f64, success_min_turns: f64) -> RewardTerms {
    let t_total = states.len().max(1) as f64;
    let mut r_rot_rad = 0.0;
    let mut last: Option<f64> = None;
    let mut unwrapped = 0.0;
    let mut out = Vec::with_capacity(states.len());
    let mut not_held = 0usize;
    for s in states {
        if !s.held {
            not_held += 1;
        }
        match (s.theta_z_rad, last) {
            (Some(th), Some(prev)) => {
                let d = wrap(th - prev);
                unwrapped += d;
                if s.held {
                    r_rot_rad += d;
                }
                last = Some(th);
                out.push(Some(unwrapped));
            }
            (Some(th), None) => {
                last = Some(th);
                out.push(Some(unwrapped));
            }
            (None, _) => out.push(None),
        }
    }
    let r_rot = r_rot_rad / TAU;
    let p_fall = not_held as f64 / t_total;
    let held_at_end = states.last().is_some_and(|s| s.held);
    RewardTerms {
        r_rot,
        p_fall,
        reward: r_rot - lambda * p_fall,
        success: held_at_end && r_rot >= success_min_turns,
        theta_z_unwrapped_rad: out,
    }
}
