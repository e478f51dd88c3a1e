//! `softspin segment`: segment trials with the ONNX model and write the masks.

use super::*;

/// Segment trials with the ONNX model (markers on frame 0 as prompts, then propagation) and
/// write each frame's mask as a PNG, the prompts, and segment.json (the trial, the model, the
/// frames) last. One trial file: into OUT. Several, or folders: each trial into its own
/// OUT/NAME/ (NAME: its path under the folder, `/` as `__`), in parallel, resumable (a
/// folder whose segment.json names the same trial and model is skipped), failures listed
/// at the end. A folder of a big model's (SAM 2's) masks is what
/// `models/segmenter/train.sh OUT_DIR --masks OUT` distils into a small fast model.
/// With --logits also the low-resolution logits (logits_NNN.npy, numpy's format) and the
/// decoder calls (calls.json), so another runtime can repeat them; with a video4 model also
/// each frame's mask memory (memory_NNN.npy) and the memories fed to memory attention
/// (fed_memory_NNN.npy).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Trial files or folders of them.
    #[arg(required = true)]
    pub trials: Vec<PathBuf>,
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
    /// Write the simulator's ground-truth masks instead of a model's (simulated trials only):
    /// a stand-in for SAM 2's masks when rehearsing distillation.
    #[arg(long, conflicts_with_all = ["model", "logits"])]
    pub truth: bool,
    /// Trials segmented at once (each gets cores / jobs ONNX Runtime threads).
    #[arg(long, default_value_t = 1, value_parser = at_least(1))]
    pub jobs: usize,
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
    use softspin_analysis::score::batch::{find_trials, threads_per_job};
    use softspin_analysis::segment::export::{MaskSource, export_masks, folder_for, is_done};
    use softspin_analysis::segment::sam::{RuntimeOptions, SamModel};

    let single = args.trials.len() == 1 && args.trials[0].is_file();
    let trials = find_trials(&args.trials)?;
    if trials.is_empty() {
        anyhow::bail!(
            "no .mcap trial files in {}",
            args.trials
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let options = RuntimeOptions {
        library: args.ort_lib,
        device: args.device.into(),
        threads: if single {
            0
        } else {
            threads_per_job(args.jobs)
        },
        roi: args.roi.mode(),
    };
    let model = match (&args.model, args.truth) {
        (_, true) => None,
        (Some(m), _) => Some(SamModel::load(m, &options)?),
        (None, _) => Some(SamModel::shipped(&options)?),
    };
    let source = match &model {
        Some(m) => MaskSource::Model(m),
        None => MaskSource::Truth,
    };
    if single {
        let s = export_masks(&trials[0], source, &args.out, args.frames, args.logits)
            .map_err(anyhow::Error::msg)?;
        eprintln!("segmented {} frame(s) into {}", s.frames, s.out.display());
        return Ok(true);
    }
    if let Some(m) = &model {
        // A model that cannot run fails once, before the batch.
        m.validate()?;
    }
    let bar = ProgressBar::new(trials.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials {elapsed} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs)
        .build()?;
    let outcomes: Vec<(PathBuf, Result<Option<usize>, String>)> = pool.install(|| {
        use rayon::prelude::*;
        trials
            .par_iter()
            .map(|trial| {
                let out = folder_for(trial, &args.trials, &args.out);
                let result = if is_done(&out, trial, &source) {
                    Ok(None)
                } else {
                    export_masks(trial, source, &out, args.frames, args.logits)
                        .map(|s| Some(s.frames))
                        .map_err(|e| e.to_string())
                };
                bar.inc(1);
                (trial.clone(), result)
            })
            .collect()
    });
    bar.finish_and_clear();
    let (mut done, mut skipped, mut failed) = (0, 0, Vec::new());
    for (trial, r) in &outcomes {
        match r {
            Ok(Some(_)) => done += 1,
            Ok(None) => skipped += 1,
            Err(e) => failed.push(format!("{}: {e}", trial.display())),
        }
    }
    eprintln!(
        "segmented {done} trial(s) into {}, {skipped} already there, {} failed",
        args.out.display(),
        failed.len()
    );
    for f in &failed {
        eprintln!("failed: {f}");
    }
    Ok(failed.is_empty())
}
