//! The agent's control loop on the simulated robot, on simulated time, without a network:
//! commands go in as they would from the Zenoh queryable, everything published is read back.

use legi_agent::config::AgentConfig;
use legi_agent::control::{AttemptOutcome, ChannelOutbox, ControlLoop, Inbound, LoopParts, Outgoing};
use legi_agent::supervisor::{Mode, State};
use legi_core::{LegId, ManualClock, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::Behaviour;
use legi_perception::{Detector, PerceptionConfig};
use legi_protocol::{Command, CommandRequest, EventKind, MotionPhase, ReplyResult, RequestError};
use legi_sim::SimRobot;
use std::sync::mpsc::{self, Receiver, Sender};

struct Rig {
    lp: ControlLoop<'static, SimRobot>,
    out: Receiver<Outgoing>,
    _inbox: Sender<Inbound>,
    seen: Vec<Outgoing>,
}

fn model() -> &'static RobotModel {
    Box::leak(Box::new(RobotModel::bullet()))
}

fn rig(scenario: &str, mode: Mode, tweak: impl FnOnce(&mut AgentConfig)) -> Rig {
    rig_with(scenario, mode, Behaviour::builtin("push_aside_near").unwrap(), tweak)
}

fn rig_with(scenario: &str, mode: Mode, behaviour: Behaviour, tweak: impl FnOnce(&mut AgentConfig)) -> Rig {
    rig_in(within_reach(scenario, [0.42, 0.05]), mode, behaviour, tweak)
}

/// Built-in scenario `name` with its object's centre moved to `xy` (m), where a front leg reaches
/// it with no body posing: at the built-in placements (Table 1) the
/// push needs posing or stepping and the planner refuses it (`contact_reach`). These tests are
/// about the loop around the push, not about reach.
fn within_reach(name: &str, xy: [f64; 2]) -> legi_sim::Scenario {
    let mut sc = legi_sim::Scenario::builtin(name).unwrap();
    sc.objects[0].centre_m = xy;
    sc
}

fn rig_in(mut sc: legi_sim::Scenario, mode: Mode, behaviour: Behaviour, tweak: impl FnOnce(&mut AgentConfig)) -> Rig {
    let scenario = sc.name.clone();
    let model = model();
    let mut cfg = AgentConfig { robot_id: "t1".into(), mode, ..Default::default() };
    cfg.robot.realtime = false;
    tweak(&mut cfg);
    // Half the D435's rows and columns: the box is still hundreds of voxels, the test is 4x faster.
    sc.camera.decimation = 2;
    let robot = SimRobot::new(model.clone(), sc, 7).unwrap();
    let (out_tx, out) = mpsc::channel();
    let (inbox_tx, inbox) = mpsc::channel();
    let lp = ControlLoop::new(LoopParts {
        robot,
        robot_name: format!("sim:{scenario}"),
        model,
        detector: Detector::new(PerceptionConfig::default()).unwrap(),
        behaviour,
        alternative: None,
        config: cfg,
        clock: Box::new(ManualClock::default()),
        wall_ns: Box::new(|| 0),
        outbox: Box::new(ChannelOutbox::new(out_tx)),
        inbox,
        observers: Vec::new(),
    })
    .unwrap();
    Rig { lp, out, _inbox: inbox_tx, seen: Vec::new() }
}

impl Rig {
    fn collect(&mut self) {
        while let Ok(m) = self.out.try_recv() {
            self.seen.push(m);
        }
    }

    fn state(&self) -> State {
        self.lp.supervisor().state()
    }

    /// Steps until `done` holds; panics with the events so far after `max_s` of robot time.
    fn run_until(&mut self, max_s: f64, mut done: impl FnMut(&Rig) -> bool) {
        let t0 = self.lp.robot().time();
        while !done(self) {
            assert!(
                self.lp.robot().time() - t0 < max_s,
                "not reached within {max_s} s; state {:?}; events:\n{}",
                self.state(),
                self.event_texts().join("\n")
            );
            self.lp.step().unwrap();
            self.collect();
        }
    }

    fn steps(&mut self, n: usize) {
        for _ in 0..n {
            self.lp.step().unwrap();
        }
        self.collect();
    }

    fn cmd(&mut self, operator: &str, command: Command) -> ReplyResult {
        let r = self.lp.handle(&CommandRequest::new("t1", operator, command)).unwrap().result;
        self.collect();
        r
    }

    /// An approval of `plan_id` as an operator would send it: the plan's hash as published,
    /// under the lease's current epoch.
    fn approval(&self, plan_id: impl Into<String>) -> Command {
        let plan_id = plan_id.into();
        let plan_hash = self.lp.plan_hash(&plan_id).unwrap_or("none").to_string();
        let lease_epoch = self.lp.supervisor().lease().map_or(0, |l| l.epoch);
        Command::Approve { plan_id, plan_hash, lease_epoch }
    }

    fn events(&self) -> Vec<&legi_protocol::Event> {
        self.seen.iter().filter_map(|m| if let Outgoing::Event(e) = m { Some(e.as_ref()) } else { None }).collect()
    }

    fn event_texts(&self) -> Vec<String> {
        self.events().iter().map(|e| e.text.clone()).collect()
    }

    fn pending(&self) -> String {
        self.lp.supervisor().pending_plan().map(str::to_owned).unwrap_or_default()
    }

    fn leg_at_stance(&self, leg: LegId, model: &RobotModel) -> bool {
        let q = self.lp.robot().joint_positions(leg);
        let l = model.leg(leg);
        (l.fk(&q).translation.vector - l.fk(&l.stance_joints()).translation.vector).norm() < 0.01
    }
}

fn error_code(r: &ReplyResult) -> String {
    match r {
        ReplyResult::Error { error, .. } => error.code(),
        ReplyResult::Ack { .. } => "ack".into(),
    }
}

