//! OpenEXR: decoding the first valid layer's Y, R G B (A) or R G channels as f32 (only those
//! channels are read), and encoding 32-bit float scan lines, ZIP compressed, in increasing line
//! order: the blocks compressed here in parallel ([`write_exr_lines`]), the container (header,
//! offset table, chunks) written by the `exr` crate's chunk writer. The bytes are the same for
//! every thread count.

use std::io::{Cursor, Write};
use std::path::Path;

use crate::error::Result;
use crate::image::{ColorTags, Format, OutputImage, RawImage, Samples};

use super::{check_size, unsupported, Limits};

/// The bytes of one sample of each channel of `header`, all channels.
fn channel_bytes(header: &exr::meta::header::Header) -> u64 {
    header
        .channels
        .list
        .iter()
        .map(|c| c.sample_type.bytes_per_sample() as u64)
        .sum()
}

/// Checks the size of every part of an OpenEXR file, and their sum, against the limits: the
/// reader parses all of them, and a small first part must not smuggle a vast second one past
/// the limit.
fn check_parts(meta: &exr::meta::MetaData, path: &Path, limits: &Limits) -> Result<()> {
    if meta.headers.is_empty() {
        return Err(unsupported(path, "OpenEXR file has no layer"));
    }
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
    // Every part counts at 4 bytes a pixel, as if one f32 channel of it were read: the reader
    // parses all of them, so a small first part must not hide a vast second one.
    let what = format!("the {total} pixels of this OpenEXR file's parts (4 bytes each)");
    limits.check_memory(path, u128::from(total) * 4, what)?;
    Ok(())
}

/// The most bytes the pixels of the OpenEXR file whose first bytes are `prefix` can take
/// (`io::read_image`): for each part, its pixels times 64 bytes of chunk headers and offsets
/// plus 4 times the bytes of all its channels (levels and raw blocks). The sizes are checked
/// against the limits first. `None` when the headers do not lie within `prefix`.
pub(super) fn exr_file_bytes(prefix: &[u8], path: &Path, limits: &Limits) -> Result<Option<u64>> {
    let Ok(meta) = exr::meta::MetaData::read_from_buffered(Cursor::new(prefix), false) else {
        return Ok(None);
    };
    check_parts(&meta, path, limits)?;
    Ok(Some(meta.headers.iter().fold(0u64, |sum, header| {
        let pixels = header.layer_size.0 as u64 * header.layer_size.1 as u64;
        let per_pixel = channel_bytes(header).saturating_mul(4).saturating_add(64);
        sum.saturating_add(pixels.saturating_mul(per_pixel))
    })))
}

/// Decodes the first layer without deep data: its Y, R G B (A) or R G channels (names matched
/// without case), or its only channel, as f32.
///
/// Only those channels are read (the exr crate's specific-channel reader), whatever else the
/// layer holds, and the memory is checked from the headers before any pixel is decoded: the
/// chosen channels take 4 bytes a sample (twice: the reader's channel buffers, then the
/// interleaved samples), and the decoder holds one block of all the layer's channels at a time;
/// with the file's bytes, all of it must fit in `max-memory`.
pub(super) fn decode_exr(bytes: &[u8], path: &Path, limits: &Limits) -> Result<RawImage> {
    use exr::prelude::*;
    let exr_err = |source| crate::error::Error::Exr {
        path: path.to_owned(),
        source,
    };
    // Headers first: refuse forged sizes before the decoder allocates anything for pixels.
    let meta =
        exr::meta::MetaData::read_from_buffered(Cursor::new(bytes), false).map_err(exr_err)?;
    check_parts(&meta, path, limits)?;
    let header = meta
        .headers
        .iter()
        .find(|h| !h.deep)
        .ok_or_else(|| unsupported(path, "OpenEXR file holds only deep data; not supported"))?;
    let (width, height) = (header.layer_size.0, header.layer_size.1);
    let picked = pick_channels(header, path)?;
    let block_pixels = match header.blocks {
        // The declared tile, not the tile clamped to the layer: the exr crate bounds a chunk's
        // bytes by the declared tile's size, so a forged tile of 2^28 x 64 pixels on a 5 x 4
        // layer would let one chunk claim gigabytes. Real files' tiles (64 x 64, 256 x 256) pass.
        exr::meta::BlockDescription::Tiles(tiles) => {
            (tiles.tile_size.0 as u64).saturating_mul(tiles.tile_size.1 as u64)
        }
        exr::meta::BlockDescription::ScanLines => {
            header.compression.scan_lines_per_block().min(height) as u64 * width as u64
        }
    };
    let block_bytes = block_pixels.saturating_mul(channel_bytes(header));
    let size = (width as u64, height as u64);
    let per_pixel = picked.len() as u64 * 8;
    let other_bytes = (bytes.len() as u64).saturating_add(block_bytes);
    limits.check_whole(path, size, per_pixel, other_bytes, "OpenEXR layer")?;
    let names: Vec<Text> = picked.iter().map(|c| c.name.clone()).collect();
    let channels = names.len();
    let samples = read_exr_channels(bytes, &names, (width, height), path)?;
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

/// The channels of `header` that make the height map, in interleaved order: R G B (A), or Y, or
/// R G (names matched without case), or its only channel. Shared by [`decode_exr`] and the
/// streamed reader (`io::rows`), so both take the same samples. Subsampled channels are refused.
pub(super) fn pick_channels<'h>(
    header: &'h exr::meta::header::Header,
    path: &Path,
) -> Result<Vec<&'h exr::meta::attribute::ChannelDescription>> {
    use exr::prelude::*;
    let list = &header.channels.list;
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
    // The reader splits a block into lines of full-resolution channels.
    if let Some(c) = list.iter().find(|c| c.sampling != Vec2(1, 1)) {
        return Err(unsupported(
            path,
            format!("OpenEXR channel {} is subsampled; not supported", c.name),
        ));
    }
    Ok(picked)
}

