//! Masks turned back from what a rolling shutter's rows saw to the frame's mid-exposure.
//!
//! A rolling shutter exposes row `v` at `readout * ((v + 0.5) / H - 0.5)` after the frame's
//! mid-exposure, so a spinning pen is skewed: its tips shift sideways by up to its width at
//! 3 turns/s with an 11 ms readout. A segmenter can only segment what each row shows (the
//! shipped one is trained to); [`RollingShutter`] wraps one and moves each mask pixel back to
//! where the object was at mid-exposure, with the object's motion (its turn about the mask's
//! centroid and the centroid's velocity) estimated from this mask and the one before.
//! `models/segmenter/train.py` (`Unskew`) does the same arithmetic.

use softspin_trial::Frame;

use super::{SegmentError, Segmenter};

/// Masks with fewer pixels than this give no motion estimate (and are left as they are).
pub const MIN_MOTION_PX: usize = 160;

/// Below this largest displacement, frame pixels, a mask is left as it is.
const UNSKEW_MIN_PX: f64 = 0.25;

/// A mask's place and orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MaskPose {
    /// Centroid of the pixel centres, frame pixels.
    centre_px: (f64, f64),
    /// The principal axis' angle, radians in (-pi/2, pi/2].
    axis_rad: f64,
    /// Bounding box, `[u0, u1) x [v0, v1)`.
    bounds: (usize, usize, usize, usize),
}

/// The object's motion in the image, as the row times see it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Motion {
    omega_rad_s: f64,
    velocity_px_s: (f64, f64),
}

/// A segmenter whose masks are turned back to the frame's mid-exposure (see the module
/// doc); with a readout of 0 (a global shutter, or a camera that does not say) it returns
/// its inner segmenter's masks unchanged.
pub struct RollingShutter<S> {
    inner: S,
    readout_ms: f64,
    width: usize,
    height: usize,
    /// The last raw mask's capture time (ns) and pose.
    last: Option<(u64, MaskPose)>,
}

impl<S: Segmenter> RollingShutter<S> {
    /// Wraps `inner` for frames of `width` x `height` whose rows are read out over
    /// `readout_ms` (first row to last).
    pub fn new(inner: S, readout_ms: f64, width: u32, height: u32) -> Self {
        RollingShutter {
            inner,
            readout_ms: if readout_ms.is_finite() && readout_ms > 0.0 {
                readout_ms
            } else {
                0.0
            },
            width: width as usize,
            height: height as usize,
            last: None,
        }
    }

    /// Wraps `inner` for the frames of `trial`: its calibration's size, the readout its
    /// metadata gives.
    pub fn for_trial(inner: S, trial: &softspin_trial::Trial) -> Self {
        let k = &trial.calibration;
        RollingShutter::new(inner, trial.color_readout_ms(), k.width, k.height)
    }

    /// The wrapped segmenter.
    pub fn inner(&self) -> &S {
        &self.inner
    }

    /// The wrapped segmenter, to take what it reports (its stage times).
    pub fn inner_mut(&mut self) -> &mut S {
        &mut self.inner
    }

    fn correct(&mut self, frame: &Frame, raw: Vec<bool>) -> Vec<bool> {
        if self.readout_ms <= 0.0 || raw.len() != self.width * self.height {
            return raw;
        }
        let pose = mask_pose(&raw, self.width);
        let prev = std::mem::replace(&mut self.last, pose.map(|p| (frame.time_ns, p)));
        let (Some((t0, before)), Some(after)) = (prev, pose) else {
            return raw;
        };
        let dt_s = frame.time_ns.saturating_sub(t0) as f64 * 1e-9;
        if dt_s <= 0.0 {
            return raw;
        }
        let motion = motion_between(&before, &after, dt_s);
        unskew(
            &raw,
            (self.width, self.height),
            &after,
            motion,
            self.readout_ms,
        )
        .unwrap_or(raw)
    }
}

