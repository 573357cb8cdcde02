//! Normals as colours: the lecture's `c = (n + 1) / 2` and `n = normalize(2c - 1)`, quantised to
//! unsigned integers with round to nearest (conventions.md, "Colour encoding").
//!
//! This is the only implementation of each encoding; `height2normal`, `encode`, `decode`,
//! `convert` and `preview` all call it.

use std::fmt;
use std::str::FromStr;

use glam::Vec3;

/// Which way +Y of the tangent space points in the picture (conventions.md, "Axes and signs").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Convention {
    /// +Y up the picture (glTF 2.0, Blender, Unity, three.js, Godot).
    #[default]
    OpenGl,
    /// +Y down the picture (Unreal, 3ds Max, Substance's default export).
    DirectX,
}

impl Convention {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Convention::OpenGl => "opengl",
            Convention::DirectX => "directx",
        }
    }
}

impl fmt::Display for Convention {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Convention {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "opengl" | "gl" => Ok(Convention::OpenGl),
            "directx" | "dx" => Ok(Convention::DirectX),
            _ => Err(format!("unknown convention '{s}' (opengl or directx)")),
        }
    }
}

/// Bits per stored channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Bits {
    /// 8-bit unorm, codes 0..=255.
    #[default]
    Eight,
    /// 16-bit unorm, codes 0..=65535.
    Sixteen,
}

impl Bits {
    /// The largest code, 2^bits - 1.
    pub fn max_code(self) -> u32 {
        match self {
            Bits::Eight => 255,
            Bits::Sixteen => 65535,
        }
    }
}

/// Which components are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Channels {
    /// x, y and z.
    #[default]
    Rgb,
    /// x and y only (BC5-style); z is reconstructed as sqrt(max(0, 1 - x^2 - y^2)).
    Rg,
}

impl FromStr for Channels {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rgb" => Ok(Channels::Rgb),
            "rg" => Ok(Channels::Rg),
            _ => Err(format!("unknown channel layout '{s}' (rgb or rg)")),
        }
    }
}

/// One component in [-1, 1] to an 8-bit code with round to nearest: `floor((v + 1) / 2 * 255 + 1/2)`,
/// computed as `v * 127.5 + 128`. Rust's float-to-integer casts saturate, so out-of-range inputs
/// clamp to 0 or 255 and NaN gives 0: the result is always a valid code.
///
/// A decoded code q gives v = (2q - 255) / 255 and v * 127.5 + 128 = q + 1/2 up to float rounding,
/// which floors back to q: round trips are idempotent.
#[inline]
#[allow(clippy::manual_clamp)] // clamp would keep NaN; max/min map it to 0
pub fn quantize8(v: f32) -> u8 {
    // max/min drop NaN (to 0), so t is in [0, 255]; the saturating `as` casts would be correct
    // too but keep LLVM from vectorising this over a row (a third of the kernel's time).
    let t = (v * 127.5 + 128.0).max(0.0).min(255.0);
    // SAFETY: t is finite and in [0, 255], representable in i32.
    unsafe { t.to_int_unchecked::<i32>() as u8 }
}

/// One component in [-1, 1] to a 16-bit code with round to nearest (as [`quantize8`], max 65535).
#[inline]
#[allow(clippy::manual_clamp)] // clamp would keep NaN; max/min map it to 0
pub fn quantize16(v: f32) -> u16 {
    let t = (v * 32767.5 + 32768.0).max(0.0).min(65535.0);
    // SAFETY: t is finite and in [0, 65535], representable in i32.
    unsafe { t.to_int_unchecked::<i32>() as u16 }
}

/// One component in [-1, 1] to an unorm code with round to nearest, for any `max_code` = 2^bits - 1:
/// `floor(v * max / 2 + max / 2 + 1/2)`, clamped to [0, max] (NaN gives 0). The same arithmetic as
/// [`quantize8`] and [`quantize16`], so the codes agree with them exactly.
#[inline]
#[allow(clippy::manual_clamp)] // clamp would keep NaN; max/min map it to 0
pub fn component_to_code(v: f32, max_code: f32) -> u32 {
    let half = 0.5 * max_code;
    (v * half + (half + 0.5)).max(0.0).min(max_code) as u32
}

