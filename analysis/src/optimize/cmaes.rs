//! CMA-ES with ask/tell (Hansen, "The CMA Evolution Strategy: A Tutorial", 2016): weighted
//! recombination with active (negative) weights, cumulative step-size adaptation, rank-one and
//! rank-mu covariance updates, the tutorial's default constants, an optional box handled as in
//! pycma's `BoundTransform` (a piecewise linear-quadratic map from the unbounded genotype to the
//! box, periodic beyond it), and the usual termination criteria. Every candidate carries an id;
//! `tell` refuses unknown, missing or repeated ids. The whole state, random generator included,
//! serialises to JSON, so a run resumes bit for bit.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use serde::{Deserialize, Serialize};
use softspin_schemas::rng::SplitMix64;

/// Settings of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CmaesConfig {
    /// Initial mean (phenotype: inside the bounds when there are bounds).
    pub x0: Vec<f64>,
    /// Initial step size, in the same units as `x0` (or as a fraction of the box width per
    /// coordinate when `bounds` is set, since the search runs normalised to the box).
    pub sigma0: f64,
    /// Per-coordinate multipliers of `sigma0` (pycma's `CMA_stds`), for coordinates whose
    /// scales differ; a fixed diagonal scaling of every step, kept out of the covariance.
    /// `None` is 1 everywhere.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stds: Option<Vec<f64>>,
    /// Population size; `None` for the default `4 + floor(3 ln n)`.
    pub popsize: Option<usize>,
    /// Box `(lower, upper)`, or none.
    pub bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// Seed of the sampler.
    pub seed: u64,
    /// Stop after this many generations.
    pub max_generations: u64,
    /// Stop when the best and worst f of the last generations differ by less than this.
    pub tol_fun: f64,
    /// Stop when every coordinate's standard deviation is below this (genotype units).
    pub tol_x: f64,
}

impl CmaesConfig {
    /// Defaults for a start point and step size: no bounds, seed 1, tolerances of pycma.
    pub fn new(x0: Vec<f64>, sigma0: f64) -> Self {
        CmaesConfig {
            x0,
            sigma0,
            stds: None,
            popsize: None,
            bounds: None,
            seed: 1,
            max_generations: 100_000,
            tol_fun: 1e-11,
            tol_x: 1e-11,
        }
    }
}

/// One sampled candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Unique id, `g{generation}-c{index}`.
    pub id: String,
    /// The point to evaluate (phenotype: inside the bounds).
    pub x: Vec<f64>,
    /// The sampled genotype (normalised, unbounded) that `tell` ranks.
    pub genotype: Vec<f64>,
}

/// Why a run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Termination {
    /// `max_generations` reached.
    MaxGenerations,
    /// f values stopped changing.
    TolFun,
    /// The distribution shrank below `tol_x`.
    TolX,
    /// The covariance matrix became ill-conditioned (> 1e14).
    ConditionCov,
}

/// A refused `ask` or `tell`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CmaesError {
    /// `tell` named a candidate that was not asked for.
    #[error("candidate {0:?} was not asked for in this generation")]
    UnknownId(String),
    /// `tell` named a candidate twice.
    #[error("candidate {0:?} is told twice")]
    RepeatedId(String),
    /// `tell` left candidates out.
    #[error("no f value for candidate(s) {0:?}")]
    MissingIds(Vec<String>),
    /// An f value is NaN or infinite.
    #[error("f value of candidate {id:?} is {value}, not a finite number")]
    NotFinite {
        /// Candidate id.
        id: String,
        /// The value.
        value: f64,
    },
    /// `ask` was called with candidates still waiting for `tell`.
    #[error("generation {0} was asked for and not told yet")]
    Pending(u64),
    /// The configuration is unusable.
    #[error("invalid CMA-ES configuration: {0}")]
    Config(String),
}

/// The optimiser's whole state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cmaes {
    config: CmaesConfig,
    n: usize,
    lambda: usize,
    mu: usize,
    weights: Vec<f64>,
    mueff: f64,
    cc: f64,
    cs: f64,
    c1: f64,
    cmu: f64,
    damps: f64,
    chi_n: f64,
    /// Mean, genotype space.
    mean: Vec<f64>,
    sigma: f64,
    /// Covariance, row-major n x n.
    cov: Vec<f64>,
    pc: Vec<f64>,
    ps: Vec<f64>,
    generation: u64,
    /// The generation the search last (re)started at: the evolution path's normalisation
    /// counts from it. States saved before restarts existed started at 0.
    #[serde(default)]
    started_at: u64,
    evaluations: u64,
    rng_state: u64,
    pending: Vec<Candidate>,
    /// Best f of each of the last generations (for `TolFun`).
    recent_best: Vec<f64>,
    /// Best point so far (phenotype) and its f.
    best: Option<(Vec<f64>, f64)>,
}

