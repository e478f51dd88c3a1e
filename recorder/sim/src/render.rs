//! Deterministic CPU ray-casting RGB-D renderer for the simulated rig: exact ray intersection
//! with spheres, capsules and a checkered background plane, Lambertian shading and
//! hash-based sensor noise (so a frame depends only on the scene, the seed and the frame index).

use std::sync::OnceLock;

use rayon::prelude::*;

use super::scene::{Background, Capsule, Material, Scene, Sphere};
use softspin_schemas::camera::Intrinsics;

/// Noise settings of the simulated sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorNoise {
    /// Std-dev of additive colour noise, in 0..255 units.
    pub color_sigma: f32,
    /// Depth noise std-dev at 1 m, millimetres; it grows with z².
    pub depth_sigma_mm_at_1m: f64,
    /// Fraction of valid pixels randomly set to depth 0.
    pub invalid_fraction: f64,
    /// Probability that a depth-edge pixel reads 0.
    pub edge_invalid_probability: f64,
    /// Clean-depth jump to a 4-neighbour, millimetres, that makes a pixel a depth edge.
    pub edge_jump_mm: f64,
}

impl Default for SensorNoise {
    /// Values in the range of a consumer structured-light / stereo RGB-D camera.
    fn default() -> Self {
        Self {
            color_sigma: 2.5,
            depth_sigma_mm_at_1m: 2.0,
            invalid_fraction: 0.01,
            edge_invalid_probability: 0.5,
            edge_jump_mm: 15.0,
        }
    }
}

/// One rendered frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RenderedFrame {
    /// rgb8, row-major, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
    /// Row-major depth (z, not ray length) in millimetres, rounded and saturating at 65535;
    /// 0 = invalid.
    pub depth_mm: Vec<u16>,
    /// Row-major; true where the nearest hit's material is part of the object (no noise).
    pub object_mask: Vec<bool>,
    /// Pixels whose ray meets the object behind something nearer (a finger, the hand): the
    /// part of the object hidden from the camera.
    pub occluded_object_pixels: u32,
}

/// Ambient term of the shading.
const AMBIENT: f32 = 0.35;
/// Diffuse (Lambertian) weight of the shading.
const DIFFUSE: f32 = 0.65;
/// Peak of the specular highlight on markers, linear units.
const MARKER_SPECULAR: f32 = 0.35;
/// Colour of pixels whose ray hits nothing, 0..255 units (dark grey).
const MISS_LEVEL: f32 = 24.0;
/// Smallest accepted ray parameter (= z, metres).
const T_EPS: f64 = 1e-6;
/// Primitives with any part nearer than this (metres) may cover the whole image.
const NEAR_Z_M: f64 = 0.01;
/// Per-pixel hit codes below this are primitive indices; `HIT_PALETTE + i` is entry `i` of
/// the background palette (0: no hit).
const HIT_PALETTE: u32 = u32::MAX - 8;
/// Steps of the gamma table over linear 0..=1.
const GAMMA_LUT_LEN: usize = 4096;

/// Renders `scene`; `noise_seed` and `frame_index` make the noise deterministic and
/// independent of thread scheduling.
pub fn render(
    scene: &Scene,
    intrinsics: &Intrinsics,
    noise: &SensorNoise,
    noise_seed: u64,
    frame_index: u32,
) -> RenderedFrame {
    render_impl(scene, intrinsics, noise, noise_seed, frame_index, true)
}

/// Axis-aligned box in continuous image coordinates (pixel `u` spans `u..u + 1`).
#[derive(Debug, Clone, Copy)]
struct ScreenBox {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

/// Where on screen a primitive can appear.
#[derive(Debug, Clone, Copy)]
enum Footprint {
    /// Nowhere in the image.
    Empty,
    /// Anywhere: part of it is near or behind the camera plane.
    Full,
    /// Inside the convex hull of two boxes (the projections of a capsule's end spheres; both
    /// the same for a sphere), which covers rows `v0..=v1`.
    Hull {
        a: ScreenBox,
        b: ScreenBox,
        v0: usize,
        v1: usize,
    },
}

/// A primitive with the per-ray-invariant terms of its intersection precomputed
/// (the ray origin is always the camera centre).
#[derive(Debug, Clone, Copy)]
enum Shape {
    Sphere {
        c: [f64; 3],
        /// |c|² - r².
        cc_r2: f64,
        inv_r: f64,
    },
    Capsule {
        a: [f64; 3],
        b: [f64; 3],
        /// b - a.
        ba: [f64; 3],
        baba: f64,
        /// 1 / baba, 0 for a zero-length capsule.
        inv_baba: f64,
        /// (o - a) . (b - a) with o = 0.
        baoa: f64,
        /// baba * |a|² - baoa² - r² baba: the constant term of the body quadratic.
        c_body: f64,
        /// |a|² - r².
        c_cap_a: f64,
        /// |b|² - r².
        c_cap_b: f64,
        inv_r: f64,
    },
}

/// A primitive ready to be ray-cast.
#[derive(Debug, Clone, Copy)]
struct Prim {
    shape: Shape,
    color: [f32; 3],
    is_object: bool,
    specular: bool,
    /// Where on screen it can appear.
    footprint: Footprint,
}

/// Everything shared by all rows of one render.
struct Context {
    width: usize,
    /// Ray x per column, `(u + 0.5 - cx) / fx`.
    dxs: Vec<f64>,
    cy: f64,
    fy: f64,
    prims: Vec<Prim>,
    background: BackgroundPrep,
    light: [f64; 3],
    gamma: &'static [f32; GAMMA_LUT_LEN + 1],
    keys: NoiseKeys,
    /// [`normal_table`] times the colour sigma.
    color_noise: [f32; 1 << NORMAL_BITS],
}

impl Context {
    /// `scene` prepared for `intr` (`cull = false` tests every primitive at every pixel), with
    /// the frame's noise keys and colour noise of `color_sigma` (0 for a non-finite one).
    fn new(
        scene: &Scene,
        intr: &Intrinsics,
        cull: bool,
        keys: NoiseKeys,
        color_sigma: f32,
    ) -> Context {
        let gamma = gamma_lut();
        let light = normalize_or(scene.light_dir, [0.0, 0.0, -1.0]);
        let mut prims: Vec<Prim> = Vec::with_capacity(scene.capsules.len() + scene.spheres.len());
        prims.extend(scene.capsules.iter().map(|c| prep_capsule(c, intr, cull)));
        prims.extend(scene.spheres.iter().map(|s| prep_sphere(s, intr, cull)));
        let w = intr.width as usize;
        let sigma = if color_sigma.is_finite() {
            color_sigma
        } else {
            0.0
        };
        Context {
            width: w,
            dxs: (0..w)
                .map(|u| (u as f64 + 0.5 - intr.cx) / intr.fx)
                .collect(),
            cy: intr.cy,
            fy: intr.fy,
            prims,
            background: prep_background(&scene.background, light, gamma),
            light,
            gamma,
            keys,
            color_noise: normal_table().map(|z| z * sigma),
        }
    }
}

/// Keys of the two noise streams of one frame; a pixel's draw is
/// `hash_draw(key, pixel index)`, and its bit-fields serve the channels.
#[derive(Debug, Clone, Copy)]
struct NoiseKeys {
    /// Colour noise: bits `12c..12c + 12` index [`normal_table`] for channel `c`.
    color: u64,
    /// Depth: bits 0..12 index [`normal_table`], bits 12..32 are the edge-dropout uniform
    /// and bits 32..64 the random-dropout uniform.
    depth: u64,
}

impl NoiseKeys {
    fn new(noise_seed: u64, frame_index: u32) -> Self {
        let frame = mix64(
            mix64(noise_seed ^ 0x5EED_5EED_5EED_5EED)
                .wrapping_add((u64::from(frame_index) + 1).wrapping_mul(0xD1B5_4A32_D192_ED03)),
        );
        Self {
            color: mix64(frame ^ 1),
            depth: mix64(frame ^ 2),
        }
    }
}

/// The background plane with its checker axes and pre-shaded colours.
struct BackgroundPrep {
    normal: [f64; 3],
    offset_m: f64,
    e1: [f64; 3],
    e2: [f64; 3],
    /// 1 / checker size, 0 for a plain plane.
    inv_checker: f64,
    /// Colours in 0..255 units plus 0.5 (for rounding): index 0 for a miss, then
    /// `1 + 2 * side + parity`, where side 0 is the one the normal points out of.
    palette: [[f32; 3]; 5],
    /// The same colours linear (0..1), for exposure integration.
    palette_linear: [[f32; 3]; 5],
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `a / |a|`, or `fallback` for a zero or non-finite vector.
fn normalize_or(a: [f64; 3], fallback: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    if n > 0.0 && n.is_finite() {
        scale(a, 1.0 / n)
    } else {
        fallback
    }
}

/// splitmix64's output function (a bijective 64-bit mixer).
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Counter-based random bits for (key, counter): element `counter` of a wyrand stream
/// (one 64x64->128 multiply, so cheap enough to draw per pixel).
fn hash_draw(key: u64, counter: u64) -> u64 {
    let s = key.wrapping_add(counter.wrapping_mul(0xA076_1D64_78BD_642F));
    let t = u128::from(s) * u128::from(s ^ 0xE703_7ED1_A0B4_28DB);
    (t >> 64) as u64 ^ t as u64
}

/// Bits of a [`normal_table`] index.
const NORMAL_BITS: u32 = 12;
/// Mask of a [`normal_table`] index.
const NORMAL_MASK: u64 = (1 << NORMAL_BITS) - 1;

/// Standard normal quantiles at `(k + 0.5) / 4096`, rescaled to unit variance: indexing it
/// with 12 uniform random bits samples a (finely discretised) standard normal by inversion,
/// far cheaper per pixel than Box-Muller.
fn normal_table() -> &'static [f32; 1 << NORMAL_BITS] {
    static TABLE: OnceLock<[f32; 1 << NORMAL_BITS]> = OnceLock::new();
    TABLE.get_or_init(|| {
        let n = 1_usize << NORMAL_BITS;
        let q: Vec<f64> = (0..n)
            .map(|k| inverse_normal_cdf((k as f64 + 0.5) / n as f64))
            .collect();
        let var = q.iter().map(|x| x * x).sum::<f64>() / n as f64;
        let scale = 1.0 / var.sqrt();
        let mut table = [0.0_f32; 1 << NORMAL_BITS];
        for (t, x) in table.iter_mut().zip(&q) {
            *t = (x * scale) as f32;
        }
        table
    })
}

/// Inverse of the standard normal CDF for `p` in (0, 1) (Acklam's rational approximation,
/// relative error below 1.2e-9).
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.02425;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - P_LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Gamma (1/2.2) table indexed by `linear * GAMMA_LUT_LEN`, values in 0..255 units plus 0.5
/// (a step changes the output by under 0.25 for linear values above 0.02).
fn gamma_lut() -> &'static [f32; GAMMA_LUT_LEN + 1] {
    static LUT: OnceLock<[f32; GAMMA_LUT_LEN + 1]> = OnceLock::new();
    LUT.get_or_init(|| {
        let mut lut = [0.0_f32; GAMMA_LUT_LEN + 1];
        for (i, e) in lut.iter_mut().enumerate() {
            let linear = i as f64 / GAMMA_LUT_LEN as f64;
            *e = (linear.powf(1.0 / 2.2) * 255.0 + 0.5) as f32;
        }
        lut
    })
}

