//! The viscous term taken implicitly: backward Euler for `∇·(μ∇u)` in the prediction, solved
//! matrix-free by Jacobi-preconditioned conjugate gradients.
//!
//! With the explicit term, Δt ≤ C ρ l0²/η_max, and a visco-plastic material is only as rigid as
//! its viscosity cap η_max: below its yield it creeps at ρ g sin θ h²/(2 η_max). Holding a heap
//! of sand at rest needs caps of 10³–10⁴ Pa·s, a thousand times the cost. Taken implicitly the
//! term is unconditionally stable and the cap costs only solver iterations.

use crate::krylov::BlockedCg;
use crate::split::Split;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use silt_math::{Real, Vec2};
use silt_operators::{Stencil, Weight, compression_factor};
use silt_particles::{CellOrder, MIN_ENTRIES_PER_TASK as MIN_ENTRIES};

/// How the viscous term of the prediction is integrated.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub enum ViscousSolver {
    /// Forward Euler (the default): cheap per step; Δt is limited by the viscous number.
    #[default]
    Explicit,
    /// Backward Euler: `ρ_i u*_i − Δt (∇·(μ∇u*))_i = ρ_i û_i`, with û the velocity after the
    /// other forces, solved by Jacobi-preconditioned conjugate gradients to a relative residual
    /// of `tolerance` (the operator is the harmonic-mean viscous term of eq. 5, symmetric once
    /// each row is multiplied by ρ_i). The mirrored no-slip wall velocities are taken from the
    /// start of the step. No viscous Δt limit applies.
    Implicit {
        /// Relative residual ‖r‖/‖b‖ to reach (1e-6 is usual).
        tolerance: Real,
        /// Iteration limit; reaching it is not an error (the step goes on with the last iterate).
        max_iterations: usize,
        /// Solve on the velocity the last pressure leaves (default true). Under a relaxed
        /// splitting, whose predictor does not carry the whole `∇p^k`, û holds gravity's
        /// increment that the correction's pressure will cancel, and the solve diffuses that
        /// increment into the no-slip walls before the pressure acts: a viscous or plastic
        /// material at rest then hangs part of its weight on the wall by viscosity instead of
        /// standing on its pressure. Balanced, the missing share `(1 − s) Δt ∇p^k/ρ` (s the
        /// predictor's share), smoothed by one Shepard pass over the fluid neighbours, is taken
        /// out of û for the solve and put back after it. The incremental splitting (s = 1) is
        /// balanced already, and this changes nothing there.
        ///
        /// Measured (issue 14) on a μ(I) layer 0.05 m deep at rest (l0 5 mm, cap 5000 Pa·s;
        /// `silt-scene/tests/rest_pressure.rs`), pressure over the weight above, row pairs from
        /// the bed up: PPE 0.29 to 0.42 unbalanced, 0.95 to 1.06 balanced; WC 0.74 to 0.91
        /// unbalanced, 1.00 ± 0.01 balanced: a heap's friction μ(I) p is what its weight gives
        /// it, where unbalanced a slope's stability was judged on a third of it under the PPE.
        /// Held back unsmoothed, the PPE's particle-scale pressure noise that the solve damps in
        /// û came back whole after it and grew until the 24° incline jammed at 5.2 s.
        /// Quick validation, unbalanced → balanced: the PPE inclines lose the help of a bed
        /// pressure the solve had lowered (24° 3.4 → 9.1 % L2, now beside WC's 10.1 %; 26°
        /// 4.8 → 10.8 %; observed order 1.22 → 0.37), the submerged collapses gain (dense
        /// run-out 46 → 33 % short, t90 31 → 15 % off; loose deposit RMS 0.097 → 0.083 H0,
        /// front 8.5 % both), the landslide's WC–PPE sediment difference falls 0.0195 →
        /// 0.0168 m, the Bingham film's order 0.95 → 0.88 (PPE).
        #[serde(default = "default_true")]
        balanced: bool,
        /// Take a strain-rate law (Bingham, Herschel–Bulkley, μ(I), μ(I_v)) per fluid pair of one
        /// phase, at the pair's own midpoint strain rate (`silt_operators::pair_strain_rate`)
        /// and mean pressure (default false: the harmonic mean of the particles' viscosities,
        /// each at its own corrected strain rate). Pairs of two phases, of a Newtonian phase,
        /// and with a wall keep the harmonic mean (a wall pair: the fluid particle's own
        /// viscosity, for which the mirrored wall velocities are built).
        ///
        /// A particle's strain rate is a fit over its whole neighbourhood: beside a yield
        /// surface it takes the shear of the rows on the far side, and the harmonic mean gives
        /// a rigid plug's first rows the viscosity of the sheared layer. Measured (issue 14,
        /// quick, before each refinement run took its own step), harmonic → per pair: the
        /// Bingham film's time-mean profile error at l0 5 mm 1.52 → 0.30 % (PPE); the inclined
        /// plane's 26° layer held to 10 s 13.3 → 7.0 % (PPE), the 24° one 6.4 → 5.7 %; the dense
        /// submerged column's runout 29.7 → 18.2 % short; the granular collapse's a = 2 height
        /// 14.1 / 13.7 → 7.3 / 8.2 % low (WC / PPE).
        /// Off by default: on the incline it does not converge. The full study (PPE, l0 5 /
        /// 2.5 / 1.25 mm, each run at its own flow-CFL step since the step's floor is a speed,
        /// `TimeStepLimits::flow_speed_floor`) reads at 24° 5.7 / 2.9 / 15.0 % per pair (surface
        /// 1.08 of Bagnold at 1.25 mm) against 6.4 / 3.4 / 2.5 % harmonic, and at 26°
        /// 4.6 / 24.3 / 47 % against 6.9 / 17.3 / 29 % (the 2.5 mm run held to 10 s). One
        /// 1.25 mm run outside the study (`silt run --spacing 0.00125`, the scene's five-digit
        /// gravity in place of the study's tilt of |g|) read 3.0 % per pair: at that spacing the law per pair is not robust, where the
        /// harmonic mean read 2.5 % both ways. The pair's difference quotient is not averaged
        /// over a neighbourhood as a particle's gradient is.
        #[serde(default)]
        law_per_pair: bool,
        /// Normalise the viscous Laplacian by each particle's own `λ_i = Σ_j w_ij r_ij² / Σ_j w_ij`
        /// (`silt_operators::local_lambda`; a pair by the mean of its two `1/λ`) instead of the
        /// lattice's `λ` (default false). The two agree on the lattice interior; where the
        /// pressure holds n at n0 but the arrangement's shape has changed, the plain MPS
        /// Laplacian is off by `S_i/(λ n0)` for a quadratic field and the local one exact; at a
        /// free surface, where the second moment `S_i` halves, `λ_i` stays within 5–7 % of `λ`.
        ///
        /// Measured (issue 14): on the 26° incline at l0 1.25 mm (PPE, own step) the layer flows
        /// as a lattice, rows sliding, at 0.97 of Bagnold by 3 s; then its lower half disorders.
        /// Plain, by 4.5 s the disordered rows stand on 0.75–0.86 of Bagnold's viscosity and run
        /// at 1.12–1.21 of its speed; locally normalised at 1.00–1.03, and held to 10 s its L2
        /// error over the particles is 2.1 / 6.7 / 6.9 % at 6 / 8 / 10 s (0.92–1.00 of
        /// Bagnold), where the plain run of the full study read 29 % at 6 s. Quick
        /// validation, plain → local λ_i (session 30): Bingham film order WC 0.72 → 0.86, PPE
        /// 0.89 → 0.92; 24° incline WC 9.6 → 7.6 % (order 0.79 → 0.95), PPE 6.4 → 5.5 % (order
        /// 1.17 → 1.31); but the PPE 26° layer held to 10 s 13 → 31–34 % (two realisations a
        /// rounding apart: at l0 5 mm it disorders at 7 s and slows to 0.65–0.73 of Bagnold at
        /// its surface, the order of its sums then steering it), the granular collapse's runouts 6–21 % → 19–47
        /// % short (heights 14 → 5–10 % low at a = 2), the submerged columns' runouts 3 → 11 %
        /// (loose) and 30 → 33 % (dense) off. Normalised by `S_i` instead, the free surface's
        /// coefficient doubles: granular runouts 31–45 % short. Off: it fits some cases and
        /// spoils others.
        #[serde(default)]
        local_normalisation: bool,
    },
}

