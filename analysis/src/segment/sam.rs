//! SAM-style mask propagation through two ONNX graphs (image encoder + mask decoder, SAM 2's
//! layout A): the first frame is prompted with the marker centres as foreground points, each
//! later frame is decoded with the previous frame's low-resolution logits as `mask_input`, and
//! a lost mask is re-prompted from the last good one. Logits are upsampled to the frame size
//! (bilinear, half-pixel centres) and thresholded at 0.
//!
//! [`SamModel`] holds the checked model (bytes, tensor names, shapes read from the graphs);
//! each trial gets its own [`SamSegmenter`] with its own sessions, so trials run in parallel.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use ort::session::Session;
use ort::value::{Tensor, TensorElementType, TensorRef, ValueType};
use sha2::{Digest, Sha256};

use crate::segment::manifest::{Manifest, ManifestError};
use crate::segment::runtime::{Device, RuntimeError, environment};
use crate::segment::{SegmentError, Segmenter};
use softspin_trial::Frame;

/// The shipped model's manifest and graphs (made by `models/segmenter/train.sh`), built into
/// the binary so `softspin score` needs no model files.
const SHIPPED_MANIFEST: &str = include_str!("../../../models/segmenter/softspin-seg.toml");
const SHIPPED_ENCODER: &[u8] = include_bytes!("../../../models/segmenter/encoder.onnx");
const SHIPPED_DECODER: &[u8] = include_bytes!("../../../models/segmenter/decoder.onnx");

/// A propagated mask with fewer low-resolution pixels than this is lost (re-prompted).
const MIN_MASK_PX: usize = 40;

