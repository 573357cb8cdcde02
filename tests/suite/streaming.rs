//! The streamed `height2normal` path (PNG heights in, PNG out in every layout PNG holds: 8/16-bit,
//! rgb and rg; density 1) against the whole-image path: the same bytes for every filter, edge
//! mode, input depth and channel count, output layout, map size, band size and thread count; and a corrupt input
//! leaves nothing behind.

use std::path::Path;

use bumpbake::commands::{
    height2normal, height2normal_tuned, FilterChoice, Height2NormalOptions, NormalLayout,
    RunOptions, StreamTuning,
};
use bumpbake::heights::dequantize::Dequantize;
use bumpbake::io::{self, HeightChannel, Limits, PngCompression, WriteOptions};
use bumpbake::{
    encode_normal_image, write_normal_png, Bits, Channels, EdgeMode, Filter, HeightToNormals,
    OutputImage, Samples, Storage,
};

use crate::util::{crc32, files_in, png_chunk, run, s, temp_dir};

/// A detailed, deterministic height field: a hash of the texel, so every stencil tap matters.
fn sample(x: usize, y: usize, c: usize, seed: u32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x9e37_79b1)
        ^ (y as u32).wrapping_mul(0x85eb_ca77)
        ^ (c as u32).wrapping_mul(0xc2b2_ae3d)
        ^ seed;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h
}

/// Writes a `width` x `height` PNG height map of `channels` (1 or 3) samples of `bits` (8 or 16).
fn write_heights(path: &Path, width: usize, height: usize, channels: usize, bits: u32) {
    let n = width * height * channels;
    let at = |i: usize| {
        sample(
            i / channels % width,
            i / channels / width,
            i % channels,
            bits,
        )
    };
    let samples = if bits == 8 {
        Samples::U8((0..n).map(|i| at(i) as u8).collect())
    } else {
        Samples::U16((0..n).map(|i| at(i) as u16).collect())
    };
    let image = OutputImage {
        width,
        height,
        channels,
        samples,
    };
    io::write_image(&image, path).expect("write the height map");
}

/// The whole-image path, through the library's functions: decode, extract, kernel, banded writer,
/// in the output layout of `options`.
fn whole_image(input: &Path, output: &Path, options: &Height2NormalOptions) {
    let image = io::read_image(input, &Limits::default()).expect("read");
    let heights = io::height_from_image(&image, HeightChannel::default()).expect("heights");
    let kernel = options
        .kernel(image.info().bits, heights.width())
        .expect("kernel options");
    let NormalLayout { bits, channels } = options.layout;
    write_normal_png(
        &heights,
        &kernel,
        bits,
        channels,
        output,
        &WriteOptions::default(),
        0,
    )
    .expect("write");
}

/// The output layouts PNG holds: 8-bit rgb and the ones streamed since (16-bit rgb, rg8, rg16).
const LAYOUTS: [NormalLayout; 4] = [
    NormalLayout {
        bits: Bits::Eight,
        channels: Channels::Rgb,
    },
    NormalLayout {
        bits: Bits::Sixteen,
        channels: Channels::Rgb,
    },
    NormalLayout {
        bits: Bits::Eight,
        channels: Channels::Rg,
    },
    NormalLayout {
        bits: Bits::Sixteen,
        channels: Channels::Rg,
    },
];

/// (bits, channels) a report gives for `layout`: the whole-image path's.
fn reported(layout: NormalLayout) -> (u32, usize) {
    let bits = match layout.bits {
        Bits::Eight => 8,
        Bits::Sixteen => 16,
    };
    let channels = match layout.channels {
        Channels::Rgb => 3,
        Channels::Rg => 2,
    };
    (bits, channels)
}

fn threads(n: usize) -> RunOptions {
    RunOptions {
        threads: n,
        ..RunOptions::default()
    }
}

/// A streamed run in bands of `band_rows`.
fn streaming(band_rows: Option<usize>) -> StreamTuning {
    StreamTuning {
        band_rows,
        ..StreamTuning::default()
    }
}

/// Dequantisation off: these tests compare the streamed kernel with the whole-image one; the
/// dequantised path has its own (`tests/suite/dequantize.rs`).
fn options(filter: Filter, edge: EdgeMode) -> Height2NormalOptions {
    Height2NormalOptions {
        filter: FilterChoice::Named(filter),
        edge,
        dequantize: Dequantize::Off,
        ..Height2NormalOptions::default()
    }
}

/// Streams `input` with each band size and thread count and checks every output against the
/// whole-image one.
fn check_identical(
    dir: &Path,
    input: &Path,
    options: &Height2NormalOptions,
    bands: &[Option<usize>],
) {
    let reference = dir.join("reference.png");
    whole_image(input, &reference, options);
    let expected = std::fs::read(&reference).expect("reference bytes");
    let streamed = dir.join("streamed.png");
    for &band in bands {
        for n in [1, 3] {
            let report =
                height2normal_tuned(input, &streamed, options, &threads(n), &streaming(band))
                    .unwrap_or_else(|e| panic!("{options:?} band {band:?}: {e}"));
            assert_eq!((report.bits, report.channels), reported(options.layout));
            assert_eq!(report.not_streamed, None, "{options:?} band {band:?}");
            let got = std::fs::read(&streamed).expect("streamed bytes");
            assert!(
                got == expected,
                "{}: {options:?}, band {band:?}, {n} threads: bytes differ",
                input.display()
            );
        }
    }
}

#[test]
fn every_filter_and_edge_mode_streams_the_whole_image_bytes() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    // Taller than several bands of 3 rows, not a multiple of them.
    write_heights(&input, 11, 20, 1, 16);
    for layout in LAYOUTS {
        for filter in Filter::ALL {
            for edge in EdgeMode::ALL {
                let options = Height2NormalOptions {
                    layout,
                    ..options(filter, edge)
                };
                check_identical(dir.path(), &input, &options, &[Some(1), Some(3), None]);
            }
        }
    }
}

