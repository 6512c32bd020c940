//! From a validated scene to a ready-to-run simulation.

use crate::error::Invalid;
use crate::types::{Numerics, Scene};
use serde::Serialize;
use silt_coupling::{BodyState, Params, Phase, Simulation};
use silt_geometry::{Lattice, Layer, sample_boundary, sample_fluid};
use silt_math::vec2;
use silt_operators::Reference;
use silt_particles::{BodyId, Kind, NewParticle, Particles, PhaseId};
use silt_pressure::{Method, PressureScheme};
use silt_rheology::Rheology;
use std::collections::HashSet;

/// Figures derived from a scene without running it (printed by `silt check`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DerivedQuantities {
    /// Fluid particles.
    pub n_fluid: usize,
    /// Wall-layer particles.
    pub n_wall: usize,
    /// Dummy-layer particles.
    pub n_dummy: usize,
    /// Spacing l0 [m].
    pub particle_spacing: f64,
    /// Influence radius r_e [m].
    pub influence_radius: f64,
    /// Number density of an interior lattice particle.
    pub n0: f64,
    /// Laplacian constant λ [m²].
    pub lambda: f64,
    /// Sound speed c0 [m/s], for weakly compressible pressure.
    pub sound_speed: Option<f64>,
    /// First time step [s].
    pub dt_estimate: f64,
    /// End time divided by the first time step.
    pub n_steps_estimate: f64,
    /// Heap memory of the simulation after setup [bytes].
    pub memory_bytes: usize,
    /// Memory per particle [bytes].
    pub memory_bytes_per_particle: f64,
    /// The physics modules this scene switches on (a scene pays only for these).
    pub modules: Vec<String>,
    /// Where the scene asks for more than it uses (a fluid no particle has, a switch with
    /// nothing to act on).
    pub warnings: Vec<String>,
}

/// A simulation built from a scene, with its derived figures.
pub struct Built {
    /// Ready to step.
    pub simulation: Simulation,
    /// Figures for `silt check` and the run summary.
    pub derived: DerivedQuantities,
}

