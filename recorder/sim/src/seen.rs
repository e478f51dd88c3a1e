//! The reward the camera-scored loop gives a trial, modelled from its ground truth (poses only,
//! nothing rendered), so that searches on the ground truth rank trials as the camera does.
//!
//! The scoring counts a frame as held while more than `n` of the object's depth points lie in
//! the fingertip box, and counts the rotation of those frames. A dropped object stays in the
//! box for a few frames while it falls, and a flung one spins fast in them, so the camera's
//! reward of a drop is higher than "rotation until the drop": this model counts those frames
//! too. The object's visible points are estimated from its shape: each 2 mm of its axis shows
//! `2 r` of width to the camera at the depth of its nearest surface. With a D435, whose depth
//! frame sees the object 8 ms after the colour frame's mask, only the sections the object
//! still covers at the depth frame's time count, at their depth then.

use softspin_recorder::rig::FrameTruth;
use softspin_schemas::camera::{Intrinsics, Transform};

use crate::objects::ObjectSpec;

/// The scoring settings the model follows: the analysis' defaults (`ScoreConfig`), repeated
/// here because the simulator may not depend on the analysis; a test checks they agree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeenScoring {
    /// Fingertip box `[x, y, z]` minimum, metres, camera frame.
    pub box_min_m: [f64; 3],
    /// Fingertip box `[x, y, z]` maximum, metres, camera frame.
    pub box_max_m: [f64; 3],
    /// A frame is held with more than this many points in the box.
    pub n_points: usize,
    /// Weight of the fall penalty.
    pub lambda: f64,
}

impl Default for SeenScoring {
    fn default() -> Self {
        SeenScoring {
            box_min_m: [-0.2, -0.2, 0.38],
            box_max_m: [0.2, 0.2, 0.46],
            n_points: 500,
            lambda: 1.0,
        }
    }
}

/// The modelled reward's terms.
#[derive(Debug, Clone, PartialEq)]
pub struct SeenReward {
    /// Rotation about the camera z axis over the held frames, turns.
    pub r_rot_turns: f64,
    /// Fraction of frames not held.
    pub p_fall: f64,
    /// `r_rot - lambda * p_fall`.
    pub reward: f64,
    /// Per frame: the object's modelled points in the box exceed `n`.
    pub held: Vec<bool>,
}

/// Axial sampling step of the points model, metres.
const STEP_M: f64 = 0.002;

/// The object's axis (the rotation's first column) and centre under `camera_from_object`.
fn axis_and_centre(camera_from_object: &Transform) -> ([f64; 3], [f64; 3]) {
    let [x, y, z, w] = camera_from_object.rotation_xyzw;
    (
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y + z * w),
            2.0 * (x * z - y * w),
        ],
        camera_from_object.translation_m,
    )
}

/// The object's points inside the box in one frame, modelled from its pose. The mask is the
/// colour frame's and the points the depth frame's: where the depth frame saw the object
/// elsewhere (a D435's, 8 ms later), only the colour silhouette's pixels that the object
/// still covers at the depth frame's time count, at the depth they have then.
pub fn points_in_box(
    object: &ObjectSpec,
    frame: &FrameTruth,
    k: &Intrinsics,
    scoring: &SeenScoring,
) -> f64 {
    let (axis, t) = axis_and_centre(&frame.camera_from_object);
    let at_depth = (frame.depth_camera_from_object != frame.camera_from_object)
        .then(|| axis_and_centre(&frame.depth_camera_from_object));
    // How much of the axis' length faces the camera, and how far the surface nearest the
    // camera lies in front of the axis.
    let across_of = |axis: [f64; 3]| (1.0 - axis[2] * axis[2]).max(0.0).sqrt();
    let across = across_of(axis);
    let half = 0.5 * object.length_m;
    let steps = (object.length_m / STEP_M).round() as usize;
    let mut points = 0.0;
    for i in 0..steps {
        let u = -half + (i as f64 + 0.5) * STEP_M;
        let r = object.radius_at(u);
        let c = [t[0] + axis[0] * u, t[1] + axis[1] * u, t[2] + axis[2] * u];
        let mut near = [c[0], c[1], c[2] - r * across];
        if let Some((axis_d, t_d)) = at_depth {
            // The nearest point of the depth frame's axis, seen along the camera's z: the
            // pixel is the object's then if it lies within that section's radius.
            let rel = [c[0] - t_d[0], c[1] - t_d[1]];
            let flat = axis_d[0] * axis_d[0] + axis_d[1] * axis_d[1];
            let u_d = if flat > 1e-12 {
                (rel[0] * axis_d[0] + rel[1] * axis_d[1]) / flat
            } else {
                0.0
            };
            let c_d = [
                t_d[0] + axis_d[0] * u_d,
                t_d[1] + axis_d[1] * u_d,
                t_d[2] + axis_d[2] * u_d,
            ];
            let r_d = object.radius_at(u_d);
            let off = ((c[0] - c_d[0]).powi(2) + (c[1] - c_d[1]).powi(2)).sqrt();
            if u_d.abs() > half || off > r_d {
                continue;
            }
            near[2] = c_d[2] - r_d * across_of(axis_d);
        }
        let inside =
            (0..3).all(|j| near[j] >= scoring.box_min_m[j] && near[j] <= scoring.box_max_m[j]);
        // The colour silhouette's pixels, at the colour frame's depth.
        let z = c[2] - r * across;
        if inside && near[2] > 0.0 && z > 0.0 {
            points += k.fx * k.fy * 2.0 * r * STEP_M * across / (z * z);
        }
    }
    points
}

