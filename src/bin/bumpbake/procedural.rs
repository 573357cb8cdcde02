//! `bumpbake procedural PATTERN`: an analytic pattern's exact normal map (and its height map).

use std::path::{Path, PathBuf};

use bumpbake::image::{OutputImage, Samples};
use bumpbake::io::{self, OutputFormat};
use bumpbake::procedural::{self, Bricks, Bumps, Domes, Noise, Sine};
use bumpbake::{Convention, Pattern, PatternNormals, PatternOptions};
use clap::{Args as ClapArgs, Subcommand};
use serde_json::json;

use crate::common::{NormalOutputArgs, RunArgs, Summary};

#[derive(ClapArgs, Debug)]
#[command(
    subcommand_value_name = "PATTERN",
    subcommand_help_heading = "Patterns"
)]
pub struct Args {
    #[command(subcommand)]
    pub pattern: PatternCmd,
}

/// Options every pattern takes.
#[derive(ClapArgs, Debug)]
pub struct Common {
    /// Normal map to write: .png, .tif/.tiff or .exr (float).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write the height map h in [0, 1]: .png/.tif (16-bit grey) or .exr (float Y).
    /// `height2normal --strength S` on it (S as reported by --json) gives the same normals up to
    /// the stencil's truncation error.
    #[arg(long)]
    pub height_out: Option<PathBuf>,
    /// Map size: N (square) or WxH.
    #[arg(long, default_value = "512", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Rise of the full [0, 1] height range in texels of the output (as in height2normal).
    /// Default: the pattern's natural relief (bumps: the lecture's, B W / (2 D)).
    #[arg(long)]
    pub strength: Option<f64>,
    /// +Y up (opengl: glTF, Blender, Unity) or down (directx: Unreal, 3ds Max).
    #[arg(long, default_value = "opengl", value_parser = parse_convention)]
    pub convention: Convention,
    /// K x K samples per texel, normals summed then normalised (anti-aliases slope discontinuities).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=16))]
    pub supersample: u32,
    #[command(flatten)]
    pub layout: NormalOutputArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

#[derive(Subcommand, Debug)]
pub enum PatternCmd {
    /// The lecture's grid of round bumps: p = fract(D uv) - 0.5, normal (p, 1) / sqrt(|p|^2 + 1) inside |p|^2 < B.
    Bumps {
        /// BumpDensity D: bumps per texture width and height.
        #[arg(long, default_value_t = 16.0)]
        density: f64,
        /// BumpSize B: a bump covers |p|^2 < B (at most 0.5).
        #[arg(long, default_value_t = 0.15)]
        bump_size: f64,
        #[command(flatten)]
        common: Common,
    },
    /// h = (1 + sin(2 pi fx u) sin(2 pi fy v)) / 2.
    Sine {
        /// Periods across the width.
        #[arg(long, default_value_t = 4)]
        fx: u32,
        /// Periods across the height.
        #[arg(long, default_value_t = 4)]
        fy: u32,
        #[command(flatten)]
        common: Common,
    },
    /// A grid of spherical caps.
    Domes {
        #[command(flatten)]
        cap: CapArgs,
        #[command(flatten)]
        common: Common,
    },
    /// A grid of spherical dimples (inverted caps).
    Dimples {
        #[command(flatten)]
        cap: CapArgs,
        #[command(flatten)]
        common: Common,
    },
    /// Running-bond bricks with smoothstep-bevelled mortar.
    Bricks {
        /// Bricks per row across the texture.
        #[arg(long, default_value_t = 4)]
        columns: u32,
        /// Brick rows up the texture (even, so the offset rows tile).
        #[arg(long, default_value_t = 8)]
        rows: u32,
        /// Mortar joint width, as a fraction of the brick height.
        #[arg(long, default_value_t = 0.1)]
        mortar: f64,
        /// Bevel width, as a fraction of the brick height.
        #[arg(long, default_value_t = 0.15)]
        bevel: f64,
        #[command(flatten)]
        common: Common,
    },
    /// Tileable Perlin gradient noise (quintic fade), octaves summed.
    Noise {
        /// Lattice cells across the texture for the first octave.
        #[arg(long, default_value_t = 8)]
        frequency: u32,
        /// Octaves (1 to 16), each twice the frequency of the last.
        #[arg(long, default_value_t = 4)]
        octaves: u32,
        /// Amplitude ratio between octaves.
        #[arg(long, default_value_t = 0.5)]
        gain: f64,
        /// Seed: the same seed gives the same map.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        common: Common,
    },
}

/// Parameters of domes and dimples.
#[derive(ClapArgs, Debug)]
pub struct CapArgs {
    /// Caps per texture width and height.
    #[arg(long, default_value_t = 8.0)]
    density: f64,
    /// Rim radius in cell units (at most 0.5).
    #[arg(long, default_value_t = 0.4)]
    radius: f64,
    /// Sphere radius in cell units (at least --radius).
    #[arg(long, default_value_t = 0.5)]
    sphere_radius: f64,
}

fn parse_convention(s: &str) -> Result<Convention, String> {
    s.parse()
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let dim = |t: &str| -> Result<usize, String> {
        match t.trim().parse::<usize>() {
            Ok(n) if n >= 1 => Ok(n),
            _ => Err(format!("'{t}' is not a size of at least 1 texel")),
        }
    };
    match s.split_once(['x', 'X']) {
        Some((w, h)) => Ok((dim(w)?, dim(h)?)),
        None => {
            let n = dim(s)?;
            Ok((n, n))
        }
    }
}

impl PatternCmd {
    fn split(self) -> (Pattern, Common) {
        let caps = |cap: CapArgs, dimples| Domes {
            density: cap.density,
            radius: cap.radius,
            sphere_radius: cap.sphere_radius,
            dimples,
        };
        match self {
            PatternCmd::Bumps {
                density,
                bump_size,
                common,
            } => (Pattern::Bumps(Bumps { density, bump_size }), common),
            PatternCmd::Sine { fx, fy, common } => (Pattern::Sine(Sine { fx, fy }), common),
            PatternCmd::Domes { cap, common } => (Pattern::Domes(caps(cap, false)), common),
            PatternCmd::Dimples { cap, common } => (Pattern::Domes(caps(cap, true)), common),
            PatternCmd::Bricks {
                columns,
                rows,
                mortar,
                bevel,
                common,
            } => (
                Pattern::Bricks(Bricks {
                    columns,
                    rows,
                    mortar,
                    bevel,
                }),
                common,
            ),
            PatternCmd::Noise {
                frequency,
                octaves,
                gain,
                seed,
                common,
            } => (
                Pattern::Noise(Noise {
                    frequency,
                    octaves,
                    gain,
                    seed,
                }),
                common,
            ),
        }
    }
}

/// True when two output paths name the same file, also before either exists.
fn same_file(a: &Path, b: &Path) -> bool {
    let lexical = |p: &Path| {
        std::path::absolute(p)
            .map(|p| p.components().collect::<PathBuf>())
            .ok()
    };
    let same_name = match (lexical(a), lexical(b)) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    };
    same_name || io::ensure_distinct(a, b).is_err()
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let summary = Summary::start();
    let (pattern, common) = args.pattern.split();
    let (width, height) = common.size;
    let (storage, channels) = common.layout.layout(&common.output)?;
    let height_format = match &common.height_out {
        Some(path) => {
            if same_file(path, &common.output) {
                anyhow::bail!(
                    "{}: --height-out names the same file as the normal map output",
                    path.display()
                );
            }
            Some(OutputFormat::from_path(path)?)
        }
        None => None,
    };
    let pixels = width as u64 * height as u64;
    if pixels > common.run.max_pixels {
        anyhow::bail!(
            "{}: a {width} x {height} map is {pixels} pixels, above the limit of {} (raise it with --max-pixels)",
            common.output.display(),
            common.run.max_pixels
        );
    }
    let options = PatternOptions {
        strength: common.strength,
        convention: common.convention,
        supersample: common.supersample,
    };
    pattern.validate()?;
    options.validate()?;
    let strength = options.strength_for(&pattern, width, height);

