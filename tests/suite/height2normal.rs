//! height2normal: stencils, signs, conventions, analytic accuracy, tiling, determinism, CLI.
//!
//! Expected values come from outside the code under test: the ramp's slope, a stencil's exact
//! frequency response on a sinusoid, Taylor remainder bounds, the lecture's formula written out
//! independently here, and numerics.md's measured table as a cross-check.

use std::f64::consts::PI;

use bumpbake::codec::encode_rgb8;
use bumpbake::{
    height_to_normals, Convention, EdgeMode, Filter, Grid, HeightMap, NormalOptions, Vec3,
};

use crate::util::angle_deg;

fn normals(h: &HeightMap, options: &NormalOptions) -> Grid<Vec3> {
    height_to_normals(h, options, |n| n).expect("kernel runs")
}

fn colours(h: &HeightMap, options: &NormalOptions) -> Grid<[u8; 3]> {
    height_to_normals(h, options, encode_rgb8).expect("kernel runs")
}

fn field(w: usize, h: usize, f: impl Fn(f64, f64) -> f64) -> HeightMap {
    Grid::from_fn(w, h, |x, y| f(x as f64, y as f64) as f32).unwrap()
}

fn opts(filter: Filter, strength: f32) -> NormalOptions {
    NormalOptions {
        filter,
        strength,
        ..NormalOptions::default()
    }
}

/// Texels far enough from the border that no stencil reaches it (clamped ramps are not ramps there).
fn interior(g: &Grid<Vec3>, margin: usize) -> impl Iterator<Item = (usize, usize, Vec3)> + '_ {
    (margin..g.height() - margin)
        .flat_map(move |y| (margin..g.width() - margin).map(move |x| (x, y, *g.get(x, y))))
}

#[test]
fn every_stencil_has_unit_ramp_gain_along_x_and_y() {
    // h = x / 64 with strength 64 rises one texel per texel: slope 1, n = (-1, 0, 1) / sqrt(2).
    for filter in Filter::ALL {
        let options = NormalOptions {
            edge: EdgeMode::Clamp,
            ..opts(filter, 64.0)
        };
        let along_x = normals(&field(32, 32, |x, _| x / 64.0), &options);
        // Rising toward the top of the picture: h grows as the row decreases.
        let along_y = normals(&field(32, 32, |_, y| (31.0 - y) / 64.0), &options);
        for (x, y, n) in interior(&along_x, 4) {
            let slope = -n.x / n.z;
            assert!(
                (slope - 1.0).abs() < 2e-5,
                "{filter}: x slope {slope} at ({x}, {y})"
            );
            assert_eq!(n.y, 0.0, "{filter}: a ramp along x has no y slope");
        }
        for (x, y, n) in interior(&along_y, 4) {
            let slope = -n.y / n.z;
            assert!(
                (slope - 1.0).abs() < 2e-5,
                "{filter}: y slope {slope} at ({x}, {y})"
            );
            assert_eq!(n.x, 0.0, "{filter}: a ramp along y has no x slope");
        }
    }
}

#[test]
fn stencil_taps_sum_to_unit_gain() {
    for filter in Filter::ALL {
        let s = filter.stencil();
        let gain: f64 = s
            .pairs
            .iter()
            .map(|p| f64::from(p.weight) * (p.plus + p.minus) as f64)
            .sum::<f64>()
            * s.smooth.iter().map(|&w| f64::from(w)).sum::<f64>();
        assert!((gain - 1.0).abs() < 1e-6, "{filter}: gain {gain}");
    }
}

#[test]
fn signs_follow_the_conventions() {
    let right = field(16, 16, |x, _| x / 16.0);
    let up = field(16, 16, |_, y| (15.0 - y) / 16.0);
    let centre = |g: &Grid<[u8; 3]>| *g.get(8, 8);
    for filter in Filter::ALL {
        let base = NormalOptions {
            edge: EdgeMode::Clamp,
            ..opts(filter, 4.0)
        };
        let c = centre(&colours(&right, &base));
        assert!(
            c[0] < 128 && c[1] == 128,
            "{filter}: ramp to the right gives {c:?}"
        );
        let inverted = centre(&colours(
            &right,
            &NormalOptions {
                invert_x: true,
                ..base.clone()
            },
        ));
        assert!(inverted[0] > 128, "{filter}: --invert-x gives {inverted:?}");
        let depth = centre(&colours(
            &right,
            &NormalOptions {
                depth: true,
                ..base.clone()
            },
        ));
        assert!(
            depth[0] > 128,
            "{filter}: --depth on a rising ramp gives {depth:?}"
        );

        let gl = centre(&colours(&up, &base));
        assert!(
            gl[1] < 128 && gl[0] == 128,
            "{filter}: opengl ramp up gives {gl:?}"
        );
        let dx = centre(&colours(
            &up,
            &NormalOptions {
                convention: Convention::DirectX,
                ..base.clone()
            },
        ));
        assert!(dx[1] > 128, "{filter}: directx ramp up gives {dx:?}");
        // Switching the convention flips green only, exactly (255 - g).
        assert_eq!((dx[0], dx[2]), (gl[0], gl[2]));
        // Round to nearest is symmetric about 127.5, so away from ties the codes sum to 255.
        assert_eq!(
            u32::from(dx[1]) + u32::from(gl[1]),
            255,
            "{filter}: {gl:?} vs {dx:?}"
        );
    }
}

