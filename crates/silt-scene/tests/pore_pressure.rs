//! The pore-pressure and dilatancy module on the two columns of Rondon et al. (2011), coarse and
//! short: a loose packing contracts as it starts to flow and raises the base's excess pore
//! pressure, a dense one must dilate and sucks the liquid in, and the loose column runs ahead.

use silt_pressure::Method;
use silt_scene::load;
use std::path::Path;

/// The base's excess pore pressure (probe 2, x = 3 cm) averaged over the steps after 0.1 s (a
/// few particles near the probe make it noisy), the front at the end of `seconds` of `case` at
/// l0 = 6 mm under PPE, and the largest |p_e| on the way.
fn run(case: &str, seconds: f64) -> (f64, f64, f64) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases").join(case);
    let scene = load(&path).unwrap().with_pressure_method(Method::Ppe).unwrap().with_particle_spacing(0.006);
    let mut sim = scene.build().unwrap().simulation;
    let (front, base) = (&scene.probes[0], &scene.probes[2]);
    let (mut extreme, mut sum, mut samples): (f64, f64, usize) = (0.0, 0.0, 0);
    while sim.time < seconds {
        sim.step().unwrap();
        let p = base.evaluate(&sim);
        if p.abs() > extreme.abs() {
            extreme = p;
        }
        if sim.time > 0.1 {
            sum += p;
            samples += 1;
        }
    }
    (sum / samples as f64, front.evaluate(&sim), extreme)
}

#[test]
fn loose_builds_pore_pressure_dense_sucks_and_the_loose_column_runs_ahead() {
    let (loose_p, loose_front, loose_extreme) = run("submerged_collapse_loose.ron", 0.5);
    let (dense_p, dense_front, dense_extreme) = run("submerged_collapse_dense.ron", 0.5);
    // Measured (Rondon et al. 2011): about +140 Pa (loose) and −126 Pa (dense) at 1 to 2 s.
    assert!(loose_p > 30.0 && loose_extreme > 0.0, "loose: mean p_e {loose_p} Pa, extremum {loose_extreme}");
    assert!(dense_p < -30.0 && dense_extreme < 0.0, "dense: mean p_e {dense_p} Pa, extremum {dense_extreme}");
    assert!(loose_front > dense_front + 0.01, "fronts at 0.5 s: loose {loose_front} m, dense {dense_front} m");
}
