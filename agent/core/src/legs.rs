//! Leg and joint names, in OpenSHC's order.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Legs on the hexapod.
pub const LEG_COUNT: usize = 6;
/// Joints in each leg, body to tip: coxa, coxat, femur, tibia, tarsus (see [`JointId`]).
pub const JOINTS_PER_LEG: usize = 5;

/// Legs clockwise from the front right, as OpenSHC numbers them (LEG_0..LEG_5):
/// A = front, B = middle, C = rear; R/L = right/left.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, JsonSchema)]
pub enum LegId {
    /// Front right (OpenSHC LEG_0).
    AR,
    /// Middle right (LEG_1).
    BR,
    /// Rear right (LEG_2).
    CR,
    /// Rear left (LEG_3).
    CL,
    /// Middle left (LEG_4).
    BL,
    /// Front left (LEG_5).
    AL,
}

impl LegId {
    /// Every leg, in index order.
    pub const ALL: [LegId; LEG_COUNT] = [LegId::AR, LegId::BR, LegId::CR, LegId::CL, LegId::BL, LegId::AL];

    /// Position in [`LegId::ALL`] and in per-leg arrays (0 = AR .. 5 = AL).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The leg at index `i`, or `None` when `i >= LEG_COUNT`.
    pub fn from_index(i: usize) -> Option<LegId> {
        Self::ALL.get(i).copied()
    }

    /// The two-letter name ("AR", "BR", ...), as [`Display`](fmt::Display) writes and
    /// [`FromStr`] parses (case-insensitively).
    pub fn name(self) -> &'static str {
        match self {
            LegId::AR => "AR",
            LegId::BR => "BR",
            LegId::CR => "CR",
            LegId::CL => "CL",
            LegId::BL => "BL",
            LegId::AL => "AL",
        }
    }

    /// True for the legs on the right side (negative y in the body frame).
    pub fn is_right(self) -> bool {
        matches!(self, LegId::AR | LegId::BR | LegId::CR)
    }
}

impl fmt::Display for LegId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LegId {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .iter()
            .copied()
            .find(|l| l.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown leg {s:?}; legs are AR, BR, CR, CL, BL, AL"))
    }
}

/// The five joints of a leg from body to tip (Bullet/Weaver naming).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum JointId {
    /// Joint 1, at the body mount (DH row `coxa`).
    Coxa,
    /// Joint 2, the second joint at the body mount (DH row `coxat`), before the femur.
    Coxat,
    /// Joint 3, turning the femur link (DH row `femur`).
    Femur,
    /// Joint 4, between femur and tibia links (DH row `tibia`).
    Tibia,
    /// Joint 5, turning the tarsus, the link that ends at the tip (DH row `tarsus`).
    Tarsus,
}

impl JointId {
    /// Every joint, body to tip, in index order.
    pub const ALL: [JointId; JOINTS_PER_LEG] =
        [JointId::Coxa, JointId::Coxat, JointId::Femur, JointId::Tibia, JointId::Tarsus];

    /// Position in [`JointId::ALL`] and in per-joint arrays (0 = coxa .. 4 = tarsus).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The joint at index `i`, or `None` when `i >= JOINTS_PER_LEG`.
    pub fn from_index(i: usize) -> Option<JointId> {
        Self::ALL.get(i).copied()
    }

    /// The lower-case name ("coxa", ...), as [`Display`](fmt::Display) writes and [`FromStr`]
    /// parses (case-insensitively); also the serialised form.
    pub fn name(self) -> &'static str {
        match self {
            JointId::Coxa => "coxa",
            JointId::Coxat => "coxat",
            JointId::Femur => "femur",
            JointId::Tibia => "tibia",
            JointId::Tarsus => "tarsus",
        }
    }
}

impl fmt::Display for JointId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for JointId {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .iter()
            .copied()
            .find(|j| j.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown joint {s:?}; joints are coxa, coxat, femur, tibia, tarsus"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for l in LegId::ALL {
            assert_eq!(l.name().parse::<LegId>(), Ok(l));
            assert_eq!(LegId::from_index(l.index()), Some(l));
        }
        for j in JointId::ALL {
            assert_eq!(j.name().parse::<JointId>(), Ok(j));
        }
        assert!("XX".parse::<LegId>().is_err());
    }
}