/// Linear 0..1 (clamped) to gamma-encoded 0..255 plus 0.5, so that truncation rounds.
fn encode(gamma: &[f32; GAMMA_LUT_LEN + 1], linear: f32) -> f32 {
    const TOP: f32 = GAMMA_LUT_LEN as f32;
    let x = linear * TOP;
    // Plain compares (cheaper than `clamp`); NaN maps to 0.
    let x = if x > 0.0 { x } else { 0.0 };
    let x = if x < TOP { x } else { TOP };
    // Adding 1.5 * 2^23 rounds x to an integer held in the low mantissa bits: cheaper than
    // a saturating `as` cast. `min` only spares the bounds check.
    let i = ((x + 12_582_912.0).to_bits() & 0x1FFF) as usize;
    gamma[i.min(GAMMA_LUT_LEN)]
}

/// `floor(x) mod 2` for |x| < 2^51 (meaningless but harmless beyond), branch-free so that
/// loops using it vectorise: adding 1.5 * 2^52 rounds `x` to an integer whose lowest bit
/// lands in the lowest mantissa bit.
fn floor_parity(x: f64) -> u64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
    let y = x + MAGIC;
    let rounded = y - MAGIC;
    (y.to_bits() ^ u64::from(rounded > x)) & 1
}

/// `floor(x)` as an integer without a libm call (saturates far outside the i64 range).
fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

/// Safety margin added around every projected box, pixels.
const MARGIN_PX: f64 = 1.0;

/// Slopes `m` (lateral / z) of the two planes through the camera, containing the other lateral
/// axis, that touch a sphere with lateral centre `c_lat`, depth `c_z > r` and radius `r`.
fn tangent_slopes(c_lat: f64, c_z: f64, r: f64) -> (f64, f64) {
    let denom = c_z * c_z - r * r;
    let root = r * (c_lat * c_lat + denom).max(0.0).sqrt();
    ((c_lat * c_z - root) / denom, (c_lat * c_z + root) / denom)
}

/// Exact screen bounding box of a sphere (plus [`MARGIN_PX`]), or `None` when part of it is too
/// near the camera plane for a projection (it may then cover anything).
fn sphere_box(c: [f64; 3], r: f64, intr: &Intrinsics) -> Option<ScreenBox> {
    let near = (c[2] - r).partial_cmp(&NEAR_Z_M) != Some(std::cmp::Ordering::Greater);
    if near || !c.iter().all(|x| x.is_finite()) || !r.is_finite() {
        return None;
    }
    let (mx0, mx1) = tangent_slopes(c[0], c[2], r);
    let (my0, my1) = tangent_slopes(c[1], c[2], r);
    let (ua, ub) = (intr.fx * mx0 + intr.cx, intr.fx * mx1 + intr.cx);
    let (va, vb) = (intr.fy * my0 + intr.cy, intr.fy * my1 + intr.cy);
    let b = ScreenBox {
        x0: ua.min(ub) - MARGIN_PX,
        x1: ua.max(ub) + MARGIN_PX,
        y0: va.min(vb) - MARGIN_PX,
        y1: va.max(vb) + MARGIN_PX,
    };
    [b.x0, b.x1, b.y0, b.y1]
        .iter()
        .all(|x| x.is_finite())
        .then_some(b)
}

/// Pixels `first..=last` (of `n`) whose centres `i + 0.5` lie in `[lo, hi]`; `None` if none.
fn pixel_span(lo: f64, hi: f64, n: usize) -> Option<(usize, usize)> {
    let first = -floor_i64(0.5 - lo); // ceil(lo - 0.5)
    let last = floor_i64(hi - 0.5);
    let first = first.max(0);
    let last = last.min(n as i64 - 1);
    (first <= last).then_some((first as usize, last as usize))
}

/// The x-range, at height `y`, of the convex hull of boxes `a` and `b`: the hull is the set
/// of `l p + (1 - l) q` with `p` in `a`, `q` in `b`, `l` in 0..1, so both ends are attained
/// at an end of the interval of feasible `l`.
fn hull_x_range(a: &ScreenBox, b: &ScreenBox, y: f64) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    // coef * l <= rhs, twice: the hull's bottom edge is below y and its top edge above.
    for (coef, rhs) in [(a.y0 - b.y0, y - b.y0), (b.y1 - a.y1, b.y1 - y)] {
        if coef > 0.0 {
            hi = hi.min(rhs / coef);
        } else if coef < 0.0 {
            lo = lo.max(rhs / coef);
        } else if rhs < 0.0 {
            return None;
        }
    }
    if lo > hi {
        return None;
    }
    let left = (lo * a.x0 + (1.0 - lo) * b.x0).min(hi * a.x0 + (1.0 - hi) * b.x0);
    let right = (lo * a.x1 + (1.0 - lo) * b.x1).max(hi * a.x1 + (1.0 - hi) * b.x1);
    Some((left, right))
}