#[test]
fn constant_maps_are_exactly_flat_for_every_filter_edge_and_strength() {
    for value in [0.0f32, 0.37, 1.0, 1000.0] {
        let flat = Grid::from_vec(9, 7, vec![value; 63]).unwrap();
        for filter in Filter::ALL {
            for edge in EdgeMode::ALL {
                for strength in [0.0, 1.0, 1e3, 1e15, 1e30] {
                    for density in [1.0, 2.5] {
                        let options = NormalOptions {
                            edge,
                            density,
                            ..opts(filter, strength)
                        };
                        let out = colours(&flat, &options);
                        assert!(
                            out.data().iter().all(|&c| c == [128, 128, 255]),
                            "{filter} {edge} S={strength} D={density} h={value}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn one_by_one_and_thin_maps_are_flat_and_finite() {
    for (w, h) in [(1, 1), (1, 5), (5, 1), (2, 2)] {
        let map = field(w, h, |x, y| (x * 0.3 + y * 0.7) % 1.0);
        for filter in Filter::ALL {
            for edge in EdgeMode::ALL {
                let n = normals(
                    &map,
                    &NormalOptions {
                        edge,
                        ..opts(filter, 10.0)
                    },
                );
                assert!(n
                    .data()
                    .iter()
                    .all(|v| v.is_finite() && (v.length() - 1.0).abs() < 1e-5));
            }
        }
    }
}

#[test]
fn huge_strength_stays_finite_and_unit() {
    let map = field(16, 16, |x, y| ((x * 7.0 + y * 3.0) % 5.0) / 5.0);
    for filter in Filter::ALL {
        let n = normals(
            &map,
            &NormalOptions {
                edge: EdgeMode::Wrap,
                ..opts(filter, 1e30)
            },
        );
        for v in n.data() {
            assert!(
                v.is_finite() && (v.length() - 1.0).abs() < 1e-5,
                "{filter}: {v}"
            );
        }
    }
}

/// The exact response of a stencil to cos(k x): the derivative pairs give
/// sum 2 w sin(k p) (for p = m) times the smoothing's sum s_j cos(k j). The pair weights already
/// include the division by the smoothing's sum (the unit-gain divisor), the smoothing taps do not.
fn transfer(filter: Filter, k: f64) -> (f64, f64) {
    let s = filter.stencil();
    let derivative: f64 = s
        .pairs
        .iter()
        .map(|p| {
            assert_eq!(p.plus, p.minus, "symmetric stencils only");
            2.0 * f64::from(p.weight) * (k * p.plus as f64).sin()
        })
        .sum();
    let r = s.smooth.len() as f64 / 2.0 - 0.5;
    let smooth: f64 = s
        .smooth
        .iter()
        .enumerate()
        .map(|(j, &w)| f64::from(w) * (k * (j as f64 - r)).cos())
        .sum::<f64>();
    (derivative, smooth)
}

/// h = a sin(k x) sin(k y) on an N x N map with `cycles` periods: tileable, max slope a k.
fn sinusoid(n: usize, cycles: f64, a: f64) -> (HeightMap, impl Fn(f64, f64) -> (f64, f64)) {
    let k = 2.0 * PI * cycles / n as f64;
    let map = field(n, n, move |x, y| a * (k * x).sin() * (k * y).sin());
    // Gradient in texels: d/dx, and d/dy_up = -d/drow.
    let grad = move |x: f64, y: f64| {
        (
            a * k * (k * x).cos() * (k * y).sin(),
            -a * k * (k * x).sin() * (k * y).cos(),
        )
    };
    (map, grad)
}

#[test]
fn symmetric_stencils_match_their_exact_frequency_response_on_a_sinusoid() {
    let (n, cycles) = (64usize, 4.0);
    let k = 2.0 * PI * cycles / n as f64;
    let a = 1.0 / k; // max slope 1, as in numerics.md's table
    let (map, grad) = sinusoid(n, cycles, a);
    for filter in Filter::ALL.into_iter().filter(|f| *f != Filter::Forward) {
        let (d, s) = transfer(filter, k);
        let out = normals(&map, &opts(filter, 1.0));
        let mut worst_vs_truth: f64 = 0.0;
        for y in 0..n {
            for x in 0..n {
                let (gx, gy) = grad(x as f64, y as f64);
                // d/dx of sin(kx) sin(ky) filtered = a k cos(kx) sin(ky) * (D / k) * S.
                let predicted = Vec3::new(-(gx * d / k * s) as f32, -(gy * d / k * s) as f32, 1.0);
                let truth = Vec3::new(-gx as f32, -gy as f32, 1.0);
                let got = *out.get(x, y);
                let err = angle_deg(got, predicted);
                assert!(
                    err < 2e-3,
                    "{filter} at ({x}, {y}): {err} degrees off its frequency response"
                );
                worst_vs_truth = worst_vs_truth.max(angle_deg(got, truth));
            }
        }
        // Cross-check with numerics.md's measured maxima (4 cycles / 64 px, max slope 1).
        let table = match filter {
            Filter::Central => Some(0.74),
            Filter::Sobel => Some(1.85),
            Filter::Scharr => Some(1.57),
            Filter::Farid5 => Some(3.48),
            Filter::Central4 => Some(0.022),
            Filter::Central6 => Some(0.0007),
            _ => None,
        };
        if let Some(expected) = table {
            let ratio = worst_vs_truth / expected;
            assert!(
                (0.85..1.15).contains(&ratio),
                "{filter}: max error {worst_vs_truth:.5} degrees vs numerics.md {expected}"
            );
        }
    }
}

/// Max error bound from a gradient error bound e (per axis): the map g -> normalize(-g, 1) is
/// 1-Lipschitz from R^2 to the sphere, so the angle is at most |g_hat - g| <= sqrt(2) e radians.
fn angle_bound_deg(per_axis: f64) -> f64 {
    (2f64.sqrt() * per_axis).to_degrees()
}

fn errors(out: &Grid<Vec3>, truth: impl Fn(usize, usize) -> Vec3, margin: usize) -> (f64, f64) {
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    let mut count = 0.0;
    for (x, y, n) in interior(out, margin) {
        let e = angle_deg(n, truth(x, y));
        sum += e;
        max = max.max(e);
        count += 1.0;
    }
    (sum / count, max)
}

#[test]
fn sinusoid_errors_stay_under_taylor_bounds_from_float_and_16_bit_heights() {
    let (n, cycles) = (128usize, 4.0);
    let k = 2.0 * PI * cycles / n as f64;
    let strength = 24.0;
    // Heights in [0, 1]: h = 0.5 + 0.5 sin sin, so the slope amplitude is S * 0.5 * k.
    let a = 0.5;
    let exact = |x: f64, y: f64| {
        let gx = strength * a * k * (k * x).cos() * (k * y).sin();
        let gy = -strength * a * k * (k * x).sin() * (k * y).cos();
        Vec3::new(-gx as f32, -gy as f32, 1.0)
    };
    let float_map = field(n, n, |x, y| 0.5 + a * (k * x).sin() * (k * y).sin());
    let sixteen = float_map.map(|&h| (h * 65535.0).round() / 65535.0);
    // Taylor remainders on S a sin(k x): max |d^(m) / dx^m| = S a k^m.
    // forward: f'' / 2; central: f''' / 6; central4: f^(5) / 30; central6: f^(7) / 140.
    let cases = [
        (Filter::Forward, strength * a * k.powi(2) / 2.0, 1.0),
        (Filter::Central, strength * a * k.powi(3) / 6.0, 1.0),
        (
            Filter::Central4,
            strength * a * k.powi(5) / 30.0,
            18.0 / 12.0,
        ),
        (
            Filter::Central6,
            strength * a * k.powi(7) / 140.0,
            110.0 / 60.0,
        ),
    ];
    for (filter, truncation, tap_sum) in cases {
        let shift = if filter == Filter::Forward { 0.5 } else { 0.0 };
        for (label, map, quantum) in [
            ("float", &float_map, 0.0),
            ("16-bit", &sixteen, 0.5 / 65535.0),
        ] {
            let out = normals(map, &opts(filter, strength as f32));
            // Rounding of 16-bit heights adds at most S * sum|w| * quantum per axis; f32 rounding
            // of the heights adds a little more (1e-7 relative).
            let per_axis = truncation + strength * tap_sum * (quantum + 1.2e-7);
            // The forward difference estimates the slope at x + 1/2 (numerics.md), which is
            // what the bound is about; compare with the truth there.
            let truth = |x: usize, y: usize| exact(x as f64 + shift, y as f64 - shift);
            let (mean, max) = errors(&out, truth, 0);
            let bound = angle_bound_deg(per_axis);
            assert!(
                max <= bound,
                "{filter} {label}: max {max:.5} > bound {bound:.5} degrees"
            );
            assert!(mean <= max, "{filter} {label}");
            eprintln!("sinusoid {filter:>8} {label:>6}: mean {mean:.5} max {max:.5} bound {bound:.5} degrees");
        }
    }
}

#[test]
fn gaussian_errors_stay_under_taylor_bounds() {
    let (n, sigma, strength) = (96usize, 10.0f64, 16.0f64);
    let c = (n as f64 - 1.0) / 2.0;
    let g = |t: f64| (-t * t / (2.0 * sigma * sigma)).exp();
    let map = field(n, n, |x, y| g(x - c) * g(y - c));
    let exact = |x: f64, y: f64| {
        let (dx, dy) = (x - c, y - c);
        let gx = -strength * dx / (sigma * sigma) * g(dx) * g(dy);
        // Up is decreasing row.
        let gy = strength * dy / (sigma * sigma) * g(dx) * g(dy);
        Vec3::new(-gx as f32, -gy as f32, 1.0)
    };
    // Max of |d^m/dt^m exp(-t^2 / 2 sigma^2)| over t, via the Hermite form, sampled finely.
    let hermite_max = |m: i32| {
        (0..40000)
            .map(|i| {
                let t = i as f64 / 40000.0 * 8.0; // in units of sigma
                let he = match m {
                    2 => t * t - 1.0,
                    3 => t.powi(3) - 3.0 * t,
                    5 => t.powi(5) - 10.0 * t.powi(3) + 15.0 * t,
                    _ => unreachable!(),
                };
                (he * (-t * t / 2.0).exp()).abs()
            })
            .fold(0.0, f64::max)
            * 1.01
            / sigma.powi(m)
    };
    let cases = [
        (Filter::Forward, hermite_max(2) / 2.0, 0.5),
        (Filter::Central, hermite_max(3) / 6.0, 0.0),
        (Filter::Central4, hermite_max(5) / 30.0, 0.0),
    ];
    for (filter, truncation, shift) in cases {
        let out = normals(
            &map,
            &NormalOptions {
                edge: EdgeMode::Clamp,
                ..opts(filter, strength as f32)
            },
        );
        let per_axis = strength * truncation + strength * 3e-7;
        let bound = angle_bound_deg(per_axis);
        let (mean, max) = errors(&out, |x, y| exact(x as f64 + shift, y as f64 - shift), 4);
        assert!(max <= bound, "{filter}: max {max:.5} > bound {bound:.5}");
        eprintln!("gaussian {filter:>8}: mean {mean:.5} max {max:.5} bound {bound:.5} degrees");
    }
}

/// Bilinear sample with wrap at texel coordinate (px, py), written independently of the kernel.
fn bilinear(h: &HeightMap, px: f64, py: f64) -> f64 {
    let (w, hh) = (h.width() as f64, h.height() as f64);
    let (px, py) = (px.rem_euclid(w), py.rem_euclid(hh));
    let (x0, y0) = (px.floor(), py.floor());
    let (tx, ty) = (px - x0, py - y0);
    let at =
        |x: f64, y: f64| f64::from(*h.get((x.rem_euclid(w)) as usize, (y.rem_euclid(hh)) as usize));
    let top = at(x0, y0) * (1.0 - tx) + at(x0 + 1.0, y0) * tx;
    let bottom = at(x0, y0 + 1.0) * (1.0 - tx) + at(x0 + 1.0, y0 + 1.0) * tx;
    top * (1.0 - ty) + bottom * ty
}

#[test]
fn forward_filter_reproduces_the_lectures_formula_with_density() {
    // The lecture: x = BumpDensity * u; F = h(x, y); Fx = h(x + dx, y); Fy = h(x, y + dy);
    // Normal = normalize(-dFx, -dFy, 1), with dx one texel of the height map and v up the picture.
    let map = field(24, 20, |x, y| {
        0.5 + 0.3 * (x * 0.7).sin() * (y * 0.45 + 1.0).cos()
    });
    let strength = 3.0;
    for density in [1.0, 2.0, 3.5, 0.5] {
        let out = normals(
            &map,
            &NormalOptions {
                density,
                ..opts(Filter::Forward, strength)
            },
        );
        for y in 0..map.height() {
            for x in 0..map.width() {
                let (px, py) = (
                    density * (x as f64 + 0.5) - 0.5,
                    density * (y as f64 + 0.5) - 0.5,
                );
                let f = bilinear(&map, px, py);
                let fx = bilinear(&map, px + 1.0, py);
                let fy = bilinear(&map, px, py - 1.0); // one texel up the picture
                                                       // Output texels are 1/D input texels wide: slopes grow by D.
                let dfx = f64::from(strength) * density * (fx - f);
                let dfy = f64::from(strength) * density * (fy - f);
                let lecture = Vec3::new(-dfx as f32, -dfy as f32, 1.0);
                let err = angle_deg(*out.get(x, y), lecture);
                assert!(err < 1e-3, "D={density} ({x}, {y}): {err} degrees");
            }
        }
    }
}

#[test]
fn integer_density_repeats_the_map() {
    // With D = 2 the output shows the map twice per axis: texel x and x + W/2 are the same.
    let map = field(32, 32, |x, y| {
        0.5 + 0.4 * (2.0 * PI * x / 32.0).sin() * (2.0 * PI * 2.0 * y / 32.0).cos()
    });
    let out = colours(
        &map,
        &NormalOptions {
            density: 2.0,
            ..opts(Filter::Central, 4.0)
        },
    );
    for y in 0..16 {
        for x in 0..16 {
            assert_eq!(out.get(x, y), out.get(x + 16, y + 16));
        }
    }
}

#[test]
fn wrap_output_commutes_with_rolling_the_input() {
    let map = field(40, 28, |x, y| {
        ((x * 0.37).sin() * (y * 0.91).cos() + (x * y * 0.01).sin()) * 0.5 + 0.5
    });
    let roll = |g: &HeightMap, kx: usize, ky: usize| {
        Grid::from_fn(g.width(), g.height(), |x, y| {
            *g.get(
                (x + g.width() - kx) % g.width(),
                (y + g.height() - ky) % g.height(),
            )
        })
        .unwrap()
    };
    for filter in Filter::ALL {
        let options = opts(filter, 6.0);
        let base = colours(&map, &options);
        for (kx, ky) in [(1, 0), (0, 3), (17, 11)] {
            let rolled = colours(&roll(&map, kx, ky), &options);
            for y in 0..map.height() {
                for x in 0..map.width() {
                    let src = base.get(
                        (x + map.width() - kx) % map.width(),
                        (y + map.height() - ky) % map.height(),
                    );
                    assert_eq!(
                        rolled.get(x, y),
                        src,
                        "{filter} roll ({kx}, {ky}) at ({x}, {y})"
                    );
                }
            }
        }
    }
}

#[test]
fn output_is_identical_for_every_thread_count() {
    let map = field(301, 203, |x, y| {
        ((x * 0.13).sin() * (y * 0.07).cos()) * 0.5 + 0.5
    });
    for density in [1.0, 1.7] {
        for filter in [Filter::Sobel, Filter::Central4, Filter::Farid5] {
            let options = NormalOptions {
                density,
                ..opts(filter, 9.0)
            };
            let runs: Vec<Grid<Vec3>> = [1, 2, 7]
                .iter()
                .map(|&threads| {
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()
                        .unwrap()
                        .install(|| normals(&map, &options))
                })
                .collect();
            // Bit-for-bit equality of the floats.
            let bits = |g: &Grid<Vec3>| {
                g.data()
                    .iter()
                    .flat_map(|v| v.to_array().map(f32::to_bits))
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&runs[0]), bits(&runs[1]));
            assert_eq!(bits(&runs[0]), bits(&runs[2]));
        }
    }
}

#[test]
fn invalid_options_are_errors_not_panics() {
    let map = field(4, 4, |x, _| x);
    for bad in [
        NormalOptions {
            strength: f32::NAN,
            ..NormalOptions::default()
        },
        NormalOptions {
            strength: -1.0,
            ..NormalOptions::default()
        },
        NormalOptions {
            strength: f32::INFINITY,
            ..NormalOptions::default()
        },
        NormalOptions {
            density: 0.0,
            ..NormalOptions::default()
        },
        NormalOptions {
            density: f64::NAN,
            ..NormalOptions::default()
        },
    ] {
        assert!(height_to_normals(&map, &bad, |n| n).is_err(), "{bad:?}");
    }
    let nan = Grid::from_vec(2, 1, vec![0.0, f32::NAN]).unwrap();
    assert!(bumpbake::check_finite_heights(&nan).is_err());
}
