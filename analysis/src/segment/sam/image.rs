//! The frame to the encoder's input and the logits back to the frame: bilinear resizing with
//! half-pixel centres (as ONNX `Resize` and OpenCV do, so Python pipelines see the same
//! inputs), the exact-halving fast path, normalisation into CHW, and the mask upsampled only
//! where the region of interest is.

use crate::segment::crop::Rect;
use crate::segment::manifest::Preprocess;

/// Bilinear resize (half-pixel centres, edge clamped) of an interleaved `channels`-channel
/// image, as OpenCV's `INTER_LINEAR` and ONNX `Resize` (linear, half_pixel) do.
pub fn resize_bilinear(
    src: &[f32],
    (sw, sh): (usize, usize),
    channels: usize,
    (dw, dh): (usize, usize),
) -> Vec<f32> {
    let mut out = vec![0.0_f32; dw * dh * channels];
    let taps =
        |d: usize, s: usize| -> Vec<(usize, usize, f32)> { (0..d).map(|i| tap(i, d, s)).collect() };
    let xs = taps(dw, sw);
    let ys = taps(dh, sh);
    // Separable: every source row interpolated along x once, then rows blended along y (the
    // same arithmetic as the 2x2 form, so the same bits).
    let row_len = dw * channels;
    let mut rows = vec![0.0_f32; sh * row_len];
    for (line, r) in src
        .chunks_exact(sw * channels)
        .zip(rows.chunks_exact_mut(row_len))
    {
        for (x, &(x0, x1, fx)) in xs.iter().enumerate() {
            for c in 0..channels {
                r[x * channels + c] =
                    line[x0 * channels + c] * (1.0 - fx) + line[x1 * channels + c] * fx;
            }
        }
    }
    for (dst, &(y0, y1, fy)) in out.chunks_exact_mut(row_len).zip(&ys) {
        let a = &rows[y0 * row_len..(y0 + 1) * row_len];
        let b = &rows[y1 * row_len..(y1 + 1) * row_len];
        for ((d, &a), &b) in dst.iter_mut().zip(a).zip(b) {
            *d = a * (1.0 - fy) + b * fy;
        }
    }
    out
}

/// Each channel's normalised value of a 2x2 block, by the block's sum (0..=1020): the 2x2
/// mean is exactly the sum / 4 in f32 (multiples of 1/4 below 256), so halving is a lookup.
pub(super) type HalvingTable = [[f32; 3]; 1021];

/// The [`HalvingTable`] of a normalisation (made once per segmenter).
pub(super) fn halving_table(p: &Preprocess) -> Box<HalvingTable> {
    let mut table = Box::new([[0.0_f32; 3]; 1021]);
    for (sum, entry) in table.iter_mut().enumerate() {
        let v = sum as f32 * 0.25;
        *entry = [0, 1, 2].map(|c| (v / 255.0 - p.mean[c]) / p.std[c]);
    }
    table
}

/// The `rect` (input pixels) of a frame of exactly twice the input size, halved and
/// normalised straight into CHW: bilinear at exactly 1/2 weighs each 2x2 block by 1/4,
/// computed as [`resize_bilinear`] does (the same bits), without the float copy of the frame.
pub(super) fn halve_to_chw(
    rgb: &[u8],
    (w, _h): (usize, usize),
    rect: Rect,
    table: &HalvingTable,
) -> Vec<f32> {
    let (iw, ih) = (rect.w, rect.h);
    let n = iw * ih;
    let mut chw = vec![0.0_f32; 3 * n];
    let row = |y: usize| &rgb[y * w * 3..(y + 1) * w * 3];
    for y in 0..ih {
        let (top, bottom) = (row(2 * (rect.y + y)), row(2 * (rect.y + y) + 1));
        let span = 6 * rect.x..6 * (rect.x + iw);
        let pairs = top[span.clone()]
            .chunks_exact(6)
            .zip(bottom[span].chunks_exact(6));
        for (x, (t, b)) in pairs.enumerate() {
            for c in 0..3 {
                let sum =
                    u16::from(t[c]) + u16::from(t[3 + c]) + u16::from(b[c]) + u16::from(b[3 + c]);
                chw[c * n + y * iw + x] = table[usize::from(sum)][c];
            }
        }
    }
    chw
}

/// An interleaved RGB float image's `rect`, normalised into CHW.
pub(super) fn normalise_to_chw(rgb: &[f32], width: usize, rect: Rect, p: &Preprocess) -> Vec<f32> {
    let n = rect.w * rect.h;
    let mut chw = vec![0.0_f32; 3 * n];
    for y in 0..rect.h {
        let line =
            &rgb[((rect.y + y) * width + rect.x) * 3..((rect.y + y) * width + rect.x + rect.w) * 3];
        for (x, px) in line.chunks_exact(3).enumerate() {
            for c in 0..3 {
                chw[c * n + y * rect.w + x] = (px[c] / 255.0 - p.mean[c]) / p.std[c];
            }
        }
    }
    chw
}

