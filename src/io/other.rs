//! TIFF, TGA and JPEG: decoding through the image crate (8/16-bit, float RGB), float TIFF
//! (16, 32 and 64-bit, grey to RGBA) through the tiff crate, the structure checks the JPEG
//! decoder lacks, the sizes in the headers, and TIFF encoding.

use std::io::{Cursor, Write};
use std::path::Path;

use crate::error::{Error, Result};
use crate::image::{ColorTags, Format, OutputImage, RawImage, Samples};

use super::{check_size, integer_samples, unsupported, IntegerSamples, Limits};

/// Decodes `bytes` as `format` (TIFF, TGA or JPEG), which the image crate calls `image_format`.
pub(super) fn decode_with_image_crate(
    bytes: &[u8],
    path: &Path,
    (format, image_format): (Format, image::ImageFormat),
    limits: &Limits,
) -> Result<RawImage> {
    use image::{DynamicImage, ImageDecoder};
    let decode_err = |source| Error::Decode {
        path: path.to_owned(),
        source,
    };
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), image_format);
    let mut image_limits = image::Limits::default();
    image_limits.max_alloc = Some(limits.max_memory);
    reader.limits(image_limits);
    let mut decoder = reader.into_decoder().map_err(decode_err)?;
    let (w, h) = decoder.dimensions();
    // The decoded buffer, and a conversion of layouts the match below does not keep (to f32
    // RGBA, 16 bytes a pixel) beside it.
    let stored = decoder.color_type().bytes_per_pixel() as u64;
    let converted = {
        use image::ColorType as C;
        match decoder.color_type() {
            C::L8 | C::La8 | C::Rgb8 | C::Rgba8 | C::L16 | C::La16 | C::Rgb16 | C::Rgba16 => 0,
            C::Rgb32F => 0,
            _ => 16,
        }
    };
    limits.check_whole(
        path,
        (w.into(), h.into()),
        stored + converted,
        bytes.len() as u64,
        format.name(),
    )?;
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
    RawImage::new(
        width,
        height,
        channels,
        samples,
        format,
        ColorTags {
            icc,
            ..ColorTags::default()
        },
    )
    .map_err(|e| e.with_path(path))
}

/// The width and height in a TGA header (the first 18 bytes); `None` when there are fewer.
pub(super) fn tga_size(prefix: &[u8]) -> Option<(u32, u32)> {
    let header = prefix.get(..18)?;
    let width = u16::from_le_bytes([header[12], header[13]]);
    let height = u16::from_le_bytes([header[14], header[15]]);
    Some((width.into(), height.into()))
}

/// The width and height in a TIFF's first directory, and the most bytes a pixel its decode
/// takes ([`tiff_bytes_per_pixel`]); `None` when the directory is not within `prefix`.
pub(super) fn tiff_layout(prefix: &[u8]) -> Option<((u32, u32), u64)> {
    let mut decoder = tiff::decoder::Decoder::new(Cursor::new(prefix)).ok()?;
    let size = decoder.dimensions().ok()?;
    // A colour type the prefix does not settle: the largest, 4 samples of 64-bit floats.
    let per_pixel = decoder
        .colortype()
        .ok()
        .and_then(tiff_bytes_per_pixel)
        .unwrap_or(4 * (8 + 4));
    Some((size, per_pixel))
}

/// The bytes a pixel of `color` takes decoded: its samples as stored, plus their f32 copy for
/// float TIFFs ([`decode_float_tiff`] converts) and room for the image crate's conversion of
/// other layouts to 8-bit RGBA. `None` for types neither decoder takes.
fn tiff_bytes_per_pixel(color: tiff::ColorType) -> Option<u64> {
    use tiff::ColorType as C;
    let (samples, bits) = match color {
        C::Gray(b) => (1, b),
        C::GrayA(b) => (2, b),
        C::RGB(b) => (3, b),
        C::RGBA(b) | C::CMYK(b) => (4, b),
        C::Palette(b) | C::YCbCr(b) => (3, b),
        _ => return None,
    };
    let stored = samples * u64::from(bits).div_ceil(8);
    Some(stored + (samples * 4).max(4))
}

pub(super) fn tiff_error(path: &Path, err: tiff::TiffError) -> Error {
    Error::Decode {
        path: path.to_owned(),
        source: image::ImageError::Decoding(image::error::DecodingError::new(
            image::error::ImageFormatHint::Exact(image::ImageFormat::Tiff),
            err,
        )),
    }
}

