//! The stages of one step (METHOD.md §4), in the order `Simulation::advance` calls them, and the
//! optional physics a scene switches on ([`Modules`]): each optional stage is built once from
//! the parameters, and a stage the scene did not switch on returns at once.

use super::{MIN_ROWS, Simulation};
use crate::config::{Params, Phase, PressureSplitting, SetupError, ShiftingSettings};
use crate::friction::{FrictionPressure, FrictionScratch, friction_pressure};
use crate::health::{Divergence, DivergenceReason, Figures, StepStats};
use crate::pore::{Compaction, PoreSettings, PoreSolver, PoreSystem};
use crate::viscous::{ImplicitViscosity, ViscousSolver, ViscousSystem};
use rayon::prelude::*;
use silt_geometry::Motion;
use silt_math::{Real, Sym2, Vec2};
use silt_operators::{
    ArtificialViscosity, KernelWeight, Stencil, VelocityGradient, VelocityGradientTensor, ViscousAndPressure, Weight,
    continuity_rate, gradient_conservative_rows, gradient_min, no_slip_velocity, number_density, pair_strain_rate,
    strain_rate_corrected, velocity_gradient_corrected, viscous_minus_pressure_gradient, viscous_term_weighted,
};
use silt_particles::MIN_ENTRIES_PER_TASK as MIN_ENTRIES;
use silt_particles::{Kind, Particles};
use silt_pressure::{
    BufferPressure, DensityEvolution, Policy, PredictedGeometry, PressureGradient, PressureInput, PressureReport,
};
use silt_rheology::{Rheology, Smagorinsky};

/// The optional physics of a run, each a stage of the step; `None` where the scene left it off.
#[derive(Debug, Default)]
pub(super) struct Modules {
    /// Viscosity that follows the flow (a strain-rate dependent law or turbulence), recomputed
    /// every step at x^k.
    flow_viscosity: Option<FlowViscosity>,
    /// The implicit viscous solve, in place of the explicit viscous term.
    implicit_viscosity: Option<ImplicitStage>,
    /// Monaghan artificial viscosity in the conservative gradient.
    artificial_viscosity: Option<ArtificialStage>,
    /// Particle shifting after the correction.
    shifting: Option<ShiftStage>,
    /// The fluid's number density carried by the continuity equation (δ-MPS), when the
    /// pressure method's policy asks for it.
    continuity: Option<ContinuityStage>,
}

/// The continuity equation for the fluid's number density with its reused buffers.
#[derive(Debug)]
struct ContinuityStage {
    /// δ c0 l0 [m²/s], the diffusion coefficient.
    diffusivity: Real,
    /// ṅ + δ c0 l0 D of every particle.
    rate: Vec<Real>,
    /// Corrected gradients of the evolved number density.
    gradient: Vec<Vec2>,
}

/// Particle shifting with its reused buffers.
#[derive(Debug)]
struct ShiftStage {
    settings: ShiftingSettings,
    /// Each particle's shift and velocity correction.
    shifts: Vec<(Vec2, Vec2)>,
    /// Fixed-chunk sums of the shifts' lengths.
    partials: Vec<Real>,
}

/// The flow-dependent viscosity stage: `μ = law(‖E‖, p_f) + ρ ν_t`.
#[derive(Debug)]
struct FlowViscosity {
    /// The Smagorinsky eddy viscosity, if turbulence is on.
    turbulence: Option<Smagorinsky>,
    /// The friction pressure, when some phase's law uses a pressure.
    friction: Option<FrictionStage>,
    /// The sediment's pore pressure and dilatancy, when switched on.
    pore: Option<PoreStage>,
    /// Strain rate E of each particle.
    strain_rate: Vec<Sym2>,
    /// The pair law of the implicit solve, when on.
    pair: Option<PairStage>,
}

/// A strain-rate law taken per pair in the implicit viscous solve, at the pair's own rate
/// (`ViscousSolver::Implicit::law_per_pair`), with its reused buffers.
#[derive(Debug, Default)]
struct PairStage {
    /// Each particle's velocity gradient at x^k (of the mirrored velocities, as its strain rate).
    gradient: Vec<VelocityGradientTensor>,
    /// Each particle's eddy viscosity ρ ν_t (turbulence on; empty otherwise).
    eddy: Vec<Real>,
}

/// The pressure a pressure-dependent law (μ(I)) sees.
#[derive(Debug)]
struct FrictionStage {
    choice: FrictionPressure,
    /// ρ_pore |g_y| of the pore fluid for the submerged form [Pa/m] (0 for the total pressure).
    pore_unit_weight: Real,
    /// Per phase, whether its law reads a pressure: only those particles' reconstruction is made.
    reads_pressure: Vec<bool>,
    scratch: FrictionScratch,
}

/// The pore-pressure module with its reused buffers (see `crate::pore`).
#[derive(Debug)]
struct PoreStage {
    settings: PoreSettings,
    solver: PoreSolver,
    /// Whether each particle is the sediment (fluid of its phase).
    sediment: Vec<bool>,
    /// Whether each particle is the pore liquid (fluid of its phase).
    liquid: Vec<bool>,
    /// Solid fraction at the start of the step.
    old_fraction: Vec<Real>,
    /// The relaxation's coefficient of each particle over the step (`Compaction::rate`).
    relaxation_rate: Vec<Real>,
    /// The dilatancy friction tan ψ of each particle over the step (its mean over the
    /// relaxation of the packing, `PoreSettings::mean_dilatancy_friction`).
    dilatancy_friction: Vec<Real>,
}

/// Relative residual of the pore-pressure solve.
const PORE_TOLERANCE: Real = 1.0e-8;
/// Iteration limit of the pore-pressure solve.
const PORE_MAX_ITERATIONS: usize = 1000;

/// The implicit viscous solve with its tolerances and reused buffers.
#[derive(Debug)]
struct ImplicitStage {
    tolerance: Real,
    max_iterations: usize,
    /// See `ViscousSolver::Implicit::local_normalisation`.
    local_normalisation: bool,
    /// Whether the solve takes the velocity the last pressure leaves (see
    /// `ViscousSolver::Implicit::balanced`; false where the predictor carries it already).
    balanced: bool,
    solver: ImplicitViscosity,
    /// The balanced solve's `(1 − s) ∇p^k`, smoothed, held back from û and put back after it.
    held_back: Vec<Vec2>,
    /// `∇p^k` before smoothing.
    raw: Vec<Vec2>,
}

/// Artificial viscosity with the signal speed the pressure method's policy gives.
#[derive(Clone, Copy, Debug)]
struct ArtificialStage {
    coefficient: Real,
    wall_factor: Real,
    signal_speed: Real,
}

