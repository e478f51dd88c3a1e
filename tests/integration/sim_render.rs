//! The simulated camera: markers and the object appear where the ground-truth pose projects
//! them, and depth matches the geometry within the noise model.

use softspin_recorder::rig::{Arm, Camera, Clock, Hand, Rig};
use softspin_schemas::mask_runs::decode_mask_runs;
use softspin_sim::render::{SensorNoise, render};
use softspin_sim::view::{INTRINSICS, camera_from_hand, project, scene};
use softspin_sim::{SimRig, objects};

/// A spinning pen 1 trial's frames and ground truth, straight from the rig.
fn frames_and_truth() -> (
    Vec<softspin_recorder::rig::RgbdFrame>,
    Vec<softspin_recorder::rig::FrameTruth>,
) {
    let mut rig = SimRig::new(objects::pen1(), 21, true);
    rig.grasp(0.0).unwrap();
    rig.command(&[0.0; 6]).unwrap();
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    for k in 0..=200u64 {
        if k == 30 {
            rig.command(&[-20.0, 0.0, 14.0, 0.0, 0.0, 0.0]).unwrap();
        }
        rig.sleep_until_ns(k * 10_000_000).unwrap();
        frames.extend(rig.poll_frames().unwrap());
        truth.extend(rig.take_frame_truth());
    }
    (frames, truth)
}

fn blob_centroid(rgb: &[u8], red: bool) -> (f64, f64, usize) {
    let (mut su, mut sv, mut n) = (0.0, 0.0, 0usize);
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        let (r, g, b) = (px[0] as i32, px[1] as i32, px[2] as i32);
        let hit = if red {
            r > 120 && r > 2 * g && r > 2 * b
        } else {
            g > 110 && g > 2 * r && g > 2 * b
        };
        if hit {
            su += (i % 640) as f64 + 0.5;
            sv += (i / 640) as f64 + 0.5;
            n += 1;
        }
    }
    (su / n.max(1) as f64, sv / n.max(1) as f64, n)
}

#[test]
fn markers_and_object_appear_where_the_pose_projects_them() {
    let (frames, truth) = frames_and_truth();
    assert_eq!(frames.len(), truth.len());
    assert!(frames.len() >= 60);
    let mut checked = 0;
    for (f, t) in frames.iter().zip(&truth) {
        for (red, expect) in [(true, t.red_px), (false, t.green_px)] {
            let (u, v, n) = blob_centroid(&f.rgb, red);
            // A 6 mm sphere at ~0.41 m covers about 220 pixels; skip frames where a finger
            // hides part of it.
            if n < 150 {
                continue;
            }
            let err = ((u - expect[0]).powi(2) + (v - expect[1]).powi(2)).sqrt();
            assert!(
                err <= 2.0,
                "frame {}: marker {} px off ({n} px blob)",
                t.sequence,
                err
            );
            checked += 1;
        }
        // Every mask pixel lies on the object: within its radius (plus the markers) of the
        // projected axis.
        let mask = decode_mask_runs(&t.mask_runs, 640 * 480).unwrap();
        let (a, b) = (t.red_px, t.green_px);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let mut on = 0;
        for (i, &m) in mask.iter().enumerate() {
            if !m {
                continue;
            }
            on += 1;
            let (u, v) = ((i % 640) as f64 + 0.5, (i / 640) as f64 + 0.5);
            let s = (((u - a[0]) * dx + (v - a[1]) * dy) / len2).clamp(-0.1, 1.1);
            let d = ((u - a[0] - s * dx).powi(2) + (v - a[1] - s * dy).powi(2)).sqrt();
            assert!(
                d < 25.0,
                "frame {}: mask pixel {d} px from the object's axis",
                t.sequence
            );
        }
        assert!(on > 1000, "frame {}: only {on} mask pixels", t.sequence);
    }
    assert!(checked > 100, "only {checked} marker checks");
}

