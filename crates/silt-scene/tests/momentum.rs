//! Pairwise forces: in a periodic strip without walls or gravity, the total momentum of a
//! fluid stirred at random is conserved to round-off by every term of the step (pressure under
//! both methods and both splittings, the δ-MPS continuity equation, artificial viscosity,
//! viscosity; two densities).

use silt_math::{Real, Vec2};
use silt_particles::Kind;
use silt_pressure::Method;
use silt_scene::parse;
use std::path::Path;

const SCENE: &str = r#"Scene(
    name: "stirred_strip",
    domain: (min: (0.0, -1.0), max: (0.4, 1.0), periodic_x: true),
    particle_spacing: 0.02,
    influence_radius: Spacings(2.1),
    gravity: (0.0, 0.0),
    fluids: [
        (name: "water", density: 1000.0, rheology: Newtonian(viscosity: 0.05)),
        (name: "mud", density: 1500.0, rheology: Newtonian(viscosity: 0.5)),
    ],
    regions: [
        (fluid: "water", shape: Box(min: (0.0, 0.0), max: (0.4, 0.1))),
        (fluid: "mud", shape: Box(min: (0.0, 0.1), max: (0.4, 0.2))),
    ],
    walls: [],
    pressure: WeaklyCompressible(sound_speed: Given(20.0)),
    physics: (artificial_viscosity: Monaghan1992(coefficient: 0.1, wall_factor: 0.0)),
    end_time: 0.05,
    output: (frame_interval: 0.05),
)"#;

/// Σ ρ_i u_i over the fluid (momentum per unit depth over l0²) and Σ ρ_i |u_i|.
fn momentum(sim: &silt_coupling::Simulation) -> (Vec2, Real) {
    let p = &sim.particles;
    (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid).fold((Vec2::zeros(), 0.0), |(m, s), i| {
        (m + p.velocity[i] * p.density[i], s + p.velocity[i].norm() * p.density[i])
    })
}

#[test]
fn a_stirred_periodic_strip_keeps_its_momentum() {
    // WC with the number density from the positions, WC with the continuity equation (δ-MPS),
    // and the PPE.
    // Each also under the incremental splitting, whose predictor and correction both take
    // pair-antisymmetric gradients.
    let delta = SCENE.replace("Given(20.0))", "Given(20.0), density: Continuity(diffusion: 0.1))");
    let incremental = SCENE.replace("    walls: [],", "    walls: [],\n    splitting: Incremental,");
    assert_ne!(incremental, SCENE);
    for (name, source, method) in [
        ("wc", SCENE, Method::Wc),
        ("wc δ-MPS", delta.as_str(), Method::Wc),
        ("ppe", SCENE, Method::Ppe),
        ("wc incremental", incremental.as_str(), Method::Wc),
        ("ppe incremental", incremental.as_str(), Method::Ppe),
    ] {
        let scene = parse(source, Path::new("stirred_strip.ron")).unwrap().with_pressure_method(method).unwrap();
        let mut sim = scene.build().unwrap().simulation;
        // A deterministic stir of about 0.3 m/s in each component; the energy check, which
        // bounds kinetic energy by what gravity released, is given the stir's energy.
        let mut state = sim.state();
        let p = &mut state.particles;
        let mut seed: u64 = 12345;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as Real / (1u64 << 53) as Real) - 0.5
        };
        for i in 0..p.len() {
            if p.kind[i] == Kind::Fluid {
                p.velocity[i] = Vec2::new(next(), next());
            }
        }
        state.energy_floor = 1e6;
        sim.restore(state).unwrap();
        let (start, scale) = momentum(&sim);
        let mut steps = 0;
        while sim.time < scene.end_time {
            sim.step().unwrap_or_else(|d| panic!("{name}: {d}"));
            steps += 1;
        }
        let (end, stirred) = momentum(&sim);
        let change = (end - start).norm() / scale;
        eprintln!("{name}: {steps} steps, momentum change {change:.2e} of Σρ|u| (now {:.2e})", stirred / scale);
        assert!(stirred < 0.99 * scale, "{name}: the stir was not damped at all, the terms did nothing");
        assert!(change < 1e-12, "{name}: momentum changed by {change:.2e} of Σρ|u|");
    }
}
