//! The parallax family: per-ray texture-coordinate corrections from a height map, and the exact
//! intersection they approximate (the lecture's third technique; `docs/parallax.md`).
//!
//! Frame and signs (`docs/conventions.md`): tangent space has +X along u (right), +Y along v (up the
//! picture), +Z out of the surface. `v` is the unit vector from the surface point to the eye in
//! that frame. Heights are the lecture's scaled and biased height, in texture-coordinate units:
//! `h_sb = scale * h - bias` (its `Height = scale * Height - bias0`): a positive bias lowers the
//! surface, `bias = scale / 2` centres the relief on the polygon (Welsh 2004's `b = -scale / 2`).
//!
//! Every method answers the same question: where does the eye ray through the polygon point `t`
//! meet the height field? The ray is `P(z) = t + z * D` with `D = v.xy / v.z`, a point at height
//! `z` seen through `t` (a raised point is displaced toward the eye, hence the + sign). Each method
//! returns a [`Hit`]: the corrected coordinate `t'` and the height `z` it stopped at.
//!
//! Grazing guard: `v.z` is floored at [`MIN_VZ`] = cos(89.99 degrees), so `|D| <= 1 / MIN_VZ`
//! (about 5730) and every offset stays finite; every loop has a hard cap ([`MAX_SAMPLES`],
//! [`MAX_REFINE`], [`MAX_CELLS`]); all marches stop at the bottom of the height range, where the
//! ray is under the surface by construction.
//!
//! What each method does as the view grazes (`v.z -> 0`):
//! - `none`: no offset at any angle; the relief is painted on.
//! - `parallax`: the offset `h_sb / v.z` grows without bound (the lecture's "Problem?"); with the
//!   guard it reaches `5730 |h_sb|` texture units at 89.99 degrees: finite, but the texture swims.
//! - `offset-limited`: the offset is at most `|h_sb|`; the relief flattens toward grazing.
//! - `steep`, `pom`, `relief`: the ray crosses `scale / v.z` of texture per unit of relief, so with
//!   `n = mix(samples_max, samples_min, v.z)` steps each step spans more texels and thin features
//!   are jumped (steep bands, POM and relief interpolate within the last step); the work stays
//!   `samples_max` (+ `refine`) samples.
//! - `exact`: walks every cell under the ray's footprint, `scale (h_max - h_min) / v.z` texture
//!   units long, so its cost grows like `1 / v.z`, capped at [`MAX_CELLS`] cells. A capped ray
//!   is not exact: [`exact_walk`] says so ([`ExactWalk::capped`]) and the preview counts such rays
//!   (`exact_capped_rays` in `bumpbake preview --json`, and a warning). The walk crosses at most
//!   `scale (h_max - h_min) / v.z (W + H) + 2` cells, so with the default scale (0.05) and heights
//!   in [0, 1] no ray of a map up to 16384 texels a side reaches the cap at or below 85 degrees
//!   (`0.574 (W + H) + 2 <= 18 811` cells).

use glam::{DVec2, Vec2, Vec3};

use crate::error::{Error, Result};
use crate::image::HeightMap;

/// The smallest `v.z` (and light `l.z`) used: cos(89.99 degrees). Below it, the one-sample
/// offset `h_sb * v.xy / v.z` would grow without bound (the lecture's "Problem?").
pub const MIN_VZ: f32 = 1.745_329e-4;
/// The largest `scale` and `|bias|` accepted (texture-coordinate units; useful values are near 0.05).
pub const MAX_SCALE: f32 = 1000.0;
/// Hard cap on linear steps per ray (`samples`, `samples_max`).
pub const MAX_SAMPLES: u32 = 4096;
/// Hard cap on binary refinement steps.
pub const MAX_REFINE: u32 = 32;
/// Hard cap on texel cells walked by the exact method per ray. At 89.99 degrees with scale 1 a
/// 1024-texel map would need 5.9 million cells; past the cap the ray returns the bottom of the
/// height range (where it is certainly under the surface), reports `MAX_CELLS` cells and is
/// flagged [`ExactWalk::capped`] so that callers can report it instead of trusting it.
pub const MAX_CELLS: u32 = 1 << 20;

/// A parallax method (`--method`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Method {
    /// Normal mapping only: `t' = t`.
    None,
    /// Kaneko et al. 2001: `t' = t + h_sb(t) * v.xy / v.z`.
    Parallax,
    /// Welsh 2004 (the lecture's shader): `t' = t + h_sb(t) * v.xy`.
    OffsetLimited,
    /// McGuire & McGuire 2005: march down in n layers, stop at the first layer under the surface.
    Steep,
    /// Tatarchuk 2006: the steep march, then intersect the last ray segment with the height segment.
    #[default]
    Pom,
    /// Policarpo, Oliveira & Comba 2005: the linear march, then `refine` bisection steps.
    Relief,
    /// The first intersection of the ray with the bilinearly interpolated height field: a 2-D DDA
    /// over texel cells, with the per-cell quadratic solved in closed form. The ground truth.
    Exact,
}

