//! Which vector instructions the hot loops (the first pass, the ground fit) run with. Each is
//! written once as plain Rust and compiled again with AVX2 and with AVX-512 enabled; the
//! arithmetic is the same IEEE operations in the same order at every level (Rust never fuses a
//! multiply and an add), so the results are the same bits, and tests check that.

/// A set of x86-64 extensions a loop was compiled for, from none (SSE2, the baseline) up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Level {
    Baseline,
    Avx2,
    /// AVX-512 F, VL, BW and DQ: twice AVX2's lanes and 32 vector registers, so the first
    /// pass's ~30 constants stay in registers (the mug frame's pass 13 % faster than AVX2).
    Avx512,
}

impl Level {
    /// The highest level this CPU runs (std caches the CPUID answers).
    pub(crate) fn detect() -> Level {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx512f") && has!("avx512vl") && has!("avx512bw") && has!("avx512dq") && has!("avx2") {
                return Level::Avx512;
            }
            if has!("avx2") {
                return Level::Avx2;
            }
        }
        Level::Baseline
    }

    /// Every level this CPU runs, for tests that compare them.
    #[cfg(test)]
    pub(crate) fn available() -> Vec<Level> {
        let top = Level::detect();
        [Level::Baseline, Level::Avx2, Level::Avx512].into_iter().filter(|l| *l <= top).collect()
    }
}
