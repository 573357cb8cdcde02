//! `height2normal`: a height map file in, a normal map file out.

use std::fmt;
use std::path::Path;
use std::str::FromStr;
use std::sync::Mutex;

use super::{NormalLayout, RunOptions};
use crate::codec::{encode_normal_image, Bits, Channels, Convention, Storage};
use crate::error::{Error, Result};
use crate::heights::dequantize::{
    dequantize_owned, on_8bit_levels, CodeRule, ContourStage, Decision, Dequantize, LevelsSeen,
    OffCodes, ReadyRows, RowDequantizer, SmoothStage, StartBlock, BAND,
};
use crate::heights::{
    normal_rows_png, png_bytes_per_texel, window_normal_rows_f32, window_normal_rows_png, EdgeMode,
    Filter, HeightToNormals, NormalOptions, RowWindow,
};
use crate::image::SourceInfo;
use crate::image::{check_finite_heights, HeightMap};
use crate::io::WriteOptions;
use crate::io::{self, HeightChannel, OutputFormat};
use crate::tradeoff::{pick_filter, FilterPick};

/// A named filter, or `auto`: chosen from the input's precision once its header is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FilterChoice {
    /// [`Filter::recommended`] for the input's bit depth: central4 for 16-bit and float heights,
    /// sobel for 8-bit (measured in `docs/numerics.md`, "Why auto picks what it picks").
    #[default]
    Auto,
    /// This filter, whatever the input.
    Named(Filter),
}

impl FilterChoice {
    /// The filter for heights of `bits` bits per sample (32: float).
    pub fn resolve(self, bits: u32) -> Filter {
        match self {
            FilterChoice::Auto => Filter::recommended(bits),
            FilterChoice::Named(filter) => filter,
        }
    }
}

impl FromStr for FilterChoice {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if s == "auto" {
            Ok(FilterChoice::Auto)
        } else {
            s.parse().map(FilterChoice::Named)
        }
    }
}

impl fmt::Display for FilterChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FilterChoice::Auto => f.write_str("auto"),
            FilterChoice::Named(filter) => filter.fmt(f),
        }
    }
}

/// How steep the normals are: S in texels directly, or from physical units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Strength {
    /// S: the rise of the full [0, 1] height range, in texels of the output.
    Texels(f32),
    /// A surface `width` wide (world units) whose height range is `height`: S = H * pixels / W,
    /// so the normals do not depend on the map's resolution.
    World {
        /// The height range in world units (at least 0).
        height: f64,
        /// The width the map covers in world units (above 0).
        width: f64,
    },
}

impl Default for Strength {
    fn default() -> Self {
        Strength::Texels(NormalOptions::default().strength)
    }
}

/// Everything `height2normal` takes. `Default` gives the documented defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct Height2NormalOptions {
    /// Derivative stencil. Default [`FilterChoice::Auto`].
    pub filter: FilterChoice,
    /// Steepness. Default 1 texel.
    pub strength: Strength,
    /// The lecture's BumpDensity D. Default 1.
    pub density: f64,
    /// What lies beyond the border. Default wrap.
    pub edge: EdgeMode,
    /// Direction of +Y in the output. Default opengl.
    pub convention: Convention,
    /// Negate X. Default off.
    pub invert_x: bool,
    /// The input is a depth map (lighter is deeper). Default off.
    pub depth: bool,
    /// Which channel of a colour input holds the height. Default luma.
    pub channel: HeightChannel,
    /// Bits and channels of the output. Default 8-bit rgb.
    pub layout: NormalLayout,
    /// Format and mips of `.dds` / `.ktx2` outputs ([`super::TextureOptions`]). Default bc5,
    /// level 0 only.
    pub texture: super::TextureOptions,
    /// Recover a smooth surface from 8-bit codes before differencing. Default
    /// [`Dequantize::Off`]; `auto` is on for 8-bit inputs and 16-bit inputs holding 8-bit levels
    /// only ([`Dequantize::decide`]); a dequantised map takes `central4` under filter `auto`.
    pub dequantize: Dequantize,
    /// With `filter` auto: the error budget in degrees. The fastest filter predicted to stay
    /// under it on a map with the input's measured properties is picked
    /// ([`crate::tradeoff::pick_filter`]; the whole map is read first). Default `None`: auto
    /// picks by bit depth alone ([`FilterChoice::Auto`]).
    pub max_error: Option<f64>,
}

impl Default for Height2NormalOptions {
    /// The kernel's defaults ([`NormalOptions::default`]) with the filter chosen by the input.
    fn default() -> Self {
        let kernel = NormalOptions::default();
        Height2NormalOptions {
            filter: FilterChoice::Auto,
            strength: Strength::Texels(kernel.strength),
            density: kernel.density,
            edge: kernel.edge,
            convention: kernel.convention,
            invert_x: kernel.invert_x,
            depth: kernel.depth,
            channel: HeightChannel::default(),
            layout: NormalLayout::default(),
            texture: super::TextureOptions::default(),
            dequantize: Dequantize::default(),
            max_error: None,
        }
    }
}

impl Height2NormalOptions {
    /// The kernel options for an input of `source_bits` bits per sample, `width` texels wide.
    pub fn kernel(&self, source_bits: u32, width: usize) -> Result<NormalOptions> {
        let strength = match self.strength {
            Strength::Texels(s) => s,
            Strength::World { height, width: w } => {
                NormalOptions::strength_from_world(height, w, width)?
            }
        };
        let options = NormalOptions {
            filter: self.filter.resolve(source_bits),
            strength,
            density: self.density,
            edge: self.edge,
            convention: self.convention,
            invert_x: self.invert_x,
            depth: self.depth,
        };
        options.validate()?;
        Ok(options)
    }

    /// Checks every option that does not depend on the input (strength and density; a world
    /// strength is checked against a 1-texel map, since its scale is linear in the width).
    pub fn validate(&self) -> Result<()> {
        if let Some(deg) = self.max_error {
            if self.filter != FilterChoice::Auto {
                return Err(Error::invalid_value(
                    "max-error",
                    format!(
                        "chooses the filter: it needs `filter` auto, not {}",
                        self.filter
                    ),
                ));
            }
            if !(deg.is_finite() && deg > 0.0 && deg <= 90.0) {
                return Err(Error::invalid_value(
                    "max-error",
                    format!("must be a number of degrees above 0 and at most 90, got {deg}"),
                ));
            }
        }
        self.kernel(32, 1).map(|_| ())
    }

    /// Whether the run must hold the whole map: the spectral filter, or a choice by error
    /// budget (it measures the whole map's spectrum first).
    fn needs_whole_map(&self) -> Option<&'static str> {
        if self.filter == FilterChoice::Named(Filter::Spectral) {
            Some("the spectral filter needs the whole map (its Fourier transforms span every row)")
        } else if self.max_error.is_some() {
            Some("auto with `max-error` measures the whole map's spectrum before choosing")
        } else {
            None
        }
    }
}

/// What a `height2normal` run read and wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Height2NormalReport {
    /// Map width in texels.
    pub width: usize,
    /// Map height in texels.
    pub height: usize,
    /// What the input file was.
    pub source: SourceInfo,
    /// The kernel options used (the filter resolved, the strength in texels).
    pub kernel: NormalOptions,
    /// Bits per stored sample of the output (32: float).
    pub bits: u32,
    /// Channels stored in the output file's samples (2 for rg, 3 for rgb).
    pub channels: usize,
    /// `None` when the run streamed (memory O(width x band)); else why it held the whole map.
    pub not_streamed: Option<&'static str>,
    /// What a `.dds` / `.ktx2` output holds (`None` for other outputs).
    pub texture: Option<super::TextureReport>,
    /// Whether the heights were dequantised, and why.
    pub dequantized: Decision,
    /// The filter auto picked under [`Height2NormalOptions::max_error`], and why.
    pub pick: Option<FilterPick>,
}

/// Reads the height map `input`, computes its normal map and writes it to `output` atomically.
pub fn height2normal(
    input: &Path,
    output: &Path,
    options: &Height2NormalOptions,
    run: &RunOptions,
) -> Result<Height2NormalReport> {
    height2normal_tuned(input, output, options, run, &StreamTuning::default())
}

