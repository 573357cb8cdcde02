//! `preview`: a lit, parallax-corrected picture of a texture set, an error heat map against the
//! exact reference and a contact sheet, all or none.
//!
//! Every output path is checked before any rendering (format, directory, distinct from the
//! inputs and from each other, sheet size); every output is rendered and encoded in memory, then
//! all are written together ([`io::write_all_or_none`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::Vec3;

use super::normal2height::{heights_of, normalise, Normal2HeightOptions};
use super::RunOptions;
use crate::codec::{Convention, Defects, OnDegenerate};
use crate::error::{Error, Result};
use crate::heights::dequantize::{dequantize_owned, on_8bit_levels, Decision, Dequantize};
use crate::heights::{EdgeMode, Filter, NormalOptions};
use crate::image::Grid;
use crate::io::{self, HeightChannel, OutputFormat};
use crate::parallax::HeightField;
use crate::preview::{
    checker_texture, color_texture, contact_sheet, error_stats, heat_map, normal_texture,
    normals_from_height, render_counted, rgb8_image, texcoord_errors_counted, to_srgb8, ErrorStats,
    Scene, SheetCell, SheetOptions, Texture, Textures,
};

/// Everything `preview` takes besides its files. `Default` gives the documented defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewOptions {
    /// Surface, camera, light, shading and the parallax method. Its `parallax.bias` is replaced
    /// by [`PreviewOptions::bias`].
    pub scene: Scene,
    /// Bias of `h_sb = scale * h - bias`. Default `None`: scale / 2, the relief centred on the
    /// polygon.
    pub bias: Option<f32>,
    /// Green convention of a supplied normal map. Default opengl.
    pub convention: Convention,
    /// The height map is a depth map (h = 1 - value). Default off.
    pub depth: bool,
    /// Which channel of a colour height map holds the height. Default luma.
    pub channel: HeightChannel,
    /// Stencil of a normal map computed from the height map. Default central4.
    pub filter: Filter,
    /// Strength of a normal map computed from the height map. Default `None`: scale x the height
    /// map's width, so the shading matches the parallax geometry.
    pub strength: Option<f32>,
    /// Edge mode of a normal map computed from the height map. Default wrap, as the preview
    /// samples its textures.
    pub edge: EdgeMode,
    /// Dequantise the height map before computing its normal map, as `height2normal` does.
    /// Default [`Dequantize::Off`], as there. The parallax geometry uses the heights as stored.
    pub dequantize: Dequantize,
    /// The contact sheet's layout (used when a sheet is written).
    pub sheet: SheetOptions,
    /// Measure the error statistics against the exact reference even when no error map is
    /// written. Default off.
    pub error_stats: bool,
}

impl Default for PreviewOptions {
    fn default() -> Self {
        PreviewOptions {
            scene: Scene::default(),
            bias: None,
            convention: Convention::OpenGl,
            depth: false,
            channel: HeightChannel::default(),
            filter: Filter::Central4,
            strength: None,
            edge: EdgeMode::Wrap,
            dequantize: Dequantize::Off,
            sheet: SheetOptions::default(),
            error_stats: false,
        }
    }
}

impl PreviewOptions {
    /// Checks the options: the scene (with the bias resolved) and the strength. The sheet's
    /// layout is checked when a sheet is written ([`SheetOptions::validate`]).
    pub fn validate(&self) -> Result<()> {
        self.resolved_scene().validate()?;
        if let Some(s) = self.strength {
            if !(s.is_finite() && s >= 0.0) {
                return Err(Error::invalid_value(
                    "strength",
                    format!("must be a finite number >= 0, got {s}"),
                ));
            }
        }
        Ok(())
    }

    /// The scene with the bias resolved.
    pub fn resolved_scene(&self) -> Scene {
        let mut scene = self.scene.clone();
        scene.parallax.bias = self.bias.unwrap_or(scene.parallax.scale * 0.5);
        scene
    }
}

/// The files of a preview: optional inputs, and at least one output.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct PreviewFiles {
    /// Height map (without it, derived from the normal map when one is given, else flat).
    pub height: Option<PathBuf>,
    /// Tangent-space normal map (without it, computed from the height map).
    pub normal: Option<PathBuf>,
    /// Colour map, sRGB (without it, a neutral checker).
    pub color: Option<PathBuf>,
    /// The picture (.png or .tif, 8-bit sRGB).
    pub output: Option<PathBuf>,
    /// The heat map of the texture-coordinate error against exact.
    pub error_out: Option<PathBuf>,
    /// The contact sheet.
    pub sheet: Option<PathBuf>,
}

