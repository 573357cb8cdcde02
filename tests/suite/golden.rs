//! Rendered pictures: the contact sheet and the heat map against golden PNGs in tests/golden/,
//! plus the independent facts a picture must show (layout, labels where they belong, the legend
//! on the map's scale, the background where rays miss the surface), and the label font.
//!
//! Goldens are compared with a tolerance (every channel within [`MAX_CHANNEL_DIFF`], at most
//! [`MAX_DIFFERING_FRACTION`] of the pixels different at all) so that float differences between
//! CPUs do not fail them. On a mismatch the expected, actual and amplified difference images are
//! written to a fresh directory under the system temporary directory, kept, and named in the
//! panic message. `BUMPBAKE_BLESS=1 cargo test --test suite golden` rewrites the goldens; look at
//! them before committing.

use std::path::{Path, PathBuf};

use bumpbake::image::Samples;
use bumpbake::io::{read_image, write_image, Limits};
use bumpbake::parallax::{HeightField, Method, ParallaxOptions};
use bumpbake::preview::{
    checker_texture, contact_sheet, draw_text, heat_map, normals_from_height, render, rgb8_image,
    text_width, to_srgb8, Scene, Textures, HEAT_FLOOR,
};
use bumpbake::{Grid, HeightMap, NormalOptions, Vec3};

/// Largest accepted difference of one channel from the golden.
const MAX_CHANNEL_DIFF: u8 = 2;
/// Largest accepted fraction of pixels that differ from the golden at all.
const MAX_DIFFERING_FRACTION: f64 = 0.01;

type Picture = Grid<[u8; 3]>;

fn golden_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("golden")
        .join(format!("{name}.png"))
}

fn write_png(picture: &Picture, path: &Path) {
    write_image(&rgb8_image(picture.clone()), path)
        .unwrap_or_else(|e| panic!("write {}: {e}", path.display()));
}

/// The golden as a picture, or why it cannot be one.
fn read_golden(path: &Path) -> Result<Picture, String> {
    let image = read_image(path, &Limits::default()).map_err(|e| e.to_string())?;
    let (w, h, c) = (image.width(), image.height(), image.channels());
    match image.into_samples() {
        Samples::U8(v) if c == 3 => {
            let pixels = v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
            Grid::from_vec(w, h, pixels).map_err(|e| e.to_string())
        }
        _ => Err(format!("{}: not an 8-bit RGB PNG", path.display())),
    }
}

/// How far `actual` is from `expected`: the largest channel difference and how many pixels
/// differ at all; `None` when the sizes differ.
fn compare(expected: &Picture, actual: &Picture) -> Option<(u8, usize)> {
    if (expected.width(), expected.height()) != (actual.width(), actual.height()) {
        return None;
    }
    let mut max = 0u8;
    let mut differing = 0;
    for (e, a) in expected.data().iter().zip(actual.data()) {
        let d = (0..3).map(|k| e[k].abs_diff(a[k])).max().unwrap_or(0);
        max = max.max(d);
        differing += usize::from(d > 0);
    }
    Some((max, differing))
}

/// Whether a comparison is within the tolerance for a picture of `pixels` pixels.
fn within_tolerance(max: u8, differing: usize, pixels: usize) -> bool {
    max <= MAX_CHANNEL_DIFF && differing as f64 <= MAX_DIFFERING_FRACTION * pixels as f64
}

/// |expected - actual| per channel, times 64 (so a difference of 1 shows as 64, 4 or more as
/// white); where the sizes differ, the overlap, with pixels outside either picture in magenta.
fn difference_image(expected: &Picture, actual: &Picture) -> Picture {
    let (w, h) = (
        expected.width().max(actual.width()),
        expected.height().max(actual.height()),
    );
    let inside = |p: &Picture, x: usize, y: usize| x < p.width() && y < p.height();
    Grid::from_fn(w, h, |x, y| {
        if inside(expected, x, y) && inside(actual, x, y) {
            let (e, a) = (expected.get(x, y), actual.get(x, y));
            [0, 1, 2].map(|k| e[k].abs_diff(a[k]).saturating_mul(64))
        } else {
            [255, 0, 255]
        }
    })
    .expect("non-empty")
}

