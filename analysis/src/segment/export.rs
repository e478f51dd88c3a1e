//! `softspin segment`: runs the ONNX segmenter over a trial and writes what it saw: per-frame
//! masks (PNG), the prompts, and `segment.json` last (the trial, the model, the frames: a
//! folder with it is finished, so a batch resumes), and optionally the low-resolution logits
//! (`.npy`, which numpy loads) with the decoder calls that made them (`calls.json`), so
//! another runtime can repeat each call. A folder of a big model's masks is what
//! `models/segmenter/train.sh --masks` distils into a small model; the simulator's
//! ground-truth masks ([`MaskSource::Truth`]) stand in for them in rehearsals.

use std::path::{Path, PathBuf};

use softspin_schemas::atomic_file::write_atomically;

use softspin_trial::{ReadError, Trial};

use crate::score::config::FingertipBox;
use crate::score::markers::{MarkerError, find_prompts};
use crate::segment::rolling_shutter::RollingShutter;
use crate::segment::sam::{DecodeCall, ModelError, SamModel};
use crate::segment::{SegmentError, Segmenter};

/// Why a trial could not be segmented and exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The trial could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The model could not make a segmenter.
    #[error("{path}: {source}")]
    Model {
        /// Trial file.
        path: PathBuf,
        /// What the model said (boxed: a model error is large, and this one is rare).
        #[source]
        source: Box<ModelError>,
    },
    /// No markers to prompt with on the first frame.
    #[error("{path}: {source}")]
    Markers {
        /// Trial file.
        path: PathBuf,
        /// What the marker search said.
        #[source]
        source: MarkerError,
    },
    /// The segmenter failed on a frame.
    #[error("{path}: {source}")]
    Segment {
        /// Trial file.
        path: PathBuf,
        /// What the segmenter said.
        #[source]
        source: SegmentError,
    },
    /// The ground truth could not be read (not a simulated trial).
    #[error(transparent)]
    Truth(#[from] crate::truth::sim_truth::TruthError),
    /// An output file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// Frames segmented.
    pub frames: usize,
    /// The frames' size (columns, rows).
    pub size: (u32, u32),
    /// Output folder.
    pub out: PathBuf,
}

/// A little-endian float32 `.npy` (format 1.0) of a row-major `rows x cols` array.
pub fn npy_f32(data: &[f32], rows: usize, cols: usize) -> Vec<u8> {
    let mut header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // Magic (6) + version (2) + length (2) + header + newline, padded to 64 bytes.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

fn png_gray(mask: &[bool], width: u32, height: u32) -> Result<Vec<u8>, png::EncodingError> {
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        let pixels: Vec<u8> = mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
        w.write_image_data(&pixels)?;
    }
    Ok(buf)
}

/// An export's output folder: made on creation, every file written atomically.
struct OutDir<'a>(&'a Path);

impl<'a> OutDir<'a> {
    fn create(out: &'a Path) -> Result<OutDir<'a>, ExportError> {
        std::fs::create_dir_all(out).map_err(|source| ExportError::Write {
            path: out.into(),
            source,
        })?;
        Ok(OutDir(out))
    }

    fn write(&self, name: &str, bytes: &[u8]) -> Result<(), ExportError> {
        let path = self.0.join(name);
        write_atomically(&path, bytes).map_err(|source| ExportError::Write { path, source })
    }

    /// `mask_NNN.png` of frame `index`.
    fn mask(&self, index: u32, mask: &[bool], (w, h): (u32, u32)) -> Result<(), ExportError> {
        let name = format!("mask_{index:03}.png");
        let png = png_gray(mask, w, h).map_err(|e| ExportError::Write {
            path: self.0.join(&name),
            source: std::io::Error::other(e),
        })?;
        self.write(&name, &png)
    }

    /// `prompts.json`: the first frame's prompt points.
    fn prompts(&self, points_px: &impl serde::Serialize) -> Result<(), ExportError> {
        let json = serde_json::json!({ "points_px": points_px });
        self.write("prompts.json", json.to_string().as_bytes())
    }
}

/// Where the masks come from.
#[derive(Debug, Clone, Copy)]
pub enum MaskSource<'a> {
    /// A model (the shipped one or a manifest's).
    Model(&'a SamModel),
    /// The simulator's ground truth (`/sim/object_mask`): a big model's stand-in.
    Truth,
}

impl MaskSource<'_> {
    /// What `segment.json` names as the model.
    pub fn id(&self) -> String {
        match self {
            MaskSource::Model(m) => m.id().to_string(),
            MaskSource::Truth => TRUTH_ID.to_string(),
        }
    }
}

/// `segment.json`'s model for ground-truth masks.
pub const TRUTH_ID: &str = "sim-ground-truth";

/// The file that marks a finished trial folder.
pub const DONE_FILE: &str = "segment.json";

/// True when `out` holds a finished export of `trial` by `source` (a batch skips it).
pub fn is_done(out: &Path, trial: &Path, source: &MaskSource<'_>) -> bool {
    let Ok(text) = std::fs::read_to_string(out.join(DONE_FILE)) else {
        return false;
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return false;
    };
    let same_trial = std::fs::canonicalize(trial)
        .ok()
        .is_some_and(|t| v["trial"].as_str() == t.to_str());
    same_trial && v["model"].as_str() == Some(source.id().as_str())
}