#[test]
fn every_depth_channel_count_and_size_streams_the_whole_image_bytes() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    let sizes = [(1, 1), (6, 1), (5, 2), (3, 7), (4, 3), (7, 5), (9, 26)];
    for (width, height) in sizes {
        for channels in [1, 3] {
            for bits in [8, 16] {
                write_heights(&input, width, height, channels, bits);
                // The widest stencil (central6, r = 3), the widest smoothing (farid5) and the
                // commonest (sobel), which reach past short maps' borders many times over.
                for filter in [
                    Filter::Central6,
                    Filter::Farid5,
                    Filter::Sobel,
                    Filter::Forward,
                ] {
                    for edge in EdgeMode::ALL {
                        for layout in LAYOUTS {
                            let options = Height2NormalOptions {
                                layout,
                                ..options(filter, edge)
                            };
                            check_identical(
                                dir.path(),
                                &input,
                                &options,
                                &[Some(1), Some(2), None],
                            );
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn auto_filter_and_channel_choice_stream_the_whole_image_bytes() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    write_heights(&input, 8, 13, 3, 8);
    // Filter `auto` with dequantisation off (on, the 8-bit map takes the whole-image path).
    let auto = Height2NormalOptions {
        dequantize: Dequantize::Off,
        ..Height2NormalOptions::default()
    };
    check_identical(dir.path(), &input, &auto, &[Some(4), None]);
    // The commands' own entry point too, with its default bands.
    let out = dir.path().join("cmd.png");
    let report = height2normal(&input, &out, &auto, &threads(0)).expect("height2normal");
    assert_eq!(report.kernel.filter, Filter::Sobel, "auto on 8-bit input");
    assert_eq!(report.source.bits, 8);
}

/// A PNG cut at half its length: the run fails and leaves no output and no temporary file,
/// whether the error comes before the first band is written or after several.
#[test]
fn a_truncated_png_fails_leaving_nothing() {
    let dir = temp_dir();
    let full = dir.path().join("full.png");
    write_heights(&full, 64, 64, 1, 16);
    let bytes = std::fs::read(&full).expect("read");
    let input = dir.path().join("cut.png");
    std::fs::write(&input, &bytes[..bytes.len() / 2]).expect("write");
    std::fs::remove_file(&full).expect("remove");
    for edge in EdgeMode::ALL {
        for band in [Some(2), None] {
            let out = dir.path().join("out.png");
            let err = height2normal_tuned(
                &input,
                &out,
                &options(Filter::Sobel, edge),
                &threads(2),
                &streaming(band),
            );
            assert!(
                err.is_err(),
                "{edge:?} {band:?}: a truncated file must fail"
            );
            assert_eq!(files_in(dir.path()), ["cut.png"], "{edge:?} {band:?}");
        }
    }
    let out = dir.path().join("out.png");
    let result = run(&["height2normal", s(&input), "-o", s(&out), "--edge", "clamp"]);
    assert_eq!(
        result.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&result.stderr)
    );
    assert_eq!(files_in(dir.path()), ["cut.png"]);
}

/// The report says whether the run streamed and, when it did not, why: every edge mode streams
/// (wrap too, its first rows written last), to PNG, TIFF and OpenEXR; density 2 does not.
#[test]
fn the_report_says_whether_the_run_streamed() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    write_heights(&input, 16, 9, 1, 16);
    let run_opts = RunOptions::default();
    let report = |edge: EdgeMode, out: &str| {
        let options = Height2NormalOptions {
            edge,
            ..Height2NormalOptions::default()
        };
        height2normal(&input, &dir.path().join(out), &options, &run_opts).unwrap()
    };
    assert_eq!(report(EdgeMode::Clamp, "c.png").not_streamed, None);
    assert_eq!(report(EdgeMode::Mirror, "m.png").not_streamed, None);
    assert_eq!(report(EdgeMode::Wrap, "w.png").not_streamed, None);
    assert_eq!(report(EdgeMode::Wrap, "w.exr").not_streamed, None);
    assert_eq!(report(EdgeMode::Wrap, "w.tif").not_streamed, None);
    let dense = Height2NormalOptions {
        density: 2.0,
        ..Height2NormalOptions::default()
    };
    let why = height2normal(&input, &dir.path().join("d.png"), &dense, &run_opts)
        .unwrap()
        .not_streamed
        .expect("density 2 is not streamed");
    assert!(why.contains("density"), "{why}");
    let out = crate::util::run_ok(&[
        "height2normal",
        s(&input),
        "-o",
        s(&dir.path().join("j.png")),
        "--edge",
        "clamp",
        "--json",
    ]);
    let json: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(json["streamed"], true, "{json}");
}

#[cfg(target_os = "linux")]
#[test]
fn a_16384_wide_map_streams_with_the_default_limits_in_little_memory() {
    // 16384 texels wide (the terrain exports the issue names), 1024 rows to keep the debug build
    // quick (the full 16384 x 16384 and 32768 x 32768 runs are `make large-maps`). With the
    // default limits the streamed run holds O(width) bytes: it runs within a 64 MiB data
    // segment (`ulimit -d`), which the whole map's f32 heights alone (16384 x 1024 x 4 bytes,
    // 64 MiB) would not fit in. Its bytes are the whole-image path's.
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    write_heights(&input, 16384, 1024, 1, 16);
    let output = dir.path().join("n.png");
    let run = std::process::Command::new("sh")
        .arg("-c")
        .arg("ulimit -d 65536 && exec \"$0\" \"$@\"")
        .arg(crate::util::bin())
        .args(["height2normal", s(&input), "-o", s(&output)])
        .args(["--edge", "clamp", "--json"])
        .output()
        .expect("run sh");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(report["streamed"], true, "{report}");
    assert!(report["peak_rss_mib"].as_f64().unwrap() < 64.0, "{report}");
    let reference = dir.path().join("reference.png");
    let edge = Height2NormalOptions {
        edge: EdgeMode::Clamp,
        ..Height2NormalOptions::default()
    };
    whole_image(&input, &reference, &edge);
    assert!(std::fs::read(&reference).unwrap() == std::fs::read(&output).unwrap());
}

/// The streamed OpenEXR estimate grows with the worker threads at least as fast as the run's
/// peak does: a ZIP write holds a few blocks a worker (and the allocator keeps what each thread
/// freed), so counting a fixed number of blocks, as the first banded writer's estimate did, let
/// a run at 8 threads go 15 MiB past the limit it had accepted (a hostile probe's finding). Each
/// run is given exactly the bytes it says it needs, and must pass.
#[test]
fn the_streamed_openexr_estimate_grows_with_the_threads_as_the_peak_does() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    write_heights(&input, 1024, 1024, 1, 16);
    let output = dir.path().join("n.exr");
    let base = [
        "height2normal",
        s(&input),
        "-o",
        s(&output),
        "--edge",
        "clamp",
    ];
    let needed = |threads: &str| -> u64 {
        let refused = run(&[&base[..], &["--threads", threads, "--max-memory", "1"]].concat());
        assert_eq!(refused.status.code(), Some(1));
        let err = String::from_utf8_lossy(&refused.stderr);
        let digits = err
            .split("would need ")
            .nth(1)
            .and_then(|t| t.split(' ').next())
            .unwrap_or_else(|| panic!("no figure in: {err}"));
        digits.parse().unwrap()
    };
    let peak = |threads: &str, limit: u64| -> f64 {
        let limit = limit.to_string();
        let args = [
            &base[..],
            &["--threads", threads, "--max-memory", &limit, "--json"],
        ]
        .concat();
        let ran = run(&args);
        let err = String::from_utf8_lossy(&ran.stderr);
        assert!(ran.status.success(), "--threads {threads}: {err}");
        let report: serde_json::Value = serde_json::from_slice(&ran.stdout).unwrap();
        assert_eq!(report["streamed"], true, "{report}");
        report["peak_rss_mib"].as_f64().unwrap()
    };
    let (one, eight) = (needed("1"), needed("8"));
    let grown = peak("8", eight) - peak("1", one);
    let counted = (eight - one) as f64 / (1 << 20) as f64;
    assert!(
        grown <= counted,
        "1 -> 8 threads: the peak grew {grown:.1} MiB, the estimate {counted:.1} MiB"
    );
}

/// The banded PNG writer behind both paths stores the pixels of the codec's own whole-image
/// encoder ([`encode_normal_image`] written by `io::write_image`) in every layout PNG holds: the
/// 16-bit and rg bands are the codec's codes, not a re-derivation of them.
#[test]
fn the_banded_png_writer_stores_the_codecs_pixels_in_every_layout() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    write_heights(&input, 13, 9, 1, 16);
    let image = io::read_image(&input, &Limits::default()).expect("read");
    let heights = io::height_from_image(&image, HeightChannel::default()).expect("heights");
    for layout in LAYOUTS {
        for edge in EdgeMode::ALL {
            let kernel = options(Filter::Central4, edge)
                .kernel(16, heights.width())
                .expect("kernel");
            let banded = dir.path().join("banded.png");
            let NormalLayout { bits, channels } = layout;
            write_normal_png(
                &heights,
                &kernel,
                bits,
                channels,
                &banded,
                &Default::default(),
                0,
            )
            .expect("banded");
            let source = HeightToNormals {
                heights: &heights,
                options: &kernel,
            };
            let codec = encode_normal_image(&source, Storage::Unorm(bits), channels).unwrap();
            let whole = dir.path().join("whole.png");
            io::write_image(&codec, &whole).expect("whole");
            let read = |p: &Path| io::read_image(p, &Limits::default()).expect("decode");
            let (a, b) = (read(&banded), read(&whole));
            assert_eq!(a.channels(), 3, "{layout:?}: rg is widened to RGB");
            assert_eq!(a.channels(), b.channels(), "{layout:?}");
            assert!(
                a.samples() == b.samples(),
                "{layout:?} {edge:?}: pixels differ"
            );
        }
    }
}

/// A 50 % truncated input on every output layout: exit 1 from the command line, and no output
/// or temporary file, whichever band the error comes in.
#[test]
fn a_truncated_png_fails_leaving_nothing_on_every_layout() {
    let dir = temp_dir();
    let full = dir.path().join("full.png");
    write_heights(&full, 48, 48, 1, 16);
    let bytes = std::fs::read(&full).expect("read");
    let input = dir.path().join("cut.png");
    std::fs::write(&input, &bytes[..bytes.len() / 2]).expect("write");
    std::fs::remove_file(&full).expect("remove");
    let out = dir.path().join("out.png");
    for layout in LAYOUTS {
        for edge in EdgeMode::ALL {
            for band in [Some(3), None] {
                let options = Height2NormalOptions {
                    layout,
                    ..options(Filter::Sobel, edge)
                };
                let result =
                    height2normal_tuned(&input, &out, &options, &threads(2), &streaming(band));
                assert!(result.is_err(), "{layout:?} {edge:?} {band:?}: must fail");
                assert_eq!(files_in(dir.path()), ["cut.png"], "{layout:?} {edge:?}");
            }
        }
        let (bits, channels) = reported(layout);
        let bits = bits.to_string();
        let channels = if channels == 2 { "rg" } else { "rgb" };
        let result = run(&[
            "height2normal",
            s(&input),
            "-o",
            s(&out),
            "--edge",
            "clamp",
            "--bits",
            &bits,
            "--channels",
            channels,
        ]);
        assert_eq!(
            result.status.code(),
            Some(1),
            "{layout:?}: {}",
            String::from_utf8_lossy(&result.stderr)
        );
        assert_eq!(files_in(dir.path()), ["cut.png"], "{layout:?}");
    }
}

/// `png` with its image data cut into IDAT chunks of the sizes in `sizes` (cycled): the same
/// image, as a writer that flushes at odd points would store it. The PNG specification lets the
/// compressed stream be split at any byte; a decoder must join the chunks.
fn rechunked(png: &[u8], sizes: &[usize]) -> Vec<u8> {
    let mut out = png[..8].to_vec();
    let mut data = Vec::new();
    let mut at = 8;
    let mut tail = Vec::new();
    while at < png.len() {
        let len = u32::from_be_bytes(png[at..at + 4].try_into().unwrap()) as usize;
        let kind = &png[at + 4..at + 8];
        let chunk = &png[at..at + 12 + len];
        match kind {
            b"IDAT" => data.extend_from_slice(&png[at + 8..at + 8 + len]),
            _ if data.is_empty() => out.extend_from_slice(chunk),
            _ => tail.extend_from_slice(chunk),
        }
        at += 12 + len;
    }
    let mut rest = &data[..];
    for &size in sizes.iter().cycle() {
        if rest.is_empty() {
            break;
        }
        let (piece, after) = rest.split_at(size.min(rest.len()));
        out.extend(png_chunk(b"IDAT", piece));
        rest = after;
    }
    out.extend_from_slice(&tail);
    out
}

#[test]
fn image_data_in_odd_sized_chunks_streams_the_same_bytes() {
    let dir = temp_dir();
    let d = dir.path();
    // Rows of 193 x 2 bytes (+1 filter byte) against chunks of 1 to 409 bytes: chunk ends fall
    // inside rows, inside the zlib header and inside the final checksum.
    let plain = d.join("plain.png");
    write_heights(&plain, 193, 67, 1, 16);
    let bytes = std::fs::read(&plain).unwrap();
    let odd = d.join("odd.png");
    std::fs::write(&odd, rechunked(&bytes, &[1, 2, 3, 5, 7, 11, 409, 1])).unwrap();
    // The cut file is a valid PNG of the same pixels (an independent decoder says so), with many
    // more IDAT chunks than the writer made.
    let decode = |p: &Path| {
        let mut reader =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()))
                .read_info()
                .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        reader.next_frame(&mut buf).unwrap();
        buf
    };
    assert_eq!(decode(&plain), decode(&odd));
    let count = |b: &[u8]| b.windows(4).filter(|w| w == b"IDAT").count();
    let odd_bytes = std::fs::read(&odd).unwrap();
    assert!(count(&odd_bytes) > 40 * count(&bytes), "rechunking failed");

    for edge in [EdgeMode::Clamp, EdgeMode::Wrap] {
        let options = options(Filter::Sobel, edge);
        let reference = d.join("reference.png");
        whole_image(&plain, &reference, &options);
        let expected = std::fs::read(&reference).unwrap();
        for band in [Some(1), Some(16), None] {
            let out = d.join("streamed.png");
            let report = height2normal_tuned(&odd, &out, &options, &threads(2), &streaming(band))
                .unwrap_or_else(|e| panic!("{edge:?} band {band:?}: {e}"));
            assert_eq!(report.not_streamed, None);
            assert!(
                std::fs::read(&out).unwrap() == expected,
                "{edge:?}, band {band:?}: odd chunks changed the output"
            );
        }
    }
}

