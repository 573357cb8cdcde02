//! Height map to tangent-space normal map: the kernel behind `bumpbake height2normal`.
//!
//! For a height field f = S * h in texel units (`docs/conventions.md`, "Height units") the normal is
//! `n = normalize(-df/dx, -df/dy_up, 1)`, where `dy_up` is the upward axis of the chosen convention.
//! The lecture computes the same thing with a one-sided difference (`Filter::Forward`):
//! `dFx = (F(x + dx, y) - F(x, y)) / dx`, `Normal = normalize(vec3(-dFx, -dFy, 1.0))`.

use glam::Vec3;
use rayon::prelude::*;

pub mod dequantize;
mod rows;
mod spectral;
mod stencil;
mod window;

use crate::codec::{
    encode_rg16, encode_rg8, encode_rgb16, Bits, Channels, Convention, NormalSource,
};
use crate::error::{Error, Result};
use crate::image::{check_finite_heights, Grid, HeightMap};

use rows::{bilinear_taps, lerp, PerTexel, PlanarRgb8, RowBuffers, RowEncoder};
pub use spectral::{
    check_spectral_size, spectral_boundary, SPECTRAL_BYTES_PER_TEXEL, SPECTRAL_MAX_TEXELS,
};
use stencil::{gradient_row, HeightRows, RowScratch};
pub use stencil::{EdgeMode, Filter, Pair, Stencil};
pub use window::RowWindow;

/// The largest density accepted: 1e30, like the largest height.
pub const MAX_DENSITY: f64 = 1e30;

/// Options of the height-to-normal kernel. `Default` gives the documented defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct NormalOptions {
    /// Derivative stencil. Default: [`Filter::Central4`], what `auto` picks for float and 16-bit
    /// heights (`docs/numerics.md`, "Why `auto` picks what it picks"); a command reading 8-bit
    /// files resolves its own choice with `commands::FilterChoice`.
    pub filter: Filter,
    /// S: the rise, in texels of the output map, of the full [0, 1] height range. Default 1.
    pub strength: f32,
    /// D, the lecture's BumpDensity: texture coordinates are multiplied by D, so the map repeats D
    /// times per axis and every slope is multiplied by D. Default 1 (the identity).
    pub density: f64,
    /// What lies beyond the map's border. Default [`EdgeMode::Wrap`].
    pub edge: EdgeMode,
    /// Direction of +Y in the output. Default [`Convention::OpenGl`].
    pub convention: Convention,
    /// Negate X (NVIDIA Texture Tools 2.0.8 style maps). Default false.
    pub invert_x: bool,
    /// The input is a depth map (h = 1 - input). Default false.
    pub depth: bool,
}

impl Default for NormalOptions {
    fn default() -> Self {
        NormalOptions {
            filter: Filter::Central4,
            strength: 1.0,
            density: 1.0,
            edge: EdgeMode::Wrap,
            convention: Convention::OpenGl,
            invert_x: false,
            depth: false,
        }
    }
}

impl NormalOptions {
    /// Strength from physical units: a surface `world_width` wide whose height range is
    /// `world_height`, covered by a map `pixels` texels wide, has S = H * N / W.
    pub fn strength_from_world(world_height: f64, world_width: f64, pixels: usize) -> Result<f32> {
        if !(world_width.is_finite() && world_width > 0.0) {
            return Err(Error::invalid_value(
                "world-width",
                format!("must be a positive number, got {world_width}"),
            ));
        }
        if !(world_height.is_finite() && world_height >= 0.0) {
            return Err(Error::invalid_value(
                "world-height",
                format!("must be zero or positive, got {world_height}"),
            ));
        }
        Ok((world_height * pixels as f64 / world_width) as f32)
    }

