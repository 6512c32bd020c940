//! The serde types of a scene file. Field names are the RON keys; units are SI.

use crate::error::Invalid;
use serde::{Deserialize, Serialize};
use silt_coupling::{
    ArtificialViscositySettings, HealthLimits, InflowVelocity, PressureGradient, Probe, ShiftingSettings,
    TimeStepLimits,
};
use silt_geometry::{Body, Point, Section, Shape};
use silt_operators::Kernel;
use silt_pressure::{PpeParams, PressureScheme, SoundSpeed};
use silt_rheology::{Material, Smagorinsky};

/// Version of the scene format this build reads.
pub const FORMAT_VERSION: u32 = 1;

/// A whole scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Short name, used in reports.
    pub name: String,
    /// Box fluid particles must stay in [m]; walls may lie outside it.
    pub domain: Domain,
    /// Initial particle spacing l0 [m], > 0.
    pub particle_spacing: f64,
    /// Weight function (default `Koshizuka1996`).
    #[serde(default = "default_kernel")]
    pub kernel: Kernel,
    /// Influence radius r_e.
    pub influence_radius: InfluenceRadius,
    /// Gravity [m/s²] (default (0, −9.81)).
    #[serde(default = "default_gravity")]
    pub gravity: Point,
    /// Ramp gravity smoothly from 0 over this time [s] (default: not set, full gravity at t = 0).
    #[serde(default)]
    pub gravity_ramp_time: Option<f64>,
    /// Materials, referred to by name from the regions.
    pub fluids: Vec<Fluid>,
    /// Initial fluid regions; where two overlap, the first wins.
    pub regions: Vec<Region>,
    /// Solid walls, slopes, obstacles and gates.
    #[serde(default)]
    pub walls: Vec<Body>,
    /// Inflows (nozzles, channel inlets), outlets and sinks (default none): the particle count
    /// then changes during the run.
    #[serde(default)]
    pub open_boundaries: Vec<OpenBoundarySpec>,
    /// Pressure method and its parameters.
    pub pressure: PressureScheme,
    /// The semi-implicit parameters a scene written for WC runs with when it is switched to PPE
    /// (`--pressure ppe`, the validation's PPE run); default `PpeParams::default()`. For a
    /// scene whose `pressure` is `Implicit` they are given there instead.
    #[serde(default)]
    pub ppe: Option<PpeParams>,
    /// How the fractional step shares the pressure gradient between predictor and correction:
    /// `Relaxed(alpha: α)` (the paper's; default α = 1) or `Incremental`
    /// (`silt_coupling::PressureSplitting`; needs, with the PPE, the `Consistent` system).
    #[serde(default)]
    pub splitting: silt_coupling::PressureSplitting,
    /// Discrete pressure gradient (default: `Conservative` with weakly compressible pressure,
    /// `MinStabilised`, the paper's eq. 4, with the semi-implicit solve, where the conservative
    /// form's pressure is noisy).
    #[serde(default)]
    pub pressure_gradient: Option<PressureGradient>,
    /// Time-step limits (defaults: CFL 0.2, viscous 0.125, force 0.25, no cap).
    #[serde(default)]
    pub time_step: TimeStepLimits,
    /// Physics switches: a scene turns on only what it needs.
    #[serde(default)]
    pub physics: Physics,
    /// Simulated end time [s], > 0.
    pub end_time: f64,
    /// What is written and how often.
    pub output: Output,
    /// Observed quantities, one column each in `diagnostics.csv`.
    #[serde(default)]
    pub probes: Vec<Probe>,
    /// Divergence limits (defaults: n/n0 ≤ 1.5, energy factor 2).
    #[serde(default)]
    pub health: HealthLimits,
    /// Numerical details with sensible defaults.
    #[serde(default)]
    pub numerics: Numerics,
}

fn default_kernel() -> Kernel {
    Kernel::Koshizuka1996
}
fn default_gravity() -> Point {
    (0.0, -9.81)
}
/// The fluid domain box [m].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// Lower-left corner [m].
    pub min: Point,
    /// Upper-right corner [m].
    pub max: Point,
    /// Periodic in x (default false): a particle leaving at `max.x` comes back at `min.x`, and
    /// walls (plates spanning the width) are sampled over one period. The width must be a whole
    /// number of spacings, `min.x` must lie on a lattice line (a multiple of the spacing) and the
    /// width must be at least three times `r_e` plus the neighbour skin.
    #[serde(default)]
    pub periodic_x: bool,
}

/// The influence radius, in spacings or in metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum InfluenceRadius {
    /// r_e = value × l0 (typical 2.1 to 4).
    Spacings(f64),
    /// r_e in metres.
    Metres(f64),
}

impl InfluenceRadius {
    /// r_e [m] for spacing l0 [m].
    pub fn metres(&self, particle_spacing: f64) -> f64 {
        match *self {
            InfluenceRadius::Spacings(k) => k * particle_spacing,
            InfluenceRadius::Metres(r) => r,
        }
    }
}

/// A material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fluid {
    /// Name the regions refer to.
    pub name: String,
    /// Rest density ρ [kg/m³], > 0 (water 1000).
    pub density: f64,
    /// Constitutive law, e.g. `Newtonian(viscosity: 1.0e-3)`.
    pub rheology: Material,
}

/// An initial fluid region.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// Name of a fluid in `fluids`.
    pub fluid: String,
    /// The region's shape (`Box` or `Polygon`).
    pub shape: Shape,
    /// Initial velocity [m/s] (default (0, 0), at rest).
    #[serde(default)]
    pub velocity: Point,
    /// Passive tracer of the region's particles (default `None`), e.g. `Layers(thickness: 0.1)`
    /// to see internal deformation in ParaView (field `tracer`).
    #[serde(default)]
    pub tracer: Tracer,
}

/// A passive marker given to a region's particles at the start.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub enum Tracer {
    /// No marker (0).
    #[default]
    None,
    /// Horizontal layers of the given thickness [m] from y = 0, marked 1 and 2 alternately.
    Layers {
        /// Layer thickness [m].
        thickness: f64,
    },
    /// One value (1 to 255) for the whole region.
    Value(u8),
}

impl Tracer {
    /// The marker of a particle starting at height `y` [m].
    pub fn at(&self, y: f64) -> u8 {
        match *self {
            Tracer::None => 0,
            Tracer::Layers { thickness } => 1 + ((y / thickness).floor() as i64).rem_euclid(2) as u8,
            Tracer::Value(v) => v,
        }
    }
}