/// How to run the model.
#[derive(Debug, Clone, Default)]
pub struct RuntimeOptions {
    /// ONNX Runtime library to load (else `ORT_DYLIB_PATH`, else the project's venv).
    pub library: Option<PathBuf>,
    /// CPU or CUDA.
    pub device: Device,
    /// Threads per session (0: ONNX Runtime's default).
    pub threads: usize,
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

/// A tensor's element type and shape (`-1` for a dynamic dimension).
type TensorInfo = (TensorElementType, Vec<i64>);

/// Shape of a named tensor of a session, with `-1` for dynamic dimensions.
fn shape_of(outlets: &[ort::value::Outlet], name: &str) -> Option<TensorInfo> {
    outlets
        .iter()
        .find(|o| o.name() == name)
        .and_then(|o| match o.dtype() {
            ValueType::Tensor { ty, shape, .. } => Some((*ty, shape.to_vec())),
            _ => None,
        })
}

fn names(outlets: &[ort::value::Outlet]) -> String {
    outlets
        .iter()
        .map(|o| o.name().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// Fixed model geometry read from the graphs.
#[derive(Debug, Clone, PartialEq)]
struct Geometry {
    /// Encoder input (columns, rows).
    input_w: usize,
    input_h: usize,
    /// Low-resolution mask size (columns, rows) of `mask_input` and `masks`.
    mask_w: usize,
    mask_h: usize,
    /// Fixed point count, when the decoder's P dimension is not dynamic.
    points: Option<usize>,
    /// Element type of `orig_im_size`, when there is one.
    orig_im_size: Option<TensorElementType>,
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
        let id = format!(
            "onnx:{}:{}:{}",
            manifest.name,
            &enc_hash[..16],
            &dec_hash[..16]
        );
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
    /// the encoder's input size (columns, rows).
    pub fn validate(&self) -> Result<(usize, usize), ModelError> {
        let s = self.segmenter(640, 480)?;
        Ok((s.geometry.input_w, s.geometry.input_h))
    }

    /// A segmenter for one trial of `width x height` frames, with its own sessions (loads
    /// ONNX Runtime on first use).
    pub fn segmenter(&self, width: u32, height: u32) -> Result<SamSegmenter, ModelError> {
        let encoder = session(&self.encoder, &self.encoder_path, &self.options)?;
        let decoder = session(&self.decoder, &self.decoder_path, &self.options)?;
        let geometry = check_tensors(
            &self.manifest,
            &encoder,
            &self.encoder_path,
            &decoder,
            &self.decoder_path,
        )?;
        Ok(SamSegmenter {
            model: self.clone(),
            frame_w: width.max(1),
            frame_h: height.max(1),
            geometry,
            encoder,
            decoder,
            last_good: None,
            last_logits: Vec::new(),
            previous_frame: None,
            last_good_frame: None,
            last_call: DecodeCall::default(),
            times: StageTimes::default(),
        })
    }
}

/// Checks every tensor the manifest names and reads the geometry.
fn check_tensors(
    m: &Manifest,
    enc: &Session,
    enc_path: &Path,
    dec: &Session,
    dec_path: &Path,
) -> Result<Geometry, ModelError> {
    let missing = |path: &Path, kind: &'static str, tensor: &str, role: &str, avail: String| {
        ModelError::MissingTensor {
            path: path.into(),
            kind,
            tensor: tensor.into(),
            role: role.into(),
            available: avail,
        }
    };
    let shape_err = |path: &Path, tensor: &str, problem: String| ModelError::Shape {
        path: path.into(),
        tensor: tensor.into(),
        problem,
    };
    let input = |s: &Session, path: &Path, tensor: &str, role: &str| {
        shape_of(s.inputs(), tensor)
            .ok_or_else(|| missing(path, "input", tensor, role, names(s.inputs())))
    };
    let output = |s: &Session, path: &Path, tensor: &str, role: &str| {
        shape_of(s.outputs(), tensor)
            .ok_or_else(|| missing(path, "output", tensor, role, names(s.outputs())))
    };
    let float = |path: &Path, tensor: &str, ty: TensorElementType| {
        if ty == TensorElementType::Float32 {
            Ok(())
        } else {
            Err(shape_err(
                path,
                tensor,
                format!("is {ty:?}, expected float32"),
            ))
        }
    };

    let (ty, image) = input(enc, enc_path, &m.encoder.image, "encoder.image")?;
    float(enc_path, &m.encoder.image, ty)?;
    if image.len() != 4 || image[1] != 3 || image[2] <= 0 || image[3] <= 0 {
        return Err(shape_err(
            enc_path,
            &m.encoder.image,
            format!("has shape {image:?}, expected [1, 3, H, W] with a fixed H and W"),
        ));
    }
    for f in &m.features {
        let (_, out) = output(enc, enc_path, &f.encoder_output, "features.encoder_output")?;
        let (_, inp) = input(dec, dec_path, &f.decoder_input, "features.decoder_input")?;
        let fits = out.len() == inp.len()
            && out
                .iter()
                .zip(&inp)
                .all(|(a, b)| *a < 0 || *b < 0 || a == b);
        if !fits {
            return Err(shape_err(
                dec_path,
                &f.decoder_input,
                format!(
                    "has shape {inp:?} but encoder output `{}` has {out:?}: the graphs do not match",
                    f.encoder_output
                ),
            ));
        }
    }
    let d = &m.decoder;
    let (ty, coords) = input(dec, dec_path, &d.point_coords, "decoder.point_coords")?;
    float(dec_path, &d.point_coords, ty)?;
    if coords.len() != 3 || coords[2] != 2 {
        return Err(shape_err(
            dec_path,
            &d.point_coords,
            format!("has shape {coords:?}, expected [N, P, 2]"),
        ));
    }
    let (ty, labels) = input(dec, dec_path, &d.point_labels, "decoder.point_labels")?;
    float(dec_path, &d.point_labels, ty)?;
    if labels.len() != 2 {
        return Err(shape_err(
            dec_path,
            &d.point_labels,
            format!("has shape {labels:?}, expected [N, P]"),
        ));
    }
    let (ty, mask_in) = input(dec, dec_path, &d.mask_input, "decoder.mask_input")?;
    float(dec_path, &d.mask_input, ty)?;
    if mask_in.len() != 4 || mask_in[1] != 1 || mask_in[2] <= 0 || mask_in[3] <= 0 {
        return Err(shape_err(
            dec_path,
            &d.mask_input,
            format!("has shape {mask_in:?}, expected [N, 1, h, w] with a fixed h and w"),
        ));
    }
    let (ty, _) = input(dec, dec_path, &d.has_mask_input, "decoder.has_mask_input")?;
    float(dec_path, &d.has_mask_input, ty)?;
    let orig_im_size = match &d.orig_im_size {
        Some(name) => Some(input(dec, dec_path, name, "decoder.orig_im_size")?.0),
        None => None,
    };
    let (ty, masks) = output(dec, dec_path, &d.masks, "decoder.masks")?;
    float(dec_path, &d.masks, ty)?;
    if masks.len() != 4
        || (masks[2] > 0 && masks[2] != mask_in[2])
        || (masks[3] > 0 && masks[3] != mask_in[3])
    {
        return Err(shape_err(
            dec_path,
            &d.masks,
            format!(
                "has shape {masks:?}, expected [N, K, {}, {}] like `{}` (the logits feed back)",
                mask_in[2], mask_in[3], d.mask_input
            ),
        ));
    }
    output(dec, dec_path, &d.iou_predictions, "decoder.iou_predictions")?;
    Ok(Geometry {
        input_w: image[3] as usize,
        input_h: image[2] as usize,
        mask_w: mask_in[3] as usize,
        mask_h: mask_in[2] as usize,
        points: (coords[1] > 0).then_some(coords[1] as usize),
        orig_im_size,
    })
}

/// Bilinear resize (half-pixel centres, edge clamped) of an interleaved `channels`-channel
/// image, as OpenCV's `INTER_LINEAR` and ONNX `Resize` (linear, half_pixel) do.
pub fn resize_bilinear(
    src: &[f32],
    (sw, sh): (usize, usize),
    channels: usize,
    (dw, dh): (usize, usize),
) -> Vec<f32> {
    let mut out = vec![0.0_f32; dw * dh * channels];
    let taps = |d: usize, s: usize| -> Vec<(usize, usize, f32)> {
        (0..d)
            .map(|i| {
                let x = ((i as f64 + 0.5) * s as f64 / d as f64 - 0.5).max(0.0);
                let x0 = (x.floor() as usize).min(s - 1);
                let x1 = (x0 + 1).min(s - 1);
                (x0, x1, (x - x0 as f64).clamp(0.0, 1.0) as f32)
            })
            .collect()
    };
    let xs = taps(dw, sw);
    let ys = taps(dh, sh);
    // Separable: every source row interpolated along x once, then rows blended along y (the
    // same arithmetic as the 2x2 form, so the same bits).
    let row_len = dw * channels;
    let mut rows = vec![0.0_f32; sh * row_len];
    for (line, r) in src
        .chunks_exact(sw * channels)
        .zip(rows.chunks_exact_mut(row_len))
    {
        for (x, &(x0, x1, fx)) in xs.iter().enumerate() {
            for c in 0..channels {
                r[x * channels + c] =
                    line[x0 * channels + c] * (1.0 - fx) + line[x1 * channels + c] * fx;
            }
        }
    }
    for (dst, &(y0, y1, fy)) in out.chunks_exact_mut(row_len).zip(&ys) {
        let a = &rows[y0 * row_len..(y0 + 1) * row_len];
        let b = &rows[y1 * row_len..(y1 + 1) * row_len];
        for ((d, &a), &b) in dst.iter_mut().zip(a).zip(b) {
            *d = a * (1.0 - fy) + b * fy;
        }
    }
    out
}

/// A frame of exactly twice the input size, halved and normalised straight into CHW: bilinear
/// at exactly 1/2 weighs each 2x2 block by 1/4, computed as [`resize_bilinear`] does (the
/// same bits), without the float copy of the whole frame.
fn halve_to_chw(
    rgb: &[u8],
    (w, h): (usize, usize),
    p: &crate::segment::manifest::Preprocess,
) -> Vec<f32> {
    let (iw, ih) = (w / 2, h / 2);
    let n = iw * ih;
    let mut chw = vec![0.0_f32; 3 * n];
    for y in 0..ih {
        let top = &rgb[(2 * y) * w * 3..(2 * y + 1) * w * 3];
        let bottom = &rgb[(2 * y + 1) * w * 3..(2 * y + 2) * w * 3];
        for x in 0..iw {
            for c in 0..3 {
                let q = |row: &[u8], xx: usize| f32::from(row[xx * 3 + c]);
                let a = q(top, 2 * x) * 0.5 + q(top, 2 * x + 1) * 0.5;
                let b = q(bottom, 2 * x) * 0.5 + q(bottom, 2 * x + 1) * 0.5;
                let v = a * 0.5 + b * 0.5;
                chw[c * n + y * iw + x] = (v / 255.0 - p.mean[c]) / p.std[c];
            }
        }
    }
    chw
}

/// The inputs of a decoder call (besides the frame's encoder features), so another runtime
/// can repeat it: `tests/python/check_logits.py` does.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct DecodeCall {
    /// Frame index.
    pub frame: u32,
    /// Prompt points, encoder input pixels, as fed (padding included).
    pub points: Vec<[f32; 2]>,
    /// Their labels.
    pub labels: Vec<f32>,
    /// The frame whose logits were fed as `mask_input` (none: `has_mask_input = 0`).
    pub mask_input_from: Option<u32>,
}

/// The per-trial propagating segmenter.
pub struct SamSegmenter {
    model: SamModel,
    /// Frame size (columns, rows).
    frame_w: u32,
    frame_h: u32,
    geometry: Geometry,
    encoder: Session,
    decoder: Session,
    /// Last logits with enough pixels, for re-prompting.
    last_good: Option<Vec<f32>>,
    last_logits: Vec<f32>,
    /// Frames whose logits `last_logits` and `last_good` are.
    previous_frame: Option<u32>,
    last_good_frame: Option<u32>,
    last_call: DecodeCall,
    times: StageTimes,
}

/// Wall time spent in each stage, summed over the frames a segmenter has segmented (a
/// re-prompted frame counts both decoder calls), for `softspin-bench segment`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Frames segmented.
    pub frames: usize,
    /// Resizing and normalising the frame to the encoder's input.
    pub preprocess_secs: f64,
    /// Encoder runs, outputs read back.
    pub encoder_secs: f64,
    /// Decoder runs, logits read back.
    pub decoder_secs: f64,
    /// Upsampling the logits to the frame and thresholding.
    pub upsample_secs: f64,
}

