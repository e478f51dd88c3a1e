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

/// Offline analysis of softspin trials: `inspect` a trial, `score` trials into tables,
/// `optimize` the action with CMA-ES one generation at a time. `campaign`, `eval`, `viz` and
/// `report` land with their issues.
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
        #[arg(long, default_value_t = 0.15)]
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
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Regenerate the paper's Table I on the simulated rig (runs eight campaigns and fourteen
    /// evaluations; resumable) and write OUT/table1.md.
    Table1 {
        /// Folder for the campaigns, evaluations and the table.
        #[arg(long)]
        out: PathBuf,
        /// Generations per campaign.
        #[arg(long, default_value_t = 10)]
        generations: u64,
        /// Trials per evaluation.
        #[arg(long, default_value_t = 10)]
        trials: usize,
        /// Seed of the optimisers and the rig.
        #[arg(long, default_value_t = 1)]
        seed: u64,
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
        /// `best` (a campaign's best action; needs --campaign) or an action JSON file.
        #[arg(long)]
        action: String,
        /// Campaign folder whose best.json `--action best` reads.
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
        #[arg(long, default_value_t = 0.15)]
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
    },
    /// CMA-ES over the action, one generation at a time.
    Optimize {
        #[command(subcommand)]
        command: OptimizeCommand,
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
        } => {
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            let (rows, firsts) =
                softspin_analysis::table1::run(&out, generations, trials, seed, &mut |m| {
                    eprintln!("{m}")
                })?;
            let md = softspin_analysis::table1::markdown(&rows, &firsts, generations);
            let path = out.join("table1.md");
            softspin_recorder::atomic_file::write_atomically(&path, md.as_bytes())
                .with_context(|| format!("cannot write {}", path.display()))?;
            print!("{md}");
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
        } => {
            let act: softspin_recorder::action::Action = if action == "best" {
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
                &out, &name, &object, &act, trials, seed, 2,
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
        } => {
            let settings = campaign_settings(object, &space, popsize, sigma, seed, &out)?;
            eprintln!(
                "{:>4} {:>8} {:>8} {:>9} {:>8}",
                "gen", "best", "mean", "successes", "sigma"
            );
            campaign::run_sim(&out, &settings, generations, seed, jobs, &mut |s| {
                eprintln!(
                    "{:>4} {:>8.3} {:>8.3} {:>5}/{:<3} {:>8.4}",
                    s.generation, s.best_reward, s.mean_reward, s.successes, s.trials, s.sigma
                );
            })?;
            eprintln!(
                "campaign {} done; best action in {}",
                out.display(),
                out.join("best.json").display()
            );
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
        Command::Score {
            paths,
            out,
            frames,
            config,
            jobs,
            cache,
            no_cache,
        } => {
            let config = match config {
                Some(p) => ScoreConfig::load(&p)?,
                None => ScoreConfig::default(),
            };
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
            let results = score_all(&trials, &config, cache_dir, jobs, &|r| {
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
