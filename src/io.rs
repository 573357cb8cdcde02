//! Reading and writing maps: PNG, TIFF, TGA, JPEG and OpenEXR, with decode limits and atomic writes.
//!
//! Decoders work on bytes in memory ([`decode_image`]); [`read_image`] is the thin path wrapper.
//! Sizes are checked against [`Limits`] from the file's header, before any pixel buffer is
//! allocated, so a forged header cannot exhaust memory. Outputs go to a temporary file in the
//! target directory that is renamed over the target only when complete.

use std::fs;
use std::io::{BufWriter, Cursor, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::grid::HeightMap;

/// Decode limits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// The largest width x height accepted. Default 2^26 (8192 x 8192): an RGBA float image that
    /// size takes 1 GiB decoded, and the largest maps engines ship are this size.
    pub max_pixels: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_pixels: 1 << 26,
        }
    }
}

/// Sample storage of a decoded or to-be-encoded image, interleaved by channel.
#[derive(Clone, Debug, PartialEq)]
pub enum Samples {
    /// 8-bit unsigned integers.
    U8(Vec<u8>),
    /// 16-bit unsigned integers.
    U16(Vec<u16>),
    /// 32-bit floats.
    F32(Vec<f32>),
}

impl Samples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        match self {
            Samples::U8(v) => v.len(),
            Samples::U16(v) => v.len(),
            Samples::F32(v) => v.len(),
        }
    }
    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Bits per sample: 8, 16 or 32 (float).
    pub fn bits(&self) -> u32 {
        match self {
            Samples::U8(_) => 8,
            Samples::U16(_) => 16,
            Samples::F32(_) => 32,
        }
    }
    /// Sample `i` as a float: integers map to [0, 1] (value / (2^bits - 1)), floats are as stored.
    #[inline]
    pub fn unit(&self, i: usize) -> f32 {
        match self {
            Samples::U8(v) => f32::from(v[i]) / 255.0,
            Samples::U16(v) => f32::from(v[i]) / 65535.0,
            Samples::F32(v) => v[i],
        }
    }
}

/// The file formats bumpbake reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Portable Network Graphics.
    Png,
    /// TIFF.
    Tiff,
    /// Truevision TGA.
    Tga,
    /// JPEG (lossy: poor for heights, accepted).
    Jpeg,
    /// OpenEXR.
    Exr,
}

impl Format {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Tiff => "tiff",
            Format::Tga => "tga",
            Format::Jpeg => "jpeg",
            Format::Exr => "exr",
        }
    }

    /// The format named by a path's extension.
    pub fn from_extension(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "png" => Some(Format::Png),
            "tif" | "tiff" => Some(Format::Tiff),
            "tga" => Some(Format::Tga),
            "jpg" | "jpeg" => Some(Format::Jpeg),
            "exr" => Some(Format::Exr),
            _ => None,
        }
    }

    /// The format of `bytes` from their signature, falling back on the path's extension (TGA has
    /// no signature).
    fn detect(bytes: &[u8], path: &Path) -> Option<Format> {
        if bytes.starts_with(&[0x76, 0x2f, 0x31, 0x01]) {
            return Some(Format::Exr);
        }
        match image::guess_format(bytes) {
            Ok(image::ImageFormat::Png) => Some(Format::Png),
            Ok(image::ImageFormat::Tiff) => Some(Format::Tiff),
            Ok(image::ImageFormat::Jpeg) => Some(Format::Jpeg),
            _ => Format::from_extension(path),
        }
    }
}

/// Colour-space tags found in a file. Normal and height maps are linear data, so bumpbake never
/// applies them; `check` reports them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ColorTags {
    /// A PNG sRGB chunk.
    pub srgb: bool,
    /// A PNG gAMA chunk's gamma (e.g. 0.45455).
    pub gamma: Option<f32>,
    /// An embedded ICC profile.
    pub icc: bool,
}

impl ColorTags {
    /// True when any tag is present.
    pub fn any(&self) -> bool {
        self.srgb || self.gamma.is_some() || self.icc
    }
}

/// A decoded image: `channels` interleaved samples per texel, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct RawImage {
    /// Width in texels.
    pub width: usize,
    /// Height in texels.
    pub height: usize,
    /// Samples per texel: 1 (grey), 2 (grey + alpha, or x + y), 3 (RGB) or 4 (RGBA).
    pub channels: usize,
    /// The samples.
    pub samples: Samples,
    /// Format it was read from.
    pub format: Format,
    /// Colour-space tags of the file.
    pub tags: ColorTags,
}

impl RawImage {
    /// Sample of channel `c` at texel index `i`, as [`Samples::unit`].
    #[inline]
    pub fn unit(&self, i: usize, c: usize) -> f32 {
        self.samples.unit(i * self.channels + c)
    }
}