impl Scene {
    /// The modules a built scene runs and the warnings about what it asks for but does not use.
    fn modules_and_warnings(&self, simulation: &Simulation) -> (Vec<String>, Vec<String>) {
        let p = &simulation.particles;
        let mut per_phase = vec![0usize; self.fluids.len()];
        for (k, ph) in p.kind.iter().zip(&p.phase) {
            if *k == Kind::Fluid {
                per_phase[ph.0 as usize] += 1;
            }
        }
        let used = |k: usize| per_phase[k] > 0;
        let mut modules = vec![format!("pressure: {}", self.method())];
        let mut warnings = Vec::new();
        for (k, fluid) in self.fluids.iter().enumerate() {
            if used(k) {
                modules.push(format!("rheology: {} ({})", fluid.rheology.name(), fluid.name));
            } else {
                warnings.push(format!(
                    "fluids[{k}] `{}` has no particle: no region uses it; remove it or add a region",
                    fluid.name
                ));
            }
        }
        let n_used = (0..self.fluids.len()).filter(|&k| used(k)).count();
        if n_used > 1 {
            modules.push(format!("multiphase: {n_used} fluids"));
        }
        let flow_dependent: Vec<usize> =
            (0..self.fluids.len()).filter(|&k| used(k) && self.fluids[k].rheology.needs_strain_rate()).collect();
        if !flow_dependent.is_empty() {
            modules.push("strain-rate viscosity update".into());
        }
        let frictional = (0..self.fluids.len()).any(|k| used(k) && self.fluids[k].rheology.needs_pressure());
        if frictional {
            modules.push(match &self.physics.friction_pressure {
                crate::FrictionPressureChoice::Total => "friction pressure: total".to_string(),
                crate::FrictionPressureChoice::Effective { pore_fluid } => {
                    format!("friction pressure: effective (pore fluid {pore_fluid})")
                }
            });
        } else if let crate::FrictionPressureChoice::Effective { .. } = &self.physics.friction_pressure {
            warnings.push(
                "physics.friction_pressure is Effective, but no particle has a pressure-dependent (μ(I)) rheology: remove it"
                    .into(),
            );
        }
        match (self.physics.viscosity, self.physics.viscous_solver) {
            (false, _) => modules.push("viscous term: off".into()),
            (true, silt_coupling::ViscousSolver::Explicit) => modules.push("viscous term: explicit".into()),
            (true, silt_coupling::ViscousSolver::Implicit { law_per_pair, local_normalisation, .. }) => {
                let mut module = String::from("viscous term: implicit");
                if law_per_pair && !flow_dependent.is_empty() {
                    module.push_str(", strain-rate law per pair");
                }
                if local_normalisation {
                    module.push_str(", locally normalised");
                }
                modules.push(module);
                if flow_dependent.is_empty()
                    && self.fluids.iter().enumerate().all(|(k, f)| !used(k) || f.rheology.max_viscosity() < 1.0)
                {
                    warnings.push(
                        "physics.viscous_solver is Implicit, but every fluid is thin (η < 1 Pa·s) and Newtonian: \
                         the explicit term is cheaper here"
                            .into(),
                    );
                }
            }
        }
        if self.physics.turbulence.model().is_some() {
            modules.push("turbulence: Smagorinsky".into());
        }
        if self.physics.artificial_viscosity.settings().is_some() {
            modules.push("artificial viscosity".into());
        }
        if self.physics.shifting.settings().is_some() {
            modules.push("particle shifting".into());
        }
        if let Some(pore) = &self.physics.pore_pressure {
            modules.push(format!(
                "pore pressure and dilatancy: {} (φ0 {}, φc {}, K {})",
                pore.sediment, pore.initial_fraction, pore.critical_fraction, pore.dilatancy
            ));
        }
        if let PressureScheme::WeaklyCompressible(wc) = &self.pressure {
            if wc.wall_pressure == silt_pressure::WallPressure::Extrapolated {
                modules.push("walls: pressure extrapolated from the fluid".into());
            }
            if let silt_pressure::DensityEvolution::Continuity { diffusion } = wc.density {
                modules.push(format!("number density: continuity equation (δ-MPS, δ = {diffusion})"));
            }
        }
        if self.domain.periodic_x {
            modules.push("periodic x".into());
        }
        if !self.open_boundaries.is_empty() {
            let l0 = self.particle_spacing;
            let parts: Vec<String> = self
                .open_boundaries
                .iter()
                .map(|b| match b {
                    crate::OpenBoundarySpec::Inflow { fluid, section, velocity, .. } => {
                        format!("inflow of {fluid} ({:.4} m²/s)", velocity.discharge(section, l0))
                    }
                    crate::OpenBoundarySpec::Outlet { .. } => "outlet".to_string(),
                    crate::OpenBoundarySpec::Sink { .. } => "sink".to_string(),
                })
                .collect();
            modules.push(format!("open boundaries: {}", parts.join(", ")));
        }
        if self.walls.iter().any(|w| matches!(w.motion, silt_geometry::Motion::RemovedAt { .. })) {
            modules.push("gate removal".into());
        }
        (modules, warnings)
    }

    /// A copy with another particle spacing (the influence radius keeps its ratio when given in
    /// spacings), for refinement studies and quick validation.
    pub fn with_particle_spacing(&self, particle_spacing: f64) -> Scene {
        Scene { particle_spacing, ..self.clone() }
    }

