//! A uniform grid over a point set (one level of an octree, with cells at least as large as
//! the query radius used for clustering), rebuilt per frame in reused buffers. Radius queries
//! visit only the cells the query cube overlaps.
//!
//! Only occupied cells are stored, ordered by (z, y) row and by x within a row, with a
//! directory per row: the points above the ground of a cluttered sensor frame are a few
//! thousand spread over a box of ~10^6 cells, and a directory per cell cost three passes over
//! all of them per frame.

use crate::voxel::{to_cell, Bounds};

/// Cap on cells; beyond it cells grow (still correct for neighbour queries, just coarser).
const MAX_CELLS: usize = 1 << 21;

/// A uniform grid over a point set for radius queries (see the module docs): which points lie
/// in which cell, and which occupied cells neighbour each other. Rebuilt per frame by
/// [`GridIndex::build`], in buffers kept across frames.
#[derive(Debug, Default)]
pub struct GridIndex {
    origin: [f32; 3],
    cell: f32,
    dims: [usize; 3],
    /// Occupied cells of row `z * dims[1] + y` are `row_cells[row]..row_cells[row + 1]`, by x.
    row_cells: Vec<u32>,
    /// Per occupied cell: its x, and its points `order[cell_start[c]..cell_start[c + 1]]` by
    /// index.
    cell_x: Vec<u32>,
    cell_start: Vec<u32>,
    order: Vec<u32>,
    /// Per point, its occupied cell.
    point_cell: Vec<u32>,
    /// Per occupied cell: its (x, y, z), and the occupied cells of its 3 x 3 x 3 block
    /// (itself included) `neighbours[neighbour_start[c]..neighbour_start[c + 1]]`, in the
    /// order z, y, x.
    cell_xyz: Vec<[u32; 3]>,
    neighbour_start: Vec<u32>,
    neighbours: Vec<u32>,
    /// Build scratch: per point its row and x; points by x; per row a write cursor.
    point_row: Vec<u32>,
    point_x: Vec<u32>,
    by_x: Vec<u32>,
    cursor: Vec<u32>,
}

impl GridIndex {
    /// An empty index; [`GridIndex::build`] fills it.
    pub fn new() -> Self {
        Self::default()
    }

    /// Edge of a cell, m: at least the `min_cell` asked for, larger when the point set's box would
    /// need more than 2^21 cells.
    pub fn cell_size(&self) -> f32 {
        self.cell
    }

    /// Indexes `points` with cells of at least `min_cell` (> 0).
    pub fn build(&mut self, points: &[[f32; 3]], min_cell: f32) {
        self.row_cells.clear();
        self.cell_x.clear();
        self.cell_start.clear();
        self.order.clear();
        self.point_cell.clear();
        self.cell_xyz.clear();
        self.neighbour_start.clear();
        self.neighbours.clear();
        self.dims = [0; 3];
        let mut b = Bounds::EMPTY;
        points.iter().for_each(|p| b.grow(p));
        if points.is_empty() || b.is_empty() || !(min_cell > 0.0) {
            return;
        }
        let mut cell = min_cell;
        let dims = loop {
            let d = [0, 1, 2].map(|a| (((b.max[a] - b.min[a]) / cell).floor() as usize).saturating_add(1));
            let n = d[0].saturating_mul(d[1]).saturating_mul(d[2]);
            if n <= MAX_CELLS {
                break d;
            }
            cell *= ((n as f32 / MAX_CELLS as f32).cbrt() * 1.01).max(1.01);
        };
        self.origin = b.min;
        self.cell = cell;
        self.dims = dims;
        self.point_row.clear();
        self.point_x.clear();
        for p in points {
            let [x, y, z] = self.cell_coords(p);
            self.point_row.push((z * dims[1] + y) as u32);
            self.point_x.push(x as u32);
        }
        // Two stable counting sorts, by x and then by row: points end up ordered by cell
        // number `row * dims[0] + x`, and by index within a cell.
        counting_sort(&self.point_x, 0..points.len() as u32, dims[0], &mut self.cursor, &mut self.by_x);
        let rows = dims[1] * dims[2];
        let by_x = std::mem::take(&mut self.by_x);
        counting_sort(&self.point_row, by_x.iter().copied(), rows, &mut self.cursor, &mut self.order);
        self.by_x = by_x;
        // Runs of one (row, x) in `order` are the occupied cells.
        self.point_cell.resize(points.len(), 0);
        self.row_cells.resize(rows + 1, 0);
        let mut last = None;
        for (k, &i) in self.order.iter().enumerate() {
            let key = (self.point_row[i as usize], self.point_x[i as usize]);
            if last != Some(key) {
                last = Some(key);
                self.row_cells[key.0 as usize + 1] += 1;
                self.cell_x.push(key.1);
                self.cell_start.push(k as u32);
                let (y, z) = (key.0 as usize % dims[1], key.0 as usize / dims[1]);
                self.cell_xyz.push([key.1, y as u32, z as u32]);
            }
            self.point_cell[i as usize] = self.cell_x.len() as u32 - 1;
        }
        self.cell_start.push(self.order.len() as u32);
        for r in 0..rows {
            self.row_cells[r + 1] += self.row_cells[r];
        }
        self.neighbour_blocks();
    }

