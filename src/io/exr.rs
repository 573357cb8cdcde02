//! OpenEXR: decoding the first valid layer's Y, R G B (A) or R G channels as f32, and encoding
//! 32-bit float scan lines, ZIP compressed, in increasing line order (reproducible bytes).

use std::io::{Cursor, Write};
use std::path::Path;

use crate::error::Result;
use crate::image::{ColorTags, Format, OutputImage, RawImage, Samples};

use super::{check_size, unsupported, Limits};

pub(super) fn decode_exr(bytes: &[u8], path: &Path, limits: &Limits) -> Result<RawImage> {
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
            format!("OpenEXR parts hold {total} pixels in all, above the limit of {} (raise `max-pixels`)", limits.max_pixels),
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
    RawImage::new(
        width,
        height,
        channels,
        Samples::F32(samples),
        Format::Exr,
        ColorTags::default(),
    )
    .map_err(|e| e.with_path(path))
}

pub(super) fn encode_exr<W: Write + std::io::Seek>(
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