impl Method {
    /// Every method, in the order of the contact sheet.
    pub const ALL: [Method; 7] = [
        Method::None,
        Method::Parallax,
        Method::OffsetLimited,
        Method::Steep,
        Method::Pom,
        Method::Relief,
        Method::Exact,
    ];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Method::None => "none",
            Method::Parallax => "parallax",
            Method::OffsetLimited => "offset-limited",
            Method::Steep => "steep",
            Method::Pom => "pom",
            Method::Relief => "relief",
            Method::Exact => "exact",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                format!("unknown method '{s}' (none, parallax, offset-limited, steep, pom, relief or exact)")
            })
    }
}

/// Options of the parallax methods. `Default` gives the documented defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct ParallaxOptions {
    /// The method. Default [`Method::Pom`].
    pub method: Method,
    /// `scale` of `h_sb = scale * h - bias`, in texture-coordinate units per unit height. Default 0.05.
    pub scale: f32,
    /// `bias` of `h_sb = scale * h - bias` (positive lowers the surface). Default 0.025 (= scale / 2).
    pub bias: f32,
    /// Linear steps at normal view (`v.z = 1`). Default 8.
    pub samples_min: u32,
    /// Linear steps at grazing view (`v.z -> 0`). Default 32.
    pub samples_max: u32,
    /// Bisection steps after the linear march of `relief`. Default 6.
    pub refine: u32,
}

impl Default for ParallaxOptions {
    fn default() -> Self {
        ParallaxOptions {
            method: Method::Pom,
            scale: 0.05,
            bias: 0.025,
            samples_min: 8,
            samples_max: 32,
            refine: 6,
        }
    }
}

impl ParallaxOptions {
    /// Checks every option.
    pub fn validate(&self) -> Result<()> {
        // Bounded so that z / MIN_VZ stays far inside f32 at every view angle.
        if !(0.0..=MAX_SCALE).contains(&self.scale) {
            return Err(Error::invalid_value(
                "scale",
                format!(
                    "must be in 0..={MAX_SCALE}, got {} (use `depth` for depth maps)",
                    self.scale
                ),
            ));
        }
        if !(-MAX_SCALE..=MAX_SCALE).contains(&self.bias) {
            return Err(Error::invalid_value(
                "bias",
                format!("must be in -{MAX_SCALE}..={MAX_SCALE}, got {}", self.bias),
            ));
        }
        for (name, n) in [
            ("samples-min", self.samples_min),
            ("samples-max", self.samples_max),
        ] {
            if !(1..=MAX_SAMPLES).contains(&n) {
                return Err(Error::invalid_value(
                    name,
                    format!("must be in 1..={MAX_SAMPLES}, got {n}"),
                ));
            }
        }
        if self.samples_min > self.samples_max {
            return Err(Error::invalid_value(
                "samples-min",
                format!(
                    "{} is above `samples-max` {}",
                    self.samples_min, self.samples_max
                ),
            ));
        }
        if self.refine > MAX_REFINE {
            return Err(Error::invalid_value(
                "refine",
                format!("must be in 0..={MAX_REFINE}, got {}", self.refine),
            ));
        }
        Ok(())
    }
}

/// Linear steps for a ray with `vz = v.z`: McGuire & McGuire's `n = mix(n_max, n_min, v.z)`,
/// rounded, so the count grows toward grazing views as engines do; never above `max`.
#[inline]
pub fn sample_count(vz: f32, min: u32, max: u32) -> u32 {
    let w = vz.clamp(0.0, 1.0);
    let n = max as f32 + (min as f32 - max as f32) * w;
    // Ordered bounds: a caller that skipped `ParallaxOptions::validate` (min above max) gets a
    // count between the two instead of a panic in `clamp`.
    let (lo, hi) = (min.min(max).max(1), max.max(min).max(1));
    (n.round() as u32).clamp(lo, hi)
}

/// Where a method stopped: the corrected texture coordinate `uv` (not reduced to [0, 1)) and the
/// scaled height `z` of the point it stands for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Corrected texture coordinate t'.
    pub uv: Vec2,
    /// Height of the intersection, in the units of `h_sb`.
    pub z: f32,
}

/// A height map prepared for sampling: bilinear with wrap, texel centres at
/// `u = (col + 0.5) / W`, `v = 1 - (row + 0.5) / H` (`docs/conventions.md`, "Texture coordinates and texel centres").
///
/// Stored bottom row first with the first row and column repeated past the end, so a bilinear
/// tap never needs a modulo.
#[derive(Clone, Debug)]
pub struct HeightField {
    width: usize,
    height: usize,
    stride: usize,
    data: Vec<f32>,
    min: f32,
    max: f32,
}

