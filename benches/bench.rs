//! `make bench`: speed (and, beside it, accuracy) of every bumpbake kernel, printed as tables.
//!
//! Each area has its own module with a `run()` that prints its tables.
//! `BUMPBAKE_BENCH_SIZE` overrides the default 4096 x 4096 map size (for a quick look).

mod harness;

mod codec;
mod height2normal;
mod preview;
mod procedural;

fn main() {
    println!(
        "bumpbake benchmark: {} threads",
        rayon::current_num_threads()
    );
    height2normal::run();
    procedural::run();
    codec::run();
    preview::run();
}