#[test]
fn supervised_plan_waits_for_the_lease_holder_and_runs_when_approved() {
    // A lease long enough for the whole push: lease loss has its own test.
    let mut r = rig("object2_carpet", Mode::Supervised, |c| c.supervisor.lease_ttl_s = 120.0);
    let start_obj = r.lp.robot().object_states()[0].pose.translation;
    r.run_until(3.0, |r| r.state() == State::AwaitingApproval);
    let plan = r.pending();
    assert!(plan.starts_with("t1-0-p"), "{plan}: robot, run (the wall clock is 0 here), number");
    // The plan was published before the approval was asked for, and says it waits.
    assert!(r.seen.iter().any(|m| matches!(m, Outgoing::Plan(p) if p.plan_id == plan && p.awaiting_approval)));

    assert_eq!(error_code(&r.cmd("ann", r.approval(plan.clone()))), "lease_required");
    assert_eq!(error_code(&r.cmd("ann", Command::LeaseTake { force: false })), "ack");
    assert_eq!(error_code(&r.cmd("bob", r.approval(plan.clone()))), "lease_held_by");
    assert_eq!(error_code(&r.cmd("bob", Command::LeaseTake { force: false })), "lease_held_by");
    assert_eq!(error_code(&r.cmd("ann", r.approval("t1-p999"))), "unknown_plan");
    assert_eq!(r.state(), State::AwaitingApproval, "refusals change nothing");
    assert_eq!(error_code(&r.cmd("ann", r.approval(plan.clone()))), "ack");
    assert_eq!(r.state(), State::Executing);

    r.run_until(30.0, |r| r.state() == State::Idle);
    let ev = r.events();
    let ended: Vec<_> = ev
        .iter()
        .filter_map(|e| {
            if let EventKind::MotionEnded { phase, outcome, .. } = &e.kind {
                Some((*phase, outcome.clone()))
            } else {
                None
            }
        })
        .collect();
    assert_eq!(
        ended,
        vec![(MotionPhase::Push, "completed".to_string()), (MotionPhase::Recovery, "completed".to_string())]
    );
    // Telemetry: every push tick is in an effort batch, in order.
    let ticks: Vec<u64> = r
        .seen
        .iter()
        .filter_map(|m| if let Outgoing::Efforts(b) = m { Some(b) } else { None })
        .filter(|b| b.phase == MotionPhase::Push)
        .flat_map(|b| b.samples.iter().map(|s| s.tick))
        .collect();
    assert!(ticks.len() > 100, "{} push ticks", ticks.len());
    assert!(ticks.windows(2).all(|w| w[1] == w[0] + 1), "effort ticks are consecutive");
    let end_obj = r.lp.robot().object_states()[0].pose.translation;
    let moved = ((end_obj[0] - start_obj[0]).powi(2) + (end_obj[1] - start_obj[1]).powi(2)).sqrt();
    assert!(moved > 0.02, "the box moved {moved} m");
    let m = model();
    assert!(r.leg_at_stance(LegId::AL, m) && r.leg_at_stance(LegId::AR, m));
}

#[test]
fn lease_loss_during_a_supervised_motion_returns_the_leg_to_stance() {
    let mut r = rig("object2_carpet", Mode::Supervised, |c| c.supervisor.lease_ttl_s = 1.0);
    r.run_until(3.0, |r| r.state() == State::AwaitingApproval);
    let plan = r.pending();
    r.cmd("ann", Command::LeaseTake { force: false });
    assert_eq!(error_code(&r.cmd("ann", r.approval(plan))), "ack");
    // No heartbeat from ann: the lease lapses after 1 s and the push is abandoned.
    r.run_until(3.0, |r| r.state() == State::ReturningToStance);
    assert!(r.event_texts().iter().any(|t| t.contains("lease holder ann lost")), "{:?}", r.event_texts());
    r.run_until(20.0, |r| r.state() == State::Idle);
    let m = model();
    assert!(r.leg_at_stance(LegId::AL, m) && r.leg_at_stance(LegId::AR, m));
}

#[test]
fn an_expired_or_superseded_plan_cannot_be_approved() {
    let mut r = rig("object2_carpet", Mode::Supervised, |c| c.supervisor.approval_timeout_s = 0.5);
    r.run_until(3.0, |r| r.state() == State::AwaitingApproval);
    let first = r.pending();
    r.cmd("ann", Command::LeaseTake { force: false });
    r.run_until(2.0, |r| r.event_texts().iter().any(|t| t.contains("expired without approval")));
    // The next frame plans again, under a new id; the old one is stale.
    r.run_until(2.0, |r| r.state() == State::AwaitingApproval && r.pending() != first);
    r.cmd("ann", Command::Heartbeat);
    assert_ne!(r.pending(), first);
    let reply = r.cmd("ann", r.approval(first));
    match reply {
        ReplyResult::Error { error: RequestError::StalePlan { reason, .. }, .. } => {
            assert!(reason.contains("timed out"), "{reason}")
        }
        other => panic!("expected stale_plan, got {other:?}"),
    }
    assert_eq!(r.state(), State::AwaitingApproval);
}

#[test]
fn autonomous_mode_pushes_at_once_and_abort_returns_to_stance() {
    let mut r = rig("object2_carpet", Mode::Autonomous, |_| {});
    r.run_until(3.0, |r| r.state() == State::Executing);
    r.steps(80);
    // Abort needs no lease: anyone, any state.
    assert_eq!(error_code(&r.cmd("carl", Command::Abort)), "ack");
    assert_eq!(r.state(), State::ReturningToStance);
    r.run_until(20.0, |r| r.state() == State::Idle);
    let kinds: Vec<String> = r
        .events()
        .iter()
        .filter_map(|e| {
            if let EventKind::MotionEnded { phase, outcome, .. } = &e.kind {
                Some(format!("{phase:?} {outcome}"))
            } else {
                None
            }
        })
        .collect();
    assert_eq!(kinds, vec!["Push stopped", "Recovery completed"]);
    let m = model();
    assert!(r.leg_at_stance(LegId::AL, m));
}

