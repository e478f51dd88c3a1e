//! The simulated camera as a RealSense D435 sees the rig: colour integrated over its exposure
//! row by row (a rolling shutter), depth from the left stereo imager at its own time, invalid
//! where the right imager cannot see the point (the stereo shadow), flying pixels at depth
//! edges, noise by Intel's RMS formula in 1 mm units, aligned to colour as librealsense's
//! `align` does, YUYV 4:2:2 chroma, and the auto exposure settling in the first frames. Each
//! parameter's value and source: `SIMULATION.md`, "The D435 camera model".

use rayon::prelude::*;

use crate::exposure::ExposureWarmup;
use crate::render::{
    PreparedScene, noise_key, normal_from, render_exposure, standard_normals, uniform_draw,
};
use crate::scene::Scene;
use softspin_schemas::camera::Intrinsics;

/// A camera model that cannot be made as asked (`--camera`, `--camera-param`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraModelError {
    /// No camera model by that name.
    #[error("--camera {name:?}: the simulated rig has the cameras ideal and d435")]
    UnknownCamera {
        /// The name given.
        name: String,
    },
    /// Parameters given to the ideal camera.
    #[error("--camera-param {param}: the ideal camera has no parameters (use --camera d435)")]
    IdealHasNoParameters {
        /// The first parameter given.
        param: String,
    },
    /// No parameter by that name.
    #[error("--camera-param {param}: the d435 camera has no such parameter (it has {known})")]
    UnknownParameter {
        /// The name given.
        param: String,
        /// The parameters it has, comma-separated.
        known: String,
    },
    /// A count (pixels, frames) given as a fraction or out of bounds.
    #[error("--camera-param {param}={value}: must be a whole number")]
    NotWhole {
        /// The parameter.
        param: String,
        /// The value given.
        value: f64,
    },
    /// A value outside its range.
    #[error("--camera-param {param} = {value}: must be from {min} to {max}")]
    OutOfRange {
        /// The parameter.
        param: String,
        /// The value given (or set).
        value: f64,
        /// The smallest value allowed.
        min: f64,
        /// The largest value allowed.
        max: f64,
    },
}

/// Which camera the simulated rig renders with. The library's default is the ideal camera
/// (what test fixtures and benchmarks compare against); the command lines default to
/// [`DEFAULT_SIM_CAMERA`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum CameraModel {
    /// Colour and depth of one instant from one viewpoint, mild noise (every trial recorded
    /// before the camera models existed).
    #[default]
    Ideal,
    /// A RealSense D435 at 30 fps, with these parameters.
    D435(D435Params),
}

/// The camera `softspin-record run`, `softspin campaign`, `eval`, `table1` and the
/// benchmarks record the simulated rig with when no `--camera` is given: a D435, so that
/// trials look like a lab's.
pub const DEFAULT_SIM_CAMERA: &str = "d435";

impl CameraModel {
    /// The name trials' metadata and `--camera` use: `ideal` or `d435`.
    pub fn name(&self) -> &'static str {
        match self {
            CameraModel::Ideal => "ideal",
            CameraModel::D435(_) => "d435",
        }
    }

    /// The model `--camera NAME` and `--camera-param NAME=VALUE` describe; no name gives the
    /// library's default, the ideal camera (command lines pass [`DEFAULT_SIM_CAMERA`]).
    pub fn from_flags(
        name: Option<&str>,
        params: &[(String, f64)],
    ) -> Result<Self, CameraModelError> {
        let model = match name {
            None => CameraModel::default(),
            Some("ideal") => CameraModel::Ideal,
            Some("d435") => CameraModel::D435(D435Params::default()),
            Some(other) => {
                return Err(CameraModelError::UnknownCamera { name: other.into() });
            }
        };
        match model {
            CameraModel::Ideal if !params.is_empty() => {
                Err(CameraModelError::IdealHasNoParameters {
                    param: params[0].0.clone(),
                })
            }
            CameraModel::Ideal => Ok(model),
            CameraModel::D435(mut p) => {
                for (name, value) in params {
                    p.set(name, *value)?;
                }
                p.validate()?;
                Ok(CameraModel::D435(p))
            }
        }
    }
}

/// A D435's timing, geometry and noise. Defaults are the figures in
/// `shared/notes/realsense-realism.md`, each with its source in `SIMULATION.md`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct D435Params {
    /// Colour exposure, milliseconds (the EdgeMapD435 preset's 156 x 100 us).
    pub color_exposure_ms: f64,
    /// Rolling-shutter readout from the first row to the last, milliseconds (no measured
    /// figure found; a third of the 33 ms frame period).
    pub color_readout_ms: f64,
    /// Depth (global shutter) exposure, milliseconds (librealsense's default 8500 us).
    pub depth_exposure_ms: f64,
    /// Depth mid-exposure after colour's, milliseconds (8 ms measured on a D435i, RROS#3365;
    /// the syncer pairs frames up to 16.7 ms apart).
    pub depth_after_color_ms: f64,
    /// Depth image size, pixels.
    pub depth_width: u32,
    /// Depth image height, pixels.
    pub depth_height: u32,
    /// Depth focal length at that size, pixels (384.2 at 640x480, RROS#2788).
    pub depth_fx_px: f64,
    /// Stereo baseline: the right imager's offset along +x from the left, millimetres.
    pub baseline_mm: f64,
    /// The left imager (depth's origin) in the colour camera's frame, millimetres (colour
    /// sits 15 mm to its -x side, RROS#2788).
    pub depth_origin_in_color_mm: [f64; 3],
    /// Disparity RMS against a plane, pixels (Intel's tuning guide: 0.08).
    pub subpixel_rms_px: f64,
    /// Depth unit, millimetres (the D400's default 1 mm).
    pub depth_unit_mm: f64,
    /// Probability that a pixel at a depth edge reads a depth between the two sides (a flying
    /// pixel: reported on the D435, LRS#4346, but not measured).
    pub flying_pixel_probability: f64,
    /// Clean-depth jump to a 4-neighbour, millimetres, that makes a pixel a depth edge.
    pub edge_jump_mm: f64,
    /// Auto exposure settling at the start of a run (the first ~5 frames dark, LRS#2269).
    pub warmup: ExposureWarmup,
    /// Colour noise std-dev, 0..255 units (as the ideal camera's).
    pub color_sigma: f32,
    /// Spacing of the sub-frames an exposure is integrated over, milliseconds.
    pub sub_frame_ms: f64,
    /// A primitive that moves less than this in the image over a frame's readout and
    /// exposure is drawn once, at mid-exposure, pixels (the renderer samples one ray per
    /// pixel centre, so its edges are already within half a pixel).
    pub sub_frame_still_px: f64,
    /// Scene brightness relative to the rig's usual light, after auto exposure (1: as
    /// exposed; randomised when training the segmenter).
    pub light_gain: f64,
    /// The floor's checker size as this camera's lab has it, millimetres (the rig's cage
    /// floor: 30; randomised when training the segmenter).
    pub floor_checker_mm: f64,
    /// The floor checker's contrast relative to the rig's (1; 0 a plain floor).
    pub floor_contrast: f64,
}

