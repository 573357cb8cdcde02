use bumpbake::heights::dequantize::{dequantize, CodeRule, RowDequantizer};
use bumpbake::EdgeMode;
fn main() {
    let n = 4096;
    let data: Vec<f32> = (0..n * n)
        .map(|i| {
            let (x, y) = ((i % n) as f32, (i / n) as f32);
            let v = 0.5
                + 0.25 * (6.2831 * 2.0 * x / n as f32).sin()
                + 0.2 * (6.2831 * 3.0 * y / n as f32).sin();
            (v * 255.0).round() / 255.0
        })
        .collect();
    let map = bumpbake::image::Grid::from_vec(n, n, data).unwrap();
    for threads in [std::env::args().nth(1).map_or(2, |a| a.parse().unwrap())] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let t = std::time::Instant::now();
        let rows = pool.install(|| {
            let mut dq = RowDequantizer::new(n, n, EdgeMode::Wrap, CodeRule::Levels);
            let mut out = Vec::new();
            let mut k = 0;
            for row in map.data().chunks(n) {
                dq.push(row).unwrap();
                while dq.pop_into(&mut out) {
                    k += 1;
                }
                out.clear();
            }
            k
        });
        let ts = t.elapsed();
        let t = std::time::Instant::now();
        let whole = pool.install(|| dequantize(&map, EdgeMode::Wrap));
        println!(
            "threads {threads}: stream {:?} ({rows} rows), whole {:?} {}",
            ts,
            t.elapsed(),
            whole.width()
        );
    }
}
