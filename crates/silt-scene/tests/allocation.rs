//! A step allocates nothing once its buffers have grown (issue 15: no allocation per step): a
//! counting global allocator around steps of shipped scenes, after a warm-up that lets every
//! buffer and the neighbour list reach their size.
//!
//! One test function in its own binary, so that no other test's allocations are counted.

use silt_pressure::Method;
use silt_scene::load;
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The system allocator, counting allocations (and growths) while `COUNTING` is set.
struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations during `steps` steps of `case` at `spacing` under `method`, after `warm_up`
/// steps, on `threads` threads.
fn allocations(case: &str, method: Method, spacing: f64, warm_up: usize, steps: usize, threads: usize) -> usize {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases").join(case);
    let scene = load(&path).unwrap().with_pressure_method(method).unwrap().with_particle_spacing(spacing);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        // The counter sees the build's allocations: it can fail.
        ALLOCATIONS.store(0, Ordering::SeqCst);
        COUNTING.store(true, Ordering::SeqCst);
        let mut sim = scene.build().unwrap().simulation;
        COUNTING.store(false, Ordering::SeqCst);
        assert!(ALLOCATIONS.load(Ordering::SeqCst) > 0, "the counting allocator counts nothing");
        for _ in 0..warm_up {
            sim.step().unwrap();
        }
        ALLOCATIONS.store(0, Ordering::SeqCst);
        COUNTING.store(true, Ordering::SeqCst);
        for _ in 0..steps {
            sim.step().unwrap();
        }
        COUNTING.store(false, Ordering::SeqCst);
        ALLOCATIONS.load(Ordering::SeqCst)
    })
}

#[test]
fn steps_allocate_nothing_once_warm() {
    // The tank at rest (a settled neighbour list), the dam break (particles changing cells
    // and neighbours every step) and the landslide (two phases, μ(I), and under PPE its own
    // MPRGP solve), each pressure method, on one and two threads.
    // And the dense submerged collapse: μ(I_v) with the pore-pressure module.
    for (case, spacing) in [
        ("hydrostatic.ron", 0.05),
        ("dam_break.ron", 0.05),
        ("submarine_landslide.ron", 0.05),
        ("submerged_collapse_dense.ron", 0.006),
    ] {
        for method in Method::ALL {
            for threads in [1, 2] {
                let count = allocations(case, method, spacing, 60, 40, threads);
                assert_eq!(count, 0, "{case} [{method}] on {threads} threads: {count} allocations in 40 steps");
            }
        }
    }
}
