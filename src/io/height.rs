//! Height extraction: which samples of a decoded file make the height, in one routine shared by
//! the whole-image path and the streaming PNG path, so both give the same f32 values bit for bit.

use std::fs;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::image::{Format, HeightMap, RawImage, Samples, SourceInfo};

use super::png::{png_error, png_reader};
use super::png_split::{self, PngInflate, RowUnfilter};
use super::{file_bound, read_image, unsupported, Limits};

/// Which channel of a colour image holds the height.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum HeightChannel {
    /// Rec. 709 luma of the stored values, 0.2126 R + 0.7152 G + 0.0722 B (no transfer curve is
    /// undone: heights are linear data). The grey channel of a grey image.
    #[default]
    Luma,
    /// Red.
    R,
    /// Green.
    G,
    /// Blue.
    B,
    /// Alpha.
    A,
    /// (R + G + B) / 3, as NVIDIA Texture Tools does.
    Avg,
}

impl std::str::FromStr for HeightChannel {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Ok(match s {
            "luma" => HeightChannel::Luma,
            "r" => HeightChannel::R,
            "g" => HeightChannel::G,
            "b" => HeightChannel::B,
            "a" => HeightChannel::A,
            "avg" => HeightChannel::Avg,
            _ => return Err(format!("unknown channel '{s}' (luma, r, g, b, a or avg)")),
        })
    }
}

impl HeightChannel {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            HeightChannel::Luma => "luma",
            HeightChannel::R => "r",
            HeightChannel::G => "g",
            HeightChannel::B => "b",
            HeightChannel::A => "a",
            HeightChannel::Avg => "avg",
        }
    }
}

impl std::fmt::Display for HeightChannel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How the samples of one texel become its height: a single channel copied exactly, or a mix
/// weighted in channel order. Integer samples map to [0, 1] (value / (2^bits - 1)).
#[derive(Clone, Copy, Debug)]
pub(super) struct Extraction {
    channels: usize,
    weights: [f32; 4],
    /// The channel whose weight is 1, when the height is that channel alone.
    single: Option<usize>,
}

impl Extraction {
    pub(super) fn new(channel: HeightChannel, channels: usize) -> Result<Extraction> {
        let weights = match channel {
            HeightChannel::A if channels == 2 || channels == 4 => {
                let mut w = [0.0; 4];
                w[channels - 1] = 1.0;
                w
            }
            HeightChannel::A => {
                return Err(Error::InvalidOption(
                    "`channel` a: the image has no alpha channel".into(),
                ))
            }
            // Grey images: every colour channel is the grey one.
            _ if channels <= 2 => [1.0, 0.0, 0.0, 0.0],
            HeightChannel::R => [1.0, 0.0, 0.0, 0.0],
            HeightChannel::G => [0.0, 1.0, 0.0, 0.0],
            HeightChannel::B => [0.0, 0.0, 1.0, 0.0],
            HeightChannel::Luma => [0.2126, 0.7152, 0.0722, 0.0],
            HeightChannel::Avg => [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, 0.0],
        };
        Ok(Extraction {
            channels,
            weights,
            single: weights.iter().position(|&w| w == 1.0),
        })
    }

    /// Appends the heights of the texels in `samples` (whole texels, interleaved) to `out`.
    #[inline]
    fn extend<S: Copy>(&self, samples: &[S], unit: impl Fn(S) -> f32, out: &mut Vec<f32>) {
        let c = self.channels;
        match self.single {
            // Grey, the usual height map: a plain loop over a slice, which vectorises.
            Some(0) if c == 1 => out.extend(samples.iter().map(|&s| unit(s))),
            Some(k) => out.extend(samples.chunks_exact(c).map(|t| unit(t[k]))),
            None => out.extend(samples.chunks_exact(c).map(|t| {
                t.iter()
                    .zip(&self.weights)
                    .map(|(&s, &w)| w * unit(s))
                    .sum::<f32>()
            })),
        }
    }

