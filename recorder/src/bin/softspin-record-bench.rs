//! Benchmarks of the recorder (run on demand, prints figures):
//! `raw-write`: MB/s of raw 640x480 RGB-D frames written to MCAP on one core, as a multiple of
//! the camera's data rate, and the compression ratio;
//! `trial`: wall time to simulate and record one 4-second trial (120 frames).

use std::time::Instant;

use softspin_recorder::action::Action;
use softspin_recorder::procedure::{TrialInfo, record_trial};
use softspin_recorder::rig::RgbdFrame;
use softspin_recorder::schedule::Timeline;
use softspin_recorder::sim::{SimRig, objects, view::INTRINSICS};
use softspin_recorder::trial_writer::TrialWriter;

fn main() -> anyhow::Result<()> {
    let what = std::env::args().nth(1).unwrap_or_else(|| "all".into());
    let dir = tempdir()?;
    if what == "raw-write" || what == "all" {
        raw_write(&dir)?;
    }
    if what == "trial" || what == "all" {
        trial(&dir)?;
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn tempdir() -> anyhow::Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!("softspin-bench-{}", std::process::id()));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}

/// Renders 120 real simulated frames once, then times writing them to MCAP on one thread.
fn raw_write(dir: &std::path::Path) -> anyhow::Result<()> {
    let mut rig = SimRig::new(objects::pen1(), 7, true);
    let info = TrialInfo {
        campaign: "bench".into(),
        generation: 0,
        candidate_id: "src".into(),
        object: "pen1".into(),
        action: Action::INITIAL,
        seed: 7,
    };
    let src = record_trial(&mut rig, &info, &Timeline::default(), &dir.join("src.mcap"))?;
    let images = softspin_recorder::trial_reader::read_images(&src)?;
    let frames: Vec<RgbdFrame> = images
        .color
        .into_iter()
        .zip(images.depth_mm)
        .enumerate()
        .map(|(i, (rgb, depth_mm))| RgbdFrame {
            time_ns: (i as u64) * 33_333_333,
            sequence: i as u32,
            rgb,
            depth_mm,
        })
        .collect();
    let raw_bytes: usize = frames.iter().map(|f| f.rgb.len() + 2 * f.depth_mm.len()).sum();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut best = f64::INFINITY;
    let mut size = 0u64;
    for rep in 0..3 {
        let path = dir.join(format!("raw{rep}.mcap"));
        let frames = frames.clone();
        let t = Instant::now();
        pool.install(|| -> anyhow::Result<()> {
            let mut w = TrialWriter::create_single_threaded(&path)?;
            for f in frames {
                w.write_frame(f, &INTRINSICS)?;
            }
            w.finish(4_000_000_000, &Default::default())?;
            Ok(())
        })?;
        best = best.min(t.elapsed().as_secs_f64());
        size = std::fs::metadata(&path)?.len();
    }
    let mbps = raw_bytes as f64 / 1e6 / best;
    let camera_mbps = 640.0 * 480.0 * 5.0 * 30.0 / 1e6;
    println!("raw-write: {} frames, {:.1} MB raw, best of 3: {:.3} s", frames.len(), raw_bytes as f64 / 1e6, best);
    println!("raw-write: {mbps:.0} MB/s on one core = {:.1}x the camera's {camera_mbps:.1} MB/s", mbps / camera_mbps);
    println!("raw-write: file {:.1} MB, compression ratio {:.2}", size as f64 / 1e6, raw_bytes as f64 / size as f64);
    Ok(())
}

/// Times simulating and recording whole 4-second trials.
fn trial(dir: &std::path::Path) -> anyhow::Result<()> {
    let mut times = Vec::new();
    for rep in 0..5u64 {
        let mut rig = SimRig::new(objects::pen1(), rep, true);
        let info = TrialInfo {
            campaign: "bench".into(),
            generation: 0,
            candidate_id: format!("t{rep}"),
            object: "pen1".into(),
            action: Action::INITIAL,
            seed: rep,
        };
        let t = Instant::now();
        record_trial(&mut rig, &info, &Timeline::default(), &dir.join(format!("t{rep}.mcap")))?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    println!(
        "trial: simulate + render + record one 4 s trial (120 frames), {} threads: median {:.3} s, min {:.3} s, max {:.3} s",
        rayon::current_num_threads(),
        times[times.len() / 2],
        times[0],
        times[times.len() - 1]
    );
    Ok(())
}