impl std::ops::AddAssign for StageTimes {
    fn add_assign(&mut self, o: StageTimes) {
        self.frames += o.frames;
        self.preprocess_secs += o.preprocess_secs;
        self.encoder_secs += o.encoder_secs;
        self.decoder_secs += o.decoder_secs;
        self.upsample_secs += o.upsample_secs;
    }
}

/// Encoder outputs of one frame, by decoder input name.
type Features = Vec<(String, Vec<i64>, Vec<f32>)>;

impl SamSegmenter {
    /// The chosen low-resolution logits of the last segmented frame (`mask_size()` of the
    /// model, row-major).
    pub fn last_logits(&self) -> &[f32] {
        &self.last_logits
    }

    /// The inputs of the decoder call that gave [`SamSegmenter::last_logits`].
    pub fn last_call(&self) -> &DecodeCall {
        &self.last_call
    }

    /// Time spent per stage since the last call (or since the segmenter was made).
    pub fn take_stage_times(&mut self) -> StageTimes {
        std::mem::take(&mut self.times)
    }

    /// The low-resolution mask size (columns, rows).
    pub fn mask_size(&self) -> (usize, usize) {
        (self.geometry.mask_w, self.geometry.mask_h)
    }

    fn err(frame: u32, message: String) -> SegmentError {
        SegmentError { frame, message }
    }