impl<S: Segmenter> Segmenter for RollingShutter<S> {
    fn prompt(&mut self, frame: &Frame, points_px: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
        let raw = self.inner.prompt(frame, points_px)?;
        self.last = None;
        Ok(self.correct(frame, raw))
    }

    fn propagate(&mut self, frame: &Frame) -> Result<Vec<bool>, SegmentError> {
        let raw = self.inner.propagate(frame)?;
        Ok(self.correct(frame, raw))
    }
}

/// Seconds from the frame's mid-exposure to the exposure of the row at `v_px` (pixel
/// centres at `row + 0.5`).
fn row_time_s(v_px: f64, height: usize, readout_ms: f64) -> f64 {
    readout_ms * 1e-3 * (v_px / height as f64 - 0.5)
}

/// Centroid, principal axis and bounds of a mask; none below [`MIN_MOTION_PX`] pixels.
fn mask_pose(mask: &[bool], width: usize) -> Option<MaskPose> {
    let (mut n, mut su, mut sv, mut suu, mut svv, mut suv) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut u0, mut u1, mut v0, mut v1) = (usize::MAX, 0, usize::MAX, 0);
    // Masks are mostly empty: whole rows without a set pixel are skipped.
    for (v, row) in mask.chunks(width.max(1)).enumerate() {
        if !row.iter().fold(false, |any, &m| any | m) {
            continue;
        }
        for (u, _) in row.iter().enumerate().filter(|(_, m)| **m) {
            let (x, y) = (u as f64 + 0.5, v as f64 + 0.5);
            n += 1;
            su += x;
            sv += y;
            suu += x * x;
            svv += y * y;
            suv += x * y;
            u0 = u0.min(u);
            u1 = u1.max(u + 1);
            v0 = v0.min(v);
            v1 = v1.max(v + 1);
        }
    }
    if n < MIN_MOTION_PX {
        return None;
    }
    let nf = n as f64;
    let (cu, cv) = (su / nf, sv / nf);
    let (cuu, cvv, cuv) = (suu / nf - cu * cu, svv / nf - cv * cv, suv / nf - cu * cv);
    Some(MaskPose {
        centre_px: (cu, cv),
        axis_rad: 0.5 * (2.0 * cuv).atan2(cuu - cvv),
        bounds: (u0, u1, v0, v1),
    })
}

