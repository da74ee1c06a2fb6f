//! The agent's state machine: mode, lease and approvals, after the lease and E-Stop model of
//! Boston Dynamics' Spot SDK. Pure: time comes in as an argument, so every rule is testable on
//! simulated time. The control loop feeds it what happened (a plan is ready, the motion ended,
//! an overload) and operators' commands; it answers with the transitions it made, which the
//! shell publishes as events, and with what the loop must do next.

mod estop;
mod lease;
mod machine;

pub use estop::{EstopDemand, EstopEndpoints};
pub use lease::{Lease, LeaseTable};
pub use machine::{Action, Command, Mode, Outcome, RequestError, State, Supervisor, SupervisorConfig, Transition};