/// Knobs of the streamed path, for tests. `Default` is what [`height2normal`] uses.
#[doc(hidden)]
#[derive(Clone, Copy, Debug, Default)]
pub struct StreamTuning {
    /// Output rows per band; `None`: about 1 MiB of output ([`png_band_rows`]). The bytes written
    /// do not depend on it, so tests use a few rows to run maps through many bands.
    pub band_rows: Option<usize>,
    /// Where the rows are decoded; `None`: [`DecodeStage::plan`]'s choice. The bytes written do
    /// not depend on it.
    pub decode: Option<DecodeStage>,
    /// Reads the whole map even where the run would stream (the bytes are the same: tests
    /// compare the two paths).
    pub whole: bool,
}

/// What a streamed run does with the heights: dequantise them (by which codes), and what it
/// watches for on the way.
#[derive(Clone, Copy, Debug)]
struct StreamPlan {
    dequantize: Option<CodeRule>,
    watch: Watch,
}

/// What a streamed pass watches the input's codes for, to be redone with another plan if it
/// finds it: the output of a pass that finds it is dropped before it is kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Watch {
    Nothing,
    /// A 16-bit input under `auto`, not dequantised: redone dequantised if every code is on the
    /// 8-bit levels.
    Levels,
    /// A 16-bit input under `on`, dequantised by `round(255 h)`: redone by the shifted codes if
    /// it was widened from 8 bits by a shift ([`LevelsSeen::rule`]).
    Shift,
    /// A 16-bit input under `auto` whose first row is on the 8-bit levels, dequantised from the
    /// start by the codes that row gives (an 8-bit map saved as 16-bit is then read once, not
    /// streamed plain to the end before it is known to want dequantising): redone plain if a
    /// row is off the levels, by the other codes if the map's turn out to be the others.
    OffLevels(CodeRule),
}

impl StreamPlan {
    /// The first pass's plan for an input of `bits` bits a sample under `dequantize`, or why it
    /// does not stream.
    fn for_input(
        dequantize: Dequantize,
        bits: u32,
    ) -> std::result::Result<StreamPlan, &'static str> {
        let plan = |dequantize, watch| Ok(StreamPlan { dequantize, watch });
        match (dequantize, bits) {
            (Dequantize::Off, _) => plan(None, Watch::Nothing),
            (_, ..=8) => plan(Some(CodeRule::Levels), Watch::Nothing),
            // As [`Dequantize::decide`]: only 16-bit maps are checked for the 8-bit levels.
            (Dequantize::Auto, 16) => plan(None, Watch::Levels),
            (Dequantize::Auto, _) => plan(None, Watch::Nothing),
            (Dequantize::On, ..=16) => plan(Some(CodeRule::Levels), Watch::Shift),
            (Dequantize::On, _) => Err(
                "dequantize on a float input needs the whole map (its codes may fall outside 0 to 255)",
            ),
        }
    }
}

/// The codes of an 8-bit map saved as 16-bit ([`LevelsSeen::rule`]) if the first row of the
/// map at `path` is on the 8-bit levels, `None` if it is not (or the file cannot give a row:
/// the pass that reads it says why).
fn first_row_levels(
    path: &Path,
    channel: io::HeightChannel,
    limits: &io::Limits,
) -> Result<Option<CodeRule>> {
    let Ok(mut rows) = io::HeightRows::open_or_why(path, channel, limits)? else {
        return Ok(None);
    };
    let mut row = Vec::new();
    if rows.read_row(&mut row).is_err() {
        return Ok(None);
    }
    let mut seen = LevelsSeen::default();
    seen.see(&row);
    Ok(seen.on_levels().then(|| seen.rule()))
}

/// Why a dequantised stream cannot take a `width` x `height` map with `edge` beyond its border
/// to `target` (it is then read whole), or `None` if it can.
fn dequantized_stream_refusal(
    (width, height): (usize, usize),
    edge: EdgeMode,
    target: StreamTarget,
) -> Option<&'static str> {
    if RowDequantizer::whole_is_smaller(width, height, edge) {
        Some(
            "a dequantised map of this few rows is read whole (its streamed stages would hold \
             more, about 8.6 KiB a column)",
        )
    } else if edge == EdgeMode::Wrap && !matches!(target, StreamTarget::Png(..)) {
        Some(
            "dequantize under wrap streams to PNG only (a TIFF or OpenEXR is written top first, \
             and the first rows' dequantised heights need the last rows)",
        )
    } else {
        None
    }
}

/// How a streamed pass ended.
enum Streamed {
    /// The output is written.
    Kept,
    /// The watch found what it watched for: nothing is written, the map wants a pass
    /// dequantised by these codes (`None`: not dequantised).
    Redo(Option<CodeRule>),
}

/// Where the streamed path decodes its height rows ([`StreamTuning::decode`]).
#[doc(hidden)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeStage {
    /// In the band producer, on the worker that needs the rows: `threads` workers in all.
    Inline,
    /// A thread of its own, a bounded queue ahead of the kernel, beside `threads - 1` workers
    /// (at least 1): `threads` threads in all from 2 threads on.
    Thread,
    /// A thread of its own beside `threads` workers: one thread more than `--threads` (what the
    /// streamed path did first; kept to measure against).
    ThreadBeside,
}

impl DecodeStage {
    /// The stage for `run` and an input of `source_bits` bits a sample, and the run options of
    /// the worker pool beside it, so that `--threads` counts every thread the run keeps busy.
    /// With one thread (and on a caller's pool, whose threads the batch engine already gives to
    /// other files) decoding is inline: a decode thread would be a second core beside the one
    /// worker asked for. From two on, 16-bit and float inputs get a decode thread of its own
    /// beside `threads - 1` workers, so inflating overlaps the kernel and compression; 8-bit
    /// inputs, whose inflating is cheap beside the kernel and the writer, decode inline and keep
    /// every thread a worker. Measured (`scripts/bench-decode-stage.sh` and
    /// `examples/decode_stage.rs`, 4096 x 4096 -> 8-bit PNG, clamp, `--threads 2`, 2 cores with
    /// the machine's other work paused, medians of 7 to 9 interleaved runs; inline / decode
    /// thread beside one worker / beside two workers, three threads): 16-bit noise PNG 0.26 /
    /// 0.20 / 0.21 s; 16-bit sine PNG 0.24 / 0.23 / 0.23 s; 8-bit sine PNG 0.18 / 0.22 /
    /// 0.20 s; 16-bit TIFF 0.25 / 0.25 / 0.23 s. (Before the banded PNG writer filtered on the
    /// workers, under a load of about 5, inline had measured best on 16-bit too: 0.33 against
    /// 0.37 s.)
    ///
    /// A PNG that [`io::PngHeightRows`] decodes in two stages (grey, grey-alpha, RGB or RGBA, 8
    /// or 16 bits, non-interlaced, no tRNS: the `png` crate inflates the filtered rows, bumpbake
    /// unfilters them) runs them on two threads under [`DecodeStage::Thread`]: inflating on a
    /// thread of its own, unfiltering and the height extraction on the decode thread, so
    /// `--threads 2` keeps three threads busy, the inflating one beyond the count. With one
    /// decode thread doing both, the smooth 16-bit map was decode-bound (a profile: 142 ms on
    /// the decode thread against 117 on the worker); split, the three threads take about 55, 50
    /// and 97 ms. Measured with a build that picks each arrangement (`height2normal`, 4096 x 4096
    /// 16-bit sine, clamp, `--threads 2`, 15 interleaved runs under a load of about 3, best run,
    /// which the other work on the machine disturbed least): at strength 1, both stages on the
    /// decode thread 114 ms, on two threads 98, on two threads beside two workers 99, inflating
    /// on its own thread with the unfiltering in the band producer on one worker 126 (two
    /// threads) or two workers 104, the `Reader` on one decode thread (the build before) 137;
    /// at strength 8, two threads beside one worker 103 ms, beside two workers 107, the build
    /// before 136. One thread (and 8-bit inputs) still decode both stages inline.
    ///
    /// `dequantizing` (a streamed dequantiser, [`RowDequantizer`]) takes a decode thread from 2
    /// threads on whatever the input: its contour stage runs there, its smoothing stage on a
    /// pool beside it, and the kernel and encoder on all `threads` workers: the stages' threads
    /// wait on each other at times, and the kernel's band is alone at the end (with the rows
    /// queued to it, [`RowDequantizer::QUEUED_ROWS`]): 8-bit 4096 x 4096 0.163 against 0.165 s
    /// on `threads - 1`, the 16-bit noise map 0.243 against 0.251 s (medians of 15, 2 threads).
    ///
    /// `encoder_bound` (an OpenEXR output: 12 bytes a texel, whose deflating costs several
    /// times the decode, and whose writing alone, uncompressed, is about 0.1 s of the system's
    /// copying at 4096 x 4096) decodes inline too, so that every thread compresses or writes:
    /// measured the same way to `.exr`, ZIP, 16-bit noise 0.51 / 0.83 / 0.54 s, 16-bit sine
    /// 0.25 / 0.32 / 0.30 s; `--exr-compression none` (medians of 7, an untimed `sync` before
    /// each run), 16-bit noise 0.19 / 0.23 s and 16-bit sine 0.18 / 0.22 s inline / thread: with
    /// a decode thread the one worker wrote, laid out and computed every group in turn.
    pub fn plan(
        run: &RunOptions,
        asked: Option<DecodeStage>,
        source_bits: u32,
        encoder_bound: bool,
        dequantizing: bool,
    ) -> (DecodeStage, RunOptions) {
        let threads = run.workers();
        let inline = threads <= 1
            || run.in_caller_pool
            || (!dequantizing && (source_bits <= 8 || encoder_bound));
        let stage = asked.unwrap_or(if inline {
            DecodeStage::Inline
        } else {
            DecodeStage::Thread
        });
        let pool = match stage {
            DecodeStage::Thread if !run.in_caller_pool && !dequantizing => RunOptions {
                threads: (threads - 1).max(1),
                ..*run
            },
            _ => *run,
        };
        (stage, pool)
    }
}

