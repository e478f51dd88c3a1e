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
mod segmenter;
mod video;

pub use image::resize_bilinear;
use segmenter::Inner;
pub use segmenter::{DecodeCall, MemoryCall, SamSegmenter, StageTimes};

use std::path::{Path, PathBuf};
use std::sync::Arc;

use ort::session::Session;
use sha2::{Digest, Sha256};

use crate::score::config::FingertipBox;
use crate::segment::crop::box_square;
use crate::segment::manifest::{Layout, Manifest, ManifestError};
use crate::segment::runtime::{Device, RuntimeError, environment};
use propagate::ImageSegmenter;
use softspin_schemas::camera::Intrinsics;
use video::VideoSegmenter;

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

/// Which pixels of a frame are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoiMode {
    /// The whole frame, every frame.
    Off,
    /// The last mask's box with a margin on every side (and the whole frame on the first
    /// frame and whenever the mask is lost). Only graphs of any input size.
    Follow {
        /// The margin, frame pixels.
        margin_px: u32,
    },
    /// A square around the fingertip box's projection with a margin, the same for every
    /// frame of a trial (known before any frame is seen): SAM 2's big exports.
    Fingertip {
        /// The margin, frame pixels.
        margin_px: u32,
    },
    /// `Follow` for graphs of any input size made for crops (a `[region_of_interest]` without
    /// an `input_size`: the shipped model), else `Fingertip` (SAM 2's 1024-pixel exports).
    Auto {
        /// The margin, frame pixels.
        margin_px: u32,
    },
}

impl Default for RoiMode {
    fn default() -> Self {
        RoiMode::Auto {
            margin_px: DEFAULT_ROI_MARGIN_PX,
        }
    }
}

impl RoiMode {
    /// The margin, unless off.
    pub fn margin_px(&self) -> Option<u32> {
        match self {
            RoiMode::Off => None,
            RoiMode::Follow { margin_px }
            | RoiMode::Fingertip { margin_px }
            | RoiMode::Auto { margin_px } => Some(*margin_px),
        }
    }

