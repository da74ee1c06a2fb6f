//! The agent driving OpenSHC over ROS 2 on Zenoh (`legi_ros2::robot::RosRobot`), against a fake
//! OpenSHC on the simulator (`fake_shc`) through a Zenoh router on loopback: the same push as on
//! the simulator directly, and a stalled joint-state stream.

use crate::fake_shc::{FakeShc, Posing};
use legi_agent::config::AgentConfig;
use legi_agent::control::{AttemptOutcome, AttemptReport, ChannelOutbox, ControlLoop, Inbound, LoopParts, Outgoing};
use legi_agent::supervisor::Mode;
use legi_core::{LegId, ManualClock, RobotIo};
use legi_kinematics::RobotModel;
use legi_legipulation::Behaviour;
use legi_perception::{Detector, PerceptionConfig};
use legi_ros2::config::RosConfig;
use legi_ros2::robot::RosRobot;
use legi_sim::{Scenario, SimRobot};
use std::sync::mpsc::{self, Receiver, Sender};
use std::time::{Duration, Instant};
use zenoh::Wait;

fn model() -> &'static RobotModel {
    Box::leak(Box::new(RobotModel::bullet()))
}

/// Object 2 where the front leg reaches it from the stance (OpenSHC walks and poses its body
/// itself: the agent runs with stepping and posing off), the camera at half resolution.
fn scenario() -> Scenario {
    let mut sc = Scenario::builtin("object2_carpet").unwrap();
    sc.objects[0].centre_m = [0.42, 0.05];
    sc.camera.decimation = 2;
    sc
}

struct Run<R: RobotIo + 'static> {
    lp: ControlLoop<'static, R>,
    _out: Receiver<Outgoing>,
    _inbox: Sender<Inbound>,
}

fn control_loop<R: RobotIo + 'static>(robot: R, name: &str) -> Run<R> {
    let mut cfg = AgentConfig { robot_id: "r1".into(), mode: Mode::Autonomous, ..Default::default() };
    cfg.robot.realtime = false;
    cfg.legipulation.stepping = false;
    cfg.legipulation.posing = false;
    let (out_tx, out) = mpsc::channel();
    let (inbox_tx, inbox) = mpsc::channel();
    let lp = ControlLoop::new(LoopParts {
        robot,
        robot_name: name.into(),
        model: model(),
        detector: Detector::new(PerceptionConfig::default()).unwrap(),
        behaviour: Behaviour::builtin("push_aside_near").unwrap(),
        alternative: None,
        config: cfg,
        clock: Box::new(ManualClock::default()),
        wall_ns: Box::new(|| 0),
        outbox: Box::new(ChannelOutbox::new(out_tx)),
        inbox,
        observers: Vec::new(),
    })
    .unwrap();
    Run { lp, _out: out, _inbox: inbox_tx }
}

impl<R: RobotIo + 'static> Run<R> {
    /// Steps until the first attempt has ended (legs back); its report.
    fn first_attempt(&mut self, max_robot_s: f64) -> AttemptReport {
        let t0 = self.lp.robot().time();
        while self.lp.last_attempt().1 == 0 {
            assert!(self.lp.robot().time() - t0 < max_robot_s, "no attempt ended within {max_robot_s} s");
            self.lp.step().unwrap();
        }
        self.lp.last_attempt().0.cloned().unwrap()
    }
}

/// A router on loopback that passes camera frames, as rmw_zenohd does (Zenoh's default limit
/// is 1 GiB; legi's fleet routers keep 4 MiB).
fn router(port: u16) -> zenoh::Session {
    let mut o = legi_link::ZenohOptions::loopback(Some(port), &[]);
    o.max_message_bytes = Some(legi_ros2::robot::ROS_MAX_MESSAGE_BYTES);
    zenoh::open(o.to_config(legi_link::Role::Router).unwrap()).wait().unwrap()
}

/// How long the tests let the joint-state stream pause before it counts as lost: 100 control
/// periods (1 s), not the default 5. The fake OpenSHC and the Python peer share CI's two cores
/// with the other tests' simulators and agents, and CI saw them (or legi's receive thread)
/// descheduled for more than 0.2 s; the stall test below measures detection against this value.
const TEST_STALE_PERIODS: u32 = 100;

