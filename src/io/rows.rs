//! Height maps read row by row for the streamed `height2normal` path: PNG (row by row), TIFF
//! (strip by strip, or a row of tiles at a time) and OpenEXR files (scan-line blocks, or a row of
//! tiles at a time, in increasing line order), each through the same extraction as the whole-image path
//! ([`super::height_from_image`]) so the f32 heights, and the normal maps made from them, are bit
//! for bit the same. Only a chunk of the file is decoded at a time: memory O(width x chunk),
//! counted up front ([`HeightRows::decode_bytes`]).
//!
//! A file whose layout this module does not read in order (an interlaced PNG, a planar TIFF, a
//! mip-mapped or multi-part OpenEXR, ...) opens as `Err(why)` from [`HeightRows::open_or_why`]: the caller reads it
//! whole instead, and says why.

use std::fs;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::image::{ColorTags, Format, SourceInfo};

use super::height::{Extraction, SampleSlice, SharedFile};
use super::{file_bound, unsupported, HeightChannel, Limits, PngHeightRows};

/// Why a file that is not PNG, TIFF nor OpenEXR, or not a regular file, is read whole.
const NOT_STREAMED_FORMAT: &str =
    "only PNG, TIFF and OpenEXR inputs in regular files stream (others are read whole)";

/// A height map read top to bottom, a row at a time, from whichever format streams.
pub enum HeightRows {
    /// A non-interlaced PNG, row by row.
    Png(Box<PngHeightRows>),
    /// A TIFF, strip by strip or a row of tiles at a time.
    Tiff(Box<TiffHeightRows>),
    /// An OpenEXR file, a scan-line block or a row of tiles at a time.
    Exr(Box<ExrHeightRows>),
}

impl HeightRows {
    /// Opens `path` for streaming; `None` when it cannot stream ([`HeightRows::open_or_why`]).
    pub fn open(path: &Path, channel: HeightChannel, limits: &Limits) -> Result<Option<Self>> {
        Ok(Self::open_or_why(path, channel, limits)?.ok())
    }

