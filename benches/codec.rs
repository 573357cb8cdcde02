//! Codec throughput: encode (float normals to colours) and decode (colours to unit float normals)
//! for each quantizer at 8 and 16 bits, with the accuracy each buys (angle between n and
//! normalize(2c - 1), over the first million texels).

use std::path::Path;

use bumpbake::codec::unorm_to_vector;
use bumpbake::image::{Format, OutputImage, RawImage, Samples};
use bumpbake::{
    encode_normal_image, encode_normal_image_with, Bits, Channels, Grid, MapOptions, MapReader,
    Quantize, Storage, Vec3,
};

use crate::harness::{median_time, mpx_per_s, ms, Table};

/// `BUMPBAKE_BENCH_SIZE`, else 4096 under `cargo bench` (which passes `--bench`), else 64: `cargo
/// test --all-targets` (`make test`) also runs this binary, unoptimised, as a smoke test.
fn size() -> usize {
    let default = if std::env::args().any(|a| a == "--bench") {
        4096
    } else {
        64
    };
    std::env::var("BUMPBAKE_BENCH_SIZE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// Directions uniform on the upper hemisphere (what tangent-space maps hold), from splitmix64.
fn hemisphere(n: usize) -> Grid<Vec3> {
    let mut state = 0x5EEDu64;
    let mut unit = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    Grid::from_fn(n, n, |_, _| {
        let z = unit();
        let phi = std::f64::consts::TAU * unit();
        let r = (1.0 - z * z).sqrt();
        Vec3::new((r * phi.cos()) as f32, (r * phi.sin()) as f32, z as f32)
    })
    .expect("bench grid")
}

fn angles(normals: &Grid<Vec3>, image: &OutputImage, bits: Bits) -> (f64, f64) {
    let count = normals.data().len().min(1 << 20);
    let code = |i: usize| -> u32 {
        match &image.samples {
            Samples::U8(v) => u32::from(v[i]),
            Samples::U16(v) => u32::from(v[i]),
            Samples::F32(_) => unreachable!(),
        }
    };
    let (mut sum, mut max) = (0.0f64, 0.0f64);
    for (i, n) in normals.data()[..count].iter().enumerate() {
        let d = unorm_to_vector([code(3 * i), code(3 * i + 1), code(3 * i + 2)], bits);
        // Both normalised in f64: acos near 1 turns an f32 length error of 6e-8 into 0.02 degrees.
        let a = n
            .as_dvec3()
            .normalize()
            .dot(d.as_dvec3().normalize())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        sum += a;
        max = max.max(a);
    }
    (sum / count as f64, max)
}

pub fn run() {
    let n = size();
    let pixels = n * n;
    let normals = hemisphere(n);
    let mut table = Table::new(
        &format!("Codec: encode and decode, {n} x {n} RGB, hemisphere directions"),
        &[
            "bits",
            "quantize",
            "encode ms",
            "encode Mpx/s",
            "slowdown",
            "decode ms",
            "decode Mpx/s",
            "mean deg",
            "max deg",
        ],
    );
    for bits in [Bits::Eight, Bits::Sixteen] {
        let mut round_time = None;
        for quantize in [Quantize::Round, Quantize::BestFit] {
            let encode = || {
                encode_normal_image_with(&normals, Storage::Unorm(bits), Channels::Rgb, quantize)
                    .expect("encode")
            };
            let runs = if quantize == Quantize::BestFit { 1 } else { 3 };
            let t_enc = median_time(runs, || {
                std::hint::black_box(encode());
            });
            let image = encode();
            let slowdown = t_enc.as_secs_f64() / *round_time.get_or_insert(t_enc.as_secs_f64());
            let (mean, max) = angles(&normals, &image, bits);
            let raw = RawImage::new(
                image.width,
                image.height,
                3,
                image.samples,
                Format::Png,
                Default::default(),
            )
            .expect("a consistent image");
            let options = MapOptions {
                normalize: true,
                ..MapOptions::default()
            };
            let t_dec = median_time(3, || {
                let reader = MapReader::new(&raw, Path::new("bench"), options).expect("reader");
                std::hint::black_box(
                    encode_normal_image(&reader, Storage::Float, Channels::Rgb).expect("decode"),
                );
            });
            table.row(vec![
                format!("{}", if bits == Bits::Eight { 8 } else { 16 }),
                quantize.name().to_string(),
                ms(t_enc),
                format!("{:.1}", mpx_per_s(pixels, t_enc)),
                format!("{slowdown:.1}x"),
                ms(t_dec),
                format!("{:.1}", mpx_per_s(pixels, t_dec)),
                format!("{mean:.5}"),
                format!("{max:.5}"),
            ]);
        }
    }
    table.print();
    println!(
        "\nDecode = scan for degenerate texels + normalize(2c - 1) to float; the same work for both \
         quantizers' maps. Best fit's search: whole ray (128 scales) at 8 bits, 64 scales at 16."
    );
}