/// An unorm code back to a component in [-1, 1]: `2 q / max - 1`.
#[inline]
pub fn code_to_component(q: u32, max_code: f32) -> f32 {
    // Written as (2q - max) / max so that the flat code 128 of 255 is exact.
    (2.0 * q as f32 - max_code) / max_code
}

/// Encodes a unit normal as 8-bit RGB with round to nearest. The flat normal gives (128, 128, 255).
#[inline]
pub fn encode_rgb8(n: Vec3) -> [u8; 3] {
    [quantize8(n.x), quantize8(n.y), quantize8(n.z)]
}

/// Encodes a unit normal as 16-bit RGB with round to nearest.
#[inline]
pub fn encode_rgb16(n: Vec3) -> [u16; 3] {
    [quantize16(n.x), quantize16(n.y), quantize16(n.z)]
}

/// Encodes the x and y of a unit normal as 8-bit RG (z is dropped; reconstruct with [`reconstruct_z`]).
#[inline]
pub fn encode_rg8(n: Vec3) -> [u8; 2] {
    [quantize8(n.x), quantize8(n.y)]
}

/// Encodes the x and y of a unit normal as 16-bit RG.
#[inline]
pub fn encode_rg16(n: Vec3) -> [u16; 2] {
    [quantize16(n.x), quantize16(n.y)]
}

/// `2c - 1` of an integer colour, not normalised.
#[inline]
pub fn unorm_to_vector(codes: [u32; 3], bits: Bits) -> Vec3 {
    let m = bits.max_code() as f32;
    Vec3::new(
        code_to_component(codes[0], m),
        code_to_component(codes[1], m),
        code_to_component(codes[2], m),
    )
}

/// The z of a two-channel normal: `sqrt(max(0, 1 - x^2 - y^2))`, in [0, 1] (conventions.md:
/// reconstructed in [-1, 1] space, never in [0, 1] colour space).
#[inline]
pub fn reconstruct_z(x: f32, y: f32) -> f32 {
    (1.0 - x * x - y * y).max(0.0).sqrt()
}

/// `normalize(v)`, or `None` when `v` has no direction (zero or not finite).
#[inline]
pub fn direction(v: Vec3) -> Option<Vec3> {
    if !v.is_finite() {
        return None;
    }
    let len2 = v.length_squared();
    if len2 > 0.0 && len2.is_finite() {
        Some(v / len2.sqrt())
    } else if v != Vec3::ZERO {
        // Tiny vectors whose square underflows: rescale first.
        let scaled = v / v.abs().max_element();
        Some(scaled.normalize())
    } else {
        None
    }
}

/// How normals are stored in an output file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Storage {
    /// Unsigned normalised integers, round to nearest.
    Unorm(Bits),
    /// 32-bit floats in [-1, 1] (OpenEXR).
    #[default]
    Float,
}

/// Anything that can produce a normal map through a per-texel encoder: the height-to-normal
/// kernel, a procedural pattern, a decoded map. The encoder is a type parameter so each storage
/// format gets its own monomorphised, fused loop.
pub trait NormalSource {
    /// Produces the map, passing each unit normal through `encode`.
    fn produce<T, E>(&self, encode: E) -> crate::Result<crate::Grid<T>>
    where
        T: Copy + Default + Send,
        E: Fn(Vec3) -> T + Sync;

    /// Produces the map as 8-bit RGB with [`encode_rgb8`]. Sources with a faster path for this,
    /// the most common output, override it; the codes must be the same.
    fn produce_rgb8(&self) -> crate::Result<crate::Grid<[u8; 3]>> {
        self.produce(encode_rgb8)
    }
}

