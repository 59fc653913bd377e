//! The engine's thread pool: one rayon pool per process, built on first use, and built again in a
//! process forked from one that had built it.
//!
//! Why not rayon's global pool: `fork` copies only the calling thread, so in a child forked after
//! the parent ran anything parallel the global pool's bookkeeping says its workers exist while none
//! do, and the child's first parallel pass waits for them forever (multiprocessing's default start
//! method on Linux before Python 3.14 is fork). The pool here is held in a process-wide slot tagged
//! with the id of the process that built it; a call from a process with another id (a forked child)
//! builds a fresh pool, and the parent's is leaked, never joined or dropped (its threads do not
//! exist in the child). The slot is one atomic pointer: no lock that a parent thread could hold at
//! the fork.
//!
//! The pool has as many threads as rayon's global pool would (`RAYON_NUM_THREADS`, else one per
//! logical CPU). Which worker runs which chunk never changes a result (docs/theory.md, section 17),
//! so a run on a fresh pool is bitwise the run on the parent's.

use rayon::ThreadPool;
use std::sync::atomic::{AtomicPtr, Ordering};

/// A pool and the process that built it.
struct Slot {
    pid: u32,
    pool: ThreadPool,
}

/// The current slot (null before the first use); slots are leaked, never freed.
static SLOT: AtomicPtr<Slot> = AtomicPtr::new(std::ptr::null_mut());

/// A pool for this process: as many threads as rayon's default, else one, else none can be started.
fn build() -> ThreadPool {
    let named = |i: usize| format!("regiontrack-{i}");
    rayon::ThreadPoolBuilder::new()
        .thread_name(named)
        .build()
        .or_else(|_| rayon::ThreadPoolBuilder::new().num_threads(1).thread_name(named).build())
        .expect("regiontrack: the operating system refused to start a thread for the engine's pool")
}

/// This process's pool, built on first use (and after a fork).
pub fn current() -> &'static ThreadPool {
    let pid = std::process::id();
    let seen = SLOT.load(Ordering::Acquire);
    // SAFETY: a non-null slot was leaked by `Box::into_raw` below and is never freed.
    if let Some(slot) = unsafe { seen.as_ref() } {
        if slot.pid == pid {
            return &slot.pool;
        }
    }
    let fresh = Box::into_raw(Box::new(Slot { pid, pool: build() }));
    match SLOT.compare_exchange(seen, fresh, Ordering::AcqRel, Ordering::Acquire) {
        // SAFETY: `fresh` is leaked from here on. The slot it replaces (another process's) is left
        // as it is: its threads are not this process's.
        Ok(_) => unsafe { &(*fresh).pool },
        Err(winner) => {
            // Another thread of this process installed its pool first: use that one and drop ours
            // (built here, so its threads exist and end normally).
            // SAFETY: `fresh` was never shared; `winner` is a leaked slot, built by this process
            // (a slot of the parent is only ever replaced, by a thread of the child).
            drop(unsafe { Box::from_raw(fresh) });
            unsafe { &(*winner).pool }
        }
    }
}

/// Runs `work` on this process's pool (at once, if called from one of its workers), so that every
/// parallel pass inside it is split among that pool's workers.
pub fn install<R: Send>(work: impl FnOnce() -> R + Send) -> R {
    current().install(work)
}

#[cfg(test)]
mod tests {
    #[test]
    fn one_pool_per_process_with_rayons_thread_count() {
        let pool = super::current();
        assert!(std::ptr::eq(pool, super::current()));
        assert_eq!(super::install(rayon::current_num_threads), pool.current_num_threads());
        assert!(super::install(|| rayon::current_thread_index().is_some()));
    }
}
