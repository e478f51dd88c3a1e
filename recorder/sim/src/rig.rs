//! The simulated rig: implements the rig traits on top of [`Physics`] and the renderer.

use std::collections::VecDeque;

use super::d435::{CameraModel, D435Params, render_d435};
use super::exposure::ExposureWarmup;
use super::hand::HandParams;
use super::objects::ObjectSpec;
use super::physics::{ContactParams, Physics, STEP_SECS};
use super::render::{SensorNoise, render};
use super::scene::Scene;
use super::view::{SimCamera, marker_centres, project};
use softspin_recorder::rig::{
    Arm, Camera, Clock, FrameTruth, Hand, Intrinsics, Outcome, RgbdFrame, Rig, RigError,
    ServoSample, Transform,
};
use softspin_schemas::action::SERVO_COUNT;
use softspin_schemas::mask_runs::encode_mask_runs;
use softspin_schemas::rng::SplitMix64;

/// Rotation that counts as "one full turn": the object comes all the way round and is
/// stopped where it started by m1 (or by m2's lowered tip just before), a few tens of degrees
/// short of 360 against their compliant tips.
pub const SUCCESS_MIN_TURNS: f64 = 0.9;

/// Camera frame rate, frames per second.
pub const FPS: f64 = 30.0;

/// Per-trial randomness of the simulated rig, drawn from the trial seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialNoise {
    /// Grasp placement error along the object's axis, metres.
    pub placement_axial_m: f64,
    /// Placement error across the axis, metres.
    pub placement_lateral_m: f64,
    /// Yaw error of the object in the slot, radians.
    pub yaw_error_rad: f64,
    /// Friction scale factor (pad and fingertips).
    pub friction_scale: f64,
    /// Servo command latency, seconds.
    pub latency_secs: f64,
    /// Scatter of the object's sag in the grasp (transport and pinch friction), a factor.
    pub sag_scale: f64,
}

impl TrialNoise {
    /// Draws the trial's noise from its seed: placement 0.5 mm along and 0.25 mm across the
    /// axis, 0.25 degrees of yaw, 5 % friction, latency 8 +- 2 ms, sag 25 % (standard
    /// deviations).
    pub fn draw(seed: u64) -> TrialNoise {
        let mut rng = SplitMix64::new(seed ^ 0x005E_ED0F_71A1);
        TrialNoise {
            placement_axial_m: 0.0005 * rng.normal(),
            placement_lateral_m: 0.00025 * rng.normal(),
            yaw_error_rad: 0.25f64.to_radians() * rng.normal(),
            friction_scale: (1.0 + 0.05 * rng.normal()).clamp(0.8, 1.2),
            latency_secs: (0.008 + 0.002 * rng.normal()).clamp(0.002, 0.02),
            sag_scale: (1.0 + 0.25 * rng.normal()).clamp(0.25, 1.75),
        }
    }
}

/// The simulated rig for one trial.
pub struct SimRig {
    object: ObjectSpec,
    seed: u64,
    noise: TrialNoise,
    sensor: SensorNoise,
    physics: Option<Physics>,
    time_ns: u64,
    next_frame: u32,
    render_frames: bool,
    frames: Vec<RgbdFrame>,
    truth: Vec<FrameTruth>,
    yaw0_rad: Option<f64>,
    last_yaw_rad: f64,
    /// The colour camera's exposure settling at the start, when asked for.
    warmup: Option<ExposureWarmup>,
    /// Frames rendered so far (the warm-up counts from the first).
    rendered: u32,
    /// Where the camera sits and what it sees.
    camera: SimCamera,
    /// The last instants' scenes and poses, oldest first, for a camera model that shows more
    /// than one instant per frame (a D435: exposure, rolling shutter, depth at its own time).
    history: VecDeque<Snapshot>,
}

/// The rig at one physics step, as a camera model needs it.
#[derive(Debug, Clone)]
struct Snapshot {
    time_ns: u64,
    /// What the camera sees then (only when frames are rendered).
    scene: Option<Scene>,
    pose: Pose,
}

/// The object's pose in the hand frame and the values its ground truth is made of.
#[derive(Debug, Clone, Copy)]
struct Pose {
    origin: [f64; 3],
    axis: [f64; 3],
    up: [f64; 3],
    yaw_rad: f64,
    supported: bool,
    markers: [[f64; 3]; 2],
}

