//! PNG: decoding (all bit depths and colour types; palettes and low depths expand to 8 bits) and
//! encoding (8/16-bit grey, RGB, RGBA), including the banded writer that overlaps producing rows
//! with compressing them.

use std::io::{Cursor, Write};
use std::path::Path;

use crate::error::{Error, Result};
use crate::image::{ColorTags, Format, OutputImage, RawImage, Samples};

use super::fs::write_atomically;
use super::{
    check_size, integer_samples, unsupported, IntegerSamples, Limits, OutputFormat, PngCompression,
};

pub(super) fn png_error(path: &Path, err: png::DecodingError) -> Error {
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
pub(super) fn png_reader<R: std::io::BufRead + std::io::Seek>(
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

pub(super) fn decode_png(bytes: &[u8], path: &Path, limits: &Limits) -> Result<RawImage> {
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
