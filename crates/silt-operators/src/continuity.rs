//! The continuity equation for the number density: its exact rate of change from the motion of
//! the neighbours, and a diffusive term that leaves linear (hydrostatic) profiles alone.
//!
//! # References
//! Molteni, D. & Colagrossi, A. (2009). A simple procedure to improve the pressure evaluation in
//! hydrodynamic context using the SPH. Comput. Phys. Commun. 180, 861–872.
//! doi:10.1016/j.cpc.2008.12.004
//! Antuono, M., Colagrossi, A., Marrone, S. & Molteni, D. (2010). Free-surface flows solved by
//! means of SPH schemes with numerical diffusive terms. Comput. Phys. Commun. 181, 532–549.
//! doi:10.1016/j.cpc.2009.11.002

use crate::Weight;
use crate::corrected::corrected_gradient_at;
use crate::operators::{Stencil, rows};
use silt_math::{DIM_REAL, Real, Vec2};

/// Corrected gradient of `field` over the neighbours in `members` (rows outside it get 0):
/// `M_i⁻¹ Σ_j (φ_j − φ_i) x_ij w / r²`, exact for linear fields; the plain MPS gradient where
/// `M_i` is nearly singular.
fn member_gradient<W: Weight>(stencil: &Stencil<'_, W>, field: &[Real], members: &[bool], out: &mut [Vec2]) {
    rows(out, |i| if members[i] { corrected_gradient_at(stencil, field, i, |j| members[j]) } else { Vec2::zeros() });
}