    let (image, heights) = common.run.install(|| {
        let source = PatternNormals {
            pattern: &pattern,
            width,
            height,
            options: &options,
        };
        let image = bumpbake::encode_normal_image(&source, storage, channels)?;
        let heights = match height_format {
            Some(format) => {
                let h = procedural::sample_heights(&pattern, width, height)?;
                let samples = match format {
                    OutputFormat::Exr => Samples::F32(h.into_vec()),
                    // 16 bits: 8-bit heights terrace (numerics.md, "Precision traps").
                    OutputFormat::Png | OutputFormat::Tiff => Samples::U16(
                        h.data()
                            .iter()
                            .map(|&x| (x.clamp(0.0, 1.0) * 65535.0 + 0.5) as u16)
                            .collect(),
                    ),
                };
                Some(OutputImage {
                    width,
                    height,
                    channels: 1,
                    samples,
                })
            }
            None => None,
        };
        Ok((image, heights))
    })?;
    io::write_image_with(&image, &common.output, &common.run.write_options())?;
    if let (Some(h), Some(path)) = (&heights, &common.height_out) {
        io::write_image_with(h, path, &common.run.write_options())?;
    }

    if common.run.json {
        let mut fields = serde_json::Map::new();
        fields.insert("command".into(), json!("procedural"));
        fields.insert("pattern".into(), json!(pattern.name()));
        fields.insert("parameters".into(), parameters(&pattern));
        fields.insert("output".into(), json!(common.output));
        fields.insert("height_out".into(), json!(common.height_out));
        fields.insert("width".into(), json!(width));
        fields.insert("height".into(), json!(height));
        fields.insert("strength".into(), json!(strength));
        fields.insert(
            "options".into(),
            json!({
                "convention": options.convention.name(),
                "supersample": options.supersample,
                "bits": image.samples.bits(),
                "channels": image.channels,
            }),
        );
        summary.print(fields);
    }
    Ok(())
}

/// The pattern's parameters as a JSON object, named as on the command line.
fn parameters(pattern: &Pattern) -> serde_json::Value {
    match pattern {
        Pattern::Bumps(b) => json!({"density": b.density, "bump_size": b.bump_size}),
        Pattern::Sine(s) => json!({"fx": s.fx, "fy": s.fy}),
        Pattern::Domes(d) => json!({
            "density": d.density,
            "radius": d.radius,
            "sphere_radius": d.sphere_radius,
        }),
        Pattern::Bricks(b) => json!({
            "columns": b.columns,
            "rows": b.rows,
            "mortar": b.mortar,
            "bevel": b.bevel,
        }),
        Pattern::Noise(n) => json!({
            "frequency": n.frequency,
            "octaves": n.octaves,
            "gain": n.gain,
            "seed": n.seed,
        }),
    }
}