/// What a preview rendered and measured.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewReport {
    /// The scene rendered (bias resolved).
    pub scene: Scene,
    /// Time to render the picture, milliseconds, when one was written.
    pub render_ms: Option<f64>,
    /// Error statistics against exact, when measured.
    pub error: Option<ErrorStats>,
    /// The sheet's cells, when a sheet was written.
    pub sheet_cells: Vec<SheetCell>,
    /// Exact-walk rays that stopped at their cell share (their answer is the fallback).
    pub exact_capped_rays: u64,
    /// The cells each exact walk of the picture may visit ([`Scene::exact_cells_per_ray`]).
    pub exact_cells_per_ray: u32,
    /// Texels of the normal map without a direction (zero or non-finite), drawn flat (+Z).
    pub normal_replaced: Defects,
    /// Texels of the colour map with a non-finite channel, drawn black.
    pub color_replaced: Defects,
    /// Whether the heights were dequantised for the computed normal map, and why (`None`: no
    /// normal map was computed from the heights).
    pub dequantized: Option<Decision>,
    /// Without a height map but with a normal map, the heights are derived from the normals
    /// (`normal2height` with the preview's edge and convention, normalised to [0, 1]): their
    /// range in texels. `None` when the heights were given or there are none.
    pub derived_height_range: Option<f64>,
}

/// Checks every output before any work: at least one, pictures only, existing directories,
/// distinct from the inputs and from each other.
fn check_outputs(files: &PreviewFiles) -> Result<()> {
    let outputs: Vec<(&str, &Path)> = [
        ("output", &files.output),
        ("error-out", &files.error_out),
        ("sheet", &files.sheet),
    ]
    .into_iter()
    .filter_map(|(name, p)| p.as_deref().map(|p| (name, p)))
    .collect();
    if outputs.is_empty() {
        return Err(Error::invalid_value(
            "output",
            "is missing, and so are `sheet` and `error-out`: give at least one",
        ));
    }
    for &(_, path) in &outputs {
        if OutputFormat::from_path(path)? == OutputFormat::Exr {
            return Err(Error::Unsupported {
                path: path.to_owned(),
                reason: "previews are 8-bit sRGB pictures; write .png or .tif".into(),
            });
        }
    }
    let inputs: Vec<&Path> = [&files.height, &files.normal, &files.color]
        .into_iter()
        .filter_map(|p| p.as_deref())
        .collect();
    io::check_output_set(&outputs, &inputs)
}

/// What [`load_textures`] gives the renderer and the report.
struct LoadedTextures {
    textures: Textures,
    /// Whether the heights were dequantised for a computed normal map (`None`: none computed).
    dequantized: Option<Decision>,
    /// The range in texels of heights derived from the normal map (`None`: not derived).
    derived_range: Option<f64>,
}

/// Loads the textures the files name, with the defaults for those not given.
fn load_textures(
    files: &PreviewFiles,
    options: &PreviewOptions,
    scale: f32,
    run: &RunOptions,
) -> Result<LoadedTextures> {
    let limits = run
        .limits
        .with_caller_bytes_per_pixel(PREVIEW_TEXTURE_BYTES);
    let mut derived_range = None;
    let normal_image = match &files.normal {
        // Without a height map the heights are derived from it: count that solve's working set.
        Some(path) if files.height.is_none() => Some(io::read_image(
            path,
            &limits.with_caller_bytes_per_pixel(super::NORMAL2HEIGHT_BYTES_PER_TEXEL),
        )?),
        Some(path) => Some(io::read_image(path, &limits)?),
        None => None,
    };
    // The heights, and the bits per sample of the file they came from (`None`: derived).
    let heights = match (&files.height, &files.normal, &normal_image) {
        (Some(path), _, _) => {
            let (h, source) = io::read_height(path, options.channel, &limits)?;
            Some((h, Some(source.bits)))
        }
        // No height map: the heights the normal map is the slopes of (`normal2height`).
        (None, Some(path), Some(image)) => {
            let derive = Normal2HeightOptions {
                edge: options.edge,
                convention: options.convention,
                on_degenerate: OnDegenerate::Flat,
                ..Normal2HeightOptions::default()
            };
            let (h, _, _) = run.install(|| heights_of(image, path, &derive))?;
            let (values, range, _) = normalise(&h, None);
            derived_range = Some(range);
            Some((Grid::from_vec(h.width, h.height, values)?, None))
        }
        _ => None,
    };
    // The height field the renderer samples is the heights as read (a copy), taken first so
    // that the dequantiser can have the map itself.
    let height = match &heights {
        Some((h, _)) => HeightField::new(h, options.depth),
        None => HeightField::flat(0.5),
    };
    let mut dequantized = None;
    let normal = match (&files.normal, heights) {
        (Some(path), _) => {
            let image = normal_image.as_ref().ok_or_else(|| {
                Error::InvalidOption("internal error: normal map not read".into())
            })?;
            normal_texture(image, options.convention).map_err(|e| e.with_path(path))?
        }
        (None, Some((h, bits))) => {
            let bits = bits.unwrap_or(32);
            let decision = options.dequantize.decide(bits, || on_8bit_levels(h.data()));
            dequantized = Some(decision);
            // The map is not needed after this: `dequantize_owned` works in its buffer (the
            // same bits as `dequantize`, without a second plane).
            let h = if decision.applied {
                run.install(|| Ok(dequantize_owned(h, options.edge)))?
            } else {
                h
            };
            let kernel = NormalOptions {
                filter: options.filter,
                strength: options.strength.unwrap_or(scale * h.width() as f32),
                edge: options.edge,
                depth: options.depth,
                ..NormalOptions::default()
            };
            let path = files.height.as_deref().unwrap_or(Path::new(""));
            normals_from_height(&h, &kernel).map_err(|e| e.with_path(path))?
        }
        (None, None) => Texture::constant(Vec3::Z),
    };
    let color = match &files.color {
        Some(path) => color_texture(&io::read_image(path, &limits)?),
        None => checker_texture(),
    };
    Ok(LoadedTextures {
        textures: Textures {
            height,
            normal,
            color,
        },
        dequantized,
        derived_range,
    })
}