impl HeightField {
    /// Prepares `heights`; with `depth`, the map is a depth map and `h = 1 - value`.
    pub fn new(heights: &HeightMap, depth: bool) -> HeightField {
        let (w, h) = (heights.width(), heights.height());
        let stride = w + 1;
        let mut data = Vec::with_capacity(stride * (h + 1));
        for j in 0..=h {
            // Y-up row j is picture row H - 1 - j.
            let row = heights.row(h - 1 - (j % h));
            for i in 0..=w {
                let value = row[i % w];
                data.push(if depth { 1.0 - value } else { value });
            }
        }
        let (mut min, mut max) = (f32::INFINITY, f32::NEG_INFINITY);
        for &v in &data {
            min = min.min(v);
            max = max.max(v);
        }
        HeightField {
            width: w,
            height: h,
            stride,
            data,
            min,
            max,
        }
    }

    /// A constant field of one texel.
    pub fn flat(value: f32) -> HeightField {
        HeightField {
            width: 1,
            height: 1,
            stride: 2,
            data: vec![value; 4],
            min: value,
            max: value,
        }
    }

    /// Width in texels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in texels.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Smallest and largest height.
    pub fn range(&self) -> (f32, f32) {
        (self.min, self.max)
    }

    /// The four corner heights of cell (i, j) in Y-up texel indices (wrapped by the caller).
    #[inline]
    fn cell(&self, i: usize, j: usize) -> [f32; 4] {
        let p = j * self.stride + i;
        [
            self.data[p],
            self.data[p + 1],
            self.data[p + self.stride],
            self.data[p + self.stride + 1],
        ]
    }

    /// Bilinear height at texel coordinates `(x, y)` = `(u W - 0.5, v H - 0.5)`, wrapping.
    #[inline(always)]
    pub fn sample_texel(&self, x: f32, y: f32) -> f32 {
        let (i, tx) = wrap_axis(x, self.width);
        let (j, ty) = wrap_axis(y, self.height);
        self.bilerp(i, j, tx, ty)
    }

    /// [`HeightField::sample_texel`] for `x` in (-W, 2W) and `y` in (-H, 2H): one period of
    /// wrap by a compare.
    #[inline(always)]
    fn sample_near(&self, x: f32, y: f32) -> f32 {
        let (i, tx) = near_axis(x, self.width);
        let (j, ty) = near_axis(y, self.height);
        self.bilerp(i, j, tx, ty)
    }

    /// Bilinear blend of the cell whose lower corner is texel (i, j), at fractions (tx, ty).
    #[inline(always)]
    fn bilerp(&self, i: usize, j: usize, tx: f32, ty: f32) -> f32 {
        let p = j * self.stride + i;
        // Two two-texel slices: two bounds checks instead of four.
        let (lo, hi) = (
            &self.data[p..p + 2],
            &self.data[p + self.stride..p + self.stride + 2],
        );
        let top = lo[0] + tx * (lo[1] - lo[0]);
        let bottom = hi[0] + tx * (hi[1] - hi[0]);
        top + ty * (bottom - top)
    }

    /// Bilinear height at texture coordinate `uv`, wrapping.
    #[inline]
    pub fn sample(&self, uv: Vec2) -> f32 {
        self.sample_texel(
            uv.x * self.width as f32 - 0.5,
            uv.y * self.height as f32 - 0.5,
        )
    }
}

/// Cell index in `0..n` and weight in [0, 1] of texel coordinate `x` on a repeating axis of `n`.
/// Float reduction with a truncation-based floor instead of an integer modulo or a libm `floor`
/// call: this sits in the innermost loop.
#[inline(always)]
pub(crate) fn wrap_axis(x: f32, n: usize) -> (usize, f32) {
    let nf = n as f32;
    let r = x - nf * fast_floor(x * (1.0 / nf));
    // r is in [0, n] up to rounding; the cast saturates negatives (and NaN) to 0.
    let i = (r as usize).min(n - 1);
    // Not clamp: a NaN weight becomes 0 instead of propagating.
    let t = r - i as f32;
    (i, if t > 0.0 { t.min(1.0) } else { 0.0 })
}

/// [`wrap_axis`] for `x` within one period of [0, n).
#[inline(always)]
fn near_axis(x: f32, n: usize) -> (usize, f32) {
    let nf = n as f32;
    let r = if x < 0.0 {
        x + nf
    } else if x >= nf {
        x - nf
    } else {
        x
    };
    let i = (r as usize).min(n - 1);
    let t = r - i as f32;
    (i, if t > 0.0 { t.min(1.0) } else { 0.0 })
}

