//! `bumpbake preview`: a lit, parallax-corrected picture of a texture set.
//!
//! All or nothing: every output path is checked before any rendering (format, directory,
//! distinct from the inputs and from each other, sheet size), every output is rendered and
//! encoded in memory, then all are written to temporary files beside their targets and renamed
//! into place; if a rename fails, the outputs this run already renamed are removed.
//!
//! The error map and the error statistics are measured at pixel centres, whatever --spp.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::bail;
use bumpbake::io::{self, HeightChannel};
use bumpbake::preview::{Light, Shape};
use bumpbake::{
    Convention, Filter, HeightField, Method, NormalOptions, ParallaxOptions, Scene, Textures, Vec3,
};
use clap::Args as ClapArgs;
use serde_json::json;

use crate::common::{RunArgs, Summary};

#[derive(ClapArgs, Debug)]
pub struct Args {
    /// Picture to write (.png, 8-bit sRGB).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Height map (lighter is higher; see --depth). Without it the surface is flat.
    #[arg(long)]
    pub height: Option<PathBuf>,
    /// Tangent-space normal map (linear). Without it, computed from --height with height2normal's
    /// kernel (--filter, --strength).
    #[arg(long)]
    pub normal: Option<PathBuf>,
    /// Colour map (sRGB). Without it, a neutral checker.
    #[arg(long)]
    pub color: Option<PathBuf>,
    /// Green convention of --normal: opengl (+Y up) or directx (+Y down).
    #[arg(long, default_value = "opengl", value_parser = parse_convention)]
    pub convention: Convention,
    /// Surface: plane (tiled, infinite) or sphere (UV sphere, per-pixel TBN).
    #[arg(long, default_value = "plane", value_parser = parse_shape)]
    pub shape: Shape,
    /// Vertical field of view, degrees.
    #[arg(long, default_value_t = 45.0)]
    pub fov: f64,
    /// Texture repeats across the view (plane) or per latitude span (sphere).
    #[arg(long, default_value_t = 1.0)]
    pub tiles: f32,
    /// Camera angle from the surface normal, degrees (0 to 89.99).
    #[arg(long, default_value_t = 45.0, allow_negative_numbers = true)]
    pub view_angle: f64,
    /// Camera azimuth, degrees counterclockwise from +u (270: the eye below the picture).
    #[arg(long, default_value_t = 270.0, allow_negative_numbers = true)]
    pub view_azimuth: f64,
    /// Picture size: N (square) or WxH.
    #[arg(long, default_value = "1024", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Directional light: angle from the normal, degrees.
    #[arg(long, default_value_t = 45.0, allow_negative_numbers = true)]
    pub light_angle: f64,
    /// Directional light: azimuth, degrees counterclockwise from +u (135: upper left).
    #[arg(long, default_value_t = 135.0, allow_negative_numbers = true)]
    pub light_azimuth: f64,
    /// Point light at world position X,Y,Z instead of the directional light.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub light_point: Option<Vec3>,
    /// Ambient term.
    #[arg(long, default_value_t = 0.1)]
    pub ambient: f32,
    /// Blinn-Phong specular weight.
    #[arg(long, default_value_t = 0.2)]
    pub specular: f32,
    /// Blinn-Phong exponent.
    #[arg(long, default_value_t = 32.0)]
    pub shininess: f32,
    /// Method: none, parallax, offset-limited, steep, pom, relief, exact.
    #[arg(long, default_value = "pom", value_parser = parse_method)]
    pub method: Method,
    /// Scale of h_sb = scale * h - bias, texture-coordinate units (relief thickness / texture size).
    #[arg(long, default_value_t = 0.05)]
    pub scale: f32,
    /// Bias of h_sb = scale * h - bias: positive lowers the surface. Default scale / 2 (the relief
    /// centred on the polygon).
    #[arg(long, allow_negative_numbers = true)]
    pub bias: Option<f32>,
    /// The height map is a depth map (h = 1 - value).
    #[arg(long)]
    pub depth: bool,
    /// Fixed number of linear steps (sets --samples-min and --samples-max).
    #[arg(long, conflicts_with_all = ["samples_min", "samples_max"])]
    pub samples: Option<u32>,
    /// Linear steps at normal view; the count grows as mix(max, min, V.z) toward grazing.
    #[arg(long, default_value_t = 8)]
    pub samples_min: u32,
    /// Linear steps at grazing view.
    #[arg(long, default_value_t = 32)]
    pub samples_max: u32,
    /// Binary refinement steps of relief.
    #[arg(long, default_value_t = 6)]
    pub refine: u32,
    /// Self-shadowing by a march toward the light (exact under --method exact).
    #[arg(long)]
    pub shadows: bool,
    /// Samples per pixel (anti-aliasing of the picture and sheet only: the error map and the error
    /// statistics are measured at pixel centres).
    #[arg(long, default_value_t = 1)]
    pub spp: u32,
    /// Derivative stencil for a normal map computed from --height.
    #[arg(long, default_value = "central4", value_parser = parse_filter)]
    pub filter: Filter,
    /// Strength of a normal map computed from --height (default: scale x map width, so the
    /// shading matches the parallax geometry).
    #[arg(long)]
    pub strength: Option<f32>,
    /// Edge mode of a normal map computed from --height: wrap (default, as the preview samples
    /// textures), clamp or mirror.
    #[arg(long, default_value = "wrap", value_parser = parse_edge)]
    pub edge: bumpbake::EdgeMode,
    /// Channel holding the height in colour height maps: luma, r, g, b, a, avg.
    #[arg(long, default_value = "luma", value_parser = parse_channel)]
    pub channel: HeightChannel,
    /// Also write a labelled contact sheet here: methods in columns, view angles in rows.
    #[arg(long)]
    pub sheet: Option<PathBuf>,
    /// View angles of the sheet's rows, degrees.
    #[arg(long, value_delimiter = ',', default_value = "0,45,70,85")]
    pub sheet_angles: Vec<f64>,
    /// Methods of the sheet's columns.
    #[arg(long, value_delimiter = ',', value_parser = parse_method,
          default_value = "none,parallax,offset-limited,steep,pom,relief,exact")]
    pub sheet_methods: Vec<Method>,
    /// Side of one sheet cell, pixels.
    #[arg(long, default_value_t = 256)]
    pub cell: usize,
    /// Also write a heat map of the texture-coordinate error against exact (texels, log scale from
    /// 0.01 to the next power of ten above the largest error), with a legend. Measured at pixel
    /// centres, not averaged over --spp.
    #[arg(long)]
    pub error_out: Option<PathBuf>,
    #[command(flatten)]
    pub run: RunArgs,
}

