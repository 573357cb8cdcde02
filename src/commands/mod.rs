//! The commands as library calls: files in, files out, a report back.
//!
//! Each command has one options struct whose `Default` is the command's documented defaults and
//! whose `validate` returns the library's error, and one function that runs it on paths. The
//! `bumpbake` binary parses its flags into these structs (taking every default from them) and
//! prints the report; a batch manifest lowers into the same structs, so a value valid on the
//! command line is valid there, with the same default and the same error.
//!
//! This is the top of the library: it uses every module below it and none uses it.
//!
//! ```no_run
//! use bumpbake::commands::{height2normal, Height2NormalOptions, RunOptions, Strength};
//!
//! let options = Height2NormalOptions {
//!     strength: Strength::Texels(8.0),
//!     ..Height2NormalOptions::default()
//! };
//! let report = height2normal("rock_h.png".as_ref(), "rock_n.png".as_ref(), &options, &RunOptions::default())?;
//! println!("{} x {} with {}", report.width, report.height, report.kernel.filter);
//! # Ok::<(), bumpbake::Error>(())
//! ```

mod check;
mod gpu;
mod height2normal;
mod normal2height;
mod preview;
mod procedural;
mod tradeoff;
mod transcode;

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use crate::codec::{Bits, Channels, Storage};
use crate::error::{Error, Result};
use crate::io::{Limits, OutputFormat, WriteOptions};

pub use check::{check, convention_evidence, CheckList};
pub use gpu::{
    is_texture_output, mips, texture_bytes, write_texture_output, LevelReport, MipsOptions,
    MipsReport, TextureOptions, TextureReport, TEXTURE_BYTES_PER_TEXEL,
};
pub use height2normal::{
    height2normal, height2normal_tuned, write_normal_png, write_normal_png_rgb8, DecodeStage,
    FilterChoice, Height2NormalOptions, Height2NormalReport, StreamTuning, Strength,
};
pub use normal2height::{
    heights_of, normal2height, normalise, read_slopes, Normal2HeightOptions, Normal2HeightReport,
    NORMAL2HEIGHT_BYTES_PER_TEXEL,
};
pub use preview::{preview, PreviewFiles, PreviewOptions, PreviewReport};
pub use procedural::{
    check_procedural, height_output, procedural, ProceduralOptions, ProceduralReport,
};
pub use tradeoff::{
    check_plot_path, tradeoff, tradeoff_filters, tradeoff_inputs, FamilyChoice, InputReport,
    InputRow, InputTradeoffOptions, Progress, TradeoffOptions, TradeoffReport, CODEC_MAX_SIDE,
    INPUT_TRADEOFF_BYTES_PER_TEXEL, MAX_TRADEOFF_SIZE, PARALLAX_MAX_RAYS, PARALLAX_MAX_SIDE,
};
pub use transcode::{
    convert, decode, encode, ConvertOptions, DecodeOptions, EncodeOptions, RepairOptions,
    TranscodeReport,
};

/// Heights in [0, 1] as the samples of a one-channel output: f32 for OpenEXR, else unsigned
/// codes of `bits`, code = floor(clamp(v, 0, 1) (2^bits - 1) + 0.5) (round half up). The
/// product is formed in f64, where it is exact for every f32 `v` (24 + 16 significant bits),
/// so the code is the correctly rounded one; f32 arithmetic would round the product first.
/// `procedural --height-out` and `normal2height` write their heights through this one routine.
fn height_samples(
    values: Vec<f32>,
    width: usize,
    height: usize,
    format: OutputFormat,
    bits: Bits,
) -> crate::image::OutputImage {
    let code = |v: f32, max: f64| (f64::from(v.clamp(0.0, 1.0)) * max + 0.5) as u32;
    let samples = match (format, bits) {
        (OutputFormat::Exr, _) => crate::image::Samples::F32(values),
        (_, Bits::Sixteen) => {
            crate::image::Samples::U16(values.iter().map(|&v| code(v, 65535.0) as u16).collect())
        }
        (_, Bits::Eight) => {
            crate::image::Samples::U8(values.iter().map(|&v| code(v, 255.0) as u8).collect())
        }
    };
    crate::image::OutputImage {
        width,
        height,
        channels: 1,
        samples,
    }
}

/// How a command runs, apart from what it computes: threads, decode limits, writer options.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct RunOptions {
    /// Worker threads; 0 (the default) is one per core. Outputs are identical for every count.
    /// Ignored with [`RunOptions::in_caller_pool`].
    pub threads: usize,
    /// Run on the rayon pool the caller is already running on instead of starting one. The
    /// batch engine runs many files on one pool sized to the cores, so that the threads of
    /// files running at once never add up past the cores (`crate::batch`). Default off.
    pub in_caller_pool: bool,
    /// Memory and pixel limits ([`Limits`]: default a quarter of the physical memory, no pixel
    /// limit), checked from each file's header, or an output's size, before decoding.
    pub limits: Limits,
    /// Writer options (PNG compression).
    pub write: WriteOptions,
}

