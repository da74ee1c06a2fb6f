//! OpenSHC's remote interface as legi drives it (syropod_highlevel_controller's
//! `state_controller.cpp`, read for this): `std_msgs/Int8` topics that syropod_remote
//! publishes continuously (10 Hz), and OpenSHC acts on their changes:
//!
//! - system state 1 (OPERATIONAL): OpenSHC runs only then;
//! - robot state: OpenSHC steps one state per message toward the one asked for (PACKED 0,
//!   READY 1, RUNNING 2); legi always asks for RUNNING and never below PACKED (asking for OFF
//!   from PACKED shuts OpenSHC down);
//! - leg selection: the leg's index in OpenSHC's `leg_id` (AR, BR, CR, CL, BL, AL = 0..5; -1
//!   none), taken only while RUNNING;
//! - leg state: a *toggle*: any change of the value flips the selected leg between WALKING and
//!   MANUAL (through WALKING_TO_MANUAL / MANUAL_TO_WALKING), whatever the value; at most two
//!   legs manual.
//!
//! No OpenSHC topic reports these states, so legi keeps what it asked for here and judges the
//! leg's state by its joints (robot.rs).

use legi_core::LegId;

/// OpenSHC's system state OPERATIONAL.
pub const OPERATIONAL: i8 = 1;
/// OpenSHC's robot state RUNNING.
pub const RUNNING: i8 = 2;

/// OpenSHC's index of a leg (its `leg_id` order on the Bullet syropod and Weaver).
pub fn shc_index(leg: LegId) -> i8 {
    match leg {
        LegId::AR => 0,
        LegId::BR => 1,
        LegId::CR => 2,
        LegId::CL => 3,
        LegId::BL => 4,
        LegId::AL => 5,
    }
}

/// The leg OpenSHC's index names; None for -1 or out of range.
pub fn leg_of_index(i: i8) -> Option<LegId> {
    LegId::ALL.into_iter().find(|l| shc_index(*l) == i)
}

/// Which of OpenSHC's two manipulation channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// `primary_*` topics.
    Primary,
    /// `secondary_*` topics.
    Secondary,
}

impl Slot {
    /// Both, primary first.
    pub const BOTH: [Slot; 2] = [Slot::Primary, Slot::Secondary];

    /// 0 or 1.
    pub fn index(self) -> usize {
        match self {
            Slot::Primary => 0,
            Slot::Secondary => 1,
        }
    }
}

/// The values legi publishes on the remote interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Remote {
    selection: [Option<LegId>; 2],
    /// The leg-state value published per slot: flipped (0 <-> 1) to toggle.
    toggle: [i8; 2],
}

/// One round of the remote interface's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RemoteMessages {
    /// system_state.
    pub system_state: i8,
    /// robot_state.
    pub robot_state: i8,
    /// primary, secondary leg selection.
    pub selection: [i8; 2],
    /// primary, secondary leg state (toggle) values.
    pub leg_state: [i8; 2],
}

impl Remote {
    /// Selects `leg` on `slot` (None: deselect).
    pub fn select(&mut self, slot: Slot, leg: Option<LegId>) {
        self.selection[slot.index()] = leg;
    }

    /// The leg selected on `slot`.
    pub fn selected(&self, slot: Slot) -> Option<LegId> {
        self.selection[slot.index()]
    }

    /// Flips the selected leg of `slot` between WALKING and MANUAL (OpenSHC acts on the change).
    pub fn toggle(&mut self, slot: Slot) {
        let v = &mut self.toggle[slot.index()];
        *v = 1 - *v;
    }

    /// What to publish now.
    pub fn messages(&self) -> RemoteMessages {
        RemoteMessages {
            system_state: OPERATIONAL,
            robot_state: RUNNING,
            selection: self.selection.map(|l| l.map_or(-1, shc_index)),
            leg_state: self.toggle,
        }
    }
}
