//! The swing solver does not allocate in the steady state: warm-started solves whose QPs the
//! dense active-set solve certifies make no heap allocation at all (counted by a global
//! allocator). Clarabel's own solves allocate about once each (its timers); counted separately.

use aadc::config::Config;
use aadc::solver::{SwingProblem, SwingSolver};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Only the measuring thread counts (the test harness allocates on its own threads).
    static MEASURING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if MEASURING.with(|m| m.get()) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn warm_solves_on_the_dense_path_do_not_allocate() {
    let config = Config::default();
    let mut solver = SwingSolver::new(&config).unwrap();
    solver.set_limits(30, None);
    let mut q = [0.0, -0.3, 0.6, 0.2];
    let (mut dense_solves, mut dense_allocations) = (0, 0);
    for k in 0..400 {
        let t = k as f64 / 200.0;
        // Smooth target, beyond reach at the peaks (bounds become active).
        let tau = [0.8 * (1.3 * t).sin(), -1.5 + 1.2 * (0.9 * t).sin(), 0.0];
        let p = SwingProblem::new(&config.solver, tau, q, 0.4, 9.81);
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        MEASURING.with(|m| m.set(true));
        let sol = solver.solve(&p, Some(&q)).unwrap();
        MEASURING.with(|m| m.set(false));
        let allocated = ALLOCATIONS.load(Ordering::Relaxed) - before;
        if sol.clarabel_solves == 0 {
            dense_solves += 1;
            dense_allocations += allocated;
        }
        q = sol.q;
    }
    assert!(
        dense_solves > 300,
        "only {dense_solves} solves on the dense path"
    );
    assert_eq!(dense_allocations, 0);
}
