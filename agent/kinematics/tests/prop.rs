//! Property tests: no input makes the kinematics panic, and IK answers stay within limits.

use legi_core::LegId;
use legi_kinematics::*;
use nalgebra::Vector3;
use proptest::prelude::*;

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -2.0f64..2.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => -1e12f64..1e12,
    ]
}

proptest! {
    // Seeded: the same cases on every run, so a failure reproduces.
    #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::with_cases(300) })]

    #[test]
    fn ik_never_panics_and_respects_limits(
        leg in 0usize..6,
        p in [any_f64(), any_f64(), any_f64()],
        axis in [any_f64(), any_f64(), any_f64()],
        seed in [any_f64(), any_f64(), any_f64(), any_f64(), any_f64()],
        with_axis in any::<bool>(),
    ) {
        let m = RobotModel::bullet();
        let leg = m.leg(LegId::ALL[leg]);
        let orientation = if with_axis { OrientationTarget::TipAxis(Vector3::from(axis)) } else { OrientationTarget::Free };
        let target = TipTarget { position: Vector3::from(p), orientation };
        if let Ok(sol) = leg.ik(&target, &seed, &IkOptions::default()) {
            prop_assert!(leg.within_limits(&sol.q));
            prop_assert!(sol.position_residual.is_finite());
            prop_assert_eq!(sol.clamped, !sol.reachable);
        }
    }

    #[test]
    fn fk_jacobian_and_torques_never_panic(q in [any_f64(), any_f64(), any_f64(), any_f64(), any_f64()], f in [any_f64(), any_f64(), any_f64()]) {
        let m = RobotModel::bullet();
        for leg in m.legs() {
            let _ = leg.fk(&q);
            let _ = leg.jacobian(&q);
            let _ = leg.static_torques(&q, Vector3::from(f), GRAVITY);
        }
    }

    #[test]
    fn model_parser_never_panics(cut in 0usize..20000, junk in "[ -~]{0,40}") {
        let cut = cut.min(BULLET_MODEL_TOML.len());
        let mut text = BULLET_MODEL_TOML.as_bytes()[..cut].to_vec();
        text.extend_from_slice(junk.as_bytes());
        let text = String::from_utf8_lossy(&text);
        let _ = RobotModel::from_toml_str(&text);
    }
}
