//! `softspin calibrate`: the fingertip box and the held threshold `n_points` of a lab's own
//! rig, found from a few bring-up trials (the object grasped and held still, then spun or
//! dropped) rather than assumed from the simulated rig's camera placement.
//!
//! Each trial is segmented as `softspin score` segments it (markers on the first frames
//! prompt the segmenter), and every masked pixel with a depth is back-projected into the
//! camera's optical frame, with no box. Then:
//!
//! - **held**: the frames from the prompt frame on while the object's cloud stays where it
//!   was (centroid within [`CalibrationSettings::still_tolerance_m`], axis within
//!   [`CalibrationSettings::still_tolerance_deg`]); at least
//!   [`CalibrationSettings::min_still_frames`] of them, or the trial is refused;
//! - **where**: the held clouds' centroid (the fingertips) and reach (the object's farthest
//!   point from it), the markers' points among them;
//! - **the spin's plane**: the plane the object's axis sweeps over every frame near the
//!   fingertips (its normal is the axis of the turn); when no trial turned the object far
//!   enough to show it, the plane through the held axis that faces the camera;
//! - **the box**: the region the spinning object can reach, a disc of the reach plus
//!   [`CalibrationSettings::reach_margin_m`] in that plane and
//!   [`CalibrationSettings::slab_half_depth_m`] either side of it, as an axis-aligned box in the
//!   camera frame. For the simulated rig's default camera this is the default box;
//! - **n_points**: [`CalibrationSettings::held_fraction`] of the fewest points a held frame
//!   keeps in that box (the trials' medians), above every count of the frames after a drop.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

use crate::score::batch::Segmenters;
use crate::score::cloud::segmented_cloud;
use crate::score::config::{FingertipBox, ScoreConfig};
use crate::score::markers::{MarkerError, exposure_normalised, find_prompts};
use crate::score::orientation::principal_axis;
use crate::score::segmented::SegmentedFrame;
use crate::segment::Segmenter;
use softspin_schemas::camera::Intrinsics;
use softspin_trial::{DamagePolicy, ReadError, Trial};

/// How the calibration turns what the trials show into a box and a threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationSettings {
    /// Frames the object must stay still from the prompt frame on (5: a sixth of a second).
    pub min_still_frames: usize,
    /// How far the held cloud's centroid may move and still count as still, metres.
    pub still_tolerance_m: f64,
    /// How far the held axis may turn and still count as still, degrees.
    pub still_tolerance_deg: f64,
    /// Added to the held object's reach: grasps off its centre and other objects reach
    /// further (0.05 m: a pen 1 held at its centre gives the default box's 0.2 m).
    pub reach_margin_m: f64,
    /// Half the box's depth across the spin's plane, metres (the default box's 4 cm, which a
    /// dropped object leaves).
    pub slab_half_depth_m: f64,
    /// `n_points` as a fraction of the fewest points a held frame keeps (0.1: the default
    /// 500 against a held pen 1's 5200 on the simulated rig).
    pub held_fraction: f64,
    /// Fewest masked points with depth a held object must show.
    pub min_held_points: usize,
}

impl Default for CalibrationSettings {
    fn default() -> Self {
        CalibrationSettings {
            min_still_frames: 5,
            still_tolerance_m: 0.005,
            still_tolerance_deg: 3.0,
            reach_margin_m: 0.05,
            slab_half_depth_m: 0.04,
            held_fraction: 0.1,
            min_held_points: 100,
        }
    }
}

/// What moved after the held frames of a trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Movement {
    /// The object's axis turned this far (degrees) while it stayed at the fingertips.
    Turned(f64),
    /// The object left the fingertips (its points there fell below a third of the held ones).
    Dropped,
    /// Nothing moved after it was held.
    Stayed,
}

