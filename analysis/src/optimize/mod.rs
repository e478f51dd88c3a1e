//! Optimisation: CMA-ES and the campaign on disk (init, step, confirm, choose). Recording the
//! trials is the rig's business (`softspin-lab` runs the loop).

pub mod campaign;
pub mod cmaes;
pub mod confirm;
