//! The full rig's camera, whichever kind the rig file names.

use std::path::Path;

use softspin_recorder::rig::Intrinsics;

use crate::camera::config::CameraConfig;
use crate::camera::realsense::{RealSense, find_device};
use crate::camera::realsense_stream::{RealSenseCamera, Source};
use crate::camera::replay::ReplayCamera;
use crate::full_rig::RealRigError;

/// The full rig's camera.
#[derive(Debug)]
pub enum CameraSource {
    /// `kind = "replay"`.
    Replay(ReplayCamera),
    /// `kind = "realsense"`: a camera or a RealSense recording through librealsense2.
    RealSense(Box<RealSenseCamera>),
}

impl CameraSource {
    /// Opens the camera `config` names; nothing on the rig moves.
    pub fn open(config: CameraConfig, rig_path: &Path) -> Result<CameraSource, RealRigError> {
        let fail = |reason: String| RealRigError::RealSense {
            path: rig_path.to_path_buf(),
            reason,
        };
        match config {
            CameraConfig::Replay {
                file,
                stop_after_frames,
            } => Ok(CameraSource::Replay(ReplayCamera::open(
                &file,
                stop_after_frames,
                rig_path,
            )?)),
            CameraConfig::RealSense {
                serial,
                library,
                recording,
                settle,
                stream,
            } => {
                let camera = match &recording {
                    Some(file) => {
                        let rs =
                            RealSense::load(library.as_deref()).map_err(|e| fail(e.to_string()))?;
                        RealSenseCamera::open_with(rs, Source::Recording { file }, stream)
                    }
                    None => {
                        let (rs, _) = find_device(&serial, library.as_deref()).map_err(fail)?;
                        RealSenseCamera::open_with(rs, Source::Device { serial: &serial }, stream)
                    }
                }
                .map_err(|e| fail(e.to_string()))?;
                let mut camera = camera;
                camera
                    .settle_with(settle)
                    .map_err(|e| fail(e.to_string()))?;
                Ok(CameraSource::RealSense(Box::new(camera)))
            }
        }
    }

    /// What it is, for the operator.
    pub fn describe(&self) -> String {
        match self {
            CameraSource::Replay(c) => format!(
                "replay camera playing {} ({} frames at {} fps)",
                c.file().display(),
                c.frame_count(),
                c.fps()
            ),
            CameraSource::RealSense(c) => {
                let k = c.intrinsics();
                format!(
                    "{}: colour and aligned depth at {}x{}, {} fps (fx {:.1}, fy {:.1}, cx \
                     {:.1}, cy {:.1}; depth scale {} m per unit, from the device)",
                    c.describe(),
                    k.width,
                    k.height,
                    c.fps(),
                    k.fx,
                    k.fy,
                    k.cx,
                    k.cy,
                    c.depth_scale_m()
                )
            }
        }
    }

    /// The aligned images' intrinsics.
    pub fn intrinsics(&self) -> Intrinsics {
        match self {
            CameraSource::Replay(c) => c.intrinsics(),
            CameraSource::RealSense(c) => c.intrinsics(),
        }
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        match self {
            CameraSource::Replay(c) => c.fps(),
            CameraSource::RealSense(c) => c.fps(),
        }
    }
}
