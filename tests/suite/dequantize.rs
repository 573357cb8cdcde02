//! `--dequantize`: the reconstruction stays inside every code's interval, keeps flats flat and
//! steps sharp, recovers a smooth field from its 8-bit codes, gives the same bits on any thread
//! count, and leaves 16-bit maps alone under `auto`.

use std::f64::consts::PI;
use std::path::Path;

use bumpbake::commands::{
    height2normal, height2normal_tuned, Height2NormalOptions, RunOptions, StreamTuning, Strength,
};
use bumpbake::heights::dequantize::{dequantize, Dequantize};
use bumpbake::io::{self};
use bumpbake::{height_to_normals, EdgeMode, Filter, Grid, HeightMap, NormalOptions, OutputImage};
use bumpbake::{Samples, Vec3};

use crate::util::{angle_deg, files_in, run_ok, s, temp_dir};

/// The interval of code `q`, written out here: [(q - 0.5) / 255, (q + 0.5) / 255] in f32.
fn bounds(q: u8) -> (f32, f32) {
    let q = f32::from(q);
    ((q - 0.5) / 255.0, (q + 0.5) / 255.0)
}

fn hash(x: usize, y: usize) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x9e37_79b1) ^ (y as u32).wrapping_mul(0x85eb_ca77);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^ (h >> 12)
}

/// 8-bit codes as a height map, `q / 255`.
fn from_codes(w: usize, h: usize, code: impl Fn(usize, usize) -> u8) -> (HeightMap, Vec<u8>) {
    let codes: Vec<u8> = (0..w * h).map(|i| code(i % w, i / w)).collect();
    let heights = codes.iter().map(|&q| f32::from(q) / 255.0).collect();
    (Grid::from_vec(w, h, heights).unwrap(), codes)
}

/// A smooth tileable field in [0, 1]: period 64 texels both ways (a 16-cycle sine at 1024).
fn smooth(x: usize, y: usize) -> f64 {
    let k = 2.0 * PI / 64.0;
    0.5 + 0.5 * (k * x as f64).sin() * (k * y as f64).sin()
}

fn check_inside(out: &HeightMap, codes: &[u8]) {
    for (i, (&v, &q)) in out.data().iter().zip(codes).enumerate() {
        let (lo, hi) = bounds(q);
        assert!(
            lo <= v && v <= hi,
            "texel {i}: {v} outside [{lo}, {hi}] of code {q}"
        );
    }
}

#[test]
fn every_estimate_lies_inside_its_interval() {
    // Noise (every texel a different code), a smooth field, and a step, under every edge mode
    // and on odd sizes (the pyramid's last texels counted twice).
    type Codes = Box<dyn Fn(usize, usize) -> u8>;
    let fields: Vec<(usize, usize, Codes)> = vec![
        (37, 23, Box::new(|x, y| hash(x, y) as u8)),
        (
            70,
            45,
            Box::new(|x, y| (smooth(x, y) * 255.0).round() as u8),
        ),
        (33, 9, Box::new(|x, _| if x < 16 { 0 } else { 255 })),
        (1, 1, Box::new(|_, _| 7)),
        (1, 13, Box::new(|_, y| (y * 19) as u8)),
    ];
    for (w, h, f) in &fields {
        let (heights, codes) = from_codes(*w, *h, f);
        for edge in EdgeMode::ALL {
            check_inside(&dequantize(&heights, edge), &codes);
        }
    }
}

#[test]
fn a_constant_map_stays_exactly_flat() {
    for q in [0u8, 77, 255] {
        let (heights, codes) = from_codes(40, 27, |_, _| q);
        for edge in EdgeMode::ALL {
            let out = dequantize(&heights, edge);
            check_inside(&out, &codes);
            let first = out.data()[0];
            assert!(out.data().iter().all(|&v| v == first), "code {q}, {edge}");
            let options = NormalOptions {
                filter: Filter::Central4,
                strength: 30.0,
                edge,
                ..NormalOptions::default()
            };
            let normals = height_to_normals(&out, &options, |n| n).unwrap();
            assert!(normals.data().iter().all(|&n| n == Vec3::Z), "code {q}");
        }
    }
}

