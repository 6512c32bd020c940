//! Pore pressure and dilatancy of a submerged sediment (the scene switch
//! `physics.pore_pressure`): the excess pore pressure of the interstitial liquid as a field of its
//! own, the friction seeing the effective pressure without it, and the packing's dilatancy.
//!
//! Per sediment particle the store carries the solid fraction φ and the excess pore pressure
//! p_e (above the liquid's hydrostatic pressure). Each step, at x^k:
//! 1. the friction pressure is `p' = p − p_hydrostatic − p_e` (clamped at 0);
//! 2. the packing relaxes toward the solid fraction of steady shear, `φ_eq(X) = φ_c/(1 + √X)`
//!    with X the law's own shear number (I_v for μ(I_v), Boyer et al. 2011; I for μ(I), the same
//!    form, assumed), and the dilatancy angle `tan ψ = K (φ − φ_eq)` adds to the friction
//!    (Pailha & Pouliquen 2009; Iverson 2000): a dense packing (φ > φ_eq) must dilate to shear and
//!    resists more, a loose one contracts and resists less;
//! 3. the skeleton's volume changes at `∇·u_s = −(1/φ) Dφ/Dt = γ̇ tan ψ`, and the liquid that fills
//!    or leaves the pores flows by Darcy's law, `q = −(k/η_f) ∇p_e`, with the Carman–Kozeny
//!    permeability `k(φ) = d² (1 − φ)³ / (180 φ²)`. Mass of the mixture, with a skeleton of
//!    compressibility α (Iverson 2000), gives the pore-pressure equation
//!    `α ∂p_e/∂t = ∇·((k/η_f) ∇p_e) − ∇·u_s`,
//!    solved by backward Euler (unconditionally stable: the diffusion time of a 5 cm layer is a
//!    fraction of a second to seconds, far below the sound-speed step of a WC run) with the MPS
//!    Laplacian and Jacobi-preconditioned conjugate gradients. At a neighbour of the pore liquid
//!    p_e = 0 (the liquid above drains the pores); walls are impervious.
//!
//! φ relaxes exactly over the step, `φ − φ_eq ∝ exp(−φ γ̇ K Δt)`, so that a stiff K does not limit
//! the step, and the same change of φ is the source of the pore-pressure equation.
//!
//! What is left out: the mixture's particles keep their volume and density as φ changes (a
//! dilating packing does not swell); the liquid's relative flow carries no momentum.
//!
//! Iverson, R. M. (2000). Landslide triggering by rain infiltration. Water Resour. Res. 36(7),
//! 1897–1910. Pailha, M. & Pouliquen, O. (2009). A two-phase flow description of the initiation
//! of underwater granular avalanches. J. Fluid Mech. 633, 115–135. Boyer, F., Guazzelli, É. &
//! Pouliquen, O. (2011). Unifying suspension and granular rheology. Phys. Rev. Lett. 107, 188301.

use crate::krylov::BlockedCg;
use serde::{Deserialize, Serialize};
use silt_math::Real;
use silt_operators::{Stencil, Weight};

/// The pore-pressure and dilatancy module's parameters, as the coupling layer runs them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoreSettings {
    /// The sediment's phase.
    pub sediment_phase: u16,
    /// The pore liquid's phase (its particles drain the pores: p_e = 0 there).
    pub pore_phase: u16,
    /// Viscosity η_f of the pore liquid [Pa·s].
    pub fluid_viscosity: Real,
    /// Grain diameter d [m] (the permeability).
    pub grain_diameter: Real,
    /// Solid fraction φ of the sediment at t = 0.
    pub initial_fraction: Real,
    /// Solid fraction of steady shear as the shear number vanishes, φ_c.
    pub critical_fraction: Real,
    /// Dilatancy coefficient K in `tan ψ = K (φ − φ_eq)`.
    pub dilatancy: Real,
    /// Compressibility α of the granular skeleton [1/Pa] (> 0; small values approach the
    /// quasi-static limit, where p_e follows the dilation instantly).
    pub compressibility: Real,
}

impl PoreSettings {
    /// The Carman–Kozeny permeability `k(φ) = d² (1 − φ)³ / (180 φ²)` [m²].
    #[inline]
    pub fn permeability(&self, solid_fraction: Real) -> Real {
        let phi = solid_fraction.clamp(1e-3, 1.0 - 1e-6);
        let d = self.grain_diameter;
        d * d * (1.0 - phi).powi(3) / (180.0 * phi * phi)
    }

