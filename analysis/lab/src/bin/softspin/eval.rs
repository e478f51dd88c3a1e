//! `softspin eval`: an action evaluated over fresh trials on a rig, successes with Wilson intervals.

use super::*;

/// Evaluate an action: record TRIALS trials on a rig (the simulated one, or a real one: --rig
/// RIG.toml), score them, and report successes (by the analysis label, by ground truth on the
/// simulated rig, by the operator with --confirm-by-operator) with 95% Wilson intervals.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub rig: RigArgs,
    /// On a real rig, ask the operator "success? [y/n]" after each trial (the paper's human
    /// label); the answers go into the trials folder (operator_labels.json) and the
    /// `operator_success` column of OUT/scores.parquet, and are counted beside the label.
    #[arg(long)]
    pub confirm_by_operator: bool,
    /// Object in the slot.
    #[arg(long)]
    pub object: String,
    /// `chosen` (a campaign's confirmed action, chosen.json), `best` (its best-rewarded
    /// trial, best.json; both need --campaign) or an action JSON file.
    #[arg(long)]
    pub action: String,
    /// Campaign folder whose chosen.json or best.json `--action chosen|best` reads.
    #[arg(long)]
    pub campaign: Option<PathBuf>,
    /// Trials to run.
    #[arg(long, default_value_t = 10, value_parser = at_least(1))]
    pub trials: usize,
    /// `camera` records every trial and scores it from its frames; `seen` (simulated rig
    /// only) records nothing and scores each trial by the camera's reward modelled from the
    /// simulator's ground truth (the object's points in the fingertip box, from its pose) and
    /// the simulator's success: hundreds of times faster, to study the search over many seeds.
    #[arg(long, value_enum, default_value = "camera")]
    pub score: ScoreArg,
    /// Seed of the simulated rig's noise.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Folder for the evaluation's trials (default: CAMPAIGN/eval-OBJECT or eval-OBJECT).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Trial files to keep once scored: `all`, `best` (each generation's or evaluation's
    /// best-rewarded trial) or `none`; the tables keep every score. A trial is ~85 MB.
    #[arg(long, value_enum, default_value = "all")]
    pub keep_trials: KeepTrialsArg,
    /// Scoring settings for the trials, as for `softspin score --config` (the `softspin
    /// calibrate` output for this rig's camera); by default the campaign's (--campaign DIR
    /// with a DIR/score.toml), else the defaults. Kept as OUT/score.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// On the simulated rig, the camera model its trials are recorded with: `ideal` (colour
    /// and depth of one instant) or `d435` (a RealSense D435's exposure blur, rolling shutter,
    /// depth 8 ms after colour with its stereo shadow, noise and alignment; see
    /// `softspin-record run --camera`). By default the campaign's (--campaign DIR), else `d435`.
    #[arg(long, value_parser = ["ideal", "d435"])]
    pub camera: Option<String>,
    #[command(flatten)]
    pub live: crate::live::LiveArgs,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        rig,
        confirm_by_operator,
        object,
        action,
        campaign: campaign_dir,
        trials,
        score,
        seed,
        out,
        keep_trials,
        config,
        camera,
        live,
    } = args;

    let act: softspin_schemas::action::Action = if action == "chosen" {
        let dir = campaign_dir
            .as_ref()
            .context("--action chosen needs --campaign DIR")?;
        softspin_analysis::optimize::confirm::read_chosen(dir)
                .context("run the campaign with --confirm (or `optimize confirm` and `optimize choose`) first")?
                .action
    } else if action == "best" {
        let dir = campaign_dir
            .as_ref()
            .context("--action best needs --campaign DIR")?;
        let path = dir.join("best.json");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}: run the campaign first", path.display()))?;
        let best: softspin_analysis::optimize::campaign::Best = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a best-action file", path.display()))?;
        best.action
    } else {
        let text = std::fs::read_to_string(&action)
            .with_context(|| format!("cannot read action file {action}"))?;
        serde_json::from_str(&text).with_context(|| format!("{action} is not a valid action"))?
    };
    act.validate().with_context(|| format!("action {action}"))?;
    rig.check_scoring(score)?;
    let name = format!("eval-{object}");
    let out = out.unwrap_or_else(|| match &campaign_dir {
        Some(d) => d.join(&name),
        None => PathBuf::from(&name),
    });
    let config = config.or_else(|| {
        campaign_dir
            .as_ref()
            .map(|d| d.join(softspin_lab::campaign_loop::SCORE_CONFIG_FILE))
            .filter(|f| f.is_file())
    });
    if let Some(config) = &config {
        softspin_lab::campaign_loop::keep_score_config(&out, config)?;
    }
    let real = rig.real(seed)?;
    if real.is_some()
        && let Some(c) = &camera
    {
        anyhow::bail!(
            "--camera {c} chooses the simulated rig's camera model; a real rig's camera is the \
             one in its rig file"
        );
    }
    let kept = campaign_dir
        .as_deref()
        .and_then(softspin_lab::campaign_loop::kept_camera);
    let camera = softspin_lab::campaign_loop::camera_setting(camera.as_deref(), kept.as_deref());
    // On a thread of this process (never the recorder's): the evaluation never waits on it.
    let live_view = live.start(&out)?;
    let e = match real {
        None => {
            if confirm_by_operator {
                anyhow::bail!(
                    "--confirm-by-operator asks a person at a real rig; the simulated rig's \
                     trials have ground truth instead"
                );
            }
            softspin_lab::evaluate::evaluate_sim(
                &out,
                &name,
                &object,
                &act,
                trials,
                seed,
                score.into(),
                &camera,
                2,
                keep_trials.into(),
            )
        }
        Some(recorder) => {
            let extra: &[&str] = if confirm_by_operator {
                &["--ask-success"]
            } else {
                &[]
            };
            softspin_lab::evaluate::evaluate(
                &out,
                &name,
                &object,
                &act,
                trials,
                &mut softspin_lab::campaign_loop::Trials::Recorded(&mut |plan, dir| {
                    Ok(recorder.record(plan, dir, extra)?)
                }),
                2,
                keep_trials.into(),
            )
        }
    };
    crate::live::finish(live_view);
    let e = e?;
    let (l0, l1) = softspin_lab::evaluate::wilson_interval(e.label_successes, e.trials);
    let (t0, t1) = softspin_lab::evaluate::wilson_interval(e.truth_successes, e.trials);
    println!(
        "{object}: {} / {} by the analysis label (95% Wilson {:.2}..{:.2})",
        e.label_successes, e.trials, l0, l1
    );
    if e.truth_trials > 0 {
        println!(
            "{object}: {} / {} by ground truth (95% Wilson {:.2}..{:.2})",
            e.truth_successes, e.trials, t0, t1
        );
    } else {
        println!("{object}: no ground truth (a real rig)");
    }
    if e.operator_trials > 0 {
        let (o0, o1) =
            softspin_lab::evaluate::wilson_interval(e.operator_successes, e.operator_trials);
        println!(
            "{object}: {} / {} by the operator (95% Wilson {o0:.2}..{o1:.2})",
            e.operator_successes, e.operator_trials
        );
    }
    println!("scores in {}", out.join("scores.parquet").display());
    if e.failed > 0 {
        println!("{object}: {} trial(s) failed to score", e.failed);
    }
    Ok(e.failed == 0)
}