/// `floor(x)` by truncation: exact for every f32 (beyond 2^23 every f32 is an integer already).
#[inline(always)]
pub(crate) fn fast_floor(x: f32) -> f32 {
    if x.is_nan() || x.abs() >= 8_388_608.0 {
        return x;
    }
    let t = (x as i32) as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `v.xy / v.z` with the grazing guard `v.z >= MIN_VZ`: texture-coordinate travel per unit height.
#[inline]
pub fn ray_slope(v: Vec3) -> Vec2 {
    Vec2::new(v.x, v.y) / v.z.max(MIN_VZ)
}

/// Per-ray constants shared by the marches.
struct Ray {
    /// Polygon point in texel coordinates, reduced to [0, W) x [0, H).
    x: f32,
    y: f32,
    /// Texel travel per unit height.
    dx: f32,
    dy: f32,
    /// Every point the march can visit lies within one period of the reduced start, so a texel
    /// coordinate is wrapped by one compare instead of a floor (the common case; false only when
    /// the ray's footprint is longer than the map).
    near: bool,
}

impl Ray {
    /// The ray through `t` with slope `d`, to be sampled for heights `z` with `|z| <= z_abs`.
    fn new(field: &HeightField, t: Vec2, d: Vec2, z_abs: f32) -> Ray {
        let (w, h) = (field.width as f32, field.height as f32);
        let reduce = |p: f32, n: f32| p - n * fast_floor(p / n);
        let (dx, dy) = (d.x * w, d.y * h);
        Ray {
            x: reduce(t.x * w - 0.5, w),
            y: reduce(t.y * h - 0.5, h),
            dx,
            dy,
            near: z_abs * dx.abs() < 0.999 * w && z_abs * dy.abs() < 0.999 * h,
        }
    }

    #[inline(always)]
    fn height_at<const NEAR: bool>(
        &self,
        field: &HeightField,
        z: f32,
        scale: f32,
        bias: f32,
    ) -> f32 {
        let (x, y) = (self.x + z * self.dx, self.y + z * self.dy);
        let h = if NEAR {
            field.sample_near(x, y)
        } else {
            field.sample_texel(x, y)
        };
        scale * h - bias
    }
}

/// The top and bottom of the scaled height range the marches walk: the nominal [0, 1] range
/// (what engines assume), widened to the field's own range for float maps outside it.
#[inline]
fn march_range(field: &HeightField, scale: f32, bias: f32) -> (f32, f32) {
    let hi = field.max.max(1.0);
    let lo = field.min.min(0.0);
    (scale * hi - bias, scale * lo - bias)
}

/// The corrected coordinate for `method` at polygon point `t`, view vector `v` (tangent space,
/// toward the eye). Scale 0 skips every march: the field is then the plane `z = -bias`, whose
/// answer is closed-form.
///
/// ```
/// use bumpbake::{trace, HeightField, Method, ParallaxOptions, Vec3};
/// use glam::Vec2;
///
/// // Kaneko's parallax on a constant height 0.5 with scale 0.1 and no bias: h_sb = 0.05, and
/// // the view (0.6, 0, 0.8) moves the coordinate by h_sb * v.x / v.z = 0.0375 along u.
/// let field = HeightField::flat(0.5);
/// let options = ParallaxOptions {
///     method: Method::Parallax,
///     scale: 0.1,
///     bias: 0.0,
///     ..ParallaxOptions::default()
/// };
/// let hit = trace(&field, &options, Vec2::new(0.25, 0.5), Vec3::new(0.6, 0.0, 0.8));
/// assert!((hit.uv - Vec2::new(0.2875, 0.5)).length() < 1e-6);
/// # Ok::<(), bumpbake::Error>(())
/// ```
pub fn trace(field: &HeightField, options: &ParallaxOptions, t: Vec2, v: Vec3) -> Hit {
    trace_walk(field, options, t, v).0
}

/// [`trace`], also telling whether the exact walk stopped at [`MAX_CELLS`] (always false for the
/// other methods, which have no cell walk).
pub fn trace_walk(field: &HeightField, options: &ParallaxOptions, t: Vec2, v: Vec3) -> (Hit, bool) {
    trace_walk_within(field, options, t, v, MAX_CELLS)
}

/// [`trace_walk`] with the exact walk capped at `max_cells` cells (at most [`MAX_CELLS`]): how a
/// caller tracing many rays keeps their total work within a budget.
pub fn trace_walk_within(
    field: &HeightField,
    options: &ParallaxOptions,
    t: Vec2,
    v: Vec3,
    max_cells: u32,
) -> (Hit, bool) {
    if options.method == Method::Exact && options.scale != 0.0 {
        let walk = exact_walk_within(field, options.scale, options.bias, t, v, max_cells);
        return (walk.hit, walk.capped);
    }
    (trace_uncapped(field, options, t, v), false)
}

/// [`trace`] for every case but the exact walk at a non-zero scale.
fn trace_uncapped(field: &HeightField, options: &ParallaxOptions, t: Vec2, v: Vec3) -> Hit {
    let (scale, bias) = (options.scale, options.bias);
    if scale == 0.0 && options.method != Method::None {
        let z = -bias;
        let offset = if options.method == Method::OffsetLimited {
            Vec2::new(v.x, v.y)
        } else {
            ray_slope(v)
        };
        return Hit {
            uv: t + z * offset,
            z,
        };
    }
    match options.method {
        Method::None => Hit {
            uv: t,
            z: scale * field.sample(t) - bias,
        },
        Method::Parallax => parallax(field, scale, bias, t, v),
        Method::OffsetLimited => offset_limited(field, scale, bias, t, v),
        Method::Steep | Method::Pom | Method::Relief => {
            let n = sample_count(v.z, options.samples_min, options.samples_max);
            march(field, options, n, t, v)
        }
        Method::Exact => exact(field, scale, bias, t, v).0,
    }
}

/// Kaneko et al.: `t' = t + h_sb(t) * v.xy / v.z` (with the grazing guard on `v.z`).
pub fn parallax(field: &HeightField, scale: f32, bias: f32, t: Vec2, v: Vec3) -> Hit {
    let z = scale * field.sample(t) - bias;
    Hit {
        uv: t + z * ray_slope(v),
        z,
    }
}

/// Welsh's offset limiting, the lecture's shader: `t' = t + h_sb(t) * v.xy`.
pub fn offset_limited(field: &HeightField, scale: f32, bias: f32, t: Vec2, v: Vec3) -> Hit {
    let z = scale * field.sample(t) - bias;
    Hit {
        uv: t + z * Vec2::new(v.x, v.y),
        z,
    }
}

/// The linear march of steep, POM and relief: `n` equal steps down from the top of the height
/// range; the first sample with `z <= h_sb(P(z))` ends it. Steep returns that layer; POM
/// intersects the segment between the last two samples with the height segment (Tatarchuk);
/// relief bisects that bracket `refine` times (Policarpo et al.). The bottom sample is under the
/// surface by construction, so the loop always ends within `n + 1` samples. The method, scale,
/// bias and refinement steps come from `options`; `n` is the step count for this ray
/// ([`sample_count`]).
pub fn march(field: &HeightField, options: &ParallaxOptions, n: u32, t: Vec2, v: Vec3) -> Hit {
    let (method, scale, bias, refine) =
        (options.method, options.scale, options.bias, options.refine);
    let d = ray_slope(v);
    let (top, bottom) = march_range(field, scale, bias);
    let ray = Ray::new(field, t, d, top.abs().max(bottom.abs()));
    let z_hit = if ray.near {
        march_z::<true>(field, &ray, method, scale, bias, n, refine, top, bottom)
    } else {
        march_z::<false>(field, &ray, method, scale, bias, n, refine, top, bottom)
    };
    Hit {
        uv: t + z_hit * d,
        z: z_hit,
    }
}

/// The height at which [`march`] stops.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn march_z<const NEAR: bool>(
    field: &HeightField,
    ray: &Ray,
    method: Method,
    scale: f32,
    bias: f32,
    n: u32,
    refine: u32,
    top: f32,
    bottom: f32,
) -> f32 {
    let n = n.clamp(1, MAX_SAMPLES);
    let step = (top - bottom) / n as f32;
    let mut z_prev = top;
    let mut f_prev = top - ray.height_at::<NEAR>(field, top, scale, bias);
    if f_prev <= 0.0 {
        return top;
    }
    let mut z = top;
    let mut f = f_prev;
    for k in 1..=n {
        // Computed from k rather than accumulated, so the last sample is exactly the bottom.
        z = if k == n {
            bottom
        } else {
            top - k as f32 * step
        };
        f = z - ray.height_at::<NEAR>(field, z, scale, bias);
        if f <= 0.0 {
            break;
        }
        z_prev = z;
        f_prev = f;
    }
    match method {
        Method::Pom => {
            // f goes from f_prev > 0 to f <= 0 between z_prev and z: its zero, linearly.
            let w = f_prev / (f_prev - f);
            if w.is_finite() {
                z_prev + w * (z - z_prev)
            } else {
                z
            }
        }
        Method::Relief => {
            let (mut above, mut below) = (z_prev, z);
            for _ in 0..refine.min(MAX_REFINE) {
                let mid = 0.5 * (above + below);
                if mid - ray.height_at::<NEAR>(field, mid, scale, bias) <= 0.0 {
                    below = mid;
                } else {
                    above = mid;
                }
            }
            0.5 * (above + below)
        }
        _ => z,
    }
}

