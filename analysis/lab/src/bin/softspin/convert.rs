//! `softspin convert`: re-encode trials' colour and depth frames (raw, png, jpeg) into another
//! folder, every other message kept byte for byte.

use super::*;
use softspin_lab::convert::{Converted, convert_trial};
use softspin_trial::image_encoding::{DEFAULT_JPEG_QUALITY, ImageFormat};

/// Re-encode trials' frames into DIR: `--images png` (colour and depth lossless, about half
/// of raw), `jpeg` (colour JPEG at --jpeg-quality, depth lossless PNG) or `raw`. Every other
/// message is copied byte for byte with its times; each file is written as
/// `NAME.mcap.partial` and renamed once complete, and a file already in DIR is skipped, so a
/// stopped run resumes. A damaged trial or a ROS 2 bag is reported and the others go on
/// (exit 1).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Trial files or folders (searched recursively for `.mcap` files).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// How the frames are stored in the copies.
    #[arg(long, value_parser = ["raw", "png", "jpeg"])]
    pub images: String,
    /// JPEG quality of `--images jpeg`, 1 to 100.
    #[arg(long, default_value_t = DEFAULT_JPEG_QUALITY, value_parser = clap::value_parser!(u8).range(1..=100))]
    pub jpeg_quality: u8,
    /// Folder for the converted trials (same file names).
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs the subcommand; `Ok(false)` is a run that finished with failures to report.
pub fn run(args: Args) -> anyhow::Result<bool> {
    let Args {
        paths,
        images,
        jpeg_quality,
        out,
    } = args;
    let images = match images.as_str() {
        "png" => ImageFormat::Png,
        "jpeg" => ImageFormat::Jpeg {
            quality: jpeg_quality,
        },
        _ => ImageFormat::Raw,
    };
    let trials = softspin_analysis::score::batch::find_trials(&paths)?;
    if trials.is_empty() {
        anyhow::bail!("no .mcap trial files under {paths:?}");
    }
    let (mut written, mut skipped, mut failed) = (0, 0, 0);
    for t in &trials {
        match convert_trial(t, &out, images) {
            Ok(Converted::Written(p)) => {
                written += 1;
                eprintln!("converted: {} -> {}", t.display(), p.display());
            }
            Ok(Converted::Skipped(p)) => {
                skipped += 1;
                eprintln!("skipped (already converted): {}", p.display());
            }
            Err(e) => {
                failed += 1;
                eprintln!("failed: {e}");
            }
        }
    }
    eprintln!(
        "{written} trial(s) converted to {images}, {skipped} already there, {failed} failed; in {}",
        out.display()
    );
    Ok(failed == 0)
}
