//! The pipeline (paper Section 2.1, Figure 3): workspace crop in the robot frame, voxel grid,
//! constrained RANSAC ground plane, Euclidean clusters, widening radius search from a point
//! straight ahead, boxes and key points. One `Detector` keeps its buffers across frames.

use crate::bbox::{Aabb, BoxFitter, OrientedBox};
use crate::cluster::{Clusterer, NOISE};
use crate::config::{ConfigError, PerceptionConfig, SeedPoint, MAX_COORDINATE};
use crate::grid::{dist2, GridIndex};
use crate::ground::{mark_inliers, GroundFitter, Plane};
use crate::voxel::{Bounds, VoxelGrid};
use legi_core::KeyPoint;
use legi_core::{Clock, CloudView, PointCloud, Pose};
use nalgebra::Vector3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Why there is nothing for a leg to manipulate in this frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, thiserror::Error)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum NoTarget {
    /// The camera pose has NaN/inf or a zero quaternion.
    #[error("the camera pose is not a valid transform")]
    InvalidCameraPose,
    /// No valid point at all (empty cloud, or every point NaN, inf or (0, 0, 0)).
    #[error("the cloud has no valid points")]
    NoValidPoints,
    /// Valid points, but none inside the front legs' workspace.
    #[error("nothing in the workspace ({valid} valid points, none inside the passthrough box)")]
    NothingInWorkspace {
        /// Valid points in the cloud, all outside the passthrough box.
        valid: usize,
    },
    /// No near-horizontal plane with enough inliers.
    #[error("no ground plane within the allowed tilt among {voxels} voxels")]
    NoPlane {
        /// Voxel centroids the fit searched.
        voxels: usize,
    },
    /// The ground is clear: nothing stands on it (or only noise below the minimum cluster size).
    #[error("no obstacle on the ground")]
    NoObstacle,
    /// Every cluster is low enough to step over.
    #[error("only steppable clutter: {clusters} clusters, the tallest {tallest:.3} m")]
    OnlySteppableClutter {
        /// Clusters found, all steppable.
        clusters: usize,
        /// Top of the tallest above the ground plane, m.
        tallest: f64,
    },
    /// Obstacles exist but none is within the search's maximum radius of the seed.
    #[error("no obstacle within {max_radius} m of the search seed")]
    OutOfReach {
        /// The search's last radius (config `search.max_radius`), m.
        max_radius: f64,
    },
    /// The closest obstacle is too large (or has too many points) to move with a leg.
    #[error("the closest obstacle is too large to move: {extents:?} m, {points} points")]
    ObstacleTooLarge {
        /// The obstacle box's `[depth, width, height]`, m.
        extents: [f64; 3],
        /// Voxels in its cluster.
        points: usize,
        /// The grounded oriented box, robot frame.
        obstacle_box: OrientedBox,
    },
}

/// The ground plane found in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GroundPlane {
    /// The plane, robot frame, normal up.
    pub plane: Plane,
    /// Voxels within the RANSAC distance of the plane.
    pub inliers: usize,
    /// RANSAC iterations run (PCL's adaptive count, capped at `ground.max_iterations`).
    pub iterations: u32,
    /// Normal's angle to the robot's z axis, degrees.
    pub tilt_deg: f64,
}

/// One Euclidean cluster that stands above the ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ClusterSummary {
    /// Voxels in the cluster.
    pub points: usize,
    /// Axis-aligned box of the cluster's voxels, robot frame, m.
    pub aabb: Aabb,
    /// Highest point above the ground plane, m.
    pub top_height: f64,
    /// Low enough to step over; never manipulated.
    pub steppable: bool,
}

/// How the widening search went.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SearchInfo {
    /// Start point in the robot frame, m.
    pub seed: [f64; 3],
    /// Radius at which an obstacle was hit, m.
    pub radius: f64,
    /// Distance from the seed to the nearest obstacle point, m.
    pub nearest_distance: f64,
    /// Radius queries made, the hit included (1 when the first radius hit).
    pub queries: u32,
}

