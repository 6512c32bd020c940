//! Open boundaries (METHOD.md §7; Shakibaeinia & Jin 2010): inlets that create particles behind
//! a buffer zone at a prescribed velocity, outlets whose buffer takes particles out of the flow,
//! and sinks that delete them.
//!
//! A buffer is a strip of boundary particles aligned with its section (an inlet's on a lattice),
//! carried at their own velocity (not their body's): those in the first layer are wall
//! particles, which carry pressure, the deeper ones dummies that complete the number density.
//! The fluid therefore sees an inlet as a wall moving at the inflow velocity and an outlet as a
//! wall retreating at the approaching flow's speed, so that removing particles makes no
//! pressure deficit upstream. Their pressure: under an outlet's water level, hydrostatic below
//! it (both methods); otherwise, with WC, that of the fluid beside the section (zero normal
//! gradient of the piezometric pressure), and with the PPE the one its system gives a wall.
//! All changes happen at the start of a step.

use crate::config::{BodyState, Phase, SetupError};
use crate::outflow::{Bounds, OpenSides, lost};
use serde::{Deserialize, Serialize};
use silt_geometry::{Motion, Section, buffer_depth};
use silt_math::{Real, Vec2};
use silt_operators::Reference;
use silt_particles::{BodyId, Kind, NewParticle, Particles, PhaseId};
use silt_pressure::BufferPressure;

/// The velocity across an inlet section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum InflowVelocity {
    /// One speed [m/s] along the section's direction.
    Uniform(Real),
    /// Speeds [m/s] at offsets [m] across the section (from its centre, positive to the left of
    /// the flow), interpolated linearly and held constant past the first and last points.
    Profile(Vec<(Real, Real)>),
}

impl InflowVelocity {
    /// Speed [m/s] at offset `t` [m] across the section.
    pub fn speed_at(&self, t: Real) -> Real {
        match self {
            InflowVelocity::Uniform(u) => *u,
            InflowVelocity::Profile(points) => {
                let Some(first) = points.first() else { return 0.0 };
                if t <= first.0 {
                    return first.1;
                }
                for w in points.windows(2) {
                    let ((t0, u0), (t1, u1)) = (w[0], w[1]);
                    if t <= t1 {
                        return if t1 > t0 { u0 + (u1 - u0) * (t - t0) / (t1 - t0) } else { u1 };
                    }
                }
                points[points.len() - 1].1
            }
        }
    }

    /// Discharge per unit depth [m²/s] through `section` on a lattice of spacing `l0`: the sum of
    /// the column speeds times `l0`, which is what the inlet delivers.
    pub fn discharge(&self, section: &Section, l0: Real) -> Real {
        section.columns(l0).iter().map(|&t| self.speed_at(t) * l0).sum()
    }
}

/// An open boundary of a simulation.
#[derive(Clone, Debug, PartialEq)]
pub enum OpenBoundary {
    /// Particles of one phase enter through `section` at `velocity`, from a buffer behind it.
    Inlet {
        /// The section and the inflow direction.
        section: Section,
        /// Velocity across it.
        velocity: InflowVelocity,
        /// Phase (index into the simulation's phases) of the particles created.
        phase: u16,
        /// Dynamic viscosity [Pa·s] created particles start with.
        viscosity: Real,
        /// Tracer value of created particles.
        tracer: u8,
    },
    /// Fluid particles crossing `section` in its direction leave the flow: they join the buffer
    /// beyond it, which moves on column by column at the normal speed of the fluid approaching
    /// it, and are deleted past its end.
    Outlet {
        /// The section and the outflow direction.
        section: Section,
        /// The buffer's pressure: hydrostatic below this water level [m] (the downstream control
        /// a subcritical channel needs), or, when `None`, the pressure of the fluid before the
        /// section with WC (zero normal gradient; for supercritical flow, jets, drains) and a
        /// wall's with the PPE.
        level: Option<Real>,
    },
    /// Fluid particles inside the box `[min, max]` [m] are deleted (a weir's overfall, a drain).
    Sink {
        /// Lower-left corner [m].
        min: Vec2,
        /// Upper-right corner [m].
        max: Vec2,
    },
}