/// Float outputs go through the banded OpenEXR writer (the kernel fills 16-line blocks, the map's
/// normals never held whole): the bytes of the whole-image path (`encode_normal_image`, then
/// `write_image`) for rgb and rg, every edge mode, heights not a multiple of the block or of the
/// 128-line group, and 1 and 3 threads.
#[test]
fn float_outputs_are_the_whole_image_bytes_band_by_band() {
    let dir = temp_dir();
    let d = dir.path();
    for (w, h) in [(1, 1), (29, 17), (64, 131)] {
        let input = d.join(format!("h{w}x{h}.png"));
        write_heights(&input, w, h, 1, 16);
        for channels in [Channels::Rgb, Channels::Rg] {
            for edge in EdgeMode::ALL {
                let options = Height2NormalOptions {
                    layout: NormalLayout {
                        bits: Bits::Sixteen,
                        channels,
                    },
                    ..options(Filter::Central4, edge)
                };
                let image = io::read_image(&input, &Limits::default()).unwrap();
                let heights = io::height_from_image(&image, HeightChannel::default()).unwrap();
                let kernel = options.kernel(image.info().bits, heights.width()).unwrap();
                let whole = encode_normal_image(
                    &HeightToNormals {
                        heights: &heights,
                        options: &kernel,
                    },
                    Storage::Float,
                    channels,
                )
                .unwrap();
                let reference = d.join("reference.exr");
                io::write_image(&whole, &reference).unwrap();
                for n in [1, 3] {
                    let out = d.join("banded.exr");
                    let report = height2normal(&input, &out, &options, &threads(n)).unwrap();
                    assert_eq!(report.bits, 32);
                    // Streamed from the PNG's rows (wrap: the last rows decoded first).
                    assert_eq!(report.not_streamed, None);
                    assert!(
                        std::fs::read(&out).unwrap() == std::fs::read(&reference).unwrap(),
                        "{w} x {h}, {channels:?}, {edge:?}, {n} threads"
                    );
                }
            }
        }
    }
}