/// The obstacle a leg should touch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Detection {
    /// The ground plane the obstacle stands on.
    pub ground: GroundPlane,
    /// Index into `FrameReport::clusters`.
    pub cluster: usize,
    /// Voxels in the chosen cluster.
    pub cluster_points: usize,
    /// How the widening search found the obstacle.
    pub search: SearchInfo,
    /// Raw cluster box (PCL's getMinMax3D), robot frame.
    pub aabb: Aabb,
    /// The obstacle box, extended down to the ground plane and yawed to the footprint.
    pub obstacle_box: OrientedBox,
    /// Axis-aligned box of `obstacle_box` in the robot frame.
    pub grounded_aabb: Aabb,
    /// The key contact points on `obstacle_box` (config `key_points`), robot frame, in the
    /// configured order.
    pub key_points: Vec<KeyPoint>,
}

/// Point counts after each stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct StageCounts {
    /// Points in the cloud, invalid returns included.
    pub input: usize,
    /// NaN, inf, exactly (0, 0, 0), or beyond 1 km.
    pub invalid: usize,
    /// Valid points inside the passthrough box.
    pub in_workspace: usize,
    /// Voxel centroids after the voxel grid.
    pub voxels: usize,
    /// Voxels within `ground.distance_threshold` of the ground plane (removed as ground).
    pub plane_inliers: usize,
    /// Voxels left above or below the ground, which are clustered.
    pub non_plane: usize,
    /// Clusters of at least `min_points`.
    pub clusters: usize,
}

/// Time per stage, µs, from the injected clock (all zero on a manual clock).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct StageTimes {
    /// Drop invalid points, transform to the robot frame and crop, in one pass. When every
    /// passthrough axis is limited this pass also accumulates the voxels (no cropped copy).
    pub transform_crop: f64,
    /// Voxel centroids (fused case: only writing them out; else the whole voxel grid).
    pub voxel_grid: f64,
    /// RANSAC ground fit, refit and marking the inliers.
    pub ground_plane: f64,
    /// Copying out the voxels that are not ground.
    pub extract_nonplane: f64,
    /// Grid index, cluster extraction and per-cluster summaries.
    pub euclidean_cluster: f64,
    /// Seed point and widening radius search.
    pub radius_search: f64,
    /// Raw AABB and grounded oriented box of the chosen cluster.
    pub boxes: f64,
    /// Key points and the grounded AABB.
    pub key_points: f64,
    /// From the start of the frame to the end of the last stage it ran (stages a frame stopped
    /// before count 0).
    pub total: f64,
}

impl StageTimes {
    /// The stages' names, in the order of [`StageTimes::stages`] (`total` not included), for
    /// tables and benchmark reports.
    pub const NAMES: [&'static str; 8] = [
        "transform_crop",
        "voxel_grid",
        "ground_plane",
        "extract_nonplane",
        "euclidean_cluster",
        "radius_search",
        "boxes",
        "key_points",
    ];

    /// The per-stage times, µs, in the order of [`StageTimes::NAMES`].
    pub fn stages(&self) -> [f64; 8] {
        [
            self.transform_crop,
            self.voxel_grid,
            self.ground_plane,
            self.extract_nonplane,
            self.euclidean_cluster,
            self.radius_search,
            self.boxes,
            self.key_points,
        ]
    }
}

/// Everything one frame produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameReport {
    /// The obstacle to manipulate, or why there is none.
    pub outcome: Result<Detection, NoTarget>,
    /// Points left after each stage (as far as the frame got).
    pub counts: StageCounts,
    /// Time per stage, µs.
    pub times_us: StageTimes,
    /// The ground plane, when one was found, also when there is no target.
    pub ground: Option<GroundPlane>,
    /// Every kept cluster (steppable ones included), indexed as [`Detection::cluster`].
    pub clusters: Vec<ClusterSummary>,
}

/// The pipeline with its buffers.
#[derive(Debug)]
pub struct Detector {
    config: PerceptionConfig,
    cropped: Vec<[f32; 3]>,
    voxel: VoxelGrid,
    centroids: Vec<[f32; 3]>,
    ground_fitter: GroundFitter,
    ground_mask: Vec<bool>,
    non_plane: Vec<[f32; 3]>,
    grid: GridIndex,
    clusterer: Clusterer,
    eligible: Vec<bool>,
    boxes: BoxFitter,
    seed: Option<[f64; 3]>,
    radius: Option<f64>,
    chosen: Option<usize>,
}

