//! The object's axis at the colour frame's instant. A RealSense sees depth at another instant
//! than colour (8 ms apart on a D435; up to 16.7 ms in librealsense's pairing), so at 3 turns
//! per second the pen in the depth image lies 9 to 18 degrees from the pen the mask (taken
//! from colour) outlines. What both share is the plane the object turns in near the
//! fingertips: depth gives that plane, and the mask's pixels, cast onto it, give the axis at
//! the colour frame's time. Depth points that disagree with the object's depth (the
//! background seen through a moved mask, flying pixels at its edges) are left out first. When
//! the two axes agree within a degree they show one instant, and the depth's stands.

use crate::score::config::FingertipBox;
use crate::score::orientation::{Axis, principal_axis};
use crate::score::segmented::SegmentedFrame;
use softspin_schemas::camera::Intrinsics;

/// Smallest half-width of the depth band that counts as the object's, metres (a pen's radius
/// plus a D435's noise and 1 mm steps, with room).
const MIN_BAND_M: f64 = 0.015;

/// The points whose depth agrees with the object's: within the larger of [`MIN_BAND_M`] and
/// four robust standard deviations (1.4826 MAD) of the median depth.
pub fn depth_agreeing(points_m: &[[f64; 3]]) -> Vec<[f64; 3]> {
    if points_m.len() < 3 {
        return points_m.to_vec();
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let z_med = median(points_m.iter().map(|p| p[2]).collect());
    let mad = median(points_m.iter().map(|p| (p[2] - z_med).abs()).collect());
    let band = MIN_BAND_M.max(4.0 * 1.4826 * mad);
    points_m
        .iter()
        .copied()
        .filter(|p| (p[2] - z_med).abs() <= band)
        .collect()
}

/// The axis of the mask's pixels cast onto the plane that holds `depth_axis` and is as square
/// to the camera's z as it can be (the plane of a spin seen from above), keeping the points
/// inside `fingertip_box`; `None` when the depth axis points along the camera's z (no such
/// plane) or too few mask points remain.
pub fn mask_axis(
    seg: &SegmentedFrame,
    k: &Intrinsics,
    depth_axis: &Axis,
    fingertip_box: &FingertipBox,
) -> Option<Axis> {
    let e = depth_axis.dir;
    if e[2].abs() > 0.9 {
        return None;
    }
    // u = z x e lies in the plane, square to the axis; the normal is e x u.
    let u = [-e[1], e[0], 0.0];
    let n = [
        e[1] * u[2] - e[2] * u[1],
        e[2] * u[0] - e[0] * u[2],
        e[0] * u[1] - e[1] * u[0],
    ];
    let c = depth_axis.centroid_m;
    let n_dot_c = n[0] * c[0] + n[1] * c[1] + n[2] * c[2];
    let w = k.width.max(1) as usize;
    let mut points = Vec::with_capacity(seg.pixels.len());
    for &i in &seg.pixels {
        let i = i as usize;
        let r = [
            ((i % w) as f64 + 0.5 - k.cx) / k.fx,
            ((i / w) as f64 + 0.5 - k.cy) / k.fy,
            1.0,
        ];
        let n_dot_r = n[0] * r[0] + n[1] * r[1] + n[2] * r[2];
        if n_dot_r.abs() < 1e-9 {
            continue;
        }
        let t = n_dot_c / n_dot_r;
        let p = [r[0] * t, r[1] * t, t];
        if t > 0.0 && fingertip_box.contains(p) {
            points.push(p);
        }
    }
    principal_axis(&points)
}

/// Largest angle about the camera's z between the depth's axis and the mask's, degrees, at
/// which both are taken to show one instant (the segmenter's edges and the depth noise alone
/// move them this much); the depth's then stands, as its points are the object's own.
pub const SAME_INSTANT_DEG: f64 = 1.0;

/// True when `depth` and `mask` (axes, sign free) lie within [`SAME_INSTANT_DEG`] of each
/// other about the camera's z.
pub fn same_instant(depth: &Axis, mask: &Axis) -> bool {
    let angle = |a: &Axis| a.dir[1].atan2(a.dir[0]);
    let d = (angle(depth) - angle(mask)).rem_euclid(std::f64::consts::PI);
    d.min(std::f64::consts::PI - d).to_degrees() <= SAME_INSTANT_DEG
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_a_degree_apart_show_one_instant_and_ten_degrees_apart_do_not() {
        let at = |deg: f64| Axis {
            dir: [deg.to_radians().cos(), deg.to_radians().sin(), 0.0],
            centroid_m: [0.0, 0.0, 0.4],
        };
        assert!(same_instant(&at(0.0), &at(0.8)));
        // The sign of an axis is free: 180.5 degrees is half a degree.
        assert!(same_instant(&at(0.0), &at(180.5)));
        assert!(!same_instant(&at(0.0), &at(10.0)));
        assert!(!same_instant(&at(30.0), &at(-150.0 + 9.0)));
    }

    #[test]
    fn points_off_the_objects_depth_are_left_out_and_the_object_kept() {
        let mut pts: Vec<[f64; 3]> = (0..100)
            .map(|i| [i as f64 * 1e-3, 0.0, 0.40 + (i % 5) as f64 * 1e-3])
            .collect();
        pts.push([0.0, 0.0, 0.445]);
        pts.push([0.01, 0.0, 0.43]);
        let kept = depth_agreeing(&pts);
        assert_eq!(kept.len(), 100);
        assert!(kept.iter().all(|p| p[2] < 0.42));
    }

    #[test]
    fn the_mask_gives_its_own_angle_on_the_depth_plane() {
        // The depth axis along x at 0.4 m; the mask a line at 10 degrees.
        let k = Intrinsics {
            width: 640,
            height: 480,
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
        };
        let depth_axis = Axis {
            dir: [1.0, 0.0, 0.0],
            centroid_m: [0.0, 0.0, 0.4],
        };
        let angle = 10f64.to_radians();
        let mut pixels = Vec::new();
        for s in -100..=100 {
            for d in -3..=3 {
                let u = 320.0 + f64::from(s) * angle.cos() - f64::from(d) * angle.sin();
                let v = 240.0 + f64::from(s) * angle.sin() + f64::from(d) * angle.cos();
                pixels.push(v as u32 * 640 + u as u32);
            }
        }
        pixels.sort_unstable();
        pixels.dedup();
        let seg = SegmentedFrame {
            depth_mm: vec![0; pixels.len()],
            marker: vec![0; pixels.len()],
            pixels,
            ..Default::default()
        };
        let axis = mask_axis(&seg, &k, &depth_axis, &FingertipBox::default());
        let Some(axis) = axis else { panic!("no axis") };
        let got = axis.dir[1].atan2(axis.dir[0]).to_degrees();
        let got = if got > 90.0 {
            got - 180.0
        } else if got < -90.0 {
            got + 180.0
        } else {
            got
        };
        assert!((got - 10.0).abs() < 0.5, "{got}");
        assert!((axis.centroid_m[2] - 0.4).abs() < 1e-6);
    }
}
