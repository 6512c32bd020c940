//! The configuration of a simulation: its parameters, phases and bodies, and why a setup
//! cannot run.

use crate::friction::FrictionPressure;
use crate::health::HealthLimits;
use crate::viscous::ViscousSolver;
use serde::{Deserialize, Serialize};
use silt_geometry::Motion;
use silt_math::{Real, Vec2};
use silt_operators::{Kernel, Reference};
use silt_pressure::PressureGradient;
use silt_rheology::{Material, Smagorinsky};

/// Coefficients of the three time-step limits (METHOD.md §4).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeStepLimits {
    /// CFL number C_cfl in Δt ≤ C_cfl l0 / (c0 + |u|max) for a method with a sound speed c0
    /// (weakly compressible). Default 0.2.
    #[serde(default = "default_cfl")]
    pub cfl: Real,
    /// CFL number on the flow speed alone, Δt ≤ C l0 / |u|max, for a method without a sound speed
    /// (semi-implicit). Default 0.3; the stability map's dam break is stable at 0.5 and diverges
    /// at 1. 0.4 was measured on every case of the quick validation under PPE against 0.3
    /// (Chebyshev iteration, 2026-12-24): the dam break takes 1.3 times fewer steps (1,316 →
    /// 1,028 to 1 s at l0 0.02 m), its front speed error at the finest quick spacing 0.9 → 1.8 %,
    /// column height 1.25 → 1.39 %; Lobovsky sensor-1 mean after arrival (median of three)
    /// 11.8 → 6.7 % off, its peak 217 → 75 % high, sensor-2 mean 8.8 → 17 % off; hydrostatic
    /// bottom-pressure noise 0.39 → 0.35 % of ρgH, observed order 2.06 → 1.83; two-layer order
    /// 1.39 → 1.14; inclined plane 24° 6.4 → 6.0 %, 26° 6.4 → 4.9 %, order 1.34 → 1.40; granular
    /// collapse a = 2 height 13.7 → 9.5 %; submerged loose collapse front 5.5 → 2.2 %, t90 34 →
    /// 10 %; dense runout 21.6 → 19.8 % short; Bingham order 0.88 → 0.87. It is not the default
    /// because a μ(I) layer at rest then stands on the wrong pressure (silt-scene's
    /// `rest_pressure` test, l0 5 mm): pressure over the weight above, row pair by row pair from
    /// the bed up, 0.954 to 1.062 at 0.3, 0.926 to 1.099 at 0.4 (tolerance 7 %): the balanced
    /// viscous splitting's error grows with the step. The dam break, water only, takes 0.4 in
    /// its scene. (At 0.2 and 0.4 under the former Jacobi sweeps, the hydrostatic tank's bottom
    /// pressure was 0.3 % and 1.0 % low.)
    #[serde(default = "default_flow_cfl")]
    pub flow_cfl: Real,
    /// Viscous number C_v in Δt ≤ C_v ρ l0² / η_max. Default 0.125.
    #[serde(default = "default_viscous")]
    pub viscous: Real,
    /// Body-force number C_f in Δt ≤ C_f sqrt(l0 / |f|max). Default 0.25.
    #[serde(default = "default_force")]
    pub force: Real,
    /// Upper bound on Δt [s], if any.
    #[serde(default)]
    pub max_dt: Option<Real>,
    /// Floor [m/s] on the speed in the flow CFL limit, Δt ≤ `flow_cfl` l0 / max(|u|max, floor),
    /// for a method without a sound speed: without it nothing but the body force limits Δt
    /// while the fluid is still at rest. Given as a speed rather than a step, so that it scales
    /// with the particle spacing (a refinement run keeps its own CFL number). A weakly
    /// compressible run ignores it (its sound speed already bounds the step). Default none;
    /// `Scene::with_pressure_method` sets the speed the WC scene expected, c0/10.
    #[serde(default)]
    pub flow_speed_floor: Option<Real>,
}

fn default_cfl() -> Real {
    0.2
}
fn default_flow_cfl() -> Real {
    0.3
}
fn default_viscous() -> Real {
    0.125
}
fn default_force() -> Real {
    0.25
}

impl Default for TimeStepLimits {
    fn default() -> Self {
        Self {
            cfl: default_cfl(),
            flow_cfl: default_flow_cfl(),
            viscous: default_viscous(),
            force: default_force(),
            max_dt: None,
            flow_speed_floor: None,
        }
    }
}