/// Compares `actual` with the golden `name`, or rewrites the golden when `BUMPBAKE_BLESS=1`.
fn check_golden(name: &str, actual: &Picture) {
    let golden = golden_path(name);
    if std::env::var("BUMPBAKE_BLESS").as_deref() == Ok("1") {
        std::fs::create_dir_all(golden.parent().expect("has a parent")).unwrap();
        write_png(actual, &golden);
        eprintln!("blessed {}", golden.display());
        return;
    }
    let expected = read_golden(&golden);
    let verdict = match &expected {
        Err(e) => Err(format!(
            "cannot read the golden {} ({e}); create it with BUMPBAKE_BLESS=1",
            golden.display()
        )),
        Ok(expected) => match compare(expected, actual) {
            None => Err(format!(
                "size {} x {} differs from the golden's {} x {}",
                actual.width(),
                actual.height(),
                expected.width(),
                expected.height()
            )),
            Some((max, differing)) if !within_tolerance(max, differing, actual.data().len()) => {
                Err(format!(
                    "{differing} of {} pixels differ, by up to {max} per channel (tolerance: \
                     {MAX_CHANNEL_DIFF} per channel, {}% of the pixels)",
                    actual.data().len(),
                    MAX_DIFFERING_FRACTION * 100.0
                ))
            }
            Some(_) => Ok(()),
        },
    };
    let Err(why) = verdict else { return };
    // Kept on purpose: the evidence outlives the test.
    let dir = tempfile::Builder::new()
        .prefix(&format!("bumpbake-golden-{name}-"))
        .tempdir_in(std::env::temp_dir())
        .expect("create a directory for the mismatch")
        .keep();
    let actual_path = dir.join("actual.png");
    write_png(actual, &actual_path);
    let mut paths = format!("actual: {}", actual_path.display());
    if let Ok(expected) = &expected {
        let expected_path = dir.join("expected.png");
        let difference_path = dir.join("difference.png");
        write_png(expected, &expected_path);
        write_png(&difference_image(expected, actual), &difference_path);
        paths = format!(
            "expected: {}\ndifference (x64): {}\n{paths}",
            expected_path.display(),
            difference_path.display()
        );
    }
    panic!(
        "{name}: {why}\n{paths}\nIf the change is intended, look at actual.png and rerun with \
         BUMPBAKE_BLESS=1."
    );
}

// ---------------------------------------------------------------------------------------------
// The comparison itself

fn solid(w: usize, h: usize, c: [u8; 3]) -> Picture {
    Grid::from_fn(w, h, |_, _| c).unwrap()
}

#[test]
fn golden_comparison_tolerates_small_differences_and_catches_real_ones() {
    let base = Grid::from_fn(100, 10, |x, y| [x as u8, y as u8, 7]).unwrap();
    let (max, differing) = compare(&base, &base).unwrap();
    assert_eq!((max, differing), (0, 0));
    // Ten pixels (1 %) off by 2: accepted.
    let mut near = base.clone();
    for p in near.data_mut().iter_mut().step_by(100) {
        p[2] += 2;
    }
    let (max, differing) = compare(&base, &near).unwrap();
    assert_eq!((max, differing), (2, 10));
    assert!(within_tolerance(max, differing, 1000));
    // One pixel off by 3: refused.
    let mut one = base.clone();
    one.data_mut()[500][0] += 3;
    let (max, differing) = compare(&base, &one).unwrap();
    assert!(!within_tolerance(max, differing, 1000));
    // Eleven pixels off by 1: refused.
    let mut many = base.clone();
    for p in many.data_mut().iter_mut().take(11) {
        p[1] += 1;
    }
    let (max, differing) = compare(&base, &many).unwrap();
    assert!(!within_tolerance(max, differing, 1000));
    // A different size is never a match.
    assert!(compare(&base, &solid(100, 11, [0; 3])).is_none());
    // The difference image shows where and how much.
    let diff = difference_image(&base, &one);
    assert_eq!(*diff.get(0, 5), [192, 0, 0]);
    assert_eq!(*diff.get(1, 5), [0, 0, 0]);
    let grown = difference_image(&base, &solid(101, 10, [0; 3]));
    assert_eq!(*grown.get(100, 0), [255, 0, 255]);
}

