//! Operators that stay consistent on disordered arrangements.
//!
//! The plain MPS gradient and Laplacian (METHOD.md §2) divide by the lattice constants `n0` and
//! `λ`, so they are exact for linear (gradient) and quadratic (Laplacian) fields only where the
//! neighbours sit on a regular lattice. Once particles disorder, their errors stop shrinking with
//! l0: the Laplacian's even grows as 1/l0. The operators here fit the field to the neighbours
//! actually present:
//! - [`gradient_corrected`]: the first-order corrective matrix (Randles & Libersky 1996; Bonet &
//!   Lok 1999; in MPS, Khayyer & Gotoh 2011), exact for linear fields on any arrangement whose
//!   neighbours span the plane;
//! - [`laplacian_least_squares`]: the second-order least-squares fit of LSMPS (Tamai &
//!   Koshizuka 2014, type A), exact for quadratic fields on any arrangement with five
//!   independent neighbours.
//!
//! Both fall back to the plain operator where the neighbours do not determine the fit (a
//! particle with too few or collinear neighbours, at a splash).
//!
//! # References
//! Tamai, T. & Koshizuka, S. (2014). Least squares moving particle semi-implicit method.
//! Comput. Part. Mech. 1, 277–305. doi:10.1007/s40571-014-0019-9
//! Khayyer, A. & Gotoh, H. (2011). Enhancement of stability and accuracy of the moving particle
//! semi-implicit method. J. Comput. Phys. 230, 3093–3118. doi:10.1016/j.jcp.2011.01.009

use crate::Weight;
use crate::operators::{Stencil, rows};
use nalgebra::{SMatrix, SVector};
use silt_math::{DIM_REAL, Real, Vec2};

/// The first-order corrective matrix `M_i = Σ_j x_ij ⊗ x_ij w_ij / r²` as it is summed over a
/// particle's neighbours ([`Moments::add`]), and its inverse: the building block of the
/// corrected operators, for a caller's own single pass over the neighbours.
#[derive(Clone, Copy, Debug, Default)]
pub struct Moments {
    xx: Real,
    xy: Real,
    yy: Real,
}

impl Moments {
    /// Adds a pair `x_ij` with weight `c = w/r²`.
    #[inline(always)]
    pub fn add(&mut self, x_ij: Vec2, c: Real) {
        self.xx += x_ij.x * x_ij.x * c;
        self.xy += x_ij.x * x_ij.y * c;
        self.yy += x_ij.y * x_ij.y * c;
    }

    /// `M⁻¹` as `(xx, xy, yy)`, or `None` where `det M` is below 1e-3 of its lattice value
    /// `n0²/4` (the neighbours do not span the plane).
    #[inline(always)]
    pub fn inverse(&self, n0: Real) -> Option<(Real, Real, Real)> {
        let lattice_det = 0.25 * n0 * n0;
        let det = self.xx * self.yy - self.xy * self.xy;
        if det < 1e-3 * lattice_det { None } else { Some((self.yy / det, -self.xy / det, self.xx / det)) }
    }
}

/// The corrected velocity gradient `∇u_i = G_i M_i⁻¹` as it is summed over a particle's
/// neighbours, `G_i = Σ_j u_ij ⊗ x_ij w_ij / r²` (`u_ij = u_j − u_i`), with `M_i` its
/// [`Moments`]: exact for linear velocity fields on any arrangement.
#[derive(Clone, Copy, Debug, Default)]
pub struct VelocityGradient {
    moments: Moments,
    /// `G_ab = Σ u_a x_b w/r²`, as (xx, xy, yx, yy).
    sums: [Real; 4],
}

impl VelocityGradient {
    /// Adds a pair: separation `x_ij`, velocity difference `u_ij`, weight `c = w/r²`.
    #[inline(always)]
    pub fn add(&mut self, x_ij: Vec2, u_ij: Vec2, c: Real) {
        self.moments.add(x_ij, c);
        self.sums[0] += u_ij.x * x_ij.x * c;
        self.sums[1] += u_ij.x * x_ij.y * c;
        self.sums[2] += u_ij.y * x_ij.x * c;
        self.sums[3] += u_ij.y * x_ij.y * c;
    }