/// What one bring-up trial showed.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialEvidence {
    /// The trial file.
    pub path: PathBuf,
    /// Its intrinsics (image size, focal length, principal point).
    pub intrinsics: Intrinsics,
    /// The first frame whose markers were found.
    pub prompt_frame: u32,
    /// Frames held still from the prompt frame on.
    pub still_frames: usize,
    /// The held cloud's centroid, camera frame, metres.
    pub held_centroid_m: [f64; 3],
    /// The held object's axis (unit, camera frame).
    pub held_axis: [f64; 3],
    /// The held object's farthest point from the centroid (99th percentile), metres.
    pub reach_m: f64,
    /// The red and green markers' points while held (centroids of their pixels with depth),
    /// camera frame, metres.
    pub markers_m: [Option<[f64; 3]>; 2],
    /// Masked points with depth in the held frames (median).
    pub held_masked_points: usize,
    /// Points the calibrated box keeps in the held frames (median).
    pub held_points_in_box: usize,
    /// The most points the calibrated box keeps in a frame after a drop (none if no drop).
    pub dropped_points_in_box: Option<usize>,
    /// What happened after the held frames.
    pub movement: Movement,
    /// Every frame's masked points with depth (frame index, time, camera frame metres).
    pub frames: Vec<FramePoints>,
}

/// One frame's masked points with depth.
#[derive(Debug, Clone, PartialEq)]
pub struct FramePoints {
    /// Frame index in the trial.
    pub index: u32,
    /// Capture time, nanoseconds from the trial start.
    pub time_ns: u64,
    /// The points, camera frame, metres.
    pub points_m: Vec<[f32; 3]>,
}

/// The calibration: the config to write, and what it was found from.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The base config with `fingertip_box` and `n_points` replaced.
    pub config: ScoreConfig,
    /// Where the object is held (the trials' held centroids averaged), metres.
    pub fingertips_m: [f64; 3],
    /// The axis the object turns about (unit, camera frame).
    pub spin_normal: [f64; 3],
    /// Whether the spin's plane was seen (a trial turned the object), or assumed to face the
    /// camera.
    pub plane_seen: bool,
    /// The box's reach in the spin's plane, metres.
    pub reach_m: f64,
    /// The trials, in the order given.
    pub trials: Vec<TrialEvidence>,
    /// Trials left out, each with why.
    pub skipped: Vec<(PathBuf, String)>,
}

/// Why no calibration was made.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// No trial was given.
    #[error("no trial to calibrate from: give the bring-up trials (.mcap files or folders)")]
    NoTrials,
    /// No trial shows a held object; each says why.
    #[error("no trial shows a held object, so no fingertip box can be found:\n{}", list(.reasons))]
    NotHeld {
        /// Each trial and why it was refused.
        reasons: Vec<(PathBuf, String)>,
    },
    /// The object was held but never spun or dropped.
    #[error(
        "the object is held but never spun or dropped in {count} trial(s): record bring-up \
         trials that hold it still for half a second, then spin it once or let it drop, so \
         the held frames can be told from the others"
    )]
    NeverMoved {
        /// Trials that held the object.
        count: usize,
    },
    /// The trials hold the object at different places.
    #[error(
        "the trials hold the object {spread_mm:.0} mm apart ({first} and {second}): the camera \
         or the hand moved between them; record the bring-up trials without moving either"
    )]
    Disagree {
        /// The largest distance between two trials' held centroids, mm.
        spread_mm: f64,
        /// One trial.
        first: PathBuf,
        /// The other.
        second: PathBuf,
    },
    /// Frames after a drop keep as many points in the box as held ones.
    #[error(
        "after the drop in {path}, {dropped} points stay in the box against {held} while held: \
         the box cannot tell a dropped object from a held one (is something else masked?)"
    )]
    DropNotSeparated {
        /// The trial.
        path: PathBuf,
        /// Points after the drop.
        dropped: usize,
        /// Points held.
        held: usize,
    },
}

fn list(reasons: &[(PathBuf, String)]) -> String {
    reasons
        .iter()
        .map(|(p, r)| format!("  {}: {r}", p.display()))
        .collect::<Vec<_>>()
        .join("\n")
}

/// A box that keeps every point.
const EVERYWHERE: FingertipBox = FingertipBox {
    min_m: [f64::NEG_INFINITY; 3],
    max_m: [f64::INFINITY; 3],
};