fn ros_config(port: u16) -> RosConfig {
    // Longer than the fake's toggle (0.3 s), as it would be set for OpenSHC's.
    RosConfig {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        manual_transition_s: 0.5,
        stale_periods: TEST_STALE_PERIODS,
        ..Default::default()
    }
}

fn key_point(a: &AttemptReport) -> [f64; 3] {
    a.plan.key_point.as_ref().unwrap().position_base_footprint
}

fn planar(p: [f64; 3], q: [f64; 3]) -> f64 {
    (p[0] - q[0]).hypot(p[1] - q[1])
}

/// The push on the simulator directly: its first attempt and where the box ended (once for
/// every test that compares with it).
fn sim_push() -> &'static (AttemptReport, [f64; 3]) {
    static SIM: std::sync::OnceLock<(AttemptReport, [f64; 3])> = std::sync::OnceLock::new();
    SIM.get_or_init(|| {
        let mut run = control_loop(SimRobot::new(model().clone(), scenario(), 7).unwrap(), "sim");
        let a = run.first_attempt(60.0);
        let moved = run.lp.robot().object_states()[0].pose.translation;
        (a, moved)
    })
}

/// The same push through the fake OpenSHC speaking `cfg`, checked against the simulator's: the
/// same outcome, leg and behaviour, the same obstacle seen, the box pushed as far, OpenSHC's
/// interface used as it must be.
fn push_through_openshc_matches_the_simulator(cfg: RosConfig) {
    let (s, sim_moved) = sim_push();
    let port = cfg.connect[0].rsplit(':').next().unwrap().parse::<u16>().unwrap();
    let shc = FakeShc::start(SimRobot::new(model().clone(), scenario(), 7).unwrap(), port, &cfg);
    let ros = RosRobot::connect(model().clone(), cfg).unwrap();
    let mut run = control_loop(ros, "ros");
    let a = run.first_attempt(120.0);
    // The leg handed back to OpenSHC once it stands at its stance.
    let t = Instant::now();
    while !run.lp.robot().manual_legs().is_empty() {
        assert!(t.elapsed() < Duration::from_secs(5), "the leg was not handed back");
        run.lp.step().unwrap();
    }
    let log = shc.log();
    let (refused, why) = run.lp.robot().refusals();
    drop(run);
    let robot = shc.finish();
    let moved = robot.object_states()[0].pose.translation;
    println!(
        "sim: {:?} key point {:?} box at {sim_moved:?}; ros: {:?} key point {:?} box at {moved:?}; fake OpenSHC: {log:?}",
        s.outcome,
        key_point(s),
        a.outcome,
        key_point(&a)
    );
    assert_eq!(refused, 0, "{why:?}");
    assert!(matches!(s.outcome, AttemptOutcome::Completed), "{:?}", s.outcome);
    assert_eq!(std::mem::discriminant(&a.outcome), std::mem::discriminant(&s.outcome), "{:?}", a.outcome);
    assert_eq!((a.plan.behaviour.as_str(), a.plan.accepted), (s.plan.behaviour.as_str(), s.plan.accepted));
    assert_eq!(a.plan.legs[0].leg, s.plan.legs[0].leg);
    // The same obstacle seen (other frames of the same camera noise: within a centimetre).
    assert!(planar(key_point(&a), key_point(s)) < 0.01, "key points {:?} vs {:?}", key_point(&a), key_point(s));
    // Pushed as far, within 2 cm (the ROS run streams tip positions that OpenSHC's IK follows).
    let (dx, dy) = (moved[0] - sim_moved[0], moved[1] - sim_moved[1]);
    assert!(dx.hypot(dy) < 0.02, "box at {moved:?} vs {sim_moved:?}");
    let leg = s.plan.legs[0].leg;
    assert_eq!(log.manual_entries, vec![leg], "{log:?}");
    assert_eq!(log.walking_entries, vec![leg], "{log:?}");
    assert_eq!((log.poses_before_manual, log.stored_poses_applied, log.shut_down), (0, 0, false), "{log:?}");
    assert!(log.poses > 100, "tip poses streamed: {log:?}");
    assert_eq!(log.robot_state, 2, "RUNNING");
}

