//! Dequantisation: a smooth height field consistent with 8-bit codes, before differencing.
//!
//! An 8-bit height map stores `q = round(255 h)`, so all that is known of the true height at a
//! texel is that it lies in the interval `[(q - 0.5) / 255, (q + 0.5) / 255]`. A finite difference
//! of the codes sees terraces (runs of one code ending in a one-code step); the normal map shows
//! them as contour bands. [`dequantize`] instead picks, among all fields inside every texel's
//! interval, a smooth one: it minimises the thin-plate energy `E(x) = sum (Laplacian x)^2` (a
//! discrete biharmonic prior, which keeps planes and leaves curvature alone far more than the
//! membrane prior `sum |grad x|^2` does) subject to the interval constraints, by projected
//! gradient descent with Nesterov momentum (FISTA: Beck and Teboulle 2009; projections onto
//! convex sets: Youla and Webb 1982). Smoothing constrained to the quantisation bins is the idea
//! of bit-depth enhancement (Wan, Cheung, Florencio, Zhang and Au, "Image bit-depth enhancement
//! via maximum-a-posteriori estimation of graph AC component"), and the plate-bending
//! (biharmonic) prior is that of "Image De-Quantization Using Plate Bending Model" (Algorithms
//! 11(8), 110, 2018).
//!
//! Gradient descent on a fourth-order operator spreads information a few texels per step, so
//! the iterations start close (method version 2; `docs/numerics.md`, "Dequantisation"):
//! wide terraces become ramps between their contour lines (the surface
//! crosses `(q + 1/2) / 255` about half-way between a texel of code `q` and one of a higher
//! code, so a texel gets the linear interpolation between the nearest crossings along its row
//! and column, looked for within [`REACH`] texels so that the start depends on a bounded window
//! of rows, as a streamed stage needs), the rounding noise where every texel has its own code is averaged by a
//! 15-tap Savitzky-Golay smoothing (17 taps where the two agree within a twentieth of a code)
//! kept only where it stays within a fifth of a code of the
//! interval (so not across kinks and steps), and 6 projected FISTA steps of
//! the thin-plate prior finish it. Method version 1, a coarse-to-fine pyramid with 40
//! iterations on every level, is kept as [`Tuning::pyramid`] for the bench's before/after.
//!
//! Each step is `x <- clamp(x - tau Laplacian(Laplacian(x)), lo, hi)` on a fixed grid, every
//! texel a pure function of the previous iterate, so the result does not depend on the thread
//! count; the iteration counts are fixed, so the time is bounded; the final clamp puts every
//! estimate inside its interval exactly (the interval computed in f32 as `(q -+ 0.5) / 255`).
//! The iterations run band by band, several per visit of a band while its rows are in the core's
//! cache (temporal blocking), with the same arithmetic texel by texel, so the same bits as one
//! pass over the map per iteration (`docs/numerics.md`, "Dequantisation", "Speed without
//! changing a bit").

use std::fmt;
use std::str::FromStr;

use rayon::prelude::*;

use super::EdgeMode;
use crate::image::{Grid, HeightMap};

mod pages;
mod stream;
pub use stream::{
    CodeRule, ContourStage, OffCodes, ReadyRows, RowDequantizer, SmoothStage, StartBlock, BAND,
    BLOCK,
};

/// Whether to dequantise heights before differencing (`--dequantize`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Dequantize {
    /// On for 8-bit inputs and for 16-bit inputs whose every code is a multiple of 257 (an 8-bit
    /// map saved as 16-bit: `257 q` is `q / 255` exactly) or of 256 (saved by a shift:
    /// [`shifted_codes`]); off for other 16-bit and for float inputs ([`Dequantize::decide`]).
    Auto,
    /// Never: the stencil differences the codes as they are. The default: dequantising costs
    /// 1.3 to 1.5 times the run's CPU at 4096 x 4096 (1.4 to 1.6 times its time, measured on a
    /// 2-core VM; README, "8-bit heights: dequantisation"),
    /// too much to impose on every 8-bit map of a batch; `auto` is one flag away for maps
    /// whose terraces show.
    #[default]
    Off,
    /// Always: every input is treated as 8-bit codes `round(255 h)`.
    On,
}

/// What [`Dequantize::decide`] chose, and why (for `--json`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decision {
    /// Whether the heights are dequantised.
    pub applied: bool,
    /// Why, in a few words.
    pub why: &'static str,
}

impl Dequantize {
    /// Every choice, in the order the documentation lists them.
    pub const ALL: [Dequantize; 3] = [Dequantize::Auto, Dequantize::Off, Dequantize::On];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Dequantize::Auto => "auto",
            Dequantize::Off => "off",
            Dequantize::On => "on",
        }
    }

    /// Whether to dequantise heights read from a file of `bits` bits per sample (32: float);
    /// `on_levels` says whether a 16-bit map holds 8-bit levels only ([`on_8bit_levels`]), and
    /// is called only under `auto` for a 16-bit input.
    pub fn decide(self, bits: u32, on_levels: impl FnOnce() -> bool) -> Decision {
        let decision = |applied, why| Decision { applied, why };
        match self {
            Dequantize::Off => decision(false, "dequantize is off"),
            Dequantize::On => decision(true, "dequantize is on"),
            Dequantize::Auto if bits <= 8 => decision(true, "8-bit input"),
            Dequantize::Auto if bits == 16 && on_levels() => decision(
                true,
                "16-bit input whose codes are all multiples of 257 or of 256 (8-bit levels)",
            ),
            Dequantize::Auto if bits == 16 => decision(false, "16-bit input off the 8-bit levels"),
            Dequantize::Auto => decision(false, "float input"),
        }
    }
}

/// Whether every height of a 16-bit map (`c / 65535`) has a code `c` that is a multiple of 257
/// or of 256, i.e. the map holds 8-bit levels only: an 8-bit map widened to 16 bits by
/// replicating its byte (`257 q`, which is `q / 255` exactly) or by a shift (`256 q`, which
/// [`dequantize`] reads back as the codes `q`; [`shifted_codes`]).
pub fn on_8bit_levels(heights: &[f32]) -> bool {
    heights.iter().all(|&h| {
        let c = (h * 65535.0).round();
        (0.0..=65535.0).contains(&c)
            && ((c as u32).is_multiple_of(257) || (c as u32).is_multiple_of(256))
    })
}

/// The 8-bit codes `q` of a map widened to 16 bits by a shift: every height `c / 65535` with
/// `c = 256 q` (so `c <= 65280`), not every `c` a multiple of 257 (a map whose codes are both,
/// all 0, is an ordinary 8-bit one). `None` for any other map. Such a map's heights are
/// `256 q / 65535`, 0.39 % below `q / 255`: differencing them as 8-bit codes `round(255 h)`
/// would merge two levels near the middle, so the dequantiser takes `q = c / 256` instead and
/// returns heights on the `q / 255` scale of the 8-bit map it came from.
pub fn shifted_codes(heights: &[f32]) -> Option<Vec<u8>> {
    let on_shift = heights.par_iter().all(|&h| shifted_code(h).1);
    let on_257 = || {
        heights
            .par_iter()
            .all(|&h| (code_16(h) as u32).is_multiple_of(257))
    };
    (on_shift && !on_257()).then(|| heights.par_iter().map(|&h| shifted_code(h).0).collect())
}

/// The 16-bit code `c = round(65535 h)` of a height read from a 16-bit map (half away from
/// zero, as the decoders' `c / 65535` is undone).
fn code_16(h: f32) -> f32 {
    round_half_away(h * 65535.0)
}

/// The 8-bit code `c / 256` of a height of a map widened by a shift ([`shifted_codes`]), and
/// whether `c` is one (a multiple of 256, at most 65280).
#[inline]
fn shifted_code(h: f32) -> (u8, bool) {
    let c = code_16(h);
    (
        (c / 256.0) as u8,
        (0.0..=65280.0).contains(&c) && (c as u32).is_multiple_of(256),
    )
}

/// What [`on_8bit_levels`] and [`shifted_codes`] find, gathered row by row (a streamed input:
/// [`LevelsSeen::see`] every row, then ask).
#[derive(Clone, Copy, Debug)]
pub struct LevelsSeen {
    levels: bool,
    shift: bool,
    by_257: bool,
}

impl Default for LevelsSeen {
    fn default() -> Self {
        LevelsSeen {
            levels: true,
            shift: true,
            by_257: true,
        }
    }
}

impl LevelsSeen {
    /// Takes a row of 16-bit heights (`c / 65535`).
    pub fn see(&mut self, heights: &[f32]) {
        if !self.levels && !self.shift {
            return;
        }
        for &h in heights {
            let c = code_16(h);
            let in_range = (0.0..=65535.0).contains(&c);
            let (on_256, on_257) = (
                (c as u32).is_multiple_of(256),
                (c as u32).is_multiple_of(257),
            );
            self.levels &= in_range && (on_256 || on_257);
            self.shift &= c <= 65280.0 && in_range && on_256;
            self.by_257 &= on_257;
        }
    }

    /// [`on_8bit_levels`] of every row seen.
    pub fn on_levels(&self) -> bool {
        self.levels
    }

    /// The codes [`dequantize`] takes for the rows seen: [`shifted_codes`] where it gives them,
    /// `round(255 h)` otherwise.
    pub fn rule(&self) -> CodeRule {
        if self.shift && !self.by_257 {
            CodeRule::Shifted
        } else {
            CodeRule::Levels
        }
    }
}

impl fmt::Display for Dequantize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Dequantize {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Dequantize::ALL
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or_else(|| format!("unknown dequantize choice '{s}' (auto, off or on)"))
    }
}

/// Quantisation levels of an 8-bit code: heights are `q / 255`.
pub const LEVELS: f32 = 255.0;

/// The smoothness prior minimised inside the intervals.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prior {
    /// `sum |grad x|^2`: harmonic interpolation, flattens curvature.
    Membrane,
    /// `sum (Laplacian x)^2`: biharmonic, keeps planes and most curvature.
    ThinPlate,
}

/// How a coarse level's solution is carried to the next finer level.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prolong {
    /// Bilinear: weights 3/4 and 1/4 along each axis.
    Linear,
    /// Cubic Lagrange through 4 coarse texels along each axis (exact for cubics).
    Cubic,
}

/// Slots of [`Tuning::iterations`]: the finest level, levels 1 and 2, and every coarser one.
pub const SCHEDULE: usize = 4;

/// Where the finest level starts.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// Between the contour lines of the codes, smoothed ([`contour_start`], [`smooth_start`]).
    Contours,
    /// From the coarser levels of a pyramid (the method before: [`Tuning::pyramid`]).
    Pyramid,
}

/// The knobs of [`dequantize_tuned`], for the measurements that chose the defaults.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tuning {
    /// The prior.
    pub prior: Prior,
    /// Iterations per level: `iterations[0]` at full resolution, `iterations[k]` at level `k`
    /// of the pyramid (each halves both sizes), the last slot for every level from
    /// `SCHEDULE - 1` on.
    pub iterations: [usize; SCHEDULE],
    /// Coarser levels at most under [`Start::Pyramid`]; 0: full resolution only.
    pub max_levels: usize,
    /// The step, as a fraction of the largest stable step (2 / the operator's largest eigenvalue).
    pub step: f32,
    /// Nesterov momentum (FISTA, Beck and Teboulle 2009): extrapolate before each step.
    pub momentum: bool,
    /// The prolongation between the pyramid's levels.
    pub prolong: Prolong,
    /// Where the finest level starts.
    pub start: Start,
    /// Half-width `m` of the Savitzky-Golay smoothing of the contour start (`2 m + 1` taps
    /// each way); 0: none.
    pub smooth: usize,
    /// The smoothing is kept where it lands within this many codes of the interval (then
    /// clamped into it), the unsmoothed start elsewhere ([`smooth_start`]).
    pub reject: f32,
    /// Where the smoothing of half-width `smooth + 1` lands within this many codes of that of
    /// `smooth`, it is taken instead (then kept and clamped as above; [`smooth_start`]); 0:
    /// never.
    pub wide: f32,
    /// How far, in texels, the contour start looks for a crossing along a row or a column
    /// ([`REACH`]; `usize::MAX`: as far as the line goes, the method before the reach).
    pub reach: usize,
}

impl Tuning {
    /// The iterations at level `k` (0: full resolution).
    pub fn iterations_at(&self, k: usize) -> usize {
        self.iterations[k.min(SCHEDULE - 1)]
    }

    /// The method before this one (method version 1): a pyramid of 8 levels, 40 iterations on
    /// each and 40 at full resolution, bilinear prolongation. For the bench's before / after.
    pub fn pyramid() -> Tuning {
        Tuning {
            iterations: [40; SCHEDULE],
            start: Start::Pyramid,
            smooth: 0,
            ..Tuning::default()
        }
    }
}

impl Default for Tuning {
    /// Chosen with `make bench-dequantize` (`docs/numerics.md`, "Dequantisation"): the
    /// contour start smoothed over 15 texels (17 where that lands within 0.05 codes of it), kept
    /// within a fifth of a code of its interval,
    /// then 6 projected FISTA steps of the thin-plate prior.
    fn default() -> Self {
        Tuning {
            prior: Prior::ThinPlate,
            iterations: [6, 40, 40, 40],
            max_levels: 8,
            step: 0.5,
            momentum: true,
            prolong: Prolong::Linear,
            start: Start::Contours,
            smooth: 7,
            reject: 0.2,
            wide: 0.05,
            reach: REACH,
        }
    }
}

/// The quantisation interval of the height `h` (a multiple of 1/255 up to rounding): the code
/// `q = round(255 h)` and `[(q - 0.5) / 255, (q + 0.5) / 255]`, computed in f32 like this.
#[inline]
pub fn interval(h: f32) -> (f32, f32) {
    let q = round_half_away(h * LEVELS);
    ((q - 0.5) / LEVELS, (q + 0.5) / LEVELS)
}

/// `v.round()` (halfway cases away from zero), bit for bit, in operations that vectorise
/// (`f32::round` is a libm call the loops cannot inline): `v - trunc(v)` is exact (the
/// fractional part of a float is a float), so comparing it with 0.5 decides as `round` does,
/// and `t + 1` is exact below 2^24 (above 2^23 every float is an integer and `t = v`).
#[inline(always)]
fn round_half_away(v: f32) -> f32 {
    let t = v.trunc();
    if (v - t).abs() >= 0.5 {
        t + 1.0f32.copysign(v)
    } else {
        t
    }
}

/// A smooth height field inside the quantisation intervals of `heights` (8-bit codes as
/// `q / 255`), with `edge` beyond the border ([`Tuning::default`]). See the module's documentation.
pub fn dequantize(heights: &HeightMap, edge: EdgeMode) -> HeightMap {
    dequantize_tuned(heights, edge, &Tuning::default())
}

/// [`dequantize`] of a map the caller gives up: the same bits, in the map's own buffer where
/// its heights are 8-bit codes (the codes are read out first, then the buffer holds the
/// contour distances, the start and the iterate), which saves a fresh 64 MiB plane at
/// 4096 x 4096 (its page faults and its memory); other maps go through [`dequantize`].
pub fn dequantize_owned(heights: HeightMap, edge: EdgeMode) -> HeightMap {
    let tuning = Tuning::default();
    let (width, height) = (heights.width(), heights.height());
    let Some(codes) = shifted_codes(heights.data()).or_else(|| codes_of(heights.data())) else {
        return dequantize(&heights, edge);
    };
    let mut buffer = std::mem::ManuallyDrop::new(heights.into_vec());
    // SAFETY: the allocation of a `Vec<f32>` taken over as an empty `Vec<u32>` of the same
    // capacity (one size and alignment), the f32 vector never used or dropped again.
    let plane =
        unsafe { Vec::from_raw_parts(buffer.as_mut_ptr().cast::<u32>(), 0, buffer.capacity()) };
    let x = contour_method(&codes, width, height, plane, edge, &tuning, solve);
    Grid::from_vec(width, height, x).expect("the input's size")
}

/// Method 2 on 8-bit codes: the contour start built in `plane` (empty, room for every texel),
/// refined ([`refine_start`]) and solved.
fn contour_method(
    codes: &[u8],
    width: usize,
    height: usize,
    plane: Vec<u32>,
    edge: EdgeMode,
    tuning: &Tuning,
    solver: Solver,
) -> Vec<f32> {
    let fine = Bounds::Codes(codes);
    let mut x = contour_start_in(codes, width, height, plane, tuning.reach);
    refine_start(&mut x, width, height, fine, edge, tuning);
    solver(
        &mut x,
        width,
        height,
        fine,
        edge,
        tuning,
        tuning.iterations_at(0),
    );
    x
}

