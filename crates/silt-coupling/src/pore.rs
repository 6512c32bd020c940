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
//! the step, and the same change of φ is the source of the pore-pressure equation. The packing,
//! its equilibrium and the pore pressure form a feedback faster than a step (a contracting
//! packing raises p_e, which lowers p', raises the shear number and lowers φ_eq toward φ), so
//! the step takes all three implicitly: p_e^{k+1} solves the backward-Euler equation with
//! `φ_eq(p_f − p_e^{k+1})` in its source, by Newton's method with a line search (`Compaction`);
//! the friction of the step sees `p_f − p_e^{k+1}` and the mean of `K (φ − φ_eq)` over the
//! step's relaxation. With p_e and φ of the step's start instead (explicit), the feedback
//! oscillated from step to step at the loose column's steps of a millisecond, and the packing
//! dilated to φ ≈ 0.28 where it should contract.
//!
//! What is left out: the mixture's particles keep their volume and density as φ changes (a
//! dilating packing does not swell); the liquid's relative flow carries no momentum.
//!
//! Iverson, R. M. (2000). Landslide triggering by rain infiltration. Water Resour. Res. 36(7),
//! 1897–1910. Pailha, M. & Pouliquen, O. (2009). A two-phase flow description of the initiation
//! of underwater granular avalanches. J. Fluid Mech. 633, 115–135. Boyer, F., Guazzelli, É. &
//! Pouliquen, O. (2011). Unifying suspension and granular rheology. Phys. Rev. Lett. 107, 188301.

use crate::krylov::{BlockedCg, ordered_sum};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use silt_math::Real;
use silt_operators::{Stencil, Weight};
use silt_particles::{CellOrder, MIN_ENTRIES_PER_TASK as MIN_ENTRIES};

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
        let decay = (-self.relaxation_exponent(solid_fraction, shear_rate, dt)).exp();
        target + (solid_fraction - target) * decay
    }

    /// The dilatancy friction averaged over the same relaxation: `K (φ − φ_eq)` times
    /// `(1 − e^{−r Δt}) / (r Δt)` with `r = φ γ̇ K`. The friction of the step is the mean of the
    /// packing it passes through, not that of its start, so that a step long against the
    /// relaxation time (r Δt ≳ 1) does not hold a dense packing's extra friction (or a loose
    /// one's deficit) for longer than the packing keeps it.
    #[inline]
    pub fn mean_dilatancy_friction(
        &self,
        solid_fraction: Real,
        shear_rate: Real,
        shear_number: Real,
        dt: Real,
    ) -> Real {
        let exponent = self.relaxation_exponent(solid_fraction, shear_rate, dt);
        // (1 − e^{−x})/x, with its series where the quotient loses digits.
        let mean = if exponent < 1e-6 { 1.0 - 0.5 * exponent } else { -(-exponent).exp_m1() / exponent };
        self.dilatancy_friction(solid_fraction, shear_number) * mean
    }

    /// The dilation per unit of `φ − φ_eq` over a step of the exact relaxation,
    /// `a = (1 − e^{−φ γ̇ K Δt}) / (φ Δt)` [1/s]: `∇·u_s = −(1/φ) Δφ/Δt = a (φ − φ_eq)`.
    #[inline]
    pub fn relaxation_coefficient(&self, solid_fraction: Real, shear_rate: Real, dt: Real) -> Real {
        let exponent = self.relaxation_exponent(solid_fraction, shear_rate, dt);
        if exponent < 1.0e-8 {
            // The series, which also holds as φ → 0: a → γ̇ K.
            shear_rate * self.dilatancy * (1.0 - 0.5 * exponent)
        } else {
            -(-exponent).exp_m1() / (solid_fraction * dt)
        }
    }

    /// `r Δt = φ γ̇ K Δt`, the relaxation's exponent over a step.
    #[inline]
    fn relaxation_exponent(&self, solid_fraction: Real, shear_rate: Real, dt: Real) -> Real {
        solid_fraction * shear_rate * self.dilatancy * dt
    }
}