    /// Checks that every option is usable.
    pub fn validate(&self) -> Result<()> {
        if !(self.strength.is_finite() && self.strength >= 0.0) {
            return Err(Error::invalid_value(
                "strength",
                format!(
                    "must be a finite number >= 0, got {} (use `depth` to invert heights)",
                    self.strength
                ),
            ));
        }
        // Bounded so that the sample coordinate D (x + 0.5) stays far inside f64 for every
        // column of the largest map (2^26 wide at most), whatever the strength.
        if !(self.density.is_finite() && self.density > 0.0 && self.density <= MAX_DENSITY) {
            return Err(Error::invalid_value(
                "density",
                format!(
                    "must be a number > 0 and at most {MAX_DENSITY:e}, got {}",
                    self.density
                ),
            ));
        }
        // The slope factor S * D is applied in f32: it must be finite there, or a flat texel
        // would compute 0 * infinity.
        if !((f64::from(self.strength) * self.density) as f32).is_finite() {
            return Err(Error::invalid_value(
                "strength",
                format!(
                    "x density = {} overflows single precision (at most 3.4e38)",
                    f64::from(self.strength) * self.density
                ),
            ));
        }
        Ok(())
    }

    /// The factors that turn (dh/dx, dh/dy_up) of the input into the normal's (x, y) before
    /// normalisation: `-S * D`, with the signs of the convention, `invert_x` and `depth` folded in.
    fn slope_factors(&self) -> (f64, f64) {
        let base = -f64::from(self.strength) * self.density * if self.depth { -1.0 } else { 1.0 };
        let kx = if self.invert_x { -base } else { base };
        let ky = match self.convention {
            Convention::OpenGl => base,
            Convention::DirectX => -base,
        };
        (kx, ky)
    }
}

/// `normalize(a, b, 1)`, exact for every finite or infinite `a`, `b`: squares that overflow f32
/// (strength up to 1e30, `docs/numerics.md`, "Precision traps") are redone in f64, infinities keep their direction.
#[inline]
pub fn normal_from_slopes(a: f32, b: f32) -> Vec3 {
    let len2 = a * a + b * b + 1.0;
    if len2.is_finite() {
        let inv = 1.0 / len2.sqrt();
        return Vec3::new(a * inv, b * inv, inv);
    }
    normal_from_slopes_wide(f64::from(a), f64::from(b))
}

#[cold]
fn normal_from_slopes_wide(a: f64, b: f64) -> Vec3 {
    if a.is_finite() && b.is_finite() {
        let len = a.hypot(b).hypot(1.0);
        return Vec3::new((a / len) as f32, (b / len) as f32, (1.0 / len) as f32);
    }
    // An infinite slope: the normal lies in the plane, along the infinite components.
    let unit = |v: f64| if v.is_infinite() { v.signum() } else { 0.0 };
    let (x, y) = (unit(a), unit(b));
    let len = x.hypot(y);
    Vec3::new((x / len) as f32, (y / len) as f32, 0.0)
}

/// Computes the normal map of `heights` and encodes each texel with `encode`.
///
/// The output has the input's size. With density D != 1, the output texel at column x samples the
/// input at texel coordinate D (x + 0.5) - 0.5 (repeating), where the gradient field is
/// interpolated bilinearly; bilinear interpolation commutes with integer shifts, so this is the
/// stencil applied to the bilinearly interpolated height map, as the lecture's `texture2D` does.
/// D > 1 minifies without a prefilter: above about D = 2 fine detail aliases.
///
/// Every texel is a pure function of the input, so the result does not depend on the thread count.
///
/// ```
/// use bumpbake::{height_to_normals, Filter, Grid, NormalOptions, Vec3};
///
/// // A ramp rising 0.01 per texel to the right, at strength 100: df/dx = 1 everywhere inside,
/// // so the normal is normalize(-1, 0, 1) (the wrap seam at the border is a cliff).
/// let heights = Grid::from_fn(16, 8, |x, _| 0.01 * x as f32)?;
/// let options = NormalOptions {
///     filter: Filter::Central,
///     strength: 100.0,
///     ..NormalOptions::default()
/// };
/// let normals = height_to_normals(&heights, &options, |n| n)?;
/// let expected = Vec3::new(-1.0, 0.0, 1.0).normalize();
/// assert!((*normals.get(8, 4) - expected).length() < 1e-6);
/// # Ok::<(), bumpbake::Error>(())
/// ```
pub fn height_to_normals<T, E>(
    heights: &HeightMap,
    options: &NormalOptions,
    encode: E,
) -> Result<Grid<T>>
where
    T: Copy + Default + Send,
    E: Fn(Vec3) -> T + Sync,
{
    run_kernel(heights, options, &PerTexel(encode))
}

