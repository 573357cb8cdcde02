//! `bumpbake encode`, `decode`, `convert` and `check`: normal maps as colours.
//!
//! Float files always hold tangent-space normals in [-1, 1] in the opengl convention (as
//! `height2normal` writes them); `--convention` names the convention of the colour side.

use std::path::{Path, PathBuf};

use anyhow::bail;
use bumpbake::image::{RawImage, Samples};
use bumpbake::io::{self, OutputFormat};
use bumpbake::{
    Bits, Channels, Check, CheckOptions, Convention, Defects, MapOptions, MapReader, OnDegenerate,
    Quantize, Storage,
};
use clap::{Args as ClapArgs, ValueEnum};
use serde_json::{json, Map, Value};

use crate::common::{BitsArg, ChannelsArg, NormalOutputArgs, RunArgs, Summary};

fn parse_convention(s: &str) -> Result<Convention, String> {
    s.parse()
}

/// Quantizer of integer outputs.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum QuantizeArg {
    /// Each component to the nearest code (keeps the vector's length).
    Round,
    /// The code whose decoded direction normalize(2c - 1) is closest (CryENGINE 3); rgb only.
    BestFit,
}

impl From<QuantizeArg> for Quantize {
    fn from(q: QuantizeArg) -> Quantize {
        match q {
            QuantizeArg::Round => Quantize::Round,
            QuantizeArg::BestFit => Quantize::BestFit,
        }
    }
}

/// Texels without a direction (zero or non-finite vectors in float inputs).
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnDegenerateArg {
    /// Refuse the input (exit 1, no output), naming the count and the first texels.
    Fail,
    /// Replace each with the flat normal +Z and report how many.
    Flat,
}

impl From<OnDegenerateArg> for OnDegenerate {
    fn from(o: OnDegenerateArg) -> OnDegenerate {
        match o {
            OnDegenerateArg::Fail => OnDegenerate::Fail,
            OnDegenerateArg::Flat => OnDegenerate::Flat,
        }
    }
}

/// Options shared by the commands that read a normal map and write another.
#[derive(ClapArgs, Debug, Clone)]
pub struct RepairArgs {
    /// Accept float components outside [-1, 1] and store each texel's direction.
    #[arg(long)]
    pub renormalize: bool,
    /// Texels without a direction: fail (default) or replace with +Z (flat).
    #[arg(long, value_enum, default_value = "fail")]
    pub on_degenerate: OnDegenerateArg,
}

use bumpbake::format_coords;

fn defects_json(d: &Defects) -> Value {
    json!({
        "count": d.count,
        "first": d.first.iter().map(|&(x, y)| json!([x, y])).collect::<Vec<_>>(),
    })
}

/// Prints the replacement warning and returns the count for the summary.
fn report_replaced(input: &Path, reader: &MapReader<'_>) -> u64 {
    let d = &reader.scan.degenerate;
    if d.count > 0 {
        eprintln!(
            "bumpbake: warning: {}: replaced {} texel(s) without a direction with +Z, first at {}",
            input.display(),
            d.count,
            format_coords(&d.first)
        );
    }
    d.count
}

/// What a transcode produced, for the JSON summary.
struct Transcoded {
    width: usize,
    height: usize,
    bits: u32,
    channels: usize,
    /// Texels without a direction replaced with +Z (`--on-degenerate flat`).
    degenerate_replaced: u64,
    /// Float texels outside [-1, 1] stored as directions (`--renormalize`).
    out_of_range: u64,
}