#[test]
fn estop_freezes_the_legs_and_release_walks_them_back() {
    let mut r = rig("object2_carpet", Mode::Autonomous, |_| {});
    r.run_until(3.0, |r| r.state() == State::Executing);
    r.steps(100);
    assert_eq!(error_code(&r.cmd("dee", Command::Estop)), "ack");
    assert_eq!(r.state(), State::Stopped);
    let before = r.lp.robot().joint_positions(LegId::AL);
    r.steps(100);
    let after = r.lp.robot().joint_positions(LegId::AL);
    let drift = before.iter().zip(after).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(drift < 0.02, "joints held within {drift} rad during the stop");
    assert_eq!(error_code(&r.cmd("dee", r.approval("t1-p1"))), "lease_required");
    assert_eq!(error_code(&r.cmd("dee", Command::LeaseTake { force: false })), "ack");
    assert_eq!(error_code(&r.cmd("dee", r.approval("t1-p1"))), "e_stopped");
    assert_eq!(error_code(&r.cmd("dee", Command::ReleaseEstop)), "ack");
    // The leg was frozen mid-push: released, it walks back to stance before anything else.
    r.run_until(1.0, |r| r.state() == State::ReturningToStance);
    r.run_until(20.0, |r| r.state() == State::Idle);
    let m = model();
    assert!(r.leg_at_stance(LegId::AL, m));
}

#[test]
fn an_immovable_box_trips_the_overload_monitor_before_any_motor_shuts_down() {
    let mut r = rig("immovable_box", Mode::Autonomous, |c| c.legipulation.max_attempts = 1);
    r.run_until(30.0, |r| r.events().iter().any(|e| matches!(e.kind, EventKind::Overload { .. })));
    r.run_until(20.0, |r| r.state() == State::Idle);
    let ev = r.events();
    let peak = ev
        .iter()
        .find_map(|e| if let EventKind::Overload { effort_ma, .. } = e.kind { Some(effort_ma) } else { None })
        .unwrap();
    assert!(peak.abs() > 3200.0 && peak.abs() < 3500.0, "{peak}");
    assert!(!ev.iter().any(|e| matches!(e.kind, EventKind::MotorShutdown { .. } | EventKind::Fault { .. })));
    // One attempt allowed: the robot says it gives up rather than pushing forever.
    r.steps(100);
    assert!(r.event_texts().iter().any(|t| t.contains("still in the path")), "{:?}", r.event_texts());
    assert_eq!(r.state(), State::Idle);
}

#[test]
fn refused_requests_are_logged_and_change_nothing() {
    let mut r = rig("object2_carpet", Mode::Supervised, |_| {});
    r.run_until(3.0, |r| r.state() == State::AwaitingApproval);
    let tx = r._inbox.clone();
    tx.send(Inbound::Refused {
        request_id: Some("q1".into()),
        error: RequestError::MalformedRequest { detail: "x".into() },
    })
    .unwrap();
    r.steps(1);
    assert_eq!(r.state(), State::AwaitingApproval);
    assert!(r.events().iter().any(|e| matches!(&e.kind, EventKind::Refused { request_id: Some(q), .. } if q == "q1")));
    assert_eq!(error_code(&r.cmd("ann", Command::ReleaseEstop)), "not_stopped");
    assert_eq!(r.state(), State::AwaitingApproval);
}

#[test]
fn a_command_whose_sender_gave_up_is_never_executed() {
    let mut r = rig("object2_carpet", Mode::Supervised, |_| {});
    r.steps(1);
    let tx = r._inbox.clone();
    let (reply, answers) = mpsc::channel();
    let past = Some(std::time::Instant::now() - std::time::Duration::from_millis(1));
    let request = CommandRequest::new("t1", "ann", Command::LeaseTake { force: false });
    tx.send(Inbound::Command { request, reply: reply.clone(), deadline: past }).unwrap();
    r.steps(1);
    assert!(r.lp.supervisor().lease().is_none(), "a request past its deadline took the lease");
    assert!(answers.try_recv().is_err(), "the link has answered it already; the loop sends nothing");
    let logged = r.events().iter().any(|e| {
        matches!(&e.kind, EventKind::Refused { operator: Some(o), error: RequestError::AgentUnavailable { detail }, .. }
            if o == "ann" && detail.contains("not executed"))
    });
    assert!(logged, "{:?}", r.event_texts());
    // Positive control: the same request within its deadline is carried out.
    let future = Some(std::time::Instant::now() + std::time::Duration::from_secs(60));
    let request = CommandRequest::new("t1", "ann", Command::LeaseTake { force: false });
    tx.send(Inbound::Command { request, reply, deadline: future }).unwrap();
    r.steps(1);
    assert_eq!(r.lp.supervisor().lease().map(|l| l.holder.as_str()), Some("ann"));
    assert!(matches!(answers.try_recv().unwrap().result, ReplyResult::Ack { .. }));
}

#[test]
fn a_request_sent_again_gets_its_first_reply_and_runs_once() {
    let mut r = rig("object2_carpet", Mode::Supervised, |_| {});
    r.steps(1);
    let mut take = CommandRequest::new("t1", "ann", Command::LeaseTake { force: false });
    take.request_id = Some("ann-1".into());
    let first = r.lp.handle(&take).unwrap();
    let again = r.lp.handle(&take).unwrap();
    assert_eq!(again, first, "the same request again is answered with its first reply");
    r.collect();
    let takes = r
        .events()
        .iter()
        .filter(|e| matches!(&e.kind, EventKind::Command { command, .. } if command.name() == "lease_take"))
        .count();
    assert_eq!(takes, 1, "executed once");
    // The id reused for another command is refused; bob may use the same id for his own.
    let mut other = CommandRequest::new("t1", "ann", Command::LeaseRelease);
    other.request_id = Some("ann-1".into());
    assert_eq!(error_code(&r.lp.handle(&other).unwrap().result), "duplicate_request_id");
    assert_eq!(r.lp.supervisor().lease().map(|l| l.holder.as_str()), Some("ann"), "nothing changed");
    let mut bobs = CommandRequest::new("t1", "bob", Command::Abort);
    bobs.request_id = Some("ann-1".into());
    assert_eq!(error_code(&r.lp.handle(&bobs).unwrap().result), "ack");
}

