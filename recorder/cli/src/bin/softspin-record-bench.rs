//! Benchmarks of the recorder, run on demand, each printing its figures: [`USAGE`] lists them
//! and their arguments (`softspin-record-bench --help` prints it).

use std::time::Instant;

use softspin_recorder::procedure::{TrialInfo, record_trial};
use softspin_recorder::rig::RgbdFrame;
use softspin_recorder::schedule::Timeline;
use softspin_schemas::action::Action;
use softspin_sim::search::{Grid, SearchConfig, grid_search, successes};
use softspin_sim::{SimRig, objects, view::INTRINSICS};
use softspin_trial::writer::TrialWriter;

/// `softspin-record-bench --help`: the benchmarks and their arguments.
const USAGE: &str = "softspin-record-bench [BENCHMARK] [ARGS]: benchmarks of the recorder, run on demand (all of them but ground-truth without a BENCHMARK); each prints its figures.\n\n\
`raw-write`: MB/s of raw 640x480 RGB-D frames written to MCAP on one core, as a multiple of\n\
the camera's data rate, and the compression ratio;\n\
`images`: for `--images raw`, `png` and `jpeg` (several qualities): MB/s of camera data\n\
and frames per second written on one core (encoding, zstd and MCAP included), as a\n\
multiple of the camera's 30 fps, the trial file's size, and whether the decoded pixels\n\
equal the recorded ones;\n\
`trial`: wall time to simulate and record one 4-second trial (120 frames);\n\
`d435`: wall time to simulate and record one 4-second trial with the D435 camera model\n\
beside one with the ideal camera, and the D435's stages per frame (colour over its\n\
exposure, YUYV, depth with its shadow and noise, align to colour; `d435 stages`: those\n\
alone);\n\
`search`: the grid search and the (1+1)-ES on the simulated rig's ground truth for every\n\
object, with the trials each needed;\n\
`ground-truth OBJECT SEED [--trace] [--camera ideal|d435]`: reads actions (JSON, one per line; or\n\
`{\"action\": ..., \"seed\": N}` for a given trial seed, else SEED + line number) on stdin and\n\
prints each one's true outcome, a ground-truth reward (rotation while held minus the\n\
fraction of the trial spent dropped) and the camera's reward modelled from the ground truth\n\
(`seen_reward`, `softspin_sim::seen`) as JSON lines, so an external optimiser (e.g. pycma)\n\
can probe the landscape; `--trace` adds each frame's pose, `--camera` models that camera's\n\
reward (the rig's default camera without it).\n";

/// The benchmarks `main` knows (`all` runs every one but `ground-truth`).
const BENCHMARKS: [&str; 7] = [
    "all",
    "raw-write",
    "images",
    "trial",
    "search",
    "d435",
    "ground-truth",
];

/// Keeps the buffers a frame frees in glibc's heap, as they stay in a recording (where glibc's
/// mmap threshold rises past a frame's buffers after the first frames): the stage timings'
/// loops otherwise got each frame's depth buffers by `mmap` afresh, about 740 page faults and
/// 3 ms a D435 frame that no recording pays.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn keep_freed_frame_buffers() {
    const MMAP_THRESHOLD_BYTES: libc::c_int = 64 << 20;
    const TRIM_THRESHOLD_BYTES: libc::c_int = 256 << 20;
    // SAFETY: mallopt only sets an allocator parameter; it is called before any other thread
    // exists, and a value it does not take is refused by returning 0, which changes nothing.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES);
        libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_frame_buffers() {}

