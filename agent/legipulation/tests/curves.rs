//! Bezier curves, the paper's modified control points and the exact through-points fit.

use legi_legipulation::{bernstein, Bezier, CurveError, ThroughMethod};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rp(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5))
}

#[test]
fn curves_pass_through_their_end_points() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for order in 1..=7 {
        let pts: Vec<_> = (0..=order).map(|_| rp(&mut rng)).collect();
        let c = Bezier::new(pts.clone()).unwrap();
        assert_eq!(c.order(), order);
        assert!((c.eval(0.0) - pts[0]).norm() < 1e-15);
        assert!((c.eval(1.0) - pts[order]).norm() < 1e-15);
    }
}

#[test]
fn de_casteljau_matches_the_bernstein_form_and_the_paper_equations() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (p0, p1, p2, p3) = (rp(&mut rng), rp(&mut rng), rp(&mut rng), rp(&mut rng));
    let q = Bezier::quadratic(p0, p1, p2);
    let c = Bezier::cubic(p0, p1, p2, p3);
    for k in 0..=20 {
        let t = k as f64 / 20.0;
        let s = 1.0 - t;
        // Equations 1 and 2 as printed.
        let eq1 = p0 * (s * s) + p1 * (2.0 * t * s) + p2 * (t * t);
        let eq2 = p0 * s.powi(3) + p1 * (3.0 * t * s * s) + p2 * (3.0 * s * t * t) + p3 * t.powi(3);
        assert!((q.eval(t) - eq1).norm() < 1e-14);
        assert!((c.eval(t) - eq2).norm() < 1e-14);
        assert!((c.eval(t) - c.eval_bernstein(t)).norm() < 1e-14);
    }
    // The basis sums to one.
    for n in 0..8 {
        let sum: f64 = (0..=n).map(|i| bernstein(n, i, 0.37)).sum();
        assert!((sum - 1.0).abs() < 1e-14);
    }
}

#[test]
fn derivative_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for order in 1..=6 {
        let c = Bezier::new((0..=order).map(|_| rp(&mut rng)).collect()).unwrap();
        for k in 1..10 {
            let t = k as f64 / 10.0;
            let h = 1e-6;
            let fd = (c.eval(t + h) - c.eval(t - h)) / (2.0 * h);
            assert!((c.velocity(t) - fd).norm() < 1e-7, "order {order} t {t}");
        }
    }
}

#[test]
fn paper_quadratic_is_exact_and_paper_cubic_is_approximate_but_bounded() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut worst_cubic: f64 = 0.0;
    let mut mean_cubic = 0.0;
    let trials = 500;
    for _ in 0..trials {
        let (p0, d, p2) = (rp(&mut rng), rp(&mut rng), rp(&mut rng));
        let q = Bezier::through(ThroughMethod::Paper, p0, &[(d, 0.5)], p2).unwrap();
        assert!(q.residuals(&[(d, 0.5)])[0] < 1e-9, "equation 3 passes through its desired point");

        let (p0, d1, d2, p3) = (rp(&mut rng), rp(&mut rng), rp(&mut rng), rp(&mut rng));
        let desired = [(d1, 1.0 / 3.0), (d2, 2.0 / 3.0)];
        let paper = Bezier::through(ThroughMethod::Paper, p0, &desired, p3).unwrap();
        let r = paper.residuals(&desired);
        // Equation 5 solves for P2 with the modified P1, so the second point is met ...
        assert!(r[1] < 1e-9, "{r:?}");
        // ... and the first is missed by the change to P2 (3 s t^2 |P2 - P2_hat| at t1).
        let p2_hat = paper.points()[2];
        let t = 1.0 / 3.0f64;
        let predicted = 3.0 * (1.0 - t) * t * t * (p2_hat - d2).norm();
        assert!((r[0] - predicted).abs() < 1e-9, "{} vs {predicted}", r[0]);
        let span = (d1 - p0).norm() + (d2 - d1).norm() + (p3 - d2).norm();
        // Bounded: never more than the control polygon through the desired points.
        assert!(r[0] <= span, "{} > {span}", r[0]);
        worst_cubic = worst_cubic.max(r[0] / span);
        mean_cubic += r[0] / span / trials as f64;

        let exact = Bezier::through(ThroughMethod::Exact, p0, &desired, p3).unwrap();
        assert!(exact.residuals(&desired).iter().all(|r| *r < 1e-9));
    }
    println!("paper cubic residual at the first desired point, relative to the path length: mean {mean_cubic:.3}, worst {worst_cubic:.3}");
    assert!(mean_cubic > 0.01, "the paper's cubic method is only approximate");
}