/// [`height_to_normals`] with [`crate::codec::encode_rgb8`], through a row encoder that quantises
/// whole planes at once (vector code) before interleaving: the common case, markedly faster.
/// The codes are identical.
pub fn height_to_normals_rgb8(
    heights: &HeightMap,
    options: &NormalOptions,
) -> Result<Grid<[u8; 3]>> {
    run_kernel(heights, options, &PlanarRgb8)
}

fn run_kernel<T, R>(heights: &HeightMap, options: &NormalOptions, encoder: &R) -> Result<Grid<T>>
where
    T: Copy + Default + Send,
    R: RowEncoder<T>,
{
    options.validate()?;
    check_finite_heights(heights)?;
    let (width, height) = (heights.width(), heights.height());
    let (kx, ky) = options.slope_factors();
    let (kx, ky) = (kx as f32, ky as f32);
    if options.filter.is_spectral() {
        spectral::check_spectral_size(width, height)?;
    }
    let mut out = vec![T::default(); width * height];

    if options.density == 1.0 && !options.filter.is_spectral() {
        unit_density_rows(heights, options, encoder, 0, &mut out);
    } else {
        // The gradient at input resolution, then sampled at the scaled coordinates (at density
        // 1, the texels themselves).
        let (gx, gy) = if options.filter.is_spectral() {
            spectral::spectral_gradient(heights, options.edge)?
        } else {
            let stencil = options.filter.stencil();
            let mut gx = vec![0.0f32; width * height];
            let mut gy = vec![0.0f32; width * height];
            gx.par_chunks_mut(width)
                .zip(gy.par_chunks_mut(width))
                .enumerate()
                .for_each_init(RowScratch::default, |scratch, (y, (gx, gy))| {
                    gradient_row(heights, y, &stencil, options.edge, gx, gy, scratch);
                });
            (gx, gy)
        };
        if options.density == 1.0 {
            out.par_chunks_mut(width).enumerate().for_each_init(
                || RowBuffers::new(width),
                |buffers, (y, out_row)| {
                    let rows = y * width..(y + 1) * width;
                    buffers
                        .normal
                        .set_from_slopes(kx, ky, &gx[rows.clone()], &gy[rows]);
                    encoder.encode_row(&buffers.normal, out_row);
                },
            );
            return Grid::from_vec(width, height, out);
        }
        let density = options.density;
        // Column taps are the same for every row.
        let columns: Vec<(usize, usize, f32)> = (0..width)
            .map(|x| bilinear_taps(density * (x as f64 + 0.5) - 0.5, width))
            .collect();
        out.par_chunks_mut(width).enumerate().for_each_init(
            || RowBuffers::new(width),
            |buffers, (y, out_row)| {
                let (y0, y1, ty) = bilinear_taps(density * (y as f64 + 0.5) - 0.5, height);
                let sample_row = |g: &[f32], dst: &mut [f32]| {
                    let (top, bottom) = (
                        &g[y0 * width..(y0 + 1) * width],
                        &g[y1 * width..(y1 + 1) * width],
                    );
                    for (d, &(x0, x1, tx)) in dst.iter_mut().zip(&columns) {
                        let a = lerp(top[x0], top[x1], tx);
                        let b = lerp(bottom[x0], bottom[x1], tx);
                        *d = lerp(a, b, ty);
                    }
                };
                let RowBuffers {
                    gx: sx,
                    gy: sy,
                    normal,
                    ..
                } = buffers;
                sample_row(&gx, sx);
                sample_row(&gy, sy);
                normal.set_from_slopes(kx, ky, sx, sy);
                encoder.encode_row(normal, out_row);
            },
        );
    }
    Grid::from_vec(width, height, out)
}

/// The density-1 kernel for the rows starting at `first_row` that fill `out` (whole rows).
/// Options must be validated and heights checked by the caller.
fn unit_density_rows<H, T, R>(
    heights: &H,
    options: &NormalOptions,
    encoder: &R,
    first_row: usize,
    out: &mut [T],
) where
    H: HeightRows + ?Sized,
    T: Copy + Default + Send,
    R: RowEncoder<T>,
{
    let width = heights.width();
    let stencil = options.filter.stencil();
    let (kx, ky) = options.slope_factors();
    let (kx, ky) = (kx as f32, ky as f32);
    out.par_chunks_mut(width).enumerate().for_each_init(
        || RowBuffers::new(width),
        |buffers, (i, out_row)| {
            let RowBuffers {
                gx,
                gy,
                scratch,
                normal,
            } = buffers;
            gradient_row(
                heights,
                first_row + i,
                &stencil,
                options.edge,
                gx,
                gy,
                scratch,
            );
            normal.set_from_slopes(kx, ky, gx, gy);
            encoder.encode_row(normal, out_row);
        },
    );
}

