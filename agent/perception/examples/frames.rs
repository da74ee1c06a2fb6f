//! Runs the pipeline on the shared frames without the `agent` binary (which pulls in the whole
//! workspace), for iterating on speed and for profiling under callgrind:
//!
//! ```sh
//! cargo run --release -p legi-perception --example frames -- [--runs N] [--wall] [--dump DIR] [FILE...]
//! valgrind --tool=callgrind target/release/examples/frames --runs 5 FILE
//! ```
//!
//! Prints per-stage and total medians (ms) of this thread's CPU time (`--wall`: wall clock). `--dump DIR` writes each frame's result
//! as JSON, so two builds can be compared for identical output. The figures for the README come
//! from `agent bench perception`, which also runs the PCL reference.

use legi_core::Clock;
use legi_perception::{read_path, Detector, PerceptionConfig, StageTimes};
use std::path::PathBuf;
use std::time::Instant;

struct Wall(Instant);

impl Clock for Wall {
    fn now(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

/// This thread's CPU time: on a machine shared with other builds it leaves out the time the
/// scheduler gave to them.
struct ThreadCpu;

impl Clock for ThreadCpu {
    fn now(&self) -> f64 {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: clock_gettime writes one timespec through a valid pointer.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        if rc == 0 {
            ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
        } else {
            f64::NAN
        }
    }
}

struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    fn add(&mut self, v: u64) {
        self.0 = (self.0 ^ v).wrapping_mul(0x0100_0000_01b3);
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

const DEFAULT_FILES: [&str; 5] = [
    "synthetic_d435_box.pcd",
    "synthetic_d435_cylinder.pcd",
    "table_scene_mug_stereo_textured.pcd",
    "milk_cartoon_all_small_clorox.pcd",
    "frame_20121214T142255.814212.pcd",
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut runs = 100usize;
    let mut wall = false;
    let mut dump: Option<PathBuf> = None;
    let mut files: Vec<PathBuf> = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--runs" => runs = args.next().ok_or("--runs needs a number")?.parse()?,
            "--wall" => wall = true,
            "--dump" => dump = Some(args.next().ok_or("--dump needs a directory")?.into()),
            _ => files.push(a.into()),
        }
    }
    if files.is_empty() {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/clouds");
        files = DEFAULT_FILES.iter().map(|f| dir.join(f)).collect();
    }
    let (wall_clock, cpu_clock) = (Wall(Instant::now()), ThreadCpu);
    let clock: &dyn Clock = if wall { &wall_clock } else { &cpu_clock };
    for path in &files {
        let file = read_path(path)?;
        // Synthetic frames carry the camera pose as VIEWPOINT; the PCL test frames do not.
        let placed = file.viewpoint.filter(|p| p.translation.iter().any(|v| *v != 0.0));
        let config = if placed.is_some() { PerceptionConfig::default() } else { PerceptionConfig::sensor_frame() };
        let pose = config.camera_pose.or(placed).ok_or("no camera pose")?;
        let mut det = Detector::new(config)?;
        let mut frame = det.detect(&file.cloud, &pose, clock);
        let mut stages: Vec<Vec<f64>> = vec![Vec::new(); StageTimes::NAMES.len()];
        let mut totals = Vec::new();
        for _ in 0..runs {
            frame = det.detect(&file.cloud, &pose, clock);
            for (s, t) in stages.iter_mut().zip(frame.times_us.stages()) {
                s.push(t / 1e3);
            }
            totals.push(frame.times_us.total / 1e3);
        }
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let min = totals.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "{name}: total {:.3} ms (median of {runs}, min {min:.3}, {})",
            median(totals),
            if wall { "wall" } else { "thread CPU" }
        );
        for (n, s) in StageTimes::NAMES.iter().zip(stages) {
            println!("  {n:<18} {:.3}", median(s));
        }
        let c = frame.counts;
        println!(
            "  counts: in_workspace {} voxels {} inliers {} non_plane {} clusters {}",
            c.in_workspace, c.voxels, c.plane_inliers, c.non_plane, c.clusters
        );
        // The intermediates in order, so a change that reorders them shows up too.
        let mut h = Fnv::default();
        det.voxel_centroids().iter().flatten().for_each(|v| h.add(u64::from(v.to_bits())));
        det.ground_mask().iter().for_each(|&g| h.add(u64::from(g)));
        det.cluster_labels().iter().for_each(|&l| h.add(l as u64));
        (0..frame.clusters.len()).flat_map(|k| det.cluster_members(k)).for_each(|&m| h.add(u64::from(m)));
        println!("  intermediates hash {:016x}", h.0);
        if let Some(dir) = &dump {
            let mut f = frame.clone();
            f.times_us = StageTimes::default();
            std::fs::create_dir_all(dir)?;
            std::fs::write(dir.join(format!("{name}.json")), serde_json::to_string_pretty(&f)?)?;
        }
    }
    Ok(())
}
