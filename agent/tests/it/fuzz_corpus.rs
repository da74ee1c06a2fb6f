//! The fuzzers' corpus (`agent/fuzz/corpus/<target>`, with the crashes they found under
//! `agent/fuzz/regressions/<target>`) replayed through the same calls the fuzz targets make:
//! every input returns, in any build, without nightly or libFuzzer. The named seeds (those
//! with a file extension) are real inputs and must parse: a replay of nothing would pass too.

use std::path::{Path, PathBuf};

fn inputs(target: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut files = Vec::new();
    for dir in [root.join("corpus").join(target), root.join("regressions").join(target)] {
        if let Ok(entries) = std::fs::read_dir(&dir) {
            files.extend(entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_file()));
        }
    }
    files.sort();
    assert!(!files.is_empty(), "no corpus for {target}");
    files
}

fn is_seed(p: &Path) -> bool {
    p.extension().is_some()
}

#[test]
fn the_cloud_file_corpus_replays() {
    for p in inputs("cloud_file") {
        let r = legi_perception::formats::parse_cloud(&std::fs::read(&p).unwrap());
        if is_seed(&p) {
            assert!(r.is_ok(), "{}: {:?}", p.display(), r.err());
        }
    }
}

#[test]
fn the_command_request_corpus_replays() {
    for p in inputs("command_request") {
        let r = legi_protocol::command::parse_request(&std::fs::read(&p).unwrap(), "r1", "alice");
        if is_seed(&p) {
            assert!(r.is_ok(), "{}: {:?}", p.display(), r.err());
        }
    }
}

#[test]
fn the_cdr_corpus_replays() {
    let mut all = inputs("cdr");
    // The golden messages too (the cloud is too large a seed to copy).
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("ros2/tests/golden");
    all.extend(std::fs::read_dir(golden).unwrap().filter_map(|e| e.ok().map(|e| e.path())));
    for p in all {
        legi_ros2::fuzz::decode_all(&std::fs::read(&p).unwrap());
    }
    let pose = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/cdr/pose.cdr")).unwrap();
    assert!(legi_ros2::cdr::decode::<legi_ros2::msg::Pose>(&pose).is_ok(), "the seeds are real messages");
}
