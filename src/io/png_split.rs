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
        // Never room past the frame's last byte (a frame larger than the address space, which
        // only a 32-bit target sees, is never reached).
        if self.remaining < usize::MAX as u64
            && filled.saturating_add(self.remaining as usize) < self.buffer.len()
        {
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

#[cfg(test)]
mod tests {
    //! The stages against the `png` crate's `Reader` as [`png_reader`] sets it up: the same
    //! rows, byte for byte, for every filter type, colour type and depth the stages take, and
    //! the same rows then the same error for damaged files.

    use super::*;
    use std::io::Write;

    /// A seeded xorshift generator.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn below(&mut self, n: usize) -> usize {
            (self.next() % n as u64) as usize
        }
        fn bytes(&mut self, n: usize) -> Vec<u8> {
            (0..n).map(|_| (self.next() >> 32) as u8).collect()
        }
    }

    /// CRC-32 as PNG defines it (specification, annex D: the reflected polynomial 0xEDB88320).
    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = 0xffff_ffffu32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xedb8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut typed = kind.to_vec();
        typed.extend_from_slice(data);
        out.extend_from_slice(&typed);
        out.extend_from_slice(&crc32(&typed).to_be_bytes());
    }

    /// A PNG whose zlib stream `zlib` is cut into IDAT chunks of the sizes `rng` draws (at
    /// most `most` bytes), `tail` chunks after them, then IEND.
    fn png_file(
        (width, height, color, depth): (u32, u32, u8, u8),
        zlib: &[u8],
        rng: &mut Rng,
        most: usize,
        tail: &[(&[u8; 4], Vec<u8>)],
    ) -> Vec<u8> {
        let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut ihdr = width.to_be_bytes().to_vec();
        ihdr.extend_from_slice(&height.to_be_bytes());
        ihdr.extend_from_slice(&[depth, color, 0, 0, 0]);
        chunk(&mut out, b"IHDR", &ihdr);
        let mut rest = zlib;
        while !rest.is_empty() {
            let n = (1 + rng.below(most)).min(rest.len());
            chunk(&mut out, b"IDAT", &rest[..n]);
            rest = &rest[n..];
        }
        for (kind, data) in tail {
            chunk(&mut out, kind, data);
        }
        chunk(&mut out, b"IEND", &[]);
        out
    }

    /// Rows read, then `Ok` or the error's text.
    type Outcome = (Vec<Vec<u8>>, std::result::Result<(), String>);

    fn reader_at(file: &Arc<fs::File>) -> BufReader<SharedFile> {
        BufReader::with_capacity(
            READ_BYTES,
            SharedFile {
                file: Arc::clone(file),
                pos: 0,
            },
        )
    }

    fn by_reader(path: &Path) -> Outcome {
        let file = Arc::new(fs::File::open(path).unwrap());
        let mut rows = Vec::new();
        let (mut reader, _) = match png_reader(reader_at(&file), path, &Limits::default(), None) {
            Ok(r) => r,
            Err(e) => return (rows, Err(e.to_string())),
        };
        for _ in 0..reader.info().height {
            match reader.next_row() {
                Ok(Some(row)) => rows.push(row.data().to_vec()),
                Ok(None) => return (rows, Err("no row".into())),
                Err(e) => return (rows, Err(png_error(path, e).to_string())),
            }
        }
        let end = reader.finish().map_err(|e| png_error(path, e).to_string());
        (rows, end)
    }

    fn by_stages(path: &Path) -> Outcome {
        let file = Arc::new(fs::File::open(path).unwrap());
        let limits = Limits::default();
        let mut rows = Vec::new();
        let info = match png_reader(reader_at(&file), path, &limits, None) {
            Ok((reader, _)) => reader.info().clone(),
            Err(e) => return (rows, Err(e.to_string())),
        };
        assert!(splits(&info), "{}", path.display());
        let mut inflate = match PngInflate::open(Arc::clone(&file), path, &limits, &info) {
            Ok(i) => i,
            Err(e) => return (rows, Err(e.to_string())),
        };
        let bpp = info.bytes_per_pixel();
        let mut unfilter = RowUnfilter::new(inflate.row_bytes(), bpp, path);
        for _ in 0..info.height {
            let row = inflate
                .next_row()
                .and_then(|filtered| unfilter.unfilter(filtered).map(<[u8]>::to_vec));
            match row {
                Ok(row) => rows.push(row),
                Err(e) => return (rows, Err(e.to_string())),
            }
        }
        (rows, inflate.finish().map_err(|e| e.to_string()))
    }

    fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
        let path = dir.join(name);
        fs::File::create(&path).unwrap().write_all(bytes).unwrap();
        path
    }

    /// Samples of `n` bytes: noise, or a smooth ramp (where the encoder's filters predict well),
    /// or long runs of one value.
    fn samples(rng: &mut Rng, n: usize, kind: usize) -> Vec<u8> {
        match kind {
            0 => rng.bytes(n),
            1 => (0..n).map(|i| ((i / 7) as u8).wrapping_mul(3)).collect(),
            _ => (0..n)
                .map(|i| if (i / 97) % 2 == 0 { 40 } else { 200 })
                .collect(),
        }
    }

    const COLOURS: [(png::ColorType, u8); 4] = [
        (png::ColorType::Grayscale, 1),
        (png::ColorType::GrayscaleAlpha, 2),
        (png::ColorType::Rgb, 3),
        (png::ColorType::Rgba, 4),
    ];

    #[test]
    fn rows_are_the_readers_for_every_filter_colour_type_and_depth() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = Rng(0x2545_f491_4f6c_dd1d);
        let filters = [
            png::Filter::NoFilter,
            png::Filter::Sub,
            png::Filter::Up,
            png::Filter::Avg,
            png::Filter::Paeth,
            png::Filter::Adaptive,
        ];
        let sizes = [(1, 1), (1, 6), (7, 1), (5, 3), (13, 9), (33, 17), (258, 5)];
        let mut files = 0;
        for (color, channels) in COLOURS {
            for depth in [png::BitDepth::Eight, png::BitDepth::Sixteen] {
                for filter in filters {
                    for (k, &(w, h)) in sizes.iter().enumerate() {
                        let bytes = w * h * usize::from(channels) * (depth as usize / 8);
                        let data = samples(&mut rng, bytes, k % 3);
                        let mut file = Vec::new();
                        let mut encoder = png::Encoder::new(&mut file, w as u32, h as u32);
                        encoder.set_color(color);
                        encoder.set_depth(depth);
                        encoder.set_filter(filter);
                        let mut writer = encoder.write_header().unwrap();
                        writer.write_image_data(&data).unwrap();
                        writer.finish().unwrap();
                        let path = write(dir.path(), "f.png", &file);
                        let (rows, end) = by_stages(&path);
                        assert_eq!(end, Ok(()));
                        assert_eq!(
                            rows.concat(),
                            data,
                            "{color:?} {depth:?} {filter:?} {w}x{h}"
                        );
                        assert_eq!((rows, end), by_reader(&path));
                        files += 1;
                    }
                }
            }
        }
        assert_eq!(files, 4 * 2 * 6 * 7);
    }

    /// Random filtered rows (any bytes are valid filtered data), each row's filter type drawn
    /// from 0 to 4, so rows of different types follow each other.
    fn mixed_filters(rng: &mut Rng, width: usize, height: usize, bpp: usize) -> Vec<u8> {
        let mut raw = Vec::new();
        for _ in 0..height {
            raw.push(rng.below(5) as u8);
            raw.extend(rng.bytes(width * bpp));
        }
        raw
    }

    #[test]
    fn rows_of_mixed_filter_types_in_chunks_of_any_size_are_the_readers() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for (color, channels) in COLOURS {
            for depth in [8u8, 16] {
                // A large case takes the buffer past the `Reader`'s compaction threshold.
                for (w, h) in [(1, 1), (3, 1), (1, 4), (17, 11), (301, 131)] {
                    let bpp = channels as usize * usize::from(depth / 8);
                    let raw = mixed_filters(&mut rng, w, h, bpp);
                    let zlib = fdeflate::compress_to_vec(&raw);
                    let most = [7, 300, 70_000][rng.below(3)];
                    let shape = (w as u32, h as u32, color as u8, depth);
                    let file = png_file(shape, &zlib, &mut rng, most, &[]);
                    let path = write(dir.path(), "m.png", &file);
                    let reader = by_reader(&path);
                    assert_eq!(reader.1, Ok(()));
                    assert_eq!(reader.0.len(), h);
                    assert_eq!(by_stages(&path), reader, "{color:?} {depth} {w}x{h}");
                }
            }
        }
    }

    #[test]
    fn damaged_files_give_the_readers_rows_then_its_error() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = Rng(0x1234_5678_9abc_def1);
        // 16-bit RGBA, 301 x 131: 315 KiB of filtered rows.
        let (w, h, bpp) = (301usize, 131usize, 8usize);
        let raw = mixed_filters(&mut rng, w, h, bpp);
        let zlib = fdeflate::compress_to_vec(&raw);
        let shape = (w as u32, h as u32, 6, 16);
        let good = png_file(shape, &zlib, &mut rng, 20_000, &[]);
        let mut cases: Vec<(String, Vec<u8>)> = Vec::new();
        // Truncated anywhere: in the header, in every part of the image data, in IEND.
        for k in 0..=40 {
            let at = good.len() * k / 40;
            cases.push((format!("cut at {at}"), good[..at].to_vec()));
        }
        for back in 1..=16 {
            let at = good.len() - back;
            cases.push((format!("cut at {at}"), good[..at].to_vec()));
        }
        // A flipped bit in the image data (the CRC catches it), or in a CRC.
        for k in 1..8 {
            let mut bytes = good.clone();
            let at = 33 + (bytes.len() - 45) * k / 8;
            bytes[at] ^= 0x10;
            cases.push((format!("flip at {at}"), bytes));
        }
        // The Adler-32 wrong, every CRC right.
        let mut zlib_bad = zlib.clone();
        let end = zlib_bad.len() - 1;
        zlib_bad[end] ^= 1;
        cases.push((
            "Adler-32".into(),
            png_file(shape, &zlib_bad, &mut Rng(5), 20_000, &[]),
        ));
        // A filter type 5 in row 40; too few rows in the zlib stream; bytes after its end.
        let mut raw_bad = raw.clone();
        raw_bad[40 * (1 + w * bpp)] = 5;
        let bad_filter = fdeflate::compress_to_vec(&raw_bad);
        cases.push((
            "filter type 5".into(),
            png_file(shape, &bad_filter, &mut Rng(6), 20_000, &[]),
        ));
        let short = fdeflate::compress_to_vec(&raw[..raw.len() / 2]);
        cases.push((
            "half the rows".into(),
            png_file(shape, &short, &mut Rng(7), 20_000, &[]),
        ));
        let mut long = zlib.clone();
        long.extend_from_slice(&[1, 2, 3, 4, 5]);
        cases.push((
            "bytes after the stream".into(),
            png_file(shape, &long, &mut Rng(8), 20_000, &[]),
        ));
        // Chunks after the image data: text (skipped), and an eXIf past the metadata limit.
        let text = (b"tEXt", b"Comment\0after".to_vec());
        cases.push((
            "text after".into(),
            png_file(shape, &zlib, &mut Rng(9), 20_000, &[text]),
        ));
        let exif = (b"eXIf", vec![0u8; PNG_METADATA_BYTES + 1]);
        cases.push((
            "large eXIf after".into(),
            png_file(shape, &zlib, &mut Rng(10), 20_000, &[exif]),
        ));
        let mut kinds = std::collections::BTreeSet::new();
        for (name, bytes) in cases {
            let path = write(dir.path(), "d.png", &bytes);
            let reader = by_reader(&path);
            let stages = by_stages(&path);
            assert_eq!(stages.0.len(), reader.0.len(), "{name}: rows");
            assert!(stages.0 == reader.0, "{name}: row bytes");
            assert_eq!(stages.1, reader.1, "{name}");
            kinds.insert(
                reader
                    .1
                    .err()
                    .map(|e| e.split(':').next_back().unwrap().to_owned()),
            );
        }
        // The cases reach several kinds of error, and success (the text chunk, the bytes after
        // the stream).
        assert!(kinds.len() >= 5, "{kinds:?}");
        assert!(kinds.contains(&None));
    }
}
