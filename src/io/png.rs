//! PNG: decoding (all bit depths and colour types; palettes and low depths expand to 8 bits) and
//! encoding (8/16-bit grey, RGB, RGBA), including the banded writer that overlaps producing rows
//! with compressing them.

use std::io::{Cursor, Seek, SeekFrom, Write};
use std::path::Path;

use crate::error::{Error, Result};
use crate::image::{ColorTags, Format, OutputImage, RawImage, Samples};

use super::{check_size, integer_samples, unsupported, IntegerSamples, Limits, PngCompression};

/// Room the PNG decoder gets for metadata chunks it keeps (eXIf, which it cannot skip; PLTE,
/// tRNS and the like are small) beside its row buffers.
pub(super) const PNG_METADATA_BYTES: usize = 16 << 20;

pub(super) fn png_error(path: &Path, err: png::DecodingError) -> Error {
    if let png::DecodingError::LimitsExceeded = err {
        // The size is checked before the decoder runs, so only a metadata chunk gets here.
        return unsupported(
            path,
            format!(
                "PNG metadata chunk larger than the {} MiB bumpbake allows for metadata",
                PNG_METADATA_BYTES >> 20
            ),
        );
    }
    Error::Decode {
        path: path.to_owned(),
        source: image::ImageError::Decoding(image::error::DecodingError::new(
            image::error::ImageFormatHint::Exact(image::ImageFormat::Png),
            err,
        )),
    }
}

/// The width and height in a PNG's IHDR chunk, from the first bytes of the file, and the most
/// bytes a pixel [`decode_png`] takes for it ([`decoded_bytes_per_pixel`]; a tRNS chunk, which
/// IHDR does not tell of, adds an alpha that the decoder's own check, [`png_reader`], counts);
/// `None` when they do not hold a valid signature and IHDR.
pub(super) fn png_size(prefix: &[u8]) -> Option<((u32, u32), u64)> {
    let mut decoder = png::Decoder::new(Cursor::new(prefix));
    let info = decoder.read_header_info().ok()?;
    let samples = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb | png::ColorType::Indexed => 3,
        png::ColorType::Rgba => 4,
    };
    let sixteen = info.bit_depth == png::BitDepth::Sixteen;
    Some((
        (info.width, info.height),
        decoded_bytes_per_pixel(samples, sixteen),
    ))
}

/// The bytes a pixel of `samples` samples takes in [`decode_png`]: the decoder's frame buffer,
/// and for 16-bit samples their native-endian copy beside it.
fn decoded_bytes_per_pixel(samples: u64, sixteen: bool) -> u64 {
    if sixteen {
        samples * 4
    } else {
        samples
    }
}

/// Whether the PNG that `source` is positioned at (its signature) has an iCCP chunk before its
/// first IDAT. Only the chunk headers are read: the profile is never inflated (the decoder
/// skips it, so a small chunk that inflates to gigabytes costs nothing). The position is
/// restored. Stops at the first chunk header that cannot be read; the decoder reports those.
fn has_iccp<R: std::io::BufRead + Seek>(source: &mut R) -> std::io::Result<bool> {
    let start = source.stream_position()?;
    let mut walk = || -> std::io::Result<bool> {
        source.seek_relative(8)?;
        loop {
            let mut head = [0u8; 8];
            if source.read_exact(&mut head).is_err() {
                return Ok(false);
            }
            let length = u32::from_be_bytes([head[0], head[1], head[2], head[3]]);
            match &head[4..] {
                b"iCCP" => return Ok(true),
                b"IDAT" | b"IEND" => return Ok(false),
                // The PNG limit on a chunk length; the decoder refuses the chunk.
                _ if length > i32::MAX as u32 => return Ok(false),
                // The data and the CRC.
                _ => source.seek_relative(i64::from(length) + 4)?,
            }
        }
    };
    let found = walk();
    source.seek(SeekFrom::Start(start))?;
    found
}