/// Finds the box and threshold from `trials` (scored with `base`'s marker window and input
/// topics; its other settings are kept in the result), `jobs` trials at a time.
pub fn calibrate(
    trials: &[PathBuf],
    base: &ScoreConfig,
    segmenters: &Segmenters,
    settings: &CalibrationSettings,
    jobs: usize,
) -> Result<Calibration, CalibrateError> {
    if trials.is_empty() {
        return Err(CalibrateError::NoTrials);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build();
    let read = |p: &PathBuf| read_trial(p, base, segmenters, settings);
    let results: Vec<Result<TrialEvidence, String>> = match pool {
        Ok(pool) => pool.install(|| trials.par_iter().map(read).collect()),
        Err(_) => trials.iter().map(read).collect(),
    };
    let mut evidence = Vec::new();
    let mut skipped = Vec::new();
    for (path, r) in trials.iter().zip(results) {
        match r {
            Ok(e) => evidence.push(e),
            Err(reason) => skipped.push((path.clone(), reason)),
        }
    }
    if evidence.is_empty() {
        return Err(CalibrateError::NotHeld { reasons: skipped });
    }
    // Every trial holds the object at the same place (the camera and the hand stayed put).
    let mut spread = (0.0, 0, 0);
    for i in 0..evidence.len() {
        for j in i + 1..evidence.len() {
            let d = dist(evidence[i].held_centroid_m, evidence[j].held_centroid_m);
            if d > spread.0 {
                spread = (d, i, j);
            }
        }
    }
    if spread.0 > 0.03 {
        return Err(CalibrateError::Disagree {
            spread_mm: spread.0 * 1e3,
            first: evidence[spread.1].path.clone(),
            second: evidence[spread.2].path.clone(),
        });
    }
    let n = evidence.len() as f64;
    let mut fingertips_m = [0.0; 3];
    for e in &evidence {
        for (f, c) in fingertips_m.iter_mut().zip(e.held_centroid_m) {
            *f += c / n;
        }
    }
    let held_reach = evidence.iter().map(|e| e.reach_m).fold(0.0, f64::max);
    let reach_m = held_reach + settings.reach_margin_m;

    // The movement after the held frames, each trial against its own held cloud.
    for e in &mut evidence {
        e.movement = movement(e, held_reach + settings.reach_margin_m);
    }
    if evidence.iter().all(|e| e.movement == Movement::Stayed) {
        return Err(CalibrateError::NeverMoved {
            count: evidence.len(),
        });
    }

    // The spin's plane: the axes of every frame with the object at the fingertips.
    let mut scatter = Matrix3::<f64>::zeros();
    let mut axes = 0usize;
    for e in &evidence {
        for f in &e.frames {
            let near: Vec<[f64; 3]> = f
                .points_m
                .iter()
                .map(|p| p.map(f64::from))
                .filter(|p| dist(*p, fingertips_m) <= reach_m)
                .collect();
            if near.len() * 2 < e.held_masked_points {
                continue;
            }
            if let Some(a) = principal_axis(&near) {
                let d = Vector3::from(a.dir);
                scatter += d * d.transpose();
                axes += 1;
            }
        }
    }
    let (spin_normal, plane_seen) = spin_plane(&scatter, axes, evidence[0].held_axis);
    let half = [0, 1, 2].map(|i| {
        let ni = spin_normal[i].abs();
        reach_m * (1.0 - ni * ni).max(0.0).sqrt() + settings.slab_half_depth_m * ni
    });
    let fingertip_box = FingertipBox {
        min_m: [0, 1, 2].map(|i| round_mm(fingertips_m[i] - half[i])),
        max_m: [0, 1, 2].map(|i| round_mm(fingertips_m[i] + half[i])),
    };

    // The counts in that box: held frames against the frames after a drop.
    let mut held_low = usize::MAX;
    for e in &mut evidence {
        let counts: Vec<usize> = e
            .frames
            .iter()
            .map(|f| {
                f.points_m
                    .iter()
                    .filter(|p| fingertip_box.contains(p.map(f64::from)))
                    .count()
            })
            .collect();
        let start = e
            .frames
            .iter()
            .position(|f| f.index == e.prompt_frame)
            .unwrap_or(0);
        let held: Vec<usize> = counts[start..(start + e.still_frames).min(counts.len())].to_vec();
        e.held_points_in_box = median(&held);
        held_low = held_low.min(e.held_points_in_box);
        if e.movement == Movement::Dropped {
            // The frames after the count last fell below a third of the held one.
            let third = e.held_points_in_box / 3;
            let last_high = counts.iter().rposition(|c| *c > third).unwrap_or(0);
            e.dropped_points_in_box = counts[last_high + 1..].iter().copied().max();
        }
    }
    let mut n_points = ((held_low as f64) * settings.held_fraction).round() as usize;
    for e in &evidence {
        if let Some(d) = e.dropped_points_in_box {
            if d * 2 >= e.held_points_in_box {
                return Err(CalibrateError::DropNotSeparated {
                    path: e.path.clone(),
                    dropped: d,
                    held: e.held_points_in_box,
                });
            }
            n_points = n_points.max(d + 1);
        }
    }
    let mut config = base.clone();
    config.fingertip_box = fingertip_box;
    config.n_points = n_points;
    Ok(Calibration {
        config,
        fingertips_m,
        spin_normal,
        plane_seen,
        reach_m,
        trials: evidence,
        skipped,
    })
}

/// The box's corners to the millimetre (the written file stays readable).
fn round_mm(v: f64) -> f64 {
    (v * 1e3).round() / 1e3
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn median(v: &[usize]) -> usize {
    let mut s = v.to_vec();
    s.sort_unstable();
    s.get(s.len() / 2).copied().unwrap_or(0)
}

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    // Axes have no sign.
    let c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).abs().min(1.0);
    c.acos().to_degrees()
}