    /// The 8-bit codes `round(255 h)` of the texels in the 8-bit `samples` into `out`, when the
    /// height is one channel alone: that channel's bytes (`h = s / 255`, whose code is `s`);
    /// `false`, and nothing written, for a mix of channels.
    pub(super) fn codes_of_bytes(&self, samples: &[u8], out: &mut [u8]) -> bool {
        let c = self.channels;
        match self.single {
            Some(0) if c == 1 => out.copy_from_slice(&samples[..out.len()]),
            Some(k) => {
                for (o, t) in out.iter_mut().zip(samples.chunks_exact(c)) {
                    *o = t[k];
                }
            }
            None => return false,
        }
        true
    }

    /// Appends the heights of `samples` in whichever storage they come.
    pub(super) fn extend_samples(&self, samples: SampleSlice<'_>, out: &mut Vec<f32>) {
        match samples {
            SampleSlice::U8(v) => self.extend(v, |s| f32::from(s) / 255.0, out),
            SampleSlice::U16(v) => self.extend(v, |s| f32::from(s) / 65535.0, out),
            SampleSlice::F32(v) => self.extend(v, |s| s, out),
        }
    }
}

/// A borrowed run of samples.
#[derive(Clone, Copy)]
pub(super) enum SampleSlice<'a> {
    U8(&'a [u8]),
    U16(&'a [u16]),
    F32(&'a [f32]),
}

/// Extracts the height channel of a decoded image. Integer samples map to [0, 1]; float samples
/// are taken as they are and must be finite ([`crate::image::check_finite_heights`]).
pub fn height_from_image(image: &RawImage, channel: HeightChannel) -> Result<HeightMap> {
    let extraction = Extraction::new(channel, image.channels())?;
    let mut data = Vec::with_capacity(image.width() * image.height());
    let slice = match image.samples() {
        Samples::U8(v) => SampleSlice::U8(v),
        Samples::U16(v) => SampleSlice::U16(v),
        Samples::F32(v) => SampleSlice::F32(v),
    };
    extraction.extend_samples(slice, &mut data);
    let map = HeightMap::from_vec(image.width(), image.height(), data)?;
    crate::image::check_finite_heights(&map)?;
    Ok(map)
}

/// A reader with its own position over a shared open file, so that a second decoder can read
/// the same file (the same inode, whatever happens to the path meanwhile) while the first one is
/// paused: positioned reads (`pread`) on Unix, a seek before every read elsewhere.
pub(super) struct SharedFile {
    pub(super) file: Arc<fs::File>,
    pub(super) pos: u64,
}

impl Read for SharedFile {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        #[cfg(unix)]
        let n = std::os::unix::fs::FileExt::read_at(&*self.file, buf, self.pos)?;
        #[cfg(not(unix))]
        let n = {
            let mut file = &*self.file;
            file.seek(SeekFrom::Start(self.pos))?;
            file.read(buf)?
        };
        self.pos += n as u64;
        Ok(n)
    }
}

impl Seek for SharedFile {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let target = match to {
            SeekFrom::Start(p) => Some(p),
            SeekFrom::Current(d) => self.pos.checked_add_signed(d),
            SeekFrom::End(d) => self.file.metadata()?.len().checked_add_signed(d),
        };
        self.pos = target.ok_or_else(|| {
            std::io::Error::new(std::io::ErrorKind::InvalidInput, "seek before the start")
        })?;
        Ok(self.pos)
    }
}

/// A non-interlaced PNG height map decoded row by row: each row is inflated, unfiltered and
/// turned into f32 heights by the same extraction as [`height_from_image`], so the values are
/// bit for bit those of the whole-image path. Holds one row of samples, never the map.
///
/// Grey, grey-alpha, RGB and RGBA files of 8 or 16 bits without tRNS (the usual height maps)
/// are decoded in two stages (`src/io/png_split.rs`): the `png` crate's `StreamingDecoder`
/// inflates the filtered rows and bumpbake unfilters them (`src/io/png_unfilter.rs`, the five
/// filters of the PNG specification, section 9), so that the streamed `height2normal` may run
/// the stages on two threads; here both run one after the other, row by row. Other files go
/// through the `png` crate's `Reader`. The rows, and the errors a damaged file gives, are the
/// `Reader`'s (`png_split`'s tests compare them).
pub struct PngHeightRows {
    source: PngSource,
    file: Arc<fs::File>,
    path: PathBuf,
    channel: HeightChannel,
    limits: Limits,
    samples: SampleRows,
    width: usize,
    height: usize,
    next: usize,
    info: SourceInfo,
}