/// Which channel of a colour image holds the height.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum HeightChannel {
    /// Rec. 709 luma of the stored values, 0.2126 R + 0.7152 G + 0.0722 B (no transfer curve is
    /// undone: heights are linear data). The grey channel of a grey image.
    #[default]
    Luma,
    /// Red.
    R,
    /// Green.
    G,
    /// Blue.
    B,
    /// Alpha.
    A,
    /// (R + G + B) / 3, as NVIDIA Texture Tools does.
    Avg,
}

impl std::str::FromStr for HeightChannel {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Ok(match s {
            "luma" => HeightChannel::Luma,
            "r" => HeightChannel::R,
            "g" => HeightChannel::G,
            "b" => HeightChannel::B,
            "a" => HeightChannel::A,
            "avg" => HeightChannel::Avg,
            _ => return Err(format!("unknown channel '{s}' (luma, r, g, b, a or avg)")),
        })
    }
}

/// Reads and decodes the image at `path`.
pub fn read_image(path: &Path, limits: &Limits) -> Result<RawImage> {
    let bytes = fs::read(path).map_err(|source| Error::Io {
        path: path.to_owned(),
        source,
    })?;
    decode_image(&bytes, path, limits)
}

/// Decodes an image held in memory; `path` names it in errors and gives the format of files
/// without a signature (TGA).
pub fn decode_image(bytes: &[u8], path: &Path, limits: &Limits) -> Result<RawImage> {
    if bytes.is_empty() {
        return Err(unsupported(path, "file is empty"));
    }
    match Format::detect(bytes, path) {
        Some(Format::Exr) => decode_exr(bytes, path, limits),
        Some(Format::Png) => decode_png(bytes, path, limits),
        Some(format) => decode_with_image_crate(bytes, path, format, limits),
        None => Err(unsupported(
            path,
            "not a recognised image (PNG, TIFF, TGA, JPEG or OpenEXR)",
        )),
    }
}

fn unsupported(path: &Path, reason: impl Into<String>) -> Error {
    Error::Unsupported {
        path: path.to_owned(),
        reason: reason.into(),
    }
}

fn check_size(path: &Path, width: u64, height: u64, limits: &Limits) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(unsupported(
            path,
            format!("image has no pixels ({width} x {height})"),
        ));
    }
    if width.saturating_mul(height) > limits.max_pixels {
        return Err(Error::TooLarge {
            path: path.to_owned(),
            width,
            height,
            limit: limits.max_pixels,
        });
    }
    Ok(())
}

fn png_error(path: &Path, err: png::DecodingError) -> Error {
    Error::Decode {
        path: path.to_owned(),
        source: image::ImageError::Decoding(image::error::DecodingError::new(
            image::error::ImageFormatHint::Exact(image::ImageFormat::Png),
            err,
        )),
    }
}

/// A PNG reader past the header, with the size checked against the limits and the colour tags
/// read. Palettes and low bit depths expand to 8 bits; 16-bit samples stay 16-bit.
fn png_reader<R: std::io::BufRead + std::io::Seek>(
    source: R,
    path: &Path,
    limits: &Limits,
) -> Result<(png::Reader<R>, ColorTags)> {
    let mut decoder = png::Decoder::new_with_limits(
        source,
        png::Limits {
            bytes: usize::try_from(limits.max_pixels.saturating_mul(8)).unwrap_or(usize::MAX),
        },
    );
    decoder.set_transformations(png::Transformations::EXPAND);
    let reader = decoder.read_info().map_err(|e| png_error(path, e))?;
    let info = reader.info();
    check_size(path, info.width.into(), info.height.into(), limits)?;
    let tags = ColorTags {
        srgb: info.srgb.is_some(),
        gamma: info.gama_chunk.map(|g| g.into_value()),
        icc: info.icc_profile.is_some(),
    };
    Ok((reader, tags))
}

fn decode_png(bytes: &[u8], path: &Path, limits: &Limits) -> Result<RawImage> {
    let (mut reader, tags) = png_reader(Cursor::new(bytes), path, limits)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| unsupported(path, "image too large for this machine's address space"))?;
    let mut buf = vec![0u8; size];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| png_error(path, e))?;
    buf.truncate(frame.buffer_size());
    let channels = frame.color_type.samples();
    let samples = match frame.bit_depth {
        png::BitDepth::Sixteen => {
            let mut samples = vec![0u16; buf.len() / 2];
            for (s, b) in samples.iter_mut().zip(buf.chunks_exact(2)) {
                *s = u16::from_be_bytes([b[0], b[1]]);
            }
            Samples::U16(samples)
        }
        png::BitDepth::Eight => Samples::U8(buf),
        other => {
            return Err(unsupported(
                path,
                format!("unexpected PNG bit depth {other:?}"),
            ))
        }
    };
    Ok(RawImage {
        width: frame.width as usize,
        height: frame.height as usize,
        channels,
        samples,
        format: Format::Png,
        tags,
    })
}