/// An open boundary as a scene writes it (see `silt_coupling::OpenBoundary`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum OpenBoundarySpec {
    /// Particles of `fluid` enter through `section` at `velocity`, created on a lattice in a
    /// buffer behind the section (`2 r_e` rounded up to whole spacings, plus one: 6 spacings at
    /// r_e = 2.1 l0; it must lie inside the domain).
    Inflow {
        /// Name of a fluid in `fluids`.
        fluid: String,
        /// Where the flow enters and in which direction, e.g.
        /// `(centre: (0.0, 0.1), direction: (1.0, 0.0), width: 0.2)`.
        section: Section,
        /// `Uniform(speed)` [m/s] or `Profile([(offset, speed), ..])` across the section.
        velocity: InflowVelocity,
        /// Side plates of a nozzle along the buffer and this far [m] past the section (default
        /// `None`: no plates, the scene's walls bound the buffer, as in a channel).
        #[serde(default)]
        nozzle: Option<f64>,
        /// Tracer of the entering particles (default 0), to tell jet water from the rest.
        #[serde(default)]
        tracer: u8,
    },
    /// Fluid crossing `section` in its direction leaves through a buffer beyond it (which must
    /// lie inside the domain).
    Outlet {
        /// The outlet section and the outflow direction.
        section: Section,
        /// Water level [m] the buffer holds hydrostatic pressure below, the downstream control
        /// of a subcritical channel (default `None`: the pressure of the fluid before the
        /// section, for supercritical flow and jets).
        #[serde(default)]
        level: Option<f64>,
    },
    /// Fluid inside the box `[min, max]` [m] is deleted: a weir's overfall, a drain.
    Sink {
        /// Lower-left corner [m].
        min: Point,
        /// Upper-right corner [m].
        max: Point,
    },
}

/// Physics switches: a scene turns on only what it needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Physics {
    /// The material viscous term (default true).
    #[serde(default = "default_true")]
    pub viscosity: bool,
    /// Artificial viscosity (default `Off`), e.g. `Monaghan1992(coefficient: 0.05)`. It damps
    /// the acoustic noise of weakly compressible pressure; α_AV = 0.01 to 0.1 is usual. Needs the
    /// `Conservative` gradient.
    #[serde(default)]
    pub artificial_viscosity: ArtificialViscosity,
    /// Sub-particle-scale turbulence (default `Off`), e.g. `Smagorinsky(coefficient: 0.12)`:
    /// the eddy viscosity of METHOD.md §6 added to the fluids' own, which at a no-slip wall
    /// gives the friction of a turbulent boundary layer. Needs `viscosity: true`.
    #[serde(default)]
    pub turbulence: Turbulence,
    /// The pressure a frictional law (μ(I)) sees (default `Total`): `Effective(pore_fluid:
    /// "water")` for submerged sediment takes out the named fluid's hydrostatic pore pressure,
    /// leaving the inter-granular pressure (see `silt_coupling::FrictionPressure`).
    #[serde(default)]
    pub friction_pressure: FrictionPressureChoice,
    /// The viscous term (default `Explicit`): `Implicit(tolerance: 1e-6, max_iterations: 500)`
    /// removes the viscous time-step limit, so that a visco-plastic material can have the high
    /// viscosity cap that holds it at rest below its yield; `law_per_pair: true` takes a
    /// strain-rate law per pair of particles (experimental, see `silt_coupling::ViscousSolver`).
    #[serde(default)]
    pub viscous_solver: silt_coupling::ViscousSolver,
    /// Particle shifting after each step (default `Off`), e.g. `Fickian(coefficient: 2.0)`
    /// (see `silt_coupling::ShiftingSettings`): keeps the particle arrangement regular.
    #[serde(default)]
    pub shifting: Shifting,
    /// The sediment's excess pore pressure and dilatancy (default `None`), e.g.
    /// `Some((sediment: "beads", grain_diameter: 225e-6, initial_fraction: 0.55,
    /// critical_fraction: 0.585, dilatancy: 4.0, compressibility: 1e-5))`: the friction sees the
    /// effective pressure less the excess pore pressure, which a contracting (loose) packing
    /// raises and a dilating (dense) one lowers, and which drains by Darcy's law (see
    /// `silt_coupling::PoreSettings`). Needs `friction_pressure: Effective(..)`.
    #[serde(default)]
    pub pore_pressure: Option<PorePressure>,
}

/// The pore-pressure and dilatancy module as a scene writes it; the pore liquid is
/// `friction_pressure`'s `pore_fluid`, and its (Newtonian) viscosity is the η_f of Darcy's law.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PorePressure {
    /// Name of the sediment fluid (a μ(I) or μ(I_v) law).
    pub sediment: String,
    /// Grain diameter d [m] (the Carman–Kozeny permeability).
    pub grain_diameter: f64,
    /// Solid fraction φ of the sediment at t = 0, in (0, 1).
    pub initial_fraction: f64,
    /// Solid fraction of steady shear as the shear rate vanishes, φ_c, in (0, 1).
    pub critical_fraction: f64,
    /// Dilatancy coefficient K in `tan ψ = K (φ − φ_eq)`, ≥ 0.
    pub dilatancy: f64,
    /// Compressibility α of the granular skeleton [1/Pa], > 0.
    pub compressibility: f64,
}

/// Particle-shifting choices.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub enum Shifting {
    /// No shifting.
    #[default]
    Off,
    /// Fickian shifting (Lind et al. 2012), `silt_coupling::ShiftingSettings`.
    Fickian(ShiftingSettings),
}

impl Shifting {
    /// The settings, when on.
    pub fn settings(&self) -> Option<ShiftingSettings> {
        match *self {
            Shifting::Off => None,
            Shifting::Fickian(s) => Some(s),
        }
    }
}

impl Default for Physics {
    fn default() -> Self {
        Self {
            viscosity: true,
            artificial_viscosity: ArtificialViscosity::Off,
            turbulence: Turbulence::Off,
            friction_pressure: FrictionPressureChoice::Total,
            viscous_solver: silt_coupling::ViscousSolver::Explicit,
            shifting: Shifting::Off,
            pore_pressure: None,
        }
    }
}

/// Which pressure a frictional law sees, as a scene writes it.
#[derive(Clone, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum FrictionPressureChoice {
    /// The particle pressure, reconstructed from the fully supported particles: dry granular
    /// material.
    #[default]
    Total,
    /// Total minus the hydrostatic pressure of the named pore fluid, clamped at 0: submerged
    /// sediment.
    Effective {
        /// Name of the pore fluid (one of `fluids`).
        pore_fluid: String,
    },
}

/// Turbulence model choices.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub enum Turbulence {
    /// Laminar: the fluids' own viscosity only.
    #[default]
    Off,
    /// Smagorinsky eddy viscosity, `silt_rheology::Smagorinsky`.
    Smagorinsky(Smagorinsky),
}

impl Turbulence {
    /// The model, when on.
    pub fn model(&self) -> Option<Smagorinsky> {
        match *self {
            Turbulence::Off => None,
            Turbulence::Smagorinsky(s) => Some(s),
        }
    }
}

