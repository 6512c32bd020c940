//! Checks, under `mpirun -n R`, that a sum over particles taken column by column across R slabs
//! gives the same bits as on one process, and that every rank agrees on the slabs:
//!
//! ```sh
//! cargo build --release -p silt-mpi --features mpi --example column_sums
//! mpirun -n 4 target/release/examples/column_sums
//! ```
//! Exits with status 1 (and says which rank) on a mismatch.

use silt_mpi::World;
use silt_parallel::{Processes, column_sum};
use silt_particles::Slabs;

fn main() {
    let world = World::initialize().expect("MPI initialised once");
    // A synthetic cloud every rank builds alike: 20 000 particles over 150 columns, dense at one
    // end (a dam break's column), with values whose sum depends on the order of the additions.
    let n_columns = 150usize;
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let particles: Vec<(usize, f64)> = (0..20_000)
        .map(|_| {
            let u = next();
            let column = ((u * u) * n_columns as f64) as usize;
            let value = (next() - 0.5) * 10f64.powi((next() * 12.0) as i32 - 6);
            (column.min(n_columns - 1), value)
        })
        .collect();
    let mut counts = vec![0u64; n_columns];
    for &(c, _) in &particles {
        counts[c] += 1;
    }
    // Column partials in canonical order (here: the order of creation within a column).
    let partial = |c: usize| particles.iter().filter(|p| p.0 == c).map(|p| p.1).sum::<f64>();
    let all_partials: Vec<f64> = (0..n_columns).map(partial).collect();
    let one_process: f64 = all_partials.iter().sum();

    let slabs = Slabs::balanced(&counts, world.size(), 2).expect("enough columns");
    let own: Vec<f64> = slabs.columns(world.rank()).map(partial).collect();
    let mut gathered = Vec::new();
    let split = column_sum(&world, &own, &mut gathered);
    // Every rank must have cut the same slabs: compare the borders' largest column.
    let last_own = slabs.columns(world.rank()).end as f64;
    let expected_last = slabs.columns(world.size() - 1).end as f64;
    let agreed = world.max(last_own) == expected_last;
    let imbalance = slabs.imbalance(&counts);
    println!(
        "rank {} of {}: columns {:?}, imbalance {imbalance:.3}, sum {split:e} against {one_process:e} on one process: {}",
        world.rank(),
        world.size(),
        slabs.columns(world.rank()),
        if split.to_bits() == one_process.to_bits() && agreed { "same bits" } else { "DIFFERENT" }
    );
    if split.to_bits() != one_process.to_bits() || !agreed {
        std::process::exit(1);
    }
}