impl Default for D435Params {
    fn default() -> Self {
        D435Params {
            color_exposure_ms: 15.6,
            color_readout_ms: 11.0,
            depth_exposure_ms: 8.5,
            depth_after_color_ms: 8.0,
            depth_width: 640,
            depth_height: 480,
            depth_fx_px: 384.2,
            baseline_mm: 50.0,
            depth_origin_in_color_mm: [15.0, -1.4, 0.2],
            subpixel_rms_px: 0.08,
            depth_unit_mm: 1.0,
            flying_pixel_probability: 0.3,
            edge_jump_mm: 15.0,
            warmup: ExposureWarmup {
                first_gain: 0.35,
                frames: 5,
            },
            color_sigma: 2.5,
            sub_frame_ms: 2.0,
            sub_frame_still_px: 0.5,
            light_gain: 1.0,
            floor_checker_mm: 30.0,
            floor_contrast: 1.0,
        }
    }
}

/// `floor(x)` for |x| < 2^51, without a conversion's saturation checks: `x + 1.5 * 2^52`
/// holds x rounded to an integer in its mantissa, one less where that rounded up.
fn floor_small(x: f64) -> i64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    let y = x + MAGIC;
    let nearest = y.to_bits() as i64 - MAGIC.to_bits() as i64;
    nearest - i64::from(y - MAGIC > x)
}

/// The frame period at 30 fps, milliseconds: every exposure and offset must fit in it.
const FRAME_PERIOD_MS: f64 = 1000.0 / 30.0;

impl D435Params {
    /// Every parameter `set` takes, by name.
    pub const NAMES: [&'static str; 23] = [
        "color_exposure_ms",
        "color_readout_ms",
        "depth_exposure_ms",
        "depth_after_color_ms",
        "depth_width",
        "depth_height",
        "depth_fx_px",
        "baseline_mm",
        "depth_origin_in_color_mm.x",
        "depth_origin_in_color_mm.y",
        "depth_origin_in_color_mm.z",
        "subpixel_rms_px",
        "depth_unit_mm",
        "flying_pixel_probability",
        "edge_jump_mm",
        "warmup.first_gain",
        "warmup.frames",
        "color_sigma",
        "sub_frame_ms",
        "sub_frame_still_px",
        "light_gain",
        "floor_checker_mm",
        "floor_contrast",
    ];

    /// Sets the parameter `name` (one of [`Self::NAMES`]) to `value`; the range is checked
    /// by [`Self::validate`].
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), CameraModelError> {
        let whole = |v: f64| -> Result<u32, CameraModelError> {
            if v.fract() == 0.0 && (0.0..=1e6).contains(&v) {
                Ok(v as u32)
            } else {
                Err(CameraModelError::NotWhole {
                    param: name.into(),
                    value: v,
                })
            }
        };
        match name {
            "color_exposure_ms" => self.color_exposure_ms = value,
            "color_readout_ms" => self.color_readout_ms = value,
            "depth_exposure_ms" => self.depth_exposure_ms = value,
            "depth_after_color_ms" => self.depth_after_color_ms = value,
            "depth_width" => self.depth_width = whole(value)?,
            "depth_height" => self.depth_height = whole(value)?,
            "depth_fx_px" => self.depth_fx_px = value,
            "baseline_mm" => self.baseline_mm = value,
            "depth_origin_in_color_mm.x" => self.depth_origin_in_color_mm[0] = value,
            "depth_origin_in_color_mm.y" => self.depth_origin_in_color_mm[1] = value,
            "depth_origin_in_color_mm.z" => self.depth_origin_in_color_mm[2] = value,
            "subpixel_rms_px" => self.subpixel_rms_px = value,
            "depth_unit_mm" => self.depth_unit_mm = value,
            "flying_pixel_probability" => self.flying_pixel_probability = value,
            "edge_jump_mm" => self.edge_jump_mm = value,
            "warmup.first_gain" => self.warmup.first_gain = value,
            "warmup.frames" => self.warmup.frames = whole(value)?,
            "color_sigma" => self.color_sigma = value as f32,
            "sub_frame_ms" => self.sub_frame_ms = value,
            "sub_frame_still_px" => self.sub_frame_still_px = value,
            "light_gain" => self.light_gain = value,
            "floor_checker_mm" => self.floor_checker_mm = value,
            "floor_contrast" => self.floor_contrast = value,
            _ => {
                return Err(CameraModelError::UnknownParameter {
                    param: name.into(),
                    known: Self::NAMES.join(", "),
                });
            }
        }
        Ok(())
    }

    /// Checks every parameter's range; the message names the parameter and its range.
    pub fn validate(&self) -> Result<(), CameraModelError> {
        let in_range = |name: &str, v: f64, min: f64, max: f64| {
            if v.is_finite() && (min..=max).contains(&v) {
                Ok(())
            } else {
                Err(CameraModelError::OutOfRange {
                    param: name.into(),
                    value: v,
                    min,
                    max,
                })
            }
        };
        in_range(
            "color_exposure_ms",
            self.color_exposure_ms,
            0.0,
            FRAME_PERIOD_MS,
        )?;
        in_range(
            "color_readout_ms",
            self.color_readout_ms,
            0.0,
            FRAME_PERIOD_MS,
        )?;
        in_range(
            "depth_exposure_ms",
            self.depth_exposure_ms,
            0.0,
            FRAME_PERIOD_MS,
        )?;
        in_range(
            "depth_after_color_ms",
            self.depth_after_color_ms,
            -FRAME_PERIOD_MS / 2.0,
            FRAME_PERIOD_MS / 2.0,
        )?;
        in_range("depth_width", f64::from(self.depth_width), 16.0, 4096.0)?;
        in_range("depth_height", f64::from(self.depth_height), 16.0, 4096.0)?;
        in_range("depth_fx_px", self.depth_fx_px, 1.0, 1e5)?;
        // Depth noise grows as 1 / B: no baseline, no depth.
        in_range("baseline_mm", self.baseline_mm, 0.001, 1000.0)?;
        for (i, v) in self.depth_origin_in_color_mm.iter().enumerate() {
            in_range(&format!("depth_origin_in_color_mm[{i}]"), *v, -200.0, 200.0)?;
        }
        in_range("subpixel_rms_px", self.subpixel_rms_px, 0.0, 10.0)?;
        in_range("depth_unit_mm", self.depth_unit_mm, 0.01, 100.0)?;
        in_range(
            "flying_pixel_probability",
            self.flying_pixel_probability,
            0.0,
            1.0,
        )?;
        in_range("edge_jump_mm", self.edge_jump_mm, 0.0, 1e4)?;
        in_range("warmup.first_gain", self.warmup.first_gain, 0.0, 1.0)?;
        in_range("color_sigma", f64::from(self.color_sigma), 0.0, 100.0)?;
        in_range("sub_frame_ms", self.sub_frame_ms, 0.05, 10.0)?;
        in_range("sub_frame_still_px", self.sub_frame_still_px, 0.0, 10.0)?;
        in_range("light_gain", self.light_gain, 0.05, 4.0)?;
        in_range("floor_checker_mm", self.floor_checker_mm, 1.0, 1000.0)?;
        in_range("floor_contrast", self.floor_contrast, 0.0, 3.0)?;
        Ok(())
    }

    /// How long after a frame's colour mid-exposure the last instant it shows has passed
    /// (its last row's end of exposure, or depth's mid-exposure), nanoseconds: the frame can
    /// be rendered once the physics is that far.
    pub fn lag_ns(&self) -> u64 {
        let color_ms = (self.color_readout_ms + self.color_exposure_ms) / 2.0 + self.sub_frame_ms;
        let lag_ms = color_ms.max(self.depth_after_color_ms).max(0.0);
        (lag_ms * 1e6).ceil() as u64
    }

    /// How long before a frame's colour mid-exposure its first row starts exposing,
    /// nanoseconds (the oldest instant it shows).
    pub fn lead_ns(&self) -> u64 {
        let color_ms = (self.color_readout_ms + self.color_exposure_ms) / 2.0 + self.sub_frame_ms;
        let lead_ms = color_ms.max(-self.depth_after_color_ms).max(0.0);
        (lead_ms * 1e6).ceil() as u64
    }

    /// `scene` with this lab's floor: its checker size and contrast (the rig's floor when both
    /// are the defaults).
    pub fn floor_look(&self, mut scene: Scene) -> Scene {
        if self.floor_checker_mm == 30.0 && self.floor_contrast == 1.0 {
            return scene;
        }
        let bg = &mut scene.background;
        bg.checker_m = self.floor_checker_mm * 1e-3;
        let [a, b] = bg.colors;
        let mean = [0, 1, 2].map(|i| (a[i] + b[i]) / 2.0);
        let c = self.floor_contrast as f32;
        bg.colors = [
            [0, 1, 2].map(|i| (mean[i] + c * (a[i] - mean[i])).clamp(0.0, 1.0)),
            [0, 1, 2].map(|i| (mean[i] + c * (b[i] - mean[i])).clamp(0.0, 1.0)),
        ];
        scene
    }

    /// The depth stream's intrinsics (principal point at the centre).
    pub fn depth_intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: self.depth_width,
            height: self.depth_height,
            fx: self.depth_fx_px,
            fy: self.depth_fx_px,
            cx: f64::from(self.depth_width) / 2.0,
            cy: f64::from(self.depth_height) / 2.0,
        }
    }

    /// Depth RMS at `z_mm`, millimetres: `z^2 * subpixel / (f * B)` (Intel's tuning guide).
    pub fn depth_rms_mm(&self, z_mm: f64) -> f64 {
        z_mm * z_mm * self.subpixel_rms_px / (self.depth_fx_px * self.baseline_mm)
    }
}