fn transform_coordinate(x: f64, lb: f64, ub: f64) -> f64 {
    // pycma's BoxConstraintsLinQuadTransformation on one coordinate.
    let w = ub - lb;
    let al = (w / 20.0).min(w / 2.0);
    let au = al;
    let mut x = x;
    let start = lb - 2.0 * al - w / 2.0;
    let period = 2.0 * (w + al + au);
    if x < start || x > ub + 2.0 * au + w / 2.0 {
        x -= period * ((x - start) / period).floor();
    }
    if x > ub + au {
        x -= 2.0 * (x - ub - au);
    }
    if x < lb - al {
        x += 2.0 * (lb - al - x);
    }
    if x < lb + al {
        lb + (x - (lb - al)).powi(2) / (4.0 * al)
    } else if x > ub - au {
        ub - (x - (ub + au)).powi(2) / (4.0 * au)
    } else {
        x
    }
}

/// The n x n identity, row-major: the initial covariance.
fn identity(n: usize) -> Vec<f64> {
    let mut m = vec![0.0; n * n];
    for i in 0..n {
        m[i * n + i] = 1.0;
    }
    m
}

/// A genotype that [`transform_coordinate`] maps to `y` (in `[lb, ub]`): the identity inside,
/// the quadratic pieces' inverse near the bounds.
fn untransform_coordinate(y: f64, lb: f64, ub: f64) -> f64 {
    let w = ub - lb;
    let a = (w / 20.0).min(w / 2.0);
    if y < lb + a {
        lb - a + (4.0 * a * (y - lb).max(0.0)).sqrt()
    } else if y > ub - a {
        ub + a - (4.0 * a * (ub - y).max(0.0)).sqrt()
    } else {
        y
    }
}

