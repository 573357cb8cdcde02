//! procedural: analytic gradients against finite differences, the lecture's bumps texel for texel,
//! height2normal on the height output within derived truncation bounds, tiling, supersampling,
//! seeds, CLI.

use bumpbake::image::Samples;
use bumpbake::io::{read_image, Limits};
use bumpbake::procedural::{
    sample_heights, sample_normals, Bricks, Bumps, Domes, Noise, NormalScale, Sine,
};
use bumpbake::{
    height_to_normals, Convention, EdgeMode, Filter, NormalOptions, Pattern, PatternOptions, Vec3,
};

use crate::util::{angle_deg, run, run_ok, s, temp_dir};

/// A small deterministic generator for test points (64-bit LCG, Knuth's MMIX constants).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn fract(x: f64) -> f64 {
    x - x.floor()
}

/// Sixth-order central difference with step `s`: error s^6 f^(7) / 140 (numerics.md, central6).
fn d6(f: impl Fn(f64) -> f64, x: f64, s: f64) -> f64 {
    (45.0 * (f(x + s) - f(x - s)) - 9.0 * (f(x + 2.0 * s) - f(x - 2.0 * s))
        + (f(x + 3.0 * s) - f(x - 3.0 * s)))
        / (60.0 * s)
}

/// Every pattern at parameters that exercise it, with a test-side predicate "is (u, v) at least
/// `m` (uv units) away from every slope discontinuity", derived from each documented formula.
/// `away(u, v, m)`: (u, v) is at least m (uv units) from every slope discontinuity.
type Away = Box<dyn Fn(f64, f64, f64) -> bool>;

fn patterns() -> Vec<(Pattern, Away)> {
    let bumps = Bumps::default();
    let (bd, bb) = (bumps.density, bumps.bump_size);
    let domes = Domes::default();
    let (dd, dr) = (domes.density, domes.radius);
    let bricks = Bricks::default();
    let (bc, br, bm, bw) = (
        f64::from(bricks.columns),
        f64::from(bricks.rows),
        bricks.mortar,
        bricks.bevel,
    );
    let noise = Noise {
        octaves: 3,
        seed: 7,
        ..Noise::default()
    };
    let periods: Vec<f64> = (0..noise.octaves)
        .map(|k| f64::from(noise.frequency << k))
        .collect();
    vec![
        (
            // The rim |p| = sqrt(B), in cell units (one cell = 1/D in uv).
            Pattern::Bumps(bumps),
            Box::new(move |u, v, m| {
                let (px, py) = (fract(bd * u) - 0.5, fract(bd * v) - 0.5);
                ((px * px + py * py).sqrt() - bb.sqrt()).abs() > m * bd
            }),
        ),
        (
            Pattern::Sine(Sine { fx: 3, fy: 5 }),
            Box::new(|_, _, _| true),
        ),
        (
            Pattern::Domes(domes.clone()),
            Box::new(move |u, v, m| {
                let (px, py) = (fract(dd * u) - 0.5, fract(dd * v) - 0.5);
                ((px * px + py * py).sqrt() - dr).abs() > m * dd
            }),
        ),
        (
            Pattern::Domes(Domes {
                dimples: true,
                ..domes
            }),
            Box::new(move |u, v, m| {
                let (px, py) = (fract(dd * u) - 0.5, fract(dd * v) - 0.5);
                ((px * px + py * py).sqrt() - dr).abs() > m * dd
            }),
        ),
        (
            Pattern::Bricks(bricks),
            Box::new(move |u, v, m| {
                // Distances (uv) to the brick's vertical and horizontal edges; the kinks are the
                // mitres ex = ey, the bevel's two ends, and the brick's mid-lines.
                let row = (br * v).floor();
                let a = fract(bc * u + 0.5 * row.rem_euclid(2.0));
                let b = fract(br * v);
                let ex = a.min(1.0 - a) / bc;
                let ey = b.min(1.0 - b) / br;
                let e = ex.min(ey);
                let (m0, m1) = (bm / (2.0 * br), bm / (2.0 * br) + bw / br);
                (ex - ey).abs() > 2.0 * m
                    && (e - m0).abs() > m
                    && (e - m1).abs() > m
                    && (a - 0.5).abs() > m * bc
                    && (b - 0.5).abs() > m * br
            }),
        ),
        (
            Pattern::Noise(noise),
            Box::new(move |u, v, m| {
                // C2 across lattice lines: keep the difference inside one cell of every octave.
                periods.iter().all(|&p| {
                    let (x, y) = (fract(p * u), fract(p * v));
                    x.min(1.0 - x) > m * p && y.min(1.0 - y) > m * p
                })
            }),
        ),
    ]
}

