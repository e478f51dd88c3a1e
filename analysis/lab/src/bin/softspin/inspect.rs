//! `softspin inspect`: Print a trial file's topics, message counts, duration and metadata.

use super::*;
use softspin_analysis::inspect::inspect;

/// Print a trial file's topics, message counts, duration and metadata.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Trial file (`.mcap`, or an unfinished `.mcap.partial`).
    pub file: PathBuf,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args { file } = args;

    let info = inspect(&file)?;
    println!("{}", file.display());
    let fault = info
        .metadata
        .as_ref()
        .filter(|m| !m.complete && !m.fault.is_empty())
        .map(|m| m.fault.as_str());
    println!(
        "  {}, {:.3} s of messages",
        match (info.complete, fault) {
            (_, Some(_)) => "UNFINISHED: stopped by a rig fault (file closed, summary present)",
            (true, None) => "complete (summary present)",
            (false, None) => "UNFINISHED: no summary",
        },
        info.duration_secs()
    );
    if let Some(fault) = fault {
        println!("  fault: {fault}");
    }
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
