//! Pieces every subcommand shares: threads, limits, output layout, the JSON summary.
//!
//! Every default shown in `--help` is taken from the library's `Default`s, never restated here.

use std::path::Path;
use std::time::Instant;

use bumpbake::commands::{NormalLayout, RunOptions, TextureOptions, TextureReport};
use bumpbake::gpu::Quality;
use bumpbake::io::{ByteSize, ExrCompression, GpuFormat, Limits, PngCompression, WriteOptions};
use bumpbake::{Bits, Channels, EdgeMode};
use clap::Args;

/// Options that control how the work runs.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Worker threads (0 = one per core). The output is identical for every count. From 2 on, a
    /// streamed 16-bit PNG input inflates on one thread more.
    #[arg(long, default_value_t = RunOptions::default().threads)]
    pub threads: usize,
    /// The most memory a run may allocate for images (512M, 4G, ...): each run computes what it
    /// would allocate from the file's header before decoding and refuses more. The default is a
    /// quarter of this machine's physical memory.
    #[arg(long, default_value_t = ByteSize(RunOptions::default().limits.max_memory))]
    pub max_memory: ByteSize,
    /// Also refuse images with more pixels than this, whatever the memory ("off": no such limit).
    #[arg(long, default_value_t = PixelLimit(RunOptions::default().limits.max_pixels))]
    pub max_pixels: PixelLimit,
    /// Print a one-line JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
    /// PNG compression of outputs: fast (quickest, largest), balanced, or high (smallest,
    /// slowest). See the README's Performance section for the measured trade.
    #[arg(long, default_value_t = RunOptions::default().write.png_compression)]
    pub png_compression: PngCompression,
    /// OpenEXR compression of outputs: zip (deflated blocks of 16 lines) or none (quickest,
    /// largest). See the README's "OpenEXR output" for the measured trade.
    #[arg(long, default_value_t = RunOptions::default().write.exr_compression)]
    pub exr_compression: ExrCompression,
}

impl RunArgs {
    /// The library's run options.
    pub fn options(&self) -> RunOptions {
        RunOptions {
            threads: self.threads,
            limits: Limits {
                max_memory: self.max_memory.0,
                max_pixels: self.max_pixels.0,
                ..Limits::default()
            },
            write: WriteOptions {
                png_compression: self.png_compression,
                exr_compression: self.exr_compression,
            },
            in_caller_pool: false,
        }
    }

    /// The library's run options for one file's run; `shared_pool` runs it on the caller's
    /// rayon pool (the batch engine's) instead of starting one.
    pub fn options_on(&self, shared_pool: bool) -> RunOptions {
        RunOptions {
            in_caller_pool: shared_pool,
            ..self.options()
        }
    }
}

/// A pixel count, or `off` (`u64::MAX`, the library's "no limit").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelLimit(pub u64);

impl std::str::FromStr for PixelLimit {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "off" => Ok(PixelLimit(u64::MAX)),
            _ => s
                .parse()
                .map(PixelLimit)
                .map_err(|_| format!("'{s}' is not a pixel count or off")),
        }
    }
}

impl std::fmt::Display for PixelLimit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            u64::MAX => f.write_str("off"),
            n => write!(f, "{n}"),
        }
    }
}

/// Layout of a normal-map output file.
#[derive(Args, Debug, Clone)]
pub struct NormalOutputArgs {
    /// Bits per channel of PNG and TIFF outputs, 8 or 16 (EXR is always 32-bit float).
    #[arg(long, default_value_t = NormalLayout::default().bits)]
    pub bits: Bits,
    /// Channels to store: rgb, or rg for two-channel (BC5-ready) maps. PNG and TIFF have no
    /// two-channel colour type, so rg maps are written there as RGB with blue = 0.
    #[arg(long, default_value_t = NormalLayout::default().channels)]
    pub channels: Channels,
}

impl NormalOutputArgs {
    /// The library's layout.
    pub fn layout(&self) -> NormalLayout {
        NormalLayout {
            bits: self.bits,
            channels: self.channels,
        }
    }
}

