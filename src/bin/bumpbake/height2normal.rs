//! `bumpbake height2normal`: height map in, normal map out.

use std::path::{Path, PathBuf};

use bumpbake::commands::{self, FilterChoice, Height2NormalOptions, Strength};
use bumpbake::heights::dequantize::Dequantize;
use bumpbake::io::HeightChannel;
use bumpbake::{Convention, EdgeMode, NormalOptions};
use clap::Args as ClapArgs;
use serde_json::json;

use crate::common::{path_json, texture_json, FileReport, NormalOutputArgs, RunArgs, TextureArgs};
use crate::many::{self, EngineArgs, NamingArgs};

fn defaults() -> Height2NormalOptions {
    Height2NormalOptions::default()
}

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// Height map(s): PNG (8/16-bit), TIFF, TGA, JPEG or OpenEXR (Y or RGB). Lighter is higher.
    /// Several with --out-dir: one normal map each.
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// Normal map to write (one input): .png, .tif/.tiff, .exr (float), or a GPU texture
    /// .dds/.ktx2 (--format, --mips).
    #[arg(short, long, conflicts_with = "out_dir")]
    pub output: Option<PathBuf>,
    /// Derivative filter: forward, central, sobel, prewitt, scharr, central4, central6, farid5,
    /// spectral (Fourier domain: exact on band-limited maps; the whole map in memory), or auto
    /// (central4 for 16-bit and float heights, sobel for 8-bit; see docs/numerics.md). Every one
    /// has unit ramp gain, so --strength means the same under each.
    #[arg(long, default_value_t = defaults().filter)]
    pub filter: FilterChoice,
    /// Rise of the full [0, 1] height range, in texels of the output (the default is
    /// `Strength::default()`, the kernel's default strength).
    #[arg(long, allow_negative_numbers = true, default_value_t = NormalOptions::default().strength,
          value_parser = crate::common::parse_f32,
          conflicts_with_all = ["world_height", "world_width"])]
    pub strength: f32,
    /// Height range in world units (with --world-width): strength = H * pixels / W.
    #[arg(long, requires = "world_width", allow_negative_numbers = true)]
    pub world_height: Option<f64>,
    /// Width the map covers in world units (with --world-height).
    #[arg(long, requires = "world_height", allow_negative_numbers = true)]
    pub world_width: Option<f64>,
    /// The lecture's BumpDensity: texture coordinates times D (the map repeats D times, slopes grow by D).
    #[arg(long, default_value_t = defaults().density, allow_negative_numbers = true)]
    pub density: f64,
    /// Beyond the border: wrap (tileable), clamp, or mirror.
    #[arg(long, default_value_t = defaults().edge)]
    pub edge: EdgeMode,
    /// +Y up (opengl: glTF, Blender, Unity) or down (directx: Unreal, 3ds Max).
    #[arg(long, default_value_t = defaults().convention)]
    pub convention: Convention,
    /// Negate X (NVIDIA Texture Tools style).
    #[arg(long)]
    pub invert_x: bool,
    /// The input is a depth map (lighter is deeper).
    #[arg(long)]
    pub depth: bool,
    /// Channel holding the height in colour inputs: luma (Rec. 709: 0.2126 R + 0.7152 G + 0.0722 B), r, g, b, a, avg.
    #[arg(long, default_value_t = defaults().channel)]
    pub channel: HeightChannel,
    /// Recover a smooth surface from 8-bit heights before differencing, so terraces do not show
    /// as contour bands: auto (on for 8-bit inputs and for 16-bit inputs whose codes are all
    /// multiples of 257 or of 256, i.e. 8-bit maps saved as 16-bit; then filter auto is central4), off,
    /// or on. See docs/numerics.md, "Dequantisation".
    #[arg(long, default_value_t = defaults().dequantize)]
    pub dequantize: Dequantize,
    /// With --filter auto: the error budget in degrees. Picks the fastest filter predicted to stay
    /// under it on a map with the input's measured bit depth, spectral content and steepest
    /// slope (the whole map is read first; see docs/numerics.md, "Choosing by error budget").
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    pub max_error: Option<f64>,
    /// Say on stderr which filter auto picked with --max-error, and the prediction.
    #[arg(long)]
    pub verbose: bool,
    #[command(flatten)]
    pub layout: NormalOutputArgs,
    #[command(flatten)]
    pub texture: TextureArgs,
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub naming: NamingArgs,
    #[command(flatten)]
    pub engine: EngineArgs,
}