/// Reads the channels `names` (1 to 4, exact names) of the first layer that has them, at its
/// largest level, interleaved as f32 in a `width` x `height` buffer.
fn read_exr_channels(
    bytes: &[u8],
    names: &[exr::meta::attribute::Text],
    (width, height): (usize, usize),
    path: &Path,
) -> Result<Vec<f32>> {
    use exr::prelude::*;
    let exr_err = |source| crate::error::Error::Exr {
        path: path.to_owned(),
        source,
    };
    // Stores one pixel's samples; a position outside the layer (impossible in a valid file) is
    // dropped rather than indexed.
    fn put(v: &mut [f32], width: usize, position: Vec2<usize>, texel: &[f32]) {
        let c = texel.len();
        let at = (position.y() * width + position.x()) * c;
        if position.x() < width {
            if let Some(slot) = v.get_mut(at..at + c) {
                slot.copy_from_slice(texel);
            }
        }
    }
    let area = width * height;
    // One typed reader per channel count: the pixel is a tuple of that many f32.
    macro_rules! read_channels {
        ($(($name:expr, $x:ident)),+) => {
            read()
                .no_deep_data()
                .largest_resolution_level()
                .specific_channels()
                $(.required($name.clone()))+
                .collect_pixels(
                    |_, _| vec![0.0f32; area * names.len()],
                    move |v: &mut Vec<f32>, p, ($($x,)+): ($(read_channels!(@f32 $x),)+)| {
                        put(v, width, p, &[$($x),+])
                    },
                )
                .first_valid_layer()
                .all_attributes()
                .non_parallel()
                .from_buffered(Cursor::new(bytes))
                .map_err(exr_err)
                .map(|image| (image.layer_data.size, image.layer_data.channel_data.pixels))?
        };
        (@f32 $x:ident) => { f32 };
    }
    let (size, samples) = match names {
        [a] => read_channels!((a, x)),
        [a, b] => read_channels!((a, x), (b, y)),
        [a, b, c] => read_channels!((a, x), (b, y), (c, z)),
        [a, b, c, d] => read_channels!((a, x), (b, y), (c, z), (d, w)),
        _ => return Err(unsupported(path, "internal: 1 to 4 OpenEXR channels")),
    };
    if size != Vec2(width, height) {
        return Err(unsupported(
            path,
            "internal: the OpenEXR layer read is not the one chosen",
        ));
    }
    Ok(samples)
}

/// Scan lines per ZIP block: OpenEXR's ZIP compression (`ZIP16` in the `exr` crate) packs 16.
const ZIP_LINES: usize = 16;

/// The deflate level of ZIP blocks (miniz_oxide's 0 to 10). Measured on 4096 x 4096 float
/// normal maps, 2 cores: level 1 writes a detailed map in 2.2 s (113 MB) and a smooth one in
/// 1.9 s (30 MB); level 4 (the `exr` crate's own, and OpenEXR's default) 9.1 s (99 MB) and 3.7 s
/// (23 MB). A bake step wants the four times faster write for 15 to 30 % more bytes.
const ZIP_LEVEL: u8 = 1;

/// ZIP blocks filled, then compressed in parallel, at a time: 8 blocks of 128 lines bound the
/// memory a write holds (128 x width x channels x 8 bytes: samples and their compressed bytes)
/// whatever the image's height, and give two cores several blocks each.
const BLOCKS_PER_GROUP: usize = 8;

/// Lines the banded OpenEXR writer asks its producer for at a time: eight blocks of 16 lines.
pub const EXR_BAND_LINES: usize = ZIP_LINES * BLOCKS_PER_GROUP;