/// The mask of a `dw x dh` frame from low-resolution logits (`sw x sh`): bilinear upsampling
/// with half-pixel centres (the bits of [`resize_bilinear`]) thresholded at 0, computed only
/// for the frame pixels in `region` (`[x0, x1) x [y0, y1)`); the rest is `false`.
pub(super) fn upsample_mask(
    logits: &[f32],
    (sw, sh): (usize, usize),
    (dw, dh): (usize, usize),
    region: [usize; 4],
) -> Vec<bool> {
    let [x0, x1, y0, y1] = region;
    let (x1, y1) = (x1.min(dw), y1.min(dh));
    let mut out = vec![false; dw * dh];
    if x0 >= x1 || y0 >= y1 || sw == 0 || sh == 0 {
        return out;
    }
    let xs: Vec<_> = (x0..x1).map(|i| tap(i, dw, sw)).collect();
    let ys: Vec<_> = (y0..y1).map(|i| tap(i, dh, sh)).collect();
    // The source rows the region needs, each interpolated along x once (as resize_bilinear).
    let (r_lo, r_hi) = (ys[0].0, ys[ys.len() - 1].1);
    let row_len = x1 - x0;
    let mut rows = vec![0.0_f32; (r_hi - r_lo + 1) * row_len];
    for (r, line) in rows.chunks_exact_mut(row_len).enumerate() {
        let src = &logits[(r_lo + r) * sw..(r_lo + r + 1) * sw];
        for (d, &(a, b, f)) in line.iter_mut().zip(&xs) {
            *d = src[a] * (1.0 - f) + src[b] * f;
        }
    }
    for (y, &(a, b, f)) in (y0..y1).zip(&ys) {
        let ra = &rows[(a - r_lo) * row_len..(a - r_lo + 1) * row_len];
        let rb = &rows[(b - r_lo) * row_len..(b - r_lo + 1) * row_len];
        let dst = &mut out[y * dw + x0..y * dw + x1];
        for ((d, &va), &vb) in dst.iter_mut().zip(ra).zip(rb) {
            *d = va * (1.0 - f) + vb * f > 0.0;
        }
    }
    out
}

