//! Reading and writing maps: PNG, TIFF, TGA, JPEG and OpenEXR, and GPU textures in DDS and KTX2
//! ([`Texture`]), with decode limits and atomic writes.
//!
//! Decoders work on bytes in memory ([`decode_image`]); [`read_image`] is the thin path wrapper,
//! which reads a file's header first and the rest through a bound on its length.
//! Sizes are checked against [`Limits`] from the file's header, before any pixel buffer is
//! allocated: the memory the decode would take (and the caller's own buffers,
//! [`Limits::caller_bytes_per_pixel`]) against [`Limits::max_memory`], so a forged header cannot
//! exhaust memory. Outputs go to a temporary file in the
//! target directory that is renamed over the target only when complete.

mod cleanup;
mod dds;
mod exr;
mod fs;
mod height;
mod ktx;
mod limits;
mod other;
mod png;
mod png_bands;
mod png_split;
mod png_unfilter;
mod rows;
mod texture;

use std::io::{Cursor, Write};
use std::path::Path;

use crate::error::{Error, Result};
use crate::image::{Format, OutputImage, RawImage, Samples};

pub use cleanup::remove_pending_outputs_then;
pub use exr::EXR_BAND_LINES;
pub use fs::{
    check_output_set, defer_syncs, ensure_distinct, output_dir, remove_stale_temporaries,
    same_file, sync_deferred, write_all_or_none, write_atomically,
};
pub use height::{
    height_from_image, read_height, read_height_threaded, HeightChannel, PngHeightRows,
};
pub(crate) use height::{send_filtered_rows, PngRowStage, ReceivedRows};
pub use limits::{physical_memory, ByteSize, Limits, FALLBACK_MAX_MEMORY};
pub use other::write_tiff_rgb_bands;
pub use png::write_png_rgb8_bands;
pub use png_bands::{write_png_rgb_bands, PngBands};
pub(crate) use png_split::{PngInflate, QUEUED_MESSAGES as PNG_QUEUED_MESSAGES};
pub use rows::{ExrHeightRows, HeightRows, TiffHeightRows};
pub use texture::{
    decode_blocks, decode_texture, encode_texture, mip_sizes, read_texture, texture_image,
    write_texture, Container, GpuFormat, Texture,
};

/// How much of a file is read before its header is checked.
const PREFIX_BYTES: usize = 64 << 10;

/// The bytes a file may hold for each pixel of its image (OpenEXR: see [`read_image`]).
const FILE_BYTES_PER_PIXEL: u64 = 32;

/// The bytes a file may hold beyond its pixels: profiles, text, thumbnails, other metadata.
const FILE_METADATA_BYTES: u64 = 64 << 20;

/// Reads and decodes the image at `path`.
///
/// The file is read in two steps, so that a forged, sparse or endless file (`/dev/zero`) costs
/// no memory. First its first 64 KiB: the format comes from them and, when the header lies
/// there, the image size, checked against `limits` at once: the decoded samples, the caller's
/// bytes a pixel and the file itself against `max-memory` ([`Error::OverMemory`]), the pixels
/// against `max-pixels` ([`Error::TooLarge`]). Then the rest,
/// through a bound on its length: **32 bytes for each pixel plus 64 MiB** of metadata, the
/// pixels being the header's (when the header is not in the first 64 KiB: `max-memory` bytes,
/// or 32 bytes for each of `max-pixels` pixels and 64 MiB if that is less). A longer file is refused ([`Error::FileTooLarge`]) without being read (a regular
/// file's length is known; a pipe or a device is read to one byte past the bound).
///
/// 32 bytes a pixel hold every encoding at its largest: a 16-bit RGBA PNG stored without
/// compression (8 bytes a pixel and a filter byte a row), a 64-bit float RGBA TIFF (32), an RLE
/// TGA (5), a Huffman-coded JPEG of 4 components of 12 bits, every byte stuffed (under 31). An
/// OpenEXR file holds any number of channels, so its bound comes from its headers: for each
/// part, its pixels times 64 bytes (chunk headers and offsets) plus 4 times the bytes of all its
/// channels (mip and rip levels add at most 3 times the area, and a compressor that would grow
/// a block stores it raw).
pub fn read_image(path: &Path, limits: &Limits) -> Result<RawImage> {
    let bytes = read_bounded(path, limits)?;
    decode_image(&bytes, path, limits)
}