    /// Opens `path` for streaming, the format from its signature; `Ok(Err(why))` when the file
    /// is not a regular file (pipes and devices go to [`super::read_image`], which reads them
    /// through its bound), not PNG, TIFF or OpenEXR, or stored in a layout read whole. Sizes are
    /// checked against `limits` as [`super::read_image`] checks them (pixels, file length), but
    /// the memory is the caller's to check, with [`HeightRows::decode_bytes`].
    pub fn open_or_why(
        path: &Path,
        channel: HeightChannel,
        limits: &Limits,
    ) -> Result<std::result::Result<Self, &'static str>> {
        let io_err = |source| Error::Io {
            path: path.to_owned(),
            source,
        };
        let Some((file, length)) = super::height::open_regular(path)? else {
            return Ok(Err(NOT_STREAMED_FORMAT));
        };
        let mut head = [0u8; 8];
        let n = SharedFile {
            file: Arc::clone(&file),
            pos: 0,
        }
        .read(&mut head)
        .map_err(io_err)?;
        let head = &head[..n];
        if head.starts_with(b"\x89PNG\r\n\x1a\n") {
            return Ok(
                PngHeightRows::from_shared(file, length, path, channel, limits)?
                    .map(|p| HeightRows::Png(Box::new(p)))
                    .ok_or("interlaced PNG inputs are read whole (their passes span the map)"),
            );
        }
        if head.starts_with(b"II*\0")
            || head.starts_with(b"MM\0*")
            || head.starts_with(b"II+\0")
            || head.starts_with(b"MM\0+")
        {
            return Ok(TiffHeightRows::open(file, length, path, channel, limits)?
                .map(|t| HeightRows::Tiff(Box::new(t))));
        }
        if head.starts_with(&[0x76, 0x2f, 0x31, 0x01]) {
            return Ok(ExrHeightRows::open(file, length, path, channel, limits)?
                .map(|e| HeightRows::Exr(Box::new(e))));
        }
        Ok(Err(NOT_STREAMED_FORMAT))
    }

    /// Texels per row.
    pub fn width(&self) -> usize {
        match self {
            HeightRows::Png(r) => r.width(),
            HeightRows::Tiff(r) => r.rows.width,
            HeightRows::Exr(r) => r.rows.width,
        }
    }

    /// Rows in the map.
    pub fn height(&self) -> usize {
        match self {
            HeightRows::Png(r) => r.height(),
            HeightRows::Tiff(r) => r.rows.height,
            HeightRows::Exr(r) => r.rows.height,
        }
    }

    /// What the file is (format, bits, channels, colour tags), as the whole-image path reports.
    pub fn info(&self) -> &SourceInfo {
        match self {
            HeightRows::Png(r) => r.info(),
            HeightRows::Tiff(r) => &r.info,
            HeightRows::Exr(r) => &r.info,
        }
    }

    /// The most bytes the reader holds while streaming, decoders and buffers, including a second
    /// reader for [`HeightRows::rows_ahead`]: a PNG decoder's row buffers (16 bytes a texel,
    /// twice, and for a PNG decoded in two stages their rows and the queue between them,
    /// `PngHeightRows::split_bytes`), a TIFF's decoded chunk and its band of f32 heights (a strip, or a row of tiles),
    /// an OpenEXR block and its band, never the map. What the caller counts against
    /// `max-memory` before the first row is read.
    pub fn decode_bytes(&self) -> u64 {
        match self {
            HeightRows::Png(r) => (r.width() as u64)
                .saturating_mul(32)
                .saturating_add(r.split_bytes()),
            HeightRows::Tiff(r) => r.rows.held_bytes(r.chunk_bytes),
            HeightRows::Exr(r) => r
                .rows
                .held_bytes(r.block_bytes + r.offsets.len() as u64 * 8),
        }
    }

    /// Appends the `width` heights of the next row to `out`.
    pub fn read_row(&mut self, out: &mut Vec<f32>) -> Result<()> {
        match self {
            HeightRows::Png(r) => r.read_row(out),
            HeightRows::Tiff(r) => {
                let TiffHeightRows { rows, decoder, .. } = &mut **r;
                rows.read_row(out, |band, buf| decoder.load(band, buf))
            }
            HeightRows::Exr(r) => {
                let ExrHeightRows { rows, decoder, .. } = &mut **r;
                rows.read_row(out, |band, buf| decoder.load(band, buf))
            }
        }
    }

    /// The heights of rows `rows`, leaving the stream where it is: what `wrap` needs at the top
    /// of the map from its bottom. A PNG decodes the file again up to `rows.end`
    /// ([`PngHeightRows::rows_ahead`]); a TIFF or an OpenEXR file reads just the chunks that
    /// hold those rows, through a second decoder over the same open file.
    pub fn rows_ahead(&self, rows: Range<usize>) -> Result<Vec<f32>> {
        match self {
            HeightRows::Png(r) => r.rows_ahead(rows),
            HeightRows::Tiff(r) => {
                let mut again = r.reopen()?;
                again
                    .rows
                    .read_range(rows, |band, buf| again.decoder.load(band, buf))
            }
            HeightRows::Exr(r) => {
                let mut again = r.reopen()?;
                again
                    .rows
                    .read_range(rows, |band, buf| again.decoder.load(band, buf))
            }
        }
    }

    /// Ends the stream: a PNG is read to its end and its checksums verified (as the whole-image
    /// decoder does); a TIFF's or an OpenEXR file's chunks were each checked as they were read.
    pub fn finish(self) -> Result<()> {
        match self {
            HeightRows::Png(r) => r.finish(),
            HeightRows::Tiff(_) | HeightRows::Exr(_) => Ok(()),
        }
    }
}

/// The rows of a map decoded a band at a time: a band is a strip, a row of tiles or a block,
/// `band_rows` rows each (the last may be shorter), loaded by the format's decoder as the rows
/// are asked for.
struct Bands {
    path: PathBuf,
    width: usize,
    height: usize,
    band_rows: usize,
    /// The f32 heights of rows `start..start + len`.
    band: Vec<f32>,
    start: usize,
    len: usize,
    /// Rows read so far.
    next: usize,
}

impl Bands {
    fn new(path: &Path, width: usize, height: usize, band_rows: usize) -> Bands {
        Bands {
            path: path.to_owned(),
            width,
            height,
            // A tile taller than the map holds only the map's rows.
            band_rows: band_rows.clamp(1, height.max(1)),
            band: Vec::new(),
            start: 0,
            len: 0,
            next: 0,
        }
    }