/// Where [`PngHeightRows`] takes its rows of samples from.
enum PngSource {
    /// The `png` crate's `Reader` (inflating, unfiltering and the `EXPAND` transformations).
    Reader(Box<png::Reader<BufReader<SharedFile>>>),
    /// The two stages of [`super::png_split`], run one after the other.
    Split(Box<PngInflate>, RowUnfilter),
}

/// Rows of decoded samples (big-endian when 16-bit, as PNG stores them) turned into heights.
pub(crate) struct SampleRows {
    extraction: Extraction,
    sixteen: bool,
    /// 16-bit rows arrive big-endian; each is widened into this buffer first (a loop that
    /// vectorises), then goes through the same extraction as a decoded image.
    wide: Vec<u16>,
}

impl SampleRows {
    /// Appends the heights of one row of samples to `out`.
    fn extend(&mut self, row: &[u8], out: &mut Vec<f32>) {
        if self.sixteen {
            for (d, b) in self.wide.iter_mut().zip(row.chunks_exact(2)) {
                *d = u16::from_be_bytes([b[0], b[1]]);
            }
            self.extraction
                .extend_samples(SampleSlice::U16(&self.wide), out);
        } else {
            self.extraction.extend_samples(SampleSlice::U8(row), out);
        }
    }
}

/// The second stage of a split PNG decode ([`PngHeightRows::into_stages`]): unfiltering, the
/// widening of 16-bit samples and the height extraction.
pub(crate) struct PngRowStage {
    unfilter: RowUnfilter,
    samples: SampleRows,
}

impl PngRowStage {
    /// Bytes a filtered row, its filter type byte included.
    pub(crate) fn row_bytes(&self) -> usize {
        self.unfilter.row_bytes()
    }

    /// Whether the rows' 8-bit codes come straight from their bytes ([`Self::read_codes`]):
    /// 8-bit samples, the height one channel of them.
    pub(crate) fn byte_codes(&self) -> bool {
        !self.samples.sixteen && self.samples.extraction.single.is_some()
    }

    /// The 8-bit codes of the row whose filtered bytes are `filtered` into `out` (a code a
    /// texel), when [`Self::byte_codes`]. Rows must come in the file's order.
    pub(crate) fn read_codes(&mut self, filtered: &[u8], out: &mut [u8]) -> Result<()> {
        let row = self.unfilter.unfilter(filtered)?;
        if self.samples.sixteen || !self.samples.extraction.codes_of_bytes(row, out) {
            return Err(Error::InvalidOption(
                "internal: codes asked of a row that has none of its own".into(),
            ));
        }
        Ok(())
    }

    /// Appends the heights of the row whose filtered bytes (filter type byte first) are
    /// `filtered` to `out`. Rows must come in the file's order.
    pub(crate) fn read_row(&mut self, filtered: &[u8], out: &mut Vec<f32>) -> Result<()> {
        let row = self.unfilter.unfilter(filtered)?;
        self.samples.extend(row, out);
        Ok(())
    }
}

/// Opens `path` for reading when it is a regular file, with its length; `None` for pipes and
/// devices, which the streamed readers leave to [`crate::io::read_image`] (it reads them through
/// its bound: nothing may be read from them before).
pub(super) fn open_regular(path: &Path) -> Result<Option<(Arc<fs::File>, u64)>> {
    let file = fs::File::open(path).map_err(|source| Error::Io {
        path: path.to_owned(),
        source,
    })?;
    Ok(file
        .metadata()
        .ok()
        .filter(|m| m.is_file())
        .map(|m| m.len())
        .map(|length| (Arc::new(file), length)))
}

impl PngHeightRows {
    /// Opens `path` for streaming; `None` when it is not a non-interlaced PNG in a regular file
    /// (pipes and devices go to [`crate::io::read_image`], which reads them through its bound:
    /// nothing may be read from them here). The size and file length are checked against
    /// `limits` as [`crate::io::read_image`] checks them, so both paths refuse the same files.
    pub fn open(path: &Path, channel: HeightChannel, limits: &Limits) -> Result<Option<Self>> {
        match open_regular(path)? {
            Some((file, length)) => Self::from_shared(file, length, path, channel, limits),
            None => Ok(None),
        }
    }