    /// `G` as (xx, xy, yx, yy): on a full lattice `(d/n0) G` is the plain MPS velocity gradient.
    #[inline(always)]
    pub fn sums(&self) -> [Real; 4] {
        self.sums
    }

    /// `∇u = G M⁻¹` as `[[∂u/∂x, ∂u/∂y], [∂v/∂x, ∂v/∂y]]`, or `None` where `M` is nearly singular
    /// (see [`Moments::inverse`]).
    #[inline(always)]
    pub fn corrected(&self, n0: Real) -> Option<[[Real; 2]; 2]> {
        // M⁻¹ = [myy −mxy; −mxy mxx]/det; ∇u = G M⁻¹ (rows a: ∂u_a/∂x_b).
        let (ixx, ixy, iyy) = self.moments.inverse(n0)?;
        let [gxx, gxy, gyx, gyy] = self.sums;
        Some([[gxx * ixx + gxy * ixy, gxx * ixy + gxy * iyy], [gyx * ixx + gyy * ixy, gyx * ixy + gyy * iyy]])
    }
}

/// Corrected gradient `⟨∇φ⟩_i = M_i⁻¹ Σ_j (φ_j − φ_i) x_ij w_ij / r²`, with
/// `M_i = Σ_j x_ij ⊗ x_ij w_ij / r²`: exact for any linear field whatever the arrangement, and
/// the plain MPS gradient ([`crate::gradient`]) on a full lattice, where `M_i = (n0/d) I`. Where
/// `M_i` is nearly singular (see [`Moments::inverse`]), the plain gradient. One pass over the
/// neighbours.
pub fn gradient_corrected<W: Weight>(stencil: &Stencil<'_, W>, field: &[Real], out: &mut [Vec2]) {
    rows(out, |i| corrected_gradient_at(stencil, field, i, |_| true));
}

/// Row `i` of [`gradient_corrected`] over the neighbours `j` with `member(j)`.
#[inline]
pub(crate) fn corrected_gradient_at<W: Weight>(
    stencil: &Stencil<'_, W>,
    field: &[Real],
    i: usize,
    member: impl Fn(usize) -> bool,
) -> Vec2 {
    let n0 = stencil.reference.n0;
    let mut moments = Moments::default();
    let mut sum = Vec2::zeros();
    stencil.for_each_pair(i, |j, x_ij, r2, w| {
        if member(j) {
            let c = w / r2;
            moments.add(x_ij, c);
            sum += x_ij * ((field[j] - field[i]) * c);
        }
    });
    match moments.inverse(n0) {
        Some((xx, xy, yy)) => Vec2::new(xx * sum.x + xy * sum.y, xy * sum.x + yy * sum.y),
        None => sum * (DIM_REAL / n0),
    }
}

/// A velocity gradient `[[∂u/∂x, ∂u/∂y], [∂v/∂x, ∂v/∂y]]` [1/s].
pub type VelocityGradientTensor = [[Real; 2]; 2];

/// The full corrected velocity gradient of every particle (see [`VelocityGradient`]), where
/// `M_i` is nearly singular the plain `(d/n0) G`. Its symmetric part is
/// [`crate::strain_rate_corrected`] (to rounding where the plain form is taken).
pub fn velocity_gradient_corrected<W: Weight>(
    stencil: &Stencil<'_, W>,
    velocity: &[Vec2],
    out: &mut [VelocityGradientTensor],
) {
    let n0 = stencil.reference.n0;
    rows(out, |i| {
        velocity_gradient_at(stencil, velocity, i).unwrap_or_else(|[gxx, gxy, gyx, gyy]| {
            let plain = DIM_REAL / n0;
            [[gxx * plain, gxy * plain], [gyx * plain, gyy * plain]]
        })
    });
}

