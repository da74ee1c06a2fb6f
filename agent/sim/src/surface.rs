//! Floor surfaces and the friction an object meets on them.
//!
//! The paper (Section 5) orders the surfaces' friction "marble, concrete and carpet
//! increasing respectively" but gives no numbers. The coefficients below are our stated
//! ASSUMPTIONS, chosen within the ranges commonly tabulated for paper/cardboard and for
//! hard plastic sliding on textile, broom-finished concrete and polished stone (kinetic
//! values; rapier uses one Coulomb coefficient for sticking and sliding):
//!
//! | object material     | carpet | concrete | marble |
//! |---------------------|-------:|---------:|-------:|
//! | cardboard (box)     |  0.55  |   0.45   |  0.30  |
//! | plastic (cylinder)  |  0.45  |   0.40   |  0.25  |
//!
//! They keep the paper's order (carpet > concrete > marble) for every material. Replace
//! them with measured values when a surface is characterised.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The floor the robot stands on (Table 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Surface {
    /// Carpet: the most friction.
    Carpet,
    /// Concrete.
    Concrete,
    /// Polished marble: the least friction.
    Marble,
}

/// What an object's underside is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Material {
    /// Corrugated cardboard: the paper's boxes (Objects 2 and 3).
    #[default]
    Cardboard,
    /// Hard plastic: the paper's light cylinder (Object 1).
    Plastic,
}

impl Surface {
    /// Every surface, in the paper's order of decreasing friction.
    pub const ALL: [Surface; 3] = [Surface::Carpet, Surface::Concrete, Surface::Marble];

    /// The lower-case name, as scenario files write it.
    pub fn name(self) -> &'static str {
        match self {
            Surface::Carpet => "carpet",
            Surface::Concrete => "concrete",
            Surface::Marble => "marble",
        }
    }

    /// Coulomb friction coefficient between an object of `material` and this floor.
    pub fn friction_with(self, material: Material) -> f64 {
        match (material, self) {
            (Material::Cardboard, Surface::Carpet) => 0.55,
            (Material::Cardboard, Surface::Concrete) => 0.45,
            (Material::Cardboard, Surface::Marble) => 0.30,
            (Material::Plastic, Surface::Carpet) => 0.45,
            (Material::Plastic, Surface::Concrete) => 0.40,
            (Material::Plastic, Surface::Marble) => 0.25,
        }
    }
}

/// Friction between the leg's tip (a rubber-capped foot) and an object. ASSUMPTION: rubber
/// on cardboard or plastic is commonly tabulated around 0.5-0.8; 0.6 is used. The pair value
/// is min(tip, object-floor) by rapier's Min combine rule (see `world`).
pub const TIP_FRICTION: f64 = 0.6;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_order_carpet_over_concrete_over_marble() {
        for m in [Material::Cardboard, Material::Plastic] {
            let c = Surface::Carpet.friction_with(m);
            let k = Surface::Concrete.friction_with(m);
            let r = Surface::Marble.friction_with(m);
            assert!(c > k && k > r, "{m:?}: {c} {k} {r}");
        }
    }
}