fn decode_with_image_crate(
    bytes: &[u8],
    path: &Path,
    format: Format,
    limits: &Limits,
) -> Result<RawImage> {
    use image::{DynamicImage, ImageDecoder};
    let image_format = match format {
        Format::Tiff => image::ImageFormat::Tiff,
        Format::Tga => image::ImageFormat::Tga,
        Format::Jpeg => image::ImageFormat::Jpeg,
        Format::Png => image::ImageFormat::Png,
        Format::Exr => unreachable!("EXR is decoded by decode_exr"),
    };
    let decode_err = |source| Error::Decode {
        path: path.to_owned(),
        source,
    };
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), image_format);
    let mut image_limits = image::Limits::default();
    image_limits.max_alloc = Some(limits.max_pixels.saturating_mul(16));
    reader.limits(image_limits);
    let mut decoder = reader.into_decoder().map_err(decode_err)?;
    let (w, h) = decoder.dimensions();
    check_size(path, w.into(), h.into(), limits)?;
    let icc = decoder.icc_profile().ok().flatten().is_some();
    let image = DynamicImage::from_decoder(decoder).map_err(decode_err)?;
    let (width, height) = (image.width() as usize, image.height() as usize);
    let (channels, samples) = match image {
        DynamicImage::ImageLuma8(b) => (1, Samples::U8(b.into_raw())),
        DynamicImage::ImageLumaA8(b) => (2, Samples::U8(b.into_raw())),
        DynamicImage::ImageRgb8(b) => (3, Samples::U8(b.into_raw())),
        DynamicImage::ImageRgba8(b) => (4, Samples::U8(b.into_raw())),
        DynamicImage::ImageLuma16(b) => (1, Samples::U16(b.into_raw())),
        DynamicImage::ImageLumaA16(b) => (2, Samples::U16(b.into_raw())),
        DynamicImage::ImageRgb16(b) => (3, Samples::U16(b.into_raw())),
        DynamicImage::ImageRgba16(b) => (4, Samples::U16(b.into_raw())),
        DynamicImage::ImageRgb32F(b) => (3, Samples::F32(b.into_raw())),
        other => (4, Samples::F32(other.into_rgba32f().into_raw())),
    };
    Ok(RawImage {
        width,
        height,
        channels,
        samples,
        format,
        tags: ColorTags {
            icc,
            ..ColorTags::default()
        },
    })
}

fn decode_exr(bytes: &[u8], path: &Path, limits: &Limits) -> Result<RawImage> {
    use exr::prelude::*;
    let exr_err = |source| crate::error::Error::Exr {
        path: path.to_owned(),
        source,
    };
    // Headers first: refuse forged sizes before the decoder allocates anything for pixels.
    let meta =
        exr::meta::MetaData::read_from_buffered(Cursor::new(bytes), false).map_err(exr_err)?;
    if meta.headers.is_empty() {
        return Err(unsupported(path, "OpenEXR file has no layer"));
    }
    // Every part is checked, and their sum: the reader parses all of them, and a small first
    // part must not smuggle a vast second one past the limit.
    let mut total: u64 = 0;
    for header in &meta.headers {
        let size = header.layer_size;
        check_size(path, size.0 as u64, size.1 as u64, limits)?;
        total = total.saturating_add(size.0 as u64 * size.1 as u64);
    }
    if total > limits.max_pixels {
        return Err(unsupported(
            path,
            format!("OpenEXR parts hold {total} pixels in all, above the limit of {} (raise it with --max-pixels)", limits.max_pixels),
        ));
    }

    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .non_parallel()
        .from_buffered(Cursor::new(bytes))
        .map_err(exr_err)?;
    let layer = image.layer_data;
    let (width, height) = (layer.size.0, layer.size.1);
    let list = &layer.channel_data.list;
    let find = |name: &str| list.iter().find(|c| c.name.eq_case_insensitive(name));
    let picked: Vec<_> = if let (Some(r), Some(g), Some(b)) = (find("R"), find("G"), find("B")) {
        let mut v = vec![r, g, b];
        v.extend(find("A"));
        v
    } else if let Some(y) = find("Y") {
        vec![y]
    } else if let (Some(r), Some(g)) = (find("R"), find("G")) {
        vec![r, g]
    } else if list.len() == 1 {
        vec![&list[0]]
    } else {
        let names: Vec<String> = list.iter().map(|c| c.name.to_string()).collect();
        return Err(unsupported(
            path,
            format!(
                "OpenEXR channels [{}]: expected Y, or R G B (A), or R G",
                names.join(", ")
            ),
        ));
    };
    let channels = picked.len();
    let mut samples = vec![0.0f32; width * height * channels];
    for (c, channel) in picked.iter().enumerate() {
        let len = match &channel.sample_data {
            FlatSamples::F16(v) => v.len(),
            FlatSamples::F32(v) => v.len(),
            FlatSamples::U32(v) => v.len(),
        };
        if len != width * height {
            return Err(unsupported(
                path,
                "OpenEXR channel is subsampled; not supported",
            ));
        }
        // Interleaved in place: no per-channel copy.
        let column = samples.iter_mut().skip(c).step_by(channels);
        match &channel.sample_data {
            FlatSamples::F16(v) => column.zip(v).for_each(|(d, s)| *d = s.to_f32()),
            FlatSamples::F32(v) => column.zip(v).for_each(|(d, &s)| *d = s),
            FlatSamples::U32(v) => column.zip(v).for_each(|(d, &s)| *d = s as f32),
        }
    }
    Ok(RawImage {
        width,
        height,
        channels,
        samples: Samples::F32(samples),
        format: Format::Exr,
        tags: ColorTags::default(),
    })
}

