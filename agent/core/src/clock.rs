//! Time as the runtime sees it, so tests can run on simulated time.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// A monotonic clock in seconds. The pure cores never read a clock; the runtime passes one
/// where it must stamp or time something.
pub trait Clock: Send + Sync {
    /// Seconds since the clock's own epoch; successive calls never decrease (unless a test sets a
    /// [`ManualClock`] back).
    fn now(&self) -> f64;
}

/// A clock that moves only when told to: for tests and the simulator.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    nanos: Arc<AtomicU64>,
}

impl ManualClock {
    /// A clock at 0 s.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves the clock forward by `seconds` (rounded to the nanosecond). A negative or non-finite
    /// step is ignored, so the clock stays monotonic.
    pub fn advance(&self, seconds: f64) {
        if seconds.is_finite() && seconds > 0.0 {
            self.nanos.fetch_add((seconds * 1e9).round() as u64, Ordering::SeqCst);
        }
    }

    /// Sets the time to `seconds` (rounded to the nanosecond); a negative or non-finite value is
    /// ignored. Unlike [`ManualClock::advance`] this may move the clock back: for a test or a
    /// simulation that restarts.
    pub fn set(&self, seconds: f64) {
        if seconds.is_finite() && seconds >= 0.0 {
            self.nanos.store((seconds * 1e9).round() as u64, Ordering::SeqCst);
        }
    }
}

impl Clock for ManualClock {
    fn now(&self) -> f64 {
        self.nanos.load(Ordering::SeqCst) as f64 * 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_clock_moves_only_forward_when_told() {
        let c = ManualClock::new();
        assert_eq!(c.now(), 0.0);
        c.advance(0.01);
        c.advance(f64::NAN);
        c.advance(-1.0);
        assert!((c.now() - 0.01).abs() < 1e-12);
    }
}
