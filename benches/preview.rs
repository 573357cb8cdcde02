//! preview: a 1024 x 1024 pom preview end to end (target < 0.5 s on 2 cores), and the render time
//! and texture-coordinate error of every method, `exact` included.

use std::f64::consts::TAU;

use bumpbake::preview::{error_stats, rgb8_image, texcoord_errors, to_srgb8};
use bumpbake::{
    io, render, HeightField, HeightMap, Method, NormalOptions, ParallaxOptions, Scene, Textures,
};

use crate::harness::{median_time, mpx_per_s, ms, Table};

fn size() -> usize {
    std::env::var("BUMPBAKE_BENCH_SIZE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1024)
}

/// A smooth tileable test relief: two octaves of sines.
fn heights(n: usize) -> HeightMap {
    HeightMap::from_fn(n, n, |x, y| {
        let (u, v) = ((x as f64 + 0.5) / n as f64, (y as f64 + 0.5) / n as f64);
        let h = 0.5
            + 0.3 * (TAU * 4.0 * u).sin() * (TAU * 4.0 * v).sin()
            + 0.15 * (TAU * 11.0 * u).cos() * (TAU * 7.0 * v).sin();
        h as f32
    })
    .expect("non-empty")
}

fn scene(n: usize, method: Method) -> Scene {
    Scene {
        width: n,
        height: n,
        view_angle_deg: 60.0,
        parallax: ParallaxOptions {
            method,
            samples_min: 32,
            samples_max: 32,
            ..ParallaxOptions::default()
        },
        ..Scene::default()
    }
}

/// The texture set the preview builds from a height map alone: normals from height2normal's
/// kernel at strength scale x width (the preview's default), a checker as colour.
fn textures(map: &HeightMap) -> Textures {
    let options = NormalOptions {
        strength: 0.05 * map.width() as f32,
        ..NormalOptions::default()
    };
    Textures {
        height: HeightField::new(map, false),
        normal: bumpbake::preview::normals_from_height(map, &options).expect("normals"),
        color: bumpbake::preview::checker_texture(),
    }
}

pub fn run() {
    let n = size();
    let map = heights(n);
    let tmp =
        std::env::temp_dir().join(format!("bumpbake-bench-preview-{}.png", std::process::id()));

    // End to end: normals from the height, the render, sRGB, PNG encode and atomic write.
    let end_to_end = median_time(3, || {
        let textures = textures(&map);
        let picture = to_srgb8(&render(&textures, &scene(n, Method::Pom)).expect("render"));
        io::write_image(&rgb8_image(picture), &tmp).expect("write");
    });
    let _ = std::fs::remove_file(&tmp);
    let mut table = Table::new(
        &format!("preview end to end: {n} x {n}, pom, 32 samples, 60 degrees (target < 500 ms at 1024 on 2 cores)"),
        &["stage", "ms", "Mpx/s"],
    );
    table.row(vec![
        "normals + render + PNG".into(),
        ms(end_to_end),
        format!("{:.2}", mpx_per_s(n * n, end_to_end)),
    ]);
    table.print();

    let textures = textures(&map);
    let mut table = Table::new(
        &format!(
            "render time and texture-coordinate error vs exact, {n} x {n}, 60 degrees, 32 samples"
        ),
        &[
            "method",
            "render ms",
            "Mpx/s",
            "mean err (texels)",
            "p95",
            "max",
        ],
    );
    for method in Method::ALL {
        let s = scene(n, method);
        let t = median_time(3, || {
            render(&textures, &s).expect("render");
        });
        let stats = error_stats(&texcoord_errors(&textures, &s).expect("errors"));
        table.row(vec![
            method.name().into(),
            ms(t),
            format!("{:.2}", mpx_per_s(n * n, t)),
            format!("{:.4}", stats.mean),
            format!("{:.4}", stats.p95),
            format!("{:.3}", stats.max),
        ]);
    }
    table.print();
}
