//! Euclidean cluster extraction (PCL's EuclideanClusterExtraction): connected components of
//! the "closer than tolerance" graph, found by flood fill over the grid index.

use crate::grid::{dist2, GridIndex};
use crate::voxel::Bounds;

/// Label of a point that belongs to no kept cluster (its component was too small).
pub const NOISE: i32 = -1;

/// Reusable buffers and the last result.
#[derive(Debug, Default)]
pub struct Clusterer {
    /// Per point: index into `spans`, or [`NOISE`].
    pub labels: Vec<i32>,
    /// Point indices grouped by component: component k of the kept ones is
    /// `members[spans[k].0 .. spans[k].1]`.
    pub members: Vec<u32>,
    /// Per kept cluster, its `[start, end)` range in `members`; the cluster index is the position
    /// here.
    pub spans: Vec<(u32, u32)>,
    /// The points not labelled yet, grouped by occupied grid cell and by index within a cell:
    /// cell c's are `pending[block[c]..block[c] + unseen[c]]`, in a block as long as the cell's
    /// point count.
    pending: Vec<Pending>,
    block: Vec<u32>,
    unseen: Vec<u32>,
    /// Per occupied cell, the cells of its grid block that may still hold unseen points:
    /// `near[near_start[c]..near_start[c] + near_len[c]]`, in the block's order. A cell found
    /// empty is dropped from the list for good (no point becomes unseen again).
    near: Vec<u32>,
    near_start: Vec<u32>,
    near_len: Vec<u32>,
    /// Per occupied cell, the bounding box of its points.
    bounds: Vec<Bounds>,
}

/// A point waiting to be labelled, with its coordinates, so the flood's distance tests read
/// one contiguous list per cell.
#[derive(Debug, Clone, Copy)]
struct Pending {
    p: [f32; 3],
    index: u32,
}

const UNSEEN: i32 = i32::MIN;

/// One step of the flood fill: collecting the unseen neighbours of `p` in a grid cell.
struct Flood<'a> {
    /// The queue: `members[..tail]`; one spare slot past the last point.
    members: &'a mut [u32],
    tail: usize,
    pending: &'a mut [Pending],
    block: &'a [u32],
    unseen: &'a mut [u32],
    p: [f32; 3],
    tol2: f32,
}

impl Flood<'_> {
    /// Queues the cell's unseen points within the tolerance and drops them from its pending
    /// list, keeping the others in index order. So only unseen points are ever tested, and
    /// they join in the order a plain flood fill over all the cell's points adds them.
    /// Without branches in the loop: whether a point joins is data-dependent and unpredictable.
    #[inline(always)]
    fn visit(&mut self, c: u32) {
        let c = c as usize;
        let left = self.unseen[c] as usize;
        let start = self.block[c] as usize;
        let list = &mut self.pending[start..start + left];
        let mut kept = 0;
        for k in 0..list.len() {
            let e = list[k];
            let hit = dist2(&e.p, &self.p) <= self.tol2;
            self.members[self.tail] = e.index;
            self.tail += usize::from(hit);
            // In-place stable compaction: `kept` never passes the entry being read.
            list[kept] = e;
            kept += usize::from(!hit);
        }
        self.unseen[c] = kept as u32;
    }
}

impl Clusterer {
    /// A clusterer with empty buffers (kept and reused from frame to frame).
    pub fn new() -> Self {
        Self::default()
    }