impl OpenBoundary {
    /// The section of an inlet or outlet.
    pub fn section(&self) -> Option<&Section> {
        match self {
            OpenBoundary::Inlet { section, .. } | OpenBoundary::Outlet { section, .. } => Some(section),
            OpenBoundary::Sink { .. } => None,
        }
    }
}

/// The open boundaries of a simulation as one component of its step: the boundaries with the
/// bodies of their buffers, the energy and particle counts that crossed them, and the scratch of
/// their passes. Owned by `Simulation`; its methods take the particles and parameters they need.
#[derive(Debug, Default)]
pub(crate) struct OpenBoundaries {
    /// The open boundaries, each with the body of its buffer particles.
    boundaries: Vec<(OpenBoundary, BodyId)>,
    /// Per body: the open boundary whose buffer it is, if any (its particles keep their own
    /// velocity).
    buffer_of_body: Vec<Option<u16>>,
    /// Energy brought in through inlets, less the potential energy of what left [J/m].
    work: Real,
    /// Particles that crossed each open boundary so far.
    crossings: Vec<u64>,
    /// Largest speed of any inlet [m/s] (0 without).
    max_inflow_speed: Real,
    /// `work`, `crossings` and `lost` at the start of the step, restored if the step fails.
    work_before: Real,
    crossings_before: Vec<u64>,
    lost_before: u64,
    /// The domain box, which of its sides no wall closes (see [`OpenSides`]) and the margin
    /// past a closed side that is not yet a leak.
    bounds: Bounds,
    /// Fluid particles that left through an open side of the domain so far.
    lost: u64,
    scratch: OpenScratch,
}

/// Reused buffers of the open-boundary passes.
#[derive(Debug, Default)]
struct OpenScratch {
    /// Deepest buffer particle of each inlet column, all inlets one after another [m].
    column_depth: Vec<Real>,
    /// Per column, same layout: the summed normal speed and count of the fluid approaching an
    /// outlet (in the open-boundary pass), then the summed piezometric pressure and count of the
    /// fluid beside the section (for the buffers' pressure).
    column_flux: Vec<(Real, u32)>,
    /// Where each open boundary's columns start in `column_depth` and `column_flux`.
    column_start: Vec<usize>,
    /// The pressure held fixed at each particle (NaN: none), for the solve.
    prescribed: Vec<Real>,
    /// Particles to delete.
    remove: Vec<bool>,
}

impl OpenBoundaries {
    /// No open boundary, for a simulation of `body_count` bodies.
    pub fn none(body_count: usize) -> Self {
        OpenBoundaries { buffer_of_body: vec![None; body_count], ..Self::default() }
    }

