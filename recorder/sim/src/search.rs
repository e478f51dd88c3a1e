//! Searches over the action space on the simulated rig's ground truth, to show the landscape
//! holds the paper's solutions: a grid over the four parameters that decide a thumbaround (m1's
//! retraction, m2's push, the catch delay and the grasp offset), and an adaptive (1+1)
//! evolution strategy over all eight from the hand-crafted initial action. The benchmark
//! `softspin-record-bench search` and the tests use them; the real optimiser is CMA-ES in the
//! analysis crate, which sees only the camera.

use rayon::prelude::*;

use super::evaluate;
use super::objects::ObjectSpec;
use softspin_recorder::rig::RigError;
use softspin_schemas::action::{Action, SearchSpace, VectorError};
use softspin_schemas::rng::SplitMix64;

/// Why a search stopped.
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    /// The simulated rig refused a trial.
    #[error("simulated trial failed: {0}")]
    Rig(#[from] RigError),
    /// A search vector was not an action (a bug in the search's bounds).
    #[error("search vector is not an action: {0}")]
    Vector(#[from] VectorError),
}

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
pub fn successes(
    object: &ObjectSpec,
    action: &Action,
    first_seed: u64,
    n: u64,
) -> Result<usize, RigError> {
    let outcomes: Vec<bool> = (first_seed..first_seed + n)
        .into_par_iter()
        .map(|s| evaluate(object, action, s).map(|o| o.success))
        .collect::<Result<_, _>>()?;
    Ok(outcomes.into_iter().filter(|&s| s).count())
}

/// Score of an action: successes dominate; rotation while held (up to one turn) and staying in
/// the hand give partial credit so the search can climb towards the first success.
pub fn score(object: &ObjectSpec, action: &Action, seeds: u64) -> Result<f64, RigError> {
    let parts: Vec<f64> = (0..seeds)
        .into_par_iter()
        .map(|s| {
            let o = evaluate(object, action, 1000 + s)?;
            let turn = o.held_rotation_turns.clamp(-1.0, 1.0);
            Ok(f64::from(u8::from(o.success)) * 2.0 + turn - if o.dropped { 0.5 } else { 0.0 })
        })
        .collect::<Result<_, RigError>>()?;
    Ok(parts.iter().sum::<f64>() / seeds as f64)
}

/// Runs the search from [`Action::INITIAL`].
pub fn search(object: &ObjectSpec, config: &SearchConfig) -> Result<SearchResult, SearchError> {
    let (lo, hi) = config.space.bounds();
    let mut rng = SplitMix64::new(config.rng_seed);
    let mut x = Action::INITIAL.to_vector(config.space);
    let mut step: Vec<f64> = lo
        .iter()
        .zip(&hi)
        .map(|(l, h)| (h - l) * config.initial_step)
        .collect();
    let to_action = |v: &[f64]| Action::from_vector(v, config.space);
    let mut fx = score(object, &to_action(&x)?, config.seeds_per_candidate)?;
    let mut trials = config.seeds_per_candidate as usize;
    for _ in 0..config.iterations {
        let y: Vec<f64> = x
            .iter()
            .zip(&step)
            .zip(lo.iter().zip(&hi))
            .map(|((xi, si), (l, h))| (xi + si * rng.normal()).clamp(*l, *h))
            .collect();
        let fy = score(object, &to_action(&y)?, config.seeds_per_candidate)?;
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
    Ok(SearchResult {
        action: to_action(&x)?,
        score: fx,
        trials,
    })
}

/// The grid: m1's retraction (servo 0), m2's push (servo 2), catch delay and grasp offset; the
/// other four servos stay at the initial action's 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Servo 0 values, degrees.
    pub m1_retract_deg: Vec<f64>,
    /// Servo 2 values, degrees.
    pub m2_push_deg: Vec<f64>,
    /// Catch delays, seconds.
    pub catch_delay_secs: Vec<f64>,
    /// Grasp offsets, millimetres.
    pub grasp_offset_mm: Vec<f64>,
}

impl Default for Grid {
    fn default() -> Self {
        Grid {
            m1_retract_deg: vec![-20.0, -17.0, -14.0],
            m2_push_deg: vec![12.0, 14.0, 16.0, 18.0, 20.0],
            catch_delay_secs: vec![0.1, 0.2, 0.3, 0.4, 0.5],
            grasp_offset_mm: (-8..=8).map(|i| f64::from(i) * 4.0).collect(),
        }
    }
}

/// Result of a grid search.
#[derive(Debug, Clone, PartialEq)]
pub struct GridResult {
    /// Best action and its successes out of 10 held-out trials.
    pub best: (Action, usize),
    /// Every re-checked action with its successes out of 10, best first.
    pub checked: Vec<(Action, usize)>,
    /// Grid points.
    pub points: usize,
    /// Trials simulated.
    pub trials: usize,
}

/// Grid search: every point scored on `screen_seeds` trials, the best `recheck` points then
/// judged by successes on 10 held-out trials (seeds 0..10).
pub fn grid_search(
    object: &ObjectSpec,
    grid: &Grid,
    screen_seeds: u64,
    recheck: usize,
) -> Result<GridResult, RigError> {
    let mut points = Vec::new();
    for &a1 in &grid.m1_retract_deg {
        for &a2 in &grid.m2_push_deg {
            for &d in &grid.catch_delay_secs {
                for &g in &grid.grasp_offset_mm {
                    let mut a = Action::INITIAL;
                    a.servo_deltas_deg = [a1, 0.0, a2, 0.0, 0.0, 0.0];
                    a.catch_delay_secs = d;
                    a.grasp_offset_mm = g;
                    points.push(a);
                }
            }
        }
    }
    let mut scored: Vec<(f64, usize)> = points
        .par_iter()
        .enumerate()
        .map(|(i, a)| score(object, a, screen_seeds).map(|s| (s, i)))
        .collect::<Result<_, _>>()?;
    // Best first; ties keep grid order so the result is deterministic.
    scored.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
    let mut checked: Vec<(Action, usize)> = scored
        .iter()
        .take(recheck)
        .map(|&(_, i)| successes(object, &points[i], 0, 10).map(|k| (points[i], k)))
        .collect::<Result<_, _>>()?;
    checked.sort_by_key(|c| std::cmp::Reverse(c.1));
    let best = checked.first().copied().unwrap_or((Action::INITIAL, 0));
    Ok(GridResult {
        best,
        trials: points.len() * screen_seeds as usize + checked.len() * 10,
        points: points.len(),
        checked,
    })
}
