//! Weight functions and the lattice constants derived from them.

use serde::{Deserialize, Serialize};
use silt_math::Real;
use std::fmt::Debug;

/// An MPS weight function `w(r)`, zero for `r ≥ r_e`. A value type carrying its influence radius.
pub trait Weight: Copy + Send + Sync + Debug {
    /// Influence radius `r_e` [m].
    fn influence_radius(&self) -> Real;
    /// `w(r)` for `r > 0` (dimensionless). Callers never pass `r = 0`.
    fn weight(&self, distance: Real) -> Real;
    /// `dw/dr` [1/m] for `r > 0`; zero for `r ≥ r_e`.
    fn derivative(&self, distance: Real) -> Real;
    /// `(w(r), w'(r)/r)` from `r` and `1/r²` (a loop that needs both and `1/r²` anyway spends
    /// one division per pair instead of three).
    #[inline]
    fn weight_and_slope(&self, distance: Real, inverse_square: Real) -> (Real, Real) {
        let _ = inverse_square;
        (self.weight(distance), self.derivative(distance) / distance)
    }
    /// `(w(r), w'(r)/r)` with `w` to the bit [`weight`](Self::weight)'s, in as few divisions as
    /// the kernel allows (a loop that sums `w` where another sums it through `weight` keeps
    /// their bits; the slope is to round-off).
    #[inline]
    fn weight_and_slope_at(&self, distance: Real) -> (Real, Real) {
        (self.weight(distance), self.derivative(distance) / distance)
    }
}

/// The classic MPS weight `w(r) = r_e/r − 1` for `0 < r < r_e`.
///
/// # References
/// Koshizuka, S. & Oka, Y. (1996). Moving-particle semi-implicit method for fragmentation of
/// incompressible fluid. Nuclear Science and Engineering 123, 421–434. doi:10.13182/NSE96-A24205
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Koshizuka1996 {
    /// Influence radius `r_e` [m].
    pub influence_radius: Real,
}

impl Weight for Koshizuka1996 {
    #[inline]
    fn influence_radius(&self) -> Real {
        self.influence_radius
    }
    #[inline]
    fn weight(&self, r: Real) -> Real {
        if r < self.influence_radius { self.influence_radius / r - 1.0 } else { 0.0 }
    }
    #[inline]
    fn derivative(&self, r: Real) -> Real {
        if r < self.influence_radius { -self.influence_radius / (r * r) } else { 0.0 }
    }
    #[inline]
    fn weight_and_slope(&self, r: Real, inverse_square: Real) -> (Real, Real) {
        if r < self.influence_radius {
            let inverse = r * inverse_square;
            (self.influence_radius * inverse - 1.0, -self.influence_radius * inverse * inverse_square)
        } else {
            (0.0, 0.0)
        }
    }
    /// One division: with `q = r_e/r`, `w = q − 1` and `w'/r = −r_e/r³ = −q³/r_e²` (the
    /// reciprocal of `r_e²` is the same for every pair of a loop).
    #[inline]
    fn weight_and_slope_at(&self, r: Real) -> (Real, Real) {
        if r < self.influence_radius {
            let q = self.influence_radius / r;
            let inverse_radius_squared = 1.0 / (self.influence_radius * self.influence_radius);
            (q - 1.0, -(q * q * q) * inverse_radius_squared)
        } else {
            (0.0, 0.0)
        }
    }
}

/// A smooth polynomial weight, the Wendland C2 function `w(q) = (1 − q)⁴ (1 + 4q)`, `q = r/r_e`.
/// Unlike [`Koshizuka1996`] it is finite at `r = 0` and has zero slope at `r_e`.
/// MPS needs no normalisation: every operator divides by `n0` of the same kernel.
///
/// # References
/// Wendland, H. (1995). Piecewise polynomial, positive definite and compactly supported radial
/// functions of minimal degree. Advances in Computational Mathematics 4, 389–396.
/// doi:10.1007/BF02123482
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wendland1995 {
    /// Influence radius `r_e` [m].
    pub influence_radius: Real,
}