/// Where [`stream`]'s band producer takes its next height row from.
enum RowFeed<'a> {
    /// A decode thread's bounded queue, a row a message (the last, empty, the end of the
    /// file checked), the last one received in `row`.
    Queue {
        receive: std::sync::mpsc::Receiver<Result<Vec<f32>>>,
        row: Vec<f32>,
    },
    /// A dequantised stream's queue, a band of rows a message (`None` the end of the file
    /// checked); `at` rows of `band` given out.
    Bands {
        receive: std::sync::mpsc::Receiver<Result<Option<ReadyRows>>>,
        band: Option<ReadyRows>,
        at: usize,
    },
    /// The reader itself, decoded on the spot: `read` rows of `height` so far; after the last,
    /// one more call checks the end of the file (`finish`) and yields an empty row, as the
    /// queue's last message.
    Inline {
        rows: Option<InlineRows<'a>>,
        read: usize,
        height: usize,
        row: Vec<f32>,
    },
}

/// What [`RowFeed::Inline`] reads: the file's rows, or those rows dequantised.
enum InlineRows<'a> {
    Plain(io::HeightRows),
    Dequantized(Box<Dequantized<'a, io::HeightRows>>),
}

impl DecodedRows for InlineRows<'_> {
    fn read_row(&mut self, out: &mut Vec<f32>) -> Result<()> {
        match self {
            InlineRows::Plain(rows) => rows.read_row(out),
            InlineRows::Dequantized(rows) => rows.read_row(out),
        }
    }
    fn finish(self) -> Result<()> {
        match self {
            InlineRows::Plain(rows) => DecodedRows::finish(rows),
            InlineRows::Dequantized(rows) => (*rows).finish(),
        }
    }
}

impl RowFeed<'_> {
    /// The next row, or `None` after the last: the end of the file checked.
    fn next(&mut self) -> Result<Option<&[f32]>> {
        let stopped = || crate::Error::InvalidOption("internal: the decode stage stopped".into());
        match self {
            RowFeed::Queue { receive, row } => {
                // Rows are never empty (an image has pixels: `Limits::check_pixels`).
                *row = receive.recv().unwrap_or_else(|_| Err(stopped()))?;
                Ok((!row.is_empty()).then_some(row.as_slice()))
            }
            RowFeed::Bands { receive, band, at } => {
                // The next band once this one is given out (an empty one, which the stage does
                // not send, is passed over); `None` is the end.
                while band.as_ref().is_none_or(|b| *at >= b.len()) {
                    *band = receive.recv().unwrap_or_else(|_| Err(stopped()))?;
                    *at = 0;
                    if band.is_none() {
                        return Ok(None);
                    }
                }
                let rows = band.as_ref().ok_or_else(stopped)?;
                *at += 1;
                Ok(Some(rows.row(*at - 1)))
            }
            RowFeed::Inline {
                rows,
                read,
                height,
                row,
            } => {
                if *read < *height {
                    let source = rows.as_mut().ok_or_else(stopped)?;
                    row.clear();
                    source.read_row(row)?;
                    *read += 1;
                    Ok(Some(row))
                } else {
                    rows.take().ok_or_else(stopped)?.finish()?;
                    Ok(None)
                }
            }
        }
    }
}

/// What a dequantised pass's reader watches its rows for ([`Watch::Shift`],
/// [`Watch::OffLevels`]): codes that want another pass.
struct CodeWatch {
    /// The codes the pass dequantises by.
    rule: CodeRule,
    /// Whether the pass needs every code on the 8-bit levels.
    levels: bool,
    /// Set at the end of the file when the map wants another pass: by which codes (`None`: not
    /// dequantised).
    redo: std::sync::Mutex<Option<Option<CodeRule>>>,
}

impl CodeWatch {
    fn new(rule: CodeRule, levels: bool) -> CodeWatch {
        CodeWatch {
            rule,
            levels,
            redo: std::sync::Mutex::new(None),
        }
    }

    /// The pass the map wants instead of this one, from every row's codes, if any.
    fn verdict(&self, seen: &LevelsSeen) -> Option<Option<CodeRule>> {
        if self.levels && !seen.on_levels() {
            Some(None)
        } else if seen.rule() != self.rule {
            Some(Some(seen.rule()))
        } else {
            None
        }
    }
}

/// A reader whose rows are watched ([`CodeWatch`]): if the map turns out to want another pass,
/// the end of the file fails and the watch says which (the caller streams it again).
struct Watched<'a, R> {
    rows: R,
    seen: LevelsSeen,
    watch: Option<&'a CodeWatch>,
}

impl<R: DecodedRows> Watched<'_, R> {
    /// Whether [`Watched::read_codes`] gives the rows' codes: the reader's bytes, for a map
    /// not watched (the shift watch is for 16-bit maps, and reads heights).
    fn byte_codes(&self) -> bool {
        self.watch.is_none() && self.rows.byte_codes()
    }

    /// The next row's 8-bit codes, when [`Watched::byte_codes`].
    fn read_codes(&mut self, out: &mut [u8]) -> Result<()> {
        self.rows.read_codes(out)
    }

    fn read_row(&mut self, input: &mut Vec<f32>) -> Result<()> {
        self.rows.read_row(input)?;
        if self.watch.is_some() {
            self.seen.see(input);
        }
        Ok(())
    }

    fn finish(self) -> Result<()> {
        self.rows.finish()?;
        let Some(watch) = self.watch else {
            return Ok(());
        };
        match watch.verdict(&self.seen) {
            Some(redo) => {
                *watch.redo.lock().unwrap_or_else(|e| e.into_inner()) = Some(redo);
                Err(crate::Error::InvalidOption(
                    "the 16-bit codes want another pass (off the 8-bit levels, or widened by a \
                     shift)"
                        .into(),
                ))
            }
            None => Ok(()),
        }
    }
}

/// A reader's rows through the streamed dequantiser ([`RowDequantizer`]) on one thread: rows
/// `late..height`, then `0..late` (its late rows).
struct Dequantized<'a, R> {
    rows: Watched<'a, R>,
    stage: RowDequantizer,
    input: Vec<f32>,
}

impl<'a, R: DecodedRows> Dequantized<'a, R> {
    fn new(rows: R, stage: RowDequantizer, watch: Option<&'a CodeWatch>) -> Self {
        Dequantized {
            rows: Watched {
                rows,
                seen: LevelsSeen::default(),
                watch,
            },
            stage,
            input: Vec::new(),
        }
    }

    /// The watched reader and the dequantiser's two stages, to run on two threads; itself for
    /// a map the dequantiser takes whole.
    #[allow(clippy::type_complexity)]
    fn into_stages(
        self,
    ) -> std::result::Result<(Watched<'a, R>, ContourStage, SmoothStage), Box<Self>> {
        if !self.stage.streams() {
            return Err(Box::new(self));
        }
        let (contour, smooth) = self.stage.into_stages().expect("a streamed map");
        Ok((self.rows, contour, smooth))
    }
}