#[test]
fn a_mismatching_golden_keeps_its_evidence_and_names_it() {
    // The check on a picture that is not the golden: it must fail, name the three files, and
    // leave them behind for the reader.
    if std::env::var("BUMPBAKE_BLESS").as_deref() == Ok("1") {
        return; // blessing writes instead of comparing
    }
    let wrong = solid(7, 5, [1, 2, 3]);
    let message = std::panic::catch_unwind(|| check_golden("heat-map", &wrong))
        .expect_err("a 7 x 5 picture is not the golden heat map");
    let message = message
        .downcast_ref::<String>()
        .expect("a formatted message")
        .clone();
    let named: Vec<PathBuf> = message
        .lines()
        .filter_map(|l| l.split_once(": ").map(|(_, p)| PathBuf::from(p)))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    let names: Vec<String> = named
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        ["expected.png", "difference.png", "actual.png"],
        "{message}"
    );
    let dir = named[0].parent().unwrap();
    assert!(
        dir.starts_with(std::env::temp_dir()) && dir != golden_path("x").parent().unwrap(),
        "{message}"
    );
    for p in &named {
        assert!(p.exists(), "{} was not kept", p.display());
    }
    assert_eq!(read_golden(&named[2]).unwrap(), wrong);
    std::fs::remove_dir_all(dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Independent facts about pictures

/// The sRGB 8-bit code of a linear value (IEC 61966-2-1), in f64.
fn srgb8(c: f64) -> u8 {
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0).round() as u8
}

/// Which pixels of `text` drawn alone at scale 1 are lit, row by row, and the width of its box.
fn mask(text: &str) -> (Vec<bool>, usize) {
    let w = text_width(text, 1);
    let mut g = solid(w, 7, [0; 3]);
    draw_text(&mut g, 0, 0, text, 1, [255; 3]);
    (g.data().iter().map(|p| p[0] == 255).collect(), w)
}

/// Where `text` is written in light ink (red above 128) on a dark ground, searching the top
/// left corners `xs` x `ys`: every position whose box has ink exactly on the glyphs' pixels.
fn find_label(
    picture: &Picture,
    text: &str,
    xs: std::ops::Range<usize>,
    ys: std::ops::Range<usize>,
) -> Vec<(usize, usize)> {
    let (lit, w) = mask(text);
    let ink = |x: usize, y: usize| picture.get(x, y)[0] > 128;
    let mut found = Vec::new();
    for y0 in ys {
        for x0 in xs.clone() {
            if x0 + w > picture.width() || y0 + 7 > picture.height() {
                continue;
            }
            let matches =
                (0..7).all(|dy| (0..w).all(|dx| ink(x0 + dx, y0 + dy) == lit[dy * w + dx]));
            if matches {
                found.push((x0, y0));
            }
        }
    }
    found
}

/// Background colour of the sheet's cells where rays miss the plane: blue, which nothing else
/// in these scenes is (grey textures, a white light).
const SKY: Vec3 = Vec3::new(0.05, 0.1, 0.4);

/// Egg-crate heights on 32 x 32 texels, h = 0.5 + 0.5 sin(4 pi u) sin(4 pi v), with normals
/// from the same heights (S = 3.2 texels: the parallax scale 0.1 of a 32-texel map) and the
/// neutral checker.
fn egg_crate() -> Textures {
    let n = 32;
    let tau = std::f64::consts::TAU;
    let heights = HeightMap::from_fn(n, n, |c, r| {
        let (u, v) = (
            (c as f64 + 0.5) / n as f64,
            1.0 - (r as f64 + 0.5) / n as f64,
        );
        (0.5 + 0.5 * (2.0 * tau * u).sin() * (2.0 * tau * v).sin()) as f32
    })
    .unwrap();
    let normals = NormalOptions {
        strength: 3.2,
        ..NormalOptions::default()
    };
    Textures {
        height: HeightField::new(&heights, false),
        normal: normals_from_height(&heights, &normals).unwrap(),
        color: checker_texture(),
    }
}

fn sheet_scene() -> Scene {
    Scene {
        background: SKY,
        parallax: ParallaxOptions {
            method: Method::Pom,
            scale: 0.1,
            bias: 0.05,
            samples_min: 8,
            samples_max: 32,
            refine: 6,
        },
        ..Scene::default()
    }
}

const SHEET_METHODS: [Method; 2] = [Method::Parallax, Method::Pom];
const SHEET_ANGLES: [f64; 2] = [0.0, 80.0];
const CELL: usize = 48;

/// The layout: a 4-pixel gap; a left margin holding the widest angle label, "00.00 DEG" (nine
/// glyphs on a 6-pixel advance less the last gap: 53 pixels), with a gap each side; a header of
/// one 7-pixel text row with a gap above and below; cells with a gap after each.
const GAP: usize = 4;
const LEFT: usize = 9 * 6 - 1 + 2 * GAP;
const HEADER: usize = 7 + 2 * GAP;