#[test]
fn a_push_over_ros2_against_openshc_matches_the_one_on_the_simulator() {
    let port = crate::free_port();
    let _router = router(port);
    push_through_openshc_matches_the_simulator(ros_config(port));
}

/// Humble's rmw_zenoh (keys without type hashes) and the camera's depth image (16UC1, mm)
/// with its camera_info instead of a cloud.
#[test]
fn humble_keys_and_a_depth_image_push_the_same_box() {
    let port = crate::free_port();
    let _router = router(port);
    let mut cfg = ros_config(port);
    cfg.distro = "humble".into();
    cfg.topics.cloud = String::new();
    push_through_openshc_matches_the_simulator(cfg);
}

/// OpenSHC holding the body shifted and turned (`/shc/pose`): the camera's pose follows it, so
/// the box is seen where it is; but legi's stance and plans are for the neutral body, so no leg
/// is taken (a typed refusal saying how far the body is posed) and OpenSHC keeps its legs.
#[test]
fn a_body_openshc_holds_posed_is_seen_from_where_it_is_and_no_leg_is_taken() {
    let port = crate::free_port();
    let _router = router(port);
    let cfg = ros_config(port);
    let body = legi_core::BodyPose { x: 0.02, y: -0.015, yaw: 0.04 };
    let shc =
        FakeShc::start_posed(SimRobot::new(model().clone(), scenario(), 7).unwrap(), port, &cfg, Posing::Held(body));
    // Posed before legi looks.
    std::thread::sleep(Duration::from_secs_f64(crate::fake_shc::POSING_S + 0.3));
    let ros = RosRobot::connect(model().clone(), cfg).unwrap();
    let mut run = control_loop(ros, "ros");
    let a = run.first_attempt(60.0);
    println!("{:?} key point {:?}", a.outcome, key_point(&a));
    let (s, _) = sim_push();
    // Read as if the body were neutral, the key point would be 2-3 cm off.
    assert!(planar(key_point(&a), key_point(s)) < 0.01, "key points {:?} vs {:?}", key_point(&a), key_point(s));
    let AttemptOutcome::Fault { detail } = &a.outcome else { panic!("{:?}", a.outcome) };
    assert!(
        detail.contains("command refused")
            && detail.contains("shifted 25.0 mm and turned 2.29 deg from its neutral pose"),
        "{detail}"
    );
    let log = shc.log();
    assert_eq!((log.manual_entries.len(), log.poses), (0, 0), "{log:?}");
}

/// OpenSHC moving the body while legi's leg is MANUAL (the tip, fixed in base_link, would be
/// carried off the plan): the motion stops with a fault naming the move, and the leg goes back
/// to OpenSHC's stance.
#[test]
fn openshc_moving_the_body_under_a_manual_leg_stops_the_push_and_hands_the_leg_back() {
    let port = crate::free_port();
    let _router = router(port);
    let cfg = ros_config(port);
    let body = legi_core::BodyPose { x: 0.03, y: 0.0, yaw: 0.0 };
    let shc = FakeShc::start_posed(
        SimRobot::new(model().clone(), scenario(), 7).unwrap(),
        port,
        &cfg,
        Posing::WhenManual(body),
    );
    let ros = RosRobot::connect(model().clone(), cfg).unwrap();
    let mut run = control_loop(ros, "ros");
    let a = run.first_attempt(120.0);
    println!("{:?}", a.outcome);
    let AttemptOutcome::Fault { detail } = &a.outcome else { panic!("{:?}", a.outcome) };
    assert!(detail.contains("OpenSHC moved the body") && detail.contains("handed back"), "{detail}");
    // The leg goes back to OpenSHC before anything else moves it.
    let t = Instant::now();
    while !run.lp.robot().manual_legs().is_empty() {
        assert!(t.elapsed() < Duration::from_secs(5), "the leg was not handed back");
        run.lp.step().unwrap();
    }
    let leg = a.plan.legs[0].leg;
    let log = shc.log();
    assert_eq!((log.manual_entries.clone(), log.walking_entries.clone()), (vec![leg], vec![leg]), "{log:?}");
}