/// The 8-bit RGB normals of the rows `first_row..` that fill `out` (whole rows, raster order),
/// the codes of [`height_to_normals_rgb8`]: the band producer behind a writer that overlaps the
/// kernel with encoding (`commands::write_normal_png_rgb8`). Density must be 1 (other densities
/// sample gradient planes that span the whole map) and the filter not [`Filter::Spectral`]
/// (its transforms span the whole map; it panics). The caller checks `options` and the heights
/// once for all bands ([`NormalOptions::validate`], [`check_finite_heights`]); unchecked input
/// gives wrong codes, never undefined behaviour.
pub fn normal_rows_rgb8(
    heights: &HeightMap,
    options: &NormalOptions,
    first_row: usize,
    out: &mut [[u8; 3]],
) {
    debug_assert_eq!(options.density, 1.0, "bands need density 1");
    unit_density_rows(heights, options, &PlanarRgb8, first_row, out);
}

/// [`normal_rows_rgb8`] on a [`RowWindow`] of a streamed map: the same kernel on the same
/// heights, so the same codes, as long as the window holds the rows
/// [`RowWindow::rows_needed`] names for `first_row..first_row + out.len() / width`. Density must be
/// 1 and `options` the ones the window was made for (checked: a mismatch panics), validated by
/// the caller ([`NormalOptions::validate`]).
pub fn window_normal_rows_rgb8(
    window: &RowWindow,
    options: &NormalOptions,
    first_row: usize,
    out: &mut [[u8; 3]],
) {
    assert!(
        options.density == 1.0 && window.fits(&options.filter.stencil(), options.edge),
        "the window was made for other options"
    );
    unit_density_rows(window, options, &PlanarRgb8, first_row, out);
}

/// The PNG pixel bytes of the normals of the rows `first_row..` that fill `out` (whole rows,
/// raster order) in the layout `bits` x `channels`, as [`crate::io::write_image`] stores an
/// image of that layout in a PNG: RGB samples, big-endian for 16 bits, and a two-channel map
/// widened to RGB with blue 0. The codes are those the whole-image path computes
/// ([`crate::codec::encode_normal_image`]): the planar quantiser of [`height_to_normals_rgb8`]
/// for 8-bit RGB, [`crate::codec::encode_rgb16`], [`crate::codec::encode_rg8`] and
/// [`crate::codec::encode_rg16`] texel by texel for the others. `out` holds
/// [`png_bytes_per_texel`] bytes a texel. Conditions as [`normal_rows_rgb8`].
pub fn normal_rows_png(
    heights: &HeightMap,
    options: &NormalOptions,
    bits: Bits,
    channels: Channels,
    first_row: usize,
    out: &mut [u8],
) {
    debug_assert_eq!(options.density, 1.0, "bands need density 1");
    png_rows(heights, options, bits, channels, first_row, out);
}

/// [`normal_rows_png`] on a [`RowWindow`] of a streamed map: the same kernel on the same heights
/// and the same codec functions, so the same bytes, under the conditions of
/// [`window_normal_rows_rgb8`] (a window made for other options panics).
pub fn window_normal_rows_png(
    window: &RowWindow,
    options: &NormalOptions,
    bits: Bits,
    channels: Channels,
    first_row: usize,
    out: &mut [u8],
) {
    assert!(
        options.density == 1.0 && window.fits(&options.filter.stencil(), options.edge),
        "the window was made for other options"
    );
    png_rows(window, options, bits, channels, first_row, out);
}

/// The f32 normals of the rows `first_row..` that fill `out` (whole rows, raster order): x, y, z
/// interleaved for [`Channels::Rgb`], x, y for [`Channels::Rg`], the values the whole-image path
/// stores in a float file ([`crate::codec::encode_normal_image`] with float storage): the
/// producer behind the banded OpenEXR writer. Conditions as [`normal_rows_rgb8`].
pub fn normal_rows_f32(
    heights: &HeightMap,
    options: &NormalOptions,
    channels: Channels,
    first_row: usize,
    out: &mut [f32],
) {
    debug_assert_eq!(options.density, 1.0, "bands need density 1");
    f32_rows(heights, options, channels, first_row, out);
}

