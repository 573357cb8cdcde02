//! `cargo fuzz run height2normal_file`: see `bumpbake_fuzz::targets::height2normal_file` for what it feeds and asserts.

#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| bumpbake_fuzz::targets::height2normal_file(data));