impl Modules {
    /// The longest chain of stages in a step that each read their neighbours' values of an
    /// earlier stage of the same step (what a split run's halo must be deep enough for, one
    /// column per stage; see `crate::split`). Always: the walls' mirrored velocity, the
    /// prediction's viscous term (x*), the number density at x*, the walls' extrapolated
    /// pressure, the corrected pressure gradient. The flow viscosity adds its strain rate, a
    /// friction pressure its own pass, the continuity equation the gradient its diffusive
    /// term reads, shifting its concentration gradient.
    pub(super) fn neighbour_stages(&self) -> usize {
        let flow = self.flow_viscosity.as_ref();
        // A balanced implicit solve reads ∇p^k and smooths it before the prediction's solve.
        let balanced = self.implicit_viscosity.as_ref().is_some_and(|v| v.balanced);
        5 + 2 * usize::from(balanced)
            + usize::from(flow.is_some())
            + usize::from(flow.is_some_and(|f| f.friction.is_some()))
            + usize::from(self.continuity.is_some())
            + usize::from(self.shifting.is_some())
    }

    /// Gives `particles` the optional columns the switched-on stages carry (the evolved number
    /// density for the continuity equation, the pore state for the pore-pressure module), and
    /// frees the others.
    pub(super) fn size_optional_columns(&self, particles: &mut Particles) {
        if self.continuity.is_some() {
            particles.carry_evolved_number_density();
        } else {
            particles.drop_evolved_number_density();
        }
        match self.flow_viscosity.as_ref().and_then(|f| f.pore.as_ref()) {
            Some(pore) => {
                particles.carry_pore_state();
                fill_initial_fraction(particles, &pore.settings);
            }
            None => particles.drop_pore_state(),
        }
    }

    /// The stages `params` and `phases` switch on; the policy gives artificial viscosity its
    /// signal speed. With the physics modules compiled out only artificial viscosity can be on
    /// (`Simulation::new` refuses the rest first).
    pub(super) fn new(params: &Params, phases: &[Phase], policy: &Policy) -> Result<Self, SetupError> {
        let modules = cfg!(feature = "modules");
        let follows_flow =
            modules && (params.turbulence.is_some() || phases.iter().any(|ph| ph.material.needs_strain_rate()));
        let friction = if phases.iter().any(|ph| ph.material.needs_pressure()) {
            let pore_unit_weight = match params.friction_pressure {
                FrictionPressure::SubmergedHydrostatic { pore_phase } => {
                    let pore =
                        phases.get(pore_phase as usize).ok_or(SetupError::UnknownPhase(pore_phase, phases.len()))?;
                    pore.rest_density * params.gravity.y.abs()
                }
                FrictionPressure::Total => 0.0,
            };
            Some(FrictionStage {
                choice: params.friction_pressure,
                pore_unit_weight,
                reads_pressure: phases.iter().map(|ph| ph.material.needs_pressure()).collect(),
                scratch: FrictionScratch::default(),
            })
        } else {
            None
        };
        let pore = match params.pore_pressure {
            Some(settings) => {
                let submerged = matches!(params.friction_pressure, FrictionPressure::SubmergedHydrostatic { .. });
                if !(follows_flow && friction.is_some() && submerged) {
                    return Err(SetupError::PorePressure(
                        "the sediment needs a frictional law (μ(I) or μ(I_v)) and the effective friction pressure \
                         (physics.friction_pressure: Effective(pore_fluid: ..))"
                            .into(),
                    ));
                }
                for phase in [settings.sediment_phase, settings.pore_phase] {
                    if phase as usize >= phases.len() {
                        return Err(SetupError::UnknownPhase(phase, phases.len()));
                    }
                }
                Some(PoreStage {
                    settings,
                    solver: PoreSolver::default(),
                    sediment: Vec::new(),
                    liquid: Vec::new(),
                    old_fraction: Vec::new(),
                    relaxation_rate: Vec::new(),
                    dilatancy_friction: Vec::new(),
                })
            }
            None => None,
        };
        let flow_viscosity = follows_flow.then(|| FlowViscosity {
            turbulence: params.turbulence,
            friction,
            pore,
            strain_rate: Vec::new(),
            pair: (modules
                && matches!(params.viscous_solver, ViscousSolver::Implicit { law_per_pair: true, .. })
                && phases.iter().any(|phase| phase.material.needs_strain_rate()))
            .then(PairStage::default),
        });
        let implicit_viscosity = match params.viscous_solver {
            ViscousSolver::Implicit { tolerance, max_iterations, balanced, local_normalisation, .. } if modules => {
                Some(ImplicitStage {
                    tolerance,
                    max_iterations,
                    local_normalisation,
                    balanced: balanced && params.splitting.predictor_share() < 1.0,
                    solver: ImplicitViscosity::default(),
                    held_back: Vec::new(),
                    raw: Vec::new(),
                })
            }
            _ => None,
        };
        let artificial_viscosity = params.artificial_viscosity.map(|av| ArtificialStage {
            coefficient: av.coefficient,
            wall_factor: av.wall_factor,
            signal_speed: policy.artificial_viscosity_speed.or(av.signal_speed).unwrap_or(0.0),
        });
        let shifting =
            params.shifting.map(|settings| ShiftStage { settings, shifts: Vec::new(), partials: Vec::new() });
        let continuity = match policy.density_evolution {
            DensityEvolution::Continuity { diffusion } => Some(ContinuityStage {
                diffusivity: diffusion * policy.sound_speed().unwrap_or(0.0) * params.reference.particle_spacing,
                rate: Vec::new(),
                gradient: Vec::new(),
            }),
            DensityEvolution::Positions => None,
        };
        Ok(Modules { flow_viscosity, implicit_viscosity, artificial_viscosity, shifting, continuity })
    }
}

/// Gives every particle whose solid fraction is not yet set (NaN: at t = 0, or pushed by an
/// inlet since) the sediment's initial packing, or 0 outside the sediment.
/// [`Simulation::compression`] from the fields it reads, for where `self` is borrowed apart.
fn compression_of<'a>(
    policy: Policy,
    continuity: bool,
    number_density: &'a [Real],
    evolved_number_density: &'a [Real],
) -> Option<&'a [Real]> {
    policy.compression_weight.then_some(if continuity { evolved_number_density } else { number_density })
}

fn fill_initial_fraction(particles: &mut Particles, settings: &PoreSettings) {
    let (kind, phase) = (&particles.kind, &particles.phase);
    particles.solid_fraction.par_iter_mut().enumerate().with_min_len(MIN_ROWS).for_each(|(k, phi)| {
        if phi.is_nan() {
            let sediment = kind[k] == Kind::Fluid && phase[k].0 == settings.sediment_phase;
            *phi = if sediment { settings.initial_fraction } else { 0.0 };
        }
    });
}

/// Applies `f(velocity, position, is_fluid, rest_density, force)` to every particle in parallel.
fn update_fluid(p: &mut Particles, force: &[Vec2], f: impl Fn(&mut Vec2, &mut Vec2, bool, Real, Vec2) + Sync + Send) {
    p.velocity
        .par_iter_mut()
        .zip(p.position.par_iter_mut())
        .zip(p.kind.par_iter().zip(p.density.par_iter()))
        .zip(force.par_iter())
        .with_min_len(MIN_ROWS)
        .for_each(|(((u, x), (k, rho)), g)| f(u, x, *k == Kind::Fluid, *rho, *g))
}

