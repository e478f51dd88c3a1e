//! Feature statistics as LeRobot's `meta/stats.json` and the episodes table hold them:
//! `min`, `max`, `mean`, `std` (population), `count` and the quantiles `q01`, `q10`, `q50`,
//! `q90`, `q99` (numpy's linear interpolation). Vectors per dimension; images per channel
//! (shape `[C,1,1]`), colour divided by 255, depth in millimetres. Computed exactly: every
//! value of every frame (images through per-channel histograms, so whole frames cost a
//! counter increment a pixel).

use serde_json::{Value, json};

/// The quantiles LeRobot keeps (`DEFAULT_QUANTILES`), with their keys.
pub const QUANTILES: [(f64, &str); 5] = [
    (0.01, "q01"),
    (0.10, "q10"),
    (0.50, "q50"),
    (0.90, "q90"),
    (0.99, "q99"),
];

/// One feature's statistics, one value per dimension (or channel).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureStats {
    /// Smallest value.
    pub min: Vec<f64>,
    /// Largest value.
    pub max: Vec<f64>,
    /// Mean.
    pub mean: Vec<f64>,
    /// Population standard deviation.
    pub std: Vec<f64>,
    /// Frames counted.
    pub count: u64,
    /// The [`QUANTILES`], in order, each one value per dimension.
    pub quantiles: Vec<Vec<f64>>,
}

impl FeatureStats {
    /// As JSON: vectors as lists; with `image`, each value as `[[v]]` (shape `[C,1,1]`).
    pub fn to_json(&self, image: bool) -> Value {
        let shape = |v: &[f64]| -> Value {
            if image {
                Value::Array(v.iter().map(|x| json!([[x]])).collect())
            } else {
                json!(v)
            }
        };
        let mut map = serde_json::Map::new();
        map.insert("min".into(), shape(&self.min));
        map.insert("max".into(), shape(&self.max));
        map.insert("mean".into(), shape(&self.mean));
        map.insert("std".into(), shape(&self.std));
        map.insert("count".into(), json!([self.count]));
        for ((_, key), q) in QUANTILES.iter().zip(&self.quantiles) {
            map.insert((*key).into(), shape(q));
        }
        Value::Object(map)
    }
}

/// Statistics of `rows` (one row per frame, each of the same width).
pub fn of_rows(rows: &[Vec<f64>]) -> FeatureStats {
    let width = rows.first().map_or(0, Vec::len);
    let n = rows.len();
    let mut stats = FeatureStats {
        min: Vec::with_capacity(width),
        max: Vec::with_capacity(width),
        mean: Vec::with_capacity(width),
        std: Vec::with_capacity(width),
        count: n as u64,
        quantiles: vec![Vec::with_capacity(width); QUANTILES.len()],
    };
    for k in 0..width {
        let mut column: Vec<f64> = rows
            .iter()
            .map(|r| r.get(k).copied().unwrap_or(0.0))
            .collect();
        column.sort_by(f64::total_cmp);
        let mean = column.iter().sum::<f64>() / n.max(1) as f64;
        let var = column.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n.max(1) as f64;
        stats.min.push(column.first().copied().unwrap_or(0.0));
        stats.max.push(column.last().copied().unwrap_or(0.0));
        stats.mean.push(mean);
        stats.std.push(var.sqrt());
        for (slot, (q, _)) in stats.quantiles.iter_mut().zip(QUANTILES) {
            slot.push(interpolated(n, q, |i| column[i]));
        }
    }
    stats
}

/// numpy's linear quantile of `n` sorted values read through `value(i)`.
fn interpolated(n: usize, q: f64, value: impl Fn(usize) -> f64) -> f64 {
    if n == 0 {
        return 0.0;
    }
    let h = (n - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    let (a, b) = (value(lo), value(hi));
    a + (h - lo as f64) * (b - a)
}

/// Per-channel histograms of integer pixel values (8-bit colour, 16-bit depth) over frames.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelHistograms {
    /// `counts[channel][value]`.
    pub counts: Vec<Vec<u64>>,
    /// Frames added.
    pub frames: u64,
}

impl ChannelHistograms {
    /// Empty histograms of `channels` channels of `bins` values each.
    pub fn new(channels: usize, bins: usize) -> ChannelHistograms {
        ChannelHistograms {
            counts: vec![vec![0; bins]; channels],
            frames: 0,
        }
    }

    /// Adds one interleaved 8-bit frame (`rgb8`).
    pub fn add_u8(&mut self, pixels: &[u8]) {
        let c = self.counts.len().max(1);
        for px in pixels.chunks_exact(c) {
            for (ch, &v) in px.iter().enumerate() {
                self.counts[ch][usize::from(v)] += 1;
            }
        }
        self.frames += 1;
    }

