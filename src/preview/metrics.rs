//! How far a method lands from the exact intersection: the texture-coordinate error, in texels,
//! of the ray through each pixel centre, and its statistics.

use rayon::prelude::*;

use super::{surface_point, Camera, Scene, Textures};
use crate::error::Result;
use crate::image::Grid;
use crate::parallax::{self, texel_distance, to_tangent, Method, ParallaxOptions};

/// Per-pixel texture-coordinate error of the scene's method against [`Method::Exact`], in texels
/// of the height map, measured on the repeating texture (whole periods apart is no error, see
/// [`texel_distance`]); `None` where no surface is seen.
///
/// Measured at pixel centres only, whatever [`Scene::spp`] (see the module documentation): the
/// error of the ray through each pixel centre, not an average over the anti-aliased picture.
pub fn texcoord_errors(textures: &Textures, scene: &Scene) -> Result<Grid<Option<f32>>> {
    Ok(texcoord_errors_counted(textures, scene)?.0)
}

/// [`texcoord_errors`], also counting the exact reference walks that stopped at their share of
/// [`Scene::exact_cell_budget`] (their pixels' errors are then measured against the fallback).
///
/// When the scene's method is itself [`Method::Exact`], the error is 0 by construction (the
/// same deterministic function of the same ray) and no ray is traced: an optimisation only;
/// the agreement of the exact walk with the dense marches is what the tests check.
pub fn texcoord_errors_counted(
    textures: &Textures,
    scene: &Scene,
) -> Result<(Grid<Option<f32>>, u64)> {
    scene.validate()?;
    let camera = Camera::new(scene);
    let (w, h) = (scene.width, scene.height);
    let exact = ParallaxOptions {
        method: Method::Exact,
        ..scene.parallax.clone()
    };
    let (tw, th) = (textures.height.width(), textures.height.height());
    let same = scene.parallax.method == Method::Exact;
    let max_cells = scene.exact_cells_per_ray(w as u64 * h as u64);
    let mut out = vec![None; w * h];
    let capped: u64 = out
        .par_chunks_mut(w)
        .enumerate()
        .map(|(y, row)| {
            let mut capped = 0u64;
            for (x, e) in row.iter_mut().enumerate() {
                let dir = camera.ray(x as f64 + 0.5, y as f64 + 0.5, w, h);
                *e = surface_point(scene, &camera, dir).map(|sp| {
                    if same {
                        return 0.0;
                    }
                    let v = to_tangent(sp.t, sp.b, sp.n, sp.view);
                    let a = parallax::trace(&textures.height, &scene.parallax, sp.uv, v);
                    let (b, c) =
                        parallax::trace_walk_within(&textures.height, &exact, sp.uv, v, max_cells);
                    capped += u64::from(c);
                    texel_distance(a.uv, b.uv, tw, th)
                });
            }
            capped
        })
        .sum();
    Ok((Grid::from_vec(w, h, out)?, capped))
}

/// Mean, 95th percentile and maximum of an error map, over the pixels that see the surface.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ErrorStats {
    /// Mean error, texels.
    pub mean: f64,
    /// 95th percentile (nearest rank), texels.
    pub p95: f64,
    /// Maximum, texels.
    pub max: f64,
    /// Pixels that see the surface.
    pub pixels: usize,
}

/// Statistics of an error map; sums run per row, then over rows in order, so they are reproducible.
pub fn error_stats(errors: &Grid<Option<f32>>) -> ErrorStats {
    let mut values: Vec<f32> = errors.data().iter().flatten().copied().collect();
    if values.is_empty() {
        return ErrorStats::default();
    }
    let sum: f64 = (0..errors.height())
        .map(|y| {
            errors
                .row(y)
                .iter()
                .flatten()
                .map(|&e| f64::from(e))
                .sum::<f64>()
        })
        .sum();
    values.sort_by(f32::total_cmp);
    let n = values.len();
    let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1;
    ErrorStats {
        mean: sum / n as f64,
        p95: f64::from(values[rank]),
        max: f64::from(values[n - 1]),
        pixels: n,
    }
}
