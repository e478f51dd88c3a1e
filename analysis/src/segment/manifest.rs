//! The segmentation model's manifest (TOML): which ONNX file plays which role and the names of
//! its tensors, plus the image normalisation. A SAM 2 two-graph export (image encoder + mask
//! decoder, the public exporters' names) runs unchanged once its manifest names its files;
//! shapes are read from the model itself, never from here.
//!
//! ```toml
//! name = "sam2-hiera-tiny"
//! [preprocess]
//! mean = [0.485, 0.456, 0.406]   # of RGB / 255
//! std = [0.229, 0.224, 0.225]
//! [encoder]
//! file = "sam2_hiera_tiny.encoder.onnx"   # relative to the manifest
//! image = "image"
//! [decoder]
//! file = "sam2_hiera_tiny.decoder.onnx"
//! # the other tensor names default to SAM 2's: point_coords, point_labels, mask_input,
//! # has_mask_input, masks, iou_predictions; orig_im_size when the export has it
//! [[features]]                              # encoder outputs fed to the decoder
//! encoder_output = "image_embed"
//! decoder_input = "image_embed"
//! [region_of_interest]     # only for graphs whose input size is dynamic (the shipped model)
//! frame_scale = 0.5        # encoder input pixels per frame pixel
//! input_multiple = 8       # input width and height must be multiples of this
//! mask_stride = 2          # input pixels per low-resolution mask pixel
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// Image normalisation: `(rgb / 255 - mean) / std` per channel.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preprocess {
    /// Channel means (R, G, B) of the 0..1 image.
    pub mean: [f32; 3],
    /// Channel standard deviations.
    pub std: [f32; 3],
}

impl Default for Preprocess {
    fn default() -> Self {
        Preprocess {
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
        }
    }
}

/// The image encoder graph.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderSpec {
    /// ONNX file, relative to the manifest.
    pub file: PathBuf,
    /// Expected SHA-256 of the file (hex); checked when given.
    #[serde(default)]
    pub sha256: Option<String>,
    /// Input image tensor, `[1, 3, H, W]`.
    #[serde(default = "default_image")]
    pub image: String,
}

fn default_image() -> String {
    "image".into()
}

fn name(s: &str) -> String {
    s.to_string()
}

/// The mask decoder graph.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecoderSpec {
    /// ONNX file, relative to the manifest.
    pub file: PathBuf,
    /// Expected SHA-256 of the file (hex); checked when given.
    #[serde(default)]
    pub sha256: Option<String>,
    /// Prompt points `[N, P, 2]`, in the encoder's input pixels.
    #[serde(default = "point_coords")]
    pub point_coords: String,
    /// Point labels `[N, P]`: 1 foreground, 0 background, -1 padding.
    #[serde(default = "point_labels")]
    pub point_labels: String,
    /// Previous low-resolution logits `[N, 1, h, w]`.
    #[serde(default = "mask_input")]
    pub mask_input: String,
    /// `[N]`: 1 when `mask_input` holds a mask.
    #[serde(default = "has_mask_input")]
    pub has_mask_input: String,
    /// Original image size input `[2]` (rows, columns), when the export has one.
    #[serde(default)]
    pub orig_im_size: Option<String>,
    /// Output logits `[N, K, h, w]`.
    #[serde(default = "masks")]
    pub masks: String,
    /// Output predicted IoU `[N, K]`, used to pick among K candidates.
    #[serde(default = "iou_predictions")]
    pub iou_predictions: String,
}

fn point_coords() -> String {
    name("point_coords")
}
fn point_labels() -> String {
    name("point_labels")
}
fn mask_input() -> String {
    name("mask_input")
}
fn has_mask_input() -> String {
    name("has_mask_input")
}
fn masks() -> String {
    name("masks")
}
fn iou_predictions() -> String {
    name("iou_predictions")
}

/// One encoder output passed to a decoder input.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Feature {
    /// Encoder output tensor.
    pub encoder_output: String,
    /// Decoder input tensor it feeds.
    pub decoder_input: String,
}

/// `[region_of_interest]`: the graphs take any input size (a multiple of `input_multiple`),
/// so the segmenter can encode a crop that follows the object instead of the whole frame.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionOfInterest {
    /// Encoder input pixels per frame pixel (0.5: the model sees the frame at half size).
    pub frame_scale: f64,
    /// Input width and height must be multiples of this (the embedding's stride).
    pub input_multiple: usize,
    /// Input pixels per low-resolution mask pixel (`masks` and `mask_input`).
    pub mask_stride: usize,
}

/// A whole manifest.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Model name (part of the mask cache key with the files' hashes).
    pub name: String,
    /// Image normalisation.
    #[serde(default)]
    pub preprocess: Preprocess,
    /// Encoder graph.
    pub encoder: EncoderSpec,
    /// Decoder graph.
    pub decoder: DecoderSpec,
    /// Encoder outputs fed to the decoder (SAM 2: image_embed, high_res_feats_0/1).
    pub features: Vec<Feature>,
    /// Present when the graphs take any input size.
    #[serde(default)]
    pub region_of_interest: Option<RegionOfInterest>,
}

/// Why a manifest was refused.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// Unreadable file.
    #[error("cannot read model manifest {path}: {source}")]
    Read {
        /// Manifest.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Not valid TOML or a wrong key.
    #[error("model manifest {path} is malformed: {message}")]
    Parse {
        /// Manifest.
        path: PathBuf,
        /// The parser's message (line and key).
        message: String,
    },
    /// A value that cannot be right.
    #[error("model manifest {path}: {problem}")]
    Invalid {
        /// Manifest.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

impl Manifest {
    /// Parses a manifest's text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Manifest, ManifestError> {
        let m: Manifest = toml::from_str(text).map_err(|e| ManifestError::Parse {
            path: path.into(),
            message: e.to_string(),
        })?;
        let invalid = |problem: String| ManifestError::Invalid {
            path: path.into(),
            problem,
        };
        if m.features.is_empty() {
            return Err(invalid(
                "no [[features]]: name the encoder outputs the decoder takes".into(),
            ));
        }
        for (i, s) in m.preprocess.std.iter().enumerate() {
            if !(s.is_finite() && *s > 0.0) {
                return Err(invalid(format!(
                    "preprocess.std[{i}] = {s}: must be positive"
                )));
            }
        }
        if !m.preprocess.mean.iter().all(|v| v.is_finite()) {
            return Err(invalid("preprocess.mean must be finite".into()));
        }
        if let Some(r) = &m.region_of_interest {
            if !(r.frame_scale.is_finite() && r.frame_scale > 0.0 && r.frame_scale <= 4.0) {
                return Err(invalid(format!(
                    "region_of_interest.frame_scale = {}: must be in (0, 4]",
                    r.frame_scale
                )));
            }
            if r.mask_stride == 0 || r.input_multiple == 0 || r.input_multiple % r.mask_stride != 0
            {
                return Err(invalid(format!(
                    "region_of_interest: input_multiple = {} must be a positive multiple of mask_stride = {}",
                    r.input_multiple, r.mask_stride
                )));
            }
        }
        Ok(m)
    }

    /// Reads and parses `path`.
    pub fn load(path: &Path) -> Result<Manifest, ManifestError> {
        let text = std::fs::read_to_string(path).map_err(|source| ManifestError::Read {
            path: path.into(),
            source,
        })?;
        Manifest::parse(&text, path)
    }
}
