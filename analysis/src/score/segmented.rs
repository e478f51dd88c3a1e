//! A frame reduced to what scoring needs once its mask is known: the mask's pixels with
//! their depth and marker colour. Fresh scoring builds it from the frame; the segment cache
//! stores it, so re-scoring with another lambda, n or box never opens the trial file.

use softspin_trial::Frame;

/// Marker class of a pixel: not a marker.
pub const NOT_MARKER: u8 = 0;
/// Marker class of a pixel: the red marker's colour.
pub const RED_MARKER: u8 = 1;
/// Marker class of a pixel: the green marker's colour.
pub const GREEN_MARKER: u8 = 2;

/// Marker colour class of an RGB pixel (saturated red or green).
pub fn marker_class(px: &[u8]) -> u8 {
    let (r, g, b) = (i32::from(px[0]), i32::from(px[1]), i32::from(px[2]));
    if r > 120 && r > 2 * g && r > 2 * b {
        RED_MARKER
    } else if g > 110 && g > 2 * r && g > 2 * b {
        GREEN_MARKER
    } else {
        NOT_MARKER
    }
}

/// The masked pixels of one frame, in row-major order.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SegmentedFrame {
    /// Frame index.
    pub index: u32,
    /// Capture time, nanoseconds from the trial start.
    pub time_ns: u64,
    /// Row-major pixel index of each masked pixel.
    pub pixels: Vec<u32>,
    /// Depth of each masked pixel, millimetres (0: invalid).
    pub depth_mm: Vec<u16>,
    /// Marker class of each masked pixel.
    pub marker: Vec<u8>,
}

impl SegmentedFrame {
    /// Keeps the pixels of `frame` under `mask`.
    pub fn new(frame: &Frame, mask: &[bool]) -> SegmentedFrame {
        let mut s = SegmentedFrame {
            index: frame.index,
            time_ns: frame.time_ns,
            ..Default::default()
        };
        // Masks are mostly empty: blocks without a set pixel are skipped with one branch-free
        // OR over them (the scan of every pixel was 8% of scoring's time).
        const BLOCK: usize = 256;
        for (b, block) in mask.chunks(BLOCK).enumerate() {
            if !block.iter().fold(false, |any, &m| any | m) {
                continue;
            }
            for (j, _) in block.iter().enumerate().filter(|(_, m)| **m) {
                let i = b * BLOCK + j;
                let (Some(&d), Some(px)) = (frame.depth_mm.get(i), frame.rgb.get(3 * i..3 * i + 3))
                else {
                    return s;
                };
                s.pixels.push(i as u32);
                s.depth_mm.push(d);
                s.marker.push(marker_class(px));
            }
        }
        s
    }

    /// The mask as a row-major image of `len` pixels.
    pub fn mask(&self, len: usize) -> Vec<bool> {
        let mut m = vec![false; len];
        for &i in &self.pixels {
            if let Some(v) = m.get_mut(i as usize) {
                *v = true;
            }
        }
        m
    }
}
