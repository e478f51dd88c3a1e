//! The region of interest: the rectangle of the whole-frame encoder input that a segmenter
//! encodes for a frame, chosen from the last mask (its box, a margin, aligned to what the
//! graphs take), and the low-resolution logits moved between a crop and the whole frame's
//! grid. The pen covers a few percent of a frame, so encoding its neighbourhood instead of
//! the whole frame is most of the model's work saved.

/// A rectangle `[x, x + w) x [y, y + h)` of the whole-frame encoder input, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct Rect {
    /// Left column.
    pub x: usize,
    /// Top row.
    pub y: usize,
    /// Columns.
    pub w: usize,
    /// Rows.
    pub h: usize,
}

impl Rect {
    /// All of a `w x h` image.
    pub fn whole((w, h): (usize, usize)) -> Rect {
        Rect { x: 0, y: 0, w, h }
    }

    /// Covers all of a `w x h` image.
    pub fn is_whole(&self, (w, h): (usize, usize)) -> bool {
        *self == Rect::whole((w, h))
    }

    /// The same rectangle in units `k` times larger (input pixels to mask cells: `k` = the
    /// mask stride); the rectangle's edges are multiples of `k`.
    pub fn shrunk(&self, k: usize) -> Rect {
        let k = k.max(1);
        Rect {
            x: self.x / k,
            y: self.y / k,
            w: self.w / k,
            h: self.h / k,
        }
    }
}

/// How the crop follows the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropRule {
    /// Added around the last mask's box on every side, input pixels.
    pub margin: usize,
    /// Crop edges and sizes are multiples of this (the graphs' input multiple).
    pub multiple: usize,
    /// Smallest crop side, input pixels.
    pub min_side: usize,
}

/// The box `[x0, y0, x1, y1)` of the positive logits of a whole-frame `grid` (`gw x gh`
/// cells of `mask_stride` input pixels), input pixels; `None` when no logit is positive.
pub fn mask_box(grid: &[f32], (gw, gh): (usize, usize), mask_stride: usize) -> Option<[usize; 4]> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for (row, line) in grid.chunks_exact(gw.max(1)).take(gh).enumerate() {
        let Some(first) = line.iter().position(|v| *v > 0.0) else {
            continue;
        };
        let last = line.iter().rposition(|v| *v > 0.0).unwrap_or(first);
        x0 = x0.min(first);
        x1 = x1.max(last + 1);
        y0 = y0.min(row);
        y1 = y1.max(row + 1);
    }
    let s = mask_stride.max(1);
    (x0 != usize::MAX).then_some([x0 * s, y0 * s, x1 * s, y1 * s])
}

/// The crop around a box (input pixels): grown by the rule's margin plus `extra`, aligned
/// outward to the multiple, at least `min_side` a side, inside the `input` size.
pub fn crop_for(b: [usize; 4], input: (usize, usize), rule: &CropRule, extra: usize) -> Rect {
    let rule = CropRule {
        margin: rule.margin + extra,
        ..*rule
    };
    let x = span(b[0], b[2], input.0, &rule);
    let y = span(b[1], b[3], input.1, &rule);
    Rect {
        x: x.0,
        y: y.0,
        w: x.1 - x.0,
        h: y.1 - y.0,
    }
}

/// The crop's logits (`r` in cells, of a `gw x gh` grid) reach one of its edges that is not
/// the frame's: the object may go on beyond the crop.
pub fn reaches_inner_edge(part: &[f32], r: Rect, (gw, gh): (usize, usize)) -> bool {
    let (w, h) = (r.w, r.h);
    if w == 0 || h == 0 || part.len() < w * h {
        return false;
    }
    let positive = |x: usize, y: usize| part[y * w + x] > 0.0;
    (r.x > 0 && (0..h).any(|y| positive(0, y)))
        || (r.x + w < gw && (0..h).any(|y| positive(w - 1, y)))
        || (r.y > 0 && (0..w).any(|x| positive(x, 0)))
        || (r.y + h < gh && (0..w).any(|x| positive(x, h - 1)))
}

