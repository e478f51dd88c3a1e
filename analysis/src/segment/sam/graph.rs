//! The graphs' tensors checked against the manifest: every name present (a missing one named
//! with its file, manifest key and layout), element types read from the graph (float or
//! integer labels, the optional original size), shapes that fit SAM 2's layouts, the
//! encoder's outputs shaped as the decoder's inputs.

use std::path::Path;

use ort::session::Session;
use ort::value::{TensorElementType, ValueType};

use super::ModelError;
use crate::segment::manifest::{Layout, Manifest};

/// A tensor's element type and shape (`-1` for a dynamic dimension).
pub(super) type TensorInfo = (TensorElementType, Vec<i64>);

/// Shape of a named tensor of a session, with `-1` for dynamic dimensions.
pub(super) fn shape_of(outlets: &[ort::value::Outlet], name: &str) -> Option<TensorInfo> {
    outlets
        .iter()
        .find(|o| o.name() == name)
        .and_then(|o| match o.dtype() {
            ValueType::Tensor { ty, shape, .. } => Some((*ty, shape.to_vec())),
            _ => None,
        })
}

pub(super) fn names(outlets: &[ort::value::Outlet]) -> String {
    outlets
        .iter()
        .map(|o| o.name().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// What the graphs fix (`None`: a dynamic size, the manifest's `[region_of_interest]` says
/// how it is chosen), and the element types of the inputs that vary between exports.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct GraphShapes {
    /// Encoder input (columns, rows).
    pub input: Option<(usize, usize)>,
    /// Low-resolution mask (columns, rows) of `mask_input` and the low-resolution output.
    pub mask: Option<(usize, usize)>,
    /// Fixed point count, when the decoder's P dimension is not dynamic.
    pub points: Option<usize>,
    /// Element type of `point_labels`.
    pub labels: TensorElementType,
    /// Element type of `has_mask_input`, when there is one.
    pub has_mask: Option<TensorElementType>,
    /// Element type of `orig_im_size`, when there is one.
    pub orig_im_size: Option<TensorElementType>,
    /// Where the low-resolution logits come from.
    pub logits: LogitsSource,
}

/// Which decoder output gives the logits that are fed back and upsampled.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum LogitsSource {
    /// `masks` is low-resolution (samexporter, softspin's, video4's `pred_mask`).
    Masks,
    /// `low_res_masks` (onnxruntime; its `masks` is at the original size).
    LowRes(String),
    /// Only `masks` at the original size (ibai): pooled back to the feedback grid.
    FullSize,
}

/// A decoder-side or encoder-side check's context: which file, which layout.
struct Checker<'a> {
    layout: Layout,
    session: &'a Session,
    path: &'a Path,
}

impl Checker<'_> {
    fn missing(&self, kind: &'static str, tensor: &str, role: &str) -> ModelError {
        let available = match kind {
            "input" => names(self.session.inputs()),
            _ => names(self.session.outputs()),
        };
        ModelError::MissingTensor {
            path: self.path.into(),
            kind,
            tensor: tensor.into(),
            role: role.into(),
            layout: self.layout,
            available,
        }
    }

    fn input(&self, tensor: &str, role: &str) -> Result<TensorInfo, ModelError> {
        shape_of(self.session.inputs(), tensor).ok_or_else(|| self.missing("input", tensor, role))
    }

    fn output(&self, tensor: &str, role: &str) -> Result<TensorInfo, ModelError> {
        shape_of(self.session.outputs(), tensor).ok_or_else(|| self.missing("output", tensor, role))
    }

    fn shape_err(&self, tensor: &str, problem: String) -> ModelError {
        ModelError::Shape {
            path: self.path.into(),
            tensor: tensor.into(),
            problem,
        }
    }

    fn float(&self, tensor: &str, ty: TensorElementType) -> Result<(), ModelError> {
        if ty == TensorElementType::Float32 {
            Ok(())
        } else {
            Err(self.shape_err(tensor, format!("is {ty:?}, expected float32")))
        }
    }

    /// Float or a signed integer: the element types exports give labels and flags.
    fn numeric(&self, tensor: &str, ty: TensorElementType) -> Result<(), ModelError> {
        use TensorElementType::{Float32, Int32, Int64};
        if matches!(ty, Float32 | Int32 | Int64) {
            Ok(())
        } else {
            Err(self.shape_err(
                tensor,
                format!("is {ty:?}, expected float32, int32 or int64"),
            ))
        }
    }
}

