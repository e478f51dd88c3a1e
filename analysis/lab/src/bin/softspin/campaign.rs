//! `softspin campaign`: the learning loop on a rig: record, score and step each generation.

use super::*;

/// The learning loop on a rig (the simulated one, or a real one: --rig RIG.toml): record,
/// score and step each generation. Killed and run again, it continues and ends as an
/// uninterrupted run would.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub rig: RigArgs,
    /// Object to learn.
    #[arg(long)]
    pub object: String,
    /// Generations to run (the paper: 10; at least 1).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub generations: u64,
    /// `full` searches (s, d, g); `sd` keeps the grasp at the centre.
    #[arg(long, value_enum, default_value = "full")]
    pub space: SpaceArg,
    /// Candidates per generation (at least 2).
    #[arg(long, default_value_t = 13, value_parser = at_least(2))]
    pub popsize: usize,
    #[command(flatten)]
    pub steps: crate::StepArgs,
    /// How the confirmation (--confirm, `optimize confirm`) spends its population of trials:
    /// `race` (the mean and the top 3 candidates twice each, the 2 leading twice more, the
    /// leader once more) or `fixed` (the top 3 four times each, the mean once, as campaigns made before the race ran).
    #[arg(long, value_enum, default_value = "race")]
    pub confirmation: ConfirmationArg,
    /// `camera` records every trial and scores it from its frames; `seen` (simulated rig
    /// only) records nothing and scores each trial by the camera's reward modelled from the
    /// simulator's ground truth (the object's points in the fingertip box, from its pose) and
    /// the simulator's success: hundreds of times faster, to study the search over many seeds.
    #[arg(long, value_enum, default_value = "camera")]
    pub score: ScoreArg,
    /// Seed of the optimiser and of the simulated rig's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Trials scored in parallel (at least 1).
    #[arg(long, default_value_t = 2, value_parser = jobs_parser())]
    pub jobs: usize,
    /// Campaign folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Trial files to keep once scored: `all`, `best` (each generation's or evaluation's
    /// best-rewarded trial) or `none`; the tables keep every score. A trial is ~85 MB.
    #[arg(long, value_enum, default_value = "all")]
    pub keep_trials: KeepTrialsArg,
    /// After the generations, spend one more population's worth of trials re-trying the
    /// most promising actions and write CAMPAIGN/chosen.json, the action to use (a single
    /// trial's reward is noisy; the best-rewarded trial is often a lucky one).
    #[arg(long)]
    pub confirm: bool,
    /// Scoring settings for the campaign's trials, as for `softspin score --config` (the
    /// `softspin calibrate` output for this rig's camera). Kept as CAMPAIGN/score.toml, which
    /// a resumed run scores with; a campaign begun with other settings refuses it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// On the simulated rig, the camera model its trials are recorded with: `ideal` (colour
    /// and depth of one instant) or `d435` (a RealSense D435's exposure blur, rolling shutter,
    /// depth 8 ms after colour with its stereo shadow, noise and alignment; see
    /// `softspin-record run --camera`). The default is `d435`; a campaign keeps the one it began with (`ideal` for one begun before camera models existed).
    #[arg(long, value_parser = ["ideal", "d435"])]
    pub camera: Option<String>,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        rig,
        object,
        generations,
        space,
        popsize,
        steps,
        confirmation,
        score,
        seed,
        jobs,
        out,
        keep_trials,
        confirm,
        config,
        camera,
        live,
    } = args;

    let mut settings = campaign_settings(object, space, popsize, &steps, confirmation, seed, &out)?;
    settings.scoring = score.into();
    rig.check_scoring(score)?;
    let real = rig.real(seed)?;
    if let (Some(camera), Some(_)) = (&camera, &real) {
        anyhow::bail!(
            "--camera {camera} chooses the simulated rig's camera model; a real rig's camera \
             is the one in its rig file"
        );
    }
    if real.is_none() {
        // A resumed campaign keeps the camera it began with.
        let kept = softspin_lab::campaign_loop::kept_camera(&out);
        settings.camera =
            softspin_lab::campaign_loop::camera_setting(camera.as_deref(), kept.as_deref());
    }
    // One campaign, one rig: its trials' scores are not comparable across rigs.
    let marked = softspin_lab::rig_recorder::recorded_on(&out);
    match (&real, &marked) {
        (None, Some(file)) => anyhow::bail!(
            "campaign {} was recorded on the real rig {}; run it on that rig (--rig {}) or use \
             another folder",
            out.display(),
            file.display(),
            file.display()
        ),
        (Some(_), None) if out.join("state.json").exists() => anyhow::bail!(
            "campaign {} was recorded on the simulated rig; use another folder for the real rig",
            out.display()
        ),
        (Some(recorder), _) => softspin_lab::rig_recorder::mark_campaign(&out, recorder.rig_file())
            .with_context(|| format!("cannot write {}", out.join("recorded_on.json").display()))?,
        (None, None) => {}
    }
    if let Some(config) = &config {
        softspin_lab::campaign_loop::keep_score_config(&out, config)?;
    }
    eprintln!(
        "{:>4} {:>8} {:>8} {:>9} {:>8}",
        "gen", "best", "mean", "successes", "sigma"
    );
    let mut on_generation = |s: &softspin_lab::campaign_loop::GenerationSummary| {
        let label = if s.generation >= generations {
            format!("conf{}", s.round.max(1))
        } else {
            s.generation.to_string()
        };
        eprintln!(
            "{:>4} {:>8.3} {:>8.3} {:>5}/{:<3} {:>8.4}",
            label, s.best_reward, s.mean_reward, s.successes, s.trials, s.sigma
        );
    };
    // On a thread of this process (never the recorder's): the loop never waits on it.
    let live_view = live.start(&out)?;
    let chosen = match real {
        None => softspin_lab::campaign_loop::run_sim(
            &out,
            &settings,
            generations,
            seed,
            jobs,
            keep_trials.into(),
            confirm,
            &mut on_generation,
        ),
        Some(recorder) => softspin_lab::campaign_loop::run(
            &out,
            &settings,
            generations,
            &mut softspin_lab::campaign_loop::Trials::Recorded(&mut |plan, trials| {
                Ok(recorder.record(plan, trials, &[])?)
            }),
            jobs,
            keep_trials.into(),
            confirm,
            &mut on_generation,
        ),
    };
    crate::live::finish(live_view);
    let chosen = chosen?;
    match chosen {
        Some(c) => eprintln!(
            "campaign {} done; chosen action ({}, {}/{} confirmation trials successful) in {}",
            out.display(),
            c.source,
            c.successes,
            c.trials,
            out.join("chosen.json").display()
        ),
        // Name only a file that is there: a run that told no generation wrote none.
        None => match out.join("best.json") {
            best if best.is_file() => eprintln!(
                "campaign {} done; best action in {}",
                out.display(),
                best.display()
            ),
            _ => eprintln!(
                "campaign {} done; no generation was told, so there is no best action yet",
                out.display()
            ),
        },
    }
    Ok(true)
}