#[test]
fn depth_of_object_pixels_matches_the_pose_within_the_noise_model() {
    let mut rig = SimRig::new(objects::pen1(), 5, false);
    rig.grasp(0.0).unwrap();
    rig.command(&[0.0; 6]).unwrap();
    rig.sleep_until_ns(100_000_000).unwrap();
    let p = rig.physics().unwrap();
    let sc = scene(p);
    let noise = SensorNoise::default();
    let clean_noise = SensorNoise {
        color_sigma: 0.0,
        depth_sigma_mm_at_1m: 0.0,
        invalid_fraction: 0.0,
        edge_invalid_probability: 0.0,
        edge_jump_mm: 15.0,
    };
    let noisy = render(&sc, &INTRINSICS, &noise, 1, 0);
    let clean = render(&sc, &INTRINSICS, &clean_noise, 1, 0);
    // The top of the pen at its geometric centre: depth = camera height - axis height - radius.
    let (origin, _ax, _up) = p.object_frame();
    let top = [origin[0], origin[1], origin[2] + 0.00425];
    let cam = camera_from_hand(top);
    let px = project(cam, &INTRINSICS);
    let idx = (px[1] as usize) * 640 + px[0] as usize;
    let expected_mm = cam[2] * 1e3;
    assert!(
        clean.object_mask[idx],
        "the pen's centre is not in its mask"
    );
    assert!(
        (f64::from(clean.depth_mm[idx]) - expected_mm).abs() <= 1.0,
        "clean depth {} mm, pose says {expected_mm:.1} mm",
        clean.depth_mm[idx]
    );
    let mut n = 0usize;
    let mut outliers = 0usize;
    let mut invalid = 0usize;
    for i in 0..640 * 480 {
        if !clean.object_mask[i] || clean.depth_mm[i] == 0 {
            continue;
        }
        n += 1;
        if noisy.depth_mm[i] == 0 {
            invalid += 1;
            continue;
        }
        let z_m = f64::from(clean.depth_mm[i]) * 1e-3;
        let sigma_mm = noise.depth_sigma_mm_at_1m * z_m * z_m;
        let err = (f64::from(noisy.depth_mm[i]) - f64::from(clean.depth_mm[i])).abs();
        if err > 4.0 * sigma_mm + 1.0 {
            outliers += 1;
        }
    }
    assert!(n > 2000, "only {n} object pixels");
    assert!(
        outliers * 200 <= n,
        "{outliers} of {n} object pixels beyond 4 sigma"
    );
    assert!(
        invalid > 0,
        "the sensor model should drop some pixels (edges, random)"
    );
    assert!(invalid * 5 < n, "{invalid} of {n} object pixels invalid");
    let _ = rig.name();
}

/// On every object's first frame the scorer's own detector (OpenCV Hough circles)
/// finds both markers where the ground truth projects them. The screwdriver's green marker
/// used to sit inside its end piece, so scoring prompted from one marker only.
#[test]
fn every_objects_first_frame_shows_both_markers_to_the_scorers_detector() {
    use softspin_analysis::score::markers::detect_markers;
    for spec in ["pen1", "pen2", "pen3", "brush", "screwdriver"] {
        let (frame, truth) = first_frame(spec);
        let found = detect_markers(&frame, 640, 480).unwrap();
        for (marker, (colour, expect)) in found
            .iter()
            .zip([("red", truth.red_px), ("green", truth.green_px)])
        {
            let m = marker.unwrap_or_else(|| panic!("{spec}: no {colour} marker found"));
            let err = ((m.center_px[0] - expect[0]).powi(2) + (m.center_px[1] - expect[1]).powi(2))
                .sqrt();
            assert!(
                err < 3.0,
                "{spec}: {colour} marker {err:.1} px from the truth"
            );
        }
    }
}

/// An object's first frame on the simulated rig, as the scorer reads it, and its truth.
pub fn first_frame(object: &str) -> (softspin_trial::Frame, softspin_recorder::rig::FrameTruth) {
    let mut rig = SimRig::new(objects::by_name(object).unwrap(), 11, true);
    rig.grasp(0.0).unwrap();
    rig.command(&[0.0; 6]).unwrap();
    rig.sleep_until_ns(0).unwrap();
    let frame = rig.poll_frames().unwrap().remove(0);
    let truth = rig.take_frame_truth().remove(0);
    let frame = softspin_trial::Frame {
        index: 0,
        time_ns: frame.time_ns,
        rgb: frame.rgb,
        depth_mm: frame.depth_mm,
    };
    (frame, truth)
}