impl<R: DecodedRows> DecodedRows for Dequantized<'_, R> {
    fn read_row(&mut self, out: &mut Vec<f32>) -> Result<()> {
        loop {
            if self.stage.pop_into(out) {
                return Ok(());
            }
            self.input.clear();
            self.rows.read_row(&mut self.input)?;
            self.stage.push(&self.input).map_err(off_codes)?;
        }
    }
    fn finish(self) -> Result<()> {
        self.rows.finish()
    }
}

/// [`height2normal`] with the streamed path's knobs.
#[doc(hidden)]
pub fn height2normal_tuned(
    input: &Path,
    output: &Path,
    options: &Height2NormalOptions,
    run: &RunOptions,
    tuning: &StreamTuning,
) -> Result<Height2NormalReport> {
    run.validate()?;
    options.validate()?;
    if super::is_texture_output(output) {
        return texture_run(input, output, options, run);
    }
    let storage = options.layout.storage(output)?;
    let channels = options.layout.channels;
    io::check_output_set(&[("output", output)], &[input])?;
    let format = OutputFormat::from_path(output)?;
    let png = format == OutputFormat::Png;
    // Every layout a PNG or TIFF holds (8/16-bit, rgb and rg) streams, and float OpenEXR.
    let target = match (storage, format) {
        (Storage::Unorm(bits), OutputFormat::Png) => Some(StreamTarget::Png(bits, channels)),
        (Storage::Unorm(bits), OutputFormat::Tiff) => Some(StreamTarget::Tiff(bits, channels)),
        (Storage::Float, OutputFormat::Exr) => Some(StreamTarget::Exr(channels)),
        _ => None,
    };
    let mut not_streamed = if target.is_none() {
        Some("this output layout does not stream")
    } else if options.density != 1.0 {
        Some("density other than 1 needs the whole map (its gradient planes span it)")
    } else {
        options.needs_whole_map()
    };
    if tuning.whole && not_streamed.is_none() {
        not_streamed = Some("the whole map was asked for (StreamTuning::whole)");
    }
    if let (Some(target), true, None, false) = (
        target,
        options.density == 1.0,
        options.needs_whole_map(),
        tuning.whole,
    ) {
        // A second pass when the first finds that the map's codes want another plan (a 16-bit
        // map on the 8-bit levels under `auto`, or one widened by a shift under `on`).
        let mut redo: Option<Option<CodeRule>> = None;
        // Whether a 16-bit map under `auto` may be dequantised from its first pass on
        // ([`Watch::OffLevels`]); not once that pass would exceed the memory budget.
        let mut speculate = true;
        // The second pass opens the file again: it must be the file the first pass read (a
        // file replaced between them would be dequantised by the first one's finding).
        let stamp = |path: &Path| {
            std::fs::metadata(path)
                .map(|m| {
                    #[cfg(unix)]
                    let inode = std::os::unix::fs::MetadataExt::ino(&m);
                    #[cfg(not(unix))]
                    let inode = 0u64;
                    (m.len(), m.modified().ok(), inode)
                })
                .map_err(|source| Error::Io {
                    path: path.to_owned(),
                    source,
                })
        };
        let first = stamp(input)?;
        loop {
            if redo.is_some() && stamp(input)? != first {
                return Err(Error::Io {
                    path: input.to_owned(),
                    source: std::io::Error::other(
                        "the file changed while it was read (its 8-bit levels were found on a \
                         first pass, and the second pass reads it again)",
                    ),
                });
            }
            let opened = io::HeightRows::open_or_why(input, options.channel, &run.limits)?;
            let rows = match opened {
                Ok(rows) => rows,
                Err(why) => {
                    not_streamed = Some(why);
                    break;
                }
            };
            let (width, height) = (rows.width(), rows.height());
            let source = rows.info().clone();
            let plan = match redo {
                Some(dequantize) => Ok(StreamPlan {
                    dequantize,
                    watch: Watch::Nothing,
                }),
                None => StreamPlan::for_input(options.dequantize, source.bits),
            };
            let mut plan = match plan {
                Ok(plan) => plan,
                Err(why) => {
                    not_streamed = Some(why);
                    break;
                }
            };
            // A 16-bit map under `auto` whose first row is on the 8-bit levels is most likely
            // an 8-bit map saved as 16-bit: dequantised from the start (and streamed again
            // plain if a later row is not), where a dequantised stream can take it.
            let refusal = dequantized_stream_refusal((width, height), options.edge, target);
            if plan.watch == Watch::Levels && speculate && refusal.is_none() {
                if let Some(rule) = first_row_levels(input, options.channel, &run.limits)? {
                    plan = StreamPlan {
                        dequantize: Some(rule),
                        watch: Watch::OffLevels(rule),
                    };
                }
            }
            if let (Some(_), Some(why)) = (plan.dequantize, refusal) {
                not_streamed = Some(why);
                break;
            }
            let dequantized = match plan.dequantize {
                Some(_) => options.dequantize.decide(source.bits, || true),
                None => options.dequantize.decide(source.bits, || false),
            };
            let filter_bits = if dequantized.applied { 16 } else { source.bits };
            let kernel = options
                .kernel(filter_bits, width)
                .map_err(|e| e.with_path(input))?;
            let band_rows = tuning
                .band_rows
                .unwrap_or_else(|| target.band_rows(width, height));
            let encoder_bound = matches!(target, StreamTarget::Exr(_));
            let (decode, pool) = DecodeStage::plan(
                run,
                tuning.decode,
                source.bits,
                encoder_bound,
                plan.dequantize.is_some(),
            );
            let shape = (width, height, pool.workers());
            let mut needed =
                stream_bytes(shape, band_rows, &kernel, target).saturating_add(rows.decode_bytes());
            if plan.dequantize.is_some() {
                // The stages, and the rows of output queued from them to the kernel.
                let queued = 4 * width as u64 * RowDequantizer::QUEUED_ROWS.min(height) as u64;
                needed = needed
                    .saturating_add(RowDequantizer::bytes(width, height, kernel.edge))
                    .saturating_add(queued);
            }
            let what = format!(
                "streaming this {width} x {height} {} height map{}",
                source.format.name().to_uppercase(),
                if plan.dequantize.is_some() {
                    ", dequantised"
                } else {
                    ""
                }
            );
            let fits = run.limits.check_memory(input, needed.into(), what);
            if fits.is_err() && matches!(plan.watch, Watch::OffLevels(_)) {
                // The plain pass, which needs less, and dequantises the map only if it is on
                // the levels throughout.
                speculate = false;
                continue;
            }
            fits?;
            let streamed = pool.install(|| {
                stream(
                    rows,
                    &kernel,
                    target,
                    output,
                    &run.write,
                    (band_rows, decode),
                    plan,
                )
            })?;
            match streamed {
                Streamed::Kept => {
                    return Ok(Height2NormalReport {
                        width,
                        height,
                        source,
                        kernel,
                        bits: target.sample_bits(),
                        channels: channel_count(channels),
                        not_streamed: None,
                        dequantized,
                        texture: None,
                        pick: None,
                    });
                }
                Streamed::Redo(dequantize) => redo = Some(dequantize),
            }
        }
    }
    // What the whole-image path allocates besides the heights, a texel: none for the banded
    // PNG writer (density 1, a row-local filter chosen up front); else the output's samples
    // and the encoder's copy of them (and, for OpenEXR, its compressed blocks); and the
    // dequantiser's pyramid or the gradient planes when they are used ([`working_bytes`]).
    let sample_bytes = match storage {
        Storage::Float => 4,
        Storage::Unorm(Bits::Eight) => 1,
        Storage::Unorm(Bits::Sixteen) => 2,
    };
    let banded_png = matches!(target, Some(StreamTarget::Png(..)))
        && options.density == 1.0
        && options.needs_whole_map().is_none();
    let output_bytes = match storage {
        _ if banded_png => 0,
        Storage::Float => 3 * 3 * sample_bytes,
        Storage::Unorm(_) => 2 * 3 * sample_bytes,
    };
    let limits = run
        .limits
        .with_caller_bytes_per_pixel(output_bytes + working_bytes(options));
    let (heights, source, dequantized, kernel, pick) = read_whole(input, options, run, &limits)?;
    let (width, height) = (heights.width(), heights.height());
    let (bits, stored_channels) = match (storage, channels) {
        (Storage::Unorm(bits), _) if png => {
            // The kernel overlaps PNG compression, band by band.
            run.install(|| {
                // The rows a dequantised stream computes last, last too, for a map that would
                // stream: the same bytes (a map read whole for its few rows keeps them in order,
                // compressed).
                let late = if dequantized.applied
                    && !RowDequantizer::whole_is_smaller(width, height, kernel.edge)
                {
                    RowDequantizer::late_rows_for(width, height, kernel.edge)
                } else {
                    0
                };
                write_normal_png(&heights, &kernel, bits, channels, output, &run.write, late)
            })?;
            (sample_bits(bits), channel_count(channels))
        }
        (Storage::Float, _) if exr_bands(output, &kernel)? => {
            // Band by band: the kernel fills a few 16-line blocks, which are compressed in
            // parallel while the map's f32 normals are never held whole.
            let stored = channel_count(channels);
            run.install(|| {
                check_finite_heights(&heights)?;
                io::write_exr_bands(
                    output,
                    (width, height, stored),
                    run.write.exr_compression,
                    |lines, out| {
                        crate::heights::normal_rows_f32(
                            &heights,
                            &kernel,
                            channels,
                            lines.start,
                            out,
                        );
                        Ok(())
                    },
                )
            })?;
            (32, stored)
        }
        _ => {
            let image = run.install(|| {
                let source = HeightToNormals {
                    heights: &heights,
                    options: &kernel,
                };
                encode_normal_image(&source, storage, channels)
            })?;
            drop(heights);
            io::write_image_with(&image, output, &run.write)?;
            (image.samples.bits(), image.channels)
        }
    };
    Ok(Height2NormalReport {
        width,
        height,
        source,
        kernel,
        bits,
        channels: stored_channels,
        not_streamed,
        dequantized,
        texture: None,
        pick,
    })
}