/// Artificial viscosity choices.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub enum ArtificialViscosity {
    /// None.
    #[default]
    Off,
    /// Monaghan (1992), `silt_operators::ArtificialViscosity`.
    Monaghan1992(ArtificialViscositySettings),
}

impl ArtificialViscosity {
    /// The settings, when on.
    pub fn settings(&self) -> Option<ArtificialViscositySettings> {
        match *self {
            ArtificialViscosity::Off => None,
            ArtificialViscosity::Monaghan1992(s) => Some(s),
        }
    }
}

fn default_true() -> bool {
    true
}

/// Numerical details.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Numerics {
    /// Neighbour-list skin in spacings (default 0.12): the list holds the pairs within r_e + skin
    /// and is rebuilt once a particle has moved half the skin, so that one list can serve several
    /// positions. The default keeps a lattice's list to its 12 pairs within 2.1 l0 (the next shell
    /// is at √5 l0 = 2.24 l0): on the dam break (l0 0.02 m, 0.3 s, one thread) against 0.5, the
    /// list holds 67 instead of 89 bytes per particle and the WC run takes 14 % less time (PPE
    /// 5 %), the more frequent rebuilds costing less than the pairs beyond r_e that every
    /// neighbour pass skipped.
    #[serde(default = "default_skin")]
    pub neighbour_skin: f64,
    /// Reorder particles by cell every this many steps (default 50; 0 never).
    #[serde(default = "default_reorder")]
    pub reorder_interval: u64,
}

fn default_skin() -> f64 {
    0.12
}
fn default_reorder() -> u64 {
    50
}

impl Default for Numerics {
    fn default() -> Self {
        Self { neighbour_skin: default_skin(), reorder_interval: default_reorder() }
    }
}

/// A per-particle field written to the VTK frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Field {
    /// Velocity [m/s].
    Velocity,
    /// Pressure [Pa].
    Pressure,
    /// n/n0.
    DensityRatio,
    /// Rest density [kg/m³].
    Density,
    /// Dynamic viscosity [Pa·s].
    Viscosity,
    /// 0 fluid, 1 wall, 2 dummy.
    Kind,
    /// Phase index.
    Phase,
    /// Stable particle id.
    Id,
    /// The passive tracer of the fluid regions (0: none).
    Tracer,
}

/// Surface profiles written during a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileOutput {
    /// Times [s] at which `profiles_t<time>.csv` and its plot are written (the first step at or
    /// after each).
    pub times: Vec<f64>,
    /// Width of the x bins [m] (default two spacings).
    #[serde(default)]
    pub bin_width: Option<f64>,
}

/// Output settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// Simulated time between VTK frames [s], > 0.
    pub frame_interval: f64,
    /// Simulated time between `diagnostics.csv` rows [s] (default: every step).
    #[serde(default)]
    pub diagnostics_interval: Option<f64>,
    /// Fields in the frames (default: velocity, pressure, n/n0, kind, phase, tracer, id).
    #[serde(default = "default_fields")]
    pub fields: Vec<Field>,
    /// Also write wall and dummy particles in the frames (default true).
    #[serde(default = "default_true")]
    pub boundary_particles: bool,
    /// Free-surface and phase-surface profiles (CSV and plot) at given times, if any.
    #[serde(default)]
    pub profiles: Option<ProfileOutput>,
    /// Wall-clock time between restart checkpoints (`checkpoint.bin`) [s] (default 600; a
    /// checkpoint is also written at every stop: the end, a divergence, Ctrl-C or SIGTERM).
    /// Wall time, not simulated time, bounds the work a crash can lose whatever the step cost;
    /// the checkpoint holds the whole state, so the run's results do not depend on when it is taken.
    #[serde(default = "default_checkpoint_interval")]
    pub checkpoint_interval: f64,
    /// The bed of a sediment over time (scour, mobile beds), if any: `bed_profiles.csv`, its
    /// plot, and `scour.csv` with the scour hole's depth and length (dimensional and over a
    /// length scale).
    #[serde(default)]
    pub bed: Option<BedOutput>,
    /// The fluid's mean velocity over horizontal bins at regular times (a film's or a channel's
    /// profile), if any: `velocity_profiles.csv` and its plot.
    #[serde(default)]
    pub velocity_profiles: Option<VelocityProfileOutput>,
}

/// What the velocity-profile output measures: the mean velocity of the fluid particles in each
/// horizontal bin (over the whole width of the domain), with the bin's mean height. On a
/// lattice a bin one spacing high holds one particle row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityProfileOutput {
    /// Simulated time between profiles [s].
    pub interval: f64,
    /// Time of the first profile [s] (default 0: from the start); a steady flow's profile is
    /// averaged over a window that starts once it has settled.
    #[serde(default)]
    pub start: f64,
    /// Bottom of the lowest bin [m] (default: the domain's bottom).
    #[serde(default)]
    pub y_min: Option<f64>,
    /// Height of the bins [m] (default one particle spacing).
    #[serde(default)]
    pub bin_width: Option<f64>,
}

/// What the bed output measures. The bed level in each x bin is the floor plus the sediment's
/// volume in the bin over the bin's width, which counts suspended grains as bed but needs no
/// surface detection and conserves the sediment by construction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BedOutput {
    /// Name of the sediment in `fluids`.
    pub fluid: String,
    /// Height of the floor the bed rests on [m].
    pub floor: f64,
    /// The original bed level [m], from which the scour depth is measured.
    pub initial_level: f64,
    /// Left end of the x range measured [m] (default: the domain's).
    #[serde(default)]
    pub x_min: Option<f64>,
    /// Right end of the x range measured [m] (default: the domain's).
    #[serde(default)]
    pub x_max: Option<f64>,
    /// Width of the x bins [m] (default two spacings).
    #[serde(default)]
    pub bin_width: Option<f64>,
    /// Simulated time between bed profiles [s].
    pub interval: f64,
    /// Length the scour figures are divided by in `scour.csv` (e.g. the jet thickness) [m].
    pub length_scale: f64,
}

fn default_checkpoint_interval() -> f64 {
    600.0
}

fn default_fields() -> Vec<Field> {
    vec![Field::Velocity, Field::Pressure, Field::DensityRatio, Field::Kind, Field::Phase, Field::Tracer, Field::Id]
}

fn positive(field: &str, value: f64, unit: &str, out: &mut Vec<Invalid>) {
    if !(value > 0.0 && value.is_finite()) {
        out.push(Invalid::new(field, format!("must be a finite number > 0 {unit} (got {value})")));
    }
}

