//! procedural throughput: Mpx/s per pattern, sampling the exact normal map (8-bit RGB encode
//! included, no file I/O), plus the height map and supersampling. Default 2048 x 2048;
//! `BUMPBAKE_BENCH_SIZE` overrides.

use bumpbake::codec::encode_rgb8;
use bumpbake::procedural::{sample_heights, sample_normals, Bricks, Bumps, Domes, Noise, Sine};
use bumpbake::{Pattern, PatternOptions};

use crate::harness::{median_time, mpx_per_s, ms, Table};

pub fn run() {
    let n: usize = std::env::var("BUMPBAKE_BENCH_SIZE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2048);
    let patterns = [
        Pattern::Bumps(Bumps::default()),
        Pattern::Sine(Sine::default()),
        Pattern::Domes(Domes::default()),
        Pattern::Bricks(Bricks::default()),
        Pattern::Noise(Noise::default()),
    ];
    let mut table = Table::new(
        &format!("procedural: {n} x {n}, 8-bit RGB normals (median of 5)"),
        &[
            "pattern",
            "supersample",
            "ms",
            "Mpx/s",
            "heights ms",
            "heights Mpx/s",
        ],
    );
    for pattern in &patterns {
        for k in [1u32, 2] {
            let options = PatternOptions {
                supersample: k,
                ..PatternOptions::default()
            };
            let t = median_time(5, || {
                std::hint::black_box(sample_normals(pattern, n, n, &options, encode_rgb8).unwrap());
            });
            let (hms, hmpx) = if k == 1 {
                let th = median_time(5, || {
                    std::hint::black_box(sample_heights(pattern, n, n).unwrap());
                });
                (ms(th), format!("{:.1}", mpx_per_s(n * n, th)))
            } else {
                (String::new(), String::new())
            };
            table.row(vec![
                pattern.name().to_string(),
                k.to_string(),
                ms(t),
                format!("{:.1}", mpx_per_s(n * n, t)),
                hms,
                hmpx,
            ]);
        }
    }
    table.print();
}
