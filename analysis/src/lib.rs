//! Offline analysis of recorded trials; it reads trials and tables and never records, so it
//! depends on neither the simulator nor any rig code.
//!
//! By stage: [`score`] (markers, cloud, orientation, reward, tables, cache, batch), [`segment`]
//! (the segmenter trait and the SAM-style ONNX model), [`optimize`] (CMA-ES and the campaign
//! on disk), [`viz`] (Rerun), [`inspect`], and [`truth`] (ground truth read back from
//! simulated trials, accuracy against it). Trial files are read through `softspin-trial`.

pub mod export;
pub mod inspect;
pub mod optimize;
pub mod score;
pub mod segment;
pub mod truth;
pub mod viz;