/// One D435 frame, as a RealSense with depth aligned to colour delivers it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct D435Frame {
    /// rgb8 converted from YUYV, colour size.
    pub rgb: Vec<u8>,
    /// Depth aligned to colour, millimetres, 0 = invalid.
    pub depth_mm: Vec<u16>,
    /// The object's pixels at colour mid-exposure (the true mask).
    pub object_mask: Vec<bool>,
    /// Object pixels hidden behind something nearer at colour mid-exposure.
    pub occluded_object_pixels: u32,
}

/// Renders frame `frame_index` of a D435 whose colour mid-exposure (of its middle row) is
/// at `mid_ns`; `scene_at(t_ns)` gives the colour camera's scene at any instant, and
/// `rendered` counts the frames before this one (the auto exposure's settling).
pub fn render_d435(
    scene_at: &dyn Fn(i64) -> Scene,
    mid_ns: i64,
    color: &Intrinsics,
    params: &D435Params,
    noise_seed: u64,
    frame_index: u32,
    rendered: u32,
) -> D435Frame {
    let scene_at = &|t_ns: i64| params.floor_look(scene_at(t_ns));
    let exposed = exposed_color(
        scene_at,
        mid_ns,
        color,
        params,
        noise_seed,
        frame_index,
        rendered,
    );
    let mut rgb = exposed.rgb;
    yuyv_round_trip(&mut rgb, color.width as usize);
    let depth_ns = mid_ns + (params.depth_after_color_ms * 1e6).round() as i64;
    let raw = depth_frame(&scene_at(depth_ns), params, noise_seed, frame_index);
    let depth_mm = align_to_color(&raw, &params.depth_intrinsics(), color, params);
    D435Frame {
        rgb,
        depth_mm,
        object_mask: exposed.object_mask,
        occluded_object_pixels: exposed.occluded_object_pixels,
    }
}

/// The colour frame integrated over its exposure: row `v` exposes for `color_exposure_ms`
/// centred on `mid + readout * ((v + 0.5) / H - 0.5)`, sampled every `sub_frame_ms` (each
/// sample weighted by how much of its slot lies in the row's exposure).
pub fn exposed_color(
    scene_at: &dyn Fn(i64) -> Scene,
    mid_ns: i64,
    color: &Intrinsics,
    params: &D435Params,
    noise_seed: u64,
    frame_index: u32,
    rendered: u32,
) -> crate::render::ExposedFrame {
    let h = color.height as usize;
    let step_ms = params.sub_frame_ms.max(0.05);
    let half_span_ms = (params.color_readout_ms + params.color_exposure_ms) / 2.0;
    let half = (half_span_ms / step_ms).ceil() as i64 + 1;
    let sample_ms = |j: i64| (j - half) as f64 * step_ms;
    let mut row_samples: Vec<Vec<(usize, f32)>> = Vec::with_capacity(h);
    let mut used = vec![false; (2 * half + 1) as usize];
    for v in 0..h {
        let centre_ms = params.color_readout_ms * ((v as f64 + 0.5) / h as f64 - 0.5);
        let (a, b) = (
            centre_ms - params.color_exposure_ms / 2.0,
            centre_ms + params.color_exposure_ms / 2.0,
        );
        let mut samples = Vec::new();
        for j in 0..=2 * half {
            let s = sample_ms(j);
            let overlap = (b.min(s + step_ms / 2.0) - a.max(s - step_ms / 2.0)).max(0.0);
            if overlap > 0.0 {
                samples.push((j as usize, (overlap / step_ms) as f32));
            }
        }
        if samples.is_empty() {
            // A zero exposure: the instant nearest the row's centre.
            let j = ((centre_ms / step_ms).round() as i64 + half).clamp(0, 2 * half);
            samples.push((j as usize, 1.0));
        }
        for &(j, _) in &samples {
            used[j] = true;
        }
        row_samples.push(samples);
    }
    used[half as usize] = true;
    let empty = Scene {
        capsules: Vec::new(),
        spheres: Vec::new(),
        ..scene_at(mid_ns)
    };
    let scenes: Vec<Scene> = (0..=2 * half)
        .map(|j| {
            if used[j as usize] {
                scene_at(mid_ns + (sample_ms(j) * 1e6).round() as i64)
            } else {
                empty.clone()
            }
        })
        .collect();
    let gain = (params.warmup.gain(rendered) * params.light_gain) as f32;
    render_exposure(
        &scenes,
        half as usize,
        &row_samples,
        color,
        &crate::render::ExposureNoise {
            gain,
            color_sigma: params.color_sigma,
            noise_seed,
            frame_index,
            still_px: params.sub_frame_still_px,
        },
    )
}

