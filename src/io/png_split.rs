//! A PNG's image data decoded in two stages that can run on two threads: [`PngInflate`] (chunk
//! parsing, CRCs, inflating and the zlib Adler-32, by the `png` crate's `StreamingDecoder`)
//! yields the FILTERED rows, a filter type byte and the row's bytes; [`RowUnfilter`] rebuilds
//! the samples ([`super::png_unfilter`]). [`super::PngHeightRows`] uses it for the files where
//! the `png` crate's `Reader` (as [`super::png::png_reader`] sets it up, `EXPAND`) would only
//! copy the unfiltered bytes: non-interlaced, not animated, grey, grey-alpha, RGB or RGBA, 8 or
//! 16 bits, no tRNS. Everything else keeps the `Reader`.
//!
//! The inflating stage drives the `StreamingDecoder` as `png::Reader` 0.18 does, call for call
//! (the same 64 KiB reads, the same rule for when to inflate more, the same output room a call,
//! up to 8 KiB past what is decompressed and never past the frame's bytes, the same buffer
//! compaction), so a damaged file fails at the same row with the same error, and one that the
//! `Reader` reads (for instance with bytes after the end of the zlib stream) reads here too.
//! The two errors the `Reader` makes itself (not enough image data; an unknown filter type)
//! are given with its words.

use std::fs;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use png::{chunk, Decoded, DecodingError, StreamingDecoder, UnfilterRegion};

use crate::error::{Error, Result};

use super::height::SharedFile;
use super::png::{png_error, png_reader, PNG_METADATA_BYTES};
use super::png_unfilter::{unfilter_row, UnknownFilter};
use super::{unsupported, Limits};

/// Bytes the `Reader` lets one call decompress past what is already decompressed (its
/// unfiltering buffer's growth step).
const GROWTH_BYTES: usize = 8 * 1024;

/// The `Reader`'s 64 KiB reads ([`super::PngHeightRows`] reads through a buffer of that size).
pub(super) const READ_BYTES: usize = 1 << 16;

/// Messages of filtered rows queued between the stages when they run on two threads.
pub(crate) const QUEUED_MESSAGES: usize = 4;

/// Filtered rows a message carries between the stages: about 64 KiB, at least one row, so the
/// queue's traffic stays a few hundred messages a map.
pub(crate) fn message_rows(row_bytes: usize) -> usize {
    ((64 << 10) / row_bytes.max(1)).max(1)
}

/// An error with the words of the `png` crate's own (whose constructor is private to it), for
/// the two conditions its `Reader` detects itself.
fn png_text_error(path: &Path, text: String) -> Error {
    Error::Decode {
        path: path.to_owned(),
        source: image::ImageError::Decoding(image::error::DecodingError::new(
            image::error::ImageFormatHint::Exact(image::ImageFormat::Png),
            text,
        )),
    }
}

/// Whether the `Reader` set up by [`png_reader`] gives the file's unfiltered bytes unchanged,
/// so that [`PngInflate`] and [`RowUnfilter`] may decode it instead.
pub(super) fn splits(info: &png::Info<'_>) -> bool {
    use png::ColorType::*;
    !info.interlaced
        && info.trns.is_none()
        && info.animation_control.is_none()
        && info.frame_control.is_none()
        && matches!(info.color_type, Grayscale | GrayscaleAlpha | Rgb | Rgba)
        && matches!(
            info.bit_depth,
            png::BitDepth::Eight | png::BitDepth::Sixteen
        )
}

/// The next chunk event, as the `Reader`'s own driver gets it: one `update` over what one
/// buffered read holds.
fn decode_next(
    source: &mut BufReader<SharedFile>,
    decoder: &mut StreamingDecoder,
    image_data: Option<&mut png::UnfilterBuf<'_>>,
) -> std::result::Result<Decoded, DecodingError> {
    let buf = source.fill_buf()?;
    if buf.is_empty() {
        return Err(DecodingError::IoError(
            std::io::ErrorKind::UnexpectedEof.into(),
        ));
    }
    let (consumed, result) = decoder.update(buf, image_data)?;
    source.consume(consumed);
    Ok(result)
}

