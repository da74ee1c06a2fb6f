//! Static stability: the support polygon of the standing legs' tips and how far inside it
//! the centre of mass projects (the geometry is legi-kinematics' `support`, shared with the
//! planner).

pub use legi_kinematics::support::{convex_hull, signed_margin};

/// Stability of the robot at one instant.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct StabilityReport {
    /// Centre of mass of body and legs in base_footprint, m.
    pub com: [f64; 3],
    /// Support polygon (CCW, xy of the standing legs' tips), m.
    pub support_polygon: Vec<[f64; 2]>,
    /// Signed distance of the CoM's projection to the polygon's edge, m; negative = falling.
    pub margin_m: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn square_margin() {
        let hull = convex_hull(&[[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [0.0, 0.0], [0.5, 1.0]]);
        assert_eq!(hull.len(), 4);
        assert!((signed_margin(&hull, [0.0, 0.0]) - 1.0).abs() < 1e-12);
        assert!((signed_margin(&hull, [0.5, 0.0]) - 0.5).abs() < 1e-12);
        assert!((signed_margin(&hull, [3.0, 0.0]) + 2.0).abs() < 1e-12);
        assert!((signed_margin(&hull, [2.0, 2.0]) + 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn degenerate_polygons_have_no_inside() {
        assert_eq!(signed_margin(&[], [0.0, 0.0]), f64::NEG_INFINITY);
        let line = convex_hull(&[[0.0, 0.0], [1.0, 0.0]]);
        assert!(signed_margin(&line, [0.5, 0.0]) <= 0.0);
        assert!((signed_margin(&line, [0.5, 1.0]) + 1.0).abs() < 1e-12);
    }

    proptest! {
        // Seeded: the same cases on every run, so a failure reproduces.
        #![proptest_config(proptest::test_runner::Config { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..Default::default() })]
        #[test]
        fn hull_contains_its_points(pts in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 3..30)) {
            let pts: Vec<[f64; 2]> = pts.into_iter().map(|(x, y)| [x, y]).collect();
            let hull = convex_hull(&pts);
            if hull.len() >= 3 {
                for p in &pts {
                    prop_assert!(signed_margin(&hull, *p) >= -1e-9);
                }
            }
        }

        #[test]
        fn never_panics(pts in prop::collection::vec((prop::num::f64::ANY, prop::num::f64::ANY), 0..10), x in prop::num::f64::ANY, y in prop::num::f64::ANY) {
            let pts: Vec<[f64; 2]> = pts.into_iter().map(|(x, y)| [x, y]).collect();
            let _ = signed_margin(&convex_hull(&pts), [x, y]);
        }
    }
}