fn main() -> anyhow::Result<()> {
    if std::env::args().skip(1).any(|a| a == "--help" || a == "-h") {
        print!("{USAGE}");
        return Ok(());
    }
    keep_freed_frame_buffers();
    let what = std::env::args().nth(1).unwrap_or_else(|| "all".into());
    anyhow::ensure!(
        BENCHMARKS.contains(&what.as_str()),
        "unknown benchmark {what:?}; `softspin-record-bench --help` lists them"
    );
    if what == "ground-truth" {
        return ground_truth();
    }
    let dir = tempdir()?;
    if what == "raw-write" || what == "all" {
        raw_write(&dir)?;
    }
    if what == "images" || what == "all" {
        images(&dir)?;
    }
    if what == "trial" || what == "all" {
        trial(&dir)?;
    }
    if what == "search" || what == "all" {
        search()?;
    }
    if what == "d435" || what == "all" {
        d435(&dir)?;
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
    let frames: Vec<RgbdFrame> = softspin_trial::Trial::open(&src)?
        .frames()?
        .into_iter()
        .enumerate()
        .map(|(i, f)| RgbdFrame {
            time_ns: (i as u64) * 33_333_333,
            sequence: i as u32,
            rgb: f.rgb,
            depth_mm: f.depth_mm,
        })
        .collect();
    let raw_bytes: usize = frames
        .iter()
        .map(|f| f.rgb.len() + 2 * f.depth_mm.len())
        .sum();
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
    println!(
        "raw-write: {} frames, {:.1} MB raw, best of 3: {:.3} s",
        frames.len(),
        raw_bytes as f64 / 1e6,
        best
    );
    println!(
        "raw-write: {mbps:.0} MB/s on one core = {:.1}x the camera's {camera_mbps:.1} MB/s",
        mbps / camera_mbps
    );
    println!(
        "raw-write: file {:.1} MB, compression ratio {:.2}",
        size as f64 / 1e6,
        raw_bytes as f64 / size as f64
    );
    Ok(())
}

/// 120 simulated frames (one trial's) with their times, rendered once.
fn sim_frames(dir: &std::path::Path) -> anyhow::Result<(std::path::PathBuf, Vec<RgbdFrame>)> {
    let mut rig = SimRig::new(objects::pen1(), 7, true);
    let info = TrialInfo {
        campaign: "bench".into(),
        generation: 0,
        candidate_id: "src".into(),
        object: "pen1".into(),
        action: Action::INITIAL,
        seed: 7,
    };
    let src = record_trial(
        &mut rig,
        &info,
        &Timeline::default(),
        &dir.join("images-src.mcap"),
    )?;
    let frames = softspin_trial::Trial::open(&src)?
        .frames()?
        .into_iter()
        .enumerate()
        .map(|(i, f)| RgbdFrame {
            time_ns: f.time_ns,
            sequence: i as u32,
            rgb: f.rgb,
            depth_mm: f.depth_mm,
        })
        .collect();
    Ok((src, frames))
}

/// Writes the frames of one trial as each `--images` mode on one thread: throughput, size,
/// and the decoded pixels held against the recorded ones.
fn images(dir: &std::path::Path) -> anyhow::Result<()> {
    use softspin_trial::image_encoding::ImageFormat;
    let (src, frames) = sim_frames(dir)?;
    let raw_bytes: usize = frames
        .iter()
        .map(|f| f.rgb.len() + 2 * f.depth_mm.len())
        .sum();
    let camera_mbps = 640.0 * 480.0 * 5.0 * 30.0 / 1e6;
    println!(
        "images: {} frames of 640x480 RGB-D ({:.1} MB raw; a whole raw trial with every topic: {:.1} MB), one core, best of 3",
        frames.len(),
        raw_bytes as f64 / 1e6,
        std::fs::metadata(&src)?.len() as f64 / 1e6
    );
    println!(
        "images: mode            file MB  vs raw  MB/s camera data (camera: {camera_mbps:.1})  frames/s  x camera 30 fps  pixels"
    );
    let n_frames = frames.len() as u32;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let modes = [
        ImageFormat::Raw,
        ImageFormat::Png,
        ImageFormat::Jpeg { quality: 75 },
        ImageFormat::Jpeg { quality: 85 },
        ImageFormat::Jpeg { quality: 90 },
        ImageFormat::Jpeg { quality: 95 },
    ];
    let mut raw_size = 0u64;
    for mode in modes {
        let mut best = f64::INFINITY;
        let mut size = 0u64;
        let mut path = dir.to_path_buf();
        for rep in 0..3 {
            path = dir.join(format!(
                "images-{}-{rep}.mcap",
                mode.to_string().replace([' ', '(', ')'], "")
            ));
            let frames = frames.clone();
            let t = Instant::now();
            pool.install(|| -> anyhow::Result<()> {
                let mut w = TrialWriter::create_single_threaded_with_images(&path, mode)?;
                w.write_calibration(0, &INTRINSICS)?;
                for f in frames {
                    w.write_frame(f, &INTRINSICS)?;
                }
                w.finish(
                    4_000_000_000,
                    &softspin_schemas::softspin::TrialMetadata {
                        complete: true,
                        frame_count: n_frames,
                        ..Default::default()
                    },
                )?;
                Ok(())
            })?;
            best = best.min(t.elapsed().as_secs_f64());
            size = std::fs::metadata(&path)?.len();
        }
        if mode == ImageFormat::Raw {
            raw_size = size;
        }
        // Decoded pixels against the frames written.
        let back = softspin_trial::Trial::open(&path)?.frames()?;
        let depth_equal = back.len() == frames.len()
            && back
                .iter()
                .zip(&frames)
                .all(|(b, f)| b.depth_mm == f.depth_mm);
        let color_equal =
            back.len() == frames.len() && back.iter().zip(&frames).all(|(b, f)| b.rgb == f.rgb);
        let mean_abs: f64 = back
            .iter()
            .zip(&frames)
            .map(|(b, f)| {
                b.rgb
                    .iter()
                    .zip(&f.rgb)
                    .map(|(x, y)| f64::from(x.abs_diff(*y)))
                    .sum::<f64>()
                    / f.rgb.len() as f64
            })
            .sum::<f64>()
            / frames.len().max(1) as f64;
        let fps = frames.len() as f64 / best;
        let pixels = match (color_equal, depth_equal) {
            (true, true) => "colour and depth equal".to_string(),
            (false, true) => format!("depth equal, colour mean |error| {mean_abs:.2}"),
            _ => "DEPTH DIFFERS".to_string(),
        };
        println!(
            "images: {:<15} {:7.1}  {:5.1}x  {:14.0}  {:8.0}  {:14.1}x  {pixels}",
            mode.to_string(),
            size as f64 / 1e6,
            raw_size as f64 / size as f64,
            raw_bytes as f64 / 1e6 / best,
            fps,
            fps / 30.0,
        );
    }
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
        record_trial(
            &mut rig,
            &info,
            &Timeline::default(),
            &dir.join(format!("t{rep}.mcap")),
        )?;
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

/// Grid search and (1+1)-ES restarts per object, with budgets and results.
fn search() -> anyhow::Result<()> {
    println!(
        "search: object, centre of mass (mm towards green), grid best (successes/10, g mm), grid points >= 9/10 among the 30 re-checked, trials; (1+1)-ES: best of 8 restarts from the initial action"
    );
    for name in ["pen1", "pen2", "pen3", "brush", "screwdriver"] {
        let Some(obj) = objects::by_name(name) else {
            continue;
        };
        let com_mm = obj.mass_properties().com_u_m * 1e3 * if obj.flipped { -1.0 } else { 1.0 };
        let t = Instant::now();
        let g = grid_search(&obj, &Grid::default(), 2, 30)?;
        let reliable = g.checked.iter().filter(|(_, k)| *k >= 9).count();
        let grid_secs = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut best = (0usize, softspin_schemas::action::Action::INITIAL);
        let mut es_trials = 0;
        for rs in 1..=8 {
            let r = softspin_sim::search::search(
                &obj,
                &SearchConfig {
                    rng_seed: rs,
                    ..Default::default()
                },
            )?;
            es_trials += r.trials;
            let k = successes(&obj, &r.action, 0, 10)?;
            es_trials += 10;
            if k > best.0 {
                best = (k, r.action);
            }
        }
        let mut profile = String::new();
        for gi in -8..=8 {
            let mut a = g.best.0;
            a.grasp_offset_mm = f64::from(gi) * 4.0;
            profile.push_str(&format!(" {}", successes(&obj, &a, 0, 10)?));
        }
        println!(
            "search: {name:11} successes/10 of the grid's best s and d at g = -32, -28 .. +32 mm:{profile}"
        );
        println!(
            "search: {name:11} com {com_mm:+6.1} | grid {:2}/10 at g {:+5.1}, {reliable:2} reliable, {} trials ({grid_secs:.1} s) | ES {:2}/10 at g {:+5.1} s {:?} d {:.2}, {es_trials} trials ({:.1} s)",
            g.best.1,
            g.best.0.grasp_offset_mm,
            g.trials,
            best.0,
            best.1.grasp_offset_mm,
            best.1.servo_deltas_deg.map(|v| (v * 10.0).round() / 10.0),
            best.1.catch_delay_secs,
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// Ground-truth outcomes of actions read from stdin (see the module docs).
fn ground_truth() -> anyhow::Result<()> {
    use std::io::BufRead;
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(2).map(String::as_str).unwrap_or("pen1");
    let seed: u64 = match args.get(3) {
        None => 0,
        Some(s) => s.parse().map_err(|e| {
            anyhow::anyhow!(
                "softspin-record-bench ground-truth: SEED must be a whole number, got {s:?} ({e})"
            )
        })?,
    };
    let trace = args.iter().any(|a| a == "--trace");
    // `--camera d435`: the seen reward of that camera (its depth frame at its own time).
    let camera_name = args
        .iter()
        .position(|a| a == "--camera")
        .and_then(|i| args.get(i + 1))
        .map(String::as_str);
    let camera = softspin_sim::view::SimCamera {
        model: softspin_sim::d435::CameraModel::from_flags(camera_name, &[])?,
        ..Default::default()
    };
    let obj = objects::by_name(name).ok_or_else(|| anyhow::anyhow!("unknown object {name}"))?;
    for (i, line) in std::io::stdin().lock().lines().enumerate() {
        let line = line?;
        // An action, or {"action": ..., "seed": N} to run it on a given trial seed.
        let value: serde_json::Value = serde_json::from_str(&line)?;
        let (action, trial_seed) = match value.get("action") {
            Some(a) => (
                serde_json::from_value::<Action>(a.clone())?,
                value["seed"].as_u64().unwrap_or(seed + i as u64),
            ),
            None => (serde_json::from_value::<Action>(value)?, seed + i as u64),
        };
        let (o, frames) = softspin_sim::evaluate_traced_with(&obj, &action, trial_seed, camera)?;
        let dropped_fraction = o
            .drop_time_secs
            .map_or(0.0, |t| ((4.0 - t) / 4.0).clamp(0.0, 1.0));
        let reward = o.held_rotation_turns - dropped_fraction;
        let seen =
            softspin_sim::seen::seen_reward(&obj, &frames, &camera.intrinsics, &Default::default());
        let mut out = serde_json::json!({"reward": reward, "success": o.success,
            "held_rotation_turns": o.held_rotation_turns, "dropped": o.dropped,
            "seen_reward": seen.reward, "seen_r_rot_turns": seen.r_rot_turns,
            "seen_p_fall": seen.p_fall});
        if trace {
            // Per frame: theta_z unwrapped (rad), supported, camera_from_object's translation
            // (m) and rotation (xyzw).
            out["frames"] = frames
                .iter()
                .map(|f| {
                    let t = f.camera_from_object.translation_m;
                    let q = f.camera_from_object.rotation_xyzw;
                    serde_json::json!([f.theta_z_unwrapped_rad, f.supported, t, q])
                })
                .collect();
        }
        println!("{out}");
    }
    Ok(())
}

/// Times recording whole trials with the D435 model against the ideal camera, and each of
/// the D435's stages on a frame of a spinning pen.
fn d435(dir: &std::path::Path) -> anyhow::Result<()> {
    use softspin_sim::d435::{
        CameraModel, D435Params, align_to_color, depth_frame, exposed_color, yuyv_round_trip,
    };
    use softspin_sim::view::SimCamera;
    let params = D435Params::default();
    let d435 = SimCamera {
        model: CameraModel::D435(params),
        ..SimCamera::default()
    };
    let mut spin = Action::INITIAL;
    spin.servo_deltas_deg = [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0];
    spin.catch_delay_secs = 0.4;
    let mut medians = Vec::new();
    // `d435 stages`: the stages alone.
    let cameras = if std::env::args().nth(2).as_deref() == Some("stages") {
        vec![]
    } else {
        vec![("ideal", SimCamera::default()), ("d435", d435)]
    };
    for (name, camera) in cameras {
        let mut times = Vec::new();
        for rep in 0..5u64 {
            let mut rig = SimRig::new(objects::pen1(), rep, true).with_camera(camera);
            let info = TrialInfo {
                campaign: "bench".into(),
                generation: 0,
                candidate_id: format!("{name}{rep}"),
                object: "pen1".into(),
                action: spin,
                seed: rep,
            };
            let t = Instant::now();
            record_trial(
                &mut rig,
                &info,
                &Timeline::default(),
                &dir.join(format!("{name}{rep}.mcap")),
            )?;
            times.push(t.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        medians.push(median);
        println!(
            "d435: {name:5} camera: simulate + render + record one 4 s trial (120 frames) of a spin, {} threads: median {median:.3} s ({:.2} x real time), min {:.3} s",
            rayon::current_num_threads(),
            4.0 / median,
            times[0]
        );
    }
    if let [ideal, d435] = medians[..] {
        println!(
            "d435: the D435 trial takes {:.2} times the ideal one's time",
            d435 / ideal
        );
    }
    // The stages on one frame: the pen mid-spin, 670 ms into the trial.
    let scenes = spin_trial_scenes(&spin, &d435)?;
    const MID_SPIN_MS: i64 = 670;
    let scene_at = |t_ns: i64| {
        let i = (MID_SPIN_MS + t_ns / 1_000_000).clamp(0, scenes.len() as i64 - 1) as usize;
        scenes[i].clone()
    };
    let k = d435.intrinsics;
    let reps = 30;
    // The median of the repetitions: a stage's own time, whatever else the machine does.
    let time = |f: &mut dyn FnMut()| {
        let mut ms: Vec<f64> = (0..reps)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        ms[ms.len() / 2]
    };
    let mut rgb = Vec::new();
    let colour_ms = time(&mut || rgb = exposed_color(&scene_at, 0, &k, &params, 1, 0, 10).rgb);
    let instant = D435Params {
        color_exposure_ms: 0.0,
        color_readout_ms: 0.0,
        ..params
    };
    let instant_ms = time(&mut || {
        exposed_color(&scene_at, 0, &k, &instant, 1, 0, 10);
    });
    let yuyv_ms = time(&mut || yuyv_round_trip(&mut rgb.clone(), k.width as usize));
    let mut raw = Vec::new();
    let depth_ms = time(&mut || raw = depth_frame(&scene_at(8_000_000), &params, 1, 0));
    let align_ms = time(&mut || {
        align_to_color(&raw, &params.depth_intrinsics(), &k, &params);
    });
    println!("d435: colour of one instant (no exposure, no readout): {instant_ms:.2} ms");
    println!(
        "d435: stages per frame, ms: colour over its exposure {colour_ms:.2}, YUYV {yuyv_ms:.2}, depth (both imagers, shadow, flying pixels, noise) {depth_ms:.2}, align {align_ms:.2}; all {:.2}",
        colour_ms + yuyv_ms + depth_ms + align_ms
    );
    whole_trial_stages(&scenes, &d435, &params);
    Ok(())
}

/// The spin trial's scene every millisecond, from the grasp to a frame period past its last
/// frame, seen by `camera`.
fn spin_trial_scenes(
    spin: &Action,
    camera: &softspin_sim::view::SimCamera,
) -> anyhow::Result<Vec<softspin_sim::scene::Scene>> {
    use softspin_recorder::rig::{Arm, Clock, Hand};
    let mut rig = SimRig::new(objects::pen1(), 1, false);
    rig.grasp(0.0)?;
    let steps = softspin_recorder::schedule::schedule(spin, &Timeline::default());
    let mut next = steps.iter().peekable();
    let mut scenes = Vec::new();
    for ms in 0..(TRIAL_FRAMES + 1) * FRAME_NS / 1_000_000 {
        let t_ns = (ms * 1_000_000) as u64;
        while let Some(s) = next.next_if(|s| s.time_ns <= t_ns) {
            rig.sleep_until_ns(s.time_ns)?;
            if let Some(t) = s.targets_deg {
                rig.command(&t)?;
            }
        }
        rig.sleep_until_ns(t_ns.max(rig.now_ns()))?;
        if let Some(p) = rig.physics() {
            scenes.push(softspin_sim::view::scene_from(p, camera));
        }
    }
    anyhow::ensure!(!scenes.is_empty(), "no physics to render");
    Ok(scenes)
}

/// Frames of the 4-second trial the D435 benchmark records.
const TRIAL_FRAMES: i64 = 120;
/// The camera's frame period, nanoseconds.
const FRAME_NS: i64 = 1_000_000_000 / 30;

/// The D435's stages over every frame of the spin trial (what a recording pays, frame by
/// frame: still frames, moving fingers and the spin), their means per frame.
fn whole_trial_stages(
    scenes: &[softspin_sim::scene::Scene],
    camera: &softspin_sim::view::SimCamera,
    params: &softspin_sim::d435::D435Params,
) {
    use softspin_sim::d435::{align_to_color, depth_frame, exposed_color, yuyv_round_trip};
    let scene_at = |t_ns: i64| {
        let i = (t_ns / 1_000_000).clamp(0, scenes.len() as i64 - 1) as usize;
        params.floor_look(scenes[i].clone())
    };
    let k = camera.intrinsics;
    let depth_k = params.depth_intrinsics();
    let after_ns = (params.depth_after_color_ms * 1e6).round() as i64;
    let mut sums = [0.0_f64; 4];
    for f in 0..TRIAL_FRAMES {
        let mid_ns = f * FRAME_NS + FRAME_NS / 2;
        let t = Instant::now();
        let mut rgb = exposed_color(&scene_at, mid_ns, &k, params, 1, f as u32, f as u32).rgb;
        let t1 = Instant::now();
        yuyv_round_trip(&mut rgb, k.width as usize);
        let t2 = Instant::now();
        let raw = depth_frame(&scene_at(mid_ns + after_ns), params, 1, f as u32);
        let t3 = Instant::now();
        std::hint::black_box(align_to_color(&raw, &depth_k, &k, params));
        let t4 = Instant::now();
        for (sum, (a, b)) in sums.iter_mut().zip([(t, t1), (t1, t2), (t2, t3), (t3, t4)]) {
            *sum += (b - a).as_secs_f64() * 1e3 / TRIAL_FRAMES as f64;
        }
    }
    let [colour, yuyv, depth, align] = sums;
    println!(
        "d435: stages per frame over the spin trial's {TRIAL_FRAMES} frames, mean ms: colour over its exposure {colour:.2}, YUYV {yuyv:.2}, depth {depth:.2}, align {align:.2}; all {:.2} ({:.2} x real time for the rendering alone)",
        colour + yuyv + depth + align,
        FRAME_NS as f64 / 1e6 / (colour + yuyv + depth + align)
    );
}
