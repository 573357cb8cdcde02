//! The banded PNG writer for normal maps: rows produced in bands, filtered on the worker threads
//! and compressed while the next band is produced, with the file's first rows optionally
//! written last.
//!
//! Why bumpbake writes these PNG files itself (chunks, filters, the zlib wrapper) and leaves only
//! the deflate body to a crate: a `wrap` normal map's first rows read the height map's last rows,
//! which a streamed input gives last, while PNG wants the first rows first. So the writer takes
//! "the first `top_rows_last` rows last" and reserves room for them uncompressed (filter type
//! None, deflate *stored* blocks), whose size is known before they exist: it reserves their IDAT
//! chunk right after IHDR, compresses every other row as they come, and fills the reserved chunk
//! in at the end, with the stored blocks, or with the rows deflated where that saves more than
//! 2 % of the file, the rest of the file then moved down into the room left (a dequantised
//! map's ~23 rows computed last were a sixth of a smooth 4096 x 4096 map's file stored). Stored blocks and compressed blocks are both blocks of one deflate stream (RFC 1951,
//! 3.2.3-3.2.4), so the file is an ordinary PNG; the zlib checksum of the whole stream is combined
//! from the checksums of its two parts (Adler-32, RFC 1950, 8.2: see [`adler32_concat`]).
//!
//! The bytes depend only on the rows, the layout and the compression level: bands and filters
//! are fixed by the map's size, never by the thread count.

use std::io::{self, Seek, SeekFrom, Write};
use std::ops::Range;
use std::path::Path;

use rayon::prelude::*;

use crate::error::{Error, Result};

use super::fs::write_atomically;
use super::{OutputFormat, PngCompression};

/// How the rows of a banded PNG are laid out and produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PngBands {
    /// Width in texels.
    pub width: usize,
    /// Height in rows.
    pub height: usize,
    /// Bits of a sample: 8 or 16 (16-bit samples are produced big-endian, as PNG stores them).
    pub bits: u32,
    /// Rows a band holds (the last band may hold fewer).
    pub band_rows: usize,
    /// The first rows of the image, produced after all the others (stored uncompressed). 0 for
    /// a plain top-to-bottom image; a streamed `wrap` normal map needs the stencil's reach
    /// plus one (the row after them is filtered against the last of them).
    pub top_rows_last: usize,
}

impl PngBands {
    /// The rows of band `k` of the rows after the first `top_rows_last`.
    fn band(&self, k: usize) -> Range<usize> {
        let start = self.top_rows_last + k * self.band_rows;
        start..(start + self.band_rows).min(self.height)
    }

    fn bands(&self) -> usize {
        (self.height - self.top_rows_last).div_ceil(self.band_rows)
    }
}

/// Bytes an IDAT chunk of compressed rows holds at most (the last may hold a few more).
const IDAT_BYTES: usize = 256 << 10;

/// The largest stored deflate block (its length field is 16 bits).
const STORED_BLOCK: usize = 65_535;

