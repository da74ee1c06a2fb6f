//! Retiming between sampling passes: how long each segment of a leg's run should take, from
//! the joint speeds the last pass asked for.
//!
//! A segment timed by `duration` or `speed` is only ever slowed down, when its sustained
//! joint speed is over the limits ([`next_stretch`]). A `joint_speed` segment is searched for:
//! the shortest duration whose sustained (90th-percentile) joint speed is at most the fraction
//! asked. Along a fixed joint path the speeds scale with 1 / duration, so a pass usually lands
//! there at once; but the path itself can change with the sampling (near a singularity the IK
//! may take another branch), so the search keeps a bracket of what was too fast and what fitted
//! and never settles on a duration it saw too fast.

use crate::behaviour::SegmentSpec;
use crate::sampling::{next_stretch, MAX_STRETCH};

/// A `joint_speed` segment may be timed down to this fraction of its first guess.
const MIN_STRETCH: f64 = 0.05;
/// Within this relative distance of the fraction asked, a pass is taken as it is.
const TOLERANCE: f64 = 0.05;
/// Passes a leg with `joint_speed` segments gets beyond the planner's `max_retime_passes`.
pub(crate) const JOINT_SPEED_EXTRA_PASSES: usize = 4;

/// What the passes so far taught about one segment's stretch.
#[derive(Debug, Clone, Copy)]
struct Bracket {
    /// The longest stretch seen too fast (0: none).
    too_fast: f64,
    /// The shortest stretch seen within the fraction (infinite: none).
    fits: f64,
}

/// The retiming of one leg's segments over its passes.
pub(crate) struct Retimer {
    brackets: Vec<Bracket>,
}

impl Retimer {
    pub fn new(segments: usize) -> Self {
        Retimer { brackets: vec![Bracket { too_fast: 0.0, fits: f64::INFINITY }; segments] }
    }

    /// The stretch segment `k` is sampled at next, after a pass at `stretch` whose
    /// 90th-percentile joint-speed ratio was `ratio`.
    pub fn next(&mut self, k: usize, seg: &SegmentSpec, stretch: f64, ratio: f64) -> f64 {
        let Some(fraction) = seg.joint_speed else { return next_stretch(stretch, ratio) };
        let b = &mut self.brackets[k];
        if ratio <= fraction * (1.0 + TOLERANCE) {
            b.fits = b.fits.min(stretch);
        } else {
            b.too_fast = b.too_fast.max(stretch);
        }
        if (ratio / fraction - 1.0).abs() <= TOLERANCE || b.fits <= b.too_fast * (1.0 + TOLERANCE) {
            return if ratio > fraction * (1.0 + TOLERANCE) { b.fits.min(MAX_STRETCH) } else { stretch };
        }
        let scaled = (stretch * ratio / fraction).clamp(MIN_STRETCH, MAX_STRETCH);
        if scaled > b.too_fast && scaled < b.fits {
            scaled
        } else if b.fits.is_finite() && b.too_fast > 0.0 {
            (b.too_fast * b.fits).sqrt()
        } else if b.fits.is_finite() {
            (b.fits / 1.5).max(MIN_STRETCH)
        } else {
            (b.too_fast * 1.5).min(MAX_STRETCH)
        }
    }

    /// The stretch a segment's last pass should be redone at: the shortest seen within its
    /// fraction when the last pass (at `stretch`, `ratio`) was too fast.
    pub fn settled(&self, k: usize, seg: &SegmentSpec, stretch: f64, ratio: f64) -> f64 {
        match seg.joint_speed {
            Some(fraction) if ratio > fraction * (1.0 + TOLERANCE) && self.brackets[k].fits.is_finite() => {
                self.brackets[k].fits
            }
            _ => stretch,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(joint_speed: Option<f64>) -> SegmentSpec {
        let mut b = crate::Behaviour::builtin("retreat_to_stance").unwrap_or_else(|e| panic!("{e}"));
        let mut s = b.legs.remove(0).segments.remove(0);
        s.joint_speed = joint_speed;
        s
    }

    #[test]
    fn a_path_whose_speeds_scale_lands_on_the_fraction_at_once() {
        let s = seg(Some(0.5));
        let mut r = Retimer::new(1);
        // Twice the fraction at stretch 1: twice as long.
        assert!((r.next(0, &s, 1.0, 1.0) - 2.0).abs() < 1e-12);
        // A quarter of it: four times shorter.
        let mut r = Retimer::new(1);
        assert!((r.next(0, &s, 1.0, 0.125) - 0.25).abs() < 1e-12);
        // Within the tolerance: kept.
        assert_eq!(r.next(0, &s, 0.25, 0.51), 0.25);
    }

    #[test]
    fn a_path_that_changes_with_the_sampling_never_settles_on_what_was_too_fast() {
        let s = seg(Some(0.5));
        let mut r = Retimer::new(1);
        // Slow and fitting at 1.0; shorter at 0.9 the joints take another path and are too fast.
        let a = r.next(0, &s, 1.0, 0.45);
        assert!((a - 0.9).abs() < 1e-12);
        let b = r.next(0, &s, 0.9, 0.68);
        assert!(b > 0.9 && b < 1.0, "between what was too fast and what fitted: {b}");
        assert_eq!(r.settled(0, &s, 0.9, 0.68), 1.0, "redone at the shortest that fitted");
        assert_eq!(r.settled(0, &s, 0.95, 0.49), 0.95);
    }

    #[test]
    fn other_segments_are_only_ever_slowed_down() {
        let s = seg(None);
        let mut r = Retimer::new(1);
        assert_eq!(r.next(0, &s, 1.0, 0.2), 1.0);
        assert!(r.next(0, &s, 1.0, 2.0) > 2.0);
    }
}
