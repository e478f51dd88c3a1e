//! A simple search over the action space on the simulated rig's ground truth: an adaptive
//! (1+1) evolution strategy from the hand-crafted initial action. It shows the landscape has
//! the paper's solutions (the benchmark `softspin-record-bench search` and the tests use it);
//! the real optimiser is CMA-ES in the analysis crate, which sees only the camera.

use rayon::prelude::*;

use super::objects::ObjectSpec;
use super::rng::SplitMix64;
use super::evaluate;
use crate::action::{Action, SearchSpace};

/// Search settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchConfig {
    /// Candidate actions tried.
    pub iterations: usize,
    /// Trial seeds each candidate is scored on.
    pub seeds_per_candidate: u64,
    /// Initial step size as a fraction of each parameter's range.
    pub initial_step: f64,
    /// Seed of the search's own random numbers.
    pub rng_seed: u64,
    /// Which parameters may change.
    pub space: SearchSpace,
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig {
            iterations: 300,
            seeds_per_candidate: 4,
            initial_step: 0.15,
            rng_seed: 1,
            space: SearchSpace::Full,
        }
    }
}

/// What the search found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchResult {
    /// Best action.
    pub action: Action,
    /// Its score during the search.
    pub score: f64,
    /// Trials simulated.
    pub trials: usize,
}

/// Ground-truth successes of `action` over seeds `first_seed..first_seed + n`.
pub fn successes(object: &ObjectSpec, action: &Action, first_seed: u64, n: u64) -> usize {
    (first_seed..first_seed + n)
        .into_par_iter()
        .filter(|&s| evaluate(object, action, s).success)
        .count()
}

/// Score of an action: successes dominate; rotation while held (up to one turn) and staying in
/// the hand give partial credit so the search can climb towards the first success.
pub fn score(object: &ObjectSpec, action: &Action, seeds: u64) -> f64 {
    let parts: Vec<f64> = (0..seeds)
        .into_par_iter()
        .map(|s| {
            let o = evaluate(object, action, 1000 + s);
            let turn = o.held_rotation_turns.clamp(-1.0, 1.0);
            f64::from(u8::from(o.success)) * 2.0 + turn - if o.dropped { 0.5 } else { 0.0 }
        })
        .collect();
    parts.iter().sum::<f64>() / seeds as f64
}

/// Runs the search from [`Action::INITIAL`].
pub fn search(object: &ObjectSpec, config: &SearchConfig) -> SearchResult {
    let (lo, hi) = config.space.bounds();
    let mut rng = SplitMix64::new(config.rng_seed);
    let mut x = Action::INITIAL.to_vector(config.space);
    let mut step: Vec<f64> =
        lo.iter().zip(&hi).map(|(l, h)| (h - l) * config.initial_step).collect();
    let to_action = |v: &[f64]| Action::from_vector(v, config.space).unwrap_or(Action::INITIAL);
    let mut fx = score(object, &to_action(&x), config.seeds_per_candidate);
    let mut trials = config.seeds_per_candidate as usize;
    for _ in 0..config.iterations {
        let y: Vec<f64> = x
            .iter()
            .zip(&step)
            .zip(lo.iter().zip(&hi))
            .map(|((xi, si), (l, h))| (xi + si * rng.normal()).clamp(*l, *h))
            .collect();
        let fy = score(object, &to_action(&y), config.seeds_per_candidate);
        trials += config.seeds_per_candidate as usize;
        // The one-fifth success rule: widen after a success, narrow after a failure.
        if fy >= fx {
            x = y;
            fx = fy;
            step.iter_mut().for_each(|s| *s *= 1.5);
        } else {
            step.iter_mut().for_each(|s| *s *= 0.9);
        }
        let floor = 0.01;
        for (s, (l, h)) in step.iter_mut().zip(lo.iter().zip(&hi)) {
            *s = s.clamp((h - l) * floor, (h - l) * 0.5);
        }
    }
    SearchResult { action: to_action(&x), score: fx, trials }
}