/// Writes an RGB PNG of `layout.bits`-bit samples whose rows `produce(rows, bytes)` fills band by
/// band (3 or 6 bytes a texel, whole rows), atomically: the first error stops the run and no
/// file is left, not even a temporary one. Producing (and filtering) band k + 1 runs on the
/// worker threads while band k is compressed (rayon's `join`). `produce` is called with rows in
/// this order: row `top_rows_last - 1` alone (the row the next one is filtered against), the
/// bands from `top_rows_last` down, then `0..top_rows_last`.
pub fn write_png_rgb_bands(
    path: &Path,
    layout: PngBands,
    compression: PngCompression,
    produce: impl Fn(Range<usize>, &mut [u8]) -> Result<()> + Sync,
) -> Result<()> {
    if OutputFormat::from_path(path)? != OutputFormat::Png {
        return Err(Error::UnsupportedOutput {
            path: path.to_owned(),
        });
    }
    let texel_bytes = match layout.bits {
        8 => 3,
        16 => 6,
        bits => {
            return Err(Error::InvalidOption(format!(
                "internal: PNG bands of {bits}-bit samples"
            )))
        }
    };
    let (width, height) = (layout.width, layout.height);
    // PNG's sizes and chunk lengths are at most 2^31 - 1 (PNG specification, 5.3 and 11.2.2).
    let most = i32::MAX as usize;
    if width == 0 || height == 0 || width > most || height > most {
        // Reached from an input whose header gives such a size (other formats allow it).
        return Err(Error::Unsupported {
            path: path.to_owned(),
            reason: format!(
                "a {width} x {height} image cannot be stored as PNG (a side is 1 to 2^31 - 1)"
            ),
        });
    }
    let layout = PngBands {
        band_rows: layout.band_rows.clamp(1, height),
        top_rows_last: layout.top_rows_last.min(height),
        ..layout
    };
    let row_bytes = width * texel_bytes;
    let io_err = |source: io::Error| Error::Io {
        path: path.to_owned(),
        source,
    };
    let top = layout.top_rows_last;
    // The reserved chunk: the zlib header and the stored blocks of the first rows.
    let top_data = top * (1 + row_bytes);
    let top_chunk = 2 + top_data + 5 * top_data.div_ceil(STORED_BLOCK);
    if top > 0 && top_chunk > most {
        return Err(Error::InvalidOption(format!(
            "a {width}-texel-wide map's first rows do not fit one PNG chunk"
        )));
    }
    write_atomically(path, |file| {
        file.write_all(&png_header(width, height, layout.bits))
            .map_err(io_err)?;
        let top_at = file.stream_position().map_err(io_err)?;
        if top > 0 {
            // Room for the first rows' chunk: length, type, data, CRC.
            file.write_all(&vec![0u8; 12 + top_chunk]).map_err(io_err)?;
        }
        // The deflate body: every row after the first `top`. With a reserved chunk the zlib
        // header is the reserved chunk's, so the encoder's own is dropped.
        let sink = IdatSink::new(&mut *file, if top > 0 { 2 } else { 0 });
        let mut body = ZlibBody::new(sink, compression).map_err(io_err)?;
        let band_bytes = layout.band_rows * row_bytes;
        let (mut raw, mut raw_next) = (vec![0u8; band_bytes], vec![0u8; band_bytes]);
        let filtered_bytes = layout.band_rows * (1 + row_bytes);
        let (mut filtered, mut filtered_next) =
            (vec![0u8; filtered_bytes], vec![0u8; filtered_bytes]);
        // The raw row above the band being filtered (zeros above the image, as PNG defines).
        let mut above = vec![0u8; row_bytes];
        if top > 0 && top < height {
            produce(top - 1..top, &mut above)?;
        }
        let bands = layout.bands();
        if bands > 0 {
            let rows = layout.band(0);
            produce(rows.clone(), &mut raw[..rows.len() * row_bytes])?;
            filter_band(&above, &raw, rows.len(), texel_bytes, &mut filtered);
        }
        for k in 0..bands {
            let rows = layout.band(k);
            let bytes = &filtered[..rows.len() * (1 + row_bytes)];
            let last_raw = &raw[(rows.len() - 1) * row_bytes..rows.len() * row_bytes];
            let (written, produced) = rayon::join(
                || body.write(bytes, 1 + row_bytes),
                || {
                    if k + 1 == bands {
                        return Ok(());
                    }
                    let next = layout.band(k + 1);
                    produce(next.clone(), &mut raw_next[..next.len() * row_bytes])?;
                    filter_band(
                        last_raw,
                        &raw_next,
                        next.len(),
                        texel_bytes,
                        &mut filtered_next,
                    );
                    Ok(())
                },
            );
            produced?;
            written.map_err(io_err)?;
            std::mem::swap(&mut raw, &mut raw_next);
            std::mem::swap(&mut filtered, &mut filtered_next);
        }
        let (sink, body_adler, body_len) = body.finish().map_err(io_err)?;
        if top == 0 {
            sink.finish(None).map_err(io_err)?;
        } else {
            // The first rows, filter type None, as stored blocks.
            let mut rows = vec![0u8; top * row_bytes];
            produce(0..top, &mut rows)?;
            let mut data = Vec::with_capacity(top_data);
            for row in rows.chunks_exact(row_bytes) {
                data.push(0);
                data.extend_from_slice(row);
            }
            // The body follows (its last block final, even when it holds no row), so every
            // stored block is non-final and the body's checksum becomes the whole stream's.
            let whole = adler32_concat(adler32(&data), body_adler, body_len);
            sink.finish(Some(whole)).map_err(io_err)?;
            let mut chunk = Vec::with_capacity(top_chunk);
            chunk.extend_from_slice(&ZLIB_HEADER);
            for block in data.chunks(STORED_BLOCK) {
                // BFINAL 0, BTYPE 00 (stored), padded to the byte; LEN and its complement.
                let len = block.len() as u16;
                chunk.push(0);
                chunk.extend_from_slice(&len.to_le_bytes());
                chunk.extend_from_slice(&(!len).to_le_bytes());
                chunk.extend_from_slice(block);
            }
            debug_assert_eq!(chunk.len(), top_chunk);
            let end = file.stream_position().map_err(io_err)?;
            // The same rows deflated (non-final blocks ending on a byte, the body's blocks
            // after them), where that saves more than 2 % of the file: the rest of the file
            // then moves down into the room the stored blocks had reserved (a copy of the
            // file; a dequantised map's ~23 rows computed last are most of a smooth map's
            // file stored).
            let deflated = deflate_top(&data, compression).map_err(io_err)?;
            let saved = chunk.len().saturating_sub(deflated.len()) as u64;
            if saved > 0 && saved * 50 > end {
                file.seek(SeekFrom::Start(top_at)).map_err(io_err)?;
                write_chunk(&mut *file, b"IDAT", &deflated).map_err(io_err)?;
                file.flush().map_err(io_err)?;
                let rest = top_at + 12 + chunk.len() as u64;
                let to = top_at + 12 + deflated.len() as u64;
                file.get_mut().move_down(rest, to, end).map_err(io_err)?;
            } else {
                file.seek(SeekFrom::Start(top_at)).map_err(io_err)?;
                write_chunk(&mut *file, b"IDAT", &chunk).map_err(io_err)?;
                file.seek(SeekFrom::Start(end)).map_err(io_err)?;
            }
        }
        write_chunk(&mut *file, b"IEND", &[]).map_err(io_err)?;
        Ok(())
    })
}

