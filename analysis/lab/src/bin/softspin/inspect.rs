//! `softspin inspect`: what a trial file holds (topics, counts, duration, metadata) and its damage.

use super::*;
use softspin_analysis::inspect::{Integrity, inspect};

/// Print a trial file's topics, message counts, duration and metadata, and check all of it:
/// every chunk against its CRC and declared size, the data section against its CRC, the
/// summary's and the metadata's counts against what the file holds. A damaged file exits 1.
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
    let summary = if info.complete {
        "summary present"
    } else {
        "no summary"
    };
    let status = match &info.integrity {
        _ if fault.is_some() => {
            "UNFINISHED: stopped by a rig fault (file closed, summary present)".to_string()
        }
        Integrity::Complete {
            summary_problem: None,
        } => "complete (summary present)".to_string(),
        Integrity::Complete {
            summary_problem: Some(p),
        } => format!("complete (no summary to trust: {p}; the data section checks out)"),
        Integrity::Unfinished { .. } => "UNFINISHED: no summary".to_string(),
        Integrity::Damaged { .. } => format!("DAMAGED ({summary})"),
    };
    println!("  {status}, {:.3} s of messages", info.duration_secs());
    if let Some(fault) = fault {
        println!("  fault: {fault}");
    }
    match &info.integrity {
        Integrity::Unfinished { cut } => println!("  readable up to a cut: {cut}"),
        Integrity::Damaged { problems } => {
            for p in problems {
                println!("  damaged: {p}");
            }
        }
        Integrity::Complete { .. } => {}
    }
    let (chunks, failing) = info.chunks;
    println!(
        "  {chunks} chunk(s) checked against their CRC and declared size: {}",
        if failing == 0 {
            "all pass".to_string()
        } else {
            format!("{failing} fail")
        }
    );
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
            println!("  camera model {}", camera_model(&m.rig, &m.camera_model));
            if m.color_readout_ms > 0.0 {
                println!(
                    "  colour rolling shutter read out in {} ms (scoring turns masks back to \
                     mid-exposure)",
                    m.color_readout_ms
                );
            }
            if let Some(a) = &m.action {
                println!(
                    "  action: s = {:?} deg, d = {} s, g = {} mm",
                    a.servo_deltas_deg, a.catch_delay_secs, a.grasp_offset_mm
                );
            }
        }
        None => println!("  no /trial/metadata message"),
    }
    if info.is_damaged() {
        eprintln!(
            "{} is damaged (see above); `softspin score --allow-damaged` scores what survived",
            file.display()
        );
        return Ok(false);
    }
    Ok(true)
}

/// The camera model a trial's metadata names; a simulated trial recorded before camera models
/// were named had the ideal camera.
fn camera_model(rig: &str, named: &str) -> String {
    match (rig, named) {
        (_, name) if !name.is_empty() => name.to_string(),
        ("sim", _) => {
            "ideal (not named: recorded before the simulated rig had camera models)".into()
        }
        _ => "not named (a real camera)".into(),
    }
}
