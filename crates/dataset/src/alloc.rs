//! The process's memory policy for the tools that build and read tuples (glibc only).
//!
//! Synthesis and training allocate and free the same large buffers over and over (clouds of
//! millions of points, meshes, sort scratch, score matrices). glibc serves those above 32 MiB,
//! and the heaps of its per-thread arenas, with `mmap`s that it hands back to the kernel when
//! they are freed, so the next buffer faults in freshly zeroed pages again: a quarter of a
//! training step's time, and 330–400 k page faults (1.4 GB for a 0.9 GB peak, 0.9–1.0 s of
//! kernel time) per wavy_10k tuple. [`keep_freed_memory`] keeps freed memory in the process.
//! It is the program's policy: a program sets it once, first thing in `main` (hairtool does);
//! the libraries never set it.

/// How many glibc arenas serve the threads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arenas {
    /// glibc's default (one per thread, up to 8 per core).
    PerThread,
    /// One arena: freed memory of every thread is reused by every other. For synthesis, whose
    /// stages allocate few, large buffers, so the single lock costs little: on wavy_10k the
    /// page faults fall to 210 k and the kernel time to 0.65–0.7 s (per-thread arenas still
    /// unmap their heaps). Takes full effect only when set before any thread allocates.
    One,
}

/// No `mmap` chunks and no trimming, so freed memory stays in the process; `arenas` as given.
/// No-op off glibc.
pub fn keep_freed_memory(arenas: Arenas) {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        const M_TRIM_THRESHOLD: i32 = -1;
        const M_MMAP_MAX: i32 = -4;
        const M_ARENA_MAX: i32 = -8;
        // SAFETY: mallopt only changes glibc's allocation policy; it is safe to call at any time.
        unsafe {
            mallopt(M_MMAP_MAX, 0);
            mallopt(M_TRIM_THRESHOLD, i32::MAX);
            if arenas == Arenas::One {
                mallopt(M_ARENA_MAX, 1);
            }
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    let _ = arenas;
}