/// The problems of a frictional law's `(mu_s, mu_2, i0)` in `fluids[k]`: μ_s > 0, μ_2 > μ_s,
/// I0 > 0, each with its hint.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
fn friction_coefficients(
    k: usize,
    (mu_s, mu_2, i0): (f64, f64, f64),
    mu_s_hint: &str,
    i0_hint: &str,
    out: &mut Vec<Invalid>,
) {
    positive(&format!("fluids[{k}].mu_s"), mu_s, mu_s_hint, out);
    if !(mu_2 > mu_s && mu_2.is_finite()) {
        out.push(Invalid::new(format!("fluids[{k}].mu_2"), format!("must be finite and > mu_s = {mu_s} (got {mu_2})")));
    }
    positive(&format!("fluids[{k}].i0"), i0, i0_hint, out);
}

fn non_negative(field: &str, value: f64, unit: &str, out: &mut Vec<Invalid>) {
    if !(value >= 0.0 && value.is_finite()) {
        out.push(Invalid::new(field, format!("must be finite and ≥ 0 {unit} (got {value})")));
    }
}

fn finite_point(field: &str, p: Point, out: &mut Vec<Invalid>) {
    if !(p.0.is_finite() && p.1.is_finite()) {
        out.push(Invalid::new(field, format!("must be finite (got {p:?})")));
    }
}

fn finite_shape(field: &str, shape: &Shape, out: &mut Vec<Invalid>) {
    let points: Vec<Point> = match shape {
        Shape::Box { min, max } | Shape::Tank { min, max } => vec![*min, *max],
        Shape::Polygon { vertices } => vertices.clone(),
    };
    if points.iter().any(|p| !(p.0.is_finite() && p.1.is_finite())) {
        out.push(Invalid::new(field, "every coordinate must be a finite number [m]"));
    }
}

fn shape_bounds(shape: &Shape) -> (Point, Point) {
    let (lo, hi) = silt_geometry::region_bounds(shape);
    ((lo.x, lo.y), (hi.x, hi.y))
}