/// Produces `source` in the given storage and channel layout, ready to write.
pub fn encode_normal_image(
    source: &impl NormalSource,
    storage: Storage,
    channels: Channels,
) -> crate::Result<crate::io::OutputImage> {
    use crate::io::{OutputImage, Samples};
    fn wrap<const N: usize, T>(
        grid: crate::Grid<[T; N]>,
        wrap: impl FnOnce(Vec<T>) -> Samples,
    ) -> OutputImage {
        let (width, height) = (grid.width(), grid.height());
        OutputImage {
            width,
            height,
            channels: N,
            samples: wrap(grid.into_vec().into_flattened()),
        }
    }
    Ok(match (storage, channels) {
        (Storage::Unorm(Bits::Eight), Channels::Rgb) => {
            wrap(source.produce(encode_rgb8)?, Samples::U8)
        }
        (Storage::Unorm(Bits::Eight), Channels::Rg) => {
            wrap(source.produce(encode_rg8)?, Samples::U8)
        }
        (Storage::Unorm(Bits::Sixteen), Channels::Rgb) => {
            wrap(source.produce(encode_rgb16)?, Samples::U16)
        }
        (Storage::Unorm(Bits::Sixteen), Channels::Rg) => {
            wrap(source.produce(encode_rg16)?, Samples::U16)
        }
        (Storage::Float, Channels::Rgb) => {
            wrap(source.produce(|n: Vec3| n.to_array())?, Samples::F32)
        }
        (Storage::Float, Channels::Rg) => wrap(source.produce(|n: Vec3| [n.x, n.y])?, Samples::F32),
    })
}

/// How a direction becomes integer codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Quantize {
    /// Each component to the nearest code: `q = round((n + 1) / 2 * (2^bits - 1))`
    /// (conventions.md, "Colour encoding"). Keeps the vector's length; worst angle
    /// asin(sqrt(3) / (2^bits - 1)).
    #[default]
    Round,
    /// The code whose *decoded direction* `normalize(2q / max - 1)` is closest to n, searched
    /// along the ray t * n (Kaplanyan, "CryENGINE 3: Reaching the speed of light", SIGGRAPH 2010,
    /// "best fit normals"). The stored vector is shorter than 1, so it is only right for decoders
    /// that renormalise (every engine's `normalize(2c - 1)`); see [`best_fit_codes`].
    BestFit,
}

impl Quantize {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Quantize::Round => "round",
            Quantize::BestFit => "best-fit",
        }
    }
}

impl FromStr for Quantize {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "round" => Ok(Quantize::Round),
            "best-fit" | "bestfit" => Ok(Quantize::BestFit),
            _ => Err(format!("unknown quantizer '{s}' (round or best-fit)")),
        }
    }
}

/// How many scales of the ray t * n [`best_fit_codes`] tries at 8 bits: every odd major
/// component 255, 253, ..., 1 (128 values), i.e. the whole ray.
pub const BEST_FIT_SEARCH_8: u32 = 128;

/// How many scales [`best_fit_codes`] tries at 16 bits: the 64 longest vectors on the ray (major
/// component 65535, 65533, ..., 65409). The whole ray would be 32768 candidates per texel; 64 cut
/// round to nearest's mean error about seven times (0.00066 to 0.00009 degrees) for about the cost
/// of the 8-bit search (the 16-bit search runs in f64), and 16-bit round is already 0.0015 degrees
/// at worst, below what any 8-bit display shows.
pub const BEST_FIT_SEARCH_16: u32 = 64;

/// Best-fit codes for direction `n` with `max_code` = 2^bits - 1 (odd), trying `search` scales.
///
/// In the decoder's space the stored vector is `d / max` with `d = 2q - max`, an integer of the
/// same parity as `max` in [-max, max]. Following Kaplanyan (SIGGRAPH 2010), the codes of shorter
/// vectors t * n (0 < t <= 1) sample directions on differently offset grids, so the search runs
/// along the ray: for each candidate major component `d_m` = max, max - 2, ... (`search` values),
/// the other components are the nearest admissible integers to `d_m n_i / |n_m|`, and the
/// candidate with the smallest sin^2(angle) = |d x n|^2 / |d|^2 wins. The round-to-nearest code
/// is a candidate too, so the angle is never worse than [`Quantize::Round`]'s. Computed in f32 at
/// 8 bits and in f64 above (16-bit candidates differ by less than f32 resolves). A zero or
/// non-finite `n` gets the saturated round-to-nearest code.
pub fn best_fit_codes(n: Vec3, max_code: u32, search: u32) -> [u32; 3] {
    let mf = max_code as f32;
    let round = [
        component_to_code(n.x, mf),
        component_to_code(n.y, mf),
        component_to_code(n.z, mf),
    ];
    match direction(n) {
        None => round,
        // f32 resolves 8-bit angles (|d| <= 255); 16-bit ones need f64.
        Some(n) if max_code <= 255 => best_fit_f32(n.to_array(), max_code, search, round),
        Some(n) => best_fit_f64(n.as_dvec3().to_array(), max_code, search, round),
    }
}