/// How `.dds` and `.ktx2` outputs are stored (other outputs ignore these flags).
#[derive(Args, Debug, Clone)]
pub struct TextureArgs {
    /// For .dds/.ktx2 outputs: write the full mip chain to 1 x 1, filtered as vectors and
    /// renormalised (box for even sides, Lanczos-2 for odd ones; docs/gpu.md).
    #[arg(long)]
    pub mips: bool,
    /// GPU format of .dds/.ktx2 outputs: bc5 (x, y; z reconstructed), bc1, bc3n (DXT5nm: x in
    /// alpha, y in green), bc7 (x, y, z; alpha 255 or the length), rg8, rgba8, rg16.
    #[arg(long, default_value_t = TextureOptions::default().format)]
    pub format: GpuFormat,
    /// Block encoder effort for bc5, bc1, bc3n and bc7: fast, balanced or best.
    #[arg(long, default_value_t = TextureOptions::default().quality)]
    pub quality: Quality,
    /// Store each texel's length before renormalisation (the Toksvig factor, 1 = all normals
    /// under it agree) in alpha, for roughness-from-normal-variance shaders (rgba8 and bc7).
    #[arg(long)]
    pub length_to_alpha: bool,
    /// Edge mode of the odd-side mip filter: wrap, clamp or mirror (default: --edge where the
    /// command has one, else wrap).
    #[arg(long)]
    pub mip_edge: Option<EdgeMode>,
    /// height2normal with --mips: bake each level from the height map downsampled with the same
    /// filter (strength scaled to the level) instead of filtering level 0's normals.
    #[arg(long, requires = "mips")]
    pub mip_from_height: bool,
}

impl TextureArgs {
    /// The library's texture options.
    pub fn options(&self) -> TextureOptions {
        TextureOptions {
            mips: self.mips,
            format: self.format,
            quality: self.quality,
            length_to_alpha: self.length_to_alpha,
            mip_edge: self.mip_edge,
            mip_from_height: self.mip_from_height,
        }
    }
}

/// The `texture` JSON object of a `.dds` / `.ktx2` output.
pub fn texture_json(report: &TextureReport) -> serde_json::Value {
    serde_json::json!({
        "container": report.container.name(),
        "format": report.format.name(),
        "quality": report.quality.name(),
        "levels": report.levels.iter().map(|l| serde_json::json!({
            "width": l.width,
            "height": l.height,
            "mean_length": l.mean_length,
        })).collect::<Vec<_>>(),
    })
}

/// A comma-separated list as one flag value (`--sheet-angles 0,45,70`): shown in `--help` the
/// way it is typed, and parsed with the element type's `FromStr`.
#[derive(Clone, Debug, PartialEq)]
pub struct CommaList<T>(pub Vec<T>);

impl<T> std::str::FromStr for CommaList<T>
where
    T: std::str::FromStr,
    T::Err: std::fmt::Display,
{
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        s.split(',')
            .map(|item| {
                let item = item.trim();
                item.parse().map_err(|e| format!("'{item}': {e}"))
            })
            .collect::<Result<_, _>>()
            .map(CommaList)
    }
}

impl<T: std::fmt::Display> std::fmt::Display for CommaList<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let items: Vec<String> = self.0.iter().map(T::to_string).collect();
        f.write_str(&items.join(","))
    }
}