/// The codes of a smooth field (rounded from its exact values, as a 16-bit or float original
/// would be by an 8-bit export): the reconstruction halves the height error of the codes
/// themselves (RMS 1 / sqrt(12) of a code for rounding), and at S = 30 its normals meet the
/// issue's targets for smooth fields (mean <= 0.30, max <= 1.5 degrees), where the codes under
/// today's sobel miss them.
#[test]
fn a_smooth_field_is_recovered_from_its_codes() {
    let n = 128;
    let (heights, codes) = from_codes(n, n, |x, y| (smooth(x, y) * 255.0).round() as u8);
    let out = dequantize(&heights, EdgeMode::Wrap);
    check_inside(&out, &codes);
    let rms = |h: &HeightMap| {
        let sum: f64 = (0..n * n)
            .map(|i| (f64::from(h.data()[i]) - smooth(i % n, i / n)).powi(2))
            .sum();
        (sum / (n * n) as f64).sqrt() * 255.0
    };
    let (before, after) = (rms(&heights), rms(&out));
    assert!(after < 0.5 * before, "RMS {after} codes against {before}");

    let strength = 30.0;
    let k = 2.0 * PI / 64.0;
    // Exact normal: f = S h, y up the picture is decreasing row.
    let exact = |x: usize, y: usize| {
        let (x, y) = (x as f64, y as f64);
        let dx = 0.5 * k * (k * x).cos() * (k * y).sin();
        let dy_up = -0.5 * k * (k * x).sin() * (k * y).cos();
        Vec3::new((-strength * dx) as f32, (-strength * dy_up) as f32, 1.0).normalize()
    };
    let errors = |h: &HeightMap, filter: Filter| {
        let options = NormalOptions {
            filter,
            strength: strength as f32,
            ..NormalOptions::default()
        };
        let normals = height_to_normals(h, &options, bumpbake::codec::encode_rgb8).unwrap();
        let (mut sum, mut max) = (0.0, 0.0f64);
        for (i, c) in normals.data().iter().enumerate() {
            let decoded = Vec3::new(
                f32::from(c[0]) / 255.0 * 2.0 - 1.0,
                f32::from(c[1]) / 255.0 * 2.0 - 1.0,
                f32::from(c[2]) / 255.0 * 2.0 - 1.0,
            );
            let e = angle_deg(decoded, exact(i % n, i / n));
            sum += e;
            max = max.max(e);
        }
        (sum / (n * n) as f64, max)
    };
    let (mean, max) = errors(&out, Filter::Central4);
    assert!(mean <= 0.30 && max <= 1.5, "dequantized: {mean} / {max}");
    let (mean_codes, max_codes) = errors(&heights, Filter::Sobel);
    assert!(
        mean_codes > 0.30 || max_codes > 1.5,
        "the codes alone: {mean_codes} / {max_codes}"
    );
}

#[test]
fn a_hard_step_of_many_codes_stays_inside_and_sharp() {
    // 40 | 200 across one texel pair (clamp: no wrap seam), with a gentle ramp on each side.
    let (w, h) = (64, 24);
    let code = |x: usize, _| {
        if x < 32 {
            40 + (x / 8) as u8
        } else {
            200 - ((x - 32) / 8) as u8
        }
    };
    let (heights, codes) = from_codes(w, h, code);
    let out = dequantize(&heights, EdgeMode::Clamp);
    check_inside(&out, &codes);
    for y in 0..h {
        let row = out.row(y);
        // The whole rise stays between columns 31 and 32: nothing of it leaks sideways.
        assert!(
            row[32] - row[31] >= 155.0 / 255.0,
            "row {y}: {}",
            row[32] - row[31]
        );
        for x in 0..31 {
            assert!(row[x + 1] - row[x] <= 1.0 / 255.0, "row {y}, column {x}");
        }
    }
}