/// One axis of [`crop_for`]: `[a, b)` grown, aligned and clamped to `[0, len)`.
fn span(a: usize, b: usize, len: usize, rule: &CropRule) -> (usize, usize) {
    let m = rule.multiple.max(1);
    let mut lo = a.saturating_sub(rule.margin) / m * m;
    let mut hi = (b + rule.margin).div_ceil(m) * m;
    let min = rule.min_side.div_ceil(m) * m;
    if hi - lo < min {
        let grow = min - (hi - lo);
        lo = lo.saturating_sub(grow / m / 2 * m);
        hi = lo + min;
    }
    let len_m = len / m * m;
    if hi > len_m {
        lo = lo.saturating_sub(hi - len_m);
        hi = len_m;
    }
    (lo, hi)
}

/// The cells of `grid` (`gw` wide, row-major) under `r` (cells), row-major.
pub fn slice(grid: &[f32], gw: usize, r: Rect) -> Vec<f32> {
    let mut out = Vec::with_capacity(r.w * r.h);
    for row in r.y..r.y + r.h {
        let start = row * gw + r.x;
        out.extend_from_slice(&grid[start..start + r.w]);
    }
    out
}

/// A `gw x gh` grid of `fill` with `part` (`r.w x r.h`) at `r` (cells).
pub fn paste(part: &[f32], r: Rect, (gw, gh): (usize, usize), fill: f32) -> Vec<f32> {
    let mut out = vec![fill; gw * gh];
    for (row, line) in part.chunks_exact(r.w.max(1)).take(r.h).enumerate() {
        let start = (r.y + row) * gw + r.x;
        out[start..start + r.w].copy_from_slice(line);
    }
    out
}

