//! SAM 2's video propagation through four graphs (`video4`: pagarcia/sam2-onnx-cpp's and
//! Aimol-l/SAM2Export's layout), the loop of SAM 2's video predictor
//! (`sam2_base.py`, `_prepare_memory_conditioned_features`):
//! - the prompted frame is decoded with the marker points on the image features with
//!   `no_mem_embed` added, and its memory is kept for the whole trial (the conditioning
//!   memory);
//! - each later frame's features attend to the conditioning memory and the memories of up to
//!   `num_maskmem - 1` (6) most recent frames, and to up to 16 object pointers (the prompted
//!   frame's, then the most recent frames', newest first); the fused features are decoded
//!   without points;
//! - every frame's mask is encoded into memory from the raw features and the decoder's
//!   logits upsampled to the memory encoder's size (the graph applies SAM 2's sigmoid, scale
//!   and bias itself).
//!
//! Memory order and temporal codes are SAM 2's: the conditioning memory first with code
//! `num_maskmem - 1`, then the recent ones oldest first, the frame `d` frames back with code
//! `d - 1`. Object pointers get zero positions (SAM 2.0's; 2.1 projects a sine code, which
//! these exports leave out).

use std::collections::VecDeque;
use std::time::Instant;

use ort::session::{Session, SessionInputValue};
use ort::value::{Tensor, TensorElementType, TensorRef};

use super::graph::GraphShapes;
use super::image::{normalise_to_chw, resize_bilinear, upsample_mask};
use super::segmenter::{DecodeCall, MemoryCall, StageTimes, numeric_tensor};
use super::{ModelError, SamModel};
use crate::segment::crop::Rect;
use crate::segment::manifest::VideoSpec;
use crate::segment::{SegmentError, Segmenter};
use softspin_trial::Frame;

/// SAM 2's cap on object pointers in memory attention (`max_obj_ptrs_in_encoder`).
pub const MAX_OBJECT_POINTERS: usize = 16;

/// One frame's memory: its mask memory, position encoding and object pointer.
#[derive(Debug, Clone)]
struct Memory {
    frame: u32,
    /// `maskmem_features`, `[1, C, h, w]`.
    features: Vec<f32>,
    features_shape: Vec<i64>,
    /// `maskmem_pos_enc`, `[h * w, 1, C]`.
    pos_enc: Vec<f32>,
    /// `obj_ptr`, `[1, D]`.
    obj_ptr: Vec<f32>,
}

/// The memory bank of one trial: the prompted frame's memory, the most recent frames'
/// memories (newest first, at most `num_maskmem - 1`) and their object pointers (newest
/// first, at most [`MAX_OBJECT_POINTERS`] - 1), and the temporal codes.
#[derive(Debug, Clone, Default)]
pub(super) struct MemoryBank {
    prompted: Option<Memory>,
    recent: VecDeque<Memory>,
    /// Object pointers of recent frames, newest first (kept longer than their memories).
    pointers: VecDeque<(u32, Vec<f32>)>,
    /// `temporal_code`, `[num_maskmem, 1, 1, C]`, from the memory encoder.
    temporal_code: Vec<f32>,
    num_maskmem: usize,
}

impl MemoryBank {
    fn add(&mut self, memory: Memory, prompted: bool) {
        if prompted {
            self.prompted = Some(memory);
            self.recent.clear();
            self.pointers.clear();
            return;
        }
        self.pointers
            .push_front((memory.frame, memory.obj_ptr.clone()));
        self.pointers.truncate(MAX_OBJECT_POINTERS - 1);
        self.recent.push_front(memory);
        self.recent.truncate(self.num_maskmem.saturating_sub(1));
    }

    /// The memories to attend to at `frame`, in SAM 2's order (the prompted frame's, then the
    /// recent ones oldest first), each with its temporal code index.
    fn selected(&self, frame: u32) -> Vec<(&Memory, usize)> {
        let mut out = Vec::new();
        if let Some(p) = &self.prompted {
            out.push((p, self.num_maskmem - 1));
        }
        for m in self.recent.iter().rev() {
            let back = frame.saturating_sub(m.frame) as usize;
            out.push((m, back.clamp(1, self.num_maskmem - 1) - 1));
        }
        out
    }

