//! Hostile shapes and values for the map scans and the preview textures.
//!
//! `check_map` and `scan_map` work on chunks of whole rows, so a tall 1 x N map and the same
//! texels as one N x 1 row take entirely different paths (many chunks of many rows, against one
//! chunk of one row); the reports must still be the same, coordinates swapped, on any thread
//! count. The expected values come from a plain sequential loop in this file: counts and the
//! first five texels in raster order, and the mean as the lengths added one by one in raster
//! order, which is exactly "summed per row, rows in order" for a single row or a single column
//! (each row of a column holds one texel, and 0 + l = l).
//!
//! The preview's textures replace texels they cannot draw and say which ones
//! ([`Texture::replaced`]).

use bumpbake::codec::{scan_map, Defects, MapScan};
use bumpbake::image::{ColorTags, Format, RawImage, Samples};
use bumpbake::preview::{color_texture, normal_texture, Texture};
use bumpbake::{
    check_map, CheckOptions, CheckReport, Convention, Error, MapOptions, MapReader, OnDegenerate,
    Vec3,
};
use glam::Vec2;

/// Texels in the long maps: more than thirty chunks of 64 Ki texels, and several batches of
/// chunks on one, two and seven threads, so every merge step is exercised.
const N: usize = (1 << 21) + 4099;