    /// The solid fraction of steady shear at shear number X: `φ_c / (1 + √X)`.
    #[inline]
    pub fn equilibrium_fraction(&self, shear_number: Real) -> Real {
        self.critical_fraction / (1.0 + shear_number.max(0.0).sqrt())
    }

    /// The dilatancy friction `tan ψ = K (φ − φ_eq(X))`.
    #[inline]
    pub fn dilatancy_friction(&self, solid_fraction: Real, shear_number: Real) -> Real {
        self.dilatancy * (solid_fraction - self.equilibrium_fraction(shear_number))
    }

    /// The solid fraction after a step `dt` of shear at rate γ̇ and shear number X: exact
    /// relaxation of `Dφ/Dt = −φ γ̇ K (φ − φ_eq)` with φ frozen in the rate.
    #[inline]
    pub fn relaxed_fraction(&self, solid_fraction: Real, shear_rate: Real, shear_number: Real, dt: Real) -> Real {
        let target = self.equilibrium_fraction(shear_number);
        let decay = (-solid_fraction * shear_rate * self.dilatancy * dt).exp();
        target + (solid_fraction - target) * decay
    }
}

/// Reused buffers of the pore-pressure solve (no allocation once the particle count is steady).
#[derive(Debug, Default)]
pub(crate) struct PoreSolver {
    /// Volume dilation rate ∇·u_s of each particle over the step [1/s] (0 outside the sediment).
    pub dilation: Vec<Real>,
    system: BlockedCg<Real>,
}

/// What the solve sees of the particles.
pub(crate) struct PoreSystem<'a, W: Weight> {
    pub stencil: Stencil<'a, W>,
    /// Whether each particle is sediment (an unknown of the solve).
    pub sediment: &'a [bool],
    /// Whether each particle is the pore liquid (p_e = 0).
    pub liquid: &'a [bool],
    /// Solid fraction at the start of the step (the permeability).
    pub solid_fraction: &'a [Real],
    pub dt: Real,
}