/// The contour start's smoothing ([`smooth_start`]), or without it its clamp into the intervals.
fn refine_start(
    x: &mut [f32],
    width: usize,
    height: usize,
    fine: Bounds<'_>,
    edge: EdgeMode,
    tuning: &Tuning,
) {
    if tuning.smooth > 0 {
        smooth_start(x, width, height, fine, edge, tuning);
    } else {
        x.par_iter_mut().enumerate().for_each(|(i, v)| {
            *v = clamp_into(*v, fine.at(i));
        });
    }
}

/// [`dequantize`] with explicit knobs.
#[doc(hidden)]
pub fn dequantize_tuned(heights: &HeightMap, edge: EdgeMode, tuning: &Tuning) -> HeightMap {
    pyramid(heights, edge, tuning, solve)
}

/// [`dequantize_tuned`] with the first solver ([`solve_reference`]: one full pass over the map
/// per iteration), which gives the same bits: for the bench's before/after.
#[doc(hidden)]
pub fn dequantize_reference(heights: &HeightMap, edge: EdgeMode, tuning: &Tuning) -> HeightMap {
    pyramid(heights, edge, tuning, solve_reference)
}

/// A solver of one level: `iterations` steps on a `w` x `h` field inside its bounds.
type Solver = fn(&mut [f32], usize, usize, Bounds<'_>, EdgeMode, &Tuning, usize);

/// The method around `solver`: the contour start ([`Start::Contours`], the default) or the
/// coarse-to-fine pyramid of method 1 ([`Start::Pyramid`]), then `solver` at full resolution.
fn pyramid(heights: &HeightMap, edge: EdgeMode, tuning: &Tuning, solver: Solver) -> HeightMap {
    let (width, height) = (heights.width(), heights.height());
    // Level 0's bounds: its codes (`round(255 h)`, or those of a shift-widened map), or from the
    // heights on the fly (`interval`, for heights outside 0..=1); coarser levels hold theirs.
    let codes: Option<Vec<u8>> = shifted_codes(heights.data()).or_else(|| codes_of(heights.data()));
    let fine = match &codes {
        Some(c) => Bounds::Codes(c),
        None => Bounds::Heights(heights.data()),
    };
    if let (Start::Contours, Some(c)) = (tuning.start, &codes) {
        let plane = fresh_plane(width * height);
        let x = contour_method(c, width, height, plane, edge, tuning, solver);
        return Grid::from_vec(width, height, x).expect("the input's size");
    }
    let mut x = if tuning.start == Start::Contours {
        let q: Vec<f32> = heights
            .data()
            .par_iter()
            .map(|&v| round_half_away(v * LEVELS))
            .collect();
        let mut x = contour_start_in(&q, width, height, fresh_plane(width * height), tuning.reach);
        refine_start(&mut x, width, height, fine, edge, tuning);
        x
    } else {
        pyramid_start(heights, fine, edge, tuning, solver)
    };
    solver(
        &mut x,
        width,
        height,
        fine,
        edge,
        tuning,
        tuning.iterations_at(0),
    );
    Grid::from_vec(width, height, x).expect("the input's size")
}

/// Method 1's start of the finest level ([`Start::Pyramid`]): `fine`'s intervals restricted
/// level by level, solved coarsest first from the middle of the intervals, each level's
/// solution prolonged to the next finer one.
fn pyramid_start(
    heights: &HeightMap,
    fine: Bounds<'_>,
    edge: EdgeMode,
    tuning: &Tuning,
    solver: Solver,
) -> Vec<f32> {
    let (width, height) = (heights.width(), heights.height());
    let mut coarse: Vec<Level> = Vec::new();
    let (mut w, mut h) = (width, height);
    while coarse.len() < tuning.max_levels && w.max(h) > 8 {
        let next = match coarse.last() {
            None => Level::restrict(w, h, |i| fine.at(i)),
            Some(last) => Level::restrict(w, h, |i| (last.lo[i], last.hi[i])),
        };
        (w, h) = (next.width, next.height);
        coarse.push(next);
    }
    // Coarsest first, from the middle of the intervals.
    let mut x: Vec<f32> = match coarse.last() {
        Some(c) => c.lo.iter().zip(&c.hi).map(|(a, b)| 0.5 * (a + b)).collect(),
        None => heights
            .data()
            .iter()
            .enumerate()
            .map(|(i, &h)| clamp_into(h, fine.at(i)))
            .collect(),
    };
    for k in (0..coarse.len()).rev() {
        let c = &coarse[k];
        let bounds = Bounds::Held(&c.lo, &c.hi);
        solver(
            &mut x,
            c.width,
            c.height,
            bounds,
            edge,
            tuning,
            tuning.iterations_at(k + 1),
        );
        let (fw, fh, fine_bounds) = match k {
            0 => (width, height, fine),
            _ => {
                let f = &coarse[k - 1];
                (f.width, f.height, Bounds::Held(&f.lo, &f.hi))
            }
        };
        x = match tuning.prolong {
            Prolong::Linear => prolong(&x, c.width, c.height, fw, fh, fine_bounds, edge),
            Prolong::Cubic => prolong_cubic(&x, c.width, c.height, fw, fh, fine_bounds, edge),
        };
    }
    x
}

/// The Savitzky-Golay smoothing weights `c_k`, `k = 0..=m`: the least-squares quadratic through
/// `2 m + 1` samples `k = -m..=m`, evaluated at the centre, is `sum c_k v_k` with
/// `c_k = 3 (3 m^2 + 3 m - 1 - 5 k^2) / ((2 m - 1) (2 m + 1) (2 m + 3))` (Savitzky and Golay,
/// Analytical Chemistry 36(8), 1964; m = 2 gives (-3, 12, 17, 12, -3) / 35). A quadratic (so a
/// plane) passes unchanged.
fn savitzky_golay_weights(m: usize) -> Vec<f32> {
    let mf = m as f64;
    let den = (2.0 * mf - 1.0) * (2.0 * mf + 1.0) * (2.0 * mf + 3.0);
    (0..=m)
        .map(|k| (3.0 * (3.0 * mf * mf + 3.0 * mf - 1.0 - 5.0 * (k * k) as f64) / den) as f32)
        .collect()
}

/// `out <- sum_k c_k (r[i - k] + r[i + k])` along one row (`c_0 r[i]` first, then `k = 1..=m`
/// in order, the same sum at the border through `edge` as inside, where it runs as slices).
#[inline(always)]
fn smooth_row(r: &[f32], c: &[f32], edge: EdgeMode, out: &mut [f32]) {
    let (w, m) = (r.len(), c.len() - 1);
    for (o, &v) in out.iter_mut().zip(r) {
        *o = c[0] * v;
    }
    // The texels whose taps all lie inside the row (none when the row is 2 m texels or less).
    let inner = if w > 2 * m { m..w - m } else { 0..0 };
    if !inner.is_empty() {
        for (k, &ck) in c.iter().enumerate().skip(1) {
            let (left, right) = (
                &r[inner.start - k..inner.end - k],
                &r[inner.start + k..inner.end + k],
            );
            for ((o, &a), &b) in out[inner.clone()].iter_mut().zip(left).zip(right) {
                *o += ck * (a + b);
            }
        }
    }
    for i in (0..inner.start).chain(inner.end..w) {
        out[i] = smooth_texel(r, c, edge, i);
    }
}

/// [`smooth_row`]'s sum at texel `i`, every tap through `edge`: `c_0 r[i]` first, then
/// `k = 1..=m` in order.
#[inline(always)]
fn smooth_texel(r: &[f32], c: &[f32], edge: EdgeMode, i: usize) -> f32 {
    let w = r.len();
    let mut acc = c[0] * r[i];
    for (k, &ck) in c.iter().enumerate().skip(1) {
        let (a, b) = (
            edge.resolve(i as isize - k as isize, w),
            edge.resolve(i as isize + k as isize, w),
        );
        acc += ck * (r[a] + r[b]);
    }
    acc
}

/// [`smooth_row`] of one row by both filters of [`smooth_start`], `c` (half-width `m`) into `out`
/// and `c_wide` (half-width `m + 1`) into `out_wide`, in one pass: each pair sum
/// `r[i - k] + r[i + k]` is formed once for both (the same operation on the same values, so
/// the same bits), and each filter's sum is `smooth_row`'s, `c_0 r[i]` first, then `k = 1..`
/// in order, so the bits of two calls of `smooth_row`. Inside the row, chunks of 16 texels
/// whose sums stay in registers across the taps: two `smooth_row`s add one tap a pass over
/// the whole row, a load and a store of each output a tap, and their stores kept the next
/// loads of the row waiting (a 4096-texel row: 1.6 ns a texel for the two, 0.7 in one pass,
/// measured in isolation; in a streamed 4096^2 run, whose rows come from the other core's
/// cache, 49 -> 43 ms of profile samples).
#[inline(always)]
fn smooth_row_pair(
    r: &[f32],
    (c, c_wide): (&[f32], &[f32]),
    edge: EdgeMode,
    (out, out_wide): (&mut [f32], &mut [f32]),
) {
    const L: usize = 16;
    let (w, m) = (r.len(), c.len() - 1);
    debug_assert_eq!(
        c_wide.len(),
        m + 2,
        "the wide filter reaches a texel farther"
    );
    let reach = m + 1;
    let (out, out_wide) = (&mut out[..w], &mut out_wide[..w]);
    // The texels whose taps all lie inside the row, in whole chunks; the rest through `edge`.
    let inner = if w > 2 * reach {
        reach..w - reach
    } else {
        0..0
    };
    let chunks = inner.start..inner.start + (inner.end - inner.start) / L * L;
    for j in chunks.clone().step_by(L) {
        let win = &r[j - reach..j + L + reach];
        let mid = &win[reach..reach + L];
        let mut acc: [f32; L] = std::array::from_fn(|l| c[0] * mid[l]);
        let mut acc_wide: [f32; L] = std::array::from_fn(|l| c_wide[0] * mid[l]);
        for k in 1..=m {
            let (a, b) = (&win[reach - k..][..L], &win[reach + k..][..L]);
            let (ck, cwk) = (c[k], c_wide[k]);
            for l in 0..L {
                let pair = a[l] + b[l];
                acc[l] += ck * pair;
                acc_wide[l] += cwk * pair;
            }
        }
        let (a, b) = (&win[..L], &win[2 * reach..][..L]);
        for l in 0..L {
            acc_wide[l] += c_wide[reach] * (a[l] + b[l]);
        }
        out[j..j + L].copy_from_slice(&acc);
        out_wide[j..j + L].copy_from_slice(&acc_wide);
    }
    for i in (0..chunks.start).chain(chunks.end..w) {
        out[i] = smooth_texel(r, c, edge, i);
        out_wide[i] = smooth_texel(r, c_wide, edge, i);
    }
}

/// Rows of a band of [`smooth_start`]: its unit of parallel work. Its halo is `2 m` rows
/// (14), read and smoothed along the row by both bands beside it, 5 % more work at 256 (none
/// for a band a thread takes right after the band above it: [`Smoother::band`]).
const SMOOTH_BAND: usize = 256;

/// Smooths the contour start `x` by the separable Savitzky-Golay filter of half-width
/// `m = tuning.smooth` ([`savitzky_golay_weights`]: rows, then columns, through `edge`), or by
/// that of half-width `m + 1` where the two land within `tuning.wide` codes of each other
/// (both pass quadratics, so they differ by the surface's departure from one over 17 texels
/// and by noise: where they agree the wider one only averages more noise, where the surface
/// curves steeply the narrower one stays), and keeps the smoothed value of a texel where it
/// lies within `tuning.reject` codes of the texel's interval, the start elsewhere. Where the
/// codes change by a code or more a texel the contours carry nothing (the start is the codes)
/// and the texels' rounding errors are what the smoothing averages out (over 15 texels);
/// where it lands far outside an interval it has
/// crossed a kink or a step (a brick's bevel), which it would round off, so those texels keep
/// the start and the iterations after it smooth only what the intervals allow.
///
/// In bands of [`SMOOTH_BAND`] rows, in place: a band smooths the rows it reads along the row
/// into a ring of `2 m + 1` rows (`2 m + 3` and a second ring with both widths) as it goes
/// down, and sums the ring's rows for each of its own; the `m` rows either side that other
/// bands own are copied first ([`Window`]'s virtual
/// rows), so every texel sees the start's values, and every sum is the same expression in the
/// same order at every position (so the same bits whatever the bands or threads).
fn smooth_start(
    x: &mut [f32],
    w: usize,
    h: usize,
    bounds: Bounds<'_>,
    edge: EdgeMode,
    tuning: &Tuning,
) {
    if w == 0 || h == 0 {
        return;
    }
    let smoother = Smoother::new(w, edge, tuning);
    let band_rows = SMOOTH_BAND.min(h);
    let windows: Vec<Window> = (0..h.div_ceil(band_rows))
        .map(|b| smoother.window(b * band_rows, ((b + 1) * band_rows).min(h), h))
        .collect();
    let xs: &[f32] = x;
    let halos: Vec<Vec<f32>> = windows
        .par_iter()
        .map(|win| win.gather(w, |r| &xs[r * w..(r + 1) * w]))
        .collect();
    x.par_chunks_mut(band_rows * w)
        .zip(halos.par_iter().zip(&windows))
        .for_each_init(
            || smoother.scratch(),
            |sc, (xb, (halo, win))| {
                let halo_row = |v: isize| &halo[win.halo_index(v) * w..][..w];
                smoother.band(sc, win, None, xb, &halo_row, |y| (bounds, win.row(y) * w));
            },
        );
}

/// What every band of [`smooth_start`] shares: the filters' weights and thresholds.
struct Smoother {
    w: usize,
    edge: EdgeMode,
    isa: Isa,
    c: Vec<f32>,
    c_wide: Vec<f32>,
    wide: bool,
    threshold: f32,
    reach: f32,
    /// The rows the filters reach either side.
    m_all: usize,
}

impl Smoother {
    /// The rows the smoothing of `tuning` reaches either side: `m`, or `m + 1` with the wide
    /// filter.
    fn reach_of(tuning: &Tuning) -> usize {
        tuning.smooth + usize::from(tuning.wide > 0.0)
    }

    fn new(w: usize, edge: EdgeMode, tuning: &Tuning) -> Smoother {
        let m = tuning.smooth;
        let wide = tuning.wide > 0.0;
        Smoother {
            w,
            edge,
            isa: Isa::detect(),
            c: savitzky_golay_weights(m),
            c_wide: savitzky_golay_weights(m + 1),
            wide,
            threshold: if wide { tuning.wide / LEVELS } else { -1.0 },
            reach: tuning.reject / LEVELS,
            m_all: Self::reach_of(tuning),
        }
    }

    /// The window of the band of rows `r0..r1` of an `h`-row map: its rows and the `m_all`
    /// rows either side it reads (virtual rows under `wrap`).
    fn window(&self, r0: usize, r1: usize, h: usize) -> Window {
        let mut win = Window::new(r0, r1, h, 0, self.edge);
        (win.a, win.b) = win.reaching(self.m_all);
        win
    }

    fn scratch(&self) -> SmoothScratch {
        let (n, w) = (2 * self.m_all + 1, self.w);
        // The two rings in one buffer, at 2 and 3 KiB into a page: away from the rows they
        // are smoothed from (the start's blocks, whose buffers begin near a page's start), so
        // that the rows written are not 4 KiB-aliased with the rows read ahead ([`Rings`]).
        let ring = n * w;
        let mut rings = vec![0.0; 2 * ring + 2 * PAGE_F32];
        let narrow = at_page_offset(&rings, 0, 2048);
        let wide = at_page_offset(&rings, narrow + ring, 3072);
        rings.truncate(wide + if self.wide { ring } else { 0 });
        SmoothScratch {
            origin: 0,
            next: 0,
            stopped: None,
            rings,
            narrow,
            wide,
            sum: vec![0.0; w],
            sum_wide: vec![0.0; w],
            lo: vec![0.0; w],
            hi: vec![0.0; w],
            taps: Vec::with_capacity(n),
        }
    }

    /// Smooths the band's rows (rows `win.r0..win.r1` of the start) into `xb`: from `src`, or
    /// in place from `xb` when it is `None`; `halo(v)` is the start's row `v` of the window's
    /// other rows (`win.a..win.r0` and `win.r1..win.b`, virtual rows), and `bounds_of(y)` the
    /// bounds of row `y` and the index of its first texel in them.
    #[allow(clippy::too_many_arguments)]
    fn band<'b, 'h>(
        &self,
        sc: &mut SmoothScratch,
        win: &Window,
        src: Option<&[f32]>,
        xb: &mut [f32],
        halo: &dyn Fn(isize) -> &'h [f32],
        bounds_of: impl Fn(isize) -> (Bounds<'b>, usize),
    ) {
        let (w, isa, edge, m_all, wide) = (self.w, self.isa, self.edge, self.m_all, self.wide);
        let (c, c_wide) = (&self.c, &self.c_wide);
        let n = 2 * m_all + 1;
        // The ring of the band just above, which stopped at this band's first row, already
        // holds the rows this one reads above its own and below them up to its own `next`
        // (the same rows smoothed along the row by the same expression: the same bits): go on
        // from there rather than smooth those `2 m` rows along the row again.
        if sc.stopped.take() != Some(win.r0) {
            (sc.origin, sc.next) = (win.a, win.a);
        }
        let origin = sc.origin;
        let slot = |v: isize| (v - origin) as usize % n * w;
        let mut next = sc.next;
        for y in win.r0..win.r1 {
            // The rows up to y + m (or the window's last) smoothed along the row: each
            // virtual row once, in order, so the ring holds y - m ..= y + m.
            while next <= (y + m_all as isize).min(win.b - 1) {
                let own: &[f32] = src.unwrap_or(xb);
                let src = if (win.r0..win.r1).contains(&next) {
                    &own[(next - win.r0) as usize * w..][..w]
                } else {
                    halo(next)
                };
                let o = slot(next);
                let (ring, ring_wide) = sc.rings_mut();
                if wide {
                    let rows = (&mut ring[o..o + w], &mut ring_wide[o..o + w]);
                    smooth_row_pair_isa(isa, src, (c, c_wide), edge, rows);
                } else {
                    smooth_row_isa(isa, src, c, edge, &mut ring[o..o + w]);
                }
                next += 1;
            }
            // Its taps: the row itself, then y - k and y + k for k = 1..=m.
            sc.taps.clear();
            sc.taps.push(slot(y));
            for k in 1..=m_all as isize {
                sc.taps.push(slot(win.neighbour(y, -k)));
                sc.taps.push(slot(win.neighbour(y, k)));
            }
            let i = (y - win.r0) as usize * w;
            let start = src.map(|s| &s[i..i + w]);
            let out = &mut xb[i..i + w];
            let (narrow, wide_at) = (sc.narrow, sc.wide);
            let SmoothScratch {
                rings,
                sum,
                sum_wide,
                lo,
                hi,
                taps,
                ..
            } = sc;
            let (ring, ring_wide) = (&rings[narrow..], &rings[wide_at..]);
            if wide {
                column_sum_isa(isa, ring_wide, taps, c_wide, sum_wide);
            }
            smooth_column_isa(
                isa,
                ring,
                taps,
                c,
                (self.reach, sum_wide, self.threshold),
                bounds_of(y),
                (sum, lo, hi),
                start,
                out,
            );
        }
        (sc.next, sc.stopped) = (next, Some(win.r1));
    }
}

/// A thread's rows for [`smooth_start`]: the two rings of rows smoothed along the row, the column
/// sums of one row, its bounds, and the ring offsets of its taps.
struct SmoothScratch {
    /// The virtual row of the ring's slot 0 (modulo its rows), the next row to smooth along
    /// the row into it, and the row after the last band smoothed with it (whose successor
    /// goes on with the ring: [`Smoother::band`]).
    origin: isize,
    next: isize,
    stopped: Option<isize>,
    /// The ring of rows smoothed along the row by the narrow filter, from `rings[narrow]`,
    /// and the one by the wide filter, from `rings[wide]` (none without it).
    rings: Vec<f32>,
    narrow: usize,
    wide: usize,
    sum: Vec<f32>,
    sum_wide: Vec<f32>,
    lo: Vec<f32>,
    hi: Vec<f32>,
    taps: Vec<usize>,
}

impl SmoothScratch {
    /// The two rings, to write.
    fn rings_mut(&mut self) -> (&mut [f32], &mut [f32]) {
        let (narrow, wide) = self.rings.split_at_mut(self.wide);
        (&mut narrow[self.narrow..], wide)
    }
}

/// f32s in a 4 KiB page.
const PAGE_F32: usize = 1024;

/// The first index from `at` of `buffer` whose address lies `offset` bytes into a 4 KiB page
/// (a multiple of 4; at most a page of f32s on).
fn at_page_offset(buffer: &[f32], at: usize, offset: usize) -> usize {
    const PAGE: usize = 4 * PAGE_F32;
    debug_assert!(
        offset < PAGE && offset.is_multiple_of(4),
        "an offset of an f32"
    );
    let address = buffer.as_ptr() as usize + 4 * at;
    at + (offset + PAGE - address % PAGE) % PAGE / 4
}

/// `s <- c_0 r_0 + sum_k c_k (r_(2k - 1) + r_(2k))` over the ring's rows at the offsets `taps`.
#[inline(always)]
fn column_sum(ring: &[f32], taps: &[usize], c: &[f32], s: &mut [f32]) {
    let w = s.len();
    let row = |i: usize| &ring[taps[i]..taps[i] + w];
    for (o, &v) in s.iter_mut().zip(row(0)) {
        *o = c[0] * v;
    }
    for (k, &ck) in c.iter().enumerate().skip(1) {
        let (a, b) = (row(2 * k - 1), row(2 * k));
        for ((o, &u), &d) in s.iter_mut().zip(a).zip(b) {
            *o += ck * (u + d);
        }
    }
}

/// Row `y` of [`smooth_start`]'s column pass: into `s` the column sums
/// `c_0 r_y + sum_k c_k (r_(y - k) + r_(y + k))` of the rows smoothed along the row (`ring`, the
/// rows at the offsets `taps`: `y`, then `y - k` and `y + k` for `k = 1..=m`), then into `out`
/// the texels it keeps, clamped into `lo..=hi`; where it keeps none, the start's: `start`'s row,
/// or `out`'s own when it is `None` (in place). A function always inlined, so that [`with_isa`]
/// compiles it for the processor's vectors.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn smooth_column(
    ring: &[f32],
    taps: &[usize],
    c: &[f32],
    (reach, alt, threshold): (f32, &[f32], f32),
    (bounds, base): (Bounds<'_>, usize),
    (s, lo, hi): (&mut [f32], &mut [f32], &mut [f32]),
    start: Option<&[f32]>,
    out: &mut [f32],
) {
    bounds.fill_row(base, lo, hi);
    let (lo, hi): (&[f32], &[f32]) = (lo, hi);
    column_sum(ring, taps, c, s);
    let keep = |a: f32, v: f32, l: f32, u: f32, start: f32| {
        let v = if (a - v).abs() <= threshold { a } else { v };
        // `&` and the clamp written out as `f32::clamp` is (two compares, the same bits,
        // without its check that the bounds are ordered): no branch, so vector code.
        let mut keep = if (v >= l - reach) & (v <= u + reach) {
            v
        } else {
            start
        };
        if keep < l {
            keep = l;
        }
        if keep > u {
            keep = u;
        }
        keep
    };
    let sums = alt.iter().zip(s.iter().zip(lo).zip(hi));
    match start {
        Some(start) => {
            for ((o, &x), (&a, ((&v, &l), &u))) in out.iter_mut().zip(start).zip(sums) {
                *o = keep(a, v, l, u, x);
            }
        }
        None => {
            for (o, (&a, ((&v, &l), &u))) in out.iter_mut().zip(sums) {
                *o = keep(a, v, l, u, *o);
            }
        }
    }
}

/// No crossing seen, in [`contour_start`]'s distances (half-texels, `u16`): also any distance of
/// 32767 texels or more.
const FAR: u16 = u16::MAX;

/// How far, in texels, the contour start looks for a crossing ([`Tuning::reach`]): a crossing
/// more than `2 REACH` half-texels from a texel along its row or column counts as none
/// (`finish_row`). The crossing between the texels `k` and `k - 1` steps from a texel along a
/// line is `2 k - 1` half-texels from it, so it counts for `k <= REACH`, and the start at
/// `(x, y)` depends only on the codes of row `y` from `x - REACH` to `x + REACH` and of column
/// `x` from `y - REACH` to `y + REACH`: a streamed stage (rows top to bottom) can build a row of
/// it from a window of `2 REACH + 1` rows of codes. Without a reach the start depended on
/// whole rows and columns. Measured (`make bench-dequantize` with `BUMPBAKE_DEQ_REACH` and
/// `BUMPBAKE_DEQ_GENTLE`; `docs/numerics.md`, "Dequantisation", "The contour start's reach"):
/// the bench's 1024 x 1024 fields keep their bits at 512 and 1024 (256 changes the Gaussian's
/// flat tail, 128 the bricks' mean by 0.001 degrees); only terraces wider than the reach change,
/// on gentle 4096 x 4096 fields their plateaus wider than 2 x 512 texels, where the step of half
/// a code at which the far crossing leaves the reach costs up to 1.6 to 2.2 degrees at strength
/// 100 (against 0.3 and 1.7 without a reach), nothing visible at 30.
pub const REACH: usize = 512;

/// [`REACH`]'s distance in half-texels, the largest a crossing may lie at: `2 reach`, or
/// `FAR - 1` (every distance the sweeps measure) for a reach beyond them.
fn reach_limit(reach: usize) -> u16 {
    reach.saturating_mul(2).min(usize::from(FAR - 1)) as u16
}

/// One step of a sweep along a line of codes, from `prev` to its neighbour `cur`: `lo` and
/// `up` are the distances (in half-texels) to the last crossing seen if it went to a lower (or
/// higher) code than the current run's, [`FAR`] otherwise. A change of code puts the crossing
/// half-way (1 half-texel); an unchanged code adds a texel (saturating at `FAR`). Branch-free
/// integer code, so the column sweeps run as vector code.
#[inline(always)]
fn sweep_step<T: PartialOrd>(prev: T, cur: T, (lo, up): (u16, u16)) -> (u16, u16) {
    let (below, above) = (prev < cur, prev > cur);
    let lo = if below {
        1
    } else if above {
        FAR
    } else {
        lo.saturating_add(2)
    };
    let up = if above {
        1
    } else if below {
        FAR
    } else {
        up.saturating_add(2)
    };
    (lo, up)
}

/// The width, in half-texels, of the dome [`between`] puts on a plateau that has crossings of
/// one kind only: `t = lo / (lo + DOME)`, so the plateau rises half-way through its interval
/// 2.5 texels in from its rim. Measured (`make bench-dequantize`): 4 half-texels leave the
/// Gaussian's top and tail too steep near the rim (max 1.54 degrees), 8 tilt the flat tops
/// of the bricks (away from the edges 0.42 against sobel's 0.36); 5 passes both.
const DOME: f32 = 5.0;

/// The height between the contour lines at a texel of code `q`, `lo` half-texels from the
/// nearest crossing to a lower code and `up` from the nearest to a higher one:
/// `(q - 1/2 + t) / 255` with `t = lo / (lo + up)`, linear between the crossings. With one kind
/// of crossing only (a local maximum or minimum along both axes), `t = lo / (lo + DOME)` (or
/// `1 - up / (up + DOME)`, [`DOME`]): a dome that rises from the rim; with none, the middle of
/// the interval. The distances are those within the reach ([`REACH`], [`finish_row`]): a
/// plateau wider than the reach reads as a dome near its rims and as one with no crossing
/// (the middle) farther in.
#[inline(always)]
fn between(q: f32, lo: u16, up: u16) -> f32 {
    let (l, u) = (f32::from(lo), f32::from(up));
    let (has_lo, has_up) = (lo < FAR, up < FAR);
    // The one quotient the case needs, its operands picked first (selects, no branch, so the
    // column sweep that runs this per texel is vector code with one division, not three):
    // both kinds `l / (l + u)`, rising `l / (l + DOME)`, falling `1 - u / (u + DOME)`, none
    // `1 / 2`, each the same IEEE operations on the same operands as written out.
    let num = if has_lo {
        l
    } else if has_up {
        u
    } else {
        1.0
    };
    let den = if has_lo {
        l + if has_up { u } else { DOME }
    } else if has_up {
        u + DOME
    } else {
        2.0
    };
    let quotient = num / den;
    let t = if !has_lo && has_up {
        1.0 - quotient
    } else {
        quotient
    };
    (q - 0.5 + t) / LEVELS
}

/// A raw pointer to the plane the column strips of [`contour_start`] share: each strip
/// writes its own columns.
#[derive(Clone, Copy)]
struct Plane(*mut u32);
// SAFETY: the strips of `contour_start` touch disjoint columns, so no element is accessed by
// two threads.
unsafe impl Send for Plane {}
unsafe impl Sync for Plane {}

impl Plane {
    /// The pointer (a method, so that closures capture the whole `Plane`, which is `Sync`).
    fn ptr(self) -> *mut u32 {
        self.0
    }
}

/// Columns a strip of [`contour_start`]'s column sweeps takes (1 KiB of a row).
const STRIP: usize = 256;

/// `lo` and `up` in one word, and back.
#[inline(always)]
fn pack(lo: u16, up: u16) -> u32 {
    u32::from(lo) | (u32::from(up) << 16)
}

#[inline(always)]
fn unpack(v: u32) -> (u16, u16) {
    (v as u16, (v >> 16) as u16)
}

/// The start between the contour lines of the codes `q` (`w` x `h`, row-major): the true surface
/// crosses the level `(q + 1/2) / 255` between a texel of code `q` and a neighbour of a higher
/// code, taken half-way; every texel gets [`between`] of its distances to the nearest crossing
/// to a lower and to a higher code along its row and its column (sweeps both ways along each,
/// [`sweep_step`]; the nearer of the two lines). Along any line through a plane the crossings
/// are equally spaced, so the start is exact on a plane up to the half-way placement, and
/// linear interpolation between contour lines elsewhere; wide terraces, where any stencil sees
/// steps and flats, become ramps. The map's border ends every line (no crossing beyond it).
/// Crossings count within [`REACH`] texels. Every texel is a function of the codes of its row
/// and column within the reach only, so the result does not depend on the thread count. The distances live in one word a texel, which then holds the
/// start's bits.
#[cfg(test)]
fn contour_start<T: Code>(q: &[T], w: usize, h: usize) -> Vec<f32> {
    contour_start_in(q, w, h, fresh_plane(w * h), REACH)
}

/// An empty vector with room for `n` words, asked for huge pages ([`huge_pages`]).
fn fresh_plane(n: usize) -> Vec<u32> {
    let mut plane = Vec::with_capacity(n);
    huge_pages(&mut plane);
    plane
}

/// [`contour_start`] built in `d`, an empty vector with room for `w h` words, crossings seen
/// up to `reach` texels away ([`REACH`], [`reach_limit`]).
fn contour_start_in<T: Code>(
    q: &[T],
    w: usize,
    h: usize,
    mut d: Vec<u32>,
    reach: usize,
) -> Vec<f32> {
    let columns = T::COLUMNS;
    let isa = Isa::detect();
    if w == 0 || h == 0 {
        return Vec::new();
    }
    assert!(d.is_empty() && d.capacity() >= w * h, "room for the plane");
    // Rows: a sweep right writes every texel, a sweep left lowers them; LANES rows at a time.
    let rows = T::ROWS;
    d.spare_capacity_mut()[..w * h]
        .par_chunks_mut(LANES * w)
        .zip(q.par_chunks(LANES * w))
        .for_each_init(RowScratch::default, |scratch, (d, q)| {
            rows(isa, d, q, w, scratch)
        });
    // SAFETY: every one of the w * h words was written above.
    unsafe { d.set_len(w * h) };
    // Columns, in strips: sweeps down, then up; the last writes the start's bits.
    let plane = Plane(d.as_mut_ptr());
    let limit = reach_limit(reach);
    (0..w.div_ceil(STRIP)).into_par_iter().for_each(|s| {
        let (x0, x1) = (s * STRIP, ((s + 1) * STRIP).min(w));
        // The strips' columns x0..x1 are disjoint, within the plane's w * h words, which live
        // until the loop ends.
        columns(isa, plane, q, (w, h), x0..x1, limit)
    });
    d.into_iter().map(f32::from_bits).collect()
}

/// Rows [`contour_start`]'s row sweeps take side by side, one a vector lane.
const LANES: usize = 16;

/// A thread's scratch for [`contour_rows`]: the codes of `LANES` rows transposed (an entry a
/// column) and the states of the sweep right.
struct RowScratch<T> {
    codes: Vec<[T; LANES]>,
    right: Vec<Lanes>,
}

/// The sweep's two distances of [`LANES`] rows at one column, each kind in lanes of its own (a
/// step works on the 16-bit distances as they are; packed into a word each, a step unpacked
/// and packed them again).
#[derive(Clone, Copy)]
struct Lanes {
    lo: [u16; LANES],
    up: [u16; LANES],
}

impl Lanes {
    const NONE: Lanes = Lanes {
        lo: [FAR; LANES],
        up: [FAR; LANES],
    };
}

impl<T> Default for RowScratch<T> {
    fn default() -> Self {
        RowScratch {
            codes: Vec::new(),
            right: Vec::new(),
        }
    }
}

/// The row sweeps of [`contour_start`] over `LANES` rows (`d` and `q` both `LANES w` long;
/// fewer rows go to [`contour_rows_scalar`]): the rows' codes transposed into `scratch`, so that
/// the sweeps run along the rows with one row a lane (vector code: the steps of one row are a
/// chain, those of different rows independent), then the distances transposed back. The same
/// integer steps as [`contour_rows_scalar`], so the same words.
#[inline(always)]
fn contour_rows<T: Copy + PartialOrd>(
    d: &mut [std::mem::MaybeUninit<u32>],
    q: &[T],
    w: usize,
    scratch: &mut RowScratch<T>,
) {
    if d.len() != LANES * w || w == 0 {
        return contour_rows_scalar(d, q, w);
    }
    let t = &mut scratch.codes;
    t.clear();
    t.resize(w, [q[0]; LANES]);
    for r in 0..LANES {
        for (tx, &c) in t.iter_mut().zip(&q[r * w..(r + 1) * w]) {
            tx[r] = c;
        }
    }
    let s = &mut scratch.right;
    s.clear();
    s.resize(w, Lanes::NONE);
    let mut state = Lanes::NONE;
    for (sx, pair) in s[1..].iter_mut().zip(t.windows(2)) {
        let (p, c) = (&pair[0], &pair[1]);
        for r in 0..LANES {
            (state.lo[r], state.up[r]) = sweep_step(p[r], c[r], (state.lo[r], state.up[r]));
        }
        *sx = state;
    }
    state = Lanes::NONE;
    for x in (0..w - 1).rev() {
        // Whole entries in locals, so that the lanes' loop is vector code.
        let (c, p, mut out) = (t[x], t[x + 1], s[x]);
        for r in 0..LANES {
            (state.lo[r], state.up[r]) = sweep_step(p[r], c[r], (state.lo[r], state.up[r]));
            out.lo[r] = out.lo[r].min(state.lo[r]);
            out.up[r] = out.up[r].min(state.up[r]);
        }
        s[x] = out;
    }
    for r in 0..LANES {
        for (o, sx) in d[r * w..(r + 1) * w].iter_mut().zip(s.iter()) {
            o.write(pack(sx.lo[r], sx.up[r]));
        }
    }
}

/// The row sweeps of [`contour_start`] over any number of rows (`d` and `q` both `k w` long),
/// 4 at a time side by side, so that their independent chains of steps overlap: the rows that
/// do not fill a chunk of [`LANES`] (and the reference [`contour_rows`] is tested against).
#[inline(always)]
fn contour_rows_scalar<T: Copy + PartialOrd>(
    d: &mut [std::mem::MaybeUninit<u32>],
    q: &[T],
    w: usize,
) {
    const ROWS: usize = 4;
    if w == 0 {
        return;
    }
    for (d, q) in d.chunks_mut(ROWS * w).zip(q.chunks(ROWS * w)) {
        let k = d.len() / w;
        let mut state = [(FAR, FAR); ROWS];
        for r in 0..k {
            d[r * w].write(pack(FAR, FAR));
        }
        for i in 1..w {
            for (r, st) in state.iter_mut().enumerate().take(k) {
                let j = r * w + i;
                *st = sweep_step(q[j - 1], q[j], *st);
                d[j].write(pack(st.0, st.1));
            }
        }
        state = [(FAR, FAR); ROWS];
        for i in (0..w - 1).rev() {
            for (r, st) in state.iter_mut().enumerate().take(k) {
                let j = r * w + i;
                *st = sweep_step(q[j + 1], q[j], *st);
                // SAFETY: written by the sweep right.
                let (l, u) = unpack(unsafe { d[j].assume_init() });
                d[j].write(pack(l.min(st.0), u.min(st.1)));
            }
        }
    }
}

/// The column sweeps of [`contour_start`] over the columns `cols` of the `w` x `h` plane: down,
/// then up, the last writing the start's bits (distances over `limit` half-texels dropped:
/// [`finish_row`]).
///
/// # Safety
///
/// `plane` points to `w * h` initialised words that live for the call, and no other thread
/// touches their columns `cols` meanwhile.
#[inline(always)]
unsafe fn contour_columns<T>(
    plane: Plane,
    q: &[T],
    (w, h): (usize, usize),
    cols: std::ops::Range<usize>,
    limit: u16,
) where
    T: Code,
{
    let (x0, x1) = (cols.start, cols.end);
    let n = x1 - x0;
    let isa = Isa::detect();
    // SAFETY: columns x0..x1 of row y < h, which only this call touches (the caller's
    // promise); one row's slice is held at a time.
    let row = |y: usize| unsafe { std::slice::from_raw_parts_mut(plane.ptr().add(y * w + x0), n) };
    let codes = |y: usize| &q[y * w + x0..y * w + x1];
    // Zipped slices (no index checks), the state packed like the plane.
    let mut state = vec![pack(FAR, FAR); n];
    for y in 1..h {
        down_row(&mut state, codes(y - 1), codes(y), row(y));
    }
    state.fill(pack(FAR, FAR));
    for y in (0..h).rev() {
        let cur = codes(y);
        if y + 1 < h {
            up_row(&mut state, codes(y + 1), cur);
        }
        T::FINISH(isa, &state, row(y), cur, limit);
    }
}

/// One row of a sweep down the columns: `state` (the sweep's distances at the row above, one
/// packed word a column) steps from the codes `prev` to `cur` ([`sweep_step`]), and the row's
/// words `d` (its row sweeps' distances) are lowered to it. Always inlined, so that it is
/// compiled for the loop that calls it (vector code).
#[inline(always)]
fn down_row<T: Copy + PartialOrd>(state: &mut [u32], prev: &[T], cur: &[T], d: &mut [u32]) {
    for (st, (r, (&p, &c))) in state.iter_mut().zip(d.iter_mut().zip(prev.iter().zip(cur))) {
        let (sl, su) = sweep_step(p, c, unpack(*st));
        *st = pack(sl, su);
        let (l, u) = unpack(*r);
        *r = pack(l.min(sl), u.min(su));
    }
}

/// One row of a sweep up the columns: `state` (at the row below) steps from the codes `next`
/// to `cur`.
#[inline(always)]
fn up_row<T: Copy + PartialOrd>(state: &mut [u32], next: &[T], cur: &[T]) {
    for (st, (&p, &c)) in state.iter_mut().zip(next.iter().zip(cur)) {
        let (sl, su) = sweep_step(p, c, unpack(*st));
        *st = pack(sl, su);
    }
}

/// One row of the search for the state a sweep up the columns brings to a row `r` from `k + 1`
/// rows below it ([`ContourStage`](stream::ContourStage)'s blocks): where a column's `state` is
/// still `pack(FAR, FAR)` (no change of code seen between row `r` and the row `cur` is `k` rows
/// below it) and `next` (the row below `cur`) changes code, its state becomes the one the sweep
/// would carry to `r`: the crossing `1` half-texel below `cur` ([`sweep_step`]) plus a texel for
/// each of the `k` unchanged steps up to `r`, `1 + 2 k` half-texels (at most [`FAR`]), as a
/// lower or a higher crossing. The nearest change below a row decides the sweep's state there
/// (each change resets both distances), so once found a column's state is final. Says whether
/// a column is still without one.
#[inline(always)]
fn first_change_row<T: Copy + PartialOrd>(
    state: &mut [u32],
    next: &[T],
    cur: &[T],
    k: usize,
) -> bool {
    let none = pack(FAR, FAR);
    // Saturating at FAR as the sweep's steps do.
    let d = k.saturating_mul(2).saturating_add(1).min(usize::from(FAR)) as u16;
    let (lower, higher) = (pack(d, FAR), pack(FAR, d));
    let mut open = false;
    for (st, (&n, &c)) in state.iter_mut().zip(next.iter().zip(cur)) {
        let fresh = *st == none;
        let v = if n < c {
            lower
        } else if n > c {
            higher
        } else {
            none
        };
        *st = if fresh { v } else { *st };
        // Folded with `|`, not a search that stops: the loop stays vector code.
        open |= *st == none;
    }
    open
}

/// The start's bits of one row of a strip of [`contour_columns`] from the sweep up's `state`
/// and the words `r` (the rows' and the sweep down's distances): [`between`] of the nearest
/// crossings of each kind, a distance over `limit` half-texels taken as none ([`FAR`]; the
/// reach, [`REACH`]). Dropping the far ones after the minimum over the four directions is
/// dropping them in each direction before it (the drop keeps the order of the distances it
/// leaves and puts the others above them all), so the start at a texel depends on the codes
/// within the reach along its row and column only ([`REACH`]). A function of its own
/// ([`with_isa`]), so that its slices are known apart and the loop is vector code (inlined
/// into the sweeps, it ran as scalar code behind a check of their overlap).
#[inline(always)]
fn finish_row<T: Copy + Into<f32>>(state: &[u32], r: &mut [u32], cur: &[T], limit: u16) {
    // A select, not a branch: the loop stays vector code (a compare and a blend a lane).
    let reached = |d: u16| if d > limit { FAR } else { d };
    for (st, (r, &c)) in state.iter().zip(r.iter_mut().zip(cur)) {
        let ((sl, su), (l, u)) = (unpack(*st), unpack(*r));
        *r = between(c.into(), reached(l.min(sl)), reached(u.min(su))).to_bits();
    }
}

/// The codes [`contour_start`] reads: bytes, or f32 codes of heights outside 0..=1.
trait Code: Copy + PartialOrd + Into<f32> + Sync {
    /// The column sweeps compiled for the processor ([`with_isa`]).
    const COLUMNS: Columns<Self>;
    /// The row sweeps of `LANES` rows compiled for the processor.
    const ROWS: Rows<Self>;
    /// [`finish_row`] compiled for the processor.
    const FINISH: fn(Isa, &[u32], &mut [u32], &[Self], u16);
}

/// The row sweeps of a chunk of rows: `(isa, plane rows, codes, w, scratch)`.
type Rows<T> = fn(Isa, &mut [std::mem::MaybeUninit<u32>], &[T], usize, &mut RowScratch<T>);

/// The column sweeps of one strip: `(isa, plane, codes, (w, h), columns, limit)`.
type Columns<T> = fn(Isa, Plane, &[T], (usize, usize), std::ops::Range<usize>, u16);

impl Code for u8 {
    const COLUMNS: Columns<u8> = columns_u8;
    const ROWS: Rows<u8> = rows_u8;
    const FINISH: fn(Isa, &[u32], &mut [u32], &[u8], u16) = finish_u8;
}

impl Code for f32 {
    const COLUMNS: Columns<f32> = columns_f32;
    const ROWS: Rows<f32> = rows_f32;
    const FINISH: fn(Isa, &[u32], &mut [u32], &[f32], u16) = finish_f32;
}

/// The 8-bit codes `round(255 h)` of `heights`, or `None` when one falls outside 0..=255: a
/// check, then the codes (each pass vector code, not a list of per-thread pieces joined).
fn codes_of(heights: &[f32]) -> Option<Vec<u8>> {
    let isa = Isa::detect();
    let mut out = vec![0u8; heights.len()];
    huge_pages(&mut out);
    // One pass: the codes written and checked together (a chunk out of range stops it).
    let fits = out
        .par_chunks_mut(4096)
        .zip(heights.par_chunks(4096))
        .all(|(o, c)| fill_codes_isa(isa, o, c));
    fits.then_some(out)
}

/// Asks the kernel to back `v`'s buffer with huge pages before its first touch (Linux:
/// `madvise(MADV_HUGEPAGE)` over the 2 MiB pages inside it), when it is large: a 64 MiB plane
/// otherwise takes 16384 page faults of 4 KiB, measured at a fifth of the dequantiser's time
/// at 4096 x 4096. Advice only: the kernel may ignore it, and nothing else changes.
fn huge_pages<T>(v: &mut Vec<T>) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let bytes = v.capacity() * std::mem::size_of::<T>();
        let start = v.as_mut_ptr() as usize;
        let (first, end) = (start.next_multiple_of(HUGE), (start + bytes) / HUGE * HUGE);
        if bytes >= 4 * HUGE && end > first {
            // SAFETY: the range lies inside `v`'s allocation; the advice changes how pages
            // are backed, not their contents.
            unsafe {
                libc::madvise(first as *mut libc::c_void, end - first, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = v;
}

#[inline]
fn clamp_into(v: f32, (lo, hi): (f32, f32)) -> f32 {
    v.clamp(lo, hi)
}

/// The bounds of a level's texels: from level 0's codes (when they are 0 to 255) or heights, or
/// held by a coarser level.
#[derive(Clone, Copy)]
enum Bounds<'a> {
    Codes(&'a [u8]),
    Heights(&'a [f32]),
    Held(&'a [f32], &'a [f32]),
}

/// [`interval`] of the code `q`: the same expression on the same f32 `q`, so the same bits.
#[inline(always)]
fn code_interval(q: u8) -> (f32, f32) {
    let q = f32::from(q);
    ((q - 0.5) / LEVELS, (q + 0.5) / LEVELS)
}

impl Bounds<'_> {
    #[inline]
    fn at(&self, i: usize) -> (f32, f32) {
        match self {
            Bounds::Codes(c) => code_interval(c[i]),
            Bounds::Heights(h) => interval(h[i]),
            Bounds::Held(lo, hi) => (lo[i], hi[i]),
        }
    }

    /// The bounds of the row of texels starting at `base`, into `lo` and `hi` (the values of
    /// [`Bounds::at`]). Always inlined, so that it is compiled for the loop that calls it.
    #[inline(always)]
    fn fill_row(&self, base: usize, lo: &mut [f32], hi: &mut [f32]) {
        let w = lo.len();
        let out = lo.iter_mut().zip(hi.iter_mut());
        match self {
            Bounds::Codes(c) => {
                for ((a, b), &q) in out.zip(&c[base..base + w]) {
                    (*a, *b) = code_interval(q);
                }
            }
            Bounds::Heights(hs) => {
                for ((a, b), &v) in out.zip(&hs[base..base + w]) {
                    (*a, *b) = interval(v);
                }
            }
            Bounds::Held(l, h) => {
                lo.copy_from_slice(&l[base..base + w]);
                hi.copy_from_slice(&h[base..base + w]);
            }
        }
    }

    /// `x[i] <- clamp(y[i] - tau g[i])` and `y_next[i] <- x[i] + beta (x[i] - x_old[i])` over
    /// one row starting at texel `base`: straight-line loops, one per kind of bounds.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn update_row(
        &self,
        base: usize,
        here: &[f32],
        g: &[f32],
        tau: f32,
        beta: f32,
        x_row: &mut [f32],
        y_row: &mut [f32],
    ) {
        let w = x_row.len();
        let step = |x: &mut f32, y: &mut f32, h: f32, g: f32, (lo, hi): (f32, f32)| {
            let new = (h - tau * g).clamp(lo, hi);
            *y = new + beta * (new - *x);
            *x = new;
        };
        let lanes = x_row
            .iter_mut()
            .zip(y_row.iter_mut())
            .zip(here.iter().zip(g));
        match self {
            Bounds::Codes(c) => {
                for (((x, y), (&h, &g)), &q) in lanes.zip(&c[base..base + w]) {
                    step(x, y, h, g, code_interval(q));
                }
            }
            Bounds::Heights(hs) => {
                for (((x, y), (&h, &g)), &v) in lanes.zip(&hs[base..base + w]) {
                    step(x, y, h, g, interval(v));
                }
            }
            Bounds::Held(lo, hi) => {
                let bounds = lo[base..base + w].iter().zip(&hi[base..base + w]);
                for (((x, y), (&h, &g)), (&a, &b)) in lanes.zip(bounds) {
                    step(x, y, h, g, (a, b));
                }
            }
        }
    }
}

/// A coarser level of the pyramid: its size and the bounds of its texels.
struct Level {
    width: usize,
    height: usize,
    lo: Vec<f32>,
    hi: Vec<f32>,
}

impl Level {
    /// The level below a `w` x `h` one whose bounds are `at(i)`: 2 x 2 means (a mean of values
    /// inside their intervals lies inside the mean interval), odd sizes rounding up (the last
    /// texel counted twice).
    fn restrict(w: usize, h: usize, at: impl Fn(usize) -> (f32, f32) + Sync) -> Level {
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let mut bounds = vec![(0.0f32, 0.0f32); cw * ch];
        bounds.par_chunks_mut(cw).enumerate().for_each(|(j, row)| {
            let (y0, y1) = (2 * j, (2 * j + 1).min(h - 1));
            for (i, o) in row.iter_mut().enumerate() {
                let (x0, x1) = (2 * i, (2 * i + 1).min(w - 1));
                let (a, b, c, d) = (
                    at(y0 * w + x0),
                    at(y0 * w + x1),
                    at(y1 * w + x0),
                    at(y1 * w + x1),
                );
                *o = (
                    0.25 * ((a.0 + b.0) + (c.0 + d.0)),
                    0.25 * ((a.1 + b.1) + (c.1 + d.1)),
                );
            }
        });
        let (lo, hi) = bounds.into_iter().unzip();
        Level {
            width: cw,
            height: ch,
            lo,
            hi,
        }
    }
}

/// Bilinear interpolation of the `cw` x `ch` field `x` at the texel centres of the `fw` x `fh`
/// level above (fine texel i sits at coarse coordinate i / 2 - 1 / 4), clamped to its bounds.
fn prolong(
    x: &[f32],
    cw: usize,
    ch: usize,
    fw: usize,
    fh: usize,
    bounds: Bounds<'_>,
    edge: EdgeMode,
) -> Vec<f32> {
    // (nearer coarse texel, the other one); weights 3/4 and 1/4.
    let taps = |i: usize, n: usize| -> (usize, usize) {
        let m = (i / 2).min(n - 1);
        let other = if i.is_multiple_of(2) {
            m as isize - 1
        } else {
            m as isize + 1
        };
        (m, edge.resolve(other, n))
    };
    let columns: Vec<(usize, usize)> = (0..fw).map(|i| taps(i, cw)).collect();
    let mut out = vec![0.0f32; fw * fh];
    out.par_chunks_mut(fw).enumerate().for_each(|(j, row)| {
        let (r0, r1) = taps(j, ch);
        let (a, b) = (&x[r0 * cw..(r0 + 1) * cw], &x[r1 * cw..(r1 + 1) * cw]);
        for (i, o) in row.iter_mut().enumerate() {
            let (c0, c1) = columns[i];
            let near = 0.75 * a[c0] + 0.25 * a[c1];
            let far = 0.75 * b[c0] + 0.25 * b[c1];
            *o = clamp_into(0.75 * near + 0.25 * far, bounds.at(j * fw + i));
        }
    });
    out
}

/// Cubic Lagrange interpolation of the `cw` x `ch` field `x` at the texel centres of the
/// `fw` x `fh` level above, clamped to its bounds: fine texel `i` sits at coarse coordinate
/// `i / 2 - 1 / 4`, a quarter of a texel from the nearer coarse texel, where the cubic through
/// the 4 nearest coarse texels (`-1, 0, 1, 2` with the point at `1/4`) has the weights
/// `(-7, 105, 35, -5) / 128` (`L_j(t) = prod_{m != j} (t - m) / (j - m)`); exact for cubics, so
/// the fine level starts without the bilinear's kinks every 2 texels. Separable: the rows
/// first (into `ch` rows of `fw`), then the columns, each sum in a fixed order.
fn prolong_cubic(
    x: &[f32],
    cw: usize,
    ch: usize,
    fw: usize,
    fh: usize,
    bounds: Bounds<'_>,
    edge: EdgeMode,
) -> Vec<f32> {
    const W: [f32; 4] = [-7.0 / 128.0, 105.0 / 128.0, 35.0 / 128.0, -5.0 / 128.0];
    // The 4 coarse taps of fine texel i, in the order of `W` (the far one behind the nearer
    // texel first): for even i = 2m the point is at m - 1/4, so the nearer texel is m and the
    // taps run m + 1, m, m - 1, m - 2 (the weights mirrored); for odd i = 2m + 1 at m + 1/4:
    // m - 1, m, m + 1, m + 2.
    let taps = |i: usize, n: usize| -> [usize; 4] {
        let m = (i / 2).min(n - 1) as isize;
        let at = |d: isize| edge.resolve(m + d, n);
        if i.is_multiple_of(2) {
            [at(1), at(0), at(-1), at(-2)]
        } else {
            [at(-1), at(0), at(1), at(2)]
        }
    };
    let columns: Vec<[usize; 4]> = (0..fw).map(|i| taps(i, cw)).collect();
    let mut wide = vec![0.0f32; fw * ch];
    wide.par_chunks_mut(fw).enumerate().for_each(|(j, row)| {
        let c = &x[j * cw..(j + 1) * cw];
        for (o, t) in row.iter_mut().zip(&columns) {
            *o = (W[0] * c[t[0]] + W[1] * c[t[1]]) + (W[2] * c[t[2]] + W[3] * c[t[3]]);
        }
    });
    let mut out = vec![0.0f32; fw * fh];
    out.par_chunks_mut(fw).enumerate().for_each(|(j, row)| {
        let r = taps(j, ch).map(|k| &wide[k * fw..(k + 1) * fw]);
        for (i, o) in row.iter_mut().enumerate() {
            let v = (W[0] * r[0][i] + W[1] * r[1][i]) + (W[2] * r[2][i] + W[3] * r[3][i]);
            *o = clamp_into(v, bounds.at(j * fw + i));
        }
    });
    out
}

/// The step of [`solve`] and [`solve_reference`]: `tuning.step` times the largest stable step.
fn step_size(tuning: &Tuning) -> f32 {
    match tuning.prior {
        // Gradient -Laplacian(x); its largest eigenvalue is 8.
        Prior::Membrane => tuning.step * 2.0 / 8.0,
        // Gradient Laplacian(Laplacian(x)), 13 taps; its largest eigenvalue is 64.
        Prior::ThinPlate => tuning.step * 2.0 / 64.0,
    }
}

/// The momentum of step `k` (FISTA's `k / (k + 3)`), 0 without momentum.
fn momentum(tuning: &Tuning, k: usize) -> f32 {
    if tuning.momentum {
        k as f32 / (k as f32 + 3.0)
    } else {
        0.0
    }
}

/// Rows of a band of [`solve`] (the last band takes what is left): the unit of parallel work.
/// Fixed, so the bands depend on the map's size only (the bits depend on nothing but the map).
const BAND_ROWS: usize = 128;

/// Iterations a band advances per visit in [`solve`]: the depth of its wavefront. Its working
/// set is about `(8 + 4) DEPTH` rows of the level (1.5 MiB at 4096 wide, inside a core's L2 of
/// 2 MiB here). Measured at 4096 x 4096, depths 4 to 16 take the same time within noise: the
/// visit's traffic to memory is no longer what limits it, the stencil's reads from L2 are.
const DEPTH: usize = 8;

/// `iterations` projected gradient steps on the `w` x `h` field `x` (inside `bounds` on entry):
/// the same arithmetic as [`solve_reference`], in an order that keeps the data in cache.
///
/// Every texel of iterate `k + 1` is a pure function of iterate `k` (the pair `x`, `y` within
/// 2 rows and 2 columns), so iterates may be computed in any order and give the same bits as
/// long as each texel's expression is the same. The map is cut into bands of [`BAND_ROWS`]
/// rows; each visit advances a band by [`DEPTH`] iterations (temporal blocking) as a wavefront
/// running down the band: when row `v` of iterate `t` is done, row `v - 2` of iterate `t + 1`
/// has all it needs. Iterate `t` of a band is computed on its rows widened by `2 (DEPTH - t)`
/// rows either side (through the edge mode: redundant work on the neighbours' rows, a few per
/// cent, none for a band that a thread takes right after the band above it: it goes on with
/// that band's wavefront, [`Step::advance_band`]), so the band needs only iterate 0 of the rows
/// around it, snapshotted before the bands overwrite their rows in place. Each iterate lives in
/// a ring of 5 rows (`y`, what the stencil reads) and 3 rows (`x`), so a visit reads and writes
/// the band's rows once per [`DEPTH`] iterations instead of once per iteration. The rows' inner
/// loops are straight slices (vector code, compiled for AVX2 or AVX-512 when the processor has
/// them: the same IEEE operations in the same order, never fused, so the same bits), the edge
/// mode only on the 2 texels at either end.
fn solve(
    x: &mut [f32],
    w: usize,
    h: usize,
    bounds: Bounds<'_>,
    edge: EdgeMode,
    tuning: &Tuning,
    iterations: usize,
) {
    if iterations == 0 || w == 0 || h == 0 {
        return;
    }
    let isa = Isa::detect();
    let tau = step_size(tuning);
    // The momentum's plane `y`. Iterate 0's is `x` itself (the first visit reads `x` for it),
    // and the last visit's is never read, so the plane exists only between visits: never when
    // one visit does all the iterations (the default's 6).
    let mut y: Vec<f32> = Vec::new();
    let band_rows = BAND_ROWS.min(h);
    let bands = h.div_ceil(band_rows);
    // Each band's snapshot of iterate 0 of the rows around it (row by row: x, then y after
    // the first visit).
    let mut halos: Vec<Vec<f32>> = vec![Vec::new(); bands];
    let mut k0 = 0;
    while k0 < iterations {
        let depth = DEPTH.min(iterations - k0);
        let first = k0 == 0;
        let (xs, ys): (&[f32], &[f32]) = (x, &y);
        halos.par_iter_mut().enumerate().for_each(|(b, halo)| {
            let win = Window::new(b * band_rows, ((b + 1) * band_rows).min(h), h, depth, edge);
            halo.clear();
            for v in (win.a..win.r0).chain(win.r1..win.b) {
                let r = win.row(v) * w;
                halo.extend_from_slice(&xs[r..r + w]);
                if !first {
                    halo.extend_from_slice(&ys[r..r + w]);
                }
            }
        });
        if first && k0 + depth < iterations {
            // Written by this visit, read by the next.
            y = vec![0.0; x.len()];
        }
        let step = Step {
            w,
            h,
            edge,
            bounds,
            tuning,
            tau,
            k0,
            depth,
            isa,
            code_rows: CodeRows::Map,
        };
        let mut y_bands: Vec<Option<&mut [f32]>> = if y.is_empty() {
            (0..bands).map(|_| None).collect()
        } else {
            y.chunks_mut(band_rows * w).map(Some).collect()
        };
        x.par_chunks_mut(band_rows * w)
            .zip(y_bands.par_iter_mut())
            .zip(&halos)
            .enumerate()
            .for_each_init(
                || Rings::new(w, depth),
                |rings, (b, ((xb, yb), halo))| {
                    let win =
                        Window::new(b * band_rows, b * band_rows + xb.len() / w, h, depth, edge);
                    // The halo holds `x` a row on the first visit, `x` and `y` after.
                    let per = if first { 1 } else { 2 };
                    let halo_row = |v: isize, y: bool| {
                        &halo[(per * win.halo_index(v) + usize::from(y)) * w..][..w]
                    };
                    step.advance_band(&win, None, xb, yb.as_deref_mut(), &halo_row, rings);
                },
            );
        k0 += depth;
    }
}

/// The rows a band reads for one visit: virtual rows `a..b` around its own rows `r0..r1`.
/// Under `wrap` virtual rows run past the map (row `-1` is row `h - 1`: the stencil at a
/// virtual row reads the virtual rows next to it, which wrap the same way); under the other
/// modes they stop at the map's border, where the stencil reads rows through the edge mode,
/// all within 2 rows of the texel and so inside the window.
struct Window {
    a: isize,
    r0: isize,
    r1: isize,
    b: isize,
    h: usize,
    depth: usize,
    edge: EdgeMode,
}

impl Window {
    fn new(r0: usize, r1: usize, h: usize, depth: usize, edge: EdgeMode) -> Window {
        let mut win = Window {
            a: 0,
            r0: r0 as isize,
            r1: r1 as isize,
            b: 0,
            h,
            depth,
            edge,
        };
        (win.a, win.b) = win.range(0);
        win
    }

    /// The virtual rows of iterate `t` (0: the visit's input) that the band's rows of iterate
    /// `depth` depend on: `2 (depth - t)` rows either side, clipped at the border but under `wrap`.
    fn range(&self, t: usize) -> (isize, isize) {
        self.reaching(2 * (self.depth - t))
    }

    /// The virtual rows within `reach` rows of the band's, clipped at the border but under `wrap`.
    fn reaching(&self, reach: usize) -> (isize, isize) {
        let reach = reach as isize;
        let (lo, hi) = (self.r0 - reach, self.r1 + reach);
        match self.edge {
            EdgeMode::Wrap => (lo, hi),
            _ => (lo.max(0), hi.min(self.h as isize)),
        }
    }

    /// The map row of virtual row `v`.
    fn row(&self, v: isize) -> usize {
        self.edge.resolve(v, self.h)
    }

    /// The virtual row the stencil reads `d` rows from virtual row `v` (|d| <= 2).
    fn neighbour(&self, v: isize, d: isize) -> isize {
        match self.edge {
            EdgeMode::Wrap => v + d,
            _ => self.edge.resolve(v + d, self.h) as isize,
        }
    }

    /// The band's halo: the rows `a..r0`, then `r1..b` (virtual rows, each map row given by
    /// `row`), as the bands read it ([`Window::halo_index`]).
    fn gather<'r, T: Copy + 'r>(&self, w: usize, row: impl Fn(usize) -> &'r [T]) -> Vec<T> {
        let rows = ((self.b - self.a) - (self.r1 - self.r0)) as usize;
        let mut halo = Vec::with_capacity(rows * w);
        for v in (self.a..self.r0).chain(self.r1..self.b) {
            halo.extend_from_slice(row(self.row(v)));
        }
        halo
    }

    /// Where virtual row `v` (outside the band's own rows) sits in the band's halo.
    fn halo_index(&self, v: isize) -> usize {
        if v < self.r0 {
            (v - self.a) as usize
        } else {
            (self.r0 - self.a + v - self.r1) as usize
        }
    }
}

/// A band's working rows for one visit: per iterate 1..=depth a ring of 5 `y` rows and 3 `x`
/// rows, and a ring of `2 depth` rows of bounds (`lo`, `hi`).
///
/// The iterates' rings lie in one buffer, each starting at its own offset within a 4 KiB page
/// ([`Rings::PHASES`]): a row of iterate `t` is written while the rows of iterate `t - 1`
/// beside it are read ahead, and a load whose address matches a pending store's in its low 12
/// bits waits on it (4 KiB aliasing). With rows of a whole number of pages (4096 texels) and
/// every ring at the same offset, as when each was a `Vec` of its own, every load did: the
/// thin-plate row took 0.42 ns a texel against 0.34 with its rows 1 or 2 KiB from the rows it reads
/// (measured in isolation, 4096 texels).
struct Rings {
    w: usize,
    /// The virtual row of the rings' slot 0 (modulo their rows), and the row after the last
    /// band advanced with them and its visit's first iteration (whose successor goes on with
    /// the wavefront: [`Step::advance_band`]).
    origin: isize,
    stopped: Option<(isize, usize)>,
    /// Iterate `t`'s `y` ring (`Y_RING` rows of `w`), then its `x` ring of `X_RING` rows, from
    /// `rows[starts[t - 1]]`; after the last iterate's, the spare row from `starts[depth]`
    /// (where the last iterate's `y` goes when no visit reads it).
    rows: Vec<f32>,
    starts: Vec<usize>,
    lo: Vec<f32>,
    hi: Vec<f32>,
}

const Y_RING: usize = 5;
const X_RING: usize = 3;

impl Rings {
    /// Where in a 4 KiB page iterate `t`'s rings start, cycling with `t`: 1, 2 and 3 KiB, so
    /// that an iterate's rows are 1 or 2 KiB from those of the iterate before (and the spare
    /// and the first iterate from the bands' own rows, whose buffers start near a page's).
    const PHASES: [usize; 3] = [1024, 2048, 3072];

    fn new(w: usize, depth: usize) -> Rings {
        let ring = (Y_RING + X_RING) * w;
        // Room for the rings, the spare row and up to a page before each for its phase.
        let rows = vec![0.0; depth * ring + w + (depth + 1) * PAGE_F32];
        let mut starts = Vec::with_capacity(depth + 1);
        let mut at = 0;
        for t in 0..=depth {
            at = at_page_offset(&rows, at, Self::PHASES[t % Self::PHASES.len()]);
            starts.push(at);
            at += if t < depth { ring } else { w };
        }
        debug_assert!(at <= rows.len());
        Rings {
            w,
            origin: 0,
            stopped: None,
            rows,
            starts,
            lo: vec![0.0; 2 * depth * w],
            hi: vec![0.0; 2 * depth * w],
        }
    }
}

/// What every band of one visit shares.
struct Step<'a> {
    w: usize,
    h: usize,
    edge: EdgeMode,
    bounds: Bounds<'a>,
    tuning: &'a Tuning,
    tau: f32,
    /// The iteration count before the visit.
    k0: usize,
    depth: usize,
    isa: Isa,
    /// Where a row's codes sit when `bounds` are codes.
    code_rows: CodeRows<'a>,
}

/// Where [`Step`] finds the codes of a virtual row `v` when its bounds are [`Bounds::Codes`].
#[derive(Clone, Copy)]
enum CodeRows<'a> {
    /// The whole map's in the bounds: row `win.row(v)`.
    Map,
    /// Map row `win.row(v)` from wherever the caller holds it (the streamed stage's blocks,
    /// read in place; the bounds' slice is not read).
    Rows(&'a (dyn Fn(usize) -> &'a [u8] + Sync)),
}