/// A `.dds` / `.ktx2` output: float normals from the whole map, then the shared texture step.
fn texture_run(
    input: &Path,
    output: &Path,
    options: &Height2NormalOptions,
    run: &RunOptions,
) -> Result<Height2NormalReport> {
    options.texture.validate()?;
    io::check_output_set(&[("output", output)], &[input])?;
    let limits = run
        .limits
        .with_caller_bytes_per_pixel(working_bytes(options) + super::TEXTURE_BYTES_PER_TEXEL);
    let (heights, source, dequantized, kernel, pick) = read_whole(input, options, run, &limits)?;
    let (width, height) = (heights.width(), heights.height());
    let normals = || {
        check_finite_heights(&heights)?;
        crate::codec::NormalSource::produce(
            &HeightToNormals {
                heights: &heights,
                options: &kernel,
            },
            |n| n,
        )
    };
    // mip-from-height: level k's heights under the mip filter, its normals from the same kernel
    // with the strength in level-k texels, S w_k / w_0 (the texel is w_0 / w_k times wider).
    let edge = options.texture.mip_edge.unwrap_or(kernel.edge);
    let height_levels = if options.texture.mip_from_height {
        let count = io::mip_sizes(width, height).len();
        crate::gpu::height_chain(&heights, edge, count)?
    } else {
        Vec::new()
    };
    let bake = |k: usize, _: EdgeMode| -> Result<Option<crate::image::Grid<glam::Vec3>>> {
        let Some(level) = height_levels.get(k) else {
            return Ok(None);
        };
        let scaled = NormalOptions {
            strength: kernel.strength * level.width() as f32 / width as f32,
            ..kernel.clone()
        };
        let source = HeightToNormals {
            heights: level,
            options: &scaled,
        };
        crate::codec::NormalSource::produce(&source, |n| n).map(Some)
    };
    let texture = super::gpu::write_baked_texture_output(
        normals,
        output,
        &options.texture,
        kernel.edge,
        bake,
        run,
    )?;
    Ok(Height2NormalReport {
        width,
        height,
        source,
        kernel,
        bits: options.texture.format.bits(),
        channels: options.texture.format.channels(),
        not_streamed: Some("texture outputs filter and encode the whole map"),
        dequantized,
        texture: Some(texture),
        pick,
    })
}

/// The whole height map, dequantised when `options.dequantize` decides so, and the kernel
/// options for it: dequantised heights are smooth, so filter `auto` takes what it takes for
/// 16-bit heights.
///
/// Under filter `auto` with `max_error`, the filter is the one [`pick_filter`] picks for these
/// heights (after dequantising), returned with the pick.
fn read_whole(
    input: &Path,
    options: &Height2NormalOptions,
    run: &RunOptions,
    limits: &io::Limits,
) -> Result<WholeMap> {
    let (heights, source) = if run.workers() >= 2 && !run.in_caller_pool {
        io::read_height_threaded(input, options.channel, limits)?
    } else {
        io::read_height(input, options.channel, limits)?
    };
    let dequantized = options
        .dequantize
        .decide(source.bits, || on_8bit_levels(heights.data()));
    let filter_bits = if dequantized.applied { 16 } else { source.bits };
    let mut kernel = options
        .kernel(filter_bits, heights.width())
        .map_err(|e| e.with_path(input))?;
    let heights = if dequantized.applied {
        // The map is given up: the dequantiser works in its buffer (no second 64 MiB plane
        // at 4096 x 4096).
        run.install(|| Ok(dequantize_owned(heights, kernel.edge)))?
    } else {
        heights
    };
    let pick = match options.max_error {
        Some(deg) if options.filter == FilterChoice::Auto => {
            let pick = run.install(|| {
                pick_filter(&heights, filter_bits, kernel.strength, kernel.edge, deg)
                    .map_err(|e| e.with_path(input))
            })?;
            kernel.filter = pick.filter;
            Some(pick)
        }
        _ => None,
    };
    Ok((heights, source, dequantized, kernel, pick))
}

/// What [`read_whole`] returns: the heights, what the file held, the dequantise decision, the
/// kernel options and the filter picked by error budget.
type WholeMap = (
    HeightMap,
    SourceInfo,
    Decision,
    NormalOptions,
    Option<FilterPick>,
);

/// The bytes a texel a whole-image run may add on top of the heights and the output, counted
/// against `max-memory`: the dequantiser's grids unless dequantize is off (measured at 4096 x
/// 4096: a dequantised run peaks 270 MiB above an undequantised one, 16.9 bytes a texel; 20
/// leaves room), and the spectral filter's planes ([`crate::heights::SPECTRAL_BYTES_PER_TEXEL`])
/// or the spectrum `--max-error` measures ([`crate::tradeoff::SPECTRUM_BYTES_PER_TEXEL`]).
fn working_bytes(options: &Height2NormalOptions) -> u64 {
    let dequantize = match options.dequantize {
        Dequantize::Off => 0,
        Dequantize::Auto | Dequantize::On => 20,
    };
    // Density other than 1 samples two f32 gradient planes of the whole map (measured: 4096 x
    // 4096 to 8-bit PNG at density 2 peaks at 15.6 bytes a texel in all, against the 18
    // counted with the heights and the output's two copies).
    let density = if options.density != 1.0 { 8 } else { 0 };
    // `auto` with `max-error` measures the whole map's spectrum (f64 complex) and may then
    // pick spectral: the larger of the two, which never coexist.
    let spectral = if matches!(options.filter, FilterChoice::Named(f) if f.is_spectral()) {
        crate::heights::SPECTRAL_BYTES_PER_TEXEL
    } else {
        0
    };
    let spectrum = if options.max_error.is_some() {
        crate::tradeoff::SPECTRUM_BYTES_PER_TEXEL.max(crate::heights::SPECTRAL_BYTES_PER_TEXEL)
    } else {
        0
    };
    let spectral = spectral.max(spectrum);
    // The spectral filter's planes include its gradient.
    dequantize + spectral.max(density)
}

/// Computes the 8-bit RGB normal map of `heights` and writes it to the PNG file `path`
/// ([`write_normal_png`] for 8-bit rgb).
pub fn write_normal_png_rgb8(
    heights: &HeightMap,
    options: &NormalOptions,
    path: &std::path::Path,
    write: &WriteOptions,
) -> Result<()> {
    write_normal_png(heights, options, Bits::Eight, Channels::Rgb, path, write, 0)
}

