//! `softspin`: offline analysis of recorded trials.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use softspin_analysis::campaign::{self, CampaignSettings};
use softspin_analysis::config::ScoreConfig;
use softspin_analysis::inspect::inspect;
use softspin_analysis::score::{find_trials, score_all};
use softspin_analysis::tables::{frames_frame, trials_frame, write_table};

/// Offline analysis of softspin trials: `inspect` a trial, `segment` it with the ONNX model,
/// `score` trials into tables, `optimize` the action with CMA-ES one generation at a time or
/// run the whole `campaign` on the simulated rig, `eval` an action, regenerate the paper's
/// `table1`, `viz` a trial or campaign in Rerun, and `report` campaigns as plots.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum OptimizeCommand {
    /// Start a campaign: CMA-ES from the hand-crafted initial action; writes generation 0's
    /// plan (record it with `softspin-record run --plan CAMPAIGN/gen000/plan.json`).
    Init {
        /// Object to learn.
        #[arg(long)]
        object: String,
        /// `full` searches (s, d, g); `sd` keeps the grasp at the centre.
        #[arg(long, value_parser = ["full", "sd"], default_value = "full")]
        space: String,
        /// Candidates per generation (the paper: 13).
        #[arg(long, default_value_t = 13)]
        popsize: usize,
        /// Initial step size, as a fraction of each parameter's range.
        #[arg(long, default_value_t = 0.05)]
        sigma: f64,
        /// Optimiser seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Campaign folder (its name is the campaign's name).
        #[arg(long)]
        out: PathBuf,
    },
    /// Tell the pending generation's scores and write the next generation's plan.
    Step {
        /// Campaign folder.
        campaign: PathBuf,
        /// Scores table (default: CAMPAIGN/genNNN/scores.parquet of the pending generation).
        #[arg(long)]
        scores: Option<PathBuf>,
    },
    /// After the last generation: write CAMPAIGN/confirm/plan.json, one population's worth of
    /// trials re-trying the most promising actions (successful candidates whose neighbours
    /// also succeeded, and the CMA-ES mean). Record it, score it into
    /// CAMPAIGN/confirm/scores.parquet, then run `optimize choose`.
    Confirm {
        /// Campaign folder.
        campaign: PathBuf,
    },
    /// Choose the action with the best success rate in the scored confirmation trials and
    /// write CAMPAIGN/chosen.json (`softspin eval --action chosen` reads it).
    Choose {
        /// Campaign folder.
        campaign: PathBuf,
    },
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Write a report of one or more campaigns to OUT: learning curves, theta_z traces of the
    /// initial and the best action (one fresh trial each on the simulated rig), success against
    /// the grasp offset g, Table I with 95% Wilson intervals (with --table1) and the
    /// sensitivity of labels and rewards to lambda and n (the campaigns re-scored on a grid).
    /// Plots are PNG and SVG; OUT/index.md embeds them with the numbers behind them; the
    /// tables made for it are in OUT/inputs/.
    Report {
        /// Campaign folders (`softspin campaign --out`); several are drawn in one plot.
        #[arg(required = true)]
        campaigns: Vec<PathBuf>,
        /// Report folder (index.md, plots, inputs/).
        #[arg(long)]
        out: PathBuf,
        /// Folder of a `softspin table1` run (its table1.json), or the table1.json itself.
        #[arg(long)]
        table1: Option<PathBuf>,
        /// Seed of the simulated rig for the traced trials.
        #[arg(long, default_value_t = 1000)]
        seed: u64,
        /// Trials scored in parallel.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Skip recording the traces of the initial and the best action.
        #[arg(long)]
        no_traces: bool,
        /// Keep the traced trials' MCAP files (about 85 MB each) in OUT/inputs/NAME/trials.
        #[arg(long)]
        keep_trace_trials: bool,
    },
    /// Regenerate the paper's Table I on the simulated rig (runs eight campaigns and fourteen
    /// evaluations; resumable) and write OUT/table1.md.
    Table1 {
        /// Folder for the campaigns, evaluations and the table.
        #[arg(long)]
        out: PathBuf,
        /// Populations of 13 trials per campaign: all but the last are CMA-ES generations, the
        /// last re-tries the most promising actions to choose the one evaluated (the paper: 10).
        #[arg(long, default_value_t = 10)]
        generations: u64,
        /// Trials per evaluation.
        #[arg(long, default_value_t = 10)]
        trials: usize,
        /// Seed of the optimisers and the rig.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Trial files to keep once scored: `all`, `best` (each generation's or evaluation's
        /// best-rewarded trial) or `none`; the tables keep every score. A trial is ~85 MB.
        #[arg(long, value_enum, default_value = "best")]
        keep_trials: campaign::KeepTrials,
    },
    /// Evaluate an action: record TRIALS trials on the simulated rig, score them, and report
    /// successes (by the analysis label and by ground truth) with 95% Wilson intervals.
    Eval {
        /// Rig to record on.
        #[arg(long, value_parser = ["sim"], default_value = "sim")]
        rig: String,
        /// Object in the slot.
        #[arg(long)]
        object: String,
        /// `chosen` (a campaign's confirmed action, chosen.json), `best` (its best-rewarded
        /// trial, best.json; both need --campaign) or an action JSON file.
        #[arg(long)]
        action: String,
        /// Campaign folder whose chosen.json or best.json `--action chosen|best` reads.
        #[arg(long)]
        campaign: Option<PathBuf>,
        /// Trials to run.
        #[arg(long, default_value_t = 10)]
        trials: usize,
        /// Seed of the simulated rig's noise.
        #[arg(long, default_value_t = 1000)]
        seed: u64,
        /// Folder for the evaluation's trials (default: CAMPAIGN/eval-OBJECT or eval-OBJECT).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Trial files to keep once scored: `all`, `best` (each generation's or evaluation's
        /// best-rewarded trial) or `none`; the tables keep every score. A trial is ~85 MB.
        #[arg(long, value_enum, default_value = "all")]
        keep_trials: campaign::KeepTrials,
    },
    /// The learning loop on the simulated rig: record, score and step each generation. Killed
    /// and run again, it continues and ends as an uninterrupted run would.
    Campaign {
        /// Rig to record on.
        #[arg(long, value_parser = ["sim"], default_value = "sim")]
        rig: String,
        /// Object to learn.
        #[arg(long)]
        object: String,
        /// Generations to run (the paper: 10).
        #[arg(long, default_value_t = 10)]
        generations: u64,
        /// `full` searches (s, d, g); `sd` keeps the grasp at the centre.
        #[arg(long, value_parser = ["full", "sd"], default_value = "full")]
        space: String,
        /// Candidates per generation.
        #[arg(long, default_value_t = 13)]
        popsize: usize,
        /// Initial step size, as a fraction of each parameter's range.
        #[arg(long, default_value_t = 0.05)]
        sigma: f64,
        /// Seed of the optimiser and of the simulated rig's noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Trials scored in parallel.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Campaign folder.
        #[arg(long)]
        out: PathBuf,
        /// Trial files to keep once scored: `all`, `best` (each generation's or evaluation's
        /// best-rewarded trial) or `none`; the tables keep every score. A trial is ~85 MB.
        #[arg(long, value_enum, default_value = "all")]
        keep_trials: campaign::KeepTrials,
        /// After the generations, spend one more population's worth of trials re-trying the
        /// most promising actions and write CAMPAIGN/chosen.json, the action to use (a single
        /// trial's reward is noisy; the best-rewarded trial is often a lucky one).
        #[arg(long)]
        confirm: bool,
    },
    /// CMA-ES over the action, one generation at a time.
    Optimize {
        #[command(subcommand)]
        command: OptimizeCommand,
    },
    /// Segment one trial with the ONNX model (markers on frame 0 as prompts, then mask
    /// propagation) and write each frame's mask as OUT/mask_NNN.png; with --logits also the
    /// low-resolution logits (OUT/logits_NNN.npy, numpy's format) and the decoder calls
    /// (OUT/calls.json), so another runtime can repeat them.
    Segment {
        /// Trial file.
        trial: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Only the first N frames.
        #[arg(long)]
        frames: Option<usize>,
        /// Also write logits and decoder calls.
        #[arg(long)]
        logits: bool,
        /// Model manifest (default: the shipped model).
        #[arg(long)]
        model: Option<PathBuf>,
        /// ONNX Runtime library (default: ORT_DYLIB_PATH, else the project's .venv).
        #[arg(long)]
        ort_lib: Option<PathBuf>,
        /// Execution provider.
        #[arg(long, value_enum, default_value = "cpu")]
        device: softspin_analysis::onnx_runtime::Device,
    },
    /// Score trials: reward (r_rot - lambda p_fall) and success label per trial, and the pen's
    /// state per frame. A failed trial becomes a row with its error; the exit code is 1 when
    /// any trial failed.
    Score {
        /// Trial files or folders (searched recursively for `.mcap` files).
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// Per-trial table (`.parquet`, or `.csv`).
        #[arg(long)]
        out: PathBuf,
        /// Per-frame table (`.parquet`, or `.csv`).
        #[arg(long)]
        frames: Option<PathBuf>,
        /// Scoring settings (TOML: lambda, n_points, success_min_turns, fingertip_box).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Trials scored in parallel.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Folder of cached masks: re-scoring with other settings skips segmentation.
        #[arg(long, default_value = ".softspin-cache")]
        cache: PathBuf,
        /// Do not read or write the mask cache.
        #[arg(long)]
        no_cache: bool,
        #[command(flatten)]
        segmenter: SegmenterArgs,
    },
    /// Visualise a trial or a campaign in Rerun: write an .rrd file (or --spawn a viewer).
    ///
    /// A trial (TRIAL.mcap): colour and depth frames under the camera's pinhole, the markers,
    /// the mask over the colour frame, the segmented and box-filtered clouds, the fingertip
    /// box and the PCA axis in 3D; theta_z (wrapped and unwrapped), points in the box and the
    /// reward so far as plots, scored by the same pipeline as `softspin score` (so the values
    /// equal its tables); servo goals and positions, the arm pose, the phases; and on
    /// simulated trials the ground truth (mask, markers, axis, unwrapped theta_z, support)
    /// beside the estimates. Timelines: `time` (from the trial start) and `frame`.
    ///
    /// A campaign folder (with campaign.json): every candidate's reward per generation, the
    /// best and mean, successes, and the CMA-ES mean and step size of each generation
    /// (replayed from the scores and checked against state.json), plus the best trial's view
    /// as a second recording in the same file.
    ///
    /// The file opens laid out (`rerun FILE.rrd`; the viewer is in the venv that
    /// scripts/setup.sh makes: .venv/bin/rerun). By default it is written next to the input
    /// (TRIAL.rrd, CAMPAIGN/campaign.rrd), atomically; an existing file that softspin did not
    /// write is never replaced without --force.
    Viz {
        /// A trial file (`.mcap`, or an unfinished `.mcap.partial`) or a campaign folder.
        input: PathBuf,
        /// Write the recording to this `.rrd` file (default: next to the input).
        #[arg(long, conflicts_with = "spawn")]
        out: Option<PathBuf>,
        /// Stream to a new Rerun viewer instead of writing a file (`rerun` on PATH, or --viewer).
        #[arg(long)]
        spawn: bool,
        /// The viewer executable for --spawn (e.g. .venv/bin/rerun).
        #[arg(long, requires = "spawn")]
        viewer: Option<PathBuf>,
        /// Replace an existing output file even if softspin did not write it.
        #[arg(long)]
        force: bool,
        /// Scoring settings, as for `softspin score --config` (lambda, n_points, ...).
        #[arg(long)]
        config: Option<PathBuf>,
        /// `softspin score`'s segment cache, read for masks already computed (default:
        /// .softspin-cache, or CAMPAIGN/cache for a campaign); viz never writes it.
        #[arg(long, conflicts_with = "no_cache")]
        cache: Option<PathBuf>,
        /// Segment every frame, ignoring any cache.
        #[arg(long)]
        no_cache: bool,
        #[command(flatten)]
        segmenter: SegmenterArgs,
    },
    /// Print a trial file's topics, message counts, duration and metadata.
    Inspect {
        /// Trial file (`.mcap`, or an unfinished `.mcap.partial`).
        file: PathBuf,
    },
}