/// A PNG reader past the header, with the size checked against the limits and the colour tags
/// read. Palettes and low bit depths expand to 8 bits; 16-bit samples stay 16-bit.
///
/// The size in IHDR is checked before anything else is read ([`Error::TooLarge`] names it).
/// The decoder's allocations are bounded by its row buffers and [`PNG_METADATA_BYTES`]: text
/// and ICC chunks are skipped, never inflated (the ICC tag comes from [`has_iccp`]). The CRCs
/// of all chunks and the zlib Adler-32 of the image data are verified.
///
/// `whole`: the frame is to be decoded into one buffer, and this many other bytes (the file
/// held in memory) count with it against `max-memory`; `None` for a reader that takes rows one
/// at a time (its caller checks what it keeps).
pub(super) fn png_reader<R: std::io::BufRead + Seek>(
    mut source: R,
    path: &Path,
    limits: &Limits,
    whole: Option<u64>,
) -> Result<(png::Reader<R>, ColorTags)> {
    let io_err = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let icc = has_iccp(&mut source).map_err(io_err)?;
    let mut decoder = png::Decoder::new_with_limits(
        source,
        png::Limits {
            bytes: PNG_METADATA_BYTES,
        },
    );
    decoder.set_transformations(png::Transformations::EXPAND);
    decoder.set_ignore_iccp_chunk(true);
    decoder.set_ignore_text_chunk(true);
    decoder.ignore_checksums(false);
    let (width, height) = {
        let info = decoder.read_header_info().map_err(|e| png_error(path, e))?;
        (info.width, info.height)
    };
    check_size(path, width.into(), height.into(), limits)?;
    // A row after expansion is at most 8 bytes a pixel (16-bit RGBA) and a filter byte; the
    // decoder keeps a row or two.
    let rows = (width as usize).saturating_add(1).saturating_mul(16);
    decoder.set_limits(png::Limits {
        bytes: rows.saturating_add(PNG_METADATA_BYTES),
    });
    let reader = decoder.read_info().map_err(|e| png_error(path, e))?;
    let info = reader.info();
    let size = (u64::from(info.width), u64::from(info.height));
    check_size(path, size.0, size.1, limits)?;
    if let Some(other_bytes) = whole {
        let (color, depth) = reader.output_color_type();
        let per_pixel =
            decoded_bytes_per_pixel(color.samples() as u64, depth == png::BitDepth::Sixteen);
        limits.check_whole(path, size, per_pixel, other_bytes, "PNG")?;
    }
    let tags = ColorTags {
        srgb: info.srgb.is_some(),
        gamma: info.gama_chunk.map(|g| g.into_value()),
        icc,
    };
    Ok((reader, tags))
}

pub(super) fn decode_png(bytes: &[u8], path: &Path, limits: &Limits) -> Result<RawImage> {
    let (mut reader, tags) =
        png_reader(Cursor::new(bytes), path, limits, Some(bytes.len() as u64))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| unsupported(path, "image too large for this machine's address space"))?;
    let mut buf = vec![0u8; size];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| png_error(path, e))?;
    // The rest of the file to IEND, every chunk's CRC checked: the streamed reader does the same.
    reader.finish().map_err(|e| png_error(path, e))?;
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
    RawImage::new(
        frame.width as usize,
        frame.height as usize,
        channels,
        samples,
        Format::Png,
        tags,
    )
    .map_err(|e| e.with_path(path))
}

pub(super) fn encode_png<W: Write>(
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

/// Writes an 8-bit RGB PNG whose rows `produce(rows, bytes)` fills in bands (3 bytes a texel),
/// top to bottom, atomically: [`super::write_png_rgb_bands`] with a producer that cannot fail.
/// The pixels are those [`super::write_image`] writes (the bytes differ: bumpbake's banded
/// writer filters and cuts the stream itself).
pub fn write_png_rgb8_bands(
    path: &Path,
    width: usize,
    height: usize,
    band_rows: usize,
    compression: PngCompression,
    produce: impl Fn(std::ops::Range<usize>, &mut [u8]) + Sync,
) -> Result<()> {
    let layout = super::PngBands {
        width,
        height,
        bits: 8,
        band_rows,
        top_rows_last: 0,
    };
    super::write_png_rgb_bands(path, layout, compression, |rows, out| {
        produce(rows, out);
        Ok(())
    })
}