/// Computes the normal map of `heights` in `bits` x `channels` and writes it to the PNG file
/// `path` (atomically, as [`crate::io::write_image`]), overlapping the kernel with PNG encoding:
/// while one band of rows is compressed, the next is computed. PNG encoding is sequential and
/// costs more than the kernel on two cores, so the kernel's time is mostly hidden. The pixels
/// are those of [`encode_normal_image`] written by [`crate::io::write_image`] (a two-channel map
/// widened to RGB with blue 0); the bytes do not depend on the thread count. Density other than
/// 1 and the spectral filter compute the whole map first (their gradient planes span the map).
///
/// `late`: the first rows a stream of these heights gives last (a dequantised stream under
/// `wrap`, [`RowDequantizer::late_rows_for`]; 0 otherwise), so that the file is the one the
/// streamed path writes, byte for byte (those rows and the stencil's are stored uncompressed).
pub fn write_normal_png(
    heights: &HeightMap,
    options: &NormalOptions,
    bits: Bits,
    channels: Channels,
    path: &std::path::Path,
    write: &WriteOptions,
    late: usize,
) -> Result<()> {
    options.validate()?;
    check_finite_heights(heights)?;
    let (width, height) = (heights.width(), heights.height());
    if options.density != 1.0 || options.filter.is_spectral() {
        let source = HeightToNormals { heights, options };
        let image = encode_normal_image(&source, Storage::Unorm(bits), channels)?;
        return crate::io::write_image_with(&image, path, write);
    }
    let layout = io::PngBands {
        width,
        height,
        bits: sample_bits(bits),
        band_rows: png_band_rows(width, height, bits),
        // As the streamed path writes them, so the bytes are the same.
        top_rows_last: RowWindow::rows_computed_last(height, options, late),
    };
    io::write_png_rgb_bands(path, layout, write.png_compression, |rows, out| {
        normal_rows_png(heights, options, bits, channels, rows.start, out);
        Ok(())
    })
}

/// The most bytes the streamed path holds for a `width`-texel map in bands of `band_rows`: the
/// [`RowWindow`] (a band and the stencil's reach above and below it, the kept first rows, at
/// most `2 r + 1`, and the rows the decode stage queues: at most `band_rows (1 + queue) + 4 r + 1`
/// rows of f32, r <= 3), the writer's: for PNG two raw and two filtered bands (3 or 6 bytes a
/// texel, [`png_bytes_per_texel`], and a byte a row) and its first rows (at most r + 1, raw and
/// filtered), for OpenEXR 4 bands of f32 samples and a few blocks a worker (see below), and
/// 4 MiB for the compressor's and the reader's fixed buffers; the reader's own (a
/// PNG's row buffers, a TIFF's strip or row of tiles, an OpenEXR block) are
/// [`io::HeightRows::decode_bytes`].
fn stream_bytes(
    (width, height, workers): (usize, usize, usize),
    band_rows: usize,
    kernel: &NormalOptions,
    target: StreamTarget,
) -> u64 {
    let r = kernel.filter.stencil().row_radius() as u64;
    let (w, h, band) = (width as u64, height as u64, band_rows as u64);
    // The window (its rows and the kept first rows: each at most the map), and the rows queued
    // by the decode stage.
    let queued = (DECODE_QUEUE_BANDS as u64 * band).min(h);
    let window = ((band + 4 * r + 1).min(2 * h) + queued)
        .saturating_mul(w)
        .saturating_mul(4);
    let output = match target {
        StreamTarget::Png(bits, _) => {
            let row_bytes = w.saturating_mul(png_bytes_per_texel(bits) as u64) + 1;
            (4 * band + 2 * (r + 1)).saturating_mul(row_bytes)
        }
        // A strip of about 1 MB (the `tiff` crate's), and its 16-bit samples.
        StreamTarget::Tiff(bits, _) => {
            let row_bytes = w.saturating_mul(png_bytes_per_texel(bits) as u64);
            (2 << 20) + 2 * row_bytes
        }
        // Two groups of samples (one filled while the other is compressed) and two of
        // compressed blocks (one compressed while the other is written; a block is at most as
        // large as its samples: one that does not shrink is stored raw), and per worker 12
        // blocks of 16 lines and 1 MiB: the three buffers of a block being compressed, its
        // stream, zlib-rs's state, and what the allocator keeps of the blocks a thread freed
        // (glibc keeps freed blocks in per-thread arenas: with a fixed mmap threshold the peak
        // stays at 29 to 50 MiB for 1 to 32 threads). Measured, peak RSS against threads: 16-bit
        // 4096 x 4096 noise, ZIP 37 / 44 / 78 / 103 / 114 MiB at 1 / 2 / 8 / 16 / 32 threads,
        // uncompressed 29 / 33 / 61 / 67 at 1 / 2 / 8 / 16; 8192 x 8192, ZIP, 85 to 231 MiB
        // from 4 to 64 threads: at most 6.8 MiB more a thread at 4096 texels a line and 8.5 at
        // 8192, which 12 blocks and 1 MiB (10.4 and 19.9 MiB) bound. Counting 8 blocks in all,
        // as the writer holds them, undercounted from 4 threads on.
        StreamTarget::Exr(channels) => {
            let line = w.saturating_mul(4 * channel_count(channels) as u64);
            let per_worker = (12 * 16 * line).saturating_add(1 << 20);
            (4 * band)
                .saturating_mul(line)
                .saturating_add((workers as u64).saturating_mul(per_worker))
        }
    };
    window.saturating_add(output).saturating_add(4 << 20)
}

/// What a streamed run writes: a PNG or TIFF in one of the layouts they hold, or float
/// OpenEXR.
#[derive(Clone, Copy, Debug)]
enum StreamTarget {
    Png(Bits, Channels),
    Tiff(Bits, Channels),
    Exr(Channels),
}

impl StreamTarget {
    /// Output rows a band: about 1 MiB of PNG output ([`png_band_rows`]); OpenEXR's writer
    /// takes [`io::EXR_BAND_LINES`] lines at a time (its ZIP blocks, several compressed at once).
    fn band_rows(self, width: usize, height: usize) -> usize {
        match self {
            StreamTarget::Png(bits, _) | StreamTarget::Tiff(bits, _) => {
                png_band_rows(width, height, bits)
            }
            StreamTarget::Exr(_) => io::EXR_BAND_LINES.min(height.max(1)),
        }
    }

    /// Bits of a stored sample, as [`Height2NormalReport::bits`] gives them.
    fn sample_bits(self) -> u32 {
        match self {
            StreamTarget::Png(bits, _) | StreamTarget::Tiff(bits, _) => sample_bits(bits),
            StreamTarget::Exr(_) => 32,
        }
    }
}

/// Rows per band of the banded PNG writers: about 1 MiB of output keeps both stages busy without
/// holding the whole map.
fn png_band_rows(width: usize, height: usize, bits: Bits) -> usize {
    ((1 << 20) / (png_bytes_per_texel(bits) * width.max(1))).clamp(1, height.max(1))
}

