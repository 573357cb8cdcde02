//! `bumpbake height2normal` end to end through the built binary: every input and output format,
//! the JSON summary, determinism of files, and every kind of bad input.

use std::fs;
use std::path::{Path, PathBuf};

use bumpbake::image::Samples;
use bumpbake::io::{self, HeightChannel, Limits};
use image::{ImageBuffer, Luma, LumaA, Rgb, Rgba};

use crate::util::{crc32, files_in, run, run_ok, s, temp_dir};

const W: u32 = 48;
const H: u32 = 32;

/// A smooth tileable height in [0, 1].
fn height(x: u32, y: u32) -> f64 {
    let (u, v) = (x as f64 / W as f64, y as f64 / H as f64);
    0.5 + 0.45 * (2.0 * std::f64::consts::PI * u).sin() * (2.0 * std::f64::consts::PI * v).cos()
}

fn q8(x: u32, y: u32) -> u8 {
    (height(x, y) * 255.0).round() as u8
}
fn q16(x: u32, y: u32) -> u16 {
    (height(x, y) * 65535.0).round() as u16
}

/// The same 8-bit heights in every 8-bit container, and 16-bit / float versions.
fn write_inputs(dir: &Path) -> Vec<(PathBuf, &'static str)> {
    let mut files = Vec::new();
    let mut save = |name: &'static str, img: image::DynamicImage| {
        let path = dir.join(name);
        img.save(&path)
            .unwrap_or_else(|e| panic!("write {name}: {e}"));
        files.push((path, name));
    };
    save(
        "grey8.png",
        ImageBuffer::from_fn(W, H, |x, y| Luma([q8(x, y)])).into(),
    );
    save(
        "greyalpha8.png",
        ImageBuffer::from_fn(W, H, |x, y| LumaA([q8(x, y), 255])).into(),
    );
    save(
        "rgb8.png",
        ImageBuffer::from_fn(W, H, |x, y| Rgb([q8(x, y); 3])).into(),
    );
    save(
        "rgba8.png",
        ImageBuffer::from_fn(W, H, |x, y| Rgba([q8(x, y), q8(x, y), q8(x, y), 255])).into(),
    );
    save(
        "grey16.png",
        ImageBuffer::from_fn(W, H, |x, y| Luma([q16(x, y)])).into(),
    );
    save(
        "greyalpha16.png",
        ImageBuffer::from_fn(W, H, |x, y| LumaA([q16(x, y), 65535])).into(),
    );
    save(
        "rgb16.png",
        ImageBuffer::from_fn(W, H, |x, y| Rgb([q16(x, y); 3])).into(),
    );
    save(
        "rgba16.png",
        ImageBuffer::from_fn(W, H, |x, y| Rgba([q16(x, y), q16(x, y), q16(x, y), 65535])).into(),
    );
    save(
        "grey8.tif",
        ImageBuffer::from_fn(W, H, |x, y| Luma([q8(x, y)])).into(),
    );
    save(
        "grey16.tif",
        ImageBuffer::from_fn(W, H, |x, y| Luma([q16(x, y)])).into(),
    );
    save(
        "rgb8.tga",
        ImageBuffer::from_fn(W, H, |x, y| Rgb([q8(x, y); 3])).into(),
    );
    save(
        "grey8.jpg",
        ImageBuffer::from_fn(W, H, |x, y| Luma([q8(x, y)])).into(),
    );
    files
}

fn write_exr(path: &Path, channels: usize) {
    let n = (W * H) as usize;
    let values: Vec<f32> = (0..n)
        .flat_map(|i| {
            let h = height(i as u32 % W, i as u32 / W) as f32;
            vec![h; channels]
        })
        .collect();
    let image = bumpbake::image::OutputImage {
        width: W as usize,
        height: H as usize,
        channels,
        samples: Samples::F32(values),
    };
    io::write_image(&image, path).unwrap();
}

fn decode(path: &Path) -> bumpbake::image::RawImage {
    io::read_image(path, &Limits::default()).unwrap()
}

fn rgb8(path: &Path) -> Vec<u8> {
    match decode(path).samples() {
        Samples::U8(v) => v.to_vec(),
        other => panic!("expected 8-bit samples, got {} bits", other.bits()),
    }
}

