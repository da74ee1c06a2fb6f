//! One module per subcommand: argument parsing and printing only; the work is in the cores.

pub mod detect;
pub mod experiment;
pub mod plan;
pub mod router;
pub mod run;
pub mod schemas;
pub mod sim;
