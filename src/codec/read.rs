//! Reading a stored normal map: the one texel decoder (`2q / max - 1`, or the float as stored),
//! the scan for texels that cannot be decoded, and [`MapReader`], which turns a decoded image into
//! a [`NormalSource`] for re-encoding.

use std::path::Path;

use glam::Vec3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::image::{Grid, RawImage, Samples};

use super::{code_to_component, direction, reconstruct_z, Convention, NormalSource};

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
pub fn reads_xy(image: &RawImage, reconstruct: bool) -> bool {
    image.channels() == 2 || reconstruct
}

/// The stored vector of texel `i`, not normalised: `2q / max - 1` for integer samples
/// (`docs/conventions.md`, "Colour encoding"), the value itself for float samples (bumpbake's float
/// maps hold n in [-1, 1], as `height2normal` and `decode` write them). With `xy`, z is
/// [`reconstruct_z`] of x and y. Images need at least two channels (check with
/// [`check_normal_layout`]).
#[inline]
pub fn texel_vector(image: &RawImage, i: usize, xy: bool) -> Vec3 {
    let c = image.channels();
    let comp = |k: usize| match &image.samples() {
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
pub fn check_normal_layout(image: &RawImage) -> Result<()> {
    if image.channels() < 2 {
        return Err(Error::InvalidOption(format!(
            "a normal map needs two (x, y), three or four channels; this image has {}",
            image.channels()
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

/// The least number of texels in one parallel work item of the map scans ([`scan_map`],
/// [`check_map`](super::check_map)): a work item is [`chunk_rows`] whole rows, so the bookkeeping
/// of a scan is one small record per 64 Ki texels whatever the shape (one record per row made a
/// 1 x 2^26 map cost gigabytes).
pub(super) const CHUNK_TEXELS: usize = 1 << 16;

/// Rows per work item for rows of `width` texels: the fewest whole rows holding at least
/// [`CHUNK_TEXELS`] texels (one row when a row is longer).
pub(super) fn chunk_rows(width: usize) -> usize {
    CHUNK_TEXELS.div_ceil(width.max(1))
}

/// Scans every texel for degenerate and out-of-range vectors (parallel over chunks of whole rows
/// holding at least 64 Ki texels, each scanned in raster order; chunks merged in order, so the lists
/// are the first texels in raster order whatever the thread count).
pub fn scan_map(image: &RawImage, xy: bool) -> MapScan {
    let (width, height) = (image.width(), image.height());
    let float = matches!(image.samples(), Samples::F32(_));
    let rows = chunk_rows(width);
    let chunks: Vec<MapScan> = (0..height.div_ceil(rows))
        .into_par_iter()
        .map(|k| {
            let mut scan = MapScan::default();
            for y in k * rows..((k + 1) * rows).min(height) {
                for x in 0..width {
                    let v = texel_vector(image, y * width + x, xy);
                    if direction(v).is_none() {
                        scan.degenerate.push(x, y);
                    } else if float && (out_of_range(v.x) || out_of_range(v.y) || out_of_range(v.z))
                    {
                        scan.out_of_range.push(x, y);
                    }
                }
            }
            scan
        })
        .collect();
    chunks
        .into_iter()
        .fold(MapScan::default(), |mut acc, chunk| {
            acc.degenerate.append(chunk.degenerate);
            acc.out_of_range.append(chunk.out_of_range);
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

impl std::str::FromStr for OnDegenerate {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "fail" => Ok(OnDegenerate::Fail),
            "flat" => Ok(OnDegenerate::Flat),
            _ => Err(format!("unknown on-degenerate '{s}' (fail or flat)")),
        }
    }
}

impl std::fmt::Display for OnDegenerate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            OnDegenerate::Fail => "fail",
            OnDegenerate::Flat => "flat",
        })
    }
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
/// and optionally normalised, for [`encode_normal_image_with`](super::encode_normal_image_with).
/// Built by [`MapReader::new`], which refuses maps with degenerate or out-of-range texels unless
/// the options accept them, so no NaN ever reaches an encoder.
pub struct MapReader<'a> {
    image: &'a RawImage,
    options: MapOptions,
    xy: bool,
    /// What the scan found; `degenerate.count` texels are replaced by +Z when accepted.
    pub scan: MapScan,
}

impl<'a> MapReader<'a> {
    /// Scans `image` (named `path` in errors) and wraps it for encoding.
    pub fn new(image: &'a RawImage, path: &Path, options: MapOptions) -> Result<Self> {
        check_normal_layout(image).map_err(|e| e.with_path(path))?;
        let xy = reads_xy(image, options.reconstruct_z);
        let scan = scan_map(image, xy);
        if !scan.degenerate.is_empty() && options.on_degenerate == OnDegenerate::Fail {
            return Err(Error::Degenerate {
                path: path.to_owned(),
                count: scan.degenerate.count,
                first: scan.degenerate.first.clone(),
            });
        }
        if !scan.out_of_range.is_empty() && !options.accept_out_of_range {
            return Err(Error::OutOfRange {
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
    fn produce<T, E>(&self, encode: E) -> Result<Grid<T>>
    where
        T: Copy + Default + Send,
        E: Fn(Vec3) -> T + Sync,
    {
        let width = self.image.width();
        let mut out = vec![T::default(); width * self.image.height()];
        out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                *o = encode(self.vector(y * width + x));
            }
        });
        Grid::from_vec(width, self.image.height(), out)
    }
}