impl Simulation {
    /// Stages 1 and 2: removes gates whose time has come, runs the open boundaries' pass, sorts
    /// the particles by cell every `reorder_interval` steps, and rebuilds the neighbour list at
    /// x^k (radius r_e + skin) when the particle set changed or some particle has moved more
    /// than half the skin since the last build (otherwise the list of the last x* still holds
    /// every pair inside r_e).
    pub(super) fn prepare(&mut self, t: Real) {
        if self.split.is_some() {
            return self.prepare_split(t);
        }
        let removed = self.apply_events(t);
        let changed = self.open.apply(&mut self.particles, &self.phases, &self.params.reference, self.params.gravity);
        let skin = self.params.neighbour_skin;
        if removed || (self.params.reorder_interval > 0 && self.step.is_multiple_of(self.params.reorder_interval)) {
            self.reorder();
        } else if changed || 2.0 * self.moved_since_build() > skin {
            self.build_neighbours();
        }
    }

    /// Stages 1 and 2 of a split run (see `crate::split`): the same decisions as on one
    /// process, taken over every process's own particles; on a rebuild the particles are dealt
    /// out again, otherwise the halo copies take their owners' values.
    fn prepare_split(&mut self, t: Real) {
        let removed = self.apply_events(t);
        self.mark_owned();
        let volume = self.particle_volume();
        let lost_here =
            self.open.remove_lost_owned(&mut self.particles, &self.scratch.owned, self.params.gravity, volume);
        let moved = self.moved_since_build_owned();
        let Some(split) = &self.split else { return };
        let changed = split.any(lost_here);
        let moved = split.max(moved);
        let sort = self.params.reorder_interval > 0 && self.step.is_multiple_of(self.params.reorder_interval);
        let stale = split.stale;
        if removed || changed || sort || 2.0 * moved > self.params.neighbour_skin {
            self.repartition(true);
        } else if stale {
            // Rebuilt within the last step (at x*): the halo is chosen again by the new list's
            // columns, so that no particle strays far from where its slab was cut.
            self.repartition(false);
        } else if let Some(split) = &mut self.split {
            split.refresh(&mut self.particles).expect("the processes exchange records of one layout");
        }
    }

    /// The largest displacement since the build of this process's own particles (by the
    /// column of their position; all particles on one process), infinite when the particle set
    /// has changed.
    fn moved_since_build_owned(&self) -> Real {
        let Some(split) = &self.split else { return self.moved_since_build() };
        let (now, then) = (&self.particles.position, &self.scratch.built_at);
        if now.len() != then.len() || self.list.n_particles() != now.len() {
            return Real::INFINITY;
        }
        let (list, search) = (&self.list, &self.search);
        let own = split.own_columns();
        now.par_iter()
            .zip(then.par_iter())
            .with_min_len(MIN_ROWS)
            .filter(|(a, _)| own.contains(&search.column_of(**a)))
            .map(|(a, b)| list.separation(*b, *a).norm())
            .reduce(|| 0.0, Real::max)
    }

    /// Wall and dummy particles take their body's velocity at time t; open-boundary buffers keep
    /// their own.
    pub(super) fn move_boundaries(&mut self, t: Real) {
        let (bodies, open) = (&self.bodies, &self.open);
        let p = &mut self.particles;
        p.velocity.par_iter_mut().zip(p.kind.par_iter()).zip(p.body.par_iter()).with_min_len(MIN_ROWS).for_each(
            |((u, k), b)| {
                if k.is_boundary() && !open.is_buffer(*b) {
                    *u = bodies[b.0 as usize].motion.velocity_at(t);
                }
            },
        );
    }

    /// The step's particle masks: pressure sources (all but dummies, unless the pressure policy
    /// says that dummies carry a pressure) and fluid.
    pub(super) fn mark_particles(&mut self) {
        let n = self.particles.len();
        self.scratch.force.resize(n, Vec2::zeros());
        self.scratch.source.clear();
        let dummies = self.pressure.policy().dummies_carry_pressure;
        self.scratch.source.extend(self.particles.kind.iter().map(|&k| k != Kind::Dummy || dummies));
        self.scratch.fluid.clear();
        self.scratch.fluid.extend(self.particles.kind.iter().map(|&k| k == Kind::Fluid));
    }

    /// Stage 3, walls: wall and dummy particles get mirrored velocities `2 u_wall − ũ` for the
    /// viscous stress, so that no-slip holds at the wall surface rather than at the wall layer.
    /// Fluid and open-boundary buffers keep their own velocity.
    pub(super) fn mirror_wall_velocities(&mut self) {
        let n = self.particles.len();
        let mut shear_velocity = std::mem::take(&mut self.scratch.shear_velocity);
        shear_velocity.resize(n, Vec2::zeros());
        let mut flowing = std::mem::take(&mut self.scratch.flowing);
        flowing.clear();
        let open = &self.open;
        flowing.extend(
            self.particles.kind.iter().zip(&self.particles.body).map(|(&k, b)| k == Kind::Fluid || open.is_buffer(*b)),
        );
        no_slip_velocity(&self.stencil(), &self.particles.velocity, &flowing, &mut shear_velocity);
        self.scratch.flowing = flowing;
        self.scratch.shear_velocity = shear_velocity;
    }