/// The first rows' filtered bytes as the start of a zlib stream: the header, then deflate
/// blocks none of which is final, ending on a byte (a sync flush, RFC 1951 3.2.3: the body's
/// blocks follow them in the same stream), by flate2 at the fast, default or best level for
/// `compression` (flate2's sync flush ends the rows on a byte and keeps the stream open).
fn deflate_top(data: &[u8], compression: PngCompression) -> io::Result<Vec<u8>> {
    let level = match compression {
        PngCompression::Fast => flate2::Compression::fast(),
        PngCompression::Balanced => flate2::Compression::default(),
        PngCompression::High => flate2::Compression::best(),
    };
    // The raw compressor, not a `Write` encoder (which ends its stream on drop).
    let mut deflate = flate2::Compress::new(level, false);
    let mut out = Vec::with_capacity(data.len() / 2 + 1024);
    out.extend_from_slice(&ZLIB_HEADER);
    loop {
        let read = deflate.total_in() as usize;
        deflate
            .compress_vec(&data[read..], &mut out, flate2::FlushCompress::Sync)
            .map_err(io::Error::other)?;
        // Done when every byte is in and the flush did not fill the room it had.
        if deflate.total_in() as usize == data.len() && out.len() < out.capacity() {
            return Ok(out);
        }
        out.reserve(out.capacity());
    }
}