    /// Sets up `open` on a new simulation's particles: each inlet and outlet gets a body for its
    /// buffer particles (appended to `bodies`), every inlet's buffer is filled on a lattice
    /// aligned with its section, and fluid particles already inside a buffer are removed.
    pub fn new(
        open: Vec<OpenBoundary>,
        particles: &mut Particles,
        bodies: &mut Vec<BodyState>,
        phases: &[Phase],
        reference: &Reference,
    ) -> Result<Self, SetupError> {
        let l0 = reference.particle_spacing;
        let depth = buffer_depth(l0, reference.influence_radius);
        for (k, boundary) in open.iter().enumerate() {
            if let OpenBoundary::Inlet { phase, .. } = boundary
                && *phase as usize >= phases.len()
            {
                return Err(SetupError::UnknownPhase(*phase, phases.len()));
            }
            if let Some(section) = boundary.section()
                && !(section.width >= l0 && section.normal().norm().is_finite())
            {
                return Err(SetupError::OpenBoundary(format!(
                    "open boundary {k}: the section must be at least one spacing wide and have a direction"
                )));
            }
        }
        // Fluid sampled where a buffer will be would overlap it.
        let in_buffer = |x: Vec2| {
            open.iter().any(|b| match b {
                OpenBoundary::Inlet { section, .. } => {
                    let s = section.depth(x);
                    s < 0.0 && s > -depth && section.spans(x)
                }
                OpenBoundary::Outlet { section, .. } => {
                    let s = section.depth(x);
                    s >= 0.0 && s < depth && section.spans(x)
                }
                OpenBoundary::Sink { .. } => false,
            })
        };
        let p = &*particles;
        let keep: Vec<bool> = (0..p.len()).map(|i| p.kind[i] != Kind::Fluid || !in_buffer(p.position[i])).collect();
        particles.retain(|i| keep[i]);
        if particles.count(Kind::Fluid) == 0 {
            return Err(SetupError::NoFluid);
        }
        let mut this = Self::none(bodies.len());
        for (k, boundary) in open.into_iter().enumerate() {
            // Inlets and outlets have a body for their buffer; sinks have none.
            let body = if boundary.section().is_some() {
                bodies.push(BodyState { motion: Motion::Fixed, present: true });
                this.buffer_of_body.push(Some(k as u16));
                BodyId(bodies.len() as u32 - 1)
            } else {
                BodyId::NONE
            };
            if let OpenBoundary::Inlet { section, velocity, phase, viscosity, tracer } = &boundary {
                let layers = (depth / l0).round() as usize;
                for t in section.columns(l0) {
                    let u = section.normal() * velocity.speed_at(t);
                    for j in 0..layers {
                        let s = (j as Real + 0.5) * l0;
                        particles.push(NewParticle {
                            kind: if s < l0 { Kind::Wall } else { Kind::Dummy },
                            phase: PhaseId(*phase),
                            body,
                            position: section.point(-s, t),
                            velocity: u,
                            density: phases[*phase as usize].rest_density,
                            viscosity: *viscosity,
                            tracer: *tracer,
                        });
                    }
                }
            }
            this.boundaries.push((boundary, body));
        }
        this.crossings = vec![0; this.boundaries.len()];
        this.max_inflow_speed = this
            .boundaries
            .iter()
            .filter_map(|(b, _)| match b {
                OpenBoundary::Inlet { velocity: InflowVelocity::Uniform(u), .. } => Some(u.abs()),
                OpenBoundary::Inlet { velocity: InflowVelocity::Profile(points), .. } => {
                    Some(points.iter().map(|p| p.1.abs()).fold(0.0, Real::max))
                }
                _ => None,
            })
            .fold(0.0, Real::max);
        Ok(this)
    }

    /// The open boundaries, in the order they were given.
    pub fn boundaries(&self) -> impl Iterator<Item = &OpenBoundary> {
        self.boundaries.iter().map(|(b, _)| b)
    }

    /// How many open boundaries there are.
    pub fn len(&self) -> usize {
        self.boundaries.len()
    }

    /// Particles that crossed each open boundary so far.
    pub fn crossings(&self) -> &[u64] {
        &self.crossings
    }

    /// Energy brought in through inlets, less the potential energy of what left [J/m].
    pub fn work(&self) -> Real {
        self.work
    }

    /// Largest speed of any inlet [m/s] (0 without).
    pub fn max_inflow_speed(&self) -> Real {
        self.max_inflow_speed
    }

    /// Puts saved counts back (a restart); `crossings` must have one entry per boundary.
    pub fn restore(&mut self, work: Real, crossings: Vec<u64>, lost: u64) {
        self.work = work;
        self.crossings = crossings;
        self.lost = lost;
    }

    /// Sets the domain box, its open sides and the leak margin: fluid past an open side is
    /// removed at the start of the next step and counted in [`lost`](Self::lost).
    pub fn set_bounds(&mut self, bounds: Bounds) {
        self.bounds = bounds;
    }

    /// The domain box, its open sides and the leak margin.
    pub fn bounds(&self) -> Bounds {
        self.bounds
    }

