//! SAM-style mask propagation through two ONNX graphs (image encoder + mask decoder, SAM 2's
//! layout A): the first frame is prompted with the marker centres as foreground points, each
//! later frame is decoded with the previous frame's low-resolution logits as `mask_input`, and
//! a lost mask is re-prompted from the last good one. Logits are upsampled to the frame size
//! (bilinear, half-pixel centres) and thresholded at 0. Graphs of any input size (the shipped
//! model's) encode later frames only around the object ([`RoiMode`]).
//!
//! [`SamModel`] holds the checked model (bytes, tensor names); each trial gets its own
//! [`SamSegmenter`] with its own sessions, so trials run in parallel. Modules: `graph` (the
//! tensors checked against the manifest), `image` (resizing, normalising, upsampling),
//! `propagate` (the segmenter).

mod graph;
mod image;
mod propagate;

pub use image::resize_bilinear;
pub use propagate::{DecodeCall, SamSegmenter, StageTimes};

use std::path::{Path, PathBuf};
use std::sync::Arc;

use ort::session::Session;
use sha2::{Digest, Sha256};

use crate::segment::manifest::{Manifest, ManifestError};
use crate::segment::runtime::{Device, RuntimeError, environment};

/// The shipped model's manifest and graphs (made by `models/segmenter/train.sh`), built into
/// the binary so `softspin score` needs no model files.
const SHIPPED_MANIFEST: &str = include_str!("../../../../models/segmenter/softspin-seg.toml");
const SHIPPED_ENCODER: &[u8] = include_bytes!("../../../../models/segmenter/encoder.onnx");
const SHIPPED_DECODER: &[u8] = include_bytes!("../../../../models/segmenter/decoder.onnx");

/// How to run the model.
#[derive(Debug, Clone, Default)]
pub struct RuntimeOptions {
    /// ONNX Runtime library to load (else `ORT_DYLIB_PATH`, else the project's venv).
    pub library: Option<PathBuf>,
    /// CPU or CUDA.
    pub device: Device,
    /// Threads per session (0: ONNX Runtime's default).
    pub threads: usize,
    /// Whether later frames are encoded only around the object.
    pub roi: RoiMode,
}

/// The default margin of the region of interest around the last mask's box, frame pixels
/// (widened by how far the box moved since the frame before; a frame whose mask reaches the
/// crop's edge is encoded again whole). Chosen with `softspin-bench segment`: from 16 to 64
/// pixels the held-out IoU is the same to 0.001, and 32 encodes 38% of the pixels, 48 43%.
pub const DEFAULT_ROI_MARGIN_PX: u32 = 32;

/// Which pixels of a frame after the first are encoded. Only graphs of any input size (a
/// `[region_of_interest]` table in the manifest) can take a crop; others get the whole frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoiMode {
    /// The whole frame, every frame.
    Off,
    /// The last mask's box with a margin on every side (and the whole frame on the first
    /// frame and whenever the mask is lost).
    Follow {
        /// The margin, frame pixels.
        margin_px: u32,
    },
}

impl Default for RoiMode {
    fn default() -> Self {
        RoiMode::Follow {
            margin_px: DEFAULT_ROI_MARGIN_PX,
        }
    }
}

impl RoiMode {
    /// The margin when following the object.
    pub fn margin_px(&self) -> Option<u32> {
        match self {
            RoiMode::Off => None,
            RoiMode::Follow { margin_px } => Some(*margin_px),
        }
    }
}

/// Why the model cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// ONNX Runtime is missing or unusable.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The manifest is unreadable or malformed.
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    /// A model file is missing, unreadable or not a valid ONNX model.
    #[error("model file {path}: {message}")]
    File {
        /// The ONNX file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The file is not the one the manifest names.
    #[error(
        "model file {path} has SHA-256 {actual}, the manifest expects {expected}: wrong model file"
    )]
    Checksum {
        /// The ONNX file.
        path: PathBuf,
        /// From the manifest.
        expected: String,
        /// Of the file.
        actual: String,
    },
    /// A tensor named in the manifest is not in the graph.
    #[error(
        "model file {path} has no {kind} tensor `{tensor}` (manifest key {role}); it has: {available}"
    )]
    MissingTensor {
        /// The ONNX file.
        path: PathBuf,
        /// Input or output.
        kind: &'static str,
        /// The missing name.
        tensor: String,
        /// The manifest key that names it.
        role: String,
        /// The graph's tensors of that kind.
        available: String,
    },
    /// A tensor's shape or type does not fit the layout.
    #[error("model file {path}: tensor `{tensor}` {problem}")]
    Shape {
        /// The ONNX file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
        /// What does not fit.
        problem: String,
    },
}

fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// A checked segmentation model.
#[derive(Debug, Clone)]
pub struct SamModel {
    manifest: Manifest,
    encoder_path: PathBuf,
    decoder_path: PathBuf,
    encoder: Arc<[u8]>,
    decoder: Arc<[u8]>,
    id: String,
    options: RuntimeOptions,
}