/// Monaghan artificial viscosity settings (see `silt_operators::ArtificialViscosity`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArtificialViscositySettings {
    /// α_AV between fluid particles (0.01 to 0.1 is usual).
    pub coefficient: Real,
    /// Scale of α_AV between fluid and wall particles (default 1, as between fluid particles;
    /// 0 gives free-slip walls).
    #[serde(default = "default_wall_factor")]
    pub wall_factor: Real,
    /// Signal speed c̄ [m/s] of the term for a pressure method without a sound speed (the
    /// semi-implicit one); a weakly compressible run uses its c0 and ignores this. Giving the PPE
    /// the c0 of the WC run gives both methods the same numerical dissipation.
    #[serde(default)]
    pub signal_speed: Option<Real>,
}

fn default_wall_factor() -> Real {
    1.0
}

/// Fickian particle shifting (Lind et al. 2012, with the velocity-scaled coefficient of Skillen
/// et al. 2013): after each step every fluid particle moves down the gradient of the particle
/// concentration `C = n/n0`, `δr = −D ∇C` with `D = A l0 |u| Δt`, which keeps the arrangement
/// regular where the flow would disorder it (the plain MPS operators are consistent only on a
/// regular one). Particles at the free surface (`n/n0 < free_surface`) do not shift, so that the
/// surface does not diffuse outwards (a tangential shift there, with the corrected normal, made
/// the WC dam break gain energy and diverge: not yet solved); at an interface with another phase
/// the shift is taken only along it, so that sand does not diffuse into water. The velocity is
/// corrected to first order for the shift, `u += ∇u · δr`.
///
/// # References
/// Lind, S.J., Xu, R., Stansby, P.K. & Rogers, B.D. (2012). Incompressible smoothed particle
/// hydrodynamics for free-surface flows: a generalised diffusion-based algorithm for stability
/// and validations for impulsive flows and propagating waves. J. Comput. Phys. 231, 1499–1523.
/// doi:10.1016/j.jcp.2011.10.027
/// Skillen, A., Lind, S., Stansby, P.K. & Rogers, B.D. (2013). Incompressible smoothed particle
/// hydrodynamics (SPH) with reduced temporal noise and generalised Fickian smoothing applied to
/// body–water slam and efficient wave–body interaction. Comput. Methods Appl. Mech. Engrg. 265,
/// 163–173.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShiftingSettings {
    /// `A` in `D = A l0 |u| Δt` (Skillen et al. take 1 to 6; default 2).
    #[serde(default = "default_shift_coefficient")]
    pub coefficient: Real,
    /// Largest shift per step, in spacings (default 0.1).
    #[serde(default = "default_max_shift")]
    pub max_shift: Real,
    /// `n/n0` below which a particle is at the free surface (default 0.95).
    #[serde(default = "default_shift_surface")]
    pub free_surface: Real,
}

fn default_shift_coefficient() -> Real {
    2.0
}
fn default_max_shift() -> Real {
    0.1
}
fn default_shift_surface() -> Real {
    0.95
}

/// How the fractional step of METHOD.md §4 shares the pressure gradient between the predictor
/// and the correction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum PressureSplitting {
    /// The paper's: the predictor takes `−(1 − α)∇p^k`, the correction `−α∇p^{k+1}`
    /// (α = 1: a pressure-free predictor, Chorin's projection).
    Relaxed {
        /// α ∈ [0, 1], the share of the new pressure's gradient.
        alpha: Real,
    },
    /// Incremental (Goda 1979; van Kan 1986): the predictor takes the whole `−∇p^k`, at x^k, and
    /// the correction only the change, `−(∇p^{k+1} − ∇p^k)`, the new gradient at x*. The step's
    /// velocity still gets the whole `−∇p^{k+1}`, but x* already carries the last pressure, so
    /// that n* and u*, which the new pressure is computed from, are not those of a step without
    /// pressure. The pressure-free predictor's splitting error put the granular collapse heights
    /// 15–30 % below the scaling law at the usual step, falling only with Δt (issue 14). A PPE
    /// solves for the whole `p^{k+1}` with the applied gradient in its source
    /// ([`silt_pressure::PressureInput::applied_gradient`]).
    Incremental,
}

impl Default for PressureSplitting {
    /// The paper's, with α = 1.
    fn default() -> Self {
        PressureSplitting::Relaxed { alpha: 1.0 }
    }
}

impl PressureSplitting {
    /// The share of `∇p^{k+1}` the correction takes on top of what the predictor applied.
    pub fn correction_share(self) -> Real {
        match self {
            PressureSplitting::Relaxed { alpha } => alpha,
            PressureSplitting::Incremental => 1.0,
        }
    }