/// The square of a `width x height` frame (frame pixels) around the projection of a box in
/// the camera's optical frame (`min_m`..`max_m`, metres, in front of the camera), with
/// `margin_px` on every side: its side is the projection's larger extent, at most the
/// frame's smaller side, centred on the projection and moved inside the frame. The
/// fingertip box is known before any frame is seen, so this crop is fixed for a trial.
pub fn box_square(
    k: &softspin_schemas::camera::Intrinsics,
    (min_m, max_m): ([f64; 3], [f64; 3]),
    margin_px: u32,
) -> Rect {
    let (fw, fh) = (k.width as f64, k.height as f64);
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for corner in 0..8 {
        let x = if corner & 1 == 0 { min_m[0] } else { max_m[0] };
        let y = if corner & 2 == 0 { min_m[1] } else { max_m[1] };
        let z = (if corner & 4 == 0 { min_m[2] } else { max_m[2] }).max(1e-3);
        let (u, v) = (k.cx + k.fx * x / z, k.cy + k.fy * y / z);
        (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
    }
    let margin = f64::from(margin_px);
    let limit = fw.min(fh);
    let side = ((u1 - u0).max(v1 - v0) + 2.0 * margin).clamp(1.0, limit);
    let centre = |lo: f64, hi: f64, extent: f64| {
        let c = ((lo + hi) / 2.0).clamp(0.0, extent);
        (c - side / 2.0).clamp(0.0, extent - side)
    };
    let side_px = side.floor() as usize;
    Rect {
        x: centre(u0, u1, fw).round() as usize,
        y: centre(v0, v1, fh).round() as usize,
        w: side_px,
        h: side_px,
    }
    .inside((k.width as usize, k.height as usize))
}

impl Rect {
    /// Moved (then cut) so it lies inside a `w x h` image.
    pub fn inside(self, (w, h): (usize, usize)) -> Rect {
        let cw = self.w.min(w);
        let ch = self.h.min(h);
        Rect {
            x: self.x.min(w - cw),
            y: self.y.min(h - ch),
            w: cw,
            h: ch,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RULE: CropRule = CropRule {
        margin: 16,
        multiple: 8,
        min_side: 32,
    };

    /// The crop a segmenter takes around a 160x120 grid's mask (stride 2, input 320x240).
    fn crop_around(grid: &[f32]) -> Option<Rect> {
        mask_box(grid, (160, 120), 2).map(|b| crop_for(b, (320, 240), &RULE, 0))
    }

    fn grid_with(cells: &[(usize, usize)], (gw, gh): (usize, usize)) -> Vec<f32> {
        let mut g = vec![-5.0; gw * gh];
        for &(x, y) in cells {
            g[y * gw + x] = 3.0;
        }
        g
    }

    #[test]
    fn the_crop_is_the_box_with_its_margin_aligned_outward() {
        // Cells (40..=50, 30..=33) of a 160x120 grid at stride 2: input x 80..102, y 60..68.
        let cells: Vec<_> = (40..=50)
            .flat_map(|x| (30..=33).map(move |y| (x, y)))
            .collect();
        let r = crop_around(&grid_with(&cells, (160, 120))).unwrap();
        assert_eq!(
            r,
            Rect {
                x: 64,
                y: 40,
                w: 56,
                h: 48
            }
        );
        assert!([r.x, r.y, r.w, r.h].iter().all(|v| v.is_multiple_of(8)));
    }

    #[test]
    fn a_crop_at_the_frame_edge_stays_inside_and_keeps_its_size() {
        let r = crop_around(&grid_with(&[(159, 119), (158, 110)], (160, 120))).unwrap();
        assert_eq!(r.x + r.w, 320);
        assert_eq!(r.y + r.h, 240);
        assert!(r.w >= 32 && r.h >= 32);
    }

    #[test]
    fn a_single_cell_gets_the_smallest_crop_around_it() {
        let r = crop_around(&grid_with(&[(80, 60)], (160, 120))).unwrap();
        assert!(r.w >= 32 && r.h >= 32, "{r:?}");
        assert!(r.x <= 160 && r.x + r.w >= 162, "{r:?}");
    }

    #[test]
    fn no_positive_logit_gives_no_crop() {
        assert_eq!(crop_around(&vec![-1.0; 160 * 120]), None);
    }

    #[test]
    fn slice_then_paste_puts_the_cells_back_where_they_were() {
        let (gw, gh) = (10, 6);
        let grid: Vec<f32> = (0..gw * gh).map(|v| v as f32).collect();
        let r = Rect {
            x: 2,
            y: 1,
            w: 5,
            h: 3,
        };
        let part = slice(&grid, gw, r);
        assert_eq!(part[0], 12.0);
        assert_eq!(part[5], 22.0);
        let back = paste(&part, r, (gw, gh), -1.0);
        for y in 0..gh {
            for x in 0..gw {
                let inside = (2..7).contains(&x) && (1..4).contains(&y);
                let want = if inside { grid[y * gw + x] } else { -1.0 };
                assert_eq!(back[y * gw + x], want, "({x}, {y})");
            }
        }
    }

    #[test]
    fn logits_on_an_inner_edge_are_seen_and_on_the_frames_edge_are_not() {
        let r = Rect {
            x: 0,
            y: 4,
            w: 4,
            h: 3,
        };
        let mut part = vec![-1.0; 12];
        part[4] = 2.0; // column 0, row 1: the frame's left edge (r.x == 0)
        assert!(!reaches_inner_edge(&part, r, (10, 10)));
        part[7] = 2.0; // column 3, row 1: the crop's right edge, inside the frame
        assert!(reaches_inner_edge(&part, r, (10, 10)));
        assert!(
            !reaches_inner_edge(&part, r, (4, 10)),
            "the frame ends there"
        );
    }

    #[test]
    fn the_fingertip_box_gives_a_square_inside_the_frame_around_its_projection() {
        let k = softspin_schemas::camera::Intrinsics::D435_640X480;
        // A small box on the axis: its projection, a margin, square.
        let r = box_square(&k, ([-0.05, -0.05, 0.4], [0.05, 0.05, 0.44]), 10);
        assert_eq!((r.w, r.h), (173, 173));
        assert!((r.x + r.w / 2).abs_diff(320) <= 1 && (r.y + r.h / 2).abs_diff(240) <= 1);
        // The default box covers more than the frame: the largest square, centred.
        let r = box_square(&k, ([-0.2, -0.2, 0.38], [0.2, 0.2, 0.46]), 32);
        assert_eq!(
            r,
            Rect {
                x: 80,
                y: 0,
                w: 480,
                h: 480
            }
        );
        // Off to one side: moved inside the frame.
        let r = box_square(&k, ([0.1, -0.05, 0.4], [0.3, 0.05, 0.44]), 0);
        assert_eq!(r.x + r.w, 640);
    }
}
