//! Pressure solvers behind one interface.
//!
//! Owns the [`PressureSolver`] trait, its input and report types, and the implementations:
//! [`WeaklyCompressible`] (Tait's equation of state, METHOD.md §5) and [`SemiImplicit`] (a
//! pressure Poisson equation assembled pairwise and solved with faer). The scene chooses one through [`PressureScheme`].
//! Solvers know particle kinds and the stencil, but not materials, geometry or the time loop.

#![warn(missing_docs)]

mod ppe;
mod wc;

pub use ppe::{
    Assembly, ConsistentIteration, LinearSolver, PpeParams, SemiImplicit, Source, System, default_max_density_error,
};
pub use wc::{DERIVED_MACH, SoundSpeed, WallPressure, WcParams, WeaklyCompressible};

use serde::{Deserialize, Serialize};
use silt_math::{Real, Vec2};
use silt_operators::{KernelWeight, Stencil};
use silt_particles::{CellOrder, Kind};
use std::ops::Range;

/// What a pressure solver may read: the predicted state of METHOD.md §4.
#[derive(Clone, Copy, Debug)]
pub struct PressureInput<'a> {
    /// Neighbours, predicted positions `x*`, weight and `n0`, `λ`.
    pub stencil: Stencil<'a, KernelWeight>,
    /// Every particle of the stencil's last build, column by column of its grid in canonical
    /// order: a global solve takes its sums in this order, so that they depend neither on the
    /// thread count nor on the store's order nor on how many processes share the domain.
    pub order: CellOrder<'a>,
    /// Predicted number density `n*`.
    pub number_density: &'a [Real],
    /// Predicted velocity `u*` [m/s].
    pub velocity: &'a [Vec2],
    /// Rest density of each particle [kg/m³].
    pub rest_density: &'a [Real],
    /// Fluid, wall or dummy.
    pub kind: &'a [Kind],
    /// Time step Δt [s].
    pub dt: Real,
    /// Gravity [m/s²], for pressures extrapolated from the fluid onto walls.
    pub gravity: Vec2,
    /// `Some(ρ)` when the caller knows that every fluid and wall particle has rest density ρ
    /// (from its materials), which spares a solver the scan for a second density; `None` when
    /// they differ or it is not known.
    pub uniform_density: Option<Real>,
    /// The pressure gradient [Pa/m] the predictor already applied to `u*` and `x*`, per particle
    /// (the incremental splitting: the correction then applies `∇p^{k+1}` less this); `None`:
    /// the predictor applied none of `p^{k+1}`'s gradient. An equation of state does not need it;
    /// a projection puts its effect on n* into the source, since the correction's displacement
    /// is the new gradient less this one.
    pub applied_gradient: Option<&'a [Vec2]>,
    /// Pressure [Pa] held fixed where the entry is finite (an outlet buffer under a given water
    /// level: a Dirichlet condition), NaN where the solver decides; `None`: nowhere.
    pub prescribed: Option<&'a [Real]>,
}

impl PressureInput<'_> {
    /// The pressure fixed at particle `i`, if any.
    #[inline]
    pub fn prescribed_at(&self, i: usize) -> Option<Real> {
        self.prescribed.map(|p| p[i]).filter(|p| p.is_finite())
    }

    /// The part of this input that does not depend on the number density.
    pub fn geometry(&self) -> PredictedGeometry<'_> {
        PredictedGeometry {
            stencil: self.stencil,
            velocity: self.velocity,
            rest_density: self.rest_density,
            uniform_density: self.uniform_density,
            kind: self.kind,
        }
    }
}

/// The predicted state before its number density is known: what a solver may read to take `n*`
/// and its own pair geometry in one pass over the neighbours
/// ([`PressureSolver::number_density_with_geometry`]).
#[derive(Clone, Copy, Debug)]
pub struct PredictedGeometry<'a> {
    /// Neighbours, predicted positions `x*`, weight and `n0`, `λ`.
    pub stencil: Stencil<'a, KernelWeight>,
    /// Predicted velocity `u*` [m/s].
    pub velocity: &'a [Vec2],
    /// Rest density of each particle [kg/m³].
    pub rest_density: &'a [Real],
    /// `Some(ρ)` when every fluid and wall particle has rest density ρ (see
    /// [`PressureInput::uniform_density`]).
    pub uniform_density: Option<Real>,
    /// Fluid, wall or dummy.
    pub kind: &'a [Kind],
}

/// What one pressure solve reports (written to `diagnostics.csv`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PressureReport {
    /// Iterations of an iterative solver (0 for an equation of state or a direct solve).
    pub iterations: usize,
    /// Relative residual of a linear solve (0 for an equation of state).
    pub relative_residual: Real,
    /// Particles treated as free surface (p = 0).
    pub n_free_surface: usize,
}

