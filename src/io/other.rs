//! TIFF, TGA and JPEG through the image crate: decoding (8/16-bit and float), and TIFF encoding.

use std::io::{Cursor, Write};
use std::path::Path;

use crate::error::{Error, Result};
use crate::image::{ColorTags, Format, OutputImage, RawImage, Samples};

use super::{check_size, integer_samples, IntegerSamples, Limits};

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