/// The pixels of the PNG `bytes` as a strict reader takes them, written here from the PNG
/// specification and independent of bumpbake's reader and writer: the signature, every chunk's
/// CRC-32, IHDR first, the IDAT chunks consecutive, the zlib stream inflated with its Adler-32
/// checked (miniz_oxide), nothing after IEND, and the five filter types undone (9.2-9.4).
/// Returns (width, height, bit depth, samples as bytes).
fn strict_png_pixels(bytes: &[u8]) -> (usize, usize, u8, Vec<u8>) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "signature");
    let mut at = 8;
    let mut chunks: Vec<([u8; 4], &[u8])> = Vec::new();
    while at < bytes.len() {
        let len = u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
        let kind: [u8; 4] = bytes[at + 4..at + 8].try_into().unwrap();
        let data = &bytes[at + 8..at + 8 + len];
        let crc = u32::from_be_bytes(bytes[at + 8 + len..at + 12 + len].try_into().unwrap());
        assert_eq!(crc, crc32(&bytes[at + 4..at + 8 + len]), "CRC of {kind:?}");
        chunks.push((kind, data));
        at += 12 + len;
    }
    assert_eq!(at, bytes.len(), "no bytes after the last chunk");
    assert_eq!(&chunks[0].0, b"IHDR");
    assert_eq!(&chunks.last().unwrap().0, b"IEND");
    let ihdr = chunks[0].1;
    let width = u32::from_be_bytes(ihdr[0..4].try_into().unwrap()) as usize;
    let height = u32::from_be_bytes(ihdr[4..8].try_into().unwrap()) as usize;
    let depth = ihdr[8];
    assert_eq!(
        &ihdr[9..13],
        &[2, 0, 0, 0],
        "RGB, deflate, adaptive filters, no interlace"
    );
    let idat: Vec<usize> = (0..chunks.len())
        .filter(|&i| &chunks[i].0 == b"IDAT")
        .collect();
    assert!(
        idat.windows(2).all(|w| w[1] == w[0] + 1),
        "IDAT chunks consecutive"
    );
    let stream: Vec<u8> = idat.iter().flat_map(|&i| chunks[i].1.to_vec()).collect();
    let raw = miniz_oxide::inflate::decompress_to_vec_zlib(&stream)
        .unwrap_or_else(|e| panic!("zlib stream: {e:?}"));
    let bpp = 3 * usize::from(depth) / 8;
    let row = width * bpp;
    assert_eq!(raw.len(), height * (row + 1), "filtered rows");
    let mut out = vec![0u8; height * row];
    for y in 0..height {
        let kind = raw[y * (row + 1)];
        let line = &raw[y * (row + 1) + 1..(y + 1) * (row + 1)];
        for i in 0..row {
            let a = if i >= bpp { out[y * row + i - bpp] } else { 0 };
            let b = if y > 0 { out[(y - 1) * row + i] } else { 0 };
            let c = if y > 0 && i >= bpp {
                out[(y - 1) * row + i - bpp]
            } else {
                0
            };
            let predicted = match kind {
                0 => 0,
                1 => a,
                2 => b,
                3 => ((u16::from(a) + u16::from(b)) / 2) as u8,
                4 => {
                    let p = i16::from(a) + i16::from(b) - i16::from(c);
                    let (pa, pb, pc) = (
                        (p - i16::from(a)).abs(),
                        (p - i16::from(b)).abs(),
                        (p - i16::from(c)).abs(),
                    );
                    if pa <= pb && pa <= pc {
                        a
                    } else if pb <= pc {
                        b
                    } else {
                        c
                    }
                }
                k => panic!("filter type {k}"),
            };
            out[y * row + i] = line[i].wrapping_add(predicted);
        }
    }
    (width, height, depth, out)
}

/// The banded writer's files pass the strict reader above and hold the codec's pixels, with the
/// first rows written last (`wrap`) and without (`clamp`), in both depths, through stored blocks
/// longer than one (a row of 66 003 bytes), maps too short for any row to be written last, and
/// every compression level.
#[test]
fn banded_png_files_pass_a_strict_reader() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    for (w, h) in [(1, 1), (3, 2), (9, 3), (9, 4), (22_001, 5), (17, 40)] {
        write_heights(&input, w, h, 1, 16);
        let image = io::read_image(&input, &Limits::default()).expect("read");
        let heights = io::height_from_image(&image, HeightChannel::default()).expect("heights");
        for (bits, depth) in [(Bits::Eight, 8u8), (Bits::Sixteen, 16)] {
            for edge in [EdgeMode::Wrap, EdgeMode::Clamp] {
                for filter in [Filter::Sobel, Filter::Central4] {
                    let kernel = options(filter, edge).kernel(16, w).expect("kernel");
                    let source = HeightToNormals {
                        heights: &heights,
                        options: &kernel,
                    };
                    let codec =
                        encode_normal_image(&source, Storage::Unorm(bits), Channels::Rgb).unwrap();
                    let expected: Vec<u8> = match codec.samples {
                        Samples::U8(v) => v,
                        Samples::U16(v) => v.iter().flat_map(|s| s.to_be_bytes()).collect(),
                        _ => unreachable!("unorm storage"),
                    };
                    for compression in [PngCompression::Fast, PngCompression::Balanced] {
                        let out = dir.path().join("n.png");
                        let write = WriteOptions {
                            png_compression: compression,
                            ..WriteOptions::default()
                        };
                        write_normal_png(&heights, &kernel, bits, Channels::Rgb, &out, &write, 0)
                            .expect("write");
                        let got = strict_png_pixels(&std::fs::read(&out).unwrap());
                        let what = format!("{w}x{h} {bits:?} {edge:?} {filter:?} {compression:?}");
                        assert_eq!((got.0, got.1, got.2), (w, h, depth), "{what}");
                        assert!(got.3 == expected, "{what}: pixels differ");
                    }
                }
            }
        }
    }
}