impl Pose {
    fn of(p: &Physics) -> Pose {
        let (origin, axis, up) = p.object_frame();
        let markers = marker_centres(p);
        Pose {
            origin,
            axis,
            up,
            yaw_rad: p.body.yaw_rad,
            supported: p.body.supported,
            markers: [markers[0], markers[1]],
        }
    }
}

impl SimRig {
    /// A rig with `object` in its slot; `seed` fixes all of the trial's noise. With
    /// `render_frames` false the camera delivers nothing (fast physics-only evaluation), but
    /// each frame's ground truth, without its mask, is still kept for [`crate::evaluate_traced`].
    pub fn new(object: ObjectSpec, seed: u64, render_frames: bool) -> SimRig {
        SimRig {
            object,
            seed,
            noise: TrialNoise::draw(seed),
            sensor: SensorNoise::default(),
            physics: None,
            time_ns: 0,
            next_frame: 0,
            render_frames,
            frames: Vec::new(),
            truth: Vec::new(),
            yaw0_rad: None,
            last_yaw_rad: 0.0,
            warmup: None,
            rendered: 0,
            camera: SimCamera::default(),
            history: VecDeque::new(),
        }
    }

    /// The same rig seen by `camera` (another placement or image size).
    pub fn with_camera(mut self, camera: SimCamera) -> SimRig {
        self.camera = camera;
        self
    }

    /// The same rig with its first frames under-exposed as `warmup` says.
    pub fn with_exposure_warmup(mut self, warmup: Option<ExposureWarmup>) -> SimRig {
        self.warmup = warmup;
        self
    }

    /// The physics state (after grasping).
    pub fn physics(&self) -> Option<&Physics> {
        self.physics.as_ref()
    }

    /// The physics state, mutable (tests set initial conditions through it).
    pub fn physics_mut(&mut self) -> Option<&mut Physics> {
        self.physics.as_mut()
    }

    fn frame_time_ns(k: u32) -> u64 {
        (f64::from(k) * 1e9 / FPS).round() as u64
    }

    /// The D435's parameters when the camera is one (rendered or not: its ground truth keeps
    /// what the depth frame saw at its own time either way).
    fn d435(&self) -> Option<D435Params> {
        match self.camera.model {
            CameraModel::D435(p) => Some(p),
            CameraModel::Ideal => None,
        }
    }

    /// Keeps the current instant for the camera model (a D435 only).
    fn remember(&mut self) {
        let Some(params) = self.d435() else { return };
        let Some(p) = &self.physics else { return };
        self.history.push_back(Snapshot {
            time_ns: self.time_ns,
            scene: self
                .render_frames
                .then(|| super::view::scene_from(p, &self.camera)),
            pose: Pose::of(p),
        });
        // The next frame's first row starts exposing `lead` before its mid-exposure.
        let oldest_needed =
            Self::frame_time_ns(self.next_frame).saturating_sub(params.lead_ns() + 1_000_000);
        while self.history.len() > 1 && self.history[1].time_ns <= oldest_needed {
            self.history.pop_front();
        }
    }

    /// The last kept instant at or before `t_ns` (the first one for earlier times).
    fn snapshot_at(&self, t_ns: i64) -> Option<&Snapshot> {
        let i = self
            .history
            .partition_point(|s| i128::from(s.time_ns) <= i128::from(t_ns));
        self.history.get(i.saturating_sub(1))
    }

    /// The ground truth of a pose: the object in this camera's frame.
    fn truth_of(&self, pose: &Pose, yaw0: f64) -> (Transform, f64, [[f64; 2]; 2]) {
        let cam = self.camera;
        let intr = cam.intrinsics;
        let x = cam.camera_from_hand_dir(pose.axis);
        let z = cam.camera_from_hand_dir(pose.up);
        let y = [
            z[1] * x[2] - z[2] * x[1],
            z[2] * x[0] - z[0] * x[2],
            z[0] * x[1] - z[1] * x[0],
        ];
        (
            Transform {
                translation_m: cam.camera_from_hand(pose.origin),
                rotation_xyzw: quat_from_axes(x, y, z),
            },
            // The camera's y axis is the hand's -y, so hand yaw turns the other way.
            -(pose.yaw_rad - yaw0),
            [
                project(cam.camera_from_hand(pose.markers[0]), &intr),
                project(cam.camera_from_hand(pose.markers[1]), &intr),
            ],
        )
    }