#[test]
fn analytic_gradient_matches_sixth_order_difference() {
    // Step 2e-6 uv: truncation (s omega)^6 / 140 is below 1e-20 relative for every feature here;
    // rounding of h ~ 1 is ~ 1.8 * 2^-53 / s ~ 1e-10. So 1e-6 relative is a wide margin.
    let step = 2e-6;
    for (pattern, smooth) in patterns() {
        let mut rng = Lcg(42);
        let (mut checked, mut sloped) = (0, 0);
        for _ in 0..400 {
            let (u, v) = (rng.next() * 3.0 - 1.0, rng.next() * 3.0 - 1.0);
            if !smooth(u, v, 5.0 * step) {
                continue;
            }
            let (gu, gv) = pattern.gradient(u, v);
            let fu = d6(|x| pattern.height(x, v), u, step);
            let fv = d6(|y| pattern.height(u, y), v, step);
            let tol = 1e-6 * (1.0 + gu.abs().max(gv.abs()));
            assert!(
                (gu - fu).abs() < tol && (gv - fv).abs() < tol,
                "{}: at ({u}, {v}) analytic ({gu}, {gv}) vs difference ({fu}, {fv})",
                pattern.name()
            );
            checked += 1;
            if gu != 0.0 || gv != 0.0 {
                sloped += 1;
            }
        }
        // The check must have looked at sloped points, not only flat ones.
        assert!(
            checked > 150 && sloped > 50,
            "{}: {checked} / {sloped}",
            pattern.name()
        );
    }
}

#[test]
fn heights_stay_in_unit_range() {
    for (pattern, _) in patterns() {
        let mut rng = Lcg(3);
        for _ in 0..2000 {
            let h = pattern.height(rng.next(), rng.next());
            assert!((0.0..=1.0).contains(&h), "{}: {h}", pattern.name());
        }
    }
}

/// The lecture's procedural bump shader, written from the slide's formula, in f64.
fn lecture_bump(u: f64, v: f64, density: f64, bump_size: f64) -> [f64; 3] {
    let (px, py) = (fract(density * u) - 0.5, fract(density * v) - 0.5);
    let d = px * px + py * py;
    if d >= bump_size {
        [0.0, 0.0, 1.0]
    } else {
        let f = 1.0 / (d + 1.0).sqrt();
        [px * f, py * f, f]
    }
}

#[test]
fn bumps_reproduce_the_lecture_texel_for_texel() {
    let dir = temp_dir();
    let (exr, png) = (dir.path().join("b.exr"), dir.path().join("b.png"));
    // All defaults: 512 x 512, density 16, bump size 0.15, default strength.
    run_ok(&["procedural", "bumps", "-o", s(&exr)]);
    run_ok(&["procedural", "bumps", "-o", s(&png)]);
    let float = read_image(&exr, &Limits::default()).unwrap();
    let eight = read_image(&png, &Limits::default()).unwrap();
    assert_eq!((float.width(), float.height()), (512, 512));
    let Samples::U8(codes) = &eight.samples() else {
        panic!("8-bit PNG expected")
    };
    let (mut inside, mut worst) = (0, 0.0f64);
    for row in 0..512 {
        for col in 0..512 {
            let (u, v) = ((col as f64 + 0.5) / 512.0, 1.0 - (row as f64 + 0.5) / 512.0);
            let n = lecture_bump(u, v, 16.0, 0.15);
            let i = row * 512 + col;
            for c in 0..3 {
                worst = worst.max((f64::from(float.unit(i, c)) - n[c]).abs());
                // conventions.md: q = round((n + 1) / 2 * 255).
                let q = ((n[c] as f32 as f64 + 1.0) / 2.0 * 255.0 + 0.5).floor() as u8;
                assert_eq!(codes[i * 3 + c], q, "texel ({col}, {row}) channel {c}");
            }
            if n[2] < 1.0 {
                inside += 1;
            }
        }
    }
    // f32 storage of a unit vector: half an ulp of 1.
    assert!(worst <= 6e-8, "float output differs by {worst}");
    // 256 bumps of area pi B cells^2 * 32^2 texels^2 each: 256 * 0.471 * 1024 = 123 550.
    assert!((inside as f64 - 123_550.0).abs() < 1500.0, "{inside}");
}