// One search written once for both float widths. The inner loop is branch-free float arithmetic
// over a block of scales so the compiler can vectorise it; the arg-min runs after it.
macro_rules! best_fit_search {
    ($name:ident, $f:ty, $magic:expr) => {
        fn $name(n: [$f; 3], max_code: u32, search: u32, round: [u32; 3]) -> [u32; 3] {
            const BLOCK: usize = 64;
            // Lane offsets 0, 1, ..., 63 as floats, so the block loop has no int-to-float cast
            // (which baseline x86-64 cannot vectorise).
            const LANES: [$f; BLOCK] = {
                let mut lanes = [0.0; BLOCK];
                let mut i = 0;
                while i < BLOCK {
                    lanes[i] = i as $f;
                    i += 1;
                }
                lanes
            };
            let max = max_code as $f;
            let sin2 = |d: [$f; 3]| {
                let c = [
                    d[1] * n[2] - d[2] * n[1],
                    d[2] * n[0] - d[0] * n[2],
                    d[0] * n[1] - d[1] * n[0],
                ];
                let den = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                if den > 0.0 {
                    (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) / den
                } else {
                    // No direction: any candidate beats it.
                    <$f>::INFINITY
                }
            };
            let a = [n[0].abs(), n[1].abs(), n[2].abs()];
            let m = if a[0] >= a[1] && a[0] >= a[2] {
                0
            } else if a[1] >= a[2] {
                1
            } else {
                2
            };
            let (i1, i2) = match m {
                0 => (1, 2),
                1 => (2, 0),
                _ => (0, 1),
            };
            let (nm, n1, n2) = (n[m], n[i1], n[i2]);
            let inv_am = 1.0 / a[m];
            let sign_m: $f = if nm < 0.0 { -1.0 } else { 1.0 };
            // Nearest odd integer to x: 2 round((x - 1) / 2) + 1, rounding by the add-and-subtract
            // of 1.5 * 2^mantissa (exact for |x| <= 65535; no libm floor call).
            let magic: $f = $magic;
            let nearest_odd = |x: $f| 2.0 * (((x - 1.0) * 0.5 + magic) - magic) + 1.0;
            let steps = search.min(max_code.div_ceil(2)) as usize;
            let mut best_err = sin2(round.map(|q| 2.0 * q as $f - max));
            let mut best_k = usize::MAX;
            let mut nums = [0.0 as $f; BLOCK];
            let mut start = 0;
            while start < steps {
                let len = BLOCK.min(steps - start);
                let dm0 = max - 2.0 * start as $f;
                // Always a whole block (a constant trip count vectorises best); candidates past
                // `len` are computed and ignored.
                for j in 0..BLOCK {
                    let dm = dm0 - 2.0 * LANES[j];
                    let s = dm * inv_am;
                    // |s n_i| <= dm <= max, so the nearest odd integer is a valid d.
                    let d1 = nearest_odd(s * n1);
                    let d2 = nearest_odd(s * n2);
                    let d0 = sign_m * dm;
                    // |d x n| with both vectors in the order (major, minor 1, minor 2).
                    let c0 = d1 * n2 - d2 * n1;
                    let c1 = d2 * nm - d0 * n2;
                    let c2 = d0 * n1 - d1 * nm;
                    nums[j] = (c0 * c0 + c1 * c1 + c2 * c2) / (d0 * d0 + d1 * d1 + d2 * d2);
                }
                // The block's smallest sin^2 (a branch-free reduction), then its first index.
                let block_min = nums[..len].iter().fold(<$f>::INFINITY, |a, &b| a.min(b));
                if block_min < best_err {
                    best_err = block_min;
                    best_k = start
                        + nums[..len]
                            .iter()
                            .position(|&e| e == block_min)
                            .unwrap_or(0);
                }
                start += len;
            }
            if best_k == usize::MAX {
                return round;
            }
            let dm = max - 2.0 * best_k as $f;
            let s = dm * inv_am;
            let code = |d: $f| ((d + max) * 0.5) as u32;
            let mut best = [0; 3];
            best[m] = code(sign_m * dm);
            best[i1] = code(nearest_odd(s * n1));
            best[i2] = code(nearest_odd(s * n2));
            best
        }
    };
}
best_fit_search!(best_fit_f32, f32, 12_582_912.0);
best_fit_search!(best_fit_f64, f64, 6_755_399_441_055_744.0);

