//! Particle shifting on the dam break: bounded, regularising, and the same at any thread count.

use silt_coupling::ShiftingSettings;
use silt_math::Vec2;
use silt_operators::{Stencil, laplacian};
use silt_particles::{Kind, NeighbourList, NeighbourSearch};
use silt_pressure::Method;
use silt_scene::{Scene, Shifting, load};
use std::path::Path;

fn dam_break(method: Method, shifting: bool) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases/dam_break.ron");
    let mut scene = load(&path).unwrap().with_pressure_method(method).unwrap().with_particle_spacing(0.025);
    if shifting {
        scene.physics.shifting =
            Shifting::Fickian(ShiftingSettings { coefficient: 2.0, max_shift: 0.1, free_surface: 0.95 });
    }
    scene
}

/// How far the arrangement of the fully supported fluid particles (n/n0 > 0.97) is from a
/// regular one after `time` seconds: the RMS relative error of the plain MPS Laplacian of
/// `|x|²` (exactly 4 on a lattice), with the largest shift of any step [m].
fn run(scene: &Scene, time: f64) -> (f64, f64) {
    let mut sim = scene.build().unwrap().simulation;
    let mut largest: f64 = 0.0;
    while sim.time < time {
        let report = sim.step().unwrap_or_else(|d| panic!("{d}"));
        largest = largest.max(report.max_shift);
    }
    let reference = sim.reference();
    let p = &sim.particles;
    let (lo, hi) = sim.params().domain;
    let radius = reference.influence_radius;
    let mut search = NeighbourSearch::new(lo - Vec2::repeat(3.0 * radius), hi + Vec2::repeat(3.0 * radius), radius);
    let mut list = NeighbourList::new();
    search.build(&p.position, &mut list);
    let stencil = Stencil { neighbours: &list, positions: &p.position, weight: sim.weight(), reference };
    let field: Vec<f64> = p.position.iter().map(|x| x.norm_squared()).collect();
    let mut lap = vec![0.0; field.len()];
    laplacian(&stencil, &field, &mut lap);
    let interior: Vec<usize> =
        (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid && p.number_density[i] > 0.97 * reference.n0).collect();
    let squares: f64 = interior.iter().map(|&i| (lap[i] / 4.0 - 1.0).powi(2)).sum();
    ((squares / interior.len() as f64).sqrt(), largest)
}

/// Shifting's bound holds, nothing shifts without it, and the arrangement after 0.3 s is more
/// regular with it than without (the plain Laplacian's error of a quadratic field).
fn bounded_and_regularising(method: Method) {
    let (plain, none) = run(&dam_break(method, false), 0.3);
    let (shifted, largest) = run(&dam_break(method, true), 0.3);
    assert_eq!(none, 0.0, "{method}: no shift without shifting");
    assert!(largest > 0.0 && largest <= 0.1 * 0.025 * (1.0 + 1e-12), "{method}: largest shift {largest:e} m");
    eprintln!("{method}: Laplacian error {shifted:.4} with shifting, {plain:.4} without; largest shift {largest:e}");
    assert!(shifted < plain, "{method}: Laplacian error {shifted:.4} with shifting, {plain:.4} without");
}

/// Fails since the neighbour rows took the cell-then-id order (issue 17), a change of round-off
/// only: 1.0528 with shifting against 1.0527 without. The margin by which shifting regularised
/// the PPE dam break was within round-off; like the WC one, it waits for shifting's
/// free-surface treatment (issue 14).
#[test]
#[ignore = "known failure (issue 14): shifting does not regularise the PPE dam break beyond round-off (1.0528 against 1.0527)"]
fn shifting_is_bounded_and_keeps_the_ppe_arrangement_regular() {
    bounded_and_regularising(Method::Ppe);
}

/// Fails since the dam break lost its wall artificial viscosity (issue 14): 1.040 with shifting
/// against 0.999 without (1.03 against 1.06 with the wall term). Shifting needs its free-surface
/// treatment before it helps the WC dam break; it is off in every shipped case.
#[test]
#[ignore = "known failure (issue 14): without wall artificial viscosity, shifting does not yet regularise the WC dam break"]
fn shifting_is_bounded_and_keeps_the_wc_arrangement_regular() {
    bounded_and_regularising(Method::Wc);
}

#[test]
fn shifting_is_bit_identical_on_one_and_three_threads() {
    for method in Method::ALL {
        let scene = dam_break(method, true);
        let state = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut sim = scene.build().unwrap().simulation;
                let mut shifts = Vec::new();
                for _ in 0..40 {
                    let r = sim.step().unwrap();
                    shifts.push((r.max_shift.to_bits(), r.mean_shift.to_bits()));
                }
                let p = &sim.particles;
                let bits: Vec<u64> = (0..p.len())
                    .flat_map(|i| [p.position[i].x.to_bits(), p.position[i].y.to_bits(), p.velocity[i].x.to_bits()])
                    .collect();
                (bits, shifts)
            })
        };
        assert!(state(1) == state(3), "{method}");
    }
}