#[test]
fn every_input_format_gives_the_same_normals() {
    let dir = temp_dir();
    let inputs = write_inputs(dir.path());
    write_exr(&dir.path().join("y.exr"), 1);
    write_exr(&dir.path().join("rgb.exr"), 3);
    let args = ["--strength", "6", "--filter", "central"];
    let bake = |input: &Path, name: &str| {
        let out = dir.path().join(format!("out-{name}.png"));
        let mut a = vec!["height2normal", s(input), "-o", s(&out)];
        a.extend(args);
        run_ok(&a);
        rgb8(&out)
    };
    // All 8-bit lossless containers hold the same codes, so the outputs are identical.
    let reference8 = bake(&inputs[0].0, "ref8");
    for (path, name) in &inputs {
        let got = bake(path, name);
        assert_eq!(got.len(), (W * H * 3) as usize, "{name}");
        if name.ends_with("8.png") || name.ends_with("8.tif") || name.ends_with(".tga") {
            assert_eq!(got, reference8, "{name} differs from grey8.png");
        }
        // 16-bit and lossy inputs: close to the 8-bit result (within quantisation), not equal.
        let worst = got
            .iter()
            .zip(&reference8)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        let allowed = if name.ends_with(".jpg") { 24 } else { 3 };
        assert!(
            worst <= allowed,
            "{name}: differs by {worst} codes from the 8-bit result"
        );
    }
    // 16-bit PNG, 16-bit TIFF and float EXR hold the same heights to 1/65535: equal up to one code.
    let p16 = bake(&dir.path().join("grey16.png"), "p16");
    for name in ["grey16.tif", "y.exr", "rgb.exr", "rgb16.png"] {
        let got = bake(&dir.path().join(name), name);
        let worst = got
            .iter()
            .zip(&p16)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(worst <= 1, "{name} vs grey16.png: {worst} codes");
    }
}

#[test]
fn sixteen_bit_heights_are_not_squeezed_through_8_bits() {
    // A gentle 16-bit ramp: 8-bit quantisation would make most texels exactly flat (terracing).
    let dir = temp_dir();
    let input = dir.path().join("ramp16.png");
    ImageBuffer::from_fn(256, 4, |x, _| Luma([(x * 8) as u16]))
        .save(&input)
        .unwrap();
    let out = dir.path().join("n.exr");
    run_ok(&[
        "height2normal",
        s(&input),
        "-o",
        s(&out),
        "--filter",
        "central",
        "--edge",
        "clamp",
        "--strength",
        "1000",
    ]);
    let img = decode(&out);
    let Samples::F32(v) = img.samples() else {
        panic!("float output expected")
    };
    // Slope per texel: 1000 * 8 / 65535; every interior texel shows it (8-bit input would not).
    let slope = 1000.0 * 8.0 / 65535.0;
    let expected_x = -slope / (1.0f64 + slope * slope).sqrt();
    for x in 1..255 {
        let nx = f64::from(v[(256 + x) * 3]);
        assert!(
            (nx - expected_x).abs() < 1e-5,
            "texel {x}: {nx} vs {expected_x}"
        );
    }
}

#[test]
fn every_output_format_and_layout() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    ImageBuffer::from_fn(W, H, |x, y| Luma([q16(x, y)]))
        .save(&input)
        .unwrap();
    let out = |name: &str| dir.path().join(name);
    let base = ["--strength", "5"];
    let go = |o: &Path, extra: &[&str]| {
        let mut a = vec!["height2normal", s(&input), "-o", s(o)];
        a.extend(base);
        a.extend(extra);
        run_ok(&a);
        decode(o)
    };
    let png8 = go(&out("a.png"), &[]);
    let png16 = go(&out("b.png"), &["--bits", "16"]);
    let tif16 = go(&out("c.tif"), &["--bits", "16"]);
    let exr = go(&out("d.exr"), &[]);
    let rg8 = go(&out("e.png"), &["--channels", "rg"]);
    let rgexr = go(&out("f.exr"), &["--channels", "rg"]);
    assert_eq!((png8.channels(), png8.samples().bits()), (3, 8));
    assert_eq!((png16.channels(), png16.samples().bits()), (3, 16));
    assert_eq!(png16.samples(), tif16.samples());
    assert_eq!((exr.channels(), exr.samples().bits()), (3, 32));
    assert_eq!(rgexr.channels(), 2);
    let n = (W * H) as usize;
    for i in 0..n {
        // Every storage holds the same unit normal, within its quantisation.
        let f = [exr.unit(i, 0), exr.unit(i, 1), exr.unit(i, 2)];
        assert!(((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) - 1.0).abs() < 1e-5);
        for (c, &fc) in f.iter().enumerate() {
            let from8 = png8.unit(i, c) * 2.0 - 1.0;
            let from16 = png16.unit(i, c) * 2.0 - 1.0;
            assert!(
                (from8 - fc).abs() <= 1.0 / 255.0 + 1e-6,
                "8-bit texel {i} channel {c}"
            );
            assert!(
                (from16 - fc).abs() <= 1.0 / 65535.0 + 1e-6,
                "16-bit texel {i} channel {c}"
            );
        }
        // rg in PNG: red and green as in rgb, blue 0.
        assert_eq!(rg8.unit(i, 0), png8.unit(i, 0));
        assert_eq!(rg8.unit(i, 1), png8.unit(i, 1));
        assert_eq!(rg8.unit(i, 2), 0.0);
        assert_eq!(rgexr.unit(i, 0), f[0]);
        assert_eq!(rgexr.unit(i, 1), f[1]);
    }
}