impl Cmaes {
    /// A run from `config`.
    pub fn new(config: CmaesConfig) -> Result<Cmaes, CmaesError> {
        let n = config.x0.len();
        if n == 0 {
            return Err(CmaesError::Config("x0 is empty".into()));
        }
        if !(config.sigma0.is_finite() && config.sigma0 > 0.0) {
            return Err(CmaesError::Config(format!(
                "sigma0 = {} must be > 0",
                config.sigma0
            )));
        }
        if let Some(stds) = &config.stds
            && (stds.len() != n || stds.iter().any(|v| !(v.is_finite() && *v > 0.0)))
        {
            return Err(CmaesError::Config(format!(
                "stds must be {n} numbers > 0, not {stds:?}"
            )));
        }
        let mut mean = config.x0.clone();
        if let Some((lo, hi)) = &config.bounds {
            if lo.len() != n || hi.len() != n {
                return Err(CmaesError::Config("bounds must have x0's length".into()));
            }
            for i in 0..n {
                let ordered = lo[i] < hi[i];
                if !ordered || config.x0[i] < lo[i] || config.x0[i] > hi[i] {
                    return Err(CmaesError::Config(format!(
                        "x0[{i}] = {} must lie in [{}, {}]",
                        config.x0[i], lo[i], hi[i]
                    )));
                }
                mean[i] = (config.x0[i] - lo[i]) / (hi[i] - lo[i]);
            }
        }
        let nf = n as f64;
        let lambda = config
            .popsize
            .unwrap_or(4 + (3.0 * nf.ln()).floor() as usize)
            .max(2);
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=lambda)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let pos_sum: f64 = raw[..mu].iter().sum();
        let mueff = pos_sum * pos_sum / raw[..mu].iter().map(|w| w * w).sum::<f64>();
        let neg: Vec<f64> = raw[mu..].iter().copied().filter(|w| *w < 0.0).collect();
        let neg_sum: f64 = neg.iter().map(|w| -w).sum();
        let mueff_neg = if neg.is_empty() {
            0.0
        } else {
            neg_sum * neg_sum / neg.iter().map(|w| w * w).sum::<f64>()
        };
        let alpha_cov = 2.0;
        let cc = (4.0 + mueff / nf) / (nf + 4.0 + 2.0 * mueff / nf);
        let cs = (mueff + 2.0) / (nf + mueff + 5.0);
        let c1 = alpha_cov / ((nf + 1.3).powi(2) + mueff);
        let cmu = (1.0 - c1).min(
            alpha_cov * (mueff - 2.0 + 1.0 / mueff)
                / ((nf + 2.0).powi(2) + alpha_cov * mueff / 2.0),
        );
        let damps = 1.0 + 2.0 * (((mueff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + cs;
        let alpha_mu_neg = 1.0 + c1 / cmu;
        let alpha_mueff_neg = 1.0 + 2.0 * mueff_neg / (mueff + 2.0);
        let alpha_posdef_neg = (1.0 - c1 - cmu) / (nf * cmu);
        let neg_scale = alpha_mu_neg.min(alpha_mueff_neg).min(alpha_posdef_neg);
        let weights: Vec<f64> = raw
            .iter()
            .map(|&w| {
                if w >= 0.0 {
                    w / pos_sum
                } else {
                    neg_scale * w / neg_sum.max(1e-300)
                }
            })
            .collect();
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let cov = identity(n);
        Ok(Cmaes {
            rng_state: SplitMix64::new(config.seed).state(),
            sigma: config.sigma0,
            config,
            n,
            lambda,
            mu,
            weights,
            mueff,
            cc,
            cs,
            c1,
            cmu,
            damps,
            chi_n,
            mean,
            cov,
            pc: vec![0.0; n],
            ps: vec![0.0; n],
            generation: 0,
            started_at: 0,
            evaluations: 0,
            pending: Vec::new(),
            recent_best: Vec::new(),
            best: None,
        })
    }

    /// Population size.
    pub fn popsize(&self) -> usize {
        self.lambda
    }

    /// Generations told so far.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// f evaluations told so far.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// Current step size (genotype units).
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Multiplies the step size by `factor` (positive), as pycma's `es.sigma *= factor`:
    /// for a protocol that widens or narrows the search between generations.
    pub fn scale_sigma(&mut self, factor: f64) {
        if factor.is_finite() && factor > 0.0 {
            self.sigma *= factor;
        }
    }

    /// Starts the search afresh from `x0` (a phenotype inside the bounds): the mean moves there,
    /// the step size, covariance and evolution paths return to their initial values. The
    /// generation count, the random generator and the best point so far carry on, so candidate
    /// ids stay unique and a saved run still resumes bit for bit (a local restart, as pycma's
    /// `restart_from_best`). Refused while candidates wait for `tell`.
    pub fn restart_from(&mut self, x0: &[f64]) -> Result<(), CmaesError> {
        self.restart_with_steps(x0, &vec![1.0; self.n])
    }

    /// [`Cmaes::restart_from`] with coordinate `i`'s step `steps[i]` times its initial one (the
    /// covariance starts as `diag(steps²)`): a restart that knows some coordinates better than
    /// the first search did looks closer there and wider elsewhere.
    pub fn restart_with_steps(&mut self, x0: &[f64], steps: &[f64]) -> Result<(), CmaesError> {
        if !self.pending.is_empty() {
            return Err(CmaesError::Pending(self.generation));
        }
        if steps.len() != self.n || steps.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(CmaesError::Config(format!(
                "restart steps must be {} numbers > 0, not {steps:?}",
                self.n
            )));
        }
        if x0.len() != self.n || x0.iter().any(|v| !v.is_finite()) {
            return Err(CmaesError::Config(format!(
                "restart point must be {} finite numbers, not {x0:?}",
                self.n
            )));
        }
        let mut mean = x0.to_vec();
        if let Some((lo, hi)) = &self.config.bounds {
            for i in 0..self.n {
                if x0[i] < lo[i] || x0[i] > hi[i] {
                    return Err(CmaesError::Config(format!(
                        "restart point [{i}] = {} must lie in [{}, {}]",
                        x0[i], lo[i], hi[i]
                    )));
                }
                mean[i] = untransform_coordinate((x0[i] - lo[i]) / (hi[i] - lo[i]), 0.0, 1.0);
            }
        }
        self.mean = mean;
        self.sigma = self.config.sigma0;
        self.cov = identity(self.n);
        for (i, step) in steps.iter().enumerate() {
            self.cov[i * self.n + i] = step * step;
        }
        self.pc = vec![0.0; self.n];
        self.ps = vec![0.0; self.n];
        self.recent_best.clear();
        self.started_at = self.generation;
        Ok(())
    }

    /// The distribution mean as a point to evaluate (phenotype).
    pub fn mean(&self) -> Vec<f64> {
        self.phenotype(&self.mean)
    }

    /// Best point told so far and its f.
    pub fn best(&self) -> Option<(&[f64], f64)> {
        self.best.as_ref().map(|(x, f)| (x.as_slice(), *f))
    }

    /// Candidates asked for and not told yet.
    pub fn pending(&self) -> &[Candidate] {
        &self.pending
    }

    /// Maps a genotype to the point evaluated: the box transform and de-normalisation, or the
    /// identity without bounds.
    pub fn phenotype(&self, genotype: &[f64]) -> Vec<f64> {
        match &self.config.bounds {
            None => genotype.to_vec(),
            Some((lo, hi)) => genotype
                .iter()
                .enumerate()
                .map(|(i, &g)| lo[i] + transform_coordinate(g, 0.0, 1.0) * (hi[i] - lo[i]))
                .collect(),
        }
    }

    /// The fixed per-coordinate scaling of every step ([`CmaesConfig::stds`]).
    fn step_scales(&self) -> DVector<f64> {
        match &self.config.stds {
            Some(s) => DVector::from_column_slice(s),
            None => DVector::from_element(self.n, 1.0),
        }
    }

    fn matrices(&self) -> (DMatrix<f64>, DVector<f64>) {
        let c = DMatrix::from_row_slice(self.n, self.n, &self.cov);
        let eig = SymmetricEigen::new(c);
        let d = eig.eigenvalues.map(|v| v.max(1e-300).sqrt());
        (eig.eigenvectors, d)
    }

    /// Samples the next generation. Refused while the previous one waits for `tell`.
    pub fn ask(&mut self) -> Result<Vec<Candidate>, CmaesError> {
        if !self.pending.is_empty() {
            return Err(CmaesError::Pending(self.generation));
        }
        let (b, d) = self.matrices();
        let mut rng = SplitMix64::from_state(self.rng_state);
        let mean = DVector::from_column_slice(&self.mean);
        let scales = self.step_scales();
        let mut out = Vec::with_capacity(self.lambda);
        for k in 0..self.lambda {
            let z = DVector::from_fn(self.n, |_, _| rng.normal());
            let y = (&b * d.component_mul(&z)).component_mul(&scales);
            let x = &mean + y * self.sigma;
            let genotype: Vec<f64> = x.iter().copied().collect();
            out.push(Candidate {
                id: format!("g{:03}-c{k:02}", self.generation),
                x: self.phenotype(&genotype),
                genotype,
            });
        }
        self.rng_state = rng.state();
        self.pending = out.clone();
        Ok(out)
    }

    /// Tells every pending candidate's f (to be minimised) and updates the distribution.
    pub fn tell(&mut self, results: &[(String, f64)]) -> Result<(), CmaesError> {
        let mut fs: Vec<Option<f64>> = vec![None; self.pending.len()];
        for (id, f) in results {
            let Some(k) = self.pending.iter().position(|c| &c.id == id) else {
                return Err(CmaesError::UnknownId(id.clone()));
            };
            if fs[k].is_some() {
                return Err(CmaesError::RepeatedId(id.clone()));
            }
            if !f.is_finite() {
                return Err(CmaesError::NotFinite {
                    id: id.clone(),
                    value: *f,
                });
            }
            fs[k] = Some(*f);
        }
        let missing: Vec<String> = self
            .pending
            .iter()
            .zip(&fs)
            .filter(|(_, f)| f.is_none())
            .map(|(c, _)| c.id.clone())
            .collect();
        if !missing.is_empty() {
            return Err(CmaesError::MissingIds(missing));
        }
        let fs: Vec<f64> = fs.into_iter().map(|f| f.unwrap_or(f64::INFINITY)).collect();
        let mut order: Vec<usize> = (0..fs.len()).collect();
        // Ties keep sampling order, so the update is deterministic.
        order.sort_by(|&a, &b| fs[a].total_cmp(&fs[b]).then(a.cmp(&b)));
        let best_k = order[0];
        if self.best.as_ref().is_none_or(|(_, f)| fs[best_k] < *f) {
            self.best = Some((self.pending[best_k].x.clone(), fs[best_k]));
        }
        self.update(&order);
        self.recent_best.push(fs[best_k]);
        let keep = 10 + (30.0 * self.n as f64 / self.lambda as f64).ceil() as usize;
        if self.recent_best.len() > keep {
            self.recent_best.remove(0);
        }
        self.evaluations += self.pending.len() as u64;
        self.generation += 1;
        self.pending.clear();
        Ok(())
    }

    fn update(&mut self, order: &[usize]) {
        let n = self.n;
        let (b, d) = self.matrices();
        let c_inv_sqrt = &b * DMatrix::from_diagonal(&d.map(|v| 1.0 / v)) * b.transpose();
        let old_mean = DVector::from_column_slice(&self.mean);
        let scales = self.step_scales();
        // Steps in the covariance's own coordinates: the fixed scaling divided out.
        let ys: Vec<DVector<f64>> = order
            .iter()
            .map(|&k| {
                ((DVector::from_column_slice(&self.pending[k].genotype) - &old_mean) / self.sigma)
                    .component_div(&scales)
            })
            .collect();
        let mut y_w = DVector::zeros(n);
        for (y, w) in ys.iter().zip(&self.weights).take(self.mu) {
            y_w += y * *w;
        }
        let mean = &old_mean + y_w.component_mul(&scales) * self.sigma;
        let mut ps = DVector::from_column_slice(&self.ps);
        ps = ps * (1.0 - self.cs)
            + (&c_inv_sqrt * &y_w) * (self.cs * (2.0 - self.cs) * self.mueff).sqrt();
        let g1 = (self.generation - self.started_at + 1) as f64;
        let ps_norm = ps.norm();
        let hsig = ps_norm / (1.0 - (1.0 - self.cs).powf(2.0 * g1)).sqrt() / self.chi_n
            < 1.4 + 2.0 / (n as f64 + 1.0);
        let hsig_f = if hsig { 1.0 } else { 0.0 };
        let mut pc = DVector::from_column_slice(&self.pc);
        pc = pc * (1.0 - self.cc)
            + &y_w * (hsig_f * (self.cc * (2.0 - self.cc) * self.mueff).sqrt());
        let c = DMatrix::from_row_slice(n, n, &self.cov);
        let sum_w: f64 = self.weights.iter().sum();
        let delta_h = (1.0 - hsig_f) * self.cc * (2.0 - self.cc);
        let mut new_c = &c * (1.0 + self.c1 * delta_h - self.c1 - self.cmu * sum_w)
            + (&pc * pc.transpose()) * self.c1;
        for (i, y) in ys.iter().enumerate() {
            let mut w = self.weights[i];
            if w < 0.0 {
                let norm2 = (&c_inv_sqrt * y).norm_squared().max(1e-300);
                w *= n as f64 / norm2;
            }
            new_c += (y * y.transpose()) * (self.cmu * w);
        }
        // Keep it exactly symmetric.
        let sym = (&new_c + new_c.transpose()) * 0.5;
        self.sigma *= ((self.cs / self.damps) * (ps_norm / self.chi_n - 1.0)).exp();
        self.mean = mean.iter().copied().collect();
        self.ps = ps.iter().copied().collect();
        self.pc = pc.iter().copied().collect();
        self.cov = (0..n * n).map(|k| sym[(k / n, k % n)]).collect();
    }

    /// The first termination criterion that holds, if any.
    pub fn should_stop(&self) -> Option<Termination> {
        if self.generation >= self.config.max_generations {
            return Some(Termination::MaxGenerations);
        }
        let keep = 10 + (30.0 * self.n as f64 / self.lambda as f64).ceil() as usize;
        if self.recent_best.len() >= keep {
            let lo = self
                .recent_best
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min);
            let hi = self
                .recent_best
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            if hi - lo < self.config.tol_fun {
                return Some(Termination::TolFun);
            }
        }
        let n = self.n;
        let scales = self.step_scales();
        let max_sd = (0..n)
            .map(|i| self.cov[i * n + i].sqrt() * scales[i])
            .fold(0.0, f64::max)
            * self.sigma;
        let pc_max = self
            .pc
            .iter()
            .zip(scales.iter())
            .map(|(v, s)| (v * s).abs())
            .fold(0.0, f64::max)
            * self.sigma;
        if max_sd < self.config.tol_x && pc_max < self.config.tol_x {
            return Some(Termination::TolX);
        }
        let (_, d) = self.matrices();
        let (dmin, dmax) = d
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
        if dmax * dmax / (dmin * dmin).max(1e-300) > 1e14 {
            return Some(Termination::ConditionCov);
        }
        None
    }

