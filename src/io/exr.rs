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
///
/// `layer_checked`: the caller checks the layer it reads whole against `max-memory` before
/// anything is read ([`layer_needs`]), or fails first.
fn check_parts(
    meta: &exr::meta::MetaData,
    path: &Path,
    limits: &Limits,
    layer_checked: bool,
) -> Result<()> {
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
    // parses all of them, so a small first part must not hide a vast second one. A single part
    // whose layer the caller checks whole is left to that check: a floor here would name a
    // smaller need than the decoder's own, and a run given it would be refused again.
    if meta.headers.len() > 1 || !layer_checked {
        let what = format!("the {total} pixels of this OpenEXR file's parts (4 bytes each)");
        limits.check_memory(path, u128::from(total) * 4, what)?;
    }
    Ok(())
}

/// What [`decode_exr`] holds, beside the file's bytes, to read `channels` chosen channels of the
/// layer `header` describes: its size, 8 bytes a chosen sample (the reader's channel buffers,
/// then the interleaved samples), and one block of all the layer's channels.
fn layer_needs(header: &exr::meta::header::Header, channels: usize) -> super::Decoded {
    let (width, height) = (header.layer_size.0, header.layer_size.1);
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
    super::Decoded {
        size: (width as u64, height as u64),
        bytes_per_pixel: channels as u64 * 8,
        other_bytes: block_pixels.saturating_mul(channel_bytes(header)),
        name: "OpenEXR layer",
    }
}

