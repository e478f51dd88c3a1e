//! Offline analysis of recorded trials. Today: inspecting a trial file and the CMA-ES
//! optimiser. Scoring, the learning loop and Rerun visualisation land here in their own issues.

pub mod cmaes;
pub mod inspect;
