//! `cargo fuzz run kernels`: see `bumpbake_fuzz::targets::kernels` for what it feeds and asserts.

#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| bumpbake_fuzz::targets::kernels(data));