    /// The encoder's input tensor for a frame: resized, normalised, CHW.
    pub fn preprocess(&self, frame: &Frame) -> Vec<f32> {
        let g = &self.geometry;
        let p = &self.model.manifest.preprocess;
        let (w, h) = (self.frame_w as usize, self.frame_h as usize);
        let n = g.input_w * g.input_h;
        if (w, h) == (2 * g.input_w, 2 * g.input_h) && frame.rgb.len() == w * h * 3 {
            return halve_to_chw(&frame.rgb, (w, h), p);
        }
        let rgb: Vec<f32> = frame.rgb.iter().map(|&v| f32::from(v)).collect();
        let resized = if (w, h) == (g.input_w, g.input_h) {
            rgb
        } else {
            resize_bilinear(&rgb, (w, h), 3, (g.input_w, g.input_h))
        };
        let mut chw = vec![0.0_f32; 3 * n];
        for (i, px) in resized.chunks_exact(3).enumerate() {
            for c in 0..3 {
                chw[c * n + i] = (px[c] / 255.0 - p.mean[c]) / p.std[c];
            }
        }
        chw
    }

    fn encode(&mut self, frame: &Frame) -> Result<Features, SegmentError> {
        let started = Instant::now();
        let image = self.preprocess(frame);
        self.times.preprocess_secs += started.elapsed().as_secs_f64();
        let started = Instant::now();
        let g = &self.geometry;
        let shape = vec![1_i64, 3, g.input_h as i64, g.input_w as i64];
        let tensor = Tensor::from_array((shape, image))
            .map_err(|e| Self::err(frame.index, format!("encoder input: {e}")))?;
        let name = self.model.manifest.encoder.image.clone();
        let outputs = self
            .encoder
            .run(vec![(name, ort::session::SessionInputValue::from(tensor))])
            .map_err(|e| {
                Self::err(
                    frame.index,
                    format!("encoder {}: {e}", self.model.encoder_path.display()),
                )
            })?;
        let mut features = Vec::new();
        for f in &self.model.manifest.features {
            let value = outputs.get(&f.encoder_output).ok_or_else(|| {
                Self::err(
                    frame.index,
                    format!("encoder gave no `{}`", f.encoder_output),
                )
            })?;
            let (shape, data) = value.try_extract_tensor::<f32>().map_err(|e| {
                Self::err(
                    frame.index,
                    format!("encoder output `{}`: {e}", f.encoder_output),
                )
            })?;
            features.push((f.decoder_input.clone(), shape.to_vec(), data.to_vec()));
        }
        self.times.encoder_secs += started.elapsed().as_secs_f64();
        Ok(features)
    }

