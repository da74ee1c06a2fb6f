//! legi-agent's integration tests in one test binary: each file is a module, so the agent and
//! its dependencies (rerun, zenoh, rapier) are linked once rather than once per file.
//! (`viz_priority` keeps a binary of its own: it counts the threads of its process.)

// A failed unwrap in a test's helper is the test failing, as it should.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod commands;
mod control_loop;
mod fake_shc;
mod fuzz_corpus;
mod recording;
mod ros2_robot;

/// Built-in scenario `name` with its object's centre moved to `xy` (m), written to a file the
/// agent binary can be given with `--scenario`: where a front leg reaches the object with no
/// body posing. At the built-in placements (Table 1) the push needs posing or stepping and the
/// planner refuses it (`contact_reach`); these tests are about what runs around a push. The
/// scenario keeps its name, so rows and figures are labelled as the built-in's.
fn scenario_within_reach(name: &str, xy: [f64; 2]) -> std::path::PathBuf {
    let mut sc = legi_sim::Scenario::builtin(name).unwrap();
    sc.objects[0].centre_m = xy;
    let dir = std::env::temp_dir().join(format!("legi-it-scenarios-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}_within_reach.toml"));
    std::fs::write(&path, toml::to_string(&sc).unwrap()).unwrap();
    path
}

/// A port nobody listens on right now (on 127.0.0.1).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).expect("a free port")
}