/// The step `encode`, `decode` and `convert` share: read the map's vectors with `options`
/// (refusing degenerate and out-of-range texels unless told otherwise), store them as
/// `storage`/`channels` with `quantize`, write atomically.
#[allow(clippy::too_many_arguments)] // the three commands' differences, spelled out
fn transcode(
    image: RawImage,
    input: &Path,
    options: MapOptions,
    storage: Storage,
    channels: Channels,
    quantize: Quantize,
    output: &Path,
    run: &RunArgs,
) -> anyhow::Result<Transcoded> {
    let reader = MapReader::new(&image, input, options)?;
    let out = run.install(|| {
        Ok(bumpbake::encode_normal_image_with(
            &reader, storage, channels, quantize,
        )?)
    })?;
    let degenerate_replaced = report_replaced(input, &reader);
    let out_of_range = reader.scan.out_of_range.count;
    drop(reader);
    drop(image);
    io::write_image_with(&out, output, &run.write_options())?;
    Ok(Transcoded {
        width: out.width,
        height: out.height,
        bits: out.samples.bits(),
        channels: out.channels,
        degenerate_replaced,
        out_of_range,
    })
}

fn is_float(image: &RawImage) -> bool {
    matches!(image.samples(), Samples::F32(_))
}

fn base_fields(command: &str, input: &Path, output: Option<&Path>) -> Map<String, Value> {
    let mut fields = Map::new();
    fields.insert("command".into(), json!(command));
    fields.insert("input".into(), json!(input));
    if let Some(output) = output {
        fields.insert("output".into(), json!(output));
    }
    fields
}

// ---------------------------------------------------------------------------------------------
// encode

