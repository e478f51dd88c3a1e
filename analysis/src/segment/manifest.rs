//! The segmentation model's manifest (TOML): which ONNX file plays which role, the export's
//! layout (whose tensor names it uses), any names that differ, and the image normalisation.
//! The public SAM 2 exports run unchanged once a manifest names their files and layout;
//! shapes and element types are read from the graphs themselves, never from here.
//!
//! ```toml
//! name = "sam2-hiera-tiny"
//! layout = "samexporter"          # samexporter (default), onnxruntime, ibai or video4
//! [preprocess]
//! mean = [0.485, 0.456, 0.406]   # of RGB / 255
//! std = [0.229, 0.224, 0.225]
//! [encoder]
//! file = "sam2_hiera_tiny.encoder.onnx"   # relative to the manifest
//! # image = "image"                      # any tensor name may be overridden
//! [decoder]
//! file = "sam2_hiera_tiny.decoder.onnx"
//! # video4 only: [memory_attention] and [memory_encoder], each with its `file`
//! [region_of_interest]     # only for graphs whose input size is dynamic
//! frame_scale = 0.5        # encoder input pixels per frame pixel of a crop
//! input_multiple = 8       # input width and height must be multiples of this
//! mask_stride = 2          # input pixels per low-resolution mask pixel
//! # input_size = [1024, 1024]   # the whole frame resized to this (SAM 2's predictor)
//! ```
//!
//! The layouts' names (see `../shared/notes/sam2-onnx.md` for their sources):
//! - `samexporter` (vietanhdev/samexporter): encoder `image` -> `image_embed`,
//!   `high_res_feats_0`, `high_res_feats_1`; decoder `point_coords`, `point_labels` (float),
//!   `mask_input`, `has_mask_input` -> `masks` (low-resolution logits), `iou_predictions`.
//! - `onnxruntime` (ONNX Runtime's SAM 2 export): `image_features_0`, `image_features_1`,
//!   `image_embeddings`; decoder `point_labels` int32, `input_masks`, `has_input_masks`,
//!   `original_image_size` -> `masks` (original size), `iou_predictions`, `low_res_masks`.
//! - `ibai` (ibaiGorordo/ONNX-SAM2-Segment-Anything): samexporter's inputs plus `orig_im_size`;
//!   `masks` at the original size (pooled back to the feedback grid).
//! - `video4` (pagarcia/sam2-onnx-cpp, Aimol-l/SAM2Export): four graphs and SAM 2's memory bank.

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

/// Whose tensor names and loop an export follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layout {
    /// samexporter's two graphs (and softspin's shipped model): low-resolution logits fed back.
    #[default]
    Samexporter,
    /// ONNX Runtime's own export: int32 labels, the original size, `low_res_masks`.
    Onnxruntime,
    /// ibaiGorordo's: samexporter's inputs plus the original size, masks at that size.
    Ibai,
    /// Four graphs with SAM 2's memory attention: true video propagation.
    Video4,
}

impl Layout {
    /// The name a manifest gives it.
    pub fn as_str(self) -> &'static str {
        match self {
            Layout::Samexporter => "samexporter",
            Layout::Onnxruntime => "onnxruntime",
            Layout::Ibai => "ibai",
            Layout::Video4 => "video4",
        }
    }
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The image encoder graph.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderSpec {
    /// ONNX file, relative to the manifest.
    pub file: PathBuf,
    /// Expected SHA-256 of the file (hex); checked when given.
    pub sha256: Option<String>,
    /// Input image tensor, `[1, 3, H, W]`.
    pub image: String,
}