/// The motion from `before` to `after`, `dt_s` apart; the axis is known modulo pi, so the
/// turn between them is taken within +-90 degrees.
fn motion_between(before: &MaskPose, after: &MaskPose, dt_s: f64) -> Motion {
    use std::f64::consts::{FRAC_PI_2, PI};
    let turn = (after.axis_rad - before.axis_rad + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    Motion {
        omega_rad_s: turn / dt_s,
        velocity_px_s: (
            (after.centre_px.0 - before.centre_px.0) / dt_s,
            (after.centre_px.1 - before.centre_px.1) / dt_s,
        ),
    }
}

/// `mask` (what each row saw) at the frame's mid-exposure: each output pixel takes the
/// pixel its point had moved to at its source row's time (two fixed-point steps on the row:
/// the output row's time, then the row that gives).
/// None when no pixel moves by [`UNSKEW_MIN_PX`].
fn unskew(
    mask: &[bool],
    (width, height): (usize, usize),
    pose: &MaskPose,
    motion: Motion,
    readout_ms: f64,
) -> Option<Vec<bool>> {
    let (cu, cv) = pose.centre_px;
    let (u0, u1, v0, v1) = pose.bounds;
    let r_px = (cu - u0 as f64)
        .abs()
        .max((u1 as f64 - cu).abs())
        .hypot((cv - v0 as f64).abs().max((v1 as f64 - cv).abs()));
    let (vu, vv) = motion.velocity_px_s;
    let reach_px = (motion.omega_rad_s.abs() * r_px + vu.hypot(vv)) * readout_ms * 1e-3 / 2.0;
    if !reach_px.is_finite() || reach_px < UNSKEW_MIN_PX {
        return None;
    }
    let margin = reach_px.ceil() as usize + 2;
    let (bu0, bu1) = (u0.saturating_sub(margin), (u1 + margin).min(width));
    let (bv0, bv1) = (v0.saturating_sub(margin), (v1 + margin).min(height));
    let omega = motion.omega_rad_s;
    // Each row's mask columns: an output pixel can only take a mask pixel within `margin`
    // rows and columns of it, so each output row need only look at the columns its nearby
    // rows' spans reach (a thin pen's rows are a few dozen pixels wide, its box hundreds).
    let spans: Vec<Option<(usize, usize)>> = (v0..v1)
        .map(|v| {
            let row = &mask[v * width + u0..v * width + u1];
            let first = row.iter().position(|&m| m)?;
            let last = row.iter().rposition(|&m| m)?;
            Some((u0 + first, u0 + last + 1))
        })
        .collect();
    let mut out = mask.to_vec();
    for qv in bv0..bv1 {
        let near = qv.saturating_sub(margin).max(v0)..(qv + margin + 1).min(v1);
        let Some((lo, hi)) = near
            .filter_map(|v| spans[v - v0])
            .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
        else {
            continue;
        };
        let (cu0, cu1) = (lo.saturating_sub(margin).max(bu0), (hi + margin).min(bu1));
        let qy = qv as f64 + 0.5;
        let dv = qy - cv;
        // The first step takes the output row's time: one sine and cosine per row.
        let dt0 = row_time_s(qy, height, readout_ms);
        let (s0, c0) = (omega * dt0).sin_cos();
        for qu in cu0..cu1 {
            let du = qu as f64 + 0.5 - cu;
            let pv0 = cv + vv * dt0 + s0 * du + c0 * dv;
            // The second, the source row's time; its angle is small (under 0.1 rad at 3
            // turns/s and a 20 ms readout), so a series to a^5 is exact to 1e-9.
            let dt = row_time_s(pv0, height, readout_ms);
            let (s, c) = small_sin_cos(omega * dt);
            let pu = cu + vu * dt + c * du - s * dv;
            let pv = cv + vv * dt + s * du + c * dv;
            let inside = pu >= 0.0 && pv >= 0.0 && pu < width as f64 && pv < height as f64;
            out[qv * width + qu] = inside && mask[pv as usize * width + pu as usize];
        }
    }
    Some(out)
}

/// `(sin a, cos a)` by their series to the fifth and sixth power: for |a| < 0.3 within
/// 5e-8 (a^7 / 5040), and far cheaper than `sin_cos` per pixel.
fn small_sin_cos(a: f64) -> (f64, f64) {
    if a.abs() > 0.3 {
        return a.sin_cos();
    }
    let a2 = a * a;
    let sin = a * (1.0 - a2 / 6.0 * (1.0 - a2 / 20.0));
    let cos = 1.0 - a2 / 2.0 * (1.0 - a2 / 12.0 * (1.0 - a2 / 30.0));
    (sin, cos)
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 640;
    const H: usize = 480;

    /// A bar 12 px wide (a pen at 0.4 m) through `(cu, cv)` at `angle_rad`, `half_len` pixels each side; with a
    /// readout, each row drawn at its own time of a bar turning at `omega` about its centre.
    fn bar(
        cu: f64,
        cv: f64,
        angle_rad: f64,
        half_len: f64,
        omega: f64,
        readout_ms: f64,
    ) -> Vec<bool> {
        let mut m = vec![false; W * H];
        for v in 0..H {
            let y = v as f64 + 0.5;
            let a = angle_rad + omega * row_time_s(y, H, readout_ms);
            let (s, c) = a.sin_cos();
            for u in 0..W {
                let (dx, dy) = (u as f64 + 0.5 - cu, y - cv);
                let along = dx * c + dy * s;
                let across = -dx * s + dy * c;
                m[v * W + u] = along.abs() <= half_len && across.abs() <= 6.0;
            }
        }
        m
    }

    fn iou(a: &[bool], b: &[bool]) -> f64 {
        let inter = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
        let union = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
        inter as f64 / union as f64
    }

    #[test]
    fn the_small_angle_series_matches_sin_and_cos() {
        for i in -300..=300 {
            let a = f64::from(i) * 1e-3;
            let (s, c) = small_sin_cos(a);
            assert!(
                (s - a.sin()).abs() < 5e-8 && (c - a.cos()).abs() < 5e-8,
                "{a}"
            );
        }
        assert_eq!(small_sin_cos(1.0), 1.0f64.sin_cos());
    }

    #[test]
    fn a_skewed_spinning_bar_is_turned_back_to_mid_exposure() {
        // 3 turns/s, an 11 ms readout, a bar 200 px long near upright (a pen at 0.4 m): the rows saw its tips
        // a pen's width away from where they were at mid-exposure.
        let omega = 3.0 * std::f64::consts::TAU;
        let (cu, cv) = (320.0, 240.0);
        let truth = bar(cu, cv, 1.4, 100.0, 0.0, 0.0);
        let seen = bar(cu, cv, 1.4, 100.0, omega, 11.0);
        assert!(
            iou(&seen, &truth) < 0.9,
            "the skew is visible: {}",
            iou(&seen, &truth)
        );
        let pose = mask_pose(&seen, W).expect("a pose");
        let motion = Motion {
            omega_rad_s: omega,
            velocity_px_s: (0.0, 0.0),
        };
        let back = unskew(&seen, (W, H), &pose, motion, 11.0).expect("moved");
        assert!(
            iou(&back, &truth) > 0.95,
            "turned back: {}",
            iou(&back, &truth)
        );
    }

    #[test]
    fn the_wrapper_estimates_the_turn_from_the_mask_before() {
        struct Frames(Vec<Vec<bool>>);
        impl Segmenter for Frames {
            fn prompt(&mut self, _: &Frame, _: &[[f64; 2]]) -> Result<Vec<bool>, SegmentError> {
                Ok(self.0.remove(0))
            }
            fn propagate(&mut self, _: &Frame) -> Result<Vec<bool>, SegmentError> {
                Ok(self.0.remove(0))
            }
        }
        let omega = 2.5 * std::f64::consts::TAU;
        let period_s = 1.0 / 30.0;
        let angle = |k: f64| 0.3 + omega * period_s * k;
        let seen: Vec<Vec<bool>> = (0..2)
            .map(|k| bar(300.0, 250.0, angle(f64::from(k)), 100.0, omega, 11.0))
            .collect();
        let truth = bar(300.0, 250.0, angle(1.0), 100.0, 0.0, 0.0);
        let frame = |k: u32| Frame {
            index: k,
            time_ns: u64::from(k) * 33_333_333,
            rgb: Vec::new(),
            depth_mm: Vec::new(),
        };
        let mut rs = RollingShutter::new(Frames(seen.clone()), 11.0, W as u32, H as u32);
        let first = rs.prompt(&frame(0), &[]).expect("prompt");
        assert_eq!(first, seen[0], "a prompted mask has no motion to undo");
        let second = rs.propagate(&frame(1)).expect("propagate");
        assert!(
            iou(&seen[1], &truth) < 0.9,
            "the skew is visible: {}",
            iou(&seen[1], &truth)
        );
        assert!(
            iou(&second, &truth) > 0.93,
            "turned back: {}",
            iou(&second, &truth)
        );

        let mut global = RollingShutter::new(Frames(seen.clone()), 0.0, W as u32, H as u32);
        global.prompt(&frame(0), &[]).expect("prompt");
        assert_eq!(global.propagate(&frame(1)).expect("propagate"), seen[1]);
    }
}