fn parse_convention(s: &str) -> Result<Convention, String> {
    s.parse()
}
fn parse_shape(s: &str) -> Result<Shape, String> {
    s.parse()
}
fn parse_method(s: &str) -> Result<Method, String> {
    s.parse()
}
fn parse_edge(s: &str) -> Result<bumpbake::EdgeMode, String> {
    s.parse()
}

fn parse_filter(s: &str) -> Result<Filter, String> {
    s.parse()
}
fn parse_channel(s: &str) -> Result<HeightChannel, String> {
    s.parse()
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let side = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|_| format!("'{s}' is not N or WxH"))
    };
    match s.split_once(['x', 'X']) {
        Some((w, h)) => Ok((side(w)?, side(h)?)),
        None => {
            let n = side(s)?;
            Ok((n, n))
        }
    }
}

fn parse_vec3(s: &str) -> Result<Vec3, String> {
    let parts: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{s}' is not X,Y,Z"))?;
    match parts[..] {
        [x, y, z] => Ok(Vec3::new(x, y, z)),
        _ => Err(format!("'{s}' is not X,Y,Z")),
    }
}

fn check_output(path: &Path, inputs: &[&Option<PathBuf>]) -> anyhow::Result<()> {
    if bumpbake::io::OutputFormat::from_path(path)? == bumpbake::io::OutputFormat::Exr {
        bail!(
            "{}: previews are 8-bit sRGB pictures; write .png or .tif",
            path.display()
        );
    }
    for input in inputs.iter().copied().flatten() {
        io::ensure_distinct(input, path)?;
    }
    Ok(())
}

/// The directory an output is written in.
fn output_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    }
}