/// The weights of each of `c` channels (1 to 4) that make the height `channel`.
fn channel_weights(channel: HeightChannel, c: usize) -> Result<[f32; 4]> {
    Ok(match channel {
        HeightChannel::A if c == 2 || c == 4 => {
            let mut w = [0.0; 4];
            w[c - 1] = 1.0;
            w
        }
        HeightChannel::A => {
            return Err(Error::InvalidOption(
                "--channel a: the image has no alpha channel".into(),
            ))
        }
        // Grey images: every colour channel is the grey one.
        _ if c <= 2 => [1.0, 0.0, 0.0, 0.0],
        HeightChannel::R => [1.0, 0.0, 0.0, 0.0],
        HeightChannel::G => [0.0, 1.0, 0.0, 0.0],
        HeightChannel::B => [0.0, 0.0, 1.0, 0.0],
        HeightChannel::Luma => [0.2126, 0.7152, 0.0722, 0.0],
        HeightChannel::Avg => [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, 0.0],
    })
}

/// Extracts the height channel of a decoded image. Integer samples map to [0, 1]; float samples
/// are taken as they are and must be finite.
pub fn height_from_image(image: &RawImage, channel: HeightChannel) -> Result<HeightMap> {
    let c = image.channels;
    let weights = channel_weights(channel, c)?;
    // A single channel is copied exactly; mixes are weighted sums in channel order.
    let single = weights.iter().position(|&w| w == 1.0);
    fn extract<S: Copy>(
        samples: &[S],
        c: usize,
        single: Option<usize>,
        weights: &[f32; 4],
        unit: impl Fn(S) -> f32,
    ) -> Vec<f32> {
        match single {
            Some(0) if c == 1 => samples.iter().map(|&s| unit(s)).collect(),
            Some(k) => samples.chunks_exact(c).map(|t| unit(t[k])).collect(),
            None => samples
                .chunks_exact(c)
                .map(|t| t.iter().zip(weights).map(|(&s, &w)| w * unit(s)).sum())
                .collect(),
        }
    }
    let data = match &image.samples {
        Samples::U8(v) => extract(v, c, single, &weights, |s| f32::from(s) / 255.0),
        Samples::U16(v) => extract(v, c, single, &weights, |s| f32::from(s) / 65535.0),
        Samples::F32(v) => extract(v, c, single, &weights, |s| s),
    };
    let map = HeightMap::from_vec(image.width, image.height, data)?;
    crate::normals::check_finite_heights(&map)?;
    Ok(map)
}

/// The streaming PNG path of [`read_height`]; `None` when the file is not a non-interlaced PNG.
fn read_png_height_streaming(
    path: &Path,
    channel: HeightChannel,
    limits: &Limits,
) -> Result<Option<(HeightMap, SourceInfo)>> {
    use std::io::BufRead;
    let io_err = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let file = fs::File::open(path).map_err(io_err)?;
    let mut buffered = std::io::BufReader::with_capacity(1 << 16, file);
    if !buffered
        .fill_buf()
        .map_err(io_err)?
        .starts_with(b"\x89PNG\r\n\x1a\n")
    {
        return Ok(None);
    }
    let (mut reader, tags) = png_reader(buffered, path, limits)?;
    let info = reader.info();
    if info.interlaced {
        return Ok(None);
    }
    let (width, height) = (info.width as usize, info.height as usize);
    let (color, depth) = reader.output_color_type();
    let c = color.samples();
    let weights = channel_weights(channel, c).map_err(|e| e.with_path(path))?;
    let single = weights.iter().position(|&w| w == 1.0);
    let sixteen = match depth {
        png::BitDepth::Sixteen => true,
        png::BitDepth::Eight => false,
        other => {
            return Err(unsupported(
                path,
                format!("unexpected PNG bit depth {other:?}"),
            ))
        }
    };
    let mut data = Vec::with_capacity(width * height);
    for _ in 0..height {
        let row = reader
            .next_row()
            .map_err(|e| png_error(path, e))?
            .ok_or_else(|| unsupported(path, "PNG ends before its last row"))?;
        let row = row.data();
        // The same arithmetic as `height_from_image` (value / max, weighted in channel order),
        // one tight loop per case.
        let unit16 = |b: &[u8]| f32::from(u16::from_be_bytes([b[0], b[1]])) / 65535.0;
        let unit8 = |b: u8| f32::from(b) / 255.0;
        match (sixteen, single) {
            // Grey 16-bit, the usual height map: a plain loop over slices, which vectorises.
            (true, Some(0)) if c == 1 => {
                let start = data.len();
                data.resize(start + width, 0.0);
                for (d, b) in data[start..].iter_mut().zip(row.chunks_exact(2)) {
                    *d = unit16(b);
                }
            }
            (true, Some(k)) => data.extend(row.chunks_exact(2 * c).map(|t| unit16(&t[2 * k..]))),
            (false, Some(k)) => data.extend(row.chunks_exact(c).map(|t| unit8(t[k]))),
            (true, None) => data.extend(row.chunks_exact(2 * c).map(|t| {
                t.chunks_exact(2)
                    .zip(&weights)
                    .map(|(b, &w)| w * unit16(b))
                    .sum::<f32>()
            })),
            (false, None) => data.extend(row.chunks_exact(c).map(|t| {
                t.iter()
                    .zip(&weights)
                    .map(|(&b, &w)| w * unit8(b))
                    .sum::<f32>()
            })),
        }
    }
    let heights = HeightMap::from_vec(width, height, data)?;
    let info = SourceInfo {
        format: Format::Png,
        bits: if sixteen { 16 } else { 8 },
        channels: c,
        tags,
    };
    Ok(Some((heights, info)))
}