/// Row `i` of the corrected velocity gradient, or where `M_i` is nearly singular the sums `G`
/// (xx, xy, yx, yy) for the caller's plain form: the one pass over the neighbours that
/// [`velocity_gradient_corrected`] and [`crate::strain_rate_corrected`] share.
#[inline]
pub(crate) fn velocity_gradient_at<W: Weight>(
    stencil: &Stencil<'_, W>,
    velocity: &[Vec2],
    i: usize,
) -> Result<VelocityGradientTensor, [Real; 4]> {
    let u_i = velocity[i];
    let mut gradient = VelocityGradient::default();
    stencil.for_each_pair(i, |j, x_ij, r2, w| gradient.add(x_ij, velocity[j] - u_i, w / r2));
    gradient.corrected(stencil.reference.n0).ok_or_else(|| gradient.sums())
}

/// The strain-rate norm `‖E‖ = sqrt(½ E:E)` of a pair `(i, j)` at its midpoint, from the
/// particles' velocity gradients `L_i`, `L_j` and the pair's own velocity difference
/// `u_ij = u_j − u_i` over its separation `x_ij`: the mean gradient `L̄ = (L_i + L_j)/2` with
/// its derivative along the pair replaced by the pair's difference quotient,
/// `L_ij = L̄ + (u_ij − L̄ x_ij) ⊗ x_ij / r²`, so that `L_ij x_ij = u_ij`.
///
/// A particle's gradient is a fit over its whole neighbourhood: beside a yield surface it takes
/// the shear of the rows on the far side, and the harmonic mean of two such particles'
/// viscosities gives a rigid plug's pairs the viscosity of the sheared layer. The pair's own
/// difference is what the viscous term acts on. In a linear field `u_ij = L̄ x_ij` and
/// `L_ij = L̄` (consistent on any arrangement); the correction is bounded by `|u_ij|/r + |L̄|`
/// (no division by a small quantity). Symmetric in `i` and `j`.
#[inline]
pub fn pair_strain_rate(
    gradient_i: &VelocityGradientTensor,
    gradient_j: &VelocityGradientTensor,
    x_ij: Vec2,
    u_ij: Vec2,
) -> Real {
    let l = |a: usize, b: usize| 0.5 * (gradient_i[a][b] + gradient_j[a][b]);
    let (l00, l01, l10, l11) = (l(0, 0), l(0, 1), l(1, 0), l(1, 1));
    let excess = (u_ij - Vec2::new(l00 * x_ij.x + l01 * x_ij.y, l10 * x_ij.x + l11 * x_ij.y)) / x_ij.norm_squared();
    let (xx, yy) = (l00 + excess.x * x_ij.x, l11 + excess.y * x_ij.y);
    let xy = 0.5 * (l01 + l10 + excess.x * x_ij.y + excess.y * x_ij.x);
    (0.5 * (xx * xx + yy * yy + 2.0 * xy * xy)).sqrt()
}

/// Terms of the second-order Taylor polynomial in the scaled separation `q = x_ij / r_e`:
/// `(q_x, q_y, q_x², q_x q_y, q_y²)`.
type Basis = SVector<Real, 5>;

/// Smallest ratio of the least to the largest pivot² of the moment matrix's Cholesky factor for
/// which the fit is trusted: below it the neighbours nearly fail to determine a quadratic.
const MIN_PIVOT_RATIO: Real = 1e-8;

