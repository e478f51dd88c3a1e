//! One trial's propagating segmenter: the first frame prompted with the marker centres on the
//! whole frame, each later frame decoded with the previous frame's logits as `mask_input`;
//! with graphs of any input size, a later frame is encoded only in the crop that follows the
//! object (the last mask's box and a margin). A lost mask is re-prompted on the whole frame
//! from the last good one.

use std::time::Instant;

use ort::session::{Session, SessionInputValue};
use ort::value::{Tensor, TensorElementType, TensorRef};

use super::RoiMode;
use super::graph::{GraphShapes, LogitsSource};
use super::image::{
    HalvingTable, halve_to_chw, halving_table, normalise_to_chw, resize_bilinear, upsample_mask,
};
use super::segmenter::{DecodeCall, StageTimes, numeric_tensor};
use super::{ModelError, SamModel};
use crate::segment::crop::{CropRule, Rect, crop_for, mask_box, paste, reaches_inner_edge, slice};
use crate::segment::{SegmentError, Segmenter};
use softspin_trial::Frame;

/// A propagated mask with fewer low-resolution pixels than this is lost (re-prompted).
const MIN_MASK_PX: usize = 40;

/// The logit given to the mask grid outside the crop (no object there: the crop holds the
/// last mask's box and a margin).
const OUTSIDE_CROP_LOGIT: f32 = -20.0;

/// One trial's sizes: the whole frame's encoder input and mask grid, and the crop rule.
#[derive(Debug, Clone, PartialEq)]
struct Geometry {
    /// Encoder input of the whole frame (columns, rows).
    input: (usize, usize),
    /// Low-resolution mask grid of the whole frame (columns, rows).
    mask: (usize, usize),
    /// Fixed point count, when the decoder's P dimension is not dynamic.
    points: Option<usize>,
    /// Element types of `point_labels`, `has_mask_input` and `orig_im_size`.
    labels: TensorElementType,
    has_mask: Option<TensorElementType>,
    orig_im_size: Option<TensorElementType>,
    /// Which output gives the low-resolution logits.
    logits: LogitsSource,
    /// Crops that follow the object (graphs of any input size, `RoiMode::Follow`): the rule
    /// and the input pixels per mask cell.
    crop: Option<(CropRule, usize)>,
}

impl Geometry {
    fn new(
        model: &SamModel,
        shapes: &GraphShapes,
        (fw, fh): (usize, usize),
        mode: RoiMode,
    ) -> Result<Geometry, ModelError> {
        let shape_err = |problem: String| ModelError::Shape {
            path: model.encoder_path.clone(),
            tensor: model.manifest.encoder.image.clone(),
            problem,
        };
        let (input, mask, crop) = match (&model.manifest.region_of_interest, shapes.input) {
            (Some(roi), _) => {
                let m = roi.input_multiple;
                let side = |frame: usize| (frame as f64 * roi.frame_scale) as usize / m * m;
                let input = match (roi.input_size, mode) {
                    // The whole frame resized to the input the graphs were made for.
                    (Some([w, h]), RoiMode::Off) => (w, h),
                    _ => (side(fw), side(fh)),
                };
                if input.0 == 0 || input.1 == 0 {
                    return Err(shape_err(format!(
                        "a {fw}x{fh} image at frame_scale {} is smaller than one input cell of {m} pixels",
                        roi.frame_scale
                    )));
                }
                let s = roi.mask_stride;
                let crop = match mode {
                    RoiMode::Follow { .. } if roi.input_size.is_some() => {
                        return Err(shape_err(
                            "--roi follow is for graphs made for crops; these were made for one                              input size ([region_of_interest] input_size): use --roi fingertip                              or off"
                                .into(),
                        ));
                    }
                    RoiMode::Follow { margin_px } => {
                        let to_input = |px: u32| (f64::from(px) * roi.frame_scale).round() as usize;
                        Some((
                            CropRule {
                                margin: to_input(margin_px),
                                multiple: m,
                                min_side: to_input(MIN_CROP_SIDE_PX),
                            },
                            s,
                        ))
                    }
                    _ => None,
                };
                (input, (input.0 / s, input.1 / s), crop)
            }
            (None, Some(input)) => (input, shapes.mask.unwrap_or(input), None),
            (None, None) => {
                return Err(shape_err(
                    "has a dynamic size and the manifest has no [region_of_interest]".into(),
                ));
            }
        };
        Ok(Geometry {
            input,
            mask,
            points: shapes.points,
            labels: shapes.labels,
            has_mask: shapes.has_mask,
            orig_im_size: shapes.orig_im_size,
            logits: shapes.logits.clone(),
            crop,
        })
    }