#[test]
fn a_published_plan_carries_the_hash_of_its_content() {
    use sha2::Digest;
    let mut r = rig("object2_carpet", Mode::Supervised, |_| {});
    r.run_until(3.0, |r| r.state() == State::AwaitingApproval);
    let msg = r
        .seen
        .iter()
        .find_map(|m| if let Outgoing::Plan(p) = m { Some(p.clone()) } else { None })
        .expect("a plan published");
    // The hash is of this very plan as serialized on the wire (compact JSON, field order of the
    // schema): not of another plan, and not of the message around it.
    let digest = sha2::Sha256::digest(serde_json::to_vec(&msg.plan).unwrap());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(msg.plan_hash, hex);
    let around = sha2::Sha256::digest(serde_json::to_vec(&msg).unwrap());
    assert_ne!(msg.plan_hash, around.iter().map(|b| format!("{b:02x}")).collect::<String>());
    r.cmd("ann", Command::LeaseTake { force: false });
    let wrong = Command::Approve { plan_id: msg.plan_id.clone(), plan_hash: "0".repeat(64), lease_epoch: 1 };
    assert_eq!(error_code(&r.cmd("ann", wrong)), "plan_hash_mismatch");
    assert_eq!(r.state(), State::AwaitingApproval);
}

#[test]
fn an_estop_waiting_with_other_commands_is_served_first() {
    let mut r = rig("object2_carpet", Mode::Supervised, |_| {});
    r.steps(1);
    let tx = r._inbox.clone();
    let (reply, _answers) = mpsc::channel();
    for (op, c) in [("ann", Command::LeaseTake { force: false }), ("bob", Command::Abort), ("cy", Command::Estop)] {
        tx.send(Inbound::command(CommandRequest::new("t1", op, c), reply.clone())).unwrap();
    }
    r.steps(1);
    let order: Vec<&str> = r
        .events()
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Command { command, .. } => Some(command.name()),
            _ => None,
        })
        .collect();
    assert_eq!(order, ["estop", "lease_take", "abort"], "E-Stop first, the rest in arrival order");
    assert_eq!(r.state(), State::Stopped);
}

#[test]
fn a_requested_shutdown_mid_push_returns_to_stance_first() {
    let mut r = rig("object2_carpet", Mode::Autonomous, |_| {});
    r.run_until(3.0, |r| r.state() == State::Executing);
    r.steps(50);
    r.lp.request_shutdown().unwrap();
    r.run_until(20.0, |r| r.lp.finished());
    assert!(r.events().iter().any(|e| matches!(e.kind, EventKind::Stopping { .. })));
    let m = model();
    assert!(r.leg_at_stance(LegId::AL, m));
}

#[test]
fn a_plan_is_superseded_when_the_obstacle_moves_and_withdrawn_when_it_goes() {
    let mut r = rig("object2_carpet", Mode::Supervised, |_| {});
    r.run_until(3.0, |r| r.state() == State::AwaitingApproval);
    let first = r.pending();
    r.cmd("ann", Command::LeaseTake { force: false });
    // Someone slides the box 4 cm to the right: the waiting plan no longer fits it.
    r.lp.robot().hand().displace_object(0, [0.0, -0.04, 0.0]);
    r.run_until(2.0, |r| r.state() == State::AwaitingApproval && r.pending() != first);
    match r.cmd("ann", r.approval(first.clone())) {
        ReplyResult::Error { error: RequestError::StalePlan { reason, .. }, .. } => {
            assert!(reason.contains("superseded"), "{reason}")
        }
        other => panic!("expected stale_plan, got {other:?}"),
    }
    // Then it is carried out of view: the plan is withdrawn and the robot is idle.
    let second = r.pending();
    r.lp.robot().hand().displace_object(0, [0.0, -2.0, 0.0]);
    r.run_until(2.0, |r| r.state() == State::Idle);
    assert!(r.event_texts().iter().any(|t| t.contains("no longer in the path")), "{:?}", r.event_texts());
    assert!(matches!(
        r.cmd("ann", r.approval(second)),
        ReplyResult::Error { error: RequestError::StalePlan { .. }, .. }
    ));
}

#[test]
fn the_mode_switches_at_run_time_with_the_lease() {
    let mut r = rig("object2_carpet", Mode::Supervised, |_| {});
    r.run_until(3.0, |r| r.state() == State::AwaitingApproval);
    assert_eq!(error_code(&r.cmd("ann", Command::SetMode { mode: Mode::Autonomous })), "lease_required");
    r.cmd("ann", Command::LeaseTake { force: false });
    assert_eq!(error_code(&r.cmd("ann", Command::SetMode { mode: Mode::Autonomous })), "ack");
    // The plan shown for approval is not silently run by the switch; the next one runs at once.
    assert_eq!(r.state(), State::Idle);
    r.run_until(2.0, |r| r.state() == State::Executing);
    assert_eq!(r.lp.supervisor().mode(), Mode::Autonomous);
    // Someone else takes the lease over explicitly and switches back; the push goes on.
    assert_eq!(error_code(&r.cmd("bob", Command::LeaseTake { force: true })), "ack");
    assert_eq!(error_code(&r.cmd("ann", Command::SetMode { mode: Mode::Supervised })), "lease_held_by");
    assert_eq!(error_code(&r.cmd("bob", Command::SetMode { mode: Mode::Supervised })), "ack");
    assert_eq!(r.state(), State::Executing);
}

