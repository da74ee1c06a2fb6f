//! The flags `agent sim` and `agent experiment` share for what the planner may do when the leg
//! cannot reach from its stance.

use crate::config::LegipulationSection;

/// Posing and stepping, as flags over the agent's config.
#[derive(clap::Args, Debug, Clone)]
pub struct ReachArgs {
    /// Pose the body over the planted feet when the leg cannot reach from the neutral stance
    /// (`legipulation.posing`; off by default, see the README's "Reach").
    #[arg(long)]
    pub posing: bool,
    /// Do not walk to a stand-off when the leg cannot reach (`legipulation.stepping`, on by
    /// default).
    #[arg(long)]
    pub no_stepping: bool,
    /// Share of the overload threshold a posed body's standing legs may be predicted to reach.
    #[arg(long, default_value_t = 0.9)]
    pub posing_effort_fraction: f64,
}

impl ReachArgs {
    /// The flags written into the config's legipulation section.
    pub fn apply(&self, l: &mut LegipulationSection) {
        l.posing = self.posing;
        l.stepping = !self.no_stepping;
        l.posing_effort_fraction = self.posing_effort_fraction;
    }
}
