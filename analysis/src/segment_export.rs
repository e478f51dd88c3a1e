//! `softspin segment`: runs the ONNX segmenter over a trial and writes what it saw, for
//! people checking a model: per-frame masks (PNG), and optionally the low-resolution logits
//! (`.npy`, which numpy loads) with the decoder calls that made them (`calls.json`), so
//! another runtime can repeat each call.

use std::path::{Path, PathBuf};

use softspin_recorder::atomic_file::write_atomically;

use crate::markers::find_prompts;
use crate::sam_segmenter::{DecodeCall, SamModel};
use crate::segment::Segmenter;
use crate::trial_reader::Trial;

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

fn png_gray(mask: &[bool], width: u32, height: u32) -> Result<Vec<u8>, String> {
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| e.to_string())?;
        let pixels: Vec<u8> = mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
        w.write_image_data(&pixels).map_err(|e| e.to_string())?;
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
) -> Result<ExportSummary, String> {
    let trial = Trial::open(trial_path).map_err(|e| e.to_string())?;
    let k = trial.calibration;
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let write = |name: String, bytes: &[u8]| -> Result<(), String> {
        let p = out.join(name);
        write_atomically(&p, bytes).map_err(|e| format!("cannot write {}: {e}", p.display()))
    };
    let mut seg = model
        .segmenter(k.width, k.height)
        .map_err(|e| e.to_string())?;
    let mut calls: Vec<DecodeCall> = Vec::new();
    let mut count = 0usize;
    let limit = max_frames.unwrap_or(usize::MAX);
    let mut stop = false;
    trial.for_each_frame(&mut |frame| -> Result<(), String> {
        if stop || count >= limit {
            stop = true;
            return Ok(());
        }
        let mask = if count == 0 {
            let prompts = find_prompts(&frame, k.width, k.height)
                .map_err(|e| format!("{}: {e}", trial_path.display()))?;
            let json = serde_json::json!({ "points_px": prompts });
            write("prompts.json".into(), json.to_string().as_bytes())?;
            seg.prompt(&frame, &prompts)
        } else {
            seg.propagate(&frame)
        }
        .map_err(|e| format!("{}: {e}", trial_path.display()))?;
        write(
            format!("mask_{:03}.png", frame.index),
            &png_gray(&mask, k.width, k.height)?,
        )?;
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
        let text = serde_json::to_string_pretty(&calls).map_err(|e| e.to_string())?;
        write("calls.json".into(), text.as_bytes())?;
    }
    Ok(ExportSummary {
        frames: count,
        out: out.into(),
    })
}