    /// The state as JSON (everything, the random generator included; floats round-trip
    /// exactly).
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string_pretty(self)
    }

    /// A state saved by [`Cmaes::to_json`].
    pub fn from_json(text: &str) -> Result<Cmaes, serde_json::Error> {
        serde_json::from_str(text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_transform_is_identity_inside_and_stays_in_the_box() {
        assert_eq!(transform_coordinate(0.5, 0.0, 1.0), 0.5);
        for k in -400..400 {
            let x = f64::from(k) * 0.01;
            let y = transform_coordinate(x, 0.0, 1.0);
            assert!((0.0..=1.0).contains(&y), "{x} -> {y}");
        }
        // Continuous at the switch points.
        let eps = 1e-9;
        for x in [0.05, 0.95, -0.05, 1.05] {
            let a = transform_coordinate(x - eps, 0.0, 1.0);
            let b = transform_coordinate(x + eps, 0.0, 1.0);
            assert!((a - b).abs() < 1e-6, "jump at {x}: {a} vs {b}");
        }
    }

    #[test]
    fn the_inverse_box_transform_gives_back_every_point_of_the_box() {
        for k in 0..=1000 {
            let y = f64::from(k) * 0.001;
            let x = untransform_coordinate(y, 0.0, 1.0);
            assert!(
                (transform_coordinate(x, 0.0, 1.0) - y).abs() < 1e-12,
                "{y} -> {x}"
            );
        }
    }
}

/// Behaviour a campaign relies on: deterministic, resumable from JSON mid-run, strict about
/// tells, and inside its box.
#[cfg(test)]
mod behaviour {
    use super::{Candidate, Cmaes, CmaesConfig, CmaesError};

    fn sphere(x: &[f64]) -> f64 {
        x.iter().map(|v| v * v).sum()
    }

    fn tell_all(es: &mut Cmaes, f: fn(&[f64]) -> f64) {
        let cands = es.ask().unwrap();
        let told: Vec<(String, f64)> = cands.iter().map(|c| (c.id.clone(), f(&c.x))).collect();
        es.tell(&told).unwrap();
    }

    fn boxed(seed: u64) -> Cmaes {
        let mut c = CmaesConfig::new(vec![-12.0, 0.0, 12.0, 0.0, 0.0, 0.0, 0.25, 0.0], 0.3);
        c.popsize = Some(13);
        c.seed = seed;
        c.bounds = Some((
            vec![-20.0, -20.0, -20.0, -20.0, -20.0, -20.0, 0.0, -40.0],
            vec![20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 0.5, 40.0],
        ));
        Cmaes::new(c).unwrap()
    }

    fn shifted(x: &[f64]) -> f64 {
        // Optimum at the corner-ish point (19, ..., 0.45, 35): pushes candidates against the box.
        let t = [19.0, -19.0, 19.0, -19.0, 19.0, -19.0, 0.45, 35.0];
        x.iter().zip(t).map(|(a, b)| ((a - b) / 10.0).powi(2)).sum()
    }

    #[test]
    fn same_seed_gives_the_same_generations_bit_for_bit() {
        let run = |seed| {
            let mut es = boxed(seed);
            let mut all = Vec::new();
            for _ in 0..10 {
                let cands = es.ask().unwrap();
                let told: Vec<(String, f64)> = cands
                    .iter()
                    .map(|c| (c.id.clone(), shifted(&c.x)))
                    .collect();
                all.extend(cands.into_iter().map(|c| c.x));
                es.tell(&told).unwrap();
            }
            (all, es.to_json().unwrap())
        };
        let (a, sa) = run(3);
        let (b, sb) = run(3);
        assert!(a == b && sa == sb, "same seed, different generations");
        assert!(a != run(4).0, "a different seed should sample differently");
    }

    #[test]
    fn a_restart_starts_afresh_from_its_point_and_keeps_counting_generations() {
        let mut es = boxed(4);
        for _ in 0..5 {
            tell_all(&mut es, shifted);
        }
        assert!(es.sigma() != 0.3);
        let point = vec![-5.0, 1.0, 10.0, 2.0, -3.0, 0.0, 0.3, 24.0];
        es.ask().unwrap();
        assert!(matches!(
            es.restart_from(&point),
            Err(CmaesError::Pending(5))
        ));
        let mut es = boxed(4);
        for _ in 0..5 {
            tell_all(&mut es, shifted);
        }
        let outside = [vec![0.0; 7], vec![30.0; 8]];
        for bad in &outside {
            assert!(matches!(es.restart_from(bad), Err(CmaesError::Config(_))));
        }
        es.restart_from(&point).unwrap();
        assert_eq!(es.sigma(), 0.3);
        for (m, p) in es.mean().iter().zip(&point) {
            assert!((m - p).abs() < 1e-9, "{m} vs {p}");
        }
        assert_eq!(es.generation(), 5);
        // The next generation is sampled around the point with the initial spread, its ids
        // follow on, and the restarted run resumes bit for bit.
        let saved = es.to_json().unwrap();
        let cands = es.ask().unwrap();
        assert!(cands.iter().all(|c| c.id.starts_with("g005-")));
        let n = cands.len() as f64;
        let grasp_mean = cands.iter().map(|c| c.x[7]).sum::<f64>() / n;
        let grasp_spread = (cands
            .iter()
            .map(|c| (c.x[7] - grasp_mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        assert!((grasp_mean - 24.0).abs() < 15.0, "{grasp_mean}");
        assert!(grasp_spread > 8.0 && grasp_spread < 45.0, "{grasp_spread}");
        let mut again = Cmaes::from_json(&saved).unwrap();
        assert_eq!(again.ask().unwrap(), cands);
    }

    #[test]
    fn a_restart_with_steps_samples_each_coordinate_that_much_closer_or_wider() {
        let mut es = boxed(6);
        for _ in 0..5 {
            tell_all(&mut es, shifted);
        }
        let point = vec![-5.0, 1.0, 10.0, 2.0, -3.0, 0.0, 0.3, 24.0];
        let mut plain = es.clone();
        plain.restart_from(&point).unwrap();
        let mut stepped = es.clone();
        let steps = [1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.0, 1.0 / 3.0];
        stepped.restart_with_steps(&point, &steps).unwrap();
        assert_eq!(stepped.mean(), plain.mean());
        assert_eq!(stepped.sigma(), plain.sigma());
        // Spread of the genotypes about the mean, per group of coordinates.
        let spread = |es: &mut Cmaes, coords: &[usize]| {
            let cands = es.ask().unwrap();
            let mean = es.mean.clone();
            let ss: f64 = cands
                .iter()
                .flat_map(|c| coords.iter().map(|&i| (c.genotype[i] - mean[i]).powi(2)))
                .sum();
            ss.sqrt()
        };
        let (servos, grasp) = ([0, 1, 2, 3, 4, 5], [7]);
        let ratio = |coords: &[usize]| {
            spread(&mut stepped.clone(), coords) / spread(&mut plain.clone(), coords)
        };
        let (servo_ratio, grasp_ratio) = (ratio(&servos), ratio(&grasp));
        assert!((servo_ratio - 1.5).abs() < 0.2, "servos {servo_ratio}");
        assert!((grasp_ratio - 1.0 / 3.0).abs() < 0.1, "grasp {grasp_ratio}");
        let bad_steps = [vec![1.0; 7], vec![0.0; 8], vec![f64::NAN; 8]];
        for bad in &bad_steps {
            let r = es.clone().restart_with_steps(&point, bad);
            assert!(matches!(r, Err(CmaesError::Config(_))), "{bad:?}");
        }
    }

    #[test]
    fn state_round_trips_through_json_mid_run() {
        let mut a = boxed(9);
        for _ in 0..4 {
            tell_all(&mut a, shifted);
        }
        // Save with a generation asked but not told, as a killed campaign would.
        let pending = a.ask().unwrap();
        let mut b = Cmaes::from_json(&a.to_json().unwrap()).unwrap();
        assert_eq!(b.pending(), pending.as_slice());
        assert!(a == b);
        let told: Vec<(String, f64)> = pending
            .iter()
            .map(|c| (c.id.clone(), shifted(&c.x)))
            .collect();
        a.tell(&told).unwrap();
        b.tell(&told).unwrap();
        for _ in 0..5 {
            tell_all(&mut a, shifted);
            tell_all(&mut b, shifted);
        }
        assert_eq!(a.to_json().unwrap(), b.to_json().unwrap());
        assert_eq!(a.ask().unwrap(), b.ask().unwrap());
    }

    #[test]
    fn unknown_missing_repeated_and_non_finite_tells_are_refused() {
        let mut es = boxed(1);
        let cands = es.ask().unwrap();
        let mut told: Vec<(String, f64)> = cands.iter().map(|c| (c.id.clone(), 1.0)).collect();
        let mut bad = told.clone();
        bad[0].0 = "g007-c99".into();
        assert_eq!(es.tell(&bad), Err(CmaesError::UnknownId("g007-c99".into())));
        let mut bad = told.clone();
        bad[1].0 = bad[0].0.clone();
        assert_eq!(
            es.tell(&bad),
            Err(CmaesError::RepeatedId(told[0].0.clone()))
        );
        assert_eq!(
            es.tell(&told[1..]),
            Err(CmaesError::MissingIds(vec![told[0].0.clone()]))
        );
        let mut bad = told.clone();
        bad[2].1 = f64::NAN;
        assert!(matches!(es.tell(&bad), Err(CmaesError::NotFinite { .. })));
        // A refused tell changes nothing: the generation can still be told.
        assert_eq!(es.ask(), Err(CmaesError::Pending(0)));
        told.reverse();
        es.tell(&told).unwrap();
        assert_eq!(es.generation(), 1);
        assert!(
            matches!(es.tell(&told), Err(CmaesError::UnknownId(_))),
            "told twice"
        );
    }

    #[test]
    fn every_candidate_stays_inside_the_bounds() {
        let mut es = boxed(5);
        let (lo, hi) = (
            [-20.0, -20.0, -20.0, -20.0, -20.0, -20.0, 0.0, -40.0],
            [20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 0.5, 40.0],
        );
        let mut at_edge = 0;
        for _ in 0..40 {
            let cands = es.ask().unwrap();
            for c in &cands {
                for i in 0..8 {
                    assert!(
                        c.x[i] >= lo[i] && c.x[i] <= hi[i],
                        "{} outside: {:?}",
                        c.id,
                        c.x
                    );
                    if hi[i] - c.x[i] < 0.05 * (hi[i] - lo[i]) {
                        at_edge += 1;
                    }
                }
            }
            let told: Vec<(String, f64)> = cands
                .iter()
                .map(|c| (c.id.clone(), shifted(&c.x)))
                .collect();
            es.tell(&told).unwrap();
        }
        assert!(
            at_edge > 100,
            "the optimum sits near the box: candidates should reach it"
        );
        let mean = es.mean();
        assert!((mean[7] - 35.0).abs() < 2.0, "mean g {}", mean[7]);
    }

    #[test]
    fn converges_on_the_sphere() {
        let mut es = Cmaes::new(CmaesConfig::new(vec![1.0; 8], 0.5)).unwrap();
        for _ in 0..300 {
            tell_all(&mut es, sphere);
        }
        let (_, f) = es.best().unwrap();
        assert!(f < 1e-12, "best f {f}");
        assert!(es.should_stop().is_none() || es.sigma() < 1e-6);
    }

    /// A coordinate whose scale differs (the grasp offset) gets its own initial
    /// step. The first generation's spread follows the multipliers, a badly scaled sphere is
    /// solved in fewer generations with them than without, and a state saved before the
    /// setting existed (no `stds` key) still loads.
    #[test]
    fn per_coordinate_steps_scale_the_spread_and_help_a_badly_scaled_problem() {
        let mut config = CmaesConfig::new(vec![0.0; 4], 0.1);
        config.stds = Some(vec![1.0, 1.0, 1.0, 10.0]);
        config.popsize = Some(200);
        let mut es = Cmaes::new(config.clone()).unwrap();
        let spread = |cands: &[Candidate], i: usize| {
            let m = cands.iter().map(|c| c.x[i]).sum::<f64>() / cands.len() as f64;
            (cands.iter().map(|c| (c.x[i] - m).powi(2)).sum::<f64>() / cands.len() as f64).sqrt()
        };
        let cands = es.ask().unwrap();
        let ratio = spread(&cands, 3) / spread(&cands, 0);
        assert!((8.0..12.5).contains(&ratio), "spread ratio {ratio}");

        let scaled = |x: &[f64]| x[..3].iter().map(|v| v * v).sum::<f64>() + (x[3] / 10.0).powi(2);
        let generations_to = |stds: Option<Vec<f64>>| {
            let mut c = CmaesConfig::new(vec![1.0, 1.0, 1.0, 10.0], 0.5);
            c.stds = stds;
            let mut es = Cmaes::new(c).unwrap();
            while es.best().is_none_or(|(_, f)| f > 1e-8) {
                tell_all(&mut es, scaled);
                assert!(es.generation() < 2000);
            }
            es.generation()
        };
        let plain = generations_to(None);
        let with = generations_to(Some(vec![1.0, 1.0, 1.0, 10.0]));
        assert!(
            with < plain,
            "with stds {with} generations, without {plain}"
        );

        let mut old = Cmaes::new(CmaesConfig::new(vec![0.5; 3], 0.1)).unwrap();
        tell_all(&mut old, sphere);
        let json = old.to_json().unwrap();
        assert!(!json.contains("stds"));
        assert!(Cmaes::from_json(&json).unwrap() == old);

        config.stds = Some(vec![1.0, 0.0, 1.0, 1.0]);
        assert!(matches!(Cmaes::new(config), Err(CmaesError::Config(_))));
    }
}
