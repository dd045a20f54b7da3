//! The hot path allocates nothing: one closed-loop evaluation and one integration step of
//! every built-in arm pair, counted by a global allocator that records each allocation of
//! the thread that makes it. Per thread: the test harness's main thread, waiting for the
//! test on a channel, can allocate meanwhile (its waiter registrations), which a
//! process-wide count saw once on a loaded machine (4 allocations in 199 steps, in
//! `scripts/test.sh`; the same binary alone counted 0).

use coopsim_sim::Simulation;
use coopsim_sim::dynamics::chain::ChainData;
use coopsim_tests::preset;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    /// Allocations made by this thread (a const initialiser: reading it allocates nothing).
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // `try_with`: a thread's last allocations may come after its locals are gone.
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn evaluation_and_step_allocate_nothing() {
    for name in [
        "inconsistent_pd",
        "force_feedback_sampled",
        "panda_pair",
        "panda_ur5",
    ] {
        let sim = Simulation::new(&preset(name)).unwrap();
        let mut data = ChainData::default();
        let mut cstate = sim.initial_controller_state(&mut data);
        let mut x = sim.x0;
        // Warm up (nothing lazy is expected, but measure the steady loop only).
        let eval = sim.evaluate_at(&x, &mut cstate, 0.0, &mut data).unwrap();
        x = sim.step(&x, &eval, &cstate, 0.0, &mut data).unwrap();
        let before = ALLOCATIONS.with(Cell::get);
        for n in 1..200 {
            let t = n as f64 * sim.dt;
            let eval = sim.evaluate_at(&x, &mut cstate, t, &mut data).unwrap();
            x = sim.step(&x, &eval, &cstate, t, &mut data).unwrap();
        }
        let after = ALLOCATIONS.with(Cell::get);
        assert_eq!(
            after - before,
            0,
            "{name}: {} allocations in 199 steps",
            after - before
        );
    }
}