impl Weight for Wendland1995 {
    #[inline]
    fn influence_radius(&self) -> Real {
        self.influence_radius
    }
    #[inline]
    fn weight(&self, r: Real) -> Real {
        let q = r / self.influence_radius;
        if q < 1.0 {
            let a = 1.0 - q;
            let a2 = a * a;
            a2 * a2 * (1.0 + 4.0 * q)
        } else {
            0.0
        }
    }
    #[inline]
    fn derivative(&self, r: Real) -> Real {
        let q = r / self.influence_radius;
        if q < 1.0 {
            let a = 1.0 - q;
            -20.0 * q * a * a * a / self.influence_radius
        } else {
            0.0
        }
    }
}

/// The kernels a scene can choose, by name. Implements [`Weight`] by dispatch.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Kernel {
    /// [`Koshizuka1996`], `r_e/r − 1`.
    Koshizuka1996,
    /// [`Wendland1995`], `(1 − q)⁴ (1 + 4q)`.
    Wendland1995,
}

/// A [`Kernel`] choice with its radius: the weight the solver uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KernelWeight {
    /// See [`Koshizuka1996`].
    Koshizuka1996(Koshizuka1996),
    /// See [`Wendland1995`].
    Wendland1995(Wendland1995),
}

impl Kernel {
    /// This kernel with influence radius `r_e` [m].
    pub fn with_radius(self, influence_radius: Real) -> KernelWeight {
        match self {
            Kernel::Koshizuka1996 => KernelWeight::Koshizuka1996(Koshizuka1996 { influence_radius }),
            Kernel::Wendland1995 => KernelWeight::Wendland1995(Wendland1995 { influence_radius }),
        }
    }
}

impl Weight for KernelWeight {
    #[inline]
    fn influence_radius(&self) -> Real {
        match self {
            KernelWeight::Koshizuka1996(w) => w.influence_radius,
            KernelWeight::Wendland1995(w) => w.influence_radius,
        }
    }
    #[inline]
    fn weight(&self, r: Real) -> Real {
        match self {
            KernelWeight::Koshizuka1996(w) => w.weight(r),
            KernelWeight::Wendland1995(w) => w.weight(r),
        }
    }
    #[inline]
    fn derivative(&self, r: Real) -> Real {
        match self {
            KernelWeight::Koshizuka1996(w) => w.derivative(r),
            KernelWeight::Wendland1995(w) => w.derivative(r),
        }
    }
    #[inline]
    fn weight_and_slope(&self, r: Real, inverse_square: Real) -> (Real, Real) {
        match self {
            KernelWeight::Koshizuka1996(w) => w.weight_and_slope(r, inverse_square),
            KernelWeight::Wendland1995(w) => w.weight_and_slope(r, inverse_square),
        }
    }
    #[inline]
    fn weight_and_slope_at(&self, r: Real) -> (Real, Real) {
        match self {
            KernelWeight::Koshizuka1996(w) => w.weight_and_slope_at(r),
            KernelWeight::Wendland1995(w) => w.weight_and_slope_at(r),
        }
    }
}

/// Constants of the MPS operators for one kernel and lattice spacing (METHOD.md §2), computed on a
/// perfect square lattice: `n0 = Σ_{j≠0} w(r_j)`, `λ = Σ r_j² w(r_j) / Σ w(r_j)`, and for the
/// energy-conserving gradient `s0 = Σ r_j |w'(r_j)|`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Reference {
    /// Initial particle spacing `l0` [m].
    pub particle_spacing: Real,
    /// Influence radius `r_e` [m].
    pub influence_radius: Real,
    /// Number density of an interior lattice particle (dimensionless).
    pub n0: Real,
    /// Laplacian constant `λ` [m²].
    pub lambda: Real,
    /// Gradient constant `s0 = Σ r |w'(r)|` of the conservative gradient (dimensionless).
    pub s0: Real,
}

