//! Fluid leaving through a side of the domain that no wall closes is removed and counted; fluid
//! past a wall is a leak and stops the run (issue 15, item 7).

use silt_coupling::{DivergenceReason, OpenSides};
use silt_math::Vec2;
use silt_particles::Kind;
use silt_pressure::Method;
use silt_scene::{load, parse};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The first fluid particle's index.
fn first_fluid(sim: &silt_coupling::Simulation) -> usize {
    sim.particles.kind.iter().position(|&k| k == Kind::Fluid).unwrap()
}

#[test]
fn a_splash_over_the_open_top_is_removed_and_counted_and_a_leak_stops_the_run() {
    let scene = load(&root().join("cases/dam_break.ron")).unwrap().with_particle_spacing(0.1);
    let mut sim = scene.build().unwrap().simulation;
    // A tank: only its top is open.
    assert_eq!(sim.open_sides(), OpenSides([false, false, false, true]));
    let top = scene.domain.max.1;
    let fluid = sim.particles.count(Kind::Fluid);
    // One particle thrown up out of the tank: past the top after the next step.
    let i = first_fluid(&sim);
    sim.particles.position[i] = Vec2::new(2.0, top - 0.001);
    sim.particles.velocity[i] = Vec2::new(0.0, 5.0);
    let report = sim.step().unwrap();
    assert_eq!(report.stats.n_leaving, 1);
    sim.step().unwrap();
    assert_eq!(sim.fluid_lost(), 1);
    assert_eq!(sim.particles.count(Kind::Fluid), fluid - 1);
    // One pushed through the far wall: a divergence, as before.
    let i = first_fluid(&sim);
    sim.particles.position[i] = Vec2::new(scene.domain.max.0 + 0.2, 0.5);
    let d = sim.step().unwrap_err();
    assert_eq!(d.reason, DivergenceReason::LeftDomain, "{d}");
}

#[test]
fn more_loss_than_the_health_limit_stops_the_run_with_a_diagnosis() {
    let scene = load(&root().join("cases/dam_break.ron")).unwrap().with_particle_spacing(0.1);
    let mut sim = scene.build().unwrap().simulation;
    let fluid = sim.particles.count(Kind::Fluid);
    // 2 % of the fluid out over the top at once; the default limit is 1 %.
    let lost = (0.02 * fluid as f64).ceil() as usize;
    let mut moved = 0;
    for i in 0..sim.particles.len() {
        if sim.particles.kind[i] == Kind::Fluid && moved < lost {
            sim.particles.position[i] = Vec2::new(1.5 + 0.11 * moved as f64, scene.domain.max.1 + 0.05);
            moved += 1;
        }
    }
    let d = sim.step().unwrap_err();
    assert_eq!(d.reason, DivergenceReason::FluidLost, "{d}");
    assert!(d.detail.contains("top (y max)") && d.detail.contains("health.max_lost_fraction"), "{}", d.detail);
}

/// The minimal scene of the README's "Writing a scene", as printed there.
fn readme_scene() -> String {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let after = &readme[readme.find("A minimal scene:").expect("the README shows a minimal scene")..];
    let start = after.find("```ron\n").unwrap() + "```ron\n".len();
    after[start..start + after[start..].find("```").unwrap()].to_string()
}

#[test]
fn the_readme_minimal_scene_runs_to_its_end_under_both_methods() {
    // Its 1 m tank is open at the top: the wave running up the far wall splashes out of it.
    let scene = parse(&readme_scene(), Path::new("README.md")).unwrap();
    for method in Method::ALL {
        let scene = scene.with_pressure_method(method).unwrap();
        let mut sim = scene.build().unwrap().simulation;
        while sim.time < scene.end_time * (1.0 - 1e-12) {
            if let Err(d) = sim.step() {
                panic!("[{method}] {d}");
            }
        }
        let share = sim.fluid_lost() as f64 / sim.particles.count(Kind::Fluid) as f64;
        assert!(share <= 0.01, "[{method}] lost {share}");
    }
}