/// What a decoded file was, kept after its samples are dropped.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceInfo {
    /// The file format.
    pub format: Format,
    /// Bits per sample: 8, 16 or 32 (float).
    pub bits: u32,
    /// Samples per texel.
    pub channels: usize,
    /// Colour-space tags.
    pub tags: ColorTags,
}

impl RawImage {
    /// What this image was, without its samples.
    pub fn info(&self) -> SourceInfo {
        SourceInfo {
            format: self.format,
            bits: self.samples.bits(),
            channels: self.channels,
            tags: self.tags.clone(),
        }
    }
}

/// Reads the height map at `path`. The decoded samples are dropped as soon as the heights are
/// extracted, so only one copy of the map is alive.
///
/// Non-interlaced PNG files, the common case, are streamed: each row is decoded and turned into
/// f32 heights at once, so neither the file nor its integer samples are held in memory (at
/// 4096 x 4096, 16-bit, that saves about 100 MiB of page faults and two passes over the data).
pub fn read_height(
    path: &Path,
    channel: HeightChannel,
    limits: &Limits,
) -> Result<(HeightMap, SourceInfo)> {
    if let Some(streamed) = read_png_height_streaming(path, channel, limits)? {
        return Ok(streamed);
    }
    let image = read_image(path, limits)?;
    let heights = height_from_image(&image, channel).map_err(|e| e.with_path(path))?;
    Ok((heights, image.info()))
}

/// The formats bumpbake writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputFormat {
    /// PNG, 8 or 16 bits.
    Png,
    /// TIFF, 8 or 16 bits.
    Tiff,
    /// OpenEXR, 32-bit float, ZIP compressed, scan lines in increasing order (reproducible bytes).
    Exr,
}

impl OutputFormat {
    /// The output format named by `path`'s extension.
    pub fn from_path(path: &Path) -> Result<OutputFormat> {
        match Format::from_extension(path) {
            Some(Format::Png) => Ok(OutputFormat::Png),
            Some(Format::Tiff) => Ok(OutputFormat::Tiff),
            Some(Format::Exr) => Ok(OutputFormat::Exr),
            _ => Err(Error::UnsupportedOutput {
                path: path.to_owned(),
            }),
        }
    }
}

/// How hard PNG outputs are compressed: the trade between writing time and file size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PngCompression {
    /// fdeflate's fast mode: several times faster than zlib's default level, larger files.
    #[default]
    Fast,
    /// A balance of speed and size (png's default).
    Balanced,
    /// The smallest files, the slowest.
    High,
}

impl PngCompression {
    fn to_png(self) -> png::Compression {
        match self {
            PngCompression::Fast => png::Compression::Fast,
            PngCompression::Balanced => png::Compression::Balanced,
            PngCompression::High => png::Compression::High,
        }
    }
}

impl std::str::FromStr for PngCompression {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "fast" => Ok(PngCompression::Fast),
            "balanced" => Ok(PngCompression::Balanced),
            "high" => Ok(PngCompression::High),
            _ => Err(format!(
                "unknown PNG compression '{s}' (fast, balanced or high)"
            )),
        }
    }
}

/// Options of the writers. `Default` gives the documented defaults.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct WriteOptions {
    /// PNG compression. Default [`PngCompression::Fast`].
    pub png_compression: PngCompression,
}

/// An image to write: `channels` interleaved samples per texel (1, 2, 3 or 4).
///
/// PNG and TIFF have no two-channel colour type for x + y, so a two-channel image is written to
/// them as RGB with blue = 0 (what BC5 compressors read); OpenEXR stores it as R and G.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputImage {
    /// Width in texels.
    pub width: usize,
    /// Height in texels.
    pub height: usize,
    /// Samples per texel.
    pub channels: usize,
    /// The samples.
    pub samples: Samples,
}