/// Encodes a direction as 8-bit RGB with the best-fit search along the whole ray
/// ([`best_fit_codes`], [`BEST_FIT_SEARCH_8`]).
#[inline]
pub fn encode_rgb8_best_fit(n: Vec3) -> [u8; 3] {
    best_fit_codes(n, 255, BEST_FIT_SEARCH_8).map(|q| q as u8)
}

/// Encodes a direction as 16-bit RGB with the bounded best-fit search ([`best_fit_codes`],
/// [`BEST_FIT_SEARCH_16`]).
#[inline]
pub fn encode_rgb16_best_fit(n: Vec3) -> [u16; 3] {
    best_fit_codes(n, 65535, BEST_FIT_SEARCH_16).map(|q| q as u16)
}

/// Produces `source` in the given storage, channel layout and quantizer, ready to write.
///
/// [`Quantize::BestFit`] applies to unorm RGB only: a two-channel map's z is reconstructed from x
/// and y, not renormalised, so shortening the vector would tilt it (an error). Float storage
/// ignores the quantizer.
pub fn encode_normal_image_with(
    source: &impl NormalSource,
    storage: Storage,
    channels: Channels,
    quantize: Quantize,
) -> crate::Result<crate::io::OutputImage> {
    use crate::io::{OutputImage, Samples};
    match (quantize, storage, channels) {
        (Quantize::Round, _, _) | (_, Storage::Float, _) => {
            encode_normal_image(source, storage, channels)
        }
        (Quantize::BestFit, Storage::Unorm(_), Channels::Rg) => Err(crate::Error::InvalidOption(
            "best-fit quantization needs rgb channels: a two-channel map's z is reconstructed, \
             not renormalised"
                .into(),
        )),
        (Quantize::BestFit, Storage::Unorm(bits), Channels::Rgb) => {
            let samples = match bits {
                Bits::Eight => {
                    let grid = source.produce(encode_rgb8_best_fit)?;
                    (
                        grid.width(),
                        grid.height(),
                        Samples::U8(grid.into_vec().into_flattened()),
                    )
                }
                Bits::Sixteen => {
                    let grid = source.produce(encode_rgb16_best_fit)?;
                    (
                        grid.width(),
                        grid.height(),
                        Samples::U16(grid.into_vec().into_flattened()),
                    )
                }
            };
            Ok(OutputImage {
                width: samples.0,
                height: samples.1,
                channels: 3,
                samples: samples.2,
            })
        }
    }
}

/// A grid of vectors is its own normal source (each texel passed to the encoder as it is).
impl NormalSource for crate::Grid<Vec3> {
    fn produce<T, E>(&self, encode: E) -> crate::Result<crate::Grid<T>>
    where
        T: Copy + Default + Send,
        E: Fn(Vec3) -> T + Sync,
    {
        use rayon::prelude::*;
        let width = self.width();
        let mut out = vec![T::default(); self.data().len()];
        out.par_chunks_mut(width)
            .zip(self.data().par_chunks(width))
            .for_each(|(o, row)| {
                for (o, &n) in o.iter_mut().zip(row) {
                    *o = encode(n);
                }
            });
        crate::Grid::from_vec(width, self.height(), out)
    }
}

/// The largest number of texel coordinates a [`Defects`] list keeps.
pub const MAX_LISTED: usize = 5;

