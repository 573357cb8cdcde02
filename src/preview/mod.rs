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

use glam::{DVec3, Vec2, Vec3};
use rayon::prelude::*;

use crate::codec::{code_to_component, direction, reconstruct_z, Convention};
use crate::error::{Error, Result};
use crate::heights::{height_to_normals, NormalOptions};
use crate::image::{Grid, HeightMap, OutputImage, RawImage, Samples};
use crate::parallax::{
    self, sample_count, shadowed_exact_walk, shadowed_march, texel_distance, to_tangent, wrap_axis,
    HeightField, Method, ParallaxOptions,
};

/// A texture of three linear channels (colour or tangent-space normal), sampled bilinearly with
/// wrap at `u = (col + 0.5) / W`, `v = 1 - (row + 0.5) / H`. Stored bottom row first with the
/// first row and column repeated past the end.
#[derive(Clone, Debug)]
pub struct Texture {
    width: usize,
    height: usize,
    data: Vec<Vec3>,
}

impl Texture {
    /// From a grid in picture order (row 0 at the top).
    pub fn from_grid(grid: &Grid<Vec3>) -> Texture {
        let (w, h) = (grid.width(), grid.height());
        let mut data = Vec::with_capacity((w + 1) * (h + 1));
        for j in 0..=h {
            let row = grid.row(h - 1 - (j % h));
            for i in 0..=w {
                data.push(row[i % w]);
            }
        }
        Texture {
            width: w,
            height: h,
            data,
        }
    }

    /// A constant texture.
    pub fn constant(value: Vec3) -> Texture {
        Texture {
            width: 1,
            height: 1,
            data: vec![value; 4],
        }
    }

    /// Width in texels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in texels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bilinear value at texture coordinate `uv`, wrapping.
    #[inline]
    pub fn sample(&self, uv: Vec2) -> Vec3 {
        let (i, tx) = wrap_axis(uv.x * self.width as f32 - 0.5, self.width);
        let (j, ty) = wrap_axis(uv.y * self.height as f32 - 0.5, self.height);
        let stride = self.width + 1;
        let p = j * stride + i;
        let (lo, hi) = (&self.data[p..p + 2], &self.data[p + stride..p + stride + 2]);
        let top = lo[0].lerp(lo[1], tx);
        let bottom = hi[0].lerp(hi[1], tx);
        top.lerp(bottom, ty)
    }
}