/// The bytes of the file at `path`, read as [`read_image`] reads them: its first 64 KiB, then the
/// rest through the bound its header (or the pixel limit) gives.
pub(crate) fn read_bounded(path: &Path, limits: &Limits) -> Result<Vec<u8>> {
    use std::io::Read;
    let io_err = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io_err)?;
    let mut bytes = Vec::new();
    (&mut file)
        .take(PREFIX_BYTES as u64)
        .read_to_end(&mut bytes)
        .map_err(io_err)?;
    if bytes.len() < PREFIX_BYTES {
        // The whole file.
        return Ok(bytes);
    }
    let format = detect_format(&bytes, path);
    if signature_format(&bytes).is_none() && format != Some(Format::Tga) {
        // No signature of a format that has one: the decoder refuses it from these bytes.
        decode_image(&bytes, path, limits)?;
    }
    let bound = file_bound(&bytes, format, path, limits)?;
    let length = file
        .metadata()
        .ok()
        .filter(|m| m.is_file())
        .map(|m| m.len());
    bound.check(length.unwrap_or(0), path)?;
    if let (Some(length), Some(decoded)) = (length, &bound.decoded) {
        let other_bytes = length.saturating_add(decoded.other_bytes);
        limits.check_whole(
            path,
            decoded.size,
            decoded.bytes_per_pixel,
            other_bytes,
            decoded.name,
        )?;
    }
    let most = bound.bytes.saturating_add(1);
    if let Some(length) = length {
        // One allocation for a file of known length; if it fails, reading reports it.
        let more = length.min(most).saturating_sub(bytes.len() as u64);
        let _ = bytes.try_reserve_exact(usize::try_from(more).unwrap_or(usize::MAX));
    }
    let rest = most.saturating_sub(bytes.len() as u64);
    (&mut file)
        .take(rest)
        .read_to_end(&mut bytes)
        .map_err(io_err)?;
    bound.check(bytes.len() as u64, path)?;
    Ok(bytes)
}

/// The most bytes a file may hold ([`read_image`]), and what they allow for.
pub(crate) struct FileBound {
    /// The bound in bytes.
    pub bytes: u64,
    /// What it allows for, as [`Error::FileTooLarge`] words it.
    pub basis: String,
    /// What decoding the file will hold, when the header says: what [`read_image`] checks
    /// against `max-memory` with the file's length before reading it.
    pub decoded: Option<Decoded>,
}

/// What decoding a file will hold beside the file's own bytes ([`FileBound::decoded`]): the
/// same figures the decoder checks, so that the first refusal names the whole requirement.
pub(crate) struct Decoded {
    /// Width and height from the header.
    pub size: (u64, u64),
    /// The most bytes a pixel its decoded samples take.
    pub bytes_per_pixel: u64,
    /// Bytes the decoder holds besides (an OpenEXR block of all channels).
    pub other_bytes: u64,
    /// What is decoded, as the refusal words it ("PNG", "OpenEXR layer").
    pub name: &'static str,
}

impl FileBound {
    /// Fails when a file of `length` bytes is longer than the bound.
    pub fn check(&self, length: u64, path: &Path) -> Result<()> {
        if length > self.bytes {
            return Err(Error::FileTooLarge {
                path: path.to_owned(),
                limit: self.bytes,
                basis: self.basis.clone(),
            });
        }
        Ok(())
    }
}