impl Footprint {
    /// Footprint of the convex hull of two spheres (`cull = false` gives `Full`, for tests).
    fn of_spheres(a: ([f64; 3], f64), b: ([f64; 3], f64), intr: &Intrinsics, cull: bool) -> Self {
        let (Some(ba), Some(bb)) = (sphere_box(a.0, a.1, intr), sphere_box(b.0, b.1, intr)) else {
            return Footprint::Full;
        };
        if !cull {
            return Footprint::Full;
        }
        let (w, h) = (intr.width as usize, intr.height as usize);
        let x_span = pixel_span(ba.x0.min(bb.x0), ba.x1.max(bb.x1), w);
        let y_span = pixel_span(ba.y0.min(bb.y0), ba.y1.max(bb.y1), h);
        match (x_span, y_span) {
            (Some(_), Some((v0, v1))) => Footprint::Hull {
                a: ba,
                b: bb,
                v0,
                v1,
            },
            _ => Footprint::Empty,
        }
    }

    /// Columns `first..=last` of row `v` that may show the primitive.
    fn columns(&self, v: usize, w: usize) -> Option<(usize, usize)> {
        match self {
            Footprint::Empty => None,
            Footprint::Full => Some((0, w.checked_sub(1)?)),
            Footprint::Hull { a, b, v0, v1 } => {
                if v < *v0 || v > *v1 {
                    return None;
                }
                let (left, right) = hull_x_range(a, b, v as f64 + 0.5)?;
                pixel_span(left, right, w)
            }
        }
    }
}

fn prep_sphere(s: &Sphere, intr: &Intrinsics, cull: bool) -> Prim {
    let r = s.radius_m.abs();
    let c = s.center_m;
    let footprint = Footprint::of_spheres((c, r), (c, r), intr, cull);
    Prim {
        shape: Shape::Sphere {
            c,
            cc_r2: dot(c, c) - r * r,
            inv_r: 1.0 / r,
        },
        color: s.color,
        is_object: s.material.is_object(),
        specular: is_marker(s.material),
        footprint,
    }
}

fn prep_capsule(cap: &Capsule, intr: &Intrinsics, cull: bool) -> Prim {
    let r = cap.radius_m.abs();
    let (a, b) = (cap.a_m, cap.b_m);
    let ba = sub(b, a);
    let baba = dot(ba, ba);
    let baoa = -dot(ba, a);
    let footprint = Footprint::of_spheres((a, r), (b, r), intr, cull);
    Prim {
        shape: Shape::Capsule {
            a,
            b,
            ba,
            baba,
            inv_baba: if baba > 0.0 { 1.0 / baba } else { 0.0 },
            baoa,
            c_body: baba * dot(a, a) - baoa * baoa - r * r * baba,
            c_cap_a: dot(a, a) - r * r,
            c_cap_b: dot(b, b) - r * r,
            inv_r: 1.0 / r,
        },
        color: cap.color,
        is_object: cap.material.is_object(),
        specular: is_marker(cap.material),
        footprint,
    }
}

fn is_marker(m: Material) -> bool {
    matches!(m, Material::MarkerRed | Material::MarkerGreen)
}

/// Nearest root `t > T_EPS` of `dd t² + 2 b t + c = 0` (a sphere seen from the origin).
fn sphere_root(dd: f64, b: f64, c: f64) -> Option<f64> {
    let h = b * b - dd * c;
    if h.is_nan() || h < 0.0 {
        return None;
    }
    let t = (-b - h.sqrt()) / dd;
    (t > T_EPS).then_some(t)
}

impl Shape {
    /// Ray parameter (= z, since the ray has d.z = 1) of the nearest hit along `d`.
    fn intersect(&self, d: [f64; 3], dd: f64) -> Option<f64> {
        match *self {
            Shape::Sphere { c, cc_r2, .. } => sphere_root(dd, -dot(d, c), cc_r2),
            Shape::Capsule {
                a,
                b,
                ba,
                baba,
                baoa,
                c_body,
                c_cap_a,
                c_cap_b,
                ..
            } => {
                let bard = dot(ba, d);
                let rdoa = -dot(d, a);
                let qa = baba * dd - bard * bard;
                if qa > 1e-12 * baba * dd {
                    let qb = baba * rdoa - baoa * bard;
                    let h = qb * qb - qa * c_body;
                    if h.is_nan() || h < 0.0 {
                        // Misses the infinite cylinder, so misses the capsule.
                        return None;
                    }
                    let t = (-qb - h.sqrt()) / qa;
                    let y = baoa + t * bard;
                    if y > 0.0 && y < baba {
                        return (t > T_EPS).then_some(t);
                    }
                    // Entering the cylinder beyond an end means entering through that cap.
                    if y <= 0.0 {
                        sphere_root(dd, rdoa, c_cap_a)
                    } else {
                        sphere_root(dd, -dot(d, b), c_cap_b)
                    }
                } else {
                    // Ray (nearly) parallel to the axis, or a zero-length capsule.
                    let ta = sphere_root(dd, rdoa, c_cap_a);
                    let tb = sphere_root(dd, -dot(d, b), c_cap_b);
                    match (ta, tb) {
                        (Some(x), Some(y)) => Some(x.min(y)),
                        (x, None) => x,
                        (None, y) => y,
                    }
                }
            }
        }
    }

    /// Unit outward normal at the surface point `p`.
    fn normal(&self, p: [f64; 3]) -> [f64; 3] {
        match *self {
            Shape::Sphere { c, inv_r, .. } => scale(sub(p, c), inv_r),
            Shape::Capsule {
                a,
                ba,
                inv_baba,
                inv_r,
                ..
            } => {
                let pa = sub(p, a);
                // Nearest axis point; plain compares (cheaper than `clamp`) also map NaN to 0.
                let h = dot(pa, ba) * inv_baba;
                let h = if h > 0.0 { h } else { 0.0 };
                let h = if h < 1.0 { h } else { 1.0 };
                scale(sub(pa, scale(ba, h)), inv_r)
            }
        }
    }
}

fn prep_background(
    bg: &Background,
    light: [f64; 3],
    gamma: &[f32; GAMMA_LUT_LEN + 1],
) -> BackgroundPrep {
    let normal = normalize_or(bg.normal, [0.0, 0.0, -1.0]);
    let len = dot(bg.normal, bg.normal).sqrt();
    let offset_m = if len > 0.0 && len.is_finite() {
        bg.offset_m / len
    } else {
        bg.offset_m
    };
    // The coordinate axis least aligned with the normal seeds the in-plane axes.
    let abs = [normal[0].abs(), normal[1].abs(), normal[2].abs()];
    let helper = if abs[0] <= abs[1] && abs[0] <= abs[2] {
        [1.0, 0.0, 0.0]
    } else if abs[1] <= abs[2] {
        [0.0, 1.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    let e1 = normalize_or(cross(normal, helper), [1.0, 0.0, 0.0]);
    let e2 = cross(normal, e1);
    let inv_checker = if bg.checker_m > 0.0 && bg.checker_m.is_finite() {
        1.0 / bg.checker_m
    } else {
        0.0
    };
    let mut palette = [[MISS_LEVEL + 0.5; 3]; 5];
    let mut palette_linear = [[(MISS_LEVEL / 255.0).powf(2.2); 3]; 5];
    for (side, sign) in [(0_usize, 1.0_f64), (1, -1.0)] {
        let n_dot_l = (sign * dot(normal, light)).max(0.0) as f32;
        let k = AMBIENT + DIFFUSE * n_dot_l;
        for (parity, base) in bg.colors.iter().enumerate() {
            palette[1 + 2 * side + parity] = base.map(|b| encode(gamma, b * k));
            palette_linear[1 + 2 * side + parity] = base.map(|b| b * k);
        }
    }
    BackgroundPrep {
        normal,
        offset_m,
        e1,
        e2,
        inv_checker,
        palette,
        palette_linear,
    }
}

/// The renderer; `cull = false` tests every primitive at every pixel (reference for tests).
fn render_impl(
    scene: &Scene,
    intr: &Intrinsics,
    noise: &SensorNoise,
    noise_seed: u64,
    frame_index: u32,
    cull: bool,
) -> RenderedFrame {
    let (w, h) = (intr.width as usize, intr.height as usize);
    let n = w * h;
    if n == 0 {
        return RenderedFrame {
            rgb: Vec::new(),
            depth_mm: Vec::new(),
            object_mask: Vec::new(),
            occluded_object_pixels: 0,
        };
    }
    let keys = NoiseKeys::new(noise_seed, frame_index);
    let ctx = Context::new(scene, intr, cull, keys, noise.color_sigma);

    let mut rgb = vec![0_u8; n * 3];
    let mut clean_z = vec![0.0_f64; n];
    let mut object_mask = vec![false; n];
    let mut occluded_rows = vec![0_u32; h];
    rgb.par_chunks_mut(w * 3)
        .zip(clean_z.par_chunks_mut(w))
        .zip(object_mask.par_chunks_mut(w))
        .zip(occluded_rows.par_iter_mut())
        .enumerate()
        .for_each_init(
            || (vec![HIT_PALETTE; w], vec![false; w]),
            |(hits, object_hit), (v, (((rgb_row, z_row), mask_row), occluded))| {
                render_row(&ctx, v, hits, object_hit, rgb_row, z_row, mask_row);
                *occluded = object_hit
                    .iter()
                    .zip(mask_row.iter())
                    .filter(|&(&any, &visible)| any && !visible)
                    .count() as u32;
            },
        );

    let mut depth_mm = vec![0_u16; n];
    depth_mm.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        noisy_depth_row(&clean_z, w, h, v, noise, &keys, row);
    });
    RenderedFrame {
        rgb,
        depth_mm,
        object_mask,
        occluded_object_pixels: occluded_rows.iter().sum(),
    }
}

