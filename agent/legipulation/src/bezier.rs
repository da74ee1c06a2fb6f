//! Bezier curves of any order (Section 2.2, equations 1-2) and curves through desired points:
//! the paper's modified control points (equations 3-5) and an exact solve.

use nalgebra::{DMatrix, DVector, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why a Bezier curve cannot be built or fitted through its desired points.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CurveError {
    /// No control points.
    #[error("a Bezier curve needs at least one control point")]
    Empty,
    /// The point at this index has a NaN or infinite coordinate.
    #[error("control or desired point {0} is not finite")]
    NonFinite(usize),
    /// The number of desired points does not match the curve's order (one per inner control
    /// point).
    #[error("curve order {order} needs {expected} desired points, got {got}")]
    DesiredCount {
        /// The curve's order.
        order: usize,
        /// Desired points it needs.
        expected: usize,
        /// Desired points given.
        got: usize,
    },
    /// A desired point's curve parameter is not strictly inside (0, 1).
    #[error("desired point parameter t = {0} must lie strictly between 0 and 1")]
    BadParameter(f64),
    /// The paper's modified control points asked for a curve that is not quadratic or cubic.
    #[error("the paper's modified control points are defined for quadratic and cubic curves only, not order {0}")]
    PaperOrder(usize),
    /// The exact fit has no unique solution.
    #[error("desired points cannot all be met (parameters repeat or the system is singular)")]
    Singular,
}

/// How the inner control points relate to the desired points a segment lists.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ThroughMethod {
    /// Lu, Tam, Kottege, equations 3 (quadratic) and 4 then 5 (cubic): exact for the
    /// quadratic, approximate for the cubic (equation 5 uses the already-modified P1, so the
    /// curve misses the first desired point).
    Paper,
    /// Solve the Bernstein system so the curve passes through every desired point at its
    /// parameter.
    Exact,
    /// The listed points are the control points themselves.
    None,
}

/// A Bezier curve in 3-D of order `points.len() - 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct Bezier {
    points: Vec<Vector3<f64>>,
}

/// The Bernstein basis polynomial b_{i,n}(t) = C(n, i) t^i (1-t)^(n-i).
pub fn bernstein(n: usize, i: usize, t: f64) -> f64 {
    if i > n {
        return 0.0;
    }
    let mut c = 1.0;
    for k in 0..i {
        c *= (n - k) as f64 / (k + 1) as f64;
    }
    c * t.powi(i as i32) * (1.0 - t).powi((n - i) as i32)
}