/// The two source taps and the weight of the second for destination index `i` of `d`
/// (half-pixel centres, edges clamped), as ONNX `Resize` (linear, half_pixel) and OpenCV's
/// `INTER_LINEAR` place them.
fn tap(i: usize, d: usize, s: usize) -> (usize, usize, f32) {
    let x = ((i as f64 + 0.5) * s as f64 / d as f64 - 0.5).max(0.0);
    let x0 = (x.floor() as usize).min(s - 1);
    let x1 = (x0 + 1).min(s - 1);
    (x0, x1, (x - x0 as f64).clamp(0.0, 1.0) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halving_fast_path_gives_the_general_paths_bits() {
        let (w, h) = (16, 10);
        let rgb: Vec<u8> = (0..w * h * 3).map(|v| ((v * 37) % 256) as u8).collect();
        let p = Preprocess {
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
        };
        let fast = halve_to_chw(
            &rgb,
            (w, h),
            Rect::whole((w / 2, h / 2)),
            &halving_table(&p),
        );
        let floats: Vec<f32> = rgb.iter().map(|&v| f32::from(v)).collect();
        let resized = resize_bilinear(&floats, (w, h), 3, (w / 2, h / 2));
        let n = w * h / 4;
        for (i, px) in resized.chunks_exact(3).enumerate() {
            for c in 0..3 {
                let want = (px[c] / 255.0 - p.mean[c]) / p.std[c];
                assert_eq!(
                    fast[c * n + i].to_bits(),
                    want.to_bits(),
                    "pixel {i} channel {c}"
                );
            }
        }
    }

    #[test]
    fn halving_is_the_mean_of_each_two_by_two_block() {
        let src: Vec<f32> = (0..4 * 6).map(|v| (v * v % 17) as f32).collect();
        let out = resize_bilinear(&src, (6, 4), 1, (3, 2));
        for y in 0..2 {
            for x in 0..3 {
                let p = |yy: usize, xx: usize| src[yy * 6 + xx];
                let mean = (p(2 * y, 2 * x)
                    + p(2 * y, 2 * x + 1)
                    + p(2 * y + 1, 2 * x)
                    + p(2 * y + 1, 2 * x + 1))
                    / 4.0;
                assert!((out[y * 3 + x] - mean).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn doubling_keeps_a_step_edge_between_the_same_pixels() {
        // Logits -1 | +1 across columns 1 and 2: the zero crossing stays at the boundary.
        let src = [-1.0_f32, -1.0, 1.0, 1.0];
        let out = resize_bilinear(&src, (4, 1), 1, (8, 1));
        let signs: Vec<bool> = out.iter().map(|v| *v > 0.0).collect();
        assert_eq!(signs, [false, false, false, false, true, true, true, true]);
    }

    /// The direct form: each output pixel from its four taps.
    fn resize_direct(
        src: &[f32],
        (sw, sh): (usize, usize),
        channels: usize,
        (dw, dh): (usize, usize),
    ) -> Vec<f32> {
        let tap = |i: usize, d: usize, s: usize| {
            let x = ((i as f64 + 0.5) * s as f64 / d as f64 - 0.5).max(0.0);
            let x0 = (x.floor() as usize).min(s - 1);
            (
                x0,
                (x0 + 1).min(s - 1),
                (x - x0 as f64).clamp(0.0, 1.0) as f32,
            )
        };
        let mut out = vec![0.0_f32; dw * dh * channels];
        for y in 0..dh {
            let (y0, y1, fy) = tap(y, dh, sh);
            for x in 0..dw {
                let (x0, x1, fx) = tap(x, dw, sw);
                for c in 0..channels {
                    let p = |yy: usize, xx: usize| src[(yy * sw + xx) * channels + c];
                    let a = p(y0, x0) * (1.0 - fx) + p(y0, x1) * fx;
                    let b = p(y1, x0) * (1.0 - fx) + p(y1, x1) * fx;
                    out[(y * dw + x) * channels + c] = a * (1.0 - fy) + b * fy;
                }
            }
        }
        out
    }

    #[test]
    fn separable_resize_gives_the_direct_forms_bits_down_and_up() {
        // Regression: the separable rewrite (for speed) must not move a mask boundary.
        let src: Vec<f32> = (0..48 * 64 * 3)
            .map(|v| ((v * 7919) % 1013) as f32 / 37.0 - 13.0)
            .collect();
        for (size, channels, to) in [
            ((64, 48), 3, (32, 24)),
            ((64, 48), 1, (256, 192)),
            ((64, 48), 1, (100, 70)),
            ((64, 48), 3, (64, 48)),
        ] {
            let src = &src[..size.0 * size.1 * channels];
            let fast = resize_bilinear(src, size, channels, to);
            let direct = resize_direct(src, size, channels, to);
            let same = fast
                .iter()
                .zip(&direct)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{size:?} x{channels} -> {to:?} differs");
        }
    }

    #[test]
    fn a_halved_crop_is_the_crop_of_the_halved_frame() {
        let (w, h) = (32, 24);
        let rgb: Vec<u8> = (0..w * h * 3).map(|v| ((v * 53) % 256) as u8).collect();
        let table = halving_table(&Preprocess::default());
        let whole = halve_to_chw(&rgb, (w, h), Rect::whole((w / 2, h / 2)), &table);
        let r = Rect {
            x: 4,
            y: 2,
            w: 8,
            h: 6,
        };
        let crop = halve_to_chw(&rgb, (w, h), r, &table);
        let (n_whole, n_crop) = (w / 2 * h / 2, r.w * r.h);
        for c in 0..3 {
            for y in 0..r.h {
                for x in 0..r.w {
                    assert_eq!(
                        crop[c * n_crop + y * r.w + x].to_bits(),
                        whole[c * n_whole + (r.y + y) * (w / 2) + r.x + x].to_bits()
                    );
                }
            }
        }
    }

    #[test]
    fn the_mask_upsampled_in_a_region_is_the_whole_masks_there_and_false_elsewhere() {
        let (sw, sh) = (40, 30);
        let logits: Vec<f32> = (0..sw * sh)
            .map(|i| ((i * 7919) % 23) as f32 - 11.0)
            .collect();
        let whole: Vec<bool> = resize_bilinear(&logits, (sw, sh), 1, (160, 120))
            .iter()
            .map(|v| *v > 0.0)
            .collect();
        let region = [16, 96, 8, 64];
        let part = upsample_mask(&logits, (sw, sh), (160, 120), region);
        for y in 0..120 {
            for x in 0..160 {
                let inside = (16..96).contains(&x) && (8..64).contains(&y);
                let want = inside && whole[y * 160 + x];
                assert_eq!(part[y * 160 + x], want, "({x}, {y})");
            }
        }
        assert_eq!(
            upsample_mask(&logits, (sw, sh), (160, 120), [0, 160, 0, 120]),
            whole
        );
    }
}