/// Fails when `output` names the same file as `input` (also through links).
pub fn ensure_distinct(input: &Path, output: &Path) -> Result<()> {
    let same = match (fs::canonicalize(input), fs::canonicalize(output)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    #[cfg(unix)]
    let same = same || {
        use std::os::unix::fs::MetadataExt;
        match (fs::metadata(input), fs::metadata(output)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    };
    if same {
        return Err(Error::OutputIsInput {
            path: output.to_owned(),
        });
    }
    Ok(())
}

/// Encodes `image` in the format of `path`'s extension into memory.
pub fn encode_image(image: &OutputImage, path: &Path) -> Result<Vec<u8>> {
    encode_image_with(image, path, &WriteOptions::default())
}

/// [`encode_image`] with writer options.
pub fn encode_image_with(
    image: &OutputImage,
    path: &Path,
    options: &WriteOptions,
) -> Result<Vec<u8>> {
    let format = OutputFormat::from_path(path)?;
    let mut bytes = Cursor::new(Vec::new());
    encode_into(image, format, path, options, &mut bytes)?;
    Ok(bytes.into_inner())
}

/// Writes `image` to `path` atomically: to a temporary file beside it, renamed when complete.
/// A failed write leaves no file behind.
pub fn write_image(image: &OutputImage, path: &Path) -> Result<()> {
    write_image_with(image, path, &WriteOptions::default())
}

/// [`write_image`] with writer options.
pub fn write_image_with(image: &OutputImage, path: &Path, options: &WriteOptions) -> Result<()> {
    let format = OutputFormat::from_path(path)?;
    write_atomically(path, |file| encode_into(image, format, path, options, file))
}

/// Temporary files are created private (0600); an output gets the permissions of the file it
/// replaces, or the usual 0644 for a new file, so build farms and other users can read it.
fn set_output_mode(file: &fs::File, path: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = fs::metadata(path)
            .map(|m| m.permissions().mode() & 0o7777)
            .unwrap_or(0o644);
        file.set_permissions(fs::Permissions::from_mode(mode))?;
    }
    #[cfg(not(unix))]
    let _ = (file, path);
    Ok(())
}

fn output_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    }
}

/// Writes every `(path, bytes)` or none, for commands with several outputs. Each file is written,
/// given its mode and synced to a temporary file beside its target first (a failure there leaves
/// nothing); then each existing target is moved aside and the temporary file renamed into place.
/// If a step fails, the targets this call renamed are removed and the moved-aside files put back,
/// so the disk is as it was; on success the moved-aside files are deleted.
pub fn write_all_or_none(files: Vec<(PathBuf, Vec<u8>)>) -> Result<()> {
    let mut staged = Vec::with_capacity(files.len());
    for (path, bytes) in files {
        let io_err = |source| Error::Io {
            path: path.clone(),
            source,
        };
        let mut temp = tempfile::Builder::new()
            .prefix(".bumpbake-")
            .suffix(".tmp")
            .tempfile_in(output_dir(&path))
            .map_err(io_err)?;
        temp.write_all(&bytes).map_err(io_err)?;
        set_output_mode(temp.as_file(), &path).map_err(io_err)?;
        temp.as_file().sync_all().map_err(io_err)?;
        staged.push((path, temp.into_temp_path()));
    }
    // Puts a moved-aside file back over `target`.
    let restore = |target: &Path, backup: tempfile::TempPath| {
        if fs::rename(&backup, target).is_ok() {
            // Renamed away: its drop must not delete the (now restored) target's old path.
            let _ = backup.keep();
        }
    };
    // (target, what it held before, if anything)
    let mut done: Vec<(PathBuf, Option<tempfile::TempPath>)> = Vec::with_capacity(staged.len());
    let undo = |done: &mut Vec<(PathBuf, Option<tempfile::TempPath>)>| {
        for (target, backup) in done.drain(..).rev() {
            let _ = fs::remove_file(&target);
            if let Some(backup) = backup {
                restore(&target, backup);
            }
        }
    };
    for (path, temp) in staged {
        let io_err = |source| Error::Io {
            path: path.clone(),
            source,
        };
        let existing = fs::symlink_metadata(&path)
            .map(|m| m.is_file())
            .unwrap_or(false);
        let backup = if existing {
            let moved = tempfile::Builder::new()
                .prefix(".bumpbake-backup-")
                .suffix(".tmp")
                .tempfile_in(output_dir(&path))
                .map(|t| t.into_temp_path())
                .and_then(|backup| fs::rename(&path, &backup).map(|()| backup));
            match moved {
                Ok(backup) => Some(backup),
                Err(e) => {
                    undo(&mut done);
                    return Err(io_err(e));
                }
            }
        } else {
            None
        };
        if let Err(e) = temp.persist(&path) {
            if let Some(backup) = backup {
                restore(&path, backup);
            }
            undo(&mut done);
            return Err(io_err(e.error));
        }
        done.push((path, backup));
    }
    // Success: dropping the moved-aside files deletes them.
    Ok(())
}