/// The depth stream before alignment: the left imager's clean depth, invalid where the right
/// imager cannot see the point or it falls outside the right image, flying pixels at edges,
/// Intel's RMS noise, quantised to the depth unit; millimetres, 0 = invalid.
pub fn depth_frame(
    scene_in_color: &Scene,
    params: &D435Params,
    noise_seed: u64,
    frame_index: u32,
) -> Vec<u16> {
    let k = params.depth_intrinsics();
    let (w, h) = (k.width as usize, k.height as usize);
    let origin_m = params.depth_origin_in_color_mm.map(|v| v * 1e-3);
    let b_m = params.baseline_mm * 1e-3;
    let left = PreparedScene::new(&scene_in_color.translated(origin_m), &k).clean_depth_m();
    let right_origin = [origin_m[0] + b_m, origin_m[1], origin_m[2]];
    // Only what stands in front of the background can hide a point from the right imager.
    let right =
        PreparedScene::new(&scene_in_color.translated(right_origin), &k).primitives_depth_m();
    // The right imager's view of each left pixel's point: seen, hidden, or out of its image.
    const SEEN_TOLERANCE_M: f64 = 0.004;
    // Rectified: a left pixel's point is on the same row of the right image, f * B / z
    // columns further left.
    let fb = k.fx * b_m;
    let mut z = left;
    z.par_chunks_mut(w)
        .zip(right.par_chunks(w))
        .for_each(|(row, right_row)| {
            // Only two stretches of a row can lose pixels: its left band (the point lands
            // left of the right image) and the columns whose point lands on a primitive of
            // the right image, `first..=last`, at most `band` columns to their left.
            let z_near = row
                .iter()
                .fold(f64::INFINITY, |m, &z| if z > 0.0 { m.min(z) } else { m });
            if !z_near.is_finite() {
                return;
            }
            let band = ((fb / z_near).ceil() as usize).saturating_add(2).min(w);
            let first = right_row.iter().position(|&zr| zr > 0.0);
            let last = right_row.iter().rposition(|&zr| zr > 0.0);
            let shadowed = match (first, last) {
                (Some(a), Some(b)) => a.max(band)..(b.saturating_add(band)).min(w),
                _ => 0..0,
            };
            for u in (0..band).chain(shadowed) {
                let zl = row[u];
                if zl <= 0.0 {
                    continue;
                }
                let x = u as f64 + 0.5 - fb / zl;
                let seen = x >= 0.0
                    && right_row
                        .get(floor_small(x) as usize)
                        .is_some_and(|&zr| zr <= 0.0 || zr >= zl - SEEN_TOLERANCE_M);
                if !seen {
                    row[u] = 0.0;
                }
            }
        });
    let fly_key = noise_key(noise_seed, frame_index, 11);
    let noise_key_ = noise_key(noise_seed, frame_index, 12);
    let jump_m = params.edge_jump_mm * 1e-3;
    let inv_unit = 1.0 / params.depth_unit_mm;
    let unit = params.depth_unit_mm;
    // RMS in millimetres is `z_mm^2 * rms_per_mm2`.
    let rms_per_mm2 = params.subpixel_rms_px / (params.depth_fx_px * params.baseline_mm);
    let table = standard_normals();
    let mut out = vec![0_u16; w * h];
    let z = &z;
    out.par_chunks_mut(w).enumerate().for_each_init(
        || vec![false; w],
        |edge, (v, out_row)| {
            let row = &z[v * w..(v + 1) * w];
            let above = if v > 0 { &z[(v - 1) * w..v * w] } else { row };
            let below = if v + 1 < h {
                &z[(v + 1) * w..(v + 2) * w]
            } else {
                row
            };
            // Depth edges: a valid 4-neighbour more than the jump away (branch-free, so that
            // it vectorises; missing neighbours at the border compare with the pixel itself).
            for u in 0..w {
                let zi = row[u];
                let jump = |n: f64| (n > 0.0) & ((n - zi).abs() > jump_m);
                let left = row[u.saturating_sub(1)];
                let right = row[(u + 1).min(w - 1)];
                edge[u] = jump(left) | jump(right) | jump(above[u]) | jump(below[u]);
            }
            for u in 0..w {
                let zi = row[u];
                if zi <= 0.0 {
                    continue;
                }
                let i = (v * w + u) as u64;
                let mut zm = zi * 1e3;
                if edge[u] && uniform_draw(fly_key, i) < params.flying_pixel_probability {
                    // Between this pixel and its valid 4-neighbour furthest in depth.
                    let mut far = zi;
                    let left = row[u.saturating_sub(1)];
                    let right = row[(u + 1).min(w - 1)];
                    for n in [left, right, above[u], below[u]] {
                        if n > 0.0 && (n - zi).abs() > (far - zi).abs() {
                            far = n;
                        }
                    }
                    zm += uniform_draw(fly_key ^ 0x00F1_1E55, i) * (far - zi) * 1e3;
                }
                zm += zm * zm * rms_per_mm2 * normal_from(table, noise_key_, i);
                let q = floor_small(zm * inv_unit + 0.5) as f64 * unit;
                // `as` saturates at 65535.
                out_row[u] = if q >= 0.5 { q as u16 } else { 0 };
            }
        },
    );
    out
}

/// Columns of colour a depth pixel's footprint is written over without a branch (a D435's
/// covers at most three: 1.6 pixels wide at any depth).
const FOOTPRINT_COLUMNS: usize = 3;