/// Ray-casts row `v`: clean z (0 for no hit), the object mask and noisy colour.
fn render_row(
    ctx: &Context,
    v: usize,
    hits: &mut [u32],
    object_hit: &mut [bool],
    rgb_row: &mut [u8],
    z_row: &mut [f64],
    mask_row: &mut [bool],
) {
    let dy = (v as f64 + 0.5 - ctx.cy) / ctx.fy;
    let all = 0..ctx.width;
    background_pass(ctx, dy, all.clone(), z_row, hits);
    object_hit.fill(false);
    primitive_pass(ctx, v, dy, RowSpan::all(all), z_row, hits, object_hit);
    color_pass(ctx, v, dy, hits, z_row, mask_row, rgb_row);
}

/// Background plane of a row's columns `cols`: depth (one dot product and a division per
/// pixel) and the checker square; pixels that miss the plane get z = 0.
fn background_pass(
    ctx: &Context,
    dy: f64,
    cols: std::ops::Range<usize>,
    z_row: &mut [f64],
    hits: &mut [u32],
) {
    let bg = &ctx.background;
    let nd_base = bg.normal[1] * dy + bg.normal[2];
    let e1_base = bg.e1[1] * dy + bg.e1[2];
    let e2_base = bg.e2[1] * dy + bg.e2[2];
    let (inv, off) = (bg.inv_checker, bg.offset_m);
    // Branch-free, so that it vectorises.
    let (z_row, hits, dxs) = (
        &mut z_row[cols.clone()],
        &mut hits[cols.clone()],
        &ctx.dxs[cols],
    );
    for ((z, hit), &dx) in z_row.iter_mut().zip(hits.iter_mut()).zip(dxs) {
        let nd = bg.normal[0] * dx + nd_base;
        let t = off / nd;
        let ok = t > T_EPS && t < f64::INFINITY;
        // Checker square of the hit point t * d along the in-plane axes.
        let p1 = floor_parity(t * (bg.e1[0] * dx + e1_base) * inv);
        let p2 = floor_parity(t * (bg.e2[0] * dx + e2_base) * inv);
        let code = 1 + 2 * u32::from(nd > 0.0) + (p1 ^ p2) as u32;
        *z = if ok { t } else { 0.0 };
        *hit = HIT_PALETTE + if ok { code } else { 0 };
    }
}

/// Columns of a row to cast, and the primitives to leave out (flagged `true`; an empty slice
/// leaves none out).
#[derive(Debug, Clone)]
struct RowSpan<'a> {
    cols: std::ops::Range<usize>,
    skip: &'a [bool],
}

impl RowSpan<'static> {
    fn all(cols: std::ops::Range<usize>) -> Self {
        RowSpan { cols, skip: &[] }
    }
}

/// Nearer primitive hits of a row's columns `cols`: each primitive whose footprint covers the
/// row is tested over its column range only. `object_hit` marks the pixels whose ray meets the
/// object at any depth.
fn primitive_pass(
    ctx: &Context,
    v: usize,
    dy: f64,
    span: RowSpan<'_>,
    z_row: &mut [f64],
    hits: &mut [u32],
    object_hit: &mut [bool],
) {
    let RowSpan { cols, skip } = span;
    if cols.is_empty() {
        return;
    }
    for (k, prim) in ctx.prims.iter().enumerate() {
        if skip.get(k) == Some(&true) {
            continue;
        }
        let Some((u0, u1)) = prim.footprint.columns(v, ctx.width) else {
            continue;
        };
        let (u0, u1) = (u0.max(cols.start), u1.min(cols.end.saturating_sub(1)));
        for u in u0..=u1 {
            let d = [ctx.dxs[u], dy, 1.0];
            let dd = d[0] * d[0] + dy * dy + 1.0;
            if let Some(t) = prim.shape.intersect(d, dd) {
                object_hit[u] |= prim.is_object;
                if t < z_row[u] || hits[u] == HIT_PALETTE {
                    z_row[u] = t;
                    hits[u] = k as u32;
                }
            }
        }
    }
}

/// Colours of a row (shading, colour noise, quantisation) and its clean object mask.
fn color_pass(
    ctx: &Context,
    v: usize,
    dy: f64,
    hits: &[u32],
    z_row: &[f64],
    mask_row: &mut [bool],
    rgb_row: &mut [u8],
) {
    let noise = &ctx.color_noise;
    let palette = &ctx.background.palette;
    let first = (v * ctx.width) as u64;
    let pixels = rgb_row
        .chunks_exact_mut(3)
        .zip(mask_row.iter_mut())
        .zip(hits);
    for (u, ((px, mask), &hit)) in pixels.enumerate() {
        let color = if hit >= HIT_PALETTE {
            *mask = false;
            palette[((hit - HIT_PALETTE) as usize).min(palette.len() - 1)]
        } else {
            let prim = &ctx.prims[hit as usize];
            *mask = prim.is_object;
            shade(ctx, prim, [ctx.dxs[u], dy, 1.0], z_row[u])
        };
        // `as` saturates to 0..255; the colours carry +0.5 for rounding.
        let bits = hash_draw(ctx.keys.color, first + u as u64);
        for ch in 0..3 {
            let k = (bits >> (NORMAL_BITS * ch as u32)) & NORMAL_MASK;
            px[ch] = (color[ch] + noise[k as usize]) as u8;
        }
    }
}

/// Lambertian (+ ambient, + a specular highlight on markers) colour of a primitive hit,
/// 0..255 units plus 0.5 (for rounding).
fn shade(ctx: &Context, prim: &Prim, d: [f64; 3], t: f64) -> [f32; 3] {
    shade_linear(ctx, prim, d, t).map(|c| encode(ctx.gamma, c))
}

/// [`shade`] before gamma encoding: linear 0..1 (and above, in a highlight).
fn shade_linear(ctx: &Context, prim: &Prim, d: [f64; 3], t: f64) -> [f32; 3] {
    // Hits are nearest roots in front of the camera, so the outward normal faces it.
    let n = prim.shape.normal(scale(d, t));
    let n_dot_l = dot(n, ctx.light);
    let n_dot_l = if n_dot_l > 0.0 { n_dot_l as f32 } else { 0.0 };
    let k = AMBIENT + DIFFUSE * n_dot_l;
    let spec = if prim.specular && n_dot_l > 0.0 {
        let view = normalize_or(scale(d, -1.0), [0.0, 0.0, -1.0]);
        let half = normalize_or(
            [
                view[0] + ctx.light[0],
                view[1] + ctx.light[1],
                view[2] + ctx.light[2],
            ],
            n,
        );
        let c = dot(n, half);
        let c = if c > 0.0 { c as f32 } else { 0.0 };
        MARKER_SPECULAR * c.powi(32)
    } else {
        0.0
    };
    prim.color.map(|c| c * k + spec)
}