/// sRGB transfer curve to linear (IEC 61966-2-1).
#[inline]
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear to the sRGB transfer curve (IEC 61966-2-1), for c in [0, 1].
#[inline]
pub fn linear_to_srgb(c: f32) -> f32 {
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// A colour map from a decoded image: integer samples are sRGB-encoded and decoded to linear,
/// float (OpenEXR) samples are linear already. Grey images give grey; alpha is ignored.
pub fn color_texture(image: &RawImage) -> Texture {
    let float = matches!(image.samples(), Samples::F32(_));
    let lut: Vec<f32> = match image.samples() {
        Samples::U8(_) => (0..256).map(|q| srgb_to_linear(q as f32 / 255.0)).collect(),
        _ => Vec::new(),
    };
    let grey = image.channels() <= 2;
    let channel = |i: usize, c: usize| -> f32 {
        let c = if grey { 0 } else { c };
        match &image.samples() {
            Samples::U8(v) => lut[usize::from(v[i * image.channels() + c])],
            _ if float => image.unit(i, c),
            _ => srgb_to_linear(image.unit(i, c)),
        }
    };
    let grid = Grid::from_fn(image.width(), image.height(), |x, y| {
        let i = y * image.width() + x;
        Vec3::new(channel(i, 0), channel(i, 1), channel(i, 2))
    })
    .unwrap_or_else(|_| Grid::from_vec(1, 1, vec![Vec3::splat(0.5)]).expect("1 x 1"));
    Texture::from_grid(&grid)
}

/// The neutral checker used without a colour map: 8 x 8 squares, linear 0.2 and 0.6.
pub fn checker_texture() -> Texture {
    let grid = Grid::from_fn(64, 64, |x, y| {
        if ((x / 8) + (y / 8)) % 2 == 0 {
            Vec3::splat(0.6)
        } else {
            Vec3::splat(0.2)
        }
    })
    .expect("64 x 64");
    Texture::from_grid(&grid)
}

/// A tangent-space normal map from a decoded image: `n = normalize(2 c - 1)` per texel (integer
/// codes through [`code_to_component`], floats as stored), +Y up after the `convention` flip,
/// z reconstructed for two-channel images. Texels without a direction become +Z.
pub fn normal_texture(image: &RawImage, convention: Convention) -> Result<Texture> {
    if image.channels() < 2 {
        return Err(Error::InvalidOption(
            "a normal map needs at least two channels (x, y), got a grey image".into(),
        ));
    }
    let component = |i: usize, c: usize| -> f32 {
        let k = i * image.channels() + c;
        match &image.samples() {
            Samples::U8(v) => code_to_component(u32::from(v[k]), 255.0),
            Samples::U16(v) => code_to_component(u32::from(v[k]), 65535.0),
            Samples::F32(v) => v[k],
        }
    };
    let flip = match convention {
        Convention::OpenGl => 1.0,
        Convention::DirectX => -1.0,
    };
    let grid = Grid::from_fn(image.width(), image.height(), |x, y| {
        let i = y * image.width() + x;
        let (nx, ny) = (component(i, 0), flip * component(i, 1));
        let nz = if image.channels() == 2 {
            reconstruct_z(nx, ny)
        } else {
            component(i, 2)
        };
        direction(Vec3::new(nx, ny, nz)).unwrap_or(Vec3::Z)
    })?;
    Ok(Texture::from_grid(&grid))
}

/// A tangent-space normal map computed from `heights` with the height-to-normal kernel (its
/// options; the convention there is ignored: the result is kept +Y up).
pub fn normals_from_height(heights: &HeightMap, options: &NormalOptions) -> Result<Texture> {
    let options = NormalOptions {
        convention: Convention::OpenGl,
        ..options.clone()
    };
    let grid = height_to_normals(heights, &options, |n| n)?;
    Ok(Texture::from_grid(&grid))
}

/// The texture set of a preview.
#[derive(Clone, Debug)]
pub struct Textures {
    /// Heights (already inverted for depth maps).
    pub height: HeightField,
    /// Tangent-space unit normals, +Y up.
    pub normal: Texture,
    /// Linear colour.
    pub color: Texture,
}

/// The surface (`--shape`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Shape {
    /// An infinite plane tiled with the texture (`tiles` repeats across the view at normal incidence).
    #[default]
    Plane,
    /// A UV sphere of radius 1: T, B, N vary per pixel.
    Sphere,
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
}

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
            light: Light::Directional(direction_from_angles(45.0, 135.0)),
            ambient: 0.1,
            specular: 0.2,
            shininess: 32.0,
            spp: 1,
            shadows: false,
            parallax: ParallaxOptions::default(),
            background: Vec3::splat(0.02),
        }
    }
}

/// The largest view angle accepted, in degrees.
pub const MAX_VIEW_ANGLE: f64 = 89.99;
/// The largest picture side accepted.
pub const MAX_SIDE: usize = 16384;

