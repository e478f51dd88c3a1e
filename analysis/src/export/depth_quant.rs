//! LeRobot's 12-bit logarithmic depth quantisation (`datasets/depth_utils.py`,
//! `quantize_depth` / `dequantize_depth`, LeRobot 0.6): millimetres to codes `0..=4095` so a
//! depth map fits a `gray12le` HEVC stream, more codes for near depth than far.

/// The largest code (12 bits).
pub const QMAX: u16 = 4095;

/// The quantiser's settings, in metres, as `info.json` records them (`video.depth_min`,
/// `video.depth_max`, `video.shift`, `video.use_log`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthQuantisation {
    /// Depth at code 0, metres.
    pub depth_min_m: f64,
    /// Depth at code 4095, metres.
    pub depth_max_m: f64,
    /// Offset added before the logarithm, metres.
    pub shift_m: f64,
    /// Logarithmic (true) or linear codes.
    pub use_log: bool,
}

impl Default for DepthQuantisation {
    /// LeRobot's defaults: 0.01 m to 10 m, shift 3.5 m, logarithmic.
    fn default() -> Self {
        DepthQuantisation {
            depth_min_m: 0.01,
            depth_max_m: 10.0,
            shift_m: 3.5,
            use_log: true,
        }
    }
}

impl DepthQuantisation {
    /// The code of a depth in millimetres (0, invalid, lies below `depth_min` and becomes
    /// code 0, which reads back as `depth_min`).
    pub fn code(&self, depth_mm: u16) -> u16 {
        let mm = |m: f64| m * 1000.0;
        let d = f64::from(depth_mm);
        let norm = if self.use_log {
            let lo = (mm(self.depth_min_m) + mm(self.shift_m)).ln();
            let hi = (mm(self.depth_max_m) + mm(self.shift_m)).ln();
            ((d + mm(self.shift_m)).ln() - lo) / (hi - lo)
        } else {
            (d - mm(self.depth_min_m)) / (mm(self.depth_max_m) - mm(self.depth_min_m))
        };
        (norm * f64::from(QMAX)).round().clamp(0.0, f64::from(QMAX)) as u16
    }

    /// A code back to millimetres (what LeRobot's loader returns, before its rounding).
    pub fn depth_mm(&self, code: u16) -> f64 {
        let q = f64::from(code.min(QMAX)) / f64::from(QMAX);
        let m = if self.use_log {
            let lo = (self.depth_min_m + self.shift_m).ln();
            let hi = (self.depth_max_m + self.shift_m).ln();
            (lo + q * (hi - lo)).exp() - self.shift_m
        } else {
            self.depth_min_m + q * (self.depth_max_m - self.depth_min_m)
        };
        m.clamp(self.depth_min_m, self.depth_max_m) * 1000.0
    }

    /// Every millimetre value's code, for quantising whole frames by lookup.
    pub fn table(&self) -> Vec<u16> {
        (0..=u16::MAX).map(|mm| self.code(mm)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_read_back_within_half_a_step() {
        let q = DepthQuantisation::default();
        for mm in [10_u16, 250, 500, 1000, 3000, 9999] {
            let c = q.code(mm);
            let back = q.depth_mm(c);
            let step = q.depth_mm(c.saturating_add(1).min(QMAX)) - q.depth_mm(c.saturating_sub(1));
            assert!(
                (back - f64::from(mm)).abs() <= step / 2.0,
                "{mm} -> {c} -> {back}"
            );
        }
        assert_eq!(q.code(0), 0);
        assert_eq!(q.code(u16::MAX), QMAX);
    }
}