/// Decodes a TIFF of floating-point samples (16, 32 or 64 bits; grey, grey and alpha, RGB or
/// RGBA) as f32 samples; `None` when the samples are not floats (the image crate reads those).
pub(super) fn decode_float_tiff(
    bytes: &[u8],
    path: &Path,
    limits: &Limits,
) -> Result<Option<RawImage>> {
    use tiff::decoder::{Decoder, DecodingResult};
    use tiff::tags::Tag;
    // A file the tiff crate cannot open is left to the image crate, which words the error.
    let Ok(mut decoder) = Decoder::new(Cursor::new(bytes)) else {
        return Ok(None);
    };
    const IEEE_FLOAT: u16 = 3;
    match decoder.find_tag_unsigned_vec::<u16>(Tag::SampleFormat) {
        Ok(Some(formats)) if !formats.is_empty() && formats.iter().all(|&f| f == IEEE_FLOAT) => {}
        _ => return Ok(None),
    }
    let (width, height) = decoder.dimensions().map_err(|e| tiff_error(path, e))?;
    let color = decoder.colortype().map_err(|e| tiff_error(path, e))?;
    let per_pixel = tiff_bytes_per_pixel(color).unwrap_or(4 * (8 + 4));
    let size = (u64::from(width), u64::from(height));
    limits.check_whole(path, size, per_pixel, bytes.len() as u64, "TIFF")?;
    let channels = match color {
        tiff::ColorType::Gray(_) => 1,
        tiff::ColorType::GrayA(_) => 2,
        tiff::ColorType::RGB(_) => 3,
        tiff::ColorType::RGBA(_) => 4,
        other => {
            return Err(unsupported(
                path,
                format!(
                "float TIFF of colour type {other:?}: expected grey, grey and alpha, RGB or RGBA"
            ),
            ))
        }
    };
    let icc = matches!(decoder.find_tag(Tag::IccProfile), Ok(Some(_)));
    // The decoded buffer: at most 4 samples of 8 bytes a pixel.
    let mut tiff_limits = tiff::decoder::Limits::default();
    tiff_limits.decoding_buffer_size = usize::try_from(limits.max_memory).unwrap_or(usize::MAX);
    let mut decoder = decoder.with_limits(tiff_limits);
    let samples: Vec<f32> = match decoder.read_image().map_err(|e| tiff_error(path, e))? {
        DecodingResult::F32(v) => v,
        DecodingResult::F16(v) => v.iter().map(|s| s.to_f32()).collect(),
        DecodingResult::F64(v) => v.iter().map(|&s| s as f32).collect(),
        _ => {
            return Err(unsupported(
                path,
                "TIFF tagged as float holds other samples",
            ))
        }
    };
    RawImage::new(
        width as usize,
        height as usize,
        channels,
        Samples::F32(samples),
        Format::Tiff,
        ColorTags {
            icc,
            ..ColorTags::default()
        },
    )
    .map(Some)
    .map_err(|e| e.with_path(path))
}

/// A JPEG frame header (SOFn).
#[derive(Debug)]
struct JpegFrame {
    /// The marker code, 0xC0 to 0xCF: the coding process.
    marker: u8,
    width: u16,
    height: u16,
    /// The sampling factors (H, V) of each component.
    sampling: Vec<(u8, u8)>,
}

/// What the marker segments of a JPEG say: its frame and how much entropy-coded data follows
/// its scan headers.
#[derive(Debug, Default)]
struct JpegLayout {
    /// The first frame header.
    frame: Option<JpegFrame>,
    /// Whether a scan header (SOS) was seen.
    scan: bool,
    /// The bytes after scan headers up to the next marker, over all scans (restart markers and
    /// stuffed bytes included).
    scan_bytes: u64,
    /// Whether an end-of-image marker (EOI) follows the first scan.
    end: bool,
}