/// The folder of a trial in a batch's output: its path under the folder it was found in,
/// separators as `__` (one level, so `OUT/*/segment.json` finds them all).
pub fn folder_for(trial: &Path, roots: &[std::path::PathBuf], out: &Path) -> PathBuf {
    let rel = roots
        .iter()
        .filter(|r| r.is_dir())
        .find_map(|r| trial.strip_prefix(r).ok())
        .unwrap_or_else(|| Path::new(trial.file_name().unwrap_or_default()));
    let name = rel
        .with_extension("")
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("__");
    out.join(name)
}

/// Segments up to `max_frames` frames of `trial` into `out` with `source`'s masks.
pub fn export_masks(
    trial_path: &Path,
    source: MaskSource<'_>,
    out: &Path,
    max_frames: Option<usize>,
    logits: bool,
) -> Result<ExportSummary, ExportError> {
    let summary = match source {
        MaskSource::Model(model) => export(trial_path, model, out, max_frames, logits)?,
        MaskSource::Truth => export_truth(trial_path, out, max_frames)?,
    };
    let done = serde_json::json!({
        "trial": std::fs::canonicalize(trial_path).unwrap_or_else(|_| trial_path.into()),
        "frames": summary.frames,
        "model": source.id(),
        "width": summary.size.0,
        "height": summary.size.1,
    });
    OutDir(out).write(DONE_FILE, done.to_string().as_bytes())?;
    Ok(summary)
}

/// The ground-truth masks of a simulated trial, written as a model's would be.
fn export_truth(
    trial_path: &Path,
    out: &Path,
    max_frames: Option<usize>,
) -> Result<ExportSummary, ExportError> {
    let truth = crate::truth::sim_truth::read_truth(trial_path)?;
    let k = Trial::open(trial_path)?.calibration;
    let dir = OutDir::create(out)?;
    let frames: Vec<_> = truth
        .frames
        .iter()
        .take(max_frames.unwrap_or(usize::MAX))
        .collect();
    if let Some(first) = frames.first() {
        dir.prompts(&first.markers_px)?;
    }
    for f in &frames {
        dir.mask(f.index, &f.mask, (k.width, k.height))?;
    }
    Ok(ExportSummary {
        frames: frames.len(),
        size: (k.width, k.height),
        out: out.into(),
    })
}

/// Segments up to `max_frames` frames of `trial` into `out`.
pub fn export(
    trial_path: &Path,
    model: &SamModel,
    out: &Path,
    max_frames: Option<usize>,
    logits: bool,
) -> Result<ExportSummary, ExportError> {
    let trial = Trial::open(trial_path)?;
    let k = trial.calibration;
    let dir = OutDir::create(out)?;
    let mut seg = RollingShutter::for_trial(
        model
            .segmenter(&k, &FingertipBox::default())
            .map_err(|source| ExportError::Model {
                path: trial_path.into(),
                source: Box::new(source),
            })?,
        &trial,
    );
    let mut calls: Vec<DecodeCall> = Vec::new();
    let mut count = 0usize;
    let limit = max_frames.unwrap_or(usize::MAX);
    let mut stop = false;
    trial.for_each_frame(&mut |frame| -> Result<(), ExportError> {
        if stop || count >= limit {
            stop = true;
            return Ok(());
        }
        let mask = if count == 0 {
            let prompts =
                find_prompts(&frame, k.width, k.height).map_err(|source| ExportError::Markers {
                    path: trial_path.into(),
                    source,
                })?;
            dir.prompts(&prompts)?;
            seg.prompt(&frame, &prompts)
        } else {
            seg.propagate(&frame)
        }
        .map_err(|source| ExportError::Segment {
            path: trial_path.into(),
            source,
        })?;
        dir.mask(frame.index, &mask, (k.width, k.height))?;
        if logits {
            let (w, h) = seg.inner().mask_size();
            dir.write(
                &format!("logits_{:03}.npy", frame.index),
                &npy_f32(seg.inner().last_logits(), h, w),
            )?;
            calls.push(seg.inner().last_call().clone());
            // video4: the memory made at this frame, and the memories fed before it.
            if let Some((made, fed)) = seg.inner().last_memory() {
                let rows = |v: &[f32], per: usize| v.len() / per.max(1);
                let per = made.len();
                dir.write(
                    &format!("memory_{:03}.npy", frame.index),
                    &npy_f32(made, 1, per),
                )?;
                if !fed.is_empty() {
                    dir.write(
                        &format!("fed_memory_{:03}.npy", frame.index),
                        &npy_f32(fed, rows(fed, per), per),
                    )?;
                }
            }
        }
        count += 1;
        Ok(())
    })?;
    if logits {
        let text = serde_json::to_string_pretty(&calls).map_err(|e| ExportError::Write {
            path: out.join("calls.json"),
            source: std::io::Error::other(e),
        })?;
        dir.write("calls.json", text.as_bytes())?;
    }
    Ok(ExportSummary {
        frames: count,
        size: (k.width, k.height),
        out: out.into(),
    })
}
