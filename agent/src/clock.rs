//! The wall clock, for timing stages. Only the shell reads it.

use std::time::Instant;

/// Monotonic wall time (`Instant`) since the clock was made, s: what a stage took by the
/// clock on the wall, other threads' and processes' turns on the core included.
pub struct WallClock {
    start: Instant,
}

impl WallClock {
    /// A clock reading 0 now.
    pub fn new() -> Self {
        Self { start: Instant::now() }
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

impl legi_core::Clock for WallClock {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
}

/// The calling thread's CPU time (CLOCK_THREAD_CPUTIME_ID): what a stage cost this thread,
/// without the time other threads or processes held the core.
pub struct ThreadCpuClock;

impl legi_core::Clock for ThreadCpuClock {
    fn now(&self) -> f64 {
        let ts = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    }
}
