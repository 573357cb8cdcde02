//! The TBN transforms: `to_tangent` is the transpose of the basis matrix [t b n] and
//! `from_tangent` the matrix itself, so on an orthonormal basis (either handedness) each undoes
//! the other and the basis vectors map to the axes. A transposed matrix would pass a test on the
//! identity basis; on random bases it cannot, and the tests check that their tolerance is far
//! below the error a transposition makes.

use bumpbake::parallax::{from_tangent, to_tangent};
use bumpbake::Vec3;
use glam::DVec3;

/// splitmix64 (Steele, Lea, Flood 2014): a fixed, reproducible stream.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [-1, 1).
    fn signed(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    fn vector(&mut self) -> DVec3 {
        DVec3::new(self.signed(), self.signed(), self.signed())
    }
}

/// An orthonormal basis (t, b, n) by Gram-Schmidt of two random vectors, in f64, then rounded
/// to f32; n = t x b (right-handed) or -(t x b) (left-handed).
fn random_basis(rng: &mut SplitMix, right_handed: bool) -> [Vec3; 3] {
    loop {
        let (a, c) = (rng.vector(), rng.vector());
        if a.length() < 0.1 {
            continue;
        }
        let t = a.normalize();
        let c = c - c.dot(t) * t;
        if c.length() < 0.1 {
            continue;
        }
        let b = c.normalize();
        let n = if right_handed {
            t.cross(b)
        } else {
            -t.cross(b)
        };
        return [t.as_vec3(), b.as_vec3(), n.as_vec3()];
    }
}

/// The tolerance of every comparison: f32 rounding of the basis and the three-term sums is
/// about 1e-7 per unit of length.
const TOL: f32 = 1e-5;

fn close(a: Vec3, b: Vec3) -> bool {
    (a - b).length() <= TOL
}

/// Frobenius norm of M - M^T for M = [t b n] (columns): how far the basis is from symmetric.
fn asymmetry([t, b, n]: [Vec3; 3]) -> f32 {
    let m = glam::Mat3::from_cols(t, b, n);
    let d = m - m.transpose();
    (d.x_axis.length_squared() + d.y_axis.length_squared() + d.z_axis.length_squared()).sqrt()
}

#[test]
fn to_and_from_tangent_invert_each_other_on_random_orthonormal_bases() {
    let mut rng = SplitMix(0x7B4E_5EED);
    let mut bases = 0;
    for right_handed in [true, false] {
        for _ in 0..500 {
            let [t, b, n] = random_basis(&mut rng, right_handed);
            // The construction is what it says (in f32).
            assert!(
                (t.cross(b).dot(n) - if right_handed { 1.0 } else { -1.0 }).abs() < 1e-5,
                "handedness"
            );
            // The basis vectors are the tangent-space axes, and back.
            for (axis, v) in [(Vec3::X, t), (Vec3::Y, b), (Vec3::Z, n)] {
                let got = to_tangent(t, b, n, v);
                assert!(close(got, axis), "{v} -> {got}, not {axis}");
                let back = from_tangent(t, b, n, axis);
                assert!(close(back, v), "{axis} -> {back}, not {v}");
            }
            for _ in 0..10 {
                let w = rng.vector().as_vec3();
                let round = from_tangent(t, b, n, to_tangent(t, b, n, w));
                assert!(close(round, w), "world {w} -> {round}");
                let round = to_tangent(t, b, n, from_tangent(t, b, n, w));
                assert!(close(round, w), "tangent {w} -> {round}");
                // A rotation or reflection keeps lengths.
                assert!((to_tangent(t, b, n, w).length() - w.length()).abs() <= TOL);
            }
            bases += 1;
        }
    }
    assert_eq!(bases, 1000);
}

#[test]
fn a_transposed_tbn_is_caught_by_the_tolerance() {
    // The bug to catch: to_tangent written as M w (= from_tangent) instead of M^T w. With
    // A = M - M^T, the transposed answer for the basis vector e_i is off by |A e_i|; since t, b,
    // n span space, max_i |A e_i| >= |A|_F / sqrt(3). So on any basis with |A|_F > 0.1 some axis
    // check is off by at least 0.057: over 5000 times the tolerance.
    let transposed = |t: Vec3, b: Vec3, n: Vec3, w: Vec3| from_tangent(t, b, n, w);
    let mut rng = SplitMix(0xBAD_7AB5);
    let mut separated = 0;
    let total = 1000;
    for k in 0..total {
        let basis @ [t, b, n] = random_basis(&mut rng, k % 2 == 0);
        let s = asymmetry(basis);
        let worst = [(Vec3::X, t), (Vec3::Y, b), (Vec3::Z, n)]
            .into_iter()
            .map(|(axis, v)| (transposed(t, b, n, v) - axis).length())
            .fold(0.0f32, f32::max);
        // The bound above, checked: the transposition's error is at least |A|_F / sqrt(3).
        assert!(
            worst >= s / 3f32.sqrt() - 1e-5,
            "basis {k}: {worst} < {s} / sqrt 3"
        );
        if s > 0.1 {
            assert!(worst > 1000.0 * TOL, "basis {k}: {worst}");
            separated += 1;
        }
    }
    // Random bases are almost never nearly symmetric, so the check covers nearly all of them.
    assert!(separated >= total * 95 / 100, "only {separated} of {total}");

    // A quarter turn about +Z (t = +Y, b = -X, n = +Z), worked by hand: world +X is along -b,
    // so its tangent coordinates are (0, -1, 0); the transpose would say (0, 1, 0).
    let (t, b, n) = (Vec3::Y, -Vec3::X, Vec3::Z);
    assert_eq!(to_tangent(t, b, n, Vec3::X), Vec3::new(0.0, -1.0, 0.0));
    assert_eq!(transposed(t, b, n, Vec3::X), Vec3::new(0.0, 1.0, 0.0));
    assert_eq!(from_tangent(t, b, n, Vec3::new(0.0, -1.0, 0.0)), Vec3::X);
}
