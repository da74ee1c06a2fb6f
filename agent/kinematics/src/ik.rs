//! Inverse kinematics by damped least squares (as OpenSHC does), projected onto the joint
//! limits. A target out of reach converges to the nearest reachable tip (weighted least
//! squares of position and orientation error) and is reported as clamped, because the paper
//! follows the behaviour of a trajectory rather than stopping where it leaves the workspace.

use crate::chain::Chain;
use crate::error::KinematicsError;
use crate::leg::LegModel;
use legi_core::{LegId, JOINTS_PER_LEG};
use nalgebra::{Isometry3, Matrix3, Matrix6x5, Rotation3, UnitQuaternion, Vector3, Vector5, Vector6};

const N: usize = JOINTS_PER_LEG;

/// What the tip's orientation should be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OrientationTarget {
    /// Position only; the two (or more) spare joints stay near the seed.
    Free,
    /// The tip frame's x axis (the direction the tarsus points) along this vector, e.g.
    /// `-z` to keep the tip normal to the ground as the paper does. Two constraints, so with
    /// position it uses exactly the leg's five joints.
    TipAxis(Vector3<f64>),
    /// The full tip frame. Three constraints: with five joints it is met only where the
    /// geometry allows, otherwise in the least-squares sense.
    Full(UnitQuaternion<f64>),
}

/// A desired tip pose in base_link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipTarget {
    /// Tip position, base_link, m.
    pub position: Vector3<f64>,
    /// What the tip's orientation should be.
    pub orientation: OrientationTarget,
}

impl TipTarget {
    /// Tip at `position` (base_link, m), orientation free.
    pub fn position(position: Vector3<f64>) -> Self {
        Self { position, orientation: OrientationTarget::Free }
    }

    /// Tip at `position`, tarsus pointing straight down.
    pub fn pointing_down(position: Vector3<f64>) -> Self {
        Self { position, orientation: OrientationTarget::TipAxis(-Vector3::z()) }
    }
}

/// How [`LegModel::ik`] and its warm-started forms solve: iteration budget, damping schedule,
/// tolerances, stopping rules and restarts. The default counts a target reached within 1e-6 m
/// and 1e-6 rad and retries from other starting joints when the seed misses; a planner tunes it for
/// speed and smooth paths.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    /// Upper bound on iterations per start.
    pub max_iterations: usize,
    /// Damping lambda of the least-squares step (OpenSHC's DLS_COEFFICIENT is 0.02).
    pub damping: f64,
    /// Metres of position error one radian of orientation error weighs as.
    pub orientation_weight: f64,
    /// A solution within this position error (m) counts as reaching the target.
    pub position_tolerance: f64,
    /// ... and within this orientation error (rad).
    pub orientation_tolerance: f64,
    /// Smallest damping the adaptive schedule may fall to. Near zero solves to machine
    /// precision; a planner that wants smooth joint paths through singular poses (e.g.
    /// coxa and femur axes parallel) keeps it near `damping`.
    pub min_damping: f64,
    /// Stop early when an accepted step lowers the error by less than this fraction of it
    /// (the target is out of reach and the solver is creeping along the workspace edge).
    /// 0 disables it (solve to the end of `max_iterations`).
    pub stall_fraction: f64,
    /// Iterate until the residuals are within this fraction of the tolerances, in (0, 1]
    /// (default 0.01: a hundred times finer than "reached" asks). 1 stops as soon as the
    /// target counts as reached.
    pub finish_fraction: f64,
    /// Largest joint step per iteration, rad (keeps the linearisation honest).
    pub max_step: f64,
    /// If the seed does not reach the target, also start from the stance, the unpacked
    /// configuration and mid-range, and keep the best.
    pub restarts: bool,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            max_iterations: 500,
            damping: 0.02,
            min_damping: 1e-9,
            stall_fraction: 0.0,
            orientation_weight: 0.2,
            position_tolerance: 1e-6,
            orientation_tolerance: 1e-6,
            finish_fraction: 0.01,
            max_step: 0.3,
            restarts: true,
        }
    }
}

