//! `cargo fuzz run decode_height`: see `bumpbake_fuzz::targets::decode_height` for what it feeds and asserts.

#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| bumpbake_fuzz::targets::decode_height(data));
