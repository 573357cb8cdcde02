//! `height2normal` against its floor: the whole CLI process beside decoding the same input and
//! encoding the very same normal map with nothing in between, through the crates and settings
//! bumpbake uses, in one run (interleaved, medians), 1 and 2 threads, with peak RSS.
//!
//! The floor runs in a child process of this benchmark (re-executed with `BUMPBAKE_FLOOR` set,
//! [`floor_child`]), so both sides are processes with their own memory. The floor's time is
//! measured inside the child around the decode and the encode only (not its start nor its read
//! of the precomputed normals); the CLI's is the wall time of the whole process, start-up
//! included: the comparison leans against bumpbake, not for it.
//!
//! `BUMPBAKE_BENCH_BASE=/path/to/bumpbake` times another build (an earlier commit's) the same
//! way, interleaved with the rest, in two more columns (its time, and its ratio to this build's
//! floor).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use bumpbake::io::{self, HeightChannel, Limits, PngCompression};

use crate::harness::Table;

/// The map side: `BUMPBAKE_BENCH_SIZE` or 4096, as the targets.
fn side() -> usize {
    std::env::var("BUMPBAKE_BENCH_SIZE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4096)
}

/// Interleaved repetitions: `BUMPBAKE_BENCH_REPEATS` or 7.
fn repeats() -> usize {
    std::env::var("BUMPBAKE_BENCH_REPEATS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(7)
}

/// Entered when the bench binary is re-executed with `BUMPBAKE_FLOOR=input,normals.raw,output`:
/// decodes `input` to f32 height rows with the reader `height2normal` streams
/// ([`io::PngHeightRows`], the same decoder and extraction), dropping each row, then writes the
/// precomputed 8-bit RGB normals with the banded PNG writer `height2normal` uses (same crate,
/// compression and band size), one after the other. Prints `ms peak_rss_mib`.
pub fn floor_child(spec: &str) {
    let parts: Vec<&str> = spec.split(',').collect();
    let (input, raw, output) = (Path::new(parts[0]), parts[1], Path::new(parts[2]));
    let normals = std::fs::read(raw).unwrap();
    let start = Instant::now();
    let mut rows = io::PngHeightRows::open(input, HeightChannel::Luma, &Limits::default())
        .unwrap()
        .unwrap();
    let (width, height) = (rows.width(), rows.height());
    let mut row = Vec::with_capacity(width);
    for _ in 0..height {
        row.clear();
        rows.read_row(&mut row).unwrap();
        std::hint::black_box(&row);
    }
    rows.finish().unwrap();
    // The band size of `height2normal`'s writer: about 1 MiB of output.
    let band_rows = ((1 << 20) / (3 * width)).clamp(1, height);
    io::write_png_rgb8_bands(
        output,
        width,
        height,
        band_rows,
        PngCompression::Fast,
        |band, out| {
            out.copy_from_slice(&normals[band.start * width * 3..band.end * width * 3]);
        },
    )
    .unwrap();
    let ms = start.elapsed().as_secs_f64() * 1e3;
    println!("{ms:.1} {:.1}", peak_rss_mib().unwrap_or(f64::NAN));
}

fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_bumpbake")
}

fn run_ok(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// One case: a 16-bit grey height map and the normals bumpbake makes of it, as raw RGB8 bytes.
struct Case {
    name: &'static str,
    heights: PathBuf,
    raw: PathBuf,
}

fn prepare(dir: &Path, n: usize) -> Vec<Case> {
    let size = n.to_string();
    let mut cases = Vec::new();
    let specs: [(&str, &[&str]); 2] = [
        // Slowly varying sines: 4 periods across.
        ("smooth (sine 4 x 4)", &["sine", "--fx", "4", "--fy", "4"]),
        // Gradient noise down to 2-texel features: frequency 16, 8 octaves (16 .. 2048 cells).
        (
            "detailed (noise, 8 octaves)",
            &["noise", "--frequency", "16", "--octaves", "8"],
        ),
    ];
    for (k, (name, args)) in specs.into_iter().enumerate() {
        let heights = dir.join(format!("h{k}.png"));
        let normals = dir.join(format!("pn{k}.png"));
        run_ok(Command::new(bin()).arg("procedural").args(args).args([
            "--size",
            &size,
            "-o",
            s(&normals),
            "--height-out",
            s(&heights),
        ]));
        // The normal map bumpbake makes of these heights, kept as raw bytes for the floor.
        let baked = dir.join(format!("n{k}.png"));
        run_ok(Command::new(bin()).args([
            "height2normal",
            s(&heights),
            "-o",
            s(&baked),
            "--strength",
            "8",
        ]));
        let image = io::read_image(&baked, &Limits::default()).unwrap();
        let raw = dir.join(format!("n{k}.raw"));
        match image.samples() {
            bumpbake::image::Samples::U8(v) => std::fs::write(&raw, v).unwrap(),
            _ => panic!("8-bit normals expected"),
        }
        cases.push(Case { name, heights, raw });
    }
    cases
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run() {
    let n = side();
    let runs = repeats();
    let dir = tempfile::tempdir().unwrap();
    let cases = prepare(dir.path(), n);
    let out = dir.path().join("out.png");
    let floor_out = dir.path().join("floor.png");
    let me = std::env::current_exe().unwrap();
    // `wrap` (the default; it streams too, its first output rows computed last) and `clamp`.
    let edges = ["wrap", "clamp"];
    let configs: Vec<(usize, &str, &str)> = (0..cases.len())
        .flat_map(|c| {
            edges
                .iter()
                .flat_map(move |&e| ["1", "2"].map(|t| (c, e, t)))
        })
        .collect();
    // [config] -> (bumpbake ms, bumpbake MiB, floor ms, floor MiB) per repetition.
    let mut samples = vec![(vec![], vec![], vec![], vec![]); configs.len()];
    // `BUMPBAKE_BENCH_BASE`: another `bumpbake` binary (an earlier build) timed the same way,
    // interleaved with the rest, for a before / after column.
    let base = std::env::var_os("BUMPBAKE_BENCH_BASE").map(PathBuf::from);
    let mut base_ms = vec![Vec::new(); configs.len()];
    for _ in 0..runs {
        for (k, &(c, edge, threads)) in configs.iter().enumerate() {
            let case = &cases[c];
            {
                let spec = format!("{},{},{}", s(&case.heights), s(&case.raw), s(&floor_out));
                let floor = run_ok(
                    Command::new(&me)
                        .env("BUMPBAKE_FLOOR", spec)
                        .env("RAYON_NUM_THREADS", threads),
                );
                let text = String::from_utf8_lossy(&floor.stdout);
                let mut f = text.split_whitespace().map(|x| x.parse::<f64>().unwrap());
                let (floor_ms, floor_mib) = (f.next().unwrap(), f.next().unwrap());
                let args = [
                    "height2normal",
                    s(&case.heights),
                    "-o",
                    s(&out),
                    "--strength",
                    "8",
                    "--threads",
                    threads,
                    "--edge",
                    edge,
                ];
                if let Some(base) = &base {
                    let start = Instant::now();
                    run_ok(Command::new(base).args(args));
                    base_ms[k].push(start.elapsed().as_secs_f64() * 1e3);
                }
                let start = Instant::now();
                let whole = run_ok(Command::new(bin()).args(args).arg("--json"));
                let whole_ms = start.elapsed().as_secs_f64() * 1e3;
                let v: serde_json::Value = serde_json::from_slice(&whole.stdout).unwrap();
                let entry = &mut samples[k];
                entry.0.push(whole_ms);
                entry.1.push(v["peak_rss_mib"].as_f64().unwrap_or(f64::NAN));
                entry.2.push(floor_ms);
                entry.3.push(floor_mib);
            }
        }
    }
    let mut columns = vec![
        "map",
        "edge",
        "threads",
        "bumpbake ms",
        "floor ms",
        "ratio",
        "bumpbake peak MiB",
        "floor peak MiB",
    ];
    if base.is_some() {
        columns.extend(["base ms", "base ratio"]);
    }
    let mut table = Table::new(
        &format!(
            "height2normal vs its floor: {n} x {n} 16-bit grey PNG -> 8-bit RGB PNG, central4, \
             strength 8, medians of {runs} interleaved runs"
        ),
        &columns,
    );
    for ((&(c, edge, threads), (w, wm, f, fm)), b) in configs.iter().zip(samples).zip(base_ms) {
        let (w, f) = (median(w), median(f));
        let mut row = vec![
            cases[c].name.into(),
            edge.into(),
            threads.into(),
            format!("{w:.0}"),
            format!("{f:.0}"),
            format!("{:.2}", w / f),
            format!("{:.1}", median(wm)),
            format!("{:.1}", median(fm)),
        ];
        if !b.is_empty() {
            let b = median(b);
            row.extend([format!("{b:.0}"), format!("{:.2}", b / f)]);
        }
        table.row(row);
    }
    table.print();
}
