//! What the consistency terms of issue 14 cost: the weakly compressible dam-break step (about
//! 10k fluid particles) with and without particle shifting, and the consistent operators beside
//! the plain ones on the same particles. The share of a step is the difference of the step
//! medians over the plain step's.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use silt_coupling::ShiftingSettings;
use silt_math::Vec2;
use silt_operators::{Stencil, gradient, gradient_corrected, laplacian, laplacian_least_squares};
use silt_particles::Kind;
use silt_scene::Shifting;
use std::time::Duration;

fn step_with_shifting(c: &mut Criterion) {
    let mut group = c.benchmark_group("consistency_step");
    let shifting = Shifting::Fickian(ShiftingSettings { coefficient: 2.0, max_shift: 0.1, free_surface: 0.95 });
    for (name, choice) in [("plain", Shifting::Off), ("shifting", shifting)] {
        let mut sim = silt_benches::dam_break_with(10_000, 20, |scene| scene.physics.shifting = choice);
        group.throughput(Throughput::Elements(sim.particles.count(Kind::Fluid) as u64));
        group.bench_function(format!("dam_break_10k_{name}"), |b| {
            b.iter(|| {
                sim.step().expect("stable");
            })
        });
    }
    group.finish();
}

fn operators(c: &mut Criterion) {
    let mut group = c.benchmark_group("consistency_operators");
    let sim = silt_benches::dam_break(10_000, 0);
    let p = &sim.particles;
    let (_, list) = silt_benches::neighbour_list(&sim);
    let stencil =
        Stencil { neighbours: &list, positions: &p.position, weight: sim.weight(), reference: sim.reference() };
    let pressure: Vec<f64> = p.position.iter().map(|x| 1000.0 * 9.81 * (2.0 - x.y).max(0.0)).collect();
    let (mut vector, mut scalar) = (vec![Vec2::zeros(); p.len()], vec![0.0; p.len()]);
    group.throughput(Throughput::Elements(p.len() as u64));
    group.bench_function("gradient_10k", |b| b.iter(|| gradient(&stencil, &pressure, &mut vector)));
    group.bench_function("gradient_corrected_10k", |b| b.iter(|| gradient_corrected(&stencil, &pressure, &mut vector)));
    group.bench_function("laplacian_10k", |b| b.iter(|| laplacian(&stencil, &pressure, &mut scalar)));
    group.bench_function("laplacian_least_squares_10k", |b| {
        b.iter(|| laplacian_least_squares(&stencil, &pressure, &mut scalar))
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(3));
    targets = step_with_shifting, operators
}
criterion_main!(benches);