    /// Bytes of one decoder's band of f32 heights and `chunk_bytes` of its own, for two
    /// decoders (the stream and [`HeightRows::rows_ahead`]), with their 64 KiB read buffers.
    fn held_bytes(&self, chunk_bytes: u64) -> u64 {
        let band = (self.band_rows as u64)
            .saturating_mul(self.width as u64)
            .saturating_mul(4);
        band.saturating_add(chunk_bytes)
            .saturating_add(1 << 16)
            .saturating_mul(2)
    }

    /// Makes row `y` resident, loading its band with `load(band index, heights)` if needed.
    fn ensure(
        &mut self,
        y: usize,
        load: &mut impl FnMut(usize, &mut Vec<f32>) -> Result<()>,
    ) -> Result<()> {
        if y >= self.height {
            return Err(unsupported(&self.path, "read past the last row"));
        }
        if (self.start..self.start + self.len).contains(&y) {
            return Ok(());
        }
        let k = y / self.band_rows;
        let rows = k * self.band_rows..((k + 1) * self.band_rows).min(self.height);
        self.band.clear();
        load(k, &mut self.band)?;
        if self.band.len() != rows.len() * self.width {
            return Err(unsupported(
                &self.path,
                format!(
                    "internal: {} heights decoded for rows {rows:?} of a {}-texel map",
                    self.band.len(),
                    self.width
                ),
            ));
        }
        check_finite_rows(&self.band, self.width, rows.start, &self.path)?;
        self.start = rows.start;
        self.len = rows.len();
        Ok(())
    }

    fn read_row(
        &mut self,
        out: &mut Vec<f32>,
        mut load: impl FnMut(usize, &mut Vec<f32>) -> Result<()>,
    ) -> Result<()> {
        self.ensure(self.next, &mut load)?;
        let at = (self.next - self.start) * self.width;
        out.extend_from_slice(&self.band[at..at + self.width]);
        self.next += 1;
        Ok(())
    }

    fn read_range(
        &mut self,
        rows: Range<usize>,
        mut load: impl FnMut(usize, &mut Vec<f32>) -> Result<()>,
    ) -> Result<Vec<f32>> {
        let mut out = Vec::with_capacity(rows.len() * self.width);
        for y in rows {
            self.ensure(y, &mut load)?;
            let at = (y - self.start) * self.width;
            out.extend_from_slice(&self.band[at..at + self.width]);
        }
        Ok(out)
    }
}

/// The check of [`crate::image::check_finite_heights`] on rows `first..` (`heights`), as the
/// whole-image path makes it on the map; the message counts this band's bad values only (the
/// rest of the file is not read).
fn check_finite_rows(heights: &[f32], width: usize, first: usize, path: &Path) -> Result<()> {
    let usable = |h: &f32| h.abs() < crate::image::MAX_HEIGHT;
    let Some(at) = heights.iter().position(|h| !usable(h)) else {
        return Ok(());
    };
    let bad = heights.iter().filter(|h| !usable(h)).count();
    Err(Error::InvalidOption(format!(
        "{bad} height value(s) are not finite or not below 1e30 in magnitude, the first at (x {}, y {})",
        at % width,
        first + at / width
    ))
    .with_path(path))
}

/// A TIFF (first image) read strip by strip or a row of tiles at a time through the `tiff`
/// crate's chunk reading (`read_chunk`, which expands a chunk exactly as its whole-image read
/// does: decompression, predictor, byte order, WhiteIsZero).
///
/// Streams: chunky (interleaved) grey, grey and alpha, RGB and RGBA of 8 or 16-bit unsigned
/// integers (what the image crate decodes for the whole-image path) and of 16, 32 or 64-bit
/// floats (the float TIFF reader of `io::other`), orientation top-left. Anything else is read whole.
pub struct TiffHeightRows {
    decoder: TiffChunks,
    rows: Bands,
    chunk_bytes: u64,
    info: SourceInfo,
    file: Arc<fs::File>,
    length: u64,
    channel: HeightChannel,
    limits: Limits,
}

/// The decoder side of [`TiffHeightRows`].
struct TiffChunks {
    decoder: tiff::decoder::Decoder<BufReader<SharedFile>>,
    path: PathBuf,
    extraction: Extraction,
    width: usize,
    /// The chunk's width (the image's for strips) and the chunks across a band (1 for strips).
    chunk_width: usize,
    across: usize,
    channels: usize,
    /// The heights of one row of one chunk.
    scratch: Vec<f32>,
    /// F16 and F64 chunks converted to f32, as the whole-image reader converts them.
    widened: Vec<f32>,
}

