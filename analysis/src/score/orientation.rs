//! The object's axis from its point cloud: PCA (first principal component of the 3x3
//! covariance), oriented from the red towards the green marker so a full turn is measurable,
//! and its projections onto the camera planes as Euler angles.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::score::segmented::{GREEN_MARKER, RED_MARKER, SegmentedFrame};
use softspin_schemas::camera::Intrinsics;
use softspin_trial::Frame;

/// The principal axis of a cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    /// Unit direction, camera frame (sign not yet oriented).
    pub dir: [f64; 3],
    /// Centroid, metres, camera frame.
    pub centroid_m: [f64; 3],
}

/// First principal component of `points`; `None` with fewer than 3 points or no dominant
/// direction.
pub fn principal_axis(points: &[[f64; 3]]) -> Option<Axis> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let mut c = [0.0; 3];
    for p in points {
        for i in 0..3 {
            c[i] += p[i] / n;
        }
    }
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = Vector3::new(p[0] - c[0], p[1] - c[1], p[2] - c[2]);
        cov += d * d.transpose();
    }
    cov /= n;
    let eig = SymmetricEigen::new(cov);
    let (mut best, mut second) = (0, 1);
    for i in 0..3 {
        if eig.eigenvalues[i] > eig.eigenvalues[best] {
            best = i;
        }
    }
    for i in 0..3 {
        if i != best && (second == best || eig.eigenvalues[i] > eig.eigenvalues[second]) {
            second = i;
        }
    }
    let dominant = eig.eigenvalues[best] > 1.5 * eig.eigenvalues[second].max(0.0);
    if !dominant {
        return None;
    }
    let v = eig.eigenvectors.column(best);
    Some(Axis {
        dir: [v[0], v[1], v[2]],
        centroid_m: c,
    })
}

/// Centroids (pixels) of the red and green marker pixels inside the mask, if any are seen.
pub fn marker_pixels(
    frame: &Frame,
    mask: &[bool],
    width: u32,
) -> (Option<[f64; 2]>, Option<[f64; 2]>) {
    marker_centroids(&SegmentedFrame::new(frame, mask), width)
}

/// [`marker_pixels`] of a frame already reduced to its masked pixels.
pub fn marker_centroids(seg: &SegmentedFrame, width: u32) -> (Option<[f64; 2]>, Option<[f64; 2]>) {
    let w = width.max(1) as usize;
    let mut sums = [[0.0f64; 3]; 2];
    for (&i, &class) in seg.pixels.iter().zip(&seg.marker) {
        let k = match class {
            RED_MARKER => 0,
            GREEN_MARKER => 1,
            _ => continue,
        };
        let i = i as usize;
        sums[k][0] += (i % w) as f64 + 0.5;
        sums[k][1] += (i / w) as f64 + 0.5;
        sums[k][2] += 1.0;
    }
    let c = |s: [f64; 3]| (s[2] >= 12.0).then(|| [s[0] / s[2], s[1] / s[2]]);
    (c(sums[0]), c(sums[1]))
}

/// Flips `axis.dir` so it points from the red marker's end towards the green one's; when no
/// marker is seen, keeps the sign closest to `previous` (continuity).
pub fn orient(
    axis: &Axis,
    red_px: Option<[f64; 2]>,
    green_px: Option<[f64; 2]>,
    k: &Intrinsics,
    previous: Option<[f64; 3]>,
) -> [f64; 3] {
    let d = axis.dir;
    let c = axis.centroid_m;
    let centre_px = [k.fx * c[0] / c[2] + k.cx, k.fy * c[1] / c[2] + k.cy];
    // Image direction of the axis (its projection at the centroid).
    let img = [d[0] - d[2] * c[0] / c[2], d[1] - d[2] * c[1] / c[2]];
    let along = |p: [f64; 2]| (p[0] - centre_px[0]) * img[0] + (p[1] - centre_px[1]) * img[1];
    let score = match (red_px, green_px) {
        (Some(r), Some(g)) => along(g) - along(r),
        (Some(r), None) => -along(r),
        (None, Some(g)) => along(g),
        (None, None) => previous.map_or(1.0, |p| p[0] * d[0] + p[1] * d[1] + p[2] * d[2]),
    };
    if score < 0.0 {
        [-d[0], -d[1], -d[2]]
    } else {
        d
    }
}

/// Angles of the axis projected onto the camera's yz, zx and xy planes, radians:
/// `(theta_x, theta_y, theta_z)`; `theta_z = atan2(y, x)` is the rotation about the camera z
/// axis (the paper's theta_z).
pub fn euler_angles(dir: [f64; 3]) -> (f64, f64, f64) {
    (
        dir[2].atan2(dir[1]),
        dir[0].atan2(dir[2]),
        dir[1].atan2(dir[0]),
    )
}
