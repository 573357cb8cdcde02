//! How a direction becomes integer codes: round to nearest, or the best-fit search along the
//! ray t * n (Kaplanyan, "CryENGINE 3: Reaching the speed of light", SIGGRAPH 2010).

use std::fmt;
use std::str::FromStr;

use glam::Vec3;

use super::{component_to_code, direction};

/// How a direction becomes integer codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Quantize {
    /// Each component to the nearest code: `q = round((n + 1) / 2 * (2^bits - 1))`
    /// (`docs/conventions.md`, "Colour encoding"). Keeps the vector's length; worst angle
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
            "best-fit" => Ok(Quantize::BestFit),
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

impl fmt::Display for Quantize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