/// The mask decoder graph.
#[derive(Debug, Clone, PartialEq)]
pub struct DecoderSpec {
    /// ONNX file, relative to the manifest.
    pub file: PathBuf,
    /// Expected SHA-256 of the file (hex); checked when given.
    pub sha256: Option<String>,
    /// Prompt points `[N, P, 2]`, in the encoder's input pixels.
    pub point_coords: String,
    /// Point labels `[N, P]` (float or integer, as the graph says): 1 foreground, 0
    /// background, -1 padding.
    pub point_labels: String,
    /// Previous low-resolution logits `[N, 1, h, w]` (none in `video4`: memory instead).
    pub mask_input: Option<String>,
    /// `[N]`: 1 when `mask_input` holds a mask.
    pub has_mask_input: Option<String>,
    /// Original image size input `[2]` (rows, columns), when the export has one.
    pub orig_im_size: Option<String>,
    /// Output logits `[N, K, h, w]`: low-resolution, or at the original size.
    pub masks: String,
    /// Output predicted IoU `[N, K]`, used to pick among K candidates.
    pub iou_predictions: Option<String>,
    /// Output low-resolution logits, when `masks` is at the original size (onnxruntime).
    pub low_res_masks: Option<String>,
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

/// `video4`'s extra tensors: the decoder's memory outputs, memory attention and the memory
/// encoder (pagarcia/sam2-onnx-cpp's names by default).
#[derive(Debug, Clone, PartialEq)]
pub struct VideoSpec {
    /// Encoder output: the raw image features `[1, 256, 64, 64]` (the memory encoder's
    /// `pix_feat`).
    pub raw_feat: String,
    /// Encoder output: the image features with SAM 2's `no_mem_embed` added `[1, 256, 64,
    /// 64]`: decoded on the prompted frame, and memory attention's input.
    pub vision_feat: String,
    /// Encoder output: their position encoding `[4096, 1, 256]`.
    pub vision_pos_embed: String,
    /// Decoder input fed the (memory-conditioned) image embedding.
    pub decoder_image_embed: String,
    /// Decoder output: the object pointer `[1, 256]`.
    pub obj_ptr: String,
    /// Decoder output: the mask for the memory encoder `[1, 1, 1024, 1024]`.
    pub mask_for_mem: String,
    /// Memory attention graph.
    pub attention_file: PathBuf,
    /// Its expected SHA-256.
    pub attention_sha256: Option<String>,
    /// Memory attention inputs: current features, their position encoding, the object
    /// pointers, the mask memories, the memories' position encoding.
    pub attention_inputs: [String; 5],
    /// Memory attention output `[1, 256, 64, 64]`.
    pub fused_feat: String,
    /// Memory encoder graph.
    pub memory_file: PathBuf,
    /// Its expected SHA-256.
    pub memory_sha256: Option<String>,
    /// Memory encoder inputs: the mask, the pixel features.
    pub memory_inputs: [String; 2],
    /// Memory encoder outputs: features, position encoding, temporal codes.
    pub memory_outputs: [String; 3],
}

/// `[region_of_interest]`: the graphs take any input size (a multiple of `input_multiple`),
/// so the segmenter can encode a crop instead of the whole frame.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegionOfInterest {
    /// Encoder input pixels per frame pixel (0.5: the model sees the frame at half size).
    pub frame_scale: f64,
    /// Input width and height must be multiples of this (the embedding's stride).
    pub input_multiple: usize,
    /// Input pixels per low-resolution mask pixel (`masks` and `mask_input`).
    pub mask_stride: usize,
    /// The input the graphs were made for (columns, rows): the whole frame is resized to it,
    /// as SAM 2's predictor does (none: the whole frame at `frame_scale`).
    #[serde(default)]
    pub input_size: Option<[usize; 2]>,
}

/// A whole manifest, every tensor name resolved (the layout's unless overridden).
#[derive(Debug, Clone, PartialEq)]
pub struct Manifest {
    /// Model name (part of the mask cache key with the files' hashes).
    pub name: String,
    /// Whose names and loop.
    pub layout: Layout,
    /// Image normalisation.
    pub preprocess: Preprocess,
    /// Encoder graph.
    pub encoder: EncoderSpec,
    /// Decoder graph.
    pub decoder: DecoderSpec,
    /// Encoder outputs fed to the decoder (SAM 2: image_embed, high_res_feats_0/1).
    pub features: Vec<Feature>,
    /// `video4`'s memory graphs and tensors.
    pub video: Option<VideoSpec>,
    /// Present when the graphs take any input size.
    pub region_of_interest: Option<RegionOfInterest>,
}