fn hash(i: usize) -> u32 {
    let mut h = (i as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
    h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (h ^ (h >> 31)) as u32
}

fn unit_random(i: usize, k: usize) -> f32 {
    hash(3 * i + k) as f32 / u32::MAX as f32
}

/// A float map's texels in raster order: random directions above the surface with lengths
/// within 5e-4 of 1 (inside the float tolerance of 1e-3, and varied in every bit, so the mean
/// depends on the order of the additions), and sparse defects at fixed, far-apart indices:
/// no direction (NaN, infinite, zero), below the surface, too long, out of range.
fn float_texels() -> Vec<[f32; 3]> {
    (0..N)
        .map(|i| {
            if i % 150_001 == 149_000 {
                return match (i / 150_001) % 4 {
                    0 => [f32::NAN, 0.0, 1.0],
                    1 => [0.0, f32::INFINITY, 1.0],
                    2 => [0.0, 0.0, 0.0],
                    _ => [0.0, 0.0, f32::NEG_INFINITY],
                };
            }
            if i % 110_017 == 100_000 {
                return [0.6, 0.0, -0.8];
            }
            if i % 170_003 == 160_000 {
                return [1.5, 0.0, 0.0];
            }
            if i % 130_007 == 120_000 {
                return [0.0, 0.0, 1.1];
            }
            let v = Vec3::new(
                unit_random(i, 0) - 0.5,
                unit_random(i, 1) - 0.5,
                unit_random(i, 2) + 0.2,
            )
            .normalize();
            let length = 1.0 + (unit_random(i, 0) + unit_random(i, 2) - 1.0) * 5e-4;
            (v * length).to_array()
        })
        .collect()
}

/// An 8-bit map's codes: random codes (mostly not unit, some below the surface) and, on about
/// half the texels, one of the four codes nearest +Z with unequal frequencies.
fn u8_texels() -> Vec<[u8; 3]> {
    (0..N)
        .map(|i| {
            let h = hash(i);
            match h % 16 {
                0..=3 => [128, 128, 255],
                4..=8 => [127, 127, 255],
                9 => [127, 128, 255],
                10 => [128, 127, 255],
                _ => [(h >> 8) as u8, (h >> 16) as u8, (h >> 24) as u8],
            }
        })
        .collect()
}

/// The same RGB texels as one row (N x 1) and as one column (1 x N).
fn both_shapes<T: Copy>(texels: &[[T; 3]], wrap: fn(Vec<T>) -> Samples) -> (RawImage, RawImage) {
    let image = |width, height| {
        let samples = wrap(texels.iter().flatten().copied().collect());
        let format = match samples {
            Samples::F32(_) => Format::Exr,
            _ => Format::Png,
        };
        RawImage::new(width, height, 3, samples, format, ColorTags::default()).unwrap()
    };
    (image(texels.len(), 1), image(1, texels.len()))
}

fn on_threads<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

fn transposed(d: &Defects) -> Defects {
    Defects {
        count: d.count,
        first: d.first.iter().map(|&(x, y)| (y, x)).collect(),
    }
}

/// A column's report as the report of the same texels in a row.
fn as_row(r: &CheckReport) -> CheckReport {
    CheckReport {
        width: r.height,
        height: r.width,
        non_unit: transposed(&r.non_unit),
        degenerate: transposed(&r.degenerate),
        below_surface: transposed(&r.below_surface),
        out_of_range: transposed(&r.out_of_range),
        ..r.clone()
    }
}

/// Count and first five of the indices, as texels of one row.
fn expected(indices: &[usize]) -> Defects {
    Defects {
        count: indices.len() as u64,
        first: indices.iter().take(5).map(|&i| (i, 0)).collect(),
    }
}

/// Checks both shapes on 1, 2 and 7 threads; asserts that all six reports agree (the column's
/// coordinates swapped) and returns the row's.
fn check_everywhere(row: &RawImage, column: &RawImage) -> CheckReport {
    let reference = check_map(row, &CheckOptions::default()).unwrap();
    for threads in [1, 2, 7] {
        for shape in [row, column] {
            let report =
                on_threads(threads, || check_map(shape, &CheckOptions::default())).unwrap();
            let report = if shape.height() == 1 {
                report
            } else {
                as_row(&report)
            };
            assert_eq!(
                report,
                reference,
                "{threads} thread(s), {} x {}",
                shape.width(),
                shape.height()
            );
            assert_eq!(
                report.length_mean.to_bits(),
                reference.length_mean.to_bits()
            );
        }
    }
    reference
}

#[test]
fn a_tall_float_map_reports_what_the_same_row_reports_on_any_thread_count() {
    let texels = float_texels();
    let (row, column) = both_shapes(&texels, Samples::F32);
    let report = check_everywhere(&row, &column);

    // The reference: one sequential pass in raster order.
    let (mut degenerate, mut non_unit, mut below, mut range) = (vec![], vec![], vec![], vec![]);
    let (mut sum, mut n, mut min, mut max) = (0.0f64, 0u64, f64::INFINITY, 0.0f64);
    for (i, t) in texels.iter().enumerate() {
        let v = Vec3::from_array(*t);
        if !v.is_finite() || v == Vec3::ZERO {
            degenerate.push(i);
            continue;
        }
        let len = v.as_dvec3().length();
        sum += len;
        n += 1;
        min = min.min(len);
        max = max.max(len);
        if (len - 1.0).abs() > 1e-3 {
            non_unit.push(i);
        }
        if v.z < 0.0 {
            below.push(i);
        }
        if t.iter().any(|c| c.abs() > 1.001) {
            range.push(i);
        }
    }
    // The input is what it claims: every list overflows its five entries, and those entries come
    // from far apart (different chunks of the column).
    for list in [&degenerate, &non_unit, &below, &range] {
        assert!(
            list.len() > 5 && list[4] > 300_000,
            "{:?}",
            &list[..list.len().min(6)]
        );
    }
    assert_eq!(report.degenerate, expected(&degenerate));
    assert_eq!(report.non_unit, expected(&non_unit));
    assert_eq!(report.below_surface, expected(&below));
    assert_eq!(report.out_of_range, expected(&range));
    assert_eq!(report.length_min, min);
    assert_eq!(report.length_max, max);
    assert_eq!(report.length_mean.to_bits(), (sum / n as f64).to_bits());
    assert_eq!(report.flat, None);

    // The mean is a test of the order: adding the same lengths in chunks of 64 Ki and then the
    // chunk sums gives other bits, so the equality above is not automatic.
    let chunked: f64 = texels
        .chunks(1 << 16)
        .map(|c| {
            c.iter()
                .map(|t| Vec3::from_array(*t))
                .filter(|v| v.is_finite() && *v != Vec3::ZERO)
                .map(|v| v.as_dvec3().length())
                .sum::<f64>()
        })
        .sum();
    assert_ne!((chunked / n as f64).to_bits(), report.length_mean.to_bits());
}

#[test]
fn a_tall_8_bit_map_reports_what_the_same_row_reports_on_any_thread_count() {
    let texels = u8_texels();
    let (row, column) = both_shapes(&texels, Samples::U8);
    let report = check_everywhere(&row, &column);

    let mut flat = [0u64; 4];
    let (mut non_unit, mut below) = (vec![], vec![]);
    let (mut sum, mut min, mut max) = (0.0f64, f64::INFINITY, 0.0f64);
    let tolerance = 3f64.sqrt() / 255.0 + 1e-5;
    for (i, t) in texels.iter().enumerate() {
        // The decoding of docs/conventions.md in f32, 2q / 255 - 1, its length in f64.
        let v = Vec3::from_array(t.map(|q| (2.0 * f32::from(q) - 255.0) / 255.0));
        let len = v.as_dvec3().length();
        sum += len;
        min = min.min(len);
        max = max.max(len);
        if (len - 1.0).abs() > tolerance {
            non_unit.push(i);
        }
        if v.z < 0.0 {
            below.push(i);
        }
        if t[2] == 255 && (127..=128).contains(&t[0]) && (127..=128).contains(&t[1]) {
            flat[2 * usize::from(t[0] == 128) + usize::from(t[1] == 128)] += 1;
        }
    }
    assert!(non_unit.len() > 5 && below.len() > 5);
    assert_eq!(report.non_unit, expected(&non_unit));
    assert_eq!(report.below_surface, expected(&below));
    assert!(report.degenerate.is_empty() && report.out_of_range.is_empty());
    assert_eq!((report.length_min, report.length_max), (min, max));
    assert_eq!(report.length_mean.to_bits(), (sum / N as f64).to_bits());
    // 127 127 255 is the most frequent by construction (5 of 16 against 4 of 16).
    assert!(flat[0] > flat[3] && flat[3] > flat[1].max(flat[2]));
    let f = report.flat.expect("a flat colour");
    assert_eq!(
        (f.code, f.count, f.kind),
        ([127, 127, 255], flat[0], "truncate")
    );
}

fn scan_as_row(s: &MapScan) -> MapScan {
    MapScan {
        degenerate: transposed(&s.degenerate),
        out_of_range: transposed(&s.out_of_range),
    }
}

#[test]
fn a_tall_map_scans_like_the_same_row_on_any_thread_count() {
    let texels = float_texels();
    let (row, column) = both_shapes(&texels, Samples::F32);
    let degenerate: Vec<usize> = (0..N)
        .filter(|&i| {
            let v = Vec3::from_array(texels[i]);
            !v.is_finite() || v == Vec3::ZERO
        })
        .collect();
    let range: Vec<usize> = (0..N)
        .filter(|&i| !degenerate.contains(&i) && texels[i].iter().any(|c| c.abs() > 1.001))
        .collect();
    let want = MapScan {
        degenerate: expected(&degenerate),
        out_of_range: expected(&range),
    };
    assert!(degenerate.len() > 5 && range.len() > 5);
    for threads in [1, 2, 7] {
        assert_eq!(on_threads(threads, || scan_map(&row, false)), want);
        assert_eq!(
            scan_as_row(&on_threads(threads, || scan_map(&column, false))),
            want
        );
        // The reader refuses the column, naming the first texels in raster order.
        let refused = on_threads(threads, || {
            MapReader::new(&column, "tall.exr".as_ref(), MapOptions::default()).map(|r| r.scan)
        });
        match refused {
            Err(Error::Degenerate { count, first, .. }) => {
                assert_eq!(count, degenerate.len() as u64);
                assert_eq!(first, transposed(&want.degenerate).first);
            }
            other => panic!("expected a degenerate-texel error, got {other:?}"),
        }
        let accepted = on_threads(threads, || {
            let options = MapOptions {
                on_degenerate: OnDegenerate::Flat,
                accept_out_of_range: true,
                normalize: true,
                ..MapOptions::default()
            };
            MapReader::new(&column, "tall.exr".as_ref(), options).map(|r| r.scan)
        });
        assert_eq!(scan_as_row(&accepted.unwrap()), want);
    }
}

fn float_image(width: usize, height: usize, channels: usize, samples: Vec<f32>) -> RawImage {
    RawImage::new(
        width,
        height,
        channels,
        Samples::F32(samples),
        Format::Exr,
        ColorTags::default(),
    )
    .unwrap()
}

/// The value drawn at the centre of texel (x, y), row 0 at the top.
fn at(texture: &Texture, x: usize, y: usize) -> Vec3 {
    let (w, h) = (texture.width() as f32, texture.height() as f32);
    texture.sample(Vec2::new((x as f32 + 0.5) / w, 1.0 - (y as f32 + 0.5) / h))
}

#[test]
fn a_normal_map_preview_lists_the_texels_it_draws_flat() {
    // 5 x 4 RGBA floats leaning towards +x; the alpha of every texel is NaN (ignored), and four
    // texels have no direction.
    let (w, h) = (5, 4);
    let bad = [
        (1, 0, [f32::NAN, 0.0, 1.0]),
        (3, 1, [0.0, f32::INFINITY, 1.0]),
        (0, 2, [0.0; 3]),
        (4, 3, [0.0, 0.0, f32::NEG_INFINITY]),
    ];
    let mut samples = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let v = bad
                .iter()
                .find(|b| (b.0, b.1) == (x, y))
                .map_or([0.6, 0.0, 0.8], |b| b.2);
            samples.extend(v);
            samples.push(f32::NAN);
        }
    }
    let texture = normal_texture(&float_image(w, h, 4, samples), Convention::OpenGl).unwrap();
    let listed: Vec<(usize, usize)> = bad.iter().map(|b| (b.0, b.1)).collect();
    assert_eq!(
        texture.replaced(),
        &Defects {
            count: 4,
            first: listed
        }
    );
    for y in 0..h {
        for x in 0..w {
            let want = if bad.iter().any(|b| (b.0, b.1) == (x, y)) {
                Vec3::Z
            } else {
                Vec3::new(0.6, 0.0, 0.8)
            };
            let got = at(&texture, x, y);
            assert!((got - want).length() < 1e-4, "({x}, {y}): {got}");
        }
    }

    // Past five texels the count goes on and the list stops; two-channel maps are read as x, y.
    let texture = normal_texture(
        &float_image(4, 2, 2, vec![f32::NAN; 16]),
        Convention::DirectX,
    )
    .unwrap();
    let first = vec![(0, 0), (1, 0), (2, 0), (3, 0), (0, 1)];
    assert_eq!(texture.replaced(), &Defects { count: 8, first });
    assert_eq!(at(&texture, 2, 1), Vec3::Z);

    // Integer codes always have a direction.
    let codes = RawImage::new(
        2,
        1,
        3,
        Samples::U8(vec![0, 0, 0, 255, 255, 255]),
        Format::Png,
        ColorTags::default(),
    )
    .unwrap();
    assert!(normal_texture(&codes, Convention::OpenGl)
        .unwrap()
        .replaced()
        .is_empty());
}

