//! Dequantisation of 8-bit heights (`height2normal --dequantize`): normal error against the exact
//! normals of procedural fields quantised to 8 bits, with and without it, and its cost.
//!
//! Fields at `BUMPBAKE_DEQ_SIZE` (default 1024) squared, strength 30 texels for every field,
//! heights rounded to 8 bits, normals stored as 8-bit RGB and decoded (so the 0.17 degree floor of
//! the 8-bit output is in every figure), `wrap`. Detail fields are also measured near (within 2
//! texels, Chebyshev) and away from their discontinuities: texels where the exact normal's slopes
//! have a second difference above 0.2 along either axis (slope kinks, and the curvature jumps at
//! the ends of the bricks' bevels).
//!
//! The rows: sobel and central4 on the codes, method 1 (`Tuning::pyramid`) and the default, or
//! `BUMPBAKE_DEQ_METHODS` (see `methods`; `BUMPBAKE_DEQ_REACH="128,512,max"` repeats each
//! contour-start method at those reaches, `Tuning::reach`, in texels, `max` for none); with
//! `BUMPBAKE_DEQ_GENTLE=4096` a table of gentle fields of that size whose terraces are wider than
//! the reach (`gentle`, at `BUMPBAKE_DEQ_GENTLE_S`, default `30,100`); then the time of the kernel and of both methods at
//! 4096 x 4096 in interleaved rounds (`BUMPBAKE_DEQ_ROUNDS`, default 7; `BUMPBAKE_DEQ_SPEED=0`
//! skips it, `BUMPBAKE_DEQ_FIRST=0` skips its bit check against the first solver).

use std::time::{Duration, Instant};

use bumpbake::codec::encode_rgb8;
use bumpbake::heights::dequantize::{
    dequantize, dequantize_reference, dequantize_tuned, Prior, Prolong, Start, Tuning, REACH,
};
use bumpbake::procedural::{texel_uv, Bricks, Bumps, Noise, NormalScale, Sample, Sine};
use bumpbake::{
    height_to_normals, Convention, EdgeMode, Filter, Grid, HeightMap, NormalOptions, Pattern, Vec3,
};

use crate::harness::{ms, Table};

const STRENGTH: f64 = 30.0;

/// A field with an exact gradient: a procedural pattern, or a Gaussian bump.
enum Field {
    Pattern(Pattern),
    /// exp(-r^2 / (2 s^2)) about the centre, s in uv units.
    Gauss(f64),
    /// `a exp(-r^2 / (2 s^2))` about the centre: `(a, s)`, `a` in heights.
    LowGauss(f64, f64),
    /// `1/2 + a sin(2 pi u)`, or `1/2 + a sin(2 pi u) sin(2 pi v)` when `.1`: one cycle a map.
    LowSine(f64, bool),
}

impl Field {
    fn sample(&self, u: f64, v: f64) -> Sample {
        use std::f64::consts::TAU;
        match self {
            Field::Pattern(p) => p.sample(u, v),
            Field::LowGauss(a, s) => {
                let g = Field::Gauss(*s).sample(u, v);
                Sample {
                    height: a * g.height,
                    du: a * g.du,
                    dv: a * g.dv,
                }
            }
            Field::LowSine(a, false) => Sample {
                height: 0.5 + a * (TAU * u).sin(),
                du: a * TAU * (TAU * u).cos(),
                dv: 0.0,
            },
            Field::LowSine(a, true) => Sample {
                height: 0.5 + a * (TAU * u).sin() * (TAU * v).sin(),
                du: a * TAU * (TAU * u).cos() * (TAU * v).sin(),
                dv: a * TAU * (TAU * u).sin() * (TAU * v).cos(),
            },
            Field::Gauss(s) => {
                let (du, dv) = (u - 0.5, v - 0.5);
                let h = (-(du * du + dv * dv) / (2.0 * s * s)).exp();
                Sample {
                    height: h,
                    du: -h * du / (s * s),
                    dv: -h * dv / (s * s),
                }
            }
        }
    }
}

struct Case {
    name: &'static str,
    field: Field,
    detail: bool,
}