/// Runs `write` on a temporary file in `path`'s directory and renames it to `path` on success.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<fs::File>) -> Result<()>,
) -> Result<()> {
    let io_err = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let dir = output_dir(path);
    let temp = tempfile::Builder::new()
        .prefix(".bumpbake-")
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(io_err)?;
    let (file, temp_path) = temp.into_parts();
    let mut writer = BufWriter::new(file);
    // On any error `temp_path` is dropped here, which deletes the partial file.
    write(&mut writer)?;
    let file = writer.into_inner().map_err(|e| io_err(e.into_error()))?;
    set_output_mode(&file, path).map_err(io_err)?;
    file.sync_all().map_err(io_err)?;
    drop(file);
    temp_path.persist(path).map_err(|e| io_err(e.error))?;
    Ok(())
}

fn encode_into<W: Write + std::io::Seek>(
    image: &OutputImage,
    format: OutputFormat,
    path: &Path,
    options: &WriteOptions,
    out: &mut W,
) -> Result<()> {
    let expected = image.width * image.height * image.channels;
    if image.samples.len() != expected || !(1..=4).contains(&image.channels) {
        return Err(Error::InvalidOption(format!(
            "internal: {} samples for a {} x {} x {} image",
            image.samples.len(),
            image.width,
            image.height,
            image.channels
        )));
    }
    match format {
        OutputFormat::Png => encode_png(image, path, options.png_compression, out),
        OutputFormat::Tiff => encode_tiff(image, path, out),
        OutputFormat::Exr => encode_exr(image, path, out),
    }
}

/// Two-channel images become RGB with blue 0 for formats without a two-channel colour type.
fn expand_rg<T: Copy + Default>(samples: &[T]) -> Vec<T> {
    samples
        .chunks_exact(2)
        .flat_map(|p| [p[0], p[1], T::default()])
        .collect()
}

/// The samples as PNG and TIFF store them: two-channel images widened to RGB with blue 0.
/// Floats are refused: those formats hold integers here.
fn integer_samples<'a>(image: &'a OutputImage, path: &Path) -> Result<IntegerSamples<'a>> {
    use std::borrow::Cow;
    let widen = image.channels == 2;
    Ok(match &image.samples {
        Samples::U8(v) => IntegerSamples::U8(if widen {
            Cow::Owned(expand_rg(v))
        } else {
            Cow::Borrowed(v)
        }),
        Samples::U16(v) => IntegerSamples::U16(if widen {
            Cow::Owned(expand_rg(v))
        } else {
            Cow::Borrowed(v)
        }),
        Samples::F32(_) => {
            return Err(Error::InvalidOption(format!(
                "{}: PNG and TIFF store integers here; write float data to .exr",
                path.display()
            )))
        }
    })
}