/// The most bytes the pixels of the OpenEXR file whose first bytes are `prefix` can take
/// (`io::read_image`): for each part, its pixels times 64 bytes of chunk headers and offsets
/// plus 4 times the bytes of all its channels (levels and raw blocks). The sizes are checked
/// against the limits first. `None` when the headers do not lie within `prefix`.
pub(super) fn exr_file_bytes(
    prefix: &[u8],
    path: &Path,
    limits: &Limits,
) -> Result<Option<(u64, Option<super::Decoded>)>> {
    let Ok(meta) = exr::meta::MetaData::read_from_buffered(Cursor::new(prefix), false) else {
        return Ok(None);
    };
    // The layer `decode_exr` reads, when there is one it can read (else it fails first).
    let decoded = meta.headers.iter().find(|h| !h.deep).and_then(|header| {
        let picked = pick_channels(header, path).ok()?;
        Some(layer_needs(header, picked.len()))
    });
    check_parts(&meta, path, limits, decoded.is_some())?;
    let bytes = meta.headers.iter().fold(0u64, |sum, header| {
        let pixels = header.layer_size.0 as u64 * header.layer_size.1 as u64;
        let per_pixel = channel_bytes(header).saturating_mul(4).saturating_add(64);
        sum.saturating_add(pixels.saturating_mul(per_pixel))
    });
    Ok(Some((bytes, decoded)))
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
    // The layer is checked whole below, before any pixel is decoded.
    check_parts(&meta, path, limits, true)?;
    let header = meta
        .headers
        .iter()
        .find(|h| !h.deep)
        .ok_or_else(|| unsupported(path, "OpenEXR file holds only deep data; not supported"))?;
    let (width, height) = (header.layer_size.0, header.layer_size.1);
    let picked = pick_channels(header, path)?;
    let layer = layer_needs(header, picked.len());
    let other_bytes = (bytes.len() as u64).saturating_add(layer.other_bytes);
    limits.check_whole(
        path,
        layer.size,
        layer.bytes_per_pixel,
        other_bytes,
        layer.name,
    )?;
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

/// The deflate settings of ZIP blocks: zlib-rs at level 1 (its "quick" strategy), a 32 KiB
/// window. Measured single-threaded on the 256 ZIP blocks (201 MB) of 4096 x 4096 float normal
/// maps (a throwaway program over the blocks this writer makes; README, "OpenEXR output"):
/// miniz_oxide level 1 0.33 s / 29.6 MB on a smooth map and 0.73 s / 112.7 MB on a detailed
/// one; zlib-rs level 1 0.17 s / 32.1 MB and 0.67 s / 119.8 MB; zlib-rs level 2 0.27 s / 25.4
/// MB and 1.23 s / 103.1 MB; zlib-rs run-length or Huffman-only 0.87 to 1.0 s and 155 to 160
/// MB on both. A bake step wants the fastest write: level 1, for 6 to 8 % more bytes than
/// miniz_oxide. zlib-rs's choices depend on the data only (its vector code compares bytes and
/// slides the hash table, with the same results as the scalar code), so the bytes are the same
/// on every machine.
fn zip_config() -> zlib_rs::DeflateConfig {
    zlib_rs::DeflateConfig {
        level: 1,
        method: zlib_rs::Method::Deflated,
        window_bits: 15,
        mem_level: 8,
        strategy: zlib_rs::Strategy::Default,
    }
}

/// ZIP blocks filled, then compressed in parallel, at a time: 8 blocks (128 lines) bound the
/// memory a write holds (128 x width x channels x 8 bytes: samples and their compressed bytes,
/// twice: the group being compressed and the next being filled) whatever the image's height,
/// and give two cores several blocks each.
const BLOCKS_PER_GROUP: usize = 8;

/// Lines the banded OpenEXR writer asks its producer for at a time: eight blocks of 16 lines.
pub const EXR_BAND_LINES: usize = ZIP_LINES * BLOCKS_PER_GROUP;

/// The working bytes of one ZIP block, reused from block to block ([`ScratchPool`]) so that a
/// write allocates them once per thread instead of once per block.
#[derive(Default)]
struct ZipScratch {
    /// The block's bytes split into two halves (see [`zip_block`]).
    split: Vec<u8>,
    /// Those bytes as differences, what is deflated.
    deltas: Vec<u8>,
    /// Room for the zlib stream: as many bytes as the samples (a longer stream is not kept).
    zipped: Vec<u8>,
}

/// The [`ZipScratch`]es of the blocks being compressed: a task takes one (or makes one) and
/// gives it back, so there are as many as blocks were ever compressed at once (the threads).
#[derive(Default)]
struct ScratchPool(std::sync::Mutex<Vec<ZipScratch>>);

impl ScratchPool {
    fn with<T>(&self, f: impl FnOnce(&mut ZipScratch) -> T) -> T {
        let lock = || self.0.lock().unwrap_or_else(|e| e.into_inner());
        let mut scratch = lock().pop().unwrap_or_default();
        let out = f(&mut scratch);
        lock().push(scratch);
        out
    }
}

/// The bytes of uncompressed OpenEXR scan lines of f32 samples ("the pixel data" of the file
/// format: each line's channels in the header's order, each channel's samples little-endian):
/// what an uncompressed block holds, and a ZIP block that deflate does not make smaller.
fn raw_lines(samples: &[f32], width: usize, order: &[usize]) -> Vec<u8> {
    // Stored in place, one 4-byte store a sample (growing the vector 4 bytes at a time took
    // about a tenth of an uncompressed 4096 x 4096 run).
    let channels = order.len();
    let mut raw = vec![0u8; samples.len() * 4];
    let line_len = (width * channels).max(1);
    for (line, out) in samples
        .chunks_exact(line_len)
        .zip(raw.chunks_exact_mut(line_len * 4))
    {
        for (k, &c) in order.iter().enumerate() {
            let part = &mut out[k * width * 4..(k + 1) * width * 4];
            for (texel, o) in line.chunks_exact(channels).zip(part.chunks_exact_mut(4)) {
                o.copy_from_slice(&texel[c].to_le_bytes());
            }
        }
    }
    raw
}

/// One OpenEXR ZIP block of f32 samples, as the OpenEXR file format specifies it ("ZIP
/// compression"): the block's lines, each line's channels in the header's (alphabetical) order,
/// each channel's samples little-endian; the bytes split into two halves (even-indexed bytes,
/// then odd-indexed), each byte replaced by its difference to the one before plus 128 (mod 256),
/// and that deflated into a zlib stream. When that is not smaller than the samples, the block is
/// stored raw, as the format requires readers to accept.
///
/// `samples` holds `lines` lines of `width` texels of `order.len()` interleaved channels;
/// `order[k]` is the interleaved channel stored k-th.
///
/// A sample's 4 bytes start at an even offset `4 j` of the raw stream, so its bytes 0 and 2 are
/// the even-indexed bytes `2 j` and `2 j + 1` of the first half, and bytes 1 and 3 the same
/// places of the second: each sample writes one little-endian u16 into each half (a loop that
/// vectorises), and the differences are taken in a second pass into their own buffer.
fn zip_block(
    samples: &[f32],
    width: usize,
    order: &[usize],
    scratch: &mut ZipScratch,
) -> Result<Vec<u8>> {
    let channels = order.len();
    let len = samples.len() * 4;
    let half = len / 2;
    let ZipScratch {
        split,
        deltas,
        zipped,
    } = scratch;
    split.resize(len, 0);
    let (evens, odds) = split.split_at_mut(half);
    let mut at = 0;
    for line in samples.chunks_exact((width * channels).max(1)) {
        for &c in order {
            let even = evens[at..at + 2 * width].chunks_exact_mut(2);
            let odd = odds[at..at + 2 * width].chunks_exact_mut(2);
            for ((texel, e), o) in line.chunks_exact(channels).zip(even).zip(odd) {
                let v = texel[c].to_bits();
                e.copy_from_slice(&((v & 0xff) as u16 | ((v >> 8) & 0xff00) as u16).to_le_bytes());
                o.copy_from_slice(
                    &(((v >> 8) & 0xff) as u16 | ((v >> 16) & 0xff00) as u16).to_le_bytes(),
                );
            }
            at += 2 * width;
        }
    }
    deltas.resize(len, 0);
    if let Some((first, rest)) = deltas.split_first_mut() {
        *first = split[0];
        for (d, pair) in rest.iter_mut().zip(split.windows(2)) {
            *d = pair[1].wrapping_sub(pair[0]).wrapping_add(128);
        }
    }
    // A buffer of the samples' size: a stream that does not fit is not smaller, and zlib-rs
    // says so (BufError) instead of writing past it.
    zipped.resize(len, 0);
    let (stream, code) = zlib_rs::compress_slice(zipped, deltas, zip_config());
    match code {
        zlib_rs::ReturnCode::Ok if stream.len() < len => Ok(stream.to_vec()),
        zlib_rs::ReturnCode::Ok | zlib_rs::ReturnCode::BufError => {
            Ok(raw_lines(samples, width, order))
        }
        _ => Err(crate::error::Error::InvalidOption(format!(
            "internal: zlib-rs failed to compress an OpenEXR block ({code:?})"
        ))),
    }
}

/// Writes a `width` x `height` OpenEXR image of `channels` (1 to 4) f32 channels, 16-line ZIP
/// blocks (or uncompressed single lines, `compression`) in increasing line order, into `out`:
/// `fill(lines, samples)` writes the interleaved samples of `lines` (whole blocks, top to
/// bottom, each range once, in order), and the blocks
/// are compressed on the rayon pool ([`BLOCKS_PER_GROUP`] at a time) and written in order through
/// the `exr` crate's chunk writer (header, offset table). Three steps overlap (rayon's `join`):
/// group g's blocks are compressed while group g + 1 is filled and group g - 1's are written.
/// Each block is compressed alone, so the bytes are the same for every thread count; memory is
/// O(width) whatever the height.
pub(super) fn write_exr_lines<W: Write + std::io::Seek + Send>(
    (width, height, channels): (usize, usize, usize),
    compression: super::ExrCompression,
    path: &Path,
    out: &mut W,
    fill: impl Fn(std::ops::Range<usize>, &mut [f32]) -> Result<()> + Sync,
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
    let (block_lines, stored) = match compression {
        super::ExrCompression::Zip => (ZIP_LINES, Compression::ZIP16),
        super::ExrCompression::None => (1, Compression::Uncompressed),
    };
    let header = Header::new("".into(), (width, height), descriptions)
        .with_encoding(
            stored,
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
    let groups = height.div_ceil(group_lines);
    let lines_of = |g: usize| g * group_lines..((g + 1) * group_lines).min(height);
    let group_len = group_lines.min(height.max(1)) * line_len;
    let (mut samples, mut samples_next) = (vec![0.0f32; group_len], vec![0.0f32; group_len]);
    let blocks_per_group = group_lines / block_lines;
    let scratch = ScratchPool::default();
    let headers: exr::meta::Headers = std::iter::once(header).collect();
    exr::block::write(out, headers, true, |_meta, writer| {
        // Group g - 1's compressed blocks, written while group g is compressed.
        let mut compressed: Vec<Vec<u8>> = Vec::new();
        let mut write =
            |g: usize, blocks: Vec<Vec<u8>>| -> std::result::Result<(), exr::error::Error> {
                for (k, block) in blocks.into_iter().enumerate() {
                    let index = g * blocks_per_group + k;
                    let chunk = Chunk {
                        layer_index: 0,
                        compressed_block: CompressedBlock::ScanLine(CompressedScanLineBlock {
                            y_coordinate: (index * block_lines) as i32,
                            compressed_pixels_le: block,
                        }),
                    };
                    writer.write_chunk(index, chunk)?;
                }
                Ok(())
            };
        let mut fail = |e| {
            failure = Some(e);
            exr::error::Error::Aborted
        };
        if groups > 0 {
            let lines = lines_of(0);
            fill(lines.clone(), &mut samples[..lines.len() * line_len]).map_err(&mut fail)?;
        }
        for g in 0..groups {
            let lines = lines_of(g);
            let buf = &samples[..lines.len() * line_len];
            let previous = std::mem::take(&mut compressed);
            // The writer on one thread (its time is mostly the system's copying into the
            // file), the compression and the next group's kernel on the others.
            let (written, (zipped, filled)) = rayon::join(
                || match g {
                    0 => Ok(()),
                    _ => write(g - 1, previous),
                },
                || {
                    rayon::join(
                        || {
                            let blocks = buf.par_chunks((block_lines * line_len).max(1));
                            match compression {
                                super::ExrCompression::Zip => blocks
                                    .map(|block| {
                                        scratch.with(|s| zip_block(block, width, &order, s))
                                    })
                                    .collect::<Result<Vec<Vec<u8>>>>(),
                                super::ExrCompression::None => {
                                    Ok(blocks.map(|line| raw_lines(line, width, &order)).collect())
                                }
                            }
                        },
                        || match g + 1 < groups {
                            true => {
                                let next = lines_of(g + 1);
                                fill(next.clone(), &mut samples_next[..next.len() * line_len])
                            }
                            false => Ok(()),
                        },
                    )
                },
            );
            written?;
            filled.map_err(&mut fail)?;
            compressed = zipped.map_err(&mut fail)?;
            std::mem::swap(&mut samples, &mut samples_next);
        }
        if groups > 0 {
            write(groups - 1, compressed)?;
        }
        Ok(())
    })
    .map_err(|e| failure.take().unwrap_or_else(|| encode_err(e)))
}

/// Writes `image` as OpenEXR f32 (integer samples as their unit values), through
/// [`write_exr_lines`].
pub(super) fn encode_exr<W: Write + std::io::Seek + Send>(
    image: &OutputImage,
    path: &Path,
    compression: super::ExrCompression,
    out: &mut W,
) -> Result<()> {
    let line_len = image.width * image.channels;
    write_exr_lines(
        (image.width, image.height, image.channels),
        compression,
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