    /// Runs the decoder; returns the best candidate's logits.
    fn decode(
        &mut self,
        frame: &Frame,
        features: &Features,
        points: &[([f32; 2], f32)],
        mask_input: Option<(&[f32], u32)>,
    ) -> Result<Vec<f32>, SegmentError> {
        let g = self.geometry.clone();
        let d = self.model.manifest.decoder.clone();
        let fail = |what: &str, e: ort::Error| {
            Self::err(
                frame.index,
                format!(
                    "decoder {} ({what}): {e}",
                    self.model.decoder_path.display()
                ),
            )
        };
        // Pad or trim to a fixed point count; a dynamic one gets at least one (padding) point.
        let mut pts: Vec<([f32; 2], f32)> = points.to_vec();
        let count = g.points.unwrap_or(pts.len().max(1));
        pts.resize(count, ([0.0, 0.0], -1.0));
        let coords: Vec<f32> = pts.iter().flat_map(|(p, _)| *p).collect();
        let labels: Vec<f32> = pts.iter().map(|(_, l)| *l).collect();
        self.last_call = DecodeCall {
            frame: frame.index,
            points: pts.iter().map(|(p, _)| *p).collect(),
            labels: labels.clone(),
            mask_input_from: mask_input.map(|(_, f)| f),
        };
        let n_mask = g.mask_w * g.mask_h;
        // Views, not copies: the features and the previous logits are fed as they are.
        let zeros;
        let (mask, has): (&[f32], f32) = match mask_input {
            Some((m, _)) => (m, 1.0),
            None => {
                zeros = vec![0.0_f32; n_mask];
                (&zeros, 0.0)
            }
        };
        let mut inputs: Vec<(String, ort::session::SessionInputValue<'_>)> = Vec::new();
        for (name, shape, data) in features {
            let t = TensorRef::from_array_view((shape.clone(), &data[..]))
                .map_err(|e| fail(name, e))?;
            inputs.push((name.clone(), t.into()));
        }
        let t = Tensor::from_array((vec![1_i64, count as i64, 2], coords))
            .map_err(|e| fail(&d.point_coords, e))?;
        inputs.push((d.point_coords.clone(), t.into()));
        let t = Tensor::from_array((vec![1_i64, count as i64], labels))
            .map_err(|e| fail(&d.point_labels, e))?;
        inputs.push((d.point_labels.clone(), t.into()));
        let t =
            TensorRef::from_array_view((vec![1_i64, 1, g.mask_h as i64, g.mask_w as i64], mask))
                .map_err(|e| fail(&d.mask_input, e))?;
        inputs.push((d.mask_input.clone(), t.into()));
        let t =
            Tensor::from_array((vec![1_i64], vec![has])).map_err(|e| fail(&d.has_mask_input, e))?;
        inputs.push((d.has_mask_input.clone(), t.into()));
        if let (Some(name), Some(ty)) = (&d.orig_im_size, g.orig_im_size) {
            let (h, w) = (self.frame_h, self.frame_w);
            let value: ort::session::SessionInputValue<'_> = match ty {
                TensorElementType::Int64 => {
                    Tensor::from_array((vec![2_i64], vec![i64::from(h), i64::from(w)]))
                        .map_err(|e| fail(name, e))?
                        .into()
                }
                TensorElementType::Int32 => {
                    Tensor::from_array((vec![2_i64], vec![h as i32, w as i32]))
                        .map_err(|e| fail(name, e))?
                        .into()
                }
                _ => Tensor::from_array((vec![2_i64], vec![h as f32, w as f32]))
                    .map_err(|e| fail(name, e))?
                    .into(),
            };
            inputs.push((name.clone(), value));
        }
        let started = Instant::now();
        let outputs = self.decoder.run(inputs).map_err(|e| fail("run", e))?;
        let masks = outputs
            .get(&d.masks)
            .ok_or_else(|| Self::err(frame.index, format!("decoder gave no `{}`", d.masks)))?;
        let (shape, logits) = masks
            .try_extract_tensor::<f32>()
            .map_err(|e| fail(&d.masks, e))?;
        if shape.len() != 4 || shape[2] as usize != g.mask_h || shape[3] as usize != g.mask_w {
            return Err(Self::err(
                frame.index,
                format!(
                    "decoder output `{}` has shape {:?}, expected [1, K, {}, {}]",
                    d.masks,
                    shape.to_vec(),
                    g.mask_h,
                    g.mask_w
                ),
            ));
        }
        let k = shape[1].max(1) as usize;
        let best = if k > 1 {
            let iou = outputs.get(&d.iou_predictions).ok_or_else(|| {
                Self::err(
                    frame.index,
                    format!("decoder gave no `{}`", d.iou_predictions),
                )
            })?;
            let (_, scores) = iou
                .try_extract_tensor::<f32>()
                .map_err(|e| fail(&d.iou_predictions, e))?;
            (0..k.min(scores.len()))
                .max_by(|&a, &b| scores[a].total_cmp(&scores[b]))
                .unwrap_or(0)
        } else {
            0
        };
        let chosen = logits[best * n_mask..(best + 1) * n_mask].to_vec();
        self.times.decoder_secs += started.elapsed().as_secs_f64();
        Ok(chosen)
    }