fn cases() -> Vec<Case> {
    let pattern = |p| Field::Pattern(p);
    vec![
        Case {
            name: "sine 4",
            field: pattern(Pattern::Sine(Sine { fx: 4, fy: 4 })),
            detail: false,
        },
        Case {
            name: "sine 16",
            field: pattern(Pattern::Sine(Sine { fx: 16, fy: 16 })),
            detail: false,
        },
        Case {
            name: "gaussian",
            field: Field::Gauss(1.0 / 16.0),
            detail: false,
        },
        Case {
            name: "smooth noise",
            field: pattern(Pattern::Noise(Noise {
                frequency: 4,
                octaves: 2,
                ..Noise::default()
            })),
            detail: false,
        },
        Case {
            name: "bricks",
            field: pattern(Pattern::Bricks(Bricks::default())),
            detail: true,
        },
        Case {
            name: "bumps",
            field: pattern(Pattern::Bumps(Bumps::default())),
            detail: true,
        },
        Case {
            name: "rough noise",
            field: pattern(Pattern::Noise(Noise {
                frequency: 32,
                octaves: 3,
                ..Noise::default()
            })),
            detail: true,
        },
    ]
}

/// The exact field on an n x n grid: 8-bit heights, exact normals, and the near-discontinuity mask.
struct Reference {
    heights: HeightMap,
    normals: Vec<Vec3>,
    near: Vec<bool>,
}

fn reference(field: &Field, n: usize) -> Reference {
    reference_at(field, n, STRENGTH, true)
}

/// [`reference`] at strength `strength`, the near-discontinuity mask only if `near` (else none).
fn reference_at(field: &Field, n: usize, strength: f64, near: bool) -> Reference {
    let scale = NormalScale::new(strength, n, n, Convention::OpenGl);
    let mut heights = Vec::with_capacity(n * n);
    let mut slopes = Vec::with_capacity(n * n);
    let mut normals = Vec::with_capacity(n * n);
    for y in 0..n {
        for x in 0..n {
            let (u, v) = texel_uv(x as f64 + 0.5, y as f64 + 0.5, n, n);
            let s = field.sample(u, v);
            heights.push(((s.height * 255.0).round() / 255.0) as f32);
            slopes.push((scale.kx * s.du, scale.ky * s.dv));
            normals.push(scale.normal(s));
        }
    }
    if !near {
        return Reference {
            heights: Grid::from_vec(n, n, heights).unwrap(),
            normals,
            near: vec![false; n * n],
        };
    }
    let at = |x: isize, y: isize| {
        let (x, y) = (x.rem_euclid(n as isize), y.rem_euclid(n as isize));
        slopes[y as usize * n + x as usize]
    };
    let mut kink = vec![false; n * n];
    for y in 0..n as isize {
        for x in 0..n as isize {
            let c = at(x, y);
            let second = |a: (f64, f64), b: (f64, f64)| {
                (a.0 - 2.0 * c.0 + b.0)
                    .abs()
                    .max((a.1 - 2.0 * c.1 + b.1).abs())
            };
            let d = second(at(x - 1, y), at(x + 1, y)).max(second(at(x, y - 1), at(x, y + 1)));
            kink[y as usize * n + x as usize] = d > 0.2;
        }
    }
    let mut near = vec![false; n * n];
    for y in 0..n as isize {
        for x in 0..n as isize {
            let hit = (-2..=2).any(|j| {
                (-2..=2).any(|i| {
                    let (xi, yj) = (
                        (x + i).rem_euclid(n as isize),
                        (y + j).rem_euclid(n as isize),
                    );
                    kink[yj as usize * n + xi as usize]
                })
            });
            near[y as usize * n + x as usize] = hit;
        }
    }
    Reference {
        heights: Grid::from_vec(n, n, heights).unwrap(),
        normals,
        near,
    }
}

/// Mean and max error in degrees over all texels, and the mean near and away from discontinuities.
struct Errors {
    mean: f64,
    max: f64,
    near: f64,
    away: f64,
}

fn errors(heights: &HeightMap, filter: Filter, r: &Reference) -> Errors {
    let map = error_map(heights, filter, r, STRENGTH);
    let (mut sum, mut max) = (0.0f64, 0.0f64);
    let (mut near, mut near_n, mut away, mut away_n) = (0.0, 0usize, 0.0, 0usize);
    for (i, &e) in map.iter().enumerate() {
        sum += e;
        max = max.max(e);
        if r.near[i] {
            near += e;
            near_n += 1;
        } else {
            away += e;
            away_n += 1;
        }
    }
    Errors {
        mean: sum / map.len() as f64,
        max,
        near: near / near_n.max(1) as f64,
        away: away / away_n.max(1) as f64,
    }
}