    /// Stage 3, the flow-dependent viscosity (switched on by a strain-rate law or turbulence):
    /// the effective viscosity of every fluid particle from its corrected strain rate and its
    /// friction pressure at x^k, the material's law plus `ρ ν_t` when turbulence is on. With the
    /// pore-pressure module the friction pressure is less the excess pore pressure, the
    /// sediment's friction gains tan ψ, and the pore state advances over the step `dt`
    /// (`update_pore_state`). Boundary particles keep theirs (a fluid–wall pair uses the
    /// fluid's, see `viscous_term`).
    pub(super) fn update_viscosity(&mut self, dt: Real) {
        let Some(mut stage) = self.modules.flow_viscosity.take() else { return };
        let n = self.particles.len();
        stage.strain_rate.resize(n, Sym2::ZERO);
        match &mut stage.pair {
            // The pairs need the whole gradient; the particles' strain rate is its symmetric part.
            Some(pair) => {
                pair.gradient.resize(n, [[0.0; 2]; 2]);
                velocity_gradient_corrected(&self.stencil(), &self.scratch.shear_velocity, &mut pair.gradient);
                stage.strain_rate.par_iter_mut().zip(pair.gradient.par_iter()).with_min_len(MIN_ROWS).for_each(
                    |(e, [[dudx, dudy], [dvdx, dvdy]])| *e = Sym2 { xx: *dudx, yy: *dvdy, xy: 0.5 * (dudy + dvdx) },
                );
            }
            None => strain_rate_corrected(&self.stencil(), &self.scratch.shear_velocity, &mut stage.strain_rate),
        }
        if let Some(friction) = &mut stage.friction {
            let (phase, kind) = (&self.particles.phase, &self.particles.kind);
            let compression = self.compression();
            let reads_pressure = &friction.reads_pressure;
            friction_pressure(
                &self.stencil(),
                &self.particles.pressure,
                &self.particles.number_density,
                &self.scratch.source,
                compression,
                kind,
                |i| phase[i].0,
                |i| kind[i] == Kind::Fluid && reads_pressure[phase[i].0 as usize],
                friction.choice,
                friction.pore_unit_weight,
                (self.params.domain.0.x, self.params.domain.1.x),
                &mut friction.scratch,
            );
        }
        if let (Some(pore), Some(friction)) = (&mut stage.pore, &mut stage.friction) {
            self.update_pore_state(pore, &stage.strain_rate, &friction.scratch.pressure, dt);
            // The grains carry what the pore liquid's excess does not: that of the step's end,
            // which the backward-Euler solve gives, so that the friction and the pore pressure
            // of a step agree (with p_e^k here, a lag of one step, the loose run's front moved
            // with the step size).
            let p = &self.particles;
            friction
                .scratch
                .pressure
                .par_iter_mut()
                .zip(p.pore_pressure.par_iter())
                .with_min_len(MIN_ENTRIES)
                .for_each(|(f, pe)| {
                    *f = (*f - pe).max(0.0);
                });
        }
        let (phases, turbulence, l0) = (&self.phases, stage.turbulence, self.params.reference.particle_spacing);
        let p = &mut self.particles;
        let law_pressure: &[Real] = match &stage.friction {
            Some(friction) => &friction.scratch.pressure,
            None => &p.pressure,
        };
        // The dilatancy friction tan ψ of the step (none without the pore module).
        let dilatancy = stage.pore.as_ref().map(|pore| (pore.settings.sediment_phase, &pore.dilatancy_friction));
        // A split run's limit is the largest over the processes' own particles (the halo's
        // outer copies are not exact).
        let owned = self.split.as_ref().map(|_| self.scratch.owned.as_slice());
        let largest = p
            .viscosity
            .par_iter_mut()
            .enumerate()
            .zip(stage.strain_rate.par_iter())
            .zip(p.kind.par_iter().zip(p.phase.par_iter()))
            .zip(p.density.par_iter().zip(law_pressure.par_iter()))
            .with_min_len(MIN_ROWS)
            .map(|((((i, mu), e), (kind, phase)), (rho, pressure))| {
                if *kind != Kind::Fluid {
                    return 0.0;
                }
                let own = owned.is_none_or(|o| o[i]);
                let norm = e.norm();
                let eddy = turbulence.map_or(0.0, |t| rho * t.eddy_viscosity(norm, l0));
                let material = &phases[phase.0 as usize].material;
                *mu = match dilatancy {
                    Some((sediment, tan_psi)) if phase.0 == sediment => {
                        material.effective_viscosity_with(norm, *pressure, tan_psi[i])
                    }
                    _ => material.effective_viscosity(norm, *pressure),
                } + eddy;
                if own { *mu / rho } else { 0.0 }
            })
            .reduce(|| 0.0, Real::max);
        self.max_kinematic_viscosity = match &self.split {
            Some(split) => split.max(largest),
            None => largest,
        };
        if let (Some(pair), Some(t)) = (&mut stage.pair, turbulence) {
            // The pairs take the mean of their particles' eddy viscosities.
            let p = &self.particles;
            pair.eddy.clear();
            pair.eddy.par_extend(
                stage
                    .strain_rate
                    .par_iter()
                    .zip(p.density.par_iter())
                    .with_min_len(MIN_ENTRIES)
                    .map(|(e, rho)| rho * t.eddy_viscosity(e.norm(), l0)),
            );
        }
        self.modules.flow_viscosity = Some(stage);
    }

    /// Stage 3, the pore state (switched on by `physics.pore_pressure`): the excess pore
    /// pressure of the step's end, solved with the packing's relaxation over the step taken at
    /// the effective pressure `friction_pressure − p_e^{k+1}` (see `crate::pore`), and then, at
    /// that pressure, each sediment particle's solid fraction of the step's end and the step's
    /// mean dilatancy friction (`pore.dilatancy_friction`).
    fn update_pore_state(&mut self, pore: &mut PoreStage, strain_rate: &[Sym2], friction_pressure: &[Real], dt: Real) {
        let s = pore.settings;
        let p = &mut self.particles;
        pore.sediment.clear();
        pore.sediment.extend(p.kind.iter().zip(&p.phase).map(|(k, ph)| *k == Kind::Fluid && ph.0 == s.sediment_phase));
        pore.liquid.clear();
        pore.liquid.extend(p.kind.iter().zip(&p.phase).map(|(k, ph)| *k == Kind::Fluid && ph.0 == s.pore_phase));
        // Particles that entered since (an inlet's) start at the initial packing.
        fill_initial_fraction(p, &s);
        pore.old_fraction.clear();
        pore.old_fraction.extend_from_slice(&p.solid_fraction);
        // Both pore columns are rewritten below; taken out, the rest of the store is read only.
        let mut pore_pressure = std::mem::take(&mut p.pore_pressure);
        let mut solid_fraction = std::mem::take(&mut p.solid_fraction);
        let p = &self.particles;
        let (sediment, old) = (&pore.sediment, &pore.old_fraction);
        // The relaxation's coefficient a = (1 − e^{−φ γ̇ K Δt}) / (φ Δt) of each particle.
        pore.relaxation_rate.clear();
        pore.relaxation_rate.par_extend(
            old.par_iter().zip(strain_rate.par_iter()).enumerate().with_min_len(MIN_ENTRIES).map(|(i, (&phi, e))| {
                if sediment[i] { s.relaxation_coefficient(phi, 2.0 * e.norm(), dt) } else { 0.0 }
            }),
        );
        // Particle i's shear number at effective pressure p' (its law's, at its strain rate).
        let phases = &self.phases;
        let shear_number = |i: usize, effective: Real| {
            phases[p.phase[i].0 as usize].material.shear_number(strain_rate[i].norm(), effective).unwrap_or(0.0)
        };
        let equilibrium = |i: usize, effective: Real| s.equilibrium_fraction(shear_number(i, effective));
        let system = PoreSystem {
            stencil: self.stencil(),
            sediment,
            liquid: &pore.liquid,
            solid_fraction: old,
            dt,
            order: self.search.cell_columns(),
        };
        let compaction = Compaction {
            start_fraction: old,
            rate: &pore.relaxation_rate,
            friction_pressure,
            equilibrium: &equilibrium,
        };
        // Reaching a limit is not an error: the step goes on with the last iterate.
        pore.solver.solve(&s, &system, &compaction, &mut pore_pressure, PORE_TOLERANCE, PORE_MAX_ITERATIONS);
        // The packing of the step's end and the step's mean dilatancy friction, at the
        // effective pressure of the step's end.
        pore.dilatancy_friction.resize(p.len(), 0.0);
        solid_fraction
            .par_iter_mut()
            .zip(pore.dilatancy_friction.par_iter_mut())
            .zip(pore_pressure.par_iter())
            .enumerate()
            .with_min_len(MIN_ROWS)
            .for_each(|(i, ((phi, tan_psi), pe))| {
                if !sediment[i] {
                    *tan_psi = 0.0;
                    return;
                }
                let rate = 2.0 * strain_rate[i].norm();
                let number = shear_number(i, (friction_pressure[i] - pe).max(0.0));
                *phi = s.relaxed_fraction(old[i], rate, number, dt);
                *tan_psi = s.mean_dilatancy_friction(old[i], rate, number, dt);
            });
        self.particles.solid_fraction = solid_fraction;
        self.particles.pore_pressure = pore_pressure;
    }