/// The texel-space walk of one ray over the cells of the bilinear field, in f64.
///
/// The ray is `X(s) = x0 + gx s`, `Y(s) = y0 + gy s` (texels), `z(s) = z0 + gz s`, for `s` in
/// `[0, s_end]`. For each cell it crosses, `visit(s0, len, a, b, c)` receives the cell's
/// `q(s0 + r) = a r^2 + b r + c = z - h_sb` on `r` in `[0, len]` and returns true to stop.
/// Returns the number of cells visited and whether the cap was hit.
#[allow(clippy::too_many_arguments)]
fn walk_cells(
    field: &HeightField,
    scale: f64,
    bias: f64,
    start: (f64, f64, f64),
    dir: (f64, f64, f64),
    s_end: f64,
    max_cells: u32,
    mut visit: impl FnMut(f64, f64, f64, f64, f64) -> bool,
) -> (u32, bool) {
    let (x0, y0, z0) = start;
    let (gx, gy, gz) = dir;
    let (w, h) = (field.width as i64, field.height as i64);
    let mut ix = x0.floor();
    let mut iy = y0.floor();
    let axis = |p0: f64, g: f64, i: f64| -> (f64, f64, f64) {
        // (step, s of the next crossing, s between crossings)
        if g > 0.0 {
            (1.0, (i + 1.0 - p0) / g, 1.0 / g)
        } else if g < 0.0 {
            (-1.0, (i - p0) / g, -1.0 / g)
        } else {
            (0.0, f64::INFINITY, f64::INFINITY)
        }
    };
    let (step_x, mut next_x, delta_x) = axis(x0, gx, ix);
    let (step_y, mut next_y, delta_y) = axis(y0, gy, iy);
    let mut s0 = 0.0f64;
    for cells in 1..=max_cells {
        let s1 = next_x.min(next_y).min(s_end);
        let ci = (ix as i64).rem_euclid(w) as usize;
        let cj = (iy as i64).rem_euclid(h) as usize;
        let [c00, c10, c01, c11] = field.cell(ci, cj).map(f64::from);
        let (k1, k2, k3) = (c10 - c00, c01 - c00, c00 - c10 - c01 + c11);
        // Local coordinates at entry, clamped against rounding at the crossing.
        let a0 = (x0 + gx * s0 - ix).clamp(0.0, 1.0);
        let b0 = (y0 + gy * s0 - iy).clamp(0.0, 1.0);
        // h(r) = h0 + h1 r + h2 r^2 along the ray inside the cell (bilinear is quadratic on a line).
        let h0 = c00 + k1 * a0 + k2 * b0 + k3 * a0 * b0;
        let h1 = k1 * gx + k2 * gy + k3 * (a0 * gy + b0 * gx);
        let h2 = k3 * gx * gy;
        let c = z0 + gz * s0 - (scale * h0 - bias);
        let b = gz - scale * h1;
        let a = -scale * h2;
        if visit(s0, (s1 - s0).max(0.0), a, b, c) {
            return (cells, false);
        }
        if s1 >= s_end {
            return (cells, false);
        }
        if next_x <= next_y {
            ix += step_x;
            s0 = next_x;
            next_x += delta_x;
        } else {
            iy += step_y;
            s0 = next_y;
            next_y += delta_y;
        }
    }
    (max_cells, true)
}