#[test]
fn directx_flips_green_only() {
    let p = Pattern::Noise(Noise::default());
    let gl = sample_normals(&p, 32, 32, &PatternOptions::default(), |n| n).unwrap();
    let dx_options = PatternOptions {
        convention: Convention::DirectX,
        ..PatternOptions::default()
    };
    let dx = sample_normals(&p, 32, 32, &dx_options, |n| n).unwrap();
    for (a, b) in gl.data().iter().zip(dx.data()) {
        assert_eq!(*b, Vec3::new(a.x, -a.y, a.z));
    }
}

/// Upper bound, in radians, of the angle the f32 central6 kernel's rounding can add at strength
/// `s`: heights rounded to f32 (|dh| <= 2^-24 for h in [0, 1]) through taps of total weight
/// 2 * (45 + 9 + 1) / 60 = 1.83, plus about four f32 operations per tap pair on differences of at
/// most 1 (<= 4 * 1.83 * 2 * 2^-24), all times S; the normalisations add a few ulps. The angle
/// between normalize(a, b, 1) and normalize(a', b', 1) is at most |(a, b) - (a', b')|.
fn rounding_bound(s: f64) -> f64 {
    let e = 2f64.powi(-24);
    s * (1.83 + 4.0 * 1.83 * 2.0) * e + 8.0 * e
}

/// Runs height2normal (central6, wrap) on the pattern's f32 height map and returns, per texel, the
/// angle (degrees) to the pattern's own normal map.
fn height2normal_disagreement(p: &Pattern, w: usize, h: usize) -> (f64, Vec<f64>) {
    let options = PatternOptions::default();
    let strength = options.strength_for(p, w, h);
    let exact = sample_normals(p, w, h, &options, |n| n).unwrap();
    let heights = sample_heights(p, w, h).unwrap();
    let kernel = NormalOptions {
        filter: Filter::Central6,
        strength: strength as f32,
        edge: EdgeMode::Wrap,
        ..NormalOptions::default()
    };
    let fd = height_to_normals(&heights, &kernel, |n| n).unwrap();
    let angles = exact
        .data()
        .iter()
        .zip(fd.data())
        .map(|(&a, &b)| angle_deg(a, b))
        .collect();
    (strength, angles)
}

#[test]
fn height2normal_on_sine_heights_is_within_the_central6_truncation_bound() {
    // f = (S / 2) sin(kx x) sin(ky y) in texels. central6 reads sin(k x)' as
    // G(k) cos(k x) with G(k) = (45 sin k - 9 sin 2k + sin 3k) / 30, and
    // 0 <= k - G(k) <= k^7 / 140 (the first term of its Taylor series, alternating and decreasing
    // for these k). So each slope is off by at most (S / 2) k^7 / 140.
    let (fx, fy, n) = (16u32, 8u32, 128usize);
    let p = Pattern::Sine(Sine { fx, fy });
    let (strength, angles) = height2normal_disagreement(&p, n, n);
    let k = |f: u32| std::f64::consts::TAU * f64::from(f) / n as f64;
    let g = |k: f64| (45.0 * k.sin() - 9.0 * (2.0 * k).sin() + (3.0 * k).sin()) / 30.0;
    let (ex, ey) = (
        strength / 2.0 * (k(fx) - g(k(fx))),
        strength / 2.0 * (k(fy) - g(k(fy))),
    );
    assert!(ex <= strength / 2.0 * k(fx).powi(7) / 140.0);
    let bound = (ex.hypot(ey) + rounding_bound(strength)).to_degrees();
    let worst = angles.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "sine {fx}x{fy} on {n} px, S = {strength:.3}: max {worst:.5} deg, bound {bound:.5} deg"
    );
    assert!(worst <= bound, "{worst} > {bound}");
    // The bound is tight, not vacuous: the stencil really loses about that much. (A slope error
    // de turns the normal by between de / (1 + s^2) and de / sqrt(1 + s^2) at slope s <= 1 here,
    // so at least half of the slope error shows as angle where the error is largest.)
    assert!(worst >= 0.4 * bound, "{worst} << {bound}");
}