    /// The object pointers at `frame`, in SAM 2's order: the prompted frame's, then the
    /// recent ones newest first.
    fn pointers(&self) -> Vec<(u32, &[f32])> {
        let mut out: Vec<(u32, &[f32])> = Vec::new();
        if let Some(p) = &self.prompted {
            out.push((p.frame, &p.obj_ptr));
        }
        out.extend(self.pointers.iter().map(|(f, p)| (*f, &p[..])));
        out
    }
}

/// The per-trial video segmenter (`video4`).
pub(super) struct VideoSegmenter {
    model: SamModel,
    spec: VideoSpec,
    /// The image segmented (columns, rows): the window's size, else the frame's.
    frame: (usize, usize),
    /// The part of the frame the facade cuts out, for the call log.
    window: Option<Rect>,
    /// Encoder input (columns, rows).
    input: (usize, usize),
    /// `pred_mask`'s grid (columns, rows).
    mask: (usize, usize),
    /// The memory encoder's mask input (columns, rows).
    memory_mask: (usize, usize),
    labels: TensorElementType,
    sessions: [Session; 4],
    bank: MemoryBank,
    last_logits: Vec<f32>,
    last_call: DecodeCall,
    /// The `memory_1` fed at the last frame (empty on the prompted frame).
    last_fed: Vec<f32>,
    times: StageTimes,
}

/// A tensor of the encoder's outputs, by name.
type Named = Vec<(String, Vec<i64>, Vec<f32>)>;

fn find<'a>(named: &'a Named, name: &str) -> Option<&'a (String, Vec<i64>, Vec<f32>)> {
    named.iter().find(|(n, _, _)| n == name)
}

impl VideoSegmenter {
    /// A segmenter of `frame`-sized images (the window's, when the facade cuts one out).
    pub(super) fn new(
        model: &SamModel,
        frame: (usize, usize),
        window: Option<Rect>,
        shapes: &GraphShapes,
        sessions: [Session; 4],
    ) -> Result<VideoSegmenter, ModelError> {
        let spec = model
            .manifest
            .video
            .clone()
            .ok_or_else(|| ModelError::File {
                path: model.encoder_path.clone(),
                message: "layout video4 without its memory graphs".into(),
            })?;
        let shape_err = |path: &std::path::Path, tensor: &str, problem: String| ModelError::Shape {
            path: path.into(),
            tensor: tensor.into(),
            problem,
        };
        let (Some(input), Some(mask)) = (shapes.input, shapes.mask) else {
            return Err(shape_err(
                &model.decoder_path,
                &model.manifest.decoder.masks,
                "video4 graphs need a fixed input and mask size".into(),
            ));
        };
        let memory_path = model
            .memory_graphs
            .as_ref()
            .map(|g| g[1].0.clone())
            .unwrap_or_default();
        let mask_input = &spec.memory_inputs[0];
        let memory_mask = match super::graph::shape_of(sessions[3].inputs(), mask_input) {
            Some((_, s)) if s.len() == 4 && s[2] > 0 && s[3] > 0 => (s[3] as usize, s[2] as usize),
            other => {
                return Err(shape_err(
                    &memory_path,
                    mask_input,
                    format!("has shape {other:?}, expected [1, 1, H, W] with a fixed H and W"),
                ));
            }
        };
        Ok(VideoSegmenter {
            model: model.clone(),
            spec,
            frame,
            window,
            input,
            mask,
            memory_mask,
            labels: shapes.labels,
            sessions,
            bank: MemoryBank::default(),
            last_logits: Vec::new(),
            last_call: DecodeCall::default(),
            last_fed: Vec::new(),
            times: StageTimes::default(),
        })
    }

    /// The encoder input size (columns, rows).
    pub fn input_size(&self) -> (usize, usize) {
        self.input
    }

    /// The last frame's `pred_mask` logits (`mask_size()`, row-major).
    pub fn last_logits(&self) -> &[f32] {
        &self.last_logits
    }

    /// The inputs of the last decoder call, with the memory fed before it.
    pub fn last_call(&self) -> &DecodeCall {
        &self.last_call
    }

