//! Scoring settings, read from TOML; every field has a documented default.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use softspin_trial::InputTopics;

/// A box in the camera's optical frame, metres, that keeps the object's points near the
/// fingertips.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FingertipBox {
    /// `[x_min, y_min, z_min]`, metres.
    pub min_m: [f64; 3],
    /// `[x_max, y_max, z_max]`, metres.
    pub max_m: [f64; 3],
}

impl Default for FingertipBox {
    /// Around m3's tip on the rig (0.42 m in front of the camera, on its axis): the object's
    /// reach while held (+-0.2 m) and 4 cm in depth, which a dropped object leaves.
    fn default() -> Self {
        FingertipBox {
            min_m: [-0.2, -0.2, 0.38],
            max_m: [0.2, 0.2, 0.46],
        }
    }
}

impl FingertipBox {
    /// True when the point is inside.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.min_m[i] && p[i] <= self.max_m[i])
    }
}

/// The reward and labelling settings, and where a ROS 2 bag's frames are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScoreConfig {
    /// Weight of the fall penalty in `r = r_rot - lambda * p_fall` (paper: unpublished).
    pub lambda: f64,
    /// The object is held in a frame when more than `n` box-filtered points remain (paper:
    /// unpublished; a held pen 1 gives about 5200 on the simulated rig).
    pub n_points: usize,
    /// Rotation about the camera z axis that counts as a full turn for the success label,
    /// turns (the catch stops a full turn a little short of 360 degrees).
    pub success_min_turns: f64,
    /// The fingertip box.
    pub fingertip_box: FingertipBox,
    /// `[input]`: a ROS 2 bag's colour, depth and camera info topics, when they are not
    /// realsense-ros's (`color`, `depth`, `camera_info`; softspin's own trials ignore it).
    pub input: InputTopics,
    /// `[markers]`: where the segmenter's prompts are looked for.
    pub markers: MarkerSettings,
}

/// `[markers]`: the red and green markers that prompt the segmenter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MarkerSettings {
    /// The markers are looked for in the trial's first frames, at most this many: the first
    /// frame whose markers are found prompts, and scoring starts there (a camera's first
    /// frames may be too dark while its auto exposure settles). A trial with no marker in
    /// them is an error row. 15 frames: half a second at 30 fps.
    pub prompt_window_frames: u32,
}

impl Default for MarkerSettings {
    fn default() -> Self {
        MarkerSettings {
            prompt_window_frames: 15,
        }
    }
}

impl Default for ScoreConfig {
    fn default() -> Self {
        ScoreConfig {
            lambda: 1.0,
            n_points: 500,
            success_min_turns: 0.9,
            fingertip_box: FingertipBox::default(),
            input: InputTopics::default(),
            markers: MarkerSettings::default(),
        }
    }
}

/// Why a configuration file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Unreadable file.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// Config file.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// Bad TOML or an unknown key.
    #[error("config {path} is not valid: {source}")]
    Parse {
        /// Config file.
        path: PathBuf,
        /// What the parser said (line, column and key).
        #[source]
        source: toml::de::Error,
    },
    /// A value out of range.
    #[error("config {path}: {problem}")]
    Invalid {
        /// Config file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

impl ScoreConfig {
    /// Reads a TOML file; missing keys take their defaults.
    pub fn load(path: &Path) -> Result<ScoreConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.into(),
            source,
        })?;
        let c: ScoreConfig = toml::from_str(&text).map_err(|source| ConfigError::Parse {
            path: path.into(),
            source,
        })?;
        let invalid = |problem: String| ConfigError::Invalid {
            path: path.into(),
            problem,
        };
        if !(c.lambda.is_finite() && c.lambda >= 0.0) {
            return Err(invalid(format!("lambda = {} must be >= 0", c.lambda)));
        }
        if !(c.success_min_turns.is_finite() && c.success_min_turns > 0.0) {
            return Err(invalid(format!(
                "success_min_turns = {} must be > 0",
                c.success_min_turns
            )));
        }
        let b = &c.fingertip_box;
        if (0..3).any(|i| b.min_m[i].partial_cmp(&b.max_m[i]) != Some(std::cmp::Ordering::Less)) {
            return Err(invalid(format!(
                "fingertip_box min {:?} must be below max {:?}",
                b.min_m, b.max_m
            )));
        }
        if c.markers.prompt_window_frames == 0 {
            return Err(invalid(
                "[markers] prompt_window_frames = 0: at least the first frame must be looked at"
                    .into(),
            ));
        }
        Ok(c)
    }
}