/// The error and its causes, joined by ": ", without repeating a cause already in the message,
/// with the library's option names shown as this tool's flags ([`as_flags`]).
pub fn error_chain(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let part = as_flags(&cause.to_string());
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

/// The library quotes option names in backticks (`` `max-pixels` ``); on the command line they
/// are flags (`--max-pixels`). Backticked text that is not one option name (a command such as
/// `` `bumpbake convert` ``) is kept as it is.
pub fn as_flags(message: &str) -> String {
    let is_option = |t: &str| {
        t.starts_with(|c: char| c.is_ascii_lowercase())
            && t.chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-')
    };
    let mut out = String::with_capacity(message.len() + 8);
    let mut rest = message;
    while let Some(open) = rest.find('`') {
        let Some(len) = rest[open + 1..].find('`') else {
            break;
        };
        let quoted = &rest[open + 1..open + 1 + len];
        out.push_str(&rest[..open]);
        if is_option(quoted) {
            out.push_str("--");
            out.push_str(quoted);
        } else {
            out.push_str(&rest[open..open + len + 2]);
        }
        rest = &rest[open + len + 2..];
    }
    out.push_str(rest);
    out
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
    pub fn print(
        self,
        mut fields: serde_json::Map<String, serde_json::Value>,
    ) -> anyhow::Result<()> {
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
        print_out(format_args!("{}\n", serde_json::Value::Object(fields)))
    }
}

/// Writes `text` to standard output and flushes it. A full disk or a closed pipe there is an
/// error of the run (a message and exit 1), not the panic `print!` makes of it.
pub fn print_out(text: std::fmt::Arguments) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    out.write_fmt(text)
        .and_then(|()| out.flush())
        .map_err(|e| anyhow::anyhow!("cannot write to standard output: {e}"))
}

/// What one file's run produced: the same for the single-file printout and a batch report.
#[derive(Debug, Default)]
pub struct FileReport {
    /// The `--json` object (without `time_ms` and `peak_rss_mib`, which the caller adds).
    pub fields: serde_json::Map<String, serde_json::Value>,
    /// A human-readable report for stdout (`check`).
    pub text: Option<String>,
    /// Warnings for stderr, each naming its file.
    pub warnings: Vec<String>,
    /// Notes for stderr, each naming its file (what the run found: normal2height's range and
    /// curl); a many-file run with `--quiet` leaves them out, warnings never.
    pub notes: Vec<String>,
    /// Set when the run completed but its verdict is a failure (a `check --strict` that
    /// fails): the error message, printed after the report.
    pub failure: Option<String>,
}

/// Runs a single-file command, timed from the start, and prints its report ([`FileReport::print`]).
pub fn run_single(
    json: bool,
    run: impl FnOnce() -> anyhow::Result<FileReport>,
) -> anyhow::Result<()> {
    let summary = Summary::start();
    run()?.print(summary, json)
}

impl FileReport {
    /// The single-file command's output: warnings on stderr, then the JSON summary (with
    /// `--json`) or the text report on stdout, then the failure if any.
    pub fn print(self, summary: Summary, json: bool) -> anyhow::Result<()> {
        for note in &self.notes {
            eprintln!("bumpbake: {note}");
        }
        for warning in &self.warnings {
            eprintln!("bumpbake: warning: {warning}");
        }
        if json {
            summary.print(self.fields)?;
        } else if let Some(text) = &self.text {
            print_out(format_args!("{text}"))?;
        }
        match self.failure {
            Some(failure) => anyhow::bail!(failure),
            None => Ok(()),
        }
    }
}

/// A path as JSON: a string when it is valid UTF-8, else its bytes shown lossily (never a panic).
pub fn path_json(path: &Path) -> serde_json::Value {
    serde_json::Value::String(path.to_string_lossy().into_owned())
}

/// Parses an f32 option, refusing a finite number too large for an f32 (which would otherwise
/// become infinity and be reported as "got inf", a value the user did not type).
pub fn parse_f32(text: &str) -> Result<f32, String> {
    let wide: f64 = text.trim().parse().map_err(|e| format!("{e}"))?;
    let narrow = wide as f32;
    if wide.is_finite() && !narrow.is_finite() {
        return Err(format!(
            "{text} is beyond the largest value this option holds ({:e})",
            f32::MAX
        ));
    }
    Ok(narrow)
}

#[cfg(test)]
mod tests {
    use super::as_flags;

    #[test]
    fn option_names_become_flags_and_other_quotes_stay() {
        assert_eq!(
            as_flags("invalid option: `view-angle` must be below 90 (raise `max-pixels`)"),
            "invalid option: --view-angle must be below 90 (raise --max-pixels)"
        );
        assert_eq!(
            as_flags("use `bumpbake convert` for colour maps"),
            "use `bumpbake convert` for colour maps"
        );
        assert_eq!(as_flags("a lone ` stays"), "a lone ` stays");
    }
}