    /// Full-size mask from low-resolution logits.
    fn upsample(&self, logits: &[f32]) -> Vec<bool> {
        let g = &self.geometry;
        let (w, h) = (self.frame_w as usize, self.frame_h as usize);
        resize_bilinear(logits, (g.mask_w, g.mask_h), 1, (w, h))
            .into_iter()
            .map(|v| v > 0.0)
            .collect()
    }

    /// Two foreground points inside a mask (its pixels ordered by column then row, at a
    /// quarter and three quarters), in encoder input pixels.
    fn points_inside(&self, logits: &[f32]) -> Vec<([f32; 2], f32)> {
        let g = &self.geometry;
        let inside: Vec<(usize, usize)> = logits
            .iter()
            .enumerate()
            .filter(|(_, v)| **v > 0.0)
            .map(|(i, _)| (i % g.mask_w, i / g.mask_w))
            .collect();
        let mut sorted = inside;
        sorted.sort_unstable();
        if sorted.is_empty() {
            return Vec::new();
        }
        let sx = g.input_w as f32 / g.mask_w as f32;
        let sy = g.input_h as f32 / g.mask_h as f32;
        [sorted.len() / 4, 3 * sorted.len() / 4]
            .iter()
            .map(|&i| {
                let (x, y) = sorted[i];
                ([(x as f32 + 0.5) * sx, (y as f32 + 0.5) * sy], 1.0)
            })
            .collect()
    }