    /// [`PngHeightRows::open`] on a file already open (`length` bytes long).
    pub(super) fn from_shared(
        file: Arc<fs::File>,
        length: u64,
        path: &Path,
        channel: HeightChannel,
        limits: &Limits,
    ) -> Result<Option<Self>> {
        let io_err = |source| Error::Io {
            path: path.to_owned(),
            source,
        };
        let shared = SharedFile {
            file: Arc::clone(&file),
            pos: 0,
        };
        let mut buffered = BufReader::with_capacity(png_split::READ_BYTES, shared);
        let head = buffered.fill_buf().map_err(io_err)?;
        if !head.starts_with(b"\x89PNG\r\n\x1a\n") {
            return Ok(None);
        }
        // The bound `read_image` puts on the file's length, so both paths refuse the same files.
        file_bound(head, Some(Format::Png), path, limits)?.check(length, path)?;
        let (reader, tags) = png_reader(buffered, path, limits, None)?;
        let info = reader.info();
        if info.interlaced {
            return Ok(None);
        }
        let (width, height) = (info.width as usize, info.height as usize);
        let (color, depth) = reader.output_color_type();
        let c = color.samples();
        let extraction = Extraction::new(channel, c).map_err(|e| e.with_path(path))?;
        let sixteen = match depth {
            png::BitDepth::Sixteen => true,
            png::BitDepth::Eight => false,
            other => {
                return Err(unsupported(
                    path,
                    format!("unexpected PNG bit depth {other:?}"),
                ))
            }
        };
        let source = if png_split::splits(info) {
            // The `Reader` has checked the header, the limits and the chunks before the image
            // data; the stages read the file again from its start.
            let expect = info.clone();
            drop(reader);
            let inflate = PngInflate::open(Arc::clone(&file), path, limits, &expect)?;
            let bpp = c * if sixteen { 2 } else { 1 };
            let unfilter = RowUnfilter::new(inflate.row_bytes(), bpp, path);
            PngSource::Split(Box::new(inflate), unfilter)
        } else {
            PngSource::Reader(Box::new(reader))
        };
        Ok(Some(PngHeightRows {
            source,
            file,
            path: path.to_owned(),
            channel,
            limits: *limits,
            samples: SampleRows {
                extraction,
                sixteen,
                wide: vec![0u16; if sixteen { width * c } else { 0 }],
            },
            width,
            height,
            next: 0,
            info: SourceInfo {
                format: Format::Png,
                bits: if sixteen { 16 } else { 8 },
                channels: c,
                tags,
            },
        }))
    }

    /// Texels per row.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows in the map.
    pub fn height(&self) -> usize {
        self.height
    }

    /// What the file is (format, bits, channels, colour tags).
    pub fn info(&self) -> &SourceInfo {
        &self.info
    }

    /// Rows read (or skipped) so far.
    pub fn rows_read(&self) -> usize {
        self.next
    }

    /// Appends the `width` heights of the next row to `out`.
    pub fn read_row(&mut self, out: &mut Vec<f32>) -> Result<()> {
        let row = next_samples(&mut self.source, &mut self.next, self.height, &self.path)?;
        self.samples.extend(row, out);
        Ok(())
    }

    /// Decodes the next row without extracting heights (unfiltering needs every row before it).
    pub fn skip_row(&mut self) -> Result<()> {
        next_samples(&mut self.source, &mut self.next, self.height, &self.path).map(|_| ())
    }

    /// The most bytes the decoder holds besides what [`super::HeightRows::decode_bytes`]
    /// counts for any PNG reader (its row buffers): for a split decode, the rows of the two
    /// stages ([`png_split::RowUnfilter`]) and the filtered rows queued between them when they
    /// run on two threads ([`png_split::QUEUED_MESSAGES`] messages and the two in hand).
    pub(crate) fn split_bytes(&self) -> u64 {
        match &self.source {
            PngSource::Reader(_) => 0,
            PngSource::Split(inflate, _) => {
                let row = inflate.row_bytes() as u64;
                let message = png_split::message_rows(inflate.row_bytes()) as u64 * row;
                (2 * row).saturating_add((png_split::QUEUED_MESSAGES as u64 + 2) * message)
            }
        }
    }