/// Every texel's normal error in degrees: `heights` through `filter` at `strength`, `wrap`,
/// stored as 8-bit RGB and decoded, against `r`'s exact normals.
fn error_map(heights: &HeightMap, filter: Filter, r: &Reference, strength: f64) -> Vec<f64> {
    let options = NormalOptions {
        filter,
        strength: strength as f32,
        edge: EdgeMode::Wrap,
        ..NormalOptions::default()
    };
    let codes = height_to_normals(heights, &options, encode_rgb8).unwrap();
    codes
        .data()
        .iter()
        .zip(&r.normals)
        .map(|(c, exact)| {
            let decoded = glam::DVec3::new(
                f64::from(c[0]) / 255.0 * 2.0 - 1.0,
                f64::from(c[1]) / 255.0 * 2.0 - 1.0,
                f64::from(c[2]) / 255.0 * 2.0 - 1.0,
            )
            .normalize();
            decoded
                .dot(exact.as_dvec3().normalize())
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        })
        .collect()
}

/// The reaches of `BUMPBAKE_DEQ_REACH` (texels, `max`: unbounded), or none.
fn reaches() -> Vec<usize> {
    std::env::var("BUMPBAKE_DEQ_REACH")
        .unwrap_or_default()
        .split(',')
        .filter(|r| !r.is_empty())
        .map(|r| match r {
            "max" => usize::MAX,
            _ => r.parse().expect("BUMPBAKE_DEQ_REACH: texels or max"),
        })
        .collect()
}

fn reach_name(reach: usize) -> String {
    match reach {
        usize::MAX => "unbounded".into(),
        r => r.to_string(),
    }
}

/// `methods` with every contour-start method repeated at each reach of `BUMPBAKE_DEQ_REACH`.
fn methods_at_reaches() -> Vec<Method> {
    let reaches = reaches();
    let mut out = Vec::new();
    for m in methods() {
        match m.tuning {
            Some(t) if t.start == Start::Contours && !reaches.is_empty() => {
                for &reach in &reaches {
                    out.push(Method {
                        name: format!("{}, reach {}", m.name, reach_name(reach)),
                        tuning: Some(Tuning { reach, ..t }),
                        filter: m.filter,
                    });
                }
            }
            _ => out.push(m),
        }
    }
    out
}

