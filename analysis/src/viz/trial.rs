//! One trial as a Rerun recording: colour and depth frames under the camera's pinhole, the
//! detected markers, the mask over the colour frame, the segmented and box-filtered clouds,
//! the fingertip box and the PCA axis in 3D, theta_z, points and the running reward as
//! plots, servo commands and the arm pose, and on simulated trials the ground truth beside
//! the estimates. The estimates come from [`score_frames_observed`], the loop `softspin
//! score` runs, so the plotted values equal the scoring tables'.

use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

use rerun::{RecordingStream, TimeColumn};

use super::paths::*;
use super::topics::{Pose, ServoSample, TrialTopics, read_topics};
use super::{VizError, rerun_err};
use crate::score::batch::Segmenters;
use crate::score::cache;
use crate::score::cloud::segmented_cloud;
use crate::score::config::{FingertipBox, ScoreConfig};
use crate::score::markers::{Marker, find_prompt_frame};
use crate::score::orientation::marker_centroids;
use crate::score::pipeline::{FrameDetail, FrameGeometry, FrameRow, score_frames_observed};
use crate::score::reward::{FrameState, reward};
use crate::score::segmented::SegmentedFrame;
use softspin_schemas::camera::Intrinsics;
use softspin_trial::{Frame, Trial};

/// Half-length of the drawn axis arrows, metres.
const AXIS_HALF_M: f32 = 0.07;
/// Class ids of the segmentation images.
const CLASS_ESTIMATE: u8 = 1;
const CLASS_TRUTH: u8 = 2;

const GREY: [u8; 3] = [150, 150, 150];
const ORANGE: [u8; 3] = [255, 140, 0];
const RED: [u8; 3] = [230, 40, 40];
const GREEN: [u8; 3] = [40, 200, 60];
const BLUE: [u8; 3] = [60, 130, 255];
const PURPLE: [u8; 3] = [170, 90, 220];

/// What was logged for a trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialView {
    /// Trial id (metadata, or the file stem).
    pub trial_id: String,
    /// Frames logged.
    pub frames: usize,
    /// Reward, when scoring succeeded.
    pub reward: Option<f64>,
    /// Success label, when scoring succeeded.
    pub success: Option<bool>,
    /// Why scoring failed (the frames are still logged).
    pub score_error: Option<String>,
    /// Ground truth was present (simulated rig).
    pub has_truth: bool,
    /// The masks came from `softspin score`'s segment cache (no segmentation ran).
    pub masks_from_cache: bool,
}

/// Most points drawn per cloud and frame; a larger cloud (a segmenter gone wrong) is drawn
/// evenly subsampled, while the plotted counts stay exact.
pub const MAX_DRAWN_POINTS: usize = 20_000;

/// Every `ceil(len / MAX_DRAWN_POINTS)`-th point.
fn drawn(points: &[[f64; 3]]) -> impl Iterator<Item = [f32; 3]> + '_ {
    let step = points.len().div_ceil(MAX_DRAWN_POINTS).max(1);
    points.iter().step_by(step).map(|p| f32x3(*p))
}

/// The trial's segmented frames from `softspin score`'s segment cache in `dir`, when it holds
/// this file's frames for this segmenter (read only: viz never writes the cache).
fn cached_segments(
    dir: &Path,
    path: &Path,
    trial: &Trial,
    segmenters: &Segmenters,
) -> Option<Vec<SegmentedFrame>> {
    if !dir.is_dir() {
        return None;
    }
    let id = segmenters.id().ok()?;
    let hash =
        cache::known_content_hash(dir, path).unwrap_or_else(|| cache::sha256_hex(trial.bytes()));
    // A damaged entry is not used here; `softspin score` reports and rewrites it.
    let (header, segs) = cache::load(dir, &cache::cache_key(&hash, &id)).ok()??;
    (header.segmenter == id && header.content_sha256 == hash && !segs.is_empty()).then_some(segs)
}

fn rgb(c: [u8; 3]) -> rerun::Color {
    rerun::Color::from_rgb(c[0], c[1], c[2])
}

