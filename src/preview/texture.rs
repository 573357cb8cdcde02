//! Textures of a preview: colour maps (sRGB, decoded to linear), normal maps (decoded with the
//! codec, or computed from the height map) and the bilinear wrap sampler they share.
//!
//! A preview is a viewer: texels it cannot show as stored (a normal without a direction, a colour
//! that is not finite) are drawn as a neutral value rather than refused, and every texture says
//! which ones in [`Texture::replaced`], so the caller can warn. Refusing would leave no way to
//! look at a map with one bad texel (the preview has no `on-degenerate` option), and drawing
//! NaN would not be safe: bilinear sampling spreads a NaN over every pixel whose footprint
//! touches it, and shading then clamps it to black.

use glam::{Vec2, Vec3};

use crate::codec::{check_normal_layout, direction, reads_xy, texel_vector, Convention, Defects};
use crate::error::Result;
use crate::heights::{height_to_normals, NormalOptions};
use crate::image::{Grid, HeightMap, RawImage, Samples};
use crate::parallax::{wrap_axis, HeightField};

/// A texture of three linear channels (colour or tangent-space normal), sampled bilinearly with
/// wrap at `u = (col + 0.5) / W`, `v = 1 - (row + 0.5) / H`. Stored bottom row first with the
/// first row and column repeated past the end.
#[derive(Clone, Debug)]
pub struct Texture {
    width: usize,
    height: usize,
    data: Vec<Vec3>,
    replaced: Defects,
}

impl Texture {
    /// From a grid in picture order (row 0 at the top).
    pub fn from_grid(grid: &Grid<Vec3>) -> Texture {
        let (w, h) = (grid.width(), grid.height());
        let mut data = Vec::with_capacity((w + 1) * (h + 1));
        for j in 0..=h {
            let row = grid.row(h - 1 - (j % h));
            for i in 0..=w {
                data.push(row[i % w]);
            }
        }
        Texture {
            width: w,
            height: h,
            data,
            replaced: Defects::default(),
        }
    }

    /// A constant texture.
    pub fn constant(value: Vec3) -> Texture {
        Texture {
            width: 1,
            height: 1,
            data: vec![value; 4],
            replaced: Defects::default(),
        }
    }

    /// The texels of the source image that this texture does not show as stored, because they
    /// cannot be drawn: how many, and the first [`MAX_LISTED`](crate::codec::MAX_LISTED) as
    /// (x, y) of the source image (row 0 at the top) in raster order, like the lists of `check`.
    ///
    /// - [`normal_texture`]: texels without a direction (a zero vector, or a NaN or infinite
    ///   component), drawn as the flat normal +Z.
    /// - [`color_texture`]: texels with a NaN or infinite channel among those shown (alpha is
    ///   ignored, grey images use their first channel), drawn black.
    ///
    /// Empty for every other texture, and for every integer-coded image (its codes always decode
    /// to finite, non-zero values). A caller showing a preview of a non-empty list should warn:
    /// the picture is not the map as stored.
    pub fn replaced(&self) -> &Defects {
        &self.replaced
    }

    /// Width in texels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in texels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bilinear value at texture coordinate `uv`, wrapping.
    #[inline]
    pub fn sample(&self, uv: Vec2) -> Vec3 {
        let (i, tx) = wrap_axis(uv.x * self.width as f32 - 0.5, self.width);
        let (j, ty) = wrap_axis(uv.y * self.height as f32 - 0.5, self.height);
        let stride = self.width + 1;
        let p = j * stride + i;
        let (lo, hi) = (&self.data[p..p + 2], &self.data[p + stride..p + stride + 2]);
        let top = lo[0].lerp(lo[1], tx);
        let bottom = hi[0].lerp(hi[1], tx);
        top.lerp(bottom, ty)
    }
}

