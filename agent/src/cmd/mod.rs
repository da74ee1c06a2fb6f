//! One module per subcommand: argument parsing and printing only; the work is in the cores.

pub mod bench;
pub mod bench_fleet;
pub mod bench_perception;
pub mod bench_plan;
pub mod bench_sim;
pub mod bench_viz;
pub mod detect;
pub mod experiment;
pub mod plan;
pub mod router;
pub mod run;
pub mod schemas;
pub mod sim;