fn fixed_hw(shape: &[i64]) -> bool {
    shape.len() == 4 && shape[2] > 0 && shape[3] > 0
}

fn fits(a: &[i64], b: &[i64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| *x < 0 || *y < 0 || x == y)
}

/// Checks every tensor of the encoder and decoder the manifest names and reads the graphs'
/// shapes (the memory graphs of `video4` are checked by the video segmenter).
pub(super) fn check_tensors(
    m: &Manifest,
    enc: &Session,
    enc_path: &Path,
    dec: &Session,
    dec_path: &Path,
) -> Result<GraphShapes, ModelError> {
    let e = Checker {
        layout: m.layout,
        session: enc,
        path: enc_path,
    };
    let c = Checker {
        layout: m.layout,
        session: dec,
        path: dec_path,
    };
    let (ty, image) = e.input(&m.encoder.image, "encoder.image")?;
    e.float(&m.encoder.image, ty)?;
    let any_size = m.region_of_interest.is_some();
    if image.len() != 4 || image[1] != 3 || (!any_size && !fixed_hw(&image)) {
        return Err(e.shape_err(
            &m.encoder.image,
            format!(
                "has shape {image:?}, expected [1, 3, H, W] with a fixed H and W (a graph of any \
                 input size needs a [region_of_interest] table in its manifest)"
            ),
        ));
    }
    if any_size && fixed_hw(&image) {
        return Err(e.shape_err(
            &m.encoder.image,
            format!(
                "has the fixed shape {image:?}, but the manifest's [region_of_interest] is for \
                 graphs of any input size: remove that table"
            ),
        ));
    }
    for f in &m.features {
        let (_, out) = e.output(&f.encoder_output, "features.encoder_output")?;
        let (_, inp) = c.input(&f.decoder_input, "features.decoder_input")?;
        if !fits(&out, &inp) {
            return Err(c.shape_err(
                &f.decoder_input,
                format!(
                    "has shape {inp:?} but encoder output `{}` has {out:?}: the graphs do not match",
                    f.encoder_output
                ),
            ));
        }
    }
    let d = &m.decoder;
    let (ty, coords) = c.input(&d.point_coords, "decoder.point_coords")?;
    c.float(&d.point_coords, ty)?;
    if coords.len() != 3 || coords[2] != 2 {
        return Err(c.shape_err(
            &d.point_coords,
            format!("has shape {coords:?}, expected [N, P, 2]"),
        ));
    }
    let (labels_ty, labels) = c.input(&d.point_labels, "decoder.point_labels")?;
    c.numeric(&d.point_labels, labels_ty)?;
    if labels.len() != 2 {
        return Err(c.shape_err(
            &d.point_labels,
            format!("has shape {labels:?}, expected [N, P]"),
        ));
    }
    let mut mask_in: Option<Vec<i64>> = None;
    if let Some(name) = &d.mask_input {
        let (ty, shape) = c.input(name, "decoder.mask_input")?;
        c.float(name, ty)?;
        if shape.len() != 4 || shape[1] != 1 || (!any_size && !fixed_hw(&shape)) {
            return Err(c.shape_err(
                name,
                format!("has shape {shape:?}, expected [N, 1, h, w] with a fixed h and w"),
            ));
        }
        mask_in = Some(shape);
    }
    let has_mask = match &d.has_mask_input {
        Some(name) => {
            let (ty, _) = c.input(name, "decoder.has_mask_input")?;
            c.numeric(name, ty)?;
            Some(ty)
        }
        None => None,
    };
    let orig_im_size = match &d.orig_im_size {
        Some(name) => {
            let (ty, _) = c.input(name, "decoder.orig_im_size")?;
            c.numeric(name, ty)?;
            Some(ty)
        }
        None => None,
    };
    let (masks_ty, masks) = c.output(&d.masks, "decoder.masks")?;
    let low_res = match &d.low_res_masks {
        Some(name) => {
            let (ty, shape) = c.output(name, "decoder.low_res_masks")?;
            c.float(name, ty)?;
            Some((name.clone(), shape))
        }
        None => None,
    };
    if let Some(name) = &d.iou_predictions {
        c.output(name, "decoder.iou_predictions")?;
    }
    let grid_of = |shape: &[i64]| (shape[3], shape[2]);
    // A decoder given the original size and no low-resolution output gives its masks at
    // that size (ibai's): they are resampled to `mask_input`'s grid to feed back.
    let (logits, grid) = match &low_res {
        Some((name, shape)) => (LogitsSource::LowRes(name.clone()), shape.clone()),
        None if d.orig_im_size.is_some() => (
            LogitsSource::FullSize,
            mask_in.clone().unwrap_or_else(|| masks.clone()),
        ),
        None => (LogitsSource::Masks, masks.clone()),
    };
    if !matches!(logits, LogitsSource::LowRes(_)) {
        // onnxruntime's `masks` may be bool: only the logits read must be float.
        c.float(&d.masks, masks_ty)?;
    }
    if grid.len() != 4 {
        return Err(c.shape_err(
            &d.masks,
            format!("has shape {grid:?}, expected [N, K, h, w]"),
        ));
    }
    if let (Some(mi), false) = (&mask_in, logits == LogitsSource::FullSize)
        && fixed_hw(&grid)
        && fixed_hw(mi)
        && grid_of(&grid) != grid_of(mi)
    {
        let name = match &logits {
            LogitsSource::LowRes(n) => n.as_str(),
            _ => d.masks.as_str(),
        };
        return Err(c.shape_err(
            name,
            format!(
                "has shape {grid:?}, expected [N, K, {}, {}] like `{}` (the logits feed back)",
                mi[2],
                mi[3],
                d.mask_input.as_deref().unwrap_or("mask_input")
            ),
        ));
    }
    let fixed = |shape: &[i64]| fixed_hw(shape).then(|| (shape[3] as usize, shape[2] as usize));
    Ok(GraphShapes {
        input: fixed(&image),
        mask: mask_in.as_deref().and_then(fixed).or_else(|| fixed(&grid)),
        points: (coords[1] > 0).then_some(coords[1] as usize),
        labels: labels_ty,
        has_mask,
        orig_im_size,
        logits,
    })
}