/// Splits the disagreement into texels whose central6 taps (3 each way along both axes) all see
/// one polynomial piece of degree <= 6, where the stencil is exact and only rounding remains, and
/// the rest (the band around slope discontinuities), and returns (max smooth, max band, band count).
fn split_by_pieces(
    p: &Pattern,
    n: usize,
    piece: impl Fn(f64, f64) -> i64,
) -> (f64, f64, usize, f64) {
    let (strength, angles) = height2normal_disagreement(p, n, n);
    let (mut smooth, mut band, mut count) = (0.0f64, 0.0f64, 0);
    for row in 0..n {
        for col in 0..n {
            let uv = |c: f64, r: f64| {
                (
                    fract((c + 0.5) / n as f64),
                    fract(1.0 - (r + 0.5) / n as f64),
                )
            };
            let (u0, v0) = uv(col as f64, row as f64);
            let here = piece(u0, v0);
            let same = (-3..=3).all(|k: i32| {
                let (ux, vx) = uv(col as f64 + f64::from(k), row as f64);
                let (uy, vy) = uv(col as f64, row as f64 + f64::from(k));
                piece(ux, vx) == here && piece(uy, vy) == here
            });
            let a = angles[row * n + col];
            if same {
                smooth = smooth.max(a);
            } else {
                band = band.max(a);
                count += 1;
            }
        }
    }
    (smooth, band, count, strength)
}

#[test]
fn height2normal_on_bumps_is_exact_inside_and_disagrees_only_at_the_rims() {
    // Inside a bump h = (B - d) / B is quadratic along rows and columns; outside it is 0. central6
    // is exact for polynomials of degree <= 6, so only texels whose taps straddle the rim differ.
    let n = 256;
    let b = Bumps::default();
    let (d, bs) = (b.density, b.bump_size);
    let p = Pattern::Bumps(b);
    let piece = move |u: f64, v: f64| {
        let (cx, cy) = ((d * u).floor(), (d * v).floor());
        let (px, py) = (fract(d * u) - 0.5, fract(d * v) - 0.5);
        if px * px + py * py < bs {
            (cx * 1000.0 + cy) as i64
        } else {
            -1
        }
    };
    let (smooth, band, count, strength) = split_by_pieces(&p, n, piece);
    let bound = rounding_bound(strength).to_degrees();
    eprintln!(
        "bumps on {n} px: exact-region max {smooth:.2e} deg (bound {bound:.2e}); rim band ({count} texels) max {band:.2} deg"
    );
    assert!(smooth <= bound, "{smooth} > {bound}");
    // The rim is a slope jump of |p| = sqrt(0.15) (21 degrees): the stencil smears it visibly.
    assert!(
        band > 2.0,
        "rim disagreement {band} deg is reported, not hidden"
    );
    // The band: a ring of about 2 * 3 texels around each of 256 rims of radius 0.387 * 16 px.
    let ring = 256.0 * std::f64::consts::TAU * 0.387 * 16.0 * 6.0;
    assert!((count as f64) < 1.5 * ring, "{count} vs {ring}");
}

#[test]
fn height2normal_on_noise_is_exact_inside_lattice_cells() {
    // One octave: inside a lattice cell the noise is a polynomial of degree <= 6 along each axis
    // (linear corner terms times the quintic fade), so central6 is exact there; across lattice
    // lines it is C2 and the stencil's error is reported.
    let n = 256;
    let noise = Noise {
        frequency: 4,
        octaves: 1,
        seed: 11,
        ..Noise::default()
    };
    let period = f64::from(noise.frequency);
    let p = Pattern::Noise(noise);
    let piece = move |u: f64, v: f64| ((period * u).floor() * 1000.0 + (period * v).floor()) as i64;
    let (smooth, band, count, strength) = split_by_pieces(&p, n, piece);
    let bound = rounding_bound(strength).to_degrees();
    eprintln!(
        "noise on {n} px: in-cell max {smooth:.2e} deg (bound {bound:.2e}); lattice band ({count} texels) max {band:.2e} deg"
    );
    assert!(smooth <= bound, "{smooth} > {bound}");
    // 4 lattice lines per axis, each with a band 6 texels wide, over 256 texels: 2 * 4 * 6 * 256.
    assert!(count <= 2 * 4 * 6 * n, "{count}");
}

