//! `softspin calibrate --viz`: the calibrated fingertip box over every bring-up trial's
//! masked points (those it keeps and those it leaves out), frame by frame, with the default
//! box beside it for comparison and the axis the object turns about.

use std::path::{Path, PathBuf};

use super::paths::{CAMERA, FINGERTIP_BOX, FRAME, TIME};
use super::{Recordings, Target, VizError, output, rerun_err};
use crate::score::calibrate::Calibration;
use crate::score::config::FingertipBox;

/// Application id of a calibration's recording.
pub const CALIBRATION_APP_ID: &str = "softspin_calibration";
/// The default box, drawn for comparison.
pub const DEFAULT_BOX: &str = "world/camera/default_fingertip_box";
/// The held object's centroid and the axis it turns about.
pub const SPIN_AXIS: &str = "world/camera/spin_axis";

/// The entity of one trial's points (`inside` or `outside` the box).
pub fn trial_points(stem: &str, part: &str) -> String {
    format!("world/camera/trials/{stem}/{part}")
}

fn boxes(b: &FingertipBox, color: [u8; 3], label: &str) -> rerun::Boxes3D {
    let size = [0, 1, 2].map(|i| (b.max_m[i] - b.min_m[i]) as f32);
    rerun::Boxes3D::from_mins_and_sizes([b.min_m.map(|v| v as f32)], [size])
        .with_colors([rerun::Color::from_rgb(color[0], color[1], color[2])])
        .with_labels([label])
}

/// Writes the calibration's recording to `path` (atomically; an existing file softspin did
/// not write is kept unless `force`).
pub fn write_calibration(c: &Calibration, path: &Path, force: bool) -> Result<PathBuf, VizError> {
    output::check_target(path, force)?;
    let mut recs = Recordings::new(Target::File(path.to_path_buf()))?;
    let logged = log_calibration(&mut recs, c);
    let ok = logged.is_ok();
    let written = recs.finish(ok);
    logged?;
    written?.ok_or_else(|| VizError::Output {
        path: path.to_path_buf(),
        message: "nothing was written".into(),
    })
}

fn log_calibration(recs: &mut Recordings, c: &Calibration) -> Result<(), VizError> {
    let rec = recs.open(CALIBRATION_APP_ID)?;
    rec.log_static(CAMERA, &rerun::ViewCoordinates::RDF())
        .map_err(rerun_err)?;
    let b = c.config.fingertip_box;
    rec.log_static(FINGERTIP_BOX, &boxes(&b, [160, 60, 200], "calibrated box"))
        .map_err(rerun_err)?;
    rec.log_static(
        DEFAULT_BOX,
        &boxes(&FingertipBox::default(), [120, 120, 120], "default box"),
    )
    .map_err(rerun_err)?;
    let n = c.spin_normal.map(|v| (v * 0.1) as f32);
    rec.log_static(
        SPIN_AXIS,
        &rerun::Arrows3D::from_vectors([n])
            .with_origins([c.fingertips_m.map(|v| v as f32)])
            .with_labels(["spin axis"]),
    )
    .map_err(rerun_err)?;
    for e in &c.trials {
        let stem = e
            .path
            .file_stem()
            .map(|s| s.to_string_lossy().replace(['/', ' '], "_"))
            .unwrap_or_else(|| "trial".into());
        for f in &e.frames {
            rec.set_time_sequence(FRAME, i64::from(f.index));
            rec.set_time(TIME, std::time::Duration::from_nanos(f.time_ns));
            let (inside, outside): (Vec<[f32; 3]>, Vec<[f32; 3]>) = f
                .points_m
                .iter()
                .partition(|p| b.contains(p.map(f64::from)));
            rec.log(
                trial_points(&stem, "inside"),
                &rerun::Points3D::new(inside)
                    .with_colors([rerun::Color::from_rgb(240, 140, 30)])
                    .with_radii([0.001]),
            )
            .map_err(rerun_err)?;
            rec.log(
                trial_points(&stem, "outside"),
                &rerun::Points3D::new(outside)
                    .with_colors([rerun::Color::from_rgb(150, 150, 150)])
                    .with_radii([0.0008]),
            )
            .map_err(rerun_err)?;
        }
    }
    Ok(())
}