    /// Each occupied cell's occupied neighbours. Cells come row by row and by x within a row,
    /// so in each of the 3 x 3 neighbouring rows the first candidate only moves forward: one
    /// cursor per neighbouring row makes this linear in the cells.
    fn neighbour_blocks(&mut self) {
        let [_, ny, nz] = self.dims;
        self.neighbour_start.push(0);
        // Per neighbouring row (dz, dy) in the order z, y: its cells' range, and the cursor.
        let mut rows = [(0usize, 0usize, 0usize); 9];
        let mut current_row = usize::MAX;
        for c in 0..self.cell_xyz.len() {
            let [x, y, z] = self.cell_xyz[c];
            let row = z as usize * ny + y as usize;
            if row != current_row {
                current_row = row;
                for (k, slot) in rows.iter_mut().enumerate() {
                    let (zz, yy) = (z as usize + k / 3, y as usize + k % 3);
                    // Offsets -1..=1 as zz - 1, yy - 1; outside the grid is an empty row.
                    *slot = if zz == 0 || yy == 0 || zz > nz || yy > ny {
                        (0, 0, 0)
                    } else {
                        let r = (zz - 1) * ny + (yy - 1);
                        let (s, e) = (self.row_cells[r] as usize, self.row_cells[r + 1] as usize);
                        (s, e, s)
                    };
                }
            }
            for (_, e, cursor) in rows.iter_mut() {
                while *cursor < *e && self.cell_x[*cursor] + 1 < x {
                    *cursor += 1;
                }
                let mut n = *cursor;
                while n < *e && self.cell_x[n] <= x + 1 {
                    self.neighbours.push(n as u32);
                    n += 1;
                }
            }
            self.neighbour_start.push(self.neighbours.len() as u32);
        }
    }

    /// The cell of `p`: `floor((p - origin) / cell)`, which is the truncation since `p` is not
    /// below `origin` (a libm `floor` call on baseline x86-64, and a saturating cast to usize
    /// is several instructions per axis).
    #[inline]
    fn cell_coords(&self, p: &[f32; 3]) -> [usize; 3] {
        [0, 1, 2].map(|a| to_cell((p[a] - self.origin[a]) / self.cell, (self.dims[a] - 1) as f32) as usize)
    }

    /// Number of occupied cells.
    pub fn cells(&self) -> usize {
        self.cell_x.len()
    }

    /// Points of occupied cell `c`, by index.
    #[inline]
    pub fn cell_points(&self, c: u32) -> &[u32] {
        let c = c as usize;
        &self.order[self.cell_start[c] as usize..self.cell_start[c + 1] as usize]
    }

    /// All indexed points, cell by cell and by index within a cell; occupied cell `c` is
    /// `order()[cell_offset(c)..cell_offset(c + 1)]`.
    #[inline]
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// Where occupied cell `c`'s points start in [`GridIndex::order`] (`c` up to `cells()`).
    #[inline]
    pub fn cell_offset(&self, c: u32) -> u32 {
        self.cell_start[c as usize]
    }

    /// The occupied cell of point `i`.
    #[inline]
    pub fn cell_of(&self, i: u32) -> u32 {
        self.point_cell[i as usize]
    }

    /// The cells `floor((q -+ r - origin) / cell)` per axis, clamped to the grid; `None` when
    /// the cube misses the grid.
    #[inline]
    fn cube(&self, q: &[f32; 3], r: f32) -> Option<([usize; 3], [usize; 3])> {
        if self.order.is_empty() || !(r >= 0.0) || !q.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        for a in 0..3 {
            // Casts truncate, which is the floor wherever the result is used (l > 0, h >= 0).
            let l = (q[a] - r - self.origin[a]) / self.cell;
            let h = (q[a] + r - self.origin[a]) / self.cell;
            if h < 0.0 || l >= self.dims[a] as f32 {
                return None;
            }
            lo[a] = if l > 0.0 { l as usize } else { 0 };
            hi[a] = (h as usize).min(self.dims[a] - 1);
        }
        Some((lo, hi))
    }

