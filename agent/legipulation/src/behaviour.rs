//! Behaviours are data: a TOML file lists, per leg, a sequence of Bezier segments whose
//! control points are given relative to frames, so one definition adapts to where the
//! obstacle is and how big it is (Figure 5).

use crate::bezier::ThroughMethod;
use crate::error::BehaviourError;
use legi_core::LegId;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::fmt;

/// The built-in `push_aside` (agent/behaviours/push_aside.toml): the paper's push-aside, AL
/// to a safe pose in front, then a cubic sweep through key point 5.
pub const PUSH_ASIDE_TOML: &str = include_str!("../../behaviours/push_aside.toml");
/// The built-in `return_to_stance` (leg "any"): lift, travel above the stance tip, set down;
/// how a behaviour ends.
pub const RETURN_TO_STANCE_TOML: &str = include_str!("../../behaviours/return_to_stance.toml");
/// The built-in `retreat_to_stance` (leg "any"): `return_to_stance`'s path as fast as the
/// joints allow; the recovery after an overload or an abort.
pub const RETREAT_TO_STANCE_TOML: &str = include_str!("../../behaviours/retreat_to_stance.toml");
/// The built-in `retreat_through_joints` (leg "any"): lift, a joint-space move to above the
/// stance tip, set down; the recovery's other way back, quick where the leg is stretched.
pub const RETREAT_THROUGH_JOINTS_TOML: &str = include_str!("../../behaviours/retreat_through_joints.toml");
/// The built-in `dual_push`: both front legs push the obstacle's front face forward together.
pub const DUAL_PUSH_TOML: &str = include_str!("../../behaviours/dual_push.toml");
/// The built-in `push_aside_near`: `push_aside` through key point 4, within the Bullet proxy
/// leg's reach.
pub const PUSH_ASIDE_NEAR_TOML: &str = include_str!("../../behaviours/push_aside_near.toml");
/// The built-in `push_aside_free`: `push_aside_near` with the tarsus orientation free, for
/// small objects close in front.
pub const PUSH_ASIDE_FREE_TOML: &str = include_str!("../../behaviours/push_aside_free.toml");

/// The built-in `push_aside_clear`: `push_aside_free` ending past the corridor's right edge.
pub const PUSH_ASIDE_CLEAR_TOML: &str = include_str!("../../behaviours/push_aside_clear.toml");

/// Where a control point is measured from. Offsets are in base_link axes, except for
/// `key_point:N`, whose offset is in the obstacle's axes (x away from its front face, y
/// towards its left face, z up), so it turns with the obstacle. `corridor_right:N` and
/// `corridor_left:N` say where a push has to end for the path to be clear: key point N moved
/// sideways onto the corridor's right (left) edge, so the final point follows from the robot's
/// path, not from a constant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(try_from = "String", into = "String")]
#[schemars(with = "String")]
pub enum PointFrame {
    /// The leg's stance tip (flat ground).
    StanceTip,
    /// base_link's origin: the offset is a position in the body frame.
    Body,
    /// Key contact point N of the obstacle (1-based, perception's numbering).
    KeyPoint(u32),
    /// Key point N's x and z, with y on the corridor's right edge (y = -half width).
    CorridorRight(u32),
    /// Key point N's x and z, with y on the corridor's left edge (y = +half width).
    CorridorLeft(u32),
    /// Where the segment starts: the end of the previous segment, or the leg's tip.
    Current,
    /// The leg's predefined safe pose.
    Safe,
}

impl TryFrom<String> for PointFrame {
    type Error = BehaviourError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl std::str::FromStr for PointFrame {
    type Err = BehaviourError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "stance_tip" => Ok(PointFrame::StanceTip),
            "body" => Ok(PointFrame::Body),
            "current" => Ok(PointFrame::Current),
            "safe" => Ok(PointFrame::Safe),
            _ => {
                let numbered =
                    |prefix: &str| s.strip_prefix(prefix).and_then(|n| n.parse::<u32>().ok()).filter(|n| *n >= 1);
                numbered("key_point:")
                    .map(PointFrame::KeyPoint)
                    .or_else(|| numbered("corridor_right:").map(PointFrame::CorridorRight))
                    .or_else(|| numbered("corridor_left:").map(PointFrame::CorridorLeft))
                    .ok_or_else(|| BehaviourError::BadFrame(s.to_string()))
            }
        }
    }
}