impl IkOptions {
    fn validate(&self) -> Result<(), KinematicsError> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if self.max_iterations == 0 {
            return Err(KinematicsError::BadOptions("max_iterations must be at least 1"));
        }
        if !positive(self.damping) {
            return Err(KinematicsError::BadOptions("damping must be finite and > 0"));
        }
        if !(self.stall_fraction.is_finite() && (0.0..1.0).contains(&self.stall_fraction)) {
            return Err(KinematicsError::BadOptions("stall_fraction must be in [0, 1)"));
        }
        if !(self.min_damping.is_finite() && self.min_damping >= 0.0) {
            return Err(KinematicsError::BadOptions("min_damping must be finite and >= 0"));
        }
        if !(self.orientation_weight.is_finite() && self.orientation_weight >= 0.0) {
            return Err(KinematicsError::BadOptions("orientation_weight must be finite and >= 0"));
        }
        if !positive(self.position_tolerance) || !positive(self.orientation_tolerance) {
            return Err(KinematicsError::BadOptions("tolerances must be finite and > 0"));
        }
        if !(self.finish_fraction.is_finite() && self.finish_fraction > 0.0 && self.finish_fraction <= 1.0) {
            return Err(KinematicsError::BadOptions("finish_fraction must be in (0, 1]"));
        }
        if !positive(self.max_step) {
            return Err(KinematicsError::BadOptions("max_step must be finite and > 0"));
        }
        Ok(())
    }
}

/// The joint angles the solver found for a target and how well they meet it (with the chain
/// and tip there). An unreachable target gives the nearest pose found, not an error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// Joint angles, always within the joint limits.
    pub q: [f64; N],
    /// Position residual <= position_tolerance and orientation residual <= its tolerance.
    pub reachable: bool,
    /// |target - fk(q)|, m.
    pub position_residual: f64,
    /// Angle between the desired and reached orientation (or tip axis), rad; 0 when free.
    pub orientation_residual: f64,
    /// The target was out of reach: `q` is the nearest reachable pose found instead.
    pub clamped: bool,
    /// Joints that ended on a limit.
    pub at_limit: [bool; N],
    /// The tip pose at `q` (as [`LegModel::fk`] gives it), which the solver has at hand.
    pub tip: Isometry3<f64>,
    /// The chain at `q` (as [`LegModel::chain`] gives it), likewise.
    pub chain: Chain,
    /// Iterations used (all starts).
    pub iterations: usize,
}

impl IkSolution {
    /// The solution without its chain and tip, as [`LegModel::ik_warm`] reports one.
    pub fn outcome(&self) -> IkOutcome {
        let IkSolution { q, reachable, position_residual, orientation_residual, clamped, at_limit, iterations, .. } =
            *self;
        IkOutcome { q, reachable, position_residual, orientation_residual, clamped, at_limit, iterations }
    }

    /// The solution if the target was reached, else a typed error.
    pub fn require_reachable(self, leg: &LegModel, target: &TipTarget) -> Result<Self, KinematicsError> {
        if self.reachable {
            Ok(self)
        } else {
            let p = target.position;
            Err(KinematicsError::Unreachable { leg: leg.id, target: [p.x, p.y, p.z], residual: self.position_residual })
        }
    }
}

/// Where a start begins: the chain at the (clamped) seed is already in this slot, or is to
/// be computed.
#[derive(Clone, Copy)]
enum Start {
    InSlot(usize),
    Compute,
}

/// What [`LegModel::ik_warm`] returns: an [`IkSolution`] without the tip and the chain, which
/// stay in the [`IkWarm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOutcome {
    /// Joint angles, rad, always within the joint limits.
    pub q: [f64; N],
    /// Both residuals are within the tolerances.
    pub reachable: bool,
    /// |target - tip|, m.
    pub position_residual: f64,
    /// Orientation (or tip-axis) error, rad; 0 when free.
    pub orientation_residual: f64,
    /// The target was out of reach: `q` is the nearest pose found instead.
    pub clamped: bool,
    /// Joints that ended on a limit.
    pub at_limit: [bool; N],
    /// Iterations used (all starts).
    pub iterations: usize,
}

impl IkOutcome {
    /// The full solution: this outcome with the chain it ended at and that chain's tip.
    pub fn with_chain(self, chain: &Chain) -> IkSolution {
        let IkOutcome { q, reachable, position_residual, orientation_residual, clamped, at_limit, iterations } = self;
        IkSolution {
            q,
            reachable,
            position_residual,
            orientation_residual,
            clamped,
            at_limit,
            iterations,
            tip: chain.tip_pose(),
            chain: *chain,
        }
    }
}

/// The solver's states for a run of warm-started solves ([`LegModel::ik_warm`]).
pub struct IkWarm {
    slots: [TaskState; 2],
    cur: usize,
}