    /// Occupied cells with coordinates within `lo..=hi`, in the order z, y, x.
    #[inline]
    fn cells_in(&self, lo: [usize; 3], hi: [usize; 3], mut f: impl FnMut(u32)) {
        let (x0, x1) = (lo[0] as u32, hi[0] as u32);
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                let row = z * self.dims[1] + y;
                let (s, e) = (self.row_cells[row] as usize, self.row_cells[row + 1] as usize);
                let xs = &self.cell_x[s..e];
                // Rows are mostly short: a linear scan beats a binary search there.
                let mut k = if xs.len() <= 16 {
                    xs.iter().take_while(|&&x| x < x0).count()
                } else {
                    xs.partition_point(|&x| x < x0)
                };
                while k < xs.len() && xs[k] <= x1 {
                    f((s + k) as u32);
                    k += 1;
                }
            }
        }
    }

    /// Calls `f(cell)` for every occupied cell overlapping the cube of half-size `r` around
    /// `q`, in the order z, y, x.
    #[inline]
    pub fn for_each_cell_near(&self, q: &[f32; 3], r: f32, f: impl FnMut(u32)) {
        if let Some((lo, hi)) = self.cube(q, r) {
            self.cells_in(lo, hi, f);
        }
    }

    /// Whether the cube of half-size `r` around indexed point `i` at `q` stays within the 3 x 3
    /// x 3 block of `i`'s cell: then [`GridIndex::block`] of that cell holds every cell
    /// [`GridIndex::for_each_cell_near`] visits, in the same order, and the few the cube misses
    /// (at r = cell size it overlaps all 27, so telling which would cost more than visiting
    /// them). False when the cube leaves the block (r above the cell size, or by rounding at
    /// r = cell size); the caller then asks `for_each_cell_near`.
    #[inline]
    pub fn cube_in_block(&self, i: u32, q: &[f32; 3], r: f32) -> bool {
        if !(r >= 0.0) || !q.iter().all(|v| v.is_finite()) {
            return false;
        }
        let Some(&c) = self.point_cell.get(i as usize) else { return false };
        let at = self.cell_xyz[c as usize];
        for a in 0..3 {
            // The cube's cells are floor(l) ..= floor(h) as in `cube`; compared with the
            // point's cell in float (exact for these integers): floor(l) >= at - 1 iff
            // l >= at - 1, floor(h) <= at + 1 iff h < at + 2.
            let l = (q[a] - r - self.origin[a]) / self.cell;
            let h = (q[a] + r - self.origin[a]) / self.cell;
            let at = at[a] as f32;
            if l < at - 1.0 || h >= at + 2.0 {
                return false;
            }
        }
        true
    }

    /// The occupied cells of occupied cell `c`'s 3 x 3 x 3 block (its own included), in the
    /// order z, y, x.
    #[inline]
    pub fn block(&self, c: u32) -> &[u32] {
        let c = c as usize;
        &self.neighbours[self.neighbour_start[c] as usize..self.neighbour_start[c + 1] as usize]
    }

    /// Calls `f(index)` for every point in the cells overlapping the cube of half-size `r`
    /// around `q` (a superset of the ball; callers check the distance), cell by cell in the
    /// order z, y, x, and by index within a cell.
    #[inline]
    pub fn for_each_near(&self, q: &[f32; 3], r: f32, mut f: impl FnMut(u32)) {
        self.for_each_cell_near(q, r, |c| self.cell_points(c).iter().for_each(|&i| f(i)));
    }
}

/// Stable counting sort of `items` (in their given order) by `keys[item]` < `buckets` into
/// `out`; `cursor[k]` ends as the end of bucket k.
fn counting_sort(
    keys: &[u32],
    items: impl Iterator<Item = u32> + Clone,
    buckets: usize,
    cursor: &mut Vec<u32>,
    out: &mut Vec<u32>,
) {
    cursor.clear();
    cursor.resize(buckets + 1, 0);
    let mut n = 0;
    for i in items.clone() {
        cursor[keys[i as usize] as usize + 1] += 1;
        n += 1;
    }
    for k in 0..buckets {
        cursor[k + 1] += cursor[k];
    }
    out.clear();
    out.resize(n, 0);
    for i in items {
        let c = &mut cursor[keys[i as usize] as usize];
        out[*c as usize] = i;
        *c += 1;
    }
}