    /// The mode used with `manifest`'s graphs: `Auto` decided, `Follow` only where the
    /// graphs take crops of any size (else off).
    pub fn resolve(self, manifest: &Manifest) -> RoiMode {
        let crops = manifest
            .region_of_interest
            .is_some_and(|r| r.input_size.is_none());
        match self {
            RoiMode::Auto { margin_px } if crops => RoiMode::Follow { margin_px },
            RoiMode::Auto { margin_px } => RoiMode::Fingertip { margin_px },
            RoiMode::Follow { .. } if manifest.region_of_interest.is_none() => RoiMode::Off,
            other => other,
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
        "model file {path} has no {kind} tensor `{tensor}` (layout {layout}, manifest key \
         {role}); it has: {available}"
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
        /// The manifest's layout.
        layout: Layout,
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
    /// `video4`'s memory attention and memory encoder graphs.
    memory_graphs: Option<[(PathBuf, Arc<[u8]>); 2]>,
    /// The graphs are files (a manifest's), not the built-in model.
    on_disk: bool,
    id: String,
    options: RuntimeOptions,
}

/// A session on a graph: from its file when it is one on disk (ONNX Runtime then finds
/// weights stored beside it, `NAME.onnx.data`, as pagarcia's exports have), else from memory
/// (the built-in model).
fn session(
    bytes: &[u8],
    path: &Path,
    on_disk: bool,
    options: &RuntimeOptions,
) -> Result<Session, ModelError> {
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
    if on_disk {
        builder.commit_from_file(path)
    } else {
        builder.commit_from_memory(bytes)
    }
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
        let mut graphs = Vec::new();
        for (_, file, expected) in manifest.files() {
            let path = dir.join(file);
            let bytes = std::fs::read(&path).map_err(|e| ModelError::File {
                path: path.clone(),
                message: e.to_string(),
            })?;
            graphs.push((path, Arc::<[u8]>::from(bytes), expected.map(str::to_string)));
        }
        let mut model = SamModel::from_graphs(manifest, graphs, options)?;
        model.on_disk = true;
        Ok(model)
    }

    fn from_parts(
        manifest: Manifest,
        (encoder_path, encoder): (PathBuf, Arc<[u8]>),
        (decoder_path, decoder): (PathBuf, Arc<[u8]>),
        options: &RuntimeOptions,
    ) -> Result<SamModel, ModelError> {
        let graphs = vec![
            (encoder_path, encoder, manifest.encoder.sha256.clone()),
            (decoder_path, decoder, manifest.decoder.sha256.clone()),
        ];
        SamModel::from_graphs(manifest, graphs, options)
    }

    /// The model from its graphs in [`Manifest::files`]' order, each checked against its
    /// expected hash.
    fn from_graphs(
        manifest: Manifest,
        graphs: Vec<(PathBuf, Arc<[u8]>, Option<String>)>,
        options: &RuntimeOptions,
    ) -> Result<SamModel, ModelError> {
        let mut hashes = Vec::new();
        for (path, bytes, expected) in &graphs {
            let actual = sha256_hex(bytes);
            if let Some(expected) = expected
                && !expected.eq_ignore_ascii_case(&actual)
            {
                return Err(ModelError::Checksum {
                    path: path.clone(),
                    expected: expected.clone(),
                    actual,
                });
            }
            hashes.push(actual[..16].to_string());
        }
        let mut id = format!("onnx:{}:{}", manifest.name, hashes.join(":"));
        if manifest.layout != Layout::Samexporter {
            id.push_str(&format!(":{}", manifest.layout));
        }
        // The crop changes the masks (a little, near its edges): part of the cache key.
        match options.roi.resolve(&manifest) {
            RoiMode::Follow { margin_px } => id.push_str(&format!(":roi{margin_px}")),
            RoiMode::Fingertip { margin_px } => id.push_str(&format!(":tip{margin_px}")),
            _ => {}
        }
        let mut graphs = graphs.into_iter().map(|(p, b, _)| (p, b));
        let missing = || ModelError::File {
            path: PathBuf::from(&manifest.name),
            message: "the manifest names fewer graphs than its layout needs".into(),
        };
        let (encoder_path, encoder) = graphs.next().ok_or_else(missing)?;
        let (decoder_path, decoder) = graphs.next().ok_or_else(missing)?;
        let memory_graphs = match (graphs.next(), graphs.next()) {
            (Some(a), Some(m)) => Some([a, m]),
            _ => None,
        };
        Ok(SamModel {
            manifest,
            encoder_path,
            decoder_path,
            encoder,
            decoder,
            memory_graphs,
            on_disk: false,
            id,
            options: options.clone(),
        })
    }

    /// Identifies the model in the mask cache key: its name and both files' hashes.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Loads ONNX Runtime and the graphs and checks every tensor the manifest names;
    /// returns the encoder's input size (columns, rows) for 640x480 frames.
    pub fn validate(&self) -> Result<(usize, usize), ModelError> {
        let k = Intrinsics::D435_640X480;
        Ok(self.segmenter(&k, &FingertipBox::default())?.input_size())
    }

    /// A segmenter for one trial of frames with intrinsics `k`, with its own sessions (loads
    /// ONNX Runtime on first use); `fingertip_box` places the fixed crop of
    /// [`RoiMode::Fingertip`].
    pub fn segmenter(
        &self,
        k: &Intrinsics,
        fingertip_box: &FingertipBox,
    ) -> Result<SamSegmenter, ModelError> {
        let encoder = session(
            &self.encoder,
            &self.encoder_path,
            self.on_disk,
            &self.options,
        )?;
        let decoder = session(
            &self.decoder,
            &self.decoder_path,
            self.on_disk,
            &self.options,
        )?;
        let shapes = graph::check_tensors(
            &self.manifest,
            &encoder,
            &self.encoder_path,
            &decoder,
            &self.decoder_path,
        )?;
        let window = match self.options.roi.resolve(&self.manifest) {
            RoiMode::Fingertip { margin_px } => Some(box_square(
                k,
                (fingertip_box.min_m, fingertip_box.max_m),
                margin_px,
            )),
            _ => None,
        };
        let full = (k.width.max(1) as usize, k.height.max(1) as usize);
        let window = window
            .map(|w| w.inside(full))
            .filter(|w| w.w > 0 && w.h > 0 && !w.is_whole(full));
        let size = window.map_or(full, |w| (w.w, w.h));
        let inner = match &self.memory_graphs {
            None => Inner::Image(Box::new(ImageSegmenter::new(
                self,
                size,
                window,
                &shapes,
                (encoder, decoder),
            )?)),
            Some([(attention_path, attention), (memory_path, memory)]) => {
                let attention = session(attention, attention_path, self.on_disk, &self.options)?;
                let memory = session(memory, memory_path, self.on_disk, &self.options)?;
                graph::check_memory_graphs(
                    &self.manifest,
                    (&encoder, &self.encoder_path),
                    (&decoder, &self.decoder_path),
                    (&attention, attention_path),
                    (&memory, memory_path),
                )?;
                Inner::Video(Box::new(VideoSegmenter::new(
                    self,
                    size,
                    window,
                    &shapes,
                    [encoder, decoder, attention, memory],
                )?))
            }
        };
        Ok(SamSegmenter::new(inner, window, full))
    }
}