impl Scene {
    /// Checks every option.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidOption(m));
        if !(0.0..=MAX_VIEW_ANGLE).contains(&self.view_angle_deg) {
            return bad(format!(
                "--view-angle must be in 0..={MAX_VIEW_ANGLE} degrees, got {}",
                self.view_angle_deg
            ));
        }
        if !self.view_azimuth_deg.is_finite() {
            return bad("--view-azimuth must be finite".into());
        }
        if !(self.fov_deg > 0.0 && self.fov_deg < 170.0) {
            return bad(format!(
                "--fov must be in (0, 170) degrees, got {}",
                self.fov_deg
            ));
        }
        if !(1..=MAX_SIDE).contains(&self.width) || !(1..=MAX_SIDE).contains(&self.height) {
            return bad(format!(
                "--size must be 1 to {MAX_SIDE} pixels per side, got {} x {}",
                self.width, self.height
            ));
        }
        if !(self.tiles.is_finite() && self.tiles > 0.0 && self.tiles <= 1e4) {
            return bad(format!("--tiles must be in (0, 10000], got {}", self.tiles));
        }
        for (name, v) in [
            ("--ambient", self.ambient),
            ("--specular", self.specular),
            ("--shininess", self.shininess),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be a finite number >= 0, got {v}"));
            }
        }
        if !(1..=256).contains(&self.spp) {
            return bad(format!("--spp must be 1 to 256, got {}", self.spp));
        }
        match self.light {
            Light::Directional(d) if direction(d).is_none() => {
                return bad("the light direction has no length".into())
            }
            Light::Point(p) if !p.is_finite() => return bad("--light-point must be finite".into()),
            _ => {}
        }
        self.parallax.validate()
    }
}