/// Why a pressure solve failed.
#[derive(Debug, thiserror::Error)]
pub enum PressureError {
    /// The computed pressure is not finite.
    #[error("pressure is not finite at particle index {index} (n*/n0 = {density_ratio})")]
    NotFinite {
        /// Local particle index.
        index: usize,
        /// Its n*/n0.
        density_ratio: Real,
    },
    /// The pressure matrix could not be built.
    #[error("the pressure matrix could not be assembled: {0}")]
    Assembly(String),
    /// The pressure matrix is singular (e.g. a closed tank with no free surface fixes no pressure
    /// level).
    #[error("the pressure system is singular ({0}): a closed domain needs a free surface or an open boundary")]
    Singular(String),
    /// An iterative solve did not converge, or a direct solve left a large residual.
    #[error("the pressure solve did not converge: {0}")]
    NotConverged(String),
}

/// A solve whose store is one slab of a domain split over several processes (issue 17), with
/// halo copies of its neighbours' particles: what a global iteration needs beyond its own rows.
pub trait Spread {
    /// The columns of [`PressureInput::order`] whose particles this process owns: its sums are
    /// over these columns' particles (each particle of the domain is owned by one process).
    fn own_columns(&self) -> Range<usize>;

    /// The sums over every process of `width` quantities given per own column
    /// (`partials[k * width + q]`, column after column), added from zero one column after the
    /// other in column order: the bits one process gets summing all columns in order.
    fn column_sums(&mut self, partials: &[Real], width: usize, sums: &mut [Real]);

    /// The largest `local` over the processes.
    fn max(&mut self, local: Real) -> Real;

    /// Overwrites every halo copy's entry of `values` (one per local particle) with its owner's.
    fn refresh(&mut self, values: &mut [Real]);
}

/// A pressure method: computes `p^{k+1}` for every particle from the predicted state.
pub trait PressureSolver: Send {
    /// Writes the new pressure of every particle. On a split run (`spread`), the store is one
    /// process's slab with its halo copies, and every process calls this at once: the pressure
    /// of the slab's own particles is then what one process computes for the whole domain, and
    /// the copies' is their owners'.
    fn solve(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        spread: Option<&mut dyn Spread>,
    ) -> Result<PressureReport, PressureError>;

    /// Why this method cannot run split over processes, if it cannot (an assembled global
    /// system, say). A method that reads only a particle's neighbours, or takes every sum and
    /// neighbour value of a global iteration through its [`Spread`], returns `None`.
    fn unsplittable(&self) -> Option<&'static str> {
        Some("a pressure method that takes no split run")
    }

    /// Why this method cannot take an [`PressureInput::applied_gradient`] (the incremental
    /// splitting), if it cannot. `None` by default: a method that computes the pressure from the
    /// predicted state alone (an equation of state) needs nothing of it.
    fn incremental_unsupported(&self) -> Option<&'static str> {
        None
    }

    /// Columns of halo a split run needs for this method's solve beyond the step's chain of
    /// neighbour-reading stages, which counts one for the pressure (the weakly compressible
    /// method's extrapolated wall pressure). 0 unless the solve reads further out.
    fn extra_halo_columns(&self) -> usize {
        0
    }

    /// How the rest of the step treats this method (see [`Policy`]).
    fn policy(&self) -> Policy;

    /// Writes the conservative pressure gradient `(d/s0) Σ_j (p_i + p_j)(−w'(r_ij)/r_ij) x_ij`
    /// of `pressure`, over the neighbours that carry pressure (not the dummy layers), for the
    /// rows in `fluid` (zero elsewhere), at the positions of the last [`solve`](Self::solve),
    /// from pair geometry the solve kept, and returns true. Without artificial viscosity or a
    /// compression weight this is the correction's gradient, so the step need not pass over
    /// the neighbour list again. Only valid until the positions change; false (and `out` as it
    /// was) when the method keeps no such geometry, the default.
    fn gradient_at_solve(&self, fluid: &[bool], pressure: &[Real], out: &mut [Vec2]) -> bool {
        let _ = (fluid, pressure, out);
        false
    }

    /// Writes the number density `n_i = Σ_{j≠i} w_ij` of every particle at `geometry`'s
    /// positions, the sums of `silt_operators::number_density` in its order (the same bits),
    /// while keeping the pair geometry that the next [`solve`](Self::solve) at these positions
    /// needs, in the same pass over the neighbours; returns true. The next solve must be at these
    /// positions, with this geometry's kinds, velocities and rest densities. False (and `out` as
    /// it was) when the method keeps no pair geometry, the default: the caller takes `n` itself.
    fn number_density_with_geometry(&mut self, geometry: &PredictedGeometry<'_>, out: &mut [Real]) -> bool {
        let _ = (geometry, out);
        false
    }

    /// Approximate heap bytes the solver keeps between steps (its caches and scratch).
    fn heap_bytes(&self) -> usize {
        0
    }
}

