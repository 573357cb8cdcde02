//! Parallax-corrected previews: a lit tangent-space surface rendered on the CPU, the kernel behind
//! `bumpbake preview`. One surface (a plane or a UV sphere), one perspective camera, one light.
//!
//! World frame: the plane is z = 0 with normal +Z, u along +X and v along +Y; the sphere has
//! radius 1, its pole along +Y and the texture centre (u, v) = (0.5, 0.5) facing +Z. Directions
//! from angles: `(sin a cos z, sin a sin z, cos a)` for angle `a` from the normal and azimuth `z`
//! counterclockwise from +u (so azimuth 90 is up the picture, 135 the upper left). The camera
//! looks at the origin from direction (view angle, view azimuth); with the default azimuth 270
//! the eye is below the picture and v grows up the screen.
//!
//! Shading, in tangent space (the lecture's per-pixel lighting with V and L brought in by the
//! transpose of TBN): `c * (ambient + max(N . L, 0)) + specular * max(N . H, 0)^shininess`,
//! Blinn-Phong with `H = normalize(L + V)`, light intensity 1; colour maps are sRGB, decoded to
//! linear; the result is clamped to [0, 1] and sRGB-encoded.
//!
//! Error maps ([`texcoord_errors`]) compare the scene's method with [`Method::Exact`] at pixel
//! centres only, whatever [`Scene::spp`]: the error is a property of the ray through a point, and
//! averaging distances over sub-pixel rays would blur a thin feature's error into its neighbours
//! while multiplying the cost of the exact reference by `spp`.
//!
//! Rays of the exact walk that stop at [`MAX_CELLS`](crate::parallax::MAX_CELLS) cells are counted
//! ([`render_counted`], [`texcoord_errors_counted`], [`SheetCell::exact_capped_rays`]): their
//! answer is the fallback, not the intersection.

mod font;
mod metrics;
mod sheet;
mod texture;

pub use font::{draw_text, text_width};
pub use metrics::{error_stats, texcoord_errors, texcoord_errors_counted, ErrorStats};
pub use sheet::{contact_sheet, heat_map, heat_top, SheetCell, SheetOptions, HEAT_FLOOR, MAX_CELL};
pub use texture::{
    checker_texture, color_texture, linear_to_srgb, normal_texture, normals_from_height,
    srgb_to_linear, Texture, Textures,
};

use glam::{DVec3, Vec2, Vec3};
use rayon::prelude::*;

use crate::codec::direction;
use crate::error::{Error, Result};
use crate::image::{Grid, OutputImage, Samples};
use crate::parallax::{
    self, sample_count, shadowed_exact_walk_within, shadowed_march, to_tangent, Method,
    ParallaxOptions,
};

/// The surface (`--shape`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Shape {
    /// An infinite plane tiled with the texture (`tiles` repeats across the view at normal incidence).
    #[default]
    Plane,
    /// A UV sphere of radius 1: T, B, N vary per pixel.
    Sphere,
}

impl Shape {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Shape::Plane => "plane",
            Shape::Sphere => "sphere",
        }
    }
}

impl std::fmt::Display for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Shape {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "plane" => Ok(Shape::Plane),
            "sphere" => Ok(Shape::Sphere),
            _ => Err(format!("unknown shape '{s}' (plane or sphere)")),
        }
    }
}

/// The light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Light {
    /// Directional, toward the light (world space, unit).
    Directional(Vec3),
    /// A point light at a world position (no fall-off).
    Point(Vec3),
}

/// A unit direction from an angle from +Z and an azimuth counterclockwise from +X, in degrees.
pub fn direction_from_angles(angle_deg: f64, azimuth_deg: f64) -> Vec3 {
    let (a, z) = (angle_deg.to_radians(), azimuth_deg.to_radians());
    DVec3::new(a.sin() * z.cos(), a.sin() * z.sin(), a.cos()).as_vec3()
}

/// The default light's angle from the surface normal, degrees.
pub const DEFAULT_LIGHT_ANGLE: f64 = 45.0;

