//! The colour camera's auto exposure settling at the start of a run: the first frames come
//! out under-exposed, as a RealSense's do (Intel's examples drop the first 30 frames for it;
//! users report the first ~5 as dark). Off by default; the tests and the accuracy benchmark
//! turn it on to check that scoring holds on such trials.

/// Frame `k` of a trial (counted from its first delivered frame) is rendered at gain
/// `first_gain + (1 - first_gain) * k / frames` while `k < frames`, and at 1 after.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExposureWarmup {
    /// Gain of the first frame, 0..1 (0.35: a third of the settled brightness).
    pub first_gain: f64,
    /// Frames until the exposure has settled (the gain is 1 from this frame on).
    pub frames: u32,
}

impl ExposureWarmup {
    /// The gain of frame `k`.
    pub fn gain(&self, k: u32) -> f64 {
        if k >= self.frames || self.frames == 0 {
            return 1.0;
        }
        let g0 = self.first_gain.clamp(0.0, 1.0);
        g0 + (1.0 - g0) * f64::from(k) / f64::from(self.frames)
    }

    /// Scales frame `k`'s colour by its gain (rounded; depth is not the colour camera's).
    pub fn apply(&self, rgb: &mut [u8], k: u32) {
        let gain = self.gain(k);
        if gain >= 1.0 {
            return;
        }
        for v in rgb {
            *v = (f64::from(*v) * gain).round() as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gain_rises_linearly_to_one_at_the_settling_frame() {
        let w = ExposureWarmup {
            first_gain: 0.35,
            frames: 5,
        };
        assert_eq!(w.gain(0), 0.35);
        assert!((w.gain(2) - (0.35 + 0.65 * 0.4)).abs() < 1e-12);
        assert_eq!(w.gain(5), 1.0);
        assert_eq!(w.gain(40), 1.0);
        let mut rgb = [200u8, 100, 0];
        w.apply(&mut rgb, 0);
        assert_eq!(rgb, [70, 35, 0]);
        let mut settled = [200u8, 100, 0];
        w.apply(&mut settled, 5);
        assert_eq!(settled, [200, 100, 0]);
    }
}
