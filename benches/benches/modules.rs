//! What the optional physics modules cost a scene that uses none of them: one weakly
//! compressible step of the single-phase Newtonian dam break (20,000 fluid particles), built with
//! the modules compiled in (`cargo bench -p silt-benches --bench modules`) and compiled out
//! (`... --no-default-features`). The benchmark id says which; `cargo xtask bench --modules`
//! runs both, alternately, and prints the ratio of the medians (target ≤ 1.05).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use silt_particles::Kind;
use std::time::Duration;

fn newtonian_step(c: &mut Criterion) {
    let build = if cfg!(feature = "modules") { "compiled_in" } else { "compiled_out" };
    let mut group = c.benchmark_group("modules_overhead");
    let mut sim = silt_benches::dam_break(20_000, 20);
    group.throughput(Throughput::Elements(sim.particles.count(Kind::Fluid) as u64));
    group.bench_function(format!("dam_break_20k_{build}"), |b| {
        b.iter(|| {
            sim.step().expect("stable");
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(6));
    targets = newtonian_step
}
criterion_main!(benches);