/// Gentle fields at `BUMPBAKE_DEQ_GENTLE` squared (one cycle a map, a few codes high, so the
/// terraces run hundreds of texels and a reach cuts some of them): mean / max error of sobel on
/// the codes and of the default at each reach (`BUMPBAKE_DEQ_REACH`, else the default and
/// unbounded), the texels whose heights the reach changes against the unbounded start and their
/// errors there, and where the largest error sits (its texel and the runs of its code along its
/// row and column: the terrace it is on).
fn gentle(n: usize) {
    let fields = [
        (
            "sine 1, along x, +-4 codes",
            Field::LowSine(4.0 / 255.0, false),
        ),
        (
            "sine 1, along x, +-1.5 codes",
            Field::LowSine(1.5 / 255.0, false),
        ),
        ("sine 1 x 1, +-8 codes", Field::LowSine(8.0 / 255.0, true)),
        (
            "Gaussian, sigma n / 8, 32 codes",
            Field::LowGauss(32.0 / 255.0, 1.0 / 8.0),
        ),
    ];
    let strengths: Vec<f64> = std::env::var("BUMPBAKE_DEQ_GENTLE_S")
        .unwrap_or_else(|_| "30,100".into())
        .split(',')
        .map(|s| s.parse().expect("BUMPBAKE_DEQ_GENTLE_S: strengths"))
        .collect();
    let mut reaches = reaches();
    if reaches.is_empty() {
        reaches = vec![REACH, usize::MAX];
    }
    let mut table = Table::new(
        &format!(
            "dequantize: gentle fields, {n} x {n}, 8-bit heights, normal error in degrees, 8-bit output, wrap"
        ),
        &[
            "field, S",
            "method",
            "mean / max",
            "texels changed by the reach",
            "there: mean / max (unbounded: mean / max)",
            "max at (x, y): runs of its code along row / column",
        ],
    );
    for (name, field) in &fields {
        for &strength in &strengths {
            let r = reference_at(field, n, strength, false);
            let codes: Vec<u8> = r
                .heights
                .data()
                .iter()
                .map(|&h| (h * 255.0).round() as u8)
                .collect();
            // The run of equal codes through texel i along its row and its column.
            let runs = |i: usize| {
                let (x, y) = (i % n, i / n);
                let c = codes[i];
                let run = |at: &dyn Fn(usize) -> u8, k: usize| {
                    let a = (0..k).rev().take_while(|&j| at(j) == c).count();
                    let b = (k + 1..n).take_while(|&j| at(j) == c).count();
                    a + 1 + b
                };
                (run(&|j| codes[y * n + j], x), run(&|j| codes[j * n + x], y))
            };
            let sobel = error_map(&r.heights, Filter::Sobel, &r, strength);
            let stats = |e: &[f64]| {
                let (mut sum, mut max, mut at) = (0.0, 0.0f64, 0);
                for (i, &v) in e.iter().enumerate() {
                    sum += v;
                    if v > max {
                        (max, at) = (v, i);
                    }
                }
                (sum / e.len().max(1) as f64, max, at)
            };
            let row_of = |method: String, e: &[f64], changed: Option<(&[bool], &[f64])>| {
                let (mean, max, at) = stats(e);
                let (rx, ry) = runs(at);
                let (count, there) = match changed {
                    Some((mask, unbounded)) => {
                        let pick = |v: &[f64]| -> Vec<f64> {
                            v.iter()
                                .zip(mask)
                                .filter(|(_, &m)| m)
                                .map(|(&e, _)| e)
                                .collect()
                        };
                        let (a, b) = (pick(e), pick(unbounded));
                        let k = a.len();
                        let (am, ax, _) = stats(&a);
                        let (bm, bx, _) = stats(&b);
                        (
                            format!("{:.2} %", 100.0 * k as f64 / e.len() as f64),
                            if k == 0 {
                                "-".into()
                            } else {
                                format!("{am:.3} / {ax:.2} ({bm:.3} / {bx:.2})")
                            },
                        )
                    }
                    None => ("-".into(), "-".into()),
                };
                vec![
                    format!("{name}, S = {strength}"),
                    method,
                    format!("{mean:.3} / {max:.2}"),
                    count,
                    there,
                    format!("({}, {}): {rx} / {ry}", at % n, at / n),
                ]
            };
            table.row(row_of("sobel on the codes".into(), &sobel, None));
            let unbounded_tuning = Tuning {
                reach: usize::MAX,
                ..Tuning::default()
            };
            let unbounded_h = dequantize_tuned(&r.heights, EdgeMode::Wrap, &unbounded_tuning);
            let unbounded = error_map(&unbounded_h, Filter::Central4, &r, strength);
            for &reach in &reaches {
                let (h, e) = if reach == usize::MAX {
                    (unbounded_h.clone(), unbounded.clone())
                } else {
                    let t = Tuning {
                        reach,
                        ..Tuning::default()
                    };
                    let h = dequantize_tuned(&r.heights, EdgeMode::Wrap, &t);
                    let e = error_map(&h, Filter::Central4, &r, strength);
                    (h, e)
                };
                let mask: Vec<bool> = h
                    .data()
                    .iter()
                    .zip(unbounded_h.data())
                    .map(|(a, b)| a.to_bits() != b.to_bits())
                    .collect();
                table.row(row_of(
                    format!("dequantize + central4, reach {}", reach_name(reach)),
                    &e,
                    Some((&mask, &unbounded)),
                ));
            }
        }
    }
    table.print();
}

/// A reconstruction and the stencil after it.
struct Method {
    name: String,
    tuning: Option<Tuning>,
    filter: Filter,
}

