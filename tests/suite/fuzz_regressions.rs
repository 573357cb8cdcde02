//! Every crash the fuzz targets (`fuzz/`, `make fuzz`) found, replayed: each saved input in
//! `tests/data/fuzz/<target>-<n>.bin` goes through the very code the fuzzer ran (the target
//! bodies in `fuzz/src/targets.rs`, compiled into this suite), which asserts no panic and the
//! target's properties. A test marked `ignore` reproduces a bug not fixed yet in `src/`; the fuzz
//! targets step around it (`Known::Skip`) so that a run looks for new ones. When the bug is
//! fixed, remove the `ignore` and the step around it in `fuzz/src/targets.rs`.
//!
//! The fuzz binaries abort on any allocation above `targets::MAX_ALLOCATION`; this suite has the
//! system allocator, so the inputs that broke that bound replay in a child process whose address
//! space is limited (`ulimit -v`), where the oversized allocation fails and aborts the child.

use std::path::PathBuf;
use std::process::Command;

#[path = "../../fuzz/src/targets.rs"]
#[allow(dead_code)]
mod targets;

use targets::Known;

fn data_dir() -> PathBuf {
    [env!("CARGO_MANIFEST_DIR"), "tests", "data", "fuzz"]
        .iter()
        .collect()
}

fn input(name: &str) -> Vec<u8> {
    let path = data_dir().join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Replays `name` through its target, reproducing the known bugs.
fn replay(name: &str) {
    let data = input(name);
    match name.rsplit_once('-').map(|(target, _)| target) {
        Some("decode_height") => targets::decode_height_with(&data, Known::Reproduce),
        Some("decode_normal") => targets::decode_normal_with(&data, Known::Reproduce),
        Some("height2normal_file") => targets::height2normal_file_with(&data, Known::Reproduce),
        Some("kernels") => targets::kernels_with(&data, Known::Reproduce),
        _ => panic!("{name}: not <target>-<n>.bin"),
    }
}

/// Set in the child of [`replay_in_1_gib`] to the input it replays.
const CHILD: &str = "BUMPBAKE_FUZZ_REPLAY";

/// Replays `name` in a child of this test binary (running only `test`, this module's test that
/// called it) limited to 1 GiB of address space, far above what 2^16 pixels need and below the
/// allocations the bug makes; the child fails if any allocation fails.
fn replay_in_1_gib(test: &str, name: &str) {
    if std::env::var(CHILD).as_deref() == Ok(name) {
        replay(name);
        return;
    }
    let exe = std::env::current_exe().expect("the test binary");
    let out = Command::new("sh")
        .arg("-c")
        .arg(r#"ulimit -v 1048576 && exec "$0" "$1" --exact --include-ignored --test-threads=1 --quiet"#)
        .arg(exe)
        .arg(format!("fuzz_regressions::{test}"))
        .env(CHILD, name)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .expect("run the child");
    assert!(
        out.status.success(),
        "{name} in 1 GiB of address space: {}\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Every saved input of every target, with the known bugs stepped around: whatever else these
/// inputs reach must hold.
#[test]
fn saved_inputs_pass_their_targets_past_the_known_bugs() {
    let mut names: Vec<String> = std::fs::read_dir(data_dir())
        .expect("tests/data/fuzz")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".bin"))
        .collect();
    names.sort();
    assert!(!names.is_empty());
    for name in names {
        let data = input(&name);
        match name.rsplit_once('-').map(|(target, _)| target) {
            Some("decode_height") => targets::decode_height(&data),
            Some("decode_normal") => targets::decode_normal(&data),
            Some("height2normal_file") => targets::height2normal_file(&data),
            Some("kernels") => targets::kernels(&data),
            _ => panic!("{name}: not <target>-<n>.bin"),
        }
    }
}

/// The limited child itself works: an input that needs little memory replays in it.
#[test]
fn a_small_input_replays_in_1_gib() {
    replay_in_1_gib("a_small_input_replays_in_1_gib", "decode_normal-1.bin");
}

/// A 598-byte OpenEXR file (5 x 4 pixels, R G B float, ZIP, tiles of 268435520 x 64) whose
/// chunk header claims 2013266082 compressed bytes: `io::decode_image` passes the block-memory
/// check (`src/io/exr.rs` clamps the tile to the layer) and the exr crate, which bounds a chunk
/// by `Header::max_block_byte_size` of the whole tile (206 GB), allocates the 2 GiB.
#[test]
fn decode_height_1_exr_forged_tile_size_allocates_2_gib() {
    replay_in_1_gib(
        "decode_height_1_exr_forged_tile_size_allocates_2_gib",
        "decode_height-1.bin",
    );
}

/// The same through `decode_normal`: tiles of 117440576 x 192, a chunk of 1701995426 bytes.
#[test]
fn decode_normal_2_exr_forged_tile_size_allocates_1_6_gib() {
    replay_in_1_gib(
        "decode_normal_2_exr_forged_tile_size_allocates_1_6_gib",
        "decode_normal-2.bin",
    );
}

/// Best fit 1.1e-9 rad worse than round on an 8-bit TGA texel: the f32 search's own rounding,
/// within the target's tolerance (was a false alarm of the first tolerance, 1e-9 rad).
#[test]
fn decode_normal_1_best_fit_within_f32_rounding_of_round() {
    replay("decode_normal-1.bin");
}

/// `trace` with `samples_min` 29 above `samples_max` 1 (options `validate` refuses) on a steep,
/// POM or relief march: `sample_count` panics in `u32::clamp` ("min > max").
#[test]
fn kernels_1_trace_with_samples_min_above_max() {
    replay("kernels-1.bin");
}

/// Heights up to 1.35e29 and a view 1.3e-33 off the normal: the offset bound holds once |D| is
/// taken in f64 (its square underflows f32; was a false alarm of the target).
#[test]
fn kernels_2_huge_heights_near_normal_view() {
    replay("kernels-2.bin");
}

/// Strength 0 and density `f64::MAX` on a 4 x 4 map (written by hand from the reasoning below;
/// the fuzzer reaches it once `f64::MAX` is among its densities): `NormalOptions::validate`
/// accepts it (S x D = 0 is finite), the sample coordinate D (x + 0.5) - 0.5 overflows to
/// infinity for x >= 1, `bilinear_taps` gets NaN from `rem_euclid` and the normals are
/// (NaN, NaN, 0).
#[test]
fn kernels_3_density_overflow_gives_nan_normals() {
    replay("kernels-3.bin");
}