impl TiffHeightRows {
    fn open(
        file: Arc<fs::File>,
        length: u64,
        path: &Path,
        channel: HeightChannel,
        limits: &Limits,
    ) -> Result<std::result::Result<Self, &'static str>> {
        use tiff::decoder::{ChunkType, Decoder};
        use tiff::tags::{PlanarConfiguration, SampleFormat, Tag};
        use tiff::ColorType as C;
        let io_err = |source| Error::Io {
            path: path.to_owned(),
            source,
        };
        let mut buffered = BufReader::with_capacity(
            1 << 16,
            SharedFile {
                file: Arc::clone(&file),
                pos: 0,
            },
        );
        // The bound `read_image` puts on the file's length (and the pixel limit), so both
        // paths refuse the same files.
        let head = buffered.fill_buf().map_err(io_err)?;
        file_bound(head, Some(Format::Tiff), path, limits)?.check(length, path)?;
        // A file the tiff crate cannot open is left to the whole-image path, which words the
        // error.
        const WHOLE: &str = "this TIFF's header is read whole (the whole-image reader reports it)";
        let Ok(mut decoder) = Decoder::new(buffered) else {
            return Ok(Err(WHOLE));
        };
        let (Ok((w, h)), Ok(color)) = (decoder.dimensions(), decoder.colortype()) else {
            return Ok(Err(WHOLE));
        };
        let (width, height) = (w as usize, h as usize);
        const LAYOUT: &str =
            "TIFF inputs other than chunky grey, grey-alpha, RGB or RGBA of 8/16-bit \
                              integers or floats are read whole";
        let formats = match decoder.find_tag_unsigned_vec::<u16>(Tag::SampleFormat) {
            Ok(f) => f.unwrap_or_default(),
            Err(_) => return Ok(Err(WHOLE)),
        };
        let float =
            !formats.is_empty() && formats.iter().all(|&f| f == SampleFormat::IEEEFP.to_u16());
        let unsigned = formats.iter().all(|&f| f == SampleFormat::Uint.to_u16());
        let (channels, bits) = match color {
            C::Gray(b) => (1, b),
            C::GrayA(b) => (2, b),
            C::RGB(b) => (3, b),
            C::RGBA(b) => (4, b),
            _ => return Ok(Err(LAYOUT)),
        };
        let stored_bits = match (float, unsigned, bits) {
            (true, _, 16 | 32 | 64) => 32,
            (false, true, 8) => 8,
            (false, true, 16) => 16,
            _ => return Ok(Err(LAYOUT)),
        };
        match decoder.find_tag_unsigned::<u16>(Tag::PlanarConfiguration) {
            Ok(None) => {}
            Ok(Some(p)) if p == PlanarConfiguration::Chunky.to_u16() => {}
            Ok(Some(_)) => {
                return Ok(Err(
                    "planar TIFF inputs are read whole (each channel's chunks lie apart)",
                ))
            }
            Err(_) => return Ok(Err(WHOLE)),
        }
        match decoder.find_tag_unsigned::<u16>(Tag::Orientation) {
            Ok(None | Some(1)) => {}
            _ => return Ok(Err(
                "TIFF inputs whose orientation is not top-left (rows stored bottom-up or turned) are read whole",
            )),
        }
        let tiled = decoder.get_chunk_type() == ChunkType::Tile;
        let (chunk_width, chunk_height) = {
            let (cw, ch) = decoder.chunk_dimensions();
            // RowsPerStrip may exceed the height (2^32 - 1, the default, means one strip):
            // a strip holds at most the image's rows.
            let ch = if tiled {
                ch as usize
            } else {
                (ch as usize).min(height)
            };
            (cw as usize, ch)
        };
        if chunk_width == 0 || chunk_height == 0 || (!tiled && chunk_width != width) {
            return Ok(Err(WHOLE));
        }
        let across = if tiled {
            width.div_ceil(chunk_width)
        } else {
            1
        };
        let down = height.div_ceil(chunk_height);
        // (The tiff crate's strip count overflows on RowsPerStrip 2^32 - 1: count the offsets.)
        let count = if tiled {
            decoder.tile_count().ok().map(|c| c as usize)
        } else {
            decoder
                .find_tag_unsigned_vec::<u64>(Tag::StripOffsets)
                .ok()
                .flatten()
                .map(|v| v.len())
        };
        if count != Some(across * down) {
            return Ok(Err(WHOLE));
        }
        let extraction = Extraction::new(channel, channels).map_err(|e| e.with_path(path))?;
        let icc = matches!(decoder.find_tag(Tag::IccProfile), Ok(Some(_)));
        // One decoded chunk: its samples as stored, their f32 copy for F16 and F64, and the
        // chunk's compressed bytes, at most its raw size (a compressor that would grow it is
        // not used by writers; the tiff crate bounds what it reads by its limits).
        let texels = (chunk_width as u64).saturating_mul(chunk_height as u64);
        let stored = texels.saturating_mul(channels as u64 * u64::from(bits).div_ceil(8));
        let chunk_bytes = stored
            .saturating_mul(2)
            .saturating_add(texels.saturating_mul(channels as u64 * 4))
            .saturating_add((chunk_width * channels * 4) as u64);
        let mut tiff_limits = tiff::decoder::Limits::default();
        tiff_limits.decoding_buffer_size = usize::try_from(limits.max_memory).unwrap_or(usize::MAX);
        let decoder = decoder.with_limits(tiff_limits);
        Ok(Ok(TiffHeightRows {
            decoder: TiffChunks {
                decoder,
                path: path.to_owned(),
                extraction,
                width,
                chunk_width,
                across,
                channels,
                scratch: Vec::new(),
                widened: Vec::new(),
            },
            rows: Bands::new(path, width, height, chunk_height),
            chunk_bytes,
            info: SourceInfo {
                format: Format::Tiff,
                bits: stored_bits,
                channels,
                tags: ColorTags {
                    icc,
                    ..ColorTags::default()
                },
            },
            file,
            length,
            channel,
            limits: *limits,
        }))
    }

    /// A second reader over the same open file, at its start.
    fn reopen(&self) -> Result<TiffHeightRows> {
        let path = &self.rows.path;
        Self::open(
            Arc::clone(&self.file),
            self.length,
            path,
            self.channel,
            &self.limits,
        )?
        .ok()
        .filter(|t| t.rows.width == self.rows.width && t.rows.height == self.rows.height)
        .ok_or_else(|| unsupported(path, "TIFF changed while it was read"))
    }
}