/// Campaign settings from the command line; the folder's name is the campaign's name.
fn campaign_settings(
    object: String,
    space: &str,
    popsize: usize,
    sigma0: f64,
    seed: u64,
    out: &std::path::Path,
) -> anyhow::Result<CampaignSettings> {
    let objects = softspin_recorder::plan::OBJECTS;
    if !objects.contains(&object.as_str()) {
        anyhow::bail!(
            "unknown object {object:?}; expected one of {}",
            objects.join(", ")
        );
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| softspin_recorder::plan::is_valid_id(n))
        .with_context(|| {
            format!(
                "campaign folder {} must end in a name of letters, digits, '-' or '_'",
                out.display()
            )
        })?;
    let space = if space == "sd" {
        softspin_recorder::action::SearchSpace::Sd
    } else {
        softspin_recorder::action::SearchSpace::Full
    };
    Ok(CampaignSettings {
        name,
        object,
        space,
        popsize,
        sigma0,
        seed,
    })
}

fn run(cli: Cli) -> anyhow::Result<bool> {
    match cli.command {
        Command::Table1 {
            out,
            generations,
            trials,
            seed,
            keep_trials,
        } => {
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            let (rows, firsts) = softspin_analysis::table1::run(
                &out,
                generations,
                trials,
                seed,
                keep_trials,
                &mut |m| eprintln!("{m}"),
            )?;
            let md = softspin_analysis::table1::markdown(&rows, &firsts, generations);
            let path = out.join("table1.md");
            softspin_recorder::atomic_file::write_atomically(&path, md.as_bytes())
                .with_context(|| format!("cannot write {}", path.display()))?;
            let result =
                softspin_analysis::report_inputs::table1_result(&rows, &firsts, generations);
            softspin_analysis::report_inputs::write_table1_json(&out, &result)?;
            print!("{md}");
            Ok(true)
        }
        Command::Report {
            campaigns,
            out,
            table1,
            seed,
            jobs,
            no_traces,
            keep_trace_trials,
        } => {
            let options = softspin_analysis::report_inputs::Options {
                seed,
                jobs,
                traces: !no_traces,
                keep_trials: keep_trace_trials,
            };
            let inputs = softspin_analysis::report_inputs::prepare(
                &campaigns,
                table1.as_deref(),
                &out,
                &options,
                &mut |m| eprintln!("{m}"),
            )?;
            let report = softspin_notebooks::write_report(&inputs, &out)?;
            eprintln!(
                "wrote {} and {} plot(s) (PNG and SVG)",
                report.index.display(),
                report.plots.len()
            );
            Ok(true)
        }
        Command::Eval {
            rig: _,
            object,
            action,
            campaign: campaign_dir,
            trials,
            seed,
            out,
            keep_trials,
        } => {
            let act: softspin_recorder::action::Action = if action == "chosen" {
                let dir = campaign_dir
                    .as_ref()
                    .context("--action chosen needs --campaign DIR")?;
                softspin_analysis::confirm::read_chosen(dir)
                    .context("run the campaign with --confirm (or `optimize confirm` and `optimize choose`) first")?
                    .action
            } else if action == "best" {
                let dir = campaign_dir
                    .as_ref()
                    .context("--action best needs --campaign DIR")?;
                let path = dir.join("best.json");
                let text = std::fs::read_to_string(&path).with_context(|| {
                    format!("cannot read {}: run the campaign first", path.display())
                })?;
                let best: campaign::Best = serde_json::from_str(&text)
                    .with_context(|| format!("{} is not a best-action file", path.display()))?;
                best.action
            } else {
                let text = std::fs::read_to_string(&action)
                    .with_context(|| format!("cannot read action file {action}"))?;
                serde_json::from_str(&text)
                    .with_context(|| format!("{action} is not a valid action"))?
            };
            act.validate().with_context(|| format!("action {action}"))?;
            let name = format!("eval-{object}");
            let out = out.unwrap_or_else(|| match &campaign_dir {
                Some(d) => d.join(&name),
                None => PathBuf::from(&name),
            });
            let e = softspin_analysis::evaluate::evaluate_sim(
                &out,
                &name,
                &object,
                &act,
                trials,
                seed,
                2,
                keep_trials,
            )?;
            let (l0, l1) =
                softspin_analysis::evaluate::wilson_interval(e.label_successes, e.trials);
            let (t0, t1) =
                softspin_analysis::evaluate::wilson_interval(e.truth_successes, e.trials);
            println!(
                "{object}: {} / {} by the analysis label (95% Wilson {:.2}..{:.2})",
                e.label_successes, e.trials, l0, l1
            );
            println!(
                "{object}: {} / {} by ground truth (95% Wilson {:.2}..{:.2})",
                e.truth_successes, e.trials, t0, t1
            );
            if e.failed > 0 {
                println!("{object}: {} trial(s) failed to score", e.failed);
            }
            Ok(e.failed == 0)
        }
        Command::Campaign {
            rig: _,
            object,
            generations,
            space,
            popsize,
            sigma,
            seed,
            jobs,
            out,
            keep_trials,
            confirm,
        } => {
            let settings = campaign_settings(object, &space, popsize, sigma, seed, &out)?;
            eprintln!(
                "{:>4} {:>8} {:>8} {:>9} {:>8}",
                "gen", "best", "mean", "successes", "sigma"
            );
            let chosen = campaign::run_sim(
                &out,
                &settings,
                generations,
                seed,
                jobs,
                keep_trials,
                confirm,
                &mut |s| {
                    let label = if s.generation >= generations {
                        "conf".to_string()
                    } else {
                        s.generation.to_string()
                    };
                    eprintln!(
                        "{:>4} {:>8.3} {:>8.3} {:>5}/{:<3} {:>8.4}",
                        label, s.best_reward, s.mean_reward, s.successes, s.trials, s.sigma
                    );
                },
            )?;
            match chosen {
                Some(c) => eprintln!(
                    "campaign {} done; chosen action ({}, {}/{} confirmation trials successful) in {}",
                    out.display(),
                    c.source,
                    c.successes,
                    c.trials,
                    out.join("chosen.json").display()
                ),
                None => eprintln!(
                    "campaign {} done; best action in {}",
                    out.display(),
                    out.join("best.json").display()
                ),
            }
            Ok(true)
        }
        Command::Optimize {
            command:
                OptimizeCommand::Init {
                    object,
                    space,
                    popsize,
                    sigma,
                    seed,
                    out,
                },
        } => {
            let settings = campaign_settings(object, &space, popsize, sigma, seed, &out)?;
            let plan = campaign::init(&out, &settings)?;
            eprintln!(
                "campaign {}: generation 0's plan is {}",
                out.display(),
                plan.display()
            );
            Ok(true)
        }
        Command::Optimize {
            command:
                OptimizeCommand::Step {
                    campaign: dir,
                    scores,
                },
        } => {
            let plan = campaign::step(&dir, scores.as_deref())?;
            eprintln!(
                "campaign {}: next plan is {}",
                dir.display(),
                plan.display()
            );
            Ok(true)
        }
        Command::Optimize {
            command: OptimizeCommand::Confirm { campaign: dir },
        } => {
            let (settings, told) = campaign::settings_and_told(&dir)?;
            softspin_analysis::confirm::write_plan(&dir, &settings, told)?;
            eprintln!(
                "campaign {}: confirmation plan of generations 0..{told} is {}",
                dir.display(),
                softspin_analysis::confirm::confirm_dir(&dir)
                    .join("plan.json")
                    .display()
            );
            Ok(true)
        }
        Command::Optimize {
            command: OptimizeCommand::Choose { campaign: dir },
        } => {
            let (settings, told) = campaign::settings_and_told(&dir)?;
            let c = softspin_analysis::confirm::write_chosen(&dir, &settings, told)?;
            eprintln!(
                "campaign {}: chose {} ({}/{} confirmation trials successful, mean reward {:.3}); written to {}",
                dir.display(),
                c.source,
                c.successes,
                c.trials,
                c.mean_reward,
                dir.join("chosen.json").display()
            );
            Ok(true)
        }
        Command::Segment {
            trial,
            out,
            frames,
            logits,
            model,
            ort_lib,
            device,
        } => {
            use softspin_analysis::sam_segmenter::{RuntimeOptions, SamModel};
            let options = RuntimeOptions {
                library: ort_lib,
                device,
                threads: 0,
            };
            let model = match model {
                Some(m) => SamModel::load(&m, &options)?,
                None => SamModel::shipped(&options)?,
            };
            let s = softspin_analysis::segment_export::export(&trial, &model, &out, frames, logits)
                .map_err(anyhow::Error::msg)?;
            eprintln!("segmented {} frame(s) into {}", s.frames, s.out.display());
            Ok(true)
        }
        Command::Score {
            paths,
            out,
            frames,
            config,
            jobs,
            cache,
            no_cache,
            segmenter,
        } => {
            let config = match config {
                Some(p) => ScoreConfig::load(&p)?,
                None => ScoreConfig::default(),
            };
            let segmenters = segmenter.segmenters(jobs);
            let trials = find_trials(&paths)?;
            if trials.is_empty() {
                anyhow::bail!("no .mcap trial files under {paths:?}");
            }
            let bar = ProgressBar::new(trials.len() as u64);
            bar.set_style(
                ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} trials {elapsed} (eta {eta}) {msg}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let cache_dir = (!no_cache).then_some(cache.as_path());
            if no_cache {
                // Every trial needs the model: fail once, clearly, if it cannot run.
                segmenters.check().map_err(anyhow::Error::msg)?;
            }
            let results = score_all(&trials, &config, cache_dir, &segmenters, jobs, &|r| {
                bar.inc(1);
                if let Some(e) = &r.row.error {
                    bar.println(format!("failed: {e}"));
                }
            })?;
            bar.finish_and_clear();
            let rows: Vec<_> = results.iter().map(|r| r.row.clone()).collect();
            let mut df = trials_frame(&rows).context("building the trials table")?;
            write_table(&mut df, &out)?;
            if let Some(fpath) = &frames {
                let per: Vec<_> = results
                    .iter()
                    .map(|r| (r.row.trial_id.clone(), r.frames.clone()))
                    .collect();
                let mut df = frames_frame(&per).context("building the frames table")?;
                write_table(&mut df, fpath)?;
            }
            let failed = results.iter().filter(|r| r.row.error.is_some()).count();
            let cached = results.iter().filter(|r| r.masks_from_cache).count();
            let wins = results
                .iter()
                .filter(|r| r.row.success == Some(true))
                .count();
            eprintln!(
                "scored {} trial(s): {wins} successes, {failed} failed; masks: {} segmented, {cached} from cache; wrote {}",
                results.len(),
                results.len() - failed - cached,
                out.display()
            );
            Ok(failed == 0)
        }
        Command::Viz {
            input,
            out,
            spawn,
            viewer,
            force,
            config,
            cache,
            no_cache,
            segmenter,
        } => {
            use softspin_analysis::viz;
            let config = match config {
                Some(p) => ScoreConfig::load(&p)?,
                None => ScoreConfig::default(),
            };
            let target = if spawn {
                Some(viz::Target::Spawn(viewer))
            } else {
                out.map(viz::Target::File)
            };
            let outcome = viz::run(&viz::Request {
                input,
                target,
                force,
                config,
                segmenters: segmenter.segmenters(1),
                cache: match (no_cache, cache) {
                    (true, _) => viz::Cache::Off,
                    (false, Some(d)) => viz::Cache::Dir(d),
                    (false, None) => viz::Cache::Default,
                },
            })?;
            eprint!("{}", viz::describe(&outcome));
            Ok(true)
        }
        Command::Inspect { file } => {
            let info = inspect(&file)?;
            println!("{}", file.display());
            println!(
                "  {}, {:.3} s of messages",
                if info.complete {
                    "complete (summary present)"
                } else {
                    "UNFINISHED: no summary"
                },
                info.duration_secs()
            );
            if let Some(why) = &info.truncated {
                println!("  readable up to a cut: {why}");
            }
            println!("  {:<28} {:<28} {:>9}", "topic", "schema", "messages");
            for (topic, t) in &info.topics {
                println!("  {topic:<28} {:<28} {:>9}", t.schema, t.messages);
            }
            match &info.metadata {
                Some(m) => {
                    println!(
                        "  trial {} (object {}, generation {}, candidate {})",
                        m.trial_id, m.object, m.generation, m.candidate_id
                    );
                    println!(
                        "  rig {}, seed {}, {}, {} frames at {} fps, {} dropped",
                        m.rig, m.seed, m.software_version, m.frame_count, m.fps, m.dropped_frames
                    );
                    if let Some(a) = &m.action {
                        println!(
                            "  action: s = {:?} deg, d = {} s, g = {} mm",
                            a.servo_deltas_deg, a.catch_delay_secs, a.grasp_offset_mm
                        );
                    }
                }
                None => println!("  no /trial/metadata message"),
            }
            Ok(true)
        }
    }
}

