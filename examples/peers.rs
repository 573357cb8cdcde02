//! Helper for `scripts/peers.sh`, the side-by-side run against the `normal-heights` crate.
//!
//! ```text
//! cargo run --release --example peers -- to8 heights16.png heights8.png
//! cargo run --release --example peers -- compare a.png b.png
//! ```
//!
//! `to8` turns a grey height map into 8-bit grey with round to nearest, q8 = round(q16 / 257)
//! (the peer reads 8-bit heights only). `compare` decodes two 8-bit RGB maps of the same size and
//! prints, as one line of `key=value` pairs, the largest and the mean absolute difference of the
//! codes over every channel of every texel and the fraction of texels whose three codes are equal;
//! a float second map is quantised by truncation first (see [`rgb8`]), which separates the
//! peer's truncating quantiser from everything before it.
//! Both use bumpbake's own decoder and atomic writer; nothing here is part of the library.

use std::path::Path;
use std::process::ExitCode;

use bumpbake::image::{OutputImage, RawImage, Samples};
use bumpbake::io::{self, Limits};

fn read(path: &str) -> Result<RawImage, String> {
    io::read_image(Path::new(path), &Limits::default()).map_err(|e| e.to_string())
}

fn to8(input: &str, output: &str) -> Result<(), String> {
    let image = read(input)?;
    if image.channels() != 1 {
        return Err(format!(
            "{input}: {} channels, expected a grey map",
            image.channels()
        ));
    }
    let samples = match image.samples() {
        Samples::U8(v) => v.clone(),
        // 65535 / 255 = 257, so q / 257 is the code's exact position on the 8-bit scale.
        Samples::U16(v) => v
            .iter()
            .map(|&q| ((u32::from(q) * 2 + 257) / 514) as u8)
            .collect(),
        Samples::F32(v) => v
            .iter()
            .map(|&h| (h.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect(),
    };
    let out = OutputImage {
        width: image.width(),
        height: image.height(),
        channels: 1,
        samples: Samples::U8(samples),
    };
    io::write_image(&out, Path::new(output)).map_err(|e| e.to_string())
}

/// The R, G, B codes of an 8-bit map. A float map (normals in [-1, 1]) is quantised by
/// truncation, floor((n / 2 + 1 / 2) 255) in f32, the arithmetic of a truncating 8-bit encoder
/// (GIMP's plug-in, NVTT, normal-heights), so a comparison with it isolates everything before
/// the quantiser.
fn rgb8(path: &str) -> Result<(usize, usize, Vec<u8>), String> {
    let image = read(path)?;
    let v = match image.samples() {
        Samples::U8(v) => v.clone(),
        Samples::U16(_) => return Err(format!("{path}: 16-bit, expected 8-bit or float")),
        Samples::F32(v) => v.iter().map(|&n| ((n * 0.5 + 0.5) * 255.0) as u8).collect(),
    };
    if image.channels() < 3 {
        return Err(format!(
            "{path}: {} channels, expected RGB",
            image.channels()
        ));
    }
    // Keep R, G, B (the peer may write an alpha channel).
    let c = image.channels();
    let rgb = v.chunks_exact(c).flat_map(|p| [p[0], p[1], p[2]]).collect();
    Ok((image.width(), image.height(), rgb))
}

fn compare(a: &str, b: &str) -> Result<(), String> {
    let (wa, ha, va) = rgb8(a)?;
    let (wb, hb, vb) = rgb8(b)?;
    if (wa, ha) != (wb, hb) {
        return Err(format!("{a} is {wa} x {ha}, {b} is {wb} x {hb}"));
    }
    let (mut max, mut sum, mut same) = (0u32, 0u64, 0u64);
    let mut first_different = None;
    // Per channel, texels with a < b, a == b, a > b: which way they disagree.
    let mut signed = [[0u64; 3]; 3];
    for (i, (pa, pb)) in va.chunks_exact(3).zip(vb.chunks_exact(3)).enumerate() {
        for k in 0..3 {
            let d = i32::from(pa[k]) - i32::from(pb[k]);
            max = max.max(d.unsigned_abs());
            sum += u64::from(d.unsigned_abs());
            signed[k][(d.signum() + 1) as usize] += 1;
        }
        same += u64::from(pa == pb);
        if pa != pb && first_different.is_none() {
            first_different = Some((i % wa, i / wa, [pa[0], pa[1], pa[2]], [pb[0], pb[1], pb[2]]));
        }
    }
    if let Some((x, y, ca, cb)) = first_different {
        eprintln!("peers: first differing texel (x {x}, y {y}): {ca:?} against {cb:?}");
    }
    let texels = (wa * ha) as f64;
    let split = |k: usize| {
        let [lt, eq, gt] = signed[k].map(|n| format!("{:.2}%", 100.0 * n as f64 / texels));
        format!("{lt}/{eq}/{gt}")
    };
    println!(
        "max={max} mean={:.4} identical={:.4} differing={} r={} g={} b={}",
        sum as f64 / (3.0 * texels),
        same as f64 / texels,
        (wa * ha) as u64 - same,
        split(0),
        split(1),
        split(2)
    );
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["to8", input, output] => to8(input, output),
        ["compare", a, b] => compare(a, b),
        _ => Err("usage: peers to8 IN.png OUT.png | peers compare A.png B.png".into()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("peers: {e}");
            ExitCode::FAILURE
        }
    }
}
