//! One module per subcommand (and `reach`, the flags `sim` and `experiment` share): argument
//! parsing and printing only; the work is in the cores.

pub mod acl;
pub mod detect;
pub mod experiment;
pub mod plan;
pub mod reach;
pub mod router;
pub mod run;
pub mod schemas;
pub mod sim;