impl Args {
    /// The library's options for these flags.
    pub fn options(&self) -> Height2NormalOptions {
        Height2NormalOptions {
            filter: self.filter,
            strength: match (self.world_height, self.world_width) {
                (Some(height), Some(width)) => Strength::World { height, width },
                _ => Strength::Texels(self.strength),
            },
            density: self.density,
            edge: self.edge,
            convention: self.convention,
            invert_x: self.invert_x,
            depth: self.depth,
            channel: self.channel,
            layout: self.layout.layout(),
            texture: self.texture.options(),
            dequantize: self.dequantize,
            max_error: self.max_error,
        }
    }
}

pub fn run(args: Args, matches: &clap::ArgMatches) -> anyhow::Result<()> {
    many::run_one_to_one(
        ("height2normal", "_n"),
        &args,
        (&args.inputs, args.output.as_deref()),
        (&args.naming, &args.engine, &args.run, matches),
        Some("png"),
        execute,
        |a, input, output| crate::Command::Height2normal(a.for_file(input, output)),
    )
}

impl Args {
    /// The single-file form of these arguments for one input and output.
    pub fn for_file(&self, input: &Path, output: Option<&Path>) -> Args {
        Args {
            inputs: vec![input.to_owned()],
            output: output.map(Path::to_owned),
            naming: NamingArgs::default(),
            ..self.clone()
        }
    }
}

/// Runs the single-file form (one input, `-o`); `shared_pool` runs it on the caller's pool.
pub fn execute(args: &Args, shared_pool: bool) -> anyhow::Result<FileReport> {
    let (input, output) = crate::single_paths(&args.inputs, args.output.as_deref())?;
    let options = args.options();
    let run = args.run.options_on(shared_pool);
    let report = commands::height2normal(input, output, &options, &run)?;
    let kernel = &report.kernel;
    let mut fields = serde_json::Map::new();
    fields.insert("command".into(), json!("height2normal"));
    fields.insert("input".into(), path_json(input));
    fields.insert("output".into(), path_json(output));
    fields.insert("width".into(), json!(report.width));
    fields.insert("height".into(), json!(report.height));
    fields.insert("input_format".into(), json!(report.source.format.name()));
    fields.insert("input_bits".into(), json!(report.source.bits));
    fields.insert("streamed".into(), json!(report.not_streamed.is_none()));
    if let Some(why) = report.not_streamed {
        fields.insert("why".into(), json!(why));
    }
    if let Some(pick) = &report.pick {
        let p = &pick.properties;
        let auto = json!({
            "filter": pick.filter.name(),
            "max_error": pick.max_error_deg,
            "predicted_max_error": pick.predicted_max_deg,
            "within_budget": pick.within_budget,
            "references": pick.references,
            "bits": p.bits,
            "spectral_fraction": p.spectral_fraction,
            "steepest_slope": p.steepest_slope,
            "levels_used": p.levels_used,
        });
        if args.verbose {
            eprintln!(
                "bumpbake: {}: auto picked {} (predicted max error {:.4} degrees, budget {}{}); \
                 input: {} bits, {:.1} % of the variance above a quarter of Nyquist, steepest \
                 slope {:.3}; references: {}",
                input.display(),
                pick.filter,
                pick.predicted_max_deg,
                pick.max_error_deg,
                if pick.within_budget {
                    ""
                } else {
                    ", not met by any filter: the most accurate picked"
                },
                p.bits,
                100.0 * p.spectral_fraction,
                p.steepest_slope,
                pick.references.join(", "),
            );
        }
        fields.insert("auto".into(), auto);
    }
    fields.insert(
        "dequantize".into(),
        json!({
            "mode": options.dequantize.name(),
            "applied": report.dequantized.applied,
            "why": report.dequantized.why,
        }),
    );
    fields.insert(
        "options".into(),
        json!({
            "filter": kernel.filter.name(),
            "strength": kernel.strength,
            "density": kernel.density,
            "edge": kernel.edge.name(),
            "convention": kernel.convention.name(),
            "invert_x": kernel.invert_x,
            "depth": kernel.depth,
            "channel": options.channel.name(),
            "bits": report.bits,
            "channels": report.channels,
        }),
    );
    if let Some(texture) = &report.texture {
        fields.insert("texture".into(), texture_json(texture));
    }
    Ok(FileReport {
        fields,
        ..FileReport::default()
    })
}