/// Tolerance on float components outside [-1, 1]: f32 normalisation and half-float storage
/// overshoot by a few ulps (half's is 2^-11 = 0.00049), which is rounding, not a defect.
pub const RANGE_TOLERANCE: f32 = 1e-3;

/// Texels that fail one test: how many, and the first [`MAX_LISTED`] in raster order as (x, y).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Defects {
    /// Number of texels.
    pub count: u64,
    /// The first few, (column, row), in raster order.
    pub first: Vec<(usize, usize)>,
}

impl Defects {
    /// Records texel (x, y); call in raster order.
    #[inline]
    pub fn push(&mut self, x: usize, y: usize) {
        self.count += 1;
        if self.first.len() < MAX_LISTED {
            self.first.push((x, y));
        }
    }

    /// Appends `later`, whose texels all follow this one's in raster order.
    pub fn append(&mut self, later: Defects) {
        self.count += later.count;
        let room = MAX_LISTED.saturating_sub(self.first.len());
        self.first.extend(later.first.into_iter().take(room));
    }

    /// True when no texel failed.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }
}

/// Whether texel vectors of `image` are read as x and y with z reconstructed: always for
/// two-channel images, on request for three- and four-channel ones (an RG map stored as RGB with
/// blue = 0, as bumpbake's PNG and TIFF writers do).
pub fn reads_xy(image: &crate::io::RawImage, reconstruct: bool) -> bool {
    image.channels == 2 || reconstruct
}

/// The stored vector of texel `i`, not normalised: `2q / max - 1` for integer samples
/// (conventions.md, "Colour encoding"), the value itself for float samples (bumpbake's float
/// maps hold n in [-1, 1], as `height2normal` and `decode` write them). With `xy`, z is
/// [`reconstruct_z`] of x and y. Images need at least two channels (check with
/// [`check_normal_layout`]).
#[inline]
pub fn texel_vector(image: &crate::io::RawImage, i: usize, xy: bool) -> Vec3 {
    use crate::io::Samples;
    let c = image.channels;
    let comp = |k: usize| match &image.samples {
        Samples::U8(v) => code_to_component(u32::from(v[i * c + k]), 255.0),
        Samples::U16(v) => code_to_component(u32::from(v[i * c + k]), 65535.0),
        Samples::F32(v) => v[i * c + k],
    };
    let (x, y) = (comp(0), comp(1));
    let z = if xy || c < 3 {
        reconstruct_z(x, y)
    } else {
        comp(2)
    };
    Vec3::new(x, y, z)
}

/// Fails unless `image` has the two, three or four channels a normal map needs.
pub fn check_normal_layout(image: &crate::io::RawImage) -> crate::Result<()> {
    if image.channels < 2 {
        return Err(crate::Error::InvalidOption(format!(
            "a normal map needs two (x, y), three or four channels; this image has {}",
            image.channels
        )));
    }
    Ok(())
}

/// True when a float component lies outside [-1, 1] by more than [`RANGE_TOLERANCE`].
#[inline]
pub fn out_of_range(v: f32) -> bool {
    v.abs() > 1.0 + RANGE_TOLERANCE
}

/// The texels of a normal map that cannot be decoded as they are.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MapScan {
    /// Texels without a direction: a zero or non-finite vector (float inputs only).
    pub degenerate: Defects,
    /// Finite texels with a stored component outside [-1, 1] (float inputs only).
    pub out_of_range: Defects,
}

/// Scans every texel for degenerate and out-of-range vectors (row-parallel; rows merged in
/// order, so the lists are the first texels in raster order whatever the thread count).
pub fn scan_map(image: &crate::io::RawImage, xy: bool) -> MapScan {
    use rayon::prelude::*;
    let width = image.width;
    let float = matches!(image.samples, crate::io::Samples::F32(_));
    let rows: Vec<MapScan> = (0..image.height)
        .into_par_iter()
        .map(|y| {
            let mut scan = MapScan::default();
            for x in 0..width {
                let v = texel_vector(image, y * width + x, xy);
                if direction(v).is_none() {
                    scan.degenerate.push(x, y);
                } else if float && (out_of_range(v.x) || out_of_range(v.y) || out_of_range(v.z)) {
                    scan.out_of_range.push(x, y);
                }
            }
            scan
        })
        .collect();
    rows.into_iter().fold(MapScan::default(), |mut acc, row| {
        acc.degenerate.append(row.degenerate);
        acc.out_of_range.append(row.out_of_range);
        acc
    })
}