#[test]
fn height2normal_on_domes_and_bricks_reports_the_disagreement() {
    // No closed-form bound here (a sphere is not a polynomial; bricks have mitres); print the figures
    // and check the disagreement is concentrated where the slope is discontinuous.
    for (p, near) in [
        (Pattern::Domes(Domes::default()), {
            let d = Domes::default();
            Box::new(move |u: f64, v: f64, m: f64| {
                let (px, py) = (fract(d.density * u) - 0.5, fract(d.density * v) - 0.5);
                ((px * px + py * py).sqrt() - d.radius).abs() <= m * d.density
            }) as Away
        }),
        (Pattern::Bricks(Bricks::default()), {
            let b = Bricks::default();
            Box::new(move |u: f64, v: f64, m: f64| {
                let (c, r) = (f64::from(b.columns), f64::from(b.rows));
                let row = (r * v).floor();
                let a = fract(c * u + 0.5 * row.rem_euclid(2.0));
                let bb = fract(r * v);
                let (ex, ey) = (a.min(1.0 - a) / c, bb.min(1.0 - bb) / r);
                let e = ex.min(ey);
                let m0 = b.mortar / (2.0 * r);
                let m1 = m0 + b.bevel / r;
                (ex - ey).abs() <= 2.0 * m || (e - m0).abs() <= m || (e - m1).abs() <= m
            })
        }),
    ] {
        let n = 256;
        let (_, angles) = height2normal_disagreement(&p, n, n);
        let margin = 3.5 / n as f64;
        let (mut far, mut close) = (0.0f64, 0.0f64);
        for row in 0..n {
            for col in 0..n {
                let (u, v) = (
                    (col as f64 + 0.5) / n as f64,
                    1.0 - (row as f64 + 0.5) / n as f64,
                );
                let a = angles[row * n + col];
                if near(u, v, margin) {
                    close = close.max(a);
                } else {
                    far = far.max(a);
                }
            }
        }
        eprintln!(
            "{} on {n} px: max {far:.2e} deg away from slope discontinuities, {close:.2} deg within 3.5 texels",
            p.name()
        );
        assert!(far < close, "{}: {far} vs {close}", p.name());
    }
}

#[test]
fn patterns_repeat_with_period_one() {
    for (pattern, _) in patterns() {
        let mut rng = Lcg(9);
        for _ in 0..300 {
            let (u, v) = (rng.next(), rng.next());
            let a = pattern.sample(u, v);
            for (du, dv) in [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (2.0, -1.0)] {
                let b = pattern.sample(u + du, v + dv);
                let tol = 1e-9 * (1.0 + a.du.abs().max(a.dv.abs()));
                // Points within 1e-12 of a piece boundary may switch pieces; measure zero here.
                assert!(
                    (a.height - b.height).abs() < 1e-9
                        && (a.du - b.du).abs() < tol
                        && (a.dv - b.dv).abs() < tol,
                    "{} at ({u}, {v}) + ({du}, {dv}): {a:?} vs {b:?}",
                    pattern.name()
                );
            }
        }
    }
}

#[test]
fn seams_are_as_smooth_as_the_interior() {
    // With edge wrap, central6 across the seam sees the right column next to the left one; if the
    // pattern did not tile, the seam columns and rows would disagree far more than the interior.
    for p in [
        Pattern::Sine(Sine { fx: 3, fy: 2 }),
        Pattern::Noise(Noise {
            octaves: 2,
            ..Noise::default()
        }),
    ] {
        let n = 96;
        let (strength, angles) = height2normal_disagreement(&p, n, n);
        let seam = |i: usize| i < 3 || i >= n - 3;
        let (mut at_seam, mut inside) = (0.0f64, 0.0f64);
        for row in 0..n {
            for col in 0..n {
                let a = angles[row * n + col];
                if seam(row) || seam(col) {
                    at_seam = at_seam.max(a);
                } else {
                    inside = inside.max(a);
                }
            }
        }
        let slack = rounding_bound(strength).to_degrees();
        eprintln!(
            "{} seams: {at_seam:.2e} deg, interior {inside:.2e} deg",
            p.name()
        );
        assert!(at_seam <= inside * 1.5 + slack, "{}", p.name());
    }
}

