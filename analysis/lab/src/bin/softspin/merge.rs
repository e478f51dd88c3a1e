//! `softspin merge`: the shard tables of a sharded `softspin score` run as one table.

use super::*;
use softspin_analysis::score::merge::{merge, read_shards};
use softspin_analysis::score::tables::{is_csv, write_table_with_metadata};

/// Merge the shard tables of `softspin score --shard` (or of a Slurm array or Kubernetes
/// Indexed Job) into one table, rows in the order one machine scoring the whole list writes
/// them. Refused, naming the files, when a shard is missing, when two files hold the same
/// trials, or when shards were made with other settings (e.g. lambda), another model or from
/// another trial list; nothing is written then.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The merged per-trial table to write (`.parquet`, or `.csv`).
    pub out: PathBuf,
    /// Shard tables (`NAME.shard-IIII-of-NNNN.parquet`), or folders holding them.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Also merge the per-frame shard tables (found among the same files and folders) into
    /// this table.
    #[arg(long)]
    pub frames: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        out,
        shards,
        frames,
    } = args;
    let (trials, frame_shards) = read_shards(&shards)?;
    let ignored = frame_shards.len();
    let (merged, merged_frames) = merge(trials, frames.as_ref().map(|_| frame_shards))?;
    let inputs: Vec<&PathBuf> = merged
        .files
        .iter()
        .chain(merged_frames.iter().flat_map(|m| &m.files))
        .collect();
    for target in std::iter::once(&out).chain(&frames) {
        let same = |p: &PathBuf| {
            std::fs::canonicalize(p).ok() == std::fs::canonicalize(target).ok() && target.exists()
        };
        if inputs.iter().any(|p| same(p)) {
            anyhow::bail!(
                "{} is one of the shards being merged; write the merged table elsewhere",
                target.display()
            );
        }
    }
    if let (Some(path), Some(m)) = (&frames, merged_frames) {
        let mut df = m.df;
        let meta = if is_csv(path) {
            Vec::new()
        } else {
            m.provenance.to_metadata()
        };
        write_table_with_metadata(&mut df, path, &meta)?;
        eprintln!(
            "merged {} frames shard(s): {} rows; wrote {}",
            m.files.len(),
            df.height(),
            path.display()
        );
    } else if ignored > 0 {
        eprintln!("note: {ignored} frames shard(s) left out; --frames OUT merges them");
    }
    let mut df = merged.df;
    let meta = if is_csv(&out) {
        Vec::new()
    } else {
        merged.provenance.to_metadata()
    };
    write_table_with_metadata(&mut df, &out, &meta)?;
    eprintln!(
        "merged {} shard(s): {} trials; wrote {}",
        merged.files.len(),
        df.height(),
        out.display()
    );
    Ok(true)
}