/// Squared distance between two points, m^2, summed x, y, z in that order (the order the
/// clustering's bounds test relies on).
#[inline]
pub fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn near_query_is_a_superset_of_the_ball() {
        let pts: Vec<[f32; 3]> = (0..1000)
            .map(|i| {
                let f = i as f32;
                [(f * 0.731).sin(), (f * 0.377).cos(), (f * 0.123).sin() * 0.5]
            })
            .collect();
        let mut g = GridIndex::new();
        g.build(&pts, 0.05);
        let q = [0.1, -0.2, 0.05];
        for r in [0.01f32, 0.1, 0.3, 5.0] {
            let mut got = Vec::new();
            g.for_each_near(&q, r, |i| got.push(i));
            let truth: Vec<u32> = (0..pts.len() as u32).filter(|&i| dist2(&pts[i as usize], &q) <= r * r).collect();
            for t in truth {
                assert!(got.contains(&t), "r={r} missing {t}");
            }
        }
    }

    #[test]
    fn empty_and_far_queries_are_harmless() {
        let mut g = GridIndex::new();
        g.build(&[], 0.02);
        g.for_each_near(&[0.0; 3], 1.0, |_| panic!("no points"));
        g.build(&[[0.0, 0.0, 0.0]], 0.02);
        g.for_each_near(&[100.0, 0.0, 0.0], 1.0, |_| panic!("too far"));
        g.for_each_near(&[f32::NAN, 0.0, 0.0], 1.0, |_| panic!("nan"));
    }

    /// The reference the index replaced: every point of every cell in the query cube, with
    /// cells numbered densely and visited in the order z, y, x.
    fn dense_reference(pts: &[[f32; 3]], g: &GridIndex, q: &[f32; 3], r: f32) -> Vec<u32> {
        let Some((lo, hi)) = g.cube(q, r) else { return Vec::new() };
        let cell = |p: &[f32; 3]| g.cell_coords(p);
        let mut out = Vec::new();
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                for x in lo[0]..=hi[0] {
                    out.extend((0..pts.len() as u32).filter(|&i| cell(&pts[i as usize]) == [x, y, z]));
                }
            }
        }
        out
    }

    fn cloud(n: usize, scale: f32) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                let f = i as f32;
                [(f * 0.731).sin() * scale, (f * 0.377).cos() * scale, (f * 0.123).sin() * scale * 0.5]
            })
            .collect()
    }

    #[test]
    fn queries_visit_the_dense_grids_points_in_its_order() {
        let pts = cloud(2_000, 0.3);
        let mut g = GridIndex::new();
        g.build(&pts, 0.02);
        for q in [[0.0, 0.0, 0.0], [0.11, -0.2, 0.05], [-0.3, 0.3, -0.15], [1.0, 0.0, 0.0]] {
            for r in [0.0f32, 0.005, 0.02, 0.05, 0.4] {
                let mut got = Vec::new();
                g.for_each_near(&q, r, |i| got.push(i));
                assert_eq!(got, dense_reference(&pts, &g, &q, r), "q {q:?} r {r}");
            }
        }
    }

    #[test]
    fn a_points_block_holds_the_general_querys_cells_in_order() {
        // Cells of 0.02 with radii up to and above it.
        let pts = cloud(3_000, 0.25);
        let mut g = GridIndex::new();
        g.build(&pts, 0.02);
        let (mut extra, mut outside) = (0, 0);
        for r in [0.0f32, 0.004, 0.013, 0.02, 0.03] {
            for (i, p) in pts.iter().enumerate() {
                let mut want = Vec::new();
                g.for_each_cell_near(p, r, |c| want.push(c));
                if !g.cube_in_block(i as u32, p, r) {
                    // At r = cell size only by rounding (q + r lands on the next boundary).
                    assert!(r >= g.cell_size(), "point {i} r {r}: the cube of r < cell stays in the block");
                    outside += 1;
                    continue;
                }
                let block = g.block(g.cell_of(i as u32));
                let mut rest = block.iter();
                for c in &want {
                    assert!(rest.any(|b| b == c), "point {i} r {r}: cell {c} missing or out of order in {block:?}");
                }
                let at = g.cell_xyz[g.cell_of(i as u32) as usize];
                for &c in block {
                    let xyz = g.cell_xyz[c as usize];
                    assert!((0..3).all(|a| xyz[a].abs_diff(at[a]) <= 1), "point {i}: {xyz:?} not next to {at:?}");
                }
                extra += block.len() - want.len();
            }
        }
        assert!(extra > 0, "small radii miss some of the block's cells");
        assert!(outside > 0, "r above the cell size leaves the block");
    }
}