#[test]
fn supersampling_sums_unit_normals_then_normalises() {
    let p = Pattern::Bumps(Bumps::default());
    let (w, h, k) = (40usize, 24usize, 3u32);
    let options = PatternOptions {
        supersample: k,
        ..PatternOptions::default()
    };
    let strength = options.strength_for(&p, w, h);
    let out = sample_normals(&p, w, h, &options, |n| n).unwrap();
    let scale = NormalScale::new(strength, w, h, Convention::OpenGl);
    let mut differs_from_mean_slope = 0;
    for row in 0..h {
        for col in 0..w {
            let (mut sum, mut slopes) = (glam::DVec3::ZERO, (0.0, 0.0));
            for j in 0..k {
                for i in 0..k {
                    let x = col as f64 + (f64::from(i) + 0.5) / f64::from(k);
                    let y = row as f64 + (f64::from(j) + 0.5) / f64::from(k);
                    let (u, v) = (x / w as f64, 1.0 - y / h as f64);
                    let n = p.normal(u, v, &scale).as_dvec3();
                    sum += n / n.length();
                    let (gu, gv) = p.gradient(u, v);
                    slopes.0 += scale.kx * gu;
                    slopes.1 += scale.ky * gv;
                }
            }
            let expected = sum.normalize();
            let got = out.get(col, row).as_dvec3();
            assert!((got.length() - 1.0).abs() < 1e-6, "not unit: {got}");
            assert!((got - expected).length() < 1e-6, "{got} vs {expected}");
            let kk = f64::from(k * k);
            let mean_slope = glam::DVec3::new(slopes.0 / kk, slopes.1 / kk, 1.0).normalize();
            if (got - mean_slope).length() > 1e-4 {
                differs_from_mean_slope += 1;
            }
        }
    }
    // Mean direction and the normal of the mean slope differ wherever the slopes vary in a texel.
    assert!(differs_from_mean_slope > 0);
}

#[test]
fn supersampling_one_is_the_texel_centre_and_flat_stays_flat() {
    let p = Pattern::Bricks(Bricks::default());
    let one = sample_normals(&p, 64, 64, &PatternOptions::default(), |n| n).unwrap();
    let scale = NormalScale::new(
        PatternOptions::default().strength_for(&p, 64, 64),
        64,
        64,
        Convention::OpenGl,
    );
    for row in 0..64 {
        for col in 0..64 {
            let (u, v) = ((col as f64 + 0.5) / 64.0, 1.0 - (row as f64 + 0.5) / 64.0);
            assert_eq!(*one.get(col, row), p.normal(u, v, &scale));
        }
    }
    // A texel entirely on a brick face (h = 1) or in the mortar (h = 0) is exactly +Z at any K.
    let four = sample_normals(
        &p,
        64,
        64,
        &PatternOptions {
            supersample: 4,
            ..PatternOptions::default()
        },
        |n| n,
    )
    .unwrap();
    let flat = four.data().iter().filter(|n| **n == Vec3::Z).count();
    assert!(flat > 64 * 64 / 4, "{flat}");
}

#[test]
fn seed_reproduces_noise_and_thread_count_does_not_matter() {
    let dir = temp_dir();
    let path = |name: &str| dir.path().join(name);
    for (name, seed, threads) in [
        ("a.png", "5", "1"),
        ("b.png", "5", "2"),
        ("c.png", "6", "2"),
    ] {
        run_ok(&[
            "procedural",
            "noise",
            "-o",
            s(&path(name)),
            "--size",
            "64x48",
            "--seed",
            seed,
            "--threads",
            threads,
        ]);
    }
    let bytes = |name: &str| std::fs::read(path(name)).unwrap();
    assert_eq!(bytes("a.png"), bytes("b.png"));
    assert_ne!(bytes("a.png"), bytes("c.png"));
}

