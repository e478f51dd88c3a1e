//! Offline analysis of recorded trials. Today: inspecting a trial file. Scoring, CMA-ES and
//! Rerun visualisation land here in their own issues.

pub mod inspect;
