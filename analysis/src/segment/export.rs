//! `softspin segment`: runs the ONNX segmenter over a trial and writes what it saw, for
//! people checking a model: per-frame masks (PNG), and optionally the low-resolution logits
//! (`.npy`, which numpy loads) with the decoder calls that made them (`calls.json`), so
//! another runtime can repeat each call.

use std::path::{Path, PathBuf};

use softspin_schemas::atomic_file::write_atomically;

use softspin_trial::{ReadError, Trial};

use crate::score::markers::{MarkerError, find_prompts};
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
    std::fs::create_dir_all(out).map_err(|source| ExportError::Write {
        path: out.into(),
        source,
    })?;
    let write = |name: String, bytes: &[u8]| -> Result<(), ExportError> {
        let path = out.join(name);
        write_atomically(&path, bytes).map_err(|source| ExportError::Write { path, source })
    };
    let mut seg = model
        .segmenter(k.width, k.height)
        .map_err(|source| ExportError::Model {
            path: trial_path.into(),
            source: Box::new(source),
        })?;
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
            let json = serde_json::json!({ "points_px": prompts });
            write("prompts.json".into(), json.to_string().as_bytes())?;
            seg.prompt(&frame, &prompts)
        } else {
            seg.propagate(&frame)
        }
        .map_err(|source| ExportError::Segment {
            path: trial_path.into(),
            source,
        })?;
        let png = png_gray(&mask, k.width, k.height).map_err(|e| ExportError::Write {
            path: out.join(format!("mask_{:03}.png", frame.index)),
            source: std::io::Error::other(e),
        })?;
        write(format!("mask_{:03}.png", frame.index), &png)?;
        if logits {
            let (w, h) = seg.mask_size();
            write(
                format!("logits_{:03}.npy", frame.index),
                &npy_f32(seg.last_logits(), h, w),
            )?;
            calls.push(seg.last_call().clone());
        }
        count += 1;
        Ok(())
    })?;
    if logits {
        let text = serde_json::to_string_pretty(&calls).map_err(|e| ExportError::Write {
            path: out.join("calls.json"),
            source: std::io::Error::other(e),
        })?;
        write("calls.json".into(), text.as_bytes())?;
    }
    Ok(ExportSummary {
        frames: count,
        out: out.into(),
    })
}