impl IkWarm {
    /// Starting at joints `q` of `leg`.
    pub fn new(leg: &LegModel, q: &[f64; N]) -> Self {
        let mut w = IkWarm { slots: [TaskState::empty(leg.id), TaskState::empty(leg.id)], cur: 0 };
        w.set(leg, q);
        w
    }

    /// The chain at the last solution's joints (or those last set).
    pub fn chain(&self) -> &Chain {
        &self.slots[self.cur].chain
    }

    /// Move the start to joints `q` (e.g. where a caller scaled the last step down).
    pub fn set(&mut self, leg: &LegModel, q: &[f64; N]) {
        leg.chain_into(q, &mut self.slots[self.cur].chain);
    }
}

/// Where one start ended; its chain stays in the state slot `slot` of the solver's slots.
struct Attempt {
    q: [f64; N],
    pos_err: f64,
    ori_err: f64,
    iterations: usize,
    slot: usize,
}

/// One evaluation of the task at some joint angles.
struct TaskState {
    /// Weighted task error (position, then `orientation_weight` x rotation vector).
    err: Vector6<f64>,
    /// |position error| and |rotation vector|.
    pos_err: f64,
    ori_err: f64,
    chain: Chain,
}

impl TaskState {
    fn empty(leg: LegId) -> Self {
        TaskState { err: Vector6::zeros(), pos_err: 0.0, ori_err: 0.0, chain: Chain::empty(leg) }
    }

    /// The task error at the chain, for `target` with orientation weight `w`.
    fn evaluate(&mut self, target: &TipTarget, w: f64) {
        let e_p = target.position - self.chain.tip();
        let e_o = orientation_error(&self.chain.tip_rotation, &target.orientation);
        self.err = Vector6::new(e_p.x, e_p.y, e_p.z, w * e_o.x, w * e_o.y, w * e_o.z);
        // Square roots a rejected trial does not need, but which overlap with the rest here
        // rather than wait on the acceptance test (computing them there was slower).
        self.pos_err = e_p.norm();
        self.ori_err = e_o.norm();
    }

    /// The Jacobian matching `err` (weighted, projected). Formed only when a step is taken
    /// from this state: most states are a rejected trial or the last one.
    fn jacobian(&self, target: &TipTarget, w: f64) -> Matrix6x5<f64> {
        let mut jac: Matrix6x5<f64> = self.chain.jacobian();
        let ang =
            orientation_projection(&self.chain.tip_rotation, &target.orientation) * jac.fixed_view::<3, 5>(3, 0) * w;
        jac.fixed_view_mut::<3, 5>(3, 0).copy_from(&ang);
        jac
    }

    fn attempt(&self, q: [f64; N], iterations: usize, slot: usize) -> Attempt {
        Attempt { q, pos_err: self.pos_err, ori_err: self.ori_err, iterations, slot }
    }
}

impl Attempt {
    fn cost(&self, w: f64) -> f64 {
        self.pos_err * self.pos_err + (w * self.ori_err).powi(2)
    }
}

impl LegModel {
    /// Solve for joint angles that put the tip at `target`, starting from `seed`.
    /// Errors only on unusable input (non-finite target or seed, bad options); an
    /// unreachable target is an `Ok` with `reachable == false` and `clamped == true`.
    pub fn ik(&self, target: &TipTarget, seed: &[f64; N], opts: &IkOptions) -> Result<IkSolution, KinematicsError> {
        self.ik_seeded(target, seed, None, opts)
    }

    /// As [`LegModel::ik`] from the joints of `seed`, a chain already at hand (e.g. the
    /// previous solution's): the solver starts without running the forward kinematics at
    /// the seed. The same result as `ik(target, &seed.joints(), opts)`.
    pub fn ik_from_chain(
        &self,
        target: &TipTarget,
        seed: &Chain,
        opts: &IkOptions,
    ) -> Result<IkSolution, KinematicsError> {
        self.ik_seeded(target, &seed.q, Some(seed), opts)
    }