fn f32x3(p: [f64; 3]) -> [f32; 3] {
    [p[0] as f32, p[1] as f32, p[2] as f32]
}

fn set_frame_time(rec: &RecordingStream, index: u32, time_ns: u64) {
    rec.set_time_sequence(FRAME, i64::from(index));
    rec.set_time(TIME, Duration::from_nanos(time_ns));
}

/// Sets only the `time` timeline (data not tied to a camera frame).
fn set_time_only(rec: &RecordingStream, time_ns: u64) {
    rec.reset_time();
    rec.set_time(TIME, Duration::from_nanos(time_ns));
}

/// A scalar series sent as columns: times, optional frame indices, values.
fn send_series(
    rec: &RecordingStream,
    entity: &str,
    times_ns: &[u64],
    frames: Option<&[u32]>,
    values: &[f64],
) -> Result<(), VizError> {
    if values.is_empty() {
        return Ok(());
    }
    let mut indexes = vec![TimeColumn::new_duration_nanos(
        TIME,
        times_ns.iter().map(|t| *t as i64),
    )];
    if let Some(f) = frames {
        indexes.push(TimeColumn::new_sequence(
            FRAME,
            f.iter().map(|i| i64::from(*i)),
        ));
    }
    let columns = rerun::Scalars::new(values.iter().copied())
        .columns_of_unit_batches()
        .map_err(rerun_err)?;
    rec.send_columns(entity, indexes, columns)
        .map_err(rerun_err)
}

/// The style of a plotted series (static).
fn style(
    rec: &RecordingStream,
    entity: &str,
    name: &str,
    color: [u8; 3],
    step: bool,
) -> Result<(), VizError> {
    let mut s = rerun::SeriesLines::new()
        .with_names([name])
        .with_colors([rgb(color)])
        .with_widths([2.0]);
    if step {
        s = s.with_interpolation_mode(rerun::components::InterpolationMode::StepAfter);
    }
    rec.log_static(entity, &s).map_err(rerun_err)
}