impl Step<'_> {
    /// Advances the band's rows `xb`, `yb` (rows `win.r0..win.r1`) by `depth` iterations in
    /// place; `halo(v, y)` is iterate 0 of the window's other rows `v` (its `y` after the first
    /// visit when `y`, else its `x`).
    ///
    /// At step `s` of the wavefront, iterate `t` computes virtual row `s - 2 t`: it reads rows up
    /// to `s - 2 t + 2` of iterate `t - 1`, computed earlier in the same step. A ring slot of
    /// iterate `t` (row `v` in slot `(v - a) mod 5`) is overwritten at step `v + 5 + 2 t`, after
    /// its last reader (iterate `t + 1`, row `v + 2`, at step `v + 4 + 2 t`); an `x` row is read
    /// once, at step `v + 2 t + 2`, before its slot's reuse at `v + 3 + 2 t`. Iterate 0 of a row
    /// of the band is read by iterate 1 up to step `v + 4`, so iterate `depth` (at step
    /// `v + 2 depth`, after iterate 1 in that step) overwrites it in place when `depth >= 2`; a
    /// visit of depth 1 keeps its iterate in the rings and copies the row back at step `v + 4`.
    /// With `x0`, iterate 0 of the band's rows is read from it instead (a first visit, `yb`
    /// `None`), and `xb`'s rows are only written.
    #[allow(clippy::too_many_arguments)]
    fn advance_band<'h>(
        &self,
        win: &Window,
        x0: Option<&[f32]>,
        xb: &mut [f32],
        mut yb: Option<&mut [f32]>,
        halo: &dyn Fn(isize, bool) -> &'h [f32],
        rings: &mut Rings,
    ) {
        let (w, depth) = (self.w, self.depth);
        let first = self.k0 == 0;
        debug_assert_eq!(rings.w, w);
        debug_assert!(x0.is_none() || (first && yb.is_none()));
        // Iterate t's `y` ring, then its `x` ring, from `rings.starts[t - 1]`.
        let y_ring = Y_RING * w;
        let n_bounds = 2 * depth;
        let back = 2 * depth.max(2);
        // The rings of the band just above (this visit's), whose wavefront stopped after its
        // last step, hold every iterate `t` of this band's rows up to `2 (depth - t)` below
        // its first, the rows it would otherwise compute again from its halo (the same
        // expressions on the same values: the same bits): go on with the wavefront from its
        // next step. It reads no row above the band's of iterate 0 then (the first it reads is
        // iterate 1's at `r0 + 2 depth - 2`, two rows up), so a band solved in place may have
        // overwritten them. Depth 1 writes its rows back from the rings and does not go on.
        // (`stopped` cleared until the band is done, so rings left half-way hold no promise.)
        let resume = depth >= 2 && rings.stopped.take() == Some((win.r0, self.k0));
        let first_step = if resume {
            win.r0 + back as isize
        } else {
            rings.origin = win.a;
            win.a
        };
        let origin = rings.origin;
        let slot = |v: isize, n: usize| (v - origin) as usize % n;
        let ranges: Vec<(isize, isize)> = (0..=depth).map(|t| win.range(t)).collect();
        let last = win.r1 - 1 + back as isize;
        for s in first_step..=last {
            for t in 1..=depth {
                let v = s - 2 * t as isize;
                let (lo_t, hi_t) = ranges[t];
                if v < lo_t || v >= hi_t {
                    continue;
                }
                let b = slot(v, n_bounds) * w;
                if t == 1 && !matches!(self.bounds, Bounds::Codes(_)) {
                    self.bounds.fill_row(
                        win.row(v) * w,
                        &mut rings.lo[b..b + w],
                        &mut rings.hi[b..b + w],
                    );
                }
                let beta = momentum(self.tuning, self.k0 + t - 1);
                // Codes are read as they are (a byte, not 8 from the rings: the loop waits on
                // its reads, not on the divisions of `code_interval`).
                let bounds = match self.bounds {
                    Bounds::Codes(c) => RowBounds::Codes(match self.code_rows {
                        CodeRows::Map => &c[win.row(v) * w..][..w],
                        CodeRows::Rows(row) => row(win.row(v)),
                    }),
                    _ => RowBounds::Held(&rings.lo[b..b + w], &rings.hi[b..b + w]),
                };
                let (prev, cur) = rings.rows.split_at_mut(rings.starts[t - 1]);
                let (cur_y, cur_x) = cur.split_at_mut(y_ring);
                let (iy, ix) = (slot(v, Y_RING) * w, slot(v, X_RING) * w);
                let row = |rows, x_old| Row {
                    rows,
                    x_old,
                    bounds,
                    tau: self.tau,
                    beta,
                    edge: self.edge,
                };
                if t == 1 {
                    // Iterate 0: the band's own rows, or the halo's (`y` is `x` on the first
                    // visit).
                    let x_own: &[f32] = x0.unwrap_or(xb);
                    let y_own: &[f32] = match &yb {
                        Some(yb) if !first => yb,
                        _ => x_own,
                    };
                    let y_row = |r: isize| -> &[f32] {
                        if (win.r0..win.r1).contains(&r) {
                            let i = (r - win.r0) as usize * w;
                            &y_own[i..i + w]
                        } else {
                            halo(r, !first)
                        }
                    };
                    let x_row: &[f32] = if (win.r0..win.r1).contains(&v) {
                        let i = (v - win.r0) as usize * w;
                        &x_own[i..i + w]
                    } else {
                        halo(v, false)
                    };
                    let ys: [&[f32]; 5] =
                        std::array::from_fn(|j| y_row(win.neighbour(v, j as isize - 2)));
                    row(ys, x_row).advance(
                        self.isa,
                        self.tuning.prior,
                        &mut cur_x[ix..ix + w],
                        &mut cur_y[iy..iy + w],
                    );
                    continue;
                }
                let (py, px) = prev[rings.starts[t - 2]..].split_at(y_ring);
                let ys: [&[f32]; 5] = std::array::from_fn(|j| {
                    let i = slot(win.neighbour(v, j as isize - 2), Y_RING) * w;
                    &py[i..i + w]
                });
                let i = slot(v, X_RING) * w;
                let row = row(ys, &px[i..i + w]);
                if t == depth {
                    // The last iterate goes straight to the band's row (its rows of iterate 0
                    // were last read at step v + 4 <= v + 2 depth, earlier in this step).
                    let o = (v - win.r0) as usize * w;
                    let spare = rings.starts[depth] - rings.starts[t - 1] - y_ring;
                    let y_out = match yb.as_deref_mut() {
                        Some(yb) => &mut yb[o..o + w],
                        None => &mut cur_x[spare..spare + w],
                    };
                    row.advance(self.isa, self.tuning.prior, &mut xb[o..o + w], y_out);
                } else {
                    row.advance(
                        self.isa,
                        self.tuning.prior,
                        &mut cur_x[ix..ix + w],
                        &mut cur_y[iy..iy + w],
                    );
                }
            }
            // A visit of depth 1 goes through the rings: its row `v` of iterate 0 is read up to
            // step `v + 4`.
            let v = s - back as isize;
            if depth == 1 && (win.r0..win.r1).contains(&v) {
                let i = (v - win.r0) as usize * w;
                let (iy, ix) = (slot(v, Y_RING) * w, slot(v, X_RING) * w);
                let ring = &rings.rows[rings.starts[0]..];
                xb[i..i + w].copy_from_slice(&ring[y_ring + ix..y_ring + ix + w]);
                if let Some(yb) = yb.as_deref_mut() {
                    yb[i..i + w].copy_from_slice(&ring[iy..iy + w]);
                }
            }
        }
        rings.stopped = Some((win.r1, self.k0));
        let _ = self.h;
    }
}