/// The default light's azimuth, degrees counterclockwise from +u (135: the upper left).
pub const DEFAULT_LIGHT_AZIMUTH: f64 = 135.0;

/// Everything about a preview except the textures. `Default` gives the documented defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Surface. Default plane.
    pub shape: Shape,
    /// Texture repeats: across the view on the plane (2 world units), per latitude span on the
    /// sphere (twice as many around it). Default 1.
    pub tiles: f32,
    /// Vertical field of view in degrees. Default 45.
    pub fov_deg: f64,
    /// Camera angle from the surface normal, in degrees, 0 to 89.99. Default 45.
    pub view_angle_deg: f64,
    /// Camera azimuth in degrees. Default 270 (eye below the picture).
    pub view_azimuth_deg: f64,
    /// Picture width in pixels. Default 1024.
    pub width: usize,
    /// Picture height in pixels. Default 1024.
    pub height: usize,
    /// The light. Default directional at 45 degrees from the normal, azimuth 135 (upper left).
    pub light: Light,
    /// Ambient term. Default 0.1.
    pub ambient: f32,
    /// Blinn-Phong specular weight. Default 0.2.
    pub specular: f32,
    /// Blinn-Phong exponent. Default 32.
    pub shininess: f32,
    /// Samples per pixel (a fixed Halton (2, 3) pattern). Default 1 (the pixel centre). Only the
    /// picture is anti-aliased: [`texcoord_errors`] always measures at pixel centres.
    pub spp: u32,
    /// Self-shadowing. Default false.
    pub shadows: bool,
    /// The parallax method and its parameters.
    pub parallax: ParallaxOptions,
    /// Linear colour where no surface is seen. Default 0.02 grey.
    pub background: Vec3,
    /// The most texel cells the exact walks of one pass over the picture may visit in all
    /// (eye rays, shadow rays, or the error reference's rays). The pass's rays share it evenly,
    /// each up to [`MAX_CELLS`](crate::parallax::MAX_CELLS) ([`Scene::exact_cells_per_ray`]);
    /// a ray that reaches its share stops there and is counted as capped. This bounds the time of
    /// `--method exact` at grazing views whatever the map and the scale. Default
    /// [`EXACT_CELL_BUDGET`].
    pub exact_cell_budget: u64,
}

/// The default [`Scene::exact_cell_budget`]: 2^31 cell visits per pass. Walking costs about
/// 12 ns a cell on this project's 2-core machine (a 512 x 512 grazing exact preview with shadows
/// over a noise map spent 108 s on 2^33), so a pass ends within about half a minute whatever
/// the view and the scale; a 1024 x 1024 picture's rays get 2048 cells each, several times what
/// a ray crossing a 4096-texel map at 60 degrees needs.
pub const EXACT_CELL_BUDGET: u64 = 1 << 31;

impl Default for Scene {
    fn default() -> Self {
        Scene {
            shape: Shape::Plane,
            tiles: 1.0,
            fov_deg: 45.0,
            view_angle_deg: 45.0,
            view_azimuth_deg: 270.0,
            width: 1024,
            height: 1024,
            light: Light::Directional(direction_from_angles(
                DEFAULT_LIGHT_ANGLE,
                DEFAULT_LIGHT_AZIMUTH,
            )),
            ambient: 0.1,
            specular: 0.2,
            shininess: 32.0,
            spp: 1,
            shadows: false,
            parallax: ParallaxOptions::default(),
            background: Vec3::splat(0.02),
            exact_cell_budget: EXACT_CELL_BUDGET,
        }
    }
}

/// The largest view angle accepted, in degrees.
pub const MAX_VIEW_ANGLE: f64 = 89.99;

/// The largest picture side accepted.
pub const MAX_SIDE: usize = 16384;

impl Scene {
    /// The cells each of `rays` exact walks may visit: an even share of
    /// [`Scene::exact_cell_budget`], at least 1 and at most
    /// [`MAX_CELLS`](crate::parallax::MAX_CELLS).
    pub fn exact_cells_per_ray(&self, rays: u64) -> u32 {
        let share = self.exact_cell_budget / rays.max(1);
        share.clamp(1, u64::from(crate::parallax::MAX_CELLS)) as u32
    }

