//! The reward the camera-scored loop gives a trial, modelled from its ground truth (poses only,
//! nothing rendered), so that searches on the ground truth rank trials as the camera does.
//!
//! The scoring counts a frame as held while more than `n` of the object's depth points lie in
//! the fingertip box, and counts the rotation of those frames. A dropped object stays in the
//! box for a few frames while it falls, and a flung one spins fast in them, so the camera's
//! reward of a drop is higher than "rotation until the drop": this model counts those frames
//! too. The object's visible points are estimated from its shape: each 2 mm of its axis shows
//! `2 r` of width to the camera at the depth of its nearest surface.

use softspin_recorder::rig::FrameTruth;
use softspin_schemas::camera::Intrinsics;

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

/// The object's points inside the box in one frame, modelled from its pose.
pub fn points_in_box(
    object: &ObjectSpec,
    frame: &FrameTruth,
    k: &Intrinsics,
    scoring: &SeenScoring,
) -> f64 {
    let t = frame.camera_from_object.translation_m;
    let [x, y, z, w] = frame.camera_from_object.rotation_xyzw;
    // The object's axis: the rotation's first column.
    let axis = [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y + z * w),
        2.0 * (x * z - y * w),
    ];
    // How much of the axis' length faces the camera, and how far the surface nearest the
    // camera lies in front of the axis.
    let across = (1.0 - axis[2] * axis[2]).max(0.0).sqrt();
    let half = 0.5 * object.length_m;
    let steps = (object.length_m / STEP_M).round() as usize;
    let mut points = 0.0;
    for i in 0..steps {
        let u = -half + (i as f64 + 0.5) * STEP_M;
        let r = object.radius_at(u);
        let c = [t[0] + axis[0] * u, t[1] + axis[1] * u, t[2] + axis[2] * u];
        let near = [c[0], c[1], c[2] - r * across];
        let inside =
            (0..3).all(|j| near[j] >= scoring.box_min_m[j] && near[j] <= scoring.box_max_m[j]);
        if inside && near[2] > 0.0 {
            points += k.fx * k.fy * 2.0 * r * STEP_M * across / (near[2] * near[2]);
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