    fn ik_seeded(
        &self,
        target: &TipTarget,
        seed: &[f64; N],
        seed_chain: Option<&Chain>,
        opts: &IkOptions,
    ) -> Result<IkSolution, KinematicsError> {
        let target = self.checked(target, seed, opts)?;
        // The states live in these slots (moving whole chains about was a tenth of a plan's
        // time).
        let mut slots = [TaskState::empty(self.id), TaskState::empty(self.id)];
        let start = match seed_chain {
            // Only the chain at exactly these joints (a seed off the limits is clamped first).
            Some(c) if c.leg == self.id && c.q == self.clamp_to_limits(seed) => {
                slots[0].chain = *c;
                Start::InSlot(0)
            }
            _ => Start::Compute,
        };
        let (out, slot) = self.solve(&target, seed, start, opts, &mut slots);
        let chain = &slots[slot].chain;
        Ok(out.with_chain(chain))
    }

    /// As [`LegModel::ik`] for a run of targets, each seeded from the last solution (or
    /// from `seed`), keeping the solver's states in `warm`: the chain at the solution stays
    /// there ([`IkWarm::chain`]) as the next start, nothing is copied out. The same result
    /// as `ik(target, seed or warm.chain().joints(), opts)`.
    pub fn ik_warm(
        &self,
        target: &TipTarget,
        seed: Option<&[f64; N]>,
        warm: &mut IkWarm,
        opts: &IkOptions,
    ) -> Result<IkOutcome, KinematicsError> {
        let from_last = warm.slots[warm.cur].chain.q;
        let seed = seed.unwrap_or(&from_last);
        let target = self.checked(target, seed, opts)?;
        let c = &warm.slots[warm.cur].chain;
        let start = if c.leg == self.id && c.q == self.clamp_to_limits(seed) {
            Start::InSlot(warm.cur)
        } else {
            Start::Compute
        };
        let (out, slot) = self.solve(&target, seed, start, opts, &mut warm.slots);
        warm.cur = slot;
        Ok(out)
    }