    /// The exact walks one picture pass makes: one per sample, and one more per sample toward the
    /// light with shadows.
    pub fn picture_rays(&self) -> u64 {
        let samples = self.width as u64 * self.height as u64 * u64::from(self.spp);
        if self.shadows {
            2 * samples
        } else {
            samples
        }
    }

    /// Checks every option.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidOption(m));
        if !(0.0..=MAX_VIEW_ANGLE).contains(&self.view_angle_deg) {
            return Err(Error::invalid_value(
                "view-angle",
                format!(
                    "must be in 0..={MAX_VIEW_ANGLE} degrees, got {}",
                    self.view_angle_deg
                ),
            ));
        }
        if !self.view_azimuth_deg.is_finite() {
            return Err(Error::invalid_value("view-azimuth", "must be finite"));
        }
        if !(self.fov_deg > 0.0 && self.fov_deg < 170.0) {
            return Err(Error::invalid_value(
                "fov",
                format!("must be in (0, 170) degrees, got {}", self.fov_deg),
            ));
        }
        if !(1..=MAX_SIDE).contains(&self.width) || !(1..=MAX_SIDE).contains(&self.height) {
            return Err(Error::invalid_value(
                "size",
                format!(
                    "must be 1 to {MAX_SIDE} pixels per side, got {} x {}",
                    self.width, self.height
                ),
            ));
        }
        if !(self.tiles.is_finite() && self.tiles > 0.0 && self.tiles <= 1e4) {
            return Err(Error::invalid_value(
                "tiles",
                format!("must be in (0, 10000], got {}", self.tiles),
            ));
        }
        for (name, v) in [
            ("ambient", self.ambient),
            ("specular", self.specular),
            ("shininess", self.shininess),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid_value(
                    name,
                    format!("must be a finite number >= 0, got {v}"),
                ));
            }
        }
        if !(1..=256).contains(&self.spp) {
            return Err(Error::invalid_value(
                "spp",
                format!("must be 1 to 256, got {}", self.spp),
            ));
        }
        match self.light {
            Light::Directional(d) if direction(d).is_none() => {
                return bad("the light direction has no length".into())
            }
            Light::Point(p) if !p.is_finite() => {
                return Err(Error::invalid_value("light-point", "must be finite"))
            }
            _ => {}
        }
        self.parallax.validate()
    }
}

/// What a camera ray sees on the surface.
#[derive(Clone, Copy, Debug)]
pub(super) struct SurfacePoint {
    /// Texture coordinate, reduced to [0, 1) (the textures repeat).
    uv: Vec2,
    t: Vec3,
    b: Vec3,
    n: Vec3,
    /// World position.
    pos: DVec3,
    /// Unit vector toward the eye.
    view: Vec3,
}

/// The camera: position and basis.
pub(super) struct Camera {
    eye: DVec3,
    forward: DVec3,
    right: DVec3,
    up: DVec3,
    tan_half: f64,
    aspect: f64,
}

impl Camera {
    fn new(scene: &Scene) -> Camera {
        let e = direction_from_angles(scene.view_angle_deg, scene.view_azimuth_deg).as_dvec3();
        let tan_half = (scene.fov_deg.to_radians() * 0.5).tan();
        let distance = match scene.shape {
            // The plane's [-1, 1] square fills the height of the view at normal incidence.
            Shape::Plane => 1.0 / tan_half,
            // The sphere fills 90 % of the height.
            Shape::Sphere => 1.0 / (0.9 * scene.fov_deg.to_radians() * 0.5).sin(),
        };
        let az = scene.view_azimuth_deg.to_radians();
        let right = DVec3::new(-az.sin(), az.cos(), 0.0);
        let forward = -e;
        Camera {
            eye: e * distance,
            forward,
            right,
            up: right.cross(forward),
            tan_half,
            aspect: scene.width as f64 / scene.height as f64,
        }
    }