fn session(bytes: &[u8], path: &Path, options: &RuntimeOptions) -> Result<Session, ModelError> {
    let env = environment(options.library.as_deref())?;
    let file_err = |message: String| ModelError::File {
        path: path.into(),
        message,
    };
    let mut builder = Session::builder(&env).map_err(|e| file_err(e.to_string()))?;
    if options.threads > 0 {
        builder = builder
            .with_intra_threads(options.threads)
            .map_err(|e| file_err(e.to_string()))?;
    }
    // Idle intra-op threads sleep instead of spinning: with spinning, two threads on the
    // shipped model's crops took 1.2 s for a trial that one thread scores in 0.8 s (`softspin
    // score --jobs 1` on 2 cores), the spinning thread taking the core the other needed.
    builder = builder
        .with_intra_op_spinning(false)
        .map_err(|e| file_err(e.to_string()))?;
    if options.device == Device::Cuda {
        builder = builder
            .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
            .map_err(|e| file_err(format!("CUDA execution provider: {e}")))?;
    }
    builder
        .commit_from_memory(bytes)
        .map_err(|e| file_err(format!("not a usable ONNX model: {e}")))
}

impl SamModel {
    /// The model shipped with softspin (its default segmenter).
    pub fn shipped(options: &RuntimeOptions) -> Result<SamModel, ModelError> {
        let path = Path::new("models/segmenter/softspin-seg.toml (built in)");
        let manifest = Manifest::parse(SHIPPED_MANIFEST, path)?;
        SamModel::from_parts(
            manifest,
            (path.with_file_name("encoder.onnx"), SHIPPED_ENCODER.into()),
            (path.with_file_name("decoder.onnx"), SHIPPED_DECODER.into()),
            options,
        )
    }

    /// Loads the model a manifest describes (files relative to the manifest).
    pub fn load(manifest_path: &Path, options: &RuntimeOptions) -> Result<SamModel, ModelError> {
        let manifest = Manifest::load(manifest_path)?;
        let dir = manifest_path.parent().unwrap_or(Path::new("."));
        let read = |file: &Path| -> Result<(PathBuf, Arc<[u8]>), ModelError> {
            let path = dir.join(file);
            let bytes = std::fs::read(&path).map_err(|e| ModelError::File {
                path: path.clone(),
                message: e.to_string(),
            })?;
            Ok((path, bytes.into()))
        };
        let encoder = read(&manifest.encoder.file)?;
        let decoder = read(&manifest.decoder.file)?;
        SamModel::from_parts(manifest, encoder, decoder, options)
    }

    fn from_parts(
        manifest: Manifest,
        (encoder_path, encoder): (PathBuf, Arc<[u8]>),
        (decoder_path, decoder): (PathBuf, Arc<[u8]>),
        options: &RuntimeOptions,
    ) -> Result<SamModel, ModelError> {
        let enc_hash = sha256_hex(&encoder);
        let dec_hash = sha256_hex(&decoder);
        for (path, expected, actual) in [
            (&encoder_path, &manifest.encoder.sha256, &enc_hash),
            (&decoder_path, &manifest.decoder.sha256, &dec_hash),
        ] {
            if let Some(expected) = expected
                && !expected.eq_ignore_ascii_case(actual)
            {
                return Err(ModelError::Checksum {
                    path: path.clone(),
                    expected: expected.clone(),
                    actual: actual.clone(),
                });
            }
        }
        let mut id = format!(
            "onnx:{}:{}:{}",
            manifest.name,
            &enc_hash[..16],
            &dec_hash[..16]
        );
        // The crop changes the masks (a little, near its edges): part of the cache key.
        if manifest.region_of_interest.is_some()
            && let Some(margin) = options.roi.margin_px()
        {
            id.push_str(&format!(":roi{margin}"));
        }
        Ok(SamModel {
            manifest,
            encoder_path,
            decoder_path,
            encoder,
            decoder,
            id,
            options: options.clone(),
        })
    }

    /// Identifies the model in the mask cache key: its name and both files' hashes.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Loads ONNX Runtime and both graphs and checks every tensor the manifest names; returns
    /// the encoder's whole-frame input size (columns, rows) for 640x480 frames.
    pub fn validate(&self) -> Result<(usize, usize), ModelError> {
        Ok(self.segmenter(640, 480)?.input_size())
    }

    /// A segmenter for one trial of `width x height` frames, with its own sessions (loads
    /// ONNX Runtime on first use).
    pub fn segmenter(&self, width: u32, height: u32) -> Result<SamSegmenter, ModelError> {
        let encoder = session(&self.encoder, &self.encoder_path, &self.options)?;
        let decoder = session(&self.decoder, &self.decoder_path, &self.options)?;
        let shapes = graph::check_tensors(
            &self.manifest,
            &encoder,
            &self.encoder_path,
            &decoder,
            &self.decoder_path,
        )?;
        SamSegmenter::new(self, (width, height), &shapes, (encoder, decoder))
    }
}
