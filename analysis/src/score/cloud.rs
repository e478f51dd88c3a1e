//! Masked depth to a point cloud in the camera's optical frame, filtered by the fingertip box.

use crate::score::config::FingertipBox;
use crate::score::segmented::SegmentedFrame;
use softspin_schemas::camera::Intrinsics;
use softspin_trial::Frame;

/// The object's points in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Cloud {
    /// Masked pixels with a valid depth.
    pub masked_points: usize,
    /// Points inside the fingertip box, metres, camera frame.
    pub kept_m: Vec<[f64; 3]>,
}

/// Back-projects the masked pixels with valid depth (millimetres to metres, through the pixel
/// centre `u + 0.5`) and keeps those inside `fingertip_box`.
pub fn masked_cloud(
    frame: &Frame,
    mask: &[bool],
    k: &Intrinsics,
    fingertip_box: &FingertipBox,
) -> Cloud {
    segmented_cloud(&SegmentedFrame::new(frame, mask), k, fingertip_box)
}

/// [`masked_cloud`] of a frame already reduced to its masked pixels.
pub fn segmented_cloud(
    seg: &SegmentedFrame,
    k: &Intrinsics,
    fingertip_box: &FingertipBox,
) -> Cloud {
    let w = k.width.max(1) as usize;
    let mut kept_m = Vec::new();
    let mut masked_points = 0;
    for (&i, &d) in seg.pixels.iter().zip(&seg.depth_mm) {
        if d == 0 {
            continue;
        }
        masked_points += 1;
        let i = i as usize;
        let z = f64::from(d) * 1e-3;
        let (u, v) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
        let p = [(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z];
        if fingertip_box.contains(p) {
            kept_m.push(p);
        }
    }
    Cloud {
        masked_points,
        kept_m,
    }
}