impl Rig {
    /// Steps until the loop reports the end of an attempt; returns its outcome.
    fn until_attempt_ends(&mut self, max_s: f64) -> AttemptOutcome {
        let before = self.lp.last_attempt().1;
        self.run_until(max_s, |r| r.lp.last_attempt().1 > before);
        self.lp.last_attempt().0.map(|a| a.outcome.clone()).unwrap()
    }

    fn object_y(&self) -> f64 {
        self.lp.robot().object_states()[0].pose.translation[1]
    }
}

#[test]
fn every_attempt_ends_with_a_report_of_how() {
    // Completed: the push ran and the legs came back.
    let mut r = rig("object2_carpet", Mode::Autonomous, |_| {});
    assert_eq!(r.until_attempt_ends(30.0), AttemptOutcome::Completed);
    let (a, n) = r.lp.last_attempt();
    let a = a.unwrap();
    assert_eq!(n, 1);
    assert!(a.push.as_ref().is_some_and(|p| p.ticks > 100) && a.recovery.is_some(), "{:?}", a.motion_ticks());
    assert!(a.look.outcome.is_ok() && a.plan.accepted);
    assert_eq!(r.state(), State::Idle);

    // Not approved: an operator aborts the plan waiting for approval; nothing moved.
    let mut r = rig("object2_carpet", Mode::Supervised, |_| {});
    r.run_until(3.0, |r| r.state() == State::AwaitingApproval);
    assert!(r.lp.attempt_under_way());
    r.cmd("ann", Command::Abort);
    let (a, n) = r.lp.last_attempt();
    assert_eq!((a.map(|a| &a.outcome), n), (Some(&AttemptOutcome::NotApproved), 1));
    assert!(a.is_some_and(|a| a.push.is_none()));
    assert!(!r.lp.attempt_under_way());

    // Stopped: an E-Stop mid-push freezes the legs and ends the attempt at once.
    let mut r = rig("object2_carpet", Mode::Autonomous, |_| {});
    r.run_until(3.0, |r| r.state() == State::Executing);
    r.steps(30);
    r.cmd("dee", Command::Estop);
    let (a, n) = r.lp.last_attempt();
    assert_eq!(n, 1, "ended at once");
    match a.map(|a| &a.outcome) {
        Some(AttemptOutcome::Stopped { reason }) => assert!(reason.contains("emergency stop by dee"), "{reason}"),
        other => panic!("expected stopped, got {other:?}"),
    }
    assert!(a.is_some_and(|a| a.push.as_ref().is_some_and(|p| p.ticks >= 30) && a.recovery.is_none()));
}

#[test]
fn a_plan_that_fails_its_checks_ends_the_attempt_and_moves_nothing() {
    // Object 1 with the tarsus held normal to the ground: the tibia meets the body's corner
    // (from the stance; stepping off, which would look for a stand-off).
    let sc = legi_sim::Scenario::builtin("object1_carpet").unwrap();
    let mut r = rig_in(sc, Mode::Autonomous, Behaviour::builtin("push_aside_near").unwrap(), |c| {
        c.legipulation.stepping = false
    });
    let y0 = r.object_y();
    match r.until_attempt_ends(3.0) {
        AttemptOutcome::PlanRejected { failed } => {
            assert!(failed.iter().any(|f| f.starts_with("collision_body")), "{failed:?}")
        }
        other => panic!("expected a rejected plan, got {other:?}"),
    }
    assert_eq!(r.state(), State::Idle);
    assert!((r.object_y() - y0).abs() < 1e-4, "untouched: {y0} -> {}", r.object_y());
    assert!(!r.events().iter().any(|e| matches!(e.kind, EventKind::MotionStarted { .. })));
}

#[test]
fn an_obstacle_outside_the_corridor_is_left_alone() {
    // The box 0.27 m further right: its near face 2 cm clear of the corridor (body width 0.14 m
    // plus the 0.10 m margins each side), still in the camera's view.
    let mut sc = legi_sim::Scenario::builtin("object2_carpet_far").unwrap();
    sc.objects[0].centre_m[1] -= 0.27;
    let mut r = rig_in(sc, Mode::Autonomous, Behaviour::builtin("push_aside_near").unwrap(), |_| {});
    r.steps(50);
    let look = r.lp.last_look().unwrap();
    assert!(look.report.outcome.is_ok(), "the camera sees it: {:?}", look.report.outcome);
    assert!(!look.in_path);
    assert_eq!(look.nothing_to_do(), Some(AttemptOutcome::OutsideThePath));
    assert!(!r.lp.attempt_under_way() && r.lp.last_attempt().1 == 0);
    assert_eq!(r.state(), State::Idle);
}

/// A push the front-right leg can reach: round to the object's right face at its centre (key
/// point 3), then sweep it to the left. Same format as agent/behaviours/push_aside.toml.
const PUSH_LEFT: &str = r#"
name = "push_left_test"
description = "Front-right leg: to a safe pose, then a cubic sweep through key point 3 pushing the obstacle left."
key_point = 3

[[legs]]
leg = "AR"
safe = { frame = "body", offset = [0.35, -0.25, -0.10] }

[[legs.segments]]
name = "stance_to_safe"
curve = "quadratic"
through = "paper"
points = [
    { frame = "current" },
    { frame = "stance_tip", offset = [0.03, 0.02, 0.12] },
    { frame = "safe" },
]
duration = 1.5
orientation = "down"

[[legs.segments]]
name = "sweep"
curve = "cubic"
through = "paper"
contact = true
points = [
    { frame = "current" },
    { frame = "key_point:3", offset = [-0.03, -0.05, -0.015] },
    { frame = "key_point:3", offset = [-0.03, 0.06, -0.015] },
    { frame = "key_point:3", offset = [-0.03, 0.10, -0.015] },
]
duration = 3.0
orientation = "down"
"#;