#[test]
fn flat_input_gives_the_rounded_flat_colour() {
    let dir = temp_dir();
    let input = dir.path().join("flat.png");
    ImageBuffer::from_fn(8, 8, |_, _| Luma([77u8]))
        .save(&input)
        .unwrap();
    let out = dir.path().join("n.png");
    run_ok(&[
        "height2normal",
        s(&input),
        "-o",
        s(&out),
        "--strength",
        "1e30",
    ]);
    assert!(rgb8(&out).chunks(3).all(|c| c == [128, 128, 255]));
}

#[test]
fn exr_output_is_byte_identical_across_runs_and_thread_counts() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    ImageBuffer::from_fn(300, 200, |x, y| Luma([((x * 37 + y * 101) % 65536) as u16]))
        .save(&input)
        .unwrap();
    let outputs: Vec<Vec<u8>> = ["1", "2", "7", "2"]
        .iter()
        .enumerate()
        .map(|(i, threads)| {
            let out = dir.path().join(format!("n{i}.exr"));
            run_ok(&[
                "height2normal",
                s(&input),
                "-o",
                s(&out),
                "--threads",
                threads,
                "--density",
                "1.5",
            ]);
            fs::read(&out).unwrap()
        })
        .collect();
    for o in &outputs[1..] {
        assert!(o == &outputs[0], "EXR bytes differ between runs");
    }
}

/// `--exr-compression none` stores the same f32 normals as the default ZIP, uncompressed (the
/// header says so, and the file holds 12 bytes a texel plus its container), on the streamed path
/// (density 1, 16-bit input: a decode thread) for every thread count, byte for byte; an unknown
/// choice is a usage error naming the choices.
#[test]
fn exr_compression_none_stores_the_zip_outputs_samples_uncompressed() {
    use exr::prelude::*;
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    ImageBuffer::from_fn(300, 270, |x, y| Luma([((x * 37 + y * 101) % 65536) as u16]))
        .save(&input)
        .unwrap();
    let write = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["height2normal", s(&input), "-o", s(&out), "--edge", "clamp"];
        args.extend_from_slice(extra);
        let json = run_ok(&[&args[..], &["--json"]].concat());
        assert!(json.contains("\"streamed\":true"), "{json}");
        out
    };
    let zip = write("zip.exr", &[]);
    let none: Vec<Vec<u8>> = ["1", "2", "7"]
        .iter()
        .map(|t| {
            let out = write(
                &format!("none{t}.exr"),
                &["--exr-compression", "none", "--threads", t],
            );
            fs::read(out).unwrap()
        })
        .collect();
    assert!(
        none.iter().all(|b| b == &none[0]),
        "bytes differ by thread count"
    );
    assert!(none[0].len() >= 300 * 270 * 12, "{} bytes", none[0].len());
    let pixels = |path: &Path, want: Compression| {
        let image = read_all_flat_layers_from_file(path).unwrap();
        let layer = &image.layer_data[0];
        assert_eq!(layer.encoding.compression, want, "{}", path.display());
        layer
            .channel_data
            .list
            .iter()
            .map(|c| match &c.sample_data {
                FlatSamples::F32(v) => v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>(),
                _ => panic!("not f32"),
            })
            .collect::<Vec<_>>()
    };
    let none_path = dir.path().join("none2.exr");
    assert_eq!(
        pixels(&zip, Compression::ZIP16),
        pixels(&none_path, Compression::Uncompressed)
    );
    let bad = run(&[
        "height2normal",
        s(&input),
        "-o",
        s(&none_path),
        "--exr-compression",
        "lz4",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("zip") && err.contains("none"), "{err}");
}