/// librealsense's `align_z_to_other` (src/proc/align.cpp): each valid depth pixel's corners
/// deprojected at its depth, moved to the colour camera, projected; the colour rectangle
/// between them gets the pixel's depth, the nearest winning; a rectangle leaving the image
/// is dropped. Pixel `u` spans `u..u + 1` here (librealsense's centres are integers).
pub fn align_to_color(
    depth_mm: &[u16],
    depth_k: &Intrinsics,
    color_k: &Intrinsics,
    params: &D435Params,
) -> Vec<u16> {
    let (wd, hd) = (depth_k.width as usize, depth_k.height as usize);
    let (wc, hc) = (color_k.width as i64, color_k.height as i64);
    let mut out = vec![0_u16; (wc * hc) as usize];
    let o = params.depth_origin_in_color_mm.map(|v| v * 1e-3);
    // At one depth z the move to colour is a translation, so a depth column x lands at
    // colour column a * x + b (and likewise for rows).
    let (sx, sy) = (color_k.fx / depth_k.fx, color_k.fy / depth_k.fy);
    // The coefficients of every depth value present, computed once each.
    let (lo, hi) = depth_mm
        .iter()
        .filter(|&&d| d > 0)
        .fold((u16::MAX, 0_u16), |(lo, hi), &d| (lo.min(d), hi.max(d)));
    // A depth value whose footprint lands nowhere near the image (a depth at the colour
    // camera's own plane) gets none: its coordinates would leave `floor_small`'s range.
    const FAR_PX: f64 = 1e9;
    let coefficients: Vec<Option<[f64; 4]>> = (lo..=hi.max(lo))
        .map(|d| {
            let z = f64::from(d) * 1e-3;
            let inv = 1.0 / (z + o[2]);
            let c = [
                sx * z * inv,
                sy * z * inv,
                color_k.fx * o[0] * inv + color_k.cx,
                color_k.fy * o[1] * inv + color_k.cy,
            ];
            c.iter().all(|v| v.abs() < FAR_PX).then_some(c)
        })
        .collect();
    for v in 0..hd {
        let (cv, depth_row) = (v as f64 - depth_k.cy, &depth_mm[v * wd..(v + 1) * wd]);
        for (u, &d) in depth_row.iter().enumerate() {
            if d == 0 {
                continue;
            }
            let Some(&Some([ax, ay, bx, by])) = coefficients.get(usize::from(d - lo)) else {
                continue;
            };
            let cu = u as f64 - depth_k.cx;
            let x0 = floor_small(ax * cu + bx);
            let x1 = floor_small(ax * (cu + 1.0) + bx);
            let y0 = floor_small(ay * cv + by);
            let y1 = floor_small(ay * (cv + 1.0) + by);
            if x0 < 0 || y0 < 0 || x1 >= wc || y1 >= hc || x1 < x0 || y1 < y0 {
                continue;
            }
            let (x0, y0, last) = (x0 as usize, y0 as usize, (x1 - x0) as usize);
            let row = |y: usize| y * wc as usize;
            // The nearer of the two, 0 (nothing yet) counting as the farthest.
            let nearer = |px: u16| px.wrapping_sub(1).min(d - 1).wrapping_add(1);
            if last < FOOTPRINT_COLUMNS && x0 + FOOTPRINT_COLUMNS <= wc as usize {
                // A footprint 1.6 colour pixels wide covers one or two columns, unpredictably:
                // write a fixed run of columns, those past the footprint unchanged, without a
                // branch.
                for y in y0..=y1 as usize {
                    let start = row(y) + x0;
                    let cells = &mut out[start..start + FOOTPRINT_COLUMNS];
                    for (k, px) in cells.iter_mut().enumerate() {
                        let near = nearer(*px);
                        *px = if k <= last { near } else { *px };
                    }
                }
            } else {
                for y in y0..=y1 as usize {
                    for px in &mut out[row(y) + x0..=row(y) + x1 as usize] {
                        *px = nearer(*px);
                    }
                }
            }
        }
    }
    out
}

/// The camera's YUYV 4:2:2 stream converted to rgb8 on the host: each horizontal pixel pair
/// keeps its two lumas and shares one chroma (their mean), then librealsense's integer
/// BT.601 conversion back to RGB.
pub fn yuyv_round_trip(rgb: &mut [u8], width: usize) {
    if width < 2 {
        return;
    }
    rgb.par_chunks_exact_mut(width * 3).for_each(|row| {
        // Blocks of pairs, each channel in its own lane array, so that the arithmetic
        // vectorises; the row's last pairs (fewer than a block) one at a time.
        let mut blocks = row.chunks_exact_mut(6 * YUYV_BLOCK_PAIRS);
        for block in &mut blocks {
            let mut p = [[0_i32; YUYV_BLOCK_PAIRS]; 6];
            for (i, pair) in block.chunks_exact(6).enumerate() {
                for (c, &byte) in pair.iter().enumerate() {
                    p[c][i] = i32::from(byte);
                }
            }
            let mut out = [[0_u8; YUYV_BLOCK_PAIRS]; 6];
            for i in 0..YUYV_BLOCK_PAIRS {
                let pair = yuyv_pair([0, 1, 2, 3, 4, 5].map(|c| p[c][i]));
                for c in 0..6 {
                    out[c][i] = pair[c];
                }
            }
            for (i, pair) in block.chunks_exact_mut(6).enumerate() {
                for (c, byte) in pair.iter_mut().enumerate() {
                    *byte = out[c][i];
                }
            }
        }
        for pair in blocks.into_remainder().chunks_exact_mut(6) {
            let converted = yuyv_pair([0, 1, 2, 3, 4, 5].map(|c| i32::from(pair[c])));
            pair.copy_from_slice(&converted);
        }
    });
}

/// One horizontal pixel pair (r, g, b, r, g, b) through YUYV: its two lumas and its mean
/// chroma in BT.601 studio range, 8-bit fixed point (the camera's encoder), then
/// librealsense's integer `yuy2` to RGB conversion back.
#[inline(always)]
fn yuyv_pair(p: [i32; 6]) -> [u8; 6] {
    let luma = |r: i32, g: i32, b: i32| ((66 * r + 129 * g + 25 * b + 128) >> 8) + 16;
    let (r, g, b) = (p[0] + p[3], p[1] + p[4], p[2] + p[5]);
    let u = ((-38 * r - 74 * g + 112 * b + 256) >> 9) + 128;
    let v = ((112 * r - 94 * g - 18 * b + 256) >> 9) + 128;
    let (d, e) = (u - 128, v - 128);
    let clamp = |x: i32| (x >> 8).clamp(0, 255) as u8;
    let to_rgb = |y: i32| {
        let c = y - 16;
        [
            clamp(298 * c + 409 * e + 128),
            clamp(298 * c - 100 * d - 208 * e + 128),
            clamp(298 * c + 516 * d + 128),
        ]
    };
    let [r0, g0, b0] = to_rgb(luma(p[0], p[1], p[2]));
    let [r1, g1, b1] = to_rgb(luma(p[3], p[4], p[5]));
    [r0, g0, b0, r1, g1, b1]
}