impl Reference {
    /// Sums the weight over the square lattice of spacing `particle_spacing` around one site.
    pub fn from_lattice<W: Weight>(weight: &W, particle_spacing: Real) -> Reference {
        let r_e = weight.influence_radius();
        let reach = (r_e / particle_spacing).ceil() as i64 + 1;
        let (mut n0, mut r2w, mut s0) = (0.0, 0.0, 0.0);
        for i in -reach..=reach {
            for j in -reach..=reach {
                if i == 0 && j == 0 {
                    continue;
                }
                let r = particle_spacing * ((i * i + j * j) as Real).sqrt();
                let w = weight.weight(r);
                n0 += w;
                r2w += r * r * w;
                s0 -= r * weight.derivative(r);
            }
        }
        Reference { particle_spacing, influence_radius: r_e, n0, lambda: r2w / n0, s0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_kernel<W: Weight>(w: W) {
        let r_e = w.influence_radius();
        assert_eq!(w.weight(r_e), 0.0);
        assert_eq!(w.weight(1.5 * r_e), 0.0);
        let mut previous = Real::INFINITY;
        for k in 1..100 {
            let r = r_e * k as Real / 100.0;
            let value = w.weight(r);
            assert!(value > 0.0, "w({r}) = {value} must be positive inside the support");
            assert!(value < previous, "w must decrease");
            previous = value;
            let h = 1e-7 * r_e;
            let numeric = (w.weight(r + h) - w.weight(r - h)) / (2.0 * h);
            let tol = 1e-5 * numeric.abs().max(1.0 / r_e);
            assert!((w.derivative(r) - numeric).abs() < tol, "w'({r}) = {} vs {numeric}", w.derivative(r));
            let (value_too, slope) = w.weight_and_slope(r, 1.0 / (r * r));
            let exact_slope = w.derivative(r) / r;
            // Near r_e, r_e/r − 1 cancels: the error is that of r_e/r, about 1.
            assert!((value_too - value).abs() <= 1e-14 * (1.0 + value), "w({r}): {value_too} vs {value}");
            assert!((slope - exact_slope).abs() <= 1e-14 * exact_slope.abs(), "w'/r at {r}: {slope} vs {exact_slope}");
        }
        assert_eq!(w.weight_and_slope(r_e, 1.0 / (r_e * r_e)), (0.0, 0.0));
        for k in 1..100 {
            let r = r_e * k as Real / 100.0;
            let (value, slope) = w.weight_and_slope_at(r);
            let exact_slope = w.derivative(r) / r;
            assert_eq!(value.to_bits(), w.weight(r).to_bits(), "w({r}) from weight_and_slope_at");
            assert!((slope - exact_slope).abs() <= 1e-14 * exact_slope.abs(), "w'/r at {r}: {slope} vs {exact_slope}");
        }
        assert_eq!(w.weight_and_slope_at(r_e), (0.0, 0.0));
        // n0 and λ against an independent sum over a larger window.
        let l0 = 0.01;
        let reference = Reference::from_lattice(&w, l0);
        let (mut n0, mut r2w) = (0.0, 0.0);
        for i in -20i32..=20 {
            for j in -20i32..=20 {
                let r = l0 * ((i * i + j * j) as Real).sqrt();
                if r > 0.0 {
                    n0 += w.weight(r);
                    r2w += r * r * w.weight(r);
                }
            }
        }
        assert!((reference.n0 - n0).abs() < 1e-12 * n0);
        assert!((reference.lambda - r2w / n0).abs() < 1e-12 * reference.lambda);
    }

    #[test]
    fn kernels_are_positive_decreasing_and_compact() {
        for ratio in [2.1, 3.1, 4.0] {
            check_kernel(Koshizuka1996 { influence_radius: ratio * 0.01 });
            check_kernel(Wendland1995 { influence_radius: ratio * 0.01 });
            check_kernel(Kernel::Koshizuka1996.with_radius(ratio * 0.01));
            check_kernel(Kernel::Wendland1995.with_radius(ratio * 0.01));
        }
    }

    #[test]
    fn koshizuka_n0_at_2_1_by_hand() {
        // 4 neighbours at l0, 4 at √2 l0, 4 at 2 l0 lie inside r_e = 2.1 l0.
        let l0 = 0.02;
        let r = Reference::from_lattice(&Koshizuka1996 { influence_radius: 2.1 * l0 }, l0);
        let expected = 4.0 * (2.1 - 1.0) + 4.0 * (2.1 / 2f64.sqrt() - 1.0) + 4.0 * (2.1 / 2.0 - 1.0);
        assert!((r.n0 - expected).abs() < 1e-12);
    }
}