    /// The unit ray through picture point (px, py), pixel units from the top left corner.
    fn ray(&self, px: f64, py: f64, width: usize, height: usize) -> DVec3 {
        let sx = (2.0 * px / width as f64 - 1.0) * self.tan_half * self.aspect;
        let sy = (1.0 - 2.0 * py / height as f64) * self.tan_half;
        (self.forward + sx * self.right + sy * self.up).normalize()
    }
}

pub(super) fn surface_point(scene: &Scene, camera: &Camera, dir: DVec3) -> Option<SurfacePoint> {
    match scene.shape {
        Shape::Plane => {
            if dir.z >= 0.0 {
                return None;
            }
            let s = -camera.eye.z / dir.z;
            let pos = camera.eye + s * dir;
            let tiles = f64::from(scene.tiles);
            let u = (pos.x + 1.0) * 0.5 * tiles;
            let v = (pos.y + 1.0) * 0.5 * tiles;
            let (u, v) = (u - u.floor(), v - v.floor());
            Some(SurfacePoint {
                uv: Vec2::new(u as f32, v as f32),
                t: Vec3::X,
                b: Vec3::Y,
                n: Vec3::Z,
                pos,
                view: (-dir).as_vec3(),
            })
        }
        Shape::Sphere => {
            let b = camera.eye.dot(dir);
            let c = camera.eye.length_squared() - 1.0;
            let disc = b * b - c;
            if disc < 0.0 {
                return None;
            }
            let s = -b - disc.sqrt();
            let p = (camera.eye + s * dir).normalize();
            let lon = p.x.atan2(p.z);
            let lat = p.y.clamp(-1.0, 1.0).asin();
            let tiles = f64::from(scene.tiles);
            let u = (lon / std::f64::consts::TAU + 0.5) * 2.0 * tiles;
            let v = (lat / std::f64::consts::PI + 0.5) * tiles;
            let (u, v) = (u - u.floor(), v - v.floor());
            let n = p.as_vec3();
            // East, d p / d lon; at a pole any horizontal direction will do.
            let t = direction(Vec3::new(n.z, 0.0, -n.x)).unwrap_or(Vec3::X);
            let bt = n.cross(t);
            Some(SurfacePoint {
                uv: Vec2::new(u as f32, v as f32),
                t,
                b: bt,
                n,
                pos: p,
                view: (-dir).as_vec3(),
            })
        }
    }
}

fn light_at(scene: &Scene, pos: DVec3) -> Vec3 {
    match scene.light {
        Light::Directional(d) => d.normalize(),
        Light::Point(p) => direction((p.as_dvec3() - pos).as_vec3()).unwrap_or(Vec3::Z),
    }
}

/// The linear colour of one surface point, and how many of its exact walks (eye ray, shadow
/// ray) stopped at the cell cap.
fn shade(textures: &Textures, scene: &Scene, sp: &SurfacePoint, max_cells: u32) -> (Vec3, u32) {
    let v = to_tangent(sp.t, sp.b, sp.n, sp.view);
    let l = to_tangent(sp.t, sp.b, sp.n, light_at(scene, sp.pos));
    let (hit, eye_capped) =
        parallax::trace_walk_within(&textures.height, &scene.parallax, sp.uv, v, max_cells);
    let mut capped = u32::from(eye_capped);
    let n = direction(textures.normal.sample(hit.uv)).unwrap_or(Vec3::Z);
    let albedo = textures.color.sample(hit.uv);
    let p = &scene.parallax;
    let lit = if l.z <= 0.0 {
        false
    } else if scene.shadows {
        // The march starts on the surface at the corrected coordinate: the one-sample methods and
        // steep stop off the surface (hit.z is not h_sb(t')), which would shadow themselves.
        let start = parallax::Hit {
            uv: hit.uv,
            z: p.scale * textures.height.sample(hit.uv) - p.bias,
        };
        !if p.method == Method::Exact {
            let (shadowed, shadow_capped) =
                shadowed_exact_walk_within(&textures.height, p.scale, p.bias, start, l, max_cells);
            capped += u32::from(shadow_capped);
            shadowed
        } else {
            let n = sample_count(l.z, p.samples_min, p.samples_max);
            shadowed_march(&textures.height, p.scale, p.bias, n, start, l)
        }
    } else {
        true
    };
    let ndl = if lit { n.dot(l).max(0.0) } else { 0.0 };
    let mut colour = albedo * (scene.ambient + ndl);
    if ndl > 0.0 && scene.specular > 0.0 {
        if let Some(h) = direction(l + v) {
            colour += Vec3::splat(scene.specular * n.dot(h).max(0.0).powf(scene.shininess));
        }
    }
    (colour, capped)
}