    fn finish(&mut self, frame: &Frame, logits: Vec<f32>) -> Vec<bool> {
        if logits.iter().filter(|v| **v > 0.0).count() >= MIN_MASK_PX {
            self.last_good = Some(logits.clone());
            self.last_good_frame = Some(frame.index);
        }
        let started = Instant::now();
        let mask = self.upsample(&logits);
        self.times.upsample_secs += started.elapsed().as_secs_f64();
        self.times.frames += 1;
        self.previous_frame = Some(frame.index);
        self.last_logits = logits;
        mask
    }
}

impl Segmenter for SamSegmenter {
    fn prompt(&mut self, frame: &Frame, points_px: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        let g = self.geometry.clone();
        let sx = g.input_w as f64 / f64::from(self.frame_w);
        let sy = g.input_h as f64 / f64::from(self.frame_h);
        let points: Vec<([f32; 2], f32)> = points_px
            .iter()
            .map(|p| ([(p[0] * sx) as f32, (p[1] * sy) as f32], 1.0))
            .collect();
        let features = self.encode(frame)?;
        let logits = self.decode(frame, &features, &points, None)?;
        self.last_good = None;
        Ok(self.finish(frame, logits))
    }

    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        let features = self.encode(frame)?;
        // The previous frame's logits are `last_logits` (empty before the first frame).
        let previous = std::mem::take(&mut self.last_logits);
        let from = self.previous_frame.unwrap_or(0);
        let mut logits = self.decode(
            frame,
            &features,
            &[],
            (!previous.is_empty()).then_some((&previous[..], from)),
        )?;
        let lost = logits.iter().filter(|v| **v > 0.0).count() < MIN_MASK_PX;
        if lost && let Some(good) = self.last_good.clone() {
            let points = self.points_inside(&good);
            let from = self.last_good_frame.unwrap_or(0);
            logits = self.decode(frame, &features, &points, Some((&good, from)))?;
        }
        Ok(self.finish(frame, logits))
    }
}

#[cfg(test)]
mod tests {
    use super::{halve_to_chw, resize_bilinear};