    /// The last frame's new mask memory, and the `memory_1` fed at it (empty on the
    /// prompted frame).
    pub fn last_memory(&self) -> (&[f32], &[f32]) {
        // The newest memory in the bank is the one the last frame made.
        let made = self
            .bank
            .recent
            .front()
            .or(self.bank.prompted.as_ref())
            .map_or(&[][..], |m| &m.features[..]);
        (made, &self.last_fed)
    }

    /// Time spent per stage since the last call.
    pub fn take_stage_times(&mut self) -> StageTimes {
        std::mem::take(&mut self.times)
    }

    /// `pred_mask`'s grid (columns, rows).
    pub fn mask_size(&self) -> (usize, usize) {
        self.mask
    }

    fn err(frame: u32, message: String) -> SegmentError {
        SegmentError { frame, message }
    }

    fn encode(&mut self, frame: &Frame) -> Result<Named, SegmentError> {
        let started = Instant::now();
        let rgb: Vec<f32> = frame.rgb.iter().map(|&v| f32::from(v)).collect();
        let resized = if self.frame == self.input {
            rgb
        } else {
            resize_bilinear(&rgb, self.frame, 3, self.input)
        };
        let image = normalise_to_chw(
            &resized,
            self.input.0,
            Rect::whole(self.input),
            &self.model.manifest.preprocess,
        );
        self.times.preprocess_secs += started.elapsed().as_secs_f64();
        self.times.encoded_px += self.input.0 * self.input.1;
        self.times.whole_frames += 1;
        let started = Instant::now();
        let shape = vec![1_i64, 3, self.input.1 as i64, self.input.0 as i64];
        let tensor = Tensor::from_array((shape, image))
            .map_err(|e| Self::err(frame.index, format!("encoder input: {e}")))?;
        let name = self.model.manifest.encoder.image.clone();
        let path = self.model.encoder_path.display().to_string();
        let outputs = self.sessions[0]
            .run(vec![(name, SessionInputValue::from(tensor))])
            .map_err(|e| Self::err(frame.index, format!("encoder {path}: {e}")))?;
        let mut wanted: Vec<String> = self
            .model
            .manifest
            .features
            .iter()
            .map(|f| f.encoder_output.clone())
            .collect();
        wanted.extend([
            self.spec.raw_feat.clone(),
            self.spec.vision_feat.clone(),
            self.spec.vision_pos_embed.clone(),
        ]);
        let mut named = Named::new();
        for name in wanted {
            let value = outputs
                .get(&name)
                .ok_or_else(|| Self::err(frame.index, format!("encoder gave no `{name}`")))?;
            let (shape, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| Self::err(frame.index, format!("encoder output `{name}`: {e}")))?;
            named.push((name, shape.to_vec(), data.to_vec()));
        }
        self.times.encoder_secs += started.elapsed().as_secs_f64();
        Ok(named)
    }