fn cell_origin(row: usize, col: usize) -> (usize, usize) {
    (LEFT + col * (CELL + GAP), HEADER + row * (CELL + GAP))
}

/// The rows of a `cell`-pixel picture at view angle `angle` (fov 45, plane) whose rays miss the
/// plane. The documented camera: right = (-sin az, cos az, 0), up = right x forward, so a ray
/// through picture row py has z = -cos a + sy sin a with sy = (1 - 2 py / cell) tan(fov / 2),
/// whatever the column; it misses the plane where z >= 0.
fn sky_rows(angle: f64, fov: f64, cell: usize) -> usize {
    let (a, half) = (angle.to_radians(), (fov / 2.0).to_radians());
    (0..cell)
        .take_while(|&y| {
            let sy = (1.0 - 2.0 * (y as f64 + 0.5) / cell as f64) * half.tan();
            -a.cos() + sy * a.sin() >= 0.0
        })
        .count()
}

#[test]
fn contact_sheet_matches_its_layout_labels_cells_and_golden() {
    let textures = egg_crate();
    let scene = sheet_scene();
    let (sheet, cells) =
        contact_sheet(&textures, &scene, &SHEET_METHODS, &SHEET_ANGLES, CELL).unwrap();

    // Size: the layout formula.
    assert_eq!(
        (sheet.width(), sheet.height()),
        (LEFT + 2 * (CELL + GAP), HEADER + 2 * (CELL + GAP))
    );
    assert_eq!((sheet.width(), sheet.height()), (165, 119));

    // One statistics entry per cell, angles in rows and methods in columns.
    let order: Vec<(Method, f64)> = cells.iter().map(|c| (c.method, c.view_angle_deg)).collect();
    assert_eq!(
        order,
        [
            (Method::Parallax, 0.0),
            (Method::Pom, 0.0),
            (Method::Parallax, 80.0),
            (Method::Pom, 80.0)
        ]
    );

    // Each method's name in the header above its own column, each angle's label in the left
    // margin beside its own row: readable (light on dark, every glyph pixel and nothing else).
    for (c, method) in SHEET_METHODS.iter().enumerate() {
        let (x0, _) = cell_origin(0, c);
        let at = find_label(&sheet, method.name(), x0..x0 + CELL, 0..HEADER - 6);
        assert_eq!(at.len(), 1, "{} over column {c}: {at:?}", method.name());
    }
    for (r, label) in ["0 DEG", "80 DEG"].iter().enumerate() {
        let (_, y0) = cell_origin(r, 0);
        let xs = 0..LEFT - text_width(label, 1) + 1;
        let at = find_label(&sheet, label, xs, y0..y0 + CELL - 6);
        assert_eq!(at.len(), 1, "{label} beside row {r}: {at:?}");
    }

    // Each cell is the scene rendered alone at its angle and method, pixel for pixel.
    for (r, &angle) in SHEET_ANGLES.iter().enumerate() {
        for (c, &method) in SHEET_METHODS.iter().enumerate() {
            let alone = Scene {
                view_angle_deg: angle,
                width: CELL,
                height: CELL,
                parallax: ParallaxOptions {
                    method,
                    ..scene.parallax.clone()
                },
                ..scene.clone()
            };
            let picture = to_srgb8(&render(&textures, &alone).unwrap());
            let (x0, y0) = cell_origin(r, c);
            for y in 0..CELL {
                assert_eq!(
                    &sheet.row(y0 + y)[x0..x0 + CELL],
                    picture.row(y),
                    "{angle} deg {method:?}, cell row {y}"
                );
            }
        }
    }

    // Rays that miss the plane show the background, and only they: at 0 degrees every ray meets
    // the plane; at 80 degrees the top rows look above the horizon.
    let sky = [SKY.x, SKY.y, SKY.z].map(|c| srgb8(f64::from(c)));
    assert_eq!(sky_rows(0.0, scene.fov_deg, CELL), 0);
    let above = sky_rows(80.0, scene.fov_deg, CELL);
    assert_eq!(above, 14);
    for (r, &angle) in SHEET_ANGLES.iter().enumerate() {
        let rows = sky_rows(angle, scene.fov_deg, CELL);
        for c in 0..SHEET_METHODS.len() {
            let (x0, y0) = cell_origin(r, c);
            for y in 0..CELL {
                for x in 0..CELL {
                    let p = *sheet.get(x0 + x, y0 + y);
                    if y < rows {
                        assert_eq!(p, sky, "{angle} deg column {c}: ({x}, {y}) should be sky");
                    } else {
                        // Grey textures under a white light shade grey; the sky is blue.
                        assert!(
                            p[0] == p[1] && p[1] == p[2],
                            "{angle} deg column {c}: ({x}, {y}) is {p:?}, not a grey surface"
                        );
                    }
                }
            }
        }
    }
    let sky_pixels = sheet.data().iter().filter(|&&p| p == sky).count();
    assert_eq!(
        sky_pixels,
        2 * above * CELL,
        "the background appears outside the cells"
    );

    check_golden("contact-sheet", &sheet);
}