/// The streamed form of [`write_normal_png`], of TIFF outputs and of the banded OpenEXR output
/// (density 1, a row-local filter): height rows are decoded from `rows` at most
/// [`DECODE_QUEUE_BANDS`] bands ahead of the band of output that needs them, into a
/// [`RowWindow`] that drops them once no later band reads them, so memory is O(width x band)
/// whatever the map's height. Three stages overlap: decoding (inline in the band producer, or a
/// thread of its own feeding a bounded queue: `decode`, [`DecodeStage::plan`]; a PNG decoded in
/// two stages splits that thread in two, inflating feeding unfiltering through a queue of
/// [`io::PNG_QUEUED_MESSAGES`] messages of filtered rows), the kernel and
/// the compression (the worker threads: for PNG the kernel of band k + 1 runs while band k is
/// compressed; OpenEXR compresses a group's blocks on every worker while the next group is
/// computed and the previous one written, `io::write_exr_bands`). The values are those
/// of the whole-image path (the same kernel on the same f32 heights), and so are the bytes.
///
/// `wrap` makes the top rows read the last r rows of the map (r = the stencil's reach, at most
/// 3), which the stream gives last. A PNG takes those output rows after all the others
/// ([`RowWindow::rows_computed_last`], [`io::PngBands::top_rows_last`]), so no row is decoded
/// twice; TIFF strips and OpenEXR blocks are written in line order, so for them those r rows
/// come first from [`io::HeightRows::rows_ahead`] (for a PNG input a second decode of the same
/// open file; a TIFF or OpenEXR input reads just the chunks that hold them).
/// A decode error at any point stops the run with no output file.
///
/// Under `plan.dequantize` the rows go through the streamed dequantiser
/// ([`RowDequantizer`], on the decode thread when there is one): under `wrap` its first rows
/// come last, and the normal rows that read them are computed after all the others (a PNG's
/// first rows, stored uncompressed: the caller streams dequantised `wrap` maps to PNG only).
///
/// Under [`Watch::Levels`] (a 16-bit input under dequantize `auto`) every row is checked for
/// codes off the 8-bit levels; if the map has none, the output is dropped before it is kept and
/// the result is [`Streamed::Redo`]: the caller streams it again, dequantised. Under
/// [`Watch::Shift`] the same if the map turns out widened by a shift, and under
/// [`Watch::OffLevels`] if a row is off the levels (streamed again plain) or the map's codes are
/// the other kind.
fn stream(
    rows: io::HeightRows,
    kernel: &NormalOptions,
    target: StreamTarget,
    output: &Path,
    write: &WriteOptions,
    (band_rows, decode): (usize, DecodeStage),
    plan: StreamPlan,
) -> Result<Streamed> {
    let (width, height) = (rows.width(), rows.height());
    let dequantizer = plan
        .dequantize
        .map(|rule| RowDequantizer::new(width, height, kernel.edge, rule));
    let late = dequantizer.as_ref().map_or(0, RowDequantizer::late_rows);
    let mut window = RowWindow::new(width, height, kernel).with_late_rows(late);
    let watching = plan.watch == Watch::Levels;
    let mut seen = LevelsSeen::default();
    // Set by the last band when [`Watch::Levels`] finds every code on the 8-bit levels, and by
    // the dequantiser's reader when [`Watch::Shift`] or [`Watch::OffLevels`] finds the map
    // wants another pass: at the end check of the file only.
    let on_levels = std::sync::atomic::AtomicBool::new(false);
    let code_watch = match plan.watch {
        Watch::Shift => Some(CodeWatch::new(CodeRule::Levels, false)),
        Watch::OffLevels(rule) => Some(CodeWatch::new(rule, true)),
        Watch::Nothing | Watch::Levels => None,
    };
    let code_watch = code_watch.as_ref();
    if !matches!(target, StreamTarget::Png(..)) {
        let last = window.last_rows();
        if !last.is_empty() {
            let heights = rows.rows_ahead(last)?;
            if watching {
                seen.see(&heights);
            }
            window.set_last_rows(heights);
        }
    }
    std::thread::scope(|scope| {
        // The decode stage ([`DecodeStage`]): in the band producer itself, or a thread of its
        // own ahead of the kernel by at most `DECODE_QUEUE_BANDS` bands of rows (a bounded
        // queue), so inflating overlaps both the kernel and compression. Each message is a row;
        // the last is the end of the file checked (`finish`), or the first error. If the writer
        // stops first, the queue's receiver is dropped and the thread ends at its next send.
        // A dequantised stream runs the dequantiser's two stages on two threads: the contour
        // stage on the decode thread (its blocks into a queue of one), the smoothing stage on a
        // thread of its own feeding the rows' queue (`spawn_dequantized`).
        let feed = if decode == DecodeStage::Inline {
            RowFeed::Inline {
                rows: Some(match dequantizer {
                    Some(stage) => {
                        InlineRows::Dequantized(Box::new(Dequantized::new(rows, stage, code_watch)))
                    }
                    None => InlineRows::Plain(rows),
                }),
                read: 0,
                height,
                row: Vec::with_capacity(width),
            }
        } else {
            let (queue, shape) = (DECODE_QUEUE_BANDS * band_rows, (width, height));
            match split_png(rows) {
                // A PNG decoded in two stages: inflating on a thread of its own, feeding
                // filtered rows to the decode thread, which unfilters them into heights.
                Ok((inflate, stage)) => {
                    let (filtered_send, filtered) =
                        std::sync::mpsc::sync_channel(io::PNG_QUEUED_MESSAGES);
                    scope.spawn(move || io::send_filtered_rows(inflate, height, filtered_send));
                    let rows = io::ReceivedRows::new(stage, filtered);
                    spawn_decode(scope, rows, dequantizer, code_watch, shape, queue)
                }
                // Read by the reader itself (the same call, another reader type).
                Err(rows) => spawn_decode(scope, rows, dequantizer, code_watch, shape, queue),
            }
        };
        let state = Mutex::new((feed, window, seen));
        let ended = || crate::Error::InvalidOption("internal: the rows ended early".into());
        // Brings the window to the rows output rows `band` read, then runs `compute` on it.
        let with_rows = |band: std::ops::Range<usize>, compute: &mut dyn FnMut(&RowWindow)| {
            let mut guard = state.lock().unwrap_or_else(|e| e.into_inner());
            let (feed, window, seen) = &mut *guard;
            window.release(band.clone());
            // Once a band: the count walks the band's rows (a map 1 texel wide has bands of
            // thousands of rows, and a count per row pushed made the run quadratic).
            let needed = window.rows_needed(band.clone());
            while window.pushed() < needed {
                let row = feed.next()?.ok_or_else(ended)?;
                if watching {
                    seen.see(row);
                }
                window.push_row(|v| {
                    v.extend_from_slice(row);
                    Ok::<(), crate::Error>(())
                })?;
            }
            // After the band that ends the map: the rows no band read (none, unless the
            // stencil reads no row below) and the checksums to the end of the file, before
            // the output is kept. Only a PNG's rows computed last follow.
            if band.end == height {
                for _ in window.pushed()..height {
                    let row = feed.next()?.ok_or_else(ended)?;
                    if watching {
                        seen.see(row);
                    }
                    if late > 0 {
                        // Late rows the first rows, computed last, read.
                        window.push_row(|v| {
                            v.extend_from_slice(row);
                            Ok::<(), crate::Error>(())
                        })?;
                    }
                }
                if feed.next()?.is_some() {
                    return Err(ended());
                }
                if watching && seen.on_levels() {
                    // Every code is on the 8-bit levels: not the output `auto` wants. (Set
                    // here only, so that a pass stopped early by an error is not redone by
                    // a rule read from part of the map.)
                    on_levels.store(true, std::sync::atomic::Ordering::Relaxed);
                    return Err(crate::error::Error::InvalidOption(
                        "the 16-bit codes are all on the 8-bit levels".into(),
                    ));
                }
            }
            compute(window);
            Ok(())
        };
        let result = match target {
            StreamTarget::Png(bits, channels) => {
                let layout = io::PngBands {
                    width,
                    height,
                    bits: sample_bits(bits),
                    band_rows,
                    top_rows_last: RowWindow::rows_computed_last(height, kernel, late),
                };
                io::write_png_rgb_bands(output, layout, write.png_compression, |band, out| {
                    let start = band.start;
                    with_rows(band, &mut |window| {
                        window_normal_rows_png(window, kernel, bits, channels, start, out)
                    })
                })
            }
            StreamTarget::Tiff(bits, channels) => {
                let layout = (width, height, sample_bits(bits));
                io::write_tiff_rgb_bands(output, layout, |band, out| {
                    let start = band.start;
                    with_rows(band, &mut |window| {
                        window_normal_rows_png(window, kernel, bits, channels, start, out)
                    })
                })
            }
            StreamTarget::Exr(channels) => {
                let stored = channel_count(channels);
                io::write_exr_bands(
                    output,
                    (width, height, stored),
                    write.exr_compression,
                    |lines, out| {
                        let start = lines.start;
                        with_rows(lines, &mut |window| {
                            window_normal_rows_f32(window, kernel, channels, start, out)
                        })
                    },
                )
            }
        };
        let (_, _, seen) = state.into_inner().unwrap_or_else(|e| e.into_inner());
        match result {
            Err(_) if on_levels.load(std::sync::atomic::Ordering::Relaxed) => {
                Ok(Streamed::Redo(Some(seen.rule())))
            }
            Err(e) => {
                match code_watch.and_then(|w| *w.redo.lock().unwrap_or_else(|p| p.into_inner())) {
                    Some(redo) => Ok(Streamed::Redo(redo)),
                    None => Err(e),
                }
            }
            Ok(()) => Ok(Streamed::Kept),
        }
    })
}

