//! `legi-bench perception-dump DIR [FILE...]`: each frame's result without its times, and a
//! hash of the pipeline's intermediates in order (voxel centroids, ground mask, cluster
//! labels, cluster members), one JSON file per cloud in DIR: a change meant to be only faster
//! is checked by diffing DIR before and after it (a reordering of the intermediates shows too).

use super::{auto_config, cloud_files};
use anyhow::Context;
use legi_agent::clock::WallClock;
use legi_perception::{read_path, Detector, FrameReport, PerceptionConfig, StageTimes};
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Folder to write into (created if missing).
    pub dir: PathBuf,
    /// Cloud files. Default: the five clouds in ../shared/data/clouds.
    pub files: Vec<PathBuf>,
    /// Config for every file. Default: as `legi-bench perception` chooses.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// FNV-1a, 64 bit: order-sensitive, dependency-free, stable across builds.
struct Fnv1a(u64);

impl Fnv1a {
    fn new() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }

    fn add(&mut self, v: u64) {
        self.0 = (self.0 ^ v).wrapping_mul(0x0100_0000_01b3);
    }
}

#[derive(Serialize)]
struct Dump {
    file: String,
    config: String,
    /// Of the intermediates in order, hex.
    intermediates_fnv1a: String,
    /// The frame, its times zeroed.
    frame: FrameReport,
}

fn intermediates_hash(det: &Detector, clusters: usize) -> String {
    let mut h = Fnv1a::new();
    det.voxel_centroids().iter().flatten().for_each(|v| h.add(u64::from(v.to_bits())));
    det.ground_mask().iter().for_each(|&g| h.add(u64::from(g)));
    // Labels are i32 (-1 = noise); their two's-complement bits are what is hashed.
    det.cluster_labels().iter().for_each(|&l| h.add(l as u64));
    (0..clusters).flat_map(|k| det.cluster_members(k)).for_each(|&m| h.add(u64::from(m)));
    format!("{:016x}", h.0)
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let fixed = args.config.as_deref().map(PerceptionConfig::load).transpose()?;
    std::fs::create_dir_all(&args.dir).with_context(|| format!("cannot create {}", args.dir.display()))?;
    for path in cloud_files(&args.files)? {
        let file = read_path(&path).with_context(|| format!("cannot load {}", path.display()))?;
        let (config, config_name) = match &fixed {
            Some(c) => (c.clone(), args.config.as_ref().map(|p| p.display().to_string()).unwrap_or_default()),
            None => {
                let (c, n) = auto_config(file.viewpoint.as_ref());
                (c, n.to_string())
            }
        };
        let pose = file.camera_pose(&config).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let mut det = Detector::new(config).context("bad config")?;
        let mut frame = det.detect(&file.cloud, &pose, &WallClock::new());
        frame.times_us = StageTimes::default();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let dump = Dump {
            file: path.display().to_string(),
            config: config_name,
            intermediates_fnv1a: intermediates_hash(&det, frame.clusters.len()),
            frame,
        };
        let out = args.dir.join(format!("{name}.json"));
        std::fs::write(&out, serde_json::to_string_pretty(&dump)?)
            .with_context(|| format!("cannot write {}", out.display()))?;
        println!("{name}: intermediates {}", dump.intermediates_fnv1a);
    }
    Ok(ExitCode::SUCCESS)
}
