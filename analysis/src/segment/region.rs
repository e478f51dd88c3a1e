//! A classical segmenter: region growing over pixels that look like the object (its colour,
//! learnt on the first frame between the two markers, or a marker colour) at the object's
//! depth, seeded by the prompts on the first frame and by the previous mask afterwards, with
//! recovery from the largest such region when the object is lost. It needs no model, so the
//! whole pipeline runs and is tested without one; the ONNX segmenter replaces it as the
//! default in its issue.

use std::collections::VecDeque;

use crate::segment::{SegmentError, Segmenter};
use softspin_trial::Frame;

/// Half-width of the depth band around the object, millimetres.
const DEPTH_BAND_MM: i32 = 45;
/// Largest chromaticity distance from the object's colour that still counts as the object.
const CHROMA_TOLERANCE: f64 = 0.07;
/// Fewer carried-over seed pixels than this means the object was lost.
const MIN_SEEDS: usize = 40;

/// Region-growing segmenter (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct RegionSegmenter {
    width: usize,
    height: usize,
    object_chroma: [f64; 3],
    depth_mm: i32,
    previous: Vec<bool>,
}

fn chromaticity(p: &[u8]) -> [f64; 3] {
    let s = f64::from(p[0]) + f64::from(p[1]) + f64::from(p[2]) + 1.0;
    [
        f64::from(p[0]) / s,
        f64::from(p[1]) / s,
        f64::from(p[2]) / s,
    ]
}

fn is_marker(p: &[u8]) -> bool {
    let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
    (r > 120 && r > 2 * g && r > 2 * b) || (g > 110 && g > 2 * r && g > 2 * b)
}

impl RegionSegmenter {
    /// A segmenter for `width x height` frames.
    pub fn new(width: u32, height: u32) -> Self {
        RegionSegmenter {
            width: width as usize,
            height: height as usize,
            ..Default::default()
        }
    }

    fn looks_like_object(&self, frame: &Frame, i: usize) -> bool {
        let p = &frame.rgb[3 * i..3 * i + 3];
        let d = i32::from(frame.depth_mm[i]);
        // Holes in the depth image do not break the object apart.
        let depth_ok = d == 0 || (d - self.depth_mm).abs() <= DEPTH_BAND_MM;
        if !depth_ok {
            return false;
        }
        if is_marker(p) {
            return true;
        }
        if u32::from(p[0]) + u32::from(p[1]) + u32::from(p[2]) < 40 {
            return false;
        }
        let c = chromaticity(p);
        let dist = ((c[0] - self.object_chroma[0]).powi(2)
            + (c[1] - self.object_chroma[1]).powi(2)
            + (c[2] - self.object_chroma[2]).powi(2))
        .sqrt();
        dist < CHROMA_TOLERANCE && d != 0 || (d == 0 && dist < CHROMA_TOLERANCE * 0.7)
    }

    fn grow(&self, frame: &Frame, seeds: &[usize]) -> Vec<bool> {
        let (w, h) = (self.width, self.height);
        let mut mask = vec![false; w * h];
        let mut queue: VecDeque<usize> = VecDeque::new();
        for &s in seeds {
            if s < w * h && !mask[s] && self.looks_like_object(frame, s) {
                mask[s] = true;
                queue.push_back(s);
            }
        }
        while let Some(i) = queue.pop_front() {
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if !mask[j] && self.looks_like_object(frame, j) {
                    mask[j] = true;
                    queue.push_back(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        mask
    }

    /// The largest connected object-like region (recovery when the object is lost).
    fn largest_region(&self, frame: &Frame) -> Vec<bool> {
        let n = self.width * self.height;
        let mut seen = vec![false; n];
        let mut best: Vec<bool> = vec![false; n];
        let mut best_size = 0;
        for i in 0..n {
            if seen[i] || frame.depth_mm[i] == 0 || !self.looks_like_object(frame, i) {
                continue;
            }
            let region = self.grow(frame, &[i]);
            let size = region.iter().filter(|m| **m).count();
            for (s, r) in seen.iter_mut().zip(&region) {
                *s |= *r;
            }
            if size > best_size {
                best_size = size;
                best = region;
            }
        }
        best
    }

    fn pixel(&self, p: [f64; 2]) -> Option<usize> {
        let (x, y) = (p[0].floor(), p[1].floor());
        (x >= 0.0 && y >= 0.0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| y as usize * self.width + x as usize)
    }
}

impl Segmenter for RegionSegmenter {
    fn prompt(&mut self, frame: &Frame, points_px: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        let fail = |message: &str| SegmentError {
            frame: frame.index,
            message: message.into(),
        };
        if points_px.len() < 2 {
            return Err(fail(
                "the region segmenter needs the two marker centres as prompts",
            ));
        }
        let (a, b) = (points_px[0], points_px[1]);
        // Depth and colour of the body, sampled on the segment between the markers.
        let mut depths = Vec::new();
        let mut chroma = [0.0; 3];
        let mut n = 0.0;
        let mut seeds = Vec::new();
        for k in 10..=90 {
            let t = f64::from(k) / 100.0;
            let Some(i) = self.pixel([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]) else {
                continue;
            };
            let p = &frame.rgb[3 * i..3 * i + 3];
            let c = chromaticity(p);
            let grey = (c[0] - c[1]).abs() < 0.04 && (c[1] - c[2]).abs() < 0.04;
            if frame.depth_mm[i] == 0 || is_marker(p) || grey {
                continue;
            }
            depths.push(i32::from(frame.depth_mm[i]));
            for (s, v) in chroma.iter_mut().zip(c) {
                *s += v;
            }
            n += 1.0;
            seeds.push(i);
        }
        if n < 5.0 {
            return Err(fail("no object pixels with depth between the markers"));
        }
        depths.sort_unstable();
        self.depth_mm = depths[depths.len() / 2];
        self.object_chroma = chroma.map(|s| s / n);
        seeds.extend(points_px.iter().filter_map(|p| self.pixel(*p)));
        let mask = self.grow(frame, &seeds);
        self.previous = mask.clone();
        Ok(mask)
    }

    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        let seeds: Vec<usize> = self
            .previous
            .iter()
            .enumerate()
            .filter(|(i, m)| **m && self.looks_like_object(frame, *i))
            .map(|(i, _)| i)
            .collect();
        let mask = if seeds.len() >= MIN_SEEDS {
            self.grow(frame, &seeds)
        } else {
            self.largest_region(frame)
        };
        self.previous = mask.clone();
        Ok(mask)
    }
}
