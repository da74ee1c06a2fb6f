//! legi-agent's integration tests in one test binary: each file is a module, so the agent and
//! its dependencies (rerun, zenoh, rapier) are linked once rather than once per file.
//! (`viz_priority` keeps a binary of its own: it counts the threads of its process.)

// A failed unwrap in a test's helper is the test failing, as it should.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod commands;
mod control_loop;
mod recording;