/// Reused buffers of the pore-pressure solve (no allocation once the particle count is steady).
#[derive(Debug, Default)]
pub(crate) struct PoreSolver {
    /// p_e at the step's start [Pa].
    start: Vec<Real>,
    /// The previous Newton iterate [Pa].
    previous: Vec<Real>,
    /// The diagonal of storage and drainage, before the compaction's [Pa⁻¹ s⁻¹].
    drainage_diagonal: Vec<Real>,
    /// The Newton direction and its product with the drainage matrix.
    direction: Vec<Real>,
    product: Vec<Real>,
    /// Chunk sums of the line search's reductions.
    partial: Vec<Real>,
    system: BlockedCg<Real>,
}

/// The packing's relaxation over one step, per sediment particle, as the pore-pressure solve
/// sees it: the dilation `∇·u_s = a (φ^k − φ_eq(p'))` with `p' = max(p_f − p_e, 0)`, where
/// `a = (1 − e^{−r Δt}) / (φ^k Δt)` is the exact relaxation's (`PoreSettings::relaxed_fraction`).
/// The equilibrium fraction depends on the effective pressure through the shear number, and so
/// on the unknown p_e: a contracting packing raises p_e, which lowers p', raises the shear
/// number and lowers φ_eq toward φ, and the reverse for a dilating one. That feedback is faster
/// than a step wherever the packing is near its equilibrium, so the solve takes it implicitly.
pub(crate) struct Compaction<'a, F> {
    /// Solid fraction φ^k at the step's start.
    pub start_fraction: &'a [Real],
    /// The relaxation's coefficient `a` of each particle [1/s] (0 where it does not shear).
    pub rate: &'a [Real],
    /// The friction pressure p_f = p − p_hydrostatic, before the excess pore pressure [Pa].
    pub friction_pressure: &'a [Real],
    /// `equilibrium(i, p')`: particle i's φ_eq at effective pressure p' (its law's shear number
    /// at its strain rate).
    pub equilibrium: F,
}

impl<F: Fn(usize, Real) -> Real + Sync> Compaction<'_, F> {
    /// Particle i's dilation at excess pore pressure `pore_pressure`.
    #[inline]
    fn dilation_at(&self, i: usize, pore_pressure: Real) -> Real {
        let a = self.rate[i];
        if a == 0.0 {
            return 0.0;
        }
        let effective = (self.friction_pressure[i] - pore_pressure).max(0.0);
        a * (self.start_fraction[i] - (self.equilibrium)(i, effective))
    }

    /// Particle i's dilation at excess pore pressure `pore_pressure` and its derivative in it.
    #[inline]
    fn dilation(&self, i: usize, pore_pressure: Real) -> (Real, Real) {
        let value = self.dilation_at(i, pore_pressure);
        let (a, effective) = (self.rate[i], self.friction_pressure[i] - pore_pressure);
        if a == 0.0 || effective <= 0.0 {
            // No shear, or no contact stress (φ_eq = 0 whatever p_e does): no slope.
            return (value, 0.0);
        }
        // φ_eq rises with p'; its derivative by a centred difference, law-agnostic.
        let h = 1.0e-4 * effective;
        let slope = ((self.equilibrium)(i, effective + h) - (self.equilibrium)(i, effective - h)) / (2.0 * h);
        (value, a * slope)
    }
}

/// Relative change of p_e between Newton iterates at which the compaction's iteration stops.
const NEWTON_TOLERANCE: Real = 1.0e-6;
/// Newton iterations at most (reaching it is not an error: the last iterate stands).
const NEWTON_MAX_ITERATIONS: usize = 12;
/// Bisections of the line search's step.
const LINE_SEARCH_HALVINGS: usize = 6;

/// What one pore-pressure solve took.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct PoreReport {
    /// Newton iterations on the compaction.
    pub newton: usize,
    /// Conjugate-gradient iterations, summed over them.
    pub linear: usize,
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
    /// The order of the solve's sums (the neighbour grid's, canonical).
    pub order: CellOrder<'a>,
}