/// The smallest `r` in `[0, len]` with `a r^2 + b r + c <= 0`, given `c > 0`; closed form with
/// the cancellation-free quadratic formula.
fn first_root(a: f64, b: f64, c: f64, len: f64) -> Option<f64> {
    let end = (a * len + b) * len + c;
    let mut best: Option<f64> = None;
    let mut consider = |r: f64| {
        if r.is_finite() && (0.0..=len).contains(&r) && best.is_none_or(|x| r < x) {
            best = Some(r);
        }
    };
    if a == 0.0 {
        if b != 0.0 {
            consider(-c / b);
        }
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let q = -0.5 * (b + b.signum() * disc.sqrt());
            if q != 0.0 {
                consider(q / a);
                consider(c / q);
            }
        }
    }
    // A crossing the roots missed by rounding: the sign change at the end proves one exists.
    best.or(if end <= 0.0 { Some(len) } else { None })
}

/// The exact first intersection of the eye ray with the bilinearly interpolated field
/// `z = scale * h(u, v) - bias`: a 2-D DDA (Amanatides & Woo) over the texel cells the ray
/// crosses, from the top of the field's range down to its bottom; in each cell the bilinear
/// height along the ray is quadratic in the ray parameter, so the first root is found in closed
/// form. Returns the hit and the number of cells walked ([`MAX_CELLS`] when the cap stopped it;
/// [`exact_walk`] also says whether it did).
pub fn exact(field: &HeightField, scale: f32, bias: f32, t: Vec2, v: Vec3) -> (Hit, u32) {
    let walk = exact_walk(field, scale, bias, t, v);
    (walk.hit, walk.cells)
}

/// The outcome of one exact walk.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExactWalk {
    /// The intersection (the bottom of the height range when `capped`).
    pub hit: Hit,
    /// Texel cells walked.
    pub cells: u32,
    /// The walk stopped at [`MAX_CELLS`] cells before finding the surface or the bottom of the
    /// range: `hit` is then the fallback, not the intersection.
    pub capped: bool,
}

/// [`exact`], with the cap reported: the same walk, returning an [`ExactWalk`].
pub fn exact_walk(field: &HeightField, scale: f32, bias: f32, t: Vec2, v: Vec3) -> ExactWalk {
    exact_walk_within(field, scale, bias, t, v, MAX_CELLS)
}