/// Checks every output before any work: format, existing directory, distinct from the inputs and
/// from each other (compared as canonical directory + file name, since the files need not exist).
fn check_outputs(outputs: &[(&str, &Path)], inputs: &[&Option<PathBuf>]) -> anyhow::Result<()> {
    let mut seen: Vec<(&str, &Path, PathBuf)> = Vec::new();
    for &(flag, path) in outputs {
        check_output(path, inputs)?;
        let dir = output_dir(path);
        if !dir.is_dir() {
            bail!(
                "{}: {flag}: directory {} does not exist",
                path.display(),
                dir.display()
            );
        }
        let Some(name) = path.file_name() else {
            bail!("{}: {flag}: not a file name", path.display());
        };
        let key = std::fs::canonicalize(&dir)
            .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?
            .join(name);
        if let Some((other, other_path, _)) = seen.iter().find(|(_, _, k)| *k == key) {
            bail!(
                "{}: {flag} and {other} ({}) name the same file",
                path.display(),
                other_path.display()
            );
        }
        seen.push((flag, path, key));
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let summary = Summary::start();
    if args.output.is_none() && args.sheet.is_none() && args.error_out.is_none() {
        bail!("nothing to write: give -o/--output, --sheet or --error-out");
    }
    let inputs = [&args.height, &args.normal, &args.color];
    let outputs: Vec<(&str, &Path)> = [
        ("-o/--output", &args.output),
        ("--error-out", &args.error_out),
        ("--sheet", &args.sheet),
    ]
    .into_iter()
    .filter_map(|(flag, p)| p.as_deref().map(|p| (flag, p)))
    .collect();
    check_outputs(&outputs, &inputs)?;
    let (samples_min, samples_max) = match args.samples {
        Some(n) => (n, n),
        None => (args.samples_min, args.samples_max),
    };
    let parallax = ParallaxOptions {
        method: args.method,
        scale: args.scale,
        bias: args.bias.unwrap_or(args.scale * 0.5),
        samples_min,
        samples_max,
        refine: args.refine,
    };
    let light = match args.light_point {
        Some(p) => Light::Point(p),
        None => Light::Directional(bumpbake::preview::direction_from_angles(
            args.light_angle,
            args.light_azimuth,
        )),
    };
    let scene = Scene {
        shape: args.shape,
        tiles: args.tiles,
        fov_deg: args.fov,
        view_angle_deg: args.view_angle,
        view_azimuth_deg: args.view_azimuth,
        width: args.size.0,
        height: args.size.1,
        light,
        ambient: args.ambient,
        specular: args.specular,
        shininess: args.shininess,
        spp: args.spp,
        shadows: args.shadows,
        parallax,
        ..Scene::default()
    };
    scene.validate()?;
    let pixels = scene.width as u64 * scene.height as u64;
    if pixels > args.run.max_pixels {
        bail!(
            "--size {} x {} is {pixels} pixels, above the limit of {} (raise it with --max-pixels)",
            scene.width,
            scene.height,
            args.run.max_pixels
        );
    }
    if args.sheet.is_some() {
        if !(1..=1024).contains(&args.cell) {
            bail!("--cell must be 1 to 1024 pixels, got {}", args.cell);
        }
        if let Some(a) = args
            .sheet_angles
            .iter()
            .find(|a| !(0.0..=bumpbake::preview::MAX_VIEW_ANGLE).contains(*a))
        {
            bail!(
                "--sheet-angles: {a} is outside 0..={} degrees",
                bumpbake::preview::MAX_VIEW_ANGLE
            );
        }
        // The cells alone, before anything is allocated (u128: no overflow for any list length).
        let (angles, methods) = (args.sheet_angles.len(), args.sheet_methods.len());
        let cells = angles as u128 * methods as u128 * (args.cell as u128).pow(2);
        if cells > u128::from(args.run.max_pixels) {
            bail!(
                "--sheet: {angles} angles x {methods} methods x {c} x {c} pixels is {cells} pixels, \
                 above the limit of {} (raise it with --max-pixels)",
                args.run.max_pixels,
                c = args.cell
            );
        }
    }

    let limits = args.run.limits();
    let heights = match &args.height {
        Some(path) => Some(io::read_height(path, args.channel, &limits)?.0),
        None => None,
    };
    let normal = match (&args.normal, &heights) {
        (Some(path), _) => {
            let image = io::read_image(path, &limits)?;
            bumpbake::preview::normal_texture(&image, args.convention)
                .map_err(|e| e.with_path(path))?
        }
        (None, Some(h)) => {
            let options = NormalOptions {
                filter: args.filter,
                strength: args.strength.unwrap_or(args.scale * h.width() as f32),
                edge: args.edge,
                depth: args.depth,
                ..NormalOptions::default()
            };
            let path = args.height.as_deref().unwrap_or(Path::new(""));
            bumpbake::preview::normals_from_height(h, &options).map_err(|e| e.with_path(path))?
        }
        (None, None) => bumpbake::preview::Texture::constant(Vec3::Z),
    };
    let color = match &args.color {
        Some(path) => bumpbake::preview::color_texture(&io::read_image(path, &limits)?),
        None => bumpbake::preview::checker_texture(),
    };
    let height = match &heights {
        Some(h) => HeightField::new(h, args.depth),
        None => HeightField::flat(0.5),
    };
    drop(heights);
    let textures = Textures {
        height,
        normal,
        color,
    };

    let mut fields = serde_json::Map::new();
    // Everything is rendered and encoded first; nothing is written until all of it succeeded.
    let mut files: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    let mut capped = 0u64;
    let (render_ms, error) = args.run.install(|| {
        let mut render_ms = None;
        if let Some(path) = &args.output {
            let start = Instant::now();
            let (linear, c) = bumpbake::preview::render_counted(&textures, &scene)?;
            let picture = bumpbake::preview::to_srgb8(&linear);
            render_ms = Some(start.elapsed().as_secs_f64() * 1e3);
            capped += c;
            files.push((
                path.clone(),
                io::encode_image_with(
                    &bumpbake::preview::rgb8_image(picture),
                    path,
                    &args.run.write_options(),
                )?,
            ));
        }
        let mut error = None;
        if args.error_out.is_some() || args.run.json {
            let (errors, c) = bumpbake::preview::texcoord_errors_counted(&textures, &scene)?;
            capped += c;
            let stats = bumpbake::preview::error_stats(&errors);
            if let Some(path) = &args.error_out {
                let map = bumpbake::preview::heat_map(&errors);
                files.push((
                    path.clone(),
                    io::encode_image_with(
                        &bumpbake::preview::rgb8_image(map),
                        path,
                        &args.run.write_options(),
                    )?,
                ));
            }
            error = Some(stats);
        }
        if let Some(path) = &args.sheet {
            let (sheet, cells) = bumpbake::preview::contact_sheet(
                &textures,
                &scene,
                &args.sheet_methods,
                &args.sheet_angles,
                args.cell,
            )?;
            files.push((
                path.clone(),
                io::encode_image_with(
                    &bumpbake::preview::rgb8_image(sheet),
                    path,
                    &args.run.write_options(),
                )?,
            ));
            capped += cells.iter().map(|c| c.exact_capped_rays).sum::<u64>();
            let cells: Vec<_> = cells
                .iter()
                .map(|c| {
                    json!({
                        "method": c.method.name(),
                        "view_angle": c.view_angle_deg,
                        "error_mean": round6(c.errors.mean),
                        "error_p95": round6(c.errors.p95),
                        "error_max": round6(c.errors.max),
                        "exact_capped_rays": c.exact_capped_rays,
                    })
                })
                .collect();
            fields.insert("sheet".into(), json!(path));
            fields.insert("sheet_cells".into(), json!(cells));
        }
        Ok((render_ms, error))
    })?;
    io::write_all_or_none(files)?;
    if capped > 0 {
        eprintln!(
            "bumpbake: warning: {capped} exact-walk ray(s) stopped at the cap of {} texel cells and \
             fell back to the bottom of the height range, so the exact picture and the error \
             reference are not exact there; lower --view-angle or --scale, or use a smaller map",
            bumpbake::parallax::MAX_CELLS
        );
    }

    if args.run.json {
        fields.insert("command".into(), json!("preview"));
        fields.insert("output".into(), json!(args.output));
        fields.insert("error_out".into(), json!(args.error_out));
        fields.insert("width".into(), json!(scene.width));
        fields.insert("height".into(), json!(scene.height));
        fields.insert("method".into(), json!(scene.parallax.method.name()));
        fields.insert("exact_capped_rays".into(), json!(capped));
        fields.insert(
            "options".into(),
            json!({
                "shape": format!("{:?}", scene.shape).to_lowercase(),
                "view_angle": scene.view_angle_deg,
                "view_azimuth": scene.view_azimuth_deg,
                "scale": scene.parallax.scale,
                "bias": scene.parallax.bias,
                "samples_min": scene.parallax.samples_min,
                "samples_max": scene.parallax.samples_max,
                "refine": scene.parallax.refine,
                "shadows": scene.shadows,
                "spp": scene.spp,
            }),
        );
        if let Some(ms) = render_ms {
            fields.insert("render_ms".into(), json!(round6(ms)));
        }
        if let Some(stats) = error {
            fields.insert(
                "error_texels".into(),
                json!({
                    "mean": round6(stats.mean),
                    "p95": round6(stats.p95),
                    "max": round6(stats.max),
                    "pixels": stats.pixels,
                    "sampling": "pixel centres",
                }),
            );
        }
        summary.print(fields);
    }
    Ok(())
}

fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}