#[test]
fn cli_writes_every_format_and_the_height_map() {
    let dir = temp_dir();
    let p = |name: &str| dir.path().join(name);
    let cases: [(&str, &[&str], usize, u32); 5] = [
        ("n8.png", &[], 3, 8),
        ("n16.png", &["--bits", "16"], 3, 16),
        ("n.tif", &[], 3, 8),
        ("n.exr", &[], 3, 32),
        ("rg.exr", &["--channels", "rg"], 2, 32),
    ];
    for (name, extra, channels, bits) in cases {
        let out = p(name);
        let mut args = vec!["procedural", "domes", "-o", s(&out), "--size", "40x30"];
        args.extend_from_slice(extra);
        run_ok(&args);
        let img = read_image(&out, &Limits::default()).unwrap();
        assert_eq!((img.width(), img.height()), (40, 30), "{name}");
        assert_eq!(img.samples().bits(), bits, "{name}");
        if name.ends_with(".exr") {
            assert_eq!(img.channels(), channels, "{name}");
        }
    }

    // Height outputs: 16-bit PNG (round(h * 65535)) and float EXR, against the pattern.
    let pattern = Pattern::Sine(Sine { fx: 2, fy: 3 });
    let json = run_ok(&[
        "procedural",
        "sine",
        "--fx",
        "2",
        "--fy",
        "3",
        "-o",
        s(&p("s.png")),
        "--height-out",
        s(&p("h.exr")),
        "--size",
        "32",
        "--json",
    ]);
    let summary: serde_json::Value = serde_json::from_str(&json).unwrap();
    // Default sine strength: min(W / fx, H / fy) / pi.
    let expected_s = (32.0f64 / 3.0) / std::f64::consts::PI;
    assert!((summary["strength"].as_f64().unwrap() - expected_s).abs() < 1e-12);
    run_ok(&[
        "procedural",
        "sine",
        "--fx",
        "2",
        "--fy",
        "3",
        "-o",
        s(&p("s2.png")),
        "--height-out",
        s(&p("h.png")),
        "--size",
        "32",
    ]);
    let exr = read_image(&p("h.exr"), &Limits::default()).unwrap();
    let png = read_image(&p("h.png"), &Limits::default()).unwrap();
    assert_eq!(
        (exr.channels(), png.channels(), png.samples().bits()),
        (1, 1, 16)
    );
    for row in 0..32 {
        for col in 0..32 {
            let h = pattern.height((col as f64 + 0.5) / 32.0, 1.0 - (row as f64 + 0.5) / 32.0);
            let i = row * 32 + col;
            assert!((f64::from(exr.unit(i, 0)) - h).abs() < 1e-7);
            assert!((f64::from(png.unit(i, 0)) - h).abs() <= 0.5 / 65535.0 + 1e-7);
        }
    }
}

#[test]
fn cli_height_out_through_height2normal_reproduces_the_normals() {
    // The round trip, through files: procedural --height-out (float), then height2normal
    // --filter central6 --strength S (S from --json) against the procedural normal map.
    let dir = temp_dir();
    let p = |name: &str| dir.path().join(name);
    let json = run_ok(&[
        "procedural",
        "sine",
        "--fx",
        "4",
        "--fy",
        "2",
        "-o",
        s(&p("n.exr")),
        "--height-out",
        s(&p("h.exr")),
        "--size",
        "128",
        "--json",
    ]);
    let summary: serde_json::Value = serde_json::from_str(&json).unwrap();
    let strength = summary["strength"].as_f64().unwrap();
    run_ok(&[
        "height2normal",
        s(&p("h.exr")),
        "-o",
        s(&p("fd.exr")),
        "--filter",
        "central6",
        "--strength",
        &strength.to_string(),
    ]);
    let a = read_image(&p("n.exr"), &Limits::default()).unwrap();
    let b = read_image(&p("fd.exr"), &Limits::default()).unwrap();
    let k = std::f64::consts::TAU * 4.0 / 128.0;
    let bound =
        (strength / 2.0 * k.powi(7) / 140.0 * 2f64.sqrt() + rounding_bound(strength)).to_degrees();
    let mut worst = 0.0f64;
    for i in 0..128 * 128 {
        let v = |img: &bumpbake::image::RawImage| {
            Vec3::new(img.unit(i, 0), img.unit(i, 1), img.unit(i, 2))
        };
        worst = worst.max(angle_deg(v(&a), v(&b)));
    }
    eprintln!("CLI round trip sine 4x2 on 128 px: max {worst:.2e} deg, bound {bound:.2e}");
    assert!(worst <= bound, "{worst} > {bound}");
}