    /// The share of `∇p^k` the predictor takes (the incremental splitting keeps the vector,
    /// which the correction and a projection's source then take back).
    pub fn predictor_share(self) -> Real {
        match self {
            PressureSplitting::Relaxed { alpha } => 1.0 - alpha,
            PressureSplitting::Incremental => 1.0,
        }
    }
}

/// Numerical and physical parameters of a run. No `Default`: the scene decides.
#[derive(Clone, Debug, PartialEq)]
pub struct Params {
    /// Weight function; its influence radius is `reference.influence_radius`.
    pub kernel: Kernel,
    /// The particle spacing l0, the influence radius r_e and the lattice constants `n0`, `λ`,
    /// `s0` of `kernel` (`Reference::from_lattice`): the one copy of l0 and r_e that the step,
    /// the operators and the pressure solver all read.
    pub reference: Reference,
    /// Gravity [m/s²].
    pub gravity: Vec2,
    /// Gravity rises smoothly from 0 over this time [s], if set, so that a resting column
    /// settles without a pressure shock.
    pub gravity_ramp_time: Option<Real>,
    /// How the fractional step shares the pressure gradient between its predictor and its
    /// correction.
    pub splitting: PressureSplitting,
    /// The discrete pressure gradient.
    pub pressure_gradient: PressureGradient,
    /// Monaghan artificial viscosity, if on (conservative gradient only).
    pub artificial_viscosity: Option<ArtificialViscositySettings>,
    /// Particle shifting after each step, if on.
    pub shifting: Option<ShiftingSettings>,
    /// Sub-particle-scale turbulence (Smagorinsky eddy viscosity, METHOD.md §6), if on.
    pub turbulence: Option<Smagorinsky>,
    /// The pressure a pressure-dependent law (μ(I)) sees.
    pub friction_pressure: FrictionPressure,
    /// The sediment's pore pressure and dilatancy, if on (needs the `SubmergedHydrostatic`
    /// friction pressure).
    pub pore_pressure: Option<crate::PoreSettings>,
    /// Explicit or implicit viscous term.
    pub viscous_solver: ViscousSolver,
    /// Time-step limits.
    pub time_step: TimeStepLimits,
    /// Fluid particles must stay inside this box [m] (lower-left, upper-right).
    pub domain: (Vec2, Vec2),
    /// Whether x is periodic over the domain's width: particles leaving one side come back at the
    /// other and interact across the seam. The walls must then be periodic too (sampled over one
    /// period).
    pub periodic_x: bool,
    /// Extra neighbour-search radius [m] beyond r_e, so that one list serves x^k and x*.
    pub neighbour_skin: Real,
    /// Reorder particles by cell every this many steps (0: never).
    pub reorder_interval: u64,
    /// Divergence limits.
    pub health: HealthLimits,
}

/// A material phase: rest density and constitutive law.
#[derive(Clone, Debug, PartialEq)]
pub struct Phase {
    /// Name from the scene.
    pub name: String,
    /// Rest density ρ [kg/m³].
    pub rest_density: Real,
    /// Constitutive law.
    pub material: Material,
}

/// A solid body's motion and whether it is still there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// Prescribed motion.
    pub motion: Motion,
    /// False once a gate has been removed.
    pub present: bool,
}

/// Setup that cannot run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SetupError {
    /// No fluid particle.
    #[error(
        "the scene has no fluid particle: check that the fluid regions lie inside the domain and outside every wall"
    )]
    NoFluid,
    /// A particle refers to a phase that does not exist.
    #[error("particle refers to phase {0}, but only {1} phases are defined")]
    UnknownPhase(u16, usize),
    /// A boundary particle refers to a body that does not exist.
    #[error("boundary particle refers to body {0}, but only {1} bodies are defined")]
    UnknownBody(u32, usize),
    /// An open boundary that cannot work as given.
    #[error("{0}")]
    OpenBoundary(String),
    /// `Params::reference` does not belong to `Params::kernel` at its spacing and radius.
    #[error(
        "the reference's n0 = {0} is not the lattice value {1} of the kernel at its spacing and radius: build it with `Reference::from_lattice`"
    )]
    ReferenceMismatch(Real, Real),
    /// The scene needs a physics module this build was compiled without.
    #[error("this build of Silt has the physics modules compiled out (feature `modules`), and the scene needs {0}")]
    ModuleCompiledOut(String),
    /// The pore-pressure module cannot run as given.
    #[error("pore pressure: {0}")]
    PorePressure(String),
    /// The pressure method cannot take the chosen splitting.
    #[error("pressure splitting: {0}")]
    Splitting(String),
    /// The scene cannot run split over several processes (yet).
    #[error("this scene cannot run on several processes: it has {0}")]
    NotSplittable(String),
}