/// Walks the marker segments of the JPEG in `bytes` (from its SOI) as far as they go.
fn jpeg_layout(bytes: &[u8]) -> JpegLayout {
    let mut layout = JpegLayout::default();
    let n = bytes.len();
    let mut i = 2;
    loop {
        // The next marker: 0xFF, any fill bytes 0xFF, then the code. Bytes between segments are
        // skipped, as libjpeg does.
        while i < n && bytes[i] != 0xFF {
            i += 1;
        }
        while i < n && bytes[i] == 0xFF {
            i += 1;
        }
        let Some(&marker) = bytes.get(i) else {
            return layout;
        };
        i += 1;
        match marker {
            0xD9 => {
                layout.end = layout.scan;
                return layout;
            }
            // Markers without a segment.
            0x01 | 0xD0..=0xD8 => continue,
            _ => {}
        }
        let Some(len) = bytes
            .get(i..i + 2)
            .map(|b| usize::from(u16::from_be_bytes([b[0], b[1]])))
        else {
            return layout;
        };
        let Some(segment) = bytes.get(i + 2..i + len.max(2)) else {
            return layout;
        };
        let is_frame = matches!(marker, 0xC0..=0xCF) && !matches!(marker, 0xC4 | 0xC8 | 0xCC);
        if is_frame && layout.frame.is_none() && segment.len() >= 6 {
            let height = u16::from_be_bytes([segment[1], segment[2]]);
            let width = u16::from_be_bytes([segment[3], segment[4]]);
            let sampling = segment[6..]
                .chunks_exact(3)
                .take(usize::from(segment[5]))
                .map(|c| (c[1] >> 4, c[1] & 0x0F))
                .collect();
            layout.frame = Some(JpegFrame {
                marker,
                width,
                height,
                sampling,
            });
        }
        i += len.max(2);
        if marker == 0xDA {
            layout.scan = true;
            // Entropy-coded data: 0xFF is stuffed as FF 00, and FF D0..D7 are restart markers;
            // any other FF xx is the marker that ends the scan.
            let start = i;
            while i < n {
                if bytes[i] != 0xFF {
                    i += 1;
                    continue;
                }
                let mut j = i + 1;
                while j < n && bytes[j] == 0xFF {
                    j += 1;
                }
                match bytes.get(j) {
                    Some(0x00) | Some(0xD0..=0xD7) => i = j + 1,
                    Some(_) => break,
                    None => i = n,
                }
            }
            layout.scan_bytes += (i - start) as u64;
        }
    }
}

/// The width and height in a JPEG's frame header, when it lies within `prefix`.
pub(super) fn jpeg_size(prefix: &[u8]) -> Option<(u32, u32)> {
    let frame = jpeg_layout(prefix).frame?;
    Some((frame.width.into(), frame.height.into()))
}

/// Refuses the JPEGs the decoder would accept though they are cut short or forged: a file whose
/// size is above the limits ([`Error::TooLarge`], from the frame header), a file without an
/// end-of-image marker after its first scan (in entropy-coded data 0xFF is always stuffed as
/// FF 00, so FF D9 there can only be the marker; a truncated file has none), and a file whose
/// scan data is too short for the 8 x 8 blocks its frame header claims.
///
/// The bound: in a Huffman-coded sequential JPEG (SOF0, SOF1) every block of every component
/// holds at least two Huffman codes, its DC difference and an AC code or end-of-block, each at
/// least one bit: at least 2 bits a block, so the scan data is at least `blocks / 4` bytes. In a
/// progressive one (SOF2) the first DC scan codes every block's DC difference, at least one
/// bit: at least `blocks / 8` bytes. Blocks are counted without the padding to whole MCUs (a
/// lower bound), and stuffed bytes and restart markers count as data (an upper bound on the
/// real data), so no valid file is refused. Arithmetic-coded, lossless and hierarchical frames
/// get no bound (the decoder refuses them).
pub(super) fn check_jpeg_structure(bytes: &[u8], path: &Path, limits: &Limits) -> Result<()> {
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return Ok(());
    }
    let layout = jpeg_layout(bytes);
    if let Some(JpegFrame {
        marker,
        width,
        height,
        sampling,
    }) = &layout.frame
    {
        check_size(path, (*width).into(), (*height).into(), limits)?;
        let h_max = sampling.iter().map(|s| s.0).max().unwrap_or(0);
        let v_max = sampling.iter().map(|s| s.1).max().unwrap_or(0);
        let bits_per_block = match marker {
            0xC0 | 0xC1 => 2,
            0xC2 => 1,
            _ => 0,
        };
        if bits_per_block > 0
            && h_max > 0
            && v_max > 0
            && sampling.iter().all(|s| s.0 > 0 && s.1 > 0)
        {
            let (w, h) = (u64::from(*width), u64::from(*height));
            let blocks: u64 = sampling
                .iter()
                .map(|&(hs, vs)| {
                    let cw = (w * u64::from(hs)).div_ceil(u64::from(h_max));
                    let ch = (h * u64::from(vs)).div_ceil(u64::from(v_max));
                    cw.div_ceil(8) * ch.div_ceil(8)
                })
                .sum();
            let needed = (blocks * bits_per_block).div_ceil(8);
            if layout.scan && layout.scan_bytes < needed {
                return Err(unsupported(
                    path,
                    format!(
                        "JPEG scan data is {} bytes, fewer than the {needed} that the {blocks} 8 x 8 \
                         blocks of its {width} x {height} frame need: the file is truncated or its \
                         size is forged",
                        layout.scan_bytes
                    ),
                ));
            }
        }
    }
    if layout.scan && !layout.end {
        return Err(unsupported(
            path,
            "JPEG has no end-of-image marker after its scan data: the file is truncated or corrupt",
        ));
    }
    Ok(())
}