    /// Clusters `points` (indexed by `grid`, built with cells >= `tolerance`). Components with
    /// fewer than `min_points` become [`NOISE`]; all others are kept, however large (the
    /// caller decides what is too large to move).
    pub fn extract(&mut self, points: &[[f32; 3]], grid: &GridIndex, tolerance: f32, min_points: usize) {
        self.labels.clear();
        self.labels.resize(points.len(), UNSEEN);
        self.members.clear();
        self.members.resize(points.len() + 1, 0);
        self.spans.clear();
        self.fill_blocks(points, grid);
        let tol2 = tolerance * tolerance;
        let mut tail = 0;
        // Cells to visit for one queued point: those of its block that still have unseen
        // points, found without branching before any is visited (a visit changes only its
        // own cell, so this is the plain flood fill's sequence of visits: a block cell the
        // query cube misses holds no point within the tolerance). A test per cell of whether
        // it was empty mispredicted about as often as not. The filter compacts the cell's
        // list in place, so the next point of the cell skips the cells found empty.
        //
        // It also skips a cell whose points' bounding box is beyond the tolerance: its point
        // nearest to p is no nearer than the box's, in float too (rounding is monotonic, so
        // each |p_a - q_a| is at least the box's on that axis, and so are the squares and the
        // sums, added in `dist2`'s order), so none of its points would join and the visit
        // would change nothing.
        let mut todo = [0u32; 27];
        for seed in 0..points.len() {
            if self.labels[seed] != UNSEEN {
                continue;
            }
            let start = tail;
            self.members[tail] = seed as u32;
            tail += 1;
            self.remove_seed(grid.cell_of(seed as u32) as usize, seed as u32);
            // The member list doubles as the flood-fill queue.
            let mut head = start;
            while head < tail {
                let i = self.members[head];
                let p = points[i as usize];
                head += 1;
                let mut flood = Flood {
                    members: &mut self.members,
                    tail,
                    pending: &mut self.pending,
                    block: &self.block,
                    unseen: &mut self.unseen,
                    p,
                    tol2,
                };
                if grid.cube_in_block(i, &p, tolerance) {
                    let own = grid.cell_of(i) as usize;
                    let (s, len) = (self.near_start[own] as usize, self.near_len[own] as usize);
                    let cells = &mut self.near[s..s + len];
                    let (mut n, mut m) = (0, 0);
                    for k in 0..cells.len().min(todo.len()) {
                        let c = cells[k];
                        // In-place stable compaction: `n` never passes `k`.
                        cells[n] = c;
                        let live = flood.unseen[c as usize] != 0;
                        n += usize::from(live);
                        let Bounds { min: lo, max: hi } = self.bounds[c as usize];
                        // The box's point nearest to p (`min`/`max`, not `clamp`, which
                        // panics on the inverted box of a cell without finite points).
                        let b = [0, 1, 2].map(|a| p[a].max(lo[a]).min(hi[a]));
                        todo[m] = c;
                        m += usize::from(live & (dist2(&b, &p) <= tol2));
                    }
                    self.near_len[own] = n as u32;
                    for &c in &todo[..m] {
                        flood.visit(c);
                    }
                } else {
                    grid.for_each_cell_near(&p, tolerance, |c| flood.visit(c));
                }
                tail = flood.tail;
            }
            // Labels are written per component, once it is complete: the flood itself tracks
            // who is unseen through the pending lists.
            let kept = tail - start >= min_points;
            let label = if kept { self.spans.len() as i32 } else { NOISE };
            for &m in &self.members[start..tail] {
                self.labels[m as usize] = label;
            }
            if kept {
                self.spans.push((start as u32, tail as u32));
            } else {
                tail = start;
            }
        }
        self.members.truncate(tail);
    }

    /// Copies the grid's points with their coordinates, cell by cell.
    fn fill_blocks(&mut self, points: &[[f32; 3]], grid: &GridIndex) {
        self.pending.clear();
        self.block.clear();
        self.unseen.clear();
        self.near.clear();
        self.near_start.clear();
        self.near_len.clear();
        self.bounds.clear();
        let order = grid.order();
        for c in 0..grid.cells() as u32 {
            let block = grid.block(c);
            self.near_start.push(self.near.len() as u32);
            self.near_len.push(block.len() as u32);
            self.near.extend_from_slice(block);
            let (s, e) = (grid.cell_offset(c) as usize, grid.cell_offset(c + 1) as usize);
            self.block.push(self.pending.len() as u32);
            self.unseen.push((e - s) as u32);
            self.pending.extend(order[s..e].iter().map(|&i| Pending { p: points[i as usize], index: i }));
            let mut b = Bounds::EMPTY;
            order[s..e].iter().for_each(|&i| b.grow(&points[i as usize]));
            self.bounds.push(b);
        }
    }

    /// Drops the seed from its cell's pending list. Every point before the seed is labelled,
    /// so it is the list's first entry.
    fn remove_seed(&mut self, c: usize, seed: u32) {
        let (Some(&b), Some(u)) = (self.block.get(c), self.unseen.get_mut(c)) else { return };
        let (b, n) = (b as usize, *u as usize);
        debug_assert_eq!(self.pending.get(b).map(|e| e.index), Some(seed));
        if n > 0 && self.pending.get(b).map(|e| e.index) == Some(seed) {
            self.pending.copy_within(b + 1..b + n, b);
            *u -= 1;
        }
    }

    /// Point indices of kept cluster `k`, in flood-fill order. Panics if `k >= len()`.
    pub fn cluster(&self, k: usize) -> &[u32] {
        let (s, e) = self.spans[k];
        &self.members[s as usize..e as usize]
    }

