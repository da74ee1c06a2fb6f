//! Forward/inverse kinematics, Jacobian and static torques of the built-in Bullet model.
#![allow(clippy::needless_range_loop)]

use legi_core::LegId;
use legi_kinematics::*;
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_q(leg: &LegModel, rng: &mut ChaCha8Rng) -> [f64; 5] {
    std::array::from_fn(|i| {
        let l = leg.limits[i];
        rng.random_range(l.min..=l.max)
    })
}

#[test]
fn built_in_model_has_six_legs_with_reachable_stance_within_limits() {
    let m = RobotModel::bullet();
    assert_eq!(m.name, "bullet_insectoid");
    assert!((m.time_delta - 0.01).abs() < 1e-12);
    assert!((m.body.clearance - 0.25).abs() < 1e-12);
    for id in LegId::ALL {
        let leg = m.leg(id);
        assert_eq!(leg.id, id);
        let q = leg.stance_joints();
        assert!(leg.within_limits(&q), "{id}: {q:?}");
        let tip = leg.fk(&q);
        assert!((tip.translation.vector - leg.stance_tip).norm() < 1e-9, "{id}");
        assert!((leg.stance_tip.z + 0.25).abs() < 1e-12);
        // Stance keeps the tarsus normal to the ground.
        let axis = tip.rotation * Vector3::x();
        assert!((axis + Vector3::z()).norm() < 1e-6, "{id}: {axis:?}");
    }
    // Right legs at negative y, left legs mirrored.
    assert!(m.leg(LegId::AR).stance_tip.y < 0.0 && m.leg(LegId::AL).stance_tip.y > 0.0);
}

/// The zero-angle geometry the data README derives from the DH rows (3 decimals there).
#[test]
fn zero_pose_matches_the_derived_geometry_of_the_source() {
    let m = RobotModel::bullet();
    let cases = [
        (
            LegId::AR,
            [
                [0.250, 0.000, 0.051],
                [0.203, -0.195, 0.051],
                [0.203, -0.230, -0.009],
                [0.203, -0.344, -0.009],
                [0.203, -0.458, -0.009],
            ],
            [0.203, -0.631, -0.009],
            -1.0,
        ),
        (
            LegId::CR,
            [
                [-0.250, 0.000, 0.051],
                [-0.297, -0.195, 0.051],
                [-0.297, -0.230, -0.009],
                [-0.297, -0.344, -0.009],
                [-0.297, -0.458, -0.009],
            ],
            [-0.297, -0.631, -0.009],
            -1.0,
        ),
        (
            LegId::AL,
            [
                [0.250, 0.000, 0.051],
                [0.203, 0.195, 0.051],
                [0.203, 0.230, -0.009],
                [0.203, 0.344, -0.009],
                [0.203, 0.458, -0.009],
            ],
            [0.203, 0.631, -0.009],
            1.0,
        ),
        (
            LegId::BL,
            [
                [0.000, 0.000, 0.051],
                [-0.047, 0.195, 0.051],
                [-0.047, 0.230, -0.009],
                [-0.047, 0.344, -0.009],
                [-0.047, 0.458, -0.009],
            ],
            [-0.047, 0.631, -0.009],
            1.0,
        ),
    ];
    for (id, origins, tip, side) in cases {
        let f = m.leg(id).link_frames(&[0.0; 5]);
        for (i, o) in origins.iter().enumerate() {
            let got = f[i].translation.vector;
            assert!((got - Vector3::from(*o)).amax() < 6e-4, "{id} joint {}: {got:?}", i + 1);
        }
        assert!((f[5].translation.vector - Vector3::from(tip)).amax() < 6e-4, "{id} tip");
        // Axes: coxa lateral (outward), coxat vertical, the three pitch joints along -+x.
        let axis = |i: usize| f[i].rotation * Vector3::z();
        assert!((axis(0) - Vector3::new(0.0, side, 0.0)).amax() < 1e-3);
        assert!((axis(1) - Vector3::z()).amax() < 1e-3);
        for i in 2..5 {
            assert!((axis(i) - Vector3::new(side, 0.0, 0.0)).amax() < 1e-3, "{id} axis {i}");
        }
    }
}

#[test]
fn fk_ik_round_trip_position_only_within_a_micrometre() {
    let m = RobotModel::bullet();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let opts = IkOptions::default();
    for leg in m.legs() {
        for _ in 0..300 {
            let q = random_q(leg, &mut rng);
            let target = TipTarget::position(leg.fk(&q).translation.vector);
            let sol = leg.ik(&target, &leg.stance_joints(), &opts).unwrap();
            let reached = leg.fk(&sol.q).translation.vector;
            assert!(leg.within_limits(&sol.q));
            assert!(sol.reachable, "{} q={q:?} residual {}", leg.id, sol.position_residual);
            assert!((reached - target.position).norm() < 1e-6, "{} q={q:?}", leg.id);
        }
    }
}