pub(super) fn encode_tiff<W: Write + std::io::Seek>(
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

/// Writes a `width` x `height` RGB TIFF of `bits`-bit samples (8 or 16) to `path` atomically,
/// its rows produced by `produce(rows, samples)` one strip at a time, top to bottom: samples as
/// [`super::write_png_rgb_bands`] takes them (3 a texel, 16-bit ones big-endian, a two-channel
/// map widened with blue 0). The strips are those the whole-image writer cuts (the `tiff`
/// crate's, about 1 MB each, uncompressed), so the bytes are those [`super::write_image`] writes
/// for the same pixels; memory is one strip whatever the height.
pub fn write_tiff_rgb_bands(
    path: &Path,
    (width, height, bits): (usize, usize, u32),
    mut produce: impl FnMut(std::ops::Range<usize>, &mut [u8]) -> Result<()>,
) -> Result<()> {
    use tiff::encoder::{colortype, TiffEncoder};
    if super::OutputFormat::from_path(path)? != super::OutputFormat::Tiff
        || !matches!(bits, 8 | 16)
        || width == 0
        || height == 0
    {
        return Err(Error::UnsupportedOutput {
            path: path.to_owned(),
        });
    }
    let tiff_err = |e: tiff::TiffError| Error::Encode {
        path: path.to_owned(),
        source: image::ImageError::Encoding(image::error::EncodingError::new(
            image::error::ImageFormatHint::Exact(image::ImageFormat::Tiff),
            e,
        )),
    };
    let (w, h) = (
        u32::try_from(width).map_err(|_| unsupported(path, "too wide for TIFF"))?,
        u32::try_from(height).map_err(|_| unsupported(path, "too tall for TIFF"))?,
    );
    let texel_bytes = 3 * bits as usize / 8;
    super::fs::write_atomically(path, |file| {
        let mut encoder = TiffEncoder::new(file).map_err(tiff_err)?;
        let mut bytes = Vec::new();
        let mut row = 0;
        if bits == 8 {
            let mut image = encoder
                .new_image::<colortype::RGB8>(w, h)
                .map_err(tiff_err)?;
            loop {
                let samples = image.next_strip_sample_count() as usize;
                if samples == 0 {
                    break;
                }
                let rows = samples / (3 * width);
                bytes.resize(samples, 0);
                produce(row..row + rows, &mut bytes)?;
                image.write_strip(&bytes).map_err(tiff_err)?;
                row += rows;
            }
            image.finish().map_err(tiff_err)
        } else {
            let mut image = encoder
                .new_image::<colortype::RGB16>(w, h)
                .map_err(tiff_err)?;
            let mut samples16 = Vec::new();
            loop {
                let samples = image.next_strip_sample_count() as usize;
                if samples == 0 {
                    break;
                }
                let rows = samples / (3 * width);
                bytes.resize(rows * width * texel_bytes, 0);
                produce(row..row + rows, &mut bytes)?;
                samples16.clear();
                samples16.extend(
                    bytes
                        .chunks_exact(2)
                        .map(|b| u16::from_be_bytes([b[0], b[1]])),
                );
                image.write_strip(&samples16).map_err(tiff_err)?;
                row += rows;
            }
            image.finish().map_err(tiff_err)
        }
    })
}