struct Stopwatch<'a> {
    clock: &'a dyn Clock,
    last: f64,
    start: f64,
}

impl<'a> Stopwatch<'a> {
    fn new(clock: &'a dyn Clock) -> Self {
        let t = clock.now();
        Self { clock, last: t, start: t }
    }

    /// µs since the previous lap.
    fn lap(&mut self) -> f64 {
        let t = self.clock.now();
        let d = (t - self.last) * 1e6;
        self.last = t;
        if d.is_finite() {
            d.max(0.0)
        } else {
            0.0
        }
    }

    fn total(&self) -> f64 {
        let d = (self.last - self.start) * 1e6;
        if d.is_finite() {
            d.max(0.0)
        } else {
            0.0
        }
    }
}

impl Detector {
    /// A detector for `config`, checked first (see [`PerceptionConfig::validate`]); its buffers
    /// start empty and grow on the first frames.
    pub fn new(config: PerceptionConfig) -> Result<Detector, ConfigError> {
        config.validate()?;
        Ok(Detector {
            config,
            cropped: Vec::new(),
            voxel: VoxelGrid::new(),
            centroids: Vec::new(),
            ground_fitter: GroundFitter::new(),
            ground_mask: Vec::new(),
            non_plane: Vec::new(),
            grid: GridIndex::new(),
            clusterer: Clusterer::new(),
            eligible: Vec::new(),
            boxes: BoxFitter::new(),
            seed: None,
            radius: None,
            chosen: None,
        })
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &PerceptionConfig {
        &self.config
    }

    /// Last frame: voxel centroids in the robot frame.
    pub fn voxel_centroids(&self) -> &[[f32; 3]] {
        &self.centroids
    }

    /// Last frame: per voxel centroid, whether it is a ground-plane inlier.
    pub fn ground_mask(&self) -> &[bool] {
        &self.ground_mask
    }

    /// Last frame: the voxel centroids that are not ground, in the robot frame.
    pub fn non_plane_points(&self) -> &[[f32; 3]] {
        &self.non_plane
    }

    /// Last frame: per non-plane point, its cluster index (into `FrameReport::clusters`) or -1.
    pub fn cluster_labels(&self) -> &[i32] {
        &self.clusterer.labels
    }

    /// Last frame: indices into `non_plane_points` of cluster `k`.
    pub fn cluster_members(&self, k: usize) -> &[u32] {
        if k < self.clusterer.len() {
            self.clusterer.cluster(k)
        } else {
            &[]
        }
    }

    /// Last frame: the search seed and the radius at which it stopped (hit or gave up).
    pub fn search_seed(&self) -> Option<[f64; 3]> {
        self.seed
    }

    /// Last frame: the radius at which the widening search stopped (the hit, or the last tried
    /// when it gave up), m; `None` when the frame stopped before the search.
    pub fn search_radius(&self) -> Option<f64> {
        self.radius
    }

    /// Last frame: the chosen cluster, if any.
    pub fn chosen_cluster(&self) -> Option<usize> {
        self.chosen
    }

    /// Runs the pipeline on one frame: legi's own [`PointCloud`], a depth frame's cloud or any
    /// [`CloudView`] (a driver's records read in place). `camera_pose` is the cloud's frame in
    /// the robot frame. Never panics; bad input yields a [`NoTarget`].
    pub fn detect<'a>(
        &mut self,
        cloud: impl Into<CloudView<'a>>,
        camera_pose: &Pose,
        clock: &dyn Clock,
    ) -> FrameReport {
        self.detect_view(cloud.into(), camera_pose, clock)
    }

