//! Procedural bump patterns: height fields with closed-form gradients, the lecture's fourth
//! technique ("procedural normal mapping").
//!
//! A [`Pattern`] is a value that gives its height `h(u, v)` in [0, 1] and its exact gradient
//! `(dh/du, dh/dv)` at any texture coordinate, so a normal map can be written with no finite
//! differences at all, and tests and other commands can use the patterns as exact references at
//! any resolution.
//!
//! # Units (`docs/conventions.md`)
//! Texture coordinates: u grows to the right, v grows up the picture; the texel at column `col`,
//! row `row` of a `W` x `H` map has its centre at `u = (col + 0.5) / W`, `v = 1 - (row + 0.5) / H`.
//! Strength `S` is, as in `height2normal`, the rise of the full [0, 1] height range in texels of the
//! output map: the surface is `f = S h` in texel units, `x = u W`, `y_up = v H`, so
//!
//! `n = normalize(-S/W dh/du, -S/H dh/dv, 1)` (opengl; directx negates y only).
//!
//! The height map written by [`sample_heights`] is `h` itself (no min/max rescaling: each pattern's
//! range [0, 1] is known in closed form), so `height2normal --strength S` on it approximates the
//! same normal map, up to the stencil's truncation error.
//!
//! Every pattern repeats with period 1 in u and in v (tiles seamlessly) when its frequencies are
//! integers; the integer-only ones take `u32`.

use glam::Vec3;
use rayon::prelude::*;

use crate::codec::Convention;
use crate::error::{Error, Result};
use crate::heights::normal_from_slopes;
use crate::image::{Grid, HeightMap};

use std::f64::consts::{PI, TAU};

/// The lecture's grid of round bumps (its procedural bump shader, `BumpDensity`, `BumpSize`).
///
/// With `c = D (u, v)`, `p = fract(c) - 0.5`, `d = |p|^2`, the lecture's normal is
/// `(p.x, p.y, 1) / sqrt(d + 1)` inside `d < B` and `(0, 0, 1)` outside. That is exactly the normal
/// of the height field, measured in cell units (one cell = `1/D` of the texture),
///
/// `z(c) = (B - d) / 2` inside, `0` outside (so `-dz/dc = p`),
///
/// a paraboloid cap of height `B / 2` cells, continuous at the rim `d = B` with a slope jump there.
/// bumpbake stores it normalised, `h = (B - d) / B` (1 at the centre, 0 on and outside the rim), so
/// `dh/du = -2 D p.x / B`, `dh/dv = -2 D p.y / B`. A cell is `W / D` texels wide, so the lecture's
/// relief `B / 2` cells is `S_lecture = B W / (2 D)` texels: with that strength (the default) the
/// normals are the lecture's texel for texel on square maps. On a `W != H` map the lecture's cells
/// are not square in texels and its normals are the gradient of no height field on square texels;
/// bumpbake keeps the x slopes the lecture's and scales the y slopes by `W / H`.
#[derive(Clone, Debug, PartialEq)]
pub struct Bumps {
    /// D, the lecture's BumpDensity: cells per texture width and height. Default 16. Tiles when integer.
    pub density: f64,
    /// B, the lecture's BumpSize: the rim is `d = B` (radius `sqrt(B)` cells). Default 0.15, at most 0.5.
    pub bump_size: f64,
}

impl Default for Bumps {
    fn default() -> Self {
        Bumps {
            density: 16.0,
            bump_size: 0.15,
        }
    }
}

/// An egg-crate of sines: `h = (1 + sin(2 pi fx u) sin(2 pi fy v)) / 2`, so the issue's
/// `a sin(2 pi fx u) sin(2 pi fy v)` with `a = S / 2` texels. Smooth everywhere.
#[derive(Clone, Debug, PartialEq)]
pub struct Sine {
    /// Periods across the width. Default 4.
    pub fx: u32,
    /// Periods across the height. Default 4.
    pub fy: u32,
}

impl Default for Sine {
    fn default() -> Self {
        Sine { fx: 4, fy: 4 }
    }
}