    /// Number of kept clusters (at least `min_points` each) from the last extraction.
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// True when the last extraction kept no cluster.
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blob(c: [f32; 3], n: usize, step: f32) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                [c[0] + (i % 10) as f32 * step, c[1] + (i / 10 % 10) as f32 * step, c[2] + (i / 100) as f32 * step]
            })
            .collect()
    }

    #[test]
    fn separates_blobs_and_drops_small_ones() {
        let mut pts = blob([0.0, 0.0, 0.0], 300, 0.01);
        pts.extend(blob([0.5, 0.0, 0.0], 200, 0.01));
        pts.extend(blob([0.0, 0.5, 0.0], 10, 0.01));
        let mut g = GridIndex::new();
        g.build(&pts, 0.02);
        let mut c = Clusterer::new();
        c.extract(&pts, &g, 0.02, 50);
        assert_eq!(c.len(), 2);
        let mut sizes: Vec<usize> = (0..c.len()).map(|k| c.cluster(k).len()).collect();
        sizes.sort();
        assert_eq!(sizes, vec![200, 300]);
        assert!(c.labels[500..].iter().all(|&l| l == NOISE));
        assert!(c.labels[..300].iter().all(|&l| l == c.labels[0]));
    }

    #[test]
    fn chain_links_across_cells() {
        // Points 0.015 apart in a line are one cluster at tolerance 0.02.
        let pts: Vec<[f32; 3]> = (0..100).map(|i| [i as f32 * 0.015, 0.0, 0.0]).collect();
        let mut g = GridIndex::new();
        g.build(&pts, 0.02);
        let mut c = Clusterer::new();
        c.extract(&pts, &g, 0.02, 1);
        assert_eq!(c.len(), 1);
        c.extract(&pts, &g, 0.01, 1);
        assert_eq!(c.len(), 100);
    }

    /// The flood fill before per-cell bookkeeping: every point of the query cube, checked.
    fn plain_flood(
        points: &[[f32; 3]],
        grid: &GridIndex,
        tol: f32,
        min_points: usize,
    ) -> (Vec<i32>, Vec<u32>, Vec<(u32, u32)>) {
        let mut labels = vec![UNSEEN; points.len()];
        let (mut members, mut spans) = (Vec::new(), Vec::new());
        for seed in 0..points.len() {
            if labels[seed] != UNSEEN {
                continue;
            }
            let (label, start) = (spans.len() as i32, members.len());
            labels[seed] = label;
            members.push(seed as u32);
            let mut head = start;
            while head < members.len() {
                let p = points[members[head] as usize];
                head += 1;
                grid.for_each_near(&p, tol, |j| {
                    if labels[j as usize] == UNSEEN && dist2(&points[j as usize], &p) <= tol * tol {
                        labels[j as usize] = label;
                        members.push(j);
                    }
                });
            }
            if members.len() - start >= min_points {
                spans.push((start as u32, members.len() as u32));
            } else {
                members[start..].iter().for_each(|&m| labels[m as usize] = NOISE);
                members.truncate(start);
            }
        }
        (labels, members, spans)
    }

    #[test]
    fn same_clusters_in_the_same_order_as_the_plain_flood_fill() {
        // Noisy blobs, a chain and scattered points; tolerance at and below the cell size.
        let frac = |v: f64| (v - v.floor()) as f32;
        let mut pts: Vec<[f32; 3]> = Vec::new();
        for b in 0..6 {
            let c = [b as f32 * 0.13, (b % 2) as f32 * 0.1, 0.0];
            pts.extend((0..300).map(|i| {
                let f = f64::from(i + 300 * b);
                [c[0] + frac(f * 0.618_034) * 0.08, c[1] + frac(f * 0.414_214) * 0.08, frac(f * 0.732_051) * 0.05]
            }));
        }
        pts.extend((0..60).map(|i| [i as f32 * 0.017, -0.2, 0.1]));
        pts.extend((0..200).map(|i| {
            let f = f64::from(i);
            [frac(f * 0.236_068) * 0.8, frac(f * 0.577_215) * 0.5 - 0.25, frac(f * 0.645_751) * 0.3]
        }));
        for (tol, cell) in [(0.02f32, 0.02f32), (0.015, 0.02), (0.02, 0.05)] {
            let mut g = GridIndex::new();
            g.build(&pts, cell);
            let mut c = Clusterer::new();
            c.extract(&pts, &g, tol, 10);
            let (labels, members, spans) = plain_flood(&pts, &g, tol, 10);
            assert!(spans.len() > 3, "tol {tol}: {} clusters", spans.len());
            assert_eq!(c.labels, labels, "tol {tol} cell {cell}");
            assert_eq!(c.members, members, "tol {tol} cell {cell}");
            assert_eq!(c.spans, spans, "tol {tol} cell {cell}");
        }
    }
}