/// Serde's default of `ViscousSolver::Implicit::balanced`.
fn default_true() -> bool {
    true
}

/// Scratch of the implicit solve, reused from step to step: the rows `(j, Δt s c_ij)` for the
/// fluid neighbours of each, and the conjugate gradient's vectors.
#[derive(Debug, Default)]
pub(crate) struct ImplicitViscosity {
    system: BlockedCg<Vec2>,
    /// Each particle's `λ / λ_i` under `ViscousSystem::local_normalisation`.
    local_factor: Vec<Real>,
}

/// What the caller provides for one solve.
pub(crate) struct ViscousSystem<'a, W: Weight> {
    pub stencil: Stencil<'a, W>,
    pub viscosity: &'a [Real],
    pub fluid: &'a [bool],
    pub density: &'a [Real],
    /// Mirrored velocities of boundary particles (fluid entries unused).
    pub wall_velocity: &'a [Vec2],
    /// The number density of the compression weight of the pairs (see
    /// `silt_operators::viscous_term_weighted`); none: the plain term.
    pub compression: Option<&'a [Real]>,
    pub dt: Real,
    /// The order of the solve's sums (the neighbour grid's, canonical).
    pub order: CellOrder<'a>,
    /// A fluid pair's own viscosity `μ_ij(i, j, x_ij)`, where the pair has one (a strain-rate
    /// law taken at the pair's rate, see `ViscousSolver::Implicit::law_per_pair`); none, or
    /// `None` for a pair: the harmonic mean of the particles' viscosities. Symmetric in `i`
    /// and `j`.
    pub pair_viscosity: Option<&'a (dyn Fn(usize, usize, Vec2) -> Option<Real> + Sync)>,
    /// Normalise each pair by its particles' own `λ_i` (`silt_operators::local_lambda`) instead
    /// of the lattice's `λ` (see `ViscousSolver::Implicit::local_normalisation`).
    pub local_normalisation: bool,
}

