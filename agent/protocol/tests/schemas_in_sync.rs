//! `schemas/` must say exactly what the Rust types serialise. Regenerate with
//! `LEGI_WRITE_SCHEMAS=1 cargo test --workspace --test schemas_in_sync` or `agent schemas --write`.

use std::path::PathBuf;

fn schemas_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../schemas")
}

#[test]
fn schema_files_match_the_types() {
    let dir = schemas_dir();
    let write = std::env::var_os("LEGI_WRITE_SCHEMAS").is_some();
    let mut drifted = Vec::new();
    for f in legi_protocol::schema::all() {
        let path = dir.join(f.file_name);
        let want = f.render();
        if write {
            std::fs::write(&path, &want).unwrap();
            continue;
        }
        match std::fs::read_to_string(&path) {
            Ok(have) if have == want => {}
            Ok(_) => drifted.push(format!("{} differs from the Rust types", path.display())),
            Err(e) => drifted.push(format!("{} cannot be read: {e}", path.display())),
        }
    }
    assert!(
        drifted.is_empty(),
        "schemas/ drifted from the types:\n  {}\nregenerate with `cargo run --bin agent -- schemas --write` and commit",
        drifted.join("\n  ")
    );
}

#[test]
fn every_schema_file_in_the_folder_is_generated() {
    let known: Vec<&str> = legi_protocol::schema::all().iter().map(|f| f.file_name).collect();
    for entry in std::fs::read_dir(schemas_dir()).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().to_string();
        if name.ends_with(".json") {
            assert!(known.contains(&name.as_str()), "schemas/{name} is not generated from any type: remove it");
        }
    }
}