    /// Frame `k` of a D435: colour mid-exposure at the frame's time, rendered from the kept
    /// instants once the physics has passed the last one it shows.
    fn capture_d435(&mut self, k: u32, params: &D435Params) {
        let time_ns = Self::frame_time_ns(k);
        let Some(mid) = self.snapshot_at(time_ns as i64).map(|s| s.pose) else {
            return;
        };
        let yaw0 = *self.yaw0_rad.get_or_insert(mid.yaw_rad);
        let depth_ns = (time_ns as i64 + (params.depth_after_color_ms * 1e6).round() as i64).max(0);
        let depth_pose = self.snapshot_at(depth_ns).map_or(mid, |s| s.pose);
        let (camera_from_object, theta, markers_px) = self.truth_of(&mid, yaw0);
        let (depth_camera_from_object, depth_theta, _) = self.truth_of(&depth_pose, yaw0);
        let mut truth = FrameTruth {
            time_ns,
            sequence: k,
            camera_from_object,
            theta_z_unwrapped_rad: theta,
            supported: mid.supported,
            red_px: markers_px[0],
            green_px: markers_px[1],
            mask_runs: Vec::new(),
            occluded_pixels: 0,
            depth_time_ns: depth_ns as u64,
            depth_camera_from_object,
            depth_theta_z_unwrapped_rad: depth_theta,
        };
        self.last_yaw_rad = mid.yaw_rad;
        if self.render_frames {
            let scene_at = |t: i64| {
                self.snapshot_at(t)
                    .and_then(|s| s.scene.clone())
                    .unwrap_or_else(|| Scene {
                        capsules: Vec::new(),
                        spheres: Vec::new(),
                        background: super::scene::Background {
                            normal: [0.0, 0.0, -1.0],
                            offset_m: -1.0,
                            checker_m: 0.0,
                            colors: [[0.0; 3]; 2],
                        },
                        light_dir: [0.0, 0.0, -1.0],
                    })
            };
            let frame = render_d435(
                &scene_at,
                time_ns as i64,
                &self.camera.intrinsics,
                &self.warmed(params),
                self.seed,
                k,
                self.rendered,
            );
            self.rendered += 1;
            truth.mask_runs = encode_mask_runs(&frame.object_mask);
            truth.occluded_pixels = frame.occluded_object_pixels;
            self.frames.push(RgbdFrame {
                time_ns,
                sequence: k,
                rgb: frame.rgb,
                depth_mm: frame.depth_mm,
            });
        }
        self.truth.push(truth);
    }

    /// The D435's parameters with `--warmup-gain`'s settling, when one was asked for.
    fn warmed(&self, params: &D435Params) -> D435Params {
        let mut p = *params;
        if let Some(w) = self.warmup {
            p.warmup = w;
        }
        p
    }

    fn capture(&mut self, k: u32) {
        let Some(p) = &self.physics else { return };
        let yaw = p.body.yaw_rad;
        let yaw0 = *self.yaw0_rad.get_or_insert(yaw);
        self.last_yaw_rad = yaw;
        let time_ns = Self::frame_time_ns(k);
        let (origin, ax, up) = p.object_frame();
        let cam = self.camera;
        let intr = cam.intrinsics;
        let x = cam.camera_from_hand_dir(ax);
        let z = cam.camera_from_hand_dir(up);
        let y = [
            z[1] * x[2] - z[2] * x[1],
            z[2] * x[0] - z[0] * x[2],
            z[0] * x[1] - z[1] * x[0],
        ];
        let markers = marker_centres(p);
        let mut truth = FrameTruth {
            time_ns,
            sequence: k,
            camera_from_object: Transform {
                translation_m: cam.camera_from_hand(origin),
                rotation_xyzw: quat_from_axes(x, y, z),
            },
            // The camera's y axis is the hand's -y, so hand yaw turns the other way in the image.
            theta_z_unwrapped_rad: -(yaw - yaw0),
            supported: p.body.supported,
            red_px: project(cam.camera_from_hand(markers[0]), &intr),
            green_px: project(cam.camera_from_hand(markers[1]), &intr),
            mask_runs: Vec::new(),
            occluded_pixels: 0,
            depth_time_ns: time_ns,
            depth_camera_from_object: Transform {
                translation_m: cam.camera_from_hand(origin),
                rotation_xyzw: quat_from_axes(x, y, z),
            },
            depth_theta_z_unwrapped_rad: -(yaw - yaw0),
        };
        if self.render_frames {
            let scene = super::view::scene_from(p, &cam);
            let frame = render(&scene, &cam.intrinsics, &self.sensor, self.seed, k);
            truth.mask_runs = encode_mask_runs(&frame.object_mask);
            truth.occluded_pixels = frame.occluded_object_pixels;
            let mut rgb = frame.rgb;
            if let Some(w) = &self.warmup {
                w.apply(&mut rgb, self.rendered);
            }
            self.rendered += 1;
            self.frames.push(RgbdFrame {
                time_ns,
                sequence: k,
                rgb,
                depth_mm: frame.depth_mm,
            });
        }
        self.truth.push(truth);
    }

