//! bumpbake: bakes textures for bump mapping.
//!
//! The kernel library behind the `bumpbake` command. Kernels are pure functions over in-memory
//! grids; file I/O lives in [`io`]; the command-line tool only parses options and calls these.
//!
//! - [`height_to_normals`]: height map to normal map by finite differences ([`Filter`]).
//! - [`procedural`]: analytic bump patterns with exact gradients (`bumpbake procedural`).
//! - [`codec`]: normals as colours, `c = (n + 1) / 2` and back; [`Quantize`] round or best fit.
//! - [`check_map`]: validates a stored normal map ([`CheckReport`]).
//! - [`trace`] and [`exact`]: the parallax family and its exact reference ([`Method`]).
//! - [`render`]: a lit, parallax-corrected preview of a texture set ([`Scene`], [`Textures`]).
//!
//! Conventions (axes, signs, units) are documented in the README and pinned by tests.

mod check;
mod error;
mod grid;
mod normals;
mod stencil;

pub mod codec;
pub mod io;
pub mod parallax;
pub mod preview;
pub mod procedural;

pub use check::{check_map, Check, CheckOptions, CheckReport, FlatColour};
pub use codec::{
    encode_normal_image, encode_normal_image_with, Bits, Channels, Convention, Defects, MapOptions,
    MapReader, NormalSource, OnDegenerate, Quantize, Storage,
};
pub use error::{format_coords, Error, Result};
pub use glam::Vec3;
pub use grid::{Grid, HeightMap};
pub use normals::{
    check_finite_heights, height_to_normals, height_to_normals_rgb8, normal_from_slopes,
    write_normal_png_rgb8, HeightToNormals, NormalOptions,
};
pub use parallax::{exact, trace, HeightField, Method, ParallaxOptions};
pub use preview::{render, Scene, Textures};
pub use procedural::{Pattern, PatternNormals, PatternOptions};
pub use stencil::{EdgeMode, Filter, Pair, Stencil};
