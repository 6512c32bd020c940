//! The SPS (Smagorinsky) turbulence switch on a laminar film: at a negligible coefficient the
//! flow is unchanged, and at a real one it is changed, so that the switch is wired through.

use silt_scene::{Turbulence, load};
use std::path::Path;

/// The fluid's x velocities after 0.3 s of the periodic Poiseuille film (l0 = 0.01 m), by id.
fn film_velocity(turbulence: Turbulence) -> Vec<(u64, f64)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases/poiseuille.ron");
    let mut scene = load(&path).unwrap().with_particle_spacing(0.01);
    scene.end_time = 0.3;
    scene.physics.turbulence = turbulence;
    let mut sim = scene.build().unwrap().simulation;
    while sim.time < scene.end_time {
        sim.step().unwrap();
    }
    let p = &sim.particles;
    let mut out: Vec<(u64, f64)> = (0..p.len())
        .filter(|&i| p.kind[i] == silt_particles::Kind::Fluid)
        .map(|i| (p.id[i].0, p.velocity[i].x))
        .collect();
    out.sort_by_key(|v| v.0);
    out
}

fn largest_difference(a: &[(u64, f64)], b: &[(u64, f64)]) -> f64 {
    let scale = a.iter().map(|v| v.1.abs()).fold(0.0, f64::max);
    a.iter().zip(b).map(|(x, y)| (x.1 - y.1).abs()).fold(0.0, f64::max) / scale
}

#[test]
fn a_laminar_film_is_unchanged_by_the_model_at_a_negligible_coefficient() {
    let laminar = film_velocity(Turbulence::Off);
    // C_s = 1e-4: ν_t = (C_s l0)² √2 ‖E‖ ≈ 3e-12 m²/s against ν = 0.01 m²/s.
    let negligible = film_velocity(Turbulence::Smagorinsky(silt_rheology::Smagorinsky { coefficient: 1e-4 }));
    let difference = largest_difference(&laminar, &negligible);
    eprintln!("C_s = 1e-4: largest relative change of u_x {difference:.3e}");
    assert!(difference < 1e-8, "relative change {difference:.3e}");
    // C_s = 0.5 (four times the usual) adds ν_t ≈ 1e-4 m²/s, 1 % of ν: a visible change.
    let strong = film_velocity(Turbulence::Smagorinsky(silt_rheology::Smagorinsky { coefficient: 0.5 }));
    let difference = largest_difference(&laminar, &strong);
    eprintln!("C_s = 0.5: largest relative change of u_x {difference:.3e}");
    assert!(difference > 1e-4, "relative change {difference:.3e}: the model had no effect");
}