/// Least-squares Laplacian (LSMPS, Tamai & Koshizuka 2014): the weighted least-squares fit of
/// `φ_j − φ_i ≈ a · p(x_ij / r_e)` over the neighbours, with `p = (q_x, q_y, q_x², q_x q_y,
/// q_y²)` and the kernel as weight, gives `⟨∇²φ⟩_i = 2 (a_3 + a_5) / r_e²`. Exact for quadratic
/// fields on any arrangement whose neighbours determine the fit; where they do not (fewer than
/// five independent neighbours, judged by the pivots of the 5 × 5 moment matrix), the plain MPS
/// Laplacian ([`crate::laplacian`]). One pass over the neighbours and a 5 × 5 Cholesky solve
/// per particle, on the stack.
pub fn laplacian_least_squares<W: Weight>(stencil: &Stencil<'_, W>, field: &[Real], out: &mut [Real]) {
    let r_e = stencil.weight.influence_radius();
    let plain = 2.0 * DIM_REAL / (stencil.reference.lambda * stencil.reference.n0);
    rows(out, |i| {
        let mut moments = SMatrix::<Real, 5, 5>::zeros();
        let mut rhs = Basis::zeros();
        let mut plain_sum = 0.0;
        stencil.for_each_pair(i, |j, x_ij, _, w| {
            let q = x_ij / r_e;
            let p = Basis::new(q.x, q.y, q.x * q.x, q.x * q.y, q.y * q.y);
            let difference = field[j] - field[i];
            moments.ger(w, &p, &p, 1.0);
            rhs.axpy(w * difference, &p, 1.0);
            plain_sum += difference * w;
        });
        let Some(cholesky) = moments.cholesky() else { return plain_sum * plain };
        let pivots = cholesky.l_dirty().diagonal();
        let (least, largest) = (pivots.min(), pivots.max());
        // Written negated so that a NaN pivot also falls back to the plain operator.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(least * least >= MIN_PIVOT_RATIO * largest * largest) {
            return plain_sum * plain;
        }
        let a = cholesky.solve(&rhs);
        2.0 * (a[2] + a[4]) / (r_e * r_e)
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Kernel, KernelWeight, Reference, gradient, laplacian};
    use silt_math::vec2;
    use silt_particles::{NeighbourList, NeighbourSearch};

    /// A square lattice of spacing `spacing` over the unit square with every site moved by up to
    /// `jitter` spacings in each direction (a fixed pseudo-random sequence), its neighbour list,
    /// and the sites whose whole support lies inside the square.
    struct Arrangement {
        positions: Vec<Vec2>,
        interior: Vec<usize>,
        list: NeighbourList,
        spacing: Real,
    }

    fn arrangement(spacing: Real, jitter: Real, radius: Real) -> Arrangement {
        let m = (1.0 / spacing).round() as usize;
        let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut uniform = move || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as Real / (1u64 << 53) as Real
        };
        let mut positions = Vec::with_capacity(m * m);
        for j in 0..m {
            for i in 0..m {
                let dx = (2.0 * uniform() - 1.0) * jitter * spacing;
                let dy = (2.0 * uniform() - 1.0) * jitter * spacing;
                positions.push(vec2((i as Real + 0.5) * spacing + dx, (j as Real + 0.5) * spacing + dy));
            }
        }
        let margin = radius + spacing;
        let interior = (0..positions.len())
            .filter(|&k| {
                let x = positions[k];
                x.x > margin && x.y > margin && x.x < 1.0 - margin && x.y < 1.0 - margin
            })
            .collect();
        let mut search = NeighbourSearch::new(vec2(-spacing, -spacing), vec2(1.0 + spacing, 1.0 + spacing), radius);
        let mut list = NeighbourList::new();
        search.build(&positions, &mut list);
        Arrangement { positions, interior, list, spacing }
    }

    fn stencil(a: &Arrangement, w: KernelWeight) -> Stencil<'_, KernelWeight> {
        Stencil {
            neighbours: &a.list,
            positions: &a.positions,
            weight: w,
            reference: Reference::from_lattice(&w, a.spacing),
        }
    }

    fn kernels(spacing: Real) -> [KernelWeight; 2] {
        [Kernel::Koshizuka1996.with_radius(3.1 * spacing), Kernel::Wendland1995.with_radius(3.1 * spacing)]
    }

    /// Largest error of `approx` against `exact` over the interior, relative to the largest exact
    /// value there (`distance(u, v)` between two values, `zero` the null value).
    fn max_rel_error<T: Copy>(
        a: &Arrangement,
        approx: &[T],
        exact: impl Fn(Vec2) -> T,
        distance: impl Fn(&T, &T) -> Real,
        zero: T,
    ) -> Real {
        let scale = a.interior.iter().map(|&i| distance(&exact(a.positions[i]), &zero)).fold(0.0, Real::max);
        a.interior.iter().map(|&i| distance(&approx[i], &exact(a.positions[i]))).fold(0.0, Real::max) / scale
    }

    const JITTER: Real = 0.2;

    #[test]
    fn corrected_gradient_is_exact_for_linear_fields_on_a_disordered_arrangement() {
        let slope = vec2(2.5, -1.25);
        for w in kernels(0.02) {
            let a = arrangement(0.02, JITTER, w.influence_radius());
            let f: Vec<Real> = a.positions.iter().map(|x| slope.dot(x) + 4.0).collect();
            let mut g = vec![Vec2::zeros(); f.len()];
            gradient_corrected(&stencil(&a, w), &f, &mut g);
            let error = max_rel_error(&a, &g, |_| slope, |u, v| (u - v).norm(), Vec2::zeros());
            assert!(error < 1e-12, "{w:?}: {error:e}");
        }
    }

    #[test]
    fn pair_strain_rate_is_exact_for_linear_fields_on_a_disordered_arrangement() {
        // u = L x + c: every pair of the jittered arrangement reads ‖sym L‖ from the particles'
        // corrected gradients and its own difference.
        let l = [[0.3, 1.7], [-0.4, -0.3]];
        let field = |x: Vec2| vec2(l[0][0] * x.x + l[0][1] * x.y + 0.2, l[1][0] * x.x + l[1][1] * x.y - 0.1);
        let shear = 0.5 * (l[0][1] + l[1][0]);
        let exact = (0.5 * (l[0][0] * l[0][0] + l[1][1] * l[1][1] + 2.0 * shear * shear)).sqrt();
        for w in kernels(0.02) {
            let a = arrangement(0.02, JITTER, w.influence_radius());
            let u: Vec<Vec2> = a.positions.iter().map(|&x| field(x)).collect();
            let s = stencil(&a, w);
            let mut gradients = vec![[[0.0; 2]; 2]; u.len()];
            velocity_gradient_corrected(&s, &u, &mut gradients);
            let mut worst: Real = 0.0;
            for &i in &a.interior {
                s.for_each_pair(i, |j, x_ij, _, _| {
                    let rate = pair_strain_rate(&gradients[i], &gradients[j], x_ij, u[j] - u[i]);
                    worst = worst.max((rate - exact).abs() / exact);
                });
            }
            assert!(worst < 1e-10, "{w:?}: {worst:e}");
        }
    }

    #[test]
    fn pair_strain_rate_sees_a_rigid_pair_beside_a_sheared_layer() {
        // Bingham-like: u = (γ̇ (z_y − z), 0) below the yield surface z_y, rigid above. Particles
        // just above it take the layer's shear into their gradients; a pair of two of them that
        // does not straddle z_y reads the rate its own difference gives along it.
        let (rate, yield_height, spacing) = (2.0, 0.5, 0.02);
        let field = |x: Vec2| vec2(rate * (yield_height - x.y).max(0.0), 0.0);
        let w = Kernel::Wendland1995.with_radius(2.1 * spacing);
        let a = arrangement(spacing, 0.0, w.influence_radius());
        let u: Vec<Vec2> = a.positions.iter().map(|&x| field(x)).collect();
        let s = stencil(&a, w);
        let mut gradients = vec![[[0.0; 2]; 2]; u.len()];
        velocity_gradient_corrected(&s, &u, &mut gradients);
        // Rows at z = 0.51 and 0.53 (one and two spacings above z_y = 0.5, less half of one).
        let site = |row: Real| {
            (0..a.positions.len())
                .find(|&k| (a.positions[k].x - 0.51).abs() < 1e-9 && (a.positions[k].y - row).abs() < 1e-9)
                .unwrap()
        };
        let (i, j) = (site(0.51), site(0.53));
        let mean_of_particles = 0.5 * (gradients[i][0][1] + gradients[j][0][1]);
        assert!(mean_of_particles.abs() > 0.1 * rate, "the particles' gradients see the shear: {mean_of_particles}");
        let x_ij = a.positions[j] - a.positions[i];
        let pair = pair_strain_rate(&gradients[i], &gradients[j], x_ij, u[j] - u[i]);
        assert!(pair < 1e-12, "a vertical rigid pair reads no shear: {pair}");
        assert_eq!(pair, pair_strain_rate(&gradients[j], &gradients[i], -x_ij, u[i] - u[j]));
        // A vertical pair inside the sheared layer reads its shear, ‖E‖ = γ̇/2.
        let (k, m) = (site(0.43), site(0.45));
        let sheared = pair_strain_rate(&gradients[k], &gradients[m], a.positions[m] - a.positions[k], u[m] - u[k]);
        assert!((sheared - 0.5 * rate).abs() < 1e-9 * rate, "{sheared}");
    }

    #[test]
    fn least_squares_laplacian_is_exact_for_quadratic_fields_on_a_disordered_arrangement() {
        // φ = 3x² − xy + 2y² + x − 5: ∇²φ = 10.
        let phi = |x: Vec2| 3.0 * x.x * x.x - x.x * x.y + 2.0 * x.y * x.y + x.x - 5.0;
        for w in kernels(0.02) {
            let a = arrangement(0.02, JITTER, w.influence_radius());
            let f: Vec<Real> = a.positions.iter().map(|&x| phi(x)).collect();
            let mut lap = vec![0.0; f.len()];
            laplacian_least_squares(&stencil(&a, w), &f, &mut lap);
            let error = max_rel_error(&a, &lap, |_| 10.0, |u, v| (u - v).abs(), 0.0);
            assert!(error < 1e-9, "{w:?}: {error:e}");
        }
    }

    /// Errors of the plain and the consistent operator for the smooth field
    /// `φ = sin(πx) cos(πy)` on the jittered arrangement at spacing `h`: gradients, Laplacians.
    fn errors(h: Real, w: KernelWeight) -> [Real; 4] {
        use std::f64::consts::PI;
        let a = arrangement(h, JITTER, w.influence_radius());
        let s = stencil(&a, w);
        let f: Vec<Real> = a.positions.iter().map(|x| (PI * x.x).sin() * (PI * x.y).cos()).collect();
        let grad = |x: Vec2| vec2(PI * (PI * x.x).cos() * (PI * x.y).cos(), -PI * (PI * x.x).sin() * (PI * x.y).sin());
        let lap = |x: Vec2| -2.0 * PI * PI * (PI * x.x).sin() * (PI * x.y).cos();
        let (mut g_plain, mut g_fit) = (vec![Vec2::zeros(); f.len()], vec![Vec2::zeros(); f.len()]);
        let (mut l_plain, mut l_fit) = (vec![0.0; f.len()], vec![0.0; f.len()]);
        gradient(&s, &f, &mut g_plain);
        gradient_corrected(&s, &f, &mut g_fit);
        laplacian(&s, &f, &mut l_plain);
        laplacian_least_squares(&s, &f, &mut l_fit);
        let vector = |u: &Vec2, v: &Vec2| (u - v).norm();
        let scalar = |u: &Real, v: &Real| (u - v).abs();
        [
            max_rel_error(&a, &g_plain, grad, vector, Vec2::zeros()),
            max_rel_error(&a, &g_fit, grad, vector, Vec2::zeros()),
            max_rel_error(&a, &l_plain, lap, scalar, 0.0),
            max_rel_error(&a, &l_fit, lap, scalar, 0.0),
        ]
    }

    #[test]
    fn consistent_operators_converge_on_a_disordered_arrangement_where_the_plain_ones_do_not() {
        for kernel in [Kernel::Koshizuka1996, Kernel::Wendland1995] {
            // Two octaves, so that the pseudo-random arrangement's scatter does not decide.
            let (coarse_h, fine_h) = (0.04, 0.01);
            let coarse = errors(coarse_h, kernel.with_radius(3.1 * coarse_h));
            let fine = errors(fine_h, kernel.with_radius(3.1 * fine_h));
            let order = |k: usize| (coarse[k] / fine[k]).log2() / (coarse_h / fine_h).log2();
            // First-order consistent gradient, second-order consistent Laplacian: both errors
            // fall at least as O(l0).
            assert!(order(1) >= 0.9, "{kernel:?}: corrected gradient order {:.2} ({coarse:?} → {fine:?})", order(1));
            assert!(
                order(3) >= 0.9,
                "{kernel:?}: least-squares Laplacian order {:.2} ({coarse:?} → {fine:?})",
                order(3)
            );
            // The plain operators do not converge on this arrangement: at the finer spacing
            // their errors are far above the consistent ones'.
            assert!(fine[0] > 5.0 * fine[1], "{kernel:?}: gradients {fine:?}");
            assert!(fine[2] > 5.0 * fine[3], "{kernel:?}: Laplacians {fine:?}");
        }
    }
}