/// A grid of spherical caps (domes), or their negatives (dimples).
///
/// In cell units (`p = fract(D (u, v)) - 0.5`, `d = |p|^2`) a sphere of radius `R` cut at the rim
/// radius `r <= R` stands `z(p) = sqrt(R^2 - d) - sqrt(R^2 - r^2)` above the plane inside `d < r^2`,
/// with `z_max = R - sqrt(R^2 - r^2)`. Normalised `h = z / z_max` (dimples: `h = 1 - z / z_max`), so
/// `dh/du = -D p.x / (z_max sqrt(R^2 - d))` (dimples: the negative). With the default strength
/// `S = z_max W / D` texels the normals are those of a true sphere (on square maps).
#[derive(Clone, Debug, PartialEq)]
pub struct Domes {
    /// Cells per texture width and height. Default 8. Tiles when integer.
    pub density: f64,
    /// Rim radius r in cell units. Default 0.4, at most 0.5 (caps stay inside their cell).
    pub radius: f64,
    /// Sphere radius R in cell units, `R >= r`. Default 0.5 (rim slope r / sqrt(R^2 - r^2) = 4/3).
    pub sphere_radius: f64,
    /// Dimples (holes) instead of domes. Default false.
    pub dimples: bool,
}

impl Default for Domes {
    fn default() -> Self {
        Domes {
            density: 8.0,
            radius: 0.4,
            sphere_radius: 0.5,
            dimples: false,
        }
    }
}

/// Running-bond brickwork with bevelled mortar.
///
/// Row `k = floor(R v)` (R = `rows`) is shifted by half a brick when k is odd:
/// `a = fract(C u + (k mod 2) / 2)`, `b = fract(R v)`. The distance to the nearest brick edge, in
/// uv units, is `e = min(min(a, 1 - a) / C, min(b, 1 - b) / R)`. With the mortar half-width
/// `m = mortar / (2 R)` and the bevel width `w = bevel / R` (both given as fractions of the brick
/// height), `t = clamp((e - m) / w, 0, 1)` and `h = 3 t^2 - 2 t^3` (smoothstep: 0 in the mortar,
/// 1 on the brick face, slope continuous at both ends of the bevel). `dh/de = 6 t (1 - t) / w`,
/// and `de/du = +-1` or `de/dv = +-1` on whichever edge is nearest. The slope is discontinuous on the
/// mitre lines where the nearest edge changes (the bevel's corners). Tiles when `rows` is even.
#[derive(Clone, Debug, PartialEq)]
pub struct Bricks {
    /// C: bricks per row across the texture. Default 4.
    pub columns: u32,
    /// R: brick rows up the texture, even so that the offset rows tile. Default 8.
    pub rows: u32,
    /// Mortar joint width as a fraction of the brick height. Default 0.1.
    pub mortar: f64,
    /// Bevel width as a fraction of the brick height. Default 0.15.
    pub bevel: f64,
}

impl Default for Bricks {
    fn default() -> Self {
        Bricks {
            columns: 4,
            rows: 8,
            mortar: 0.1,
            bevel: 0.15,
        }
    }
}

/// Tileable gradient noise (Perlin 2002, "Improving noise": quintic fade), summed over octaves.
///
/// Octave k has period `P_k = F 2^k` lattice cells across the texture and amplitude `g^k`. Its
/// value at lattice coordinates `(x, y) = P_k (u, v)` is the fade-weighted blend of the four
/// corner terms `G_ij . (x - i, y - j)` with unit gradients `G_ij` drawn from a hash of
/// `(i mod P_k, j mod P_k, k, seed)` (the modulus makes it tile), fade `s(t) = 6t^5 - 15t^4 + 10t^3`.
/// Its derivative is differentiated in closed form (product rule through the fade). With unit
/// gradients a 2-D Perlin octave lies in [-sqrt(1/2), sqrt(1/2)], so
/// `h = 1/2 + sum_k g^k n_k / (sqrt(2) sum_k g^k)` lies in [0, 1]. Within one lattice cell of every
/// octave the height is a polynomial of degree at most 6 along each axis; across lattice lines it is
/// C2 (the quintic fade's second derivative vanishes at the ends).
#[derive(Clone, Debug, PartialEq)]
pub struct Noise {
    /// F: lattice cells across the texture for the first octave. Default 8.
    pub frequency: u32,
    /// Number of octaves, 1 to 16. Default 4.
    pub octaves: u32,
    /// g: amplitude ratio between successive octaves. Default 0.5.
    pub gain: f64,
    /// Seed of the gradient hash: the same seed gives the same map. Default 0.
    pub seed: u64,
}