impl Scene {
    /// The problems of `physics.pore_pressure`: the sediment and the pore liquid it needs, and
    /// its ranges.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    fn check_pore_pressure(&self, pore: &PorePressure, out: &mut Vec<Invalid>) {
        let names: Vec<&str> = self.fluids.iter().map(|f| f.name.as_str()).collect();
        match self.fluids.iter().find(|f| f.name == pore.sediment) {
            None => out.push(Invalid::new(
                "physics.pore_pressure.sediment",
                format!("`{}` is not one of the fluids ({})", pore.sediment, names.join(", ")),
            )),
            Some(f) if !matches!(f.rheology, Material::MuI(_) | Material::MuIv(_)) => out.push(Invalid::new(
                "physics.pore_pressure.sediment",
                format!(
                    "`{}` has a {} law: the dilatancy needs a granular one, MuI or MuIv",
                    f.name,
                    f.rheology.name()
                ),
            )),
            Some(_) => {}
        }
        match &self.physics.friction_pressure {
            FrictionPressureChoice::Effective { pore_fluid } => {
                if let Some(f) = self.fluids.iter().find(|f| &f.name == pore_fluid)
                    && !matches!(f.rheology, Material::Newtonian(_))
                {
                    out.push(Invalid::new(
                        "physics.friction_pressure.pore_fluid",
                        format!("the pore liquid `{pore_fluid}` must be Newtonian: its viscosity is Darcy's η_f"),
                    ));
                }
                if pore_fluid == &pore.sediment {
                    out.push(Invalid::new("physics.pore_pressure.sediment", "the sediment cannot be its own pore liquid"));
                }
            }
            FrictionPressureChoice::Total => out.push(Invalid::new(
                "physics.friction_pressure",
                "pore_pressure needs the submerged form: write `friction_pressure: Effective(pore_fluid: \"<the liquid>\")`",
            )),
        }
        positive("physics.pore_pressure.grain_diameter", pore.grain_diameter, "[m]", out);
        for (field, value) in
            [("initial_fraction", pore.initial_fraction), ("critical_fraction", pore.critical_fraction)]
        {
            if !(value > 0.0 && value < 1.0) {
                out.push(Invalid::new(
                    format!("physics.pore_pressure.{field}"),
                    format!("a solid fraction must lie in (0, 1) (glass beads: 0.55 loose to 0.62 dense; got {value})"),
                ));
            }
        }
        non_negative("physics.pore_pressure.dilatancy", pore.dilatancy, "", out);
        positive(
            "physics.pore_pressure.compressibility",
            pore.compressibility,
            "[1/Pa] (smaller is nearer the quasi-static limit)",
            out,
        );
    }

    /// The pressure gradient in use: the scene's, or the pressure method's default.
    pub fn effective_pressure_gradient(&self) -> PressureGradient {
        self.pressure_gradient.unwrap_or(self.pressure.policy().default_gradient)
    }

    /// Checks every value against its valid range; returns the first problem.
    pub fn validate(&self) -> Result<(), Invalid> {
        let mut out = Vec::new();
        self.collect_problems(&mut out);
        match out.into_iter().next() {
            Some(problem) => Err(problem),
            None => Ok(()),
        }
    }

    /// Every problem found, in field order.
    // Comparisons are written `!(x > a)` on purpose: a NaN must fail them.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub fn collect_problems(&self, out: &mut Vec<Invalid>) {
        let l0 = self.particle_spacing;
        positive("particle_spacing", l0, "[m]", out);
        let (lo, hi) = (self.domain.min, self.domain.max);
        finite_point("domain.min", lo, out);
        finite_point("domain.max", hi, out);
        if !(hi.0 > lo.0 && hi.1 > lo.1) {
            out.push(Invalid::new(
                "domain.max",
                format!("must lie above and right of domain.min (got min {lo:?}, max {hi:?})"),
            ));
        }
        if l0 > 0.0 && hi.0 > lo.0 && hi.1 > lo.1 {
            let cells = ((hi.0 - lo.0) / l0) * ((hi.1 - lo.1) / l0);
            if cells > 5.0e7 {
                out.push(Invalid::new(
                    "particle_spacing",
                    format!("gives {cells:.2e} lattice sites in the domain (limit 5e7): use a larger spacing or a smaller domain"),
                ));
            }
        }
        let ratio = match self.influence_radius {
            InfluenceRadius::Spacings(k) => k,
            InfluenceRadius::Metres(r) => r / l0,
        };
        if self.domain.periodic_x && l0 > 0.0 && hi.0 > lo.0 {
            let columns = (hi.0 - lo.0) / l0;
            let whole = |v: f64| (v - v.round()).abs() < 1e-6;
            if !whole(columns) || !whole(lo.0 / l0) {
                out.push(Invalid::new(
                    "domain.periodic_x",
                    format!(
                        "a periodic width must be a whole number of spacings from a lattice line: width {:.6} m is {columns:.4} spacings and min.x {:.6} m is {:.4}; adjust domain.min.x, domain.max.x or particle_spacing",
                        hi.0 - lo.0,
                        lo.0,
                        lo.0 / l0
                    ),
                ));
            }
            let reach = (ratio + self.numerics.neighbour_skin) * l0;
            if (hi.0 - lo.0) / reach < 3.0 + 1e-9 {
                out.push(Invalid::new(
                    "domain.periodic_x",
                    format!(
                        "the periodic width {:.4} m must be more than three neighbour-search radii ({:.4} m): widen the domain",
                        hi.0 - lo.0,
                        3.0 * reach
                    ),
                ));
            }
        }
        if !(ratio > 1.0 && ratio <= 6.0) {
            out.push(Invalid::new(
                "influence_radius",
                format!("r_e must be more than one spacing and at most 6 (got r_e/l0 = {ratio:.3}); typical values are 2.1 to 4"),
            ));
        }
        finite_point("gravity", self.gravity, out);
        if let Some(t) = self.gravity_ramp_time {
            positive("gravity_ramp_time", t, "[s]", out);
        }
        if self.fluids.is_empty() {
            out.push(Invalid::new("fluids", "at least one fluid is needed"));
        }
        for (k, f) in self.fluids.iter().enumerate() {
            positive(&format!("fluids[{k}].density"), f.density, "[kg/m³] (water: 1000)", out);
            match f.rheology {
                Material::Newtonian(n) => {
                    non_negative(&format!("fluids[{k}].viscosity"), n.viscosity, "[Pa·s] (water: 1.0e-3)", out)
                }
                Material::Bingham(b) => {
                    non_negative(&format!("fluids[{k}].yield_stress"), b.yield_stress, "[Pa]", out);
                    non_negative(&format!("fluids[{k}].plastic_viscosity"), b.plastic_viscosity, "[Pa·s]", out);
                    positive(&format!("fluids[{k}].regularisation"), b.regularisation, "[s]", out);
                    positive(&format!("fluids[{k}].max_viscosity"), b.max_viscosity, "[Pa·s]", out);
                }
                Material::HerschelBulkley(h) => {
                    non_negative(&format!("fluids[{k}].yield_stress"), h.yield_stress, "[Pa]", out);
                    non_negative(&format!("fluids[{k}].consistency"), h.consistency, "[Pa·sⁿ]", out);
                    positive(&format!("fluids[{k}].flow_index"), h.flow_index, "", out);
                    positive(&format!("fluids[{k}].regularisation"), h.regularisation, "[s]", out);
                    positive(&format!("fluids[{k}].max_viscosity"), h.max_viscosity, "[Pa·s]", out);
                }
                Material::MuI(m) => {
                    friction_coefficients(
                        k,
                        (m.mu_s, m.mu_2, m.i0),
                        "(tan of the static friction angle)",
                        "(0.279 for glass beads)",
                        out,
                    );
                    positive(&format!("fluids[{k}].grain_diameter"), m.grain_diameter, "[m]", out);
                    positive(&format!("fluids[{k}].grain_density"), m.grain_density, "[kg/m³]", out);
                    positive(&format!("fluids[{k}].regularisation"), m.regularisation, "[s]", out);
                    positive(&format!("fluids[{k}].max_viscosity"), m.max_viscosity, "[Pa·s]", out);
                    if !(m.min_viscosity >= 0.0 && m.min_viscosity < m.max_viscosity) {
                        out.push(Invalid::new(
                            format!("fluids[{k}].min_viscosity"),
                            format!(
                                "must be ≥ 0 and below max_viscosity = {} Pa·s (got {})",
                                m.max_viscosity, m.min_viscosity
                            ),
                        ));
                    }
                }
                Material::MuIv(m) => {
                    friction_coefficients(
                        k,
                        (m.mu_s, m.mu_2, m.i0),
                        "(Boyer et al. 2011: 0.32)",
                        "(Boyer et al. 2011: 0.005)",
                        out,
                    );
                    positive(&format!("fluids[{k}].fluid_viscosity"), m.fluid_viscosity, "[Pa·s]", out);
                    if !(m.max_solid_fraction > 0.0 && m.max_solid_fraction < 1.0) {
                        out.push(Invalid::new(
                            format!("fluids[{k}].max_solid_fraction"),
                            format!("must be in (0, 1) (glass beads: about 0.585; got {})", m.max_solid_fraction),
                        ));
                    }
                    positive(&format!("fluids[{k}].regularisation"), m.regularisation, "[s]", out);
                    positive(&format!("fluids[{k}].max_viscosity"), m.max_viscosity, "[Pa·s]", out);
                }
            }
            if self.fluids[..k].iter().any(|g| g.name == f.name) {
                out.push(Invalid::new(format!("fluids[{k}].name"), format!("fluid name `{}` is used twice", f.name)));
            }
        }
        for (k, r) in self.regions.iter().enumerate() {
            match r.tracer {
                Tracer::Layers { thickness } => {
                    positive(&format!("regions[{k}].tracer.thickness"), thickness, "[m]", out)
                }
                Tracer::Value(0) => {
                    out.push(Invalid::new(format!("regions[{k}].tracer"), "0 means no tracer: use 1 to 255 or `None`"))
                }
                _ => {}
            }
        }
        if self.regions.is_empty() {
            out.push(Invalid::new("regions", "at least one fluid region is needed"));
        }
        for (k, r) in self.regions.iter().enumerate() {
            if !self.fluids.iter().any(|f| f.name == r.fluid) {
                let names: Vec<&str> = self.fluids.iter().map(|f| f.name.as_str()).collect();
                out.push(Invalid::new(
                    format!("regions[{k}].fluid"),
                    format!("no fluid named `{}`; defined: {}", r.fluid, names.join(", ")),
                ));
            }
            finite_shape(&format!("regions[{k}].shape"), &r.shape, out);
            if matches!(r.shape, Shape::Tank { .. }) {
                out.push(Invalid::new(
                    format!("regions[{k}].shape"),
                    "a region must be a `Box` or a `Polygon`, not a `Tank`",
                ));
            }
            let (a, b) = shape_bounds(&r.shape);
            let tol = 1e-9 * (hi.0 - lo.0).abs().max(hi.1 - lo.1).max(1.0);
            if a.0 < lo.0 - tol || a.1 < lo.1 - tol || b.0 > hi.0 + tol || b.1 > hi.1 + tol {
                out.push(Invalid::new(
                    format!("regions[{k}].shape"),
                    format!("fluid region spans {a:?}–{b:?}, outside the domain {lo:?}–{hi:?}: fluid must start inside the walls"),
                ));
            }
            finite_point(&format!("regions[{k}].velocity"), r.velocity, out);
        }
        for (k, w) in self.walls.iter().enumerate() {
            finite_shape(&format!("walls[{k}].shape"), &w.shape, out);
            match w.motion {
                silt_geometry::Motion::Fixed => {}
                silt_geometry::Motion::RemovedAt { time } => {
                    if !(time >= 0.0 && time.is_finite()) {
                        out.push(Invalid::new(format!("walls[{k}].time"), format!("must be ≥ 0 [s] (got {time})")));
                    }
                }
                silt_geometry::Motion::Moving { velocity, start, stop } => {
                    finite_point(&format!("walls[{k}].velocity"), velocity, out);
                    if !(start >= 0.0 && stop > start && stop.is_finite()) {
                        out.push(Invalid::new(
                            format!("walls[{k}].stop"),
                            format!("need 0 ≤ start < stop [s] (got {start}, {stop})"),
                        ));
                    }
                }
            }
        }
        let r_e = ratio * l0;
        let buffer = silt_geometry::buffer_depth(l0, r_e);
        let inside = |x: silt_math::Vec2| {
            let tol = 1e-9 * l0.max(1e-12);
            x.x >= lo.0 - tol && x.x <= hi.0 + tol && x.y >= lo.1 - tol && x.y <= hi.1 + tol
        };
        if self.domain.periodic_x && !self.open_boundaries.is_empty() {
            out.push(Invalid::new(
                "open_boundaries",
                "a periodic domain has no ends to flow in or out of: remove `periodic_x` or the open boundaries",
            ));
        }
        for (k, b) in self.open_boundaries.iter().enumerate() {
            let field = |name: &str| format!("open_boundaries[{k}].{name}");
            let check_section = |section: &Section, s0: f64, s1: f64, out: &mut Vec<Invalid>| {
                finite_point(&field("section.centre"), section.centre, out);
                let d = section.direction;
                if !(d.0.is_finite() && d.1.is_finite() && (d.0 != 0.0 || d.1 != 0.0)) {
                    out.push(Invalid::new(
                        field("section.direction"),
                        format!("must be a non-zero vector (got {d:?})"),
                    ));
                    return;
                }
                if !(section.width >= l0 && section.width.is_finite()) {
                    out.push(Invalid::new(
                        field("section.width"),
                        format!("must be at least one particle spacing ({l0} m), got {}", section.width),
                    ));
                    return;
                }
                if let Shape::Polygon { vertices } = section.swept(s0, s1)
                    && vertices.iter().any(|&(x, y)| !inside(silt_math::vec2(x, y)))
                {
                    out.push(Invalid::new(
                        field("section"),
                        format!(
                            "the buffer ({buffer:.4} m deep, {} of the section) must lie inside the domain {lo:?}–{hi:?}: move the section or widen the domain",
                            if s0 < 0.0 { "upstream" } else { "downstream" }
                        ),
                    ));
                }
            };
            match b {
                OpenBoundarySpec::Inflow { fluid, section, velocity, nozzle, tracer: _ } => {
                    if !self.fluids.iter().any(|f| &f.name == fluid) {
                        let names: Vec<&str> = self.fluids.iter().map(|f| f.name.as_str()).collect();
                        out.push(Invalid::new(
                            field("fluid"),
                            format!("no fluid named `{fluid}`; defined: {}", names.join(", ")),
                        ));
                    }
                    check_section(section, -buffer, 0.0, out);
                    let speeds: Vec<f64> = match velocity {
                        InflowVelocity::Uniform(u) => vec![*u],
                        InflowVelocity::Profile(points) => {
                            if points.is_empty() {
                                out.push(Invalid::new(
                                    field("velocity"),
                                    "a profile needs at least one (offset, speed) point",
                                ));
                            }
                            if points.windows(2).any(|w| !(w[1].0 > w[0].0)) {
                                out.push(Invalid::new(field("velocity"), "profile offsets must increase"));
                            }
                            points.iter().map(|p| p.1).collect()
                        }
                    };
                    if speeds.iter().any(|u| !(*u >= 0.0 && u.is_finite())) || speeds.iter().all(|u| *u == 0.0) {
                        out.push(Invalid::new(
                            field("velocity"),
                            format!("speeds must be finite, ≥ 0 and not all 0 [m/s] along the section's direction (got {speeds:?}); turn `direction` round for the other way"),
                        ));
                    }
                    if let Some(length) = nozzle {
                        non_negative(&field("nozzle"), *length, "[m]", out);
                    }
                }
                OpenBoundarySpec::Outlet { section, level } => {
                    check_section(section, 0.0, buffer, out);
                    if let Some(level) = level
                        && !level.is_finite()
                    {
                        out.push(Invalid::new(field("level"), format!("must be a finite height [m] (got {level})")));
                    }
                }
                OpenBoundarySpec::Sink { min, max } => {
                    finite_point(&field("min"), *min, out);
                    finite_point(&field("max"), *max, out);
                    if !(max.0 > min.0 && max.1 > min.1) {
                        out.push(Invalid::new(
                            field("max"),
                            format!("must lie above and right of min (got {min:?}, {max:?})"),
                        ));
                    }
                }
            }
        }
        match self.pressure {
            PressureScheme::WeaklyCompressible(p) => {
                let (field, value) = match p.sound_speed {
                    SoundSpeed::Given(c) => ("pressure.sound_speed", c),
                    SoundSpeed::FromMaxSpeed(u) => ("pressure.sound_speed", u),
                };
                positive(field, value, "[m/s]", out);
                if let silt_pressure::DensityEvolution::Continuity { diffusion } = p.density
                    && !(0.0..=1.0).contains(&diffusion)
                {
                    out.push(Invalid::new(
                        "pressure.density.diffusion",
                        format!("δ must lie in [0, 1] (got {diffusion}); 0.1 is usual"),
                    ));
                }
            }
            PressureScheme::Implicit(p) => {
                check_ppe(&p, "pressure", self.splitting, out);
                if self.ppe.is_some() {
                    out.push(Invalid::new(
                        "ppe",
                        "the scene's pressure is already Implicit: give the PPE parameters there and leave `ppe` out",
                    ));
                }
            }
        }
        if let (Some(p), PressureScheme::WeaklyCompressible(_)) = (&self.ppe, &self.pressure) {
            check_ppe(p, "ppe", self.splitting, out);
        }
        if let FrictionPressureChoice::Effective { pore_fluid } = &self.physics.friction_pressure
            && !self.fluids.iter().any(|f| &f.name == pore_fluid)
        {
            let names: Vec<&str> = self.fluids.iter().map(|f| f.name.as_str()).collect();
            out.push(Invalid::new(
                "physics.friction_pressure.pore_fluid",
                format!("`{pore_fluid}` is not one of the fluids ({})", names.join(", ")),
            ));
        }
        if let Some(pore) = &self.physics.pore_pressure {
            self.check_pore_pressure(pore, out);
        }
        if let silt_coupling::ViscousSolver::Implicit { tolerance, max_iterations, .. } = self.physics.viscous_solver {
            if !(tolerance > 0.0 && tolerance < 1.0) {
                out.push(Invalid::new(
                    "physics.viscous_solver.tolerance",
                    format!("must lie in (0, 1) (got {tolerance}); 1e-6 is usual"),
                ));
            }
            if max_iterations == 0 {
                out.push(Invalid::new("physics.viscous_solver.max_iterations", "must be at least 1 (500 is usual)"));
            }
        }
        if let Some(t) = self.physics.turbulence.model() {
            if !(t.coefficient > 0.0 && t.coefficient < 1.0) {
                out.push(Invalid::new(
                    "physics.turbulence.coefficient",
                    format!("must lie in (0, 1) (0.12 to 0.15 is usual; got {})", t.coefficient),
                ));
            }
            if !self.physics.viscosity {
                out.push(Invalid::new(
                    "physics.turbulence",
                    "needs `viscosity: true`: the eddy viscosity acts through the viscous term",
                ));
            }
        }
        if let Some(av) = self.physics.artificial_viscosity.settings() {
            let a = av.coefficient;
            if !(0.0..=1.0).contains(&a) {
                out.push(Invalid::new(
                    "physics.artificial_viscosity.coefficient",
                    format!("α_AV must lie in [0, 1] (got {a}); 0.01 to 0.1 is usual"),
                ));
            }
            if !(0.0..=1.0).contains(&av.wall_factor) {
                out.push(Invalid::new(
                    "physics.artificial_viscosity.wall_factor",
                    format!("must lie in [0, 1] (got {})", av.wall_factor),
                ));
            }
            if matches!(self.pressure, PressureScheme::Implicit(_)) && av.signal_speed.is_none() {
                out.push(Invalid::new(
                    "physics.artificial_viscosity.signal_speed",
                    "the semi-implicit method has no sound speed for the term to scale with: give \
                     `signal_speed: Some(..)` [m/s] (the c0 a weakly compressible run would use, 10 × \
                     the largest flow speed) or set `artificial_viscosity: Off`",
                ));
            }
            if let Some(c) = av.signal_speed
                && !(c > 0.0 && c.is_finite())
            {
                out.push(Invalid::new(
                    "physics.artificial_viscosity.signal_speed",
                    format!("must be a positive speed [m/s] (got {c})"),
                ));
            }
            if self.effective_pressure_gradient() != PressureGradient::Conservative {
                out.push(Invalid::new(
                    "physics.artificial_viscosity",
                    "works with `pressure_gradient: Conservative` only: remove one of the two",
                ));
            }
        }
        if let Some(shift) = self.physics.shifting.settings() {
            if !(shift.coefficient >= 0.0 && shift.coefficient <= 10.0) {
                out.push(Invalid::new(
                    "physics.shifting.coefficient",
                    format!("A must lie in [0, 10] (got {}); Skillen et al. use 1 to 6", shift.coefficient),
                ));
            }
            if !(shift.max_shift > 0.0 && shift.max_shift <= 0.5) {
                out.push(Invalid::new(
                    "physics.shifting.max_shift",
                    format!("must lie in (0, 0.5] spacings (got {}); 0.1 is usual", shift.max_shift),
                ));
            }
            if !(shift.free_surface > 0.0 && shift.free_surface <= 1.0) {
                out.push(Invalid::new(
                    "physics.shifting.free_surface",
                    format!("n/n0 must lie in (0, 1] (got {}); 0.95 is usual", shift.free_surface),
                ));
            }
        }
        if let silt_coupling::PressureSplitting::Relaxed { alpha } = self.splitting
            && !(0.0..=1.0).contains(&alpha)
        {
            out.push(Invalid::new("splitting", format!("the relaxed splitting's α must lie in [0, 1] (got {alpha})")));
        }
        let ts = &self.time_step;
        for (field, value) in [("time_step.cfl", ts.cfl), ("time_step.flow_cfl", ts.flow_cfl)] {
            // Up to 2, so that the stability maps can show where a method fails; beyond 1 a step
            // outruns the signal and runs usually diverge (see `cargo xtask stability`).
            if !(value > 0.0 && value <= 2.0) {
                out.push(Invalid::new(field, format!("must lie in (0, 2]; 0.2 to 0.5 is usual (got {value})")));
            }
        }
        positive("time_step.viscous", ts.viscous, "", out);
        positive("time_step.force", ts.force, "", out);
        if let Some(m) = ts.max_dt {
            positive("time_step.max_dt", m, "[s]", out);
        }
        if let Some(speed) = ts.flow_speed_floor {
            positive("time_step.flow_speed_floor", speed, "[m/s]", out);
        }
        positive("end_time", self.end_time, "[s]", out);
        positive("output.frame_interval", self.output.frame_interval, "[s]", out);
        if let Some(d) = self.output.diagnostics_interval {
            positive("output.diagnostics_interval", d, "[s]", out);
        }
        positive("output.checkpoint_interval", self.output.checkpoint_interval, "[s] of wall time", out);
        if !(self.health.max_density_ratio > 1.0) {
            out.push(Invalid::new(
                "health.max_density_ratio",
                format!("must be > 1 (got {})", self.health.max_density_ratio),
            ));
        }
        positive("health.max_energy_factor", self.health.max_energy_factor, "", out);
        if !(0.0..=1.0).contains(&self.health.max_lost_fraction) {
            out.push(Invalid::new(
                "health.max_lost_fraction",
                format!(
                    "must lie in [0, 1], a share of the fluid (got {}); 0 stops at the first particle to leave",
                    self.health.max_lost_fraction
                ),
            ));
        }
        if !(self.numerics.neighbour_skin >= 0.0 && self.numerics.neighbour_skin <= 2.0) {
            out.push(Invalid::new(
                "numerics.neighbour_skin",
                format!("must lie in [0, 2] spacings (got {})", self.numerics.neighbour_skin),
            ));
        }
        if let Some(bed) = &self.output.bed {
            if !self.fluids.iter().any(|f| f.name == bed.fluid) {
                let names: Vec<&str> = self.fluids.iter().map(|f| f.name.as_str()).collect();
                out.push(Invalid::new(
                    "output.bed.fluid",
                    format!("no fluid named `{}`; defined: {}", bed.fluid, names.join(", ")),
                ));
            }
            positive("output.bed.interval", bed.interval, "[s]", out);
            positive("output.bed.length_scale", bed.length_scale, "[m]", out);
            if !(bed.initial_level > bed.floor && bed.initial_level.is_finite() && bed.floor.is_finite()) {
                out.push(Invalid::new(
                    "output.bed.initial_level",
                    format!("must lie above floor = {} m (got {})", bed.floor, bed.initial_level),
                ));
            }
            if let Some(b) = bed.bin_width
                && !(b >= l0 && b.is_finite())
            {
                out.push(Invalid::new(
                    "output.bed.bin_width",
                    format!("must be at least one particle spacing ({l0} m), got {b}"),
                ));
            }
            let (a, b) = (bed.x_min.unwrap_or(lo.0), bed.x_max.unwrap_or(hi.0));
            if !(b > a) {
                out.push(Invalid::new("output.bed.x_max", format!("needs x_min < x_max (got {a}, {b})")));
            }
        }
        if let Some(v) = &self.output.velocity_profiles {
            positive("output.velocity_profiles.interval", v.interval, "[s]", out);
            if !(v.start >= 0.0 && v.start.is_finite()) {
                out.push(Invalid::new("output.velocity_profiles.start", format!("must be ≥ 0 s (got {})", v.start)));
            }
            if let Some(b) = v.bin_width {
                positive("output.velocity_profiles.bin_width", b, "[m]", out);
            }
            if let Some(y) = v.y_min
                && !(y < hi.1 && y.is_finite())
            {
                out.push(Invalid::new(
                    "output.velocity_profiles.y_min",
                    format!("must lie below the domain's top, {} m (got {y})", hi.1),
                ));
            }
        }
        if let Some(profiles) = &self.output.profiles {
            for (k, &t) in profiles.times.iter().enumerate() {
                // A time after the end (a shortened run) is simply not reached.
                if !(t > 0.0 && t.is_finite()) {
                    out.push(Invalid::new(format!("output.profiles.times[{k}]"), format!("must be > 0 s (got {t})")));
                }
            }
            if let Some(b) = profiles.bin_width {
                positive("output.profiles.bin_width", b, "[m]", out);
            }
        }
        for (k, p) in self.probes.iter().enumerate() {
            match *p {
                Probe::ColumnHeight { x_min, x_max } if !(x_max > x_min) => {
                    out.push(Invalid::new(format!("probes[{k}].x_max"), "must be greater than x_min"));
                }
                Probe::Pressure { point } => finite_point(&format!("probes[{k}].point"), point, out),
                Probe::WallLoad { point, normal, half_width } => {
                    finite_point(&format!("probes[{k}].point"), point, out);
                    let length = normal.0.hypot(normal.1);
                    if !(length > 0.0 && length.is_finite()) {
                        out.push(Invalid::new(
                            format!("probes[{k}].normal"),
                            format!("must be a finite non-zero vector pointing into the fluid, got {normal:?}"),
                        ));
                    }
                    if !(half_width >= 0.0 && half_width.is_finite()) {
                        out.push(Invalid::new(
                            format!("probes[{k}].half_width"),
                            format!("must be ≥ 0 m (0 reads the nearest column), got {half_width}"),
                        ));
                    }
                }
                Probe::PorePressure { point } => {
                    finite_point(&format!("probes[{k}].point"), point, out);
                    if self.physics.pore_pressure.is_none() {
                        out.push(Invalid::new(
                            format!("probes[{k}]"),
                            "a PorePressure probe needs physics.pore_pressure: switch it on or remove the probe",
                        ));
                    }
                }
                Probe::ConnectedFront { floor_y } if !floor_y.is_finite() => {
                    out.push(Invalid::new(
                        format!("probes[{k}].floor_y"),
                        format!("must be finite [m], got {floor_y}"),
                    ));
                }
                Probe::OpenBoundaryVolume { boundary } if boundary as usize >= self.open_boundaries.len() => {
                    out.push(Invalid::new(
                        format!("probes[{k}].boundary"),
                        format!(
                            "is an index into open_boundaries, which has {} entries; got {boundary}",
                            self.open_boundaries.len()
                        ),
                    ));
                }
                Probe::PhaseFront { phase } | Probe::PhaseCount { phase } if phase as usize >= self.fluids.len() => {
                    out.push(Invalid::new(
                        format!("probes[{k}].phase"),
                        format!("is an index into fluids (0 to {}), got {phase}", self.fluids.len().saturating_sub(1)),
                    ));
                }
                _ => {}
            }
        }
    }
}