    /// A copy whose pressure method is `method`, for running one scene under both. Switching to
    /// PPE uses the scene's `ppe` parameters (default `PpeParams::default()`), leaves out the
    /// scene's artificial viscosity and, unless the scene sets `max_dt` or `flow_speed_floor`,
    /// floors the flow CFL limit's speed at the one the WC parameters expected (c0/10), so that
    /// Δt ≤ `flow_cfl · l0 / max(|u|max, c0/10)` at every spacing; switching to WC
    /// needs the scene's own weakly compressible parameters, so a PPE scene cannot be switched.
    ///
    /// Artificial viscosity is left out because it is a weakly compressible stabiliser (its
    /// scale is the sound speed) that the PPE does not need, and it cost the PPE's dynamic cases
    /// accuracy. Quick validation, PPE, with it (at the WC run's signal speed) → without:
    /// Lobovsky surge arrival at sensor 1 3.1 % → 1.9 % late, sensor-2 mean pressure after
    /// arrival 22 % → 15 % low; dam-break front speed 0.83 % → 0.10 %; hydrostatic bottom
    /// pressure's observed order 0.74 → 1.42. (The submerged collapses moved too, but by no more
    /// than a round-off change moves them.) What it did buy is quiet in still water: the
    /// hydrostatic bottom pressure's noise was 0.56 % of ρgH without it (0.10 % with it) under
    /// the Jacobi sweeps at 1e-4; that noise is what the pressure iteration leaves unconverged,
    /// and the default Chebyshev iteration at 1.5e-5 brings it to 0.39 %. A PPE scene (`pressure: Implicit(..)`) that asks for artificial
    /// viscosity keeps it.
    pub fn with_pressure_method(&self, method: Method) -> Result<Scene, Invalid> {
        match (method, &self.pressure) {
            (Method::Wc, PressureScheme::WeaklyCompressible(_)) | (Method::Ppe, PressureScheme::Implicit(_)) => {
                Ok(self.clone())
            }
            (Method::Ppe, PressureScheme::WeaklyCompressible(wc)) => {
                // Artificial viscosity is the WC pressure's stabiliser (its scale is the sound
                // speed the PPE has not got): the PPE runs without it. See the doc above for
                // what it did to the PPE's cases.
                let mut physics = self.physics.clone();
                physics.artificial_viscosity = crate::ArtificialViscosity::Off;
                // Without a sound speed, nothing limits Δt while the fluid is still at rest but
                // the body force: floor the flow CFL limit's speed at the one the WC scene
                // expected (c0 = 10 |u|max). A speed, not a step, so that a copy at another
                // spacing (`with_particle_spacing`, in either order) keeps its own CFL number.
                let mut time_step = self.time_step;
                if time_step.max_dt.is_none() && time_step.flow_speed_floor.is_none() {
                    time_step.flow_speed_floor = Some(wc.sound_speed.value() * silt_pressure::DERIVED_MACH);
                }
                Ok(Scene {
                    pressure: PressureScheme::Implicit(self.ppe.unwrap_or_default()),
                    ppe: None,
                    physics,
                    time_step,
                    ..self.clone()
                })
            }
            (Method::Wc, PressureScheme::Implicit(_)) => Err(Invalid::new(
                "pressure",
                "this scene is semi-implicit and has no sound speed: write `pressure: WeaklyCompressible(sound_speed: FromMaxSpeed(..))` in a copy of it",
            )),
        }
    }

    /// The pressure method.
    pub fn method(&self) -> Method {
        self.pressure.method()
    }

    /// The scene's walls followed by the side plates of every inflow's nozzle (fixed bodies).
    pub fn walls_with_nozzles(&self) -> Vec<silt_geometry::Body> {
        let l0 = self.particle_spacing;
        let r_e = self.influence_radius.metres(l0);
        let buffer = silt_geometry::buffer_depth(l0, r_e);
        let thickness = silt_geometry::boundary_thickness(l0, r_e);
        let mut walls = self.walls.clone();
        for b in &self.open_boundaries {
            if let crate::OpenBoundarySpec::Inflow { section, nozzle: Some(length), .. } = b {
                for shape in section.nozzle_plates(-buffer, *length, thickness) {
                    walls.push(silt_geometry::Body { shape, motion: silt_geometry::Motion::Fixed });
                }
            }
        }
        walls
    }