impl Default for Noise {
    fn default() -> Self {
        Noise {
            frequency: 8,
            octaves: 4,
            gain: 0.5,
            seed: 0,
        }
    }
}

/// A procedural height pattern with an exact gradient.
#[derive(Clone, Debug, PartialEq)]
pub enum Pattern {
    /// The lecture's round bumps.
    Bumps(Bumps),
    /// Product of sines.
    Sine(Sine),
    /// Spherical caps or dimples.
    Domes(Domes),
    /// Offset bricks with bevelled mortar.
    Bricks(Bricks),
    /// Tileable gradient noise.
    Noise(Noise),
}

/// Height in [0, 1] and its gradient `(dh/du, dh/dv)` at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// h.
    pub height: f64,
    /// dh/du (u toward the right).
    pub du: f64,
    /// dh/dv (v up the picture).
    pub dv: f64,
}

impl Pattern {
    /// The name used on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            Pattern::Bumps(_) => "bumps",
            Pattern::Sine(_) => "sine",
            Pattern::Domes(d) if d.dimples => "dimples",
            Pattern::Domes(_) => "domes",
            Pattern::Bricks(_) => "bricks",
            Pattern::Noise(_) => "noise",
        }
    }

    /// Checks every parameter.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::InvalidOption(msg));
        let positive = |name: &'static str, x: f64| -> Result<()> {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid_value(
                    name,
                    format!("must be a finite number > 0, got {x}"),
                ))
            }
        };
        match self {
            Pattern::Bumps(b) => {
                positive("density", b.density)?;
                positive("bump-size", b.bump_size)?;
                if b.bump_size > 0.5 {
                    return Err(Error::invalid_value(
                        "bump-size",
                        format!(
                            "must be at most 0.5 (d = |p|^2 never exceeds 0.5), got {}",
                            b.bump_size
                        ),
                    ));
                }
            }
            Pattern::Sine(s) => {
                if s.fx == 0 || s.fy == 0 {
                    return bad("sine frequencies must be at least 1".into());
                }
            }
            Pattern::Domes(d) => {
                positive("density", d.density)?;
                positive("radius", d.radius)?;
                positive("sphere-radius", d.sphere_radius)?;
                if d.radius > 0.5 {
                    return Err(Error::invalid_value(
                        "radius",
                        format!("must be at most 0.5 cell, got {}", d.radius),
                    ));
                }
                if d.sphere_radius < d.radius {
                    return Err(Error::invalid_value(
                        "sphere-radius",
                        format!(
                            "({}) must be at least `radius` ({})",
                            d.sphere_radius, d.radius
                        ),
                    ));
                }
            }
            Pattern::Bricks(b) => {
                if b.columns == 0 {
                    return Err(Error::invalid_value("columns", "must be at least 1"));
                }
                if b.rows == 0 || b.rows % 2 != 0 {
                    return Err(Error::invalid_value(
                        "rows",
                        format!(
                            "must be even (offset rows tile only in pairs), got {}",
                            b.rows
                        ),
                    ));
                }
                if !(b.mortar.is_finite() && b.mortar >= 0.0) {
                    return Err(Error::invalid_value(
                        "mortar",
                        format!("must be >= 0, got {}", b.mortar),
                    ));
                }
                positive("bevel", b.bevel)?;
                if b.mortar / 2.0 + b.bevel > 0.5 {
                    return Err(Error::invalid_value(
                        "mortar",
                        format!(
                            "/ 2 + `bevel` must be at most 0.5 brick height, got {}",
                            b.mortar / 2.0 + b.bevel
                        ),
                    ));
                }
            }
            Pattern::Noise(n) => {
                if n.frequency == 0 {
                    return Err(Error::invalid_value("frequency", "must be at least 1"));
                }
                if !(1..=16).contains(&n.octaves) {
                    return Err(Error::invalid_value(
                        "octaves",
                        format!("must be 1 to 16, got {}", n.octaves),
                    ));
                }
                if u64::from(n.frequency) << (n.octaves - 1) > 1 << 24 {
                    return Err(Error::invalid_value(
                        "frequency",
                        "* 2^(`octaves` - 1) must be at most 2^24",
                    ));
                }
                positive("gain", n.gain)?;
                // The octave sum runs in f64: the largest amplitude, gain^(octaves - 1), times the
                // largest slope factor (the period, times a margin of 16 over the gradient
                // noise's steepest slope) and the sum of amplitudes must stay finite, or every
                // texel would be NaN.
                let top = n.gain.powi(n.octaves as i32 - 1);
                let period = f64::from(n.frequency) * 2f64.powi(n.octaves as i32 - 1);
                let total: f64 = (0..n.octaves).map(|k| n.gain.powi(k as i32)).sum();
                if !((top * period * 16.0).is_finite() && total.is_finite()) {
                    return Err(Error::invalid_value(
                        "gain",
                        format!(
                            "^(`octaves` - 1) = {top:e} overflows double precision; lower `gain` \
                             or `octaves`"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The strength used when none is given, for a `width` x `height` map: the pattern's natural
    /// relief, proportional to the width so that the look does not depend on the resolution.
    ///
    /// - bumps: `B W / (2 D)`, the lecture's normals exactly (see [`Bumps`]);
    /// - sine: `min(W / fx, H / fy) / pi`, the steepest slope is 1 (45 degrees);
    /// - domes, dimples: `z_max W / D`, true spheres (see [`Domes`]);
    /// - bricks: `bevel H / (1.5 R)`, the bevel's steepest slope (smoothstep' = 1.5) is 1;
    /// - noise: `W / (2 F)`, half a first-octave lattice cell.
    pub fn default_strength(&self, width: usize, height: usize) -> f64 {
        let (w, h) = (width as f64, height as f64);
        match self {
            Pattern::Bumps(b) => b.bump_size * w / (2.0 * b.density),
            Pattern::Sine(s) => (w / f64::from(s.fx)).min(h / f64::from(s.fy)) / PI,
            Pattern::Domes(d) => d.cap_height() * w / d.density,
            Pattern::Bricks(b) => b.bevel * h / (1.5 * f64::from(b.rows)),
            Pattern::Noise(n) => w / (2.0 * f64::from(n.frequency)),
        }
    }

    /// Height in [0, 1] and gradient at texture coordinates (u, v) (any real values; period 1).
    pub fn sample(&self, u: f64, v: f64) -> Sample {
        match self {
            Pattern::Bumps(b) => b.sample(u, v),
            Pattern::Sine(s) => s.sample(u, v),
            Pattern::Domes(d) => d.sample(u, v),
            Pattern::Bricks(b) => b.sample(u, v),
            Pattern::Noise(n) => n.sample(u, v),
        }
    }

    /// Height in [0, 1] at (u, v).
    pub fn height(&self, u: f64, v: f64) -> f64 {
        self.sample(u, v).height
    }

    /// Gradient `(dh/du, dh/dv)` at (u, v).
    pub fn gradient(&self, u: f64, v: f64) -> (f64, f64) {
        let s = self.sample(u, v);
        (s.du, s.dv)
    }

    /// The unit normal at (u, v) of `f = S h` on a `width` x `height` map (`docs/conventions.md`, "From height to normal"):
    /// `normalize(-S/W dh/du, -S/H dh/dv, 1)`, y negated for directx.
    pub fn normal(&self, u: f64, v: f64, scale: &NormalScale) -> Vec3 {
        scale.normal(self.sample(u, v))
    }
}

/// The factors from a pattern's gradient to the normal's slopes on one map: `-S / W`, `-S / H`,
/// with the convention's sign on y.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalScale {
    /// Multiplies dh/du.
    pub kx: f64,
    /// Multiplies dh/dv.
    pub ky: f64,
}

impl NormalScale {
    /// The factors for strength `strength` (texels) on a `width` x `height` map.
    pub fn new(strength: f64, width: usize, height: usize, convention: Convention) -> NormalScale {
        let ky = -strength / height as f64;
        NormalScale {
            kx: -strength / width as f64,
            ky: match convention {
                Convention::OpenGl => ky,
                Convention::DirectX => -ky,
            },
        }
    }

    /// The unit normal `(a, b, 1) / sqrt(a^2 + b^2 + 1)` with `a = kx dh/du`, `b = ky dh/dv`, in f64.
    #[inline]
    pub fn normal(&self, s: Sample) -> Vec3 {
        normal_f64(self.kx * s.du, self.ky * s.dv).as_vec3()
    }
}

#[inline]
fn normal_f64(a: f64, b: f64) -> glam::DVec3 {
    let len2 = a * a + b * b + 1.0;
    if len2.is_finite() {
        let inv = 1.0 / len2.sqrt();
        glam::DVec3::new(a * inv, b * inv, inv)
    } else {
        // Huge or infinite slopes: the f32 path keeps the direction.
        normal_from_slopes(a as f32, b as f32).as_dvec3()
    }
}

/// `x - floor(x)`, the lecture's `fract`.
#[inline]
fn fract(x: f64) -> f64 {
    x - x.floor()
}

impl Bumps {
    fn sample(&self, u: f64, v: f64) -> Sample {
        let (px, py) = (fract(self.density * u) - 0.5, fract(self.density * v) - 0.5);
        let d = px * px + py * py;
        if d < self.bump_size {
            let k = -2.0 * self.density / self.bump_size;
            Sample {
                height: (self.bump_size - d) / self.bump_size,
                du: k * px,
                dv: k * py,
            }
        } else {
            FLAT_ZERO
        }
    }
}

const FLAT_ZERO: Sample = Sample {
    height: 0.0,
    du: 0.0,
    dv: 0.0,
};

impl Sine {
    fn sample(&self, u: f64, v: f64) -> Sample {
        let (wx, wy) = (TAU * f64::from(self.fx), TAU * f64::from(self.fy));
        let (sx, cx) = (wx * u).sin_cos();
        let (sy, cy) = (wy * v).sin_cos();
        Sample {
            height: 0.5 + 0.5 * sx * sy,
            du: 0.5 * wx * cx * sy,
            dv: 0.5 * wy * sx * cy,
        }
    }
}

impl Domes {
    /// `z_max = R - sqrt(R^2 - r^2)` in cell units.
    fn cap_height(&self) -> f64 {
        let r2 = self.sphere_radius * self.sphere_radius;
        self.sphere_radius - (r2 - self.radius * self.radius).max(0.0).sqrt()
    }

    fn sample(&self, u: f64, v: f64) -> Sample {
        let (px, py) = (fract(self.density * u) - 0.5, fract(self.density * v) - 0.5);
        let d = px * px + py * py;
        let r2 = self.sphere_radius * self.sphere_radius;
        let zmax = self.cap_height();
        let sign = if self.dimples { -1.0 } else { 1.0 };
        let base = if self.dimples { 1.0 } else { 0.0 };
        if d < self.radius * self.radius {
            let root = (r2 - d).sqrt();
            let z = root - (r2 - self.radius * self.radius).max(0.0).sqrt();
            let k = -sign * self.density / (zmax * root);
            Sample {
                height: base + sign * z / zmax,
                du: k * px,
                dv: k * py,
            }
        } else {
            Sample {
                height: base,
                du: 0.0,
                dv: 0.0,
            }
        }
    }
}

impl Bricks {
    fn sample(&self, u: f64, v: f64) -> Sample {
        let (c, r) = (f64::from(self.columns), f64::from(self.rows));
        let row = (r * v).floor();
        let shift = if row.rem_euclid(2.0) == 1.0 { 0.5 } else { 0.0 };
        let a = fract(c * u + shift);
        let b = fract(r * v);
        // Distance to the nearest vertical / horizontal edge in uv units, and its derivative.
        let (ex, gx) = if a < 0.5 {
            (a / c, 1.0)
        } else {
            ((1.0 - a) / c, -1.0)
        };
        let (ey, gy) = if b < 0.5 {
            (b / r, 1.0)
        } else {
            ((1.0 - b) / r, -1.0)
        };
        let (e, de_du, de_dv) = if ex <= ey {
            (ex, gx, 0.0)
        } else {
            (ey, 0.0, gy)
        };
        let m = self.mortar / (2.0 * r);
        let w = self.bevel / r;
        let t = (e - m) / w;
        if t <= 0.0 {
            FLAT_ZERO
        } else if t >= 1.0 {
            Sample {
                height: 1.0,
                du: 0.0,
                dv: 0.0,
            }
        } else {
            let dh_de = 6.0 * t * (1.0 - t) / w;
            Sample {
                height: t * t * (3.0 - 2.0 * t),
                du: dh_de * de_du,
                dv: dh_de * de_dv,
            }
        }
    }
}

/// The splitmix64 finaliser (Steele, Lea, Flood 2014): a bijective 64-bit mix.
#[inline]
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The 256 unit vectors `(cos 2 pi k / 256, sin 2 pi k / 256)`, computed once (trigonometry per
/// lattice corner would dominate the noise's cost).
fn gradient_table() -> &'static [(f64, f64); 256] {
    static TABLE: std::sync::OnceLock<[(f64, f64); 256]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        std::array::from_fn(|k| {
            let (s, c) = (TAU * k as f64 / 256.0).sin_cos();
            (c, s)
        })
    })
}

impl Noise {
    /// The unit gradient of lattice point (i, j) (already reduced modulo the period) of `octave`:
    /// one of 256 directions `2 pi k / 256`, k from a hash of the point, the octave and the seed.
    #[inline]
    fn lattice_gradient(&self, i: u64, j: u64, octave: u32) -> (f64, f64) {
        // i, j < 2^24 and octave < 16 (validated), so the packed word is unique per corner.
        let corner = (u64::from(octave) << 48) | (i << 24) | j;
        let key = mix64(mix64(self.seed) ^ corner);
        gradient_table()[(key >> 56) as usize]
    }

    /// One octave with period `period` cells: value and derivatives in lattice units.
    fn octave(&self, x: f64, y: f64, period: u64, octave: u32) -> (f64, f64, f64) {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let p = period as i64;
        let i0 = (x0 as i64).rem_euclid(p) as u64;
        let j0 = (y0 as i64).rem_euclid(p) as u64;
        let (i1, j1) = ((i0 + 1) % period, (j0 + 1) % period);
        let g00 = self.lattice_gradient(i0, j0, octave);
        let g10 = self.lattice_gradient(i1, j0, octave);
        let g01 = self.lattice_gradient(i0, j1, octave);
        let g11 = self.lattice_gradient(i1, j1, octave);
        let a = g00.0 * fx + g00.1 * fy;
        let b = g10.0 * (fx - 1.0) + g10.1 * fy;
        let c = g01.0 * fx + g01.1 * (fy - 1.0);
        let d = g11.0 * (fx - 1.0) + g11.1 * (fy - 1.0);
        let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
        let dfade = |t: f64| 30.0 * t * t * (t * (t - 2.0) + 1.0);
        let (su, sv) = (fade(fx), fade(fy));
        let (dsu, dsv) = (dfade(fx), dfade(fy));
        let k = a - b - c + d;
        let value = a + su * (b - a) + sv * (c - a) + su * sv * k;
        // d/dx of the corner terms is the gradients' x components, blended the same way.
        let kx = g00.0 - g10.0 - g01.0 + g11.0;
        let ky = g00.1 - g10.1 - g01.1 + g11.1;
        let dx = g00.0
            + su * (g10.0 - g00.0)
            + sv * (g01.0 - g00.0)
            + su * sv * kx
            + dsu * ((b - a) + sv * k);
        let dy = g00.1
            + su * (g10.1 - g00.1)
            + sv * (g01.1 - g00.1)
            + su * sv * ky
            + dsv * ((c - a) + su * k);
        (value, dx, dy)
    }

    fn sample(&self, u: f64, v: f64) -> Sample {
        let (mut h, mut du, mut dv, mut total) = (0.0, 0.0, 0.0, 0.0);
        let mut amplitude = 1.0;
        for k in 0..self.octaves {
            let period = u64::from(self.frequency) << k;
            let pf = period as f64;
            let (n, nx, ny) = self.octave(u * pf, v * pf, period, k);
            h += amplitude * n;
            du += amplitude * pf * nx;
            dv += amplitude * pf * ny;
            total += amplitude;
            amplitude *= self.gain;
        }
        let norm = 1.0 / (std::f64::consts::SQRT_2 * total);
        Sample {
            height: 0.5 + h * norm,
            du: du * norm,
            dv: dv * norm,
        }
    }
}

/// How a pattern is sampled onto a normal map.
#[derive(Clone, Debug, PartialEq)]
pub struct PatternOptions {
    /// S, texels (see the module docs). `None`: [`Pattern::default_strength`].
    pub strength: Option<f64>,
    /// Direction of +Y. Default opengl.
    pub convention: Convention,
    /// K: K x K samples per texel at `((i + 0.5) / K, (j + 0.5) / K)` inside it; their unit normals
    /// are summed and the sum normalised (the mean direction). Default 1 (the texel centre only).
    pub supersample: u32,
}

impl Default for PatternOptions {
    fn default() -> Self {
        PatternOptions {
            strength: None,
            convention: Convention::OpenGl,
            supersample: 1,
        }
    }
}

impl PatternOptions {
    /// The strength on a `width` x `height` map.
    pub fn strength_for(&self, pattern: &Pattern, width: usize, height: usize) -> f64 {
        self.strength
            .unwrap_or_else(|| pattern.default_strength(width, height))
    }

    /// Checks the options.
    pub fn validate(&self) -> Result<()> {
        if let Some(s) = self.strength {
            if !(s.is_finite() && s >= 0.0) {
                return Err(Error::invalid_value(
                    "strength",
                    format!("must be a finite number >= 0, got {s}"),
                ));
            }
        }
        if !(1..=16).contains(&self.supersample) {
            return Err(Error::invalid_value(
                "supersample",
                format!("must be 1 to 16, got {}", self.supersample),
            ));
        }
        Ok(())
    }
}

/// Texture coordinates of a point `(fx, fy)` texels from the top-left corner of a `width` x
/// `height` map: `u = fx / W`, `v = 1 - fy / H` (a texel centre is at `fx = col + 0.5`).
#[inline]
pub fn texel_uv(fx: f64, fy: f64, width: usize, height: usize) -> (f64, f64) {
    (fx / width as f64, 1.0 - fy / height as f64)
}

fn check_size(width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(Error::InvalidOption(format!(
            "a map must have at least one texel, got {width} x {height}"
        )));
    }
    if width.checked_mul(height).is_none() {
        return Err(Error::InvalidOption(format!(
            "map size {width} x {height} overflows"
        )));
    }
    Ok(())
}

/// The most pattern evaluations one map may take: texels x `supersample`^2 samples, each
/// costing one evaluation, or one per octave for noise. 2^31 is about half a minute of noise on
/// this project's 2-core machine (65 million octave evaluations a second); larger requests are
/// refused up front rather than left to run for minutes.
pub const SAMPLE_BUDGET: u64 = 1 << 31;

/// The pattern evaluations [`sample_normals`] makes for a `width` x `height` map (saturating).
pub fn sample_work(
    pattern: &Pattern,
    width: usize,
    height: usize,
    options: &PatternOptions,
) -> u64 {
    let per_sample = match pattern {
        Pattern::Noise(n) => u64::from(n.octaves),
        _ => 1,
    };
    let k = u64::from(options.supersample);
    (width as u64)
        .saturating_mul(height as u64)
        .saturating_mul(k * k)
        .saturating_mul(per_sample)
}

/// Fails when [`sample_work`] is above [`SAMPLE_BUDGET`], naming the options that set it.
pub fn check_budget(
    pattern: &Pattern,
    width: usize,
    height: usize,
    options: &PatternOptions,
) -> Result<()> {
    let work = sample_work(pattern, width, height, options);
    if work > SAMPLE_BUDGET {
        return Err(Error::invalid_value(
            "supersample",
            format!(
                "{k} x {k} on a {width} x {height} map needs {work} pattern evaluations{octaves}, \
                 above the budget of {SAMPLE_BUDGET}: lower `supersample` or `size`{more}",
                k = options.supersample,
                octaves = if matches!(pattern, Pattern::Noise(_)) {
                    " (one per octave)"
                } else {
                    ""
                },
                more = if matches!(pattern, Pattern::Noise(_)) {
                    ", or `octaves`"
                } else {
                    ""
                },
            ),
        ));
    }
    Ok(())
}

/// Samples `pattern`'s normal map onto a `width` x `height` grid, passing each unit normal through
/// `encode`. Rows run in parallel; every texel is a pure function of its position, so the result
/// does not depend on the thread count.
pub fn sample_normals<T, E>(
    pattern: &Pattern,
    width: usize,
    height: usize,
    options: &PatternOptions,
    encode: E,
) -> Result<Grid<T>>
where
    T: Copy + Default + Send,
    E: Fn(Vec3) -> T + Sync,
{
    pattern.validate()?;
    options.validate()?;
    check_size(width, height)?;
    check_budget(pattern, width, height, options)?;
    let strength = options.strength_for(pattern, width, height);
    let scale = NormalScale::new(strength, width, height, options.convention);
    let k = options.supersample as usize;
    let mut out = vec![T::default(); width * height];
    out.par_chunks_mut(width)
        .enumerate()
        .for_each(|(row, out_row)| {
            for (col, o) in out_row.iter_mut().enumerate() {
                let n = if k == 1 {
                    let (u, v) = texel_uv(col as f64 + 0.5, row as f64 + 0.5, width, height);
                    scale.normal(pattern.sample(u, v))
                } else {
                    // Sum in a fixed order, in f64, then normalise: the mean direction.
                    let mut sum = glam::DVec3::ZERO;
                    for j in 0..k {
                        for i in 0..k {
                            let (u, v) = texel_uv(
                                col as f64 + (i as f64 + 0.5) / k as f64,
                                row as f64 + (j as f64 + 0.5) / k as f64,
                                width,
                                height,
                            );
                            let s = pattern.sample(u, v);
                            sum += normal_f64(scale.kx * s.du, scale.ky * s.dv);
                        }
                    }
                    // Unit vectors in the upper hemisphere never sum to zero.
                    sum.normalize().as_vec3()
                };
                *o = encode(n);
            }
        });
    Grid::from_vec(width, height, out)
}

/// Samples `pattern`'s height `h` in [0, 1] at the texel centres of a `width` x `height` grid.
/// `height2normal --strength S` on this map approximates [`sample_normals`] with strength S.
pub fn sample_heights(pattern: &Pattern, width: usize, height: usize) -> Result<HeightMap> {
    pattern.validate()?;
    check_size(width, height)?;
    let mut out = vec![0.0f32; width * height];
    out.par_chunks_mut(width)
        .enumerate()
        .for_each(|(row, out_row)| {
            for (col, o) in out_row.iter_mut().enumerate() {
                let (u, v) = texel_uv(col as f64 + 0.5, row as f64 + 0.5, width, height);
                *o = pattern.height(u, v) as f32;
            }
        });
    Grid::from_vec(width, height, out)
}

/// A pattern sampled onto a grid, as a [`crate::codec::NormalSource`] for
/// [`crate::codec::encode_normal_image`].
pub struct PatternNormals<'a> {
    /// The pattern.
    pub pattern: &'a Pattern,
    /// Output width in texels.
    pub width: usize,
    /// Output height in texels.
    pub height: usize,
    /// Sampling options.
    pub options: &'a PatternOptions,
}