impl fmt::Display for PointFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PointFrame::StanceTip => f.write_str("stance_tip"),
            PointFrame::Body => f.write_str("body"),
            PointFrame::KeyPoint(n) => write!(f, "key_point:{n}"),
            PointFrame::CorridorRight(n) => write!(f, "corridor_right:{n}"),
            PointFrame::CorridorLeft(n) => write!(f, "corridor_left:{n}"),
            PointFrame::Current => f.write_str("current"),
            PointFrame::Safe => f.write_str("safe"),
        }
    }
}

impl From<PointFrame> for String {
    fn from(f: PointFrame) -> String {
        f.to_string()
    }
}

/// A point relative to a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PointSpec {
    /// The frame the offset is measured from.
    pub frame: PointFrame,
    /// m
    #[serde(default)]
    pub offset: [f64; 3],
}

/// Which leg a behaviour entry moves: a named leg, or "any" (applied to the legs the caller
/// names, as return-to-stance is after an overload).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(try_from = "String", into = "String")]
#[schemars(with = "String")]
pub enum LegSelector {
    /// This leg.
    Leg(LegId),
    /// The legs the caller names (e.g. the ones to recover after an overload).
    Any,
}

impl TryFrom<String> for LegSelector {
    type Error = BehaviourError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        if s == "any" {
            return Ok(LegSelector::Any);
        }
        s.parse::<LegId>().map(LegSelector::Leg).map_err(|_| BehaviourError::BadLeg(s))
    }
}

impl From<LegSelector> for String {
    fn from(l: LegSelector) -> String {
        match l {
            LegSelector::Leg(id) => id.name().to_string(),
            LegSelector::Any => "any".to_string(),
        }
    }
}

/// A segment's kind of Bezier curve, which fixes how many points it lists.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CurveKind {
    /// Three points (order 2).
    Quadratic,
    /// Four points (order 3).
    Cubic,
    /// Any number of points >= 2 (order = points - 1).
    Any,
}

/// What a segment interpolates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PathKind {
    /// The tip follows the Bezier curve, solved by IK every tick.
    #[default]
    Tip,
    /// Every joint moves from its start to the IK solution of the segment's end point (two
    /// points: `current` and the end) on one smooth profile, at rest at both ends; the tip's
    /// path follows from the joints. No singularity on the way slows it: a leg stretched
    /// straight gets back at its joints' speed, where a Cartesian path needs seconds.
    Joints,
}

/// What the tip's orientation does along a segment: Slerp from the orientation at the
/// segment's start to the desired one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum OrientationSpec {
    /// Tarsus normal to the ground (pointing down), as the paper keeps it.
    #[default]
    Down,
    /// Keep the orientation the segment starts with.
    Keep,
    /// Position only.
    Free,
}

/// How a segment joins the previous one. Position continuity always holds (each segment
/// starts where the last ended).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Join {
    /// Position continuity only: the segment starts where the last ended.
    #[default]
    Position,
    /// Also match the velocity: P1 is set from the previous segment's end velocity and the
    /// first listed inner point is dropped; the other inner points are still fitted.
    Velocity,
}

/// One Bezier segment of a leg's motion as the behaviour file gives it: its points in their
/// frames, how the curve uses them, its timing and the tip orientation along it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SegmentSpec {
    /// The segment's name, reported in the plan and in errors.
    pub name: String,
    /// The kind of curve, which fixes the number of `points`.
    pub curve: CurveKind,
    /// How inner points are used: as desired points the curve passes through (paper or
    /// exact) or as raw control points (none).
    #[serde(default = "default_through")]
    pub through: ThroughMethod,
    /// All control points, the first being `{ frame = "current" }`.
    pub points: Vec<PointSpec>,
    /// Curve parameter of each inner (desired) point; default evenly spaced i / order.
    #[serde(default)]
    pub params: Option<Vec<f64>>,
    /// s
    #[serde(default)]
    pub duration: Option<f64>,
    /// Mean tip speed along the curve, m/s.
    #[serde(default)]
    pub speed: Option<f64>,
    /// As fast as the joints allow: the duration at which the segment's sustained
    /// (90th-percentile) joint speed is this fraction of each joint's `max_vel`, in (0, 1].
    /// The duration then follows from how far the joints have to go, not from a constant.
    #[serde(default)]
    pub joint_speed: Option<f64>,
    /// What the tip's orientation does along the segment; default down.
    #[serde(default)]
    pub orientation: OrientationSpec,
    /// How it joins the previous segment; default position only.
    #[serde(default)]
    pub join: Join,
    /// What moves along the segment: the tip along the Bezier curve (default), or the joints
    /// straight from where they are to the IK solution of the end point.
    #[serde(default)]
    pub path: PathKind,
    /// This segment is meant to touch the obstacle: from its first key-point-relative inner
    /// point on (or from its start if none) contact is intended. Before that, touching the
    /// obstacle fails the plan.
    #[serde(default)]
    pub contact: bool,
}