/// The decode thread of [`stream`] over `rows`: the heights a row a message into a queue of
/// `queue` rows, or, under a dequantiser, its contour stage on this thread and its smoothing
/// stage on another, the rows a band a message from there (a map too short for the stages is
/// dequantised whole on this one); the feed the kernel reads them from.
fn spawn_decode<'scope, 'env, 'f, R: DecodedRows + Send + 'scope>(
    scope: &'scope std::thread::Scope<'scope, 'env>,
    rows: R,
    dequantizer: Option<RowDequantizer>,
    code_watch: Option<&'scope CodeWatch>,
    (width, height): (usize, usize),
    queue: usize,
) -> RowFeed<'f> {
    let Some(dq) = dequantizer else {
        return spawn_rows(scope, rows, (width, height), queue);
    };
    let rows = Dequantized::new(rows, dq, code_watch);
    match rows.into_stages() {
        Err(rows) => spawn_rows(scope, *rows, (width, height), queue),
        Ok((rows, contour, smooth)) => {
            // One block in the queue: the smoothing stage works on one while the contour stage
            // finishes the next.
            let (blocks, received) = std::sync::mpsc::sync_channel::<Result<Option<StartBlock>>>(1);
            scope.spawn(move || send_start_blocks(rows, contour, height, blocks));
            // The smoothing stage's bands side by side on as many threads as the run's
            // (beside the workers: the stage is most of a dequantised run's work).
            // A block makes one band ready to smooth and one to solve; only at the map's end
            // (and under wrap, the first rows' late bands) are a few more ready at once, so
            // the pool is capped at 4: more threads would mostly wait.
            let threads = (rayon::current_num_threads() + 1).min(4);
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .ok();
            // A dequantised stream's rows come a block at a time: room for
            // [`RowDequantizer::QUEUED_ROWS`] more lets its stages run on while the kernel
            // works through the last block.
            let bands = (queue + RowDequantizer::QUEUED_ROWS).div_ceil(BAND);
            let (send, receive) = std::sync::mpsc::sync_channel(bands);
            scope.spawn(move || match pool {
                Some(pool) => pool.install(|| send_smoothed_rows(smooth, received, send)),
                None => send_smoothed_rows(smooth, received, send),
            });
            RowFeed::Bands {
                receive,
                band: None,
                at: 0,
            }
        }
    }
}

/// A thread sending the heights of `rows` a row a message into a queue of `queue`, and the feed
/// that reads them.
fn spawn_rows<'scope, 'env, 'f, R: DecodedRows + Send + 'scope>(
    scope: &'scope std::thread::Scope<'scope, 'env>,
    rows: R,
    (width, height): (usize, usize),
    queue: usize,
) -> RowFeed<'f> {
    let (send, receive) = std::sync::mpsc::sync_channel::<Result<Vec<f32>>>(queue);
    scope.spawn(move || send_height_rows(rows, (width, height), send));
    RowFeed::Queue {
        receive,
        row: Vec::new(),
    }
}

/// The smoothing stage over the contour stage's blocks: its rows into `send` a band a message,
/// then the end of the file checked (`None`), or the first error.
fn send_smoothed_rows(
    mut smooth: SmoothStage,
    received: std::sync::mpsc::Receiver<Result<Option<StartBlock>>>,
    send: std::sync::mpsc::SyncSender<Result<Option<ReadyRows>>>,
) {
    for message in received {
        let block = match message {
            Ok(Some(block)) => block,
            Ok(None) => {
                debug_assert!(smooth.done(), "every row came out");
                let _ = send.send(Ok(None));
                return;
            }
            Err(e) => {
                let _ = send.send(Err(e));
                return;
            }
        };
        smooth.push(block);
        while let Some(rows) = smooth.pop_ready() {
            if send.send(Ok(Some(rows))).is_err() {
                return;
            }
        }
    }
}

/// The contour stage over `rows`: its blocks into `blocks`, then the end of the file checked
/// (`Ok(None)`), or the first error.
fn send_start_blocks<R: DecodedRows>(
    mut rows: Watched<'_, R>,
    mut contour: ContourStage,
    height: usize,
    blocks: std::sync::mpsc::SyncSender<Result<Option<StartBlock>>>,
) {
    let mut input = Vec::new();
    // An 8-bit PNG's samples are its codes: no heights made, none coded back.
    let codes = rows.byte_codes() && contour.takes_codes();
    let mut row_codes = vec![0u8; if codes { contour.width() } else { 0 }];
    let mut stopped = false;
    for _ in 0..height {
        let mut send = |block| {
            stopped |= blocks.send(Ok(Some(block))).is_err();
        };
        let pushed = if codes {
            rows.read_codes(&mut row_codes)
                .map(|()| contour.push_codes(&row_codes, &mut send))
        } else {
            input.clear();
            rows.read_row(&mut input)
                .and_then(|()| contour.push(&input, &mut send).map_err(off_codes))
        };
        if let Err(e) = pushed {
            let _ = blocks.send(Err(e));
            return;
        }
        if stopped {
            return;
        }
    }
    let _ = blocks.send(rows.finish().map(|()| None));
}

/// The error of a height the dequantiser cannot code (the streamed path takes integer inputs
/// only, so this is a bug).
fn off_codes(off: OffCodes) -> crate::Error {
    crate::Error::InvalidOption(format!(
        "internal: row {} has a height whose 8-bit code is not 0 to 255",
        off.row
    ))
}

/// The two stages of a PNG decoded in two ([`io::PngHeightRows::into_stages`]); `Err(rows)`
/// for every other reader.
fn split_png(
    rows: io::HeightRows,
) -> std::result::Result<(io::PngInflate, io::PngRowStage), io::HeightRows> {
    match rows {
        io::HeightRows::Png(png) => png.into_stages().map_err(io::HeightRows::Png),
        other => Err(other),
    }
}

/// A reader the decode thread drives: [`io::HeightRows`], or the unfiltering end of a PNG
/// decoded in two stages ([`io::ReceivedRows`]).
trait DecodedRows {
    /// Appends the heights of the next row to `out`.
    fn read_row(&mut self, out: &mut Vec<f32>) -> Result<()>;
    /// Whether [`DecodedRows::read_codes`] gives the rows' 8-bit codes (an 8-bit PNG's rows,
    /// the height one channel).
    fn byte_codes(&self) -> bool {
        false
    }
    /// The 8-bit codes `round(255 h)` of the next row's heights into `out`, when
    /// [`DecodedRows::byte_codes`].
    fn read_codes(&mut self, _out: &mut [u8]) -> Result<()> {
        Err(crate::Error::InvalidOption(
            "internal: codes asked of a reader without them".into(),
        ))
    }
    /// Checks the rest of the file after the last row.
    fn finish(self) -> Result<()>;
}

impl DecodedRows for io::HeightRows {
    fn read_row(&mut self, out: &mut Vec<f32>) -> Result<()> {
        io::HeightRows::read_row(self, out)
    }
    fn finish(self) -> Result<()> {
        io::HeightRows::finish(self)
    }
}

impl DecodedRows for io::ReceivedRows {
    fn read_row(&mut self, out: &mut Vec<f32>) -> Result<()> {
        io::ReceivedRows::read_row(self, out)
    }
    fn byte_codes(&self) -> bool {
        io::ReceivedRows::byte_codes(self)
    }
    fn read_codes(&mut self, out: &mut [u8]) -> Result<()> {
        io::ReceivedRows::read_codes(self, out)
    }
    fn finish(self) -> Result<()> {
        io::ReceivedRows::finish(self)
    }
}

/// The decode thread: sends the `height` rows of `rows` (`width` heights each) on `send`, then
/// the end of the file checked as an empty row; a message is the first error. Stops when the
/// receiver is gone.
fn send_height_rows(
    mut rows: impl DecodedRows,
    (width, height): (usize, usize),
    send: std::sync::mpsc::SyncSender<Result<Vec<f32>>>,
) {
    for _ in 0..height {
        let mut row = Vec::with_capacity(width);
        let read = rows.read_row(&mut row).map(|()| row);
        let failed = read.is_err();
        if send.send(read).is_err() || failed {
            return;
        }
    }
    let _ = send.send(rows.finish().map(|()| Vec::new()));
}

/// Whether the float normals for `output` go through the banded OpenEXR writer: an `.exr` at
/// density 1 with a row-local filter (other densities and the spectral filter need the whole
/// gradient first).
fn exr_bands(output: &Path, kernel: &NormalOptions) -> Result<bool> {
    Ok(OutputFormat::from_path(output)? == OutputFormat::Exr
        && kernel.density == 1.0
        && !kernel.filter.is_spectral())
}

/// The bits of a sample of `bits`, as [`Height2NormalReport::bits`] gives them.
fn sample_bits(bits: Bits) -> u32 {
    match bits {
        Bits::Eight => 8,
        Bits::Sixteen => 16,
    }
}

/// The channels of `channels`, as [`Height2NormalReport::channels`] gives them (an rg map is
/// stored widened in a PNG, but reported as two channels, as the whole-image path reports it).
fn channel_count(channels: Channels) -> usize {
    match channels {
        Channels::Rgb => 3,
        Channels::Rg => 2,
    }
}

/// Bands of rows the decode stage may run ahead of the kernel ([`stream_png`]).
const DECODE_QUEUE_BANDS: usize = 2;