#[test]
fn a_behaviour_from_a_file_runs_on_the_other_leg_and_pushes_the_other_way() {
    let sc = within_reach("object2_carpet", [0.42, -0.05]);
    let mut r = rig_in(sc, Mode::Autonomous, Behaviour::from_toml_str(PUSH_LEFT).unwrap(), |_| {});
    let y0 = r.object_y();
    assert_eq!(r.until_attempt_ends(30.0), AttemptOutcome::Completed);
    let moved = r.object_y() - y0;
    assert!(moved > 0.05, "the box moved {moved} m to the left");
    assert!(!r.lp.robot().any_shutdown() && !r.lp.robot().snapshot().fallen);
    assert!(r.leg_at_stance(LegId::AR, model()));
}

#[test]
fn a_push_the_leg_cannot_reach_is_refused_and_moves_nothing() {
    // Key point 5 of the Table 1 box is ~0.14 m out of the Bullet proxy leg's reach: the plan
    // is refused (contact_reach) instead of running a sweep whose clamped tip never meets it
    // (stepping off: the refusal from the stance is the subject).
    for name in ["object2_carpet", "object2_carpet_far"] {
        let sc = legi_sim::Scenario::builtin(name).unwrap();
        let mut r = rig_in(sc, Mode::Autonomous, Behaviour::builtin("push_aside").unwrap(), |c| {
            c.legipulation.stepping = false
        });
        let y0 = r.object_y();
        match r.until_attempt_ends(3.0) {
            AttemptOutcome::PlanRejected { failed } => {
                assert!(failed.iter().any(|f| f.starts_with("contact_reach")), "{name}: {failed:?}")
            }
            other => panic!("{name}: expected a refusal, got {other:?}"),
        }
        assert!((r.object_y() - y0).abs() < 1e-4, "{name}: {} -> {}", y0, r.object_y());
        assert!(r.lp.attempts_exhausted(), "{name}: the same plan is not tried again");
    }
}

/// Approves every plan, counting what it was shown.
struct Approver(Vec<String>);

impl legi_agent::local::LocalOperator for Approver {
    fn approve(&mut self, plan: &legi_legipulation::Plan, plan_id: &str) -> bool {
        assert!(plan.accepted, "only an accepted plan is put to the operator");
        self.0.push(plan_id.to_string());
        true
    }
}

#[test]
fn a_local_operators_approval_is_a_command_like_any_other() {
    use legi_agent::local::{run_attempts, Nobody, SimAttempt};
    let model = model();
    let mut config = AgentConfig { robot_id: "t1".into(), mode: Mode::Supervised, ..Default::default() };
    config.robot.realtime = false;
    let setup = |config: AgentConfig| {
        let mut scenario = within_reach("object2_carpet", [0.42, 0.05]);
        scenario.camera.decimation = 2;
        SimAttempt {
            model,
            scenario,
            seed: 7,
            config,
            behaviour: Behaviour::builtin("push_aside_near").unwrap(),
            settle_s: 0.2,
        }
    };
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut yes = Approver(Vec::new());
    let run = run_attempts(setup(config.clone()), Vec::new(), &mut yes, &stop).unwrap();
    // One push does not clear the path from here: the second look sees it still blocked and
    // re-plans; the operator is asked once about each plan that passed its checks.
    let accepted: Vec<&str> = run.attempts.iter().filter(|a| a.plan.accepted).map(|a| a.plan_id.as_str()).collect();
    assert_eq!(yes.0, accepted, "asked once per plan");
    assert!(yes.0[0].starts_with("t1-") && yes.0[0].ends_with("-p1"), "{}: robot, run, first plan", yes.0[0]);
    assert!(run.attempts.len() >= 2, "a second look and a new plan");
    assert_eq!(run.attempts[0].outcome, AttemptOutcome::Completed);
    let first = run.judgements[0];
    assert!(first.after_attempt == 1 && !first.robot_says_clear && !first.truly_clear, "{first:?}");
    assert!(run.attempts[0].motion_ticks() > 100);
    assert!(!run.interrupted && !run.traces.effort.is_empty());

    // Nobody to ask: the plan is declined (an abort, through the same inbox) and nothing moves.
    let run = run_attempts(setup(config), Vec::new(), &mut Nobody, &stop).unwrap();
    assert_eq!(run.outcome, AttemptOutcome::NotApproved);
    assert!(run.traces.effort.is_empty());
    let moved = run.robot.object_states()[0].pose.translation[1] - run.start_objects[0].pose.translation[1];
    assert!(moved.abs() < 1e-3, "{moved}");
}

#[test]
fn the_second_look_sees_a_cleared_and_an_uncleared_box() {
    let corridor = legi_legipulation::Corridor::for_model(model(), legi_legipulation::Corridor::MARGIN_M);
    for cleared in [false, true] {
        let mut r = rig("object2_carpet", Mode::Autonomous, |c| c.legipulation.max_attempts = 1);
        let hand = r.lp.robot().hand();
        assert_eq!(r.until_attempt_ends(30.0), AttemptOutcome::Completed);
        if cleared {
            // Someone carries the box on, 0.30 m to the right: off the path, still in view.
            hand.displace_object(0, [0.0, -0.30, 0.0]);
        }
        // The hand acts at the next tick, after that tick's frame: judge the frame after it.
        let frame = r.lp.last_look().map_or(0, |l| l.frame);
        r.run_until(2.0, |r| r.lp.last_look().is_some_and(|l| l.frame > frame + 1));
        let look = r.lp.last_look().unwrap();
        let truly = legi_agent::local::truly_clear(r.lp.robot(), &corridor);
        assert_eq!(truly, cleared, "ground truth");
        assert_eq!(!look.in_path, cleared, "the robot's own look: {:?}", look.report.outcome);
        if !cleared {
            // Blocked, and no attempt left: it says so and does not push again.
            assert!(r.lp.attempts_exhausted());
            r.steps(100);
            assert_eq!(r.lp.last_attempt().1, 1);
        }
    }
}