    /// Memory attention over the bank: the fused features and what was fed.
    fn attend(
        &mut self,
        frame: u32,
        enc: &Named,
    ) -> Result<(Vec<i64>, Vec<f32>, MemoryCall), SegmentError> {
        let started = Instant::now();
        let selected = self.bank.selected(frame);
        let pointers = self.bank.pointers();
        let fail = |what: &str, e: ort::Error| {
            Self::err(
                frame,
                format!(
                    "memory attention {} ({what}): {e}",
                    self.model
                        .memory_graphs
                        .as_ref()
                        .map(|g| g[0].0.display().to_string())
                        .unwrap_or_default()
                ),
            )
        };
        let Some((first, _)) = selected.first() else {
            return Err(Self::err(frame, "no memory to attend to".into()));
        };
        let mut memory_1_shape = first.features_shape.clone();
        memory_1_shape[0] = selected.len() as i64;
        let memory_1: Vec<f32> = selected
            .iter()
            .flat_map(|(m, _)| m.features.iter().copied())
            .collect();
        let c = self.bank.temporal_code.len() / self.bank.num_maskmem.max(1);
        let rows_per_frame = first.pos_enc.len() / c.max(1);
        let ptr_dim = first.obj_ptr.len();
        let tokens_per_pointer = ptr_dim / c.max(1);
        let mut pos = Vec::with_capacity(
            (selected.len() * rows_per_frame + pointers.len() * tokens_per_pointer) * c,
        );
        for (m, code) in &selected {
            let tc = &self.bank.temporal_code[code * c..(code + 1) * c];
            for row in m.pos_enc.chunks_exact(c) {
                pos.extend(row.iter().zip(tc).map(|(a, b)| a + b));
            }
        }
        // Object pointers get zero positions (SAM 2.0).
        pos.resize(pos.len() + pointers.len() * tokens_per_pointer * c, 0.0);
        let memory_0: Vec<f32> = pointers
            .iter()
            .flat_map(|(_, p)| p.iter().copied())
            .collect();
        let call = MemoryCall {
            frames: selected.iter().map(|(m, _)| m.frame).collect(),
            temporal_codes: selected.iter().map(|(_, code)| *code).collect(),
            pointers: pointers.iter().map(|(f, _)| *f).collect(),
        };
        let [feat_name, pos_name, m0_name, m1_name, mpos_name] = self.spec.attention_inputs.clone();
        let vision = find(enc, &self.spec.vision_feat)
            .ok_or_else(|| Self::err(frame, "no vision features".into()))?;
        let vision_pos = find(enc, &self.spec.vision_pos_embed)
            .ok_or_else(|| Self::err(frame, "no vision position encoding".into()))?;
        let pos_rows = (pos.len() / c.max(1)) as i64;
        let inputs: Vec<(String, SessionInputValue<'_>)> = vec![
            (
                feat_name.clone(),
                TensorRef::from_array_view((vision.1.clone(), &vision.2[..]))
                    .map_err(|e| fail(&feat_name, e))?
                    .into(),
            ),
            (
                pos_name.clone(),
                TensorRef::from_array_view((vision_pos.1.clone(), &vision_pos.2[..]))
                    .map_err(|e| fail(&pos_name, e))?
                    .into(),
            ),
            (
                m0_name.clone(),
                Tensor::from_array((vec![pointers.len() as i64, ptr_dim as i64], memory_0))
                    .map_err(|e| fail(&m0_name, e))?
                    .into(),
            ),
            (
                m1_name.clone(),
                TensorRef::from_array_view((memory_1_shape, &memory_1[..]))
                    .map_err(|e| fail(&m1_name, e))?
                    .into(),
            ),
            (
                mpos_name.clone(),
                Tensor::from_array((vec![pos_rows, 1, c as i64], pos))
                    .map_err(|e| fail(&mpos_name, e))?
                    .into(),
            ),
        ];
        let outputs = self.sessions[2].run(inputs).map_err(|e| fail("run", e))?;
        let name = &self.spec.fused_feat;
        let value = outputs
            .get(name)
            .ok_or_else(|| Self::err(frame, format!("memory attention gave no `{name}`")))?;
        let (shape, data) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| fail(name, e))?;
        let fused = (shape.to_vec(), data.to_vec());
        self.last_fed = memory_1;
        self.times.memory_secs += started.elapsed().as_secs_f64();
        Ok((fused.0, fused.1, call))
    }

    /// The decoder on `embed` with `points` (none: one padding point, as SAM 2 decodes a
    /// frame without prompts): the logits, the object pointer.
    fn decode(
        &mut self,
        frame: u32,
        enc: &Named,
        (embed_shape, embed): (&[i64], &[f32]),
        points: &[([f32; 2], f32)],
    ) -> Result<(Vec<f32>, Vec<f32>), SegmentError> {
        let started = Instant::now();
        let d = self.model.manifest.decoder.clone();
        let path = self.model.decoder_path.display().to_string();
        let fail =
            |what: &str, e: ort::Error| Self::err(frame, format!("decoder {path} ({what}): {e}"));
        let mut pts = points.to_vec();
        if pts.is_empty() {
            pts.push(([0.0, 0.0], -1.0));
        }
        let coords: Vec<f32> = pts.iter().flat_map(|(p, _)| *p).collect();
        let labels: Vec<f32> = pts.iter().map(|(_, l)| *l).collect();
        let n = pts.len() as i64;
        let mut inputs: Vec<(String, SessionInputValue<'_>)> = Vec::new();
        for f in &self.model.manifest.features {
            let (_, shape, data) = find(enc, &f.encoder_output)
                .ok_or_else(|| Self::err(frame, format!("no `{}`", f.encoder_output)))?;
            let t = TensorRef::from_array_view((shape.clone(), &data[..]))
                .map_err(|e| fail(&f.decoder_input, e))?;
            inputs.push((f.decoder_input.clone(), t.into()));
        }
        let t = TensorRef::from_array_view((embed_shape.to_vec(), embed))
            .map_err(|e| fail(&self.spec.decoder_image_embed, e))?;
        inputs.push((self.spec.decoder_image_embed.clone(), t.into()));
        let t = Tensor::from_array((vec![1_i64, n, 2], coords.clone()))
            .map_err(|e| fail(&d.point_coords, e))?;
        inputs.push((d.point_coords.clone(), t.into()));
        let t = numeric_tensor(self.labels, vec![1_i64, n], &labels)
            .map_err(|e| fail(&d.point_labels, e))?;
        inputs.push((d.point_labels.clone(), t));
        let outputs = self.sessions[1].run(inputs).map_err(|e| fail("run", e))?;
        let get = |name: &str| -> Result<Vec<f32>, SegmentError> {
            let value = outputs
                .get(name)
                .ok_or_else(|| Self::err(frame, format!("decoder gave no `{name}`")))?;
            let (_, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| fail(name, e))?;
            Ok(data.to_vec())
        };
        let logits = get(&d.masks)?;
        let obj_ptr = get(&self.spec.obj_ptr)?;
        let n_mask = self.mask.0 * self.mask.1;
        if logits.len() < n_mask {
            return Err(Self::err(
                frame,
                format!(
                    "decoder output `{}` has {} values, expected [1, 1, {}, {}]",
                    d.masks,
                    logits.len(),
                    self.mask.1,
                    self.mask.0
                ),
            ));
        }
        self.last_call.points = pts.iter().map(|(p, _)| *p).collect();
        self.last_call.labels = labels;
        self.times.decoder_secs += started.elapsed().as_secs_f64();
        Ok((logits[..n_mask].to_vec(), obj_ptr))
    }

    /// Encodes the frame's mask into memory and adds it to the bank.
    fn remember(
        &mut self,
        frame: u32,
        enc: &Named,
        logits: &[f32],
        obj_ptr: Vec<f32>,
        prompted: bool,
    ) -> Result<(), SegmentError> {
        let started = Instant::now();
        let path = self
            .model
            .memory_graphs
            .as_ref()
            .map(|g| g[1].0.display().to_string())
            .unwrap_or_default();
        let fail = |what: &str, e: ort::Error| {
            Self::err(frame, format!("memory encoder {path} ({what}): {e}"))
        };
        // SAM 2 encodes the high-resolution logits (the graph applies sigmoid, scale, bias).
        let high_res = resize_bilinear(logits, self.mask, 1, self.memory_mask);
        let raw = find(enc, &self.spec.raw_feat)
            .ok_or_else(|| Self::err(frame, format!("no `{}`", self.spec.raw_feat)))?;
        let [mask_name, pix_name] = self.spec.memory_inputs.clone();
        let (mw, mh) = self.memory_mask;
        let inputs: Vec<(String, SessionInputValue<'_>)> = vec![
            (
                mask_name.clone(),
                Tensor::from_array((vec![1_i64, 1, mh as i64, mw as i64], high_res))
                    .map_err(|e| fail(&mask_name, e))?
                    .into(),
            ),
            (
                pix_name.clone(),
                TensorRef::from_array_view((raw.1.clone(), &raw.2[..]))
                    .map_err(|e| fail(&pix_name, e))?
                    .into(),
            ),
        ];
        let outputs = self.sessions[3].run(inputs).map_err(|e| fail("run", e))?;
        let mut got = Vec::new();
        for name in &self.spec.memory_outputs {
            let value = outputs
                .get(name)
                .ok_or_else(|| Self::err(frame, format!("memory encoder gave no `{name}`")))?;
            let (shape, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| fail(name, e))?;
            got.push((shape.to_vec(), data.to_vec()));
        }
        let [(features_shape, features), (_, pos_enc), (code_shape, code)] =
            <[_; 3]>::try_from(got).map_err(|_| Self::err(frame, "memory outputs".into()))?;
        if self.bank.temporal_code.is_empty() {
            let num_maskmem = code_shape.first().copied().unwrap_or(0).max(1) as usize;
            self.bank.num_maskmem = num_maskmem;
            self.bank.temporal_code = code;
        }
        self.bank.add(
            Memory {
                frame,
                features,
                features_shape,
                pos_enc,
                obj_ptr,
            },
            prompted,
        );
        self.times.memory_secs += started.elapsed().as_secs_f64();
        Ok(())
    }

    fn finish(&mut self, logits: Vec<f32>) -> Vec<bool> {
        let started = Instant::now();
        let (fw, fh) = self.frame;
        let mask = upsample_mask(&logits, self.mask, self.frame, [0, fw, 0, fh]);
        self.times.upsample_secs += started.elapsed().as_secs_f64();
        self.times.frames += 1;
        self.last_logits = logits;
        mask
    }

    fn prompt_image(
        &mut self,
        frame: &Frame,
        points_px: &[[f64; 2]],
    ) -> Result<Vec<bool>, SegmentError> {
        let sx = self.input.0 as f64 / self.frame.0 as f64;
        let sy = self.input.1 as f64 / self.frame.1 as f64;
        let points: Vec<([f32; 2], f32)> = points_px
            .iter()
            .map(|p| ([(p[0] * sx) as f32, (p[1] * sy) as f32], 1.0))
            .collect();
        let enc = self.encode(frame)?;
        self.begin_call(frame.index, None);
        let vision = find(&enc, &self.spec.vision_feat)
            .cloned()
            .ok_or_else(|| Self::err(frame.index, "no vision features".into()))?;
        let (logits, obj_ptr) = self.decode(frame.index, &enc, (&vision.1, &vision.2), &points)?;
        self.last_fed = Vec::new();
        self.remember(frame.index, &enc, &logits, obj_ptr, true)?;
        Ok(self.finish(logits))
    }

    fn propagate_image(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        let enc = self.encode(frame)?;
        let (shape, fused, call) = self.attend(frame.index, &enc)?;
        self.begin_call(frame.index, Some(call));
        let (logits, obj_ptr) = self.decode(frame.index, &enc, (&shape, &fused), &[])?;
        self.remember(frame.index, &enc, &logits, obj_ptr, false)?;
        Ok(self.finish(logits))
    }

    fn begin_call(&mut self, frame: u32, memory: Option<MemoryCall>) {
        self.last_call = DecodeCall {
            frame,
            window: self.window,
            crop: Rect::whole(self.input),
            points: Vec::new(),
            labels: Vec::new(),
            mask_input_from: None,
            memory,
        };
    }
}