/// A 128 x 64 error map: no surface inside a disc of radius 12 at (100, 20); exactly zero in
/// column 0; elsewhere e = 10^(3 t - 3) with t = (x / 127)(1 - y / 126), from 0.001 texels
/// (below the floor) to exactly 1 texel at (127, 0).
fn error_map() -> Grid<Option<f32>> {
    Grid::from_fn(128, 64, |x, y| {
        let (dx, dy) = (x as f64 - 100.0, y as f64 - 20.0);
        if dx * dx + dy * dy < 144.0 {
            return None;
        }
        if x == 0 {
            return Some(0.0);
        }
        let t = x as f64 / 127.0 * (1.0 - y as f64 / 126.0);
        Some(10f64.powf(3.0 * t - 3.0) as f32)
    })
    .unwrap()
}

#[test]
fn heat_map_follows_its_scale_and_legend_and_matches_its_golden() {
    let errors = error_map();
    let (w, h) = (errors.width(), errors.height());
    assert_eq!(errors.get(127, 0), &Some(1.0));
    let heat = heat_map(&errors);
    // The map on top, the legend strip below: a 4-pixel margin, a 6-pixel colour bar, 3 pixels,
    // one 7-pixel text row, 4 pixels.
    let bar_y = h + 4;
    let text_y = bar_y + 6 + 3;
    assert_eq!((heat.width(), heat.height()), (w, text_y + 7 + 4));

    let bar: Vec<[u8; 3]> = (0..w).map(|x| *heat.get(x, bar_y)).collect();
    for y in bar_y..bar_y + 6 {
        assert_eq!(heat.row(y), &bar[..], "the bar is the same on every row");
    }
    let (floor, top) = (bar[0], bar[w - 1]);
    // Zero and anything below the floor is the floor colour, black; the largest error (1 texel,
    // a whole decade) is the top colour, pale yellow.
    assert_eq!(floor, [0, 0, 0]);
    assert!(top[0] >= 240 && top[1] >= 240 && top[2] < top[1], "{top:?}");
    assert_eq!(*heat.get(0, 40), floor);
    assert_eq!(*heat.get(127, 0), top);
    let mut no_surface = None;
    for y in 0..h {
        for x in 0..w {
            let p = *heat.get(x, y);
            match *errors.get(x, y) {
                Some(e) if f64::from(e) < HEAT_FLOOR => assert_eq!(p, floor, "({x}, {y}) e {e}"),
                Some(e) if f64::from(e) > 1.1 * HEAT_FLOOR => {
                    assert_ne!(p, floor, "({x}, {y}) e {e}")
                }
                Some(_) => {}
                None => {
                    assert_eq!(*no_surface.get_or_insert(p), p, "one no-surface colour");
                }
            }
        }
    }
    // Without surface: dark grey, a colour the scale never uses.
    let no_surface = no_surface.expect("the disc has pixels");
    assert!(
        no_surface[0] == no_surface[1] && no_surface[1] == no_surface[2] && no_surface[0] < 100,
        "{no_surface:?}"
    );
    assert!(!bar.contains(&no_surface), "{no_surface:?} is on the scale");

    // The map is on the legend's scale: log10(e / floor) over two decades (floor 0.01 to top 1)
    // along the bar. So each pixel has the colour of the bar pixel nearest its error's position,
    // up to the bar's own largest step between neighbours (and one code of rounding).
    let mut step = [0u8; 3];
    for pair in bar.windows(2) {
        for k in 0..3 {
            step[k] = step[k].max(pair[0][k].abs_diff(pair[1][k]));
        }
    }
    assert!(step.iter().all(|&s| s <= 8), "a smooth bar: {step:?}");
    let last = (w - 1) as f64;
    let mut checked = 0;
    for y in 0..h {
        for x in 0..w {
            let Some(e) = *errors.get(x, y) else { continue };
            let e = f64::from(e);
            if e < HEAT_FLOOR {
                continue;
            }
            let at = ((e / HEAT_FLOOR).log10() / 2.0 * last).round() as usize;
            let (p, q) = (*heat.get(x, y), bar[at]);
            assert!(
                (0..3).all(|k| p[k].abs_diff(q[k]) <= step[k] + 1),
                "({x}, {y}) e {e}: {p:?}, the bar at {at} is {q:?}"
            );
            checked += 1;
        }
    }
    assert!(checked > 3000, "{checked}");
    // Brighter is worse: along the bar (floor to top) the channel sum never drops by more than
    // rounding.
    for pair in bar.windows(2) {
        let sum = |p: [u8; 3]| p.iter().map(|&c| u32::from(c)).sum::<u32>();
        assert!(sum(pair[1]) + 2 >= sum(pair[0]), "{pair:?}");
    }

    // The legend names its decades where they lie on the bar: 0.01 at its left end, 0.1 centred
    // on its middle, and the top with the unit at its right end.
    let text_rows = text_y - 1..text_y + 2;
    let left = find_label(&heat, "0.01", 0..3, text_rows.clone());
    assert_eq!(left.len(), 1, "{left:?}");
    let middle = find_label(&heat, "0.1", 0..w, text_rows.clone());
    assert_eq!(middle.len(), 1, "{middle:?}");
    let centre = middle[0].0 as f64 + text_width("0.1", 1) as f64 / 2.0;
    assert!(
        (centre - last / 2.0).abs() <= 1.0,
        "0.1 centred at {centre}"
    );
    let tw = text_width("1 TEXELS", 1);
    let right = find_label(&heat, "1 TEXELS", w - tw - 2..w - tw + 1, text_rows);
    assert_eq!(right.len(), 1, "{right:?}");
    // No ink in the legend strip outside the bar and the text row.
    for y in (h..bar_y)
        .chain(bar_y + 6..text_y)
        .chain(text_y + 7..heat.height())
    {
        assert!(heat.row(y).iter().all(|p| p[0] < 128), "ink on row {y}");
    }

    check_golden("heat-map", &heat);
}

