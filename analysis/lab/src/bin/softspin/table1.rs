//! `softspin table1`: the paper's Table I regenerated on the simulated rig (eight campaigns, fourteen evaluations).

use super::*;

/// Regenerate the paper's Table I on the simulated rig (runs eight campaigns and fourteen
/// evaluations; resumable) and write OUT/table1.md. With --seeds K, run it for K seeds (one
/// folder each, OUT/seed-S, as `--seed S` would) and write OUT/table1-seeds.md: per row the
/// median, minimum and maximum successes and how many seeds meet the paper's bars.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder for the campaigns, evaluations and the table.
    #[arg(long)]
    pub out: PathBuf,
    /// Populations of 13 trials per campaign: all but the last are CMA-ES generations, the
    /// last re-tries the most promising actions to choose the one evaluated (the paper: 10).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub generations: u64,
    /// Candidates per generation (the paper: 13); smaller for a quick smoke run.
    #[arg(long, default_value_t = 13, value_parser = clap::value_parser!(u64).range(2..))]
    pub popsize: u64,
    /// Trials per evaluation.
    #[arg(long, default_value_t = 10, value_parser = at_least(1))]
    pub trials: usize,
    /// Seed of the optimisers and the rig (with --seeds, the first seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run the table for this many seeds (SEED, SEED+1, ...), each in OUT/seed-S, and report
    /// the spread over them (about 70 minutes a seed on 2 cores on the D435 camera model, 40 on
    /// the ideal camera; resumable: seeds and
    /// campaigns already on disk are reused).
    #[arg(long, value_parser = at_least(1))]
    pub seeds: Option<usize>,
    /// How each campaign's confirmation spends its trials: `race` or `fixed` (see
    /// `softspin campaign --help`).
    #[arg(long, value_enum, default_value = "race")]
    pub confirmation: ConfirmationArg,
    /// The six servos' initial step as a multiple of the step (see `softspin campaign
    /// --help`), for every campaign of the table.
    #[arg(long, default_value_t = 1.0, value_parser = crate::positive_f64)]
    pub servo_step: f64,
    /// Each servo's initial step as a multiple of --servo-step, by servo id 0 to 5 (see
    /// `softspin campaign --help`), for every campaign of the table.
    #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = softspin_analysis::optimize::campaign::SERVO_STEP_BY_ID.to_vec(), value_parser = crate::positive_f64)]
    pub servo_step_by_id: Vec<f64>,
    /// The step's factor, once, at each campaign's first generation with a success (see
    /// `softspin campaign --help`; 1: never).
    #[arg(long, default_value_t = softspin_analysis::optimize::campaign::NARROW_AT_FIRST_SUCCESS, value_parser = crate::positive_f64)]
    pub narrow_at_first_success: f64,
    /// Restart each campaign's search from its best trial held throughout when this many
    /// generations have had no success, and again at each further count given (see `softspin
    /// campaign --help`; 0: never).
    #[arg(long, value_delimiter = ',', default_values_t = softspin_analysis::optimize::campaign::RESTART_AFTER.to_vec())]
    pub restart_after: Vec<u64>,
    /// The grasp offset's step on a restart, as a multiple of the step (see `softspin
    /// campaign --help`).
    #[arg(long, default_value_t = softspin_analysis::optimize::campaign::RESTART_GRASP_STEP, value_parser = crate::positive_f64)]
    pub restart_grasp_step: f64,
    /// The six servos' step on a restart, as a multiple of the step (see `softspin campaign
    /// --help`).
    #[arg(long, default_value_t = softspin_analysis::optimize::campaign::RESTART_SERVO_STEP, value_parser = crate::positive_f64)]
    pub restart_servo_step: f64,
    /// `camera` records every trial and scores it from its frames; `seen` (simulated rig
    /// only) records nothing and scores each trial by the camera's reward modelled from the
    /// simulator's ground truth (the object's points in the fingertip box, from its pose) and
    /// the simulator's success: hundreds of times faster, to study the search over many seeds (`--seeds 40 --score seen`: about 12 minutes, against some 20 hours camera-scored).
    #[arg(long, value_enum, default_value = "camera")]
    pub score: ScoreArg,
    /// On the simulated rig, the camera model its trials are recorded with: `ideal` (colour
    /// and depth of one instant) or `d435` (a RealSense D435's exposure blur, rolling shutter,
    /// depth 8 ms after colour with its stereo shadow, noise and alignment; see
    /// `softspin-record run --camera`). Every campaign and evaluation of the table records with it; by default the one the table in OUT began with, else `d435`.
    #[arg(long, value_parser = ["ideal", "d435"])]
    pub camera: Option<String>,
    /// Trial files to keep once scored: `all`, `best` (each generation's or evaluation's
    /// best-rewarded trial) or `none`; the tables keep every score. A trial is ~85 MB.
    /// Default: `best`, or `none` with --seeds.
    #[arg(long, value_enum)]
    pub keep_trials: Option<KeepTrialsArg>,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        out,
        generations,
        popsize,
        trials,
        seed,
        seeds,
        confirmation,
        servo_step,
        servo_step_by_id,
        narrow_at_first_success,
        restart_after,
        restart_grasp_step,
        restart_servo_step,
        score,
        camera,
        keep_trials,
        live,
    } = args;
    let search = softspin_lab::table1::Search {
        confirmation: confirmation.into(),
        servo_step,
        servo_step_by_id: crate::servo_step_by_id(&servo_step_by_id)?,
        narrow_at_first_success,
        restart_after: softspin_analysis::optimize::campaign::restart_generations(&restart_after),
        restart_grasp_step,
        restart_servo_step,
        scoring: score.into(),
        camera: softspin_lab::campaign_loop::camera_setting(
            camera.as_deref(),
            softspin_lab::table1::kept_camera(&out).as_deref(),
        ),
    };
    let popsize = popsize as usize;
    let keep = keep_trials
        .unwrap_or(if seeds.is_some() {
            KeepTrialsArg::None
        } else {
            KeepTrialsArg::Best
        })
        .into();
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let follower = live.follower()?;
    let result = run_tables(
        &out,
        seed,
        seeds,
        |dir, seed, progress| {
            let (rows, firsts) = softspin_lab::table1::run(
                dir,
                generations,
                popsize,
                trials,
                seed,
                search.clone(),
                keep,
                progress,
                &mut |run| {
                    if let Some(f) = &follower {
                        f.started(run);
                    }
                },
            )?;
            Ok((rows, firsts))
        },
        generations,
        popsize,
        search.scoring,
    );
    if let Some(f) = follower {
        f.finish();
    }
    result
}

