//! The segmenter a model gives for one trial, whichever its layout: mask feedback through
//! two graphs (`propagate`), or SAM 2's memory bank through four (`video`); and what both
//! report (the decoder calls, the time per stage).

use ort::session::SessionInputValue;
use ort::value::{Tensor, TensorElementType};

use super::propagate::ImageSegmenter;
use super::video::VideoSegmenter;
use crate::segment::crop::Rect;
use crate::segment::{SegmentError, Segmenter};
use softspin_trial::Frame;

/// The inputs of a decoder call (besides the frame's encoder features), so another runtime
/// can repeat it: `tests/python/check_logits.py` does.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct DecodeCall {
    /// Frame index.
    pub frame: u32,
    /// The part of the frame that is segmented (`RoiMode::Fingertip`), frame pixels; none:
    /// the whole frame.
    pub window: Option<Rect>,
    /// The encoded part of the segmented image's encoder input, input pixels (all of it
    /// unless the crop follows the object).
    pub crop: Rect,
    /// Prompt points, pixels of the crop's encoder input, as fed (padding included).
    pub points: Vec<[f32; 2]>,
    /// Their labels.
    pub labels: Vec<f32>,
    /// The frame whose whole-frame logits, cut to the crop, were fed as `mask_input` (none:
    /// `has_mask_input = 0`).
    pub mask_input_from: Option<u32>,
    /// `video4`: the memory fed to memory attention (none on the prompted frame).
    pub memory: Option<MemoryCall>,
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
    /// `video4`: memory attention and the memory encoder.
    pub memory_secs: f64,
    /// Upsampling the logits to the frame and thresholding.
    pub upsample_secs: f64,
    /// Encoded input pixels, summed over frames (the crop's share of the work).
    pub encoded_px: usize,
    /// Frames encoded whole.
    pub whole_frames: usize,
}

impl std::ops::AddAssign for StageTimes {
    fn add_assign(&mut self, o: StageTimes) {
        self.frames += o.frames;
        self.preprocess_secs += o.preprocess_secs;
        self.encoder_secs += o.encoder_secs;
        self.decoder_secs += o.decoder_secs;
        self.memory_secs += o.memory_secs;
        self.upsample_secs += o.upsample_secs;
        self.encoded_px += o.encoded_px;
        self.whole_frames += o.whole_frames;
    }
}

/// The memory fed to memory attention at a frame (`video4`): which frames' memories, in the
/// order fed.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct MemoryCall {
    /// The frames whose mask memories were fed as `memory_1`: the prompted frame first, then
    /// the most recent, newest first.
    pub frames: Vec<u32>,
    /// Their temporal code indices (SAM 2's `num_maskmem - t_pos - 1`).
    pub temporal_codes: Vec<usize>,
    /// The frames whose object pointers were fed as `memory_0`, in the order fed.
    pub pointers: Vec<u32>,
}

/// A `[N..]` tensor of `ty` (float32, int32 or int64) from float values: labels, flags and
/// sizes, whose element type varies between exports.
pub(super) fn numeric_tensor(
    ty: TensorElementType,
    shape: Vec<i64>,
    values: &[f32],
) -> Result<SessionInputValue<'static>, ort::Error> {
    Ok(match ty {
        TensorElementType::Int32 => {
            Tensor::from_array((shape, values.iter().map(|v| *v as i32).collect::<Vec<_>>()))?
                .into()
        }
        TensorElementType::Int64 => {
            Tensor::from_array((shape, values.iter().map(|v| *v as i64).collect::<Vec<_>>()))?
                .into()
        }
        _ => Tensor::from_array((shape, values.to_vec()))?.into(),
    })
}

/// The window's pixels of a frame (colour only: the segmenter reads no depth).
fn cut_window(frame: &Frame, (fw, _): (usize, usize), w: Rect) -> Frame {
    let mut rgb = Vec::with_capacity(w.w * w.h * 3);
    if frame.rgb.len() >= fw * (w.y + w.h) * 3 {
        for y in w.y..w.y + w.h {
            rgb.extend_from_slice(&frame.rgb[(y * fw + w.x) * 3..(y * fw + w.x + w.w) * 3]);
        }
    }
    Frame {
        index: frame.index,
        time_ns: frame.time_ns,
        rgb,
        depth_mm: Vec::new(),
    }
}