impl Bezier {
    /// A curve through control points P0..Pn (m); at least one, all finite.
    pub fn new(points: Vec<Vector3<f64>>) -> Result<Self, CurveError> {
        if points.is_empty() {
            return Err(CurveError::Empty);
        }
        if let Some(i) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(CurveError::NonFinite(i));
        }
        Ok(Self { points })
    }

    /// Equation 1: s^2 P0 + 2ts P1 + t^2 P2.
    pub fn quadratic(p0: Vector3<f64>, p1: Vector3<f64>, p2: Vector3<f64>) -> Self {
        Self { points: vec![p0, p1, p2] }
    }

    /// Equation 2: s^3 P0 + 3ts^2 P1 + 3st^2 P2 + t^3 P3.
    pub fn cubic(p0: Vector3<f64>, p1: Vector3<f64>, p2: Vector3<f64>, p3: Vector3<f64>) -> Self {
        Self { points: vec![p0, p1, p2, p3] }
    }

    /// The curve's order n: control points less one.
    pub fn order(&self) -> usize {
        self.points.len() - 1
    }

    /// The control points P0..Pn.
    pub fn points(&self) -> &[Vector3<f64>] {
        &self.points
    }

    /// P0, where the curve starts (t = 0).
    pub fn start(&self) -> Vector3<f64> {
        self.points[0]
    }

    /// Pn, where the curve ends (t = 1).
    pub fn end(&self) -> Vector3<f64> {
        self.points[self.points.len() - 1]
    }

    /// Position at `t` in [0, 1] (clamped) by de Casteljau's algorithm, which is stable for
    /// any order.
    pub fn eval(&self, t: f64) -> Vector3<f64> {
        let t = t.clamp(0.0, 1.0);
        // de Casteljau needs a scratch copy; the curves here are short, so it stays on the
        // stack when it fits (this runs once per control tick of every plan).
        const STACK: usize = 8;
        let n = self.points.len();
        if n <= STACK {
            let mut a = [Vector3::zeros(); STACK];
            a[..n].copy_from_slice(&self.points);
            de_casteljau(&mut a[..n], t)
        } else {
            de_casteljau(&mut self.points.clone(), t)
        }
    }

    /// Position at `t` summed over the Bernstein basis (the paper's form; for checks).
    pub fn eval_bernstein(&self, t: f64) -> Vector3<f64> {
        let n = self.order();
        self.points.iter().enumerate().map(|(i, p)| p * bernstein(n, i, t)).sum()
    }

    /// The hodograph dB/dt, a curve of one order less (a constant zero for order 0).
    pub fn derivative(&self) -> Bezier {
        let n = self.order();
        if n == 0 {
            return Bezier { points: vec![Vector3::zeros()] };
        }
        let points = self.points.windows(2).map(|w| (w[1] - w[0]) * n as f64).collect();
        Bezier { points }
    }

    /// dB/dt at `t`.
    pub fn velocity(&self, t: f64) -> Vector3<f64> {
        self.derivative().eval(t)
    }

    /// Length, m, by `chords` straight pieces (converges from below).
    pub fn arc_length(&self, chords: usize) -> f64 {
        let chords = chords.max(1);
        let mut prev = self.start();
        let mut len = 0.0;
        for k in 1..=chords {
            let p = self.eval(k as f64 / chords as f64);
            len += (p - prev).norm();
            prev = p;
        }
        len
    }

    /// A curve of order `desired.len() + 1` from `start` to `end` that relates to the desired
    /// points (each with its parameter t) by `method`.
    pub fn through(
        method: ThroughMethod,
        start: Vector3<f64>,
        desired: &[(Vector3<f64>, f64)],
        end: Vector3<f64>,
    ) -> Result<Bezier, CurveError> {
        let order = desired.len() + 1;
        for (i, p) in
            std::iter::once(&start).chain(desired.iter().map(|(p, _)| p)).chain(std::iter::once(&end)).enumerate()
        {
            if !p.iter().all(|v| v.is_finite()) {
                return Err(CurveError::NonFinite(i));
            }
        }
        if method != ThroughMethod::None {
            for &(_, t) in desired {
                if !(t > 0.0 && t < 1.0) {
                    return Err(CurveError::BadParameter(t));
                }
            }
        }
        let mut points = Vec::with_capacity(order + 1);
        points.push(start);
        match method {
            ThroughMethod::None => points.extend(desired.iter().map(|(p, _)| *p)),
            ThroughMethod::Paper => points.extend(paper_points(start, desired, end)?),
            ThroughMethod::Exact => points.extend(exact_points(start, desired, end)?),
        }
        points.push(end);
        Ok(Bezier { points })
    }

    /// As [`Bezier::through`], with P1 fixed in advance (to continue the previous segment's
    /// velocity); the desired points then set P2 onwards, so the order is
    /// `desired.len() + 2`. The paper's equation 5 is exactly this case for a cubic.
    pub fn through_with_p1(
        method: ThroughMethod,
        start: Vector3<f64>,
        p1: Vector3<f64>,
        desired: &[(Vector3<f64>, f64)],
        end: Vector3<f64>,
    ) -> Result<Bezier, CurveError> {
        if !p1.iter().all(|v| v.is_finite()) {
            return Err(CurveError::NonFinite(1));
        }
        let n = desired.len() + 2;
        for (i, (p, t)) in desired.iter().enumerate() {
            if !p.iter().all(|v| v.is_finite()) {
                return Err(CurveError::NonFinite(i + 2));
            }
            if method != ThroughMethod::None && !(*t > 0.0 && *t < 1.0) {
                return Err(CurveError::BadParameter(*t));
            }
        }
        if !start.iter().chain(end.iter()).all(|v| v.is_finite()) {
            return Err(CurveError::NonFinite(0));
        }
        let mut points = vec![start, p1];
        match method {
            ThroughMethod::None => points.extend(desired.iter().map(|(p, _)| *p)),
            ThroughMethod::Paper => match desired {
                [] => {}
                [(b2, t)] => {
                    let (t, s) = (*t, 1.0 - t);
                    points
                        .push((b2 - start * s.powi(3) - p1 * (3.0 * t * s * s) - end * t.powi(3)) / (3.0 * s * t * t));
                }
                _ => return Err(CurveError::PaperOrder(n)),
            },
            ThroughMethod::Exact => points.extend(exact_points_fixed(start, &[p1], desired, end)?),
        }
        points.push(end);
        Ok(Bezier { points })
    }

    /// Distance from the curve at each desired point's parameter to that point, m.
    pub fn residuals(&self, desired: &[(Vector3<f64>, f64)]) -> Vec<f64> {
        desired.iter().map(|(p, t)| (self.eval(*t) - p).norm()).collect()
    }
}