/// Which segmenter `softspin score` (and `softspin viz`) runs, and how.
#[derive(Debug, clap::Args)]
struct SegmenterArgs {
    /// Segmenter: `onnx` (the SAM-style ONNX model; the shipped one unless --model) or
    /// `region` (model-free region growing; needs no ONNX Runtime).
    #[arg(long, value_enum, default_value = "onnx")]
    segmenter: SegmenterKind,
    /// Model manifest (TOML) of your own ONNX export, e.g. SAM 2's encoder and decoder; see
    /// models/segmenter/softspin-seg.toml for the format. Default: the shipped model.
    #[arg(long)]
    model: Option<PathBuf>,
    /// ONNX Runtime library (libonnxruntime.so, 1.24 or newer). Default: ORT_DYLIB_PATH, else
    /// the onnxruntime wheel in the project's .venv.
    #[arg(long)]
    ort_lib: Option<PathBuf>,
    /// Execution provider: `cpu`, or `cuda` with a GPU build of ONNX Runtime.
    #[arg(long, value_enum, default_value = "cpu")]
    device: softspin_analysis::onnx_runtime::Device,
}

/// `--segmenter` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SegmenterKind {
    /// The ONNX model.
    Onnx,
    /// Region growing.
    Region,
}

impl SegmenterArgs {
    fn segmenters(&self, jobs: usize) -> softspin_analysis::score::Segmenters {
        use softspin_analysis::score::{SegmenterSpec, Segmenters, threads_per_job};
        let spec = match (self.segmenter, &self.model) {
            (SegmenterKind::Region, _) => SegmenterSpec::Region,
            (SegmenterKind::Onnx, Some(m)) => SegmenterSpec::Manifest(m.clone()),
            (SegmenterKind::Onnx, None) => SegmenterSpec::Shipped,
        };
        Segmenters::new(
            spec,
            softspin_analysis::sam_segmenter::RuntimeOptions {
                library: self.ort_lib.clone(),
                device: self.device,
                threads: threads_per_job(jobs),
            },
        )
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