#[test]
fn a_posed_plan_runs_in_the_simulator_with_the_standing_feet_planted() {
    use legi_legipulation::motion::{run_trajectory, JointTrajectory};
    let model = model();
    let planner = legi_legipulation::Planner::new(
        model,
        // The feet and the body here, not the motors' headroom (their own test is in
        // legipulation's planning tests).
        legi_legipulation::PlanConfig { posing: true, posing_effort_fraction: 1.15, ..Default::default() },
    )
    .unwrap();
    let far = legi_legipulation::ObstacleTarget::from_box([0.51, -0.03, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let plan = planner.plan(&Behaviour::builtin("push_aside_clear").unwrap(), Some(&far)).unwrap();
    assert!(plan.accepted && plan.posing.is_some());
    // On an empty floor: the feet, the body and the stability, not the push.
    let mut sc = legi_sim::Scenario::builtin("object2_carpet").unwrap();
    sc.objects.clear();
    let mut robot = SimRobot::new(model.clone(), sc, 1).unwrap();
    for _ in 0..20 {
        robot.wait_tick().unwrap();
    }
    let feet0: Vec<[f64; 3]> = robot.snapshot().tips.iter().map(|t| t.actual).collect();
    let world_tip = |r: &SimRobot, leg: LegId| {
        let s = r.snapshot();
        let b = legi_legipulation::posing::pose_isometry(&s.body);
        let t = s.tips[leg.index()].actual;
        b * nalgebra::Point3::new(t[0], t[1], t[2])
    };
    let mut worst_slip: f64 = 0.0;
    let mut posed = false;
    let traj = JointTrajectory::from_plan(&plan);
    assert_eq!(traj.legs.len(), 6, "the standing legs are commanded too");
    run_trajectory(&mut robot, &traj, &mut |_| None, &mut |r: &SimRobot, _| {
        posed |= r.snapshot().body.yaw.abs() > 0.1;
        for leg in LegId::ALL.into_iter().filter(|l| *l != LegId::AL) {
            let f0 = feet0[leg.index()];
            let w = world_tip(r, leg);
            worst_slip = worst_slip.max(((w.x - f0[0]).powi(2) + (w.y - f0[1]).powi(2)).sqrt());
        }
    })
    .unwrap();
    let s = robot.snapshot();
    assert!(posed, "the body turned");
    assert_eq!(s.body, legi_core::BodyPose::NEUTRAL, "and came back");
    assert!(worst_slip < 0.003, "a planted foot slipped {worst_slip} m");
    assert!(!s.fallen && s.min_margin_m > 0.0, "margin {}", s.min_margin_m);
    println!("posed plan: peak efforts {:?}", s.peak_effort_ma);
}

#[test]
fn a_stepped_plan_walks_pushes_and_walks_back_in_the_simulator_with_no_slipping_foot() {
    use legi_legipulation::motion::{run_trajectory, JointTrajectory};
    let model = model();
    let planner =
        legi_legipulation::Planner::new(model, legi_legipulation::PlanConfig { stepping: true, ..Default::default() })
            .unwrap();
    // The centre-read Table 1 box: out of push_aside_near's reach from the stance.
    let sc = legi_sim::Scenario::builtin("object2_carpet").unwrap();
    let centre = legi_legipulation::ObstacleTarget::from_box([0.36, -0.03, 0.0575], [0.30, 0.224, 0.115], 0.0);
    let plan = planner.plan(&Behaviour::builtin("push_aside_near").unwrap(), Some(&centre)).unwrap();
    let steps = plan.posing.as_ref().map(|p| p.steps.clone()).unwrap_or_default();
    assert!(plan.accepted && !steps.is_empty(), "a stepped plan");
    let mut robot = SimRobot::new(model.clone(), sc, 1).unwrap();
    for _ in 0..20 {
        robot.wait_tick().unwrap();
    }
    let box0 = robot.object_states()[0].pose.translation;
    let world_tip = |r: &SimRobot, leg: LegId| {
        let s = r.snapshot();
        let b = legi_legipulation::posing::pose_isometry(&s.body);
        let t = s.tips[leg.index()].actual;
        b * nalgebra::Point3::new(t[0], t[1], t[2])
    };
    let mut placed: Vec<nalgebra::Point3<f64>> = LegId::ALL.iter().map(|l| world_tip(&robot, *l)).collect();
    let mut worst_slip: f64 = 0.0;
    let mut worst_at = (LegId::AL, 0.0);
    let mut farthest: f64 = 0.0;
    let traj = JointTrajectory::from_plan(&plan);
    let mut k = 0usize;
    // The pushing leg is off the floor from the end of the walk there to the walk back.
    let seg = |name: &str| plan.legs[0].segments.iter().find(|g| g.name == name).unwrap().clone();
    let (there, home) = (seg("walk_to_standoff"), seg("walk_back"));
    let pushing_from = there.start_time + there.duration;
    let report = run_trajectory(&mut robot, &traj, &mut |_| None, &mut |r: &SimRobot, _| {
        k += 1;
        let t = k as f64 * plan.time_delta;
        farthest = farthest.max(r.snapshot().body.y.abs());
        for leg in LegId::ALL {
            // The pushing leg from its lift for the push until it is back in stance.
            let pushing = leg == LegId::AL && t > pushing_from && t < home.start_time + 0.15;
            // The servos follow a few ticks behind the commands.
            let swinging =
                steps.iter().any(|s| s.leg == leg && t > s.start_time && t < s.start_time + s.duration + 0.15);
            let w = world_tip(r, leg);
            if swinging || pushing {
                placed[leg.index()] = w;
            } else {
                let p = placed[leg.index()];
                let slip = ((w.x - p.x).powi(2) + (w.y - p.y).powi(2)).sqrt();
                if slip > worst_slip {
                    worst_slip = slip;
                    worst_at = (leg, t);
                }
            }
        }
    })
    .unwrap();
    assert!(
        matches!(report.outcome, legi_legipulation::motion::ExecOutcome::Completed),
        "{:?} after {} ticks",
        report.outcome,
        report.ticks
    );
    let s = robot.snapshot();
    let pose = plan.posing.as_ref().unwrap().pose;
    assert!((farthest - pose.y.abs()).abs() < 1e-6, "the body walked {farthest} m, planned {}", pose.y.abs());
    assert_eq!(s.body, legi_core::BodyPose::NEUTRAL, "and walked back");
    assert!(worst_slip < 0.003, "a planted foot slipped {worst_slip} m ({worst_at:?})");
    assert!(!s.fallen && s.min_margin_m > 0.0 && s.shutdowns.is_empty(), "margin {}", s.min_margin_m);
    for leg in LegId::ALL {
        let stance = model.leg(leg).stance_tip;
        let a = s.tips[leg.index()].actual;
        assert!(((a[0] - stance.x).powi(2) + (a[1] - stance.y).powi(2)).sqrt() < 0.005, "{leg} back at stance: {a:?}");
    }
    let box1 = robot.object_states()[0].pose.translation;
    assert!(box1[1] < box0[1] - 0.03, "the box was pushed right: {box0:?} -> {box1:?}");
    println!("stepped plan: box {box0:?} -> {box1:?}, peak efforts {:?}, slip {worst_slip}", s.peak_effort_ma);
}

#[test]
fn a_posed_push_stopped_midway_unposes_before_the_leg_goes_back() {
    // Posing on (its motors' headroom relaxed: the way back is the subject), the far box, the
    // clear-the-path push: the body turns toward it. Stopped while posed (by the overload
    // monitor on a standing leg, or else an abort), the leg retreats to its safe pose, the body
    // turns back over the planted feet and the leg returns to stance: no standing leg lifts.
    let sc = legi_sim::Scenario::builtin("object2_carpet_far").unwrap();
    let mut r = rig_in(sc, Mode::Autonomous, Behaviour::builtin("push_aside_clear").unwrap(), |c| {
        c.legipulation.posing = true;
        c.legipulation.posing_effort_fraction = 1.15;
        c.legipulation.max_attempts = 1;
    });
    r.run_until(5.0, |r| r.state() == State::Executing);
    r.run_until(15.0, |r| r.lp.robot().snapshot().body.yaw.abs() > 0.2 || r.state() != State::Executing);
    if r.state() == State::Executing {
        r.cmd("ann", Command::Abort);
    }
    r.run_until(40.0, |r| r.state() == State::Idle && !r.lp.attempt_under_way());
    let s = r.lp.robot().snapshot();
    assert_eq!(s.body, legi_core::BodyPose::NEUTRAL, "the body turned back");
    assert!(r.leg_at_stance(LegId::AL, model()), "the leg is back at stance");
    assert!(!s.fallen && s.shutdowns.is_empty(), "margin {} shutdowns {:?}", s.min_margin_m, s.shutdowns);
}

/// A stepped push (the centre-read Table 1 box: the robot walks to a stand-off first) aborted
/// on its walk there, on the leg's way to the box and late in its sweep: a leg off the floor
/// is down in stance within 1.6 s of the abort (the recovery's quicker way back, as from a push
/// from stance), and then the robot walks back to where it stood, every leg in stance, no fall.
#[test]
fn a_stepped_push_aborted_anywhere_puts_the_leg_down_then_walks_back() {
    let model = model();
    for (segment, fraction) in [("walk_to_standoff", 0.5), ("stance_to_safe", 0.5), ("sweep", 0.8)] {
        let sc = legi_sim::Scenario::builtin("object2_carpet").unwrap();
        let mut r = rig_in(sc, Mode::Autonomous, Behaviour::builtin("push_aside_near").unwrap(), |c| {
            c.legipulation.max_attempts = 1;
        });
        r.run_until(10.0, |r| r.state() == State::Executing);
        let started = r.lp.robot().time();
        let id = r
            .events()
            .iter()
            .rev()
            .find_map(|e| match &e.kind {
                EventKind::PlanMade { plan_id, accepted: true, .. } => Some(plan_id.clone()),
                _ => None,
            })
            .unwrap();
        let plan = r.lp.plan(&id).unwrap().clone();
        assert!(plan.posing.as_ref().is_some_and(|p| !p.steps.is_empty()), "a stepped plan");
        let g = plan.legs[0].segments.iter().find(|g| g.name == segment).unwrap();
        let at = g.start_time + fraction * g.duration;
        r.run_until(at + 1.0, |r| r.lp.robot().time() - started >= at);
        assert_eq!(r.state(), State::Executing, "{segment}");
        let aborted = r.lp.robot().time();
        r.cmd("ann", Command::Abort);
        let pushing_leg_up = segment != "walk_to_standoff";
        if pushing_leg_up {
            r.run_until(5.0, |r| r.leg_at_stance(LegId::AL, model));
        }
        let down = r.lp.robot().time() - aborted;
        r.run_until(60.0, |r| r.state() == State::Idle && !r.lp.attempt_under_way());
        let home = r.lp.robot().time() - aborted;
        let s = r.lp.robot().snapshot();
        println!("stepped push aborted in {segment}: leg at stance after {down:.2} s, home and idle after {home:.2} s");
        assert!(down < 1.6, "{segment}: the leg took {down:.2} s to get down in stance");
        assert_eq!(s.body, legi_core::BodyPose::NEUTRAL, "{segment}: walked back");
        assert!(
            !s.fallen && s.shutdowns.is_empty(),
            "{segment}: margin {} shutdowns {:?}",
            s.min_margin_m,
            s.shutdowns
        );
        for leg in LegId::ALL {
            assert!(r.leg_at_stance(leg, model), "{segment}: {leg} in stance at the end");
        }
    }
}