/// Equations 3, 4 and 5: the modified inner control points.
fn paper_points(
    p0: Vector3<f64>,
    desired: &[(Vector3<f64>, f64)],
    pn: Vector3<f64>,
) -> Result<Vec<Vector3<f64>>, CurveError> {
    match desired {
        [] => Ok(Vec::new()),
        [(b, t)] => {
            // Equation 3: P1 = (B(t) - s^2 P0 - t^2 P2) / (2ts).
            let (t, s) = (*t, 1.0 - t);
            Ok(vec![(b - p0 * (s * s) - pn * (t * t)) / (2.0 * t * s)])
        }
        [(b1, t1), (b2, t2)] => {
            // Equation 4 takes the original P2 (the second desired point) ...
            let (t, s) = (*t1, 1.0 - t1);
            let p2 = *b2;
            let p1_hat = (b1 - p0 * s.powi(3) - p2 * (3.0 * s * t * t) - pn * t.powi(3)) / (3.0 * t * s * s);
            // ... and equation 5 the modified P1.
            let (t, s) = (*t2, 1.0 - t2);
            let p2_hat = (b2 - p0 * s.powi(3) - p1_hat * (3.0 * t * s * s) - pn * t.powi(3)) / (3.0 * s * t * t);
            Ok(vec![p1_hat, p2_hat])
        }
        _ => Err(CurveError::PaperOrder(desired.len() + 1)),
    }
}

/// Inner control points that make B(t_k) = D_k for every desired point exactly.
fn exact_points(
    p0: Vector3<f64>,
    desired: &[(Vector3<f64>, f64)],
    pn: Vector3<f64>,
) -> Result<Vec<Vector3<f64>>, CurveError> {
    exact_points_fixed(p0, &[], desired, pn)
}

/// The same with the first inner points already fixed: solves for the rest.
fn exact_points_fixed(
    p0: Vector3<f64>,
    fixed: &[Vector3<f64>],
    desired: &[(Vector3<f64>, f64)],
    pn: Vector3<f64>,
) -> Result<Vec<Vector3<f64>>, CurveError> {
    let m = desired.len();
    if m == 0 {
        return Ok(Vec::new());
    }
    let f = fixed.len();
    let n = m + f + 1;
    let a = DMatrix::from_fn(m, m, |k, j| bernstein(n, f + j + 1, desired[k].1));
    let lu = a.lu();
    let mut out = vec![Vector3::zeros(); m];
    for axis in 0..3 {
        let rhs = DVector::from_fn(m, |k, _| {
            let (d, t) = desired[k];
            let known: f64 = fixed.iter().enumerate().map(|(j, p)| bernstein(n, j + 1, t) * p[axis]).sum();
            d[axis] - bernstein(n, 0, t) * p0[axis] - bernstein(n, n, t) * pn[axis] - known
        });
        let x = lu.solve(&rhs).ok_or(CurveError::Singular)?;
        if !x.iter().all(|v| v.is_finite()) {
            return Err(CurveError::Singular);
        }
        for j in 0..m {
            out[j][axis] = x[j];
        }
    }
    // An ill-conditioned system (parameters nearly equal) can "solve" without meeting the
    // points; say so rather than return a curve that misses them.
    let curve = Bezier {
        points: std::iter::once(p0)
            .chain(fixed.iter().copied())
            .chain(out.iter().copied())
            .chain(std::iter::once(pn))
            .collect(),
    };
    let scale = 1.0 + desired.iter().map(|(d, _)| d.norm()).fold(p0.norm().max(pn.norm()), f64::max);
    if curve.residuals(desired).iter().any(|r| r.is_nan() || *r > 1e-9 * scale) {
        return Err(CurveError::Singular);
    }
    Ok(out)
}

/// de Casteljau in place: the point at `t` of the curve with these control points.
fn de_casteljau(pts: &mut [Vector3<f64>], t: f64) -> Vector3<f64> {
    let n = pts.len();
    for r in 1..n {
        for i in 0..n - r {
            pts[i] = pts[i] * (1.0 - t) + pts[i + 1] * t;
        }
    }
    pts.first().copied().unwrap_or_else(Vector3::zeros)
}