#[test]
fn cli_refuses_bad_arguments() {
    let dir = temp_dir();
    let out = dir.path().join("o.png");
    let o = s(&out);
    // Usage errors: exit 2 (clap).
    for args in [
        vec!["procedural", "spirals", "-o", o],
        vec!["procedural", "bumps"],
        vec!["procedural", "bumps", "-o", o, "--size", "0"],
        vec!["procedural", "bumps", "-o", o, "--size", "12x"],
        vec!["procedural", "bumps", "-o", o, "--supersample", "0"],
        vec!["procedural", "bumps", "-o", o, "--fx", "3"],
        vec!["procedural", "noise", "-o", o, "--seed", "-1"],
    ] {
        let r = run(&args);
        assert_eq!(r.status.code(), Some(2), "{args:?}");
    }
    // Refused values (exit 2, usage) and failed runs (exit 1): a message, nothing written.
    for (args, needle, code) in [
        (
            vec!["procedural", "bricks", "-o", o, "--rows", "3"],
            "--rows",
            2,
        ),
        (
            vec!["procedural", "bumps", "-o", o, "--bump-size", "0.7"],
            "--bump-size",
            2,
        ),
        (
            vec!["procedural", "bumps", "-o", o, "--strength=-1"],
            "strength",
            2,
        ),
        (
            vec![
                "procedural",
                "domes",
                "-o",
                o,
                "--radius",
                "0.45",
                "--sphere-radius",
                "0.4",
            ],
            "--sphere-radius",
            2,
        ),
        (
            vec!["procedural", "bumps", "-o", o, "--height-out", o],
            "same file",
            1,
        ),
        (
            vec!["procedural", "bumps", "-o", s(&dir.path().join("x.bmp"))],
            "unsupported",
            1,
        ),
        (
            vec![
                "procedural",
                "bumps",
                "-o",
                o,
                "--size",
                "100000",
                "--max-pixels",
                "1000000",
            ],
            "limit",
            1,
        ),
    ] {
        let r = run(&args);
        assert_eq!(r.status.code(), Some(code), "{args:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    assert!(crate::util::files_in(dir.path()).is_empty());
}

#[test]
fn texel_coordinates_and_axes_follow_the_conventions_on_non_square_maps() {
    // conventions.md: u = (col + 0.5) / W, v = 1 - (row + 0.5) / H, f = S h in texels with
    // x = u W and y_up = v H, n = normalize(-df/dx, -df/dy_up, 1). The sine's derivative is written
    // here from its formula h = (1 + sin(2 pi fx u) sin(2 pi fy v)) / 2.
    let (w, h, fx, fy) = (48usize, 20usize, 3u32, 1u32);
    let p = Pattern::Sine(Sine { fx, fy });
    let strength = 5.0;
    let options = PatternOptions {
        strength: Some(strength),
        ..PatternOptions::default()
    };
    let out = sample_normals(&p, w, h, &options, |n| n).unwrap();
    let tau = std::f64::consts::TAU;
    let (ax, ay) = (tau * f64::from(fx), tau * f64::from(fy));
    for row in 0..h {
        for col in 0..w {
            let (u, v) = (
                (col as f64 + 0.5) / w as f64,
                1.0 - (row as f64 + 0.5) / h as f64,
            );
            let dfdx = strength * 0.5 * ax * (ax * u).cos() * (ay * v).sin() / w as f64;
            let dfdy = strength * 0.5 * ay * (ax * u).sin() * (ay * v).cos() / h as f64;
            let n = glam::DVec3::new(-dfdx, -dfdy, 1.0).normalize();
            let got = out.get(col, row).as_dvec3();
            assert!((got - n).length() < 1e-6, "({col}, {row}): {got} vs {n}");
        }
    }
    // A surface rising toward the top of the picture has green below 128 in opengl: at column 1
    // (u = 0.031, sin(2 pi 3 u) > 0) and row H - 2 (v = 0.075, in (0, 1/4)) the sine rises with v.
    let (col, row) = (1, h - 2);
    assert!(out.get(col, row).y < 0.0);
}
