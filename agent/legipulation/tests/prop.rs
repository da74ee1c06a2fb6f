//! Property tests: no curve, behaviour text or target makes the library panic.

use legi_kinematics::RobotModel;
use legi_legipulation::*;
use nalgebra::Vector3;
use proptest::prelude::*;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![8 => -1.0f64..1.0, 1 => Just(f64::NAN), 1 => Just(f64::INFINITY), 1 => -1e9f64..1e9]
}

fn any_point() -> impl Strategy<Value = Vector3<f64>> {
    [any_f64(), any_f64(), any_f64()].prop_map(Vector3::from)
}

proptest! {
    // Seeded: the same cases on every run, so a failure reproduces.
    #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::with_cases(256) })]

    #[test]
    fn curves_never_panic(
        pts in prop::collection::vec(any_point(), 0..9),
        ts in prop::collection::vec(any_f64(), 0..7),
        t in any_f64(),
        method in prop_oneof![Just(ThroughMethod::Paper), Just(ThroughMethod::Exact), Just(ThroughMethod::None)],
    ) {
        if let Ok(c) = Bezier::new(pts.clone()) {
            let _ = c.eval(t);
            let _ = c.velocity(t);
            let _ = c.arc_length(16);
        }
        if pts.len() >= 2 {
            let inner: Vec<_> = pts[1..pts.len() - 1].iter().copied().zip(ts.iter().copied().chain(std::iter::repeat(0.5))).collect();
            if let Ok(c) = Bezier::through(method, pts[0], &inner, pts[pts.len() - 1]) {
                if method == ThroughMethod::Exact {
                    // Whatever the exact method returns meets its points.
                    let scale = 1.0 + inner.iter().map(|(p, _)| p.norm()).fold(pts[0].norm().max(pts[pts.len() - 1].norm()), f64::max);
                    prop_assert!(c.residuals(&inner).iter().all(|r| *r <= 1e-9 * scale));
                }
            }
        }
    }

    #[test]
    fn judging_on_the_points_seen_never_panics_and_never_blocks_more_than_the_box(
        c in (any_f64(), any_f64()),
        e in (any_f64(), any_f64()),
        yaw in any_f64(),
        lo in (any_f64(), any_f64()),
        size in (any_f64(), any_f64()),
    ) {
        let corridor = Corridor { half_width_m: 0.17, x_from_m: 0.2, x_to_m: 1.0 };
        let t = ObstacleTarget::from_box([c.0, c.1, 0.05], [e.0.abs(), e.1.abs(), 0.1], yaw);
        let seen = [[lo.0, lo.1], [lo.0 + size.0.abs(), lo.1 + size.1.abs()]];
        let by_seen = corridor.blocked_by_seen(&t, seen);
        let all_finite = [c.0, c.1, e.0, e.1, yaw, lo.0, lo.1, size.0, size.1].iter().all(|v| v.is_finite() && v.abs() < 1e3);
        if all_finite {
            // The box clipped to what was seen is a part of the box: it blocks only if the
            // whole box does.
            prop_assert!(!by_seen || corridor.blocked_by_box(&t));
            // Seen all around the box, the judgement is the box's own.
            let wide = [[-2e3, -2e3], [2e3, 2e3]];
            prop_assert_eq!(corridor.blocked_by_seen(&t, wide), corridor.blocked_by_box(&t));
        }
    }

    #[test]
    fn behaviour_parser_never_panics(cut in 0usize..3000, junk in "[ -~\n]{0,60}") {
        let src = legi_legipulation::behaviour::PUSH_ASIDE_TOML;
        let cut = cut.min(src.len());
        let text = format!("{}{}", String::from_utf8_lossy(&src.as_bytes()[..cut]), junk);
        let _ = Behaviour::from_toml_str(&text);
    }
}

proptest! {
    // Each case plans a whole behaviour: fewer cases.
    // Seeded: the same cases on every run, so a failure reproduces.
    #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::with_cases(24) })]

    #[test]
    fn planning_any_target_never_panics(
        c in (0.2f64..0.8, -0.4f64..0.4, any_f64()),
        e in (0.01f64..0.5, 0.01f64..0.5, any_f64()),
        yaw in any_f64(),
    ) {
        let m = RobotModel::bullet();
        let p = Planner::new(&m, PlanConfig { max_retime_passes: 0, ..PlanConfig::default() }).unwrap();
        let t = ObstacleTarget::from_box([c.0, c.1, c.2], [e.0, e.1, e.2], yaw);
        let b = Behaviour::builtin("push_aside").unwrap();
        if let Ok(plan) = p.plan(&b, Some(&t)) {
            for s in &plan.legs[0].samples {
                prop_assert!(m.leg(plan.legs[0].leg).within_limits(&s.joints));
            }
        }
    }
}