/// The i-th point of the Halton (2, 3) sequence, offset so point 0 is the pixel centre.
fn halton(i: u32) -> (f64, f64) {
    fn radical(mut i: u32, base: u32) -> f64 {
        let (mut f, mut r) = (1.0, 0.0);
        while i > 0 {
            f /= f64::from(base);
            r += f * f64::from(i % base);
            i /= base;
        }
        r
    }
    ((radical(i, 2) + 0.5).fract(), (radical(i, 3) + 0.5).fract())
}

/// Renders the preview in linear colour. Rows are rendered in parallel; every pixel is a pure
/// function of the inputs, so the picture does not depend on the thread count.
///
/// ```
/// use bumpbake::preview::{direction_from_angles, render, Light, Scene, Texture, Textures};
/// use bumpbake::{HeightField, Vec3};
///
/// // A flat grey plane seen and lit straight on: at the centre pixel N = L = V = H = +Z, so
/// // the colour is c * (ambient + N.L) + specular * (N.H)^shininess = 0.5 * 1.1 + 0.2.
/// let textures = Textures {
///     height: HeightField::flat(0.5),
///     normal: Texture::constant(Vec3::Z),
///     color: Texture::constant(Vec3::splat(0.5)),
/// };
/// let scene = Scene {
///     view_angle_deg: 0.0,
///     light: Light::Directional(direction_from_angles(0.0, 0.0)),
///     width: 9,
///     height: 9,
///     ..Scene::default()
/// };
/// let picture = render(&textures, &scene)?;
/// assert!((*picture.get(4, 4) - Vec3::splat(0.75)).length() < 1e-5);
/// # Ok::<(), bumpbake::Error>(())
/// ```
pub fn render(textures: &Textures, scene: &Scene) -> Result<Grid<Vec3>> {
    Ok(render_counted(textures, scene)?.0)
}

/// [`render`], also counting the exact walks (eye rays under [`Method::Exact`], and their shadow
/// rays with [`Scene::shadows`]) that stopped at their share of [`Scene::exact_cell_budget`]
/// ([`Scene::exact_cells_per_ray`]) and so returned the fallback instead of the intersection.
pub fn render_counted(textures: &Textures, scene: &Scene) -> Result<(Grid<Vec3>, u64)> {
    scene.validate()?;
    let camera = Camera::new(scene);
    let (w, h) = (scene.width, scene.height);
    let offsets: Vec<(f64, f64)> = (0..scene.spp).map(halton).collect();
    let max_cells = scene.exact_cells_per_ray(scene.picture_rays());
    let mut out = vec![Vec3::ZERO; w * h];
    let capped: u64 = out
        .par_chunks_mut(w)
        .enumerate()
        .map(|(y, row)| {
            let mut capped = 0u64;
            for (x, px) in row.iter_mut().enumerate() {
                let mut sum = Vec3::ZERO;
                for &(ox, oy) in &offsets {
                    let dir = camera.ray(x as f64 + ox, y as f64 + oy, w, h);
                    sum += match surface_point(scene, &camera, dir) {
                        Some(sp) => {
                            let (colour, c) = shade(textures, scene, &sp, max_cells);
                            capped += u64::from(c);
                            colour.clamp(Vec3::ZERO, Vec3::ONE)
                        }
                        None => scene.background,
                    };
                }
                *px = sum / offsets.len() as f32;
            }
            capped
        })
        .sum();
    Ok((Grid::from_vec(w, h, out)?, capped))
}

