//! The bodies of bumpbake's fuzz targets. Each target in `fuzz_targets/` is one call into
//! [`targets`]; `tests/suite/fuzz_regressions.rs` compiles the same file and feeds it the saved
//! inputs in `tests/data/fuzz/`, so a regression test runs exactly the code the fuzzer ran.

pub mod targets;