    /// Stage 3, predict: `û = u + Δt (g + f/ρ)` with `f` the explicit viscous term plus
    /// `−(1 − α)∇p^k` when α < 1 (the whole `−∇p^k`, kept in `scratch.gradient`, with the
    /// incremental splitting), or, with the implicit viscous solve switched on, `f` without
    /// viscosity and then `ρ u* − Δt ∇·(μ∇u*) = ρ û`; `x* = x + Δt u*` for all particles (moving
    /// gates move). Returns the implicit solve's iterations (0 when explicit).
    pub(super) fn predict(&mut self, dt: Real, gravity: Vec2) -> usize {
        let n = self.particles.len();
        let mut force = std::mem::take(&mut self.scratch.force);
        let predictor_share = self.params.splitting.predictor_share();
        let explicit = self.modules.implicit_viscosity.is_none();
        let fused =
            explicit && predictor_share > 0.0 && self.params.pressure_gradient == PressureGradient::Conservative;
        if fused {
            // Both at x^k over the same list: one pass over the neighbours instead of two.
            let mut grad = std::mem::take(&mut self.scratch.gradient);
            grad.resize(n, Vec2::zeros());
            let fields = ViscousAndPressure {
                viscosity: &self.particles.viscosity,
                fluid: &self.scratch.fluid,
                velocity: &self.scratch.shear_velocity,
                pressure: &self.particles.pressure,
                source: &self.scratch.source,
                artificial: self.artificial_viscosity(),
                share: predictor_share,
                compression: self.compression(),
            };
            viscous_minus_pressure_gradient(&self.stencil(), &fields, &mut force, &mut grad);
            self.scratch.gradient = grad;
        } else if !explicit {
            force.par_iter_mut().with_min_len(MIN_ENTRIES).for_each(|f| *f = Vec2::zeros());
        } else {
            viscous_term_weighted(
                &self.stencil(),
                &self.particles.viscosity,
                &self.scratch.fluid,
                &self.scratch.shear_velocity,
                self.compression(),
                &mut force,
            );
        }
        if predictor_share > 0.0 && !fused {
            let mut grad = std::mem::take(&mut self.scratch.gradient);
            grad.resize(n, Vec2::zeros());
            self.pressure_gradient(&mut grad);
            force
                .par_iter_mut()
                .zip(grad.par_iter())
                .with_min_len(MIN_ENTRIES)
                .for_each(|(f, g)| *f -= g * predictor_share);
            self.scratch.gradient = grad;
        }
        let iterations = match self.modules.implicit_viscosity.take() {
            Some(mut stage) => {
                // Balanced: û without the share of ∇p^k the correction will apply, so that the
                // solve does not diffuse into the walls what the pressure will cancel.
                let missing = 1.0 - predictor_share;
                if stage.balanced {
                    // One Shepard pass over the fluid neighbours: what is held back is the
                    // pressure's balance of the body forces, not its particle-scale noise. Held
                    // back raw, the noise the solve damps in û came back whole after it, and the
                    // 24° incline's pressure noise grew ×1.35 every 0.1 s from 5 s until its rows
                    // disordered and it jammed (PPE, l0 5 mm).
                    let (mut raw, mut held_back) =
                        (std::mem::take(&mut stage.raw), std::mem::take(&mut stage.held_back));
                    raw.resize(n, Vec2::zeros());
                    held_back.resize(n, Vec2::zeros());
                    self.pressure_gradient(&mut raw);
                    let (stencil, fluid) = (self.stencil(), &self.scratch.fluid);
                    held_back.par_iter_mut().zip(force.par_iter_mut()).enumerate().with_min_len(MIN_ROWS).for_each(
                        |(i, (out, f))| {
                            *out = Vec2::zeros();
                            if fluid[i] {
                                let (mut sum, mut weights) = (raw[i], 1.0);
                                stencil.for_each_pair(i, |j, _, _, w| {
                                    if fluid[j] {
                                        sum += raw[j] * w;
                                        weights += w;
                                    }
                                });
                                *out = sum / weights * missing;
                                *f -= *out;
                            }
                        },
                    );
                    (stage.raw, stage.held_back) = (raw, held_back);
                }
                update_fluid(&mut self.particles, &force, |u, _, fluid, rho, f| {
                    if fluid {
                        *u += (gravity + f / rho) * dt;
                    }
                });
                let mut velocity = std::mem::take(&mut self.particles.velocity);
                // The law per pair of a strain-rate material (see `PairStage`).
                let flow = self.modules.flow_viscosity.as_ref();
                let law_pressure: &[Real] = match flow.and_then(|f| f.friction.as_ref()) {
                    Some(friction) => &friction.scratch.pressure,
                    None => &self.particles.pressure,
                };
                let dilatancy = flow
                    .and_then(|f| f.pore.as_ref())
                    .map(|pore| (pore.settings.sediment_phase, pore.dilatancy_friction.as_slice()));
                let (phases, phase, fluid) = (&self.phases, &self.particles.phase, &self.scratch.fluid);
                let shear_velocity = &self.scratch.shear_velocity;
                let pair_law = flow.and_then(|f| f.pair.as_ref()).map(|pair| {
                    move |i: usize, j: usize, x_ij: Vec2| -> Option<Real> {
                        let own = phase[i].0;
                        let material = &phases[own as usize].material;
                        if !fluid[j] || phase[j].0 != own || !material.needs_strain_rate() {
                            return None;
                        }
                        let (gradient, u) = (&pair.gradient, shear_velocity);
                        let rate = pair_strain_rate(&gradient[i], &gradient[j], x_ij, u[j] - u[i]);
                        let pressure = 0.5 * (law_pressure[i] + law_pressure[j]);
                        let mu = match dilatancy {
                            Some((sediment, tan_psi)) if own == sediment => {
                                material.effective_viscosity_with(rate, pressure, 0.5 * (tan_psi[i] + tan_psi[j]))
                            }
                            _ => material.effective_viscosity(rate, pressure),
                        };
                        let eddy = if pair.eddy.is_empty() { 0.0 } else { 0.5 * (pair.eddy[i] + pair.eddy[j]) };
                        Some(mu + eddy)
                    }
                });
                let system = ViscousSystem {
                    // The fields, not `self.stencil()`: the split is borrowed apart.
                    stencil: Stencil {
                        neighbours: &self.list,
                        positions: &self.particles.position,
                        weight: self.weight,
                        reference: self.params.reference,
                    },
                    viscosity: &self.particles.viscosity,
                    fluid: &self.scratch.fluid,
                    density: &self.particles.density,
                    wall_velocity: &self.scratch.shear_velocity,
                    compression: compression_of(
                        self.pressure.policy(),
                        self.modules.continuity.is_some(),
                        &self.particles.number_density,
                        &self.particles.evolved_number_density,
                    ),
                    dt,
                    order: self.search.cell_columns(),
                    pair_viscosity: pair_law
                        .as_ref()
                        .map(|f| f as &(dyn Fn(usize, usize, Vec2) -> Option<Real> + Sync)),
                    local_normalisation: stage.local_normalisation,
                };
                let split = self.split.as_mut();
                let iterations =
                    stage.solver.solve(&system, &mut velocity, stage.tolerance, stage.max_iterations, split);
                self.particles.velocity = velocity;
                if stage.balanced {
                    update_fluid(&mut self.particles, &stage.held_back, |u, _, fluid, rho, g| {
                        if fluid {
                            *u += g * (dt / rho);
                        }
                    });
                }
                self.modules.implicit_viscosity = Some(stage);
                update_fluid(&mut self.particles, &force, |u, x, _, _, _| *x += *u * dt);
                iterations
            }
            None => {
                update_fluid(&mut self.particles, &force, |u, x, fluid, rho, f| {
                    if fluid {
                        *u += (gravity + f / rho) * dt;
                    }
                    *x += *u * dt;
                });
                0
            }
        };
        self.scratch.force = force;
        iterations
    }

