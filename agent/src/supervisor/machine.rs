//! Named states, modes and the rules between them.

use super::estop::{EstopDemand, EstopEndpoints};
use super::lease::{LeaseRefusal, LeaseTable};
pub use legi_protocol::{Command, Mode, RequestError, State, Transition};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// The supervisor's timings: the agent config's `[supervisor]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {
    /// How long a supervised plan waits for approval before it expires, s.
    pub approval_timeout_s: f64,
    /// How long a lease lives without a heartbeat, s.
    pub lease_ttl_s: f64,
    /// Return the leg to stance when the lease holder is lost during a supervised motion.
    pub return_to_stance_on_lease_loss: bool,
    /// E-Stop endpoints (`operator-cli estop keep`) that must be registered and fresh before
    /// anything moves (0: none needed; those registered are always watched).
    pub estop_endpoints_required: usize,
    /// The longest settle timeout an E-Stop endpoint may ask for, s.
    pub estop_max_timeout_s: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            approval_timeout_s: 30.0,
            lease_ttl_s: 5.0,
            return_to_stance_on_lease_loss: true,
            estop_endpoints_required: 0,
            estop_max_timeout_s: 5.0,
        }
    }
}

/// What the control loop must do after a transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "action", rename_all = "snake_case")]
pub enum Action {
    /// Run the plan with this id: the one just made (autonomous) or just approved (supervised).
    Execute {
        /// The plan's id, as published on the link.
        plan_id: String,
    },
    /// Abandon the motion and return the legs in use to stance from where they are.
    ReturnToStance,
    /// Hold every joint where it is.
    Freeze,
    /// Hold every joint where it is, then switch the motors off (an E-Stop cut), for the
    /// reason given (said even when the robot was stopped already, with no transition).
    CutMotors {
        /// Which endpoint fell silent, for how long.
        reason: String,
    },
    /// Switch the motors back on, each joint holding where it is (a release after a cut).
    RestoreMotors,
}

/// What one event or command did: the transitions, in the order made, for the shell to publish
/// as events, and the action the loop must take. Empty when the event does not apply in the
/// current state.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outcome {
    /// State changes, oldest first (none when the state stayed the same).
    pub transitions: Vec<Transition>,
    /// What the loop must do now, if anything.
    pub action: Option<Action>,
    /// The next challenge for the E-Stop endpoint whose registration or check-in this was.
    pub challenge: Option<u64>,
}

#[derive(Debug, Clone)]
struct Pending {
    plan_id: String,
    plan_hash: String,
    expires_at: f64,
}

/// The run a plan id names (`<robot>-<run>-p<n>`), if it has that shape.
fn run_of(plan_id: &str) -> Option<&str> {
    let mut parts = plan_id.rsplitn(3, '-');
    let (n, run, _robot) = (parts.next()?, parts.next()?, parts.next()?);
    (n.starts_with('p') && !run.is_empty()).then_some(run)
}

/// Plans that can no longer be approved are remembered, so that a late approval gets told why.
const RETIRED_PLANS_KEPT: usize = 64;

/// One robot's state machine: its state and mode, the lease, the plan waiting for approval,
/// the plan executing, and the plans retired recently (so a late approval is told why it is
/// refused).
#[derive(Debug, Clone)]
pub struct Supervisor {
    config: SupervisorConfig,
    /// This run of the agent, as its plan ids name it.
    run_id: String,
    state: State,
    mode: Mode,
    lease: LeaseTable,
    pending: Option<Pending>,
    executing: Option<String>,
    retired: VecDeque<(String, String)>,
    /// The E-Stop endpoints and their check-ins.
    estop: EstopEndpoints,
    /// Settling: once the legs are back at stance, stop (rather than go idle).
    stop_at_stance: bool,
    /// The motors were cut: a release switches them back on.
    cut: bool,
}

impl Supervisor {
    /// Idle in `mode`, nobody holding the lease, no plan; `run_id` is this run's, as plan ids
    /// name it (an approval of a plan from another run is refused as such).
    pub fn new(config: SupervisorConfig, mode: Mode, run_id: &str) -> Self {
        let estop = EstopEndpoints::new(
            config.estop_endpoints_required,
            config.estop_max_timeout_s,
            // Challenges differ from one run to the next.
            u64::from_str_radix(run_id, 16).unwrap_or(0) ^ 0x6c65_6769_6573_7470,
        );
        Self {
            config,
            estop,
            run_id: run_id.to_string(),
            state: State::Idle,
            mode,
            lease: LeaseTable::default(),
            pending: None,
            executing: None,
            retired: VecDeque::new(),
            stop_at_stance: false,
            cut: false,
        }
    }

