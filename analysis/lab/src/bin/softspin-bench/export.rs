//! `export [TRIALS] [JOBS]`: `softspin export lerobot`'s speed and size: TRIALS simulated
//! 120-frame trials (default 4) exported with JOBS trials at once (default 2, the CI
//! machine's cores), with depth and without: frames per second over the whole export (reading,
//! resampling, encoding, statistics, joining the videos, the tables) and MB per trial.

use softspin_analysis::export::depth_quant::DepthQuantisation;
use softspin_analysis::export::encode::{Codec, ColourEncoding};
use softspin_analysis::export::episode::EpisodeSettings;
use softspin_analysis::export::{ExportSettings, export_lerobot, folder_bytes};

/// Runs the benchmark and prints its figures.
pub fn export_bench() -> anyhow::Result<()> {
    let n = crate::number_arg(2, "TRIALS", 4_usize)?.max(1);
    let jobs = crate::number_arg(3, "JOBS", 2_usize)?.max(1);
    let dir = std::env::temp_dir().join(format!("softspin-export-bench-{}", std::process::id()));
    let result = (|| -> anyhow::Result<()> {
        let trials = super::score::bench_trials(&dir, n)?;
        let raw: u64 = trials
            .iter()
            .map(|t| std::fs::metadata(t).map_or(0, |m| m.len()))
            .sum();
        println!(
            "export: {n} simulated trials ({:.1} MB raw each), {jobs} trial(s) at once, {} cores here",
            raw as f64 / 1e6 / n as f64,
            std::thread::available_parallelism().map_or(0, |c| c.get())
        );
        for depth in [true, false] {
            let settings = ExportSettings {
                episode: EpisodeSettings {
                    colour: ColourEncoding {
                        codec: Codec::Av1,
                        crf: 30,
                    },
                    depth: depth.then(DepthQuantisation::default),
                    joints: Default::default(),
                    input: Default::default(),
                },
                jobs,
                robot_type: None,
                scores: vec![],
                actions: None,
                skip_failed: false,
            };
            let out = dir.join(if depth { "with_depth" } else { "colour_only" });
            let t = std::time::Instant::now();
            let report = export_lerobot(&trials, &out, &settings, &|_| {})?;
            let secs = t.elapsed().as_secs_f64();
            if !report.failed.is_empty() {
                anyhow::bail!("the benchmark export failed: {:?}", report.failed);
            }
            let bytes = folder_bytes(&out);
            let video =
                |key: &str| folder_bytes(&out.join("videos").join(key)) as f64 / 1e6 / n as f64;
            println!(
                "  {}: {:.1} frames/s ({} frames in {secs:.1} s); {:.2} MB per trial (colour video {:.2} MB{})",
                if depth {
                    "with depth   "
                } else {
                    "without depth"
                },
                report.frames as f64 / secs,
                report.frames,
                bytes as f64 / 1e6 / n as f64,
                video("observation.images.color"),
                if depth {
                    format!(", depth video {:.2} MB", video("observation.images.depth"))
                } else {
                    String::new()
                }
            );
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}
