//! The graphs' tensors checked against the manifest: every name present, dtypes and shapes
//! that fit SAM 2's two-graph layout, the encoder's outputs shaped as the decoder's inputs.

use std::path::Path;

use ort::session::Session;
use ort::value::{TensorElementType, ValueType};

use super::ModelError;
use crate::segment::manifest::Manifest;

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
/// how it is chosen).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct GraphShapes {
    /// Encoder input (columns, rows).
    pub input: Option<(usize, usize)>,
    /// Low-resolution mask (columns, rows) of `mask_input` and `masks`.
    pub mask: Option<(usize, usize)>,
    /// Fixed point count, when the decoder's P dimension is not dynamic.
    pub points: Option<usize>,
    /// Element type of `orig_im_size`, when there is one.
    pub orig_im_size: Option<TensorElementType>,
}

/// Checks every tensor the manifest names and reads the graphs' shapes.
pub(super) fn check_tensors(
    m: &Manifest,
    enc: &Session,
    enc_path: &Path,
    dec: &Session,
    dec_path: &Path,
) -> Result<GraphShapes, ModelError> {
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
    let any_size = m.region_of_interest.is_some();
    let fixed_hw = |shape: &[i64]| shape[2] > 0 && shape[3] > 0;
    if image.len() != 4 || image[1] != 3 || (!any_size && !fixed_hw(&image)) {
        return Err(shape_err(
            enc_path,
            &m.encoder.image,
            format!(
                "has shape {image:?}, expected [1, 3, H, W] with a fixed H and W (a graph of any \
                 input size needs a [region_of_interest] table in its manifest)"
            ),
        ));
    }
    if any_size && fixed_hw(&image) {
        return Err(shape_err(
            enc_path,
            &m.encoder.image,
            format!(
                "has the fixed shape {image:?}, but the manifest's [region_of_interest] is for \
                 graphs of any input size: remove that table"
            ),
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
    if mask_in.len() != 4 || mask_in[1] != 1 || (!any_size && !fixed_hw(&mask_in)) {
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
    let fixed = |shape: &[i64]| fixed_hw(shape).then(|| (shape[3] as usize, shape[2] as usize));
    Ok(GraphShapes {
        input: fixed(&image),
        mask: fixed(&mask_in),
        points: (coords[1] > 0).then_some(coords[1] as usize),
        orig_im_size,
    })
}