/// `$name(isa, args)`: `$inner(args)` compiled for `isa` (wrappers with the target feature
/// enabled into which `$inner`, always inlined, is compiled: the same IEEE operations, never
/// fused, so the same bits on every instruction set).
macro_rules! with_isa {
    ($name:ident => $inner:path, ($($arg:ident: $ty:ty),*)) => {
        with_isa!($name => $inner, ($($arg: $ty),*) -> ());
    };
    ($name:ident => $inner:path, ($($arg:ident: $ty:ty),*) -> $ret:ty) => {
        #[allow(clippy::too_many_arguments)]
        fn $name(isa: Isa, $($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) -> $ret {
                    $inner($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) -> $ret {
                    $inner($($arg),*)
                }
                match isa {
                    // SAFETY: `Isa::detect` found AVX-512F on this processor.
                    Isa::Avx512 => return unsafe { avx512($($arg),*) },
                    // SAFETY: `Isa::detect` found AVX2 on this processor.
                    Isa::Avx2 => return unsafe { avx2($($arg),*) },
                    Isa::Base => {}
                }
            }
            let _ = isa;
            $inner($($arg),*)
        }
    };
}

with_isa!(smooth_row_isa => smooth_row, (r: &[f32], c: &[f32], edge: EdgeMode, out: &mut [f32]));
with_isa!(smooth_row_pair_isa => smooth_row_pair, (
    r: &[f32],
    c: (&[f32], &[f32]),
    edge: EdgeMode,
    out: (&mut [f32], &mut [f32])
));
with_isa!(column_sum_isa => column_sum, (ring: &[f32], taps: &[usize], c: &[f32], s: &mut [f32]));
with_isa!(smooth_column_isa => smooth_column, (
    ring: &[f32],
    taps: &[usize],
    c: &[f32],
    reach: (f32, &[f32], f32),
    bounds: (Bounds<'_>, usize),
    rows: (&mut [f32], &mut [f32], &mut [f32]),
    start: Option<&[f32]>,
    out: &mut [f32]
));
with_isa!(columns_u8 => contour_columns_safe::<u8>, (plane: Plane, q: &[u8], size: (usize, usize), cols: std::ops::Range<usize>, limit: u16));
with_isa!(columns_f32 => contour_columns_safe::<f32>, (plane: Plane, q: &[f32], size: (usize, usize), cols: std::ops::Range<usize>, limit: u16));
with_isa!(rows_u8 => contour_rows::<u8>, (d: &mut [std::mem::MaybeUninit<u32>], q: &[u8], w: usize, scratch: &mut RowScratch<u8>));
with_isa!(rows_f32 => contour_rows::<f32>, (d: &mut [std::mem::MaybeUninit<u32>], q: &[f32], w: usize, scratch: &mut RowScratch<f32>));
with_isa!(finish_u8 => finish_row::<u8>, (state: &[u32], r: &mut [u32], cur: &[u8], limit: u16));
with_isa!(finish_f32 => finish_row::<f32>, (state: &[u32], r: &mut [u32], cur: &[f32], limit: u16));
with_isa!(fill_codes_isa => fill_codes, (out: &mut [u8], heights: &[f32]) -> bool);
with_isa!(down_row_u8 => down_row::<u8>, (state: &mut [u32], prev: &[u8], cur: &[u8], d: &mut [u32]));
with_isa!(up_row_u8 => up_row::<u8>, (state: &mut [u32], next: &[u8], cur: &[u8]));
with_isa!(first_change_u8 => first_change_row::<u8>, (state: &mut [u32], next: &[u8], cur: &[u8], k: usize) -> bool);

/// [`contour_columns`] behind [`contour_start`]'s promise (the plane's strips are disjoint).
#[inline(always)]
fn contour_columns_safe<T>(
    plane: Plane,
    q: &[T],
    size: (usize, usize),
    cols: std::ops::Range<usize>,
    limit: u16,
) where
    T: Code,
{
    // SAFETY: only `contour_start` makes a `Plane`, over its own `w * h` words, and gives each
    // strip its own columns.
    unsafe { contour_columns(plane, q, size, cols, limit) }
}

/// The codes `round(255 h)` of `heights` into `out`, and whether every one fits 0..=255 (a
/// NaN does not); where one does not, its byte is meaningless.
#[inline(always)]
fn fill_codes(out: &mut [u8], heights: &[f32]) -> bool {
    let mut fits = true;
    for (o, &h) in out.iter_mut().zip(heights) {
        let c = round_half_away(h * LEVELS);
        // Folded with `&=`, not a search that stops: the loop stays vector code.
        fits &= (0.0..=LEVELS).contains(&c);
        *o = c as u8;
    }
    fits
}

/// The instruction set the rows are compiled for, detected once per solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Isa {
    Base,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return Isa::Avx2;
            }
        }
        Isa::Base
    }
}