/// TIFF outputs stream strip by strip with the bytes of the whole-image writer (the image crate's
/// TIFF encoder on the codec's samples), in both depths and channel layouts, every edge mode,
/// through maps of several strips (a 20 000-texel row is 60 000 bytes: 17 rows a strip), 1 and 3
/// threads.
#[test]
fn tiff_outputs_stream_the_whole_image_bytes() {
    let dir = temp_dir();
    let d = dir.path();
    for (w, h) in [(1, 1), (13, 9), (20_000, 40)] {
        let input = d.join(format!("h{w}x{h}.png"));
        write_heights(&input, w, h, 1, 16);
        let image = io::read_image(&input, &Limits::default()).unwrap();
        let heights = io::height_from_image(&image, HeightChannel::default()).unwrap();
        for layout in LAYOUTS {
            for edge in EdgeMode::ALL {
                let options = Height2NormalOptions {
                    layout,
                    ..options(Filter::Central4, edge)
                };
                let kernel = options.kernel(image.info().bits, heights.width()).unwrap();
                let source = HeightToNormals {
                    heights: &heights,
                    options: &kernel,
                };
                let whole =
                    encode_normal_image(&source, Storage::Unorm(layout.bits), layout.channels)
                        .unwrap();
                let reference = d.join("reference.tif");
                io::write_image(&whole, &reference).unwrap();
                let expected = std::fs::read(&reference).unwrap();
                for n in [1, 3] {
                    let out = d.join("streamed.tif");
                    let report = height2normal(&input, &out, &options, &threads(n)).unwrap();
                    assert_eq!(report.not_streamed, None);
                    assert_eq!((report.bits, report.channels), reported(layout));
                    assert!(
                        std::fs::read(&out).unwrap() == expected,
                        "{w} x {h}, {layout:?}, {edge:?}, {n} threads"
                    );
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// TIFF and OpenEXR inputs: strips, tiles and scan-line blocks streamed, against the whole-image
// readers (the image crate's and the tiff crate's whole-image reads, the exr crate's channel
// reader), which the streamed readers share no decoding code with beyond the crates' chunk
// expansion.

/// How a hand-written TIFF stores its samples.
#[derive(Clone, Copy, Debug)]
enum TiffChunks {
    /// Strips of this many rows.
    Strips(usize),
    /// Tiles of this width and height.
    Tiles(usize, usize),
}

/// The samples of a hand-written TIFF.
#[derive(Clone, Copy, Debug, PartialEq)]
enum TiffSamples {
    U8,
    U16,
    F32,
}

/// A little-endian baseline TIFF written by hand (TIFF 6.0: header, one IFD with its tags sorted,
/// out-of-line values after it, then the chunks), uncompressed, chunky, grey (1 channel) or RGB
/// (3). The IFD comes first, so a file cut short still opens and fails in its chunks. The
/// samples are [`sample`]'s hash, floats scaled into [0, 1).
fn tiff_bytes(
    (width, height, channels): (usize, usize, usize),
    kind: TiffSamples,
    chunks: TiffChunks,
    orientation: u16,
) -> Vec<u8> {
    let bytes_per_sample = match kind {
        TiffSamples::U8 => 1,
        TiffSamples::U16 => 2,
        TiffSamples::F32 => 4,
    };
    let put = |out: &mut Vec<u8>, x: usize, y: usize, c: usize| {
        let h = sample(x, y, c, 7);
        match kind {
            TiffSamples::U8 => out.push(h as u8),
            TiffSamples::U16 => out.extend_from_slice(&(h as u16).to_le_bytes()),
            TiffSamples::F32 => out.extend_from_slice(&((h % 4096) as f32 / 4096.0).to_le_bytes()),
        }
    };
    // The chunks' bytes, in the order of their index (rows of tiles left to right).
    let mut data: Vec<Vec<u8>> = Vec::new();
    match chunks {
        TiffChunks::Strips(rows) => {
            for y0 in (0..height).step_by(rows) {
                let mut strip = Vec::new();
                for y in y0..y0.saturating_add(rows).min(height) {
                    for x in 0..width {
                        for c in 0..channels {
                            put(&mut strip, x, y, c);
                        }
                    }
                }
                data.push(strip);
            }
        }
        TiffChunks::Tiles(tw, th) => {
            for y0 in (0..height).step_by(th) {
                for x0 in (0..width).step_by(tw) {
                    let mut tile = Vec::new();
                    for y in y0..y0 + th {
                        for x in x0..x0 + tw {
                            for c in 0..channels {
                                if x < width && y < height {
                                    put(&mut tile, x, y, c);
                                } else {
                                    // Padding beyond the image, as the format stores it.
                                    tile.extend(std::iter::repeat_n(0u8, bytes_per_sample));
                                }
                            }
                        }
                    }
                    data.push(tile);
                }
            }
        }
    }
    const SHORT: u16 = 3;
    const LONG: u16 = 4;
    let n = channels as u32;
    let count = data.len();
    let mut entries: Vec<(u16, u16, Vec<u32>)> = vec![
        (256, LONG, vec![width as u32]),
        (257, LONG, vec![height as u32]),
        (258, SHORT, vec![8 * bytes_per_sample as u32; channels]),
        (259, SHORT, vec![1]),
        (262, SHORT, vec![if channels == 3 { 2 } else { 1 }]),
        (274, SHORT, vec![u32::from(orientation)]),
        (277, SHORT, vec![n]),
        (284, SHORT, vec![1]),
        (
            339,
            SHORT,
            vec![if kind == TiffSamples::F32 { 3 } else { 1 }; channels],
        ),
    ];
    // Chunk offsets are filled in once the layout is known.
    let (offsets_tag, counts_tag) = match chunks {
        TiffChunks::Strips(rows) => {
            entries.push((278, LONG, vec![rows as u32]));
            (273, 279)
        }
        TiffChunks::Tiles(tw, th) => {
            entries.push((322, LONG, vec![tw as u32]));
            entries.push((323, LONG, vec![th as u32]));
            (324, 325)
        }
    };
    entries.push((offsets_tag, LONG, vec![0; count]));
    entries.push((
        counts_tag,
        LONG,
        data.iter().map(|d| d.len() as u32).collect(),
    ));
    entries.sort_by_key(|e| e.0);
    let size_of = |e: &(u16, u16, Vec<u32>)| e.2.len() * if e.1 == SHORT { 2 } else { 4 };
    let ifd_len = 2 + 12 * entries.len() + 4;
    let extra: usize = entries.iter().map(size_of).filter(|&b| b > 4).sum();
    let mut at = 8 + ifd_len + extra;
    let offsets: Vec<u32> = data
        .iter()
        .map(|d| {
            let o = at as u32;
            at += d.len();
            o
        })
        .collect();
    for e in &mut entries {
        if e.0 == offsets_tag {
            e.2 = offsets.clone();
        }
    }
    let mut out = b"II*\0".to_vec();
    out.extend_from_slice(&8u32.to_le_bytes());
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    let mut extra_bytes = Vec::new();
    let encode = |e: &(u16, u16, Vec<u32>)| -> Vec<u8> {
        e.2.iter()
            .flat_map(|&v| {
                if e.1 == SHORT {
                    (v as u16).to_le_bytes().to_vec()
                } else {
                    v.to_le_bytes().to_vec()
                }
            })
            .collect()
    };
    for e in &entries {
        out.extend_from_slice(&e.0.to_le_bytes());
        out.extend_from_slice(&e.1.to_le_bytes());
        out.extend_from_slice(&(e.2.len() as u32).to_le_bytes());
        let mut value = encode(e);
        if value.len() > 4 {
            let o = (8 + ifd_len + extra_bytes.len()) as u32;
            extra_bytes.append(&mut value);
            out.extend_from_slice(&o.to_le_bytes());
        } else {
            value.resize(4, 0);
            out.extend_from_slice(&value);
        }
    }
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&extra_bytes);
    for d in &data {
        out.extend_from_slice(d);
    }
    out
}

/// A TIFF through the tiff crate's encoder: strips of `rows` rows, deflate with the horizontal
/// predictor (what exporters write), 16-bit grey.
fn tiff_deflate_bytes(width: usize, height: usize, rows: u32) -> Vec<u8> {
    use tiff::encoder::{colortype::Gray16, Compression, Predictor, TiffEncoder};
    let samples: Vec<u16> = (0..width * height)
        .map(|i| sample(i % width, i / width, 0, 3) as u16)
        .collect();
    let mut out = std::io::Cursor::new(Vec::new());
    let mut encoder = TiffEncoder::new(&mut out)
        .unwrap()
        .with_compression(Compression::Deflate(Default::default()))
        .with_predictor(Predictor::Horizontal);
    let mut image = encoder
        .new_image::<Gray16>(width as u32, height as u32)
        .unwrap();
    image.rows_per_strip(rows).unwrap();
    image.write_data(&samples).unwrap();
    out.into_inner()
}

/// An OpenEXR file of `names` channels (f16 or f32), `compression`, scan lines in `order` (or
/// tiles of `tile` texels), through the exr crate's writer; 2 `parts`: the same layer twice.
fn exr_file(
    (width, height, parts): (usize, usize, usize),
    names: &[&str],
    f16: bool,
    compression: exr::prelude::Compression,
    order: exr::prelude::LineOrder,
    tile: Option<usize>,
) -> Vec<u8> {
    use exr::prelude::*;
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = names
        .iter()
        .enumerate()
        .map(|(c, name)| {
            let v = (0..width * height)
                .map(|i| (sample(i % width, i / width, c, 11) % 2048) as f32 / 2048.0);
            let samples = if f16 {
                FlatSamples::F16(v.map(f16::from_f32).collect())
            } else {
                FlatSamples::F32(v.collect())
            };
            AnyChannel::new(*name, samples)
        })
        .collect();
    let blocks = match tile {
        Some(t) => Blocks::Tiles(Vec2(t, t)),
        None => Blocks::ScanLines,
    };
    let layer = Layer::new(
        (width, height),
        LayerAttributes::default(),
        Encoding {
            compression,
            blocks,
            line_order: order,
        },
        AnyChannels::sort(list),
    );
    let mut out = std::io::Cursor::new(Vec::new());
    if parts == 1 {
        Image::from_layer(layer)
            .write()
            .non_parallel()
            .to_buffered(&mut out)
            .unwrap();
    } else {
        let named = |name: &str| Layer {
            attributes: LayerAttributes::named(name),
            ..layer.clone()
        };
        let bounds = IntegerBounds::from_dimensions((width, height));
        Image::from_layers(ImageAttributes::new(bounds), vec![named("a"), named("b")])
            .write()
            .non_parallel()
            .to_buffered(&mut out)
            .unwrap();
    }
    out.into_inner()
}

/// A few filters (the widest stencil, the widest smoothing, the commonest) on every edge mode
/// and two output layouts, bands of 1, 3 and the default, 1 and 3 threads.
fn check_every_edge(dir: &Path, input: &Path) {
    for filter in [Filter::Central6, Filter::Farid5, Filter::Sobel] {
        for edge in EdgeMode::ALL {
            for layout in [LAYOUTS[0], LAYOUTS[3]] {
                let options = Height2NormalOptions {
                    layout,
                    ..options(filter, edge)
                };
                check_identical(dir, input, &options, &[Some(1), Some(3), None]);
            }
        }
    }
}

#[test]
fn tiff_strips_and_tiles_stream_the_whole_image_bytes() {
    let dir = temp_dir();
    let input = dir.path().join("h.tif");
    // Odd sizes: partial last strips, partial tiles on the right and at the bottom, one row.
    for (width, height) in [(37, 29), (5, 2), (17, 1)] {
        let cases = [
            (1, TiffSamples::U16, TiffChunks::Strips(3)),
            // RowsPerStrip 2^32 - 1 (TIFF's default): one strip.
            (1, TiffSamples::U16, TiffChunks::Strips(u32::MAX as usize)),
            (1, TiffSamples::U8, TiffChunks::Strips(1)),
            (3, TiffSamples::U16, TiffChunks::Strips(4)),
            (1, TiffSamples::F32, TiffChunks::Strips(2)),
            (1, TiffSamples::U16, TiffChunks::Tiles(16, 16)),
            (3, TiffSamples::U8, TiffChunks::Tiles(32, 16)),
            (1, TiffSamples::F32, TiffChunks::Tiles(16, 32)),
        ];
        for (channels, kind, chunks) in cases {
            let bytes = tiff_bytes((width, height, channels), kind, chunks, 1);
            std::fs::write(&input, bytes).unwrap();
            check_every_edge(dir.path(), &input);
        }
    }
    // Deflate with the predictor, through the tiff crate's own encoder.
    std::fs::write(&input, tiff_deflate_bytes(23, 19, 4)).unwrap();
    check_every_edge(dir.path(), &input);
}

#[test]
fn openexr_scan_line_blocks_and_tiles_stream_the_whole_image_bytes() {
    use exr::prelude::{Compression, LineOrder};
    let dir = temp_dir();
    let input = dir.path().join("h.exr");
    // ZIP: 16 lines a block, PIZ 32, RLE and none 1; lines stored decreasing read through the
    // offset table; grey (Y) and RGB (luma), f16 and f32.
    // Tiles of a single level: 4 x 4 and 8 x 8, partial on the right and at the bottom.
    let cases = [
        (
            &["Y"][..],
            false,
            Compression::ZIP16,
            LineOrder::Increasing,
            None,
        ),
        (
            &["Y"][..],
            true,
            Compression::PIZ,
            LineOrder::Increasing,
            None,
        ),
        (
            &["R", "G", "B"][..],
            true,
            Compression::RLE,
            LineOrder::Decreasing,
            None,
        ),
        (
            &["R", "G", "B", "A"][..],
            false,
            Compression::Uncompressed,
            LineOrder::Increasing,
            None,
        ),
        (
            &["Y"][..],
            false,
            Compression::ZIP16,
            LineOrder::Decreasing,
            None,
        ),
        (
            &["Y"][..],
            true,
            Compression::ZIP1,
            LineOrder::Increasing,
            Some(4),
        ),
        (
            &["R", "G", "B"][..],
            false,
            Compression::PIZ,
            LineOrder::Increasing,
            Some(8),
        ),
    ];
    for (width, height) in [(13, 37), (6, 1)] {
        for (names, f16, compression, order, tile) in cases {
            let bytes = exr_file((width, height, 1), names, f16, compression, order, tile);
            std::fs::write(&input, bytes).unwrap();
            check_every_edge(dir.path(), &input);
        }
    }
}

/// The layouts read whole say why, and give the same bytes through the whole-image path.
#[test]
fn tiff_and_openexr_layouts_that_do_not_stream_say_why() {
    use exr::prelude::{Compression, LineOrder};
    let dir = temp_dir();
    let cases: [(&str, Vec<u8>, &str); 2] = [
        (
            "turned.tif",
            tiff_bytes((9, 7, 1), TiffSamples::U16, TiffChunks::Strips(2), 3),
            "orientation",
        ),
        (
            "parts.exr",
            exr_file(
                (9, 7, 2),
                &["Y"],
                false,
                Compression::ZIP16,
                LineOrder::Increasing,
                None,
            ),
            "multi-part OpenEXR",
        ),
    ];
    for (name, bytes, why) in cases {
        let input = dir.path().join(name);
        std::fs::write(&input, bytes).unwrap();
        let options = options(Filter::Sobel, EdgeMode::Clamp);
        let reference = dir.path().join("reference.png");
        whole_image(&input, &reference, &options);
        let out = dir.path().join("out.png");
        let report = height2normal(&input, &out, &options, &threads(2)).unwrap();
        let said = report.not_streamed.expect("read whole");
        assert!(said.contains(why), "{name}: {said}");
        assert_eq!(
            std::fs::read(&out).unwrap(),
            std::fs::read(&reference).unwrap()
        );
    }
}

/// A TIFF or OpenEXR file cut in its chunks: the run fails naming the file, exit 1 from the
/// command line, and leaves no output and no temporary file, whichever band the error is in.
#[test]
fn truncated_tiff_and_openexr_inputs_fail_leaving_nothing() {
    use exr::prelude::{Compression, LineOrder};
    let dir = temp_dir();
    let tiff = tiff_bytes((40, 64, 1), TiffSamples::U16, TiffChunks::Strips(4), 1);
    let tiles = tiff_bytes((40, 64, 1), TiffSamples::U16, TiffChunks::Tiles(16, 16), 1);
    let exr = exr_file(
        (40, 64, 1),
        &["Y"],
        false,
        Compression::ZIP16,
        LineOrder::Increasing,
        None,
    );
    // OpenEXR cut at half (the offset table points past the end: refused on opening) and 10
    // bytes into its last block (refused when that block is read, after the first bands).
    let last_block = {
        let meta =
            exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(&exr), false).unwrap();
        let blocks = meta.headers[0].chunk_count;
        // The offset table: `blocks` u64s right before the first block, whose offset is the
        // table's first entry (the writer stores the blocks in increasing order).
        let first_block = (0..exr.len() - 8)
            .find(|&i| {
                let o = u64::from_le_bytes(exr[i..i + 8].try_into().unwrap()) as usize;
                o == i + 8 * blocks
            })
            .expect("offset table");
        let at = first_block + 8 * (blocks - 1);
        u64::from_le_bytes(exr[at..at + 8].try_into().unwrap()) as usize
    };
    let cases: [(&str, &[u8]); 4] = [
        ("cut.tif", &tiff[..tiff.len() / 2]),
        ("tiles.tif", &tiles[..tiles.len() / 2]),
        ("half.exr", &exr[..exr.len() / 2]),
        ("last.exr", &exr[..last_block + 10]),
    ];
    for (name, bytes) in cases {
        let input = dir.path().join(name);
        std::fs::write(&input, bytes).unwrap();
        for edge in EdgeMode::ALL {
            for band in [Some(2), None] {
                for n in [1, 2] {
                    let out = dir.path().join("out.png");
                    let err = height2normal_tuned(
                        &input,
                        &out,
                        &options(Filter::Sobel, edge),
                        &threads(n),
                        &streaming(band),
                    )
                    .expect_err("a truncated file must fail");
                    assert!(err.to_string().contains(name), "{name} {edge:?}: {err}");
                    assert_eq!(files_in(dir.path()), [name], "{edge:?} {band:?}");
                }
            }
        }
        let out = dir.path().join("out.png");
        let result = run(&["height2normal", s(&input), "-o", s(&out), "--edge", "clamp"]);
        assert_eq!(
            result.status.code(),
            Some(1),
            "{}",
            String::from_utf8_lossy(&result.stderr)
        );
        assert_eq!(files_in(dir.path()), [name]);
        std::fs::remove_file(&input).unwrap();
    }
}

/// The memory a streamed TIFF needs is a strip, not the map: a 1024 x 2048 16-bit map in strips
/// of 8 rows streams in 8 MiB, which the whole map's f32 heights alone (8 MiB) exceed; the same
/// map in one strip is refused up front, before a byte of it is decoded.
#[test]
fn a_streamed_tiff_is_budgeted_by_its_strip() {
    let dir = temp_dir();
    let limits = Limits {
        max_memory: 8 << 20,
        ..Limits::default()
    };
    let run_opts = RunOptions {
        threads: 2,
        limits,
        ..RunOptions::default()
    };
    let options = options(Filter::Sobel, EdgeMode::Wrap);
    let tuning = streaming(Some(8));
    let strips = dir.path().join("strips.tif");
    let size = (1024, 2048, 1);
    std::fs::write(
        &strips,
        tiff_bytes(size, TiffSamples::U16, TiffChunks::Strips(8), 1),
    )
    .unwrap();
    let out = dir.path().join("out.png");
    let report = height2normal_tuned(&strips, &out, &options, &run_opts, &tuning).unwrap();
    assert_eq!(report.not_streamed, None);
    // The whole-image path is refused within the same budget.
    let whole = io::read_height(&strips, HeightChannel::Luma, &limits);
    assert!(whole.is_err(), "the whole map fits in 8 MiB?");
    let one = dir.path().join("one.tif");
    std::fs::write(
        &one,
        tiff_bytes(size, TiffSamples::U16, TiffChunks::Strips(2048), 1),
    )
    .unwrap();
    let err = height2normal_tuned(&one, &out, &options, &run_opts, &tuning)
        .expect_err("one strip of 4 MiB, decoded twice over, is above 8 MiB");
    assert!(err.to_string().contains("streaming"), "{err}");
}

/// Where the rows are decoded (inline, a thread beside `threads - 1` workers, or beside
/// `threads`) does not change a byte, for PNG, TIFF and OpenEXR inputs.
#[test]
fn every_decode_stage_writes_the_same_bytes() {
    use bumpbake::commands::DecodeStage;
    use exr::prelude::{Compression, LineOrder};
    let dir = temp_dir();
    let png = dir.path().join("h.png");
    write_heights(&png, 19, 23, 1, 16);
    let tif = dir.path().join("h.tif");
    std::fs::write(
        &tif,
        tiff_bytes((19, 23, 1), TiffSamples::U16, TiffChunks::Tiles(16, 16), 1),
    )
    .unwrap();
    let exr = dir.path().join("h.exr");
    let exr_bytes = exr_file(
        (19, 23, 1),
        &["Y"],
        true,
        Compression::ZIP16,
        LineOrder::Increasing,
        None,
    );
    std::fs::write(&exr, exr_bytes).unwrap();
    for input in [&png, &tif, &exr] {
        let options = options(Filter::Sobel, EdgeMode::Wrap);
        let reference = dir.path().join("reference.png");
        whole_image(input, &reference, &options);
        let expected = std::fs::read(&reference).unwrap();
        for stage in [
            DecodeStage::Inline,
            DecodeStage::Thread,
            DecodeStage::ThreadBeside,
        ] {
            for n in [1, 2, 3] {
                let out = dir.path().join("out.png");
                let tuning = StreamTuning {
                    decode: Some(stage),
                    ..streaming(Some(2))
                };
                let report =
                    height2normal_tuned(input, &out, &options, &threads(n), &tuning).unwrap();
                assert_eq!(report.not_streamed, None);
                assert!(
                    std::fs::read(&out).unwrap() == expected,
                    "{}: {stage:?}, {n} threads",
                    input.display()
                );
            }
        }
    }
}

/// The whole-image path of a PNG output at density 2 counts what it holds against
/// `--max-memory`: the heights, the two f32 gradient planes and the output's two copies (18 bytes
/// a texel at 8 bits), not the heights alone as when the banded writer ran every PNG output.
#[test]
fn density_two_counts_its_gradient_planes_and_output() {
    let dir = temp_dir();
    let input = dir.path().join("h.png");
    // 768 x 768: 2.25 MiB of heights, 10.1 MiB counted in all.
    write_heights(&input, 768, 768, 1, 16);
    let out = dir.path().join("n.png");
    let args = |limit: &'static str| {
        [
            "height2normal",
            s(&input),
            "-o",
            s(&out),
            "--density",
            "2",
            "--max-memory",
            limit,
        ]
        .map(str::to_owned)
    };
    let refused = run(&args("5M").each_ref().map(String::as_str));
    assert_eq!(refused.status.code(), Some(1));
    let text = String::from_utf8_lossy(&refused.stderr);
    assert!(text.contains("--max-memory"), "{text}");
    assert!(!out.exists());
    let kept = run(&args("12M").each_ref().map(String::as_str));
    assert!(
        kept.status.success(),
        "{}",
        String::from_utf8_lossy(&kept.stderr)
    );
}

/// A 16-bit grey PNG made by hand: random filtered rows (any bytes are valid filtered data)
/// whose filter types cycle through all five, one zlib stream in IDAT chunks of 700 bytes.
fn hand_made_png(width: usize, height: usize, raw_edit: impl Fn(&mut Vec<u8>)) -> Vec<u8> {
    let mut raw = Vec::new();
    for y in 0..height {
        raw.push((y % 5) as u8);
        raw.extend((0..2 * width).map(|x| sample(x, y, 0, 7) as u8));
    }
    raw_edit(&mut raw);
    let zlib = fdeflate::compress_to_vec(&raw);
    let mut ihdr = (width as u32).to_be_bytes().to_vec();
    ihdr.extend_from_slice(&(height as u32).to_be_bytes());
    ihdr.extend_from_slice(&[16, 0, 0, 0, 0]);
    let mut file = b"\x89PNG\r\n\x1a\n".to_vec();
    file.extend(png_chunk(b"IHDR", &ihdr));
    for part in zlib.chunks(700) {
        file.extend(png_chunk(b"IDAT", part));
    }
    file.extend(png_chunk(b"IEND", &[]));
    file
}

/// Damaged 16-bit PNGs (the two-stage decode's inputs) fail through every decode stage and
/// thread count with the whole-image decoder's error (the `png` crate's, frame at once), and
/// leave no output nor temporary file; the undamaged file's output is the whole-image path's.
#[test]
fn damaged_pngs_fail_alike_through_every_decode_stage() {
    use bumpbake::commands::DecodeStage;
    let dir = temp_dir();
    let (w, h) = (37, 61);
    let good = hand_made_png(w, h, |_| {});
    let mut cases: Vec<(&str, Vec<u8>)> = vec![
        (
            "filter type 7 in row 20",
            hand_made_png(w, h, |raw| raw[20 * (1 + 2 * w)] = 7),
        ),
        ("cut at 30 %", good[..good.len() * 3 / 10].to_vec()),
        ("cut at 70 %", good[..good.len() * 7 / 10].to_vec()),
        ("cut before IEND", good[..good.len() - 12].to_vec()),
    ];
    // A flipped bit in the image data, caught by its chunk's CRC.
    let mut flipped = good.clone();
    flipped[33 + 8 + 300] ^= 4;
    cases.push(("flipped bit", flipped));
    // The zlib stream's Adler-32 wrong, the last IDAT's CRC made right.
    let mut adler = good.clone();
    let iend = adler.len() - 12;
    let last_crc = iend - 4;
    adler[last_crc - 1] ^= 1;
    let length_at = (33..last_crc)
        .rev()
        .find(|&at| &adler[at + 4..at + 8] == b"IDAT")
        .unwrap();
    let crc = crc32(&adler[length_at + 4..last_crc]);
    adler[last_crc..iend].copy_from_slice(&crc.to_be_bytes());
    cases.push(("Adler-32", adler));
    let input = dir.path().join("in.png");
    let out = dir.path().join("out.png");
    let options = options(Filter::Central4, EdgeMode::Clamp);
    std::fs::write(&input, &good).unwrap();
    let reference = dir.path().join("reference.png");
    whole_image(&input, &reference, &options);
    let expected = std::fs::read(&reference).unwrap();
    std::fs::remove_file(&reference).unwrap();
    let stages = [
        DecodeStage::Inline,
        DecodeStage::Thread,
        DecodeStage::ThreadBeside,
    ];
    for stage in stages {
        let tuning = StreamTuning {
            decode: Some(stage),
            ..streaming(Some(3))
        };
        height2normal_tuned(&input, &out, &options, &threads(2), &tuning).unwrap();
        assert!(std::fs::read(&out).unwrap() == expected, "{stage:?}");
        std::fs::remove_file(&out).unwrap();
    }
    for (name, bytes) in cases {
        std::fs::write(&input, &bytes).unwrap();
        let whole = io::read_image(&input, &Limits::default())
            .expect_err(name)
            .to_string();
        for stage in stages {
            for n in [1, 2, 3] {
                for band in [Some(2), None] {
                    let tuning = StreamTuning {
                        decode: Some(stage),
                        ..streaming(band)
                    };
                    let err = height2normal_tuned(&input, &out, &options, &threads(n), &tuning)
                        .expect_err(name);
                    assert_eq!(err.to_string(), whole, "{name}: {stage:?}, {n} threads");
                    assert_eq!(files_in(dir.path()), ["in.png"], "{name}: {stage:?}");
                }
            }
        }
    }
}