/// Integer samples, borrowed when no widening is needed (an 8-bit RGB map is written as is).
enum IntegerSamples<'a> {
    U8(std::borrow::Cow<'a, [u8]>),
    U16(std::borrow::Cow<'a, [u16]>),
}

fn encode_png<W: Write>(
    image: &OutputImage,
    path: &Path,
    compression: PngCompression,
    out: &mut W,
) -> Result<()> {
    let encode_err = |e: png::EncodingError| Error::Encode {
        path: path.to_owned(),
        source: image::ImageError::Encoding(image::error::EncodingError::new(
            image::error::ImageFormatHint::Exact(image::ImageFormat::Png),
            e,
        )),
    };
    let (color, channels) = match image.channels {
        1 => (png::ColorType::Grayscale, 1),
        2 | 3 => (png::ColorType::Rgb, 3),
        _ => (png::ColorType::Rgba, 4),
    };
    let (depth, bytes): (_, std::borrow::Cow<[u8]>) = match integer_samples(image, path)? {
        IntegerSamples::U8(v) => (png::BitDepth::Eight, v),
        IntegerSamples::U16(v) => (
            png::BitDepth::Sixteen,
            v.iter()
                .flat_map(|s| s.to_be_bytes())
                .collect::<Vec<u8>>()
                .into(),
        ),
    };
    debug_assert_eq!(
        bytes.len(),
        image.width * image.height * channels * (depth as usize / 8)
    );
    let mut encoder = png::Encoder::new(out, image.width as u32, image.height as u32);
    encoder.set_color(color);
    encoder.set_depth(depth);
    // Fast (the default) is fdeflate-based: several times faster than zlib's default level, with
    // files up to 80 % larger on smooth normal maps (README, Peers); `High` trades back.
    encoder.set_compression(compression.to_png());
    let mut writer = encoder.write_header().map_err(encode_err)?;
    writer.write_image_data(&bytes).map_err(encode_err)?;
    writer.finish().map_err(encode_err)?;
    Ok(())
}

/// Writes an 8-bit RGB PNG whose rows are produced in bands by `produce(rows, bytes)` (3 bytes a
/// texel), atomically. Producing band k + 1 runs in parallel with compressing band k (rayon's
/// `join`), so the caller's work hides behind the sequential encoder. The pixels are those
/// [`write_image`] writes (the bytes differ: the stream is cut into smaller IDAT chunks).
pub fn write_png_rgb8_bands(
    path: &Path,
    width: usize,
    height: usize,
    band_rows: usize,
    compression: PngCompression,
    produce: impl Fn(std::ops::Range<usize>, &mut [u8]) + Sync,
) -> Result<()> {
    if OutputFormat::from_path(path)? != OutputFormat::Png {
        return Err(Error::UnsupportedOutput {
            path: path.to_owned(),
        });
    }
    let encode_err = |e: png::EncodingError| Error::Encode {
        path: path.to_owned(),
        source: image::ImageError::Encoding(image::error::EncodingError::new(
            image::error::ImageFormatHint::Exact(image::ImageFormat::Png),
            e,
        )),
    };
    let band_rows = band_rows.clamp(1, height.max(1));
    let band = |k: usize| k * band_rows..((k + 1) * band_rows).min(height);
    let bands = height.div_ceil(band_rows);
    write_atomically(path, |file| {
        let mut encoder = png::Encoder::new(file, width as u32, height as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(compression.to_png());
        let mut writer = encoder.write_header().map_err(encode_err)?;
        let mut stream = writer.stream_writer().map_err(encode_err)?;
        let mut current = vec![0u8; band_rows * width * 3];
        let mut next = vec![0u8; band_rows * width * 3];
        let first = band(0);
        produce(first.clone(), &mut current[..first.len() * width * 3]);
        for k in 0..bands {
            let rows = band(k);
            let bytes = &current[..rows.len() * width * 3];
            let (written, ()) = rayon::join(
                || stream.write_all(bytes),
                || {
                    if k + 1 < bands {
                        let following = band(k + 1);
                        produce(following.clone(), &mut next[..following.len() * width * 3]);
                    }
                },
            );
            written.map_err(|source| Error::Io {
                path: path.to_owned(),
                source,
            })?;
            std::mem::swap(&mut current, &mut next);
        }
        stream.finish().map_err(encode_err)?;
        // Writes the end chunk and reports its errors (a dropped writer would swallow them).
        writer.finish().map_err(encode_err)?;
        Ok(())
    })
}

fn encode_tiff<W: Write + std::io::Seek>(
    image: &OutputImage,
    path: &Path,
    out: &mut W,
) -> Result<()> {
    use image::ImageEncoder;
    let encode_err = |source| Error::Encode {
        path: path.to_owned(),
        source,
    };
    use image::ExtendedColorType as C;
    let channels = if image.channels == 2 {
        3
    } else {
        image.channels
    };
    let (color, bytes): (_, std::borrow::Cow<[u8]>) = match integer_samples(image, path)? {
        IntegerSamples::U8(v) => ([C::L8, C::La8, C::Rgb8, C::Rgba8][channels - 1], v),
        IntegerSamples::U16(v) => (
            [C::L16, C::La16, C::Rgb16, C::Rgba16][channels - 1],
            v.iter()
                .flat_map(|s| s.to_ne_bytes())
                .collect::<Vec<u8>>()
                .into(),
        ),
    };
    image::codecs::tiff::TiffEncoder::new(out)
        .write_image(&bytes, image.width as u32, image.height as u32, color)
        .map_err(encode_err)
}

fn encode_exr<W: Write + std::io::Seek>(
    image: &OutputImage,
    path: &Path,
    out: &mut W,
) -> Result<()> {
    use exr::prelude::*;
    let names: &[&str] = match image.channels {
        1 => &["Y"],
        2 => &["R", "G"],
        3 => &["R", "G", "B"],
        _ => &["R", "G", "B", "A"],
    };
    let n = image.width * image.height;
    let values: Vec<f32> = match &image.samples {
        Samples::F32(v) => v.clone(),
        other => (0..other.len()).map(|i| other.unit(i)).collect(),
    };
    let channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = names
        .iter()
        .enumerate()
        .map(|(c, name)| {
            let plane: Vec<f32> = (0..n).map(|i| values[i * image.channels + c]).collect();
            AnyChannel::new(*name, FlatSamples::F32(plane))
        })
        .collect();
    let encoding = Encoding {
        compression: Compression::ZIP16,
        blocks: Blocks::ScanLines,
        // Increasing order makes the bytes reproducible; the default order is not.
        line_order: LineOrder::Increasing,
    };
    let layer = Layer::new(
        (image.width, image.height),
        LayerAttributes::default(),
        encoding,
        AnyChannels::sort(channels),
    );
    Image::from_layer(layer)
        .write()
        .to_buffered(out)
        .map_err(|source| crate::error::Error::Exr {
            path: path.to_owned(),
            source,
        })
}