    /// The two stages of a split decode, to run on two threads: the inflating of the filtered
    /// rows (whose `finish` reads the file to its end) and their unfiltering into heights;
    /// `Err(self)` for a file the `png` crate's `Reader` decodes. Call before any row is read.
    pub(crate) fn into_stages(self) -> std::result::Result<(PngInflate, PngRowStage), Box<Self>> {
        match self.source {
            PngSource::Split(inflate, unfilter) if self.next == 0 => Ok((
                *inflate,
                PngRowStage {
                    unfilter,
                    samples: self.samples,
                },
            )),
            source => Err(Box::new(PngHeightRows { source, ..self })),
        }
    }

    /// The heights of rows `rows` (in the file's order), from a second decoder over the same open
    /// file, leaving this one where it is: what `wrap` needs at the top of the map from its bottom
    /// before a top-to-bottom stream gets there. PNG rows can only be reached by inflating and
    /// unfiltering everything before them, so this costs one more decode of the file up to
    /// `rows.end` (the heights of the other rows are not extracted).
    pub fn rows_ahead(&self, rows: std::ops::Range<usize>) -> Result<Vec<f32>> {
        let length = self
            .file
            .metadata()
            .map_err(|source| Error::Io {
                path: self.path.clone(),
                source,
            })?
            .len();
        let mut again = Self::from_shared(
            Arc::clone(&self.file),
            length,
            &self.path,
            self.channel,
            &self.limits,
        )?
        .filter(|a| a.width == self.width && a.height == self.height)
        .ok_or_else(|| unsupported(&self.path, "PNG changed while it was read"))?;
        for _ in 0..rows.start {
            again.skip_row()?;
        }
        let mut out = Vec::with_capacity(rows.len() * self.width);
        for _ in rows {
            again.read_row(&mut out)?;
        }
        Ok(out)
    }

    /// Reads the rest of the file to IEND: the rows not read yet, the last IDAT's CRC, the zlib
    /// Adler-32 and the chunks after the image are verified, as the whole-image decoder does.
    pub fn finish(mut self) -> Result<()> {
        while self.next < self.height {
            self.skip_row()?;
        }
        match self.source {
            PngSource::Reader(mut reader) => reader.finish().map_err(|e| png_error(&self.path, e)),
            PngSource::Split(inflate, _) => inflate.finish(),
        }
    }
}

/// The samples of the next row of `source`, row `*next` of `height`.
fn next_samples<'a>(
    source: &'a mut PngSource,
    next: &mut usize,
    height: usize,
    path: &Path,
) -> Result<&'a [u8]> {
    if *next >= height {
        return Err(unsupported(path, "PNG read past its last row"));
    }
    let row = match source {
        PngSource::Reader(reader) => reader
            .next_row()
            .map_err(|e| png_error(path, e))?
            .ok_or_else(|| unsupported(path, "PNG ends before its last row"))?
            .data(),
        PngSource::Split(inflate, unfilter) => {
            let filtered = inflate.next_row()?;
            unfilter.unfilter(filtered)?
        }
    };
    *next += 1;
    Ok(row)
}

/// The inflating stage of a split PNG decode on a thread of its own: the `height` filtered
/// rows, a few at a time (about 64 KiB a message, [`png_split::message_rows`]), then the end
/// of the file checked (an empty message); a message is the first error. Stops when the
/// receiver is gone. [`ReceivedRows`] is the other end.
pub(crate) fn send_filtered_rows(
    mut inflate: PngInflate,
    height: usize,
    send: std::sync::mpsc::SyncSender<Result<Vec<u8>>>,
) {
    let row_bytes = inflate.row_bytes();
    let per_message = png_split::message_rows(row_bytes);
    let mut left = height;
    while left > 0 {
        let rows = per_message.min(left);
        let mut batch = Vec::with_capacity(rows * row_bytes);
        let mut failed = None;
        for _ in 0..rows {
            match inflate.next_row() {
                Ok(row) => batch.extend_from_slice(row),
                Err(e) => {
                    failed = Some(e);
                    break;
                }
            }
        }
        // The rows before an error go first: the unfiltering stage may find an earlier one.
        if !batch.is_empty() && send.send(Ok(batch)).is_err() {
            return;
        }
        if let Some(e) = failed {
            let _ = send.send(Err(e));
            return;
        }
        left -= rows;
    }
    let _ = send.send(inflate.finish().map(|()| Vec::new()));
}