/// The rate of change of the number density `field` of the particles in `members` (fluid) by
/// the continuity equation with a diffusive term, `ṅ_i + κ D_i` (rows outside `members` get 0):
/// - `ṅ_i = Σ_j w'(r_ij) e_ij · (u_j − u_i)` over every neighbour (`e_ij = x_ij / r`), the exact
///   time derivative of `Σ_j w(r_ij)` for the given velocities, so that integrating it follows
///   the positions' number density (to the time discretisation) and carries the diffusion along;
/// - `D_i = (2d/(λ n0)) Σ_j [φ_j − φ_i − ½ (∇φ_i + ∇φ_j) · x_ij] w_ij` over the members, the
///   δ-SPH term in MPS form with Antuono's correction, `∇φ` the corrected gradient over the
///   members (written to `gradient`). The bracket is zero for a linear field, so a hydrostatic
///   profile is not diffused away; the pair terms are antisymmetric, so `Σ_i D_i = 0`.
///
/// Two passes over the neighbours: the gradients, then both terms together.
pub fn continuity_rate<W: Weight>(
    stencil: &Stencil<'_, W>,
    velocity: &[Vec2],
    field: &[Real],
    members: &[bool],
    diffusivity: Real,
    gradient: &mut [Vec2],
    out: &mut [Real],
) {
    member_gradient(stencil, field, members, gradient);
    let gradient = &*gradient;
    let scale = diffusivity * 2.0 * DIM_REAL / (stencil.reference.lambda * stencil.reference.n0);
    rows(out, |i| {
        if !members[i] {
            return 0.0;
        }
        let (mut rate, mut diffusion) = (0.0, 0.0);
        stencil.for_each_pair(i, |j, x_ij, r2, w| {
            let r = r2.sqrt();
            rate += stencil.weight.derivative(r) * x_ij.dot(&(velocity[j] - velocity[i])) / r;
            if members[j] {
                diffusion += (field[j] - field[i] - 0.5 * (gradient[i] + gradient[j]).dot(&x_ij)) * w;
            }
        });
        rate + diffusion * scale
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Kernel, KernelWeight, Reference};
    use silt_math::vec2;
    use silt_particles::{NeighbourList, NeighbourSearch};

    const L0: Real = 0.01;

    /// A 20 × 20 lattice jittered by up to `jitter` spacings, with its list and weight.
    fn cloud(jitter: Real) -> (Vec<Vec2>, NeighbourList, KernelWeight, Reference) {
        let mut seed: u64 = 7;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as Real / (1u64 << 53) as Real) - 0.5
        };
        let positions: Vec<Vec2> = (0..400)
            .map(|k| vec2((k % 20) as Real * L0, (k / 20) as Real * L0) + vec2(next(), next()) * (jitter * L0))
            .collect();
        let weight = Kernel::Koshizuka1996.with_radius(2.1 * L0);
        let mut search = NeighbourSearch::new(vec2(-1.0, -1.0), vec2(1.0, 1.0), weight.influence_radius());
        let mut list = NeighbourList::new();
        search.build(&positions, &mut list);
        (positions, list, weight, Reference::from_lattice(&weight, L0))
    }

    #[test]
    fn the_rate_is_the_time_derivative_of_the_number_density() {
        let (positions, list, weight, reference) = cloud(0.2);
        let velocity: Vec<Vec2> = positions.iter().map(|x| vec2(x.y * x.y * 30.0, -x.x * 20.0)).collect();
        let stencil = Stencil { neighbours: &list, positions: &positions, weight, reference };
        let (members, field) = (vec![true; positions.len()], vec![reference.n0; positions.len()]);
        let mut gradient = vec![Vec2::zeros(); positions.len()];
        let mut rate = vec![0.0; positions.len()];
        // Without diffusion, the rate alone.
        continuity_rate(&stencil, &velocity, &field, &members, 0.0, &mut gradient, &mut rate);
        // Central difference of n over ±dt along the velocity field.
        let dt = 1e-6;
        let n_at = |sign: Real| {
            let moved: Vec<Vec2> = positions.iter().zip(&velocity).map(|(x, u)| x + u * (sign * dt)).collect();
            let s = Stencil { neighbours: &list, positions: &moved, weight, reference };
            let mut n = vec![0.0; moved.len()];
            crate::number_density(&s, &mut n);
            n
        };
        let (ahead, behind) = (n_at(1.0), n_at(-1.0));
        for i in 0..positions.len() {
            let difference = (ahead[i] - behind[i]) / (2.0 * dt);
            assert!((rate[i] - difference).abs() < 1e-6 * rate[i].abs().max(1.0), "{i}: {} vs {difference}", rate[i]);
        }
    }

    #[test]
    fn the_diffusion_leaves_linear_fields_and_conserves_the_total() {
        let (positions, list, weight, reference) = cloud(0.2);
        let stencil = Stencil { neighbours: &list, positions: &positions, weight, reference };
        let members = vec![true; positions.len()];
        let mut gradient = vec![Vec2::zeros(); positions.len()];
        let mut out = vec![0.0; positions.len()];
        // At rest, the diffusion alone.
        let rest = vec![Vec2::zeros(); positions.len()];
        let linear: Vec<Real> = positions.iter().map(|x| 3.0 + 2.0 * x.x - 5.0 * x.y).collect();
        continuity_rate(&stencil, &rest, &linear, &members, 1.0, &mut gradient, &mut out);
        let largest = out.iter().fold(0.0, |a: Real, b| a.max(b.abs()));
        assert!(largest < 1e-9, "a linear field is diffused by {largest:e}");
        // A bump is flattened (its peak falls) and its total is kept.
        let bump: Vec<Real> = positions.iter().map(|x| (-((x - vec2(0.1, 0.1)).norm_squared()) / 1e-3).exp()).collect();
        continuity_rate(&stencil, &rest, &bump, &members, 1.0, &mut gradient, &mut out);
        let total: Real = out.iter().sum();
        let scale: Real = out.iter().map(|v| v.abs()).sum();
        assert!(total.abs() < 1e-12 * scale, "Σ D = {total:e} of Σ|D| = {scale:e}");
        let peak = (0..positions.len())
            .min_by(|&a, &b| (positions[a] - vec2(0.1, 0.1)).norm().total_cmp(&(positions[b] - vec2(0.1, 0.1)).norm()));
        assert!(out[peak.unwrap()] < 0.0, "the peak must fall");
    }
}
