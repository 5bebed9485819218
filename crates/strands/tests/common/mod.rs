//! Helpers shared by the integration tests: fixture lookup, hairstyle comparison and an
//! allocator that records the largest single allocation of the current thread.

#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use hairtool_strands::Hairstyle;

#[allow(unused_imports)]
pub use hairtool_strands::fixtures::fixture;

/// Fails unless both hairstyles have the same strands and bit-identical coordinates.
pub fn assert_bit_identical(a: &Hairstyle, b: &Hairstyle, context: &str) {
    assert_eq!(a.offsets(), b.offsets(), "{context}: strand structure differs");
    for (k, (p, q)) in a.points().iter().zip(b.points()).enumerate() {
        let bits = |v: glam::Vec3| v.to_array().map(f32::to_bits);
        assert_eq!(bits(*p), bits(*q), "{context}: point {k} differs: {p} vs {q}");
    }
}

/// Largest coordinate difference between two hairstyles of the same structure.
pub fn max_abs_diff(a: &Hairstyle, b: &Hairstyle) -> f32 {
    assert_eq!(a.offsets(), b.offsets(), "strand structure differs");
    a.points().iter().zip(b.points()).map(|(p, q)| (*p - *q).abs().max_element()).fold(0.0, f32::max)
}

/// The system allocator, recording the largest single allocation per thread.
pub struct PeakAlloc;

thread_local! {
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for PeakAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

fn note(size: usize) {
    // `try_with`: the slot may be gone while a thread shuts down.
    let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
}

#[global_allocator]
static ALLOCATOR: PeakAlloc = PeakAlloc;

/// Runs `f` and returns its result with the largest single allocation it made on this thread.
pub fn largest_allocation<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = LARGEST.with(|l| l.replace(0));
    let out = f();
    let peak = LARGEST.with(|l| l.replace(before.max(l.get())));
    (out, peak)
}

/// The most a reader may allocate at once for an input of `len` bytes: a small multiple of the
/// file (points are 12 bytes in memory for 12 bytes on disk; offsets 8 bytes per ≥ 2-byte
/// count; an OBJ `l` index of 2 bytes is a 12-byte point; Vec growth doubles) plus room for
/// fixed buffers (zip, inflate state). A lying count would need far more.
pub fn allocation_bound(len: usize) -> usize {
    16 * len + 256 * 1024
}