impl PoreSolver {
    /// Solves the backward-Euler pore-pressure equation for `pore_pressure` (in: p_e^k, the
    /// first guess; out: p_e^{k+1}), with `self.dilation` the source, to a relative residual of
    /// `tolerance`. Returns the iterations.
    pub(crate) fn solve<W: Weight>(
        &mut self,
        settings: &PoreSettings,
        system: &PoreSystem<'_, W>,
        pore_pressure: &mut [Real],
        tolerance: Real,
        max_iterations: usize,
    ) -> usize {
        let n = pore_pressure.len();
        let s = &system.stencil;
        let scale = 2.0 * silt_math::DIM_REAL / (s.reference.lambda * s.reference.n0);
        let storage = settings.compressibility / system.dt;
        let (sediment, liquid, phi) = (system.sediment, system.liquid, system.solid_fraction);
        let conductivity = |i: usize| settings.permeability(phi[i]) / settings.fluid_viscosity;
        let (old, dilation): (&[Real], &[Real]) = (pore_pressure, &self.dilation);
        self.system.assemble(n, |i, pairs| {
            if !sediment[i] {
                return (1.0, 0.0);
            }
            let kappa_i = conductivity(i);
            let mut sum = 0.0;
            s.for_each_pair(i, |j, _, _, w| {
                if sediment[j] {
                    let kappa_j = conductivity(j);
                    let c = scale * 2.0 * kappa_i * kappa_j / (kappa_i + kappa_j) * w;
                    sum += c;
                    pairs.push((j as u32, c));
                } else if liquid[j] {
                    // Drained: p_e = 0 at the liquid's particle.
                    sum += scale * kappa_i * w;
                }
            });
            (storage + sum, storage * old[i] - dilation[i])
        });
        self.system.solve(pore_pressure, tolerance, max_iterations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use silt_math::{Vec2, vec2};
    use silt_operators::{Kernel, Reference};
    use silt_particles::{NeighbourList, NeighbourSearch};

    fn beads() -> PoreSettings {
        PoreSettings {
            sediment_phase: 1,
            pore_phase: 0,
            fluid_viscosity: 0.012,
            grain_diameter: 225e-6,
            initial_fraction: 0.6,
            critical_fraction: 0.585,
            dilatancy: 4.0,
            compressibility: 1.0e-5,
        }
    }

    #[test]
    fn permeability_equilibrium_and_relaxation() {
        let s = beads();
        // Carman–Kozeny at φ = 0.6: d² 0.064 / (180 × 0.36).
        let expected = 225e-6 * 225e-6 * 0.064 / 64.8;
        assert!((s.permeability(0.6) - expected).abs() < 1e-12 * expected);
        assert_eq!(s.equilibrium_fraction(0.0), 0.585);
        assert!((s.equilibrium_fraction(0.04) - 0.585 / 1.2).abs() < 1e-15);
        // Dense (φ > φ_c) dilates: positive friction, φ falls toward φ_eq; loose the reverse.
        assert!(s.dilatancy_friction(0.6, 0.0) > 0.0 && s.dilatancy_friction(0.55, 0.0) < 0.0);
        let dense = s.relaxed_fraction(0.6, 2.0, 0.0, 0.01);
        assert!(dense < 0.6 && dense > 0.585);
        // One long step lands on φ_eq, not past it; no shear, no change.
        assert!((s.relaxed_fraction(0.55, 1.0e3, 0.0, 10.0) - 0.585).abs() < 1e-12);
        assert_eq!(s.relaxed_fraction(0.55, 0.0, 0.0, 1.0), 0.55);
        // Small steps follow the rate φ γ̇ K (φ − φ_eq).
        let (phi, rate, dt) = (0.6, 2.0, 1e-6);
        let slope = (s.relaxed_fraction(phi, rate, 0.0, dt) - phi) / dt;
        let exact = -phi * rate * s.dilatancy_friction(phi, 0.0);
        assert!((slope - exact).abs() < 1e-5 * exact.abs(), "{slope} vs {exact}");
    }

    /// A sediment layer 0 ≤ y < h on an impervious floor under its liquid, dilating uniformly at
    /// rate D: the quasi-static pore pressure solves (k/η) p_e'' = D with p_e(h) = 0 and
    /// p_e'(0) = 0, so p_e(y) = −D η (h² − y²) / (2k): suction, largest at the floor.
    #[test]
    fn a_dilating_layer_draws_the_parabolic_suction_of_darcy_flow() {
        let l0 = 1.0e-3;
        let weight = Kernel::Wendland1995.with_radius(2.1 * l0);
        let reference = Reference::from_lattice(&weight, l0);
        let (columns, layer_rows, rows) = (40, 24, 30);
        // Three wall rows under the layer (below y = 0), periodic in x.
        let mut positions = Vec::new();
        let (mut sediment, mut liquid) = (Vec::new(), Vec::new());
        for j in -3..rows {
            for i in 0..columns {
                positions.push(vec2((i as Real + 0.5) * l0, (j as Real + 0.5) * l0));
                sediment.push(j >= 0 && j < layer_rows);
                liquid.push(j >= layer_rows);
            }
        }
        let width = columns as Real * l0;
        let mut search =
            NeighbourSearch::periodic_x(Vec2::new(0.0, -4.0 * l0), Vec2::new(width, (rows + 1) as Real * l0), 2.1 * l0);
        let mut list = NeighbourList::default();
        search.build(&positions, &mut list);
        let stencil = Stencil { neighbours: &list, positions: &positions, weight, reference };
        let mut settings = beads();
        settings.compressibility = 1.0e-12;
        let n = positions.len();
        let phi = vec![0.6; n];
        let rate = 0.05;
        let dilation = sediment.iter().map(|&s| if s { rate } else { 0.0 }).collect();
        let mut solver = PoreSolver { dilation, ..PoreSolver::default() };
        let system = PoreSystem { stencil, sediment: &sediment, liquid: &liquid, solid_fraction: &phi, dt: 1.0 };
        let mut pore = vec![0.0; n];
        let iterations = solver.solve(&settings, &system, &mut pore, 1e-10, 2000);
        assert!(iterations > 0 && iterations < 2000, "{iterations}");
        // The drained surface: half a spacing above the top sediment row.
        let h = layer_rows as Real * l0 + 0.5 * l0;
        let k_over_eta = settings.permeability(0.6) / settings.fluid_viscosity;
        let exact = |y: Real| -rate * (h * h - y * y) / (2.0 * k_over_eta);
        let floor = exact(0.0);
        let mut worst: Real = 0.0;
        for i in (0..n).filter(|&i| sediment[i]) {
            worst = worst.max((pore[i] - exact(positions[i].y)).abs());
        }
        assert!(pore.iter().zip(&sediment).all(|(p, &s)| s || *p == 0.0));
        // On the lattice the MPS Laplacian of this even quadratic is exact up to the solve
        // (measured: 0.025 Pa of 3601 Pa), the omitted wall pairs giving the impervious floor.
        assert!(worst < 1e-4 * floor.abs(), "worst {worst} Pa of {floor} Pa");
    }
}