/// zlib's header for the reserved chunk: deflate, 32 KiB window, no dictionary, "fastest" level
/// hint (RFC 1950, 2.2; `0x7801` is a multiple of 31 as FCHECK requires).
const ZLIB_HEADER: [u8; 2] = [0x78, 0x01];

/// The signature and the IHDR chunk of an 8- or 16-bit RGB, non-interlaced PNG.
fn png_header(width: usize, height: usize, bits: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::with_capacity(13);
    ihdr.extend_from_slice(&(width as u32).to_be_bytes());
    ihdr.extend_from_slice(&(height as u32).to_be_bytes());
    // Bit depth, colour type 2 (RGB), deflate, adaptive filtering, no interlace.
    ihdr.extend_from_slice(&[bits as u8, 2, 0, 0, 0]);
    write_chunk(&mut out, b"IHDR", &ihdr).expect("a Vec takes every write");
    out
}

/// One PNG chunk: length, type, data, and the CRC-32 of type and data.
fn write_chunk(out: &mut impl Write, kind: &[u8; 4], data: &[u8]) -> io::Result<()> {
    let mut crc = crc32fast::Hasher::new();
    crc.update(kind);
    crc.update(data);
    out.write_all(&(data.len() as u32).to_be_bytes())?;
    out.write_all(kind)?;
    out.write_all(data)?;
    out.write_all(&crc.finalize().to_be_bytes())
}

/// Where the compressed body goes: IDAT chunks of about [`IDAT_BYTES`], skipping the first
/// `skip` bytes written (the encoder's zlib header, when the reserved chunk has its own) and
/// holding back the last four (the encoder's checksum, replaced when the stream has more than
/// the body).
struct IdatSink<'a, W: Write> {
    out: &'a mut W,
    skip: usize,
    pending: Vec<u8>,
}

impl<'a, W: Write> IdatSink<'a, W> {
    fn new(out: &'a mut W, skip: usize) -> Self {
        IdatSink {
            out,
            skip,
            pending: Vec::with_capacity(IDAT_BYTES + (64 << 10)),
        }
    }

    /// Writes what is left, with the checksum replaced by `adler` if given.
    fn finish(mut self, adler: Option<u32>) -> io::Result<()> {
        let n = self.pending.len();
        if n < 4 {
            return Err(io::Error::other("internal: a zlib stream without checksum"));
        }
        if let Some(adler) = adler {
            self.pending[n - 4..].copy_from_slice(&adler.to_be_bytes());
        }
        write_chunk(self.out, b"IDAT", &self.pending)
    }
}