    /// Stage 4: the list from x^k still holds every pair closer than r_e at x* unless two
    /// particles closed in by more than the skin; rebuilt at x* then. Returns whether it was.
    pub(super) fn restencil(&mut self) -> bool {
        let moved = match &self.split {
            Some(split) => split.max(self.moved_since_build_owned()),
            None => self.moved_since_build(),
        };
        let rebuilt = 2.0 * moved > self.params.neighbour_skin;
        if rebuilt {
            self.build_neighbours();
            if let Some(split) = &mut self.split {
                split.stale = true;
            }
        }
        rebuilt
    }

    /// Stage 6: buffer particles first get the pressure they are held at (as the method's policy
    /// says), then the solver computes `p^{k+1}` from `n*`.
    pub(super) fn solve_pressure(&mut self, dt: Real, gravity: Vec2) -> Result<PressureReport, Divergence> {
        let policy: BufferPressure = self.pressure.policy().buffer_pressure;
        let uniform_density = self.uniform_density();
        let prescribed = self.open.buffer_pressure(&self.particles, policy, &self.params.reference, gravity);
        let mut pressure = std::mem::take(&mut self.particles.pressure);
        let input = PressureInput {
            stencil: Stencil {
                neighbours: &self.list,
                positions: &self.particles.position,
                weight: self.weight,
                reference: self.params.reference,
            },
            order: self.search.cell_columns(),
            number_density: if self.modules.continuity.is_some() {
                &self.particles.evolved_number_density
            } else {
                &self.particles.number_density
            },
            velocity: &self.particles.velocity,
            rest_density: &self.particles.density,
            kind: &self.particles.kind,
            dt,
            gravity,
            uniform_density,
            prescribed,
            applied_gradient: (self.params.splitting == PressureSplitting::Incremental)
                .then_some(self.scratch.gradient.as_slice()),
        };
        let spread = self.split.as_mut().map(|s| s as &mut dyn silt_pressure::Spread);
        let solved = self.pressure.solve(&input, &mut pressure, spread);
        self.particles.pressure = pressure;
        solved.map_err(|e| Divergence {
            step: self.step,
            time: self.time,
            reason: DivergenceReason::PressureSolve(e.to_string()),
            particle: None,
            position: None,
            detail: format!("pressure solve failed: {e}"),
        })
    }

    /// Stage 7: `u' = −α Δt/ρ ∇p^{k+1}` (relaxed) or `u' = −Δt/ρ (∇p^{k+1} − ∇p^k)` with the
    /// predictor's `∇p^k` (incremental); `u = u* + u'`; `x = x* + Δt u'` (positions take the
    /// correction too, so that they move with the final velocity's pressure part); with periodic
    /// x, positions are wrapped into the period.
    pub(super) fn correct(&mut self, dt: Real) {
        let alpha = self.params.splitting.correction_share();
        let mut force = std::mem::take(&mut self.scratch.force);
        // The solve's own pair geometry at x*, where its gradient is the plain conservative one.
        let from_solve = self.params.pressure_gradient == PressureGradient::Conservative
            && self.modules.artificial_viscosity.is_none()
            && self.compression().is_none()
            && self.pressure.gradient_at_solve(&self.scratch.fluid, &self.particles.pressure, &mut force);
        if !from_solve {
            self.pressure_gradient(&mut force);
        }
        if self.params.splitting == PressureSplitting::Incremental {
            let applied = &self.scratch.gradient;
            debug_assert_eq!(applied.len(), force.len(), "no particle comes or goes between predictor and correction");
            force.par_iter_mut().zip(applied.par_iter()).with_min_len(MIN_ROWS).for_each(|(f, g)| *f -= g);
        }
        update_fluid(&mut self.particles, &force, |u, x, fluid, rho, grad| {
            if fluid {
                let correction = grad * (-alpha * dt / rho);
                *u += correction;
                *x += correction * dt;
            }
        });
        self.scratch.force = force;
        self.wrap_periodic();
    }

    /// With periodic x, positions are wrapped into the period.
    fn wrap_periodic(&mut self) {
        if self.params.periodic_x {
            let (x_min, period) = (self.params.domain.0.x, self.params.domain.1.x - self.params.domain.0.x);
            self.particles.position.par_iter_mut().with_min_len(MIN_ROWS).for_each(|x| {
                if x.x < x_min || x.x >= x_min + period {
                    x.x = x_min + (x.x - x_min).rem_euclid(period);
                }
            });
        }
    }