impl TiffChunks {
    /// Decodes band `k` (strip `k`, or row `k` of tiles) into `out`, raster order.
    fn load(&mut self, k: usize, out: &mut Vec<f32>) -> Result<()> {
        use tiff::decoder::DecodingResult as D;
        let path = &self.path;
        let tiff_err = |e| super::other::tiff_error(path, e);
        for j in 0..self.across {
            let index = (k * self.across + j) as u32;
            let chunk = self.decoder.read_chunk(index).map_err(tiff_err)?;
            let (dw, dh) = self.decoder.chunk_data_dimensions(index);
            let (dw, dh) = (dw as usize, dh as usize);
            let samples = match &chunk {
                D::U8(v) => SampleSlice::U8(v),
                D::U16(v) => SampleSlice::U16(v),
                D::F32(v) => SampleSlice::F32(v),
                D::F16(v) => {
                    self.widened.clear();
                    self.widened.extend(v.iter().map(|s| s.to_f32()));
                    SampleSlice::F32(&self.widened)
                }
                D::F64(v) => {
                    self.widened.clear();
                    self.widened.extend(v.iter().map(|&s| s as f32));
                    SampleSlice::F32(&self.widened)
                }
                _ => return Err(unsupported(path, "TIFF chunk of unexpected samples")),
            };
            let line = dw * self.channels;
            let enough = match samples {
                SampleSlice::U8(v) => v.len() >= line * dh,
                SampleSlice::U16(v) => v.len() >= line * dh,
                SampleSlice::F32(v) => v.len() >= line * dh,
            };
            if !enough || j * self.chunk_width + dw > self.width {
                return Err(unsupported(path, "TIFF chunk smaller than its layout"));
            }
            if self.across == 1 {
                // A strip: its rows are the band's, in order.
                self.decoder_extend(samples, 0..line * dh, out);
                continue;
            }
            if j == 0 {
                out.resize(dh * self.width, 0.0);
            }
            for r in 0..dh {
                self.scratch.clear();
                let mut scratch = std::mem::take(&mut self.scratch);
                self.decoder_extend(samples, r * line..(r + 1) * line, &mut scratch);
                let at = r * self.width + j * self.chunk_width;
                if let Some(slot) = out.get_mut(at..at + dw) {
                    slot.copy_from_slice(&scratch);
                }
                self.scratch = scratch;
            }
        }
        Ok(())
    }