    fn detect_view(&mut self, cloud: CloudView<'_>, camera_pose: &Pose, clock: &dyn Clock) -> FrameReport {
        let mut sw = Stopwatch::new(clock);
        let mut times = StageTimes::default();
        let mut counts = StageCounts { input: cloud.len(), ..StageCounts::default() };
        self.seed = None;
        self.radius = None;
        self.chosen = None;
        self.centroids.clear();
        self.ground_mask.clear();
        self.non_plane.clear();
        self.clusterer.labels.clear();
        self.clusterer.spans.clear();
        self.clusterer.members.clear();
        let frame_out = |outcome, counts, mut times: StageTimes, sw: &Stopwatch, ground, clusters| {
            times.total = sw.total();
            FrameReport { outcome, counts, times_us: times, ground, clusters }
        };

        if !camera_pose.is_valid() {
            counts.invalid = counts.input;
            return frame_out(Err(NoTarget::InvalidCameraPose), counts, times, &sw, None, Vec::new());
        }
        let leaf = self.config.voxel_leaf as f32;
        if self.fused_crop_voxel(cloud, camera_pose, &mut counts) {
            times.transform_crop = sw.lap();
            self.voxel.finish(&mut self.centroids);
        } else {
            let bounds = self.transform_crop(cloud, camera_pose, &mut counts);
            times.transform_crop = sw.lap();
            self.voxel.downsample(&self.cropped, &bounds, leaf, &mut self.centroids);
        }
        counts.voxels = self.centroids.len();
        times.voxel_grid = sw.lap();
        if self.centroids.is_empty() {
            let why = if counts.invalid == counts.input {
                NoTarget::NoValidPoints
            } else {
                NoTarget::NothingInWorkspace { valid: counts.input - counts.invalid }
            };
            return frame_out(Err(why), counts, times, &sw, None, Vec::new());
        }

        let Some(fit) = self.ground_fitter.fit(&self.centroids, &self.config.ground) else {
            times.ground_plane = sw.lap();
            return frame_out(Err(NoTarget::NoPlane { voxels: counts.voxels }), counts, times, &sw, None, Vec::new());
        };
        let plane = fit.plane;
        counts.plane_inliers =
            mark_inliers(&self.centroids, &plane, self.config.ground.distance_threshold, &mut self.ground_mask);
        let ground = GroundPlane {
            plane,
            inliers: counts.plane_inliers,
            iterations: fit.iterations,
            tilt_deg: plane.tilt_deg(),
        };
        times.ground_plane = sw.lap();

        self.non_plane.extend(self.centroids.iter().zip(&self.ground_mask).filter(|(_, g)| !**g).map(|(p, _)| *p));
        counts.non_plane = self.non_plane.len();
        times.extract_nonplane = sw.lap();

        let tol = self.config.cluster.tolerance as f32;
        self.grid.build(&self.non_plane, tol);
        self.clusterer.extract(&self.non_plane, &self.grid, tol, self.config.cluster.min_points as usize);
        counts.clusters = self.clusterer.len();
        let clusters = self.summarise_clusters(&plane);
        times.euclidean_cluster = sw.lap();
        if clusters.is_empty() {
            return frame_out(Err(NoTarget::NoObstacle), counts, times, &sw, Some(ground), clusters);
        }
        if clusters.iter().all(|c| c.steppable) {
            let tallest = clusters.iter().map(|c| c.top_height).fold(f64::NEG_INFINITY, f64::max);
            let why = NoTarget::OnlySteppableClutter { clusters: clusters.len(), tallest };
            return frame_out(Err(why), counts, times, &sw, Some(ground), clusters);
        }

        let seed = self.seed_point(camera_pose, &plane);
        self.seed = Some(seed);
        self.eligible.clear();
        self.eligible.extend(clusters.iter().map(|c| !c.steppable));
        let found = self.widening_search(seed);
        times.radius_search = sw.lap();
        let Some((k, search)) = found else {
            let why = NoTarget::OutOfReach { max_radius: self.config.search.max_radius };
            return frame_out(Err(why), counts, times, &sw, Some(ground), clusters);
        };
        self.chosen = Some(k);

        let members = self.clusterer.cluster(k);
        let pts = &self.non_plane;
        let aabb = Aabb::of(members.iter().map(|&i| pts[i as usize]));
        let obb = self.boxes.fit(
            members.iter().map(|&i| pts[i as usize]),
            &plane,
            self.config.obstacle.yaw_min_area_gain,
            self.config.obstacle.box_trim_fraction,
        );
        times.boxes = sw.lap();
        let (Some(aabb), Some(obb)) = (aabb, obb) else {
            // A kept cluster has at least one point, so this cannot happen; stay typed anyway.
            return frame_out(Err(NoTarget::NoObstacle), counts, times, &sw, Some(ground), clusters);
        };
        let o = &self.config.obstacle;
        let size = members.len();
        if obb.extents[0].max(obb.extents[1]) > o.max_length
            || obb.extents[2] > o.max_height
            || size > self.config.cluster.max_points as usize
        {
            let why = NoTarget::ObstacleTooLarge { extents: obb.extents, points: size, obstacle_box: obb };
            return frame_out(Err(why), counts, times, &sw, Some(ground), clusters);
        }
        let key_points = obb.key_points(&self.config.key_points);
        let grounded_aabb = grounded_aabb(&obb);
        times.key_points = sw.lap();
        let det = Detection {
            ground,
            cluster: k,
            cluster_points: size,
            search,
            aabb,
            obstacle_box: obb,
            grounded_aabb,
            key_points,
        };
        frame_out(Ok(det), counts, times, &sw, Some(ground), clusters)
    }