    /// Stage 7, shifting (switched on by `Params::shifting`, see [`ShiftingSettings`]): each
    /// fluid particle moves by `δr = −A l0 |u| Δt ∇C`, `∇C = −(1/n0) Σ_j w'(r) x_ij / r`, not at
    /// all at the free surface (`n/n0` below the threshold) and only along an interface with
    /// another phase, capped at `max_shift` spacings; its velocity takes
    /// `∇u · δr` with the corrected velocity gradient. A particle whose neighbours do not span the
    /// plane (a splash) does not shift. Gather-only, then one update: the same at any thread
    /// count. Returns the largest and the mean shift over the fluid [m].
    pub(super) fn shift(&mut self, dt: Real) -> (Real, Real) {
        let Some(mut stage) = self.modules.shifting.take() else { return (0.0, 0.0) };
        let settings = stage.settings;
        // The correction moved the particles on since the list was last checked.
        self.restencil();
        let n = self.particles.len();
        let mut shifts = std::mem::take(&mut stage.shifts);
        shifts.resize(n, (Vec2::zeros(), Vec2::zeros()));
        let stencil = self.stencil();
        let (p, weight) = (&self.particles, self.weight);
        let (l0, n0) = (self.params.reference.particle_spacing, self.params.reference.n0);
        let largest = settings.max_shift * l0;
        // One phase: no interface to look for, and no per-pair reads of kind and phase.
        let several_phases = self.phases.len() > 1;
        shifts.par_iter_mut().with_min_len(MIN_ROWS).enumerate().for_each(|(i, out)| {
            *out = (Vec2::zeros(), Vec2::zeros());
            if p.kind[i] != Kind::Fluid {
                return;
            }
            let (u_i, phase) = (p.velocity[i], p.phase[i]);
            let (mut number, mut concentration_gradient, mut interface) = (0.0, Vec2::zeros(), Vec2::zeros());
            let mut gradient = VelocityGradient::default();
            stencil.for_each_neighbour_within(i, |j, x_ij, r2| {
                // One division per pair: w, w'/r and w/r² from 1/r².
                let inverse_square = 1.0 / r2;
                let (w, slope) = weight.weight_and_slope(r2.sqrt(), inverse_square);
                number += w;
                concentration_gradient -= x_ij * slope;
                let c = w * inverse_square;
                gradient.add(x_ij, p.velocity[j] - u_i, c);
                if several_phases && p.kind[j] == Kind::Fluid && p.phase[j] != phase {
                    interface += x_ij * c;
                }
            });
            // Free-surface particles stay where they are: the shift there would be along ∇C,
            // the surface normal, and its tangential part (with the corrected normal M⁻¹ Σ x_ij
            // w/r²) made the WC dam break gain energy and diverge at 0.27 s.
            if number < settings.free_surface * n0 {
                return;
            }
            let Some([[dudx, dudy], [dvdx, dvdy]]) = gradient.corrected(n0) else { return };
            let mut shift = concentration_gradient * (-settings.coefficient * l0 * u_i.norm() * dt / n0);
            // At an interface with another phase, only along it.
            let interface_length = interface.norm();
            if interface_length > 0.0 {
                let unit = interface / interface_length;
                shift -= unit * shift.dot(&unit);
            }
            let length = shift.norm();
            if length > largest {
                shift *= largest / length;
            }
            *out = (shift, Vec2::new(dudx * shift.x + dudy * shift.y, dvdx * shift.x + dvdy * shift.y));
        });
        let p = &mut self.particles;
        p.position
            .par_iter_mut()
            .zip(p.velocity.par_iter_mut())
            .zip(shifts.par_iter())
            .with_min_len(MIN_ROWS)
            .for_each(|((x, u), (shift, correction))| {
                *x += shift;
                *u += correction;
            });
        self.wrap_periodic();
        // Largest and mean over the fluid, in fixed chunks (the same at any thread count).
        let fluid = self.particles.count(Kind::Fluid).max(1) as Real;
        let largest = shifts.par_iter().with_min_len(MIN_ENTRIES).map(|s| s.0.norm()).reduce(|| 0.0, Real::max);
        let mut partials = std::mem::take(&mut stage.partials);
        partials.clear();
        partials.extend(shifts.chunks(4096).map(|c| c.iter().map(|s| s.0.norm()).sum::<Real>()));
        let mean = partials.iter().sum::<Real>() / fluid;
        stage.partials = partials;
        stage.shifts = shifts;
        self.modules.shifting = Some(stage);
        (largest, mean)
    }

    /// Stage 8: fluid statistics, and the health checks against the energy gravity released and
    /// the inlets brought in (`gravity` and `dt` of the step that began at `t`).
    pub(super) fn check(&mut self, gravity: Vec2, dt: Real, t: Real) -> Result<StepStats, Divergence> {
        let stats = self.gather_stats_with(self.params.gravity);
        if self.params.periodic_x {
            self.periodic_work += gravity.x * stats.momentum.x * dt;
        }
        // A split run's counts of the fluid lost so far, over every process (whole numbers and,
        // for the energy check only, the work they took, added in rank order).
        let (lost_before, open_work) = match &mut self.split {
            Some(split) => {
                let mut total = [0.0; 2];
                split.column_sums(&[self.open.lost() as Real, self.open.work()], 2, &mut total);
                let (lost, work) = (total[0] as u64, total[1]);
                self.split_lost = (lost, work);
                (lost, work)
            }
            None => (self.open.lost(), self.open.work()),
        };
        let released = self.initial_mechanical_energy - stats.potential_energy + self.periodic_work + open_work;
        let health = stats.check(&self.particles, &self.params.health, released, self.energy_floor, self.step - 1, t);
        self.agree(health)?;
        // Fluid past an open side is removed at the start of the next step: count it now.
        let sides = self.open.sides();
        let lost = lost_before + stats.n_leaving as u64;
        // Of all the fluid the run has had: what is left plus what was removed before.
        let share = lost as Real / (stats.n_fluid as Real + lost_before as Real).max(1.0);
        if lost > 0 && share > self.params.health.max_lost_fraction {
            return Err(Divergence {
                step: self.step - 1,
                time: t,
                reason: DivergenceReason::FluidLost,
                particle: None,
                position: None,
                detail: format!(
                    "{lost} fluid particles ({:.2} % of the fluid) have left through the open {} of the domain (limit {} %): raise the walls or the domain there, or set health.max_lost_fraction",
                    100.0 * share,
                    sides.describe(),
                    100.0 * self.params.health.max_lost_fraction
                ),
            });
        }
        Ok(stats)
    }

    /// The chosen pressure gradient of `self.particles.pressure` at the current positions.
    fn pressure_gradient(&self, out: &mut [Vec2]) {
        let stencil = self.stencil();
        let p = &self.particles;
        match self.params.pressure_gradient {
            PressureGradient::MinStabilised => gradient_min(&stencil, &p.pressure, &self.scratch.source, out),
            PressureGradient::Conservative => {
                // Only the fluid's gradient is used (predict and correct move fluid only).
                let fluid = Some(self.scratch.fluid.as_slice());
                let artificial = self.artificial_viscosity();
                let compression = self.compression();
                gradient_conservative_rows(
                    &stencil,
                    &p.pressure,
                    &self.scratch.source,
                    artificial,
                    fluid,
                    compression,
                    out,
                )
            }
        }
    }

    /// The number density the pressures came from (the continuity equation's when it is on),
    /// when the pressure policy weights the gradient's and the viscous term's pairs by their
    /// compression.
    pub(crate) fn compression(&self) -> Option<&[Real]> {
        let p = &self.particles;
        compression_of(
            self.pressure.policy(),
            self.modules.continuity.is_some(),
            &p.number_density,
            &p.evolved_number_density,
        )
    }