/// [`exact_walk`] capped at `max_cells` cells (at most [`MAX_CELLS`]).
pub fn exact_walk_within(
    field: &HeightField,
    scale: f32,
    bias: f32,
    t: Vec2,
    v: Vec3,
    max_cells: u32,
) -> ExactWalk {
    let max_cells = max_cells.clamp(1, MAX_CELLS);
    let d = ray_slope(v).as_dvec2();
    let (scale64, bias64) = (f64::from(scale), f64::from(bias));
    let top = scale64 * f64::from(field.max) - bias64;
    let bottom = scale64 * f64::from(field.min) - bias64;
    let t64 = t.as_dvec2();
    let hit = |z: f64| Hit {
        uv: (t64 + z * d).as_vec2(),
        z: z as f32,
    };
    if top <= bottom || scale == 0.0 {
        return ExactWalk {
            hit: hit(top),
            cells: 0,
            capped: false,
        };
    }
    let (w, h) = (field.width as f64, field.height as f64);
    let start = (
        (t64.x + top * d.x) * w - 0.5,
        (t64.y + top * d.y) * h - 0.5,
        top,
    );
    // Descending: s is the drop below the top.
    let dir = (-d.x * w, -d.y * h, -1.0);
    let mut found = None;
    // A capped walk reports `max_cells` cells and falls back to the bottom below.
    let (cells, capped) = walk_cells(
        field,
        scale64,
        bias64,
        start,
        dir,
        top - bottom,
        max_cells,
        |s0, len, a, b, c| {
            let r = if c <= 0.0 {
                Some(0.0)
            } else {
                first_root(a, b, c, len)
            };
            if let Some(r) = r {
                found = Some(s0 + r);
                true
            } else {
                false
            }
        },
    );
    let s = found.unwrap_or(top - bottom);
    ExactWalk {
        hit: hit(top - s.min(top - bottom)),
        cells,
        capped,
    }
}

/// Whether the point `hit` is in the shadow of the height field for the light direction `l`
/// (tangent space, toward the light): a linear march of `n` steps from the point up to the top
/// of the height range, shadowed where a sample lies under the surface. `l.z <= 0` (light below
/// the polygon) is always shadowed.
pub fn shadowed_march(
    field: &HeightField,
    scale: f32,
    bias: f32,
    n: u32,
    hit: Hit,
    l: Vec3,
) -> bool {
    if l.z <= 0.0 {
        return true;
    }
    if scale == 0.0 {
        return false;
    }
    let d = ray_slope(l);
    let (top, _) = march_range(field, scale, bias);
    if hit.z >= top {
        return false;
    }
    let ray = Ray::new(field, hit.uv, d, top - hit.z);
    let n = n.clamp(1, MAX_SAMPLES);
    let step = (top - hit.z) / n as f32;
    // A tolerance of a thousandth of the relief keeps the start point from shadowing itself.
    let tol = 1e-3 * scale;
    let blocked = |k: u32, h: f32| h > hit.z + k as f32 * step + tol;
    if ray.near {
        (1..=n).any(|k| {
            blocked(
                k,
                ray.height_at::<true>(field, k as f32 * step, scale, bias),
            )
        })
    } else {
        (1..=n).any(|k| {
            blocked(
                k,
                ray.height_at::<false>(field, k as f32 * step, scale, bias),
            )
        })
    }
}

/// Exact self-shadowing: whether the segment from `hit` toward `l` up to the top of the field's
/// range passes under the bilinear surface anywhere (per cell, the minimum of the quadratic
/// `z - h_sb` in closed form). `l.z <= 0` is always shadowed.
pub fn shadowed_exact(field: &HeightField, scale: f32, bias: f32, hit: Hit, l: Vec3) -> bool {
    shadowed_exact_walk(field, scale, bias, hit, l).0
}

/// [`shadowed_exact`] and whether its walk stopped at [`MAX_CELLS`] (then the part of the
/// segment past the cap was not examined and the point counts as lit).
pub fn shadowed_exact_walk(
    field: &HeightField,
    scale: f32,
    bias: f32,
    hit: Hit,
    l: Vec3,
) -> (bool, bool) {
    shadowed_exact_walk_within(field, scale, bias, hit, l, MAX_CELLS)
}

/// [`shadowed_exact_walk`] capped at `max_cells` cells (at most [`MAX_CELLS`]).
pub fn shadowed_exact_walk_within(
    field: &HeightField,
    scale: f32,
    bias: f32,
    hit: Hit,
    l: Vec3,
    max_cells: u32,
) -> (bool, bool) {
    let max_cells = max_cells.clamp(1, MAX_CELLS);
    if l.z <= 0.0 {
        return (true, false);
    }
    if scale == 0.0 {
        return (false, false);
    }
    let d = ray_slope(l).as_dvec2();
    let (scale64, bias64) = (f64::from(scale), f64::from(bias));
    let top = scale64 * f64::from(field.max) - bias64;
    let z0 = f64::from(hit.z);
    if z0 >= top {
        return (false, false);
    }
    let (w, h) = (field.width as f64, field.height as f64);
    let uv = hit.uv.as_dvec2();
    let start = (uv.x * w - 0.5, uv.y * h - 0.5, z0);
    let dir = (d.x * w, d.y * h, 1.0);
    let tol = 1e-3 * scale64;
    let mut blocked = false;
    let (_, capped) = walk_cells(
        field,
        scale64,
        bias64,
        start,
        dir,
        top - z0,
        max_cells,
        |_, len, a, b, c| {
            let q = |r: f64| (a * r + b) * r + c;
            let mut low = q(0.0).min(q(len));
            if a > 0.0 {
                let vertex = -b / (2.0 * a);
                if vertex > 0.0 && vertex < len {
                    low = low.min(q(vertex));
                }
            }
            blocked = low < -tol;
            blocked
        },
    );
    (blocked, capped)
}

