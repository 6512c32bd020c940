//! The divergence detector on a known-unstable and a known-stable configuration.

use silt_validation::stability::{NOISE_BOUND, StabilityClass, classify};
use std::path::{Path, PathBuf};

fn dam_break(cfl: f64) -> (silt_scene::Scene, PathBuf) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases/dam_break.ron");
    let mut scene = silt_scene::load(&path).unwrap().with_particle_spacing(0.05);
    scene.end_time = 0.4;
    scene.time_step.cfl = cfl;
    scene.time_step.force = 1.25 * cfl;
    (scene, path)
}

/// A run at CFL 2 fails at step 9 (measured); the detector must stop it within this many.
const MAX_STEPS: u64 = 50;
/// It fails by gaining energy: the pressure impulse of an overshooting step exceeds what
/// gravity released.
const EXPECTED_REASON: &str = "EnergyGrowth";

/// ρ g H of the 2 m column.
const PRESSURE_SCALE: f64 = 1000.0 * 9.81 * 2.0;

#[test]
fn weakly_compressible_at_cfl_2_is_stopped_within_stated_steps_for_compression() {
    // Δt = 2 l0/c0: a sound wave crosses two spacings per step and the column compresses into
    // itself at once.
    let (scene, path) = dam_break(2.0);
    let dir = tempfile::tempdir().unwrap();
    let run = classify(&scene, &path, dir.path(), PRESSURE_SCALE, false).unwrap();
    assert_eq!(run.class, StabilityClass::Diverged, "{run:?}");
    assert_eq!(run.reason.as_deref(), Some(EXPECTED_REASON), "{run:?}");
    let step = run.failed_step.unwrap();
    assert!(step <= MAX_STEPS, "stopped only at step {step}: {run:?}");
}

#[test]
fn weakly_compressible_at_the_default_cfl_is_not_flagged() {
    let (scene, path) = dam_break(0.2);
    let dir = tempfile::tempdir().unwrap();
    let run = classify(&scene, &path, dir.path(), PRESSURE_SCALE, false).unwrap();
    assert_eq!(run.class, StabilityClass::Stable, "{run:?}");
    assert!(run.pressure_noise < NOISE_BOUND, "{run:?}");
    assert!((run.simulated_time - 0.4).abs() < 1e-3, "{run:?}");
}