    /// The heights of `samples[range]` (whole texels) appended to `out`.
    fn decoder_extend(&self, samples: SampleSlice<'_>, range: Range<usize>, out: &mut Vec<f32>) {
        let part = match samples {
            SampleSlice::U8(v) => SampleSlice::U8(&v[range]),
            SampleSlice::U16(v) => SampleSlice::U16(&v[range]),
            SampleSlice::F32(v) => SampleSlice::F32(&v[range]),
        };
        self.extraction.extend_samples(part, out);
    }
}

/// An OpenEXR file (one part, flat data) read a scan-line block, or a row of tiles of its single
/// level, at a time in increasing line order, each block found through the file's offset table (so any stored line order reads top to
/// bottom) and decompressed by the `exr` crate. The channels are those the whole-image reader
/// picks (`io::exr::pick_channels`), converted to f32 as it converts them (f16 exactly,
/// u32 rounded to nearest).
pub struct ExrHeightRows {
    decoder: ExrBlocks,
    rows: Bands,
    block_bytes: u64,
    offsets: Arc<[u64]>,
    info: SourceInfo,
}

/// The decoder side of [`ExrHeightRows`].
struct ExrBlocks {
    reader: BufReader<SharedFile>,
    /// Where `reader` stands in the file.
    pos: u64,
    path: PathBuf,
    meta: Arc<exr::meta::MetaData>,
    offsets: Arc<[u64]>,
    extraction: Extraction,
    width: usize,
    /// Lines of a scan-line block or of a tile.
    lines_per_block: usize,
    /// The tiles' width (the map's for scan lines) and the blocks across a band (1 for scan
    /// lines).
    block_width: usize,
    across: usize,
    /// The bytes of one sample of each of the file's channels, in the file's order; the picked
    /// channels' indices in that list and sample types, in interleaved order.
    sample_bytes: Vec<usize>,
    picked: Vec<(usize, exr::meta::attribute::SampleType)>,
    /// One line's picked samples, interleaved as f32, and their heights.
    texels: Vec<f32>,
    scratch: Vec<f32>,
}