/// sRGB transfer curve to linear (IEC 61966-2-1).
#[inline]
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear to the sRGB transfer curve (IEC 61966-2-1), for c in [0, 1].
#[inline]
pub fn linear_to_srgb(c: f32) -> f32 {
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// A colour map from a decoded image: integer samples are sRGB-encoded and decoded to linear,
/// float (OpenEXR) samples are linear already. Grey images give grey; alpha is ignored.
///
/// Texels with a NaN or infinite channel are drawn black and listed in [`Texture::replaced`]
/// (black is how a NaN texel rendered before, through the final clamp; now it no longer spreads
/// to its neighbours through the bilinear filter).
pub fn color_texture(image: &RawImage) -> Texture {
    let float = matches!(image.samples(), Samples::F32(_));
    let lut: Vec<f32> = match image.samples() {
        Samples::U8(_) => (0..256).map(|q| srgb_to_linear(q as f32 / 255.0)).collect(),
        _ => Vec::new(),
    };
    let grey = image.channels() <= 2;
    let channel = |i: usize, c: usize| -> f32 {
        let c = if grey { 0 } else { c };
        match &image.samples() {
            Samples::U8(v) => lut[usize::from(v[i * image.channels() + c])],
            _ if float => image.unit(i, c),
            _ => srgb_to_linear(image.unit(i, c)),
        }
    };
    let mut replaced = Defects::default();
    let grid = Grid::from_fn(image.width(), image.height(), |x, y| {
        let i = y * image.width() + x;
        let c = Vec3::new(channel(i, 0), channel(i, 1), channel(i, 2));
        if c.is_finite() {
            c
        } else {
            replaced.push(x, y);
            Vec3::ZERO
        }
    })
    .unwrap_or_else(|_| Grid::from_vec(1, 1, vec![Vec3::splat(0.5)]).expect("1 x 1"));
    Texture {
        replaced,
        ..Texture::from_grid(&grid)
    }
}

/// The neutral checker used without a colour map: 8 x 8 squares, linear 0.2 and 0.6.
pub fn checker_texture() -> Texture {
    let grid = Grid::from_fn(64, 64, |x, y| {
        if ((x / 8) + (y / 8)) % 2 == 0 {
            Vec3::splat(0.6)
        } else {
            Vec3::splat(0.2)
        }
    })
    .expect("64 x 64");
    Texture::from_grid(&grid)
}

/// A tangent-space normal map from a decoded image: `n = normalize(2 c - 1)` per texel (integer
/// codes through [`texel_vector`](crate::codec::texel_vector), floats as stored), +Y up after the `convention` flip,
/// z reconstructed for two-channel images.
///
/// Texels without a direction (zero, NaN or infinite) are drawn as the flat normal +Z and listed
/// in [`Texture::replaced`]. The transcoding commands refuse such maps unless told
/// `on-degenerate` flat; a preview is a viewer, so it shows the rest of the map, and the caller
/// warns with the count and the first texels.
pub fn normal_texture(image: &RawImage, convention: Convention) -> Result<Texture> {
    // The codec's texel decoder, so a colour means here what it means to `decode` and `check`.
    check_normal_layout(image)?;
    let xy = reads_xy(image, false);
    let flip = match convention {
        Convention::OpenGl => 1.0,
        Convention::DirectX => -1.0,
    };
    let mut replaced = Defects::default();
    let grid = Grid::from_fn(image.width(), image.height(), |x, y| {
        let v = texel_vector(image, y * image.width() + x, xy);
        // z = sqrt(1 - x^2 - y^2) does not depend on y's sign, so flipping after decoding is
        // the same as flipping before.
        let (nx, ny, nz) = (v.x, flip * v.y, v.z);
        direction(Vec3::new(nx, ny, nz)).unwrap_or_else(|| {
            replaced.push(x, y);
            Vec3::Z
        })
    })?;
    Ok(Texture {
        replaced,
        ..Texture::from_grid(&grid)
    })
}

/// A tangent-space normal map computed from `heights` with the height-to-normal kernel (its
/// options; the convention there is ignored: the result is kept +Y up).
pub fn normals_from_height(heights: &HeightMap, options: &NormalOptions) -> Result<Texture> {
    let options = NormalOptions {
        convention: Convention::OpenGl,
        ..options.clone()
    };
    let grid = height_to_normals(heights, &options, |n| n)?;
    Ok(Texture::from_grid(&grid))
}

/// The texture set of a preview.
#[derive(Clone, Debug)]
pub struct Textures {
    /// Heights (already inverted for depth maps).
    pub height: HeightField,
    /// Tangent-space unit normals, +Y up.
    pub normal: Texture,
    /// Linear colour.
    pub color: Texture,
}