    #[test]
    fn halving_fast_path_gives_the_general_paths_bits() {
        let (w, h) = (16, 10);
        let rgb: Vec<u8> = (0..w * h * 3).map(|v| ((v * 37) % 256) as u8).collect();
        let p = crate::segment::manifest::Preprocess {
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
        };
        let fast = halve_to_chw(&rgb, (w, h), &p);
        let floats: Vec<f32> = rgb.iter().map(|&v| f32::from(v)).collect();
        let resized = resize_bilinear(&floats, (w, h), 3, (w / 2, h / 2));
        let n = w * h / 4;
        for (i, px) in resized.chunks_exact(3).enumerate() {
            for c in 0..3 {
                let want = (px[c] / 255.0 - p.mean[c]) / p.std[c];
                assert_eq!(
                    fast[c * n + i].to_bits(),
                    want.to_bits(),
                    "pixel {i} channel {c}"
                );
            }
        }
    }

    #[test]
    fn halving_is_the_mean_of_each_two_by_two_block() {
        let src: Vec<f32> = (0..4 * 6).map(|v| (v * v % 17) as f32).collect();
        let out = resize_bilinear(&src, (6, 4), 1, (3, 2));
        for y in 0..2 {
            for x in 0..3 {
                let p = |yy: usize, xx: usize| src[yy * 6 + xx];
                let mean = (p(2 * y, 2 * x)
                    + p(2 * y, 2 * x + 1)
                    + p(2 * y + 1, 2 * x)
                    + p(2 * y + 1, 2 * x + 1))
                    / 4.0;
                assert!((out[y * 3 + x] - mean).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn doubling_keeps_a_step_edge_between_the_same_pixels() {
        // Logits -1 | +1 across columns 1 and 2: the zero crossing stays at the boundary.
        let src = [-1.0_f32, -1.0, 1.0, 1.0];
        let out = resize_bilinear(&src, (4, 1), 1, (8, 1));
        let signs: Vec<bool> = out.iter().map(|v| *v > 0.0).collect();
        assert_eq!(signs, [false, false, false, false, true, true, true, true]);
    }

    /// The direct form: each output pixel from its four taps.
    fn resize_direct(
        src: &[f32],
        (sw, sh): (usize, usize),
        channels: usize,
        (dw, dh): (usize, usize),
    ) -> Vec<f32> {
        let tap = |i: usize, d: usize, s: usize| {
            let x = ((i as f64 + 0.5) * s as f64 / d as f64 - 0.5).max(0.0);
            let x0 = (x.floor() as usize).min(s - 1);
            (
                x0,
                (x0 + 1).min(s - 1),
                (x - x0 as f64).clamp(0.0, 1.0) as f32,
            )
        };
        let mut out = vec![0.0_f32; dw * dh * channels];
        for y in 0..dh {
            let (y0, y1, fy) = tap(y, dh, sh);
            for x in 0..dw {
                let (x0, x1, fx) = tap(x, dw, sw);
                for c in 0..channels {
                    let p = |yy: usize, xx: usize| src[(yy * sw + xx) * channels + c];
                    let a = p(y0, x0) * (1.0 - fx) + p(y0, x1) * fx;
                    let b = p(y1, x0) * (1.0 - fx) + p(y1, x1) * fx;
                    out[(y * dw + x) * channels + c] = a * (1.0 - fy) + b * fy;
                }
            }
        }
        out
    }

    #[test]
    fn separable_resize_gives_the_direct_forms_bits_down_and_up() {
        // Regression: the separable rewrite (for speed) must not move a mask boundary.
        let src: Vec<f32> = (0..48 * 64 * 3)
            .map(|v| ((v * 7919) % 1013) as f32 / 37.0 - 13.0)
            .collect();
        for (size, channels, to) in [
            ((64, 48), 3, (32, 24)),
            ((64, 48), 1, (256, 192)),
            ((64, 48), 1, (100, 70)),
            ((64, 48), 3, (64, 48)),
        ] {
            let src = &src[..size.0 * size.1 * channels];
            let fast = resize_bilinear(src, size, channels, to);
            let direct = resize_direct(src, size, channels, to);
            let same = fast
                .iter()
                .zip(&direct)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{size:?} x{channels} -> {to:?} differs");
        }
    }
}