/// The checks of semi-implicit parameters given under `field`.
fn check_ppe(p: &PpeParams, field: &str, splitting: silt_coupling::PressureSplitting, out: &mut Vec<Invalid>) {
    if splitting == silt_coupling::PressureSplitting::Incremental && p.system == silt_pressure::System::Laplacian {
        out.push(Invalid::new(
            format!("{field}.system"),
            "the λ-Laplacian system has no incremental form: use the `Consistent` system or `splitting: Relaxed(alpha: 1.0)`",
        ));
    }
    if let silt_pressure::System::Consistent { density_tolerance, max_density_error, max_iterations, .. } = p.system {
        if !(density_tolerance > 0.0 && density_tolerance < 1.0) || max_iterations == 0 {
            out.push(Invalid::new(
                format!("{field}.system"),
                format!(
                    "the consistent system needs 0 < density_tolerance < 1 and max_iterations ≥ 1 (got {density_tolerance} and {max_iterations}); 1.5e-5 and 200 are the defaults"
                ),
            ));
        }
        // NaN is refused too.
        if max_density_error.is_nan() || max_density_error < density_tolerance {
            out.push(Invalid::new(
                format!("{field}.system.max_density_error"),
                format!(
                    "a row's largest density error cannot be below the mean's tolerance (got {max_density_error} against density_tolerance {density_tolerance}); 0.01 is the default"
                ),
            ));
        }
    }
    if !(p.free_surface_threshold > 0.5 && p.free_surface_threshold < 1.0) {
        out.push(Invalid::new(
            format!("{field}.free_surface_threshold"),
            format!("β must lie in (0.5, 1) (got {}); 0.97 is usual", p.free_surface_threshold),
        ));
    }
    if !(p.free_surface_asymmetry > 0.0 && p.free_surface_asymmetry.is_finite()) {
        out.push(Invalid::new(format!("{field}.free_surface_asymmetry"), "must be > 0 (0.2 is usual)"));
    }
    if let silt_pressure::LinearSolver::ConjugateGradient { rel_tolerance, max_iterations } = p.solver
        && (!(rel_tolerance > 0.0 && rel_tolerance < 1.0) || max_iterations == 0)
    {
        out.push(Invalid::new(
            format!("{field}.solver"),
            "conjugate gradient needs 0 < rel_tolerance < 1 and max_iterations ≥ 1",
        ));
    }
    if let silt_pressure::Source::Mixed { density_weight } = p.source
        && !(0.0..=1.0).contains(&density_weight)
    {
        out.push(Invalid::new(format!("{field}.source"), "density_weight must lie in [0, 1]"));
    }
}
