//! The linear torque <-> current model of a Dynamixel servo, in the units CSIRO's
//! `dynamixel_interface` reports effort (mA of present current).

use serde::Deserialize;

/// A joint motor: its datasheet numbers, the linear torque <-> current model built from them
/// and the paper's effort limits, in mA as the driver reports effort.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorModel {
    /// e.g. "MX-106(2.0)".
    pub model: String,
    /// Torque at stall, N*m (8.4 for the MX-106(2.0) at 12 V).
    pub stall_torque_nm: f64,
    /// Current at stall, A.
    pub stall_current_a: f64,
    /// Supply voltage the stall numbers hold at, V.
    pub voltage_v: f64,
    /// Torque constant, N*m/A: stall torque / stall current (a linear model through the
    /// stall point, which ignores the no-load current).
    pub kt_nm_per_a: f64,
    /// mA per count of the present-current register (driver scaling).
    pub effort_reg_to_ma: f64,
    /// |effort| above which a motion is abandoned (the paper's 3200).
    pub overload_threshold_ma: f64,
    /// |effort| at which the motor shuts itself down (the paper's 3500).
    pub shutdown_ma: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct MotorFile {
    pub model: String,
    pub stall_torque_nm: f64,
    pub stall_current_a: f64,
    pub voltage_v: f64,
    pub effort_reg_to_ma: f64,
    pub overload_threshold_ma: f64,
    pub shutdown_ma: f64,
}

impl MotorModel {
    pub(crate) fn from_file(f: MotorFile) -> Self {
        Self {
            kt_nm_per_a: f.stall_torque_nm / f.stall_current_a,
            model: f.model,
            stall_torque_nm: f.stall_torque_nm,
            stall_current_a: f.stall_current_a,
            voltage_v: f.voltage_v,
            effort_reg_to_ma: f.effort_reg_to_ma,
            overload_threshold_ma: f.overload_threshold_ma,
            shutdown_ma: f.shutdown_ma,
        }
    }

    /// Effort in mA (signed like the torque) the driver would report for a joint torque, N*m.
    pub fn effort_ma(&self, torque_nm: f64) -> f64 {
        1000.0 * torque_nm / self.kt_nm_per_a
    }

    /// Joint torque, N*m, that a reported effort (mA) stands for.
    pub fn torque_nm(&self, effort_ma: f64) -> f64 {
        effort_ma * self.kt_nm_per_a / 1000.0
    }

    /// The torque at which the overload threshold is reached, N*m.
    pub fn overload_torque_nm(&self) -> f64 {
        self.torque_nm(self.overload_threshold_ma)
    }
}