/// Stage A: the filtered rows of a PNG, inflated from its IDAT chunks.
pub(crate) struct PngInflate {
    source: BufReader<SharedFile>,
    decoder: StreamingDecoder,
    /// Decompressed bytes: `region.available..region.filled` is the inflater's look-back window
    /// (kept), rows start at `start`.
    buffer: Vec<u8>,
    region: UnfilterRegion,
    /// Where the next row (its filter type byte) starts in `buffer`.
    start: usize,
    /// Where the `Reader` would keep the previous row (it unfilters in place): the compaction
    /// never drops it. `None` after a row taken at the end of the input, as the `Reader` copies
    /// that one out.
    prev_start: Option<usize>,
    /// Bytes of the frame not decompressed yet.
    remaining: u64,
    /// Bytes a filtered row: the filter type byte and the row's.
    row_bytes: usize,
    /// The `Reader`'s threshold for moving the buffer's contents back to its start.
    shift_back: usize,
    /// The IDAT sequence has ended.
    flushed: bool,
    rows_left: usize,
    file: Arc<fs::File>,
    path: PathBuf,
    limits: Limits,
}

impl PngInflate {
    /// Opens the PNG in `file` at its start and reads to its first IDAT chunk. `expect` is the
    /// header a `Reader` read from the same file ([`png_reader`] checked its size, limits and
    /// chunks); a file whose header now differs was changed while it was read.
    pub(super) fn open(
        file: Arc<fs::File>,
        path: &Path,
        limits: &Limits,
        expect: &png::Info<'_>,
    ) -> Result<PngInflate> {
        let shared = SharedFile {
            file: Arc::clone(&file),
            pos: 0,
        };
        // As `png_reader` sets up its decoder: ICC profiles and text skipped (never inflated),
        // the CRCs and the Adler-32 checked.
        let mut decoder = StreamingDecoder::new();
        decoder.set_ignore_iccp_chunk(true);
        decoder.set_ignore_text_chunk(true);
        decoder.set_ignore_crc(false);
        decoder.set_ignore_adler32(false);
        let row_bytes = expect.raw_row_length();
        let height = expect.height as usize;
        let mut inflate = PngInflate {
            source: BufReader::with_capacity(READ_BYTES, shared),
            decoder,
            buffer: Vec::new(),
            region: UnfilterRegion::default(),
            start: 0,
            prev_start: None,
            remaining: row_bytes as u64 * height as u64,
            row_bytes,
            shift_back: row_bytes
                .checked_mul(4)
                .and_then(|v| v.checked_next_multiple_of(64))
                .unwrap_or(isize::MAX as usize)
                .max(128 * 1024),
            flushed: false,
            rows_left: height,
            file,
            path: path.to_owned(),
            limits: *limits,
        };
        let changed = || unsupported(path, "PNG changed while it was read");
        loop {
            match decode_next(&mut inflate.source, &mut inflate.decoder, None) {
                Ok(Decoded::ChunkBegin(_, chunk::IDAT)) => break,
                // The `Reader` accepted every chunk before the first IDAT within its limits;
                // one larger than those now means the file changed (the decoder here has no
                // limit of its own to stop it).
                Ok(Decoded::ChunkBegin(length, _)) if length as usize > PNG_METADATA_BYTES => {
                    return Err(changed())
                }
                Ok(Decoded::ChunkComplete(chunk::IEND)) => return Err(changed()),
                Ok(_) => {}
                Err(e) => return Err(png_error(path, e)),
            }
        }
        let same = inflate.decoder.info().is_some_and(|info| {
            (
                info.width,
                info.height,
                info.color_type,
                info.bit_depth,
                info.interlaced,
            ) == (
                expect.width,
                expect.height,
                expect.color_type,
                expect.bit_depth,
                expect.interlaced,
            ) && splits(info)
        });
        if !same {
            return Err(changed());
        }
        Ok(inflate)
    }

    /// Bytes a filtered row, the filter type byte included.
    pub(crate) fn row_bytes(&self) -> usize {
        self.row_bytes
    }

    /// One call to the inflater for more image data, with the room the `Reader` gives it;
    /// `Ok(true)` when the IDAT sequence has ended.
    fn inflate_more(&mut self) -> std::result::Result<bool, DecodingError> {
        // Move the contents back to the buffer's start once enough of it is spent (never the
        // look-back window, the current row nor the one the `Reader` keeps above it).
        let keep_from = self.prev_start.unwrap_or(self.start);
        let discard = self.region.available.min(keep_from);
        if discard >= self.shift_back && self.region.filled >= self.buffer.len() / 2 {
            self.buffer.copy_within(discard..self.region.filled, 0);
            self.start -= discard;
            self.region.available -= discard;
            self.region.filled -= discard;
            if let Some(p) = self.prev_start.as_mut() {
                *p -= discard;
            }
        }
        let filled = self.region.filled;
        if filled + GROWTH_BYTES > self.buffer.len() {
            self.buffer.resize(filled + GROWTH_BYTES, 0);
        }
        // Never room past the frame's last byte.
        if filled.saturating_add(self.remaining as usize) < self.buffer.len() {
            self.buffer.truncate(filled + self.remaining as usize);
        }
        let mut region = self.region;
        let result = decode_next(
            &mut self.source,
            &mut self.decoder,
            Some(&mut region.as_buf(&mut self.buffer)),
        );
        self.region = region;
        self.remaining -= (self.region.filled - filled) as u64;
        if self.remaining == 0 {
            self.region.available = self.region.filled;
        }
        match result? {
            Decoded::ImageDataFlushed => Ok(true),
            _ => Ok(false),
        }
    }