    /// The checks every entry point makes; the target with its orientation normalised.
    fn checked(&self, target: &TipTarget, seed: &[f64; N], opts: &IkOptions) -> Result<TipTarget, KinematicsError> {
        opts.validate()?;
        let p = target.position;
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return Err(KinematicsError::NonFiniteTarget([p.x, p.y, p.z]));
        }
        let target = normalise_orientation(target)?;
        if seed.iter().any(|v| !v.is_finite()) {
            return Err(KinematicsError::NonFiniteJoints(*seed));
        }
        Ok(target)
    }

    /// The seed, then (if it misses and restarts are on) the restarts; the slot holding the
    /// best start's chain.
    fn solve(
        &self,
        target: &TipTarget,
        seed: &[f64; N],
        start: Start,
        opts: &IkOptions,
        slots: &mut [TaskState; 2],
    ) -> (IkOutcome, usize) {
        let mut best = self.solve_from(target, seed, start, opts, slots);
        let mut iterations = best.iterations;
        let reached = |a: &Attempt| a.pos_err <= opts.position_tolerance && a.ori_err <= opts.orientation_tolerance;
        if !reached(&best) && opts.restarts {
            // A second pair for the restarts; the best chain is copied back.
            let mut other = [TaskState::empty(self.id), TaskState::empty(self.id)];
            for start in self.restart_seeds() {
                let a = self.solve_from(target, &start, Start::Compute, opts, &mut other);
                iterations += a.iterations;
                if a.cost(opts.orientation_weight) < best.cost(opts.orientation_weight) {
                    slots[best.slot].chain = other[a.slot].chain;
                    best = Attempt { slot: best.slot, ..a };
                }
                if reached(&best) {
                    break;
                }
            }
        }
        let reachable = reached(&best);
        let at_limit = std::array::from_fn(|i| {
            let l = &self.limits[i];
            best.q[i] <= l.min + 1e-9 || best.q[i] >= l.max - 1e-9
        });
        let out = IkOutcome {
            q: best.q,
            reachable,
            position_residual: best.pos_err,
            orientation_residual: best.ori_err,
            clamped: !reachable,
            at_limit,
            iterations,
        };
        (out, best.slot)
    }

    /// Deterministic starts spread over the joint box: the stance, the unpacked pose, then
    /// a grid over coxat (where the leg swings) and the knee's two bends. A gradient method
    /// inside joint limits has local minima; these cover the leg's distinct branches.
    fn restart_seeds(&self) -> impl Iterator<Item = [f64; N]> + '_ {
        let lerp = |i: usize, f: f64| self.limits[i].min + f * (self.limits[i].max - self.limits[i].min);
        let grid = [0.5, 0.15, 0.85].into_iter().flat_map(move |fr| {
            [0.5, 0.2, 0.8, 0.05, 0.95, 0.35, 0.65].into_iter().flat_map(move |fc| {
                [(0.7, 0.3, 0.5), (0.3, 0.8, 0.5), (0.5, 0.5, 0.2), (0.5, 0.5, 0.8)]
                    .into_iter()
                    .map(move |(ff, ft, fs)| [lerp(0, fr), lerp(1, fc), lerp(2, ff), lerp(3, ft), lerp(4, fs)])
            })
        });
        // Then a Halton sequence: deterministic, evenly spread, for the folded poses the
        // grid misses.
        let halton = (1..=96u32).map(move |k| {
            let bases = [2u32, 3, 5, 7, 11];
            std::array::from_fn(|i| lerp(i, radical_inverse(k, bases[i])))
        });
        [self.stance_q, self.unpacked_joints()].into_iter().chain(grid).chain(halton)
    }

    /// Levenberg-Marquardt flavoured DLS: the damping starts at `opts.damping`, shrinks
    /// after a step that lowers the error (fast convergence near a solution) and grows after
    /// one that does not (robust near singularities and the workspace edge).
    fn solve_from(
        &self,
        target: &TipTarget,
        seed: &[f64; N],
        start: Start,
        opts: &IkOptions,
        slots: &mut [TaskState; 2],
    ) -> Attempt {
        let w = opts.orientation_weight;
        let mut q = self.clamp_to_limits(seed);
        let mut lambda = opts.damping;
        let mut iterations = 0;
        // The state and the trial in the two slots, swapped by index on an accepted step.
        let mut cur = match start {
            Start::InSlot(s) => s,
            Start::Compute => {
                self.chain_into(&q, &mut slots[0].chain);
                0
            }
        };
        slots[cur].evaluate(target, w);
        // The normal equations of the current state: after a rejected step only the damping
        // changes, so they are formed again only once a step is accepted.
        let mut normal: Option<NormalEquations> = None;
        loop {
            let state = &slots[cur];
            // Converged well inside the tolerances (by `finish_fraction`), or out of budget.
            let cost = state.err.norm_squared();
            let f = opts.finish_fraction;
            let converged =
                state.pos_err <= f * opts.position_tolerance && state.ori_err <= f * opts.orientation_tolerance;
            if converged || cost < 1e-26 || iterations >= opts.max_iterations || lambda > 1e4 {
                return state.attempt(q, iterations, cur);
            }
            iterations += 1;

            // Joints on a limit that the step would push further out are taken out of the
            // problem, so the others do the work instead of the clamp undoing it.
            let mut locked = [false; N];
            let mut dq = Vector5::zeros();
            let ne = normal.get_or_insert_with(|| NormalEquations::new(&state.jacobian(target, w), &state.err));
            for _ in 0..N {
                dq = ne.solve_damped(&locked, lambda * lambda);
                let mut changed = false;
                for i in 0..N {
                    let l = &self.limits[i];
                    let out = (q[i] <= l.min && dq[i] < 0.0) || (q[i] >= l.max && dq[i] > 0.0);
                    if out && !locked[i] {
                        locked[i] = true;
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            let norm = dq.norm();
            if norm > opts.max_step {
                dq *= opts.max_step / norm;
            }
            let next: [f64; N] = std::array::from_fn(|i| self.limits[i].clamp(q[i] + dq[i]));
            let trial = &mut slots[1 - cur];
            self.task_error_into(&next, target, w, trial);
            let trial_cost = trial.err.norm_squared();
            if trial_cost < cost {
                q = next;
                cur = 1 - cur;
                normal = None;
                let state = &slots[cur];
                lambda = (lambda * 0.3).max(opts.min_damping.max(1e-12));
                // Not reached and hardly improving: as near as this start gets.
                let outside = state.pos_err > opts.position_tolerance || state.ori_err > opts.orientation_tolerance;
                if outside && cost - trial_cost < opts.stall_fraction * cost {
                    return state.attempt(q, iterations, cur);
                }
            } else {
                lambda *= 5.0;
            }
        }
    }

    /// The task error at `q` into `out`, whose chain is overwritten in place.
    fn task_error_into(&self, q: &[f64; N], target: &TipTarget, w: f64, out: &mut TaskState) {
        self.chain_into(q, &mut out.chain);
        out.evaluate(target, w);
    }
}

fn radical_inverse(mut k: u32, base: u32) -> f64 {
    let (mut f, mut r) = (1.0, 0.0);
    while k > 0 {
        f /= base as f64;
        r += f * (k % base) as f64;
        k /= base;
    }
    r
}

/// `J^T J` and `J^T e` of one iteration. Locking a joint (zeroing its column of J) only
/// empties its row and column, so the product is formed once and each locking pass re-runs
/// the 5x5 solve alone.
struct NormalEquations {
    jtj: [[f64; N]; N],
    jte: [f64; N],
}

impl NormalEquations {
    fn new(jac: &Matrix6x5<f64>, err: &Vector6<f64>) -> Self {
        // As a sum of the rows' outer products, row by row from zero: each entry is summed
        // over the rows in the order nalgebra's `dot` of two columns uses (the same bits),
        // and the inner loops run along a row, which the compiler vectorises.
        let mut jtj = [[0.0; N]; N];
        let mut jte = [0.0; N];
        for r in 0..6 {
            let row: [f64; N] = std::array::from_fn(|i| jac[(r, i)]);
            for i in 0..N {
                for k in 0..N {
                    jtj[i][k] += row[i] * row[k];
                }
                jte[i] += row[i] * err[r];
            }
        }
        Self { jtj, jte }
    }

    /// The damped least-squares step `(J^T J + lambda2 I)^-1 J^T e` with the locked joints'
    /// columns of J taken as zero; zero if the system is not positive definite.
    fn solve_damped(&self, locked: &[bool; N], lambda2: f64) -> Vector5<f64> {
        let mut a = self.jtj;
        let mut b = self.jte;
        for i in 0..N {
            if locked[i] {
                for k in 0..N {
                    a[i][k] = 0.0;
                    a[k][i] = 0.0;
                }
                b[i] = 0.0;
            }
            a[i][i] += lambda2;
        }
        match ldlt_solve(&a, &b) {
            Some(x) => Vector5::from(x),
            None => Vector5::zeros(),
        }
    }
}

/// Solve `a x = b` for a symmetric positive definite 5x5 `a`; `None` if it is not (or holds
/// a non-number). LDL^T rather than Cholesky, with the pivots' reciprocals kept: five
/// divisions and no square roots, which is what this small solve's dependent chain waits on.
/// Written out for five unknowns (the loops, with their bounds depending on the column, were
/// left as loops by the compiler); the operations and their order are those of the loop form
/// (`tests::ldlt_reference`), so the results are the same to the bit.
fn ldlt_solve(a: &[[f64; N]; N], b: &[f64; N]) -> Option<[f64; N]> {
    let pivot = |d: f64| if d.is_nan() || d <= 0.0 { None } else { Some((d, 1.0 / d)) };
    // Column 0.
    let (d0, i0) = pivot(a[0][0])?;
    let (l10, l20, l30, l40) = (a[1][0] * i0, a[2][0] * i0, a[3][0] * i0, a[4][0] * i0);
    // Column 1 (ld = l[j][k] d[k] of the row being eliminated).
    let m10 = l10 * d0;
    let (d1, i1) = pivot(a[1][1] - l10 * m10)?;
    let l21 = (a[2][1] - l20 * m10) * i1;
    let l31 = (a[3][1] - l30 * m10) * i1;
    let l41 = (a[4][1] - l40 * m10) * i1;
    // Column 2.
    let (m20, m21) = (l20 * d0, l21 * d1);
    let (d2, i2) = pivot(a[2][2] - l20 * m20 - l21 * m21)?;
    let l32 = (a[3][2] - l30 * m20 - l31 * m21) * i2;
    let l42 = (a[4][2] - l40 * m20 - l41 * m21) * i2;
    // Column 3.
    let (m30, m31, m32) = (l30 * d0, l31 * d1, l32 * d2);
    let (d3, i3) = pivot(a[3][3] - l30 * m30 - l31 * m31 - l32 * m32)?;
    let l43 = (a[4][3] - l40 * m30 - l41 * m31 - l42 * m32) * i3;
    // Column 4.
    let (m40, m41, m42, m43) = (l40 * d0, l41 * d1, l42 * d2, l43 * d3);
    let (_, i4) = pivot(a[4][4] - l40 * m40 - l41 * m41 - l42 * m42 - l43 * m43)?;
    // L y = b, then D L^T x = y.
    let y0 = b[0];
    let y1 = b[1] - l10 * y0;
    let y2 = b[2] - l20 * y0 - l21 * y1;
    let y3 = b[3] - l30 * y0 - l31 * y1 - l32 * y2;
    let y4 = b[4] - l40 * y0 - l41 * y1 - l42 * y2 - l43 * y3;
    let x4 = y4 * i4;
    let x3 = y3 * i3 - l43 * x4;
    let x2 = y2 * i2 - l32 * x3 - l42 * x4;
    let x1 = y1 * i1 - l21 * x2 - l31 * x3 - l41 * x4;
    let x0 = y0 * i0 - l10 * x1 - l20 * x2 - l30 * x3 - l40 * x4;
    Some([x0, x1, x2, x3, x4])
}

/// Orientation error as a rotation vector, rad.
fn orientation_error(tip: &Matrix3<f64>, target: &OrientationTarget) -> Vector3<f64> {
    match target {
        OrientationTarget::Free => Vector3::zeros(),
        OrientationTarget::TipAxis(want) => {
            let a: Vector3<f64> = tip.column(0).into_owned();
            let c = a.cross(want);
            let s = c.norm();
            let angle = s.atan2(a.dot(want));
            let axis = if s > 1e-12 {
                c / s
            } else if angle > 1.0 {
                // Opposite: any axis perpendicular to a turns it round.
                let t = if a.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
                a.cross(&t).normalize()
            } else {
                Vector3::zeros()
            };
            axis * angle
        }
        OrientationTarget::Full(want) => {
            let current = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*tip));
            (want * current.inverse()).scaled_axis()
        }
    }
}

