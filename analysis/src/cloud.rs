//! Masked depth to a point cloud in the camera's optical frame, filtered by the fingertip box.

use crate::config::FingertipBox;
use crate::trial_reader::{Calibration, Frame};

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
    k: &Calibration,
    fingertip_box: &FingertipBox,
) -> Cloud {
    let w = k.width as usize;
    let mut kept_m = Vec::new();
    let mut masked_points = 0;
    for (i, (&m, &d)) in mask.iter().zip(&frame.depth_mm).enumerate() {
        if !m || d == 0 {
            continue;
        }
        masked_points += 1;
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
