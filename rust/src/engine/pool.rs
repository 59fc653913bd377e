//! The engine's thread pool: one rayon pool per process ([`current`], [`install`]), built on first
//! use and built again in a process forked from one that had built it; during a run of steps every
//! parallel pass splits its agents into fixed chunks of [`AGENT_CHUNK`], and [`run_on_busy_pool`]
//! keeps the pool's workers awake between the passes.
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

/// Agents per parallel task.
pub(crate) const AGENT_CHUNK: usize = 512;

/// Idle rounds of a kept worker between two offers of its core to other threads.
const KEPT_SPINS: u32 = 16;

/// A pool and the process that built it.
struct Slot {
    pid: u32,
    pool: ThreadPool,
}

/// The current slot (null before the first use); slots are leaked, never freed.
static SLOT: AtomicPtr<Slot> = AtomicPtr::new(std::ptr::null_mut());

/// Each worker's stack. A worker waiting in a join runs stolen work on top of its own stack, so nested
/// passes stack their frames; the fused pass's frames are large in an unoptimised (debug) build, where
/// every lane value has its own stack slot, and overflowed rayon's default 2 MiB. The stack is
/// reserved address space: only the pages a worker touches become resident.
const WORKER_STACK_BYTES: usize = 32 << 20;

/// A pool for this process: as many threads as rayon's default, else one, else none can be started.
fn build() -> ThreadPool {
    let named = |i: usize| format!("regiontrack-{i}");
    rayon::ThreadPoolBuilder::new()
        .thread_name(named)
        .stack_size(WORKER_STACK_BYTES)
        .build()
        .or_else(|_| {
            rayon::ThreadPoolBuilder::new().num_threads(1).thread_name(named).stack_size(WORKER_STACK_BYTES).build()
        })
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

/// Runs `steps` (a run of steps of `agents` robots, each several parallel passes) on a worker of the
/// thread pool, with every other worker kept awake until it returns when a pass has work for more
/// than one of them (more than one chunk of [`AGENT_CHUNK`] robots).
///
/// Why: between two passes (and at a pass's end, waiting for the last chunk) an idle rayon worker
/// yields 32 times and then sleeps on a futex, and the next pass wakes it again. On a virtual
/// machine a sleeping vCPU is one the host may give away, so each wake-up costs the host's scheduling
/// latency, several times a step, and a second thread gains little over one. Kept awake, a worker spins between passes and runs any
/// job that is offered (`rayon::yield_now` steals like an idle worker), so the passes are split
/// exactly as before. Which worker runs which chunk never changes a result. A run of one chunk per
/// pass (up to 512 robots, the seed's experiments) gives the other workers nothing to do, so they are
/// left to sleep rather than spin for the whole run.
pub fn run_on_busy_pool<R: Send>(agents: usize, steps: impl FnOnce() -> R + Send) -> R {
    use std::sync::atomic::{AtomicBool, Ordering};
    /// Tells the kept workers to stop, also when `steps` unwinds.
    struct Release<'a>(&'a AtomicBool);
    impl Drop for Release<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }
    if agents <= AGENT_CHUNK {
        return install(|| rayon::scope(|_| steps()));
    }
    let done = AtomicBool::new(false);
    let done = &done;
    install(|| {
        rayon::scope(|scope| {
            let here = rayon::current_thread_index();
            scope.spawn_broadcast(move |_, worker| {
                if Some(worker.index()) == here {
                    return;
                }
                let mut idle = 0u32;
                while !done.load(Ordering::Acquire) {
                    if rayon::yield_now() == Some(rayon::Yield::Executed) {
                        idle = 0;
                    } else {
                        idle = idle.wrapping_add(1);
                        // Now and then the core is offered to other threads (a no-op when no other
                        // thread is ready): with more workers than cores, a spinning worker would
                        // otherwise hold a core from one with work for a whole time slice.
                        if idle.is_multiple_of(KEPT_SPINS) {
                            std::thread::yield_now();
                        } else {
                            std::hint::spin_loop();
                        }
                    }
                }
            });
            let _release = Release(done);
            steps()
        })
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn one_pool_per_process_with_rayons_thread_count() {
        let pool = super::current();
        assert!(std::ptr::eq(pool, super::current()));
        assert_eq!(super::install(rayon::current_num_threads), pool.current_num_threads());
        assert!(super::install(|| rayon::current_thread_index().is_some()));
        assert!(super::run_on_busy_pool(1, || rayon::current_thread_index().is_some()));
    }
}