impl ExrHeightRows {
    fn open(
        file: Arc<fs::File>,
        length: u64,
        path: &Path,
        channel: HeightChannel,
        limits: &Limits,
    ) -> Result<std::result::Result<Self, &'static str>> {
        use exr::meta::attribute::SampleType;
        use exr::meta::{BlockDescription, MetaData};
        let io_err = |source| Error::Io {
            path: path.to_owned(),
            source,
        };
        const WHOLE: &str =
            "this OpenEXR file's header is read whole (the whole-image reader reports it)";
        let mut reader = BufReader::with_capacity(
            1 << 16,
            SharedFile {
                file: Arc::clone(&file),
                pos: 0,
            },
        );
        // A single-part file's header ends with its attribute list's null byte, consumed: the
        // reader then stands at the offset table.
        let Ok(meta) = MetaData::read_from_buffered(&mut reader, false) else {
            return Ok(Err(WHOLE));
        };
        if MetaData::validate(&meta.headers, false).is_err() {
            return Ok(Err(WHOLE));
        }
        let [header] = meta.headers.as_slice() else {
            return Ok(Err("multi-part OpenEXR inputs are read whole"));
        };
        if header.deep {
            return Ok(Err(WHOLE));
        }
        let (width, height) = (header.layer_size.0, header.layer_size.1);
        // Scan-line blocks, or tiles of a single level (mip and rip levels store smaller
        // copies the whole-image reader skips; their offsets interleave with the full level's).
        let (block_width, lines_per_block) =
            match header.blocks {
                BlockDescription::ScanLines => (width, header.compression.scan_lines_per_block()),
                BlockDescription::Tiles(t)
                    if t.level_mode == exr::meta::attribute::LevelMode::Singular =>
                {
                    (t.tile_size.0, t.tile_size.1)
                }
                BlockDescription::Tiles(_) => return Ok(Err(
                    "mip- or rip-mapped OpenEXR inputs are read whole (only their largest level \
                     is used)",
                )),
            };
        if block_width == 0 || lines_per_block == 0 {
            return Ok(Err(WHOLE));
        }
        limits.check_pixels(path, width as u64, height as u64)?;
        // The bound `read_image` puts on the file's length (its OpenEXR part: 64 bytes a
        // pixel plus 4 times its channels' bytes, and the metadata).
        let pixels = (width as u64).saturating_mul(height as u64);
        let channel_bytes: u64 = header
            .channels
            .list
            .iter()
            .map(|c| c.sample_type.bytes_per_sample() as u64)
            .sum();
        let bound = super::FileBound {
            bytes: pixels
                .saturating_mul(channel_bytes.saturating_mul(4).saturating_add(64))
                .saturating_add(super::FILE_METADATA_BYTES),
            basis: "the OpenEXR parts its headers describe".into(),
            decoded: None,
        };
        bound.check(length, path)?;
        let Ok(picked) = super::exr::pick_channels(header, path) else {
            // The whole-image path words the error.
            return Ok(Err(WHOLE));
        };
        let list = &header.channels.list;
        let sample_bytes: Vec<usize> = list
            .iter()
            .map(|c| c.sample_type.bytes_per_sample())
            .collect();
        let line_bytes = width * sample_bytes.iter().sum::<usize>();
        let picked: Vec<(usize, SampleType)> = picked
            .iter()
            .map(|p| {
                let k = list
                    .iter()
                    .position(|c| std::ptr::eq(c, *p))
                    .unwrap_or_default();
                (k, p.sample_type)
            })
            .collect();
        let channels = picked.len();
        let extraction = Extraction::new(channel, channels).map_err(|e| e.with_path(path))?;
        // The offset table: one u64 a block, in increasing line order (tiles: rows of tiles,
        // left to right) whatever the order the blocks are stored in.
        let across = width.div_ceil(block_width);
        let count = height.div_ceil(lines_per_block) * across;
        if header.chunk_count != count {
            return Ok(Err(WHOLE));
        }
        let mut offsets = Vec::with_capacity(count);
        for _ in 0..count {
            let mut b = [0u8; 8];
            reader.read_exact(&mut b).map_err(io_err)?;
            let o = u64::from_le_bytes(b);
            if o >= length {
                return Err(unsupported(
                    path,
                    format!("OpenEXR offset table points past the end of the file ({o} of {length} bytes): the file is truncated or corrupt"),
                ));
            }
            offsets.push(o);
        }
        let offsets: Arc<[u64]> = offsets.into();
        // A compressed block, its decompressed bytes and the lines' f32 texels.
        let block_bytes = (header.max_block_byte_size() as u64)
            .saturating_mul(2)
            .saturating_add((line_bytes * lines_per_block / across) as u64)
            .saturating_add((width * channels * 8) as u64);
        let meta = Arc::new(meta);
        Ok(Ok(ExrHeightRows {
            decoder: ExrBlocks {
                reader,
                // Unknown: the first block is sought.
                pos: u64::MAX,
                path: path.to_owned(),
                meta,
                offsets: Arc::clone(&offsets),
                extraction,
                width,
                lines_per_block,
                block_width,
                across,
                sample_bytes,
                picked,
                texels: Vec::new(),
                scratch: Vec::new(),
            },
            rows: Bands::new(path, width, height, lines_per_block),
            block_bytes,
            offsets,
            info: SourceInfo {
                format: Format::Exr,
                bits: 32,
                channels,
                tags: ColorTags::default(),
            },
        }))
    }

    /// A second reader over the same open file, sharing the header and offset table.
    fn reopen(&self) -> Result<ExrHeightRows> {
        let d = &self.decoder;
        Ok(ExrHeightRows {
            decoder: ExrBlocks {
                reader: BufReader::with_capacity(
                    1 << 16,
                    SharedFile {
                        file: Arc::clone(&d.reader.get_ref().file),
                        pos: 0,
                    },
                ),
                pos: u64::MAX,
                path: d.path.clone(),
                meta: Arc::clone(&d.meta),
                offsets: Arc::clone(&d.offsets),
                extraction: d.extraction,
                width: d.width,
                lines_per_block: d.lines_per_block,
                block_width: d.block_width,
                across: d.across,
                sample_bytes: d.sample_bytes.clone(),
                picked: d.picked.clone(),
                texels: Vec::new(),
                scratch: Vec::new(),
            },
            rows: Bands::new(
                &self.rows.path,
                self.rows.width,
                self.rows.height,
                self.rows.band_rows,
            ),
            block_bytes: self.block_bytes,
            offsets: Arc::clone(&self.offsets),
            info: self.info.clone(),
        })
    }
}

