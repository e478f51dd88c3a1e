//! `softspin segment`: Segment one trial with the ONNX model (markers on frame 0 as prompts, then mask

use super::*;

/// Segment one trial with the ONNX model (markers on frame 0 as prompts, then mask
/// propagation) and write each frame's mask as OUT/mask_NNN.png; with --logits also the
/// low-resolution logits (OUT/logits_NNN.npy, numpy's format) and the decoder calls
/// (OUT/calls.json), so another runtime can repeat them.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Trial file.
    pub trial: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Only the first N frames (at least 1).
    #[arg(long, value_parser = at_least(1))]
    pub frames: Option<usize>,
    /// Also write logits and decoder calls.
    #[arg(long)]
    pub logits: bool,
    /// Model manifest (default: the shipped model).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// ONNX Runtime library (default: ORT_DYLIB_PATH, else the project's .venv).
    #[arg(long)]
    pub ort_lib: Option<PathBuf>,
    /// Execution provider.
    #[arg(long, value_enum, default_value = "cpu")]
    pub device: DeviceArg,
    #[command(flatten)]
    pub roi: RoiArgs,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        trial,
        out,
        frames,
        logits,
        model,
        ort_lib,
        device,
        roi,
    } = args;

    use softspin_analysis::segment::sam::{RuntimeOptions, SamModel};
    let options = RuntimeOptions {
        library: ort_lib,
        device: device.into(),
        threads: 0,
        roi: roi.mode(),
    };
    let model = match model {
        Some(m) => SamModel::load(&m, &options)?,
        None => SamModel::shipped(&options)?,
    };
    let s = softspin_analysis::segment::export::export(&trial, &model, &out, frames, logits)
        .map_err(anyhow::Error::msg)?;
    eprintln!("segmented {} frame(s) into {}", s.frames, s.out.display());
    Ok(true)
}
