//! Numerical extremes (issue "hostile", extremes suite): tiny and odd sizes, strengths and
//! densities from 0 to the edge of f32, degenerate height fields, odd normals, every view angle
//! and parallax method. Expected values come from the mathematics: a constant map is exactly
//! flat; every normal is finite and unit length; as strength grows the normal tends to the
//! horizontal direction of the gradient; a grazing lookup never moves beyond the v.z guard.

use bumpbake::parallax::{trace_walk, HeightField, Method, ParallaxOptions, MAX_SAMPLES, MIN_VZ};
use bumpbake::{
    encode_normal_image, height_to_normals, Bits, Channels, EdgeMode, Filter, Grid, NormalOptions,
    Samples, Storage, Vec3,
};
use glam::Vec2;

const SIZES: [(usize, usize); 6] = [(1, 1), (1, 9), (9, 1), (2, 2), (5, 3), (7, 11)];
const STRENGTHS: [f32; 8] = [0.0, 1e-30, 1e-6, 1.0, 1e6, 1e30, 3.0e38, f32::MAX];

fn normals(heights: &Grid<f32>, filter: Filter, edge: EdgeMode, strength: f32) -> Grid<Vec3> {
    let options = NormalOptions {
        filter,
        edge,
        strength,
        ..NormalOptions::default()
    };
    height_to_normals(heights, &options, |n| n).expect("valid options and heights")
}

fn assert_unit(n: Vec3, what: &str) {
    assert!(n.is_finite(), "{what}: {n}");
    assert!(
        (n.length() - 1.0).abs() < 1e-5,
        "{what}: |{n}| = {}",
        n.length()
    );
    assert!(n.z >= 0.0, "{what}: {n} points below the surface");
}

/// The height fields of the suite, on a `w` x `h` grid.
fn fields(w: usize, h: usize) -> Vec<(&'static str, Grid<f32>)> {
    let g = |f: &dyn Fn(usize, usize) -> f32| Grid::from_fn(w, h, f).unwrap();
    vec![
        ("constant", g(&|_, _| 0.37)),
        (
            "spike",
            g(&|x, y| if (x, y) == (w / 2, h / 2) { 1.0 } else { 0.0 }),
        ),
        ("checkerboard", g(&|x, y| ((x + y) % 2) as f32)),
        ("large offset", g(&|x, _| 1000.0 + 0.001 * (x as f32).sin())),
        ("subnormal steps", g(&|x, y| (x + 2 * y) as f32 * 1e-40)),
        (
            "near the limit",
            g(&|x, _| if x % 2 == 0 { 9.9e29 } else { -9.9e29 }),
        ),
    ]
}