#[cfg(unix)]
#[test]
fn outputs_are_readable_by_others_and_keep_the_replaced_files_mode() {
    use std::os::unix::fs::PermissionsExt;
    let dir = temp_dir();
    let input = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/gaussian-8bit.png");
    let out = dir.path().join("n.png");
    run_ok(&["height2normal", input, "-o", s(&out)]);
    let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(
        mode(&out),
        0o644,
        "a new output is 0644, not the temporary file's 0600"
    );
    fs::set_permissions(&out, fs::Permissions::from_mode(0o640)).unwrap();
    run_ok(&["height2normal", input, "-o", s(&out)]);
    assert_eq!(mode(&out), 0o640, "a replaced output keeps its mode");
}

#[test]
fn json_summary_describes_the_run() {
    let dir = temp_dir();
    let out = dir.path().join("n.png");
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/sine-16bit.png");
    let started = std::time::Instant::now();
    let stdout = run_ok(&[
        "height2normal",
        fixture,
        "-o",
        s(&out),
        "--world-height",
        "0.1",
        "--world-width",
        "2",
        "--json",
    ]);
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
    assert_eq!(v["width"], 256);
    assert_eq!(v["input_bits"], 16);
    // S = H * N / W = 0.1 * 256 / 2.
    assert!((v["options"]["strength"].as_f64().unwrap() - 12.8).abs() < 1e-6);
    // The run's own time: a number, and no longer than the whole process took as seen from here.
    let time_ms = v["time_ms"].as_f64().expect("time_ms is a number");
    assert!(
        time_ms > 0.0 && time_ms <= wall_ms,
        "time_ms {time_ms}, wall {wall_ms} ms"
    );
}