    /// The domain's open sides.
    pub fn sides(&self) -> OpenSides {
        self.bounds.sides
    }

    /// Fluid particles that left through an open side of the domain so far.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Remembers the counts at the start of a step, for [`rollback`](Self::rollback).
    pub fn begin_step(&mut self) {
        self.work_before = self.work;
        self.crossings_before.clone_from(&self.crossings);
        self.lost_before = self.lost;
    }

    /// Puts the counts back to the start of the step (the step failed).
    pub fn rollback(&mut self) {
        self.work = self.work_before;
        self.crossings.clone_from(&self.crossings_before);
        self.lost = self.lost_before;
    }

    /// The open boundary whose buffer body `b` is, if any.
    fn open_of(&self, b: BodyId) -> Option<usize> {
        if b == BodyId::NONE { None } else { self.buffer_of_body[b.0 as usize].map(usize::from) }
    }

    /// Whether body `b` is the buffer of an inlet or outlet (its particles carry their own
    /// velocity, not the body's motion).
    #[inline]
    pub fn is_buffer(&self, b: BodyId) -> bool {
        b != BodyId::NONE && self.buffer_of_body[b.0 as usize].is_some()
    }

    /// The open-boundary pass at the start of a step. Inlet buffer particles past their section
    /// join the fluid; fluid past an outlet section joins its buffer (a wall or dummy particle
    /// of the outlet's body, moving on at its column's speed, the mean normal speed of the fluid
    /// approaching the column) and is deleted past the buffer's end; fluid
    /// in a sink is deleted; each inlet column is refilled to the buffer's depth on its lattice.
    /// Fluid past an open side of the domain is deleted and counted in `lost`, taking its
    /// potential energy out of the budget as at a sink.
    /// `gravity` is the full (unramped) gravity of the energy budget. Returns true when particles
    /// were added or deleted.
    pub fn apply(&mut self, particles: &mut Particles, phases: &[Phase], reference: &Reference, gravity: Vec2) -> bool {
        if self.boundaries.is_empty() && !self.bounds.sides.any() {
            return false;
        }
        let l0 = reference.particle_spacing;
        let r_e = reference.influence_radius;
        let depth = buffer_depth(l0, r_e);
        let volume = l0 * l0;
        // The first layer carries pressure, the rest complete the number density, as at a wall.
        let layer = |s: Real| if s < l0 { Kind::Wall } else { Kind::Dummy };
        // What a particle brings in through an inlet: kinetic and potential energy plus the flow
        // work p V of the buffer pushing it. A particle leaving takes only its potential energy
        // out of the budget (which it leaves with): the energy check then compares the kinetic
        // energy with all that has come in, not with the net balance, a small difference of
        // two large fluxes that flux errors of a few per cent would swamp (they did, in the
        // semi-implicit test channel within 3.5 s).
        let energy = |rho: Real, u: Vec2, x: Vec2, pressure: Real| {
            rho * volume * (0.5 * u.norm_squared() - gravity.dot(&x)) + pressure * volume
        };
        let potential = |rho: Real, x: Vec2| -rho * volume * gravity.dot(&x);
        // Columns of each inlet and outlet, laid out one boundary after another.
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.column_depth.clear();
        scratch.column_flux.clear();
        scratch.column_start.clear();
        for (boundary, _) in &self.boundaries {
            scratch.column_start.push(scratch.column_depth.len());
            if let Some(section) = boundary.section() {
                let m = section.column_count(l0);
                scratch.column_depth.resize(scratch.column_depth.len() + m, -0.5 * l0);
                scratch.column_flux.resize(scratch.column_flux.len() + m, (0.0, 0));
            }
        }
        let n = particles.len();
        scratch.remove.clear();
        scratch.remove.resize(n, false);
        let mut removed = false;
        let p = &mut *particles;
        for i in 0..n {
            let x = p.position[i];
            let b = p.body[i];
            if lost(p, i, &self.bounds) {
                self.work -= potential(p.density[i], x);
                self.lost += 1;
                scratch.remove[i] = true;
                removed = true;
            } else if p.kind[i] == Kind::Fluid {
                for (k, (boundary, body)) in self.boundaries.iter().enumerate() {
                    match boundary {
                        OpenBoundary::Outlet { section, .. } => {
                            let s = section.depth(x);
                            if (0.0..depth).contains(&s) && section.spans(x) {
                                self.work -= potential(p.density[i], x);
                                self.crossings[k] += 1;
                                p.kind[i] = layer(s);
                                p.body[i] = *body;
                                break;
                            }
                            // The approaching flow sets the speed of the buffer column ahead.
                            if s >= -r_e && section.spans(x) {
                                let c = section.column_of(section.offset(x), l0);
                                let f = &mut scratch.column_flux[scratch.column_start[k] + c];
                                f.0 += p.velocity[i].dot(&section.normal());
                                f.1 += 1;
                            }
                        }
                        OpenBoundary::Sink { min, max }
                            if x.x >= min.x && x.x <= max.x && x.y >= min.y && x.y <= max.y =>
                        {
                            self.work -= potential(p.density[i], x);
                            self.crossings[k] += 1;
                            scratch.remove[i] = true;
                            removed = true;
                            break;
                        }
                        _ => {}
                    }
                }
            } else if let Some(k) = self.open_of(b) {
                if let OpenBoundary::Outlet { section, .. } = &self.boundaries[k].0 {
                    let s = section.depth(x);
                    if s > depth {
                        scratch.remove[i] = true;
                        removed = true;
                    } else {
                        p.kind[i] = layer(s.max(0.0));
                    }
                }
                if let OpenBoundary::Inlet { section, .. } = &self.boundaries[k].0 {
                    let s = -section.depth(x);
                    if s <= 0.0 {
                        self.work += energy(p.density[i], p.velocity[i], x, p.pressure[i]);
                        self.crossings[k] += 1;
                        p.kind[i] = Kind::Fluid;
                        p.body[i] = BodyId::NONE;
                    } else {
                        p.kind[i] = layer(s);
                        let c = section.column_of(section.offset(x), l0);
                        let d = &mut scratch.column_depth[scratch.column_start[k] + c];
                        *d = d.max(s);
                    }
                }
            }
        }
        // Each outlet column moves as one at the mean normal speed of the fluid approaching it
        // (never backwards), so the buffer neither compresses nor opens gaps; a column with no
        // fluid before it keeps its speed.
        for i in 0..n {
            if !p.kind[i].is_boundary() || scratch.remove[i] {
                continue;
            }
            let Some(k) = self.open_of(p.body[i]) else { continue };
            if let OpenBoundary::Outlet { section, .. } = &self.boundaries[k].0 {
                let c = section.column_of(section.offset(p.position[i]), l0);
                let (sum, count) = scratch.column_flux[scratch.column_start[k] + c];
                if count > 0 {
                    p.velocity[i] = section.normal() * (sum / count as Real).max(0.0);
                }
            }
        }
        let mut added = false;
        let back = depth - 0.5 * l0 + 1e-9 * l0;
        for (k, (boundary, body)) in self.boundaries.iter().enumerate() {
            let OpenBoundary::Inlet { section, velocity, phase, viscosity, tracer } = boundary else { continue };
            for c in 0..section.column_count(l0) {
                let t = section.column_offset(c, l0);
                let mut s = scratch.column_depth[scratch.column_start[k] + c];
                let u = section.normal() * velocity.speed_at(t);
                while s + l0 <= back {
                    s += l0;
                    added = true;
                    particles.push(NewParticle {
                        kind: layer(s),
                        phase: PhaseId(*phase),
                        body: *body,
                        position: section.point(-s, t),
                        velocity: u,
                        density: phases[*phase as usize].rest_density,
                        viscosity: *viscosity,
                        tracer: *tracer,
                    });
                }
            }
        }
        if removed {
            let remove = &scratch.remove;
            // Particles pushed this pass lie past `remove`'s end and stay.
            particles.retain(|i| !remove.get(i).copied().unwrap_or(false));
        }
        self.scratch = scratch;
        added || removed
    }