/// Checks `video4`'s memory graphs: every tensor the manifest names, present.
pub(super) fn check_memory_graphs(
    m: &Manifest,
    (enc, enc_path): (&Session, &Path),
    (dec, dec_path): (&Session, &Path),
    (attention, attention_path): (&Session, &Path),
    (memory, memory_path): (&Session, &Path),
) -> Result<(), ModelError> {
    let Some(v) = &m.video else {
        return Ok(());
    };
    let at = |session, path| Checker {
        layout: m.layout,
        session,
        path,
    };
    let e = at(enc, enc_path);
    e.output(&v.raw_feat, "encoder.raw_feat")?;
    e.output(&v.vision_feat, "encoder.vision_feat")?;
    e.output(&v.vision_pos_embed, "encoder.vision_pos_embed")?;
    let d = at(dec, dec_path);
    d.input(&v.decoder_image_embed, "decoder.image_embed")?;
    d.output(&v.obj_ptr, "decoder.obj_ptr")?;
    d.output(&v.mask_for_mem, "decoder.mask_for_mem")?;
    let a = at(attention, attention_path);
    let roles = [
        "memory_attention.current_vision_feat",
        "memory_attention.current_vision_pos_embed",
        "memory_attention.memory_0",
        "memory_attention.memory_1",
        "memory_attention.memory_pos_embed",
    ];
    for (name, role) in v.attention_inputs.iter().zip(roles) {
        a.input(name, role)?;
    }
    a.output(&v.fused_feat, "memory_attention.fused_feat")?;
    let me = at(memory, memory_path);
    for (name, role) in v
        .memory_inputs
        .iter()
        .zip(["memory_encoder.mask_for_mem", "memory_encoder.pix_feat"])
    {
        me.input(name, role)?;
    }
    for (name, role) in v.memory_outputs.iter().zip([
        "memory_encoder.maskmem_features",
        "memory_encoder.maskmem_pos_enc",
        "memory_encoder.temporal_code",
    ]) {
        me.output(name, role)?;
    }
    Ok(())
}