    /// The coupling's open boundaries for this scene's phases.
    fn open_boundaries_for(&self, phases: &[Phase]) -> Vec<silt_coupling::OpenBoundary> {
        use crate::OpenBoundarySpec as Spec;
        use silt_coupling::OpenBoundary;
        self.open_boundaries
            .iter()
            .map(|b| match b {
                Spec::Inflow { fluid, section, velocity, tracer, .. } => {
                    let phase = self.fluids.iter().position(|f| &f.name == fluid).expect("validated");
                    OpenBoundary::Inlet {
                        section: *section,
                        velocity: velocity.clone(),
                        phase: phase as u16,
                        viscosity: if self.physics.viscosity {
                            phases[phase].material.effective_viscosity(0.0, 0.0)
                        } else {
                            0.0
                        },
                        tracer: *tracer,
                    }
                }
                Spec::Outlet { section, level } => OpenBoundary::Outlet { section: *section, level: *level },
                Spec::Sink { min, max } => OpenBoundary::Sink { min: vec2(min.0, min.1), max: vec2(max.0, max.1) },
            })
            .collect()
    }

    /// Samples walls and fluid and assembles the simulation.
    pub fn build(&self) -> Result<Built, Invalid> {
        self.validate()?;
        // From here on l0 and r_e are read from the reference, the one copy the simulation keeps.
        let reference = Reference::from_lattice(
            &self.kernel.with_radius(self.influence_radius.metres(self.particle_spacing)),
            self.particle_spacing,
        );
        let Reference { particle_spacing: l0, influence_radius: r_e, .. } = reference;
        let lattice = Lattice {
            spacing: l0,
            domain_min: vec2(self.domain.min.0, self.domain.min.1),
            domain_max: vec2(self.domain.max.0, self.domain.max.1),
            periodic_x: self.domain.periodic_x,
        };
        let phases: Vec<Phase> = self
            .fluids
            .iter()
            .map(|f| Phase { name: f.name.clone(), rest_density: f.density, material: f.rheology })
            .collect();
        let mut particles = Particles::new();
        // Nozzle plates are walls like the scene's, after them.
        let walls = self.walls_with_nozzles();
        // Boundary particles take the first fluid's density and viscosity: the wall pressure then
        // balances that fluid, and the harmonic-mean viscous term gives a no-slip wall.
        let wall_density = phases[0].rest_density;
        let wall_viscosity = phases[0].material.effective_viscosity(0.0, 0.0);
        let boundary = sample_boundary(&walls, &lattice, r_e).map_err(|e| {
            let k = self
                .walls
                .iter()
                .position(|w| silt_geometry::sample_boundary(std::slice::from_ref(w), &lattice, r_e).is_err());
            Invalid::new(format!("walls[{}].shape", k.unwrap_or(0)), e.to_string())
        })?;
        for site in &boundary {
            particles.push(NewParticle {
                kind: if site.layer == Layer::Wall { Kind::Wall } else { Kind::Dummy },
                phase: PhaseId(0),
                body: BodyId(site.body as u32),
                position: site.position,
                velocity: vec2(0.0, 0.0),
                density: wall_density,
                viscosity: wall_viscosity,
                tracer: 0,
            });
        }
        let mut taken: HashSet<(i64, i64)> = HashSet::new();
        for (k, region) in self.regions.iter().enumerate() {
            let phase = self.fluids.iter().position(|f| f.name == region.fluid).expect("validated");
            let sites = sample_fluid(&region.shape, &walls, &lattice, r_e)
                .map_err(|e| Invalid::new(format!("regions[{k}].shape"), e.to_string()))?;
            let velocity = vec2(region.velocity.0, region.velocity.1);
            let mut added = 0;
            for x in sites {
                if !taken.insert(((x.x / l0).floor() as i64, (x.y / l0).floor() as i64)) {
                    continue;
                }
                added += 1;
                particles.push(NewParticle {
                    kind: Kind::Fluid,
                    phase: PhaseId(phase as u16),
                    body: BodyId::NONE,
                    position: x,
                    velocity,
                    density: phases[phase].rest_density,
                    viscosity: if self.physics.viscosity {
                        phases[phase].material.effective_viscosity(0.0, 0.0)
                    } else {
                        0.0
                    },
                    tracer: region.tracer.at(x.y),
                });
            }
            if added == 0 {
                return Err(Invalid::new(
                    format!("regions[{k}].shape"),
                    "holds no fluid particle: it lies outside the domain, inside a wall, or is thinner than one spacing",
                ));
            }
        }
        if !self.physics.viscosity {
            particles.viscosity.iter_mut().for_each(|v| *v = 0.0);
        }
        let n_fluid = particles.count(Kind::Fluid);
        let n_wall = particles.count(Kind::Wall);
        let n_dummy = particles.count(Kind::Dummy);
        let bodies = walls.iter().map(|w| BodyState { motion: w.motion, present: true }).collect();
        let Numerics { neighbour_skin, reorder_interval } = self.numerics;
        let params = Params {
            kernel: self.kernel,
            reference,
            gravity: vec2(self.gravity.0, self.gravity.1),
            gravity_ramp_time: self.gravity_ramp_time,
            splitting: self.splitting,
            pressure_gradient: self.effective_pressure_gradient(),
            artificial_viscosity: self.physics.artificial_viscosity.settings(),
            shifting: self.physics.shifting.settings(),
            turbulence: self.physics.turbulence.model(),
            viscous_solver: self.physics.viscous_solver,
            friction_pressure: match &self.physics.friction_pressure {
                crate::FrictionPressureChoice::Total => silt_coupling::FrictionPressure::Total,
                crate::FrictionPressureChoice::Effective { pore_fluid } => {
                    let phase = self.fluids.iter().position(|f| &f.name == pore_fluid).expect("validated");
                    silt_coupling::FrictionPressure::SubmergedHydrostatic { pore_phase: phase as u16 }
                }
            },
            pore_pressure: self.physics.pore_pressure.as_ref().map(|pore| {
                let phase = |name: &str| self.fluids.iter().position(|f| f.name == name).expect("validated") as u16;
                let crate::FrictionPressureChoice::Effective { pore_fluid } = &self.physics.friction_pressure else {
                    unreachable!("validated: the pore module needs the effective friction pressure")
                };
                let pore_phase = phase(pore_fluid);
                let fluid_viscosity = match self.fluids[pore_phase as usize].rheology {
                    silt_rheology::Material::Newtonian(n) => n.viscosity,
                    _ => unreachable!("validated: the pore liquid is Newtonian"),
                };
                silt_coupling::PoreSettings {
                    sediment_phase: phase(&pore.sediment),
                    pore_phase,
                    fluid_viscosity,
                    grain_diameter: pore.grain_diameter,
                    initial_fraction: pore.initial_fraction,
                    critical_fraction: pore.critical_fraction,
                    dilatancy: pore.dilatancy,
                    compressibility: pore.compressibility,
                }
            }),
            time_step: self.time_step,
            domain: (lattice.domain_min, lattice.domain_max),
            periodic_x: self.domain.periodic_x,
            neighbour_skin: neighbour_skin * l0,
            reorder_interval,
            health: self.health,
        };
        let pressure = self.pressure.build();
        let open = self.open_boundaries_for(&phases);
        let simulation = Simulation::new(particles, phases, bodies, params, pressure)
            .and_then(|sim| sim.with_open_boundaries(open))
            .map_err(|e| {
                let field =
                    if matches!(e, silt_coupling::SetupError::OpenBoundary(_)) { "open_boundaries" } else { "regions" };
                Invalid::new(field, e.to_string())
            })?;
        let reference = simulation.reference();
        let dt = simulation.next_dt();
        let n_total = simulation.particles.len();
        // The step's scratch (two vectors per particle) is allocated on the first step.
        let memory_bytes = simulation.heap_bytes() + n_total * (2 * 16 + 1);
        let (modules, warnings) = self.modules_and_warnings(&simulation);
        let derived = DerivedQuantities {
            modules,
            warnings,
            n_fluid,
            n_wall,
            n_dummy,
            particle_spacing: l0,
            influence_radius: r_e,
            n0: reference.n0,
            lambda: reference.lambda,
            sound_speed: simulation.sound_speed(),
            dt_estimate: dt,
            n_steps_estimate: self.end_time / dt,
            memory_bytes,
            memory_bytes_per_particle: memory_bytes as f64 / n_total as f64,
        };
        Ok(Built { simulation, derived })
    }
}