impl<W: Write> Write for IdatSink<'_, W> {
    fn write(&mut self, mut buf: &[u8]) -> io::Result<usize> {
        let n = buf.len();
        if self.skip > 0 {
            let skipped = self.skip.min(buf.len());
            self.skip -= skipped;
            buf = &buf[skipped..];
        }
        self.pending.extend_from_slice(buf);
        if self.pending.len() >= IDAT_BYTES + 4 {
            let keep = self.pending.len() - 4;
            write_chunk(self.out, b"IDAT", &self.pending[..keep])?;
            self.pending.drain(..keep);
        }
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// The deflate body in a zlib wrapper: fdeflate for `fast` (the encoder the `png` crate uses for
/// its fast level), flate2 (miniz_oxide) at its default and best levels otherwise, as the `png`
/// crate maps `balanced` and `high`.
enum ZlibBody<'a, W: Write> {
    Fast(fdeflate::Compressor<IdatSink<'a, W>>, usize),
    Flate(flate2::write::ZlibEncoder<IdatSink<'a, W>>, usize),
}

impl<'a, W: Write> ZlibBody<'a, W> {
    fn new(sink: IdatSink<'a, W>, compression: PngCompression) -> io::Result<Self> {
        Ok(match compression {
            PngCompression::Fast => ZlibBody::Fast(fdeflate::Compressor::new(sink)?, 0),
            PngCompression::Balanced => ZlibBody::Flate(
                flate2::write::ZlibEncoder::new(sink, flate2::Compression::default()),
                0,
            ),
            PngCompression::High => ZlibBody::Flate(
                flate2::write::ZlibEncoder::new(sink, flate2::Compression::best()),
                0,
            ),
        })
    }

    /// Compresses filtered rows of `row` bytes each, one call a row: fdeflate's output depends
    /// on how its input is cut (a run of zeros ends with a call), so rows, not bands, make the
    /// bytes independent of the band size.
    fn write(&mut self, filtered: &[u8], row: usize) -> io::Result<()> {
        for line in filtered.chunks(row) {
            match self {
                ZlibBody::Fast(c, n) => {
                    *n += line.len();
                    c.write_data(line)?;
                }
                ZlibBody::Flate(c, n) => {
                    *n += line.len();
                    c.write_all(line)?;
                }
            }
        }
        Ok(())
    }

    /// The sink (holding the checksum bytes), the body's Adler-32 and its length.
    fn finish(self) -> io::Result<(IdatSink<'a, W>, u32, usize)> {
        let (sink, len) = match self {
            ZlibBody::Fast(c, n) => (c.finish()?, n),
            ZlibBody::Flate(c, n) => (c.finish()?, n),
        };
        let p = &sink.pending;
        if p.len() < 4 {
            return Err(io::Error::other("internal: a zlib stream without checksum"));
        }
        let adler = u32::from_be_bytes([
            p[p.len() - 4],
            p[p.len() - 3],
            p[p.len() - 2],
            p[p.len() - 1],
        ]);
        Ok((sink, adler, len))
    }
}

/// Filters `rows` raw rows of `raw` (the first against `above`) into `out`, a filter-type byte
/// and the filtered row each, on the worker threads (each row depends on raw rows only).
fn filter_band(above: &[u8], raw: &[u8], rows: usize, bpp: usize, out: &mut [u8]) {
    let row_bytes = above.len();
    out[..rows * (1 + row_bytes)]
        .par_chunks_mut(1 + row_bytes)
        .enumerate()
        .for_each_init(Candidates::default, |scratch, (i, out)| {
            let cur = &raw[i * row_bytes..(i + 1) * row_bytes];
            let prev = match i {
                0 => above,
                _ => &raw[(i - 1) * row_bytes..i * row_bytes],
            };
            filter_row(prev, cur, bpp, out, scratch);
        });
}

/// A row filtered by Sub, Up, Average and Paeth (PNG specification, 9.2: filter types 1 to 4).
#[derive(Default)]
struct Candidates([Vec<u8>; 4]);

/// Bytes the filter loops take at a time: fixed-size arrays the compiler turns into vector code.
const LANES: usize = 32;

/// Filters the raw row `cur` (whose raw predecessor is `prev`; `bpp` bytes a pixel) into `out`
/// (the type byte, then the row) with the filter type whose output has the least sum of
/// absolute values read as signed bytes: the heuristic the PNG specification recommends for
/// adaptive filtering (12.8). Ties go to the lower type.
fn filter_row(prev: &[u8], cur: &[u8], bpp: usize, out: &mut [u8], scratch: &mut Candidates) {
    let n = cur.len();
    let k = bpp.min(n);
    for c in scratch.0.iter_mut() {
        c.resize(n, 0);
    }
    let [sub, up, average, paeth] = &mut scratch.0;
    // The first pixel has no left neighbour: a = c = 0 there (9.2).
    for i in 0..k {
        sub[i] = cur[i];
        up[i] = cur[i].wrapping_sub(prev[i]);
        average[i] = cur[i].wrapping_sub(prev[i] >> 1);
        paeth[i] = cur[i].wrapping_sub(prev[i]);
    }
    // x the byte, a the one a pixel to the left, b the one above, c above and to the left.
    let (x, a, b, c) = (&cur[k..], &cur[..n - k], &prev[k..], &prev[..n - k]);
    lanes(x, a, b, c, &mut sub[k..], |x, a, _, _| x.wrapping_sub(a));
    lanes(x, a, b, c, &mut up[k..], |x, _, b, _| x.wrapping_sub(b));
    lanes(x, a, b, c, &mut average[k..], |x, a, b, _| {
        x.wrapping_sub(floor_average(a, b))
    });
    lanes(x, a, b, c, &mut paeth[k..], |x, a, b, c| {
        x.wrapping_sub(paeth_predictor(a, b, c))
    });
    let sums = [
        sum_abs(cur),
        sum_abs(sub),
        sum_abs(up),
        sum_abs(average),
        sum_abs(paeth),
    ];
    let best = (0..5).min_by_key(|&t| (sums[t], t)).unwrap_or(0);
    out[0] = best as u8;
    out[1..].copy_from_slice(match best {
        0 => cur,
        t => &scratch.0[t - 1],
    });
}

/// `out[i] = f(x[i], a[i], b[i], c[i])`, [`LANES`] bytes at a time.
#[inline(always)]
fn lanes(x: &[u8], a: &[u8], b: &[u8], c: &[u8], out: &mut [u8], f: impl Fn(u8, u8, u8, u8) -> u8) {
    let n = out.len();
    let (x, a, b, c) = (&x[..n], &a[..n], &b[..n], &c[..n]);
    let whole = n - n % LANES;
    for j in (0..whole).step_by(LANES) {
        let piece = j..j + LANES;
        let xs: &[u8; LANES] = x[piece.clone()].try_into().expect("a piece");
        let as_: &[u8; LANES] = a[piece.clone()].try_into().expect("a piece");
        let bs: &[u8; LANES] = b[piece.clone()].try_into().expect("a piece");
        let cs: &[u8; LANES] = c[piece.clone()].try_into().expect("a piece");
        let os: &mut [u8; LANES] = (&mut out[piece]).try_into().expect("a piece");
        for i in 0..LANES {
            os[i] = f(xs[i], as_[i], bs[i], cs[i]);
        }
    }
    for i in whole..n {
        out[i] = f(x[i], a[i], b[i], c[i]);
    }
}

/// The sum of the bytes of `buf` read as signed, in magnitude: [`LANES`] at a time into a u32
/// (at most 128 x 32), those into a u64.
fn sum_abs(buf: &[u8]) -> u64 {
    let mut pieces = buf.chunks_exact(LANES);
    let mut sum = 0u64;
    for piece in &mut pieces {
        let mut acc = 0u32;
        for &v in piece {
            acc += u32::from((v as i8).unsigned_abs());
        }
        sum += u64::from(acc);
    }
    let rest: u32 = pieces
        .remainder()
        .iter()
        .map(|&v| u32::from((v as i8).unsigned_abs()))
        .sum();
    sum + u64::from(rest)
}

/// The Average predictor floor((a + b) / 2), in bytes: a + b = 2 (a & b) + (a ^ b).
#[inline(always)]
fn floor_average(a: u8, b: u8) -> u8 {
    (a & b) + ((a ^ b) >> 1)
}

/// The Paeth predictor (PNG specification, 9.4): of a (left), b (above) and c (above left), the
/// one nearest to p = a + b - c, ties in the order a, b, c. |p - a| = |b - c|, |p - b| =
/// |a - c|, |p - c| = |a + b - 2c|; written without branches so the loop vectorises.
#[inline(always)]
fn paeth_predictor(a: u8, b: u8, c: u8) -> u8 {
    let (a16, b16, c16) = (i16::from(a), i16::from(b), i16::from(c));
    let pa = (b16 - c16).abs();
    let pb = (a16 - c16).abs();
    let pc = (a16 + b16 - 2 * c16).abs();
    let b_or_c = if pb <= pc { b } else { c };
    if (pa <= pb) & (pa <= pc) {
        a
    } else {
        b_or_c
    }
}

/// Adler-32 of `data` (RFC 1950, 8.2): s1 = 1 + the sum of the bytes, s2 = the sum of the s1
/// after each byte, both modulo 65521; the checksum is s2 * 65536 + s1.
fn adler32(data: &[u8]) -> u32 {
    const MOD: u32 = 65_521;
    // 5552 bytes is the most that cannot overflow s2 in u32 before reducing (zlib's NMAX).
    let (mut s1, mut s2) = (1u32, 0u32);
    for block in data.chunks(5552) {
        for &b in block {
            s1 += u32::from(b);
            s2 += s1;
        }
        s1 %= MOD;
        s2 %= MOD;
    }
    (s2 << 16) | s1
}

/// The Adler-32 of X followed by Y from those of X and Y and Y's length m: by the definition
/// ([`adler32`]) s1(XY) = s1(X) + s1(Y) - 1, and each of Y's m partial sums grows by
/// s1(X) - 1, so s2(XY) = s2(X) + s2(Y) + m (s1(X) - 1), all modulo 65521.
fn adler32_concat(x: u32, y: u32, m: usize) -> u32 {
    const MOD: u64 = 65_521;
    let (x1, x2) = (u64::from(x & 0xffff), u64::from(x >> 16));
    let (y1, y2) = (u64::from(y & 0xffff), u64::from(y >> 16));
    let m = m as u64 % MOD;
    let s1 = (x1 + y1 + MOD - 1) % MOD;
    let s2 = (x2 + y2 + m * ((x1 + MOD - 1) % MOD)) % MOD;
    ((s2 << 16) | s1) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adler_of_a_concatenation_is_combined_from_its_parts() {
        // "Wikipedia" has the Adler-32 0x11E60398 (the worked example of the checksum).
        assert_eq!(adler32(b"Wikipedia"), 0x11E6_0398);
        let data: Vec<u8> = (0..20_000u32).map(|i| (i * 7919 % 251) as u8).collect();
        for cut in [0, 1, 5552, 9_999, 20_000] {
            let (x, y) = data.split_at(cut);
            assert_eq!(
                adler32_concat(adler32(x), adler32(y), y.len()),
                adler32(&data),
                "cut at {cut}"
            );
        }
    }

    #[test]
    fn average_is_the_floor_of_the_mean_for_every_pair() {
        for a in 0..=255u8 {
            for b in 0..=255u8 {
                assert_eq!(
                    u16::from(floor_average(a, b)),
                    (u16::from(a) + u16::from(b)) / 2
                );
            }
        }
    }

    #[test]
    fn paeth_picks_the_nearest_in_the_specified_order() {
        // p = a + b - c: a = 10, b = 20, c = 10 -> p = 20 = b.
        assert_eq!(paeth_predictor(10, 20, 10), 20);
        // a = 20, b = 10, c = 10 -> p = 20 = a.
        assert_eq!(paeth_predictor(20, 10, 10), 20);
        // a = b = c: a first.
        assert_eq!(paeth_predictor(7, 7, 7), 7);
        // a = 0, b = 10, c = 255 -> p = -245: |p - a| = 245, |p - b| = 255, |p - c| = 500: a.
        assert_eq!(paeth_predictor(0, 10, 255), 0);
        // a = 10, b = 0, c = 255: |p - a| = 255, |p - b| = 245: b.
        assert_eq!(paeth_predictor(10, 0, 255), 0);
        // a = 100, b = 200, c = 150 -> p = 150 = c: |p - a| = 50 = |p - b|, |p - c| = 0: c.
        assert_eq!(paeth_predictor(100, 200, 150), 150);
    }
}