/// One row of one iterate: the 5 rows of `y` around it (`rows[2]` its own), its `x`, its
/// bounds, the step and the momentum.
struct Row<'a> {
    rows: [&'a [f32]; 5],
    x_old: &'a [f32],
    bounds: RowBounds<'a>,
    tau: f32,
    beta: f32,
    edge: EdgeMode,
}

impl Row<'_> {
    /// `x_new <- clamp(y - tau gradient(y), lo, hi)`, `y_new <- x_new + beta (x_new - x_old)`.
    #[inline]
    fn advance(&self, isa: Isa, prior: Prior, x_new: &mut [f32], y_new: &mut [f32]) {
        match (prior, isa) {
            (Prior::Membrane, _) => self.membrane(x_new, y_new),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::detect` found AVX-512F on this processor.
            (Prior::ThinPlate, Isa::Avx512) => unsafe { self.thin_plate_avx512(x_new, y_new) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Isa::detect` found AVX2 on this processor.
            (Prior::ThinPlate, Isa::Avx2) => unsafe { self.thin_plate_avx2(x_new, y_new) },
            (Prior::ThinPlate, Isa::Base) => self.thin_plate(x_new, y_new),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn thin_plate_avx512(&self, x_new: &mut [f32], y_new: &mut [f32]) {
        self.thin_plate(x_new, y_new)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn thin_plate_avx2(&self, x_new: &mut [f32], y_new: &mut [f32]) {
        self.thin_plate(x_new, y_new)
    }

    /// The update of one texel from its gradient `g`: `clamp` written out as `f32::clamp` is
    /// (two compares), so the same bits, without its check that the bounds are ordered.
    #[inline(always)]
    fn update(&self, g: f32, here: f32, old: f32, lo: f32, hi: f32) -> (f32, f32) {
        let mut v = here - self.tau * g;
        if v < lo {
            v = lo;
        }
        if v > hi {
            v = hi;
        }
        (v, v + self.beta * (v - old))
    }

    /// The thin-plate row, one loop per kind of bounds.
    #[inline(always)]
    fn thin_plate(&self, x_new: &mut [f32], y_new: &mut [f32]) {
        match self.bounds {
            RowBounds::Held(lo, hi) => self.thin_plate_with((lo, hi), x_new, y_new),
            RowBounds::Codes(q) => self.thin_plate_with(q, x_new, y_new),
        }
    }

    /// The thin-plate row: the gradient `Laplacian(Laplacian(y))` of [`thin_plate_gradient_row`]
    /// (its vertical taps, then its horizontal ones added, each sum in the same order) fused
    /// with the update.
    #[inline(always)]
    fn thin_plate_with<B: RowBound>(&self, bounds: B, x_new: &mut [f32], y_new: &mut [f32]) {
        let w = x_new.len();
        let [uu, up, mid, down, dd] = self.rows;
        let (uu, up, mid, down, dd) = (&uu[..w], &up[..w], &mid[..w], &down[..w], &dd[..w]);
        let (x_old, bounds, y_new) = (&self.x_old[..w], bounds.slice(0, w), &mut y_new[..w]);
        let vertical = |i: usize| 20.0 * mid[i] - 8.0 * (up[i] + down[i]) + (uu[i] + dd[i]);
        if w >= 5 {
            let n = w - 4;
            let (m0, m1, m2, m3, m4) = (
                &mid[..n],
                &mid[1..n + 1],
                &mid[2..n + 2],
                &mid[3..n + 3],
                &mid[4..n + 4],
            );
            let (u1, u2, u3) = (&up[1..n + 1], &up[2..n + 2], &up[3..n + 3]);
            let (d1, d2, d3) = (&down[1..n + 1], &down[2..n + 2], &down[3..n + 3]);
            let (uu2, dd2) = (&uu[2..n + 2], &dd[2..n + 2]);
            let (xo, bs) = (&x_old[2..n + 2], bounds.slice(2, n + 2));
            let (xn, yn) = (&mut x_new[2..n + 2], &mut y_new[2..n + 2]);
            for j in 0..n {
                let v = 20.0 * m2[j] - 8.0 * (u2[j] + d2[j]) + (uu2[j] + dd2[j]);
                let g = v
                    + (-8.0 * (m1[j] + m3[j])
                        + (m0[j] + m4[j])
                        + 2.0 * ((u1[j] + u3[j]) + (d1[j] + d3[j])));
                let (l, hh) = bs.at(j);
                (xn[j], yn[j]) = self.update(g, m2[j], xo[j], l, hh);
            }
        }
        let edge = self.edge;
        for i in (0..w.min(2)).chain(w.saturating_sub(2).max(2)..w) {
            let at = |d: isize| edge.resolve(i as isize + d, w);
            let (l1, r1, l2, r2) = (at(-1), at(1), at(-2), at(2));
            let g = vertical(i)
                + (-8.0 * (mid[l1] + mid[r1])
                    + (mid[l2] + mid[r2])
                    + 2.0 * ((up[l1] + up[r1]) + (down[l1] + down[r1])));
            let (l, hh) = bounds.at(i);
            (x_new[i], y_new[i]) = self.update(g, mid[i], x_old[i], l, hh);
        }
    }

    /// The membrane row: [`membrane_gradient_row`]'s expression, then the update.
    fn membrane(&self, x_new: &mut [f32], y_new: &mut [f32]) {
        let w = x_new.len();
        let (up, mid, down) = (self.rows[1], self.rows[2], self.rows[3]);
        for i in 0..w {
            let (l, r) = (
                mid[self.edge.resolve(i as isize - 1, w)],
                mid[self.edge.resolve(i as isize + 1, w)],
            );
            let g = 4.0 * mid[i] - ((up[i] + down[i]) + (l + r));
            let (lo, hi) = match self.bounds {
                RowBounds::Held(lo, hi) => (lo, hi).at(i),
                RowBounds::Codes(q) => q.at(i),
            };
            (x_new[i], y_new[i]) = self.update(g, mid[i], self.x_old[i], lo, hi);
        }
    }
}

/// The bounds of one row of [`solve`]: held (`lo`, `hi`), or 8-bit codes.
#[derive(Clone, Copy)]
enum RowBounds<'a> {
    Held(&'a [f32], &'a [f32]),
    Codes(&'a [u8]),
}

/// A row's bounds as the loops read them: a sub-range, and the interval at an index.
trait RowBound: Copy {
    fn slice(self, start: usize, end: usize) -> Self;
    fn at(self, i: usize) -> (f32, f32);
}

impl RowBound for (&[f32], &[f32]) {
    #[inline(always)]
    fn slice(self, start: usize, end: usize) -> Self {
        (&self.0[start..end], &self.1[start..end])
    }
    #[inline(always)]
    fn at(self, i: usize) -> (f32, f32) {
        (self.0[i], self.1[i])
    }
}

impl RowBound for &[u8] {
    #[inline(always)]
    fn slice(self, start: usize, end: usize) -> Self {
        &self[start..end]
    }
    #[inline(always)]
    fn at(self, i: usize) -> (f32, f32) {
        code_interval(self[i])
    }
}

/// [`solve`] as it was first written, one full pass over the map per iteration: the reference
/// the banded solver must match bit for bit (tests, and the bench's before/after).
///
/// With momentum (FISTA) the step is taken from `y_k = x_k + k / (k + 3) (x_k - x_{k-1})`; the
/// new iterate and the next `y` are written in one pass, so a step reads `y` and `x` and writes
/// both once.
fn solve_reference(
    x: &mut [f32],
    w: usize,
    h: usize,
    bounds: Bounds<'_>,
    edge: EdgeMode,
    tuning: &Tuning,
    iterations: usize,
) {
    if iterations == 0 {
        return;
    }
    let tau = match tuning.prior {
        // Gradient -Laplacian(x); its largest eigenvalue is 8.
        Prior::Membrane => tuning.step * 2.0 / 8.0,
        // Gradient Laplacian(Laplacian(x)), 13 taps; its largest eigenvalue is 64.
        Prior::ThinPlate => tuning.step * 2.0 / 64.0,
    };
    let mut y = x.to_vec();
    let mut y_next = vec![0.0f32; x.len()];
    for k in 0..iterations {
        let beta = if tuning.momentum {
            k as f32 / (k as f32 + 3.0)
        } else {
            0.0
        };
        let y_ref: &[f32] = &y;
        x.par_chunks_mut(w)
            .zip(y_next.par_chunks_mut(w))
            .enumerate()
            .for_each_init(
                || vec![0.0f32; w],
                |g, (row, (x_row, y_row))| {
                    let rows: [&[f32]; 5] = std::array::from_fn(|j| {
                        let r = edge.resolve(row as isize + j as isize - 2, h);
                        &y_ref[r * w..(r + 1) * w]
                    });
                    match tuning.prior {
                        Prior::Membrane => membrane_gradient_row(&rows, edge, g),
                        Prior::ThinPlate => thin_plate_gradient_row(&rows, edge, g),
                    }
                    bounds.update_row(row * w, rows[2], g, tau, beta, x_row, y_row);
                },
            );
        std::mem::swap(&mut y, &mut y_next);
    }
}

/// `-Laplacian(y)` of the middle row of `rows` (rows y - 2 ..= y + 2), 5 taps through `edge`.
#[inline]
fn membrane_gradient_row(rows: &[&[f32]; 5], edge: EdgeMode, out: &mut [f32]) {
    let w = out.len();
    let (up, mid, down) = (rows[1], rows[2], rows[3]);
    for i in 0..w {
        let (l, r) = (
            mid[edge.resolve(i as isize - 1, w)],
            mid[edge.resolve(i as isize + 1, w)],
        );
        out[i] = 4.0 * mid[i] - ((up[i] + down[i]) + (l + r));
    }
}

/// `Laplacian(Laplacian(y))` of the middle row of `rows`: the 13-point biharmonic
/// `20 c - 8 (n + s + e + w) + 2 (diagonals) + (taps two away)`, every tap through `edge`.
#[inline]
fn thin_plate_gradient_row(rows: &[&[f32]; 5], edge: EdgeMode, out: &mut [f32]) {
    let w = out.len();
    let [uu, up, mid, down, dd] = *rows;
    for i in 0..w {
        out[i] = 20.0 * mid[i] - 8.0 * (up[i] + down[i]) + (uu[i] + dd[i]);
    }
    // Taps to the left and right: -8 (e + w) + (ee + ww) on the middle row, 2 (diagonals) on
    // the rows above and below; the interior as offset slices (vector code), the same sum in
    // the same order as at the border.
    if w >= 5 {
        let n = w - 4;
        let (m0, m1, m3, m4) = (&mid[..n], &mid[1..n + 1], &mid[3..n + 3], &mid[4..n + 4]);
        let (u1, u3, d1, d3) = (
            &up[1..n + 1],
            &up[3..n + 3],
            &down[1..n + 1],
            &down[3..n + 3],
        );
        let out = &mut out[2..n + 2];
        for j in 0..n {
            out[j] += -8.0 * (m1[j] + m3[j])
                + (m0[j] + m4[j])
                + 2.0 * ((u1[j] + u3[j]) + (d1[j] + d3[j]));
        }
    }
    let border = |i: usize| {
        let at = |d: isize| edge.resolve(i as isize + d, w);
        let (l1, r1, l2, r2) = (at(-1), at(1), at(-2), at(2));
        -8.0 * (mid[l1] + mid[r1])
            + (mid[l2] + mid[r2])
            + 2.0 * ((up[l1] + up[r1]) + (down[l1] + down[r1]))
    };
    for i in (0..w.min(2)).chain(w.saturating_sub(2).max(2)..w) {
        out[i] += border(i);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hash of `(i, salt)`, for codes with no structure the banding could hide behind.
    fn hash(i: usize, salt: u32) -> u32 {
        let mut h = (i as u32).wrapping_mul(0x9e37_79b1) ^ salt.wrapping_mul(0x85eb_ca77);
        h ^= h >> 15;
        h = h.wrapping_mul(0x2c1b_3c6d);
        h ^ (h >> 12)
    }

    fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(f)
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Codes mixing a smooth ramp (wide terraces, where the solver moves texels the most) with
    /// noise on some rows and a step, so clamps bind and release everywhere.
    fn codes(w: usize, h: usize, salt: u32) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                match hash(y, salt) % 3 {
                    0 => hash(i, salt) as u8,
                    1 => ((x * 7 + y * 3) % 256) as u8,
                    _ => (if x > w / 2 { 200 } else { 20 }) + (y % 5) as u8,
                }
            })
            .collect()
    }

    /// `solve` against `solve_reference` from the middles of the intervals, in f32 bits.
    fn check_solve(w: usize, h: usize, iterations: usize, tuning: &Tuning, threads: &[usize]) {
        let q = codes(w, h, (w * 31 + h) as u32);
        let heights: Vec<f32> = q.iter().map(|&c| f32::from(c) / LEVELS).collect();
        let (lo, hi): (Vec<f32>, Vec<f32>) = q.iter().map(|&c| code_interval(c)).unzip();
        // Held bounds that are not intervals of codes (a coarse level's means).
        let (lo2, hi2): (Vec<f32>, Vec<f32>) = lo
            .iter()
            .zip(&hi)
            .enumerate()
            .map(|(i, (&a, &b))| {
                let s = (hash(i, 5) % 7) as f32 / 255.0;
                (a - s, b + s)
            })
            .unzip();
        let all_bounds = [
            Bounds::Codes(&q),
            Bounds::Heights(&heights),
            Bounds::Held(&lo2, &hi2),
        ];
        for bounds in all_bounds {
            let start: Vec<f32> = (0..w * h)
                .map(|i| {
                    let (a, b) = bounds.at(i);
                    let t = (hash(i, 9) % 1000) as f32 / 999.0;
                    a + t * (b - a)
                })
                .collect();
            for edge in EdgeMode::ALL {
                let mut expect = start.clone();
                solve_reference(&mut expect, w, h, bounds, edge, tuning, iterations);
                for &n in threads {
                    let mut got = start.clone();
                    in_pool(n, || {
                        solve(&mut got, w, h, bounds, edge, tuning, iterations)
                    });
                    assert!(
                        bits(&got) == bits(&expect),
                        "{w} x {h}, {iterations} iterations, {edge}, {n} threads, {tuning:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_shift_widened_map_reads_back_as_its_8bit_codes() {
        let q: Vec<u8> = (0..=255u8).chain([0, 128, 129, 255]).collect();
        let sixteen = |c: &dyn Fn(u8) -> u32| -> Vec<f32> {
            q.iter().map(|&v| c(v) as f32 / 65535.0).collect()
        };
        let shifted = sixteen(&|v| 256 * u32::from(v));
        assert_eq!(shifted_codes(&shifted), Some(q.clone()));
        assert!(on_8bit_levels(&shifted));
        // Replicated bytes (257 q), 8-bit heights, all zeros: ordinary codes, not a shift.
        assert_eq!(shifted_codes(&sixteen(&|v| 257 * u32::from(v))), None);
        let eight: Vec<f32> = q.iter().map(|&v| f32::from(v) / 255.0).collect();
        assert_eq!(shifted_codes(&eight), None);
        assert_eq!(shifted_codes(&[0.0; 9]), None);
        // One code off the shift's levels (65535 is 255 * 257, not a multiple of 256).
        let mut off = shifted.clone();
        off[3] = 1.0;
        assert_eq!(shifted_codes(&off), None);
        off[3] = 255.0 / 65535.0;
        assert_eq!(shifted_codes(&off), None);
        assert!(!on_8bit_levels(&off));
        // Its reconstruction is the 8-bit map's, bit for bit (the same codes, from which the
        // start is made).
        let (w, h) = (41, 23);
        let codes = codes(w, h, 11);
        let from = |f: &dyn Fn(u8) -> f32| {
            Grid::from_vec(w, h, codes.iter().map(|&c| f(c)).collect()).unwrap()
        };
        let eight = from(&|c| f32::from(c) / 255.0);
        let shifted = from(&|c| (256 * u32::from(c)) as f32 / 65535.0);
        for edge in EdgeMode::ALL {
            assert_eq!(
                bits(dequantize(&shifted, edge).data()),
                bits(dequantize(&eight, edge).data()),
                "{edge}"
            );
        }
    }

    #[test]
    fn round_half_away_is_f32_round_bit_for_bit() {
        let check = |v: f32| {
            let (a, b) = (round_half_away(v), v.round());
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "{v:e} ({:#x}): {a} against {b}",
                v.to_bits()
            );
        };
        // Every 4099th bit pattern (all signs, exponents, NaN and infinities among them) ...
        for bits in (0..=u32::MAX).step_by(4099) {
            check(f32::from_bits(bits));
        }
        // ... and every float within 64 ulps of each halfway point and integer up to 300,
        // where the codes live.
        for k in -600i32..=600 {
            let centre = k as f32 * 0.5;
            let mut v = centre;
            for _ in 0..64 {
                v = f32::from_bits(v.to_bits().wrapping_sub(1));
            }
            for _ in 0..129 {
                check(v);
                v = f32::from_bits(v.to_bits().wrapping_add(1));
            }
        }
        for v in [
            0.0,
            -0.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            8388607.5,
            -8388607.5,
        ] {
            check(v);
        }
    }

    #[test]
    fn the_banded_solver_gives_the_reference_bits_on_small_and_odd_maps() {
        let tuning = Tuning::default();
        for (w, h) in [
            (1, 1),
            (1, 9),
            (9, 1),
            (2, 2),
            (3, 4),
            (4, 3),
            (5, 5),
            (6, 2),
            (13, 7),
            (37, 23),
        ] {
            check_solve(w, h, 40, &tuning, &[1, 2, 7]);
        }
    }

    #[test]
    fn the_banded_solver_gives_the_reference_bits_across_bands() {
        // Several bands, a last band shorter than the halo (130 = 128 + 2), iteration counts
        // that leave a partial visit (1, 3, 17) or a visit of depth 1.
        let tuning = Tuning::default();
        for (w, h, iterations) in [
            (7, 300, 40),
            (6, 130, 17),
            (11, 257, 9),
            (5, 129, 1),
            (3, 140, 3),
            // Wide rows (vector loops with a tail), a band of 2 rows.
            (300, 5, 40),
            (258, 3, 11),
            (520, 2, 2),
            (260, 131, 9),
        ] {
            check_solve(w, h, iterations, &tuning, &[1, 2, 7]);
        }
    }

    #[test]
    fn the_banded_solver_gives_the_reference_bits_for_every_tuning() {
        for tuning in [
            Tuning {
                momentum: false,
                ..Tuning::default()
            },
            Tuning {
                prior: Prior::Membrane,
                ..Tuning::default()
            },
            Tuning {
                step: 0.9,
                ..Tuning::default()
            },
        ] {
            for (w, h) in [(1, 1), (4, 3), (9, 140), (23, 17)] {
                check_solve(w, h, 21, &tuning, &[1, 2]);
            }
        }
    }

    #[test]
    fn dequantize_gives_the_reference_bits() {
        // The whole method (contour start, smoothing, solver) and the pyramid of method 1: odd
        // sizes whose coarse levels count their last texels twice, rows wider than a column
        // strip of the contour sweeps (256) and narrower than the smoothing (15 taps).
        for (w, h) in [
            (1, 1),
            (3, 1),
            (1, 20),
            (45, 33),
            (150, 9),
            (530, 17),
            (7, 300),
        ] {
            let q = codes(w, h, 3);
            let heights: Vec<f32> = q.iter().map(|&c| f32::from(c) / LEVELS).collect();
            let map = Grid::from_vec(w, h, heights).unwrap();
            let cubic = Tuning {
                prolong: Prolong::Cubic,
                ..Tuning::pyramid()
            };
            for tuning in [Tuning::default(), Tuning::pyramid(), cubic] {
                for edge in EdgeMode::ALL {
                    let expect = dequantize_reference(&map, edge, &tuning);
                    for n in [1, 2, 7] {
                        let got = in_pool(n, || dequantize_tuned(&map, edge, &tuning));
                        assert!(
                            bits(got.data()) == bits(expect.data()),
                            "{w} x {h}, {edge}, {n} threads, {:?} {:?}",
                            tuning.start,
                            tuning.prolong
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_paired_row_smoothing_gives_the_bits_of_two_single_ones() {
        // Rows shorter than the taps, around whole chunks of 16 inside the reach, and longer;
        // half-widths 1 to 9 (the default is 7) and every edge mode, on every instruction set.
        let isa = Isa::detect();
        for m in 1..=9 {
            let (c, c_wide) = (savitzky_golay_weights(m), savitzky_golay_weights(m + 1));
            for w in (1..=80).chain([2 * m + 2 + 16, 2 * m + 2 + 17, 4096, 4099]) {
                let r: Vec<f32> = (0..w).map(|i| hash(i, m as u32) as f32 / 4e9).collect();
                for edge in EdgeMode::ALL {
                    let (mut a, mut b) = (vec![f32::NAN; w], vec![f32::NAN; w]);
                    smooth_row(&r, &c, edge, &mut a);
                    smooth_row(&r, &c_wide, edge, &mut b);
                    for isa in [Isa::Base, isa] {
                        let (mut pa, mut pb) = (vec![f32::NAN; w], vec![f32::NAN; w]);
                        smooth_row_pair_isa(isa, &r, (&c, &c_wide), edge, (&mut pa, &mut pb));
                        assert!(
                            bits(&pa) == bits(&a) && bits(&pb) == bits(&b),
                            "m {m}, {w} texels, {edge}, {isa:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_banded_smoothing_gives_the_bits_of_the_plain_sums() {
        // The smoothing written out texel by texel (every tap through the edge mode, the sums
        // in the order of `smooth_row` and `smooth_column`) against the bands and their ring:
        // maps narrower and shorter than the 15 taps, several bands (530 rows), every edge
        // mode, 1, 2 and 7 threads.
        let tuning = Tuning::default();
        let (m, reach) = (tuning.smooth, tuning.reject / LEVELS);
        let threshold = tuning.wide / LEVELS;
        assert!(
            threshold > 0.0,
            "the default takes the wider smoothing where it agrees"
        );
        for (w, h) in [
            (1, 1),
            (3, 2),
            (20, 5),
            (9, 31),
            (40, 530),
            (300, 17),
            (82, 9),
        ] {
            let q = codes(w, h, 17);
            let start: Vec<f32> = (0..w * h)
                .map(|i| {
                    let (a, b) = code_interval(q[i]);
                    a + (hash(i, 4) % 1000) as f32 / 999.0 * (b - a)
                })
                .collect();
            for edge in EdgeMode::ALL {
                let at = |i: usize, d: isize, n: usize| edge.resolve(i as isize + d, n);
                let along = |c: &[f32], y: usize, i: usize| {
                    let mut acc = c[0] * start[y * w + i];
                    for (k, &ck) in c.iter().enumerate().skip(1) {
                        let k = k as isize;
                        acc += ck * (start[y * w + at(i, -k, w)] + start[y * w + at(i, k, w)]);
                    }
                    acc
                };
                let smoothed = |c: &[f32], y: usize, i: usize| {
                    let mut v = c[0] * along(c, y, i);
                    for (k, &ck) in c.iter().enumerate().skip(1) {
                        let k = k as isize;
                        v += ck * (along(c, at(y, -k, h), i) + along(c, at(y, k, h), i));
                    }
                    v
                };
                let (narrow, wide) = (savitzky_golay_weights(m), savitzky_golay_weights(m + 1));
                let expect: Vec<f32> = (0..w * h)
                    .map(|t| {
                        let (y, i) = (t / w, t % w);
                        let (a, b) = (smoothed(&narrow, y, i), smoothed(&wide, y, i));
                        let v = if (b - a).abs() <= threshold { b } else { a };
                        let (l, u) = code_interval(q[t]);
                        let keep = if v >= l - reach && v <= u + reach {
                            v
                        } else {
                            start[t]
                        };
                        keep.clamp(l, u)
                    })
                    .collect();
                for n in [1, 2, 7] {
                    let mut got = start.clone();
                    in_pool(n, || {
                        smooth_start(&mut got, w, h, Bounds::Codes(&q), edge, &tuning)
                    });
                    assert!(
                        bits(&got) == bits(&expect),
                        "{w} x {h}, {edge}, {n} threads"
                    );
                }
            }
        }
    }

    #[test]
    fn the_savitzky_golay_weights_fit_quadratics() {
        // m = 2: the textbook (-3, 12, 17, 12, -3) / 35.
        let c = savitzky_golay_weights(2);
        for (got, want) in c.iter().zip([17.0f32 / 35.0, 12.0 / 35.0, -3.0 / 35.0]) {
            assert!((got - want).abs() < 1e-7, "{c:?}");
        }
        // Any m: they keep a constant (sum 1) and kill k^2 (sum c_k k^2 = 0), so a quadratic
        // passes unchanged.
        for m in 1..=12 {
            let c = savitzky_golay_weights(m);
            let sum: f64 =
                f64::from(c[0]) + 2.0 * c[1..].iter().map(|&v| f64::from(v)).sum::<f64>();
            let second: f64 = c
                .iter()
                .enumerate()
                .map(|(k, &v)| 2.0 * f64::from(v) * (k * k) as f64)
                .sum();
            assert!(
                (sum - 1.0).abs() < 1e-6 && second.abs() < 1e-4,
                "m = {m}: {sum} {second}"
            );
        }
        // Smoothing a quadratic row reproduces it inside the row.
        let r: Vec<f32> = (0..40)
            .map(|i| 0.01 * (i as f32 - 17.0).powi(2) + 0.3)
            .collect();
        let mut out = vec![0.0; 40];
        smooth_row(&r, &savitzky_golay_weights(7), EdgeMode::Clamp, &mut out);
        for i in 7..33 {
            assert!(
                (out[i] - r[i]).abs() < 1e-5,
                "{i}: {} against {}",
                out[i],
                r[i]
            );
        }
    }

    #[test]
    fn dequantizing_a_map_given_up_gives_the_same_bits() {
        // Codes (in the map's own buffer), a shift-widened map, and heights outside 0..=1
        // (no codes: the copying path).
        let (w, h) = (45, 300);
        let q = codes(w, h, 21);
        let maps: [Vec<f32>; 3] = [
            q.iter().map(|&c| f32::from(c) / LEVELS).collect(),
            q.iter()
                .map(|&c| (256 * u32::from(c)) as f32 / 65535.0)
                .collect(),
            q.iter()
                .map(|&c| f32::from(c) / LEVELS * 1.5 - 0.2)
                .collect(),
        ];
        for data in maps {
            let map = Grid::from_vec(w, h, data).unwrap();
            for edge in EdgeMode::ALL {
                let expect = dequantize(&map, edge);
                for n in [1, 2, 7] {
                    let got = in_pool(n, || dequantize_owned(map.clone(), edge));
                    assert!(
                        bits(got.data()) == bits(expect.data()),
                        "{edge}, {n} threads"
                    );
                }
            }
        }
    }

    #[test]
    fn the_row_sweeps_find_the_nearest_crossings() {
        // Every texel's distances (half-texels) to the nearest change of code to its left and
        // right, found by walking the row, against the sweeps in lanes and the scalar ones:
        // runs of all lengths (codes from a few levels, so changes are rare or frequent), a
        // chunk of LANES rows and the rows that do not fill one.
        let walk = |row: &[u8], i: usize| -> (u16, u16) {
            let (mut lo, mut up) = (FAR, FAR);
            let mut see = |j: usize, n: usize| {
                let d = (2 * n - 1) as u16;
                if row[j] < row[i] {
                    lo = lo.min(d);
                } else {
                    up = up.min(d);
                }
            };
            if let Some(n) = (1..=i).find(|&n| row[i - n] != row[i]) {
                see(i - n, n);
            }
            if let Some(n) = (1..row.len() - i).find(|&n| row[i + n] != row[i]) {
                see(i + n, n);
            }
            (lo, up)
        };
        for (w, h, levels) in [
            (1, 16, 3),
            (2, 19, 2),
            (37, 16, 4),
            (300, 21, 3),
            (70, 33, 256),
        ] {
            let q: Vec<u8> = (0..w * h)
                .map(|i| {
                    let run = 1 + hash(i / w, 7) as usize % 9;
                    (hash((i % w) / run + 1000 * (i / w), 3) % levels) as u8
                })
                .collect();
            let words = |f: &dyn Fn(&mut [std::mem::MaybeUninit<u32>])| -> Vec<u32> {
                let mut d = vec![std::mem::MaybeUninit::new(0u32); w * h];
                f(&mut d);
                // SAFETY: both sweeps write every word (and they started written).
                d.iter().map(|v| unsafe { v.assume_init() }).collect()
            };
            let scalar = words(&|d| contour_rows_scalar(d, &q, w));
            let lanes = words(&|d| {
                let mut scratch = RowScratch::default();
                for (d, q) in d.chunks_mut(LANES * w).zip(q.chunks(LANES * w)) {
                    rows_u8(Isa::detect(), d, q, w, &mut scratch);
                }
            });
            // The f32 codes of heights outside 0..=1 take the same sweeps.
            let qf: Vec<f32> = q.iter().map(|&c| f32::from(c) - 3.0).collect();
            let lanes_f32 = words(&|d| {
                let mut scratch = RowScratch::default();
                for (d, q) in d.chunks_mut(LANES * w).zip(qf.chunks(LANES * w)) {
                    rows_f32(Isa::detect(), d, q, w, &mut scratch);
                }
            });
            for i in 0..w * h {
                let row = &q[i / w * w..(i / w + 1) * w];
                let want = walk(row, i % w);
                assert_eq!(unpack(scalar[i]), want, "{w} x {h}, texel {i}, scalar");
                assert_eq!(unpack(lanes[i]), want, "{w} x {h}, texel {i}, lanes");
                assert_eq!(
                    unpack(lanes_f32[i]),
                    want,
                    "{w} x {h}, texel {i}, f32 codes"
                );
            }
        }
    }

    #[test]
    fn the_contour_start_is_linear_between_the_contours_of_a_ramp() {
        // A ramp of a code every `run` texels whose levels q + 1/2 fall half-way between two
        // texels: h(x) = q0 - 1/2 + (x + 1/2) / run codes. Between two crossings the start is
        // (q - 1/2 + (j + 1/2) / run) / 255 at the j-th texel of a run: the ramp itself.
        let (run, q0) = (8usize, 10.0f32);
        let (n, rows) = (8 * run, 5);
        let exact = |x: usize| (q0 - 0.5 + (x as f32 + 0.5) / run as f32) / LEVELS;
        let code = |x: usize| (q0 as usize + x / run) as u8;
        let by_rows: Vec<u8> = (0..n * rows).map(|i| code(i % n)).collect();
        let by_columns: Vec<u8> = (0..n * rows).map(|i| code(i / rows)).collect();
        let along_rows = contour_start(&by_rows, n, rows);
        let along_columns = contour_start(&by_columns, rows, n);
        // The first and last runs have one crossing only (the border ends the line).
        for x in run..n - run {
            for y in 0..rows {
                let (a, b) = (along_rows[y * n + x], along_columns[x * rows + y]);
                assert!(
                    (a - exact(x)).abs() < 1e-7,
                    "row {y}, x {x}: {a} against {}",
                    exact(x)
                );
                assert_eq!(a.to_bits(), b.to_bits(), "the transposed ramp, x {x}");
            }
        }
        // A constant map: the middle of every interval.
        let flat = contour_start(&[77u8; 12], 4, 3);
        assert!(flat.iter().all(|&v| v == 77.0 / LEVELS), "{flat:?}");
    }

    #[test]
    fn the_start_of_a_row_sees_the_rows_within_the_reach_only() {
        // Two maps that agree on rows y0 - REACH ..= y0 + REACH and differ everywhere else
        // (the codes of other salts): row y0 of the start must not move. In the window, some
        // columns hold one code (no crossing within the reach, so without the reach they would
        // see the first change outside it, a code away), others a code per row or hashed codes.
        let (w, r) = (70, REACH);
        let y0 = r + 9;
        let h = y0 + r + 1 + 6;
        let window = y0 - r..=y0 + r;
        let map = |salt: u32| -> Vec<u8> {
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    if window.contains(&y) {
                        match x % 4 {
                            0 | 1 => 100 + (x % 3) as u8,
                            2 => (y % 200) as u8,
                            _ => hash(i, 5) as u8 % 8 + 40,
                        }
                    } else {
                        // Outside: a code or two off the window's codes, so a crossing ends
                        // every constant column just past the reach.
                        match hash(i / 3, salt) % 3 {
                            0 => 99 + (x % 3) as u8,
                            1 => 102 + (x % 3) as u8,
                            _ => hash(i, salt) as u8,
                        }
                    }
                })
                .collect()
        };
        let row = |s: &[f32]| bits(&s[y0 * w..(y0 + 1) * w]);
        let starts: Vec<Vec<u32>> = [1, 2, 3]
            .iter()
            .map(|&salt| row(&contour_start(&map(salt), w, h)))
            .collect();
        assert_eq!(starts[0], starts[1]);
        assert_eq!(starts[0], starts[2]);
        // The test has teeth: without the reach, the same maps' rows y0 differ.
        let unbounded = |salt: u32| {
            row(&contour_start_in(
                &map(salt),
                w,
                h,
                fresh_plane(w * h),
                usize::MAX,
            ))
        };
        assert_ne!(unbounded(1), unbounded(2));
        // A row more than REACH rows away is outside: changing only row y0 + REACH + 1 (or
        // y0 - REACH - 1) from a constant column's code to one code above moves nothing.
        for far in [y0 + r + 1, y0 - r - 1] {
            let base: Vec<u8> = vec![100; w * h];
            let mut moved = base.clone();
            moved[far * w..(far + 1) * w].fill(101);
            assert_eq!(
                row(&contour_start(&base, w, h)),
                row(&contour_start(&moved, w, h)),
                "row {far}"
            );
            // ... which the unbounded start sees (a falling dome instead of the middle).
            let without =
                |q: &[u8]| row(&contour_start_in(q, w, h, fresh_plane(w * h), usize::MAX));
            assert_ne!(without(&base), without(&moved), "row {far}, unbounded");
        }
    }

    #[test]
    fn a_crossing_within_the_reach_counts_at_its_distance() {
        // Along a line through texel c of code 10: the nearest change down the line k texels
        // away to code 9 (a crossing 2 k - 1 half-texels away) and up the line REACH - 3
        // texels away to code 11 (2 REACH - 7). Within the reach (k <= REACH) the start is the
        // linear interpolation (10 - 1/2 + l / (l + u)) / 255 between the two crossings; one
        // texel farther the lower crossing is out of reach and the start is the falling dome
        // (10 - 1/2 + 1 - u / (u + DOME)) / 255 of an upper crossing only (`between`'s
        // formulas, written out). Along a column and, transposed, along a row (which the
        // reach bounds the same way), 3 lines side by side.
        let r = REACH;
        let up = r - 3;
        let c = r + 2;
        let n = c + r + 4;
        let lines = 3;
        for k in [1, r - 1, r, r + 1, r + 2] {
            let code = |t: usize| -> u8 {
                if t + k <= c {
                    9
                } else if t >= c + up {
                    11
                } else {
                    10
                }
            };
            let (l, u) = ((2 * k - 1) as f32, (2 * up - 1) as f32);
            let want = if k <= r {
                (10.0 - 0.5 + l / (l + u)) / LEVELS
            } else {
                (10.0 - 0.5 + (1.0 - u / (u + DOME))) / LEVELS
            };
            let columns: Vec<u8> = (0..lines * n).map(|i| code(i / lines)).collect();
            let rows: Vec<u8> = (0..lines * n).map(|i| code(i % n)).collect();
            let down = contour_start(&columns, lines, n);
            let along = contour_start(&rows, n, lines);
            for j in 0..lines {
                assert_eq!(
                    down[c * lines + j].to_bits(),
                    want.to_bits(),
                    "k {k}, column {j}: {} against {want}",
                    down[c * lines + j]
                );
                assert_eq!(
                    along[j * n + c].to_bits(),
                    want.to_bits(),
                    "k {k}, row {j}: {} against {want}",
                    along[j * n + c]
                );
            }
        }
    }
}
