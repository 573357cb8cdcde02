//! height2normal: accuracy of every filter against exact normals, kernel throughput, and the whole
//! run from a 16-bit PNG to an 8-bit PNG beside the I/O alone.

use std::f64::consts::PI;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use bumpbake::codec::encode_rgb8;
use bumpbake::image::{OutputImage, Samples};
use bumpbake::io::{self, HeightChannel, Limits};
use bumpbake::{
    encode_normal_image, height_to_normals, Channels, EdgeMode, Filter, Grid, HeightMap,
    HeightToNormals, NormalOptions, Storage, Vec3,
};

use crate::harness::{median_time, mpx_per_s, ms, Table};

fn angle_deg(a: Vec3, b: Vec3) -> f64 {
    let (a, b) = (a.as_dvec3().normalize(), b.as_dvec3().normalize());
    a.dot(b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Mean and max angular error of `filter` on `heights` against `exact(x, y)`, skipping `margin`
/// texels at the border.
fn error(
    heights: &HeightMap,
    filter: Filter,
    strength: f32,
    edge: EdgeMode,
    exact: &dyn Fn(usize, usize) -> Vec3,
    margin: usize,
) -> (f64, f64) {
    let options = NormalOptions {
        filter,
        strength,
        edge,
        ..NormalOptions::default()
    };
    let out = height_to_normals(heights, &options, |n| n).expect("kernel");
    let (mut sum, mut max, mut count) = (0.0, 0.0f64, 0.0);
    for y in margin..heights.height() - margin {
        for x in margin..heights.width() - margin {
            let e = angle_deg(*out.get(x, y), exact(x, y));
            sum += e;
            max = max.max(e);
            count += 1.0;
        }
    }
    (sum / count, max)
}

fn quantise(h: &HeightMap, bits: u32) -> HeightMap {
    let top = ((1u64 << bits) - 1) as f32;
    h.map(|&v| (v * top).round() / top)
}

fn accuracy() {
    // numerics.md's sinusoid: h = a sin(2 pi f x / 64) sin(2 pi f y / 64), max slope 1.
    let mut table = Table::new(
        "height2normal accuracy: max (mean) normal error in degrees against exact normals",
        &[
            "filter",
            "sine 2/64",
            "sine 4/64",
            "sine 8/64",
            "sine 16/64",
            "gauss float",
            "gauss 16-bit",
            "gauss 8-bit",
        ],
    );
    for filter in Filter::ALL {
        let mut row = vec![filter.name().to_string()];
        for cycles in [2.0, 4.0, 8.0, 16.0] {
            let n = 64;
            let k = 2.0 * PI * cycles / n as f64;
            let a = 1.0 / k;
            let heights = Grid::from_fn(n, n, |x, y| {
                (a * (k * x as f64).sin() * (k * y as f64).sin()) as f32
            })
            .unwrap();
            // Every filter against the exact normal at the texel centre, where the texel is seen
            // (the forward difference is centred half a texel away, which is part of its error).
            let exact = |x: usize, y: usize| {
                let (x, y) = (x as f64, y as f64);
                let gx = a * k * (k * x).cos() * (k * y).sin();
                let gy = -a * k * (k * x).sin() * (k * y).cos();
                Vec3::new(-gx as f32, -gy as f32, 1.0)
            };
            let (mean, max) = error(&heights, filter, 1.0, EdgeMode::Wrap, &exact, 0);
            row.push(format!("{max:.4} ({mean:.4})"));
        }
        // numerics.md's quantisation case: Gaussian, sigma 20 px, S = 32.
        let (n, sigma, strength) = (160usize, 20.0f64, 32.0f64);
        let c = (n as f64 - 1.0) / 2.0;
        let g = |t: f64| (-t * t / (2.0 * sigma * sigma)).exp();
        let heights =
            Grid::from_fn(n, n, |x, y| (g(x as f64 - c) * g(y as f64 - c)) as f32).unwrap();
        let exact = |x: usize, y: usize| {
            let (dx, dy) = (x as f64 - c, y as f64 - c);
            let gx = -strength * dx / (sigma * sigma) * g(dx) * g(dy);
            let gy = strength * dy / (sigma * sigma) * g(dx) * g(dy);
            Vec3::new(-gx as f32, -gy as f32, 1.0)
        };
        for bits in [0, 16, 8] {
            let h = if bits == 0 {
                heights.clone()
            } else {
                quantise(&heights, bits)
            };
            let (mean, max) = error(&h, filter, strength as f32, EdgeMode::Clamp, &exact, 4);
            row.push(format!("{max:.3} ({mean:.3})"));
        }
        table.row(row);
    }
    table.print();
}

fn size() -> usize {
    std::env::var("BUMPBAKE_BENCH_SIZE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4096)
}

fn synthetic_heights(n: usize) -> HeightMap {
    // Smooth multi-octave content plus fine detail, like a real height map.
    Grid::from_fn(n, n, |x, y| {
        let (u, v) = (x as f32 / n as f32, y as f32 / n as f32);
        let tau = std::f32::consts::TAU;
        0.5 + 0.25 * (tau * 3.0 * u).sin() * (tau * 2.0 * v).cos()
            + 0.15 * (tau * 37.0 * u + 1.0).sin() * (tau * 41.0 * v).sin()
            + 0.05 * (tau * 311.0 * (u + v)).sin()
    })
    .unwrap()
}

fn throughput(heights: &HeightMap) {
    let n = heights.width();
    let pixels = n * heights.height();
    let mut table = Table::new(
        &format!("height2normal kernel: f32 heights in memory to 8-bit RGB in memory, {n} x {n}, median of 7"),
        &["filter", "ms", "Mpx/s"],
    );
    for filter in Filter::ALL {
        let options = NormalOptions {
            filter,
            strength: 8.0,
            ..NormalOptions::default()
        };
        let t = median_time(7, || {
            let out = height_to_normals(heights, &options, encode_rgb8).unwrap();
            std::hint::black_box(out);
        });
        let default = if filter == NormalOptions::default().filter {
            " (default)"
        } else {
            ""
        };
        table.row(vec![
            format!("{filter}{default}"),
            ms(t),
            format!("{:.0}", mpx_per_s(pixels, t)),
        ]);
    }
    let options = NormalOptions {
        density: 2.5,
        ..NormalOptions::default()
    };
    let t = median_time(5, || {
        std::hint::black_box(height_to_normals(heights, &options, encode_rgb8).unwrap());
    });
    table.row(vec![
        format!("{} with density 2.5", options.filter),
        ms(t),
        format!("{:.0}", mpx_per_s(pixels, t)),
    ]);
    table.print();
}

fn end_to_end(heights: &HeightMap) {
    let n = heights.width();
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("heights16.png");
    let output = dir.path().join("normals8.png");
    let codes: Vec<u16> = heights
        .data()
        .iter()
        .map(|&h| (h.clamp(0.0, 1.0) * 65535.0).round() as u16)
        .collect();
    let height_png = OutputImage {
        width: n,
        height: n,
        channels: 1,
        samples: Samples::U16(codes),
    };
    io::write_image(&height_png, &input).unwrap();
    let options = NormalOptions {
        strength: 8.0,
        ..NormalOptions::default()
    };
    let limits = Limits::default();

    // The same decode and encode, with no kernel: the floor any tool pays for PNG I/O.
    let normals = encode_normal_image(
        &HeightToNormals {
            heights,
            options: &options,
        },
        Storage::Unorm(bumpbake::Bits::Eight),
        Channels::Rgb,
    )
    .unwrap();
    let io_only = median_time(5, || {
        let decoded = io::read_image(&input, &limits).unwrap();
        std::hint::black_box(&decoded);
        drop(decoded);
        io::write_image(&normals, &output).unwrap();
    });
    // The stages on their own, to show where the time goes.
    let decode_only = median_time(5, || {
        std::hint::black_box(io::read_image(&input, &limits).unwrap());
    });
    let heights_only = median_time(5, || {
        std::hint::black_box(io::read_height(&input, HeightChannel::Luma, &limits).unwrap());
    });
    let encode_only = median_time(5, || io::write_image(&normals, &output).unwrap());
    let banded_only = median_time(5, || {
        bumpbake::write_normal_png_rgb8(heights, &options, &output, &Default::default()).unwrap()
    });
    // The whole run as the CLI does it: streamed PNG heights, the kernel overlapped with PNG
    // compression band by band.
    let whole = median_time(5, || {
        let (h, _) = io::read_height(&input, HeightChannel::Luma, &limits).unwrap();
        bumpbake::write_normal_png_rgb8(&h, &options, &output, &Default::default()).unwrap();
    });
    // The CLI process itself, for its wall time and peak memory.
    let bin = env!("CARGO_BIN_EXE_bumpbake");
    let mut cli_times = Vec::new();
    let mut peak = 0.0f64;
    for _ in 0..5 {
        let start = Instant::now();
        let out = Command::new(bin)
            .args([
                "height2normal",
                path(&input),
                "-o",
                path(&output),
                "--strength",
                "8",
                "--json",
            ])
            .output()
            .unwrap();
        cli_times.push(start.elapsed());
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        peak = peak.max(v["peak_rss_mib"].as_f64().unwrap_or(f64::NAN));
    }
    cli_times.sort();
    let cli_median = cli_times[cli_times.len() / 2];
    let mut table = Table::new(
        &format!(
            "height2normal end to end: 16-bit grey PNG to 8-bit RGB PNG, {n} x {n}, median of 5"
        ),
        &["what", "ms", "ratio to I/O only"],
    );
    table.row(vec![
        "decode + encode only (no kernel)".into(),
        ms(io_only),
        "1.00".into(),
    ]);
    let ratio = |t: std::time::Duration| format!("{:.2}", t.as_secs_f64() / io_only.as_secs_f64());
    table.row(vec![
        "  decode the PNG to integer samples".into(),
        ms(decode_only),
        ratio(decode_only),
    ]);
    table.row(vec![
        "  decode the PNG to f32 heights (streamed)".into(),
        ms(heights_only),
        ratio(heights_only),
    ]);
    table.row(vec![
        "  encode the PNG of normals (no kernel)".into(),
        ms(encode_only),
        ratio(encode_only),
    ]);
    table.row(vec![
        "  kernel overlapped with PNG encoding".into(),
        ms(banded_only),
        ratio(banded_only),
    ]);
    table.row(vec![
        "whole run in process".into(),
        ms(whole),
        format!("{:.2}", whole.as_secs_f64() / io_only.as_secs_f64()),
    ]);
    table.row(vec![
        format!("bumpbake CLI process (median of 5; peak RSS {peak:.0} MiB)"),
        ms(cli_median),
        format!("{:.2}", cli_median.as_secs_f64() / io_only.as_secs_f64()),
    ]);
    table.print();

    // The PNG compression trade for the same normal map.
    let mut table = Table::new(
        &format!(
            "PNG compression of the {n} x {n} 8-bit normal map (encode and write, median of 3)"
        ),
        &["--png-compression", "ms", "MiB"],
    );
    for (name, level) in [
        ("fast (default)", io::PngCompression::Fast),
        ("balanced", io::PngCompression::Balanced),
        ("high", io::PngCompression::High),
    ] {
        let write = io::WriteOptions {
            png_compression: level,
            ..io::WriteOptions::default()
        };
        let t = median_time(3, || {
            io::write_image_with(&normals, &output, &write).unwrap()
        });
        let mib = std::fs::metadata(&output).unwrap().len() as f64 / (1 << 20) as f64;
        table.row(vec![name.into(), ms(t), format!("{mib:.1}")]);
    }
    table.print();
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

pub fn run() {
    accuracy();
    let heights = synthetic_heights(size());
    throughput(&heights);
    end_to_end(&heights);
}