#[test]
fn fk_ik_round_trip_with_tip_axis_within_a_micrometre() {
    let m = RobotModel::bullet();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let opts = IkOptions::default();
    let mut failures = Vec::new();
    let mut total = 0;
    for leg in m.legs() {
        for _ in 0..300 {
            let q = random_q(leg, &mut rng);
            let tip = leg.fk(&q);
            let target = TipTarget {
                position: tip.translation.vector,
                orientation: OrientationTarget::TipAxis(tip.rotation * Vector3::x()),
            };
            let sol = leg.ik(&target, &leg.stance_joints(), &opts).unwrap();
            total += 1;
            assert!(leg.within_limits(&sol.q));
            let got = leg.fk(&sol.q);
            assert!((sol.tip.to_homogeneous() - got.to_homogeneous()).amax() < 1e-12, "the solution's tip is fk(q)");
            assert_eq!(sol.chain, leg.chain(&sol.q), "the solution's chain is the chain at q");
            if !sol.reachable || (got.translation.vector - target.position).norm() >= 1e-6 {
                failures.push((leg.id, q, sol.position_residual));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {total} reachable poses not found: {:?}",
        failures.len(),
        &failures[..failures.len().min(5)]
    );
}

#[test]
fn full_orientation_is_met_where_the_joints_allow() {
    let m = RobotModel::bullet();
    let leg = m.leg(LegId::AR);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..50 {
        let q = random_q(leg, &mut rng);
        let tip = leg.fk(&q);
        let target = TipTarget { position: tip.translation.vector, orientation: OrientationTarget::Full(tip.rotation) };
        // Seed near the answer: the full 6-D target is reachable by construction.
        let seed: [f64; 5] = std::array::from_fn(|i| leg.limits[i].clamp(q[i] + 0.05));
        let sol = leg.ik(&target, &seed, &IkOptions::default()).unwrap();
        assert!(sol.reachable, "q={q:?} {sol:?}");
        assert!(sol.orientation_residual < 1e-6);
    }
}

#[test]
fn jacobian_matches_finite_differences() {
    let m = RobotModel::bullet();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let h = 1e-6;
    for leg in m.legs() {
        for _ in 0..50 {
            let q = random_q(leg, &mut rng);
            let j = leg.jacobian(&q);
            for i in 0..5 {
                let mut qp = q;
                let mut qm = q;
                qp[i] += h;
                qm[i] -= h;
                let (tp, tm) = (leg.fk(&qp), leg.fk(&qm));
                let dv = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                let dw = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                for r in 0..3 {
                    assert!((j[(r, i)] - dv[r]).abs() < 1e-6, "{} col {i} row {r}", leg.id);
                    assert!((j[(r + 3, i)] - dw[r]).abs() < 1e-6, "{} col {i} row {}", leg.id, r + 3);
                }
            }
        }
    }
}

/// Virtual work: the holding torque is the gradient of the potential of gravity and of the
/// tip force, V(q) = -sum m_k g.c_k(q) - F.p_tip(q).
#[test]
fn static_torques_are_the_gradient_of_the_potential() {
    let m = RobotModel::bullet();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let h = 1e-6;
    for leg in m.legs() {
        for _ in 0..30 {
            let q = random_q(leg, &mut rng);
            let force = Vector3::new(
                rng.random_range(-20.0..20.0),
                rng.random_range(-20.0..20.0),
                rng.random_range(-20.0..20.0),
            );
            let potential = |q: &[f64; 5]| {
                let c = leg.link_centres(q);
                let mut v = -force.dot(&leg.fk(q).translation.vector);
                for k in 0..5 {
                    v -= leg.link_masses[k] * GRAVITY.dot(&c[k].coords);
                }
                v
            };
            let tau = leg.static_torques(&q, force, GRAVITY);
            for i in 0..5 {
                let mut qp = q;
                let mut qm = q;
                qp[i] += h;
                qm[i] -= h;
                let grad = (potential(&qp) - potential(&qm)) / (2.0 * h);
                assert!((tau[i] - grad).abs() < 1e-5, "{} joint {i}: {} vs {grad}", leg.id, tau[i]);
            }
            // And the tip-force part is exactly -J^T F.
            let j = leg.jacobian(&q);
            let only_force = leg.static_torques(&q, force, Vector3::zeros());
            for i in 0..5 {
                let jtf: f64 = (0..3).map(|r| j[(r, i)] * force[r]).sum();
                assert!((only_force[i] + jtf).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn unreachable_target_clamps_to_the_nearest_pose_and_says_so() {
    let m = RobotModel::bullet();
    let leg = m.leg(LegId::AR);
    // Straight out along the leg's mount, 0.4 m beyond its ~0.63 m span.
    let target = TipTarget::position(Vector3::new(0.25, -1.2, 0.0));
    let sol = leg.ik(&target, &leg.stance_joints(), &IkOptions::default()).unwrap();
    assert!(!sol.reachable && sol.clamped);
    assert!(leg.within_limits(&sol.q));
    assert!(sol.position_residual > 0.4 && sol.position_residual < 0.75, "{}", sol.position_residual);
    let reached = leg.fk(&sol.q).translation.vector;
    assert!((reached - target.position).norm() - sol.position_residual < 1e-9);
    match sol.require_reachable(leg, &target) {
        Err(KinematicsError::Unreachable { leg: LegId::AR, residual, .. }) => assert!(residual > 0.4),
        other => panic!("expected Unreachable, got {other:?}"),
    }
}

#[test]
fn nan_targets_seeds_and_options_are_typed_errors() {
    let m = RobotModel::bullet();
    let leg = m.leg(LegId::BL);
    let seed = leg.stance_joints();
    let opts = IkOptions::default();
    let nan = TipTarget::position(Vector3::new(f64::NAN, 0.0, 0.0));
    assert!(matches!(leg.ik(&nan, &seed, &opts), Err(KinematicsError::NonFiniteTarget(_))));
    let inf = TipTarget::position(Vector3::new(0.0, f64::INFINITY, 0.0));
    assert!(matches!(leg.ik(&inf, &seed, &opts), Err(KinematicsError::NonFiniteTarget(_))));
    let ok = TipTarget::position(leg.stance_tip);
    assert!(matches!(leg.ik(&ok, &[f64::NAN; 5], &opts), Err(KinematicsError::NonFiniteJoints(_))));
    let zero_axis = TipTarget { position: leg.stance_tip, orientation: OrientationTarget::TipAxis(Vector3::zeros()) };
    assert!(matches!(leg.ik(&zero_axis, &seed, &opts), Err(KinematicsError::BadOrientationTarget)));
    let bad_q = TipTarget {
        position: leg.stance_tip,
        orientation: OrientationTarget::Full(UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
            f64::NAN,
            0.0,
            0.0,
            0.0,
        ))),
    };
    assert!(matches!(leg.ik(&bad_q, &seed, &opts), Err(KinematicsError::BadOrientationTarget)));
    let bad_opts = IkOptions { damping: -1.0, ..opts };
    assert!(matches!(leg.ik(&ok, &seed, &bad_opts), Err(KinematicsError::BadOptions(_))));
    for f in [0.0, -0.5, 1.5, f64::NAN] {
        let bad_opts = IkOptions { finish_fraction: f, ..opts };
        assert!(matches!(leg.ik(&ok, &seed, &bad_opts), Err(KinematicsError::BadOptions(_))), "finish_fraction {f}");
    }
}

#[test]
fn a_coarser_finish_still_reaches_within_the_tolerance() {
    let m = RobotModel::bullet();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let opts = IkOptions {
        finish_fraction: 1.0,
        position_tolerance: 1e-4,
        orientation_tolerance: 1e-3,
        ..IkOptions::default()
    };
    for leg in m.legs() {
        for _ in 0..100 {
            let q = random_q(leg, &mut rng);
            let tip = leg.fk(&q);
            let target = TipTarget {
                position: tip.translation.vector,
                orientation: OrientationTarget::TipAxis(tip.rotation * Vector3::x()),
            };
            let sol = leg.ik(&target, &leg.stance_joints(), &opts).unwrap();
            if sol.reachable {
                let got = leg.fk(&sol.q);
                assert!((got.translation.vector - target.position).norm() <= 1e-4);
                assert!(sol.orientation_residual <= 1e-3);
            }
        }
    }
}

#[test]
fn motor_model_is_the_mx106_linear_model() {
    let m = RobotModel::bullet();
    let motor = &m.motor;
    assert_eq!(motor.model, "MX-106(2.0)");
    assert!((motor.kt_nm_per_a - 8.4 / 5.2).abs() < 1e-12);
    // Stall torque draws the stall current.
    assert!((motor.effort_ma(8.4) - 5200.0).abs() < 1e-9);
    assert!((motor.effort_ma(-1.0) + 1000.0 / motor.kt_nm_per_a).abs() < 1e-9);
    assert!((motor.torque_nm(motor.effort_ma(2.345)) - 2.345).abs() < 1e-12);
    assert_eq!(motor.overload_threshold_ma, 3200.0);
    assert_eq!(motor.shutdown_ma, 3500.0);
    assert!((motor.overload_torque_nm() - 3.2 * 8.4 / 5.2).abs() < 1e-12);
}

#[test]
fn camera_mount_is_the_documented_choice() {
    let m = RobotModel::bullet();
    let expected = legi_core::Pose::camera_pitched_down([0.15, 0.0, 0.0], 40f64.to_radians());
    assert_eq!(m.camera_mount.translation, [0.15, 0.0, 0.0]);
    let dot: f64 = m.camera_mount.rotation.iter().zip(expected.rotation.iter()).map(|(a, b)| a * b).sum();
    assert!((dot.abs() - 1.0).abs() < 1e-12);
}

#[test]
fn total_mass_matches_the_source_sum() {
    // 6.0 + 6 * (0.2 + 0.2 + 0.2 + 0.4 + 0.152 + 0.076035), as the data README derives.
    assert!((RobotModel::bullet().total_mass() - 13.36821).abs() < 1e-9);
}

#[test]
fn ik_from_a_chain_is_ik_from_its_joints() {
    let m = RobotModel::bullet();
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    // As a planner sets it up (warm starts, stall exit), and with restarts.
    let planner = IkOptions {
        max_iterations: 40,
        restarts: false,
        min_damping: 0.01,
        stall_fraction: 1e-3,
        finish_fraction: 0.1,
        position_tolerance: 1e-4,
        orientation_tolerance: 1e-3,
        ..IkOptions::default()
    };
    // Restarts on a clamped target run every start: fewer of those.
    for (opts, n) in [(planner, 40), (IkOptions { max_iterations: 60, ..IkOptions::default() }, 4)] {
        for leg in m.legs() {
            for k in 0..n {
                let seed = random_q(leg, &mut rng);
                // Reachable tips, and tips 0.3 m further out (clamped).
                let tip = leg.fk(&random_q(leg, &mut rng));
                let out = if k % 2 == 0 { Vector3::zeros() } else { Vector3::new(0.3, 0.0, 0.0) };
                let target = TipTarget::pointing_down(tip.translation.vector + out);
                let want = leg.ik(&target, &seed, &opts).unwrap();
                assert_eq!(leg.ik_from_chain(&target, &leg.chain(&seed), &opts).unwrap(), want);
                // Another leg's chain, or one off the joint box, is not used as the start.
                let other = m.leg(if leg.id == LegId::AL { LegId::AR } else { LegId::AL });
                let from_other = leg.ik_from_chain(&target, &other.chain(&seed), &opts).unwrap();
                assert_eq!(from_other, leg.ik(&target, &other.chain(&seed).joints(), &opts).unwrap());
                let off: [f64; 5] = std::array::from_fn(|i| seed[i] + 10.0);
                assert_eq!(
                    leg.ik_from_chain(&target, &leg.chain(&off), &opts).unwrap(),
                    leg.ik(&target, &off, &opts).unwrap()
                );
            }
        }
    }
}

#[test]
fn warm_started_runs_match_ik_from_the_last_solution() {
    let m = RobotModel::bullet();
    let mut rng = ChaCha8Rng::seed_from_u64(47);
    let opts = IkOptions {
        max_iterations: 40,
        restarts: false,
        min_damping: 0.01,
        stall_fraction: 1e-3,
        finish_fraction: 0.1,
        position_tolerance: 1e-4,
        orientation_tolerance: 1e-3,
        ..IkOptions::default()
    };
    for leg in m.legs() {
        let mut warm = IkWarm::new(leg, &leg.stance_joints());
        let mut q = leg.stance_joints();
        let from = leg.stance_tip;
        // A straight run out of reach and back, every other solve with an explicit seed.
        for k in 0..120 {
            let f = (k as f64 / 60.0).min(2.0 - k as f64 / 60.0);
            let target = TipTarget::pointing_down(from + Vector3::new(0.5 * f, 0.1 * f, 0.05 * f));
            let seed: Option<[f64; 5]> =
                (k % 2 == 1).then(|| std::array::from_fn(|i| q[i] + 0.01 * (rng.random::<f64>() - 0.5)));
            let want = leg.ik(&target, seed.as_ref().unwrap_or(&q), &opts).unwrap();
            let got = leg.ik_warm(&target, seed.as_ref(), &mut warm, &opts).unwrap();
            assert_eq!(
                (got.q, got.clamped, got.iterations),
                (want.q, want.clamped, want.iterations),
                "{} step {k}",
                leg.id
            );
            assert_eq!(
                (got.position_residual, got.orientation_residual),
                (want.position_residual, want.orientation_residual)
            );
            assert_eq!(*warm.chain(), want.chain, "the chain in `warm` is the solution's");
            q = got.q;
            if k % 7 == 3 {
                // A caller moving the start (a scaled-down step).
                q = std::array::from_fn(|i| q[i] * 0.999);
                warm.set(leg, &q);
            }
        }
    }
}