#[test]
fn exact_method_meets_every_desired_point_for_any_order() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for order in 2..=7 {
        for _ in 0..50 {
            let m = order - 1;
            let desired: Vec<_> = (1..=m).map(|i| (rp(&mut rng), i as f64 / order as f64)).collect();
            let (a, b) = (rp(&mut rng), rp(&mut rng));
            let c = Bezier::through(ThroughMethod::Exact, a, &desired, b).unwrap();
            assert_eq!(c.order(), order);
            let worst = c.residuals(&desired).into_iter().fold(0.0, f64::max);
            assert!(worst < 1e-9, "order {order}: {worst}");
            assert!((c.eval(0.0) - a).norm() < 1e-15 && (c.eval(1.0) - b).norm() < 1e-15);
        }
    }
}

#[test]
fn a_fixed_first_control_point_keeps_the_start_velocity_and_fits_the_rest() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (a, p1, d2, d3, b) = (rp(&mut rng), rp(&mut rng), rp(&mut rng), rp(&mut rng), rp(&mut rng));
    let desired = [(d2, 0.4), (d3, 0.7)];
    let c = Bezier::through_with_p1(ThroughMethod::Exact, a, p1, &desired, b).unwrap();
    assert_eq!(c.order(), 4);
    assert!((c.velocity(0.0) - (p1 - a) * 4.0).norm() < 1e-12);
    assert!(c.residuals(&desired).iter().all(|r| *r < 1e-9));
    // The paper's equation 5 is this case for a cubic.
    let c = Bezier::through_with_p1(ThroughMethod::Paper, a, p1, &[(d2, 2.0 / 3.0)], b).unwrap();
    assert!(c.residuals(&[(d2, 2.0 / 3.0)])[0] < 1e-9);
}

#[test]
fn bad_curve_input_is_a_typed_error() {
    let z = Vector3::zeros();
    let x = Vector3::x();
    assert_eq!(Bezier::new(vec![]), Err(CurveError::Empty));
    assert_eq!(Bezier::new(vec![z, Vector3::new(f64::NAN, 0.0, 0.0)]), Err(CurveError::NonFinite(1)));
    assert_eq!(Bezier::through(ThroughMethod::Exact, z, &[(x, 0.0)], x), Err(CurveError::BadParameter(0.0)));
    assert_eq!(Bezier::through(ThroughMethod::Paper, z, &[(x, 1.0)], x), Err(CurveError::BadParameter(1.0)));
    assert_eq!(
        Bezier::through(ThroughMethod::Paper, z, &[(x, 0.25), (x, 0.5), (x, 0.75)], x),
        Err(CurveError::PaperOrder(4))
    );
    assert_eq!(Bezier::through(ThroughMethod::Exact, z, &[(x, 0.5), (-x, 0.5)], x), Err(CurveError::Singular));
    assert!(matches!(
        Bezier::through(ThroughMethod::Exact, z, &[(x * f64::INFINITY, 0.5)], x),
        Err(CurveError::NonFinite(1))
    ));
}

#[test]
fn arc_length_of_a_straight_curve_is_its_length() {
    let c = Bezier::cubic(Vector3::zeros(), Vector3::x() / 3.0, Vector3::x() * 2.0 / 3.0, Vector3::x());
    assert!((c.arc_length(64) - 1.0).abs() < 1e-12);
}
