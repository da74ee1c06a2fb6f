//! Micro-benchmark: one detection on a 640x480 frame (Table 1's box and cylinder, rendered by
//! the tests' ray-cast D435 generator, so no data folder is needed), single-threaded. The
//! per-stage figures and the PCL comparison are `legi-bench perception`'s.
//!
//! `cargo bench -p legi-perception --bench detect`

use criterion::{criterion_group, criterion_main, Criterion};
use legi_core::Clock;
use legi_perception::{Detector, PerceptionConfig};
use std::hint::black_box;
use std::time::Instant;

#[path = "../tests/common/mod.rs"]
mod common;

/// The detector times its stages on the clock it is given: a wall clock, as the agent's.
struct Wall(Instant);

impl Clock for Wall {
    fn now(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

fn detection(c: &mut Criterion) {
    let (camera, clock) = (common::camera(), Wall(Instant::now()));
    let mut group = c.benchmark_group("detect");
    for (name, shape) in [("table1_box", common::table1_box()), ("table1_cylinder", common::table1_cylinder())] {
        let cloud = common::render(&common::Scene::new(vec![shape]), &camera);
        let mut detector = match Detector::new(PerceptionConfig::default()) {
            Ok(d) => d,
            Err(e) => return eprintln!("bad default config: {e}"),
        };
        if let Err(why) = detector.detect(&cloud, &camera, &clock).outcome {
            eprintln!("skipped {name}: nothing detected ({why})");
            continue;
        }
        group.bench_function(name, |b| b.iter(|| detector.detect(black_box(&cloud), black_box(&camera), &clock)));
    }
    group.finish();
}

criterion_group!(benches, detection);
criterion_main!(benches);