#[derive(ClapArgs, Debug)]
pub struct EncodeArgs {
    /// Float normals in [-1, 1], opengl convention: OpenEXR with R G B (or R G, z reconstructed).
    pub input: PathBuf,
    /// Colour map to write: .png or .tif/.tiff.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub layout: NormalOutputArgs,
    /// Convention of the output: opengl (+Y up) or directx (+Y down; green negated).
    #[arg(long, default_value = "opengl", value_parser = parse_convention)]
    pub convention: Convention,
    /// round: c = round((n + 1) / 2 * (2^bits - 1)); best-fit: the code whose decoded direction
    /// is closest (mean error 0.17 -> 0.03 degrees at 8 bits; rgb only; always stores directions).
    #[arg(long, value_enum, default_value = "round")]
    pub quantize: QuantizeArg,
    #[command(flatten)]
    pub repair: RepairArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

pub fn encode(args: EncodeArgs) -> anyhow::Result<()> {
    let summary = Summary::start();
    let (storage, channels) = args.layout.layout(&args.output)?;
    if storage == Storage::Float {
        bail!(
            "{}: encode writes colours (.png or .tif); the input already is float",
            args.output.display()
        );
    }
    io::ensure_distinct(&args.input, &args.output)?;
    let image = io::read_image(&args.input, &args.run.limits())?;
    if !is_float(&image) {
        bail!(
            "{}: holds {}-bit colours, not float normals; use `bumpbake convert` for colour maps",
            args.input.display(),
            image.samples().bits()
        );
    }
    let quantize = Quantize::from(args.quantize);
    let options = MapOptions {
        from: Convention::OpenGl,
        to: args.convention,
        normalize: args.repair.renormalize || quantize == Quantize::BestFit,
        accept_out_of_range: args.repair.renormalize,
        on_degenerate: args.repair.on_degenerate.into(),
        ..MapOptions::default()
    };
    let out = transcode(
        image,
        &args.input,
        options,
        storage,
        channels,
        quantize,
        &args.output,
        &args.run,
    )?;
    if args.run.json {
        let mut f = base_fields("encode", &args.input, Some(&args.output));
        f.insert("width".into(), json!(out.width));
        f.insert("height".into(), json!(out.height));
        f.insert("bits".into(), json!(out.bits));
        f.insert("channels".into(), json!(out.channels));
        f.insert("convention".into(), json!(args.convention.name()));
        f.insert("quantize".into(), json!(quantize.name()));
        f.insert("degenerate_replaced".into(), json!(out.degenerate_replaced));
        f.insert("out_of_range_renormalized".into(), json!(out.out_of_range));
        summary.print(f);
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// decode

#[derive(ClapArgs, Debug)]
pub struct DecodeArgs {
    /// Colour map (PNG, TIFF, TGA; 8 or 16 bits) or float normals (OpenEXR).
    pub input: PathBuf,
    /// Float normals to write (.exr): n = normalize(2c - 1), opengl convention.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Convention of the input: opengl (+Y up) or directx (+Y down; green negated on read).
    #[arg(long, default_value = "opengl", value_parser = parse_convention)]
    pub convention: Convention,
    /// Two-channel map stored as RGB: read x and y, z = sqrt(max(0, 1 - x^2 - y^2)) in [-1, 1].
    #[arg(long)]
    pub reconstruct_z: bool,
    #[command(flatten)]
    pub repair: RepairArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

pub fn decode(args: DecodeArgs) -> anyhow::Result<()> {
    let summary = Summary::start();
    if OutputFormat::from_path(&args.output)? != OutputFormat::Exr {
        bail!(
            "{}: decode writes float normals (.exr); use `bumpbake convert` for colour to colour",
            args.output.display()
        );
    }
    io::ensure_distinct(&args.input, &args.output)?;
    let image = io::read_image(&args.input, &args.run.limits())?;
    let options = MapOptions {
        from: args.convention,
        to: Convention::OpenGl,
        reconstruct_z: args.reconstruct_z,
        normalize: true,
        accept_out_of_range: args.repair.renormalize,
        on_degenerate: args.repair.on_degenerate.into(),
        ..MapOptions::default()
    };
    let input_bits = image.samples().bits();
    let out = transcode(
        image,
        &args.input,
        options,
        Storage::Float,
        Channels::Rgb,
        Quantize::Round,
        &args.output,
        &args.run,
    )?;
    if args.run.json {
        let mut f = base_fields("decode", &args.input, Some(&args.output));
        f.insert("width".into(), json!(out.width));
        f.insert("height".into(), json!(out.height));
        f.insert("input_bits".into(), json!(input_bits));
        f.insert("convention".into(), json!(args.convention.name()));
        f.insert("reconstruct_z".into(), json!(args.reconstruct_z));
        f.insert("degenerate_replaced".into(), json!(out.degenerate_replaced));
        summary.print(f);
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// convert

#[derive(ClapArgs, Debug)]
pub struct ConvertArgs {
    /// Colour map (PNG, TIFF, TGA; 8 or 16 bits) or float normals (OpenEXR).
    pub input: PathBuf,
    /// Colour map to write: .png or .tif/.tiff.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Convention of the input.
    #[arg(long, default_value = "opengl", value_parser = parse_convention)]
    pub from: Convention,
    /// Convention of the output (default: the input's); green is negated when they differ.
    #[arg(long, value_parser = parse_convention)]
    pub to: Option<Convention>,
    /// Negate x (red).
    #[arg(long)]
    pub invert_x: bool,
    /// Two-channel input stored as RGB: read x and y, reconstruct z.
    #[arg(long)]
    pub reconstruct_z: bool,
    /// Bits per channel of the output (default: the input's; 8 for float inputs).
    #[arg(long, value_enum)]
    pub bits: Option<BitsArg>,
    /// Channels of the output (default: rg for two-channel inputs, else rgb).
    #[arg(long, value_enum)]
    pub channels: Option<ChannelsArg>,
    /// Quantizer when directions are stored (with --renormalize; best-fit implies it).
    #[arg(long, value_enum, default_value = "round")]
    pub quantize: QuantizeArg,
    #[command(flatten)]
    pub repair: RepairArgs,
    #[command(flatten)]
    pub run: RunArgs,
}

pub fn convert(args: ConvertArgs) -> anyhow::Result<()> {
    let summary = Summary::start();
    if OutputFormat::from_path(&args.output)? == OutputFormat::Exr {
        bail!(
            "{}: convert writes colours (.png or .tif); use `bumpbake decode` for float normals",
            args.output.display()
        );
    }
    io::ensure_distinct(&args.input, &args.output)?;
    let image = io::read_image(&args.input, &args.run.limits())?;
    let xy = bumpbake::codec::reads_xy(&image, args.reconstruct_z);
    let bits = match (args.bits, &image.samples()) {
        (Some(b), _) => b.into(),
        (None, Samples::U16(_)) => Bits::Sixteen,
        (None, _) => Bits::Eight,
    };
    let channels = match args.channels {
        Some(arg) => arg.into(),
        None if xy => Channels::Rg,
        None => Channels::Rgb,
    };
    let quantize = Quantize::from(args.quantize);
    let to = args.to.unwrap_or(args.from);
    let options = MapOptions {
        from: args.from,
        to,
        invert_x: args.invert_x,
        reconstruct_z: args.reconstruct_z,
        normalize: args.repair.renormalize || quantize == Quantize::BestFit,
        accept_out_of_range: args.repair.renormalize,
        on_degenerate: args.repair.on_degenerate.into(),
    };
    let input_bits = image.samples().bits();
    let out = transcode(
        image,
        &args.input,
        options,
        Storage::Unorm(bits),
        channels,
        quantize,
        &args.output,
        &args.run,
    )?;
    if args.run.json {
        let mut f = base_fields("convert", &args.input, Some(&args.output));
        f.insert("width".into(), json!(out.width));
        f.insert("height".into(), json!(out.height));
        f.insert("input_bits".into(), json!(input_bits));
        f.insert("bits".into(), json!(out.bits));
        f.insert("channels".into(), json!(out.channels));
        f.insert("from".into(), json!(args.from.name()));
        f.insert("to".into(), json!(to.name()));
        f.insert("invert_x".into(), json!(args.invert_x));
        f.insert("renormalize".into(), json!(options.normalize));
        f.insert("quantize".into(), json!(quantize.name()));
        f.insert("degenerate_replaced".into(), json!(out.degenerate_replaced));
        summary.print(f);
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// check

/// The checks `--strict` selects (one clap value, so a newtype rather than a Vec).
#[derive(Clone, Debug)]
pub struct StrictList(pub Vec<Check>);

fn parse_strict(s: &str) -> Result<StrictList, String> {
    if s == "all" {
        return Ok(StrictList(Check::ALL.to_vec()));
    }
    s.split(',')
        .map(|p| p.trim().parse())
        .collect::<Result<_, _>>()
        .map(StrictList)
}

#[derive(ClapArgs, Debug)]
pub struct CheckArgs {
    /// Normal map: PNG, TIFF, TGA (8/16-bit colours) or OpenEXR (float normals in [-1, 1]).
    pub input: PathBuf,
    /// Exit 1 when a selected check fails: --strict (all) or --strict=unit,degenerate,
    /// below-surface,range,color-tag.
    #[arg(long, num_args = 0..=1, require_equals = true, default_missing_value = "all",
          value_parser = parse_strict)]
    pub strict: Option<StrictList>,
    /// Two-channel map stored as RGB: read x and y, reconstruct z.
    #[arg(long)]
    pub reconstruct_z: bool,
    /// Largest accepted | |2c - 1| - 1 | (default sqrt(3) / (2^bits - 1), the round-to-nearest
    /// bound; 0.001 for float maps). Best-fit maps are short by design: raise it or leave unit out.
    #[arg(long)]
    pub unit_tolerance: Option<f64>,
    #[command(flatten)]
    pub run: RunArgs,
}

pub fn check(args: CheckArgs) -> anyhow::Result<()> {
    let summary = Summary::start();
    if let Some(t) = args.unit_tolerance {
        if !(t.is_finite() && t >= 0.0) {
            bail!("invalid option: --unit-tolerance must be a finite number >= 0, got {t}");
        }
    }
    let image = io::read_image(&args.input, &args.run.limits())?;
    let options = CheckOptions {
        reconstruct_z: args.reconstruct_z,
        unit_tolerance: args.unit_tolerance,
    };
    let report = args.run.install(|| {
        bumpbake::check_map(&image, &options).map_err(|e| e.with_path(&args.input).into())
    })?;
    drop(image);
    let selected = args.strict.clone().map(|s| s.0).unwrap_or_default();
    let failed = report.failures(&selected);
    let name = |c: &Check| c.name();

    if args.run.json {
        let mut f = base_fields("check", &args.input, None);
        f.insert("width".into(), json!(report.width));
        f.insert("height".into(), json!(report.height));
        f.insert("bits".into(), json!(report.bits));
        f.insert("channels".into(), json!(report.channels));
        f.insert("format".into(), json!(report.format.name()));
        f.insert("reconstructed_z".into(), json!(report.reconstructed_z));
        f.insert(
            "length".into(),
            json!({
                "min": report.length_min,
                "mean": report.length_mean,
                "max": report.length_max,
                "tolerance": report.unit_tolerance,
            }),
        );
        f.insert("non_unit".into(), defects_json(&report.non_unit));
        f.insert("degenerate".into(), defects_json(&report.degenerate));
        f.insert("below_surface".into(), defects_json(&report.below_surface));
        f.insert("out_of_range".into(), defects_json(&report.out_of_range));
        f.insert(
            "color_tags".into(),
            json!({
                "srgb": report.tags.srgb,
                "gamma": report.tags.gamma,
                "icc": report.tags.icc,
            }),
        );
        f.insert(
            "flat_colour".into(),
            match &report.flat {
                Some(flat) => json!({"code": flat.code, "count": flat.count, "kind": flat.kind}),
                None => Value::Null,
            },
        );
        f.insert(
            "strict".into(),
            json!(selected.iter().map(name).collect::<Vec<_>>()),
        );
        f.insert(
            "failed".into(),
            json!(failed.iter().map(name).collect::<Vec<_>>()),
        );
        f.insert("passed".into(), json!(failed.is_empty()));
        summary.print(f);
    } else {
        print_report(&args.input, &report);
    }
    if !failed.is_empty() {
        bail!(
            "{}: fails check(s): {}",
            args.input.display(),
            failed.iter().map(name).collect::<Vec<_>>().join(", ")
        );
    }
    Ok(())
}

fn print_report(input: &Path, r: &bumpbake::CheckReport) {
    let line = |label: &str, d: &Defects| {
        if d.is_empty() {
            println!("  {label}: 0");
        } else {
            println!(
                "  {label}: {}, first at {}",
                d.count,
                format_coords(&d.first)
            );
        }
    };
    let depth = if r.bits == 32 {
        "32-bit float".to_string()
    } else {
        format!("{}-bit", r.bits)
    };
    println!(
        "{}: {} x {}, {depth}, {} channel(s), {}{}",
        input.display(),
        r.width,
        r.height,
        r.channels,
        r.format.name(),
        if r.reconstructed_z {
            ", z reconstructed from x and y"
        } else {
            ""
        }
    );
    println!(
        "  decoded length: min {:.5}, mean {:.5}, max {:.5} (tolerance {:.5})",
        r.length_min, r.length_mean, r.length_max, r.unit_tolerance
    );
    line("non-unit", &r.non_unit);
    line("degenerate (zero or non-finite)", &r.degenerate);
    line("below the surface (z < 0)", &r.below_surface);
    if !r.reconstructed_z && r.below_surface.count == (r.width * r.height) as u64 {
        println!("  (every texel points down: a two-channel map stored with blue 0? try --reconstruct-z)");
    }
    line("components outside [-1, 1]", &r.out_of_range);
    let mut tags = Vec::new();
    if r.tags.srgb {
        tags.push("sRGB chunk".to_string());
    }
    if let Some(g) = r.tags.gamma {
        tags.push(format!("gamma {g}"));
    }
    if r.tags.icc {
        tags.push("ICC profile".to_string());
    }
    if tags.is_empty() {
        println!("  colour tags: none");
    } else {
        println!(
            "  colour tags: {} (normal maps are linear data; the tag is wrong, bumpbake ignores it)",
            tags.join(", ")
        );
    }
    match &r.flat {
        Some(f) => println!(
            "  flat colour: ({}, {}, {}) in {} texel(s) ({})",
            f.code[0], f.code[1], f.code[2], f.count, f.kind
        ),
        None => println!("  flat colour: none"),
    }
}