    /// A split run's pass (no open boundaries, only open sides): removes and counts the fluid
    /// particles of `owned` that have left through an open side; the other processes' copies
    /// are left to their owners. Returns true if any was removed.
    pub(crate) fn remove_lost_owned(
        &mut self,
        particles: &mut Particles,
        owned: &[bool],
        gravity: Vec2,
        volume: Real,
    ) -> bool {
        if !self.bounds.sides.any() {
            return false;
        }
        let mut remove = std::mem::take(&mut self.scratch.remove);
        remove.clear();
        remove.extend((0..particles.len()).map(|i| owned[i] && lost(particles, i, &self.bounds)));
        let mut removed = false;
        for i in (0..particles.len()).filter(|&i| remove[i]) {
            self.work += particles.density[i] * volume * gravity.dot(&particles.position[i]);
            self.lost += 1;
            removed = true;
        }
        if removed {
            particles.retain(|i| !remove[i]);
        }
        self.scratch.remove = remove;
        removed
    }

    /// The pressure every buffer particle is held at in this step's solve (NaN for the others),
    /// with the step's gravity `g`, or `None` (nothing held) without inlets and outlets: under
    /// an outlet's water level, hydrostatic below it, `ρ g·(x − x_level)`; otherwise, when the
    /// method's `policy` is [`BufferPressure::FromAdjacentFluid`], the pressure of the fluid
    /// beside it (its last pressure, at the predicted positions), the mean piezometric pressure
    /// `p − ρ g·x` of the fluid within `r_e` of the section in the same column, plus its own
    /// `ρ g·x` (0 where that column has no fluid); never below 0. With
    /// [`BufferPressure::SolvedAsWall`] only the water levels are held: the other buffers are
    /// walls of the solver's system, which gives them the pressure the fluid needs.
    ///
    /// Why not the buffer's own pressure in WC: an inlet's perfect lattice has no compression
    /// at all, and an outlet's pressure falls towards its end. Zero normal gradient of the
    /// piezometric pressure passes the flow's own pressure through the section; a water level
    /// is the downstream control a subcritical channel needs.
    pub fn buffer_pressure(
        &mut self,
        particles: &Particles,
        policy: BufferPressure,
        reference: &Reference,
        g: Vec2,
    ) -> Option<&[Real]> {
        let extrapolate = policy == BufferPressure::FromAdjacentFluid;
        let held = |b: &OpenBoundary| match b {
            OpenBoundary::Outlet { level: Some(_), .. } => true,
            OpenBoundary::Inlet { .. } | OpenBoundary::Outlet { .. } => extrapolate,
            OpenBoundary::Sink { .. } => false,
        };
        if !self.boundaries.iter().any(|(b, _)| held(b)) {
            return None;
        }
        let l0 = reference.particle_spacing;
        let r_e = reference.influence_radius;
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.column_flux.iter_mut().for_each(|f| *f = (0.0, 0));
        let p = particles;
        for i in 0..p.len() {
            if p.kind[i] != Kind::Fluid {
                continue;
            }
            let x = p.position[i];
            for (k, (boundary, _)) in self.boundaries.iter().enumerate() {
                let Some(section) = boundary.section() else { continue };
                // Inlet fluid lies downstream of its section, outlet fluid upstream.
                let s = section.depth(x);
                let beside = match boundary {
                    OpenBoundary::Inlet { .. } => s >= 0.0 && s < r_e,
                    _ => s < 0.0 && s >= -r_e,
                };
                if beside && section.spans(x) {
                    let c = section.column_of(section.offset(x), l0);
                    let f = &mut scratch.column_flux[scratch.column_start[k] + c];
                    f.0 += p.pressure[i] - p.density[i] * g.dot(&x);
                    f.1 += 1;
                }
            }
        }
        scratch.prescribed.clear();
        scratch.prescribed.extend((0..p.len()).map(|i| {
            let Some(k) = self.open_of(p.body[i]) else { return Real::NAN };
            let x = p.position[i];
            if !held(&self.boundaries[k].0) {
                return Real::NAN;
            }
            let (section, level) = match &self.boundaries[k].0 {
                OpenBoundary::Inlet { section, .. } => (section, None),
                OpenBoundary::Outlet { section, level } => (section, *level),
                OpenBoundary::Sink { .. } => return Real::NAN,
            };
            let value = match level {
                Some(level) => p.density[i] * g.dot(&(x - Vec2::new(x.x, level))),
                None => {
                    let (sum, count) =
                        scratch.column_flux[scratch.column_start[k] + section.column_of(section.offset(x), l0)];
                    if count > 0 { sum / count as Real + p.density[i] * g.dot(&x) } else { 0.0 }
                }
            };
            value.max(0.0)
        }));
        self.scratch = scratch;
        Some(&self.scratch.prescribed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use silt_operators::Kernel;
    use silt_rheology::{Material, Newtonian};

    const L0: Real = 0.01;

    fn reference() -> Reference {
        Reference::from_lattice(&Kernel::Koshizuka1996.with_radius(2.1 * L0), L0)
    }

    fn water() -> Vec<Phase> {
        vec![Phase {
            name: "water".into(),
            rest_density: 1000.0,
            material: Material::Newtonian(Newtonian { viscosity: 1e-3 }),
        }]
    }

    fn fluid(particles: &mut Particles, x: Real, y: Real, u: Real) {
        particles.push(NewParticle {
            kind: Kind::Fluid,
            phase: PhaseId(0),
            body: BodyId::NONE,
            position: Vec2::new(x, y),
            velocity: Vec2::new(u, 0.0),
            density: 1000.0,
            viscosity: 1e-3,
            tracer: 0,
        });
    }

    /// An inlet 0.1 m wide at x = 0 flowing in +x, one fluid particle far downstream, one inside
    /// the future buffer, and one wall body before it.
    fn inlet() -> (OpenBoundaries, Particles, Vec<BodyState>) {
        let mut particles = Particles::new();
        fluid(&mut particles, 0.5, 0.05, 0.0);
        fluid(&mut particles, -0.02, 0.05, 0.0);
        let mut bodies = vec![BodyState { motion: Motion::Fixed, present: true }];
        let section = Section { centre: (0.0, 0.05), direction: (1.0, 0.0), width: 0.1 };
        let open = vec![OpenBoundary::Inlet {
            section,
            velocity: InflowVelocity::Uniform(0.5),
            phase: 0,
            viscosity: 1e-3,
            tracer: 1,
        }];
        let boundaries = OpenBoundaries::new(open, &mut particles, &mut bodies, &water(), &reference()).unwrap();
        (boundaries, particles, bodies)
    }

    #[test]
    fn an_inlet_fills_its_buffer_on_a_lattice_and_clears_the_fluid_there() {
        let (open, particles, bodies) = inlet();
        // 2 r_e = 4.2 l0, rounded up plus one: 6 layers of 10 columns.
        assert_eq!(particles.count(Kind::Fluid), 1, "the fluid particle in the buffer is removed");
        assert_eq!(particles.count(Kind::Wall), 10);
        assert_eq!(particles.count(Kind::Dummy), 50);
        assert_eq!(bodies.len(), 2, "the buffer has a body of its own");
        assert!(open.is_buffer(BodyId(1)) && !open.is_buffer(BodyId(0)) && !open.is_buffer(BodyId::NONE));
        assert_eq!(open.max_inflow_speed(), 0.5);
        assert_eq!(open.crossings(), &[0]);
    }

    #[test]
    fn a_buffer_moved_one_spacing_on_releases_a_layer_refills_it_and_rolls_back() {
        let (mut open, mut particles, _) = inlet();
        open.begin_step();
        for i in 0..particles.len() {
            if particles.kind[i].is_boundary() {
                particles.position[i].x += L0;
            }
        }
        let gravity = Vec2::new(0.0, -9.81);
        assert!(open.apply(&mut particles, &water(), &reference(), gravity));
        assert_eq!(particles.count(Kind::Fluid), 11, "the first layer joined the fluid");
        assert_eq!(particles.count(Kind::Wall) + particles.count(Kind::Dummy), 60, "and was refilled at the back");
        assert_eq!(open.crossings(), &[10]);
        // With no pressure yet, each entering particle brings its kinetic and potential energy,
        // ρ V (u²/2 + g y), at u = 0.5 m/s.
        let expected: Real = (0..10).map(|c| 1000.0 * L0 * L0 * (0.125 + 9.81 * (0.005 + c as Real * L0))).sum();
        assert!((open.work() - expected).abs() < 1e-9 * expected, "{} vs {expected}", open.work());
        open.rollback();
        assert_eq!(open.crossings(), &[0]);
        assert_eq!(open.work(), 0.0);
    }

    #[test]
    fn an_outlet_takes_fluid_past_its_section_and_a_sink_deletes_it() {
        let mut particles = Particles::new();
        fluid(&mut particles, 0.095, 0.05, 1.0);
        fluid(&mut particles, 0.105, 0.05, 1.0);
        fluid(&mut particles, 0.5, 0.5, 0.0);
        fluid(&mut particles, 0.0, 0.5, 0.0);
        let mut bodies = Vec::new();
        let outlet = Section { centre: (0.1, 0.05), direction: (1.0, 0.0), width: 0.1 };
        let open = vec![
            OpenBoundary::Outlet { section: outlet, level: None },
            OpenBoundary::Sink { min: Vec2::new(0.4, 0.4), max: Vec2::new(0.6, 0.6) },
        ];
        // The particle at x = 0.105 already lies in the outlet's buffer: removed at setup.
        let mut open = OpenBoundaries::new(open, &mut particles, &mut bodies, &water(), &reference()).unwrap();
        assert_eq!(particles.count(Kind::Fluid), 3);
        particles.position[0].x = 0.102;
        assert!(open.apply(&mut particles, &water(), &reference(), Vec2::new(0.0, -9.81)));
        assert_eq!(open.crossings(), &[1, 1]);
        assert_eq!(particles.len(), 2, "the sink deleted its particle");
        assert_eq!(particles.count(Kind::Fluid), 1);
        assert_eq!(particles.kind[0], Kind::Wall, "the crossing particle is the buffer's first layer");
        assert!(open.is_buffer(particles.body[0]));
        // WC holds the buffer at the pressure of the fluid beside it, the PPE solves for it.
        let held = open.buffer_pressure(&particles, BufferPressure::FromAdjacentFluid, &reference(), Vec2::zeros());
        assert_eq!(held.map(|p| p.len()), Some(2));
        assert!(open.buffer_pressure(&particles, BufferPressure::SolvedAsWall, &reference(), Vec2::zeros()).is_none());
    }

    #[test]
    fn profile_interpolates_and_holds_its_ends() {
        let v = InflowVelocity::Profile(vec![(-0.1, 0.0), (0.0, 2.0), (0.1, 1.0)]);
        assert_eq!(v.speed_at(-1.0), 0.0);
        assert!((v.speed_at(-0.05) - 1.0).abs() < 1e-12);
        assert!((v.speed_at(0.05) - 1.5).abs() < 1e-12);
        assert_eq!(v.speed_at(0.5), 1.0);
        let section = Section { centre: (0.0, 0.0), direction: (1.0, 0.0), width: 0.2 };
        let q = InflowVelocity::Uniform(3.0).discharge(&section, 0.01);
        assert!((q - 0.6).abs() < 1e-12, "{q}");
    }
}