/// What to do with texels that have no direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum OnDegenerate {
    /// Refuse the map ([`crate::Error::Degenerate`] names the count and the first texels).
    #[default]
    Fail,
    /// Replace each with the flat normal +Z, and report how many.
    Flat,
}

/// How [`MapReader`] turns stored texels into vectors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct MapOptions {
    /// Convention of the stored map. Default opengl.
    pub from: Convention,
    /// Convention of the vectors produced (green is negated when it differs). Default opengl.
    pub to: Convention,
    /// Negate x. Default off.
    pub invert_x: bool,
    /// Read x and y only and reconstruct z ([`reads_xy`]). Default off.
    pub reconstruct_z: bool,
    /// Produce unit directions `normalize(v)`; otherwise the stored vector `v` itself, so a
    /// re-encode with round to nearest reproduces each code exactly. Default off.
    pub normalize: bool,
    /// Accept float components outside [-1, 1] (only sensible with `normalize`). Default off.
    pub accept_out_of_range: bool,
    /// Degenerate texels: fail, or replace with +Z. Default fail.
    pub on_degenerate: OnDegenerate,
}

/// A decoded normal map as a [`NormalSource`]: the stored vectors, converted between conventions
/// and optionally normalised, for [`encode_normal_image_with`]. Built by [`MapReader::new`],
/// which refuses maps with degenerate or out-of-range texels unless the options accept them, so
/// no NaN ever reaches an encoder.
pub struct MapReader<'a> {
    image: &'a crate::io::RawImage,
    options: MapOptions,
    xy: bool,
    /// What the scan found; `degenerate.count` texels are replaced by +Z when accepted.
    pub scan: MapScan,
}

impl<'a> MapReader<'a> {
    /// Scans `image` (named `path` in errors) and wraps it for encoding.
    pub fn new(
        image: &'a crate::io::RawImage,
        path: &std::path::Path,
        options: MapOptions,
    ) -> crate::Result<Self> {
        check_normal_layout(image).map_err(|e| e.with_path(path))?;
        let xy = reads_xy(image, options.reconstruct_z);
        let scan = scan_map(image, xy);
        if !scan.degenerate.is_empty() && options.on_degenerate == OnDegenerate::Fail {
            return Err(crate::Error::Degenerate {
                path: path.to_owned(),
                count: scan.degenerate.count,
                first: scan.degenerate.first.clone(),
            });
        }
        if !scan.out_of_range.is_empty() && !options.accept_out_of_range {
            return Err(crate::Error::OutOfRange {
                path: path.to_owned(),
                count: scan.out_of_range.count,
                first: scan.out_of_range.first.clone(),
            });
        }
        Ok(MapReader {
            image,
            options,
            xy,
            scan,
        })
    }

    /// The texel vector at index `i` after the options: +Z for a degenerate texel, then the
    /// convention flip and the x inversion.
    #[inline]
    pub fn vector(&self, i: usize) -> Vec3 {
        let v = texel_vector(self.image, i, self.xy);
        let mut v = match direction(v) {
            None => Vec3::Z,
            Some(n) if self.options.normalize => n,
            Some(_) => v,
        };
        if self.options.from != self.options.to {
            v.y = -v.y;
        }
        if self.options.invert_x {
            v.x = -v.x;
        }
        v
    }
}