    /// Adds one single-channel 16-bit frame (depth, millimetres).
    pub fn add_u16(&mut self, pixels: &[u16]) {
        if let Some(h) = self.counts.first_mut() {
            for &v in pixels {
                h[usize::from(v)] += 1;
            }
        }
        self.frames += 1;
    }

    /// Adds another histogram of the same shape.
    pub fn merge(&mut self, other: &ChannelHistograms) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
        self.frames += other.frames;
    }

    /// The statistics, each value divided by `scale` (255 for colour, 1 for depth).
    pub fn stats(&self, scale: f64) -> FeatureStats {
        let mut s = FeatureStats {
            min: vec![],
            max: vec![],
            mean: vec![],
            std: vec![],
            count: self.frames,
            quantiles: vec![vec![]; QUANTILES.len()],
        };
        for h in &self.counts {
            let n: u64 = h.iter().sum();
            let nz = || h.iter().enumerate().filter(|(_, c)| **c > 0);
            let min = nz().next().map_or(0, |(v, _)| v) as f64;
            let max = nz().next_back().map_or(0, |(v, _)| v) as f64;
            let total = n.max(1) as f64;
            let mean = nz().map(|(v, &c)| v as f64 * c as f64).sum::<f64>() / total;
            let var = nz()
                .map(|(v, &c)| (v as f64 - mean).powi(2) * c as f64)
                .sum::<f64>()
                / total;
            // The i-th smallest value (from 0) through the cumulative counts.
            let cumulative: Vec<(usize, u64)> = nz()
                .scan(0_u64, |acc, (v, &c)| {
                    *acc += c;
                    Some((v, *acc))
                })
                .collect();
            let nth = |i: usize| -> f64 {
                let k = cumulative.partition_point(|&(_, cum)| cum <= i as u64);
                cumulative.get(k).map_or(max, |&(v, _)| v as f64)
            };
            s.min.push(min / scale);
            s.max.push(max / scale);
            s.mean.push(mean / scale);
            s.std.push(var.sqrt() / scale);
            for (slot, (q, _)) in s.quantiles.iter_mut().zip(QUANTILES) {
                slot.push(interpolated(n as usize, q, nth) / scale);
            }
        }
        s
    }

    /// The non-empty bins as `[value, count]` pairs per channel (how an episode keeps its
    /// histograms until the dataset's statistics are made).
    pub fn to_sparse(&self) -> Vec<Vec<(u32, u64)>> {
        self.counts
            .iter()
            .map(|h| {
                h.iter()
                    .enumerate()
                    .filter(|(_, c)| **c > 0)
                    .map(|(v, &c)| (v as u32, c))
                    .collect()
            })
            .collect()
    }

    /// Back from [`ChannelHistograms::to_sparse`]; values past `bins` are dropped.
    pub fn from_sparse(sparse: &[Vec<(u32, u64)>], bins: usize, frames: u64) -> ChannelHistograms {
        let mut h = ChannelHistograms::new(sparse.len(), bins);
        for (ch, pairs) in sparse.iter().enumerate() {
            for &(v, c) in pairs {
                if let Some(slot) = h.counts[ch].get_mut(v as usize) {
                    *slot += c;
                }
            }
        }
        h.frames = frames;
        h
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn quantiles_interpolate_as_numpy_does() {
        // numpy.quantile([1, 2, 3, 4], [0.01, 0.1, 0.5, 0.9, 0.99]) = 1.03, 1.3, 2.5, 3.7, 3.97
        let rows: Vec<Vec<f64>> = [1.0, 2.0, 3.0, 4.0].iter().map(|&x| vec![x]).collect();
        let s = of_rows(&rows);
        let q: Vec<f64> = s.quantiles.iter().map(|q| q[0]).collect();
        for (a, b) in q.iter().zip([1.03, 1.3, 2.5, 3.7, 3.97]) {
            assert!((a - b).abs() < 1e-12, "{q:?}");
        }
        assert!((s.std[0] - 1.118_033_988_749_895).abs() < 1e-12);
        // The same values as a histogram give the same statistics.
        let mut h = ChannelHistograms::new(1, 256);
        h.add_u8(&[1, 2, 3, 4]);
        let hs = h.stats(1.0);
        assert_eq!(hs.quantiles, s.quantiles);
        assert_eq!((hs.min[0], hs.max[0], hs.mean[0]), (1.0, 4.0, 2.5));
    }
}