#[test]
fn every_normal_is_finite_and_unit_at_every_size_strength_filter_and_edge() {
    for (w, h) in SIZES {
        for (name, heights) in fields(w, h) {
            for filter in Filter::ALL {
                for edge in EdgeMode::ALL {
                    for strength in STRENGTHS {
                        let map = normals(&heights, filter, edge, strength);
                        for (i, &n) in map.data().iter().enumerate() {
                            let what =
                                format!("{name} {w}x{h} {filter} {edge} S={strength} texel {i}");
                            assert_unit(n, &what);
                            if name == "constant" || strength == 0.0 {
                                // No slope at all: exactly flat, not merely close.
                                assert_eq!(n, Vec3::Z, "{what}");
                            }
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn density_extremes_stay_finite_and_unit() {
    let heights = Grid::from_fn(7, 5, |x, y| ((x * 3 + y * 5) % 7) as f32 / 7.0).unwrap();
    for density in [1e-6, 0.5, 1.0, 2.5, 1e6] {
        for strength in [0.0f32, 1.0, 1e6, 1e30] {
            let options = NormalOptions {
                density,
                strength,
                ..NormalOptions::default()
            };
            match height_to_normals(&heights, &options, |n| n) {
                Ok(map) => map
                    .data()
                    .iter()
                    .for_each(|&n| assert_unit(n, &format!("D={density} S={strength}"))),
                // Refused only when S x D overflows f32, as documented.
                Err(e) => assert!(
                    (f64::from(strength) * density) as f32 == f32::INFINITY,
                    "D={density} S={strength}: {e}"
                ),
            }
        }
    }
}

#[test]
fn as_strength_grows_the_normal_tends_to_the_horizontal_gradient_direction() {
    // h = x / 8 on a clamped 9 x 3 map: the gradient points along +x everywhere inside, so
    // n -> (-1, 0, 0) as S grows, with n.z = 1 / sqrt(1 + (S / 8)^2) exactly in the limit.
    let heights = Grid::from_fn(9, 3, |x, _| x as f32 / 8.0).unwrap();
    let mut last_z = 1.0f32;
    for strength in [1.0f32, 1e3, 1e6, 1e12, 1e30, f32::MAX] {
        let n = *normals(&heights, Filter::Central, EdgeMode::Clamp, strength).get(4, 1);
        assert_unit(n, &format!("S={strength}"));
        let slope = f64::from(strength) / 8.0;
        let z = 1.0 / (1.0 + slope * slope).sqrt();
        assert!(
            (f64::from(n.z) - z).abs() < 1e-6,
            "S={strength}: z {} vs {z}",
            n.z
        );
        assert!(n.z <= last_z, "z grows back at S={strength}");
        assert!(n.y.abs() < 1e-6 && n.x < 0.0, "S={strength}: {n}");
        last_z = n.z;
    }
    assert!((last_z as f64) < 1e-30, "the limit is horizontal");
}

#[test]
fn odd_normals_encode_to_the_codes_the_formula_gives() {
    // c = round((n + 1) / 2 * 255), applied to the vector as given (round keeps the length).
    let cases = [
        (Vec3::splat(0.5), [191, 191, 191]),
        (Vec3::X, [255, 128, 128]),
        (-Vec3::X, [0, 128, 128]),
        (Vec3::Y, [128, 255, 128]),
        (-Vec3::Y, [128, 0, 128]),
        (Vec3::new(0.0, 0.0, -1.0), [128, 128, 0]),
        (Vec3::new(2.0, -2.0, 0.0), [255, 0, 128]),
    ];
    let grid = Grid::from_vec(cases.len(), 1, cases.iter().map(|c| c.0).collect()).unwrap();
    let image = encode_normal_image(&grid, Storage::Unorm(Bits::Eight), Channels::Rgb).unwrap();
    let want: Vec<u8> = cases.iter().flat_map(|c| c.1).collect();
    assert_eq!(image.samples, Samples::U8(want));
    // x^2 + y^2 > 1 in a two-channel map: z reconstructs to 0, never NaN.
    assert_eq!(bumpbake::codec::reconstruct_z(0.9, 0.9), 0.0);
}

#[test]
fn every_method_view_and_sample_count_gives_a_finite_lookup_within_the_guard() {
    let heights = Grid::from_fn(8, 8, |x, y| ((x * 5 + y * 3) % 8) as f32 / 7.0).unwrap();
    let field = HeightField::new(&heights, false);
    let t = Vec2::new(0.3, 0.6);
    for method in Method::ALL {
        for scale in [0.0f32, 0.05, 1.0, 1000.0] {
            for samples in [1, 2, 32, MAX_SAMPLES] {
                for angle in [0.0f64, 30.0, 60.0, 85.0, 89.0, 89.99] {
                    let a = angle.to_radians();
                    let v = Vec3::new(a.sin() as f32 * 0.6, a.sin() as f32 * 0.8, a.cos() as f32);
                    let options = ParallaxOptions {
                        method,
                        scale,
                        bias: scale * 0.5,
                        samples_min: samples,
                        samples_max: samples,
                        ..ParallaxOptions::default()
                    };
                    let (hit, _) = trace_walk(&field, &options, t, v);
                    let what = format!("{method} scale {scale} n {samples} at {angle} deg");
                    assert!(hit.uv.is_finite() && hit.z.is_finite(), "{what}: {hit:?}");
                    // |h_sb| <= scale + bias for heights in [0, 1], and the lookup moves at most
                    // |h_sb| |v.xy| / max(v.z, MIN_VZ) (offset limiting: |h_sb| |v.xy|).
                    let reach = 1.5 * scale * Vec2::new(v.x, v.y).length() / v.z.max(MIN_VZ);
                    let moved = (hit.uv - t).length();
                    assert!(
                        moved <= reach * (1.0 + 1e-4) + 1e-6,
                        "{what}: moved {moved} > {reach}"
                    );
                }
            }
        }
    }
}
