//! The kernel's row machinery: per-worker buffers, a row of normals held as three planes (so
//! normalisation runs as straight-line vector code), and the row encoders that turn it into
//! output texels.

use glam::Vec3;

use super::normal_from_slopes;
use crate::codec::quantize8;
use crate::heights::stencil::RowScratch;

/// Per-worker row buffers of the kernel.
pub(super) struct RowBuffers {
    pub(super) gx: Vec<f32>,
    pub(super) gy: Vec<f32>,
    pub(super) scratch: RowScratch,
    pub(super) normal: NormalRow,
}

impl RowBuffers {
    pub(super) fn new(width: usize) -> RowBuffers {
        RowBuffers {
            gx: vec![0.0; width],
            gy: vec![0.0; width],
            scratch: RowScratch::default(),
            normal: NormalRow {
                x: vec![0.0; width],
                y: vec![0.0; width],
                z: vec![0.0; width],
                fix: Vec::new(),
            },
        }
    }
}

/// One row of normals as three planes, so normalisation runs as straight-line vector code.
pub(super) struct NormalRow {
    pub(super) x: Vec<f32>,
    pub(super) y: Vec<f32>,
    pub(super) z: Vec<f32>,
    /// Texels whose z is being redone by the exact path.
    pub(super) fix: Vec<(usize, f32)>,
}

impl NormalRow {
    /// `normalize(kx gx, ky gy, 1)` for the whole row, exact for every slope.
    #[inline]
    pub(super) fn set_from_slopes(&mut self, kx: f32, ky: f32, gx: &[f32], gy: &[f32]) {
        // Straight-line code over equal-length planes, so it vectorises.
        let n = gx.len();
        let (xs, ys, zs, gy) = (
            &mut self.x[..n],
            &mut self.y[..n],
            &mut self.z[..n],
            &gy[..n],
        );
        for i in 0..n {
            let (a, b) = (kx * gx[i], ky * gy[i]);
            let inv = 1.0 / (a * a + b * b + 1.0).sqrt();
            xs[i] = a * inv;
            ys[i] = b * inv;
            zs[i] = inv;
        }
        // Where the squared length overflowed f32, z came out 0 (or NaN): redo those exactly.
        // The count is a cheap vector pass; the scan runs only at extreme strengths.
        if zs.iter().filter(|&&z| z.is_nan() || z <= 0.0).count() == 0 {
            return;
        }
        for (i, z) in self.z.iter().enumerate() {
            if z.is_nan() || *z <= 0.0 {
                let n = normal_from_slopes(kx * gx[i], ky * gy[i]);
                (self.x[i], self.y[i]) = (n.x, n.y);
                self.fix.push((i, n.z));
            }
        }
        for (i, z) in self.fix.drain(..) {
            self.z[i] = z;
        }
    }
}

/// Turns a row of normals (as planes) into output texels.
pub(super) trait RowEncoder<T>: Sync {
    fn encode_row(&self, row: &NormalRow, out: &mut [T]);
}

/// Any per-texel encoder closure.
pub(super) struct PerTexel<E>(pub(super) E);

impl<T, E: Fn(Vec3) -> T + Sync> RowEncoder<T> for PerTexel<E> {
    #[inline]
    fn encode_row(&self, row: &NormalRow, out: &mut [T]) {
        for (o, ((&x, &y), &z)) in out.iter_mut().zip(row.x.iter().zip(&row.y).zip(&row.z)) {
            *o = (self.0)(Vec3::new(x, y, z));
        }
    }
}

/// 8-bit RGB by planes: quantise blocks of each plane with [`quantize8`] (vector code), then
/// interleave.
pub(super) struct PlanarRgb8;

impl RowEncoder<[u8; 3]> for PlanarRgb8 {
    #[inline]
    fn encode_row(&self, row: &NormalRow, out: &mut [[u8; 3]]) {
        const BLOCK: usize = 64;
        let mut q = [[0u8; BLOCK]; 3];
        for (start, out) in (0..out.len()).step_by(BLOCK).zip(out.chunks_mut(BLOCK)) {
            let n = out.len();
            for (plane, src) in q.iter_mut().zip([&row.x, &row.y, &row.z]) {
                let (plane, src) = (&mut plane[..n], &src[start..start + n]);
                for i in 0..n {
                    plane[i] = quantize8(src[i]);
                }
            }
            for (i, o) in out.iter_mut().enumerate() {
                *o = [q[0][i], q[1][i], q[2][i]];
            }
        }
    }
}

/// The two texels (repeating) and the weight of the second for linear interpolation at texel
/// coordinate `p` along an axis of `n` texels.
#[inline]
pub(super) fn bilinear_taps(p: f64, n: usize) -> (usize, usize, f32) {
    let p = p.rem_euclid(n as f64);
    let i0 = p.floor();
    let t = (p - i0) as f32;
    let i0 = (i0 as usize).min(n - 1);
    (i0, (i0 + 1) % n, t)
}

#[inline]
pub(super) fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + t * (b - a)
}