    /// The artificial viscous pressure of the conservative gradient, when switched on.
    fn artificial_viscosity(&self) -> Option<ArtificialViscosity<'_>> {
        self.modules.artificial_viscosity.map(|av| ArtificialViscosity {
            coefficient: av.coefficient,
            wall_factor: av.wall_factor,
            sound_speed: av.signal_speed,
            velocity: &self.particles.velocity,
            density: &self.particles.density,
            fluid: &self.scratch.fluid,
        })
    }

    pub(super) fn stencil(&self) -> Stencil<'_, KernelWeight> {
        Stencil {
            neighbours: &self.list,
            positions: &self.particles.position,
            weight: self.weight,
            reference: self.params.reference,
        }
    }

    /// Sorts particles by cell (and by id within a cell) for memory locality and rebuilds the
    /// neighbour list.
    pub(super) fn reorder(&mut self) {
        self.search.sort_by_cell_and_id(&self.particles.position, &self.particles.id);
        self.particles.permute(self.search.cell_order());
        self.build_neighbours();
    }

    /// Rebuilds the neighbour list at the current positions, each row in the order of the cells
    /// and, within a cell, of the ids: the same neighbour sums whatever the store's order.
    pub(super) fn build_neighbours(&mut self) {
        self.search.build_by_id(&self.particles.position, &self.particles.id, &mut self.list);
        self.scratch.built_at.clone_from(&self.particles.position);
    }

    /// The largest displacement of any particle since the neighbour list was built [m]
    /// (infinite when the particle set has changed). Pairs closer than r_e now were closer than
    /// r_e + skin then while twice this stays below the skin.
    fn moved_since_build(&self) -> Real {
        let (now, then) = (&self.particles.position, &self.scratch.built_at);
        if now.len() != then.len() || self.list.n_particles() != now.len() {
            return Real::INFINITY;
        }
        let list = &self.list;
        now.par_iter()
            .zip(then.par_iter())
            .with_min_len(MIN_ROWS)
            .map(|(a, b)| list.separation(*b, *a).norm())
            .reduce(|| 0.0, Real::max)
    }

    /// Stage 5: the number density at the current positions.
    pub(super) fn refresh_number_density(&mut self) {
        let mut n = std::mem::take(&mut self.particles.number_density);
        number_density(&self.stencil(), &mut n);
        self.particles.number_density = n;
    }

    /// The rest density of every fluid and wall particle when the phases have one. Walls take
    /// the first phase's density, so one density over the phases is one over every particle.
    fn uniform_density(&self) -> Option<Real> {
        let first = self.phases[0].rest_density;
        self.phases.iter().all(|phase| phase.rest_density == first).then_some(first)
    }

    /// Stage 5, n* at x*: the pressure solver's pair geometry for the coming solve in the same
    /// pass over the neighbours when it keeps one (the same n bits as `refresh_number_density`),
    /// that pass alone otherwise.
    pub(super) fn refresh_predicted_number_density(&mut self) {
        let mut n = std::mem::take(&mut self.particles.number_density);
        n.resize(self.particles.len(), 0.0);
        let geometry = PredictedGeometry {
            stencil: Stencil {
                neighbours: &self.list,
                positions: &self.particles.position,
                weight: self.weight,
                reference: self.params.reference,
            },
            velocity: &self.particles.velocity,
            rest_density: &self.particles.density,
            uniform_density: self.uniform_density(),
            kind: &self.particles.kind,
        };
        let fused = self.pressure.number_density_with_geometry(&geometry, &mut n);
        self.particles.number_density = n;
        if !fused {
            self.refresh_number_density();
        }
    }

    /// Stage 5, the continuity equation (when the pressure policy asks for it): each fluid
    /// particle's evolved number density takes `Δt (ṅ + δ c0 l0 D)` at x* with u*
    /// (`silt_operators::continuity_rate`; see `silt_pressure::DensityEvolution::Continuity`);
    /// a fluid particle starts at n0. Boundary particles carry the positions' value in the same
    /// column, so that it is what the solver turns into pressure, and a buffer particle released
    /// into the fluid starts from it. Gather-only: the same at any thread count.
    pub(super) fn evolve_number_density(&mut self, dt: Real) {
        let Some(mut stage) = self.modules.continuity.take() else { return };
        let n = self.particles.len();
        let n0 = self.params.reference.n0;
        let fluid = &self.scratch.fluid;
        let p = &mut self.particles;
        p.evolved_number_density
            .par_iter_mut()
            .zip(p.number_density.par_iter())
            .zip(fluid.par_iter())
            .with_min_len(MIN_ROWS)
            .for_each(|((evolved, positions), is_fluid)| {
                if !is_fluid {
                    *evolved = *positions;
                } else if evolved.is_nan() {
                    *evolved = n0;
                }
            });
        stage.rate.resize(n, 0.0);
        stage.gradient.resize(n, Vec2::zeros());
        let stencil = self.stencil();
        let p = &self.particles;
        continuity_rate(
            &stencil,
            &p.velocity,
            &p.evolved_number_density,
            fluid,
            stage.diffusivity,
            &mut stage.gradient,
            &mut stage.rate,
        );
        self.particles
            .evolved_number_density
            .par_iter_mut()
            .zip(stage.rate.par_iter())
            .with_min_len(MIN_ROWS)
            .for_each(|(evolved, rate)| *evolved += dt * rate);
        self.modules.continuity = Some(stage);
    }

    /// The step's figures, column by column of the last build (on a split run, this process's
    /// columns, summed over every process in column order: one process's bits).
    pub(super) fn gather_stats_with(&mut self, gravity: Vec2) -> StepStats {
        // Along a periodic x, gravity's work is accumulated instead (`periodic_work`).
        let gravity = if self.params.periodic_x { Vec2::new(0.0, gravity.y) } else { gravity };
        let figures = Figures {
            particle_volume: self.particle_volume(),
            n0: self.params.reference.n0,
            gravity,
            bounds: self.open.bounds(),
        };
        let order = self.search.cell_columns();
        let columns = match &self.split {
            Some(split) => split.own_columns(),
            None => 0..order.n_columns(),
        };
        StepStats::gather_columns(&self.particles, figures, order, columns, &mut self.scratch.partials);
        let local = StepStats::total(&self.scratch.partials);
        let Some(split) = &mut self.split else { return local };
        let (partials, totals) = (&mut self.scratch.column_partials, &mut self.scratch.column_totals);
        partials.clear();
        for p in &self.scratch.partials {
            p.push_sums(partials);
        }
        totals.resize(StepStats::SUMMED, 0.0);
        split.column_sums(partials, StepStats::SUMMED, totals);
        let largest_speed = split.max(local.max_speed);
        let largest_ratio = split.max(local.max_density_ratio);
        local.with_totals(totals, largest_speed, largest_ratio)
    }

    /// Removes gates whose time has come. Returns true if particles were removed.
    fn apply_events(&mut self, t: Real) -> bool {
        let mut removed = false;
        for b in self.bodies.iter_mut() {
            if let Motion::RemovedAt { time } = b.motion
                && b.present
                && t >= time
            {
                b.present = false;
                removed = true;
            }
        }
        if removed {
            let bodies = &self.bodies;
            let (kind, body) = (&self.particles.kind, &self.particles.body);
            let keep: Vec<bool> =
                (0..kind.len()).map(|i| !kind[i].is_boundary() || bodies[body[i].0 as usize].present).collect();
            self.particles.retain(|i| keep[i]);
        }
        removed
    }
}