    /// The next filtered row: its filter type byte, then its bytes.
    pub(crate) fn next_row(&mut self) -> Result<&[u8]> {
        if self.rows_left == 0 {
            return Err(unsupported(&self.path, "PNG read past its last row"));
        }
        let n = self.row_bytes;
        // Inflate until the whole row is out of the look-back window, as the `Reader` does.
        while self.region.available.saturating_sub(self.start) < n {
            if self.flushed {
                return Err(png_text_error(
                    &self.path,
                    "IDAT or fDAT chunk does not have enough data for image.".into(),
                ));
            }
            match self.inflate_more() {
                Ok(ended) => self.flushed |= ended,
                // At the end of the input, a row already decompressed is still given.
                Err(DecodingError::IoError(e))
                    if e.kind() == std::io::ErrorKind::UnexpectedEof
                        && self.region.filled - self.start >= n =>
                {
                    let at = self.start;
                    self.prev_start = None;
                    self.start += n;
                    self.rows_left -= 1;
                    return Ok(&self.buffer[at..at + n]);
                }
                Err(e) => return Err(png_error(&self.path, e)),
            }
        }
        let at = self.start;
        self.prev_start = Some(at + 1);
        self.start += n;
        self.rows_left -= 1;
        Ok(&self.buffer[at..at + n])
    }

    /// Reads the rest of the file to IEND as `png::Reader::finish` does: the rest of the image
    /// data is passed over (not inflated), every chunk's CRC checked. A chunk after the image
    /// data other than IEND is left to a `Reader` over the same file, which reads it within its
    /// limits for metadata ([`png_reader`]) and gives its verdict on the whole tail.
    pub(crate) fn finish(mut self) -> Result<()> {
        loop {
            match decode_next(&mut self.source, &mut self.decoder, None) {
                Ok(Decoded::ChunkComplete(chunk::IEND)) => return Ok(()),
                Ok(Decoded::ChunkBegin(_, kind)) if kind != chunk::IDAT && kind != chunk::IEND => {
                    let shared = SharedFile {
                        file: Arc::clone(&self.file),
                        pos: 0,
                    };
                    let source = BufReader::with_capacity(READ_BYTES, shared);
                    let (mut reader, _) = png_reader(source, &self.path, &self.limits, None)?;
                    return reader.finish().map_err(|e| png_error(&self.path, e));
                }
                Ok(_) => {}
                Err(e) => return Err(png_error(&self.path, e)),
            }
        }
    }
}

/// Stage B's unfiltering: rebuilds each row from its filtered bytes and the row above.
pub(crate) struct RowUnfilter {
    bpp: usize,
    /// The row above, reconstructed (zeros above the first row, as PNG defines).
    prior: Vec<u8>,
    row: Vec<u8>,
    path: PathBuf,
}

impl RowUnfilter {
    /// For rows of `row_bytes` bytes (filter type byte included), `bpp` bytes a pixel.
    pub(super) fn new(row_bytes: usize, bpp: usize, path: &Path) -> RowUnfilter {
        RowUnfilter {
            bpp,
            prior: vec![0; row_bytes - 1],
            row: vec![0; row_bytes - 1],
            path: path.to_owned(),
        }
    }

    /// Bytes a filtered row, its filter type byte included.
    pub(crate) fn row_bytes(&self) -> usize {
        self.row.len() + 1
    }

    /// Reconstructs `filtered` (a filter type byte, then the row) and returns the row's bytes.
    pub(crate) fn unfilter(&mut self, filtered: &[u8]) -> Result<&[u8]> {
        let (&filter, bytes) = filtered
            .split_first()
            .ok_or_else(|| unsupported(&self.path, "PNG row without its filter type"))?;
        self.row.copy_from_slice(bytes);
        unfilter_row(filter, self.bpp, &self.prior, &mut self.row).map_err(
            |UnknownFilter(kind)| {
                png_text_error(&self.path, format!("Unknown filter method {kind}."))
            },
        )?;
        std::mem::swap(&mut self.prior, &mut self.row);
        Ok(&self.prior)
    }
}
