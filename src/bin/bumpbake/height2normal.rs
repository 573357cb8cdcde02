//! `bumpbake height2normal`: height map in, normal map out.

use std::path::PathBuf;

use bumpbake::commands::{self, FilterChoice, Height2NormalOptions, Strength};
use bumpbake::io::HeightChannel;
use bumpbake::{Convention, EdgeMode, NormalOptions};
use clap::Args as ClapArgs;
use serde_json::json;

use crate::common::{path_json, NormalOutputArgs, RunArgs, Summary};

fn defaults() -> Height2NormalOptions {
    Height2NormalOptions::default()
}

#[derive(ClapArgs, Debug)]
pub struct Args {
    /// Height map: PNG (8/16-bit), TIFF, TGA, JPEG or OpenEXR (Y or RGB). Lighter is higher.
    pub input: PathBuf,
    /// Normal map to write: .png, .tif/.tiff or .exr (float).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Derivative stencil: forward, central, sobel, prewitt, scharr, central4, central6, farid5, or
    /// auto (central4 for 16-bit and float heights, sobel for 8-bit; see docs/numerics.md). Every
    /// one has unit ramp gain, so --strength means the same under each.
    #[arg(long, default_value_t = defaults().filter)]
    pub filter: FilterChoice,
    /// Rise of the full [0, 1] height range, in texels of the output (the default is
    /// `Strength::default()`, the kernel's default strength).
    #[arg(long, allow_negative_numbers = true, default_value_t = NormalOptions::default().strength,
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
    #[command(flatten)]
    pub layout: NormalOutputArgs,
    #[command(flatten)]
    pub run: RunArgs,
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
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let summary = Summary::start();
    let options = args.options();
    let report = commands::height2normal(&args.input, &args.output, &options, &args.run.options())?;
    if args.run.json {
        let kernel = &report.kernel;
        let mut fields = serde_json::Map::new();
        fields.insert("command".into(), json!("height2normal"));
        fields.insert("input".into(), path_json(&args.input));
        fields.insert("output".into(), path_json(&args.output));
        fields.insert("width".into(), json!(report.width));
        fields.insert("height".into(), json!(report.height));
        fields.insert("input_format".into(), json!(report.source.format.name()));
        fields.insert("input_bits".into(), json!(report.source.bits));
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
        summary.print(fields);
    }
    Ok(())
}
