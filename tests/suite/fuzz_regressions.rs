//! Every crash the fuzz targets (`fuzz/`, `make fuzz`) found, replayed: each saved input in
//! `tests/data/fuzz/<target>-<n>.bin` goes through the very code the fuzzer ran (the target
//! bodies in `fuzz/src/targets.rs`, compiled into this suite), which asserts no panic and the
//! target's properties. A bug found and not fixed yet gets its test here marked
//! `#[ignore = "bug: ..."]`, and the target steps around it while it stands so that runs look
//! for new ones (`fuzz/README.md`); every finding so far is fixed.
//!
//! The fuzz binaries abort on any allocation above `targets::MAX_ALLOCATION`; this suite has the
//! system allocator, so the inputs that broke that bound replay in a child process whose address
//! space is limited (`ulimit -v`), where an oversized allocation fails and aborts the child.

use std::path::PathBuf;
use std::process::Command;

#[path = "../../fuzz/src/targets.rs"]
#[allow(dead_code)]
mod targets;

fn data_dir() -> PathBuf {
    [env!("CARGO_MANIFEST_DIR"), "tests", "data", "fuzz"]
        .iter()
        .collect()
}

fn input(name: &str) -> Vec<u8> {
    let path = data_dir().join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Replays `name` (`<target>-<n>.bin`) through its target.
fn replay(name: &str) {
    let data = input(name);
    match name.rsplit_once('-').map(|(target, _)| target) {
        Some("decode_height") => targets::decode_height(&data),
        Some("decode_normal") => targets::decode_normal(&data),
        Some("height2normal_file") => targets::height2normal_file(&data),
        Some("kernels") => targets::kernels(&data),
        _ => panic!("{name}: not <target>-<n>.bin"),
    }
}

/// Set in the child of [`replay_in_1_gib`] to the input it replays.
const CHILD: &str = "BUMPBAKE_FUZZ_REPLAY";

/// Replays `name` in a child of this test binary (running only `test`, this module's test that
/// called it) limited to 1 GiB of address space, far above what 2^16 pixels need and below the
/// allocations the bugs made; the child fails if any allocation fails.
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

/// Every saved input, including any added without a test of its own below.
#[test]
fn every_saved_input_passes_its_target() {
    let mut names: Vec<String> = std::fs::read_dir(data_dir())
        .expect("tests/data/fuzz")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".bin"))
        .collect();
    names.sort();
    assert!(!names.is_empty());
    for name in names {
        replay(&name);
    }
}

/// The limited child itself works: an input that needs little memory replays in it.
#[test]
fn a_small_input_replays_in_1_gib() {
    replay_in_1_gib("a_small_input_replays_in_1_gib", "decode_normal-1.bin");
}

/// A 598-byte OpenEXR file (5 x 4 pixels, R G B float, ZIP, tiles of 268435520 x 64) whose
/// chunk header claims 2013266082 compressed bytes: it passed the block-memory check, which
/// clamped the tile to the layer, and the exr crate, which bounds a chunk by
/// `Header::max_block_byte_size` of the whole tile (206 GB), allocated the 2 GiB. Fixed: the
/// check uses the declared tile.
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
/// within the target's tolerance (a false alarm of its first tolerance, 1e-9 rad).
#[test]
fn decode_normal_1_best_fit_within_f32_rounding_of_round() {
    replay("decode_normal-1.bin");
}

/// Best fit 1.1e-8 rad "worse" than round on a 16-bit texel, measured with codes decoded in f32
/// (which moves a 16-bit direction by 6e-8 rad); decoded exactly in f64 it is not (a false alarm
/// of the target).
#[test]
fn decode_normal_3_best_fit_16_bit_measured_exactly() {
    replay("decode_normal-3.bin");
}

/// `trace` with `samples_min` 29 above `samples_max` 1 (options `validate` refuses) on a steep
/// march: `sample_count` panicked in `u32::clamp` ("min > max"). Fixed.
#[test]
fn kernels_1_trace_with_samples_min_above_max() {
    replay("kernels-1.bin");
}

/// Heights up to 1.35e29 and a view 1.3e-33 off the normal: the offset bound holds once |D| is
/// taken in f64 (its square underflows f32; a false alarm of the target).
#[test]
fn kernels_2_huge_heights_near_normal_view() {
    replay("kernels-2.bin");
}

/// Strength 0 and density `f64::MAX` on a 4 x 4 map (written by hand; the target's densities
/// include `f64::MAX` since): `NormalOptions::validate` accepted it (S x D = 0 is finite), the
/// sample coordinate D (x + 0.5) - 0.5 overflowed to infinity for x >= 1, `bilinear_taps` got
/// NaN from `rem_euclid` and the normals were (NaN, NaN, 0). Fixed: densities above 1e30 are
/// refused.
#[test]
fn kernels_3_density_overflow_gives_nan_normals() {
    replay("kernels-3.bin");
}