/// The most worker threads a run starts. More than the machine has cores only adds overhead;
/// a mistyped count in the thousands would spawn that many threads and crawl.
pub const MAX_THREADS: usize = 256;

impl RunOptions {
    /// Checks the options: at most [`MAX_THREADS`] threads.
    pub fn validate(&self) -> Result<()> {
        if self.threads > MAX_THREADS {
            return Err(Error::invalid_value(
                "threads",
                format!(
                    "must be 0 (one per core) to {MAX_THREADS}, got {}",
                    self.threads
                ),
            ));
        }
        Ok(())
    }

    /// The worker threads [`RunOptions::install`] runs on: `threads`, one per core for 0, or the
    /// caller's pool's (when called from inside it).
    pub fn workers(&self) -> usize {
        match (self.in_caller_pool, self.threads) {
            (true, _) => rayon::current_num_threads(),
            (false, 0) => std::thread::available_parallelism().map_or(1, |n| n.get()),
            (false, n) => n,
        }
    }

    /// Runs `work` on a pool of [`RunOptions::threads`] workers, or on the caller's pool with
    /// [`RunOptions::in_caller_pool`].
    pub fn install<T: Send>(&self, work: impl FnOnce() -> Result<T> + Send) -> Result<T> {
        if self.in_caller_pool {
            return work();
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads)
            .build()
            .map_err(|e| {
                Error::InvalidOption(format!("cannot start {} worker threads: {e}", self.threads))
            })?;
        pool.install(work)
    }

    /// Fails when a `width` x `height` output, named `path` in the message, is above the pixel
    /// limit or would take more than `max-memory` at `bytes_per_pixel` (for outputs whose size is
    /// an option, not a file's header; checked before anything is allocated).
    pub fn check_output_size(
        &self,
        path: &Path,
        width: usize,
        height: usize,
        bytes_per_pixel: u64,
    ) -> Result<()> {
        let (width, height) = (width as u64, height as u64);
        self.limits.check_pixels(path, width, height)?;
        let pixels = u128::from(width) * u128::from(height);
        let needed = pixels * u128::from(bytes_per_pixel);
        let what = format!("a {width} x {height} output ({pixels} pixels)");
        self.limits.check_memory(path, needed, what)
    }

    /// These options with `bytes` more for each input pixel on the caller's side
    /// ([`Limits::caller_bytes_per_pixel`]): what a command allocates besides the decoder.
    pub fn with_caller_bytes(&self, bytes: u64) -> RunOptions {
        RunOptions {
            limits: self.limits.with_caller_bytes_per_pixel(bytes),
            ..*self
        }
    }
}

/// Bits and channels of a normal-map output. PNG and TIFF outputs store unorm integers at
/// `bits`; OpenEXR always stores 32-bit floats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct NormalLayout {
    /// Bits per channel of PNG and TIFF outputs. Default 8.
    pub bits: Bits,
    /// x, y, z, or x and y only. Default rgb.
    pub channels: Channels,
}

impl NormalLayout {
    /// The storage of an output at `path` (its extension decides float or unorm).
    pub fn storage(&self, path: &Path) -> Result<Storage> {
        Ok(match OutputFormat::from_path(path)? {
            OutputFormat::Exr => Storage::Float,
            OutputFormat::Png | OutputFormat::Tiff => Storage::Unorm(self.bits),
        })
    }
}

/// A map or picture size: `N` (square) or `WxH`, each side at least 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Size {
    /// Width in texels or pixels.
    pub width: usize,
    /// Height in texels or pixels.
    pub height: usize,
}

impl Size {
    /// A square size.
    pub const fn square(n: usize) -> Size {
        Size {
            width: n,
            height: n,
        }
    }
}

impl FromStr for Size {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Size, String> {
        let side = |t: &str| match t.trim().parse::<usize>() {
            Ok(n) if n >= 1 => Ok(n),
            _ => Err(format!("'{s}' is not a size N or WxH of at least 1")),
        };
        match s.split_once(['x', 'X']) {
            Some((w, h)) => Ok(Size {
                width: side(w)?,
                height: side(h)?,
            }),
            None => Ok(Size::square(side(s)?)),
        }
    }
}

impl fmt::Display for Size {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.width == self.height {
            write!(f, "{}", self.width)
        } else {
            write!(f, "{}x{}", self.width, self.height)
        }
    }
}