impl Manifest {
    /// Every graph file with its role and expected hash, encoder first.
    pub fn files(&self) -> Vec<(&'static str, &Path, Option<&str>)> {
        let mut files = vec![
            (
                "encoder",
                self.encoder.file.as_path(),
                self.encoder.sha256.as_deref(),
            ),
            (
                "decoder",
                self.decoder.file.as_path(),
                self.decoder.sha256.as_deref(),
            ),
        ];
        if let Some(v) = &self.video {
            files.push((
                "memory_attention",
                v.attention_file.as_path(),
                v.attention_sha256.as_deref(),
            ));
            files.push((
                "memory_encoder",
                v.memory_file.as_path(),
                v.memory_sha256.as_deref(),
            ));
        }
        files
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEncoder {
    file: PathBuf,
    #[serde(default)]
    sha256: Option<String>,
    image: Option<String>,
    raw_feat: Option<String>,
    vision_feat: Option<String>,
    vision_pos_embed: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDecoder {
    file: PathBuf,
    #[serde(default)]
    sha256: Option<String>,
    point_coords: Option<String>,
    point_labels: Option<String>,
    mask_input: Option<String>,
    has_mask_input: Option<String>,
    orig_im_size: Option<String>,
    masks: Option<String>,
    iou_predictions: Option<String>,
    low_res_masks: Option<String>,
    image_embed: Option<String>,
    obj_ptr: Option<String>,
    mask_for_mem: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAttention {
    file: PathBuf,
    #[serde(default)]
    sha256: Option<String>,
    current_vision_feat: Option<String>,
    current_vision_pos_embed: Option<String>,
    memory_0: Option<String>,
    memory_1: Option<String>,
    memory_pos_embed: Option<String>,
    fused_feat: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMemoryEncoder {
    file: PathBuf,
    #[serde(default)]
    sha256: Option<String>,
    mask_for_mem: Option<String>,
    pix_feat: Option<String>,
    maskmem_features: Option<String>,
    maskmem_pos_enc: Option<String>,
    temporal_code: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawManifest {
    name: String,
    #[serde(default)]
    layout: Layout,
    #[serde(default)]
    preprocess: Preprocess,
    encoder: RawEncoder,
    decoder: RawDecoder,
    #[serde(default)]
    features: Option<Vec<Feature>>,
    #[serde(default)]
    memory_attention: Option<RawAttention>,
    #[serde(default)]
    memory_encoder: Option<RawMemoryEncoder>,
    #[serde(default)]
    region_of_interest: Option<RegionOfInterest>,
}

/// The names a layout gives the encoder's outputs and the decoder's inputs they feed.
fn default_features(layout: Layout) -> Vec<Feature> {
    let same = |n: &str| Feature {
        encoder_output: n.into(),
        decoder_input: n.into(),
    };
    match layout {
        Layout::Samexporter | Layout::Ibai => vec![
            same("image_embed"),
            same("high_res_feats_0"),
            same("high_res_feats_1"),
        ],
        Layout::Onnxruntime => vec![
            same("image_features_0"),
            same("image_features_1"),
            same("image_embeddings"),
        ],
        // The memory-conditioned embedding is fed apart (`VideoSpec::decoder_image_embed`).
        Layout::Video4 => vec![
            Feature {
                encoder_output: "high_res_features1".into(),
                decoder_input: "high_res_feats_0".into(),
            },
            Feature {
                encoder_output: "high_res_features2".into(),
                decoder_input: "high_res_feats_1".into(),
            },
        ],
    }
}

fn or(value: Option<String>, default: &str) -> String {
    value.unwrap_or_else(|| default.to_string())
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
    #[error("model manifest {path} is malformed: {source}")]
    Parse {
        /// Manifest.
        path: PathBuf,
        /// The parser's error (line and key).
        #[source]
        source: toml::de::Error,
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

fn resolve(raw: RawManifest, path: &Path) -> Result<Manifest, ManifestError> {
    let invalid = |problem: String| ManifestError::Invalid {
        path: path.into(),
        problem,
    };
    let layout = raw.layout;
    let video4 = layout == Layout::Video4;
    let e = raw.encoder;
    let d = raw.decoder;
    let encoder = EncoderSpec {
        file: e.file,
        sha256: e.sha256,
        image: or(e.image, if video4 { "input" } else { "image" }),
    };
    let (mask_input, has_mask_input) = match layout {
        Layout::Onnxruntime => (
            Some(or(d.mask_input, "input_masks")),
            Some(or(d.has_mask_input, "has_input_masks")),
        ),
        Layout::Video4 => (d.mask_input, d.has_mask_input),
        _ => (
            Some(or(d.mask_input, "mask_input")),
            Some(or(d.has_mask_input, "has_mask_input")),
        ),
    };
    let decoder = DecoderSpec {
        file: d.file,
        sha256: d.sha256,
        point_coords: or(d.point_coords, "point_coords"),
        point_labels: or(d.point_labels, "point_labels"),
        mask_input,
        has_mask_input,
        orig_im_size: match layout {
            Layout::Onnxruntime => Some(or(d.orig_im_size, "original_image_size")),
            Layout::Ibai => Some(or(d.orig_im_size, "orig_im_size")),
            _ => d.orig_im_size,
        },
        masks: or(d.masks, if video4 { "pred_mask" } else { "masks" }),
        iou_predictions: if video4 {
            d.iou_predictions
        } else {
            Some(or(d.iou_predictions, "iou_predictions"))
        },
        low_res_masks: match layout {
            Layout::Onnxruntime => Some(or(d.low_res_masks, "low_res_masks")),
            _ => d.low_res_masks,
        },
    };
    let video = if video4 {
        let (Some(a), Some(m)) = (raw.memory_attention, raw.memory_encoder) else {
            return Err(invalid(
                "layout video4 needs [memory_attention] and [memory_encoder] tables, each with \
                 its `file`"
                    .into(),
            ));
        };
        Some(VideoSpec {
            raw_feat: or(e.raw_feat, "image_embeddings"),
            vision_feat: or(e.vision_feat, "current_vision_feat"),
            vision_pos_embed: or(e.vision_pos_embed, "vision_pos_embed"),
            decoder_image_embed: or(d.image_embed, "image_embed"),
            obj_ptr: or(d.obj_ptr, "obj_ptr"),
            mask_for_mem: or(d.mask_for_mem, "mask_for_mem"),
            attention_file: a.file,
            attention_sha256: a.sha256,
            attention_inputs: [
                or(a.current_vision_feat, "current_vision_feat"),
                or(a.current_vision_pos_embed, "current_vision_pos_embed"),
                or(a.memory_0, "memory_0"),
                or(a.memory_1, "memory_1"),
                or(a.memory_pos_embed, "memory_pos_embed"),
            ],
            fused_feat: or(a.fused_feat, "fused_feat"),
            memory_file: m.file,
            memory_sha256: m.sha256,
            memory_inputs: [
                or(m.mask_for_mem, "mask_for_mem"),
                or(m.pix_feat, "pix_feat"),
            ],
            memory_outputs: [
                or(m.maskmem_features, "maskmem_features"),
                or(m.maskmem_pos_enc, "maskmem_pos_enc"),
                or(m.temporal_code, "temporal_code"),
            ],
        })
    } else {
        if raw.memory_attention.is_some() || raw.memory_encoder.is_some() {
            return Err(invalid(format!(
                "[memory_attention] and [memory_encoder] are for layout video4, not {layout}"
            )));
        }
        let unused = [
            ("encoder.raw_feat", e.raw_feat.is_some()),
            ("encoder.vision_feat", e.vision_feat.is_some()),
            ("encoder.vision_pos_embed", e.vision_pos_embed.is_some()),
            ("decoder.image_embed", d.image_embed.is_some()),
            ("decoder.obj_ptr", d.obj_ptr.is_some()),
            ("decoder.mask_for_mem", d.mask_for_mem.is_some()),
        ];
        if let Some((key, _)) = unused.iter().find(|(_, set)| *set) {
            return Err(invalid(format!("{key} is for layout video4, not {layout}")));
        }
        None
    };
    let features = raw.features.unwrap_or_else(|| default_features(layout));
    if features.is_empty() {
        return Err(invalid(
            "no [[features]]: name the encoder outputs the decoder takes".into(),
        ));
    }
    Ok(Manifest {
        name: raw.name,
        layout,
        preprocess: raw.preprocess,
        encoder,
        decoder,
        features,
        video,
        region_of_interest: raw.region_of_interest,
    })
}

impl Manifest {
    /// Parses a manifest's text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Manifest, ManifestError> {
        let raw: RawManifest = toml::from_str(text).map_err(|source| ManifestError::Parse {
            path: path.into(),
            source,
        })?;
        let m = resolve(raw, path)?;
        let invalid = |problem: String| ManifestError::Invalid {
            path: path.into(),
            problem,
        };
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
            if let Some([w, h]) = r.input_size
                && (w == 0 || h == 0 || w % r.input_multiple != 0 || h % r.input_multiple != 0)
            {
                return Err(invalid(format!(
                    "region_of_interest.input_size = [{w}, {h}] must be positive multiples of \
                     input_multiple = {}",
                    r.input_multiple
                )));
            }
            if m.layout == Layout::Video4 {
                return Err(invalid(
                    "layout video4 takes graphs of a fixed input size: remove [region_of_interest]"
                        .into(),
                ));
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

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Manifest, ManifestError> {
        Manifest::parse(text, Path::new("m.toml"))
    }

    #[test]
    fn a_layout_fills_in_its_exporters_names() {
        let m = parse(
            "name = \"x\"\nlayout = \"onnxruntime\"\n[encoder]\nfile = \"e.onnx\"\n\
             [decoder]\nfile = \"d.onnx\"\n",
        )
        .unwrap();
        assert_eq!(m.decoder.mask_input.as_deref(), Some("input_masks"));
        assert_eq!(
            m.decoder.orig_im_size.as_deref(),
            Some("original_image_size")
        );
        assert_eq!(m.decoder.low_res_masks.as_deref(), Some("low_res_masks"));
        assert_eq!(m.features[2].encoder_output, "image_embeddings");
    }

    #[test]
    fn a_name_given_overrides_the_layouts() {
        let m = parse(
            "name = \"x\"\nlayout = \"ibai\"\n[encoder]\nfile = \"e.onnx\"\nimage = \"input\"\n\
             [decoder]\nfile = \"d.onnx\"\norig_im_size = \"orig_size\"\n",
        )
        .unwrap();
        assert_eq!(m.encoder.image, "input");
        assert_eq!(m.decoder.orig_im_size.as_deref(), Some("orig_size"));
        assert_eq!(m.decoder.point_labels, "point_labels");
    }

    #[test]
    fn video4_without_its_memory_graphs_is_refused() {
        let e = parse(
            "name = \"x\"\nlayout = \"video4\"\n[encoder]\nfile = \"e.onnx\"\n\
             [decoder]\nfile = \"d.onnx\"\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("[memory_attention]"), "{e}");
        let e = parse(
            "name = \"x\"\nlayout = \"sam3\"\n[encoder]\nfile = \"e.onnx\"\n\
             [decoder]\nfile = \"d.onnx\"\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("sam3"), "{e}");
    }
}
