//! The PCL reference (../shared/bench/pcl/src/pcl_pipeline_bench.cpp, built into
//! target/pcl-reference/ by scripts/build-pcl-reference.sh): its command line for our config,
//! and its report read back in our robot frame.

use super::Stat;
use anyhow::Context;
use legi_core::Pose;
use legi_perception::{PerceptionConfig, SeedPoint};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::Command;

/// What the reference measured; `total` as it computed it (see [`crate::stats`] on its median).
#[derive(Debug, Serialize)]
pub(super) struct PclResult {
    pub(super) total: Stat,
    stages_median_ms: serde_json::Value,
    pub(super) counts: serde_json::Value,
    /// PCL's raw cluster AABB in our robot frame.
    pub(super) aabb_min: Option<[f64; 3]>,
    pub(super) aabb_max: Option<[f64; 3]>,
    args: Vec<String>,
}

/// The built reference: `LEGI_PCL_BENCH`, else target/pcl-reference/ from the current folder
/// or the repository root.
pub(super) fn binary() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("LEGI_PCL_BENCH") {
        return Some(PathBuf::from(p));
    }
    [
        PathBuf::from("target/pcl-reference/pcl_pipeline_bench"),
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/pcl-reference/pcl_pipeline_bench"),
    ]
    .into_iter()
    .find(|p| p.is_file())
}

/// How the PCL reference sees our robot frame.
pub(super) enum PclFrame {
    /// It applies the PCD VIEWPOINT (`--robot-frame`), as we do.
    Robot,
    /// It stays in the optical frame; our robot frame is the level camera at the origin.
    Sensor,
}

fn is_level_camera_at_origin(p: &Pose) -> bool {
    let q = Pose::optical_to_body_level().into_inner();
    let dot = p.rotation[0] * q.w + p.rotation[1] * q.i + p.rotation[2] * q.j + p.rotation[3] * q.k;
    p.translation.iter().all(|v| v.abs() < 1e-9) && (dot.abs() - 1.0).abs() < 1e-9
}

fn fmt_pair(lo: f64, hi: f64) -> String {
    format!("{lo},{hi}")
}

/// The PCL reference's command line matching our config, or why there is none.
pub(super) fn args(
    config: &PerceptionConfig,
    pose: &Pose,
    from_viewpoint: bool,
) -> Result<(Vec<String>, PclFrame), String> {
    let mut a: Vec<String> = Vec::new();
    let frame = if from_viewpoint {
        PclFrame::Robot
    } else if is_level_camera_at_origin(pose) {
        PclFrame::Sensor
    } else {
        return Err("the camera pose is neither the file's VIEWPOINT nor the level camera at the origin".into());
    };
    let pt = &config.passthrough;
    match frame {
        PclFrame::Robot => {
            a.push("--robot-frame".into());
            for (flag, lim) in [("--px", pt.x), ("--py", pt.y), ("--pz", pt.z)] {
                if let Some([lo, hi]) = lim {
                    a.extend([flag.to_string(), fmt_pair(lo, hi)]);
                }
            }
            match config.search.seed {
                SeedPoint::Point(p) => a.extend(["--seed".to_string(), format!("{},{},{}", p[0], p[1], p[2])]),
                SeedPoint::OpticalAxisOnPlane => {
                    return Err("PCL's optical-axis seed works only in the sensor frame".into())
                }
            }
        }
        PclFrame::Sensor => {
            // robot (x, y, z) = optical (z, -x, -y)
            if let Some([lo, hi]) = pt.y {
                a.extend(["--px".to_string(), fmt_pair(-hi, -lo)]);
            }
            if let Some([lo, hi]) = pt.z {
                a.extend(["--py".to_string(), fmt_pair(-hi, -lo)]);
            }
            if let Some([lo, hi]) = pt.x {
                a.extend(["--pz".to_string(), fmt_pair(lo, hi)]);
            }
            if let SeedPoint::Point(p) = config.search.seed {
                a.extend(["--seed".to_string(), format!("{},{},{}", -p[1], -p[2], p[0])]);
            }
        }
    }
    let g = &config.ground;
    let c = &config.cluster;
    let s = &config.search;
    for (flag, v) in [
        ("--leaf", config.voxel_leaf.to_string()),
        ("--sac-dist", g.distance_threshold.to_string()),
        ("--sac-iter", g.max_iterations.to_string()),
        ("--tol", c.tolerance.to_string()),
        ("--min-cluster", c.min_points.to_string()),
        ("--max-cluster", c.max_points.to_string()),
        ("--r0", s.initial_radius.to_string()),
        ("--dr", s.radius_step.to_string()),
        ("--rmax", s.max_radius.to_string()),
    ] {
        a.extend([flag.to_string(), v]);
    }
    Ok((a, frame))
}

fn as_v3(v: &serde_json::Value) -> Option<[f64; 3]> {
    let a = v.as_array()?;
    Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?, a.get(2)?.as_f64()?])
}

/// Runs the reference on `file` (one OpenMP thread) for as many runs as ours.
pub(super) fn run(
    bin: &Path,
    file: &Path,
    args: &[String],
    frame: PclFrame,
    runs: usize,
    warmup: usize,
) -> anyhow::Result<PclResult> {
    let out_json = std::env::temp_dir().join(format!("legi-pcl-bench-{}.json", std::process::id()));
    let mut cmd = Command::new(bin);
    cmd.arg(file)
        .args(args)
        .args(["--runs", &runs.to_string(), "--warmup", &warmup.to_string(), "--json"])
        .arg(&out_json);
    cmd.env("OMP_NUM_THREADS", "1");
    let output = cmd.output().with_context(|| format!("cannot run {}", bin.display()))?;
    if !output.status.success() {
        anyhow::bail!("{} failed: {}", bin.display(), String::from_utf8_lossy(&output.stderr));
    }
    let text = std::fs::read_to_string(&out_json).with_context(|| format!("no JSON from {}", bin.display()))?;
    let _ = std::fs::remove_file(&out_json);
    let v: serde_json::Value = serde_json::from_str(&text).context("bad JSON from the PCL reference")?;
    let t = &v["total_ms"];
    let total = Stat {
        median_ms: t["median"].as_f64().unwrap_or(f64::NAN),
        p90_ms: t["p90"].as_f64().unwrap_or(f64::NAN),
        min_ms: t["min"].as_f64().unwrap_or(f64::NAN),
    };
    let mut stages = serde_json::Map::new();
    if let Some(obj) = v["stages_ms"].as_object() {
        for (k, s) in obj {
            stages.insert(k.clone(), s["median"].clone());
        }
    }
    let chosen = v["chosen"].as_i64().unwrap_or(-1);
    let (mut amin, mut amax) = (None, None);
    if chosen >= 0 {
        if let (Some(lo), Some(hi)) = (as_v3(&v["aabb_min"]), as_v3(&v["aabb_max"])) {
            let (lo, hi) = match frame {
                PclFrame::Robot => (lo, hi),
                PclFrame::Sensor => ([lo[2], -hi[0], -hi[1]], [hi[2], -lo[0], -lo[1]]),
            };
            amin = Some(lo);
            amax = Some(hi);
        }
    }
    Ok(PclResult {
        total,
        stages_median_ms: serde_json::Value::Object(stages),
        counts: v["counts"].clone(),
        aabb_min: amin,
        aabb_max: amax,
        args: args.to_vec(),
    })
}