    /// The registered E-Stop endpoints.
    pub fn estop_endpoints(&self) -> &EstopEndpoints {
        &self.estop
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Autonomous or supervised, as it stands.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The lease, if anyone holds it (one that lapsed is dropped on the next [`Supervisor::tick`]).
    pub fn lease(&self) -> Option<&super::Lease> {
        self.lease.current()
    }

    /// The id of the plan waiting for approval, if any.
    pub fn pending_plan(&self) -> Option<&str> {
        self.pending.as_ref().map(|p| p.plan_id.as_str())
    }

    /// When the plan waiting for approval expires, robot clock s.
    pub fn pending_expires_at(&self) -> Option<f64> {
        self.pending.as_ref().map(|p| p.expires_at)
    }

    /// The id of the plan being executed, if any (cleared when the motion finishes or is
    /// abandoned, before the legs are back at stance).
    pub fn executing_plan(&self) -> Option<&str> {
        self.executing.as_deref()
    }

    fn go(&mut self, out: &mut Outcome, to: State, reason: impl Into<String>, now: f64) {
        if self.state != to {
            out.transitions.push(Transition { from: self.state, to, reason: reason.into(), at: now });
            self.state = to;
        }
    }

    fn retire_pending(&mut self, reason: &str) {
        if let Some(p) = self.pending.take() {
            self.retired.push_back((p.plan_id, reason.to_string()));
            while self.retired.len() > RETIRED_PLANS_KEPT {
                self.retired.pop_front();
            }
        }
    }

    /// The loop starts looking for an obstacle. Only from idle.
    pub fn begin_sensing(&mut self, now: f64) -> Outcome {
        let mut out = Outcome::default();
        if self.state == State::Idle {
            self.go(&mut out, State::Sensing, "sensing", now);
        }
        out
    }

    /// Sensing found nothing to manipulate, or the plan failed its checks.
    pub fn nothing_to_do(&mut self, reason: &str, now: f64) -> Outcome {
        let mut out = Outcome::default();
        if self.state == State::Sensing {
            self.go(&mut out, State::Idle, reason, now);
        }
        out
    }

    /// A checked plan is ready. In autonomous mode it executes at once; in supervised mode it
    /// waits for approval, superseding any plan that was waiting.
    pub fn plan_ready(&mut self, plan_id: &str, plan_hash: &str, now: f64) -> Outcome {
        let mut out = Outcome::default();
        match self.state {
            State::Sensing | State::AwaitingApproval | State::PlanReady => {}
            _ => return out,
        }
        self.retire_pending("superseded by a newer plan");
        self.go(&mut out, State::PlanReady, format!("plan {plan_id} ready"), now);
        match self.mode {
            Mode::Autonomous => {
                self.executing = Some(plan_id.to_string());
                self.go(&mut out, State::Executing, "autonomous mode", now);
                out.action = Some(Action::Execute { plan_id: plan_id.to_string() });
            }
            Mode::Supervised => {
                self.pending = Some(Pending {
                    plan_id: plan_id.to_string(),
                    plan_hash: plan_hash.to_string(),
                    expires_at: now + self.config.approval_timeout_s,
                });
                self.go(&mut out, State::AwaitingApproval, "supervised mode: waiting for an operator", now);
            }
        }
        out
    }

    /// The plan waiting for approval no longer fits what the robot sees (the obstacle went
    /// away): it is retired and the robot is idle again.
    pub fn withdraw(&mut self, reason: &str, now: f64) -> Outcome {
        let mut out = Outcome::default();
        if self.state == State::AwaitingApproval {
            self.retire_pending(reason);
            self.go(&mut out, State::Idle, reason, now);
        }
        out
    }

    /// Idle with legs away from stance (after an E-Stop was released): walk them back first.
    pub fn recover(&mut self, reason: &str, now: f64) -> Outcome {
        let mut out = Outcome::default();
        if self.state == State::Idle {
            self.go(&mut out, State::ReturningToStance, reason, now);
            out.action = Some(Action::ReturnToStance);
        }
        out
    }

    /// The push motion ended as planned; the legs go back to stance.
    pub fn motion_finished(&mut self, now: f64) -> Outcome {
        let mut out = Outcome::default();
        if self.state == State::Executing {
            self.executing = None;
            self.go(&mut out, State::ReturningToStance, "motion finished", now);
            out.action = Some(Action::ReturnToStance);
        }
        out
    }

    /// A joint passed the overload threshold: abandon the motion.
    pub fn overload(&mut self, detail: &str, now: f64) -> Outcome {
        let mut out = Outcome::default();
        if self.state == State::Executing {
            self.abort_motion(&mut out, &format!("overload: {detail}"), now);
        }
        out
    }

    /// The legs are back at stance after a motion or an abort: idle again. Only from returning
    /// to stance or aborting.
    pub fn stance_reached(&mut self, now: f64) -> Outcome {
        let mut out = Outcome::default();
        if matches!(self.state, State::ReturningToStance | State::Aborting) {
            if std::mem::take(&mut self.stop_at_stance) {
                let why = "settled: legs back at stance, holding until every E-Stop endpoint is fresh and one releases";
                self.go(&mut out, State::Stopped, why, now);
            } else {
                self.go(&mut out, State::Idle, "legs back at stance", now);
            }
        }
        out
    }

    /// The agent itself abandons what it is doing (e.g. it is shutting down), for `reason`: a
    /// motion returns to stance, a plan waiting for approval is dropped.
    pub fn abort(&mut self, reason: &str, now: f64) -> Outcome {
        let mut out = Outcome::default();
        match self.state {
            State::Executing => self.abort_motion(&mut out, reason, now),
            State::Sensing | State::PlanReady | State::AwaitingApproval => {
                self.retire_pending("aborted");
                self.go(&mut out, State::Idle, reason, now);
            }
            _ => {}
        }
        out
    }

    /// Any accepted command from the lease holder keeps its lease alive; from anyone else it
    /// changes nothing.
    pub fn touch_lease(&mut self, operator: &str, now: f64) {
        self.lease.extend_if_held(operator, now, self.config.lease_ttl_s);
    }

    /// The robot failed (a motor shut down, or the robot returned an error): from any state to
    /// fault, for `detail`; a waiting plan is retired, the executing one dropped, and every
    /// joint holds where it is.
    pub fn fault(&mut self, detail: &str, now: f64) -> Outcome {
        let mut out = Outcome::default();
        self.retire_pending("robot fault");
        self.executing = None;
        self.go(&mut out, State::Fault, detail, now);
        out.action = Some(Action::Freeze);
        out
    }

    fn abort_motion(&mut self, out: &mut Outcome, reason: &str, now: f64) {
        self.executing = None;
        self.go(out, State::Aborting, reason, now);
        self.go(out, State::ReturningToStance, "returning to stance", now);
        out.action = Some(Action::ReturnToStance);
    }

    /// A supervised motion does not outlive the lease it was approved under.
    fn lease_lapsed(&mut self, out: &mut Outcome, holder: &str, how: &str, now: f64) {
        if self.state == State::Executing && self.mode == Mode::Supervised && self.config.return_to_stance_on_lease_loss
        {
            self.abort_motion(out, &format!("lease holder {holder} {how}"), now);
        }
    }

    /// `operator`'s process is gone (its presence token went, `legi/<id>/presence/<operator>`):
    /// if it held the lease, the lease lapses now, as it would have at its TTL, and what follows
    /// is returned; None when it held none.
    pub fn operator_gone(&mut self, operator: &str, now: f64) -> Option<Outcome> {
        self.lease.drop_holder(operator)?;
        let mut out = Outcome::default();
        self.lease_lapsed(&mut out, operator, "gone (its session closed)", now);
        Some(out)
    }

    /// Time passes: approvals and leases expire.
    pub fn tick(&mut self, now: f64) -> Outcome {
        let mut out = Outcome::default();
        if let Some(p) = &self.pending {
            if now > p.expires_at && self.state == State::AwaitingApproval {
                let id = p.plan_id.clone();
                self.retire_pending("approval timed out");
                self.go(&mut out, State::Idle, format!("plan {id} expired without approval"), now);
            }
        }
        if let Some(lapsed) = self.lease.expire(now) {
            self.lease_lapsed(&mut out, &lapsed.holder, "lost", now);
        }
        self.watch_endpoints(&mut out, now);
        out
    }

    /// A silent E-Stop endpoint settles the robot (a motion is abandoned and the legs stop at
    /// stance; otherwise it stops at once); past its cut timeout every joint freezes and the
    /// motors go off, whatever else this tick decided.
    fn watch_endpoints(&mut self, out: &mut Outcome, now: f64) {
        match self.estop.demand(now) {
            EstopDemand::Fresh => {}
            EstopDemand::Cut { reason } => {
                if !self.cut && self.state != State::Fault {
                    self.cut = true;
                    self.stop_at_stance = false;
                    self.retire_pending("E-Stop endpoint silent");
                    self.executing = None;
                    self.go(out, State::Stopped, reason.clone(), now);
                    out.action = Some(Action::CutMotors { reason });
                }
            }
            EstopDemand::Settle { reason } => match self.state {
                State::Executing => {
                    self.abort_motion(out, &reason, now);
                    self.stop_at_stance = true;
                }
                State::Aborting | State::ReturningToStance => self.stop_at_stance = true,
                State::Stopped | State::Fault => {}
                State::Idle | State::Sensing | State::PlanReady | State::AwaitingApproval => {
                    self.retire_pending("E-Stop endpoint silent");
                    self.go(out, State::Stopped, reason, now);
                }
            },
        }
    }

    /// Motion starts, and a stop is left, only while every E-Stop endpoint is fresh (and as
    /// many are registered as the robot requires).
    fn require_fresh_endpoints(&self, now: f64) -> Result<(), RequestError> {
        if self.estop.all_fresh(now) {
            Ok(())
        } else {
            Err(RequestError::EndpointsNotFresh { endpoints: self.estop.silent(now) })
        }
    }

    fn require_lease(&self, operator: &str) -> Result<(), RequestError> {
        match self.lease.current() {
            None => Err(RequestError::LeaseRequired),
            Some(l) if l.holder != operator => Err(RequestError::LeaseHeldBy { holder: l.holder.clone() }),
            Some(_) => Ok(()),
        }
    }

    /// An operator's command. Abort and E-Stop work for anyone in every state; the rest need
    /// the lease. A refused command changes nothing.
    pub fn command(&mut self, operator: &str, cmd: &Command, now: f64) -> Result<Outcome, RequestError> {
        let mut out = Outcome::default();
        let ttl = self.config.lease_ttl_s;
        match cmd {
            Command::Estop => {
                self.retire_pending("emergency stop");
                self.executing = None;
                self.go(&mut out, State::Stopped, format!("emergency stop by {operator}"), now);
                out.action = Some(Action::Freeze);
            }
            Command::Abort => out = self.abort(&format!("aborted by {operator}"), now),
            Command::ReleaseEstop => {
                if self.state != State::Stopped {
                    return Err(RequestError::NotStopped);
                }
                if self.lease.current().is_some() {
                    self.require_lease(operator)?;
                }
                self.require_fresh_endpoints(now)?;
                if !self.estop.is_empty() && !self.estop.held_by(operator) {
                    return Err(RequestError::NotAnEndpoint);
                }
                self.stop_at_stance = false;
                self.go(&mut out, State::Idle, format!("stop released by {operator}"), now);
                if std::mem::take(&mut self.cut) {
                    out.action = Some(Action::RestoreMotors);
                }
            }
            Command::EstopRegister { endpoint, timeout_s, cut_timeout_s } => {
                out.challenge = Some(self.estop.register(operator, endpoint, *timeout_s, *cut_timeout_s, now)?);
            }
            Command::EstopCheckIn { endpoint, challenge } => {
                out.challenge = Some(self.estop.check_in(operator, endpoint, *challenge, now)?);
            }
            Command::EstopDeregister { endpoint } => self.estop.deregister(operator, endpoint)?,
            Command::Approve { plan_id, plan_hash, lease_epoch } => {
                self.require_lease(operator)?;
                let current = self.lease.current().map_or(0, |l| l.epoch);
                if *lease_epoch != current {
                    return Err(RequestError::StaleLease { given: *lease_epoch, current });
                }
                if self.state == State::Stopped {
                    return Err(RequestError::EStopped);
                }
                self.require_fresh_endpoints(now)?;
                match &self.pending {
                    Some(p) if &p.plan_id == plan_id => {
                        if &p.plan_hash != plan_hash {
                            return Err(RequestError::PlanHashMismatch { plan_id: plan_id.clone() });
                        }
                        if now > p.expires_at {
                            return Err(RequestError::StalePlan {
                                plan_id: plan_id.clone(),
                                reason: "approval timed out".into(),
                            });
                        }
                    }
                    _ => {
                        if run_of(plan_id).is_some_and(|r| r != self.run_id) {
                            return Err(RequestError::PlanFromEarlierRun {
                                plan_id: plan_id.clone(),
                                run: self.run_id.clone(),
                            });
                        }
                        if let Some((_, why)) = self.retired.iter().find(|(id, _)| id == plan_id) {
                            return Err(RequestError::StalePlan { plan_id: plan_id.clone(), reason: why.clone() });
                        }
                        if self.pending.is_none() {
                            return Err(RequestError::NothingToApprove { state: self.state });
                        }
                        return Err(RequestError::UnknownPlan { plan_id: plan_id.clone() });
                    }
                }
                self.pending = None;
                self.executing = Some(plan_id.clone());
                self.go(&mut out, State::Executing, format!("plan {plan_id} approved by {operator}"), now);
                out.action = Some(Action::Execute { plan_id: plan_id.clone() });
            }
            Command::SetMode { mode } => {
                self.require_lease(operator)?;
                if *mode != self.mode {
                    self.mode = *mode;
                    // A plan shown for approval is not silently executed by a mode change.
                    if self.state == State::AwaitingApproval {
                        self.retire_pending("mode changed");
                        self.go(&mut out, State::Idle, "mode changed while a plan waited", now);
                    }
                }
            }
            Command::LeaseTake { force } => {
                self.lease.take(operator, *force, now, ttl).map_err(refusal)?;
            }
            Command::LeaseRelease => self.lease.release(operator).map_err(refusal)?,
            Command::Heartbeat => self.lease.heartbeat(operator, now, ttl).map_err(refusal)?,
        }
        Ok(out)
    }
}

fn refusal(r: LeaseRefusal) -> RequestError {
    match r {
        LeaseRefusal::HeldBy(holder) => RequestError::LeaseHeldBy { holder },
        LeaseRefusal::NotHeld => RequestError::LeaseRequired,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn supervised() -> Supervisor {
        Supervisor::new(SupervisorConfig::default(), Mode::Supervised, "run2")
    }

    /// An approval of plan `id` with its hash, under the lease's first epoch.
    fn approve(id: &str) -> Command {
        Command::Approve { plan_id: id.into(), plan_hash: format!("h-{id}"), lease_epoch: 1 }
    }

    fn states(o: &Outcome) -> Vec<State> {
        o.transitions.iter().map(|t| t.to).collect()
    }

    #[test]
    fn autonomous_plan_executes_at_once() {
        let mut s = Supervisor::new(SupervisorConfig::default(), Mode::Autonomous, "run2");
        s.begin_sensing(0.0);
        let o = s.plan_ready("p1", "h-p1", 0.1);
        assert_eq!(states(&o), vec![State::PlanReady, State::Executing]);
        assert_eq!(o.action, Some(Action::Execute { plan_id: "p1".into() }));
        let o = s.motion_finished(2.0);
        assert_eq!(o.action, Some(Action::ReturnToStance));
        s.stance_reached(3.0);
        assert_eq!(s.state(), State::Idle);
    }

    #[test]
    fn supervised_plan_needs_the_lease_holders_approval_of_that_plan() {
        let mut s = supervised();
        s.begin_sensing(0.0);
        s.plan_ready("p1", "h-p1", 0.0);
        assert_eq!(s.state(), State::AwaitingApproval);
        let approval = approve("p1");
        assert_eq!(s.command("ann", &approval, 1.0), Err(RequestError::LeaseRequired));
        s.command("bob", &Command::LeaseTake { force: false }, 1.0).ok();
        assert_eq!(s.command("ann", &approval, 1.0), Err(RequestError::LeaseHeldBy { holder: "bob".into() }));
        assert_eq!(s.command("bob", &approve("p0"), 1.0), Err(RequestError::UnknownPlan { plan_id: "p0".into() }));
        assert_eq!(s.state(), State::AwaitingApproval, "refusals change nothing");
        let o = s.command("bob", &approval, 1.0).ok();
        assert_eq!(o.and_then(|o| o.action), Some(Action::Execute { plan_id: "p1".into() }));
        assert_eq!(s.state(), State::Executing);
    }

    #[test]
    fn a_silent_endpoint_settles_the_motion_then_cuts_and_only_a_fresh_endpoint_releases() {
        let mut s = Supervisor::new(SupervisorConfig::default(), Mode::Autonomous, "run2");
        let c =
            s.command("ann", &Command::EstopRegister { endpoint: "k".into(), timeout_s: 0.5, cut_timeout_s: 1.5 }, 0.0);
        let c = c.unwrap().challenge.unwrap();
        s.begin_sensing(0.1);
        s.plan_ready("p1", "h-p1", 0.1);
        assert_eq!(s.state(), State::Executing);
        let c = s.command("ann", &Command::EstopCheckIn { endpoint: "k".into(), challenge: c }, 0.4).unwrap().challenge;
        assert_eq!(s.tick(0.8).action, None, "fresh: checked in 0.4 s ago");
        // Silent past 0.5 s: the motion is abandoned and the legs stop at stance.
        let o = s.tick(0.95);
        assert_eq!(o.action, Some(Action::ReturnToStance));
        assert_eq!(s.stance_reached(1.2).transitions.last().map(|t| t.to), Some(State::Stopped));
        // Past 1.5 s: motors off.
        assert!(matches!(s.tick(2.0).action, Some(Action::CutMotors { reason }) if reason.contains("motors off")));
        assert_eq!(s.tick(2.1).action, None, "cut once");
        // Release needs every endpoint fresh, then gives the motors back.
        let release = Command::ReleaseEstop;
        assert!(matches!(s.command("ann", &release, 2.2), Err(RequestError::EndpointsNotFresh { .. })));
        s.command("ann", &Command::EstopCheckIn { endpoint: "k".into(), challenge: c.unwrap() }, 2.3).unwrap();
        assert_eq!(s.command("bob", &release, 2.3), Err(RequestError::NotAnEndpoint));
        assert_eq!(s.command("ann", &release, 2.3).unwrap().action, Some(Action::RestoreMotors));
        assert_eq!(s.state(), State::Idle);
    }

    #[test]
    fn with_an_endpoint_required_nothing_moves_until_one_checks_in_and_releases() {
        let cfg = SupervisorConfig { estop_endpoints_required: 1, ..Default::default() };
        let mut s = Supervisor::new(cfg, Mode::Autonomous, "run2");
        s.tick(0.0);
        assert_eq!(s.state(), State::Stopped, "no endpoint yet");
        assert!(matches!(s.command("ann", &Command::ReleaseEstop, 0.1), Err(RequestError::EndpointsNotFresh { .. })));
        s.command("ann", &Command::EstopRegister { endpoint: "k".into(), timeout_s: 1.0, cut_timeout_s: 2.0 }, 0.2)
            .unwrap();
        s.command("ann", &Command::ReleaseEstop, 0.3).unwrap();
        assert_eq!(s.state(), State::Idle);
    }

    #[test]
    fn an_approval_names_the_plan_it_saw_and_the_lease_it_holds() {
        let mut s = supervised();
        s.begin_sensing(0.0);
        s.plan_ready("r1-run2-p1", "h1", 0.0);
        s.command("bob", &Command::LeaseTake { force: false }, 0.1).ok();
        let approval = |hash: &str, epoch: u64, id: &str| Command::Approve {
            plan_id: id.into(),
            plan_hash: hash.into(),
            lease_epoch: epoch,
        };
        assert_eq!(
            s.command("bob", &approval("h0", 1, "r1-run2-p1"), 0.2),
            Err(RequestError::PlanHashMismatch { plan_id: "r1-run2-p1".into() })
        );
        assert_eq!(
            s.command("bob", &approval("h1", 1, "r1-run1-p1"), 0.2),
            Err(RequestError::PlanFromEarlierRun { plan_id: "r1-run1-p1".into(), run: "run2".into() })
        );
        // Ann takes the lease over and gives it back: bob's approval from before is stale.
        s.command("ann", &Command::LeaseTake { force: true }, 0.3).ok();
        s.command("bob", &Command::LeaseTake { force: true }, 0.4).ok();
        assert_eq!(
            s.command("bob", &approval("h1", 1, "r1-run2-p1"), 0.5),
            Err(RequestError::StaleLease { given: 1, current: 3 })
        );
        assert_eq!(s.state(), State::AwaitingApproval, "refusals change nothing");
        assert!(s.command("bob", &approval("h1", 3, "r1-run2-p1"), 0.6).is_ok());
        assert_eq!(s.state(), State::Executing);
    }

    #[test]
    fn new_plan_supersedes_and_old_approval_is_stale() {
        let mut s = supervised();
        s.command("bob", &Command::LeaseTake { force: false }, 0.0).ok();
        s.begin_sensing(0.0);
        s.plan_ready("p1", "h-p1", 0.0);
        s.plan_ready("p2", "h-p2", 0.5);
        assert_eq!(s.pending_plan(), Some("p2"));
        let r = s.command("bob", &approve("p1"), 0.6);
        assert!(matches!(r, Err(RequestError::StalePlan { ref reason, .. }) if reason.contains("superseded")));
    }

    #[test]
    fn approval_expires() {
        let mut s = supervised();
        s.command("bob", &Command::LeaseTake { force: false }, 0.0).ok();
        s.begin_sensing(0.0);
        s.plan_ready("p1", "h-p1", 0.0);
        // Keep the lease alive, let the approval window pass.
        for t in 1..=31 {
            s.command("bob", &Command::Heartbeat, t as f64).ok();
            s.tick(t as f64);
        }
        assert_eq!(s.state(), State::Idle);
        let r = s.command("bob", &approve("p1"), 31.0);
        assert!(matches!(r, Err(RequestError::StalePlan { ref reason, .. }) if reason.contains("timed out")));
    }

    #[test]
    fn abort_and_estop_work_for_anyone_in_any_state() {
        let mut s = Supervisor::new(SupervisorConfig::default(), Mode::Autonomous, "run2");
        s.command("bob", &Command::LeaseTake { force: false }, 0.0).ok();
        s.begin_sensing(0.0);
        s.plan_ready("p1", "h-p1", 0.0);
        let o = s.command("eve", &Command::Abort, 0.5).ok();
        assert_eq!(o.as_ref().and_then(|o| o.action.clone()), Some(Action::ReturnToStance));
        assert_eq!(s.state(), State::ReturningToStance);
        let o = s.command("eve", &Command::Estop, 0.6).ok();
        assert_eq!(o.and_then(|o| o.action), Some(Action::Freeze));
        assert_eq!(s.state(), State::Stopped);
        assert_eq!(s.begin_sensing(0.7).transitions.len(), 0, "nothing starts while stopped");
        assert_eq!(
            s.command("eve", &Command::ReleaseEstop, 0.8),
            Err(RequestError::LeaseHeldBy { holder: "bob".into() })
        );
        assert!(s.command("bob", &Command::ReleaseEstop, 0.8).is_ok());
        assert_eq!(s.state(), State::Idle);
    }

    #[test]
    fn losing_the_lease_mid_supervised_motion_returns_to_stance() {
        let mut s = supervised();
        s.command("bob", &Command::LeaseTake { force: false }, 0.0).ok();
        s.begin_sensing(0.0);
        s.plan_ready("p1", "h-p1", 0.0);
        s.command("bob", &approve("p1"), 0.1).ok();
        assert_eq!(s.state(), State::Executing);
        let o = s.tick(10.0);
        assert_eq!(o.action, Some(Action::ReturnToStance));
        assert!(o.transitions.iter().any(|t| t.reason.contains("lease holder bob lost")));
    }

    #[test]
    fn overload_abandons_the_motion() {
        let mut s = Supervisor::new(SupervisorConfig::default(), Mode::Autonomous, "run2");
        s.begin_sensing(0.0);
        s.plan_ready("p1", "h-p1", 0.0);
        let o = s.overload("AR coxat at -3210 mA", 1.0);
        assert_eq!(states(&o), vec![State::Aborting, State::ReturningToStance]);
        assert_eq!(o.action, Some(Action::ReturnToStance));
    }

    #[test]
    fn mode_change_needs_the_lease_and_drops_a_waiting_plan() {
        let mut s = supervised();
        assert_eq!(
            s.command("ann", &Command::SetMode { mode: Mode::Autonomous }, 0.0),
            Err(RequestError::LeaseRequired)
        );
        s.command("ann", &Command::LeaseTake { force: false }, 0.0).ok();
        s.begin_sensing(0.0);
        s.plan_ready("p1", "h-p1", 0.0);
        assert!(s.command("ann", &Command::SetMode { mode: Mode::Autonomous }, 0.1).is_ok());
        assert_eq!(s.mode(), Mode::Autonomous);
        assert_eq!(s.state(), State::Idle);
    }
}