/// [`normal_rows_f32`] on a [`RowWindow`] of a streamed map: the same kernel on the same
/// heights, so the same values, under the conditions of [`window_normal_rows_rgb8`].
pub fn window_normal_rows_f32(
    window: &RowWindow,
    options: &NormalOptions,
    channels: Channels,
    first_row: usize,
    out: &mut [f32],
) {
    assert!(
        options.density == 1.0 && window.fits(&options.filter.stencil(), options.edge),
        "the window was made for other options"
    );
    f32_rows(window, options, channels, first_row, out);
}

fn f32_rows<H: HeightRows + ?Sized>(
    heights: &H,
    options: &NormalOptions,
    channels: Channels,
    first_row: usize,
    out: &mut [f32],
) {
    match channels {
        Channels::Rgb => {
            let (texels, _) = out.as_chunks_mut::<3>();
            unit_density_rows(
                heights,
                options,
                &PerTexel(|n: Vec3| n.to_array()),
                first_row,
                texels,
            );
        }
        Channels::Rg => {
            let (texels, _) = out.as_chunks_mut::<2>();
            unit_density_rows(
                heights,
                options,
                &PerTexel(|n: Vec3| [n.x, n.y]),
                first_row,
                texels,
            );
        }
    }
}

/// Bytes a texel of [`normal_rows_png`]'s output: 3 samples (rg is widened to RGB) of 1 or 2
/// bytes.
pub fn png_bytes_per_texel(bits: Bits) -> usize {
    match bits {
        Bits::Eight => 3,
        Bits::Sixteen => 6,
    }
}

fn png_rows<H: HeightRows + ?Sized>(
    heights: &H,
    options: &NormalOptions,
    bits: Bits,
    channels: Channels,
    first_row: usize,
    out: &mut [u8],
) {
    // Big-endian bytes of three 16-bit samples, as the PNG encoder of the whole-image path
    // writes them.
    fn be16([r, g, b]: [u16; 3]) -> [u8; 6] {
        let ([r0, r1], [g0, g1], [b0, b1]) = (r.to_be_bytes(), g.to_be_bytes(), b.to_be_bytes());
        [r0, r1, g0, g1, b0, b1]
    }
    match (bits, channels) {
        (Bits::Eight, Channels::Rgb) => {
            let (texels, _) = out.as_chunks_mut::<3>();
            unit_density_rows(heights, options, &PlanarRgb8, first_row, texels);
        }
        (Bits::Eight, Channels::Rg) => {
            let (texels, _) = out.as_chunks_mut::<3>();
            let encode = PerTexel(|n| {
                let [r, g] = encode_rg8(n);
                [r, g, 0]
            });
            unit_density_rows(heights, options, &encode, first_row, texels);
        }
        (Bits::Sixteen, Channels::Rgb) => {
            let (texels, _) = out.as_chunks_mut::<6>();
            let encode = PerTexel(|n| be16(encode_rgb16(n)));
            unit_density_rows(heights, options, &encode, first_row, texels);
        }
        (Bits::Sixteen, Channels::Rg) => {
            let (texels, _) = out.as_chunks_mut::<6>();
            let encode = PerTexel(|n| {
                let [r, g] = encode_rg16(n);
                be16([r, g, 0])
            });
            unit_density_rows(heights, options, &encode, first_row, texels);
        }
    }
}

/// A height map with its kernel options, as a [`NormalSource`] for
/// [`crate::codec::encode_normal_image`].
pub struct HeightToNormals<'a> {
    /// The heights.
    pub heights: &'a HeightMap,
    /// The kernel options.
    pub options: &'a NormalOptions,
}

impl NormalSource for HeightToNormals<'_> {
    fn produce<T, E>(&self, encode: E) -> Result<Grid<T>>
    where
        T: Copy + Default + Send,
        E: Fn(Vec3) -> T + Sync,
    {
        height_to_normals(self.heights, self.options, encode)
    }

    fn produce_rgb8(&self) -> Result<Grid<[u8; 3]>> {
        height_to_normals_rgb8(self.heights, self.options)
    }
}