    /// The outcome so far: rotation since the grasp, and whether the object is still held.
    pub fn current_outcome(&self) -> Option<Outcome> {
        let p = self.physics.as_ref()?;
        let yaw0 = self.yaw0_rad.unwrap_or(p.body.yaw_rad);
        let turns = -(p.body.yaw_rad - yaw0) / std::f64::consts::TAU;
        let held = p.body.supported;
        let held_turns =
            -(p.body.drop_yaw_rad.unwrap_or(p.body.yaw_rad) - yaw0) / std::f64::consts::TAU;
        Some(Outcome {
            total_rotation_turns: turns,
            held_rotation_turns: held_turns,
            dropped: !held,
            drop_time_secs: p.body.drop_time_secs,
            success: held && turns >= SUCCESS_MIN_TURNS,
        })
    }
}

/// Unit quaternion `[x, y, z, w]` of the rotation whose columns are `x`, `y`, `z`.
pub fn quat_from_axes(x: [f64; 3], y: [f64; 3], z: [f64; 3]) -> [f64; 4] {
    let (m00, m11, m22) = (x[0], y[1], z[2]);
    let tr = m00 + m11 + m22;
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            (y[2] - z[1]) / s,
            (z[0] - x[2]) / s,
            (x[1] - y[0]) / s,
            0.25 * s,
        ]
    } else if m00 > m11 && m00 > m22 {
        let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
        [
            0.25 * s,
            (y[0] + x[1]) / s,
            (z[0] + x[2]) / s,
            (y[2] - z[1]) / s,
        ]
    } else if m11 > m22 {
        let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
        [
            (y[0] + x[1]) / s,
            0.25 * s,
            (z[1] + y[2]) / s,
            (z[0] - x[2]) / s,
        ]
    } else {
        let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
        [
            (z[0] + x[2]) / s,
            (z[1] + y[2]) / s,
            0.25 * s,
            (x[1] - y[0]) / s,
        ]
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

impl Clock for SimRig {
    fn now_ns(&self) -> u64 {
        self.time_ns
    }

    fn sleep_until_ns(&mut self, time_ns: u64) -> Result<(), RigError> {
        let step_ns = (STEP_SECS * 1e9).round() as u64;
        let d435 = self.d435();
        let lag_ns = d435.map_or(0, |p| p.lag_ns());
        loop {
            let frame_ns = Self::frame_time_ns(self.next_frame);
            // The camera starts with the trial, once the object is in the hand; a frame that
            // shows later instants (a D435's) waits until the physics has passed them.
            let due = frame_ns + lag_ns;
            if due <= self.time_ns && due <= time_ns && self.physics.is_some() {
                let k = self.next_frame;
                self.next_frame += 1;
                match &d435 {
                    Some(params) => self.capture_d435(k, params),
                    None => self.capture(k),
                }
                continue;
            }
            if self.time_ns + step_ns > time_ns {
                break;
            }
            if let Some(p) = &mut self.physics {
                p.step();
            }
            self.time_ns += step_ns;
            self.remember();
        }
        Ok(())
    }
}

impl Camera for SimRig {
    fn intrinsics(&self) -> Intrinsics {
        self.camera.intrinsics
    }

    fn world_from_camera(&self) -> Transform {
        self.camera.world_from_camera()
    }

    fn poll_frames(&mut self) -> Result<Vec<RgbdFrame>, RigError> {
        Ok(std::mem::take(&mut self.frames))
    }

    fn fps(&self) -> f64 {
        FPS
    }

    fn model(&self) -> String {
        self.camera.model.name().into()
    }

    fn color_readout_ms(&self) -> f64 {
        match &self.camera.model {
            crate::d435::CameraModel::Ideal => 0.0,
            crate::d435::CameraModel::D435(p) => p.color_readout_ms,
        }
    }
}

impl Hand for SimRig {
    fn command(&mut self, targets_deg: &[f64; SERVO_COUNT]) -> Result<(), RigError> {
        let t = self.time_ns as f64 * 1e-9;
        match &mut self.physics {
            Some(p) => {
                p.hand.command(t, targets_deg);
                Ok(())
            }
            None => Err(RigError::Device {
                device: "hand",
                message: "commanded before grasp".into(),
                source: None,
            }),
        }
    }

    fn read_state(&mut self) -> Result<[ServoSample; SERVO_COUNT], RigError> {
        let mut out = [ServoSample::default(); SERVO_COUNT];
        if let Some(p) = &self.physics {
            let deg = p.hand.servo_deg();
            for i in 0..SERVO_COUNT {
                // Current roughly proportional to the tracking error (load), milliamperes.
                let err = (p.hand.goal_rad[i] - p.hand.servo_rad[i]).to_degrees();
                out[i] = ServoSample {
                    position_deg: deg[i],
                    current_ma: 40.0 + 25.0 * err.abs(),
                };
            }
        }
        Ok(out)
    }
}

impl Arm for SimRig {
    fn grasp(&mut self, grasp_offset_mm: f64) -> Result<(), RigError> {
        let mut contact = ContactParams::default();
        contact.pad_mu_static *= self.noise.friction_scale;
        contact.pad_mu_kinetic *= self.noise.friction_scale;
        contact.tip_mu *= self.noise.friction_scale;
        let k = self.object.placement_noise_scale;
        self.physics = Some(Physics::new(
            self.object.clone(),
            HandParams::default(),
            contact,
            grasp_offset_mm * 1e-3 + self.noise.placement_axial_m * k,
            self.noise.placement_lateral_m * k,
            self.noise.yaw_error_rad * k,
            self.noise.latency_secs,
        ));
        if let Some(p) = &mut self.physics {
            p.sag_in_grasp(self.noise.sag_scale);
        }
        self.remember();
        // The frame due now (the trial's first, at t = 0) shows the grasped object.
        self.sleep_until_ns(self.time_ns)
    }

    fn move_to_pre_spin(&mut self) -> Result<(), RigError> {
        Ok(())
    }

    fn release(&mut self) -> Result<(), RigError> {
        Ok(())
    }

    fn world_from_hand(&mut self) -> Result<Transform, RigError> {
        Ok(Transform {
            translation_m: [0.0; 3],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        })
    }
}

impl Rig for SimRig {
    fn name(&self) -> String {
        "sim".into()
    }

    fn take_frame_truth(&mut self) -> Vec<FrameTruth> {
        std::mem::take(&mut self.truth)
    }

    fn outcome(&mut self) -> Option<Outcome> {
        self.current_outcome()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::d435::{CameraModel, D435Params};
    use crate::objects;
    use softspin_recorder::schedule::{Timeline, ns, schedule};
    use softspin_schemas::action::Action;
    use softspin_schemas::softspin::TrialPhase;

    /// Runs one trial's timeline on `rig` and returns its frames and their ground truth.
    fn run(mut rig: SimRig, action: &Action) -> (Vec<RgbdFrame>, Vec<FrameTruth>) {
        let timeline = Timeline::default();
        let steps = schedule(action, &timeline);
        let (end_ns, period_ns) = (ns(timeline.duration_secs), ns(timeline.control_period_secs));
        let (mut next, mut tick, mut frames) = (0, 0u64, Vec::new());
        loop {
            let t = (tick * period_ns).min(end_ns);
            rig.sleep_until_ns(t).unwrap();
            frames.extend(rig.poll_frames().unwrap());
            while next < steps.len() && steps[next].time_ns <= t {
                let step = steps[next];
                next += 1;
                if step.phase == TrialPhase::Grasp {
                    rig.grasp(action.grasp_offset_mm).unwrap();
                }
                if let Some(targets) = step.targets_deg {
                    rig.command(&targets).unwrap();
                }
            }
            if t >= end_ns {
                break;
            }
            tick += 1;
        }
        frames.extend(rig.poll_frames().unwrap());
        // A recording keeps the frames before the trial's end.
        frames.retain(|f| f.time_ns < end_ns);
        let mut truths = rig.take_frame_truth();
        truths.retain(|t| t.time_ns < end_ns);
        (frames, truths)
    }

    /// A spin of pen 1 the simulator's search found.
    fn spin() -> Action {
        let mut a = Action::INITIAL;
        a.servo_deltas_deg = [-20.0, 0.0, 14.0, 0.0, 0.0, 0.0];
        a.catch_delay_secs = 0.4;
        a
    }

    /// The object's x axis (its length) from a pose's quaternion.
    fn x_axis(q: [f64; 4]) -> [f64; 3] {
        let [x, y, z, w] = q;
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y + z * w),
            2.0 * (x * z - y * w),
        ]
    }

    /// Of points along the object's axis at `pose` (its ends, away from the fingers), the
    /// fraction where the aligned depth shows a surface within a pen's radius of the axis.
    fn depth_agrees_with(frame: &RgbdFrame, pose: &Transform, k: &Intrinsics) -> f64 {
        let (o, x) = (pose.translation_m, x_axis(pose.rotation_xyzw));
        let (mut hits, mut total) = (0, 0);
        for s_mm in (20..=70).step_by(5).flat_map(|s| [s, -s]) {
            let s = f64::from(s_mm) * 1e-3;
            let p = [o[0] + s * x[0], o[1] + s * x[1], o[2] + s * x[2]];
            let [u, v] = project(p, k);
            if !(0.0..f64::from(k.width)).contains(&u) || !(0.0..f64::from(k.height)).contains(&v) {
                continue;
            }
            total += 1;
            let d = f64::from(frame.depth_mm[v as usize * k.width as usize + u as usize]);
            hits += usize::from(d > 0.0 && (d - p[2] * 1e3).abs() <= 8.0);
        }
        hits as f64 / total.max(1) as f64
    }

    #[test]
    fn a_d435_s_depth_shows_the_object_where_the_truth_puts_it_at_the_depth_frame_s_time() {
        let camera = SimCamera {
            model: CameraModel::D435(D435Params::default()),
            ..SimCamera::default()
        };
        let rig = SimRig::new(objects::pen1(), 3, true).with_camera(camera);
        let (frames, truths) = run(rig, &spin());
        assert_eq!(frames.len(), 120);
        assert_eq!(truths.len(), 120);
        let k = camera.intrinsics;
        let (mut at_depth, mut at_color, mut fast) = (0.0, 0.0, 0);
        for (f, t) in frames.iter().zip(&truths) {
            assert_eq!(t.depth_time_ns, t.time_ns + 8_000_000);
            let turned = (t.depth_theta_z_unwrapped_rad - t.theta_z_unwrapped_rad).abs();
            if !t.supported || turned < 5f64.to_radians() {
                continue;
            }
            fast += 1;
            at_depth += depth_agrees_with(f, &t.depth_camera_from_object, &k);
            at_color += depth_agrees_with(f, &t.camera_from_object, &k);
        }
        assert!(fast >= 3, "only {fast} frames turned 5 degrees in 8 ms");
        let (at_depth, at_color) = (at_depth / fast as f64, at_color / fast as f64);
        assert!(
            at_depth >= 0.8 && at_depth > at_color + 0.2,
            "over {fast} fast frames the depth matches the pose at its own time {at_depth:.2}, at the colour's {at_color:.2}"
        );
    }

    #[test]
    fn the_ideal_camera_is_unchanged_and_a_d435_trial_is_deterministic() {
        let (ideal, ideal_truth) = run(SimRig::new(objects::pen1(), 5, true), &spin());
        assert!(ideal_truth.iter().all(|t| t.depth_time_ns == t.time_ns
            && t.depth_theta_z_unwrapped_rad == t.theta_z_unwrapped_rad));
        let camera = SimCamera {
            model: CameraModel::D435(D435Params::default()),
            ..SimCamera::default()
        };
        let d435 = || {
            run(
                SimRig::new(objects::pen1(), 5, true).with_camera(camera),
                &spin(),
            )
        };
        let (a, a_truth) = d435();
        let (b, _) = d435();
        assert_eq!(a, b);
        assert_eq!(a.len(), ideal.len());
        // The same physics: the truth at the colour frames' times agrees.
        for (t, u) in a_truth.iter().zip(&ideal_truth) {
            assert!((t.theta_z_unwrapped_rad - u.theta_z_unwrapped_rad).abs() < 0.02);
        }
        assert_ne!(a[60].rgb, ideal[60].rgb);
    }
}