/// Runs a failing command and checks exit 1, the file named, and no output (or temp file) left.
fn assert_fails(dir: &Path, args: &[&str], names: &str) {
    let before = files_in(dir);
    let out = run(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
    assert!(
        stderr.contains(names),
        "{args:?}: message does not name {names}: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(files_in(dir), before, "{args:?} left files behind");
}

#[test]
fn bad_inputs_fail_cleanly_and_leave_nothing() {
    let dir = temp_dir();
    let d = dir.path();
    let out = d.join("out.png");
    let o = s(&out);

    let missing = d.join("missing.png");
    assert_fails(d, &["height2normal", s(&missing), "-o", o], "missing.png");

    let empty = d.join("empty.png");
    fs::write(&empty, b"").unwrap();
    assert_fails(d, &["height2normal", s(&empty), "-o", o], "empty.png");

    let text = d.join("notes.png");
    fs::write(&text, b"these are not the pixels you are looking for\n").unwrap();
    assert_fails(d, &["height2normal", s(&text), "-o", o], "notes.png");

    let good = d.join("good.png");
    ImageBuffer::from_fn(64, 64, |x, y| Luma([((x * y) % 256) as u8]))
        .save(&good)
        .unwrap();
    let bytes = fs::read(&good).unwrap();
    let truncated = d.join("truncated.png");
    fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    assert_fails(
        d,
        &["height2normal", s(&truncated), "-o", o],
        "truncated.png",
    );

    // A valid PNG header claiming 100000 x 100000 pixels, with a correct CRC.
    let huge = d.join("huge.png");
    fs::write(&huge, forged_png(100_000, 100_000)).unwrap();
    assert_fails(d, &["height2normal", s(&huge), "-o", o], "huge.png");

    // The same for OpenEXR: a real header edited to claim a vast data window.
    let exr = d.join("huge.exr");
    fs::write(&exr, forged_exr(d)).unwrap();
    assert_fails(d, &["height2normal", s(&exr), "-o", o], "huge.exr");

    // A two-part OpenEXR whose small first part hides a vast second one.
    let parts = d.join("parts.exr");
    fs::write(&parts, forged_two_part_exr(d)).unwrap();
    assert_fails(d, &["height2normal", s(&parts), "-o", o], "parts.exr");
    let stderr = String::from_utf8(run(&["height2normal", s(&parts), "-o", o]).stderr).unwrap();
    assert!(stderr.contains("above the limit"), "{stderr}");

    // Unwritable outputs: a directory that does not exist, and one under a regular file.
    assert_fails(
        d,
        &[
            "height2normal",
            s(&good),
            "-o",
            s(&d.join("no/such/dir/out.png")),
        ],
        "out.png",
    );
    assert_fails(
        d,
        &[
            "height2normal",
            s(&good),
            "-o",
            s(&d.join("good.png/out.png")),
        ],
        "out.png",
    );

    // Output = input, by the same path and through another spelling of it.
    // The output naming the input, however spelled: a usage error (exit 2), as a batch plan
    // refuses it, the input untouched and nothing left.
    let spelled = format!("{}/./good.png", d.display());
    for output in [s(&good), spelled.as_str()] {
        let before = files_in(d);
        let out = run(&["height2normal", s(&good), "-o", output]);
        assert_eq!(out.status.code(), Some(2), "{output}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("good.png"));
        assert_eq!(files_in(d), before);
        assert_eq!(fs::read(&good).unwrap(), bytes, "the input was modified");
    }

    // An unknown output extension: a usage error (exit 2), found before the input is read.
    let before = files_in(d);
    let out = run(&["height2normal", s(&good), "-o", s(&d.join("out.bmp"))]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("out.bmp"), "{stderr}");
    assert_eq!(files_in(d), before);
}

#[test]
fn usage_errors_exit_2() {
    for args in [
        vec!["height2normal"],
        vec!["height2normal", "a.png", "-o", "b.png", "--filter", "bogus"],
        vec![
            "height2normal",
            "a.png",
            "-o",
            "b.png",
            "--strength",
            "2",
            "--world-height",
            "1",
            "--world-width",
            "2",
        ],
        vec![
            "height2normal",
            "a.png",
            "-o",
            "b.png",
            "--world-height",
            "1",
        ],
        vec!["frobnicate"],
    ] {
        assert_eq!(run(&args).status.code(), Some(2), "{args:?}");
    }
}

#[test]
fn bad_option_values_are_usage_errors_without_output() {
    let dir = temp_dir();
    let good = dir.path().join("good.png");
    ImageBuffer::from_fn(8, 8, |x, _| Luma([x as u8 * 30]))
        .save(&good)
        .unwrap();
    let o = dir.path().join("o.png");
    for (extra, says) in [
        ("--density=0", "density"),
        ("--density=-2", "density"),
        ("--strength=-1", "strength"),
        ("--strength=NaN", "strength"),
    ] {
        // A value the library refuses is a usage error (exit 2), like clap's own refusals.
        let before = files_in(dir.path());
        let out = run(&["height2normal", s(&good), "-o", s(&o), extra]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra}: {stderr}");
        assert!(stderr.contains(says), "{extra}: {stderr}");
        assert_eq!(files_in(dir.path()), before, "{extra} left a file");
    }
    assert_fails(
        dir.path(),
        &["height2normal", s(&good), "-o", s(&o), "--channel", "a"],
        "good.png",
    );
}

fn forged_png(width: u32, height: u32) -> Vec<u8> {
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(width.to_be_bytes());
    ihdr.extend(height.to_be_bytes());
    ihdr.extend([16, 0, 0, 0, 0]);
    let mut file = b"\x89PNG\r\n\x1a\n".to_vec();
    file.extend(13u32.to_be_bytes());
    file.extend(&ihdr);
    file.extend(crc32(&ihdr).to_be_bytes());
    file.extend([0, 0, 0, 0]);
    file.extend(b"IDAT");
    file.extend(crc32(b"IDAT").to_be_bytes());
    file
}

/// A small real EXR whose dataWindow attribute is rewritten to claim 100000 x 100000 pixels.
fn forged_exr(dir: &Path) -> Vec<u8> {
    let path = dir.join("small-for-forging.exr");
    write_exr(&path, 1);
    let mut bytes = fs::read(&path).unwrap();
    fs::remove_file(&path).unwrap();
    let key = b"dataWindow\0box2i\0";
    let at = bytes
        .windows(key.len())
        .position(|w| w == key)
        .expect("dataWindow attribute")
        + key.len()
        + 4;
    // box2i: xMin, yMin, xMax, yMax as little-endian i32.
    bytes[at + 8..at + 12].copy_from_slice(&99_999i32.to_le_bytes());
    bytes[at + 12..at + 16].copy_from_slice(&99_999i32.to_le_bytes());
    bytes
}

/// With dequantisation off (`--dequantize auto` turns 8-bit inputs smooth, then central4:
/// `tests/suite/dequantize.rs`).
#[test]
fn auto_filter_follows_the_input_precision() {
    let dir = temp_dir();
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");
    for (input, expected) in [
        ("gaussian-8bit.png", "sobel"),
        ("sine-16bit.png", "central4"),
    ] {
        let input = format!("{fixtures}/{input}");
        let auto = dir.path().join("auto.png");
        let named = dir.path().join("named.png");
        let stdout = run_ok(&[
            "height2normal",
            &input,
            "-o",
            s(&auto),
            "--strength",
            "8",
            "--dequantize",
            "off",
            "--json",
        ]);
        let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
        assert_eq!(v["options"]["filter"], expected);
        run_ok(&[
            "height2normal",
            &input,
            "-o",
            s(&named),
            "--strength",
            "8",
            "--dequantize",
            "off",
            "--filter",
            expected,
        ]);
        assert_eq!(rgb8(&auto), rgb8(&named));
    }
}

/// A real two-part EXR (two 8 x 8 layers) whose second dataWindow claims 100000 x 100000 pixels.
fn forged_two_part_exr(dir: &Path) -> Vec<u8> {
    use exr::prelude::*;
    let path = dir.join("two-parts-for-forging.exr");
    let layer = |name: &str| {
        Layer::new(
            (8, 8),
            LayerAttributes::named(name),
            Encoding::UNCOMPRESSED,
            AnyChannels::sort(SmallVec::from_vec(vec![AnyChannel::new(
                "Y",
                FlatSamples::F32(vec![0.5; 64]),
            )])),
        )
    };
    Image::from_layers(
        ImageAttributes::new(IntegerBounds::from_dimensions((8, 8))),
        SmallVec::from_vec(vec![layer("a"), layer("b")]),
    )
    .write()
    .to_file(&path)
    .unwrap();
    let mut bytes = fs::read(&path).unwrap();
    fs::remove_file(&path).unwrap();
    let key = b"dataWindow\0box2i\0";
    let at = bytes
        .windows(key.len())
        .enumerate()
        .filter(|(_, w)| *w == key)
        .map(|(i, _)| i)
        .nth(1)
        .expect("second dataWindow")
        + key.len()
        + 4;
    bytes[at + 8..at + 12].copy_from_slice(&99_999i32.to_le_bytes());
    bytes[at + 12..at + 16].copy_from_slice(&99_999i32.to_le_bytes());
    bytes
}

#[test]
fn streamed_png_heights_equal_the_whole_image_decode() {
    let dir = temp_dir();
    let inputs = write_inputs(dir.path());
    for (path, name) in inputs.iter().filter(|(_, n)| n.ends_with(".png")) {
        for channel in [HeightChannel::Luma, HeightChannel::G, HeightChannel::Avg] {
            let (streamed, info) = io::read_height(path, channel, &Limits::default()).unwrap();
            let whole = io::height_from_image(&decode(path), channel).unwrap();
            assert_eq!(streamed, whole, "{name} {channel:?}");
            assert_eq!(info.bits, decode(path).samples().bits(), "{name}");
        }
    }
    // A truncated PNG fails on the streamed path too, naming the file.
    let bytes = fs::read(&inputs[4].0).unwrap();
    let cut = dir.path().join("cut.png");
    fs::write(&cut, &bytes[..bytes.len() - 40]).unwrap();
    let err = io::read_height(&cut, HeightChannel::Luma, &Limits::default()).unwrap_err();
    assert!(err.to_string().contains("cut.png"), "{err}");
}

#[test]
fn png_compression_trades_size_for_time_with_the_same_pixels() {
    let dir = temp_dir();
    let input = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/sine-16bit.png");
    let mut sizes = Vec::new();
    let mut pixels = Vec::new();
    for level in ["fast", "balanced", "high"] {
        for bits in ["8", "16"] {
            let out = dir.path().join(format!("n-{level}-{bits}.png"));
            run_ok(&[
                "height2normal",
                input,
                "-o",
                s(&out),
                "--strength",
                "8",
                "--bits",
                bits,
                "--png-compression",
                level,
            ]);
            if bits == "8" {
                sizes.push(fs::metadata(&out).unwrap().len());
                pixels.push(rgb8(&out));
            }
        }
    }
    assert!(
        pixels.iter().all(|p| *p == pixels[0]),
        "compression changed pixels"
    );
    // Deflate at a higher level never does worse than fdeflate's fast mode on a smooth map.
    assert!(
        sizes[2] <= sizes[0],
        "high {} vs fast {} bytes",
        sizes[2],
        sizes[0]
    );
    let bad = run(&[
        "height2normal",
        input,
        "-o",
        s(&dir.path().join("x.png")),
        "--png-compression",
        "max",
    ]);
    assert_eq!(bad.status.code(), Some(2));
}
