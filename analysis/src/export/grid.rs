//! The dataset's frame grid: a trial's frame times checked onto `i / fps` (LeRobot looks a
//! video frame up at `from_timestamp + frame_index / fps` within 1e-4 s, so every frame must
//! sit on one grid), and the other streams (servo states, goals, arm poses) sampled at each
//! frame's capture time by zero-order hold.

/// How far a frame's capture time may lie from its grid time, as a fraction of the frame
/// period: a quarter frame (8.3 ms at 30 fps). A dropped frame moves every later frame a
/// whole period off the grid, and is refused.
pub const MAX_OFF_GRID_FRACTION: f64 = 0.25;

/// A frame that cannot be put on the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct OffGrid {
    /// The frame's index in the trial, from 0.
    pub frame: usize,
    /// Its capture time, seconds from the first frame.
    pub time_s: f64,
    /// Its grid time, `frame / fps`.
    pub grid_s: f64,
}

impl std::fmt::Display for OffGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "frame {} at {:.4} s is {:.1} ms from its grid time {:.4} s (at most a quarter \
             frame is allowed: frames dropped or captured at irregular times)",
            self.frame,
            self.time_s,
            (self.time_s - self.grid_s).abs() * 1e3,
            self.grid_s
        )
    }
}

/// Checks that frame `index` captured at `time_ns` (from the trial start) lies on the grid
/// that starts at `first_ns` with `fps` frames a second.
pub fn check_on_grid(index: usize, time_ns: u64, first_ns: u64, fps: u32) -> Result<(), OffGrid> {
    let time_s = time_ns.saturating_sub(first_ns) as f64 * 1e-9;
    let grid_s = index as f64 / f64::from(fps);
    if (time_s - grid_s).abs() > MAX_OFF_GRID_FRACTION / f64::from(fps) || time_ns < first_ns {
        return Err(OffGrid {
            frame: index,
            time_s,
            grid_s,
        });
    }
    Ok(())
}

/// The frame rate of a recording without one in its metadata (a ROS 2 bag): the median
/// interval between frame times, as a whole number of frames a second; `None` when there
/// are fewer than two frames or the rate is not within 1% of a whole number.
pub fn frame_rate_of(times_ns: &[u64]) -> Option<u32> {
    let mut intervals: Vec<u64> = times_ns
        .windows(2)
        .map(|w| w[1].saturating_sub(w[0]))
        .filter(|&d| d > 0)
        .collect();
    if intervals.is_empty() {
        return None;
    }
    intervals.sort_unstable();
    let median = intervals[intervals.len() / 2] as f64;
    let fps = 1e9 / median;
    let whole = fps.round();
    ((fps - whole).abs() <= 0.01 * whole && whole >= 1.0).then_some(whole as u32)
}

/// A stream of stamped samples (sorted by time), sampled by zero-order hold: the value at
/// `t` is the last sample at or before `t`, what a controller knew at that moment; before
/// the first sample, the first.
#[derive(Debug, Clone, PartialEq)]
pub struct Held<T> {
    samples: Vec<(u64, T)>,
}

impl<T> Held<T> {
    /// A stream from samples in any order (sorted here by time, stable).
    pub fn new(mut samples: Vec<(u64, T)>) -> Held<T> {
        samples.sort_by_key(|(t, _)| *t);
        Held { samples }
    }

    /// The same samples with `origin` taken off their times (saturating at 0: a sample
    /// before the origin is held from it).
    pub fn rebased(self, origin: u64) -> Held<T> {
        Held::new(
            self.samples
                .into_iter()
                .map(|(t, v)| (t.saturating_sub(origin), v))
                .collect(),
        )
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The value held at `t`; `None` only for an empty stream.
    pub fn at(&self, t: u64) -> Option<&T> {
        let after = self.samples.partition_point(|(ts, _)| *ts <= t);
        self.samples
            .get(after.saturating_sub(1))
            .map(|(_, value)| value)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn frames_on_the_grid_pass_and_a_dropped_frame_is_refused() {
        let times: Vec<u64> = (0..10)
            .map(|i| (i as f64 * 1e9 / 30.0).round() as u64)
            .collect();
        for (i, &t) in times.iter().enumerate() {
            check_on_grid(i, t, times[0], 30).unwrap();
        }
        // The 6th frame missing: the later frames are a period late.
        let e = check_on_grid(5, times[6], times[0], 30).unwrap_err();
        assert_eq!(e.frame, 5);
        assert_eq!(frame_rate_of(&times), Some(30));
    }

    #[test]
    fn holding_gives_the_last_sample_at_or_before() {
        let h = Held::new(vec![(10, 'b'), (0, 'a'), (20, 'c')]);
        assert_eq!(h.at(0), Some(&'a'));
        assert_eq!(h.at(9), Some(&'a'));
        assert_eq!(h.at(10), Some(&'b'));
        assert_eq!(h.at(25), Some(&'c'));
        let late = Held::new(vec![(5, 'x')]);
        assert_eq!(late.at(0), Some(&'x'));
    }
}