// ---------------------------------------------------------------------------------------------
// The label font

fn drawn(text: &str, scale: usize, at: (usize, usize), size: (usize, usize)) -> Picture {
    let mut g = solid(size.0, size.1, [0; 3]);
    draw_text(&mut g, at.0, at.1, text, scale, [255, 255, 255]);
    g
}

fn lit_count(g: &Picture) -> usize {
    g.data().iter().filter(|p| p[0] == 255).count()
}

const ALL_GLYPHS: &str = "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789.-:/=";

#[test]
fn text_width_is_a_six_pixel_advance_less_the_last_gap_times_the_scale() {
    assert_eq!(text_width("", 1), 0);
    assert_eq!(text_width("", 3), 0);
    for scale in 1..=4 {
        let widths: Vec<usize> = (1..=10)
            .map(|n| text_width(&"W".repeat(n), scale))
            .collect();
        // Linear in the length: a constant advance, and a 5-pixel glyph for the first.
        assert_eq!(widths[0], 5 * scale);
        for pair in widths.windows(2) {
            assert_eq!(pair[1] - pair[0], 6 * scale);
        }
        // Linear in the scale, and counting characters, not bytes or glyph shapes.
        assert_eq!(text_width("A1 .", scale), scale * text_width("A1 .", 1));
        assert_eq!(text_width("ÄÖ", scale), text_width("AO", scale));
        assert_eq!(text_width("I", scale), text_width("W", scale));
    }
}