/// The bytes a pixel of a rendered picture is counted at against `max-memory`: its 8-bit RGB
/// samples and their encoding, and room for float intermediates (an upper estimate).
const PREVIEW_BYTES_PER_PIXEL: u64 = 32;

/// The bytes a texel of each input is counted at on top of its decode: the textures the renderer
/// samples (f32 heights, the xyz normals made of them, their mips). Measured: a preview of an
/// 8192 x 8192 16-bit height map peaks at 28.1 bytes a texel in all (README, Robustness).
const PREVIEW_TEXTURE_BYTES: u64 = 32;

/// Renders the preview's outputs and writes them all or none.
pub fn preview(
    files: &PreviewFiles,
    options: &PreviewOptions,
    run: &RunOptions,
) -> Result<PreviewReport> {
    run.validate()?;
    check_outputs(files)?;
    options.validate()?;
    let scene = options.resolved_scene();
    if let Some(output) = &files.output {
        run.check_output_size(output, scene.width, scene.height, PREVIEW_BYTES_PER_PIXEL)?;
    }
    if files.sheet.is_some() {
        let limits = &run.limits;
        let per_pixel = PREVIEW_BYTES_PER_PIXEL;
        (options.sheet).validate(limits.max_pixels, limits.max_memory, per_pixel)?;
    }
    let LoadedTextures {
        textures,
        dequantized,
        derived_range: derived_height_range,
    } = load_textures(files, options, scene.parallax.scale, run)?;

    // Everything is rendered and encoded first; nothing is written until all of it succeeded.
    let mut written: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    let mut report = PreviewReport {
        scene: scene.clone(),
        render_ms: None,
        error: None,
        sheet_cells: Vec::new(),
        exact_capped_rays: 0,
        exact_cells_per_ray: scene.exact_cells_per_ray(scene.picture_rays()),
        normal_replaced: textures.normal.replaced().clone(),
        color_replaced: textures.color.replaced().clone(),
        dequantized,
        derived_height_range,
    };
    run.install(|| {
        if let Some(path) = &files.output {
            let start = Instant::now();
            let (linear, capped) = render_counted(&textures, &scene)?;
            let picture = to_srgb8(&linear);
            report.render_ms = Some(start.elapsed().as_secs_f64() * 1e3);
            report.exact_capped_rays += capped;
            let bytes = io::encode_image_with(&rgb8_image(picture), path, &run.write)?;
            written.push((path.clone(), bytes));
        }
        if files.error_out.is_some() || options.error_stats {
            let (errors, capped) = texcoord_errors_counted(&textures, &scene)?;
            report.exact_capped_rays += capped;
            report.error = Some(error_stats(&errors));
            if let Some(path) = &files.error_out {
                let bytes =
                    io::encode_image_with(&rgb8_image(heat_map(&errors)), path, &run.write)?;
                written.push((path.clone(), bytes));
            }
        }
        if let Some(path) = &files.sheet {
            let sheet = &options.sheet;
            let (picture, cells) = contact_sheet(
                &textures,
                &scene,
                &sheet.methods,
                &sheet.angles_deg,
                sheet.cell,
            )?;
            let bytes = io::encode_image_with(&rgb8_image(picture), path, &run.write)?;
            written.push((path.clone(), bytes));
            report.exact_capped_rays += cells.iter().map(|c| c.exact_capped_rays).sum::<u64>();
            report.sheet_cells = cells;
        }
        Ok(())
    })?;
    io::write_all_or_none(written)?;
    Ok(report)
}