/// The normal of the plane the axes in `scatter` sweep, and whether they did sweep one; else
/// the plane through `held_axis` that faces the camera.
fn spin_plane(scatter: &Matrix3<f64>, axes: usize, held_axis: [f64; 3]) -> ([f64; 3], bool) {
    if axes >= 3 {
        let eig = SymmetricEigen::new(*scatter);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let (small, mid, large) = (
            eig.eigenvalues[order[0]],
            eig.eigenvalues[order[1]],
            eig.eigenvalues[order[2]],
        );
        // Turned by at least about 30 degrees either way: the plane is seen.
        if large > 0.0 && mid > 0.08 * large && small < 0.5 * mid {
            let v = eig.eigenvectors.column(order[0]);
            let s = if v[2] < 0.0 { -1.0 } else { 1.0 };
            return ([s * v[0], s * v[1], s * v[2]], true);
        }
    }
    // The camera's z axis without its part along the held axis.
    let a = held_axis;
    let z = [0.0, 0.0, 1.0];
    let along = a[2];
    let n = [
        z[0] - along * a[0],
        z[1] - along * a[1],
        z[2] - along * a[2],
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len > 1e-9 {
        ([n[0] / len, n[1] / len, n[2] / len], false)
    } else {
        (z, false)
    }
}

/// What the object did after its held frames, near where it was held (within `reach_m`).
fn movement(e: &TrialEvidence, reach_m: f64) -> Movement {
    let start = e
        .frames
        .iter()
        .position(|f| f.index == e.prompt_frame)
        .unwrap_or(0);
    let mut turned: f64 = 0.0;
    let mut last_near = 0usize;
    let after = e.frames.iter().skip(start + e.still_frames);
    let mut seen_after = false;
    for f in after {
        seen_after = true;
        let near: Vec<[f64; 3]> = f
            .points_m
            .iter()
            .map(|p| p.map(f64::from))
            .filter(|p| dist(*p, e.held_centroid_m) <= reach_m)
            .collect();
        last_near = near.len();
        if near.len() * 2 >= e.held_masked_points
            && let Some(a) = principal_axis(&near)
        {
            turned = turned.max(angle_deg(a.dir, e.held_axis));
        }
    }
    if seen_after && last_near * 3 < e.held_masked_points {
        Movement::Dropped
    } else if turned > 20.0 {
        Movement::Turned(turned)
    } else {
        Movement::Stayed
    }
}

/// Why a trial was left out.
struct Refused(String);

impl From<ReadError> for Refused {
    fn from(e: ReadError) -> Self {
        Refused(e.to_string())
    }
}

/// Segments one trial and finds its held frames; `Err` says why it shows no held object.
fn read_trial(
    path: &Path,
    base: &ScoreConfig,
    segmenters: &Segmenters,
    settings: &CalibrationSettings,
) -> Result<TrialEvidence, String> {
    let trial = Trial::open_input(path, DamagePolicy::Refuse, &base.input)
        .map_err(|e: ReadError| e.to_string())?;
    let k = trial.calibration;
    let window = base.markers.prompt_window_frames;
    let mut segmenter: Option<Box<dyn Segmenter>> = None;
    let mut looked = 0u32;
    let mut prompt_frame = None;
    let mut frames = Vec::new();
    let mut markers_px: Vec<[f64; 2]> = Vec::new();
    let mut first_depth: Option<Vec<u16>> = None;
    trial
        .for_each_frame(&mut |frame| -> Result<(), Refused> {
            let frame = exposure_normalised(frame);
            let mask = match segmenter.as_mut() {
                None => {
                    looked += 1;
                    let prompts = match find_prompts(&frame, k.width, k.height) {
                        Ok(p) => p,
                        Err(MarkerError::NoneFound) if looked < window => return Ok(()),
                        Err(MarkerError::NoneFound) => {
                            return Err(Refused(format!(
                                "no red and green marker in its first {window} frames: no object \
                             in view (is the camera pointed at the fingertips?)"
                            )));
                        }
                        Err(e) => return Err(Refused(e.to_string())),
                    };
                    let mut s = segmenters
                        .make(&k, &base.fingertip_box, trial.color_readout_ms())
                        .map_err(|e| Refused(e.to_string()))?;
                    let m = s
                        .prompt(&frame, &prompts)
                        .map_err(|e| Refused(e.to_string()))?;
                    segmenter = Some(s);
                    prompt_frame = Some(frame.index);
                    markers_px = prompts;
                    first_depth = Some(frame.depth_mm.clone());
                    m
                }
                Some(s) => s.propagate(&frame).map_err(|e| Refused(e.to_string()))?,
            };
            let seg = SegmentedFrame::new(&frame, &mask);
            let cloud = segmented_cloud(&seg, &k, &EVERYWHERE);
            frames.push(FramePoints {
                index: frame.index,
                time_ns: frame.time_ns,
                points_m: cloud.kept_m.iter().map(|p| p.map(|v| v as f32)).collect(),
            });
            Ok(())
        })
        .map_err(|e| e.0)?;
    let prompt_frame = prompt_frame.ok_or_else(|| {
        format!("no red and green marker in its first {window} frames: no object in view")
    })?;
    // The held frames: from the prompt frame while the cloud stays where it was.
    let clouds: Vec<Vec<[f64; 3]>> = frames
        .iter()
        .map(|f| f.points_m.iter().map(|p| p.map(f64::from)).collect())
        .collect();
    let first = principal_axis(&clouds[0]).ok_or_else(|| {
        format!(
            "its prompt frame {prompt_frame} shows {} masked points with depth and no object \
             axis: the object is not held in view",
            clouds[0].len()
        )
    })?;
    let mut still = 1;
    let mut moved_by = None;
    for c in clouds.iter().skip(1) {
        let Some(a) = principal_axis(c) else {
            moved_by = Some("its axis was lost".to_string());
            break;
        };
        let shift = dist(a.centroid_m, first.centroid_m);
        let turn = angle_deg(a.dir, first.dir);
        if shift > settings.still_tolerance_m
            || turn > settings.still_tolerance_deg
            || c.len() * 2 < clouds[0].len()
        {
            moved_by = Some(format!(
                "it moved {:.0} mm and turned {turn:.0} degrees by frame {}",
                shift * 1e3,
                prompt_frame + still as u32
            ));
            break;
        }
        still += 1;
    }
    if still < settings.min_still_frames {
        return Err(format!(
            "the object is not held still: {} (it must stay still for {} frames from the \
             prompt frame {prompt_frame}: grasp it and hold it still for half a second before \
             the spin)",
            moved_by.unwrap_or_default(),
            settings.min_still_frames
        ));
    }
    let held: Vec<[f64; 3]> = clouds[..still].iter().flatten().copied().collect();
    let held_masked_points = median(&clouds[..still].iter().map(Vec::len).collect::<Vec<_>>());
    if held_masked_points < settings.min_held_points {
        return Err(format!(
            "the held object shows only {held_masked_points} masked points with depth (at least \
             {} needed): too far, too small or without depth readings",
            settings.min_held_points
        ));
    }
    let axis = principal_axis(&held).unwrap_or(first);
    let mut dists: Vec<f64> = held.iter().map(|p| dist(*p, axis.centroid_m)).collect();
    dists.sort_by(f64::total_cmp);
    let reach_m = dists[(dists.len() * 99 / 100).min(dists.len() - 1)];
    let markers_m = marker_points(&markers_px, first_depth.as_deref().unwrap_or(&[]), &k);
    Ok(TrialEvidence {
        path: path.to_path_buf(),
        intrinsics: k,
        prompt_frame,
        still_frames: still,
        held_centroid_m: axis.centroid_m,
        held_axis: axis.dir,
        reach_m,
        markers_m,
        held_masked_points,
        held_points_in_box: 0,
        dropped_points_in_box: None,
        movement: Movement::Stayed,
        frames,
    })
}

/// The markers' centres back-projected through the median depth around them (a 5x5 window).
fn marker_points(
    markers_px: &[[f64; 2]],
    depth_mm: &[u16],
    k: &Intrinsics,
) -> [Option<[f64; 3]>; 2] {
    let w = k.width as i64;
    let h = k.height as i64;
    let at = |px: [f64; 2]| -> Option<[f64; 3]> {
        let (u, v) = (px[0].floor() as i64, px[1].floor() as i64);
        let mut d: Vec<u16> = Vec::new();
        for dv in -2..=2 {
            for du in -2..=2 {
                let (x, y) = (u + du, v + dv);
                if x >= 0 && y >= 0 && x < w && y < h {
                    let z = depth_mm.get((y * w + x) as usize).copied().unwrap_or(0);
                    if z > 0 {
                        d.push(z);
                    }
                }
            }
        }
        d.sort_unstable();
        let z = f64::from(*d.get(d.len() / 2)?) * 1e-3;
        Some([(px[0] - k.cx) * z / k.fx, (px[1] - k.cy) * z / k.fy, z])
    };
    [
        markers_px.first().and_then(|p| at(*p)),
        markers_px.get(1).and_then(|p| at(*p)),
    ]
}

/// What was found and why, for the terminal (and the written file's header).
pub fn describe(c: &Calibration) -> String {
    let mut s = String::new();
    for e in &c.trials {
        let k = e.intrinsics;
        let moved = match e.movement {
            Movement::Turned(d) => format!("then turned {d:.0} degrees"),
            Movement::Dropped => match e.dropped_points_in_box {
                Some(d) => format!("then dropped ({d} points in the box after)"),
                None => "then dropped".to_string(),
            },
            Movement::Stayed => "then stayed".to_string(),
        };
        let m = |p: Option<[f64; 3]>| {
            p.map_or("not found".to_string(), |p| {
                format!("({:.3}, {:.3}, {:.3}) m", p[0], p[1], p[2])
            })
        };
        s += &format!(
            "{}: {}x{}, held still for {} frames from frame {} at ({:.3}, {:.3}, {:.3}) m, \
             reach {:.3} m, {} masked points ({} in the box), red marker {}, green {}; {moved}\n",
            e.path.display(),
            k.width,
            k.height,
            e.still_frames,
            e.prompt_frame,
            e.held_centroid_m[0],
            e.held_centroid_m[1],
            e.held_centroid_m[2],
            e.reach_m,
            e.held_masked_points,
            e.held_points_in_box,
            m(e.markers_m[0]),
            m(e.markers_m[1]),
        );
    }
    for (p, why) in &c.skipped {
        s += &format!("{}: left out: {why}\n", p.display());
    }
    let n = c.spin_normal;
    s += &format!(
        "fingertips at ({:.3}, {:.3}, {:.3}) m in the camera frame; the object turns about \
         ({:.2}, {:.2}, {:.2}) ({}); reach {:.3} m\n",
        c.fingertips_m[0],
        c.fingertips_m[1],
        c.fingertips_m[2],
        n[0],
        n[1],
        n[2],
        if c.plane_seen {
            "seen in the spins"
        } else {
            "no spin seen: assumed to face the camera"
        },
        c.reach_m
    );
    let b = c.config.fingertip_box;
    s += &format!(
        "fingertip_box: min {:?} max {:?} m (the default: {:?} {:?})\n",
        b.min_m,
        b.max_m,
        FingertipBox::default().min_m,
        FingertipBox::default().max_m
    );
    let held_low = c
        .trials
        .iter()
        .map(|e| e.held_points_in_box)
        .min()
        .unwrap_or(0);
    s += &format!(
        "n_points: {} (from the fewest points a held frame keeps in that box, {held_low}; \
         the default: {})\n",
        c.config.n_points,
        ScoreConfig::default().n_points
    );
    s
}

/// The calibrated config as TOML, with a header saying what it was found from.
pub fn to_toml(c: &Calibration) -> Result<String, toml::ser::Error> {
    let body = toml::to_string(&c.config)?;
    let header: String = describe(c).lines().map(|l| format!("# {l}\n")).collect();
    Ok(format!(
        "# Scoring settings found by `softspin calibrate` from {} bring-up trial(s); use them \
         with `softspin score --config`.\n{header}\n{body}",
        c.trials.len()
    ))
}
