//! `agent schemas`: writes (or checks) the JSON Schemas in `schemas/` from the Rust types.

use std::path::PathBuf;
use std::process::ExitCode;

/// `agent schemas`' arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The folder to write into or check.
    #[arg(long, default_value = "schemas")]
    dir: PathBuf,
    /// Write the files (default: only check and list what differs).
    #[arg(long)]
    write: bool,
}

/// Renders every message schema `legi_protocol` defines and compares it with its file in
/// `--dir`, printing `ok`, `differs` or (with `--write`) `written` for each. Exit status 0 when
/// every file matches or was written, 1 when a file differs (or is missing) and `--write` was
/// not given; a file that cannot be written is an error (the binary exits 2).
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut differ = 0;
    for f in legi_protocol::schema::all() {
        let path = args.dir.join(f.file_name);
        let want = f.render();
        let have = std::fs::read_to_string(&path).ok();
        if have.as_deref() == Some(want.as_str()) {
            println!("ok       {} ({}, {})", path.display(), f.topic.fleet_key(), f.role);
            continue;
        }
        if args.write {
            std::fs::create_dir_all(&args.dir)?;
            std::fs::write(&path, want)?;
            println!("written  {}", path.display());
        } else {
            differ += 1;
            println!("differs  {}", path.display());
        }
    }
    if differ > 0 {
        eprintln!("{differ} schema file(s) differ from the types: run `agent schemas --write`");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