fn default_through() -> ThroughMethod {
    ThroughMethod::Exact
}

/// One leg's part of a behaviour: which leg, its safe pose and its segments in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LegBehaviour {
    /// The leg it moves, or "any".
    pub leg: LegSelector,
    /// The leg's safe pose: away from body and object, tested. Used by frame "safe".
    #[serde(default)]
    pub safe: Option<PointSpec>,
    /// The segments, run one after another from the leg's start pose.
    pub segments: Vec<SegmentSpec>,
}

/// A behaviour: named per-leg sequences of Bezier segments whose control points are relative
/// to frames (stance, body, the obstacle's key points), so one file adapts to the obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Behaviour {
    /// The behaviour's name (the built-ins': see [`Behaviour::builtin_names`]).
    pub name: String,
    /// What it does, for people.
    #[serde(default)]
    pub description: String,
    /// The key point this behaviour is built around (reported in the plan).
    #[serde(default)]
    pub key_point: Option<u32>,
    /// The legs it moves, each at most once.
    pub legs: Vec<LegBehaviour>,
}

impl Behaviour {
    /// Parses and checks a behaviour file's text (see [`Behaviour::validate`]).
    pub fn from_toml_str(text: &str) -> Result<Behaviour, BehaviourError> {
        let b: Behaviour = toml::from_str(text).map_err(|e| BehaviourError::Parse(e.to_string()))?;
        b.validate()?;
        Ok(b)
    }

    /// One of the behaviours built into the program.
    pub fn builtin(name: &str) -> Result<Behaviour, BehaviourError> {
        let text = match name {
            "push_aside" => PUSH_ASIDE_TOML,
            "return_to_stance" => RETURN_TO_STANCE_TOML,
            "retreat_to_stance" => RETREAT_TO_STANCE_TOML,
            "retreat_through_joints" => RETREAT_THROUGH_JOINTS_TOML,
            "dual_push" => DUAL_PUSH_TOML,
            "push_aside_near" => PUSH_ASIDE_NEAR_TOML,
            "push_aside_free" => PUSH_ASIDE_FREE_TOML,
            "push_aside_clear" => PUSH_ASIDE_CLEAR_TOML,
            _ => return Err(BehaviourError::UnknownBuiltin(name.to_string())),
        };
        Self::from_toml_str(text)
    }

    /// The names [`Behaviour::builtin`] accepts.
    pub fn builtin_names() -> [&'static str; 8] {
        [
            "push_aside",
            "return_to_stance",
            "retreat_to_stance",
            "retreat_through_joints",
            "dual_push",
            "push_aside_near",
            "push_aside_free",
            "push_aside_clear",
        ]
    }

    /// The behaviour a robot runs unless told otherwise: the paper's push-aside through key
    /// point 4 (its key point 5 is out of the Bullet proxy leg's reach on the Table 1 box; see
    /// agent/behaviours/).
    pub const DEFAULT: &'static str = "push_aside_near";

    /// A built-in behaviour by name, or else the behaviour file at that path. A name that is
    /// both a built-in and an existing file is the built-in; a path to a file that does not
    /// exist says so.
    pub fn resolve(name_or_path: &str) -> Result<Behaviour, BehaviourError> {
        if Self::builtin_names().contains(&name_or_path) {
            return Self::builtin(name_or_path);
        }
        let path = std::path::Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|e| BehaviourError::Read {
            path: path.display().to_string(),
            reason: if e.kind() == std::io::ErrorKind::NotFound {
                format!("no such file, and not a built-in behaviour ({})", Self::builtin_names().join(", "))
            } else {
                e.to_string()
            },
        })?;
        Self::from_toml_str(&text)
            .map_err(|e| BehaviourError::File { path: path.display().to_string(), source: Box::new(e) })
    }

    /// True if any point is relative to the obstacle.
    pub fn needs_target(&self) -> bool {
        self.legs.iter().any(|l| {
            l.safe.iter().chain(l.segments.iter().flat_map(|s| s.points.iter())).any(|p| {
                matches!(p.frame, PointFrame::KeyPoint(_) | PointFrame::CorridorRight(_) | PointFrame::CorridorLeft(_))
            })
        })
    }

    /// Checks what the schema cannot: at least one leg, none twice, each with segments; point
    /// counts match the curve kind; every segment starts at `current`; offsets finite; exactly one
    /// of duration or speed; params rising inside (0, 1); a safe pose wherever `safe` is used.
    pub fn validate(&self) -> Result<(), BehaviourError> {
        if self.legs.is_empty() {
            return Err(BehaviourError::NoLegs(self.name.clone()));
        }
        let mut seen = BTreeSet::new();
        for leg in &self.legs {
            let leg_name = String::from(leg.leg);
            if !seen.insert(leg_name.clone()) {
                return Err(BehaviourError::DuplicateLeg { behaviour: self.name.clone(), leg: leg_name });
            }
            if leg.segments.is_empty() {
                return Err(BehaviourError::NoSegments { behaviour: self.name.clone(), leg: leg_name });
            }
            if let Some(safe) = &leg.safe {
                if matches!(safe.frame, PointFrame::Safe | PointFrame::Current) {
                    return Err(BehaviourError::BadSegment {
                        segment: format!("{leg_name} safe pose"),
                        detail: "the safe pose cannot be relative to itself or to the current tip".into(),
                    });
                }
                check_offset(&format!("{leg_name} safe pose"), &safe.offset)?;
            }
            for (k, seg) in leg.segments.iter().enumerate() {
                validate_segment(seg)?;
                if seg.join == Join::Velocity && k > 0 && leg.segments[k - 1].path == PathKind::Joints {
                    return Err(BehaviourError::BadSegment {
                        segment: seg.name.clone(),
                        detail: "joins by velocity a joints path, which ends at rest".into(),
                    });
                }
                if leg.safe.is_none() && seg.points.iter().any(|p| p.frame == PointFrame::Safe) {
                    return Err(BehaviourError::NoSafePose { leg: leg_name });
                }
            }
        }
        Ok(())
    }
}