/// Pixel pairs [`yuyv_round_trip`] converts at once.
const YUYV_BLOCK_PAIRS: usize = 16;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Background, Capsule, Material};
    use crate::view::INTRINSICS;

    /// A plain (untextured) background plane at `z_m` in the colour camera's frame.
    fn plain_background(z_m: f64) -> Background {
        Background {
            normal: [0.0, 0.0, -1.0],
            offset_m: -z_m,
            checker_m: 0.0,
            colors: [[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]],
        }
    }

    /// A pen of half-length `half_m` and radius `r_m` at depth `z_m`, through the colour
    /// camera's axis, its axis at `angle_rad` from the image's x axis.
    fn pen(z_m: f64, angle_rad: f64, half_m: f64, r_m: f64, background_z_m: f64) -> Scene {
        let (c, s) = (angle_rad.cos(), angle_rad.sin());
        Scene {
            capsules: vec![Capsule {
                a_m: [-half_m * c, -half_m * s, z_m],
                b_m: [half_m * c, half_m * s, z_m],
                radius_m: r_m,
                material: Material::Object,
                color: [0.05, 0.1, 0.8],
            }],
            spheres: Vec::new(),
            background: plain_background(background_z_m),
            light_dir: [0.0, 0.0, -1.0],
        }
    }

    /// No noise, no flying pixels: the geometry alone.
    fn noiseless() -> D435Params {
        D435Params {
            subpixel_rms_px: 0.0,
            flying_pixel_probability: 0.0,
            color_sigma: 0.0,
            warmup: ExposureWarmup {
                first_gain: 1.0,
                frames: 0,
            },
            ..D435Params::default()
        }
    }

    #[test]
    fn the_stereo_shadow_sits_f_b_times_the_inverse_depth_difference_left_of_a_still_pen() {
        let p = noiseless();
        let k = p.depth_intrinsics();
        let (w, h) = (k.width as usize, k.height as usize);
        let z_pen = 0.4;
        for z_bg in [0.6, 1.0, 2.0] {
            // A vertical pen, so each row crosses it once; depth's origin is 15 mm to the
            // colour camera's +x, so the pen is placed on depth's own axis.
            let mut scene = pen(z_pen, std::f64::consts::FRAC_PI_2, 0.1, 0.005, z_bg);
            for cap in &mut scene.capsules {
                cap.a_m[0] += p.depth_origin_in_color_mm[0] * 1e-3;
                cap.b_m[0] += p.depth_origin_in_color_mm[0] * 1e-3;
            }
            let depth = depth_frame(&scene, &p, 1, 0);
            let row = &depth[(h / 2) * w..(h / 2 + 1) * w];
            let centre = |sel: &dyn Fn(u16) -> bool, lo: usize, hi: usize| {
                let cols: Vec<usize> = (lo..hi).filter(|&u| sel(row[u])).collect();
                assert!(!cols.is_empty(), "nothing selected at background {z_bg} m");
                cols.iter().sum::<usize>() as f64 / cols.len() as f64
            };
            let pen_u = centre(&|d| d > 0 && f64::from(d) < z_pen * 1e3 + 20.0, 0, w);
            // The shadow: invalid pixels left of the pen, away from the image's left band.
            let band = (k.fx * p.baseline_mm * 1e-3 / z_bg).ceil() as usize + 2;
            let hole_u = centre(&|d| d == 0, band, pen_u as usize);
            let expected = k.fx * p.baseline_mm * 1e-3 * (1.0 / z_pen - 1.0 / z_bg);
            let offset = pen_u - hole_u;
            assert!(
                (offset - expected).abs() <= 2.0,
                "background {z_bg} m: hole {offset:.1} px left of the pen, formula {expected:.1}"
            );
        }
    }

    #[test]
    fn a_pen_turning_under_the_still_threshold_is_cast_once_and_one_above_it_is_blurred() {
        let p = D435Params::default();
        let instant = D435Params {
            color_exposure_ms: 0.0,
            color_readout_ms: 0.0,
            ..p
        };
        // The pen's tips, 0.075 m from its centre at 0.4 m, sit this many pixels out.
        let tip_px = 0.075 / 0.4 * INTRINSICS.fx;
        let half_span_s = (p.color_readout_ms + p.color_exposure_ms) / 2.0 * 1e-3;
        let render = |tip_move_px: f64, params: &D435Params| {
            let omega = tip_move_px / tip_px / half_span_s;
            let scene_at =
                |t_ns: i64| pen(0.4, 0.3 + omega * t_ns as f64 * 1e-9, 0.075, 0.005, 0.6);
            exposed_color(&scene_at, 0, &INTRINSICS, params, 1, 0, 10).rgb
        };
        // A tip moving 0.4 px either side of mid-exposure: the frame of its mid-exposure
        // instant, bit for bit; with no threshold, its few edge pixels are blurred.
        let slow = 0.8 * p.sub_frame_still_px;
        assert_eq!(render(slow, &p), render(slow, &instant));
        let no_threshold = D435Params {
            sub_frame_still_px: 0.0,
            ..p
        };
        assert_ne!(render(slow, &no_threshold), render(slow, &instant));
        // 3 px either side: smeared and skewed.
        let fast = 3.0;
        let changed = render(fast, &p)
            .iter()
            .zip(render(fast, &instant))
            .filter(|(a, b)| a.abs_diff(*b) > 20)
            .count();
        assert!(changed > 100, "{changed} bytes changed");
    }

    #[test]
    fn a_spinning_pen_smears_by_its_angular_speed_times_the_exposure() {
        let turns_per_s = 3.0;
        let omega = turns_per_s * std::f64::consts::TAU;
        for exposure_ms in [8.0, 15.6, 33.0] {
            let p = D435Params {
                color_exposure_ms: exposure_ms,
                color_readout_ms: 0.0,
                ..noiseless()
            };
            let render_at = |omega: f64| {
                let scene_at = |t_ns: i64| pen(0.4, omega * t_ns as f64 * 1e-9, 0.075, 0.005, 0.6);
                exposed_color(&scene_at, 0, &INTRINSICS, &p, 1, 0, 10).rgb
            };
            let (blurred, still) = (render_at(omega), render_at(0.0));
            // Angular extent of the pen's pixels on a circle 60 mm from its centre.
            let k = INTRINSICS;
            let rho_px = 0.06 / 0.4 * k.fx;
            let extent = |rgb: &[u8]| {
                let steps = 7200;
                let on: Vec<bool> = (0..steps)
                    .map(|i| {
                        let a = i as f64 / steps as f64 * std::f64::consts::TAU;
                        let (u, v) = (k.cx + rho_px * a.cos(), k.cy + rho_px * a.sin());
                        let idx = (v as usize * k.width as usize + u as usize) * 3;
                        // Any of the pen's light: blue above red, which the grey background
                        // (noiseless here) never has. The smear's support is omega * T plus
                        // the pen's own width.
                        i32::from(rgb[idx + 2]) - i32::from(rgb[idx]) > 2
                    })
                    .collect();
                // Around angle 0 (the pen's +x end), contiguous.
                let count = |dir: i64| {
                    (0..steps as i64 / 4)
                        .take_while(|&i| on[(i * dir).rem_euclid(steps as i64) as usize])
                        .count()
                };
                (count(1) + count(-1)) as f64 / steps as f64 * 360.0
            };
            let blur_deg = extent(&blurred) - extent(&still);
            let expected_deg = omega.to_degrees() * exposure_ms * 1e-3;
            assert!(
                (blur_deg - expected_deg).abs() <= 0.15 * expected_deg,
                "exposure {exposure_ms} ms: blur {blur_deg:.1} deg, omega * T = {expected_deg:.1}"
            );
        }
    }

    #[test]
    fn depth_noise_on_a_plane_follows_intel_s_rms_formula() {
        let p = D435Params {
            flying_pixel_probability: 0.0,
            ..D435Params::default()
        };
        let k = p.depth_intrinsics();
        let (w, h) = (k.width as usize, k.height as usize);
        for z_mm in [300.0, 400.0, 500.0] {
            // The plane at a whole number of millimetres in depth's own frame.
            let z_color = (z_mm + p.depth_origin_in_color_mm[2]) * 1e-3;
            let scene = Scene {
                capsules: Vec::new(),
                spheres: Vec::new(),
                background: plain_background(z_color),
                light_dir: [0.0, 0.0, -1.0],
            };
            let depth = depth_frame(&scene, &p, 7, 3);
            let mut values = Vec::new();
            for v in h / 4..3 * h / 4 {
                for u in w / 4..3 * w / 4 {
                    let d = depth[v * w + u];
                    assert_ne!(d, 0, "a plane in full view has no holes");
                    assert_eq!(f64::from(d).fract(), 0.0);
                    values.push(f64::from(d));
                }
            }
            let n = values.len() as f64;
            let mean = values.iter().sum::<f64>() / n;
            let rms = (values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
            let formula = p.depth_rms_mm(z_mm);
            assert!(
                (rms - formula).abs() <= 0.2 * formula,
                "plane at {z_mm} mm: RMS {rms:.3} mm, formula {formula:.3} mm"
            );
            assert!((mean - z_mm).abs() < 0.1, "mean {mean} at {z_mm} mm");
        }
    }

    #[test]
    fn chroma_is_shared_within_each_yuyv_pixel_pair() {
        let p = D435Params::default();
        let scene_at = |t_ns: i64| {
            let mut s = pen(0.4, t_ns as f64 * 1e-8, 0.075, 0.005, 0.6);
            s.background.checker_m = 0.01;
            s.background.colors = [[0.9, 0.2, 0.1], [0.1, 0.8, 0.2]];
            s
        };
        let k = INTRINSICS;
        let frame = render_d435(&scene_at, 0, &k, &p, 3, 7, 10);
        let plain = exposed_color(&scene_at, 0, &k, &p, 3, 7, 10).rgb;
        let chroma = |px: &[u8]| {
            let (r, g, b) = (f64::from(px[0]), f64::from(px[1]), f64::from(px[2]));
            (
                128.0 - 0.148 * r - 0.291 * g + 0.439 * b,
                128.0 + 0.439 * r - 0.368 * g - 0.071 * b,
            )
        };
        let worst = |rgb: &[u8]| {
            rgb.chunks_exact(6)
                .map(|pair| {
                    let (a, b) = (chroma(&pair[0..3]), chroma(&pair[3..6]));
                    (a.0 - b.0).abs().max((a.1 - b.1).abs())
                })
                .fold(0.0_f64, f64::max)
        };
        // Rounding of the two RGB triples alone; the frame before YUYV differs far more.
        assert!(worst(&frame.rgb) <= 2.5, "{}", worst(&frame.rgb));
        assert!(worst(&plain) > 20.0, "{}", worst(&plain));
    }

    #[test]
    fn yuyv_conversion_equals_librealsense_s_pair_by_pair_integer_formulas() {
        // One pair at a time, as librealsense's `unpack_yuy2` converts (and the camera's
        // encoder averaged the pair's chroma).
        let reference = |rgb: &mut [u8], width: usize| {
            for row in rgb.chunks_exact_mut(width * 3) {
                for pair in row.chunks_exact_mut(6) {
                    let p: Vec<i32> = pair.iter().map(|&b| i32::from(b)).collect();
                    let (r, g, b) = (p[0] + p[3], p[1] + p[4], p[2] + p[5]);
                    let u = ((-38 * r - 74 * g + 112 * b + 256) >> 9) + 128;
                    let v = ((112 * r - 94 * g - 18 * b + 256) >> 9) + 128;
                    for (i, px) in pair.chunks_exact_mut(3).enumerate() {
                        let q = &p[3 * i..3 * i + 3];
                        let y = ((66 * q[0] + 129 * q[1] + 25 * q[2] + 128) >> 8) + 16;
                        let (c, d, e) = (y - 16, u - 128, v - 128);
                        let clamp = |x: i32| (x >> 8).clamp(0, 255) as u8;
                        px[0] = clamp(298 * c + 409 * e + 128);
                        px[1] = clamp(298 * c - 100 * d - 208 * e + 128);
                        px[2] = clamp(298 * c + 516 * d + 128);
                    }
                }
            }
        };
        // Widths with and without a partial block and an odd last pixel; every byte value.
        for width in [640_usize, 75, 33] {
            let rgb: Vec<u8> = (0..width * 3 * 4)
                .map(|i| ((i * 7919 + i / 3) % 256) as u8)
                .collect();
            let (mut ours, mut theirs) = (rgb.clone(), rgb);
            yuyv_round_trip(&mut ours, width);
            reference(&mut theirs, width);
            assert_eq!(ours, theirs, "width {width}");
        }
    }

    #[test]
    fn aligned_depth_keeps_the_nearest_of_overlapping_footprints_and_the_depth_value() {
        let p = noiseless();
        let k = p.depth_intrinsics();
        let scene = pen(0.4, 0.3, 0.075, 0.005, 0.6);
        let raw = depth_frame(&scene, &p, 1, 0);
        let aligned = align_to_color(&raw, &k, &INTRINSICS, &p);
        // Every aligned value is one of the depth image's values (no re-projection).
        let values: std::collections::BTreeSet<u16> = raw.iter().copied().collect();
        assert!(aligned.iter().all(|d| values.contains(d)));
        // The pen covers more colour pixels than depth pixels (footprints 1.6 wide).
        let near = |d: &[u16]| d.iter().filter(|&&x| x > 0 && x < 450).count();
        assert!(near(&aligned) as f64 > 2.0 * near(&raw) as f64);
    }

    /// librealsense's rectangles, each pixel's corners projected on their own with libm's
    /// floor: what [`align_to_color`] (its arithmetic grouped per depth value) must equal.
    fn align_rectangle_by_rectangle(
        depth_mm: &[u16],
        depth_k: &Intrinsics,
        color_k: &Intrinsics,
        params: &D435Params,
    ) -> Vec<u16> {
        let (wc, hc) = (color_k.width as i64, color_k.height as i64);
        let mut out = vec![0_u16; (wc * hc) as usize];
        let o = params.depth_origin_in_color_mm.map(|v| v * 1e-3);
        for (i, &d) in depth_mm.iter().enumerate() {
            if d == 0 {
                continue;
            }
            let (u, v) = (
                (i % depth_k.width as usize) as f64,
                (i / depth_k.width as usize) as f64,
            );
            // A depth pixel's corner at depth z, moved to the colour camera and projected:
            // f_c * (x + o_x) / (z + o_z) + c_c with x = (u - c_d) / f_d * z, grouped as the
            // align does (a scale and an offset per depth value).
            let z = f64::from(d) * 1e-3;
            let inv = 1.0 / (z + o[2]);
            let corner = |du: f64, dv: f64| {
                let (ax, ay) = (
                    color_k.fx / depth_k.fx * z * inv,
                    color_k.fy / depth_k.fy * z * inv,
                );
                (
                    (ax * (u + du - depth_k.cx) + color_k.fx * o[0] * inv + color_k.cx).floor()
                        as i64,
                    (ay * (v + dv - depth_k.cy) + color_k.fy * o[1] * inv + color_k.cy).floor()
                        as i64,
                )
            };
            let ((x0, y0), (x1, y1)) = (corner(0.0, 0.0), corner(1.0, 1.0));
            if x0 < 0 || y0 < 0 || x1 >= wc || y1 >= hc {
                continue;
            }
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let px = &mut out[(y * wc + x) as usize];
                    if *px == 0 || d < *px {
                        *px = d;
                    }
                }
            }
        }
        out
    }

    #[test]
    fn floor_small_is_floor_on_integers_halves_and_their_neighbours() {
        for i in -3000_i64..3000 {
            for x in [i as f64, i as f64 + 0.5, i as f64 - 0.25] {
                for x in [x, x.next_up(), x.next_down()] {
                    assert_eq!(floor_small(x), x.floor() as i64, "{x}");
                }
            }
        }
        assert_eq!(floor_small(-1e-300), -1);
        assert_eq!(floor_small(1.5e12 + 0.75), 1_500_000_000_000);
    }

    #[test]
    fn aligned_depth_equals_librealsense_s_rectangles_written_one_by_one() {
        // The default camera's noise and flying pixels, and a camera 2.5 times as sharp as
        // the depth (footprints up to 4 colour pixels wide).
        let p = D435Params::default();
        let k = p.depth_intrinsics();
        let sharp = Intrinsics {
            fx: 2.5 * k.fx,
            fy: 2.5 * k.fy,
            ..INTRINSICS
        };
        for scene in [
            pen(0.4, 0.3, 0.075, 0.005, 0.6),
            pen(0.3, 1.2, 0.09, 0.006, 0.45),
        ] {
            let raw = depth_frame(&scene, &p, 3, 1);
            for color_k in [INTRINSICS, sharp] {
                let fast = align_to_color(&raw, &k, &color_k, &p);
                let slow = align_rectangle_by_rectangle(&raw, &k, &color_k, &p);
                let differ = fast.iter().zip(&slow).filter(|(a, b)| a != b).count();
                assert_eq!(differ, 0, "{differ} pixels differ");
                assert!(fast.iter().filter(|&&d| d > 0).count() > 100_000);
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_frame_bit_for_bit_and_another_seed_other_noise() {
        let p = D435Params::default();
        let scene_at = |t_ns: i64| pen(0.4, t_ns as f64 * 2e-8, 0.075, 0.005, 0.6);
        let a = render_d435(&scene_at, 5_000_000, &INTRINSICS, &p, 9, 4, 2);
        let b = render_d435(&scene_at, 5_000_000, &INTRINSICS, &p, 9, 4, 2);
        let c = render_d435(&scene_at, 5_000_000, &INTRINSICS, &p, 10, 4, 2);
        assert_eq!(a, b);
        assert_ne!(a.depth_mm, c.depth_mm);
        assert_ne!(a.rgb, c.rgb);
    }

    #[test]
    fn parameters_are_set_by_name_and_refused_out_of_range_or_unknown() {
        let m = CameraModel::from_flags(Some("d435"), &[("color_exposure_ms".into(), 33.0)]);
        assert!(matches!(m, Ok(CameraModel::D435(p)) if p.color_exposure_ms == 33.0));
        let text = |e: Result<CameraModel, CameraModelError>| e.err().map(|e| e.to_string());
        let e = CameraModel::from_flags(Some("d435"), &[("color_exposure_ms".into(), 50.0)]);
        assert!(matches!(
            &e,
            Err(CameraModelError::OutOfRange { param, value, .. })
                if param == "color_exposure_ms" && *value == 50.0
        ));
        assert!(text(e).is_some_and(|m| m.contains("color_exposure_ms") && m.contains("33")));
        let e = CameraModel::from_flags(Some("d435"), &[("exposure".into(), 5.0)]);
        assert!(text(e).is_some_and(|m| m.contains("no such parameter")));
        let e = CameraModel::from_flags(Some("ideal"), &[("light_gain".into(), 1.0)]);
        assert!(text(e).is_some_and(|m| m.contains("no parameters")));
        let e = CameraModel::from_flags(Some("d435"), &[("warmup.frames".into(), 2.5)]);
        assert!(matches!(e, Err(CameraModelError::NotWhole { .. })));
        // A zero baseline would make the noise 0 / 0: refused, not an all-invalid depth.
        let e = CameraModel::from_flags(Some("d435"), &[("baseline_mm".into(), 0.0)]);
        assert!(text(e).is_some_and(|m| m.contains("baseline_mm")));
    }

    #[test]
    fn without_noise_or_shadow_a_plane_reads_its_own_depth() {
        let p = D435Params {
            subpixel_rms_px: 0.0,
            baseline_mm: 0.001,
            ..noiseless()
        };
        let scene = Scene {
            capsules: Vec::new(),
            spheres: Vec::new(),
            background: plain_background(0.5002),
            light_dir: [0.0, 0.0, -1.0],
        };
        let depth = depth_frame(&scene, &p, 1, 0);
        assert!(depth.iter().all(|&d| d == 500), "every pixel at 500 mm");
    }
}
