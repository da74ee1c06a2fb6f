//! `agent router`: an embedded Zenoh router, so robots and operators on different machines
//! meet without a separate zenohd binary. Runs until Ctrl-C or SIGTERM.

use legi_link::{Role, Security, ZenohOptions};
use std::process::ExitCode;
use std::sync::mpsc;
use zenoh::Wait;

/// `agent router`'s arguments.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    zenoh: ZenohOptions,
}

/// Opens a Zenoh session in router mode, listening on the `--listen` endpoints and those of a
/// `--zenoh-config`, and routes until the first Ctrl-C or SIGTERM, then closes it. Exit status
/// 0 after a clean close; no endpoint to listen on, or a router that cannot start or close, is
/// an error (the binary exits 2).
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        !args.zenoh.listen.is_empty() || args.zenoh.zenoh_config.is_some(),
        "a router needs somewhere to listen: --listen tcp/0.0.0.0:7447 (or a --zenoh-config with listen endpoints)"
    );
    let config = args.zenoh.to_config(Role::Router)?;
    match Security::of(&config) {
        Security::Unsecured => eprintln!("{}", Security::Unsecured.warning().unwrap_or_default()),
        Security::MutualTls { certificate } => {
            let name = legi_link::identity::certificate_name(&certificate)?;
            if config.get_json("access_control/enabled").unwrap_or_default() != "true" {
                eprintln!(
                    "warning: router {name} authenticates peers but has no access control: every peer with a \
                     certificate of the fleet may do anything (generate one with `agent acl`)"
                );
            }
        }
    }
    let session = zenoh::open(config).wait().map_err(|e| anyhow::anyhow!("cannot start the router: {e}"))?;
    eprintln!("router {} listening on {}", session.zid(), args.zenoh.listen.join(", "));
    let (tx, rx) = mpsc::channel();
    ctrlc::set_handler(move || {
        // Only a second signal, after the router began closing, finds nobody listening.
        if tx.send(()).is_err() {
            eprintln!("still closing the router");
        }
    })?;
    // Returns on the first Ctrl-C or SIGTERM (or if the handler is gone, which cannot happen
    // while this function holds the receiver).
    if rx.recv().is_err() {
        eprintln!("warning: the signal handler went away; closing the router");
    }
    session.close().wait().map_err(|e| anyhow::anyhow!("closing the router: {e}"))?;
    Ok(ExitCode::SUCCESS)
}
