//! Human-readable lines for what robots publish.

use legi_protocol::keys::Topic;
use legi_protocol::{DetectionMsg, DetectionResult, EffortBatch, Event, PlanMsg, Status};

pub fn lease(s: &Status) -> String {
    match &s.lease {
        Some(l) => format!("{} ({:.0} s left)", l.holder, l.expires_in_s),
        None => "-".into(),
    }
}

pub fn status_line(s: &Status) -> String {
    let plan = match (&s.pending_plan, &s.executing_plan) {
        (Some(p), _) => format!(" awaiting approval: {p}"),
        (None, Some(p)) => format!(" executing: {p}"),
        _ => String::new(),
    };
    format!("{} {} lease {}{plan}", s.state, s.mode, lease(s))
}

pub fn plan_block(p: &PlanMsg) -> String {
    let s = &p.summary;
    let mut out = format!(
        "plan {} on {}: behaviour {}, legs {}, {:.2} s{}\n",
        p.plan_id,
        p.header.robot_id,
        s.behaviour,
        s.legs.iter().map(|l| l.to_string()).collect::<Vec<_>>().join("+"),
        s.duration_s,
        if s.accepted { "" } else { " (REJECTED by its checks)" }
    );
    if let Some(k) = &s.key_point {
        let q = k.position_base_footprint;
        out += &format!("  key point {} ({}) at ({:.3}, {:.3}, {:.3}) m\n", k.number, k.name, q[0], q[1], q[2]);
    }
    out +=
        &format!("  predicted peak effort (threshold {:.0} mA, motors shut down at 3500):\n", s.overload_threshold_ma);
    for l in &s.predicted_peak_effort_ma {
        let j = l.joints_ma.map(|v| format!("{v:6.0}"));
        out +=
            &format!("    {}  coxa {} coxat {} femur {} tibia {} tarsus {} mA\n", l.leg, j[0], j[1], j[2], j[3], j[4]);
    }
    for f in &s.failed_checks {
        out += &format!("  failed check: {f}\n");
    }
    if let Some(t) = p.expires_at {
        out += &format!("  expires at robot time {t:.1} s\n");
    }
    out
}

/// One line per message for `watch`.
pub fn line(topic: Topic, robot: &str, bytes: &[u8]) -> String {
    let text = match topic {
        Topic::Status => serde_json::from_slice::<Status>(bytes).map(|s| format!("status  {}", status_line(&s))).ok(),
        Topic::Detections => serde_json::from_slice::<DetectionMsg>(bytes)
            .map(|d| match &d.result {
                DetectionResult::Found { detection } => {
                    let b = &detection.obstacle_box;
                    format!(
                        "detect  frame {}: obstacle at ({:.3}, {:.3}) m, {:.3} x {:.3} x {:.3} m, yaw {:.1} deg, {:.2} ms",
                        d.frame,
                        b.centre[0],
                        b.centre[1],
                        b.extents[0],
                        b.extents[1],
                        b.extents[2],
                        b.yaw.to_degrees(),
                        d.times_us.total / 1000.0
                    )
                }
                DetectionResult::NothingToManipulate { reason } => format!("detect  frame {}: nothing ({reason})", d.frame),
            })
            .ok(),
        Topic::Plans => serde_json::from_slice::<PlanMsg>(bytes)
            .map(|p| {
                format!(
                    "plan    {} {} {:.2} s, predicted peak {:.0} mA{}",
                    p.plan_id,
                    p.summary.behaviour,
                    p.summary.duration_s,
                    p.summary.peak_ma(),
                    if p.awaiting_approval { ", awaiting approval" } else if p.summary.accepted { "" } else { ", rejected" }
                )
            })
            .ok(),
        Topic::Efforts => serde_json::from_slice::<EffortBatch>(bytes)
            .map(|e| {
                let peak = e.samples.iter().flat_map(|s| s.effort_ma.iter().flatten()).fold(0.0f64, |a, v| a.max(v.abs()));
                let phase = match e.phase {
                    legi_protocol::MotionPhase::Push => "push",
                    legi_protocol::MotionPhase::Recovery => "recovery",
                };
                format!(
                    "effort  {} {phase}: {} ticks, peak {:.0} mA (threshold {:.0})",
                    e.plan_id,
                    e.samples.len(),
                    peak,
                    e.threshold_ma
                )
            })
            .ok(),
        Topic::Events => serde_json::from_slice::<Event>(bytes).map(|e| format!("event   {:?}: {}", e.level, e.text)).ok(),
        _ => None,
    };
    format!(
        "[{robot}] {}",
        text.unwrap_or_else(|| format!("{} (unreadable: {})", topic.segment(), String::from_utf8_lossy(bytes)))
    )
}
