//! A counting global allocator for the "zero allocations in `step`" tests of every stage.
//!
//! Install it in a test binary with `#[global_allocator]`, then wrap the code under test in
//! [`count_allocations`]: only allocations made by the calling thread while the closure runs are
//! counted, so parallel tests do not disturb each other.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

/// The system allocator, counting the current thread's allocations when enabled.
pub struct CountingAlloc;

// SAFETY: forwards every call to the system allocator unchanged; only a thread-local counter is
// touched besides, and `try_with` never allocates or panics during thread teardown.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

fn bump() {
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

/// Runs `f` and returns how many allocations the current thread made meanwhile
/// (meaningful only where [`CountingAlloc`] is the global allocator).
pub fn count_allocations<F: FnOnce()>(f: F) -> u64 {
    COUNT.with(|c| c.set(0));
    COUNTING.with(|on| on.set(true));
    f();
    COUNTING.with(|on| on.set(false));
    COUNT.with(|c| c.get())
}