/// Second pass over row `v`: edge dropout, random dropout and z²-scaled Gaussian noise.
fn noisy_depth_row(
    clean_z: &[f64],
    w: usize,
    h: usize,
    v: usize,
    noise: &SensorNoise,
    keys: &NoiseKeys,
    out: &mut [u16],
) {
    let jump_m = noise.edge_jump_mm / 1000.0;
    let row = &clean_z[v * w..(v + 1) * w];
    // Missing neighbours (image border) compare with the pixel itself.
    let above = if v > 0 {
        &clean_z[(v - 1) * w..v * w]
    } else {
        row
    };
    let below = if v + 1 < h {
        &clean_z[(v + 1) * w..(v + 2) * w]
    } else {
        row
    };
    let table = normal_table();
    // Dropout when 20 (edge) or 32 (random) uniform bits fall below these; `as` saturates.
    let edge_threshold = (noise.edge_invalid_probability * 1_048_576.0).ceil() as u64;
    let random_threshold = (noise.invalid_fraction * 4_294_967_296.0).ceil() as u64;
    let first = (v * w) as u64;
    for u in 0..w {
        let z = row[u];
        if z.is_nan() || z <= 0.0 {
            out[u] = 0;
            continue;
        }
        let bits = hash_draw(keys.depth, first + u as u64);
        let left = if u > 0 { row[u - 1] } else { z };
        let right = if u + 1 < w { row[u + 1] } else { z };
        // Non-short-circuit `|`: four cheap compares beat four branches.
        let is_edge = ((z - left).abs() > jump_m)
            | ((z - right).abs() > jump_m)
            | ((z - above[u]).abs() > jump_m)
            | ((z - below[u]).abs() > jump_m);
        let edge_drop = is_edge && (bits >> 12) & 0xF_FFFF < edge_threshold;
        if edge_drop || bits >> 32 < random_threshold {
            out[u] = 0;
            continue;
        }
        let gauss = f64::from(table[(bits & NORMAL_MASK) as usize]);
        let noisy_mm = z * 1000.0 + noise.depth_sigma_mm_at_1m * z * z * gauss;
        out[u] = (noisy_mm + 0.5) as u16; // `as` saturates to 0..65535.
    }
}

/// A scene prepared for noiseless ray casting at some intrinsics: the building block of the
/// camera models that render more than one instant or viewpoint per frame
/// ([`crate::d435`]: colour integrated over its exposure, depth from the stereo imagers).
pub struct PreparedScene {
    ctx: Context,
    height: usize,
}

/// The gain and noise of an exposure-integrated frame (see [`render_exposure`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExposureNoise {
    /// Light scale before gamma (auto exposure not yet settled, a dimmer room).
    pub gain: f32,
    /// Colour noise std-dev, 0..255 units.
    pub color_sigma: f32,
    /// Seed of the noise.
    pub noise_seed: u64,
    /// Frame index (the noise differs per frame).
    pub frame_index: u32,
    /// Largest move in the image, pixels, of a primitive between the mid-exposure scene and
    /// any sample's that still counts as standing still: it is drawn once, at mid-exposure.
    pub still_px: f64,
}

/// Key of noise stream `stream` of frame `frame_index` (the camera models' own streams,
/// independent of [`render`]'s).
pub(crate) fn noise_key(noise_seed: u64, frame_index: u32, stream: u64) -> u64 {
    mix64(NoiseKeys::new(noise_seed, frame_index).depth ^ mix64(stream))
}

/// A uniform draw in [0, 1) for `(key, counter)`.
pub(crate) fn uniform_draw(key: u64, counter: u64) -> f64 {
    (hash_draw(key, counter) >> 11) as f64 / (1_u64 << 53) as f64
}

/// A standard normal draw for `(key, counter)` from the discretised table [`render`] uses,
/// fetched once by the caller ([`standard_normals`]).
pub(crate) fn normal_from(table: &[f32; 1 << NORMAL_BITS], key: u64, counter: u64) -> f64 {
    f64::from(table[(hash_draw(key, counter) & NORMAL_MASK) as usize])
}

/// The table [`normal_from`] samples.
pub(crate) fn standard_normals() -> &'static [f32; 1 << NORMAL_BITS] {
    normal_table()
}

/// A colour frame integrated over its exposure (see [`render_exposure`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExposedFrame {
    /// rgb8, row-major.
    pub rgb: Vec<u8>,
    /// The object's pixels in the mid-exposure scene (no blur, no noise): the true mask.
    pub object_mask: Vec<bool>,
    /// Object pixels hidden behind something nearer in the mid-exposure scene.
    pub occluded_object_pixels: u32,
}

impl PreparedScene {
    /// Prepares `scene` for images of `intr`.
    pub fn new(scene: &Scene, intr: &Intrinsics) -> Self {
        PreparedScene {
            ctx: Context::new(scene, intr, true, NoiseKeys::new(0, 0), 0.0),
            height: intr.height as usize,
        }
    }

    /// Clean z of every pixel (the nearest surface along its centre's ray), metres; 0 where
    /// the ray meets nothing.
    pub fn clean_depth_m(&self) -> Vec<f64> {
        self.depth_m(true)
    }

    /// [`Self::clean_depth_m`] of the primitives alone (0 where only the background is).
    pub fn primitives_depth_m(&self) -> Vec<f64> {
        self.depth_m(false)
    }

    fn depth_m(&self, with_background: bool) -> Vec<f64> {
        let (w, h) = (self.ctx.width, self.height);
        let mut z = vec![0.0_f64; w * h];
        if w == 0 {
            return z;
        }
        z.par_chunks_mut(w).enumerate().for_each_init(
            || (vec![HIT_PALETTE; w], vec![false; w]),
            |(hits, object_hit), (v, z_row)| {
                let dy = (v as f64 + 0.5 - self.ctx.cy) / self.ctx.fy;
                if with_background {
                    background_pass(&self.ctx, dy, 0..w, z_row, hits);
                } else {
                    hits.fill(HIT_PALETTE);
                }
                primitive_pass(
                    &self.ctx,
                    v,
                    dy,
                    RowSpan::all(0..w),
                    z_row,
                    hits,
                    object_hit,
                );
            },
        );
        z
    }

    /// Writes the linear colour of row `v`'s columns `span.cols` (its primitives but those
    /// `span.skip` flags) into `out` (a row); `mask` (a row), when given, gets the object mask
    /// of those columns. Returns how many of them see the object behind something nearer.
    fn linear_span(
        &self,
        v: usize,
        span: RowSpan<'_>,
        scratch: &mut RowScratch,
        out: &mut [[f32; 3]],
        mask: Option<&mut [bool]>,
    ) -> u32 {
        let ctx = &self.ctx;
        let dy = (v as f64 + 0.5 - ctx.cy) / ctx.fy;
        let RowScratch {
            z,
            hits,
            object_hit,
        } = scratch;
        let cols = span.cols.clone();
        background_pass(ctx, dy, cols.clone(), z, hits);
        object_hit[cols.clone()].fill(false);
        primitive_pass(ctx, v, dy, span, z, hits, object_hit);
        let palette = &ctx.background.palette_linear;
        let mut occluded = 0;
        let mut mask = mask;
        for u in cols {
            let hit = hits[u];
            let (color, is_object) = if hit >= HIT_PALETTE {
                (
                    palette[((hit - HIT_PALETTE) as usize).min(palette.len() - 1)],
                    false,
                )
            } else {
                let prim = &ctx.prims[hit as usize];
                (
                    shade_linear(ctx, prim, [ctx.dxs[u], dy, 1.0], z[u]),
                    prim.is_object,
                )
            };
            out[u] = color;
            if let Some(m) = mask.as_deref_mut() {
                m[u] = is_object;
            }
            occluded += u32::from(object_hit[u] && !is_object);
        }
        occluded
    }

    /// The column ranges of row `v` that the primitives flagged in `moving` may cover,
    /// sorted and merged, into `out`.
    fn moving_spans(&self, v: usize, moving: &[bool], out: &mut Vec<(usize, usize)>) {
        out.clear();
        for (prim, &m) in self.ctx.prims.iter().zip(moving) {
            if m && let Some(span) = prim.footprint.columns(v, self.ctx.width) {
                out.push(span);
            }
        }
        merge_spans(out);
    }
}

/// Sorts inclusive column ranges and merges those that overlap or touch.
fn merge_spans(spans: &mut Vec<(usize, usize)>) {
    spans.sort_unstable();
    let mut merged = 0;
    for i in 0..spans.len() {
        if merged > 0 && spans[i].0 <= spans[merged - 1].1 + 1 {
            spans[merged - 1].1 = spans[merged - 1].1.max(spans[i].1);
        } else {
            spans[merged] = spans[i];
            merged += 1;
        }
    }
    spans.truncate(merged);
}

