//! `bumpbake height2normal`: height map in, normal map out.

use std::path::PathBuf;

use bumpbake::io::{self, HeightChannel};
use bumpbake::{
    Bits, Channels, Convention, EdgeMode, Filter, HeightToNormals, NormalOptions, Storage,
};
use clap::Args as ClapArgs;
use serde_json::json;

use crate::common::{NormalOutputArgs, RunArgs, Summary};

#[derive(ClapArgs, Debug)]
pub struct Args {
    /// Height map: PNG (8/16-bit), TIFF, TGA, JPEG or OpenEXR (Y or RGB). Lighter is higher.
    pub input: PathBuf,
    /// Normal map to write: .png, .tif/.tiff or .exr (float).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Derivative stencil: forward, central, sobel, prewitt, scharr, central4, central6, farid5, or
    /// auto (central4 for 16-bit and float heights, sobel for 8-bit; see the README). Every one has
    /// unit ramp gain, so --strength means the same under each.
    #[arg(long, default_value = "auto", value_parser = parse_filter)]
    pub filter: FilterChoice,
    /// Rise of the full [0, 1] height range, in texels of the output.
    #[arg(long, default_value_t = 1.0, conflicts_with_all = ["world_height", "world_width"])]
    pub strength: f32,
    /// Height range in world units (with --world-width): strength = H * pixels / W.
    #[arg(long, requires = "world_width")]
    pub world_height: Option<f64>,
    /// Width the map covers in world units (with --world-height).
    #[arg(long, requires = "world_height")]
    pub world_width: Option<f64>,
    /// The lecture's BumpDensity: texture coordinates times D (the map repeats D times, slopes grow by D).
    #[arg(long, default_value_t = 1.0)]
    pub density: f64,
    /// Beyond the border: wrap (tileable), clamp, or mirror.
    #[arg(long, default_value = "wrap", value_parser = parse_edge)]
    pub edge: EdgeMode,
    /// +Y up (opengl: glTF, Blender, Unity) or down (directx: Unreal, 3ds Max).
    #[arg(long, default_value = "opengl", value_parser = parse_convention)]
    pub convention: Convention,
    /// Negate X (NVIDIA Texture Tools style).
    #[arg(long)]
    pub invert_x: bool,
    /// The input is a depth map (lighter is deeper).
    #[arg(long)]
    pub depth: bool,
    /// Channel holding the height in colour inputs: luma (Rec. 709: 0.2126 R + 0.7152 G + 0.0722 B), r, g, b, a, avg.
    #[arg(long, default_value = "luma", value_parser = parse_channel)]
    pub channel: HeightChannel,
    #[command(flatten)]
    pub layout: NormalOutputArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

/// A named filter, or `auto`: chosen from the input's precision once it is decoded.
#[derive(Clone, Copy, Debug)]
pub enum FilterChoice {
    Auto,
    Named(Filter),
}

fn parse_filter(s: &str) -> Result<FilterChoice, String> {
    if s == "auto" {
        Ok(FilterChoice::Auto)
    } else {
        s.parse().map(FilterChoice::Named)
    }
}
fn parse_edge(s: &str) -> Result<EdgeMode, String> {
    s.parse()
}
fn parse_convention(s: &str) -> Result<Convention, String> {
    s.parse()
}
fn parse_channel(s: &str) -> Result<HeightChannel, String> {
    s.parse()
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let summary = Summary::start();
    let (storage, channels) = args.layout.layout(&args.output)?;
    io::ensure_distinct(&args.input, &args.output)?;
    let (heights, source) = io::read_height(&args.input, args.channel, &args.run.limits())?;
    let strength = match (args.world_height, args.world_width) {
        (Some(h), Some(w)) => NormalOptions::strength_from_world(h, w, heights.width())?,
        _ => args.strength,
    };
    let options = NormalOptions {
        filter: match args.filter {
            FilterChoice::Auto => Filter::recommended(source.bits),
            FilterChoice::Named(filter) => filter,
        },
        strength,
        density: args.density,
        edge: args.edge,
        convention: args.convention,
        invert_x: args.invert_x,
        depth: args.depth,
    };
    options.validate()?;
    let (width, height) = (heights.width(), heights.height());
    let png = io::OutputFormat::from_path(&args.output)? == io::OutputFormat::Png;
    let (bits, stored_channels) = match (storage, channels) {
        (Storage::Unorm(Bits::Eight), Channels::Rgb) if png => {
            // The common case: the kernel overlaps PNG compression, band by band.
            args.run.install(|| {
                Ok(bumpbake::write_normal_png_rgb8(
                    &heights,
                    &options,
                    &args.output,
                    &args.run.write_options(),
                )?)
            })?;
            (8, 3)
        }
        _ => {
            let image = args.run.install(|| {
                let source = HeightToNormals {
                    heights: &heights,
                    options: &options,
                };
                Ok(bumpbake::encode_normal_image(&source, storage, channels)?)
            })?;
            drop(heights);
            io::write_image_with(&image, &args.output, &args.run.write_options())?;
            (image.samples.bits(), image.channels)
        }
    };

    if args.run.json {
        let mut fields = serde_json::Map::new();
        fields.insert("command".into(), json!("height2normal"));
        fields.insert("input".into(), json!(args.input));
        fields.insert("output".into(), json!(args.output));
        fields.insert("width".into(), json!(width));
        fields.insert("height".into(), json!(height));
        fields.insert("input_format".into(), json!(source.format.name()));
        fields.insert("input_bits".into(), json!(source.bits));
        fields.insert(
            "options".into(),
            json!({
                "filter": options.filter.name(),
                "strength": options.strength,
                "density": options.density,
                "edge": options.edge.name(),
                "convention": options.convention.name(),
                "invert_x": options.invert_x,
                "depth": options.depth,
                "channel": format!("{:?}", args.channel).to_lowercase(),
                "bits": bits,
                "channels": stored_channels,
            }),
        );
        summary.print(fields);
    }
    Ok(())
}