/// A window's mask in the whole frame (false outside the window).
fn paste_window(mask: &[bool], (fw, fh): (usize, usize), w: Rect) -> Vec<bool> {
    let mut out = vec![false; fw * fh];
    for (y, line) in mask.chunks_exact(w.w.max(1)).take(w.h).enumerate() {
        let row = (w.y + y) * fw + w.x;
        out[row..row + w.w].copy_from_slice(line);
    }
    out
}

/// One trial's segmenter (made by [`super::SamModel::segmenter`]): the layout's loop on the
/// segmented image, the fixed window (when there is one) cut out of each frame and its mask
/// pasted back here, for both loops.
pub struct SamSegmenter {
    inner: Inner,
    /// The fixed part of every frame that is segmented (`RoiMode::Fingertip`), frame pixels;
    /// the mask is false outside it.
    window: Option<Rect>,
    /// The whole frame's size (columns, rows).
    full: (usize, usize),
}

/// Which loop the layout runs.
pub(super) enum Inner {
    /// Two graphs, the previous logits fed back (samexporter, onnxruntime, ibai).
    Image(Box<ImageSegmenter>),
    /// Four graphs, SAM 2's memory bank (video4).
    Video(Box<VideoSegmenter>),
}

impl SamSegmenter {
    /// The segmenter of `full`-sized frames running `inner` on `window` (or the whole frame).
    pub(super) fn new(inner: Inner, window: Option<Rect>, full: (usize, usize)) -> SamSegmenter {
        SamSegmenter {
            inner,
            window,
            full,
        }
    }

    /// The encoder input size (columns, rows) of the whole segmented image.
    pub fn input_size(&self) -> (usize, usize) {
        match &self.inner {
            Inner::Image(s) => s.input_size(),
            Inner::Video(s) => s.input_size(),
        }
    }

    /// The fixed window segmented in every frame (`RoiMode::Fingertip`), frame pixels.
    pub fn window(&self) -> Option<Rect> {
        self.window
    }

    /// The chosen low-resolution logits of the last segmented frame, on the segmented
    /// image's grid ([`SamSegmenter::mask_size`], row-major).
    pub fn last_logits(&self) -> &[f32] {
        match &self.inner {
            Inner::Image(s) => s.last_logits(),
            Inner::Video(s) => s.last_logits(),
        }
    }

    /// The inputs of the decoder call that gave [`SamSegmenter::last_logits`].
    pub fn last_call(&self) -> &DecodeCall {
        match &self.inner {
            Inner::Image(s) => s.last_call(),
            Inner::Video(s) => s.last_call(),
        }
    }

    /// Time spent per stage since the last call (or since the segmenter was made).
    pub fn take_stage_times(&mut self) -> StageTimes {
        match &mut self.inner {
            Inner::Image(s) => s.take_stage_times(),
            Inner::Video(s) => s.take_stage_times(),
        }
    }

    /// The low-resolution mask size (columns, rows) of the segmented image.
    pub fn mask_size(&self) -> (usize, usize) {
        match &self.inner {
            Inner::Image(s) => s.mask_size(),
            Inner::Video(s) => s.mask_size(),
        }
    }

    /// `video4`: the mask memory the memory encoder made at the last frame (`[64, 64 * 64]`
    /// for SAM 2), and the `memory_1` fed to memory attention there (one row per memory).
    pub fn last_memory(&self) -> Option<(&[f32], &[f32])> {
        match &self.inner {
            Inner::Image(_) => None,
            Inner::Video(s) => Some(s.last_memory()),
        }
    }
}

impl SamSegmenter {
    fn inner(&mut self) -> &mut dyn Segmenter {
        match &mut self.inner {
            Inner::Image(s) => s.as_mut(),
            Inner::Video(s) => s.as_mut(),
        }
    }
}

impl Segmenter for SamSegmenter {
    fn prompt(&mut self, frame: &Frame, points_px: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        let Some(w) = self.window else {
            return self.inner().prompt(frame, points_px);
        };
        let inside = cut_window(frame, self.full, w);
        let points: Vec<[f64; 2]> = points_px
            .iter()
            .map(|p| [p[0] - w.x as f64, p[1] - w.y as f64])
            .collect();
        let mask = self.inner().prompt(&inside, &points)?;
        Ok(paste_window(&mask, self.full, w))
    }

    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        let Some(w) = self.window else {
            return self.inner().propagate(frame);
        };
        let inside = cut_window(frame, self.full, w);
        let mask = self.inner().propagate(&inside)?;
        Ok(paste_window(&mask, self.full, w))
    }
}
