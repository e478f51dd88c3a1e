//! The soft hand: servo PD tracking with latency and a speed limit, the soft finger's lag, and
//! fingertip positions from the two bending angles (constant-curvature finger).
//!
//! Hand frame: origin at the top of m3's fingertip pad, +z up (towards the camera), +x along
//! the object's axis in the slot, m1 at -x and m2 at +x, both on the +y side of the object.

use softspin_schemas::action::SERVO_COUNT;

/// Hand geometry and servo dynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandParams {
    /// Finger length from base to tip centre, metres.
    pub finger_length_m: f64,
    /// Bending angle per servo angle (tendon and pulley ratio).
    pub bend_per_servo: f64,
    /// Fingertip sphere radius (m1, m2), metres.
    pub tip_radius_m: f64,
    /// Flat pad radius of m3's tip, metres.
    pub pad_radius_m: f64,
    /// Axial distance of m1 and m2 from m3, metres.
    pub side_finger_x_m: f64,
    /// Height of m1/m2 tip centres relative to m3's pad top, metres.
    pub side_finger_z_m: f64,
    /// Servo position-loop natural frequency, rad/s.
    pub servo_omega_radps: f64,
    /// Servo damping ratio.
    pub servo_zeta: f64,
    /// Servo speed limit, rad/s.
    pub servo_max_speed_radps: f64,
    /// Soft finger lag (first order), seconds.
    pub finger_lag_secs: f64,
    /// Mean command latency, seconds.
    pub latency_secs: f64,
}

impl Default for HandParams {
    fn default() -> Self {
        HandParams {
            finger_length_m: 0.090,
            bend_per_servo: 3.0,
            tip_radius_m: 0.008,
            pad_radius_m: 0.009,
            side_finger_x_m: 0.045,
            side_finger_z_m: 0.0,
            servo_omega_radps: 35.0,
            servo_zeta: 0.8,
            servo_max_speed_radps: 6.0,
            finger_lag_secs: 0.012,
            latency_secs: 0.008,
        }
    }
}

/// Servo and finger state of the whole hand.
#[derive(Debug, Clone, PartialEq)]
pub struct HandState {
    /// Servo angles, radians.
    pub servo_rad: [f64; SERVO_COUNT],
    /// Servo speeds, rad/s.
    pub servo_radps: [f64; SERVO_COUNT],
    /// Finger bending angles after the soft lag, radians.
    pub bend_rad: [f64; SERVO_COUNT],
    /// Goal angles (after latency), radians.
    pub goal_rad: [f64; SERVO_COUNT],
    /// Commands waiting out their latency: (apply time, goals).
    pending: Vec<(f64, [f64; SERVO_COUNT])>,
    /// Rest (straight-finger) tip positions in the hand frame, metres, for m1, m2, m3.
    pub home_m: [[f64; 3]; 3],
    /// This trial's latency, seconds.
    pub latency_secs: f64,
}

impl HandState {
    /// A hand with straight fingers whose tips rest at `home_m`.
    pub fn new(home_m: [[f64; 3]; 3], latency_secs: f64) -> Self {
        HandState {
            servo_rad: [0.0; SERVO_COUNT],
            servo_radps: [0.0; SERVO_COUNT],
            bend_rad: [0.0; SERVO_COUNT],
            goal_rad: [0.0; SERVO_COUNT],
            pending: Vec::new(),
            home_m,
            latency_secs,
        }
    }

    /// Queues goal angles (degrees) commanded at `time_secs`.
    pub fn command(&mut self, time_secs: f64, goals_deg: &[f64; SERVO_COUNT]) {
        let mut g = [0.0; SERVO_COUNT];
        for (gi, d) in g.iter_mut().zip(goals_deg) {
            *gi = d.to_radians();
        }
        self.pending.push((time_secs + self.latency_secs, g));
    }

    /// Advances servos and fingers by `dt_secs` to `time_secs`.
    pub fn step(&mut self, params: &HandParams, time_secs: f64, dt_secs: f64) {
        while let Some(&(t, g)) = self.pending.first() {
            if t > time_secs {
                break;
            }
            self.goal_rad = g;
            self.pending.remove(0);
        }
        let w = params.servo_omega_radps;
        let lag = (dt_secs / params.finger_lag_secs).min(1.0);
        for i in 0..SERVO_COUNT {
            let acc = w * w * (self.goal_rad[i] - self.servo_rad[i])
                - 2.0 * params.servo_zeta * w * self.servo_radps[i];
            self.servo_radps[i] = (self.servo_radps[i] + acc * dt_secs)
                .clamp(-params.servo_max_speed_radps, params.servo_max_speed_radps);
            self.servo_rad[i] += self.servo_radps[i] * dt_secs;
            let target = params.bend_per_servo * self.servo_rad[i];
            self.bend_rad[i] += (target - self.bend_rad[i]) * lag;
        }
    }

    /// Tip centre of finger `f` (0 = m1, 1 = m2, 2 = m3) in the hand frame, metres.
    pub fn tip_m(&self, params: &HandParams, f: usize) -> [f64; 3] {
        // Servo a (even id) bends the tip towards -y for positive angles, servo b along +x.
        let by = -self.bend_rad[2 * f];
        let bx = self.bend_rad[2 * f + 1];
        let (dx, dy, dz) = bend_offset(params.finger_length_m, bx, by);
        let h = self.home_m[f];
        [h[0] + dx, h[1] + dy, h[2] + dz]
    }

    /// Servo angles in degrees (what the bus reports).
    pub fn servo_deg(&self) -> [f64; SERVO_COUNT] {
        let mut out = [0.0; SERVO_COUNT];
        for (o, r) in out.iter_mut().zip(&self.servo_rad) {
            *o = r.to_degrees();
        }
        out
    }
}

/// Tip displacement of a constant-curvature finger of length `l` bent by `(bx, by)` radians,
/// relative to the straight finger: lateral `l (1 - cos b) / b` along the bend, height
/// `l sin b / b - l`.
pub fn bend_offset(l: f64, bx: f64, by: f64) -> (f64, f64, f64) {
    let b = (bx * bx + by * by).sqrt();
    if b < 1e-9 {
        return (0.0, 0.0, 0.0);
    }
    let lateral = l * (1.0 - b.cos()) / b;
    let height = l * b.sin() / b - l;
    (lateral * bx / b, lateral * by / b, height)
}