/// What a camera ray sees on the surface.
#[derive(Clone, Copy, Debug)]
struct SurfacePoint {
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
struct Camera {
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

fn surface_point(scene: &Scene, camera: &Camera, dir: DVec3) -> Option<SurfacePoint> {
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
fn shade(textures: &Textures, scene: &Scene, sp: &SurfacePoint) -> (Vec3, u32) {
    let v = to_tangent(sp.t, sp.b, sp.n, sp.view);
    let l = to_tangent(sp.t, sp.b, sp.n, light_at(scene, sp.pos));
    let (hit, eye_capped) = parallax::trace_walk(&textures.height, &scene.parallax, sp.uv, v);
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
                shadowed_exact_walk(&textures.height, p.scale, p.bias, start, l);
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
pub fn render(textures: &Textures, scene: &Scene) -> Result<Grid<Vec3>> {
    Ok(render_counted(textures, scene)?.0)
}

/// [`render`], also counting the exact walks (eye rays under [`Method::Exact`], and their shadow
/// rays with [`Scene::shadows`]) that stopped at [`MAX_CELLS`](crate::parallax::MAX_CELLS) cells and so returned
/// the fallback instead of the intersection.
pub fn render_counted(textures: &Textures, scene: &Scene) -> Result<(Grid<Vec3>, u64)> {
    scene.validate()?;
    let camera = Camera::new(scene);
    let (w, h) = (scene.width, scene.height);
    let offsets: Vec<(f64, f64)> = (0..scene.spp).map(halton).collect();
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
                            let (colour, c) = shade(textures, scene, &sp);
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

/// Per-pixel texture-coordinate error of the scene's method against [`Method::Exact`], in texels
/// of the height map, measured on the repeating texture (whole periods apart is no error, see
/// [`texel_distance`]); `None` where no surface is seen.
///
/// Measured at pixel centres only, whatever [`Scene::spp`] (see the module documentation): the
/// error of the ray through each pixel centre, not an average over the anti-aliased picture.
pub fn texcoord_errors(textures: &Textures, scene: &Scene) -> Result<Grid<Option<f32>>> {
    Ok(texcoord_errors_counted(textures, scene)?.0)
}

/// [`texcoord_errors`], also counting the exact reference walks that stopped at
/// [`MAX_CELLS`](crate::parallax::MAX_CELLS) cells (their pixels' errors are then measured against the fallback).
///
/// When the scene's method is itself [`Method::Exact`], the error is 0 by construction (the
/// same deterministic function of the same ray) and no ray is traced: an optimisation only;
/// the agreement of the exact walk with the dense marches is what the tests check.
pub fn texcoord_errors_counted(
    textures: &Textures,
    scene: &Scene,
) -> Result<(Grid<Option<f32>>, u64)> {
    scene.validate()?;
    let camera = Camera::new(scene);
    let (w, h) = (scene.width, scene.height);
    let exact = ParallaxOptions {
        method: Method::Exact,
        ..scene.parallax.clone()
    };
    let (tw, th) = (textures.height.width(), textures.height.height());
    let same = scene.parallax.method == Method::Exact;
    let mut out = vec![None; w * h];
    let capped: u64 = out
        .par_chunks_mut(w)
        .enumerate()
        .map(|(y, row)| {
            let mut capped = 0u64;
            for (x, e) in row.iter_mut().enumerate() {
                let dir = camera.ray(x as f64 + 0.5, y as f64 + 0.5, w, h);
                *e = surface_point(scene, &camera, dir).map(|sp| {
                    if same {
                        return 0.0;
                    }
                    let v = to_tangent(sp.t, sp.b, sp.n, sp.view);
                    let a = parallax::trace(&textures.height, &scene.parallax, sp.uv, v);
                    let (b, c) = parallax::trace_walk(&textures.height, &exact, sp.uv, v);
                    capped += u64::from(c);
                    texel_distance(a.uv, b.uv, tw, th)
                });
            }
            capped
        })
        .sum();
    Ok((Grid::from_vec(w, h, out)?, capped))
}

/// Mean, 95th percentile and maximum of an error map, over the pixels that see the surface.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ErrorStats {
    /// Mean error, texels.
    pub mean: f64,
    /// 95th percentile (nearest rank), texels.
    pub p95: f64,
    /// Maximum, texels.
    pub max: f64,
    /// Pixels that see the surface.
    pub pixels: usize,
}

/// Statistics of an error map; sums run per row, then over rows in order, so they are reproducible.
pub fn error_stats(errors: &Grid<Option<f32>>) -> ErrorStats {
    let mut values: Vec<f32> = errors.data().iter().flatten().copied().collect();
    if values.is_empty() {
        return ErrorStats::default();
    }
    let sum: f64 = (0..errors.height())
        .map(|y| {
            errors
                .row(y)
                .iter()
                .flatten()
                .map(|&e| f64::from(e))
                .sum::<f64>()
        })
        .sum();
    values.sort_by(f32::total_cmp);
    let n = values.len();
    let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1;
    ErrorStats {
        mean: sum / n as f64,
        p95: f64::from(values[rank]),
        max: f64::from(values[n - 1]),
        pixels: n,
    }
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

/// The heat-map colour of `t` in [0, 1]: black, violet, red, orange, pale yellow.
fn heat(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.0, 0.0, 0.0],
        [60.0, 10.0, 140.0],
        [200.0, 30.0, 60.0],
        [250.0, 160.0, 0.0],
        [255.0, 255.0, 200.0],
    ];
    let x = t.clamp(0.0, 1.0) * 4.0;
    let i = (x as usize).min(3);
    let f = x - i as f32;
    let c = |k: usize| (STOPS[i][k] + f * (STOPS[i + 1][k] - STOPS[i][k]) + 0.5) as u8;
    [c(0), c(1), c(2)]
}

/// The lowest error the heat map tells apart from zero, texels.
pub const HEAT_FLOOR: f64 = 0.01;

/// The top of the heat map's scale for a largest error `max`: the next power of ten, at least
/// 10 x [`HEAT_FLOOR`].
pub fn heat_top(max: f64) -> f64 {
    let max = if max.is_finite() { max } else { 1e4 };
    10f64
        .powf(max.max(HEAT_FLOOR * 10.0).log10().ceil())
        .min(1e6)
}

/// A heat map of `errors` (texels) on a logarithmic scale from [`HEAT_FLOOR`] (black; anything
/// below it) to [`heat_top`] of the largest error, one colour band per decade, with a legend strip
/// below: the colour bar labelled at every decade. Pixels without surface are dark grey.
pub fn heat_map(errors: &Grid<Option<f32>>) -> Grid<[u8; 3]> {
    let (w, h) = (errors.width(), errors.height());
    let max = errors
        .data()
        .iter()
        .flatten()
        .fold(0.0f64, |m, &e| m.max(f64::from(e)));
    let top = heat_top(max);
    let decades = (top / HEAT_FLOOR).log10().round().max(1.0);
    let position = |e: f64| ((e.max(HEAT_FLOOR) / HEAT_FLOOR).log10() / decades) as f32;
    let scale = if w >= 320 { 2 } else { 1 };
    let bar = 6 * scale;
    let strip = 4 + bar + 3 + 7 * scale + 4;
    let mut out = Grid::from_fn(w, h + strip, |_, _| [16u8, 16, 16]).expect("non-empty");
    for y in 0..h {
        for x in 0..w {
            out.data_mut()[y * w + x] = match errors.get(x, y) {
                Some(e) => heat(position(f64::from(*e))),
                None => [48, 48, 48],
            };
        }
    }
    let bar_y = h + 4;
    let last = (w.max(2) - 1) as f32;
    for y in bar_y..bar_y + bar {
        for x in 0..w {
            out.data_mut()[y * w + x] = heat(x as f32 / last);
        }
    }
    let text_y = bar_y + bar + 3;
    let white = [235, 235, 235];
    let n = decades as i32;
    let place = |k: i32, label: &str| {
        let x = (k as f32 / decades as f32 * last) as usize;
        let lw = text_width(label, scale);
        (x.saturating_sub(lw / 2).min(w.saturating_sub(lw)), lw)
    };
    // The top label carries the unit: draw it first; the others only where they fit.
    let top_label = format!("{} TEXELS", format_number(top));
    let (top_x, _) = place(n, &top_label);
    draw_text(&mut out, top_x, text_y, &top_label, scale, white);
    let mut next_free = 0;
    for k in 0..n {
        let label = format_number(HEAT_FLOOR * 10f64.powi(k));
        let (x, lw) = place(k, &label);
        if x >= next_free && x + lw + 3 * scale <= top_x {
            draw_text(&mut out, x, text_y, &label, scale, white);
            next_free = x + lw + 3 * scale;
        }
    }
    out
}

fn format_number(x: f64) -> String {
    let s = format!("{x:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// A contact sheet: one cell per (view angle, method), methods in columns, angles in rows, with
/// labels. Each cell is the scene at that angle and method, `cell` pixels square.
pub fn contact_sheet(
    textures: &Textures,
    scene: &Scene,
    methods: &[Method],
    angles_deg: &[f64],
    cell: usize,
) -> Result<(Grid<[u8; 3]>, Vec<SheetCell>)> {
    if methods.is_empty() || angles_deg.is_empty() {
        return Err(Error::InvalidOption(
            "a contact sheet needs at least one method and one view angle".into(),
        ));
    }
    let scale = if cell >= 192 { 2 } else { 1 };
    let gap = 4;
    let left = text_width("00.00 DEG", scale) + 2 * gap;
    let header = 7 * scale + 2 * gap;
    let (cols, rows) = (methods.len(), angles_deg.len());
    let width = left + cols * (cell + gap);
    let height = header + rows * (cell + gap);
    let mut sheet = Grid::from_fn(width, height, |_, _| [16u8, 16, 16])?;
    let white = [235, 235, 235];
    for (c, m) in methods.iter().enumerate() {
        let x = left + c * (cell + gap);
        draw_text(&mut sheet, x + 2, gap, m.name(), scale, white);
    }
    let mut stats = Vec::new();
    for (r, &angle) in angles_deg.iter().enumerate() {
        let y0 = header + r * (cell + gap);
        draw_text(
            &mut sheet,
            gap,
            y0 + cell / 2,
            &format!("{} DEG", format_number(angle)),
            scale,
            white,
        );
        for (c, &method) in methods.iter().enumerate() {
            let cell_scene = Scene {
                view_angle_deg: angle,
                width: cell,
                height: cell,
                parallax: ParallaxOptions {
                    method,
                    ..scene.parallax.clone()
                },
                ..scene.clone()
            };
            let (linear, render_capped) = render_counted(textures, &cell_scene)?;
            let picture = to_srgb8(&linear);
            let (errors, error_capped) = texcoord_errors_counted(textures, &cell_scene)?;
            stats.push(SheetCell {
                method,
                view_angle_deg: angle,
                errors: error_stats(&errors),
                exact_capped_rays: render_capped + error_capped,
            });
            let x0 = left + c * (cell + gap);
            for y in 0..cell {
                let dst = (y0 + y) * width + x0;
                sheet.data_mut()[dst..dst + cell].copy_from_slice(picture.row(y));
            }
        }
    }
    Ok((sheet, stats))
}

/// One cell of a contact sheet and its texture-coordinate error against `exact`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SheetCell {
    /// The method.
    pub method: Method,
    /// The view angle, degrees.
    pub view_angle_deg: f64,
    /// Its error against `exact` (at pixel centres).
    pub errors: ErrorStats,
    /// Exact walks of the cell (picture and error reference) stopped at the cell cap.
    pub exact_capped_rays: u64,
}

/// A 5 x 7 bitmap glyph, one byte per row, bit 4 the leftmost column. Upper case, digits and a
/// little punctuation; lower case is drawn as upper case, anything else as a box.
fn glyph(ch: char) -> [u8; 7] {
    match ch.to_ascii_uppercase() {
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1E],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        ' ' => [0; 7],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

/// Width in pixels of `text` drawn at `scale` (6 columns per character including the gap).
pub fn text_width(text: &str, scale: usize) -> usize {
    (text.chars().count() * 6).saturating_sub(1) * scale
}

/// Draws `text` with the built-in 5 x 7 font, top left at (x, y), each font pixel a
/// `scale` x `scale` block; clipped at the picture's edges.
pub fn draw_text(
    image: &mut Grid<[u8; 3]>,
    x: usize,
    y: usize,
    text: &str,
    scale: usize,
    colour: [u8; 3],
) {
    let (w, h) = (image.width(), image.height());
    for (k, ch) in text.chars().enumerate() {
        let rows = glyph(ch);
        for (gy, bits) in rows.iter().enumerate() {
            for gx in 0..5 {
                if bits & (0x10 >> gx) == 0 {
                    continue;
                }
                for sy in 0..scale {
                    for sx in 0..scale {
                        let px = x + (k * 6 + gx) * scale + sx;
                        let py = y + gy * scale + sy;
                        if px < w && py < h {
                            image.data_mut()[py * w + px] = colour;
                        }
                    }
                }
            }
        }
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
    fn srgb8_rounds_like_the_formula() {
        let values: Vec<Vec3> = (0..=1000).map(|i| Vec3::splat(i as f32 / 1000.0)).collect();
        let grid = Grid::from_vec(values.len(), 1, values.clone()).unwrap();
        let codes = to_srgb8(&grid);
        for (c, v) in codes.data().iter().zip(&values) {
            let want = (linear_to_srgb(v.x) * 255.0).round();
            assert!(
                (f32::from(c[0]) - want).abs() <= 1.0
                    && (c[0] as f32 - linear_to_srgb(v.x) * 255.0).abs() <= 0.5 + 1e-3
            );
        }
    }

    #[test]
    fn glyph_one_has_its_pixel_count() {
        let mut g = Grid::from_fn(5, 7, |_, _| [0u8; 3]).unwrap();
        draw_text(&mut g, 0, 0, "1", 1, [255; 3]);
        // '1' is a stem of 7, a serif of 1 and a foot of 2 more pixels.
        let lit = g.data().iter().filter(|p| p[0] == 255).count();
        assert_eq!(lit, 7 + 1 + 2);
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