/// zenoh-bridge-ros2dds: bare topic keys, no attachments, no rmw_zenoh graph tokens.
#[test]
fn through_zenoh_bridge_ros2dds_the_push_is_the_same() {
    let port = crate::free_port();
    let router = router(port);
    let mut cfg = ros_config(port);
    cfg.key_style = "bridge".into();
    let tokens = router.liveliness().declare_subscriber("@ros2_lv/**").wait().unwrap();
    push_through_openshc_matches_the_simulator(cfg);
    assert!(tokens.try_recv().unwrap().is_none(), "legi declared rmw_zenoh graph tokens behind the bridge");
}

#[test]
fn a_stalled_joint_state_stream_is_a_disconnection_and_the_leg_goes_back_to_openshc() {
    let port = crate::free_port();
    let _router = router(port);
    let cfg = ros_config(port);
    let shc = FakeShc::start(SimRobot::new(model().clone(), scenario(), 7).unwrap(), port, &cfg);
    let stale_s = cfg.stale_periods as f64 * model().time_delta;
    let ros = RosRobot::connect(model().clone(), cfg).unwrap();
    let mut run = control_loop(ros, "ros");
    // Until the push is under way: a leg MANUAL and 100 ticks of it.
    let t = Instant::now();
    let mut manual_ticks = 0;
    while manual_ticks < 100 {
        assert!(t.elapsed() < Duration::from_secs(60), "no push began");
        run.lp.step().unwrap();
        if !run.lp.robot().manual_legs().is_empty() {
            manual_ticks += 1;
        }
    }
    let leg: LegId = run.lp.robot().manual_legs()[0];
    shc.stall.store(true, std::sync::atomic::Ordering::SeqCst);
    let stalled = Instant::now();
    let err = loop {
        match run.lp.step() {
            Ok(()) => assert!(stalled.elapsed().as_secs_f64() < stale_s + 1.0, "no disconnection noticed"),
            Err(e) => break e,
        }
    };
    let noticed = stalled.elapsed().as_secs_f64();
    let text = err.to_string();
    println!("noticed after {noticed:.3} s: {text}");
    assert!(text.contains("no joint states") && text.contains(&format!("{leg} handed back")), "{text}");
    assert!(noticed < stale_s + 0.1, "noticed after {noticed} s (stale after {stale_s} s)");
    // OpenSHC takes the leg back to its walking stance.
    std::thread::sleep(Duration::from_secs(1));
    let log = shc.log();
    assert_eq!(log.walking_entries, vec![leg], "{log:?}");
    drop(run);
    let robot = shc.finish();
    let lm = model().leg(leg);
    let tip = lm.fk(&robot.joint_positions(leg)).translation.vector;
    assert!((tip - lm.stance_tip).norm() < 0.01, "{leg} at {tip:?}, stance {:?}", lm.stance_tip);
}