impl ImplicitViscosity {
    /// Solves for the predicted velocity in place: `velocity` holds û on entry (the velocity after
    /// every force but viscosity; also the first guess) and u* on exit for fluid rows. Returns
    /// the iterations taken.
    pub(crate) fn solve<W: Weight>(
        &mut self,
        system: &ViscousSystem<'_, W>,
        velocity: &mut [Vec2],
        tolerance: Real,
        max_iterations: usize,
        split: Option<&mut Split>,
    ) -> usize {
        self.assemble(system, velocity);
        self.system.solve(system.order, velocity, tolerance, max_iterations, split)
    }

    /// The system's rows for the right-hand side of `u_hat`.
    fn assemble<W: Weight>(&mut self, system: &ViscousSystem<'_, W>, u_hat: &[Vec2]) {
        let n = u_hat.len();
        let s = &system.stencil;
        let n0 = s.reference.n0;
        let scale = 4.0 * silt_math::DIM_REAL / (s.reference.lambda * n0);
        let dt = system.dt;
        let (mu, fluid, rho, ghost) = (system.viscosity, system.fluid, system.density, system.wall_velocity);
        let compression = system.compression;
        let pair_viscosity = system.pair_viscosity;
        // Each particle's λ / λ_i (1 on the lattice interior), if asked for; a particle without
        // neighbours has no pairs to scale.
        let mut local_factor = std::mem::take(&mut self.local_factor);
        local_factor.clear();
        if system.local_normalisation {
            local_factor.resize(n, 0.0);
            silt_operators::local_lambda(s, &mut local_factor);
            let lattice_lambda = s.reference.lambda;
            local_factor
                .par_iter_mut()
                .with_min_len(MIN_ENTRIES)
                .for_each(|l| *l = if *l > 0.0 { lattice_lambda / *l } else { 1.0 });
        }
        let local = (!local_factor.is_empty()).then_some(local_factor.as_slice());
        let pairs_per_row =
            silt_particles::disordered_pairs_per_row(s.weight.influence_radius(), s.reference.particle_spacing);
        self.system.assemble(n, pairs_per_row, |i, pairs| {
            if !fluid[i] {
                return (1.0, u_hat[i]);
            }
            let (mut sum, mut walls) = (0.0, Vec2::zeros());
            let factor_i = compression_factor(compression, n0, i);
            s.for_each_pair(i, |j, x_ij, _, w| {
                // Times 1 without a compression weight: the same bits as the plain term.
                let w = w * (factor_i * compression_factor(compression, n0, j));
                // The lattice's λ over the pair's mean local one (1 on the lattice interior); a
                // wall pair belongs to row i alone (no symmetry to keep) and takes i's, since
                // the outer wall layers' own neighbourhoods are cut by the wall's thickness.
                let w = match local {
                    Some(f) if fluid[j] => w * (0.5 * (f[i] + f[j])),
                    Some(f) => w * f[i],
                    None => w,
                };
                if fluid[j] {
                    let own = pair_viscosity.and_then(|f| f(i, j, x_ij));
                    let c = match own {
                        // As the harmonic mean's μ_i μ_j/(μ_i + μ_j) is μ/2 for equal viscosities.
                        Some(mu_ij) => dt * scale * 0.5 * mu_ij * w,
                        None => {
                            let m = mu[i] + mu[j];
                            if m > 0.0 { dt * scale * mu[i] * mu[j] / m * w } else { 0.0 }
                        }
                    };
                    if c > 0.0 {
                        sum += c;
                        pairs.push((j as u32, c));
                    }
                } else {
                    // A wall pair takes the fluid's viscosity (see `viscous_term`).
                    let c = dt * scale * 0.5 * mu[i] * w;
                    sum += c;
                    walls += ghost[j] * c;
                }
            });
            (rho[i] + sum, u_hat[i] * rho[i] + walls)
        });
        self.local_factor = local_factor;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use silt_math::vec2;
    use silt_operators::{Kernel, Reference, viscous_term, viscous_term_weighted};
    use silt_particles::{NeighbourList, NeighbourSearch};

    #[test]
    fn solution_satisfies_the_backward_euler_equations() {
        // A 24 × 24 lattice; the outer three rings are walls at rest (mirrored velocity 0), the
        // interior two materials (ρ 1000 and 1950, μ 1 and 500 Pa·s) with an arbitrary û.
        let l0 = 0.01;
        let m = 24;
        let positions: Vec<Vec2> =
            (0..m).flat_map(|j| (0..m).map(move |i| vec2(i as Real * l0, j as Real * l0))).collect();
        let weight = Kernel::Wendland1995.with_radius(2.1 * l0);
        let mut search = NeighbourSearch::new(vec2(-l0, -l0), vec2(m as Real * l0, m as Real * l0), 2.1 * l0);
        let mut list = NeighbourList::new();
        search.build(&positions, &mut list);
        let stencil = Stencil {
            neighbours: &list,
            positions: &positions,
            weight,
            reference: Reference::from_lattice(&weight, l0),
        };
        let inner =
            |x: Vec2| x.x > 2.5 * l0 && x.y > 2.5 * l0 && x.x < (m as Real - 3.5) * l0 && x.y < (m as Real - 3.5) * l0;
        let fluid: Vec<bool> = positions.iter().map(|&x| inner(x)).collect();
        let heavy = |x: Vec2| x.y < 0.12;
        let density: Vec<Real> = positions.iter().map(|&x| if heavy(x) { 1950.0 } else { 1000.0 }).collect();
        let viscosity: Vec<Real> = positions.iter().map(|&x| if heavy(x) { 500.0 } else { 1.0 }).collect();
        let u_hat: Vec<Vec2> = positions
            .iter()
            .zip(&fluid)
            .map(|(x, &f)| if f { vec2((40.0 * x.y).sin(), (31.0 * x.x).cos() * x.y) } else { Vec2::zeros() })
            .collect();
        let wall = vec![Vec2::zeros(); positions.len()];
        let dt = 1e-3;
        let system = ViscousSystem {
            stencil,
            viscosity: &viscosity,
            fluid: &fluid,
            density: &density,
            wall_velocity: &wall,
            compression: None,
            dt,
            order: search.cell_columns(),
            pair_viscosity: None,
            local_normalisation: false,
        };
        let mut u = u_hat.clone();
        let mut solver = ImplicitViscosity::default();
        let iterations = solver.solve(&system, &mut u, 1e-12, 2000, None);
        assert!(iterations > 1 && iterations < 2000, "{iterations} iterations");
        // ρ u* − Δt ∇·(μ∇u*) = ρ û with the explicit operator (walls at their mirrored 0).
        let mut lap = vec![Vec2::zeros(); positions.len()];
        viscous_term(&stencil, &viscosity, &fluid, &u, &mut lap);
        let mut worst: Real = 0.0;
        for i in (0..positions.len()).filter(|&i| fluid[i]) {
            let r = u[i] * density[i] - lap[i] * dt - u_hat[i] * density[i];
            worst = worst.max(r.norm() / density[i]);
        }
        assert!(worst < 1e-9, "largest residual {worst:e} m/s");
        // The stiff sediment is strongly smoothed; the water barely.
        let change = |i: usize| (u[i] - u_hat[i]).norm();
        let (sediment, water): (Vec<usize>, Vec<usize>) =
            (0..positions.len()).filter(|&i| fluid[i]).partition(|&i| heavy(positions[i]));
        let mean = |v: &[usize]| v.iter().map(|&i| change(i)).sum::<Real>() / v.len() as Real;
        assert!(mean(&sediment) > 10.0 * mean(&water));

        // With a compression weight (number densities 4 % either side of n0), the solve keeps
        // to the weighted explicit operator.
        let n0 = stencil.reference.n0;
        let compression: Vec<Real> =
            positions.iter().map(|x| n0 * (1.0 + 0.04 * (97.0 * x.x + 53.0 * x.y).sin())).collect();
        let weighted = ViscousSystem { compression: Some(&compression), ..system };
        let mut u_weighted = u_hat.clone();
        let iterations = solver.solve(&weighted, &mut u_weighted, 1e-12, 2000, None);
        assert!(iterations > 1 && iterations < 2000, "{iterations} iterations");
        viscous_term_weighted(&stencil, &viscosity, &fluid, &u_weighted, Some(&compression), &mut lap);
        let mut worst: Real = 0.0;
        for i in (0..positions.len()).filter(|&i| fluid[i]) {
            let r = u_weighted[i] * density[i] - lap[i] * dt - u_hat[i] * density[i];
            worst = worst.max(r.norm() / density[i]);
        }
        assert!(worst < 1e-9, "largest residual with the weight {worst:e} m/s");
        assert!(u_weighted.iter().zip(&u).any(|(a, b)| (a - b).norm() > 1e-9));
    }
}