fn check_offset(segment: &str, offset: &[f64; 3]) -> Result<(), BehaviourError> {
    if offset.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(BehaviourError::BadSegment {
            segment: segment.to_string(),
            detail: format!("offset {offset:?} is not finite"),
        })
    }
}

fn validate_segment(seg: &SegmentSpec) -> Result<(), BehaviourError> {
    let n = seg.points.len();
    let (kind, expected) = match seg.curve {
        CurveKind::Quadratic => ("quadratic", Some(3)),
        CurveKind::Cubic => ("cubic", Some(4)),
        CurveKind::Any => ("any-order", None),
    };
    match expected {
        Some(e) if e != n => {
            return Err(BehaviourError::PointCount { segment: seg.name.clone(), kind, expected: e, got: n });
        }
        None if n < 2 => {
            return Err(BehaviourError::PointCount { segment: seg.name.clone(), kind, expected: 2, got: n });
        }
        _ => {}
    }
    if seg.path == PathKind::Joints {
        if n != 2 {
            return Err(BehaviourError::BadSegment {
                segment: seg.name.clone(),
                detail: format!("a joints path goes from the current pose to one end point: 2 points, not {n}"),
            });
        }
        if seg.contact || seg.join == Join::Velocity {
            return Err(BehaviourError::BadSegment {
                segment: seg.name.clone(),
                detail: "a joints path is a free move: it neither pushes (contact) nor joins by velocity".into(),
            });
        }
    }
    let first = seg.points[0];
    if first.frame != PointFrame::Current || first.offset != [0.0; 3] {
        return Err(BehaviourError::MustStartAtCurrent { segment: seg.name.clone() });
    }
    for p in &seg.points {
        check_offset(&seg.name, &p.offset)?;
    }
    let ok = |v: Option<f64>| v.is_some_and(|x| x.is_finite() && x > 0.0);
    match (seg.duration, seg.speed, seg.joint_speed) {
        (Some(_), None, None) if ok(seg.duration) => {}
        (None, Some(_), None) if ok(seg.speed) => {}
        (None, None, Some(f)) if ok(seg.joint_speed) && f <= 1.0 => {}
        _ => return Err(BehaviourError::Timing { segment: seg.name.clone() }),
    }
    if let Some(params) = &seg.params {
        if params.len() != n - 2 {
            return Err(BehaviourError::BadSegment {
                segment: seg.name.clone(),
                detail: format!("params lists {} values for {} inner points", params.len(), n - 2),
            });
        }
        if params.iter().any(|t| !(*t > 0.0 && *t < 1.0)) || params.windows(2).any(|w| w[0] >= w[1]) {
            return Err(BehaviourError::BadSegment {
                segment: seg.name.clone(),
                detail: format!("params {params:?} must rise strictly inside (0, 1)"),
            });
        }
    }
    if seg.through == ThroughMethod::Paper && !(3..=4).contains(&n) {
        return Err(BehaviourError::BadSegment {
            segment: seg.name.clone(),
            detail: "the paper's method is defined for quadratic and cubic curves only".into(),
        });
    }
    Ok(())
}