impl crate::codec::NormalSource for PatternNormals<'_> {
    fn produce<T, E>(&self, encode: E) -> Result<Grid<T>>
    where
        T: Copy + Default + Send,
        E: Fn(Vec3) -> T + Sync,
    {
        sample_normals(self.pattern, self.width, self.height, self.options, encode)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sixth-order central difference of `f` at `x` with step `s` (error s^6 f^(7) / 140).
    fn d6(f: impl Fn(f64) -> f64, x: f64, s: f64) -> f64 {
        (45.0 * (f(x + s) - f(x - s)) - 9.0 * (f(x + 2.0 * s) - f(x - 2.0 * s))
            + (f(x + 3.0 * s) - f(x - 3.0 * s)))
            / (60.0 * s)
    }

    #[test]
    fn sine_gradient_matches_difference() {
        let p = Pattern::Sine(Sine { fx: 3, fy: 5 });
        for i in 0..50 {
            let (u, v) = (i as f64 * 0.0173, 1.0 - i as f64 * 0.0191);
            let (gu, gv) = p.gradient(u, v);
            let s = 1e-3;
            assert!((gu - d6(|x| p.height(x, v), u, s)).abs() < 1e-8);
            assert!((gv - d6(|y| p.height(u, y), v, s)).abs() < 1e-8);
        }
    }

    #[test]
    fn hash_is_not_constant() {
        let n = Noise::default();
        assert_ne!(n.lattice_gradient(0, 0, 0), n.lattice_gradient(1, 0, 0));
        assert_ne!(n.lattice_gradient(0, 0, 0), n.lattice_gradient(0, 1, 0));
    }
}