fn methods() -> Vec<Method> {
    let mut out = vec![
        Method {
            name: "sobel on the codes (today's default)".into(),
            tuning: None,
            filter: Filter::Sobel,
        },
        Method {
            name: "central4 on the codes".into(),
            tuning: None,
            filter: Filter::Central4,
        },
    ];
    let spec = std::env::var("BUMPBAKE_DEQ_METHODS").unwrap_or_default();
    if spec.is_empty() {
        out.push(Method {
            name: "dequantize v1 (pyramid 40:40) + central4".into(),
            tuning: Some(Tuning::pyramid()),
            filter: Filter::Central4,
        });
        out.push(Method {
            name: "dequantize (default) + central4".into(),
            tuning: Some(Tuning::default()),
            filter: Filter::Central4,
        });
        return out;
    }
    // prior:iterations:levels:step:filter[:cubic],... with iterations fine/level 1/level 2/the
    // rest (a shorter list repeats its last count), or the old prior:fine:coarse:levels:...
    for item in spec.split(',') {
        let mut f: Vec<&str> = item.split(':').collect();
        let momentum = f[0].ends_with('f');
        let prior = if f[0].starts_with('m') {
            Prior::Membrane
        } else {
            Prior::ThinPlate
        };
        let mut counts: Vec<usize> = f[1].split('/').map(|c| c.parse().unwrap()).collect();
        if !f[1].contains('/') && f.len() >= 6 && f[5].parse::<Filter>().is_ok() {
            counts.push(f[2].parse().unwrap());
            f.remove(2);
        }
        let iterations = std::array::from_fn(|k| counts[k.min(counts.len() - 1)]);
        // contoursM: the contour start smoothed over 2 M + 1 texels (BUMPBAKE_DEQ_REJECT: how far
        // outside its interval a smoothed texel may land); without it, the pyramid.
        let extra = f.get(5).copied().unwrap_or("");
        // contoursM+T: the smoothing of half-width M + 1 taken where within T codes of M's.
        let (start, smooth, wide) = match extra.strip_prefix("contours") {
            Some(m) => {
                let (m, t) = m.split_once('+').unwrap_or((m, "0"));
                (
                    Start::Contours,
                    m.parse().unwrap_or(0),
                    t.parse().unwrap_or(0.0),
                )
            }
            None => (Start::Pyramid, 0, 0.0),
        };
        let prolong = if f.get(5) == Some(&"cubic") {
            Prolong::Cubic
        } else {
            Prolong::Linear
        };
        let tuning = Tuning {
            prior,
            iterations,
            max_levels: f[2].parse().unwrap(),
            step: f[3].parse().unwrap(),
            momentum,
            prolong,
            start,
            smooth,
            reject: std::env::var("BUMPBAKE_DEQ_REJECT")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(Tuning::default().reject),
            wide,
            reach: Tuning::default().reach,
        };
        out.push(Method {
            name: item.to_string(),
            tuning: Some(tuning),
            filter: f[4].parse().unwrap(),
        });
    }
    out
}

fn size() -> usize {
    std::env::var("BUMPBAKE_DEQ_SIZE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1024)
}

pub fn run() {
    let n = size();
    let cases = cases();
    let refs: Vec<Reference> = cases.iter().map(|c| reference(&c.field, n)).collect();
    let mut header = vec!["method".to_string()];
    for c in &cases {
        if c.detail {
            header.push(format!("{} mean (near / away)", c.name));
        } else {
            header.push(format!("{} mean / max", c.name));
        }
    }
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    let mut table = Table::new(
        &format!(
            "dequantize: normal error in degrees, 8-bit heights of exact fields, {n} x {n}, S = 30, 8-bit output"
        ),
        &header,
    );
    for m in methods_at_reaches() {
        let mut row = vec![m.name.clone()];
        for (c, r) in cases.iter().zip(&refs) {
            let h = match &m.tuning {
                Some(t) => dequantize_tuned(&r.heights, EdgeMode::Wrap, t),
                None => r.heights.clone(),
            };
            let e = errors(&h, m.filter, r);
            row.push(if c.detail {
                format!("{:.3} ({:.3} / {:.3})", e.mean, e.near, e.away)
            } else {
                format!("{:.3} / {:.2}", e.mean, e.max)
            });
        }
        table.row(row);
    }
    table.print();
    let reaches = reaches();
    if !reaches.is_empty() {
        // How many texels each reach changes, against the unbounded start, per field.
        let mut header = vec!["default, reach".to_string()];
        header.extend(cases.iter().map(|c| c.name.to_string()));
        let header: Vec<&str> = header.iter().map(String::as_str).collect();
        let mut changed = Table::new(
            &format!(
                "dequantize: texels whose heights differ from the unbounded reach's, {n} x {n}"
            ),
            &header,
        );
        let with = |reach| Tuning {
            reach,
            ..Tuning::default()
        };
        let unbounded: Vec<HeightMap> = refs
            .iter()
            .map(|r| dequantize_tuned(&r.heights, EdgeMode::Wrap, &with(usize::MAX)))
            .collect();
        for &reach in &reaches {
            let mut row = vec![reach_name(reach)];
            for (r, u) in refs.iter().zip(&unbounded) {
                let h = dequantize_tuned(&r.heights, EdgeMode::Wrap, &with(reach));
                let k = h
                    .data()
                    .iter()
                    .zip(u.data())
                    .filter(|(a, b)| a.to_bits() != b.to_bits())
                    .count();
                row.push(k.to_string());
            }
            changed.row(row);
        }
        changed.print();
    }
    if let Some(g) = std::env::var("BUMPBAKE_DEQ_GENTLE")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        gentle(g);
    }
    if std::env::var("BUMPBAKE_DEQ_SPEED").as_deref() != Ok("0") {
        speed();
    }
}