#[test]
fn agent_run_with_the_ros_robot_pushes_through_openshc() {
    let port = crate::free_port();
    let _router = router(port);
    let cfg = ros_config(port);
    let shc = FakeShc::start(SimRobot::new(model().clone(), scenario(), 7).unwrap(), port, &cfg);
    let dir = std::env::temp_dir().join(format!("legi-ros-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("ros.toml");
    let text = format!(
        "connect = [\"tcp/127.0.0.1:{port}\"]\nmanual_transition_s = 0.5\nstale_periods = {TEST_STALE_PERIODS}\n"
    );
    std::fs::write(&file, text).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_agent"))
        .args(["run", "--robot", "ros", "--mode", "autonomous", "--robot-id", "r1", "--duration", "15"])
        .arg("--ros-config")
        .arg(&file)
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("stepping and posing are off") && stderr.contains("ros:tcp/127.0.0.1"), "{stderr}");
    let log = shc.log();
    let robot = shc.finish();
    let y = robot.object_states()[0].pose.translation[1];
    println!("{stderr}\nfake OpenSHC: {log:?}; box y {y:.3} m");
    assert!(!log.manual_entries.is_empty() && log.manual_entries.len() == log.walking_entries.len(), "{log:?}");
    assert_eq!((log.poses_before_manual, log.shut_down), (0, false), "{log:?}");
    assert!(y < 0.05 - 0.05, "the box was pushed right: y {y}");
    std::fs::remove_dir_all(&dir).ok();
}

fn python_has(modules: &str) -> bool {
    std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

#[test]
fn a_python_ros2_peer_reads_legis_tip_poses_and_legi_reads_its_cloud() {
    if !python_has("zenoh, rosbags, numpy") {
        // A silent skip would hide a broken install on CI.
        if std::env::var_os("LEGI_SKIP_PYTHON").is_some() {
            eprintln!("SKIPPED: Python eclipse-zenoh / rosbags not installed and LEGI_SKIP_PYTHON is set");
            return;
        }
        panic!("Python eclipse-zenoh / rosbags missing: pip install -r tests/python/requirements.txt (or set LEGI_SKIP_PYTHON=1)");
    }
    use legi_kinematics::{IkOptions, TipTarget};
    use nalgebra::Vector3;
    let port = crate::free_port();
    let _router = router(port);
    let m = model();
    let stance: Vec<f64> = LegId::ALL.iter().flat_map(|l| m.leg(*l).stance_joints()).collect();
    let al = m.leg(LegId::AL);
    let lifted_tip = al.stance_tip + Vector3::z() * 0.05;
    let lifted = al.ik(&TipTarget::pointing_down(lifted_tip), &al.stance_joints(), &IkOptions::default()).unwrap().q;
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/ros2_peer.py");
    let peer = std::process::Command::new("python3")
        .arg(script)
        .args(["--connect", &format!("tcp/127.0.0.1:{port}"), "--poses", "50", "--seconds", "40"])
        .args(["--stance", &serde_json::to_string(&stance).unwrap()])
        .args(["--lifted", &serde_json::to_string(&lifted).unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut cfg = ros_config(port);
    cfg.manual_transition_s = 0.3;
    let mut robot = RosRobot::connect(m.clone(), cfg).unwrap();
    // Its cloud: 32x24, ordered, 12 bytes a point, every 10th point NaN.
    let f = robot.depth_frame().unwrap();
    assert_eq!((f.cloud.width(), f.cloud.height()), (32, 24));
    let points = f.cloud.to_points().into_owned().points;
    assert!(points[0][0].is_nan() && points[10][2].is_nan());
    let p = points[1];
    assert!((p[0] - (1.0 - 16.0) * 0.01).abs() < 1e-6 && (p[1] + 0.12).abs() < 1e-6 && p[2] == 1.5, "{p:?}");
    // AL made MANUAL (the peer lifts it on the toggle), then a path of tip positions streamed.
    let mut sent = Vec::new();
    for k in 0..100 {
        let t = lifted_tip + Vector3::x() * (0.0005 * k as f64);
        sent.push([t.x, t.y, t.z]);
        let tip = legi_core::Pose::new(t.into(), [1.0, 0.0, 0.0, 0.0]);
        robot.command_tips(&[legi_core::LegTipCommand { leg: LegId::AL, tip }]).unwrap();
        robot.wait_tick().unwrap();
    }
    let zid = robot.session().zid().to_string();
    let out = peer.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{s}");
    assert_eq!(s["toggled"], true, "{s}");
    assert!(s["poses"].as_u64().unwrap() >= 50, "{s}");
    assert_eq!(
        (&s["attachments_ok"], &s["seq_increasing"]),
        (&serde_json::json!(true), &serde_json::json!(true)),
        "{s}"
    );
    let last: [f64; 3] = serde_json::from_value(s["last_pose"].clone()).unwrap();
    assert!(sent.contains(&last), "rosbags decoded {last:?}, not a position legi sent");
    let tokens: Vec<&str> = s["tokens"].as_array().unwrap().iter().filter_map(|t| t.as_str()).collect();
    let node = format!("@ros2_lv/0/{zid}/0/0/NN/%/%/legi");
    assert!(tokens.contains(&node.as_str()), "{node} not in {tokens:?}");
    assert!(
        tokens.iter().any(|t| t.starts_with(&format!("@ros2_lv/0/{zid}/0/")) && t.contains("/MP/%/%/legi/%syropod_manipulation%primary_tip_pose/geometry_msgs::msg::dds_::Pose_/RIHS01_d501954e")),
        "{tokens:?}"
    );
    assert!(
        tokens
            .iter()
            .any(|t| t.contains("/MS/%/%/legi/%joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a3")
                && t.ends_with("/2::,5:,:,:,,")),
        "{tokens:?}"
    );
}

/// A shared synthetic D435 frame, or None (said) when ../shared is not beside the checkout.
fn shared_frame() -> Option<std::path::PathBuf> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/clouds/synthetic_d435_box.pcd");
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIP: {} not found (../shared is beside a developer's checkout only)", p.display());
        None
    }
}

fn need_python_rosbags() -> bool {
    if python_has("rosbags, numpy") {
        return true;
    }
    if std::env::var_os("LEGI_SKIP_PYTHON").is_some() {
        eprintln!("SKIPPED: Python rosbags not installed and LEGI_SKIP_PYTHON is set");
        return false;
    }
    panic!("Python rosbags missing: pip install -r tests/python/requirements.txt (or set LEGI_SKIP_PYTHON=1)");
}

#[test]
fn agent_detect_reads_a_ros2_bag_that_rosbags_wrote() {
    let Some(pcd) = shared_frame() else { return };
    if !need_python_rosbags() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("legi-bag-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bag = dir.join("bag");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/ros2_bag.py");
    let st = std::process::Command::new("python3").arg(script).arg(&pcd).arg(&bag).arg("2").status().unwrap();
    assert!(st.success());
    // The synthetic frames' camera pose (their PCD VIEWPOINT); a bag does not carry it.
    let cfg = dir.join("pose.toml");
    std::fs::write(
        &cfg,
        "camera_pose = { translation = [0.15, 0.0, 0.25], rotation = [0.298836, -0.640856, 0.640856, -0.298836] }\n",
    )
    .unwrap();
    let agent = || std::process::Command::new(env!("CARGO_BIN_EXE_agent"));
    let out = agent().arg("detect").arg(&bag).arg("--config").arg(&cfg).arg("--json").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let frames: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let out = agent().arg("detect").arg(&pcd).arg("--json").output().unwrap();
    let from_pcd: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let boxed = |r: &serde_json::Value| r["frame"]["outcome"]["Ok"]["obstacle_box"].clone();
    assert!(!boxed(&from_pcd).is_null(), "{from_pcd}");
    let frames = frames.as_array().unwrap();
    assert_eq!(frames.len(), 2);
    for f in frames {
        assert_eq!(boxed(f), boxed(&from_pcd), "the bag's frame is the PCD's frame");
    }
    // The bag's other topic is not a cloud; a topic it lacks is named with those it has.
    let out = agent().arg("detect").arg(&bag).args(["--topic", "/joint_states"]).output().unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.code() == Some(2) && e.contains("type mismatch") && e.contains("JointState"), "{e}");
    let out = agent().arg("detect").arg(&bag).args(["--topic", "/points"]).output().unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.code() == Some(2) && e.contains("no topic /points") && e.contains("/joint_states"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_bags_clouds_replayed_as_the_camera_make_the_plan_the_robots_own_camera_makes() {
    if !need_python_rosbags() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("legi-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The simulated camera's first frame, through a PCD, into a bag rosbags writes.
    let frame = SimRobot::new(model().clone(), scenario(), 7).unwrap().depth_frame().unwrap();
    let pcd = dir.join("frame.pcd");
    std::fs::write(&pcd, legi_perception::formats::pcd::write_binary(&frame.cloud.to_points(), None)).unwrap();
    let bag = dir.join("bag");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/ros2_bag.py");
    assert!(std::process::Command::new("python3").arg(script).arg(&pcd).arg(&bag).arg("3").status().unwrap().success());
    let clouds = legi_ros2::bag::clouds(&bag, None).unwrap();
    assert_eq!(clouds.len(), 3);
    let bits = |c: &legi_core::PointCloud| c.points.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&clouds[0].cloud), bits(&frame.cloud.to_points()), "the bag holds the frame bit for bit");

    let own = control_loop(SimRobot::new(model().clone(), scenario(), 7).unwrap(), "sim").first_attempt(60.0);
    // Another camera seed underneath: only the bag's clouds can make the plan the same.
    let replay = legi_ros2::bag::CameraReplay::new(SimRobot::new(model().clone(), scenario(), 99).unwrap(), clouds);
    let mut run = control_loop(replay, "replay");
    let a = run.first_attempt(60.0);
    assert!(run.lp.robot().replayed >= 1);
    assert_eq!(key_point(&a), key_point(&own), "the plan from the bag's frame is the plan from the camera's");
    std::fs::remove_dir_all(&dir).ok();
}

/// A driver on the router at 127.0.0.1:`port` putting raw payloads on keys every 10 ms (each
/// `(key, payload, every)`: once in `every` rounds) until dropped.
struct Driver {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Driver {
    fn start(port: u16, streams: Vec<(String, Vec<u8>, u32)>) -> Driver {
        let options = legi_link::ZenohOptions::loopback(None, &[port]);
        let peer = zenoh::open(options.to_config(legi_link::Role::Peer).unwrap()).wait().unwrap();
        let publishers: Vec<_> =
            streams.into_iter().map(|(k, p, every)| (peer.declare_publisher(k).wait().unwrap(), p, every)).collect();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stop2 = std::sync::Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let _peer = peer;
            let mut round = 0u32;
            while !stop2.load(std::sync::atomic::Ordering::SeqCst) {
                for (publisher, payload, every) in &publishers {
                    if round.is_multiple_of(*every) {
                        let _ = publisher.put(payload.clone()).wait();
                    }
                }
                round += 1;
                std::thread::sleep(Duration::from_millis(10));
            }
        });
        Driver { stop, thread: Some(thread) }
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Joint states of a robot standing still, as CDR.
fn still_joints() -> Vec<u8> {
    let state = legi_core::RobotState::default();
    legi_ros2::cdr::encode(&legi_ros2::joints::joint_state_msg(&state, &RosConfig::default(), 0.0))
}

/// `topic`'s rmw_zenoh key for `M` on domain 0 (Jazzy).
fn jazzy_key<M: legi_ros2::msg::RosMessage>(topic: &str) -> String {
    use legi_ros2::keys::{Distro, KeyStyle, TopicKey};
    TopicKey::of::<M>(topic, Distro::Jazzy).unwrap().data_key(KeyStyle::RmwZenoh, 0).unwrap()
}

/// A D435 cloud at full resolution (640x480, x y z rgb: 4.9 MB, more than the fleet sessions'
/// 4 MiB message limit) reaches the robot whole.
#[test]
fn a_full_resolution_d435_cloud_reaches_the_robot() {
    use legi_ros2::msg::{Header, JointState, PointCloud2};
    let port = crate::free_port();
    let _router = router(port);
    // A floor a metre and a half ahead, every pixel a distinct point.
    let points: Vec<[f32; 3]> =
        (0..480u32 * 640).map(|i| [(i % 640) as f32 * 1e-3 - 0.32, (i / 640) as f32 * 1e-3 - 0.24, 1.5]).collect();
    let cloud = legi_core::PointCloud::organised(640, 480, points).unwrap();
    let payload = legi_ros2::cdr::encode(&legi_ros2::cloud::to_point_cloud2(&cloud, Header::default()));
    assert!(payload.len() as u64 > legi_link::MAX_MESSAGE_BYTES, "{} bytes", payload.len());
    let cfg = ros_config(port);
    let driver = Driver::start(
        port,
        vec![
            (jazzy_key::<JointState>(&cfg.topics.joint_states), still_joints(), 1),
            (jazzy_key::<PointCloud2>(&cfg.topics.cloud), payload, 10),
        ],
    );
    let mut robot = RosRobot::connect(model().clone(), cfg).unwrap();
    let frame = robot.depth_frame();
    drop(driver);
    let frame = frame.unwrap();
    assert_eq!((frame.cloud.width(), frame.cloud.height()), (640, 480));
    assert!(matches!(frame.cloud, legi_core::FrameCloud::Raw(_)), "realsense's layout is read in its payload");
    assert_eq!(frame.cloud.to_points().points, cloud.points);
}

#[test]
fn joint_states_of_another_type_hash_are_refused_naming_both_hashes() {
    use legi_ros2::msg::RosMessage;
    let port = crate::free_port();
    let _router = router(port);
    // A driver built from other message files: the same topic and type, another hash.
    let other = "RIHS01_00000000000000000000000000000000000000000000000000000000000000ff";
    let key = format!("0/joint_states/sensor_msgs::msg::dds_::JointState_/{other}");
    let driver = Driver::start(port, vec![(key, still_joints(), 1)]);
    let cfg = RosConfig { connect_timeout_s: 1.5, ..ros_config(port) };
    let Err(e) = RosRobot::connect(model().clone(), cfg) else { panic!("connected to joint states of another type") };
    drop(driver);
    let text = e.to_string();
    println!("{text}");
    assert!(text.contains("no joint states") && text.contains("samples refused"), "{text}");
    assert!(text.contains(other) && text.contains(legi_ros2::msg::JointState::TYPE_HASH), "{text}");
}

#[test]
fn two_legs_manipulate_at_once_and_a_third_is_refused() {
    use legi_core::{LegTipCommand, Pose};
    let port = crate::free_port();
    let _router = router(port);
    let cfg = ros_config(port);
    let shc = FakeShc::start(SimRobot::new(model().clone(), scenario(), 7).unwrap(), port, &cfg);
    let mut ros = RosRobot::connect(model().clone(), cfg).unwrap();
    let up = |leg: LegId, dz: f64| {
        let p = model().leg(leg).stance_tip + nalgebra::Vector3::z() * dz;
        LegTipCommand { leg, tip: Pose::new(p.into(), [1.0, 0.0, 0.0, 0.0]) }
    };
    ros.command_tips(&[up(LegId::AL, 0.06)]).unwrap();
    ros.command_tips(&[up(LegId::AR, 0.06)]).unwrap();
    assert_eq!(ros.manual_legs(), vec![LegId::AL, LegId::AR]);
    let refused = ros.command_tips(&[up(LegId::BL, 0.06)]).unwrap_err();
    assert!(refused.to_string().contains("at most two legs"), "{refused}");
    for _ in 0..100 {
        ros.command_tips(&[up(LegId::AL, 0.06), up(LegId::AR, 0.06)]).unwrap();
        ros.wait_tick().unwrap();
    }
    // Both tips where they were sent, through OpenSHC's IK.
    let s = ros.joint_states().unwrap();
    for leg in [LegId::AL, LegId::AR] {
        let lm = model().leg(leg);
        let tip = lm.fk(&s.leg_positions(leg)).translation.vector;
        assert!((tip - (lm.stance_tip + nalgebra::Vector3::z() * 0.06)).norm() < 0.005, "{leg} at {tip:?}");
    }
    // Back to stance: both handed back to OpenSHC.
    let t = Instant::now();
    while !ros.manual_legs().is_empty() {
        assert!(t.elapsed() < Duration::from_secs(5), "not handed back: {:?}", ros.manual_legs());
        ros.command_tips(&[up(LegId::AL, 0.0), up(LegId::AR, 0.0)]).unwrap();
        ros.wait_tick().unwrap();
    }
    drop(ros);
    let log = shc.log();
    assert_eq!(log.manual_entries, vec![LegId::AL, LegId::AR], "{log:?}");
    assert_eq!(log.walking_entries.len(), 2, "{log:?}");
    assert_eq!((log.poses_before_manual, log.stored_poses_applied), (0, 0), "{log:?}");
}
