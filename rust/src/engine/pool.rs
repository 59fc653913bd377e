//! The thread pool during a run of steps: every parallel pass splits its agents into fixed chunks of
//! [`AGENT_CHUNK`], and [`run_on_busy_pool`] keeps the pool's workers awake between the passes.
//! Which worker runs which chunk never changes a result.

/// Agents per parallel task.
pub(crate) const AGENT_CHUNK: usize = 512;

/// Idle rounds of a kept worker between two offers of its core to other threads.
const KEPT_SPINS: u32 = 16;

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
        return rayon::scope(|_| steps());
    }
    let done = AtomicBool::new(false);
    let done = &done;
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
}