/// Per-row buffers of an exposure-integrated row.
struct RowBuffers {
    scratch: RowScratch,
    /// The row's light, linear.
    light: Vec<[f32; 3]>,
    /// What stands still, linear (valid in the moving columns).
    still: Vec<[f32; 3]>,
    /// One sample's moving parts, linear (valid in its spans).
    sample: Vec<[f32; 3]>,
    spans: Vec<(usize, usize)>,
    union: Vec<(usize, usize)>,
    /// Columns one sample's moving parts cover (all false between samples).
    hit: Vec<bool>,
}

impl RowBuffers {
    fn new(w: usize) -> Self {
        RowBuffers {
            scratch: RowScratch::new(w),
            light: vec![[0.0; 3]; w],
            still: vec![[0.0; 3]; w],
            sample: vec![[0.0; 3]; w],
            spans: Vec::new(),
            union: Vec::new(),
            hit: vec![false; w],
        }
    }
}

/// Per-row buffers of a span cast.
struct RowScratch {
    z: Vec<f64>,
    hits: Vec<u32>,
    object_hit: Vec<bool>,
}

impl RowScratch {
    fn new(w: usize) -> Self {
        RowScratch {
            z: vec![0.0; w],
            hits: vec![HIT_PALETTE; w],
            object_hit: vec![false; w],
        }
    }
}

/// Which primitives of `scene` moved in the image by more than `still_px` pixels (focal length
/// `f_px`) from where `base` has them: a defining point's projection or a radius's image size;
/// all of them when the two do not hold the same primitives, and any primitive with a point at
/// or behind the camera's plane.
fn moving_primitives(base: &Scene, scene: &Scene, f_px: f64, still_px: f64) -> Vec<bool> {
    let n = base.capsules.len() + base.spheres.len();
    if scene.capsules.len() != base.capsules.len() || scene.spheres.len() != base.spheres.len() {
        return vec![true; n];
    }
    // Image position (in units of the focal length) and the image size of radius `r`.
    let image = |p: &[f64; 3], r: f64| [p[0] / p[2], p[1] / p[2], r / p[2]];
    let limit = still_px / f_px;
    let far = |(a, ra): (&[f64; 3], f64), (b, rb): (&[f64; 3], f64)| {
        if a[2] <= 0.0 || b[2] <= 0.0 {
            return true;
        }
        let (ia, ib) = (image(a, ra), image(b, rb));
        // Not `>`, so that a NaN (a NaN depth too) counts as moving.
        !(0..3).all(|i| (ia[i] - ib[i]).abs() <= limit)
    };
    let mut moving: Vec<bool> = base
        .capsules
        .iter()
        .zip(&scene.capsules)
        .map(|(a, b)| {
            far((&a.a_m, a.radius_m), (&b.a_m, b.radius_m))
                || far((&a.b_m, a.radius_m), (&b.b_m, b.radius_m))
        })
        .collect();
    moving.extend(
        base.spheres
            .iter()
            .zip(&scene.spheres)
            .map(|(a, b)| far((&a.center_m, a.radius_m), (&b.center_m, b.radius_m))),
    );
    moving
}