    /// The cropping box in f32, each axis clamped to ±MAX_COORDINATE.
    fn crop_limits(&self) -> [[f32; 2]; 3] {
        let m = f64::from(MAX_COORDINATE);
        let pt = &self.config.passthrough;
        [pt.x, pt.y, pt.z].map(|l| {
            let [a, b] = l.unwrap_or([-m, m]);
            [a.max(-m) as f32, b.min(m) as f32]
        })
    }

    /// One pass over the cloud: drop invalid points, move to the robot frame, keep those in
    /// the workspace and hand them to `keep`. Returns the number of invalid points.
    fn transform_f32(pose: &Pose) -> ([[f32; 3]; 3], [f32; 3]) {
        let iso = pose.to_isometry();
        let m = iso.rotation.to_rotation_matrix().into_inner();
        let r: [[f32; 3]; 3] = [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)] as f32));
        let t = iso.translation.vector;
        (r, [t.x as f32, t.y as f32, t.z as f32])
    }

    #[inline(always)]
    fn crop_pass(cloud: CloudView<'_>, pose: &Pose, lim: [[f32; 2]; 3], mut keep: impl FnMut(&[f32; 3])) -> usize {
        let (r, t) = Self::transform_f32(pose);
        let [lx, ly, lz] = lim;
        let mut invalid = 0usize;
        cloud.for_each(|p| {
            let q = [
                r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
                r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
                r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
            ];
            // NaN and inf fail these comparisons (inf * 0 gives NaN), so only (0, 0, 0) needs
            // its own test; validity is counted on the rejected points only.
            let inside =
                q[0] >= lx[0] && q[0] <= lx[1] && q[1] >= ly[0] && q[1] <= ly[1] && q[2] >= lz[0] && q[2] <= lz[1];
            let zero = p[0] == 0.0 && p[1] == 0.0 && p[2] == 0.0;
            if inside && !zero {
                keep(&q);
            } else if zero
                || !PointCloud::is_valid_point(p)
                || !q.iter().all(|v| v.is_finite() && v.abs() <= MAX_COORDINATE)
            {
                invalid += 1;
            }
        });
        invalid
    }

    /// With every passthrough axis limited, crop and voxel accumulation share one pass (no
    /// cropped copy). False, with nothing done, when an axis is unlimited or the crop box is
    /// too large for the dense voxel table.
    fn fused_crop_voxel(&mut self, cloud: CloudView<'_>, pose: &Pose, counts: &mut StageCounts) -> bool {
        let pt = &self.config.passthrough;
        if pt.x.is_none() || pt.y.is_none() || pt.z.is_none() {
            return false;
        }
        let lim = self.crop_limits();
        let bounds = Bounds { min: lim.map(|l| l[0]), max: lim.map(|l| l[1]) };
        if !self.voxel.begin(&bounds, self.config.voxel_leaf as f32) {
            return false;
        }
        let (r, t) = Self::transform_f32(pose);
        let (kept, invalid) = self.voxel.crop_accumulate(cloud, r, t, lim, MAX_COORDINATE);
        counts.invalid = invalid;
        counts.in_workspace = kept;
        self.cropped.clear();
        true
    }

    fn transform_crop(&mut self, cloud: CloudView<'_>, pose: &Pose, counts: &mut StageCounts) -> Bounds {
        let lim = self.crop_limits();
        let mut bounds = Bounds::EMPTY;
        self.cropped.clear();
        let cropped = &mut self.cropped;
        counts.invalid = Self::crop_pass(cloud, pose, lim, |q| {
            bounds.grow(q);
            cropped.push(*q);
        });
        counts.in_workspace = self.cropped.len();
        bounds
    }

    fn summarise_clusters(&self, plane: &Plane) -> Vec<ClusterSummary> {
        let step = self.config.obstacle.steppable_height;
        (0..self.clusterer.len())
            .map(|k| {
                let members = self.clusterer.cluster(k);
                let pts = members.iter().map(|&i| self.non_plane[i as usize]);
                let top = pts
                    .clone()
                    .map(|p| plane.height(&Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))))
                    .fold(f64::NEG_INFINITY, f64::max);
                let aabb = Aabb::of(pts).unwrap_or(Aabb { min: [0.0; 3], max: [0.0; 3] });
                ClusterSummary { points: members.len(), aabb, top_height: top, steppable: top <= step }
            })
            .collect()
    }

    fn seed_point(&self, camera: &Pose, plane: &Plane) -> [f64; 3] {
        match self.config.search.seed {
            SeedPoint::Point(p) => p,
            SeedPoint::OpticalAxisOnPlane => {
                let iso = camera.to_isometry();
                let o = iso.translation.vector;
                let dir = iso.rotation * Vector3::z();
                let n = plane.normal_vector();
                let den = n.dot(&dir);
                let mut s = if den.abs() > 1e-9 { -(n.dot(&o) + plane.offset) / den } else { -1.0 };
                // The axis misses the plane (points above the horizon): look 1 m ahead, as PCL's
                // reference does.
                if !(s > 0.0 && s.is_finite()) {
                    s = 1.0;
                }
                let q = o + dir * s;
                [q.x, q.y, q.z]
            }
        }
    }

    /// The paper's octree radius search: grow the radius from the seed until a point of an
    /// eligible cluster is inside; the nearest such point decides the cluster.
    fn widening_search(&mut self, seed: [f64; 3]) -> Option<(usize, SearchInfo)> {
        let s = self.config.search;
        let q = seed.map(|v| v as f32);
        let steps = ((s.max_radius - s.initial_radius) / s.radius_step + 1e-9).floor() as u32;
        for i in 0..=steps {
            let r = s.initial_radius + f64::from(i) * s.radius_step;
            self.radius = Some(r);
            let queries = i + 1;
            let r2 = (r * r) as f32;
            let mut best: Option<(f32, u32)> = None;
            let (labels, eligible, pts) = (&self.clusterer.labels, &self.eligible, &self.non_plane);
            self.grid.for_each_near(&q, r as f32, |j| {
                let l = labels[j as usize];
                if l != NOISE && eligible[l as usize] {
                    let d2 = dist2(&pts[j as usize], &q);
                    if d2 <= r2 && best.is_none_or(|b| d2 < b.0) {
                        best = Some((d2, j));
                    }
                }
            });
            if let Some((d2, j)) = best {
                let k = labels[j as usize] as usize;
                let info = SearchInfo { seed, radius: r, nearest_distance: f64::from(d2.sqrt()), queries };
                return Some((k, info));
            }
        }
        None
    }
}

fn grounded_aabb(b: &OrientedBox) -> Aabb {
    let mut min = [f64::INFINITY; 3];
    let mut max = [f64::NEG_INFINITY; 3];
    for d in [0.0, 1.0] {
        for w in [0.0, 1.0] {
            for h in [0.0, 1.0] {
                let p = b.point_at(d, w, h);
                for a in 0..3 {
                    min[a] = min[a].min(p[a]);
                    max[a] = max[a].max(p[a]);
                }
            }
        }
    }
    Aabb { min, max }
}