impl Segmenter for VideoSegmenter {
    fn prompt(&mut self, frame: &Frame, points_px: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        self.prompt_image(frame, points_px)
    }

    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        if self.bank.prompted.is_none() {
            return Err(Self::err(
                frame.index,
                "video4: a frame propagated before any was prompted".into(),
            ));
        }
        self.propagate_image(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn memory(frame: u32) -> Memory {
        Memory {
            frame,
            features: vec![frame as f32],
            features_shape: vec![1, 1, 1, 1],
            pos_enc: vec![0.0],
            obj_ptr: vec![frame as f32],
        }
    }

    #[test]
    fn the_bank_keeps_the_prompted_frame_and_the_six_most_recent() {
        let mut bank = MemoryBank {
            num_maskmem: 7,
            ..Default::default()
        };
        bank.add(memory(0), true);
        for f in 1..=20 {
            let selected: Vec<(u32, usize)> = bank
                .selected(f)
                .iter()
                .map(|(m, c)| (m.frame, *c))
                .collect();
            let recent = (f as usize - 1).min(6);
            assert_eq!(selected.len(), 1 + recent, "frame {f}");
            assert_eq!(selected[0], (0, 6));
            // Oldest first; the frame d back gets code d - 1.
            for (i, (frame, code)) in selected[1..].iter().enumerate() {
                let back = recent - i;
                assert_eq!(*frame, f - back as u32);
                assert_eq!(*code, back - 1);
            }
            let pointers: Vec<u32> = bank.pointers().iter().map(|(f, _)| *f).collect();
            assert_eq!(pointers[0], 0);
            assert_eq!(pointers.len(), 1 + (f as usize - 1).min(15));
            assert!(pointers[1..].windows(2).all(|w| w[0] == w[1] + 1));
            bank.add(memory(f), false);
        }
    }
}