/// One OpenEXR ZIP block of f32 samples, as the OpenEXR file format specifies it ("ZIP
/// compression"): the block's lines, each line's channels in the header's (alphabetical) order,
/// each channel's samples little-endian; the bytes split into two halves (even-indexed bytes,
/// then odd-indexed), each byte replaced by its difference to the one before plus 128 (mod 256),
/// and that deflated into a zlib stream. When that is not smaller than the samples, the block is
/// stored raw, as the format requires readers to accept.
///
/// `samples` holds `lines` lines of `width` texels of `order.len()` interleaved channels;
/// `order[k]` is the interleaved channel stored k-th.
fn zip_block(samples: &[f32], width: usize, order: &[usize]) -> Vec<u8> {
    let channels = order.len();
    let mut raw = Vec::with_capacity(samples.len() * 4);
    for line in samples.chunks_exact((width * channels).max(1)) {
        for &c in order {
            for texel in line.chunks_exact(channels) {
                raw.extend_from_slice(&texel[c].to_le_bytes());
            }
        }
    }
    let half = raw.len().div_ceil(2);
    let mut split = vec![0u8; raw.len()];
    for (i, &b) in raw.iter().enumerate() {
        split[if i % 2 == 0 { i / 2 } else { half + i / 2 }] = b;
    }
    let mut previous = split.first().copied().unwrap_or(0);
    for b in split.iter_mut().skip(1) {
        let here = *b;
        *b = here.wrapping_sub(previous).wrapping_add(128);
        previous = here;
    }
    let zipped = miniz_oxide::deflate::compress_to_vec_zlib(&split, ZIP_LEVEL);
    if zipped.len() < raw.len() {
        zipped
    } else {
        raw
    }
}

/// Writes a `width` x `height` OpenEXR image of `channels` (1 to 4) f32 channels, 16-line ZIP
/// blocks in increasing line order, into `out`: `fill(lines, samples)` writes the interleaved
/// samples of `lines` (whole blocks, top to bottom, each range once), then those blocks are
/// compressed on the rayon pool ([`BLOCKS_PER_GROUP`] at a time) and written in order through the
/// `exr` crate's chunk writer (header, offset table). Each block is compressed alone, so the
/// bytes are the same for every thread count; memory is O(width) whatever the height.
pub(super) fn write_exr_lines<W: Write + std::io::Seek>(
    (width, height, channels): (usize, usize, usize),
    path: &Path,
    out: &mut W,
    mut fill: impl FnMut(std::ops::Range<usize>, &mut [f32]) -> Result<()>,
) -> Result<()> {
    use exr::block::chunk::{Chunk, CompressedBlock, CompressedScanLineBlock};
    use exr::block::writer::ChunksWriter;
    use exr::meta::attribute::{ChannelDescription, SampleType};
    use exr::meta::header::{Header, LayerAttributes};
    use exr::prelude::{Compression, LineOrder};
    use rayon::prelude::*;

    let names: &[&str] = match channels {
        1 => &["Y"],
        2 => &["R", "G"],
        3 => &["R", "G", "B"],
        _ => &["R", "G", "B", "A"],
    };
    // The file stores channels sorted by name (A, B, G, R; Y alone).
    let mut order: Vec<usize> = (0..names.len()).collect();
    order.sort_by_key(|&c| names[c]);
    let descriptions = order
        .iter()
        .map(|&c| ChannelDescription::new(names[c], SampleType::F32, true))
        .collect();
    let header = Header::new("".into(), (width, height), descriptions)
        .with_encoding(
            Compression::ZIP16,
            exr::meta::BlockDescription::ScanLines,
            LineOrder::Increasing,
        )
        .with_attributes(LayerAttributes::default());
    let encode_err = |source| crate::error::Error::ExrEncode {
        path: path.to_owned(),
        source,
    };
    let mut failure: Option<crate::error::Error> = None;
    let line_len = width * channels;
    let group_lines = EXR_BAND_LINES;
    let mut samples = vec![0.0f32; group_lines.min(height.max(1)) * line_len];
    let headers: exr::meta::Headers = std::iter::once(header).collect();
    exr::block::write(out, headers, true, |_meta, writer| {
        for (g, start) in (0..height).step_by(group_lines).enumerate() {
            let lines = start..(start + group_lines).min(height);
            let buf = &mut samples[..lines.len() * line_len];
            if let Err(e) = fill(lines.clone(), buf) {
                failure = Some(e);
                return Err(exr::error::Error::Aborted);
            }
            let blocks: Vec<Vec<u8>> = buf
                .par_chunks(ZIP_LINES * line_len)
                .map(|block| zip_block(block, width, &order))
                .collect();
            for (k, compressed) in blocks.into_iter().enumerate() {
                let index = g * BLOCKS_PER_GROUP + k;
                let chunk = Chunk {
                    layer_index: 0,
                    compressed_block: CompressedBlock::ScanLine(CompressedScanLineBlock {
                        y_coordinate: (index * ZIP_LINES) as i32,
                        compressed_pixels_le: compressed,
                    }),
                };
                writer.write_chunk(index, chunk)?;
            }
        }
        Ok(())
    })
    .map_err(|e| failure.take().unwrap_or_else(|| encode_err(e)))
}

/// Writes `image` as OpenEXR f32 (integer samples as their unit values), through
/// [`write_exr_lines`].
pub(super) fn encode_exr<W: Write + std::io::Seek>(
    image: &OutputImage,
    path: &Path,
    out: &mut W,
) -> Result<()> {
    let line_len = image.width * image.channels;
    write_exr_lines(
        (image.width, image.height, image.channels),
        path,
        out,
        |lines, buf| {
            let first = lines.start * line_len;
            for (i, v) in buf.iter_mut().enumerate() {
                *v = image.samples.unit(first + i);
            }
            Ok(())
        },
    )
}