/// The camera, pinhole, classes, box and series styles.
fn log_static(
    rec: &RecordingStream,
    k: &Intrinsics,
    topics: &TrialTopics,
    config: &ScoreConfig,
) -> Result<(), VizError> {
    rec.log_static(WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
        .map_err(rerun_err)?;
    rec.log_static(
        WORLD,
        &rerun::AnnotationContext::new([
            (
                0,
                "background",
                rerun::Rgba32::from_unmultiplied_rgba(0, 0, 0, 0),
            ),
            (
                u16::from(CLASS_ESTIMATE),
                "object (segmenter)",
                rerun::Rgba32::from_rgb(ORANGE[0], ORANGE[1], ORANGE[2]),
            ),
            (
                u16::from(CLASS_TRUTH),
                "object (ground truth)",
                rerun::Rgba32::from_rgb(BLUE[0], BLUE[1], BLUE[2]),
            ),
        ]),
    )
    .map_err(rerun_err)?;
    let cam = topics.camera_in_world.unwrap_or(Pose {
        translation_m: [0.0; 3],
        rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
    });
    let q = cam.rotation_xyzw;
    rec.log_static(
        CAMERA,
        &rerun::Transform3D::from_translation_rotation(
            f32x3(cam.translation_m),
            rerun::Quaternion::from_xyzw([q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32]),
        ),
    )
    .map_err(rerun_err)?;
    rec.log_static(
        IMAGE,
        &rerun::Pinhole::from_focal_length_and_resolution(
            [k.fx as f32, k.fy as f32],
            [k.width as f32, k.height as f32],
        )
        .with_principal_point([k.cx as f32, k.cy as f32])
        .with_image_plane_distance(0.12),
    )
    .map_err(rerun_err)?;
    let b = config.fingertip_box;
    let size = [
        (b.max_m[0] - b.min_m[0]) as f32,
        (b.max_m[1] - b.min_m[1]) as f32,
        (b.max_m[2] - b.min_m[2]) as f32,
    ];
    rec.log_static(
        FINGERTIP_BOX,
        &rerun::Boxes3D::from_mins_and_sizes([f32x3(b.min_m)], [size])
            .with_colors([rgb(PURPLE)])
            .with_labels(["fingertip box"]),
    )
    .map_err(rerun_err)?;
    rec.log_static(ARM, &rerun::TransformAxes3D::new(0.05))
        .map_err(rerun_err)?;
    style(rec, THETA_Z, "theta_z (estimate)", ORANGE, false)?;
    style(rec, THETA_Z_UNWRAPPED, "unwrapped (estimate)", RED, false)?;
    style(
        rec,
        THETA_Z_UNWRAPPED_TRUTH,
        "unwrapped (truth)",
        BLUE,
        false,
    )?;
    style(rec, POINTS, "points in the box", ORANGE, false)?;
    style(rec, POINTS_THRESHOLD, "n (held above)", GREY, false)?;
    style(rec, HELD, "held (estimate)", ORANGE, true)?;
    style(rec, HELD_TRUTH, "supported (truth)", BLUE, true)?;
    style(rec, REWARD, "reward so far", RED, false)?;
    style(rec, R_ROT, "r_rot so far (turns)", GREEN, false)?;
    style(rec, P_FALL, "p_fall so far", GREY, false)?;
    Ok(())
}

/// Everything of one frame the pipeline computed: its mask, the marker pixels seen in it,
/// the segmented and kept clouds and the axis (`seg` is the frame reduced to its mask).
pub(super) fn log_segmented(
    rec: &RecordingStream,
    k: &Intrinsics,
    seg: &SegmentedFrame,
    geometry: &FrameGeometry,
) -> Result<(), VizError> {
    set_frame_time(rec, seg.index, seg.time_ns);
    let res = [k.width, k.height];
    let mut mask = vec![0_u8; (k.width * k.height) as usize];
    for &i in &seg.pixels {
        if let Some(m) = mask.get_mut(i as usize) {
            *m = CLASS_ESTIMATE;
        }
    }
    rec.log(
        MASK,
        &rerun::SegmentationImage::new(
            mask,
            rerun::ImageFormat::segmentation(res, rerun::ChannelDatatype::U8),
        )
        .with_opacity(0.45)
        .with_draw_order(2.0),
    )
    .map_err(rerun_err)?;
    let (red, green) = marker_centroids(seg, k.width);
    let seen: Vec<([f32; 2], [u8; 3], &str)> = [(red, RED, "red"), (green, GREEN, "green")]
        .into_iter()
        .filter_map(|(p, c, l)| p.map(|p| ([p[0] as f32, p[1] as f32], c, l)))
        .collect();
    rec.log(
        MARKERS_SEEN,
        &rerun::Points2D::new(seen.iter().map(|s| s.0))
            .with_colors(seen.iter().map(|s| rgb(s.1)))
            .with_labels(seen.iter().map(|s| s.2))
            .with_radii([4.0])
            .with_draw_order(4.0),
    )
    .map_err(rerun_err)?;
    // The segmented cloud: the same back-projection with a box that keeps everything.
    let unbounded = FingertipBox {
        min_m: [f64::NEG_INFINITY; 3],
        max_m: [f64::INFINITY; 3],
    };
    let segmented = segmented_cloud(seg, k, &unbounded);
    rec.log(
        SEGMENTED,
        &rerun::Points3D::new(drawn(&segmented.kept_m))
            .with_colors([rgb(GREY)])
            .with_radii([0.0008]),
    )
    .map_err(rerun_err)?;
    rec.log(
        KEPT,
        &rerun::Points3D::new(drawn(&geometry.cloud.kept_m))
            .with_colors([rgb(ORANGE)])
            .with_radii([0.001]),
    )
    .map_err(rerun_err)?;
    match (geometry.axis, geometry.dir) {
        (Some(axis), Some(dir)) => {
            let v = f32x3(dir).map(|x| x * 2.0 * AXIS_HALF_M);
            let c = f32x3(axis.centroid_m);
            let origin = [c[0] - v[0] / 2.0, c[1] - v[1] / 2.0, c[2] - v[2] / 2.0];
            rec.log(
                AXIS,
                &rerun::Arrows3D::from_vectors([v])
                    .with_origins([origin])
                    .with_colors([rgb(RED)])
                    .with_radii([0.002])
                    .with_labels(["PCA axis (red to green)"]),
            )
            .map_err(rerun_err)?;
        }
        _ => rec.log(AXIS, &rerun::Clear::flat()).map_err(rerun_err)?,
    }
    Ok(())
}

/// JPEG quality of the colour frames in a trial's `.rrd` (4:4:4 chroma at 90 and above).
pub const RRD_JPEG_QUALITY: u8 = 90;

/// One frame's colour as JPEG (Rerun's `EncodedImage`: the `.rrd` holds a tenth of the raw
/// pixels) and depth as `DepthImage` (16-bit millimetres, moved into the recording with no
/// copy).
pub(super) fn log_image(rec: &RecordingStream, k: &Intrinsics, f: Frame) -> Result<(), VizError> {
    set_frame_time(rec, f.index, f.time_ns);
    let jpeg = encode_jpeg(&f.rgb, k.width, k.height)?;
    rec.log(
        RGB,
        &rerun::EncodedImage::from_file_contents(jpeg)
            .with_media_type(rerun::components::MediaType::JPEG),
    )
    .map_err(rerun_err)?;
    // 16-bit depth in native (little-endian) order, as Rerun reads it.
    let depth = rerun::external::arrow::buffer::Buffer::from_vec(f.depth_mm);
    rec.log(
        DEPTH,
        &rerun::DepthImage::from_gray16(rerun::datatypes::Blob::from(depth), [k.width, k.height])
            .with_meter(1000.0),
    )
    .map_err(rerun_err)
}

/// An `rgb8` frame as a baseline JPEG of [`RRD_JPEG_QUALITY`].
fn encode_jpeg(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, VizError> {
    let fail = |message: String| {
        VizError::Message(format!("cannot encode a colour frame as JPEG: {message}"))
    };
    let (Ok(w), Ok(h)) = (u16::try_from(width), u16::try_from(height)) else {
        return Err(fail(format!("{width}x{height} is too large for JPEG")));
    };
    let mut out = Vec::with_capacity(rgb.len() / 8);
    jpeg_encoder::Encoder::new(&mut out, RRD_JPEG_QUALITY)
        .encode(rgb, w, h, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| fail(e.to_string()))?;
    Ok(out)
}

pub(super) fn log_markers(rec: &RecordingStream, first: &Frame, found: &[Option<Marker>; 2]) {
    set_frame_time(rec, first.index, first.time_ns);
    let m: Vec<(&Marker, _, &str)> = [
        (&found[0], RED, "red prompt (frame 0)"),
        (&found[1], GREEN, "green prompt (frame 0)"),
    ]
    .into_iter()
    .filter_map(|(m, c, l)| m.as_ref().map(|m| (m, c, l)))
    .collect();
    // A failure here only loses the overlay; the frames are logged regardless.
    let _ = rec.log(
        MARKERS,
        &rerun::Points2D::new(
            m.iter()
                .map(|(k, _, _)| [k.center_px[0] as f32, k.center_px[1] as f32]),
        )
        .with_radii(m.iter().map(|(k, _, _)| k.radius_px as f32))
        .with_colors(m.iter().map(|(_, c, _)| rgb(*c)))
        .with_labels(m.iter().map(|(_, _, l)| *l))
        .with_draw_order(3.0),
    );
}

/// The per-frame scalars, from the scoring rows.
pub(super) fn log_scalars(
    rec: &RecordingStream,
    rows: &[FrameRow],
    times_ns: &[u64],
    config: &ScoreConfig,
) -> Result<(), VizError> {
    let frames: Vec<u32> = rows.iter().map(|r| r.frame).collect();
    let pick = |f: &dyn Fn(&FrameRow) -> Option<f64>| {
        let mut t = Vec::new();
        let mut i = Vec::new();
        let mut v = Vec::new();
        for (r, time) in rows.iter().zip(times_ns) {
            if let Some(x) = f(r) {
                t.push(*time);
                i.push(r.frame);
                v.push(x);
            }
        }
        (t, i, v)
    };
    let (t, i, v) = pick(&|r| r.theta_rad.map(|th| th.2));
    send_series(rec, THETA_Z, &t, Some(&i), &v)?;
    let (t, i, v) = pick(&|r| r.theta_z_unwrapped_rad);
    send_series(rec, THETA_Z_UNWRAPPED, &t, Some(&i), &v)?;
    let points: Vec<f64> = rows.iter().map(|r| r.points as f64).collect();
    send_series(rec, POINTS, times_ns, Some(&frames), &points)?;
    let n = vec![config.n_points as f64; rows.len()];
    send_series(rec, POINTS_THRESHOLD, times_ns, Some(&frames), &n)?;
    let held: Vec<f64> = rows.iter().map(|r| f64::from(u8::from(r.held))).collect();
    send_series(rec, HELD, times_ns, Some(&frames), &held)?;
    // The objective over the frames so far; the last value is the trial's.
    let states: Vec<FrameState> = rows
        .iter()
        .map(|r| FrameState {
            held: r.held,
            theta_z_rad: r.theta_rad.map(|t| t.2),
        })
        .collect();
    let (mut rw, mut rr, mut pf) = (Vec::new(), Vec::new(), Vec::new());
    for end in 1..=states.len() {
        let terms = reward(&states[..end], config.lambda, config.success_min_turns);
        rw.push(terms.reward);
        rr.push(terms.r_rot);
        pf.push(terms.p_fall);
    }
    send_series(rec, REWARD, times_ns, Some(&frames), &rw)?;
    send_series(rec, R_ROT, times_ns, Some(&frames), &rr)?;
    send_series(rec, P_FALL, times_ns, Some(&frames), &pf)
}

/// Servo goals and readings, one series per servo.
fn log_servos(
    rec: &RecordingStream,
    root: &str,
    samples: &[ServoSample],
    step: bool,
) -> Result<(), VizError> {
    let mut by_servo: HashMap<(u32, String), (Vec<u64>, Vec<f64>)> = HashMap::new();
    for s in samples {
        let e = by_servo.entry((s.servo_id, s.finger.clone())).or_default();
        e.0.push(s.time_ns);
        e.1.push(s.deg);
    }
    let mut keys: Vec<_> = by_servo.keys().cloned().collect();
    keys.sort();
    let palette = [RED, ORANGE, GREEN, [20, 140, 60], BLUE, PURPLE];
    for (id, finger) in keys {
        let entity = format!("{root}/{finger}_s{id}");
        let kind = if step { "goal" } else { "position" };
        let color = palette[id as usize % palette.len()];
        style(rec, &entity, &format!("{finger} s{id} {kind}"), color, step)?;
        if let Some((t, v)) = by_servo.get(&(id, finger.clone())) {
            send_series(rec, &entity, t, None, v)?;
        }
    }
    Ok(())
}

/// Arm pose, phases and the ground truth.
pub(super) fn log_topics(
    rec: &RecordingStream,
    topics: &TrialTopics,
    k: &Intrinsics,
    frame_of_time: &HashMap<u64, u32>,
) -> Result<(), VizError> {
    for (t, pose) in &topics.arm {
        set_time_only(rec, *t);
        let q = pose.rotation_xyzw;
        rec.log(
            ARM,
            &rerun::Transform3D::from_translation_rotation(
                f32x3(pose.translation_m),
                rerun::Quaternion::from_xyzw([q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32]),
            ),
        )
        .map_err(rerun_err)?;
    }
    for (t, phase, note) in &topics.phases {
        set_time_only(rec, *t);
        let text = if note.is_empty() {
            phase.clone()
        } else {
            format!("{phase}: {note}")
        };
        rec.log(PHASE, &rerun::TextLog::new(text))
            .map_err(rerun_err)?;
    }
    log_servos(rec, SERVO_COMMAND, &topics.servo_commands, true)?;
    log_servos(rec, SERVO_POSITION, &topics.servo_positions, false)?;

    let set_truth_time = |t: u64| match frame_of_time.get(&t) {
        Some(i) => set_frame_time(rec, *i, t),
        None => set_time_only(rec, t),
    };
    let pixels = (k.width * k.height) as usize;
    for (t, m) in &topics.truth_masks {
        let Some(mask) =
            softspin_schemas::mask_runs::decode_mask_runs(&m.runs, (m.width * m.height) as usize)
        else {
            continue;
        };
        if mask.len() != pixels {
            continue;
        }
        set_truth_time(*t);
        let ids: Vec<u8> = mask
            .iter()
            .map(|b| if *b { CLASS_TRUTH } else { 0 })
            .collect();
        rec.log(
            TRUTH_MASK,
            &rerun::SegmentationImage::new(
                ids,
                rerun::ImageFormat::segmentation([k.width, k.height], rerun::ChannelDatatype::U8),
            )
            .with_opacity(0.45)
            .with_draw_order(1.5),
        )
        .map_err(rerun_err)?;
    }
    let (mut tt, mut ti, mut tv, mut th) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut all_framed = true;
    for f in &topics.truth {
        set_truth_time(f.time_ns);
        let s = &f.state;
        rec.log(
            TRUTH_MARKERS,
            &rerun::Points2D::new([
                [s.red_u_px as f32, s.red_v_px as f32],
                [s.green_u_px as f32, s.green_v_px as f32],
            ])
            .with_colors([rgb(RED), rgb(GREEN)])
            .with_radii([2.0])
            .with_labels(["red (truth)", "green (truth)"])
            .with_draw_order(5.0),
        )
        .map_err(rerun_err)?;
        if let Some(p) = &s.camera_from_object {
            let pose = Pose {
                translation_m: p.position.as_ref().map_or([0.0; 3], |v| [v.x, v.y, v.z]),
                rotation_xyzw: p
                    .orientation
                    .as_ref()
                    .map_or([0.0, 0.0, 0.0, 1.0], |q| [q.x, q.y, q.z, q.w]),
            };
            let v = f32x3(pose.rotate([1.0, 0.0, 0.0])).map(|x| x * 2.0 * AXIS_HALF_M);
            let c = f32x3(pose.translation_m);
            rec.log(
                TRUTH_AXIS,
                &rerun::Arrows3D::from_vectors([v])
                    .with_origins([[c[0] - v[0] / 2.0, c[1] - v[1] / 2.0, c[2] - v[2] / 2.0]])
                    .with_colors([rgb(BLUE)])
                    .with_radii([0.0015])
                    .with_labels(["object axis (truth)"]),
            )
            .map_err(rerun_err)?;
        }
        tt.push(f.time_ns);
        match frame_of_time.get(&f.time_ns) {
            Some(i) => ti.push(*i),
            None => all_framed = false,
        }
        tv.push(s.theta_z_unwrapped_rad);
        th.push(f64::from(u8::from(s.supported)));
    }
    let frames = all_framed.then_some(ti.as_slice());
    send_series(rec, THETA_Z_UNWRAPPED_TRUTH, &tt, frames, &tv)?;
    send_series(rec, HELD_TRUTH, &tt, frames, &th)
}

fn summary_markdown(
    path: &Path,
    trial: &Trial,
    view: &TrialView,
    score: Option<&crate::score::reward::RewardTerms>,
    topics: &TrialTopics,
    config: &ScoreConfig,
) -> String {
    let mut s = format!("# Trial {}\n\n`{}`\n\n", view.trial_id, path.display());
    if let Some(m) = &trial.metadata {
        s += &format!(
            "- object **{}**, campaign {}, generation {}, candidate {}\n- rig {}, seed {}, {} frames at {} fps, {} dropped{}\n",
            m.object,
            m.campaign,
            m.generation,
            m.candidate_id,
            m.rig,
            m.seed,
            m.frame_count,
            m.fps,
            m.dropped_frames,
            if m.complete { "" } else { " (unfinished)" }
        );
        if let Some(a) = &m.action {
            let deltas: Vec<String> = a
                .servo_deltas_deg
                .iter()
                .map(|v| format!("{v:.1}"))
                .collect();
            s += &format!(
                "- action: s = [{}] deg, d = {:.3} s, g = {:.1} mm\n",
                deltas.join(", "),
                a.catch_delay_secs,
                a.grasp_offset_mm
            );
        }
    }
    s += "\n## Score (as `softspin score`)\n\n";
    match (score, &view.score_error) {
        (Some(t), _) => {
            s += &format!(
                "- reward **{:.3}** = r_rot {:.3} turns - {} x p_fall {:.3}\n- success: **{}** (at least {} turns and held at the end)\n",
                t.reward,
                t.r_rot,
                config.lambda,
                t.p_fall,
                if t.success { "yes" } else { "no" },
                config.success_min_turns
            );
        }
        (None, Some(e)) => s += &format!("- scoring failed: {e}\n"),
        (None, None) => s += "- not scored\n",
    }
    if let Some(o) = &topics.outcome {
        s += &format!(
            "\n## Ground truth (simulator)\n\n- rotation {:.3} turns ({:.3} while held), {}\n- success: **{}**\n",
            o.total_rotation_turns,
            o.held_rotation_turns,
            if o.dropped {
                format!("dropped at {:.2} s", o.drop_time_secs)
            } else {
                "not dropped".to_string()
            },
            if o.success { "yes" } else { "no" }
        );
    }
    s
}

/// Logs the trial at `path` to `rec`, its layout first. Frames are logged even when scoring
/// fails (no markers, a segmenter error): the failure is then in the summary and in
/// [`TrialView::score_error`].
pub fn log_trial(
    rec: &RecordingStream,
    path: &Path,
    config: &ScoreConfig,
    segmenters: &Segmenters,
    cache: Option<&Path>,
) -> Result<TrialView, VizError> {
    log_trial_every(rec, path, config, segmenters, cache, 1)
}

/// [`log_trial`] with the images, masks and clouds of every `frame_every`-th frame only (the
/// plots keep every frame): a live view sent at a lower rate than the camera's. A trial in
/// `cache` is drawn from its cached segmentation with its frames streamed one at a time
/// ([`super::streamed`]); another is decoded whole and scored here.
pub fn log_trial_every(
    rec: &RecordingStream,
    path: &Path,
    config: &ScoreConfig,
    segmenters: &Segmenters,
    cache: Option<&Path>,
    frame_every: u32,
) -> Result<TrialView, VizError> {
    let frame_every = frame_every.max(1);
    // The other topics are decoded on a second thread while the file is opened.
    let (trial, topics) = std::thread::scope(|s| {
        let topics = s.spawn(|| read_topics(path));
        let trial = Trial::open(path);
        let topics = topics.join().unwrap_or_else(|_| {
            Err(VizError::Input {
                path: path.into(),
                message: "reading the topics failed".into(),
            })
        });
        (trial, topics)
    });
    // The reader's messages name the file and the fix already.
    let trial = trial.map_err(|e| VizError::Message(e.to_string()))?;
    let topics = topics?;
    // Masks as `softspin score` got them: from its segment cache when it holds this trial.
    if let Some(segs) = cache.and_then(|dir| cached_segments(dir, path, &trial, segmenters)) {
        return super::streamed::log_cached(
            rec,
            &super::streamed::Cached {
                path,
                trial: &trial,
                topics: &topics,
                config,
                frame_every,
            },
            segs,
        );
    }
    let frames = trial
        .frames()
        .map_err(|e| VizError::Message(e.to_string()))?;
    if frames.is_empty() {
        return Err(VizError::Input {
            path: path.into(),
            message: "no complete colour and depth frame to show; record the trial again".into(),
        });
    }
    let k = trial.calibration;
    log_layout(rec, &k, &topics, config)?;

    let mut log_error: Option<VizError> = None;
    let mut on_frame = |d: &FrameDetail| {
        if log_error.is_none()
            && d.frame.index.is_multiple_of(frame_every)
            && let Err(e) = log_segmented(rec, &k, d.seg, d.geometry)
        {
            log_error = Some(e);
        }
    };
    // Markers found on the prompt frame (the first of the window where they are seen, its
    // exposure normalised) and the segmenter it makes, as in `softspin score`; one visible
    // marker is enough to prompt.
    let prompt = find_prompt_frame(
        &frames,
        k.width,
        k.height,
        config.markers.prompt_window_frames,
    );
    if let Ok(p) = &prompt {
        log_markers(rec, &frames[p.position], &p.markers);
    }
    let scored = prompt.map_err(|e| e.to_string()).and_then(|p| {
        let mut seg = segmenters
            .make(&k, &config.fingertip_box, trial.color_readout_ms())
            .map_err(|e| e.to_string())?;
        score_frames_observed(
            &frames[p.position..],
            &k,
            &p.prompts,
            seg.as_mut(),
            config,
            &mut on_frame,
        )
        .map_err(|e| e.to_string())
    });
    if let Some(e) = log_error {
        return Err(e);
    }
    let (score, score_error) = match scored {
        Ok(s) => (Some(s), None),
        Err(e) => (None, Some(e)),
    };
    let frame_of_time: HashMap<u64, u32> = frames.iter().map(|f| (f.time_ns, f.index)).collect();
    if let Some(s) = &score {
        // Each row at its own frame's time (the scoring starts at the prompt frame).
        let time_of: HashMap<u32, u64> = frames.iter().map(|f| (f.index, f.time_ns)).collect();
        let times_ns: Vec<u64> = s
            .rows
            .iter()
            .map(|r| {
                time_of
                    .get(&r.frame)
                    .copied()
                    .unwrap_or((r.time_secs * 1e9).round() as u64)
            })
            .collect();
        log_scalars(rec, &s.rows, &times_ns, config)?;
    }
    let frame_count = frames.len();
    for f in frames {
        if f.index.is_multiple_of(frame_every) {
            log_image(rec, &k, f)?;
        }
    }
    log_topics(rec, &topics, &k, &frame_of_time)?;
    let view = TrialView {
        trial_id: trial_id(path, &trial),
        frames: frame_count,
        reward: score.as_ref().map(|s| s.terms.reward),
        success: score.as_ref().map(|s| s.terms.success),
        score_error,
        has_truth: topics.has_truth(),
        masks_from_cache: false,
    };
    log_summary(
        rec,
        path,
        &trial,
        &view,
        score.as_ref().map(|s| &s.terms),
        &topics,
        config,
    )?;
    Ok(view)
}

/// The blueprint (the viewer takes one that precedes the data), then the static entities.
pub(super) fn log_layout(
    rec: &RecordingStream,
    k: &Intrinsics,
    topics: &TrialTopics,
    config: &ScoreConfig,
) -> Result<(), VizError> {
    super::send_blueprint(rec, &super::blueprint::trial(topics.has_truth()))?;
    log_static(rec, k, topics, config)
}

/// The trial's id: its metadata's, or the file stem.
pub(super) fn trial_id(path: &Path, trial: &Trial) -> String {
    trial.metadata.as_ref().map_or_else(
        || {
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        },
        |m| m.trial_id.clone(),
    )
}

/// The summary panel.
pub(super) fn log_summary(
    rec: &RecordingStream,
    path: &Path,
    trial: &Trial,
    view: &TrialView,
    terms: Option<&crate::score::reward::RewardTerms>,
    topics: &TrialTopics,
    config: &ScoreConfig,
) -> Result<(), VizError> {
    let md = summary_markdown(path, trial, view, terms, topics, config);
    rec.log_static(SUMMARY, &rerun::TextDocument::from_markdown(md))
        .map_err(rerun_err)
}