#[test]
fn a_colour_preview_lists_the_texels_that_are_not_finite_and_draws_them_black() {
    // All NaN: every texel listed, and drawn black (not NaN, which the render would clamp).
    let texture = color_texture(&float_image(3, 3, 3, vec![f32::NAN; 27]));
    let first = vec![(0, 0), (1, 0), (2, 0), (0, 1), (1, 1)];
    assert_eq!(texture.replaced(), &Defects { count: 9, first });
    for y in 0..3 {
        for x in 0..3 {
            assert_eq!(at(&texture, x, y), Vec3::ZERO);
        }
    }

    // One infinite channel in a grey map: listed; its neighbours keep their colour (a NaN would
    // have spread over them through the bilinear filter). A NaN alpha is not drawn: not listed.
    let samples = vec![0.25, f32::NAN, f32::INFINITY, 1.0, 0.25, 1.0];
    let texture = color_texture(&float_image(3, 1, 2, samples));
    assert_eq!(
        texture.replaced(),
        &Defects {
            count: 1,
            first: vec![(1, 0)]
        }
    );
    assert!((at(&texture, 0, 0) - Vec3::splat(0.25)).length() < 1e-5);
    assert!((at(&texture, 2, 0) - Vec3::splat(0.25)).length() < 1e-5);
    assert!(at(&texture, 1, 0).length() < 1e-5);

    // Finite floats are drawn as stored, nothing listed.
    let texture = color_texture(&float_image(1, 1, 3, vec![0.1, 0.2, 0.3]));
    assert!(texture.replaced().is_empty());
    assert_eq!(at(&texture, 0, 0), Vec3::new(0.1, 0.2, 0.3));
}