/// An 8-bit sRGB picture of a linear render: `round(255 srgb(c))`, found exactly by counting the
/// linear thresholds `srgb^-1((q + 0.5) / 255)` below `c` (a binary search; no `powf` per pixel).
pub fn to_srgb8(linear: &Grid<Vec3>) -> Grid<[u8; 3]> {
    let thresholds: Vec<f32> = (0..255)
        .map(|q| srgb_to_linear((q as f32 + 0.5) / 255.0))
        .collect();
    // The search starts from the code of the bin's lower end (4096 bins over [0, 1]); at most
    // one or two thresholds lie inside a bin, so the loop below runs once or twice.
    const BINS: usize = 4096;
    let start: Vec<u8> = (0..=BINS)
        .map(|k| thresholds.partition_point(|&t| t <= k as f32 / BINS as f32) as u8)
        .collect();
    let q = |c: f32| {
        let c = if c > 0.0 { c.min(1.0) } else { 0.0 };
        let mut q = start[(c * BINS as f32) as usize] as usize;
        while q < 255 && thresholds[q] <= c {
            q += 1;
        }
        q as u8
    };
    let (w, h) = (linear.width(), linear.height());
    let mut out = vec![[0u8; 3]; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (o, c) in row.iter_mut().zip(linear.row(y)) {
            *o = [q(c.x), q(c.y), q(c.z)];
        }
    });
    Grid::from_vec(w, h, out).expect("same size as the render")
}

/// An RGB8 grid as an image to write.
pub fn rgb8_image(grid: Grid<[u8; 3]>) -> OutputImage {
    let (width, height) = (grid.width(), grid.height());
    OutputImage {
        width,
        height,
        channels: 3,
        samples: Samples::U8(grid.into_vec().into_flattened()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_trip() {
        for i in 0..=255 {
            let c = i as f32 / 255.0;
            assert!((linear_to_srgb(srgb_to_linear(c)) - c).abs() < 1e-5);
        }
        // The curve's published midpoint: sRGB 0.5 is linear 0.214.
        assert!((srgb_to_linear(0.5) - 0.214_04).abs() < 1e-4);
    }

    #[test]
    fn srgb8_rounds_the_iec_curve_in_every_channel() {
        // IEC 61966-2-1 written out in f64: 12.92 v below 0.0031308, else 1.055 v^(1/2.4) - 0.055.
        let iec = |v: f64| {
            if v <= 0.003_130_8 {
                12.92 * v
            } else {
                1.055 * v.powf(1.0 / 2.4) - 0.055
            }
        };
        let values: Vec<Vec3> = (0..=1000)
            .map(|i| {
                let v = i as f32 / 1000.0;
                Vec3::new(v, 1.0 - v, (v * 7.0).fract())
            })
            .collect();
        let grid = Grid::from_vec(values.len(), 1, values.clone()).unwrap();
        let codes = to_srgb8(&grid);
        for (c, v) in codes.data().iter().zip(&values) {
            for k in 0..3 {
                let exact = iec(f64::from(v[k])) * 255.0;
                // Round to nearest, with f32 slack at the half-way points.
                assert!(
                    (f64::from(c[k]) - exact).abs() <= 0.5 + 1e-3,
                    "{v} channel {k}: {c:?}"
                );
            }
        }
        // The ends are exact.
        let ends = to_srgb8(&Grid::from_vec(2, 1, vec![Vec3::ZERO, Vec3::ONE]).unwrap());
        assert_eq!(ends.data(), &[[0, 0, 0], [255, 255, 255]]);
    }

    #[test]
    fn heat_top_is_the_next_decade() {
        assert_eq!(heat_top(0.3), 1.0);
        assert_eq!(heat_top(1.0), 1.0);
        assert_eq!(heat_top(150.0), 1000.0);
        assert_eq!(heat_top(0.0), 0.1);
    }

    #[test]
    fn halton_starts_at_the_centre() {
        assert_eq!(halton(0), (0.5, 0.5));
    }
}
