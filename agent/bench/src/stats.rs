//! The one quantile rule every benchmark here reports with: **nearest rank**. The q-quantile
//! of n measurements is the value at rank ceil(q n) of the sorted values, 1-based (rank 1 for
//! q = 0). So the median of an odd count is the middle value and of an even count the lower of
//! the two middle values; p90 of 200 runs is the 180th value; p99 of 20 is the 20th (the
//! largest). Every reported figure is a value that was measured, never an interpolation.
//!
//! Against the PCL reference (../shared/bench/pcl/src/pcl_pipeline_bench.cpp, `stats`): its
//! p90 is the same rule (`v[ceil(0.9 n) - 1]`), so p90s compare like for like. Its median is
//! not: for an even count it is the mean of the two middle values. For an odd `--runs` the two
//! medians are the same rule; for an even one (the default 200) ours is the lower middle value,
//! below PCL's rule on the same data by half the gap between the two middle values, which
//! raises the PCL / ours ratio by as much (`--runs 201` makes the medians like for like).

use serde::Serialize;

/// Measurements sorted once, to read quantiles from.
#[derive(Debug, Clone, PartialEq)]
pub struct Sorted(Vec<f64>);

impl Sorted {
    /// Sorts by `f64::total_cmp` (a NaN sorts above every number).
    pub fn new(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        Self(values)
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// The nearest-rank `q`-quantile (`q` clamped to [0, 1]); `None` for no measurements.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        let n = self.0.len();
        if n == 0 {
            return None;
        }
        let rank = (q.clamp(0.0, 1.0) * n as f64).ceil() as usize;
        Some(self.0[rank.clamp(1, n) - 1])
    }

    pub fn median(&self) -> Option<f64> {
        self.quantile(0.5)
    }

    pub fn min(&self) -> Option<f64> {
        self.0.first().copied()
    }

    pub fn max(&self) -> Option<f64> {
        self.0.last().copied()
    }
}

/// The nearest-rank median of some measurements; `None` for none.
pub fn median(values: &[f64]) -> Option<f64> {
    Sorted::new(values.to_vec()).median()
}

/// A run of measurements summarised: how many, the median, p10 and p90.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quantiles {
    pub runs: usize,
    pub median: f64,
    pub p10: f64,
    pub p90: f64,
}

impl Quantiles {
    /// `None` for no measurements.
    pub fn of(values: Vec<f64>) -> Option<Self> {
        let s = Sorted::new(values);
        Some(Self { runs: s.len(), median: s.median()?, p10: s.quantile(0.1)?, p90: s.quantile(0.9)? })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sorted(n: u32) -> Sorted {
        // Reversed, so the sorting is tested too.
        Sorted::new((1..=n).rev().map(f64::from).collect())
    }

    #[test]
    fn quantiles_are_the_value_at_rank_ceil_q_n() {
        let s = sorted(11);
        assert_eq!(s.median(), Some(6.0));
        assert_eq!((s.quantile(0.1), s.quantile(0.9)), (Some(2.0), Some(10.0)));
        // Even count: the lower middle value, not the mean of the two.
        let s = sorted(200);
        assert_eq!(s.median(), Some(100.0));
        assert_eq!(s.quantile(0.9), Some(180.0));
        assert_eq!(s.quantile(0.99), Some(198.0));
        assert_eq!(sorted(4).median(), Some(2.0));
        assert_eq!(sorted(20).quantile(0.99), Some(20.0));
    }

    #[test]
    fn the_ends_are_the_smallest_and_largest() {
        let s = sorted(7);
        assert_eq!((s.quantile(0.0), s.min()), (Some(1.0), Some(1.0)));
        assert_eq!((s.quantile(1.0), s.max()), (Some(7.0), Some(7.0)));
        assert_eq!((s.quantile(-1.0), s.quantile(2.0)), (Some(1.0), Some(7.0)));
        assert_eq!(sorted(1).quantile(0.5), Some(1.0));
    }

    #[test]
    fn no_measurements_have_no_quantiles() {
        let s = Sorted::new(Vec::new());
        assert!(s.len() == 0 && s.median().is_none() && s.min().is_none());
        assert!(Quantiles::of(Vec::new()).is_none());
        assert_eq!(median(&[]), None);
    }

    #[test]
    fn a_summary_reads_the_same_rule() {
        let q = Quantiles::of((1..=11).rev().map(f64::from).collect());
        assert_eq!(q, Some(Quantiles { runs: 11, median: 6.0, p10: 2.0, p90: 10.0 }));
        assert_eq!(median(&[3.0, 1.0, 2.0, 4.0]), Some(2.0));
    }
}