/// The bound on the length of a file of `format` whose first bytes are `prefix`
/// ([`read_image`]). A size read from the header is checked against `limits` first.
pub(crate) fn file_bound(
    prefix: &[u8],
    format: Option<Format>,
    path: &Path,
    limits: &Limits,
) -> Result<FileBound> {
    let sized = |name: &'static str, (width, height): (u64, u64), bytes_per_pixel: u64| {
        check_size(path, width, height, limits)?;
        Ok(FileBound {
            bytes: (width * height)
                .saturating_mul(FILE_BYTES_PER_PIXEL)
                .saturating_add(FILE_METADATA_BYTES),
            basis: format!("a {width} x {height} {name}"),
            decoded: Some(Decoded {
                size: (width, height),
                bytes_per_pixel,
                other_bytes: 0,
                name,
            }),
        })
    };
    let widen = |(w, h): (u32, u32)| (u64::from(w), u64::from(h));
    match format {
        Some(Format::Png) => {
            if let Some((size, bytes_per_pixel)) = png::png_size(prefix) {
                return sized("PNG", widen(size), bytes_per_pixel);
            }
        }
        Some(Format::Tga) => {
            if let Some(size) = other::tga_size(prefix) {
                // The image crate decodes TGA to 8-bit grey, RGB or RGBA.
                return sized("TGA", widen(size), 4);
            }
        }
        Some(Format::Jpeg) => {
            if let Some(size) = other::jpeg_size(prefix) {
                // 8-bit samples, at most 4 components (CMYK is converted to RGB).
                return sized("JPEG", widen(size), 4);
            }
        }
        Some(Format::Tiff) => {
            if let Some((size, bytes_per_pixel)) = other::tiff_layout(prefix) {
                return sized("TIFF", widen(size), bytes_per_pixel);
            }
        }
        Some(Format::Exr) => {
            if let Some((pixel_bytes, decoded)) = exr::exr_file_bytes(prefix, path, limits)? {
                return Ok(FileBound {
                    bytes: pixel_bytes.saturating_add(FILE_METADATA_BYTES),
                    basis: "the OpenEXR parts its headers describe".into(),
                    decoded,
                });
            }
        }
        Some(f @ (Format::Dds | Format::Ktx2)) => {
            if let Some(header) = texture::texture_header(prefix, f, path)? {
                check_size(path, header.width, header.height, limits)?;
                return Ok(FileBound {
                    bytes: header.file_bytes.saturating_add(FILE_METADATA_BYTES),
                    basis: format!(
                        "a {} x {} {}",
                        header.width,
                        header.height,
                        f.name().to_uppercase()
                    ),
                    // Decoded to at most four 16-bit samples a texel (level 0; the chain adds a
                    // third, within the file's own bound above).
                    decoded: Some(Decoded {
                        size: (header.width, header.height),
                        bytes_per_pixel: 8,
                        other_bytes: 0,
                        name: if f == Format::Dds { "DDS" } else { "KTX2" },
                    }),
                });
            }
        }
        None => {}
    }
    // The file is held in memory: it cannot be longer than `max-memory`.
    let by_pixels = limits
        .max_pixels
        .saturating_mul(FILE_BYTES_PER_PIXEL)
        .saturating_add(FILE_METADATA_BYTES);
    Ok(if by_pixels < limits.max_memory {
        FileBound {
            bytes: by_pixels,
            basis: format!(
                "an image of `max-pixels` ({}) pixels (raise `max-pixels`)",
                limits.max_pixels
            ),
            decoded: None,
        }
    } else {
        FileBound {
            bytes: limits.max_memory,
            basis: format!(
                "a file held in `max-memory` ({}) (raise `max-memory`)",
                ByteSize(limits.max_memory)
            ),
            decoded: None,
        }
    })
}

/// Decodes an image held in memory; `path` names it in errors and gives the format of files
/// without a signature (TGA).
pub fn decode_image(bytes: &[u8], path: &Path, limits: &Limits) -> Result<RawImage> {
    if bytes.is_empty() {
        return Err(unsupported(path, "file is empty"));
    }
    match detect_format(bytes, path) {
        Some(Format::Exr) => exr::decode_exr(bytes, path, limits),
        Some(Format::Png) => png::decode_png(bytes, path, limits),
        Some(Format::Tiff) => {
            if let Some(image) = other::decode_float_tiff(bytes, path, limits)? {
                return Ok(image);
            }
            let formats = (Format::Tiff, image::ImageFormat::Tiff);
            other::decode_with_image_crate(bytes, path, formats, limits)
        }
        Some(Format::Tga) => {
            let formats = (Format::Tga, image::ImageFormat::Tga);
            other::decode_with_image_crate(bytes, path, formats, limits)
        }
        Some(Format::Jpeg) => {
            other::check_jpeg_structure(bytes, path, limits)?;
            let formats = (Format::Jpeg, image::ImageFormat::Jpeg);
            other::decode_with_image_crate(bytes, path, formats, limits)
        }
        Some(source @ (Format::Dds | Format::Ktx2)) => {
            let texture = texture::decode_texture(bytes, path, limits)?;
            texture::texture_image(&texture, 0, source).map_err(|e| e.with_path(path))
        }
        None => Err(unsupported(
            path,
            "not a recognised image (PNG, TIFF, TGA, JPEG, OpenEXR, DDS or KTX2)",
        )),
    }
}