/// The camera's reward modelled over a trial's frames (those a recording keeps).
pub fn seen_reward(
    object: &ObjectSpec,
    frames: &[FrameTruth],
    k: &Intrinsics,
    scoring: &SeenScoring,
) -> SeenReward {
    let held: Vec<bool> = frames
        .iter()
        .map(|f| points_in_box(object, f, k, scoring) > scoring.n_points as f64)
        .collect();
    let mut r_rot_rad = 0.0;
    for (i, pair) in frames.windows(2).enumerate() {
        if held[i + 1] {
            r_rot_rad += pair[1].theta_z_unwrapped_rad - pair[0].theta_z_unwrapped_rad;
        }
    }
    let r_rot_turns = r_rot_rad / std::f64::consts::TAU;
    let not_held = held.iter().filter(|h| !**h).count();
    let p_fall = not_held as f64 / frames.len().max(1) as f64;
    SeenReward {
        r_rot_turns,
        p_fall,
        reward: r_rot_turns - scoring.lambda * p_fall,
        held,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects;
    use crate::view::INTRINSICS;
    use softspin_schemas::camera::Transform;

    fn frame(depth_m: f64, theta_rad: f64) -> FrameTruth {
        FrameTruth {
            time_ns: 0,
            sequence: 0,
            camera_from_object: Transform {
                translation_m: [0.0, 0.0, depth_m],
                rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            },
            theta_z_unwrapped_rad: theta_rad,
            supported: true,
            red_px: [0.0; 2],
            green_px: [0.0; 2],
            mask_runs: Vec::new(),
            occluded_pixels: 0,
            depth_time_ns: 0,
            depth_camera_from_object: Transform {
                translation_m: [0.0, 0.0, depth_m],
                rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            },
            depth_theta_z_unwrapped_rad: theta_rad,
        }
    }

    #[test]
    fn a_pen_on_the_pad_shows_thousands_of_points_and_none_once_it_has_fallen_past_the_box() {
        let s = SeenScoring::default();
        let pen = objects::pen1();
        // Unoccluded and flat at 0.4 m: 304 mm by 8.5 mm is about 6100 pixels (the camera's
        // scoring counts about 5200 on a held pen 1, whose fingers hide some of it).
        let held = points_in_box(&pen, &frame(0.4, 0.0), &INTRINSICS, &s);
        assert!((5500.0..6500.0).contains(&held), "{held}");
        assert_eq!(points_in_box(&pen, &frame(0.5, 0.0), &INTRINSICS, &s), 0.0);
    }

    #[test]
    fn a_depth_frame_that_sees_the_pen_turned_counts_only_the_pixels_it_still_covers() {
        let s = SeenScoring::default();
        let pen = objects::pen1();
        let still = points_in_box(&pen, &frame(0.4, 0.0), &INTRINSICS, &s);
        // Depth 5 degrees later about the camera z through the centre: a section at u moves
        // |u| sin 5 deg across, so only |u| <= r / sin 5 deg (49 mm of 304) stays covered.
        let half_angle = 2.5_f64.to_radians();
        let mut turned = frame(0.4, 0.0);
        turned.depth_camera_from_object.rotation_xyzw =
            [0.0, 0.0, half_angle.sin(), half_angle.cos()];
        let r = pen.radius_at(0.0);
        let expected = still * (2.0 * r / 5.0_f64.to_radians().sin()) / pen.length_m;
        let got = points_in_box(&pen, &turned, &INTRINSICS, &s);
        assert!((got / expected - 1.0).abs() < 0.15, "{got} vs {expected}");
        // Depth 7 cm further away (a pen falling fast): its points are out of the box.
        let mut fallen = frame(0.4, 0.0);
        fallen.depth_camera_from_object.translation_m[2] = 0.47;
        assert_eq!(points_in_box(&pen, &fallen, &INTRINSICS, &s), 0.0);
    }

    #[test]
    fn rotation_counts_in_the_frames_a_dropped_object_still_spends_in_the_box() {
        let pen = objects::pen1();
        let s = SeenScoring::default();
        // Held for 5 frames, turning 0.1 rad a frame; then dropped (no longer supported),
        // still turning, falling 1.5 cm a frame: depths 0.415 .. 0.475 m.
        let frames: Vec<FrameTruth> = (0..10)
            .map(|i| {
                let mut f = frame(0.4 + 0.015 * (i as f64 - 4.0).max(0.0), 0.1 * i as f64);
                f.supported = i < 5;
                f
            })
            .collect();
        let r = seen_reward(&pen, &frames, &INTRINSICS, &s);
        // The pen's near surface is 4.25 mm in front of its axis: in the box (to 0.46 m) down
        // to the axis at 0.46 (frame 8), out at 0.475 (frame 9).
        assert_eq!(r.held, [[true; 9].as_slice(), &[false]].concat());
        assert!((r.r_rot_turns - 0.8 / std::f64::consts::TAU).abs() < 1e-12);
        assert!((r.p_fall - 0.1).abs() < 1e-12);
        assert!((r.reward - (r.r_rot_turns - 0.1)).abs() < 1e-12);
    }
}