impl ExrBlocks {
    /// Decodes band `k` (scan-line block `k`, or row `k` of tiles) into `out`, raster order.
    fn load(&mut self, k: usize, out: &mut Vec<f32>) -> Result<()> {
        for j in 0..self.across {
            self.load_block(k, j, out)?;
        }
        Ok(())
    }

    /// Decodes block `j` of band `k` into its columns of `out`.
    fn load_block(&mut self, k: usize, j: usize, out: &mut Vec<f32>) -> Result<()> {
        use exr::block::chunk::Chunk;
        use exr::block::UncompressedBlock;
        use exr::meta::attribute::SampleType;
        let path = &self.path;
        let exr_err = |source| Error::Exr {
            path: path.to_owned(),
            source,
        };
        let io_err = |source| Error::Io {
            path: path.to_owned(),
            source,
        };
        let offset = self.offsets[k * self.across + j];
        if offset != self.pos {
            self.reader.seek(SeekFrom::Start(offset)).map_err(io_err)?;
        }
        let chunk = Chunk::read(&mut self.reader, &self.meta).map_err(exr_err)?;
        self.pos = self.reader.stream_position().map_err(io_err)?;
        let block =
            UncompressedBlock::decompress_chunk(chunk, &self.meta, false).map_err(exr_err)?;
        let (x0, y0) = (j * self.block_width, k * self.lines_per_block);
        let dw = self.block_width.min(self.width.saturating_sub(x0));
        let lines = block.index.pixel_size.1;
        let line_bytes = dw * self.sample_bytes.iter().sum::<usize>();
        if block.index.pixel_position != exr::math::Vec2(x0, y0)
            || block.index.pixel_size.0 != dw
            || lines == 0
            || block.data.len() != lines * line_bytes
        {
            return Err(unsupported(
                path,
                format!(
                    "OpenEXR block {} is not the block at ({x0}, {y0}) its offset table names: \
                     the file is corrupt",
                    k * self.across + j
                ),
            ));
        }
        // Each line holds every channel's `dw` samples in turn, in the file's channel order.
        let mut at = Vec::with_capacity(self.sample_bytes.len());
        let mut o = 0;
        for &b in &self.sample_bytes {
            at.push(o);
            o += b * dw;
        }
        if self.across > 1 && j == 0 {
            out.resize(lines * self.width, 0.0);
        }
        let c = self.picked.len();
        for (r, line) in block.data.chunks_exact(line_bytes.max(1)).enumerate() {
            self.texels.clear();
            self.texels.resize(dw * c, 0.0);
            for (i, &(channel, kind)) in self.picked.iter().enumerate() {
                let samples = &line[at[channel]..];
                for x in 0..dw {
                    self.texels[x * c + i] = match kind {
                        SampleType::F16 => {
                            let b = [samples[2 * x], samples[2 * x + 1]];
                            exr::prelude::f16::from_bits(u16::from_ne_bytes(b)).to_f32()
                        }
                        SampleType::F32 => {
                            let b = &samples[4 * x..4 * x + 4];
                            f32::from_ne_bytes([b[0], b[1], b[2], b[3]])
                        }
                        SampleType::U32 => {
                            let b = &samples[4 * x..4 * x + 4];
                            u32::from_ne_bytes([b[0], b[1], b[2], b[3]]) as f32
                        }
                    };
                }
            }
            if self.across == 1 {
                self.extraction
                    .extend_samples(SampleSlice::F32(&self.texels), out);
                continue;
            }
            self.scratch.clear();
            self.extraction
                .extend_samples(SampleSlice::F32(&self.texels), &mut self.scratch);
            let to = r * self.width + x0;
            match out.get_mut(to..to + dw) {
                Some(slot) => slot.copy_from_slice(&self.scratch),
                None => return Err(unsupported(path, "OpenEXR tiles of unequal heights")),
            }
        }
        Ok(())
    }
}
