//! A named point on an obstacle's bounding box: what perception finds and the planner aims a
//! leg at (the paper's key contact points 1-5, Figure 4).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// One named point on the obstacle's bounding box, in base_footprint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct KeyPoint {
    /// 1-based: the paper's numbering (Figure 4) or the user's.
    pub number: u32,
    /// What the point is, e.g. "left back centre".
    pub name: String,
    /// base_footprint, m.
    pub position: [f64; 3],
}
