//! Dynamics of the object on the soft hand (model and equations in `recorder/sim/SIMULATION.md`).
//!
//! The object is a rigid body moving in the hand's horizontal plane (centre of mass `(x, y)`,
//! yaw `theta`) resting on m3's flat pad, with one out-of-plane degree of freedom, the tilt
//! `psi` about the pad edge, through which it tips off when its centre of mass is too far from
//! the pad. m1 and m2 touch its side through compliant sphere-cylinder contacts with Coulomb
//! friction; the pad holds it by elasto-plastic (bristle) friction. Once it leaves the pad it
//! falls freely and is dropped.

use super::hand::{HandParams, HandState};
use super::objects::{MassProperties, ObjectSpec};

/// Standard gravity, m/s^2.
pub const GRAVITY_MPS2: f64 = 9.81;

/// Depth of the cage floor below m3's pad, metres: a dropped object ends up lying there.
pub const FLOOR_DEPTH_M: f64 = 0.30;

/// Contact and friction constants (some perturbed per trial).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactParams {
    /// Pad static friction coefficient.
    pub pad_mu_static: f64,
    /// Pad kinetic friction coefficient.
    pub pad_mu_kinetic: f64,
    /// Pad bristle stiffness, N/m.
    pub pad_stiffness_npm: f64,
    /// Pad bristle damping, N s/m.
    pub pad_damping_nspm: f64,
    /// Pad torsional stiffness, N m/rad.
    pub pad_torsion_nmprad: f64,
    /// Force the pad's groove holds across the object's axis before the object climbs out, N
    /// (the soft pad wraps the object, so this is the silicone's shear capacity, not friction).
    pub pad_groove_lateral_n: f64,
    /// Pad torsional viscous damping (silicone hysteresis), N m s/rad.
    pub pad_torsion_damping: f64,
    /// Fingertip contact stiffness, N/m.
    pub tip_stiffness_npm: f64,
    /// Fingertip contact damping, N s/m.
    pub tip_damping_nspm: f64,
    /// Fingertip friction coefficient.
    pub tip_mu: f64,
    /// Tilt at which the object slides off the pad, radians.
    pub tilt_drop_rad: f64,
    /// Tilt damping, N m s/rad.
    pub tilt_damping: f64,
    /// Rotational stiffness of the soft pinch against the object pitching while it is carried
    /// to the pre-spin pose, N m/rad.
    pub grasp_pitch_stiffness_nmprad: f64,
}

impl Default for ContactParams {
    fn default() -> Self {
        ContactParams {
            pad_mu_static: 1.0,
            pad_mu_kinetic: 0.85,
            pad_stiffness_npm: 2000.0,
            pad_damping_nspm: 3.0,
            pad_torsion_nmprad: 0.05,
            pad_groove_lateral_n: 5.0,
            pad_torsion_damping: 2.0e-4,
            tip_stiffness_npm: 550.0,
            tip_damping_nspm: 0.5,
            tip_mu: 0.8,
            tilt_drop_rad: 0.35,
            tilt_damping: 2.0e-4,
            grasp_pitch_stiffness_nmprad: 0.03,
        }
    }
}

/// Regularisation speed of fingertip Coulomb friction, m/s.
const TIP_SLIP_EPS_MPS: f64 = 0.01;

/// The object's dynamic state.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyState {
    /// Centre of mass in the hand plane, metres.
    pub com_m: [f64; 2],
    /// Centre-of-mass velocity, m/s.
    pub vel_mps: [f64; 2],
    /// Yaw of the body's +u axis in the hand frame, radians, unwrapped.
    pub yaw_rad: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f64,
    /// Tilt about the pad edge, radians (>= 0), and the side that dips (+1: +u end down).
    pub tilt_rad: f64,
    /// Tilt rate, rad/s.
    pub tilt_rate_radps: f64,
    /// Which end dips while tilted.
    pub tilt_side: f64,
    /// Height of the axis above the pad top at the pad (while supported), metres.
    pub axis_z_m: f64,
    /// Vertical speed once falling, m/s.
    pub vz_mps: f64,
    /// Still on the pad.
    pub supported: bool,
    /// When it fell, seconds.
    pub drop_time_secs: Option<f64>,
    /// Why it fell (for diagnostics and the model's documentation).
    pub drop_reason: Option<&'static str>,
    /// Yaw when it fell, radians.
    pub drop_yaw_rad: Option<f64>,
    /// Pad friction: stuck body point (body frame, from the centre of mass), metres.
    stick_body_m: [f64; 2],
    /// Pad friction: where that point is stuck, relative to the pad centre, metres.
    stick_pad_m: [f64; 2],
    /// Pad torsion anchor, radians.
    stick_yaw_rad: f64,
}