impl PoreSolver {
    /// Solves the backward-Euler pore-pressure equation
    /// `α (p_e − p_e^k)/Δt = ∇·((k/η_f) ∇p_e) − a (φ^k − φ_eq(p_f − p_e))` for `pore_pressure`
    /// (in: p_e^k, the first guess; out: p_e^{k+1}) by Newton's method on the compaction term,
    /// each linear system to a relative residual `tolerance`. The compaction is increasing in
    /// p_e, so that every Newton system keeps the symmetric positive definite form of
    /// drainage and storage.
    pub(crate) fn solve<W: Weight, F: Fn(usize, Real) -> Real + Sync>(
        &mut self,
        settings: &PoreSettings,
        system: &PoreSystem<'_, W>,
        compaction: &Compaction<'_, F>,
        pore_pressure: &mut [Real],
        tolerance: Real,
        max_iterations: usize,
    ) -> PoreReport {
        let n = pore_pressure.len();
        let s = &system.stencil;
        let scale = 2.0 * silt_math::DIM_REAL / (s.reference.lambda * s.reference.n0);
        let storage = settings.compressibility / system.dt;
        let (sediment, liquid, phi) = (system.sediment, system.liquid, system.solid_fraction);
        let conductivity = |i: usize| settings.permeability(phi[i]) / settings.fluid_viscosity;
        let pairs_per_row =
            silt_particles::disordered_pairs_per_row(s.weight.influence_radius(), s.reference.particle_spacing);
        self.system.assemble(n, pairs_per_row, |i, pairs| {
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
            (storage + sum, 0.0)
        });
        self.drainage_diagonal.clear();
        self.drainage_diagonal.extend_from_slice(self.system.diagonal());
        self.start.clear();
        self.start.extend_from_slice(pore_pressure);
        let mut report = PoreReport::default();
        while report.newton < NEWTON_MAX_ITERATIONS {
            report.newton += 1;
            self.previous.clear();
            self.previous.extend_from_slice(pore_pressure);
            let (drainage, start, current) = (&self.drainage_diagonal, &self.start, &self.previous);
            self.system.reset_diagonal(|i| {
                if !sediment[i] {
                    return (1.0, 0.0);
                }
                // D(p) ≈ D(p^m) + D'(p^m) (p − p^m).
                let (dilation, slope) = compaction.dilation(i, current[i]);
                (drainage[i] + slope, storage * start[i] - dilation + slope * current[i])
            });
            // One process only (a split run refuses the pore module: its line search's sums too
            // would need the processes).
            report.linear += self.system.solve(system.order, pore_pressure, tolerance, max_iterations, None);
            // The Newton direction d = p_N − p^m, then the step t d that minimises, along d, the
            // convex functional whose gradient is the equation F(p) = A p − (α/Δt) p^k + D(p)
            // (A: storage and drainage): g(t) = dᵀ F(p^m + t d) rises with t from g(0) < 0, so
            // its root in (0, 1], or the full step where g(1) ≤ 0. A plain Newton step cycles
            // between the two sides of p' = 0, where φ_eq's slope jumps from infinite to 0.
            self.direction.clear();
            self.direction.extend(pore_pressure.iter().zip(current).map(|(p, q)| p - q));
            self.product.resize(n, 0.0);
            // A = the Newton matrix less its compaction slopes; the slopes' terms are in g.
            self.system.reset_diagonal(|i| (drainage[i], 0.0));
            self.system.apply(&self.direction, &mut self.product);
            let (d, product) = (&self.direction, &self.product);
            let partial = &mut self.partial;
            let curvature = ordered_sum(system.order, partial, |i| if sediment[i] { d[i] * product[i] } else { 0.0 });
            // dᵀ(A p^m − (α/Δt) p^k), taking dᵀA p^m as (A d)ᵀ p^m (A is symmetric).
            let linear = ordered_sum(system.order, partial, |i| {
                if sediment[i] { product[i] * current[i] - d[i] * storage * start[i] } else { 0.0 }
            });
            let slope_at = |t: Real, partial: &mut Vec<Real>| {
                linear
                    + t * curvature
                    + ordered_sum(system.order, partial, |i| {
                        if sediment[i] { d[i] * compaction.dilation_at(i, current[i] + t * d[i]) } else { 0.0 }
                    })
            };
            let step = if slope_at(1.0, partial) <= 0.0 {
                1.0
            } else {
                // Bisection: g is monotone, and a step within 1/64 of the minimiser's is enough
                // for the next Newton iteration.
                let (mut low, mut high) = (0.0, 1.0);
                for _ in 0..LINE_SEARCH_HALVINGS {
                    let mid = 0.5 * (low + high);
                    if slope_at(mid, partial) > 0.0 { high = mid } else { low = mid }
                }
                0.5 * (low + high)
            };
            if step < 1.0 {
                pore_pressure
                    .par_iter_mut()
                    .zip(current.par_iter().zip(d.par_iter()))
                    .with_min_len(MIN_ENTRIES)
                    .for_each(|(p, (q, d))| *p = q + step * d);
            }
            let (change, size) = pore_pressure
                .par_iter()
                .zip(self.previous.par_iter())
                .with_min_len(MIN_ENTRIES)
                .map(|(p, q)| ((p - q).abs(), p.abs()))
                .reduce(|| (0.0, 0.0), |a, b| (a.0.max(b.0), a.1.max(b.1)));
            if change <= NEWTON_TOLERANCE * size.max(1.0) {
                break;
            }
        }
        report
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
        // The step's mean friction: its start's for a short step; for any step, K times the
        // mean of φ − φ_eq over the exact relaxation (checked by the trapezoid rule).
        assert!((s.mean_dilatancy_friction(phi, rate, 0.0, dt) / s.dilatancy_friction(phi, 0.0) - 1.0).abs() < 1e-5);
        let (long, slices) = (0.2, 20_000);
        let h = long / slices as Real;
        let mut integral = 0.0;
        for k in 0..slices {
            let (a, b) = (
                s.relaxed_fraction(phi, rate, 0.0, k as Real * h),
                s.relaxed_fraction(phi, rate, 0.0, (k + 1) as Real * h),
            );
            integral += 0.5 * h * s.dilatancy * (a + b - 2.0 * 0.585);
        }
        let mean = s.mean_dilatancy_friction(phi, rate, 0.0, long);
        assert!((mean - integral / long).abs() < 1e-7 * mean, "{mean} vs {}", integral / long);
        assert!(mean < 0.75 * s.dilatancy_friction(phi, 0.0), "a long step relaxes: {mean}");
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
        // A dilation that does not depend on p_e: a = 1/s, φ_eq = φ − D whatever p'.
        let unit = sediment.iter().map(|&s| if s { 1.0 } else { 0.0 }).collect::<Vec<_>>();
        let friction_pressure = vec![1.0e3; n];
        let compaction = Compaction {
            start_fraction: &phi,
            rate: &unit,
            friction_pressure: &friction_pressure,
            equilibrium: |_, _| 0.6 - rate,
        };
        let mut solver = PoreSolver::default();
        let system = PoreSystem {
            stencil,
            sediment: &sediment,
            liquid: &liquid,
            solid_fraction: &phi,
            dt: 1.0,
            order: search.cell_columns(),
        };
        let mut pore = vec![0.0; n];
        let report = solver.solve(&settings, &system, &compaction, &mut pore, 1e-10, 2000);
        // Linear in p_e: the second Newton iteration confirms the first.
        assert_eq!(report.newton, 2, "{report:?}");
        assert!(report.linear > 0 && report.linear < 4000, "{report:?}");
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

    /// An undrained layer (no pore liquid, impervious all round, periodic in x) of a loose
    /// packing sheared uniformly: every particle solves the same scalar equation
    /// `α (p − p^k)/Δt = −a (φ − φ_eq(p_f − p))` with the μ(I_v) form of φ_eq, whose slope jumps
    /// from infinite to 0 where p' reaches 0. The Newton iteration with its line search lands
    /// on the root that bisection finds, for a short step (little p_e) and for a long one, whose
    /// root nears the quasi-static balance φ_eq(p') = φ, p' = η_f γ̇ / (φ_c/φ − 1)² = 9 Pa, a
    /// few pascals from the kink.
    #[test]
    fn the_compaction_feedback_is_solved_implicitly_at_its_kink() {
        let l0 = 1.0e-3;
        let weight = Kernel::Wendland1995.with_radius(2.1 * l0);
        let reference = Reference::from_lattice(&weight, l0);
        let (columns, rows) = (20, 10);
        let positions: Vec<Vec2> = (0..rows)
            .flat_map(|j| (0..columns).map(move |i| vec2((i as Real + 0.5) * l0, (j as Real + 0.5) * l0)))
            .collect();
        let n = positions.len();
        let mut search = NeighbourSearch::periodic_x(
            Vec2::new(0.0, -l0),
            Vec2::new(columns as Real * l0, (rows + 1) as Real * l0),
            2.1 * l0,
        );
        let mut list = NeighbourList::default();
        search.build(&positions, &mut list);
        let stencil = Stencil { neighbours: &list, positions: &positions, weight, reference };
        let mut settings = beads();
        settings.critical_fraction = 0.595;
        settings.dilatancy = 20.0;
        settings.compressibility = 1.0e-4;
        let (sediment, liquid) = (vec![true; n], vec![false; n]);
        let (phi0, shear_rate, fluid_viscosity, friction) = (0.55, 5.0, 0.012, 20.0);
        let phi = vec![phi0; n];
        let equilibrium = |_: usize, effective: Real| {
            let number = if effective > 0.0 { fluid_viscosity * shear_rate / effective } else { Real::INFINITY };
            settings.equilibrium_fraction(number)
        };
        for dt in [2.0e-4, 5.0e-2] {
            let a = settings.relaxation_coefficient(phi0, shear_rate, dt);
            let rates = vec![a; n];
            let friction_pressure = vec![friction; n];
            let compaction =
                Compaction { start_fraction: &phi, rate: &rates, friction_pressure: &friction_pressure, equilibrium };
            let system = PoreSystem {
                stencil,
                sediment: &sediment,
                liquid: &liquid,
                solid_fraction: &phi,
                dt,
                order: search.cell_columns(),
            };
            let mut pore = vec![0.0; n];
            let report = PoreSolver::default().solve(&settings, &system, &compaction, &mut pore, 1e-12, 500);
            // The scalar root by bisection: f rises with p.
            let storage = settings.compressibility / dt;
            let f = |p: Real| storage * p + compaction.dilation_at(0, p);
            let (mut low, mut high) = (0.0, 10.0 * friction);
            for _ in 0..200 {
                let mid = 0.5 * (low + high);
                if f(mid) > 0.0 { high = mid } else { low = mid }
            }
            let root = 0.5 * (low + high);
            let worst = pore.iter().map(|p| (p - root).abs()).fold(0.0, Real::max);
            assert!(worst < 1e-3 * root, "dt {dt}: worst {worst} Pa of {root} Pa ({report:?})");
            assert!(report.newton < NEWTON_MAX_ITERATIONS, "dt {dt}: {report:?}");
            let quasi_static = fluid_viscosity * shear_rate / (settings.critical_fraction / phi0 - 1.0).powi(2);
            if dt > 1e-3 {
                // Near the balance: within a pascal of p' = 9 Pa.
                assert!((friction - root - quasi_static).abs() < 1.0, "{root} Pa, balance at p' = {quasi_static} Pa");
            } else {
                assert!(root < 0.5 * friction, "{root}");
            }
        }
    }
}