/// `f` timed once per round, after one warm-up call.
fn time_once(f: &mut dyn FnMut()) -> Duration {
    let start = Instant::now();
    f();
    start.elapsed()
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn speed() {
    let n = 4096;
    let r = reference(
        &Field::Pattern(Pattern::Noise(Noise {
            frequency: 8,
            octaves: 4,
            ..Noise::default()
        })),
        n,
    );
    let options = NormalOptions {
        filter: Filter::Sobel,
        strength: STRENGTH as f32,
        ..NormalOptions::default()
    };
    let mut kernel = || {
        std::hint::black_box(height_to_normals(&r.heights, &options, encode_rgb8).unwrap());
    };
    let mut v1 = || {
        std::hint::black_box(dequantize_tuned(
            &r.heights,
            EdgeMode::Wrap,
            &Tuning::pyramid(),
        ));
    };
    let mut v2 = || {
        std::hint::black_box(dequantize(&r.heights, EdgeMode::Wrap));
    };
    // Interleaved rounds (kernel, method 1, method 2), so a change of load hits all three.
    let rounds: usize = std::env::var("BUMPBAKE_DEQ_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(7);
    let mut fs: [&mut dyn FnMut(); 3] = [&mut kernel, &mut v1, &mut v2];
    let mut times: [Vec<Duration>; 3] = Default::default();
    for f in fs.iter_mut() {
        f();
    }
    for _ in 0..rounds {
        for (f, t) in fs.iter_mut().zip(times.iter_mut()) {
            t.push(time_once(*f));
        }
    }
    let [kernel, v1, v2] = times.map(median);
    // The first solver, one full pass over the map per iteration, with the new method: the same
    // bits as the banded one (checked here at full size); BUMPBAKE_DEQ_FIRST=0 skips it.
    if std::env::var("BUMPBAKE_DEQ_FIRST").as_deref() != Ok("0") {
        let same = dequantize(&r.heights, EdgeMode::Wrap)
            .data()
            .iter()
            .zip(dequantize_reference(&r.heights, EdgeMode::Wrap, &Tuning::default()).data())
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "the banded solver must give the first solver's bits");
    }
    let ratio = |t: Duration| format!("{:.2}", t.as_secs_f64() / kernel.as_secs_f64());
    let mut table = Table::new(
        &format!(
            "dequantize: time at {n} x {n} (8-bit noise), in memory, medians of {rounds} interleaved rounds"
        ),
        &["step", "ms", "ratio to the kernel"],
    );
    table.row(vec![
        "kernel (sobel, 8-bit RGB)".into(),
        ms(kernel),
        ratio(kernel),
    ]);
    table.row(vec![
        "dequantize v1 (pyramid, 40 iterations a level)".into(),
        ms(v1),
        ratio(v1),
    ]);
    table.row(vec![
        "dequantize (contour start, 6 iterations)".into(),
        ms(v2),
        ratio(v2),
    ]);
    table.row(vec![
        "dequantize + kernel".into(),
        ms(v2 + kernel),
        ratio(v2 + kernel),
    ]);
    table.print();
}