#[test]
fn the_same_bits_on_1_2_and_7_threads() {
    let (heights, _) = from_codes(97, 61, |x, y| {
        ((smooth(x, y) * 200.0) as u32 + hash(x, y) % 3) as u8
    });
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| dequantize(&heights, EdgeMode::Wrap))
    };
    let one = on(1);
    for t in [2, 7] {
        let other = on(t);
        let same = one
            .data()
            .iter()
            .zip(other.data())
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{t} threads");
    }
}

/// `height2normal` of `input` into `output` on the whole-map path (`StreamTuning::whole`), 2
/// threads: the reference the streamed runs are compared with.
fn whole_map_run(
    input: &Path,
    output: &Path,
    mode: Dequantize,
    edge: EdgeMode,
) -> bumpbake::commands::Height2NormalReport {
    let tuning = StreamTuning {
        whole: true,
        ..StreamTuning::default()
    };
    height2normal_tuned(input, output, &options(mode, edge), &threads(2), &tuning).unwrap()
}

/// No temporary output file (`.bumpbake-*`) is left in `dir`.
fn assert_no_temporary_files(dir: &Path) {
    let left: Vec<_> = files_in(dir)
        .into_iter()
        .filter(|n| n.contains(".bumpbake-"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

fn write_png(path: &Path, w: usize, h: usize, samples: Samples) {
    let image = OutputImage {
        width: w,
        height: h,
        channels: 1,
        samples,
    };
    io::write_image(&image, path).unwrap();
}

fn options(dequantize: Dequantize, edge: EdgeMode) -> Height2NormalOptions {
    Height2NormalOptions {
        strength: Strength::Texels(30.0),
        edge,
        dequantize,
        ..Height2NormalOptions::default()
    }
}

fn threads(n: usize) -> RunOptions {
    RunOptions {
        threads: n,
        ..RunOptions::default()
    }
}

#[test]
fn sixteen_bit_maps_are_untouched_under_auto() {
    let dir = temp_dir();
    let (w, h) = (48, 40);
    let input = dir.path().join("h16.png");
    let codes = (0..w * h)
        .map(|i| (smooth(i % w, i / w) * 65535.0).round() as u16)
        .collect();
    write_png(&input, w, h, Samples::U16(codes));
    for edge in [EdgeMode::Wrap, EdgeMode::Clamp] {
        let (auto, off) = (dir.path().join("auto.png"), dir.path().join("off.png"));
        let report =
            height2normal(&input, &auto, &options(Dequantize::Auto, edge), &threads(2)).unwrap();
        assert!(!report.dequantized.applied, "{:?}", report.dequantized);
        height2normal(&input, &off, &options(Dequantize::Off, edge), &threads(2)).unwrap();
        assert_eq!(std::fs::read(&auto).unwrap(), std::fs::read(&off).unwrap());
    }
}

/// An 8-bit map, the same map saved as 16-bit (codes 257 q, or 256 q), streamed or not: `auto`
/// dequantises all three, and all give the bytes of the 8-bit map, on every thread count.
#[test]
fn an_8bit_map_saved_as_16bit_is_dequantized_like_the_8bit_map() {
    let dir = temp_dir();
    let (w, h) = (56, 34);
    let q: Vec<u8> = (0..w * h)
        .map(|i| (smooth(i % w, i / w) * 255.0).round() as u8)
        .collect();
    let (in8, in16) = (dir.path().join("h8.png"), dir.path().join("h16.png"));
    let in16s = dir.path().join("h16s.png");
    write_png(&in8, w, h, Samples::U8(q.clone()));
    write_png(
        &in16,
        w,
        h,
        Samples::U16(q.iter().map(|&c| 257 * u16::from(c)).collect()),
    );
    // Widened by a shift instead (256 q): read back as the same codes.
    write_png(
        &in16s,
        w,
        h,
        Samples::U16(q.iter().map(|&c| 256 * u16::from(c)).collect()),
    );
    for edge in [EdgeMode::Wrap, EdgeMode::Clamp] {
        let reference = dir.path().join("ref.png");
        let report = height2normal(
            &in8,
            &reference,
            &options(Dequantize::Auto, edge),
            &threads(1),
        )
        .unwrap();
        assert!(report.dequantized.applied);
        assert_eq!(report.kernel.filter, Filter::Central4);
        let expected = std::fs::read(&reference).unwrap();
        let plain = dir.path().join("plain.png");
        height2normal(&in8, &plain, &options(Dequantize::Off, edge), &threads(1)).unwrap();
        assert_ne!(
            std::fs::read(&plain).unwrap(),
            expected,
            "dequantizing changed nothing"
        );
        for n in [1, 2, 7] {
            for input in [&in8, &in16, &in16s] {
                let out = dir.path().join("out.png");
                let report =
                    height2normal(input, &out, &options(Dequantize::Auto, edge), &threads(n))
                        .unwrap();
                assert!(report.dequantized.applied, "{}", input.display());
                assert_eq!(
                    std::fs::read(&out).unwrap(),
                    expected,
                    "{edge}, {n} threads"
                );
            }
        }
    }
}

#[test]
fn json_says_what_was_done_and_why() {
    let dir = temp_dir();
    let input = dir.path().join("h8.png");
    write_png(
        &input,
        20,
        10,
        Samples::U8((0..200).map(|i| i as u8).collect()),
    );
    let json = |extra: &[&str]| -> serde_json::Value {
        let out = dir.path().join("n.png");
        let mut args = vec!["height2normal", s(&input), "-o", s(&out), "--json"];
        args.extend_from_slice(extra);
        serde_json::from_str(run_ok(&args).trim()).unwrap()
    };
    // The default is off (README: dequantising costs about 2.7 times the run).
    let default = json(&["--edge", "clamp"]);
    assert_eq!(default["dequantize"]["mode"], "off", "{default}");
    assert_eq!(default["dequantize"]["applied"], false, "{default}");
    assert_eq!(default["streamed"], true, "{default}");
    let auto = json(&["--dequantize", "auto"]);
    assert_eq!(auto["dequantize"]["mode"], "auto", "{auto}");
    assert_eq!(auto["dequantize"]["applied"], true, "{auto}");
    assert_eq!(auto["dequantize"]["why"], "8-bit input", "{auto}");
    assert_eq!(auto["options"]["filter"], "central4", "{auto}");
    let off = json(&["--dequantize", "off", "--edge", "clamp"]);
    assert_eq!(off["dequantize"]["applied"], false, "{off}");
    assert_eq!(off["options"]["filter"], "sobel", "{off}");
    assert_eq!(off["streamed"], true, "{off}");
}

/// `preview` computes its normal map from an 8-bit height map through the same decision: on
/// under `auto` (the shading changes), off on request, and it reports which.
#[test]
fn preview_dequantizes_the_normals_it_computes() {
    use bumpbake::commands::{preview, PreviewFiles, PreviewOptions};
    let dir = temp_dir();
    let input = dir.path().join("h8.png");
    let q: Vec<u8> = (0..32 * 32)
        .map(|i| (smooth(i % 32, i / 32) * 255.0).round() as u8)
        .collect();
    write_png(&input, 32, 32, Samples::U8(q));
    let render = |dequantize: Dequantize, name: &str| {
        let output = dir.path().join(name);
        let files = PreviewFiles {
            height: Some(input.clone()),
            normal: None,
            color: None,
            output: Some(output.clone()),
            error_out: None,
            sheet: None,
        };
        let mut options = PreviewOptions {
            dequantize,
            strength: Some(30.0),
            ..PreviewOptions::default()
        };
        (options.scene.width, options.scene.height) = (48, 48);
        let report = preview(&files, &options, &threads(1)).unwrap();
        (
            report.dequantized.expect("normals from the heights"),
            std::fs::read(output).unwrap(),
        )
    };
    let (auto, auto_png) = render(Dequantize::Auto, "auto.png");
    let (off, off_png) = render(Dequantize::Off, "off.png");
    assert!(auto.applied && !off.applied, "{auto:?} {off:?}");
    assert_ne!(auto_png, off_png);
}

/// A dequantised map of few rows (77) is read whole (the streamed stages would hold more), its
/// PNG decoded in two stages on two threads from 2 threads on (inflating beside unfiltering) and
/// in turn on one: the same bytes for 8- and 16-bit maps, and a file cut in half fails on every
/// count with the whole-image decoder's error, leaving no file.
#[test]
fn the_whole_map_read_on_two_threads_gives_the_bytes_and_errors_of_one() {
    let dir = temp_dir();
    let (w, h) = (203, 77);
    let q8: Vec<u8> = (0..w * h)
        .map(|i| (smooth(i % w, i / w) * 255.0).round() as u8)
        .collect();
    let q16: Vec<u16> = (0..w * h)
        .map(|i| (smooth(i % w, i / w) * 65535.0).round() as u16 ^ (hash(i % w, i / w) as u16 & 7))
        .collect();
    for (name, samples) in [("h8.png", Samples::U8(q8)), ("h16.png", Samples::U16(q16))] {
        let input = dir.path().join(name);
        write_png(&input, w, h, samples);
        let bytes_of = |t: usize| {
            let out = dir.path().join(format!("n{t}.png"));
            let report = height2normal(
                &input,
                &out,
                &options(Dequantize::On, EdgeMode::Wrap),
                &threads(t),
            )
            .unwrap();
            assert!(report.dequantized.applied);
            std::fs::read(&out).unwrap()
        };
        let one = bytes_of(1);
        for t in [2, 3, 7] {
            assert!(bytes_of(t) == one, "{name}: {t} threads");
        }
        let full = std::fs::read(&input).unwrap();
        let cut = dir.path().join(format!("cut_{name}"));
        std::fs::write(&cut, &full[..full.len() / 2]).unwrap();
        let error_of = |t: usize| {
            let out = dir.path().join(format!("cut{t}.png"));
            let e = height2normal(
                &cut,
                &out,
                &options(Dequantize::On, EdgeMode::Wrap),
                &threads(t),
            )
            .unwrap_err()
            .to_string();
            assert!(!out.exists(), "{name}: {t} threads left an output");
            e
        };
        // The `png` crate's whole-image decoder, frame at once, is the reference.
        let whole = io::read_image(&cut, &io::Limits::default())
            .expect_err(name)
            .to_string();
        assert!(whole.contains("cut_"), "{whole}");
        for t in [1, 2, 7] {
            assert_eq!(error_of(t), whole, "{name}: {t} threads");
        }
    }
    assert_no_temporary_files(dir.path());
}

/// The streamed dequantiser (maps of many blocks and bands, 8-bit, 16-bit on the 8-bit levels
/// by replication and by a shift, every edge mode, 1 to 3 threads) writes the bytes of the
/// whole-map path (the same dequantiser on the map in memory, then the same kernel and PNG
/// writer), and a file cut short fails on every count with no file left.
#[test]
fn a_dequantised_stream_writes_the_bytes_of_the_whole_map() {
    let dir = temp_dir();
    // Tall enough to stream (below about 2300 rows the whole map is smaller).
    let (w, h) = (37, 4200);
    let q: Vec<u8> = (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let v = (smooth(x, y) * 200.0).round() as u8 + u8::from(x > 20) * 40;
            if (500..506).contains(&y) && x < 4 {
                (hash(x, y) % 256) as u8
            } else {
                v
            }
        })
        .collect();
    let inputs = [
        ("h8.png", Samples::U8(q.clone()), Dequantize::Auto),
        (
            "h16.png",
            Samples::U16(q.iter().map(|&c| 257 * u16::from(c)).collect()),
            Dequantize::Auto,
        ),
        (
            "h16s.png",
            Samples::U16(q.iter().map(|&c| 256 * u16::from(c)).collect()),
            Dequantize::On,
        ),
    ];
    for (name, samples, mode) in inputs {
        let input = dir.path().join(name);
        write_png(&input, w, h, samples);
        for edge in [EdgeMode::Wrap, EdgeMode::Clamp, EdgeMode::Mirror] {
            let whole = dir.path().join("whole.png");
            let report = whole_map_run(&input, &whole, mode, edge);
            assert!(report.dequantized.applied && report.not_streamed.is_some());
            let expected = std::fs::read(&whole).unwrap();
            for t in [1, 2, 3] {
                let out = dir.path().join("out.png");
                let report =
                    height2normal(&input, &out, &options(mode, edge), &threads(t)).unwrap();
                assert!(report.dequantized.applied, "{name} {edge}");
                assert_eq!(report.not_streamed, None, "{name} {edge}");
                assert!(
                    std::fs::read(&out).unwrap() == expected,
                    "{name} {edge}, {t} threads: not the whole map's bytes"
                );
            }
        }
        let full = std::fs::read(&input).unwrap();
        for cut_at in [full.len() / 3, full.len() - 20] {
            let cut = dir.path().join(format!("cut_{name}"));
            std::fs::write(&cut, &full[..cut_at]).unwrap();
            let reference = io::read_image(&cut, &io::Limits::default())
                .expect_err(name)
                .to_string();
            for t in [1, 2, 3] {
                let out = dir.path().join(format!("cut{t}.png"));
                let e = height2normal(&cut, &out, &options(mode, EdgeMode::Wrap), &threads(t))
                    .unwrap_err()
                    .to_string();
                assert_eq!(e, reference, "{name} cut at {cut_at}, {t} threads");
                assert!(!out.exists(), "{name}: {t} threads left an output");
            }
        }
    }
    assert_no_temporary_files(dir.path());
}

/// A 16-bit map under `auto` whose first row is on the 8-bit levels is dequantised from the
/// start, a guess its other rows must bear out: one with a code off the levels is written as
/// `off` writes it, and one whose first rows are on both kinds of level (zeros) and the rest an
/// 8-bit map widened by a shift gives the bytes of that 8-bit map; streamed, on 1 and 2 threads.
#[test]
fn a_16bit_map_dequantised_from_its_first_row_is_checked_to_its_last() {
    let dir = temp_dir();
    // Tall enough to stream (as the test above).
    let (w, h) = (37, 4200);
    let q: Vec<u8> = (0..w * h)
        .map(|i| (smooth(i % w, i / w) * 200.0).round() as u8 + 20)
        .collect();
    // One code off the levels, far down.
    let off_levels = dir.path().join("off_levels.png");
    let mut codes: Vec<u16> = q.iter().map(|&c| 257 * u16::from(c)).collect();
    codes[3900 * w + 5] += 1;
    write_png(&off_levels, w, h, Samples::U16(codes));
    // The first rows all 0 (a multiple of 257 and of 256), the rest widened by a shift.
    let zeros = 3 * w;
    let q0: Vec<u8> = (0..w * h)
        .map(|i| if i < zeros { 0 } else { q[i] })
        .collect();
    let (shifted, q8) = (dir.path().join("shifted.png"), dir.path().join("q8.png"));
    write_png(
        &shifted,
        w,
        h,
        Samples::U16(q0.iter().map(|&c| 256 * u16::from(c)).collect()),
    );
    write_png(&q8, w, h, Samples::U8(q0));
    for edge in [EdgeMode::Wrap, EdgeMode::Clamp] {
        let (plain, eight) = (dir.path().join("plain.png"), dir.path().join("eight.png"));
        height2normal(
            &off_levels,
            &plain,
            &options(Dequantize::Off, edge),
            &threads(1),
        )
        .unwrap();
        let report =
            height2normal(&q8, &eight, &options(Dequantize::Auto, edge), &threads(1)).unwrap();
        assert!(report.dequantized.applied && report.not_streamed.is_none());
        // Each input, whether `auto` dequantises it, and the run whose bytes it must give.
        let cases = [(&off_levels, false, &plain), (&shifted, true, &eight)];
        for t in [1, 2] {
            for (input, applied, expected) in cases {
                let out = dir.path().join("out.png");
                let report =
                    height2normal(input, &out, &options(Dequantize::Auto, edge), &threads(t))
                        .unwrap();
                let name = input.display();
                assert_eq!(report.dequantized.applied, applied, "{name}, {edge}, {t}");
                assert_eq!(report.not_streamed, None, "{name}, {edge}, {t}");
                assert!(
                    std::fs::read(&out).unwrap() == std::fs::read(expected).unwrap(),
                    "{name}, {edge}, {t} threads: not the bytes of {}",
                    expected.display()
                );
            }
        }
    }
    assert_no_temporary_files(dir.path());
}

/// Dequantised TIFF outputs stream under `clamp` and `mirror` (the same samples as the whole
/// map's), and under `wrap` read the whole map, saying why; a 16-bit map off the 8-bit levels
/// under `on` streams once and writes the whole map's bytes.
#[test]
fn dequantised_tiff_outputs_stream_but_under_wrap() {
    let dir = temp_dir();
    let (w, h) = (9, 4200);
    let q: Vec<u8> = (0..w * h)
        .map(|i| (smooth(i % w, i / w) * 255.0).round() as u8)
        .collect();
    let input = dir.path().join("h8.png");
    write_png(&input, w, h, Samples::U8(q.clone()));
    for edge in [EdgeMode::Clamp, EdgeMode::Mirror, EdgeMode::Wrap] {
        let (out, whole) = (dir.path().join("s.tif"), dir.path().join("w.tif"));
        let report =
            height2normal(&input, &out, &options(Dequantize::On, edge), &threads(2)).unwrap();
        let reference = whole_map_run(&input, &whole, Dequantize::On, edge);
        assert!(report.dequantized.applied && reference.dequantized.applied);
        if edge == EdgeMode::Wrap {
            let why = report.not_streamed.expect("read whole");
            assert!(why.contains("PNG only"), "{why}");
        } else {
            assert_eq!(report.not_streamed, None, "{edge}");
        }
        let samples = |p: &Path| {
            io::read_image(p, &io::Limits::default())
                .unwrap()
                .into_samples()
        };
        assert!(
            samples(&out) == samples(&whole),
            "{edge}: not the whole map's samples"
        );
    }
    // Off the levels (one code in 10 not a multiple of 257): `on` streams it by round(255 h).
    let q16: Vec<u16> = q
        .iter()
        .enumerate()
        .map(|(i, &c)| 257 * u16::from(c) + u16::from(i % 10 == 0))
        .collect();
    let input16 = dir.path().join("h16.png");
    write_png(&input16, w, h, Samples::U16(q16));
    let (out, whole) = (dir.path().join("s.png"), dir.path().join("w.png"));
    let report = height2normal(
        &input16,
        &out,
        &options(Dequantize::On, EdgeMode::Wrap),
        &threads(2),
    )
    .unwrap();
    assert_eq!(report.not_streamed, None);
    whole_map_run(&input16, &whole, Dequantize::On, EdgeMode::Wrap);
    assert!(std::fs::read(&out).unwrap() == std::fs::read(&whole).unwrap());
}