/// A pressure method by name: the CLI's `--pressure`, the validation's method folders and every
/// report say `wc` or `ppe`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Method {
    /// Weakly compressible: Tait's equation of state (`wc`).
    Wc,
    /// Semi-implicit: a pressure Poisson equation (`ppe`).
    Ppe,
}

impl Method {
    /// Both methods, in report order.
    pub const ALL: [Method; 2] = [Method::Wc, Method::Ppe];

    /// The short name, `"wc"` or `"ppe"`.
    pub fn name(self) -> &'static str {
        match self {
            Method::Wc => "wc",
            Method::Ppe => "ppe",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// A name that is not a pressure method.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("unknown pressure method `{0}`: use `wc` or `ppe`")]
pub struct UnknownMethod(pub String);

impl std::str::FromStr for Method {
    type Err = UnknownMethod;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Method::ALL.into_iter().find(|m| m.name() == name).ok_or_else(|| UnknownMethod(name.to_string()))
    }
}

/// Which discrete pressure gradient drives the particles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum PressureGradient {
    /// `(d/s0) Σ (p_i + p_j) |w'| e_ij` (`silt_operators::gradient_conservative`): equal and
    /// opposite pair forces that are the exact derivative of the elastic energy, so weakly
    /// compressible runs stay stable. The default.
    #[default]
    Conservative,
    /// The paper's eq. 4, `(d/n0) Σ (p_j − p̂_i) w/r e_ij` with `p̂_i` the local minimum
    /// (`silt_operators::gradient_min`). Not energy-consistent: with weakly compressible pressure it
    /// gains energy and diverges within a fraction of a second in our hydrostatic and dam-break
    /// tests; kept for comparison and for the semi-implicit solver.
    MinStabilised,
}

/// The speed that limits the time step through the CFL condition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CflSignal {
    /// Sound waves at `c0` [m/s] on top of the flow: `Δt ≤ C_cfl l0 / (c0 + |u|max)`.
    Acoustic(Real),
    /// The flow speed alone, `Δt ≤ C_flow l0 / |u|max` (the pressure is found implicitly).
    Flow,
}

/// How an open-boundary buffer (an inlet's or an outlet's without a water level) gets its
/// pressure in the solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BufferPressure {
    /// Prescribed from the fluid beside the section (zero normal gradient of the piezometric
    /// pressure): an equation of state gives a buffer's perfect lattice no pressure of its own.
    FromAdjacentFluid,
    /// Solved for, as a wall row of the method's system.
    SolvedAsWall,
}

/// What a pressure method states about itself, so that the time step never infers it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Policy {
    /// Which method this is.
    pub method: Method,
    /// The signal speed of the CFL condition.
    pub cfl_signal: CflSignal,
    /// The signal speed `c̄` [m/s] of artificial viscosity when the method has one of its own
    /// (its sound speed); `None`: the scene's `signal_speed`, or 0.
    pub artificial_viscosity_speed: Option<Real>,
    /// The pressure gradient a scene gets when it names none.
    pub default_gradient: PressureGradient,
    /// How open-boundary buffers get their pressure.
    pub buffer_pressure: BufferPressure,
    /// Whether dummy particles carry a pressure that the gradient should use (walls whose every
    /// layer takes the fluid's pressure); otherwise they only fill the number density.
    pub dummies_carry_pressure: bool,
    /// Where the fluid's number density given to the solver comes from.
    pub density_evolution: DensityEvolution,
    /// Whether the conservative gradient and the viscous term weight each pair by the
    /// compression of both particles, `(n0 / max(n_i, n0)) (n0 / max(n_j, n0))` with the number
    /// density the pressures came from (`silt_operators::gradient_conservative_rows`,
    /// `silt_operators::viscous_term_weighted`): a method whose fluid compresses then pushes,
    /// and shears, a compressed particle with the stresses of its own density, not those of
    /// the rest lattice.
    pub compression_weight: bool,
}

