//! Offline analysis of recorded trials. Scoring, CMA-ES and visualisation land here in their
//! own issues; for now the crate holds the binary's skeleton.