/// A vector from world (or object) space into the tangent frame (t, b, n): the transpose of the
/// TBN matrix, `(w . t, w . b, w . n)`, which is its inverse while t, b, n are orthonormal
/// (`docs/parallax.md`, "Frames: TBN and tangent space").
#[inline]
pub fn to_tangent(t: Vec3, b: Vec3, n: Vec3, w: Vec3) -> Vec3 {
    Vec3::new(w.dot(t), w.dot(b), w.dot(n))
}

/// A tangent-space vector into world space: `TBN * v = v.x t + v.y b + v.z n`.
#[inline]
pub fn from_tangent(t: Vec3, b: Vec3, n: Vec3, v: Vec3) -> Vec3 {
    v.x * t + v.y * b + v.z * n
}

/// Distance in texels between two texture coordinates on a repeating `width` x `height` map:
/// each axis difference is reduced to the nearest image of the period (`d - round(d)`), since
/// coordinates whole periods apart read the same texel.
#[inline]
pub fn texel_distance(a: Vec2, b: Vec2, width: usize, height: usize) -> f32 {
    let wrapped = |d: f64| d - d.round();
    let d = DVec2::new(
        wrapped(f64::from(a.x) - f64::from(b.x)) * width as f64,
        wrapped(f64::from(a.y) - f64::from(b.y)) * height as f64,
    );
    d.length() as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(w: usize, h: usize, f: impl Fn(f32, f32) -> f32) -> HeightField {
        let grid = HeightMap::from_fn(w, h, |c, r| {
            f(
                (c as f32 + 0.5) / w as f32,
                1.0 - (r as f32 + 0.5) / h as f32,
            )
        })
        .unwrap();
        HeightField::new(&grid, false)
    }

    #[test]
    fn samples_at_texel_centres_are_the_texels() {
        let f = field(4, 3, |u, v| u + 10.0 * v);
        let h = f.sample(Vec2::new(0.375, 1.0 - 0.5 / 3.0));
        assert!((h - (0.375 + 10.0 * (1.0 - 0.5 / 3.0))).abs() < 1e-5);
    }

    #[test]
    fn one_compare_wrap_agrees_with_the_general_wrap() {
        let f = field(5, 3, |u, v| (13.0 * u + 7.0 * v).sin());
        // Within one period either side: x in (-5, 10), y in (-3, 6).
        for k in 0..=120 {
            let (x, y) = (k as f32 * 0.12 - 4.9, k as f32 * 0.07 - 2.9);
            assert!(
                (f.sample_near(x, y) - f.sample_texel(x, y)).abs() < 1e-5,
                "{x} {y}"
            );
        }
    }

    #[test]
    fn wrap_axis_reduces_to_one_period() {
        // x mod 4, split into the cell and the weight: worked by hand.
        for (x, want) in [
            (-3.0f32, (1, 0.0)),
            (-0.5, (3, 0.5)),
            (0.0, (0, 0.0)),
            (2.75, (2, 0.75)),
            (4.0, (0, 0.0)),
            (5.25, (1, 0.25)),
            (1e9, (0, 0.0)),
            // NaN has no cell: the first, with weight 0, rather than a NaN blend.
            (f32::NAN, (0, 0.0)),
        ] {
            assert_eq!(wrap_axis(x, 4), want, "{x}");
        }
    }

    #[test]
    fn fast_floor_is_floor() {
        for x in [
            -2.5f32,
            -2.0,
            -0.1,
            -0.0,
            0.0,
            0.1,
            1.0,
            1.9,
            8_388_607.5,
            -8_388_607.5,
            1e20,
            -1e20,
        ] {
            assert_eq!(fast_floor(x), x.floor(), "{x}");
        }
    }

    #[test]
    fn sample_count_follows_the_mix_law() {
        assert_eq!(sample_count(1.0, 8, 32), 8);
        assert_eq!(sample_count(0.0, 8, 32), 32);
        assert_eq!(sample_count(0.5, 8, 32), 20);
    }

    #[test]
    fn first_root_finds_the_smaller_root() {
        // (r - 1)(r - 2) = r^2 - 3r + 2
        assert_eq!(first_root(1.0, -3.0, 2.0, 5.0), Some(1.0));
        assert_eq!(first_root(1.0, -3.0, 2.0, 0.5), None);
        // -r + 0.25
        assert_eq!(first_root(0.0, -1.0, 0.25, 1.0), Some(0.25));
    }
}
