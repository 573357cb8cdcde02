//! Hostile command lines (issue "hostile", defects 1-4, 9, 13-15): each case reproduced a
//! defect on an earlier main; each assertion names the behaviour that replaced it.

use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::util::{bin, files_in, run, s, temp_dir};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn run_os(args: &[&OsStr]) -> Output {
    Command::new(bin())
        .args(args)
        .output()
        .expect("run bumpbake")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Defect 1: `--json` with a path that is not UTF-8 panicked (exit 101) after writing.
#[test]
fn json_with_non_utf8_paths_reports_them_lossily() {
    let dir = temp_dir();
    let input = dir.path().join(OsStr::from_bytes(b"in\xff.png"));
    std::fs::copy(fixture("sine-16bit.png"), &input).unwrap();
    let output = dir.path().join(OsStr::from_bytes(b"out\xfe.png"));
    let o = run_os(&[
        OsStr::new("height2normal"),
        input.as_os_str(),
        OsStr::new("-o"),
        output.as_os_str(),
        OsStr::new("--json"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    // U+FFFD stands in for the byte that is not UTF-8.
    assert!(
        v["input"].as_str().unwrap().ends_with("in\u{fffd}.png"),
        "{v}"
    );
    assert!(
        v["output"].as_str().unwrap().ends_with("out\u{fffd}.png"),
        "{v}"
    );
    assert!(output.exists());

    for args in [
        vec!["procedural", "bumps", "--size", "8", "-o"],
        vec!["preview", "--size", "8", "-o"],
    ] {
        let target = dir.path().join(OsStr::from_bytes(b"p\xff.png"));
        let mut argv: Vec<&OsStr> = args.iter().map(OsStr::new).collect();
        argv.push(target.as_os_str());
        argv.push(OsStr::new("--json"));
        let o = run_os(&argv);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).expect("JSON");
    }
}

/// Defect 2: `procedural -o N --height-out H` replaced N, then failed on H.
#[test]
fn procedural_outputs_are_all_or_none() {
    let dir = temp_dir();
    let normal = dir.path().join("n.png");
    std::fs::write(&normal, b"OLD").unwrap();
    let height = dir.path().join("nodir").join("h.png");
    let o = run(&[
        "procedural",
        "bumps",
        "-o",
        s(&normal),
        "--height-out",
        s(&height),
        "--size",
        "64",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("does not exist"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&normal).unwrap(),
        b"OLD",
        "the normal map was replaced"
    );
    assert_eq!(
        files_in(dir.path()),
        ["n.png"],
        "nothing else is left behind"
    );
}

/// Defect 3: `--height-out sub/../n.png -o n.png` wrote the height map over the normal map.
#[test]
fn procedural_refuses_two_names_for_one_file() {
    let dir = temp_dir();
    std::fs::create_dir(dir.path().join("sub")).unwrap();
    let normal = dir.path().join("n.png");
    let alias = dir.path().join("sub").join("..").join("n.png");
    let o = run(&[
        "procedural",
        "bumps",
        "-o",
        s(&normal),
        "--height-out",
        s(&alias),
        "--size",
        "8",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("name the same file"), "{}", stderr(&o));
    assert!(!normal.exists());
}

/// Defect 4: a gain whose octave powers overflow wrote NaN into every texel with exit 0.
#[test]
fn noise_gain_that_overflows_is_refused() {
    let dir = temp_dir();
    let out = dir.path().join("n.exr");
    for (gain, octaves) in [("1e103", "4"), ("1e21", "16")] {
        let o = run(&[
            "procedural",
            "noise",
            "-o",
            s(&out),
            "--gain",
            gain,
            "--octaves",
            octaves,
            "--size",
            "8",
        ]);
        assert_eq!(o.status.code(), Some(2), "{gain}: {}", stderr(&o));
        assert!(stderr(&o).contains("--gain"), "{}", stderr(&o));
        assert!(!out.exists());
    }
    // Just inside double precision: 1e20^15 = 1e300, and every texel is a unit normal.
    let o = run(&[
        "procedural",
        "noise",
        "-o",
        s(&out),
        "--gain",
        "1e20",
        "--octaves",
        "16",
        "--size",
        "8",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let report = run(&["check", s(&out), "--strict=unit,degenerate,range"]);
    assert_eq!(
        report.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&report.stdout)
    );
}

/// Defect 9: `--threads 100000` spawned thousands of threads and never finished.
#[test]
fn thread_counts_are_bounded() {
    let dir = temp_dir();
    let out = dir.path().join("o.png");
    let o = run(&[
        "procedural",
        "bumps",
        "-o",
        s(&out),
        "--size",
        "8",
        "--threads",
        "100000",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--threads must be 0 (one per core) to 256"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
    let o = run(&[
        "procedural",
        "bumps",
        "-o",
        s(&out),
        "--size",
        "8",
        "--threads",
        "256",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

/// Defect 13: option values the library refuses exit 2 (usage), as clap's own refusals do, and
/// before the input is read (a missing input would otherwise be reported first).
#[test]
fn refused_option_values_are_usage_errors_found_before_any_input_is_read() {
    let dir = temp_dir();
    let missing = dir.path().join("missing.png");
    let out = dir.path().join("o.png");
    let (m, o) = (s(&missing), s(&out));
    for (args, flag) in [
        (
            vec!["height2normal", m, "-o", o, "--density", "0"],
            "--density",
        ),
        (
            vec!["height2normal", m, "-o", o, "--strength", "nan"],
            "--strength",
        ),
        (
            vec!["height2normal", m, "-o", o, "--strength", "-1"],
            "--strength",
        ),
        (
            vec!["preview", "-o", o, "--view-angle", "90"],
            "--view-angle",
        ),
        (
            vec!["preview", "--height", m, "-o", o, "--scale", "-1"],
            "--scale",
        ),
        (
            vec!["check", m, "--unit-tolerance", "-1"],
            "--unit-tolerance",
        ),
        (
            vec!["procedural", "bricks", "-o", o, "--rows", "3"],
            "--rows",
        ),
        (vec!["preview"], "--output"),
    ] {
        let r = run(&args);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {}", stderr(&r));
        let err = stderr(&r);
        assert!(err.contains(flag), "{args:?}: {err}");
        assert!(
            !err.contains("missing.png"),
            "{args:?} read the input first: {err}"
        );
    }
    // clap's own refusal of a malformed size is exit 2 as well.
    assert_eq!(
        run(&["preview", "-o", o, "--size", "0"]).status.code(),
        Some(2)
    );
    assert!(files_in(dir.path()).is_empty());
}

/// Defect 14: a pixel count that wrapped around u64, and `--strength -1` read as an unknown flag.
#[test]
fn messages_state_the_real_problem() {
    let dir = temp_dir();
    let out = dir.path().join("o.png");
    let o = run(&[
        "procedural",
        "bumps",
        "-o",
        s(&out),
        "--size",
        "4294967296x4294967297",
    ]);
    assert_eq!(o.status.code(), Some(1));
    // 4294967296 * 4294967297 = 2^64 + 2^32, which does not fit u64.
    assert!(
        stderr(&o).contains("18446744078004518912 pixels"),
        "{}",
        stderr(&o)
    );
    let o = run(&["procedural", "bumps", "-o", s(&out), "--strength", "-1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--strength must be a finite number >= 0, got -1"),
        "{}",
        stderr(&o)
    );
}

/// Defect 15: unbounded work. Procedural sampling has a budget checked up front; the exact
/// walk shares a cell budget among its rays, so a grazing exact preview ends, reporting the
/// rays that stopped at their share.
#[test]
fn work_is_bounded_by_documented_budgets() {
    let dir = temp_dir();
    let out = dir.path().join("o.png");
    let o = run(&[
        "procedural",
        "noise",
        "-o",
        s(&out),
        "--supersample",
        "16",
        "--octaves",
        "16",
        "--size",
        "2048",
    ]);
    assert_eq!(o.status.code(), Some(2));
    // 2048^2 texels x 256 samples x 16 octaves = 2^22 x 2^8 x 2^4 = 2^34 evaluations.
    assert!(
        stderr(&o).contains("needs 17179869184 pattern evaluations"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());

    // Budget arithmetic: an even share, at most MAX_CELLS, at least 1.
    let scene = bumpbake::Scene {
        exact_cell_budget: 1 << 20,
        ..bumpbake::Scene::default()
    };
    assert_eq!(scene.exact_cells_per_ray(1 << 10), 1 << 10);
    assert_eq!(scene.exact_cells_per_ray(1), bumpbake::parallax::MAX_CELLS);
    assert_eq!(scene.exact_cells_per_ray(1 << 30), 1);
    let shadows = bumpbake::Scene {
        width: 10,
        height: 20,
        spp: 3,
        shadows: true,
        ..bumpbake::Scene::default()
    };
    assert_eq!(shadows.picture_rays(), 10 * 20 * 3 * 2);
}

/// The cap is honoured: a small budget makes grazing exact rays stop at their share, and the
/// run reports how many did and what the share was.
#[test]
fn a_grazing_exact_preview_reports_its_share_of_the_budget() {
    let dir = temp_dir();
    let out = dir.path().join("p.png");
    let o = run(&[
        "preview",
        "--height",
        s(&fixture("gaussian-8bit.png")),
        "--method",
        "exact",
        "--view-angle",
        "89.99",
        "--scale",
        "1000",
        "--size",
        "32",
        "-o",
        s(&out),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // 32 x 32 rays share 2^31 cells: 2^21 each, above MAX_CELLS = 2^20, so the cap is MAX_CELLS.
    assert_eq!(v["exact_cells_per_ray"], 1 << 20);
    let _ = std::fs::remove_file(&out);
}

/// Defect 12: SIGINT or SIGTERM left `.bumpbake-*.tmp` files of hundreds of MB beside the target.
#[test]
fn an_interrupted_run_leaves_no_temporary_file() {
    let dir = temp_dir();
    let height = dir.path().join("h.png");
    crate::util::run_ok(&[
        "procedural",
        "noise",
        "--size",
        "2048",
        "-o",
        s(&dir.path().join("n.png")),
        "--height-out",
        s(&height),
    ]);
    let out = dir.path().join("o.png");
    for signal in ["-INT", "-TERM"] {
        // `high` compression writes slowly, so the temporary file exists for a while.
        let mut child = Command::new(bin())
            .args([
                "height2normal",
                s(&height),
                "-o",
                s(&out),
                "--png-compression",
                "high",
            ])
            .spawn()
            .expect("start bumpbake");
        let temp_seen = (0..400).any(|_| {
            std::thread::sleep(std::time::Duration::from_millis(25));
            files_in(dir.path())
                .iter()
                .any(|f| f.starts_with(".bumpbake-"))
        });
        assert!(temp_seen, "no temporary file appeared to interrupt");
        let killed = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .expect("run kill");
        assert!(killed.success());
        let status = child.wait().expect("wait for bumpbake");
        assert_eq!(status.code(), Some(130), "{signal}");
        assert_eq!(
            files_in(dir.path()),
            ["h.png", "n.png"],
            "{signal} left files behind"
        );
    }
}

/// Defect 16: NaN normals were drawn flat, and NaN colours black, without a word.
#[test]
fn preview_warns_about_the_texels_it_cannot_draw_as_stored() {
    use bumpbake::image::{OutputImage, Samples};
    let dir = temp_dir();
    let normal = dir.path().join("n.exr");
    let color = dir.path().join("c.exr");
    // 2 x 2, one bad texel each, at (x 1, y 0).
    let mut n = [0.0f32, 0.0, 1.0].repeat(4);
    n[3] = f32::NAN;
    let mut c = vec![0.5f32; 12];
    c[5] = f32::INFINITY;
    for (path, samples) in [(&normal, n), (&color, c)] {
        let image = OutputImage {
            width: 2,
            height: 2,
            channels: 3,
            samples: Samples::F32(samples),
        };
        bumpbake::io::write_image(&image, path).unwrap();
    }
    let out = dir.path().join("p.png");
    let o = run(&[
        "preview",
        "--normal",
        s(&normal),
        "--color",
        s(&color),
        "--size",
        "8",
        "-o",
        s(&out),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("n.exr: 1 texel(s) without a direction"),
        "{err}"
    );
    assert!(
        err.contains("c.exr: 1 texel(s) with a non-finite channel"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["normal_replaced"]["first"], serde_json::json!([[1, 0]]));
    assert_eq!(v["color_replaced"]["count"], 1);
}