/// The projection that keeps only the constrained rotational directions of the Jacobian.
fn orientation_projection(tip: &Matrix3<f64>, target: &OrientationTarget) -> Matrix3<f64> {
    match target {
        OrientationTarget::Free => Matrix3::zeros(),
        OrientationTarget::TipAxis(_) => {
            // Rotation about the tip axis itself does not change where it points.
            let a: Vector3<f64> = tip.column(0).into_owned();
            Matrix3::identity() - a * a.transpose()
        }
        OrientationTarget::Full(_) => Matrix3::identity(),
    }
}

fn normalise_orientation(t: &TipTarget) -> Result<TipTarget, KinematicsError> {
    let orientation = match t.orientation {
        OrientationTarget::Free => OrientationTarget::Free,
        OrientationTarget::TipAxis(v) => {
            let n = v.norm();
            if !n.is_finite() || n < 1e-12 {
                return Err(KinematicsError::BadOrientationTarget);
            }
            OrientationTarget::TipAxis(v / n)
        }
        OrientationTarget::Full(q) => {
            let c = q.coords;
            if c.iter().any(|v| !v.is_finite()) || (c.norm() - 1.0).abs() > 1e-6 {
                return Err(KinematicsError::BadOrientationTarget);
            }
            OrientationTarget::Full(q)
        }
    };
    Ok(TipTarget { position: t.position, orientation })
}