#[test]
fn glyphs_are_drawn_the_right_way_round_and_tell_letters_apart() {
    // Different letters mark different pixels: a narrow I has less ink than a W.
    let i = lit_count(&drawn("I", 1, (0, 0), (5, 7)));
    let w = lit_count(&drawn("W", 1, (0, 0), (5, 7)));
    assert!(i > 0 && w > i, "I {i}, W {w}");
    // Not mirrored or flipped: L has its stem on the left and its foot at the bottom.
    let l = drawn("L", 1, (0, 0), (5, 7));
    assert!((0..7).all(|y| l.get(0, y)[0] == 255), "L's stem");
    assert!((0..5).all(|x| l.get(x, 6)[0] == 255), "L's foot");
    assert!((0..6).all(|y| l.get(4, y)[0] == 0), "L's right side");
    assert!((1..5).all(|x| l.get(x, 0)[0] == 0), "L's top");
    // T: the bar on top, the stem in the middle column.
    let t = drawn("T", 1, (0, 0), (5, 7));
    assert!((0..5).all(|x| t.get(x, 0)[0] == 255));
    assert!((1..7).all(|y| t.get(2, y)[0] == 255 && t.get(0, y)[0] == 0));
    // Every glyph of the font is a different picture.
    let pictures: Vec<Picture> = ALL_GLYPHS
        .chars()
        .map(|c| drawn(&c.to_string(), 1, (0, 0), (5, 7)))
        .collect();
    for (a, pa) in ALL_GLYPHS.chars().zip(&pictures) {
        assert!(lit_count(pa) > 0, "{a} is blank");
        for (b, pb) in ALL_GLYPHS.chars().zip(&pictures) {
            assert!(a == b || pa != pb, "{a} and {b} look the same");
        }
    }
    // Lower case is drawn as upper case; a space draws nothing; anything else is a box, outlined.
    assert_eq!(
        drawn("parallax pom", 1, (0, 0), (80, 7)),
        drawn("PARALLAX POM", 1, (0, 0), (80, 7))
    );
    assert_eq!(lit_count(&drawn(" ", 1, (0, 0), (5, 7))), 0);
    let boxed = drawn("#", 1, (0, 0), (5, 7));
    for y in 0..7 {
        for x in 0..5 {
            let edge = x == 0 || x == 4 || y == 0 || y == 6;
            assert_eq!(boxed.get(x, y)[0] == 255, edge, "box at ({x}, {y})");
        }
    }
}

#[test]
fn drawing_stays_inside_the_text_box_and_scales_by_blocks() {
    let text = "W1 PARALLAX-0.25=W";
    for scale in 1..=3 {
        let (x0, y0) = (7, 5);
        let (bw, bh) = (text_width(text, scale), 7 * scale);
        let g = drawn(text, scale, (x0, y0), (bw + 20, bh + 15));
        let mut extent = (usize::MAX, usize::MAX, 0, 0);
        for y in 0..g.height() {
            for x in 0..g.width() {
                if g.get(x, y)[0] == 255 {
                    assert!(
                        (x0..x0 + bw).contains(&x) && (y0..y0 + bh).contains(&y),
                        "scale {scale}: ({x}, {y}) outside the box"
                    );
                    extent = (
                        extent.0.min(x),
                        extent.1.min(y),
                        extent.2.max(x),
                        extent.3.max(y),
                    );
                }
            }
        }
        // The box is tight for a text that starts and ends with W (ink in all four edge lines).
        assert_eq!(extent, (x0, y0, x0 + bw - 1, y0 + bh - 1), "scale {scale}");
        // Each font pixel is a scale x scale block: the scale-1 drawing, enlarged.
        let one = drawn(text, 1, (0, 0), (text_width(text, 1), 7));
        for y in 0..bh {
            for x in 0..bw {
                assert_eq!(
                    g.get(x0 + x, y0 + y),
                    one.get(x / scale, y / scale),
                    "scale {scale} at ({x}, {y})"
                );
            }
        }
    }
}

#[test]
fn drawing_clips_at_the_edges_without_panicking() {
    // The clipped drawing is the unclipped one cut out: the same pixels where both exist.
    let text = "CLIPPED 123";
    let (w, h) = (text_width(text, 2), 14);
    let full = drawn(text, 2, (0, 0), (w, h));
    for (cw, ch, x, y) in [
        (20, 9, 0, 0),
        (w, h, 10, 3),
        (5, 5, 3, 3),
        (1, 1, 0, 0),
        (30, 20, 100, 100),
    ] {
        let clipped = drawn(text, 2, (x, y), (cw, ch));
        for py in 0..ch {
            for px in 0..cw {
                let want = if px >= x && py >= y && px - x < w && py - y < h {
                    *full.get(px - x, py - y)
                } else {
                    [0; 3]
                };
                assert_eq!(
                    *clipped.get(px, py),
                    want,
                    "{cw}x{ch} at ({x}, {y}): ({px}, {py})"
                );
            }
        }
    }
}
