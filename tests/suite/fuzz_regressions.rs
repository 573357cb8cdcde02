//! Every crash the fuzz targets (`fuzz/`, `make fuzz`) found, replayed: each saved input in
//! `tests/data/fuzz/<target>-<n>.bin` goes through the very code the fuzzer ran (the target
//! bodies in `fuzz/src/targets.rs`, compiled into this suite), which asserts no panic and the
//! target's properties. A test marked `ignore` reproduces a bug not fixed yet in `src/`; the fuzz
//! targets step around it (`Known::Skip`) so that a run looks for new ones.

use std::path::PathBuf;

#[path = "../../fuzz/src/targets.rs"]
#[allow(dead_code)]
mod targets;

use targets::Known;

fn input(name: &str) -> Vec<u8> {
    let path: PathBuf = [env!("CARGO_MANIFEST_DIR"), "tests", "data", "fuzz", name]
        .iter()
        .collect();
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every saved input of every target, with the known bugs stepped around: whatever else these
/// inputs reach must hold.
#[test]
fn saved_inputs_pass_their_targets_past_the_known_bugs() {
    let dir: PathBuf = [env!("CARGO_MANIFEST_DIR"), "tests", "data", "fuzz"]
        .iter()
        .collect();
    let mut names: Vec<String> = std::fs::read_dir(&dir)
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

/// `trace` with `samples_min` 29 above `samples_max` 1 (options `validate` refuses) on a steep,
/// POM or relief march: `sample_count` panics in `u32::clamp` ("min > max").
#[test]
#[ignore = "bug: parallax::sample_count panics (u32::clamp min > max) when samples_min > samples_max; trace does not validate"]
fn kernels_1_trace_with_samples_min_above_max() {
    targets::kernels_with(&input("kernels-1.bin"), Known::Reproduce);
}
