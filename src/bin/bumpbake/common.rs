//! Pieces every subcommand shares: threads, limits, output layout, the JSON summary.

use std::path::Path;
use std::time::Instant;

use bumpbake::io::{Limits, OutputFormat, PngCompression, WriteOptions};
use bumpbake::{Bits, Channels, Storage};
use clap::{Args, ValueEnum};

/// Options that control how the work runs.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Worker threads (0 = one per core). The output is identical for every count.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Refuse images with more pixels than this (checked from the header, before decoding).
    #[arg(long, default_value_t = Limits::default().max_pixels)]
    pub max_pixels: u64,
    /// Print a one-line JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
    /// PNG compression of outputs: fast (default; quickest, largest), balanced, or high
    /// (smallest, slowest). See the README's Performance section for the measured trade.
    #[arg(long, default_value = "fast", value_parser = parse_png_compression)]
    pub png_compression: PngCompression,
}

fn parse_png_compression(s: &str) -> Result<PngCompression, String> {
    s.parse()
}

impl RunArgs {
    /// The writer options.
    pub fn write_options(&self) -> WriteOptions {
        WriteOptions {
            png_compression: self.png_compression,
        }
    }

    /// The decode limits.
    pub fn limits(&self) -> Limits {
        Limits {
            max_pixels: self.max_pixels,
        }
    }

    /// Runs `work` on a pool of the requested size.
    pub fn install<T: Send>(
        &self,
        work: impl FnOnce() -> anyhow::Result<T> + Send,
    ) -> anyhow::Result<T> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads)
            .build()
            .map_err(|e| anyhow::anyhow!("cannot start {} worker threads: {e}", self.threads))?;
        pool.install(work)
    }
}

/// Bit depth of integer outputs.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum BitsArg {
    #[value(name = "8")]
    Eight,
    #[value(name = "16")]
    Sixteen,
}

/// Stored components.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChannelsArg {
    /// x, y, z.
    Rgb,
    /// x, y (BC5-ready); z is reconstructed by the reader.
    Rg,
}

impl From<BitsArg> for Bits {
    fn from(arg: BitsArg) -> Bits {
        match arg {
            BitsArg::Eight => Bits::Eight,
            BitsArg::Sixteen => Bits::Sixteen,
        }
    }
}

impl From<ChannelsArg> for Channels {
    fn from(arg: ChannelsArg) -> Channels {
        match arg {
            ChannelsArg::Rgb => Channels::Rgb,
            ChannelsArg::Rg => Channels::Rg,
        }
    }
}

/// Layout of a normal-map output file.
#[derive(Args, Debug, Clone)]
pub struct NormalOutputArgs {
    /// Bits per channel of PNG and TIFF outputs (EXR is always 32-bit float).
    #[arg(long, value_enum, default_value = "8")]
    pub bits: BitsArg,
    /// Channels to store: rgb, or rg for two-channel (BC5-ready) maps. PNG and TIFF have no
    /// two-channel colour type, so rg maps are written there as RGB with blue = 0.
    #[arg(long, value_enum, default_value = "rgb")]
    pub channels: ChannelsArg,
}

impl NormalOutputArgs {
    /// The storage and channels for an output at `path`.
    pub fn layout(&self, path: &Path) -> bumpbake::Result<(Storage, Channels)> {
        let storage = match OutputFormat::from_path(path)? {
            OutputFormat::Exr => Storage::Float,
            OutputFormat::Png | OutputFormat::Tiff => Storage::Unorm(self.bits.into()),
        };
        let channels = self.channels.into();
        Ok((storage, channels))
    }
}

/// The error and its causes, joined by ": ", without repeating a cause already in the message.
pub fn error_chain(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

/// Peak resident memory of this process in MiB (Linux `VmHWM`), if known.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Times a run and prints its JSON summary.
pub struct Summary {
    start: Instant,
}

impl Summary {
    pub fn start() -> Summary {
        Summary {
            start: Instant::now(),
        }
    }

    /// Prints `fields` plus `time_ms` and `peak_rss_mib` as one JSON object on stdout.
    pub fn print(self, mut fields: serde_json::Map<String, serde_json::Value>) {
        let ms = self.start.elapsed().as_secs_f64() * 1e3;
        fields.insert(
            "time_ms".into(),
            serde_json::json!((ms * 1000.0).round() / 1000.0),
        );
        if let Some(mib) = peak_rss_mib() {
            fields.insert(
                "peak_rss_mib".into(),
                serde_json::json!((mib * 10.0).round() / 10.0),
            );
        }
        println!("{}", serde_json::Value::Object(fields));
    }
}