/// The unfiltering stage of a split PNG decode over the messages of [`send_filtered_rows`]
/// running on another thread: rows of heights read as [`PngHeightRows`] reads them, in order.
pub(crate) struct ReceivedRows {
    stage: PngRowStage,
    filtered: std::sync::mpsc::Receiver<Result<Vec<u8>>>,
    /// The message in hand and where its next row starts.
    batch: Vec<u8>,
    at: usize,
}

/// What a stage sees when the other one ended without a word (it cannot: it always sends its
/// last message or its error first).
fn stage_stopped() -> Error {
    Error::InvalidOption("internal: the inflating stage stopped".into())
}

impl ReceivedRows {
    pub(crate) fn new(
        stage: PngRowStage,
        filtered: std::sync::mpsc::Receiver<Result<Vec<u8>>>,
    ) -> Self {
        ReceivedRows {
            stage,
            filtered,
            batch: Vec::new(),
            at: 0,
        }
    }

    /// Appends the heights of the next row to `out`; the inflating stage's error if it found one
    /// before this row.
    pub(crate) fn read_row(&mut self, out: &mut Vec<f32>) -> Result<()> {
        let (a, b) = self.next_filtered()?;
        self.stage.read_row(&self.batch[a..b], out)
    }

    /// Whether [`Self::read_codes`] gives the rows' 8-bit codes ([`PngRowStage::byte_codes`]).
    pub(crate) fn byte_codes(&self) -> bool {
        self.stage.byte_codes()
    }

    /// The 8-bit codes of the next row into `out` (`width` of them), instead of its heights:
    /// the same as `round(255 h)` of them, without making them.
    pub(crate) fn read_codes(&mut self, out: &mut [u8]) -> Result<()> {
        let (a, b) = self.next_filtered()?;
        self.stage.read_codes(&self.batch[a..b], out)
    }

    /// Where the next filtered row lies in `batch` (the next message when this one is done).
    fn next_filtered(&mut self) -> Result<(usize, usize)> {
        if self.at >= self.batch.len() {
            self.batch = match self.filtered.recv() {
                Ok(Ok(batch)) if !batch.is_empty() => batch,
                Ok(Err(e)) => return Err(e),
                Ok(Ok(_)) | Err(_) => return Err(stage_stopped()),
            };
            self.at = 0;
        }
        let (start, end) = (self.at, self.at + self.stage.row_bytes());
        if end > self.batch.len() {
            return Err(stage_stopped());
        }
        self.at = end;
        Ok((start, end))
    }

    /// The inflating stage's verdict on the rest of the file, after the last row.
    pub(crate) fn finish(self) -> Result<()> {
        self.filtered
            .recv()
            .unwrap_or_else(|_| Err(stage_stopped()))
            .map(|_| ())
    }
}

/// The streaming PNG path of [`read_height`]; `None` when the file is not a non-interlaced PNG.
/// With `inflate_beside`, a PNG decoded in two stages inflates on a thread of its own while
/// this one unfilters ([`read_height_threaded`]).
fn read_png_height_streaming(
    path: &Path,
    channel: HeightChannel,
    limits: &Limits,
    inflate_beside: bool,
) -> Result<Option<(HeightMap, SourceInfo)>> {
    let Some(rows) = PngHeightRows::open(path, channel, limits)? else {
        return Ok(None);
    };
    let (width, height) = (rows.width(), rows.height());
    // The map's f32 heights (the rows are decoded one at a time).
    let size = (width as u64, height as u64);
    limits.check_whole(path, size, 4, 0, "PNG height map")?;
    let info = rows.info().clone();
    let mut data = Vec::with_capacity(width * height);
    let split = match inflate_beside {
        true => rows.into_stages(),
        false => Err(Box::new(rows)),
    };
    match split {
        Ok((inflate, stage)) => std::thread::scope(|scope| {
            let (send, filtered) = std::sync::mpsc::sync_channel(png_split::QUEUED_MESSAGES);
            scope.spawn(move || send_filtered_rows(inflate, height, send));
            // On an error `rows` is dropped on return, and with it the receiver, so the
            // inflating thread ends at its next send and the scope can join it.
            let mut rows = ReceivedRows::new(stage, filtered);
            for _ in 0..height {
                rows.read_row(&mut data)?;
            }
            rows.finish()
        })?,
        Err(mut rows) => {
            for _ in 0..height {
                rows.read_row(&mut data)?;
            }
            rows.finish()?;
        }
    }
    let heights = HeightMap::from_vec(width, height, data)?;
    Ok(Some((heights, info)))
}