/// Renders a colour frame integrated over its exposure: row `v`'s light is the sum over
/// `row_samples[v]` (scene index, weight) of that scene's linear colour, normalised by the
/// weights' sum (a rolling shutter gives each row its own samples). Pixels that no moving
/// primitive can reach in any of a row's samples are cast once, in `scenes[mid]` (the
/// mid-exposure scene, which also gives the true mask). The light is scaled by `gain` (auto
/// exposure not yet settled), gamma encoded, and `color_sigma` of noise added, seeded by
/// `noise_seed` and `frame_index` as [`render`]'s is.
pub fn render_exposure(
    scenes: &[Scene],
    mid: usize,
    row_samples: &[Vec<(usize, f32)>],
    intr: &Intrinsics,
    exposure: &ExposureNoise,
) -> ExposedFrame {
    let ExposureNoise {
        gain,
        color_sigma,
        noise_seed,
        frame_index,
        still_px,
    } = *exposure;
    let (w, h) = (intr.width as usize, intr.height as usize);
    let n = w * h;
    let empty = ExposedFrame {
        rgb: Vec::new(),
        object_mask: Vec::new(),
        occluded_object_pixels: 0,
    };
    let Some(base_scene) = scenes.get(mid) else {
        return empty;
    };
    if n == 0 {
        return empty;
    }
    let prepared: Vec<PreparedScene> = scenes.iter().map(|s| PreparedScene::new(s, intr)).collect();
    // A primitive that moves in any sample is drawn from each sample's own scene; the rest
    // stand still and are cast once.
    let mut used = vec![false; scenes.len()];
    for &(j, _) in row_samples.iter().flatten() {
        if let Some(u) = used.get_mut(j) {
            *u = true;
        }
    }
    let mut moving = vec![false; base_scene.capsules.len() + base_scene.spheres.len()];
    for (s, _) in scenes.iter().zip(&used).filter(|(_, u)| **u) {
        for (m, n) in moving
            .iter_mut()
            .zip(moving_primitives(base_scene, s, intr.fx, still_px))
        {
            *m |= n;
        }
    }
    let base = &prepared[mid];
    let keys = NoiseKeys::new(noise_seed, frame_index);
    let sigma = if color_sigma.is_finite() {
        color_sigma
    } else {
        0.0
    };
    let noise = normal_table().map(|z| z * sigma);
    let gamma = gamma_lut();
    let mut rgb = vec![0_u8; n * 3];
    let mut object_mask = vec![false; n];
    let mut occluded_rows = vec![0_u32; h];
    rgb.par_chunks_mut(w * 3)
        .zip(object_mask.par_chunks_mut(w))
        .zip(occluded_rows.par_iter_mut())
        .enumerate()
        .for_each_init(
            || RowBuffers::new(w),
            |b, (v, ((rgb_row, mask_row), occluded))| {
                *occluded = base.linear_span(
                    v,
                    RowSpan::all(0..w),
                    &mut b.scratch,
                    &mut b.light,
                    Some(mask_row),
                );
                let samples = row_samples.get(v).map_or(&[][..], Vec::as_slice);
                let total: f32 = samples.iter().map(|&(_, wt)| wt).sum();
                // Where anything moves in one of the row's samples: the light of what stands
                // still, then each sample's moving parts over it.
                b.union.clear();
                for &(j, _) in samples {
                    if let Some(p) = prepared.get(j) {
                        p.moving_spans(v, &moving, &mut b.spans);
                        b.union.extend_from_slice(&b.spans);
                    }
                }
                merge_spans(&mut b.union);
                if !b.union.is_empty() && total > 0.0 {
                    for &(a, e) in &b.union {
                        // Static content of these columns: every primitive but the moving ones.
                        base.linear_span(
                            v,
                            RowSpan {
                                cols: a..e + 1,
                                skip: &moving,
                            },
                            &mut b.scratch,
                            &mut b.still,
                            None,
                        );
                        b.light[a..=e].fill([0.0; 3]);
                    }
                    for &(j, wt) in samples {
                        let Some(p) = prepared.get(j) else { continue };
                        let wt = wt / total;
                        p.moving_spans(v, &moving, &mut b.spans);
                        for &(a, e) in &b.spans {
                            p.linear_span(
                                v,
                                RowSpan::all(a..e + 1),
                                &mut b.scratch,
                                &mut b.sample,
                                None,
                            );
                            b.hit[a..=e].fill(true);
                        }
                        for &(a, e) in &b.union {
                            for u in a..=e {
                                let c = if b.hit[u] { b.sample[u] } else { b.still[u] };
                                for (l, c) in b.light[u].iter_mut().zip(c) {
                                    *l += wt * c;
                                }
                            }
                        }
                        for &(a, e) in &b.spans {
                            b.hit[a..=e].fill(false);
                        }
                    }
                }
                let first = (v * w) as u64;
                for (u, (px, l)) in rgb_row.chunks_exact_mut(3).zip(b.light.iter()).enumerate() {
                    let bits = hash_draw(keys.color, first + u as u64);
                    for ch in 0..3 {
                        let k = (bits >> (NORMAL_BITS * ch as u32)) & NORMAL_MASK;
                        px[ch] = (encode(gamma, l[ch] * gain) + noise[k as usize]) as u8;
                    }
                }
            },
        );
    ExposedFrame {
        rgb,
        object_mask,
        occluded_object_pixels: occluded_rows.iter().sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            width: 640,
            height: 480,
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
        }
    }

    fn scene_with(capsules: Vec<Capsule>, spheres: Vec<Sphere>) -> Scene {
        Scene {
            capsules,
            spheres,
            background: Background {
                normal: [0.0, 0.0, -1.0],
                offset_m: -0.8,
                checker_m: 0.02,
                colors: [[0.2, 0.2, 0.2], [0.6, 0.6, 0.6]],
            },
            light_dir: [0.3, -0.5, -0.81],
        }
    }

    fn no_dropout() -> SensorNoise {
        SensorNoise {
            invalid_fraction: 0.0,
            edge_invalid_probability: 0.0,
            ..SensorNoise::default()
        }
    }

    fn clean() -> SensorNoise {
        SensorNoise {
            color_sigma: 0.0,
            depth_sigma_mm_at_1m: 0.0,
            invalid_fraction: 0.0,
            edge_invalid_probability: 0.0,
            edge_jump_mm: 15.0,
        }
    }

    #[test]
    fn sphere_centre_pixel_has_sphere_depth_and_mask() {
        let intr = intrinsics();
        let (pu, pv) = (100_usize, 200_usize);
        let z_c = 0.5;
        let centre = [
            (pu as f64 + 0.5 - intr.cx) / intr.fx * z_c,
            (pv as f64 + 0.5 - intr.cy) / intr.fy * z_c,
            z_c,
        ];
        let r = 0.03;
        let sphere = Sphere {
            center_m: centre,
            radius_m: r,
            material: Material::MarkerRed,
            color: [0.8, 0.1, 0.1],
        };
        let noise = no_dropout();
        let frame = render(&scene_with(vec![], vec![sphere]), &intr, &noise, 7, 3);
        let w = intr.width as usize;
        // The ray through the centre pixel passes through the sphere centre.
        let expected_mm = z_c * (1.0 - r / dot(centre, centre).sqrt()) * 1000.0;
        let sigma = noise.depth_sigma_mm_at_1m * (expected_mm / 1000.0).powi(2);
        let got = f64::from(frame.depth_mm[pv * w + pu]);
        assert!(
            (got - expected_mm).abs() <= 3.0 * sigma + 0.5,
            "got {got}, expected {expected_mm}"
        );
        assert!(frame.object_mask[pv * w + pu]);
        // Radius on screen is ~37 px; 60 px to the right is background at 0.8 m.
        let beside = pv * w + pu + 60;
        assert!(!frame.object_mask[beside]);
        let sigma_bg = noise.depth_sigma_mm_at_1m * 0.64;
        assert!((f64::from(frame.depth_mm[beside]) - 800.0).abs() <= 3.0 * sigma_bg + 0.5);
        // The sphere is red, the background grey.
        let px = &frame.rgb[(pv * w + pu) * 3..(pv * w + pu) * 3 + 3];
        assert!(px[0] > px[1] + 50 && px[0] > px[2] + 50, "{px:?}");
    }

    #[test]
    fn rays_that_miss_everything_are_dark_and_invalid() {
        let intr = intrinsics();
        let mut scene = scene_with(vec![], vec![]);
        scene.background.normal = [1.0, 0.0, 0.0]; // plane x = -0.8 is off to the left...
        scene.background.offset_m = -0.8;
        let frame = render(&scene, &intr, &clean(), 1, 0);
        // ...so the right half of the image sees nothing.
        let i = 240 * 640 + 600;
        assert_eq!(frame.depth_mm[i], 0);
        assert_eq!(&frame.rgb[i * 3..i * 3 + 3], &[24, 24, 24]);
        assert!(frame.depth_mm[240 * 640 + 10] > 0);
    }

    fn busy_scene() -> Scene {
        let capsules = vec![
            Capsule {
                a_m: [-0.15, 0.0, 0.42],
                b_m: [0.15, 0.01, 0.42],
                radius_m: 0.00425,
                material: Material::Object,
                color: [0.1, 0.2, 0.7],
            },
            Capsule {
                a_m: [-0.02, -0.1, 0.45],
                b_m: [-0.02, -0.01, 0.43],
                radius_m: 0.009,
                material: Material::Finger,
                color: [0.8, 0.7, 0.6],
            },
            Capsule {
                a_m: [0.03, -0.1, 0.45],
                b_m: [0.03, -0.01, 0.43],
                radius_m: 0.009,
                material: Material::Finger,
                color: [0.8, 0.7, 0.6],
            },
            // Parallel to the optical axis, and one crossing the near plane.
            Capsule {
                a_m: [0.05, 0.05, 0.3],
                b_m: [0.05, 0.05, 0.5],
                radius_m: 0.01,
                material: Material::HandBase,
                color: [0.3, 0.3, 0.3],
            },
            Capsule {
                a_m: [-0.1, 0.1, -0.05],
                b_m: [-0.05, 0.06, 0.4],
                radius_m: 0.01,
                material: Material::Finger,
                color: [0.8, 0.7, 0.6],
            },
        ];
        let spheres = vec![
            Sphere {
                center_m: [-0.15, 0.0, 0.42],
                radius_m: 0.007,
                material: Material::MarkerRed,
                color: [0.9, 0.1, 0.1],
            },
            Sphere {
                center_m: [0.15, 0.01, 0.42],
                radius_m: 0.007,
                material: Material::MarkerGreen,
                color: [0.1, 0.9, 0.1],
            },
            Sphere {
                center_m: [0.0, 0.0, -0.3],
                radius_m: 0.05,
                material: Material::Finger,
                color: [1.0; 3],
            },
        ];
        scene_with(capsules, spheres)
    }

    #[test]
    fn same_seed_same_frame_and_different_seed_different_noise() {
        let intr = intrinsics();
        let scene = busy_scene();
        let noise = SensorNoise::default();
        let a = render(&scene, &intr, &noise, 11, 5);
        let b = render(&scene, &intr, &noise, 11, 5);
        assert_eq!(a, b);
        let c = render(&scene, &intr, &noise, 12, 5);
        assert_ne!(a.rgb, c.rgb);
        assert_eq!(a.object_mask, c.object_mask);
        let d = render(&scene, &intr, &noise, 11, 6);
        assert_ne!(a.rgb, d.rgb);
        assert_ne!(a.depth_mm, d.depth_mm);
        // Same on a single-threaded pool: no dependence on scheduling.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let e = pool.install(|| render(&scene, &intr, &noise, 11, 5));
        assert_eq!(a, e);
    }

    #[test]
    fn screen_footprint_culling_matches_brute_force() {
        let intr = intrinsics();
        let noise = SensorNoise::default();
        let scene = busy_scene();
        let culled = render_impl(&scene, &intr, &noise, 0, 0, true);
        let brute = render_impl(&scene, &intr, &noise, 0, 0, false);
        assert_eq!(culled, brute);
        assert!(culled.object_mask.iter().any(|&m| m));

        // Random scenes: long and short capsules at all angles, some partly off-screen or
        // crossing the camera plane, and a tilted background.
        let small = Intrinsics {
            width: 160,
            height: 120,
            fx: 150.0,
            fy: 140.0,
            cx: 81.3,
            cy: 58.9,
        };
        let mut with_objects = 0;
        for seed in 0..20_u64 {
            let mut k = 0;
            let mut rnd = |lo: f64, hi: f64| {
                k += 1;
                lo + (hi - lo) * (hash_draw(seed, k) >> 11) as f64 / (1_u64 << 53) as f64
            };
            let point = |rnd: &mut dyn FnMut(f64, f64) -> f64| {
                [rnd(-0.4, 0.4), rnd(-0.3, 0.3), rnd(-0.05, 0.9)]
            };
            let mut capsules = Vec::new();
            let mut spheres = Vec::new();
            for i in 0..12 {
                capsules.push(Capsule {
                    a_m: point(&mut rnd),
                    b_m: point(&mut rnd),
                    radius_m: rnd(0.002, 0.05),
                    material: if i % 3 == 0 {
                        Material::Object
                    } else {
                        Material::Finger
                    },
                    color: [0.5, 0.4, 0.3],
                });
                spheres.push(Sphere {
                    center_m: point(&mut rnd),
                    radius_m: rnd(0.002, 0.05),
                    material: Material::MarkerGreen,
                    color: [0.1, 0.9, 0.1],
                });
            }
            let mut scene = scene_with(capsules, spheres);
            scene.background.normal = normalize_or([0.2, -0.4, -1.0], [0.0, 0.0, -1.0]);
            let culled = render_impl(&scene, &small, &noise, seed, 0, true);
            let brute = render_impl(&scene, &small, &noise, seed, 0, false);
            assert_eq!(culled, brute, "seed {seed}");
            with_objects += usize::from(culled.object_mask.iter().filter(|&&m| m).count() > 50);
        }
        assert!(with_objects > 15, "{with_objects}");
    }

    /// Distance from `p` to the segment `a`-`b`.
    fn segment_distance(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
        let (pa, ba) = (sub(p, a), sub(b, a));
        let h = (dot(pa, ba) / dot(ba, ba)).clamp(0.0, 1.0);
        let q = sub(pa, scale(ba, h));
        dot(q, q).sqrt()
    }

    #[test]
    fn capsule_intersection_is_the_first_surface_point() {
        let intr = intrinsics();
        let mut hits = 0;
        for seed in 0..200_u64 {
            let r = |k: u64, lo: f64, hi: f64| {
                lo + (hi - lo) * (hash_draw(seed, k) >> 11) as f64 / (1_u64 << 53) as f64
            };
            let a = [r(1, -0.2, 0.2), r(2, -0.2, 0.2), r(3, 0.2, 0.8)];
            let b = [r(4, -0.2, 0.2), r(5, -0.2, 0.2), r(6, 0.2, 0.8)];
            let radius = r(7, 0.005, 0.05);
            let cap = Capsule {
                a_m: a,
                b_m: b,
                radius_m: radius,
                material: Material::Object,
                color: [1.0; 3],
            };
            let shape = prep_capsule(&cap, &intr, true).shape;
            for k in 0..50 {
                let d = [r(100 + 2 * k, -0.5, 0.5), r(101 + 2 * k, -0.4, 0.4), 1.0];
                let dd = dot(d, d);
                let dist_at = |t: f64| segment_distance(scale(d, t), a, b);
                // Dense samples along the ray up to z = 1.
                let samples: Vec<f64> = (1..=4000).map(|i| dist_at(i as f64 / 4000.0)).collect();
                match shape.intersect(d, dd) {
                    Some(t) => {
                        hits += 1;
                        assert!((dist_at(t) - radius).abs() < 1e-9, "seed {seed} ray {k}");
                        let before = (t * 4000.0).floor() as usize;
                        assert!(
                            samples[..before.saturating_sub(1)]
                                .iter()
                                .all(|&x| x > radius - 1e-9)
                        );
                    }
                    None => assert!(
                        samples.iter().all(|&x| x > radius - 1e-4),
                        "seed {seed} ray {k}"
                    ),
                }
            }
        }
        assert!(hits > 300, "{hits}");
    }

    #[test]
    fn floor_parity_matches_floor() {
        for i in -4000..4000 {
            for x in [i as f64 * 0.37, i as f64, i as f64 + 0.5, i as f64 - 1e-9] {
                let expected = (x.floor() as i64).rem_euclid(2) as u64;
                assert_eq!(floor_parity(x), expected, "{x}");
            }
        }
    }

    #[test]
    fn normal_table_is_standard_normal() {
        assert!(inverse_normal_cdf(0.5).abs() < 1e-12);
        assert!((inverse_normal_cdf(0.975) - 1.959_963_985).abs() < 1e-6);
        assert!((inverse_normal_cdf(0.001) + 3.090_232_306).abs() < 1e-6);
        assert!((inverse_normal_cdf(0.999) - 3.090_232_306).abs() < 1e-6);
        let table = normal_table();
        let n = table.len() as f64;
        let mean = table.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = table.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / n;
        assert!(
            mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5,
            "{mean} {var}"
        );
        assert!(table.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn noise_has_the_configured_statistics() {
        let intr = intrinsics();
        let mut scene = scene_with(vec![], vec![]);
        scene.background.colors = [[0.3; 3]; 2];
        let noise = SensorNoise::default();
        let frame = render(&scene, &intr, &noise, 99, 1);
        let clean_frame = render(&scene, &intr, &clean(), 99, 1);
        let n = frame.depth_mm.len() as f64;

        let clean_red = f64::from(clean_frame.rgb[0]);
        let red: Vec<f64> = frame
            .rgb
            .iter()
            .step_by(3)
            .map(|&c| f64::from(c) - clean_red)
            .collect();
        let mean = red.iter().sum::<f64>() / n;
        let sd = (red.iter().map(|x| x * x).sum::<f64>() / n - mean * mean).sqrt();
        // Rounding to integers adds 1/12 to the variance.
        let expected = (f64::from(noise.color_sigma).powi(2) + 1.0 / 12.0).sqrt();
        assert!(
            mean.abs() < 0.05 && (sd - expected).abs() < 0.05,
            "{mean} {sd}"
        );

        let valid: Vec<f64> = frame
            .depth_mm
            .iter()
            .filter(|&&d| d > 0)
            .map(|&d| f64::from(d) - 800.0)
            .collect();
        let invalid = 1.0 - valid.len() as f64 / n;
        assert!(
            (invalid - noise.invalid_fraction).abs() < 0.001,
            "{invalid}"
        );
        let m = valid.len() as f64;
        let mean = valid.iter().sum::<f64>() / m;
        let sd = (valid.iter().map(|x| x * x).sum::<f64>() / m - mean * mean).sqrt();
        let expected = ((noise.depth_sigma_mm_at_1m * 0.64).powi(2) + 1.0 / 12.0).sqrt();
        assert!(
            mean.abs() < 0.02 && (sd - expected).abs() < 0.03,
            "{mean} {sd}"
        );
    }

    #[test]
    fn depth_edges_drop_out_with_the_configured_probability() {
        let intr = intrinsics();
        let sphere = Sphere {
            center_m: [0.0, 0.0, 0.4],
            radius_m: 0.05,
            material: Material::Object,
            color: [0.5; 3],
        };
        let scene = scene_with(vec![], vec![sphere]);
        let edges_only = SensorNoise {
            edge_invalid_probability: 0.5,
            ..clean()
        };
        let frame = render(&scene, &intr, &edges_only, 5, 0);
        let reference = render(&scene, &intr, &clean(), 5, 0);
        let (w, h) = (640_usize, 480_usize);
        let z = |u: usize, v: usize| f64::from(reference.depth_mm[v * w + u]);
        let (mut edges, mut dropped) = (0, 0);
        for v in 1..h - 1 {
            for u in 1..w - 1 {
                let here = z(u, v);
                let jump = [z(u - 1, v), z(u + 1, v), z(u, v - 1), z(u, v + 1)]
                    .iter()
                    .any(|&n| (n - here).abs() > 15.0);
                let out = frame.depth_mm[v * w + u];
                if jump {
                    edges += 1;
                    dropped += usize::from(out == 0);
                } else {
                    assert_eq!(out, reference.depth_mm[v * w + u]);
                }
            }
        }
        let rate = dropped as f64 / edges as f64;
        assert!(edges > 500 && (rate - 0.5).abs() < 0.08, "{edges} {rate}");
    }

    #[test]
    fn side_on_capsule_covers_pixels_between_its_ends() {
        let intr = intrinsics();
        let cap = Capsule {
            a_m: [-0.1, 0.0, 0.5],
            b_m: [0.1, 0.0, 0.5],
            radius_m: 0.01,
            material: Material::Object,
            color: [0.2, 0.3, 0.8],
        };
        let frame = render(&scene_with(vec![cap], vec![]), &intr, &clean(), 3, 0);
        let w = 640;
        // Ends project to u = 200 and u = 440 (radius ~12 px); row 240 is on the axis.
        for v in [235, 240, 245] {
            for u in 200..440 {
                assert!(frame.object_mask[v * w + u], "({u}, {v})");
                let z = f64::from(frame.depth_mm[v * w + u]);
                assert!((490.0..=500.0).contains(&z), "({u}, {v}): {z}");
            }
        }
        // Caps extend ~12 px beyond the ends, not further.
        assert!(frame.object_mask[240 * w + 195]);
        assert!(frame.object_mask[240 * w + 444]);
        assert!(!frame.object_mask[240 * w + 180]);
        assert!(!frame.object_mask[240 * w + 460]);
        assert!(!frame.object_mask[220 * w + 320]);
        assert!(!frame.object_mask[260 * w + 320]);
        // Directly at the axis the depth is z - r.
        assert_eq!(frame.depth_mm[239 * w + 320], 490);
    }
}
