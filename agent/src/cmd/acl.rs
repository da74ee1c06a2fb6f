//! `agent acl`: the access control of a fleet's routers, generated from who is in the fleet
//! (Zenoh's ACL has no templates). Start the router with it beside the TLS flags:
//! `agent router --zenoh-config acl.json5 --tls-cert router.pem --tls-key router.key --tls-ca ca.pem --listen tls/0.0.0.0:7447`.

use legi_link::acl::{router_config, Fleet};
use std::path::PathBuf;
use std::process::ExitCode;

/// `agent acl`'s arguments.
#[derive(clap::Args)]
pub struct Args {
    /// Robot ids (their certificates say robot-<id>), comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    robots: Vec<String>,
    /// Operator names (their certificates say op-<name>), comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    operators: Vec<String>,
    /// Other routers of the fleet (their certificates say router-<name>), comma-separated.
    #[arg(long, value_delimiter = ',')]
    routers: Vec<String>,
    /// Write the configuration here instead of to stdout.
    #[arg(long, short = 'o')]
    output: Option<PathBuf>,
}

/// Prints (or writes) the router configuration holding the fleet's access control.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let fleet = Fleet { robots: args.robots, operators: args.operators, routers: args.routers };
    let text = router_config(&fleet)?;
    match &args.output {
        Some(path) => {
            std::fs::write(path, text + "\n").map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?
        }
        None => println!("{text}"),
    }
    Ok(ExitCode::SUCCESS)
}
