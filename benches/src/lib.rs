//! Shared set-up for the benchmarks: the shipped dam break at a spacing that gives a chosen
//! number of fluid particles.

use silt_coupling::Simulation;
use silt_pressure::Method;
use std::path::Path;

/// The dam-break scene (`cases/dam_break.ron`, a 1 m × 2 m column) with about `n_fluid` fluid
/// particles, advanced `warm_up` steps so that the flow is under way.
pub fn dam_break(n_fluid: usize, warm_up: usize) -> Simulation {
    dam_break_with(n_fluid, warm_up, |_| {})
}

/// As [`dam_break`], with the scene changed by `edit` first (a physics switch, say).
pub fn dam_break_with(n_fluid: usize, warm_up: usize, edit: impl FnOnce(&mut silt_scene::Scene)) -> Simulation {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../cases/dam_break.ron");
    let scene = silt_scene::load(&path).expect("shipped scene loads");
    let spacing = (2.0 / n_fluid as f64).sqrt();
    let mut scene = scene.with_particle_spacing(spacing);
    edit(&mut scene);
    let mut sim = scene.build().expect("scene builds").simulation;
    for _ in 0..warm_up {
        sim.step().expect("warm-up steps are stable");
    }
    sim
}

/// The submarine landslide (`cases/submarine_landslide.ron`: μ(I) sand under water, two phases,
/// effective pressure) at its shipped spacing (0.015 m, about 17,000 fluid particles) under
/// `method`, advanced `warm_up` steps so that the slide is moving.
pub fn landslide(method: Method, warm_up: usize) -> Simulation {
    shipped("submarine_landslide", method, warm_up)
}

/// The shipped scene `cases/<name>.ron` at its own spacing under `method`, advanced `warm_up`
/// steps.
fn shipped(name: &str, method: Method, warm_up: usize) -> Simulation {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../cases/{name}.ron"));
    let scene = silt_scene::load(&path).expect("shipped scene loads").with_pressure_method(method).expect("method");
    let mut sim = scene.build().expect("scene builds").simulation;
    for _ in 0..warm_up {
        sim.step().expect("warm-up steps are stable");
    }
    sim
}

/// The jet scour (`cases/jet_scour.ron`: a water jet entering through an inlet buffer, plunging
/// onto μ(I) sand under water, water leaving over a weir into a sink) at its shipped spacing
/// (0.005 m, about 15,000 particles) under `method`, advanced `warm_up` steps so that the jet has
/// reached the pool.
pub fn jet_scour(method: Method, warm_up: usize) -> Simulation {
    shipped("jet_scour", method, warm_up)
}

/// The neighbour search and list (radius r_e) of `sim`'s particles as they are, for timing operators on
/// them.
pub fn neighbour_list(sim: &Simulation) -> (silt_particles::NeighbourSearch, silt_particles::NeighbourList) {
    let (lo, hi) = sim.params().domain;
    let pad = silt_math::Vec2::repeat(0.2);
    let mut search = silt_particles::NeighbourSearch::new(lo - pad, hi + pad, sim.reference().influence_radius);
    let mut list = silt_particles::NeighbourList::new();
    search.build(&sim.particles.position, &mut list);
    (search, list)
}