/// Where the number density `n*` that a solver turns into pressure comes from, for fluid
/// particles (boundary particles always take theirs from the positions).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum DensityEvolution {
    /// `n*_i = Σ_j w(|x*_j − x*_i|)` from the predicted positions (plain MPS).
    #[default]
    Positions,
    /// Carried by the continuity equation with a diffusive term (δ-MPS, the MPS form of the
    /// δ-SPH term of Molteni & Colagrossi 2009 with the correction of Antuono et al. 2010):
    /// `dn_i/dt = Σ_j w'(r_ij) e_ij · (u_j − u_i) + δ c0 l0 ⟨∇²n⟩°_i`, where the first term is
    /// the exact rate of change of `Σ_j w_ij` and `⟨∇²n⟩°_i = (2d/(λ n0)) Σ_j [n_j − n_i −
    /// ½ (∇n_i + ∇n_j) · x_ij] w_ij` over fluid neighbours, with the corrected gradients `∇n`: it
    /// vanishes for a linear (hydrostatic) profile and conserves `Σ n`. It damps the pressure
    /// noise of the equation of state; fluid particles start at `n0`.
    ///
    /// Not for flows yet (issue 14, quick validation under WC with δ = 0.1 against
    /// [`DensityEvolution::Positions`]): it calms a tank at rest (hydrostatic bottom-pressure
    /// noise 0.13 % of ρgH against 0.30 %, residual speed 0.11 % of √(gH) against 0.45 %; the
    /// two-layer tank likewise) and brings the Lobovsky arrival within 2.3 % (7.4 %), but the
    /// pressure no longer resists particles clustering in a shearing flow: the Poiseuille film's
    /// velocity error is 9.3 % (0.28 %), the Bingham film's 17 % (1.3 %), the 24° μ(I) incline's
    /// 104 % (10 %), and the jet scour diverges with particles overlapping. It needs particle
    /// shifting beside it (δ+-SPH does), which is the next step: with shifting on as well the
    /// channel's drift is back to 0.39 %, the dam-break front speed within 1.3 % and the
    /// Lobovsky mean pressure after arrival within 10 %, but the films are still off (3.6 % and
    /// 9.6 %), and the WC step costs twice the plain one. A shift does not yet correct the
    /// evolved number density to first order.
    Continuity {
        /// δ (about 0.1).
        diffusion: Real,
    },
}

impl Policy {
    /// The numerical sound speed c0 [m/s], when the method has one (for reports).
    pub fn sound_speed(&self) -> Option<Real> {
        match self.cfl_signal {
            CflSignal::Acoustic(c0) => Some(c0),
            CflSignal::Flow => None,
        }
    }
}

/// The pressure methods a scene can choose, by name, with their parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum PressureScheme {
    /// Weakly compressible: Tait's equation of state on n*/n0.
    WeaklyCompressible(WcParams),
    /// Semi-implicit: a pressure Poisson equation solved with faer.
    Implicit(PpeParams),
}

impl PressureScheme {
    /// Builds the solver.
    pub fn build(&self) -> Box<dyn PressureSolver> {
        match *self {
            PressureScheme::WeaklyCompressible(params) => Box::new(WeaklyCompressible::new(params)),
            PressureScheme::Implicit(params) => Box::new(SemiImplicit::new(params)),
        }
    }

    /// The policy of the solver [`build`](Self::build) gives.
    pub fn policy(&self) -> Policy {
        match self {
            PressureScheme::WeaklyCompressible(params) => params.policy(),
            PressureScheme::Implicit(params) => params.policy(),
        }
    }

    /// Which method this is.
    pub fn method(&self) -> Method {
        self.policy().method
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_method_reads_back_from_its_name() {
        for method in Method::ALL {
            assert_eq!(method.to_string().parse::<Method>(), Ok(method));
        }
        assert_eq!(Method::Wc.to_string(), "wc");
        assert_eq!(Method::Ppe.to_string(), "ppe");
        assert_eq!("sph".parse::<Method>(), Err(UnknownMethod("sph".into())));
    }

    #[test]
    fn each_scheme_states_its_policy() {
        let wc = PressureScheme::WeaklyCompressible(WcParams {
            sound_speed: SoundSpeed::Given(20.0),
            clamp_negative: true,
            wall_pressure: Default::default(),
            density: Default::default(),
            compression_weight: true,
        });
        let policy = wc.policy();
        assert_eq!(policy.method, Method::Wc);
        assert_eq!(policy.cfl_signal, CflSignal::Acoustic(20.0));
        assert_eq!(policy.artificial_viscosity_speed, Some(20.0));
        assert_eq!(policy.buffer_pressure, BufferPressure::FromAdjacentFluid);
        assert_eq!(wc.build().policy(), policy, "the built solver states the same");
        let ppe = PressureScheme::Implicit(PpeParams::default());
        let policy = ppe.policy();
        assert_eq!((policy.method, policy.cfl_signal, policy.sound_speed()), (Method::Ppe, CflSignal::Flow, None));
        assert_eq!(policy.default_gradient, PressureGradient::Conservative);
        assert_eq!(policy.buffer_pressure, BufferPressure::SolvedAsWall);
        let laplacian = PpeParams { system: System::Laplacian, ..PpeParams::default() };
        assert_eq!(laplacian.policy().default_gradient, PressureGradient::MinStabilised);
    }
}