/// Reads the height map at `path`. The decoded samples are dropped as soon as the heights are
/// extracted, so only one copy of the map is alive.
///
/// Non-interlaced PNG files, the common case, are streamed: each row is decoded and turned into
/// f32 heights at once, so neither the file nor its integer samples are held in memory (at
/// 4096 x 4096, 16-bit, that saves about 100 MiB of page faults and two passes over the data).
///
/// The f32 heights (4 bytes a texel) count against `limits.max_memory` with the decode's
/// buffers and [`Limits::caller_bytes_per_pixel`], checked from the header before decoding.
pub fn read_height(
    path: &Path,
    channel: HeightChannel,
    limits: &Limits,
) -> Result<(HeightMap, SourceInfo)> {
    read_height_with(path, channel, limits, false)
}

/// [`read_height`] keeping two threads busy: a PNG that [`PngHeightRows`] decodes in two
/// stages inflates on a thread of its own while the caller's unfilters and extracts the
/// heights (about 0.08 s instead of 0.13 to 0.15 s for a 4096 x 4096 16-bit map, README,
/// "8-bit heights: dequantisation"). The same heights, bit for bit, and the same errors; other
/// files read as [`read_height`] reads them. For callers whose next step needs the whole map.
pub fn read_height_threaded(
    path: &Path,
    channel: HeightChannel,
    limits: &Limits,
) -> Result<(HeightMap, SourceInfo)> {
    read_height_with(path, channel, limits, true)
}

fn read_height_with(
    path: &Path,
    channel: HeightChannel,
    limits: &Limits,
    inflate_beside: bool,
) -> Result<(HeightMap, SourceInfo)> {
    if let Some(streamed) = read_png_height_streaming(path, channel, limits, inflate_beside)? {
        return Ok(streamed);
    }
    let image = read_image(path, &limits.with_caller_bytes_per_pixel(4))?;
    let heights = height_from_image(&image, channel).map_err(|e| e.with_path(path))?;
    Ok((heights, image.info()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The codes an 8-bit row gives straight from its bytes are `round(255 h)` of the heights
    /// the same row gives (the contour stage's codes of them), for every byte value, every
    /// channel layout and every channel that is a single one; a mix of channels gives none.
    #[test]
    fn byte_codes_are_the_codes_of_the_heights() {
        let channels = [
            HeightChannel::R,
            HeightChannel::G,
            HeightChannel::B,
            HeightChannel::A,
            HeightChannel::Luma,
            HeightChannel::Avg,
        ];
        for c in 1..=4usize {
            // Every byte value in every channel, the channels' values apart.
            let samples: Vec<u8> = (0..256 * c).map(|i| (i / c + 37 * (i % c)) as u8).collect();
            for channel in channels {
                let Ok(extraction) = Extraction::new(channel, c) else {
                    continue;
                };
                let mut heights = Vec::new();
                extraction.extend_samples(SampleSlice::U8(&samples), &mut heights);
                let mut codes = vec![0u8; 256];
                let single = extraction.codes_of_bytes(&samples, &mut codes);
                assert_eq!(single, extraction.single.is_some(), "{channel} of {c}");
                if single {
                    for (&code, &h) in codes.iter().zip(&heights) {
                        assert_eq!(f32::from(code), (h * 255.0).round(), "{channel} of {c}");
                    }
                }
            }
        }
    }
}