/// The format of `bytes` from their signature, falling back on the path's extension (TGA has
/// no signature).
fn detect_format(bytes: &[u8], path: &Path) -> Option<Format> {
    signature_format(bytes).or_else(|| Format::from_extension(path))
}

/// The format of `bytes` from their signature alone.
fn signature_format(bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(&[0x76, 0x2f, 0x31, 0x01]) {
        return Some(Format::Exr);
    }
    if let Some(format) = texture::texture_signature(bytes) {
        return Some(format);
    }
    match image::guess_format(bytes) {
        Ok(image::ImageFormat::Png) => Some(Format::Png),
        Ok(image::ImageFormat::Tiff) => Some(Format::Tiff),
        Ok(image::ImageFormat::Jpeg) => Some(Format::Jpeg),
        _ => None,
    }
}

pub(crate) fn unsupported(path: &Path, reason: impl Into<String>) -> Error {
    Error::Unsupported {
        path: path.to_owned(),
        reason: reason.into(),
    }
}

/// The pixel check of [`Limits::check_pixels`] (the memory is checked where the decoded
/// layout is known).
fn check_size(path: &Path, width: u64, height: u64, limits: &Limits) -> Result<()> {
    limits.check_pixels(path, width, height)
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
    fn to_png(self) -> ::png::Compression {
        match self {
            PngCompression::Fast => ::png::Compression::Fast,
            PngCompression::Balanced => ::png::Compression::Balanced,
            PngCompression::High => ::png::Compression::High,
        }
    }
}

impl std::fmt::Display for PngCompression {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PngCompression::Fast => "fast",
            PngCompression::Balanced => "balanced",
            PngCompression::High => "high",
        })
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

/// How OpenEXR outputs are compressed: ZIP (deflate over blocks of 16 scan lines, what OpenEXR
/// calls ZIP) or none. Float samples' low bytes are close to random, so ZIP keeps 15 to 60 % of
/// them at a cost several times the rest of the run (README, "OpenEXR output").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ExrCompression {
    /// ZIP blocks of 16 scan lines, deflated at zlib-rs's fastest level, in parallel.
    #[default]
    Zip,
    /// Uncompressed scan lines: the quickest to write and to read, the largest files.
    None,
}

impl std::fmt::Display for ExrCompression {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ExrCompression::Zip => "zip",
            ExrCompression::None => "none",
        })
    }
}

impl std::str::FromStr for ExrCompression {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "zip" => Ok(ExrCompression::Zip),
            "none" => Ok(ExrCompression::None),
            _ => Err(format!("unknown OpenEXR compression '{s}' (zip or none)")),
        }
    }
}

/// Options of the writers. `Default` gives the documented defaults.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct WriteOptions {
    /// PNG compression. Default [`PngCompression::Fast`].
    pub png_compression: PngCompression,
    /// OpenEXR compression. Default [`ExrCompression::Zip`].
    pub exr_compression: ExrCompression,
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

/// Writes a `width` x `height` OpenEXR image of `channels` f32 channels (Y, R G, R G B or
/// R G B A) to `path` atomically, its lines produced by `fill(lines, samples)` (interleaved,
/// top to bottom, [`EXR_BAND_LINES`] at a time), ZIP compressed in parallel as they come or
/// stored as they are (`compression`):
/// memory O(width) whatever the height, and the bytes [`write_image`] writes for the same
/// samples, for every thread count.
pub fn write_exr_bands(
    path: &Path,
    (width, height, channels): (usize, usize, usize),
    compression: ExrCompression,
    fill: impl Fn(std::ops::Range<usize>, &mut [f32]) -> Result<()> + Sync,
) -> Result<()> {
    if OutputFormat::from_path(path)? != OutputFormat::Exr || !(1..=4).contains(&channels) {
        return Err(Error::UnsupportedOutput {
            path: path.to_owned(),
        });
    }
    write_atomically(path, |file| {
        exr::write_exr_lines((width, height, channels), compression, path, file, fill)
    })
}

fn encode_into<W: Write + std::io::Seek + Send>(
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
        OutputFormat::Png => png::encode_png(image, path, options.png_compression, out),
        OutputFormat::Tiff => other::encode_tiff(image, path, out),
        OutputFormat::Exr => exr::encode_exr(image, path, options.exr_compression, out),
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