/// Simulation of one object on the hand.
#[derive(Debug, Clone)]
pub struct Physics {
    /// The object.
    pub object: ObjectSpec,
    /// Its mass properties.
    pub mass: MassProperties,
    /// Hand geometry and dynamics.
    pub hand_params: HandParams,
    /// Contact constants of this trial.
    pub contact: ContactParams,
    /// Servo and finger state.
    pub hand: HandState,
    /// Object state.
    pub body: BodyState,
    /// Simulated time, seconds.
    pub time_secs: f64,
}

/// Largest sag of an object in the grasp, radians: at 45 mm from the pad the axis has then
/// dropped about 4.5 mm, to where the lower fingertip holds it from below.
pub const MAX_SAG_RAD: f64 = 0.1;

/// Fixed integration step, seconds (0.25 ms).
pub const STEP_SECS: f64 = 0.000_25;

fn rot(v: [f64; 2], a: f64) -> [f64; 2] {
    let (s, c) = a.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

impl Physics {
    /// The object resting on the pad with its geometric centre at hand `x = -grasp_offset_m`
    /// (so the hand grasps `grasp_offset_m` towards +x), yaw `yaw0_rad` (0, or pi when flipped),
    /// with m1 and m2 closed on its side with a light preload.
    pub fn new(
        object: ObjectSpec,
        hand_params: HandParams,
        contact: ContactParams,
        grasp_offset_m: f64,
        lateral_error_m: f64,
        yaw_error_rad: f64,
        latency_secs: f64,
    ) -> Physics {
        let mass = object.mass_properties();
        let yaw0 = if object.flipped {
            std::f64::consts::PI
        } else {
            0.0
        } + yaw_error_rad;
        let dir = [yaw0.cos(), yaw0.sin()];
        let centre = [-grasp_offset_m, lateral_error_m];
        let com = [
            centre[0] + dir[0] * mass.com_u_m,
            centre[1] + dir[1] * mass.com_u_m,
        ];
        // Axial coordinate (geometric) under the pad centre.
        let u_pad = -(centre[0] * dir[0] + centre[1] * dir[1]);
        let r_pad = hand_params.pad_radius_m;
        let axis_z = object.max_radius_over(u_pad - r_pad, u_pad + r_pad);
        let hand = HandState::new([[0.0; 3]; 3], latency_secs);
        let body = BodyState {
            com_m: com,
            vel_mps: [0.0, 0.0],
            yaw_rad: yaw0,
            yaw_rate_radps: 0.0,
            tilt_rad: 0.0,
            tilt_rate_radps: 0.0,
            tilt_side: 1.0,
            axis_z_m: axis_z,
            vz_mps: 0.0,
            supported: true,
            drop_time_secs: None,
            drop_reason: None,
            drop_yaw_rad: None,
            stick_body_m: rot([-com[0], -com[1]], -yaw0),
            stick_pad_m: [0.0, 0.0],
            stick_yaw_rad: yaw0,
        };
        let mut physics = Physics {
            object,
            mass,
            hand_params,
            contact,
            hand,
            body,
            time_secs: 0.0,
        };
        physics.close_side_fingers();
        physics
    }

    /// Closes m1 and m2 (straight) until they touch the object's side, as it lies now, with a
    /// 0.5 mm preload.
    fn close_side_fingers(&mut self) {
        let hp = self.hand_params;
        let dir = self.axis_dir();
        let com = self.body.com_m;
        for (i, sign) in [(0usize, -1.0f64), (1, 1.0)] {
            let x = sign * hp.side_finger_x_m;
            let y_axis = com[1] + (x - com[0]) * dir[1] / dir[0].abs().max(1e-6) * dir[0].signum();
            let s = (x - com[0]) * dir[0];
            let r = self.object.radius_at(s + self.mass.com_u_m);
            let dz = self.axis_z_at(s) - hp.side_finger_z_m;
            let reach2 = (hp.tip_radius_m + r).powi(2) - dz * dz;
            let y = if reach2 > 0.0 {
                y_axis + reach2.sqrt() - 0.0005
            } else {
                y_axis + 0.012
            };
            self.hand.home_m[i] = [x, y, hp.side_finger_z_m];
        }
    }

    /// Sag of the object in the soft grasp: carried to the pre-spin pose by a compliant pinch,
    /// an object whose centre of mass overhangs the pad pitches towards its heavy end by the
    /// overhang's gravity moment over the pinch's rotational stiffness (`sag_scale` carries the
    /// trial's scatter), and starts the trial tilted by that much, held there by the fingers.
    /// Over the pad the pad carries the weight and nothing sags.
    pub fn sag_in_grasp(&mut self, sag_scale: f64) {
        let e = -self.pad_axial_from_com();
        // Over the pad the pad carries the weight; only an overhang loads the pinch.
        let overhang = (e.abs() - self.pad_half_chord()).max(0.0);
        let moment = self.mass.mass_kg * GRAVITY_MPS2 * overhang;
        let stiffness = self.contact.grasp_pitch_stiffness_nmprad;
        let b = &mut self.body;
        b.tilt_side = if e >= 0.0 { 1.0 } else { -1.0 };
        // Past about 6 degrees the lower fingertip meets the object from below and stops it.
        b.tilt_rad = (moment / stiffness * sag_scale).clamp(0.0, MAX_SAG_RAD);
        b.tilt_rate_radps = 0.0;
        // The fingers hold it where it sagged to.
        self.close_side_fingers();
    }

    /// Unit vector of the body's +u axis in the hand plane.
    pub fn axis_dir(&self) -> [f64; 2] {
        [self.body.yaw_rad.cos(), self.body.yaw_rad.sin()]
    }

    /// Axis height above the pad top at axial coordinate `s` from the centre of mass, metres.
    pub fn axis_z_at(&self, s_from_com_m: f64) -> f64 {
        let b = &self.body;
        if !b.supported {
            return b.axis_z_m;
        }
        b.axis_z_m - b.tilt_side * (s_from_com_m - self.tilt_pivot_from_com()) * b.tilt_rad.sin()
    }

    /// Axial coordinate, from the centre of mass, of the pad edge the object tips about.
    fn tilt_pivot_from_com(&self) -> f64 {
        self.pad_axial_from_com() + self.body.tilt_side * self.pad_half_chord()
    }

    /// Half the chord along which the pad supports the object's axis, metres (0 once the
    /// axis has passed the pad's edge sideways).
    fn pad_half_chord(&self) -> f64 {
        let pad = self.hand.tip_m(&self.hand_params, 2);
        let rel = [pad[0] - self.body.com_m[0], pad[1] - self.body.com_m[1]];
        let d_lat = cross(self.axis_dir(), rel).abs();
        let r = self.hand_params.pad_radius_m;
        (r * r - d_lat * d_lat).max(0.0).sqrt()
    }

    /// Height of the centre of mass above the pad top, metres.
    fn com_z(&self) -> f64 {
        let b = &self.body;
        if b.supported {
            self.axis_z_at(0.0)
        } else {
            b.axis_z_m
        }
    }

    /// Axial coordinate of the pad centre's projection onto the axis, from the centre of mass.
    fn pad_axial_from_com(&self) -> f64 {
        let pad = self.hand.tip_m(&self.hand_params, 2);
        let d = self.axis_dir();
        (pad[0] - self.body.com_m[0]) * d[0] + (pad[1] - self.body.com_m[1]) * d[1]
    }

    /// Mechanical energy of the object, joules: kinetic, gravitational (tilt and fall) and the
    /// elastic energy stored in the pad's friction springs. Contacts only dissipate it.
    pub fn energy_j(&self) -> f64 {
        let b = &self.body;
        let m = self.mass.mass_kg;
        let i = self.mass.inertia_perp_kgm2;
        let v2 = b.vel_mps[0].powi(2) + b.vel_mps[1].powi(2) + b.vz_mps.powi(2);
        let z_com = self.com_z();
        // While tipping, the object turns about the pad edge: its centre of mass moves too.
        let tilt_inertia = if b.supported {
            i + m * self.tilt_pivot_from_com().powi(2)
        } else {
            i
        };
        let mut elastic = 0.0;
        if b.supported {
            let pad = self.hand.tip_m(&self.hand_params, 2);
            let r = rot(b.stick_body_m, b.yaw_rad);
            let stuck = [b.com_m[0] + r[0], b.com_m[1] + r[1]];
            let anchor = [pad[0] + b.stick_pad_m[0], pad[1] + b.stick_pad_m[1]];
            let d2 = (stuck[0] - anchor[0]).powi(2) + (stuck[1] - anchor[1]).powi(2);
            elastic += 0.5 * self.contact.pad_stiffness_npm * d2;
            elastic +=
                0.5 * self.contact.pad_torsion_nmprad * (b.yaw_rad - b.stick_yaw_rad).powi(2);
        }
        0.5 * m * v2
            + 0.5 * i * b.yaw_rate_radps.powi(2)
            + 0.5 * tilt_inertia * b.tilt_rate_radps.powi(2)
            + m * GRAVITY_MPS2 * z_com
            + elastic
    }

    /// Advances the simulation by one [`STEP_SECS`] step.
    pub fn step(&mut self) {
        let dt = STEP_SECS;
        let prev_tips: Vec<[f64; 3]> = (0..3)
            .map(|f| self.hand.tip_m(&self.hand_params, f))
            .collect();
        self.time_secs += dt;
        self.hand.step(&self.hand_params, self.time_secs, dt);
        let tips: Vec<[f64; 3]> = (0..3)
            .map(|f| self.hand.tip_m(&self.hand_params, f))
            .collect();
        let tip_vel: Vec<[f64; 3]> = (0..3)
            .map(|f| {
                [
                    (tips[f][0] - prev_tips[f][0]) / dt,
                    (tips[f][1] - prev_tips[f][1]) / dt,
                    (tips[f][2] - prev_tips[f][2]) / dt,
                ]
            })
            .collect();

        let m = self.mass.mass_kg;
        let inertia = self.mass.inertia_perp_kgm2;
        if !self.body.supported {
            let rest_z = -FLOOR_DEPTH_M + self.object.max_radius_over(-1.0, 1.0);
            let b = &mut self.body;
            if b.axis_z_m + (b.vz_mps - GRAVITY_MPS2 * dt) * dt <= rest_z {
                // Lands in the cage this step: it lies still on the floor.
                b.axis_z_m = rest_z;
                b.vz_mps = 0.0;
                b.vel_mps = [0.0, 0.0];
                b.yaw_rate_radps = 0.0;
                b.tilt_rad = 0.0;
                b.tilt_rate_radps = 0.0;
                return;
            }
            b.vz_mps -= GRAVITY_MPS2 * dt;
            b.axis_z_m += b.vz_mps * dt;
            b.com_m[0] += b.vel_mps[0] * dt;
            b.com_m[1] += b.vel_mps[1] * dt;
            b.yaw_rad += b.yaw_rate_radps * dt;
            b.tilt_rad += b.tilt_rate_radps * dt;
            return;
        }

        let dir = self.axis_dir();
        let com = self.body.com_m;
        let pad = tips[2];
        let pad_v = tip_vel[2];
        let s_pad = self.pad_axial_from_com();
        let rel = [pad[0] - com[0], pad[1] - com[1]];
        let d_lat = cross(dir, rel).abs();
        let r_pad = self.hand_params.pad_radius_m;
        let half = self.object.length_m / 2.0;
        let u_pad = s_pad + self.mass.com_u_m;
        if d_lat >= r_pad || u_pad < -half - r_pad || u_pad > half + r_pad {
            self.fall("off the pad");
            return;
        }
        let chord = (r_pad * r_pad - d_lat * d_lat).sqrt();
        // Support chord clipped to the body.
        let s_lo = (s_pad - chord).max(-half - self.mass.com_u_m);
        let s_hi = (s_pad + chord).min(half - self.mass.com_u_m);
        self.body.axis_z_m = pad[2]
            + self
                .object
                .max_radius_over(s_lo + self.mass.com_u_m, s_hi + self.mass.com_u_m);

        let mut force = [0.0f64, 0.0];
        let mut torque = 0.0f64;
        let mut tilt_lock = 0.0f64;

        // m1 and m2: compliant sphere-cylinder contacts with regularised Coulomb friction.
        for f in 0..2 {
            let p = tips[f];
            let v_tip = tip_vel[f];
            let rp = [p[0] - com[0], p[1] - com[1]];
            let s = (rp[0] * dir[0] + rp[1] * dir[1])
                .clamp(-half - self.mass.com_u_m, half - self.mass.com_u_m);
            let q = [com[0] + dir[0] * s, com[1] + dir[1] * s];
            let dvec = [q[0] - p[0], q[1] - p[1]];
            let dist = (dvec[0].powi(2) + dvec[1].powi(2)).sqrt().max(1e-9);
            let r = self.object.radius_at(s + self.mass.com_u_m);
            let dz = self.axis_z_at(s) - p[2];
            // 3D sphere-cylinder contact: penetration along the 3D normal; only its horizontal
            // part (d / dist3 of the force) pushes the object in the plane, the rest presses
            // it onto the pad.
            let dist3 = (dist * dist + dz * dz).sqrt();
            let pen = self.hand_params.tip_radius_m + r - dist3;
            if pen <= 0.0 {
                continue;
            }
            let horizontal = dist / dist3;
            let n = [dvec[0] / dist, dvec[1] / dist];
            let lever = [q[0] - com[0], q[1] - com[1]];
            let v_pt = [
                self.body.vel_mps[0] - self.body.yaw_rate_radps * lever[1],
                self.body.vel_mps[1] + self.body.yaw_rate_radps * lever[0],
            ];
            let v_rel = [v_pt[0] - v_tip[0], v_pt[1] - v_tip[1]];
            let vn = v_rel[0] * n[0] + v_rel[1] * n[1];
            // Rate of change of the 3D penetration: horizontal approach and the tip's rise.
            let pen_rate = -vn * horizontal + v_tip[2] * dz / dist3;
            let fn3 = (self.contact.tip_stiffness_npm * pen
                + self.contact.tip_damping_nspm * pen_rate)
                .max(0.0);
            let fn_ = fn3 * horizontal;
            let vt = [v_rel[0] - vn * n[0], v_rel[1] - vn * n[1]];
            let vt_norm = (vt[0].powi(2) + vt[1].powi(2) + TIP_SLIP_EPS_MPS.powi(2)).sqrt();
            let ft = self.contact.tip_mu * fn3 / vt_norm;
            let fc = [fn_ * n[0] - ft * vt[0], fn_ * n[1] - ft * vt[1]];
            force[0] += fc[0];
            force[1] += fc[1];
            torque += cross(lever, fc);
            tilt_lock += self.contact.tip_mu * fn3 * (s - s_pad).abs();
        }

        // Pad: elasto-plastic friction of the stuck point, and torsion.
        let normal = m * GRAVITY_MPS2;
        let stuck_world = {
            let r = rot(self.body.stick_body_m, self.body.yaw_rad);
            [com[0] + r[0], com[1] + r[1]]
        };
        let anchor = [
            pad[0] + self.body.stick_pad_m[0],
            pad[1] + self.body.stick_pad_m[1],
        ];
        let lever = [stuck_world[0] - com[0], stuck_world[1] - com[1]];
        let v_pt = [
            self.body.vel_mps[0] - self.body.yaw_rate_radps * lever[1],
            self.body.vel_mps[1] + self.body.yaw_rate_radps * lever[0],
        ];
        let k = self.contact.pad_stiffness_npm;
        let stretch = [stuck_world[0] - anchor[0], stuck_world[1] - anchor[1]];
        let mut fp = [
            -k * stretch[0] - self.contact.pad_damping_nspm * (v_pt[0] - pad_v[0]),
            -k * stretch[1] - self.contact.pad_damping_nspm * (v_pt[1] - pad_v[1]),
        ];
        // The pen lies in the groove it presses into the soft pad: across the axis the groove's
        // walls hold it (wedge friction, up to `pad_groove_lateral` times the load); along the
        // axis only Coulomb friction does.
        let f_axial = fp[0] * dir[0] + fp[1] * dir[1];
        let f_lateral = -fp[0] * dir[1] + fp[1] * dir[0];
        if f_lateral.abs() > self.contact.pad_groove_lateral_n {
            // Climbed out of the groove: it slides off the pad.
            self.fall("out of the groove");
            return;
        }
        if f_axial.abs() > self.contact.pad_mu_static * normal {
            // Axial slip: re-stick under the pad with the spring at the kinetic limit.
            let fa = f_axial.signum() * self.contact.pad_mu_kinetic * normal;
            fp = [
                fa * dir[0] - f_lateral * dir[1],
                fa * dir[1] + f_lateral * dir[0],
            ];
            let slip_axial = -fa / k;
            let slip_lateral = -f_lateral / k;
            let on_axis = [dir[0] * s_pad, dir[1] * s_pad];
            // Keep the lateral stretch, reset the axial one to the kinetic limit.
            self.body.stick_body_m = rot(on_axis, -self.body.yaw_rad);
            let new_world = [com[0] + on_axis[0], com[1] + on_axis[1]];
            let stretch_target = [
                slip_axial * dir[0] - slip_lateral * dir[1],
                slip_axial * dir[1] + slip_lateral * dir[0],
            ];
            self.body.stick_pad_m = [
                new_world[0] - stretch_target[0] - pad[0],
                new_world[1] - stretch_target[1] - pad[1],
            ];
        }
        force[0] += fp[0];
        force[1] += fp[1];
        torque += cross(lever, fp);
        // Torsion: the silicone around the groove twists with the object (weak elastic stick)
        // and dissipates (hysteresis, viscous).
        let tmax = self.contact.pad_mu_static * normal * chord * 0.5;
        let mut tp =
            -self.contact.pad_torsion_nmprad * (self.body.yaw_rad - self.body.stick_yaw_rad);
        if tp.abs() > tmax {
            tp = tp.signum() * tmax;
            self.body.stick_yaw_rad = self.body.yaw_rad + tp / self.contact.pad_torsion_nmprad;
        }
        tp -= self.contact.pad_torsion_damping * self.body.yaw_rate_radps;
        torque += tp;

        // Tilt about the chord end nearest the centre of mass.
        let e = -s_pad; // centre of mass relative to the pad centre, along the axis
        let overhang = e.abs() - chord;
        {
            let b = &mut self.body;
            if b.tilt_rad <= 0.0 {
                b.tilt_side = if e >= 0.0 { 1.0 } else { -1.0 };
            }
            let arm = overhang.max(0.0);
            let i_edge = inertia + m * arm * arm;
            let (sn, cs) = b.tilt_rad.sin_cos();
            let mut moment = m * GRAVITY_MPS2 * overhang * cs
                - inertia * b.yaw_rate_radps.powi(2) * sn * cs
                - self.contact.tilt_damping * b.tilt_rate_radps;
            // The side fingers' friction holds the tilt where it is (flat or sagged) while it
            // can stop it within a step; otherwise it slides against it.
            let stoppable = b.tilt_rate_radps.abs() <= tilt_lock / i_edge * dt;
            if (b.tilt_rad <= 0.0 || stoppable) && moment.abs() <= tilt_lock {
                moment = 0.0;
                b.tilt_rate_radps = 0.0;
            } else {
                moment -= tilt_lock * b.tilt_rate_radps.signum();
            }
            b.tilt_rate_radps += moment / i_edge * dt;
            b.tilt_rad += b.tilt_rate_radps * dt;
            if b.tilt_rad < 0.0 {
                b.tilt_rad = 0.0;
                b.tilt_rate_radps = 0.0;
            }
        }

        // Planar rigid body, semi-implicit Euler.
        let b = &mut self.body;
        b.vel_mps[0] += force[0] / m * dt;
        b.vel_mps[1] += force[1] / m * dt;
        b.yaw_rate_radps += torque / inertia * dt;
        b.com_m[0] += b.vel_mps[0] * dt;
        b.com_m[1] += b.vel_mps[1] * dt;
        b.yaw_rad += b.yaw_rate_radps * dt;
        if b.tilt_rad > self.contact.tilt_drop_rad {
            self.fall("tipped over");
        }
    }

    fn fall(&mut self, reason: &'static str) {
        if self.body.supported {
            // From here on `axis_z_m` is the centre of mass height (see `object_frame`), and
            // the centre of mass keeps the vertical speed the tipping gave it.
            let z = self.com_z();
            let lever = self.body.tilt_side * self.tilt_pivot_from_com();
            let b = &mut self.body;
            b.axis_z_m = z;
            b.vz_mps = lever * b.tilt_rad.cos() * b.tilt_rate_radps;
        }
        let b = &mut self.body;
        if b.supported {
            b.supported = false;
            b.drop_time_secs = Some(self.time_secs);
            b.drop_reason = Some(reason);
            b.drop_yaw_rad = Some(b.yaw_rad);
        }
    }

    /// Object pose in the hand frame: origin at the geometric centre, body +u axis as x,
    /// as (origin metres, unit axis, unit "up" perpendicular).
    pub fn object_frame(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let b = &self.body;
        let (sp, cp) = b.tilt_rad.sin_cos();
        let d = self.axis_dir();
        // Axis dips by tilt on the tilt side.
        let ax = [d[0] * cp, d[1] * cp, -b.tilt_side * sp];
        let up = [d[0] * b.tilt_side * sp, d[1] * b.tilt_side * sp, cp];
        let z_com = self.com_z();
        let cu = self.mass.com_u_m;
        let origin = [
            b.com_m[0] - ax[0] * cu,
            b.com_m[1] - ax[1] * cu,
            z_com - ax[2] * cu,
        ];
        (origin, ax, up)
    }
}