impl OrientationTarget {
    /// Angle between a tip orientation and this target, rad (0 when free).
    pub fn residual(&self, current: &UnitQuaternion<f64>) -> f64 {
        orientation_error(current.to_rotation_matrix().matrix(), self).norm()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix5;

    /// The LDL^T solve as loops over the columns, which `ldlt_solve` writes out.
    // Solve `a x = b` for a symmetric positive definite 5x5 `a`; `None` if it is not (or holds
    /// a non-number). LDL^T rather than Cholesky, with the pivots' reciprocals kept: five
    /// divisions and no square roots, which is what this small solve's dependent chain waits on.
    fn ldlt_reference(a: &[[f64; N]; N], b: &[f64; N]) -> Option<[f64; N]> {
        let mut l = [[0.0; N]; N];
        let mut d = [0.0; N];
        let mut inv = [0.0; N];
        for j in 0..N {
            // l[j][k] * d[k], reused for the rows below.
            let ld: [f64; N] = std::array::from_fn(|k| if k < j { l[j][k] * d[k] } else { 0.0 });
            let mut dj = a[j][j];
            for k in 0..j {
                dj -= l[j][k] * ld[k];
            }
            if dj.is_nan() || dj <= 0.0 {
                return None;
            }
            d[j] = dj;
            inv[j] = 1.0 / dj;
            for i in (j + 1)..N {
                let mut s = a[i][j];
                for k in 0..j {
                    s -= l[i][k] * ld[k];
                }
                l[i][j] = s * inv[j];
            }
        }
        let mut y = [0.0; N];
        for i in 0..N {
            let mut s = b[i];
            for k in 0..i {
                s -= l[i][k] * y[k];
            }
            y[i] = s;
        }
        let mut x = [0.0; N];
        for i in (0..N).rev() {
            let mut s = y[i] * inv[i];
            for k in (i + 1)..N {
                s -= l[k][i] * x[k];
            }
            x[i] = s;
        }
        Some(x)
    }

    /// Seeded uniform values in [-1, 1) (xorshift64): many cheap, reproducible test inputs.
    fn uniform(mut state: u64) -> impl FnMut() -> f64 {
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
    }

    #[test]
    fn the_written_out_solve_is_the_loop_form_to_the_bit() {
        let mut next = uniform(0x2545_f491_4f6c_dd1d);
        let mut solved = 0;
        for k in 0..20_000 {
            // J^T J + lambda^2 I of random 6x5 J over a wide range of scales and damping,
            // some near singular; and plain random symmetric matrices (often indefinite).
            let j = Matrix6x5::from_fn(|_, _| next() * 10f64.powi(k % 7 - 3));
            let lambda2 = 10f64.powf(next() * 8.0 - 6.0);
            let mut a: [[f64; N]; N] = std::array::from_fn(|r| {
                std::array::from_fn(|c| j.column(r).dot(&j.column(c)) + if r == c { lambda2 } else { 0.0 })
            });
            if k % 5 == 4 {
                for r in 0..N {
                    for c in 0..=r {
                        a[r][c] = next();
                        a[c][r] = a[r][c];
                    }
                }
            }
            let b: [f64; N] = std::array::from_fn(|_| next());
            let (got, want) = (ldlt_solve(&a, &b), ldlt_reference(&a, &b));
            assert_eq!(got.map(|x| x.map(f64::to_bits)), want.map(|x| x.map(f64::to_bits)), "case {k}");
            solved += usize::from(got.is_some());
        }
        assert!(solved > 15_000, "{solved}");
    }

    #[test]
    fn damped_step_matches_zeroed_columns_and_nalgebra() {
        // A Jacobian-like matrix with a near-singular pair of columns, as a leg has when the
        // coxa and femur axes line up.
        let jac = Matrix6x5::from_fn(|r, c| {
            ((r * 5 + c) as f64 * 0.37).sin() + if c == 4 { 0.999 * (((r * 5 + 3) as f64) * 0.37).sin() } else { 0.0 }
        });
        let err = Vector6::from_fn(|r, _| (r as f64 * 0.9).cos());
        let normal = NormalEquations::new(&jac, &err);
        for mask in 0..32u32 {
            let locked: [bool; N] = std::array::from_fn(|i| mask & (1 << i) != 0);
            for lambda2 in [1e-4, 1e-2, 1.0] {
                let mut j = jac;
                for i in 0..N {
                    if locked[i] {
                        j.column_mut(i).fill(0.0);
                    }
                }
                let a: Matrix5<f64> = j.transpose() * j + Matrix5::identity() * lambda2;
                let want = a.cholesky().map(|c| c.solve(&(j.transpose() * err))).unwrap_or_else(Vector5::zeros);
                let got = normal.solve_damped(&locked, lambda2);
                assert!(
                    (got - want).amax() < 1e-9 * (1.0 + want.amax()),
                    "mask {mask:05b} lambda2 {lambda2}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn normal_equations_are_nalgebras_column_dots_to_the_bit() {
        let mut next = uniform(0x9e37_79b9_7f4a_7c15);
        for k in 0..5_000 {
            let scale = 10f64.powi(k % 9 - 4);
            let jac = Matrix6x5::from_fn(|_, _| next() * scale);
            let err = Vector6::from_fn(|_, _| next());
            let n = NormalEquations::new(&jac, &err);
            for i in 0..N {
                assert_eq!(n.jte[i].to_bits(), jac.column(i).dot(&err).to_bits());
                for c in 0..N {
                    assert_eq!(
                        n.jtj[i][c].to_bits(),
                        jac.column(i).dot(&jac.column(c)).to_bits(),
                        "case {k} ({i}, {c})"
                    );
                }
            }
        }
    }

    #[test]
    fn the_solve_refuses_what_is_not_positive_definite() {
        let mut a = [[0.0; N]; N];
        assert!(ldlt_solve(&a, &[1.0; N]).is_none());
        for i in 0..N {
            a[i][i] = 1.0;
        }
        a[2][2] = f64::NAN;
        assert!(ldlt_solve(&a, &[1.0; N]).is_none());
    }
}