/// The table for one seed, or for `seeds` seeds from `seed` on with their spread.
fn run_tables(
    out: &std::path::Path,
    seed: u64,
    seeds: Option<usize>,
    table: impl Fn(
        &std::path::Path,
        u64,
        &mut dyn FnMut(&str),
    ) -> anyhow::Result<(
        Vec<softspin_lab::table1::Row>,
        softspin_lab::table1::FirstSuccesses,
    )>,
    generations: u64,
    popsize: usize,
    scoring: softspin_analysis::optimize::campaign::Scoring,
) -> anyhow::Result<bool> {
    let out = out.to_path_buf();
    let one = |dir: &std::path::Path, seed: u64, progress: &mut dyn FnMut(&str)| {
        let (rows, firsts) = table(dir, seed, progress)?;
        let md = softspin_lab::table1::markdown(&rows, &firsts, generations, popsize, scoring);
        let path = dir.join("table1.md");
        softspin_schemas::atomic_file::write_atomically(&path, md.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
        let result =
            softspin_lab::report_inputs::table1_result(&rows, &firsts, generations, popsize);
        softspin_lab::report_inputs::write_table1_json(dir, &result)?;
        anyhow::Ok((md, softspin_lab::table1::SeedTable { seed, rows, firsts }))
    };
    let Some(k) = seeds else {
        let (md, _) = one(&out, seed, &mut |m| eprintln!("{m}"))?;
        print!("{md}");
        return Ok(true);
    };
    let mut tables = Vec::with_capacity(k);
    for s in (0..k as u64).map(|i| seed + i) {
        let dir = softspin_lab::table1::seed_dir(&out, s);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        eprintln!("seed {s} ({} of {k}) in {}", s - seed + 1, dir.display());
        let (_, table) = one(&dir, s, &mut |m| eprintln!("seed {s}: {m}"))?;
        eprintln!(
            "seed {s}: every bar {}",
            if table.passes() { "met" } else { "not met" }
        );
        tables.push(table);
    }
    let md = softspin_lab::table1::seeds_markdown(&tables, generations, popsize, scoring);
    for (name, text) in [
        ("table1-seeds.md", md.clone()),
        ("table1-seeds.csv", softspin_lab::table1::seeds_csv(&tables)),
    ] {
        let path = out.join(name);
        softspin_schemas::atomic_file::write_atomically(&path, text.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    print!("{md}");
    Ok(true)
}