    /// Input pixels per mask cell along x and y.
    fn mask_scale(&self) -> (f32, f32) {
        (
            self.input.0 as f32 / self.mask.0 as f32,
            self.input.1 as f32 / self.mask.1 as f32,
        )
    }
}

/// The smallest crop side, frame pixels.
const MIN_CROP_SIDE_PX: u32 = 64;

/// Encoder outputs of one frame, by decoder input name.
type Features = Vec<(String, Vec<i64>, Vec<f32>)>;

/// The per-trial propagating segmenter.
pub(super) struct ImageSegmenter {
    model: SamModel,
    /// The image segmented (columns, rows): the window's size, else the frame's.
    frame: (usize, usize),
    /// The part of the frame the facade cuts out (`RoiMode::Fingertip`), for the call log.
    window: Option<Rect>,
    geometry: Geometry,
    /// The manifest's normalisation of a 2x2 block, by its sum (the halving fast path).
    halving: Box<HalvingTable>,
    encoder: Session,
    decoder: Session,
    /// Last whole-frame logits with enough pixels, for re-prompting.
    last_good: Option<Vec<f32>>,
    /// The last frame's whole-frame logits (outside its crop: [`OUTSIDE_CROP_LOGIT`]).
    last_logits: Vec<f32>,
    /// Frames whose logits `last_logits` and `last_good` are.
    previous_frame: Option<u32>,
    last_good_frame: Option<u32>,
    last_call: DecodeCall,
    /// The last decoder call's logits at the segmented image's size, when the decoder gives
    /// them there (ibai's layout): the mask is taken from these.
    full_size: Option<Vec<f32>>,
    times: StageTimes,
    /// The mask's box (input pixels) in the last two frames, newest last: how fast the
    /// object moves widens the next crop.
    boxes: [Option<[usize; 4]>; 2],
}

impl ImageSegmenter {
    /// A segmenter of `frame`-sized images (the window's, when the facade cuts one out).
    pub(super) fn new(
        model: &SamModel,
        frame: (usize, usize),
        window: Option<Rect>,
        shapes: &GraphShapes,
        (encoder, decoder): (Session, Session),
    ) -> Result<ImageSegmenter, ModelError> {
        let mode = model.options.roi.resolve(&model.manifest);
        Ok(ImageSegmenter {
            model: model.clone(),
            frame,
            window,
            geometry: Geometry::new(model, shapes, frame, mode)?,
            halving: halving_table(&model.manifest.preprocess),
            encoder,
            decoder,
            last_good: None,
            last_logits: Vec::new(),
            previous_frame: None,
            last_good_frame: None,
            last_call: DecodeCall::default(),
            full_size: None,
            times: StageTimes::default(),
            boxes: [None, None],
        })
    }

    /// The whole-frame (or window's) encoder input size (columns, rows).
    pub fn input_size(&self) -> (usize, usize) {
        self.geometry.input
    }

    /// The chosen low-resolution logits of the last segmented frame, on the whole frame's
    /// grid (`mask_size()`, row-major; outside the frame's crop a large negative logit).
    pub fn last_logits(&self) -> &[f32] {
        &self.last_logits
    }

    /// The inputs of the decoder call that gave [`ImageSegmenter::last_logits`].
    pub fn last_call(&self) -> &DecodeCall {
        &self.last_call
    }

    /// Time spent per stage since the last call (or since the segmenter was made).
    pub fn take_stage_times(&mut self) -> StageTimes {
        std::mem::take(&mut self.times)
    }

    /// The whole frame's low-resolution mask size (columns, rows).
    pub fn mask_size(&self) -> (usize, usize) {
        self.geometry.mask
    }

    fn err(frame: u32, message: String) -> SegmentError {
        SegmentError { frame, message }
    }

