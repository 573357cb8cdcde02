//! A row-major 2-D array of texels: the in-memory form of every map bumpbake handles.

use crate::error::{Error, Result};

/// A `width` x `height` grid of texels in row-major order; row 0 is the top of the picture
/// (conventions.md, "Axes and signs").
#[derive(Clone, Debug, PartialEq)]
pub struct Grid<T> {
    width: usize,
    height: usize,
    data: Vec<T>,
}

impl<T> Grid<T> {
    /// Wraps `data` as a `width` x `height` grid. Fails on a zero size or a length that does not match.
    pub fn from_vec(width: usize, height: usize, data: Vec<T>) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::InvalidOption(format!(
                "a map must have at least one texel, got {width} x {height}"
            )));
        }
        let expected = width.checked_mul(height).ok_or_else(|| {
            Error::InvalidOption(format!("map size {width} x {height} overflows"))
        })?;
        if data.len() != expected {
            return Err(Error::InvalidOption(format!(
                "{} values given for a {width} x {height} map",
                data.len()
            )));
        }
        Ok(Grid {
            width,
            height,
            data,
        })
    }

    /// Builds a grid by calling `f(x, y)` for every texel, in raster order.
    pub fn from_fn(
        width: usize,
        height: usize,
        mut f: impl FnMut(usize, usize) -> T,
    ) -> Result<Self> {
        let mut data = Vec::with_capacity(width.saturating_mul(height));
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Self::from_vec(width, height, data)
    }

    /// Width in texels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in texels.
    pub fn height(&self) -> usize {
        self.height
    }
    /// All texels, row-major.
    pub fn data(&self) -> &[T] {
        &self.data
    }
    /// All texels, row-major, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }
    /// Consumes the grid, giving its texels.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }
    /// Row `y` (0 = top).
    pub fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
    /// The texel at column `x`, row `y`.
    pub fn get(&self, x: usize, y: usize) -> &T {
        &self.data[y * self.width + x]
    }
    /// Applies `f` to every texel.
    pub fn map<U>(&self, f: impl Fn(&T) -> U) -> Grid<U> {
        Grid {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(f).collect(),
        }
    }
}

/// A height field: h in [0, 1] for integer sources, any finite value for float sources.
pub type HeightMap = Grid<f32>;