impl NormalSource for MapReader<'_> {
    fn produce<T, E>(&self, encode: E) -> crate::Result<crate::Grid<T>>
    where
        T: Copy + Default + Send,
        E: Fn(Vec3) -> T + Sync,
    {
        use rayon::prelude::*;
        let width = self.image.width;
        let mut out = vec![T::default(); width * self.image.height];
        out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                *o = encode(self.vector(y * width + x));
            }
        });
        crate::Grid::from_vec(width, self.image.height, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::{Format, RawImage, Samples};

    #[test]
    fn quantize_names_round_trip() {
        for q in [Quantize::Round, Quantize::BestFit] {
            assert_eq!(q.name().parse::<Quantize>(), Ok(q));
        }
        assert!("nearest".parse::<Quantize>().is_err());
    }

    #[test]
    fn best_fit_of_an_axis_has_the_smallest_minor_components() {
        // No code decodes a minor component to exactly 0 (d = 2q - 255 is odd), so the closest
        // direction to an axis has the smallest minor components, d = +-1, on the axis's side.
        for n in [Vec3::X, Vec3::NEG_Y, Vec3::Z] {
            let q = best_fit_codes(n, 255, BEST_FIT_SEARCH_8);
            let d = q.map(|q| 2 * q as i32 - 255);
            let major = n.abs().max_element();
            for (i, &di) in d.iter().enumerate() {
                if n.to_array()[i].abs() == major {
                    assert_eq!(di.signum() as f32, n.to_array()[i].signum());
                } else {
                    assert_eq!(di.abs(), 1);
                }
            }
        }
    }

    #[test]
    fn defects_keep_the_first_texels_in_raster_order() {
        let mut a = Defects::default();
        for x in 0..3 {
            a.push(x, 0);
        }
        let mut b = Defects::default();
        for x in 0..4 {
            b.push(x, 1);
        }
        a.append(b);
        assert_eq!(a.count, 7);
        assert_eq!(a.first, vec![(0, 0), (1, 0), (2, 0), (0, 1), (1, 1)]);
    }

    fn float_map(values: Vec<f32>) -> RawImage {
        RawImage {
            width: values.len() / 3,
            height: 1,
            channels: 3,
            samples: Samples::F32(values),
            format: Format::Exr,
            tags: Default::default(),
        }
    }

    #[test]
    fn map_reader_refuses_or_replaces_degenerate_texels() {
        let image = float_map(vec![0.0, 0.0, 1.0, 0.0, 0.0, 0.0, f32::NAN, 0.0, 1.0]);
        let path = std::path::Path::new("m.exr");
        match MapReader::new(&image, path, MapOptions::default()) {
            Err(crate::Error::Degenerate { count, first, .. }) => {
                assert_eq!((count, first), (2, vec![(1, 0), (2, 0)]));
            }
            _ => panic!("degenerate texels must be refused"),
        }
        let options = MapOptions {
            on_degenerate: OnDegenerate::Flat,
            ..MapOptions::default()
        };
        let reader = MapReader::new(&image, path, options).unwrap();
        assert_eq!(reader.scan.degenerate.count, 2);
        assert_eq!(reader.vector(1), Vec3::Z);
        assert_eq!(reader.vector(2), Vec3::Z);
    }

    #[test]
    fn map_reader_refuses_out_of_range_unless_accepted() {
        let image = float_map(vec![0.0, 0.0, 1.0005, 2.0, 0.0, 0.0]);
        let path = std::path::Path::new("m.exr");
        // 1.0005 is rounding (within RANGE_TOLERANCE); 2.0 is a defect.
        match MapReader::new(&image, path, MapOptions::default()) {
            Err(crate::Error::OutOfRange { count, first, .. }) => {
                assert_eq!((count, first), (1, vec![(1, 0)]));
            }
            _ => panic!("out-of-range texels must be refused"),
        }
        let options = MapOptions {
            normalize: true,
            accept_out_of_range: true,
            ..MapOptions::default()
        };
        let reader = MapReader::new(&image, path, options).unwrap();
        assert_eq!(reader.vector(1), Vec3::X);
    }

    #[test]
    fn best_fit_refuses_two_channel_output() {
        let grid = crate::Grid::from_vec(1, 1, vec![Vec3::Z]).unwrap();
        let result = encode_normal_image_with(
            &grid,
            Storage::Unorm(Bits::Eight),
            Channels::Rg,
            Quantize::BestFit,
        );
        assert!(matches!(result, Err(crate::Error::InvalidOption(_))));
    }
}