    /// The encoder's input for `rect` of the whole-frame input: resized, normalised, CHW.
    pub fn preprocess(&self, frame: &Frame, rect: Rect) -> Vec<f32> {
        let (iw, ih) = self.geometry.input;
        let p = &self.model.manifest.preprocess;
        let (w, h) = self.frame;
        if (w, h) == (2 * iw, 2 * ih) && frame.rgb.len() == w * h * 3 {
            return halve_to_chw(&frame.rgb, (w, h), rect, &self.halving);
        }
        let rgb: Vec<f32> = frame.rgb.iter().map(|&v| f32::from(v)).collect();
        let resized = if (w, h) == (iw, ih) {
            rgb
        } else {
            resize_bilinear(&rgb, (w, h), 3, (iw, ih))
        };
        normalise_to_chw(&resized, iw, rect, p)
    }

    fn encode(&mut self, frame: &Frame, rect: Rect) -> Result<Features, SegmentError> {
        let started = Instant::now();
        let image = self.preprocess(frame, rect);
        self.times.preprocess_secs += started.elapsed().as_secs_f64();
        self.times.encoded_px += rect.w * rect.h;
        self.times.whole_frames += usize::from(rect.is_whole(self.geometry.input));
        let started = Instant::now();
        let shape = vec![1_i64, 3, rect.h as i64, rect.w as i64];
        let tensor = Tensor::from_array((shape, image))
            .map_err(|e| Self::err(frame.index, format!("encoder input: {e}")))?;
        let name = self.model.manifest.encoder.image.clone();
        let outputs = self
            .encoder
            .run(vec![(name, SessionInputValue::from(tensor))])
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

    /// Runs the decoder on `rect`'s features; returns the best candidate's logits on the
    /// crop's mask grid (`rect` shrunk by the mask stride).
    fn decode(
        &mut self,
        frame: &Frame,
        (features, rect): (&Features, Rect),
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
        let (mw, mh) = if rect.is_whole(g.input) {
            g.mask
        } else {
            let s = g.crop.map_or(1, |(_, s)| s);
            (rect.w / s, rect.h / s)
        };
        // Pad or trim to a fixed point count; a dynamic one gets at least one (padding) point.
        let mut pts: Vec<([f32; 2], f32)> = points.to_vec();
        let count = g.points.unwrap_or(pts.len().max(1));
        pts.resize(count, ([0.0, 0.0], -1.0));
        let coords: Vec<f32> = pts.iter().flat_map(|(p, _)| *p).collect();
        let labels: Vec<f32> = pts.iter().map(|(_, l)| *l).collect();
        self.last_call = DecodeCall {
            frame: frame.index,
            window: self.window,
            crop: rect,
            points: pts.iter().map(|(p, _)| *p).collect(),
            labels: labels.clone(),
            mask_input_from: mask_input.map(|(_, f)| f),
            memory: None,
        };
        let n_mask = mw * mh;
        // Views, not copies: the features and the previous logits are fed as they are.
        let zeros;
        let (mask, has): (&[f32], f32) = match mask_input {
            Some((m, _)) => (m, 1.0),
            None => {
                zeros = vec![0.0_f32; n_mask];
                (&zeros, 0.0)
            }
        };
        let mut inputs: Vec<(String, SessionInputValue<'_>)> = Vec::new();
        for (name, shape, data) in features {
            let t = TensorRef::from_array_view((shape.clone(), &data[..]))
                .map_err(|e| fail(name, e))?;
            inputs.push((name.clone(), t.into()));
        }
        let t = Tensor::from_array((vec![1_i64, count as i64, 2], coords))
            .map_err(|e| fail(&d.point_coords, e))?;
        inputs.push((d.point_coords.clone(), t.into()));
        let t = numeric_tensor(g.labels, vec![1_i64, count as i64], &labels)
            .map_err(|e| fail(&d.point_labels, e))?;
        inputs.push((d.point_labels.clone(), t));
        if let Some(name) = &d.mask_input {
            let t = TensorRef::from_array_view((vec![1_i64, 1, mh as i64, mw as i64], mask))
                .map_err(|e| fail(name, e))?;
            inputs.push((name.clone(), t.into()));
        }
        if let (Some(name), Some(ty)) = (&d.has_mask_input, g.has_mask) {
            let t = numeric_tensor(ty, vec![1_i64], &[has]).map_err(|e| fail(name, e))?;
            inputs.push((name.clone(), t));
        }
        if let (Some(name), Some(ty)) = (&d.orig_im_size, g.orig_im_size) {
            // The original image is what is segmented: the window, else the frame.
            let (w, h) = self.frame;
            let t = numeric_tensor(ty, vec![2_i64], &[h as f32, w as f32])
                .map_err(|e| fail(name, e))?;
            inputs.push((name.clone(), t));
        }
        let started = Instant::now();
        let outputs = self.decoder.run(inputs).map_err(|e| fail("run", e))?;
        let logits_name = match &g.logits {
            LogitsSource::LowRes(name) => name.clone(),
            _ => d.masks.clone(),
        };
        let masks = outputs
            .get(&logits_name)
            .ok_or_else(|| Self::err(frame.index, format!("decoder gave no `{logits_name}`")))?;
        let (shape, logits) = masks
            .try_extract_tensor::<f32>()
            .map_err(|e| fail(&logits_name, e))?;
        // Masks at the original size (the segmented image's) are resampled to the grid.
        let (sw, sh) = if g.logits == LogitsSource::FullSize {
            self.frame
        } else {
            (mw, mh)
        };
        if shape.len() != 4 || shape[2] as usize != sh || shape[3] as usize != sw {
            return Err(Self::err(
                frame.index,
                format!(
                    "decoder output `{logits_name}` has shape {:?}, expected [1, K, {sh}, {sw}]",
                    shape.to_vec(),
                ),
            ));
        }
        let k = shape[1].max(1) as usize;
        let best = match (&d.iou_predictions, k > 1) {
            (Some(name), true) => {
                let iou = outputs
                    .get(name)
                    .ok_or_else(|| Self::err(frame.index, format!("decoder gave no `{name}`")))?;
                let (_, scores) = iou.try_extract_tensor::<f32>().map_err(|e| fail(name, e))?;
                (0..k.min(scores.len()))
                    .max_by(|&a, &b| scores[a].total_cmp(&scores[b]))
                    .unwrap_or(0)
            }
            _ => 0,
        };
        if g.logits == LogitsSource::FullSize {
            let n = sw * sh;
            let full = &logits[best * n..(best + 1) * n];
            let chosen = resize_bilinear(full, (sw, sh), 1, (mw, mh));
            self.full_size = Some(full.to_vec());
            self.times.decoder_secs += started.elapsed().as_secs_f64();
            return Ok(chosen);
        }
        self.full_size = None;
        let chosen = logits[best * n_mask..(best + 1) * n_mask].to_vec();
        self.times.decoder_secs += started.elapsed().as_secs_f64();
        Ok(chosen)
    }

    /// Two foreground points inside a whole-frame mask (its pixels ordered by column then
    /// row, at a quarter and three quarters), in whole-frame encoder input pixels.
    fn points_inside(&self, logits: &[f32]) -> Vec<([f32; 2], f32)> {
        let (mw, _) = self.geometry.mask;
        let mut sorted: Vec<(usize, usize)> = logits
            .iter()
            .enumerate()
            .filter(|(_, v)| **v > 0.0)
            .map(|(i, _)| (i % mw, i / mw))
            .collect();
        sorted.sort_unstable();
        if sorted.is_empty() {
            return Vec::new();
        }
        let (sx, sy) = self.geometry.mask_scale();
        [sorted.len() / 4, 3 * sorted.len() / 4]
            .iter()
            .map(|&i| {
                let (x, y) = sorted[i];
                ([(x as f32 + 0.5) * sx, (y as f32 + 0.5) * sy], 1.0)
            })
            .collect()
    }

    /// The crop for the next frame: around the last mask when there is one to follow, its
    /// margin widened by the largest move of the box's edges between the last two frames (a
    /// spinning pen's tip moves tens of pixels a frame).
    fn next_crop(&self) -> Rect {
        let g = &self.geometry;
        let whole = Rect::whole(g.input);
        let (Some((rule, _)), [previous, Some(last)]) = (g.crop, self.boxes) else {
            return whole;
        };
        let moved = previous.map_or(0, |p| {
            (0..4).map(|i| p[i].abs_diff(last[i])).max().unwrap_or(0)
        });
        crop_for(last, g.input, &rule, moved)
    }

    /// The crop's logits on the whole frame's grid.
    fn to_whole_grid(&self, logits: Vec<f32>, rect: Rect) -> Vec<f32> {
        match self.geometry.crop {
            Some((_, stride)) if !rect.is_whole(self.geometry.input) => paste(
                &logits,
                rect.shrunk(stride),
                self.geometry.mask,
                OUTSIDE_CROP_LOGIT,
            ),
            _ => logits,
        }
    }

    fn finish(&mut self, frame: &Frame, logits: Vec<f32>, rect: Rect) -> Vec<bool> {
        if logits.iter().filter(|v| **v > 0.0).count() >= MIN_MASK_PX {
            self.last_good = Some(logits.clone());
            self.last_good_frame = Some(frame.index);
        }
        let started = Instant::now();
        let (iw, ih) = self.geometry.input;
        let (fw, fh) = self.frame;
        // The crop in frame pixels (input pixels scaled back, rounded outward).
        let region = [
            rect.x * fw / iw,
            ((rect.x + rect.w) * fw).div_ceil(iw),
            rect.y * fh / ih,
            ((rect.y + rect.h) * fh).div_ceil(ih),
        ];
        let mask = match self.full_size.take() {
            Some(full) if full.len() == fw * fh => full.iter().map(|v| *v > 0.0).collect(),
            _ => upsample_mask(&logits, self.geometry.mask, self.frame, region),
        };
        self.times.upsample_secs += started.elapsed().as_secs_f64();
        self.times.frames += 1;
        self.previous_frame = Some(frame.index);
        if let Some((_, stride)) = self.geometry.crop {
            self.boxes = [self.boxes[1], mask_box(&logits, self.geometry.mask, stride)];
        }
        self.last_logits = logits;
        mask
    }
}

impl Segmenter for ImageSegmenter {
    fn prompt(&mut self, frame: &Frame, points_px: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        let (iw, ih) = self.geometry.input;
        let sx = iw as f64 / self.frame.0 as f64;
        let sy = ih as f64 / self.frame.1 as f64;
        let points: Vec<([f32; 2], f32)> = points_px
            .iter()
            .map(|p| ([(p[0] * sx) as f32, (p[1] * sy) as f32], 1.0))
            .collect();
        let whole = Rect::whole(self.geometry.input);
        let features = self.encode(frame, whole)?;
        let logits = self.decode(frame, (&features, whole), &points, None)?;
        self.last_good = None;
        Ok(self.finish(frame, logits, whole))
    }

    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        let mut rect = self.next_crop();
        let mut features = self.encode(frame, rect)?;
        // The previous frame's logits are `last_logits` (empty before the first frame).
        let previous = std::mem::take(&mut self.last_logits);
        let from = self.previous_frame.unwrap_or(0);
        let cut;
        let mask_input: Option<&[f32]> = match self.geometry.crop {
            _ if previous.is_empty() => None,
            Some((_, stride)) if !rect.is_whole(self.geometry.input) => {
                cut = slice(&previous, self.geometry.mask.0, rect.shrunk(stride));
                Some(&cut)
            }
            _ => Some(&previous),
        };
        let logits = self.decode(frame, (&features, rect), &[], mask_input.map(|m| (m, from)))?;
        let cells = rect.shrunk(self.geometry.crop.map_or(1, |(_, s)| s));
        if !rect.is_whole(self.geometry.input)
            && reaches_inner_edge(&logits, cells, self.geometry.mask)
        {
            // The object goes on past the crop: this frame again, whole.
            rect = Rect::whole(self.geometry.input);
            features = self.encode(frame, rect)?;
            let logits = self.decode(
                frame,
                (&features, rect),
                &[],
                (!previous.is_empty()).then_some((&previous[..], from)),
            )?;
            return self.settle(frame, logits, rect, (&features, rect));
        }
        let logits = self.to_whole_grid(logits, rect);
        self.settle(frame, logits, rect, (&features, rect))
    }
}

impl ImageSegmenter {
    /// A propagated frame's whole-frame logits, re-prompted on the whole frame from the last
    /// good mask when lost.
    fn settle(
        &mut self,
        frame: &Frame,
        mut logits: Vec<f32>,
        mut rect: Rect,
        (features, encoded): (&Features, Rect),
    ) -> Result<Vec<bool>, SegmentError> {
        let lost = logits.iter().filter(|v| **v > 0.0).count() < MIN_MASK_PX;
        if lost && let Some(good) = self.last_good.clone() {
            // Re-prompted on the whole frame: the object may have left the crop.
            let whole = Rect::whole(self.geometry.input);
            let whole_features;
            let features = if encoded == whole {
                features
            } else {
                rect = whole;
                whole_features = self.encode(frame, whole)?;
                &whole_features
            };
            let points = self.points_inside(&good);
            let from = self.last_good_frame.unwrap_or(0);
            logits = self.decode(frame, (features, whole), &points, Some((&good, from)))?;
        }
        Ok(self.finish(frame, logits, rect))
    }
}
