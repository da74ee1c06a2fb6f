//! Voxel-grid downsampling: one point per occupied cell, the centroid of its points, with cells
//! aligned to multiples of the leaf as PCL's VoxelGrid aligns them (so counts compare).
//!
//! PCL sorts (cell, point) pairs; here a cell table over the crop box (dense; when the box is
//! wide, dense over the part the points fill, or bricks or a hash table; see `slots`) maps each
//! cell to its accumulator in one pass,
//! fused with the transform and crop, so a frame costs one read of the points and no
//! allocation once the buffers have grown. On x86-64 that pass runs as AVX-512 or AVX2 code
//! when the CPU has it (`crate::simd`).

/// Above this many cells the dense table would cost more memory than it saves time; the grid
/// then sorts packed cell keys instead (same result, slower).
const MAX_DENSE_CELLS: usize = 1 << 19;
/// Up to this many cells (u32 cell numbers, one value kept as the reject marker) the hash table
/// replaces the dense one.
const MAX_HASHED_CELLS: u64 = u32::MAX as u64 - 1;
/// Largest dense table over the part of a wide box that a frame fills (16 MB of u32 slots);
/// the grabber frame's part, with its margin and ring, is under 2 M cells.
const MAX_PART_CELLS: u64 = 1 << 22;
/// The sample that finds that part: runs of `SAMPLE_RUN` consecutive points, one every
/// `SAMPLE_STRIDE` (~2,500 of a 640 x 480 frame). Runs, because single points this far apart
/// each cost a cache miss (~40 ns: with single points one in 127 the sample took 5 % of the
/// frame); a stride of three 640-pixel rows and 37 pixels, so the runs walk across the columns.
const SAMPLE_RUN: usize = 16;
const SAMPLE_STRIDE: usize = 3 * 640 + 37;
/// Cells added on each side of the sampled part, so that most points the sample missed at its
/// edges still fall inside (the others take the slower path beyond it).
const SAMPLE_MARGIN: i64 = 6;
/// The part's corners are rounded outward to multiples of this many cells, so that similar
/// frames get the same part and its ring need not be marked again.
const PART_QUANTUM: i64 = 8;

mod slots;

use crate::simd::Level;
use legi_core::{CloudView, PointLayout, StridedPoints};
use slots::{Bricked, Dense, Hashed, Part, SlotTable, BRICK_BITS, EMPTY, MAX_BRICKS, RING};

/// Which slot table the frame uses: `begin` picks by the crop box's size, and the first pass
/// turns a wide box's bricks or hash table into [`Table::Part`] when the sampled part fits.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
enum Table {
    #[default]
    Dense,
    Part,
    Bricked,
    Hashed,
}

/// Reusable buffers for voxelisation.
#[derive(Debug, Default)]
pub struct VoxelGrid {
    /// Cell -> accumulator slot when the box has at most `MAX_DENSE_CELLS` cells.
    dense: Dense,
    /// The same for wider boxes (e.g. an unlimited lateral axis), which are mostly empty: a
    /// dense table of megabytes would miss the cache on every lookup. Bricks while their
    /// directory is small enough, else a hash table.
    bricks: Bricked,
    /// Dense over the part of a wide box the points fill.
    part: Part,
    hash: Hashed,
    table: Table,
    /// Per occupied cell: sum of x, y, z and the count.
    sums: Vec<[f32; 4]>,
    /// Per slot, its cell number (to reset the dense table).
    touched: Vec<u32>,
    /// Fallback for huge extents: (packed cell key, point index).
    keyed: Vec<(u64, u32)>,
    /// Grid set up by `begin`: lowest cell, cells per axis, 1 / leaf.
    lo: [i64; 3],
    dims: [usize; 3],
    inv: f32,
}

/// Inclusive bounds of a point set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Lowest x, y, z, m.
    pub min: [f32; 3],
    /// Highest x, y, z, m.
    pub max: [f32; 3],
}

impl Bounds {
    /// Bounds of no point (min +inf, max -inf), to [`Bounds::grow`] from.
    pub const EMPTY: Bounds = Bounds { min: [f32::INFINITY; 3], max: [f32::NEG_INFINITY; 3] };

    /// Extends the bounds to take in `p`.
    #[inline]
    pub fn grow(&mut self, p: &[f32; 3]) {
        for (a, v) in p.iter().enumerate() {
            self.min[a] = self.min[a].min(*v);
            self.max[a] = self.max[a].max(*v);
        }
    }

    /// True when the bounds hold no point, as [`Bounds::EMPTY`].
    pub fn is_empty(&self) -> bool {
        !(self.min[0] <= self.max[0])
    }
}

#[inline]
fn cell_of(v: f32, inv_leaf: f32) -> i64 {
    // Same cell as PCL: floor(v * (1 / leaf)). Inputs are bounded by MAX_COORDINATE, so the
    // product fits an i32; this floor avoids a libm call on baseline x86-64 (no SSE4.1).
    let x = v * inv_leaf;
    let t = x as i32;
    i64::from(t - i32::from(x < t as f32))
}

/// Cell coordinate `trunc(v)` clamped to `[0, max]`. A saturating `as` cast costs several
/// instructions per lane on baseline x86-64; clamping in float first (NaN becomes 0, since
/// `f32::max` returns the non-NaN operand) makes the plain truncating conversion exact.
#[inline(always)]
pub(crate) fn to_cell(v: f32, max: f32) -> u32 {
    let f = v.max(0.0).min(max);
    // SAFETY: `f` is finite and within [0, max], max < 2^31, so it is representable as i32.
    unsafe { f.to_int_unchecked::<i32>() as u32 }
}

impl VoxelGrid {
    /// A voxel grid with empty tables (they grow on the first frames and are kept).
    pub fn new() -> Self {
        Self::default()
    }

    /// Writes the centroids of the occupied `leaf`-sized cells of `points` into `out`
    /// (cleared first). `bounds` must contain every point; `leaf` must be positive.
    pub fn downsample(&mut self, points: &[[f32; 3]], bounds: &Bounds, leaf: f32, out: &mut Vec<[f32; 3]>) {
        out.clear();
        if points.is_empty() || bounds.is_empty() || !(leaf > 0.0) {
            return;
        }
        if self.begin(bounds, leaf) {
            let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            let lim = [0, 1, 2].map(|a| [bounds.min[a], bounds.max[a]]);
            self.crop_accumulate(CloudView::Packed(points), id, [0.0; 3], lim, f32::MAX);
            self.finish(out);
        } else {
            let inv = 1.0 / leaf;
            let lo = [0, 1, 2].map(|a| cell_of(bounds.min[a], inv));
            self.sorted(points, inv, lo, out);
        }
    }

    /// Sets up the cell table for points within `bounds`, for [`VoxelGrid::crop_accumulate`].
    /// Returns false (and sets nothing up) when the cells cannot be numbered in a u32.
    pub fn begin(&mut self, bounds: &Bounds, leaf: f32) -> bool {
        self.sums.clear();
        self.touched.clear();
        if bounds.is_empty() || !(leaf > 0.0) {
            self.dims = [0; 3];
            return true;
        }
        let inv = 1.0 / leaf;
        let lo = [0, 1, 2].map(|a| cell_of(bounds.min[a], inv));
        let hi = [0, 1, 2].map(|a| cell_of(bounds.max[a], inv));
        let dims = [0, 1, 2].map(|a| (hi[a] - lo[a] + 1).max(1) as u64);
        let cells = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
        if cells > MAX_HASHED_CELLS {
            return false;
        }
        let side = 1u64 << BRICK_BITS;
        let bricks = dims.map(|d| d.div_ceil(side));
        let n_bricks = bricks[0] * bricks[1] * bricks[2];
        self.table = if cells <= MAX_DENSE_CELLS as u64 {
            self.dense.ensure(cells as usize);
            Table::Dense
        } else if n_bricks <= MAX_BRICKS {
            self.bricks.ensure(n_bricks as usize);
            Table::Bricked
        } else {
            self.hash.ensure();
            Table::Hashed
        };
        self.lo = lo;
        self.dims = dims.map(|d| d as usize);
        self.inv = inv;
        true
    }

    /// The fused first pass: transforms each point (`q = r p + t`), keeps those inside `lim`
    /// and accumulates them into the table set up by `begin` (whose bounds must be `lim`).
    /// Returns (kept, invalid) where invalid counts NaN, inf, (0, 0, 0) and points beyond
    /// `max_abs`.
    ///
    /// Cells are `trunc((v - lo * leaf) / leaf)`, the same leaf-aligned cells as `floor(v / leaf) - lo`
    /// except for rounding within a few ulps of a cell boundary.
    pub fn crop_accumulate(
        &mut self,
        points: CloudView<'_>,
        r: [[f32; 3]; 3],
        t: [f32; 3],
        lim: [[f32; 2]; 3],
        max_abs: f32,
    ) -> (usize, usize) {
        self.crop_accumulate_at(Level::detect(), points, r, t, lim, max_abs)
    }

    /// [`VoxelGrid::crop_accumulate`] compiled for `level`, which the CPU must run: the same
    /// result at every level, bit for bit.
    fn crop_accumulate_at(
        &mut self,
        level: Level,
        points: CloudView<'_>,
        r: [[f32; 3]; 3],
        t: [f32; 3],
        lim: [[f32; 2]; 3],
        max_abs: f32,
    ) -> (usize, usize) {
        match level {
            // SAFETY: `level` is `Level::detect()` or below it (`crop_accumulate` passes
            // `detect()`, the tests a level from `Level::available`), so `Avx512` means this CPU
            // has every feature `crop_accumulate_avx512` enables (detect checks exactly those).
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => unsafe { self.crop_accumulate_avx512(points, r, t, lim, max_abs) },
            // SAFETY: as above, `Avx2` is passed only when `Level::detect` found AVX2, the one
            // feature `crop_accumulate_avx2` enables.
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => unsafe { self.crop_accumulate_avx2(points, r, t, lim, max_abs) },
            _ => self.crop_accumulate_any(points, r, t, lim, max_abs),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn crop_accumulate_avx2(
        &mut self,
        points: CloudView<'_>,
        r: [[f32; 3]; 3],
        t: [f32; 3],
        lim: [[f32; 2]; 3],
        max_abs: f32,
    ) -> (usize, usize) {
        self.crop_accumulate_any(points, r, t, lim, max_abs)
    }

    #[cfg(target_arch = "x86_64")]
    // The features `Level::detect` checks for `Level::Avx512`.
    #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2")]
    fn crop_accumulate_avx512(
        &mut self,
        points: CloudView<'_>,
        r: [[f32; 3]; 3],
        t: [f32; 3],
        lim: [[f32; 2]; 3],
        max_abs: f32,
    ) -> (usize, usize) {
        self.crop_accumulate_any(points, r, t, lim, max_abs)
    }

    #[inline(always)]
    fn crop_accumulate_any(
        &mut self,
        points: CloudView<'_>,
        r: [[f32; 3]; 3],
        t: [f32; 3],
        lim: [[f32; 2]; 3],
        max_abs: f32,
    ) -> (usize, usize) {
        let [nx, ny, _] = self.dims;
        if nx == 0 {
            return (0, points.len());
        }
        let leaf = 1.0 / f64::from(self.inv);
        let crop = Geometry {
            origin: [0, 1, 2].map(|a| (self.lo[a] as f64 * leaf) as f32),
            inv: self.inv,
            max: self.dims.map(|n| (n - 1) as f32),
            nx: nx as u32,
            ny: ny as u32,
            bricks: [nx, ny].map(|n| n.div_ceil(1 << BRICK_BITS) as u32),
            in_crop: [0; 3],
            crop: self.dims.map(|n| n as u32),
        };
        let mut geometry = crop;
        if self.table != Table::Dense {
            if let Some((lo, max)) = sampled_part(&crop, points, r, t, lim, max_abs) {
                self.part.shape(max);
                // Cells counted from the ring box's corner, so the pass is the dense table's
                // (same arithmetic, same constants) and the clamp to the box is the one the
                // pass already does.
                geometry = Geometry {
                    origin: [0, 1, 2].map(|a| ((self.lo[a] + i64::from(lo[a])) as f64 * leaf) as f32),
                    max: max.map(|m| m as f32),
                    nx: max[0] + 1,
                    ny: max[1] + 1,
                    in_crop: lo,
                    ..crop
                };
                self.table = Table::Part;
            }
        }
        let (sums, touched) = (&mut self.sums, &mut self.touched);
        let counts = match self.table {
            Table::Dense => crop_into(&mut self.dense, sums, touched, &geometry, points, r, t, lim, max_abs),
            Table::Part => crop_into(&mut self.part, sums, touched, &geometry, points, r, t, lim, max_abs),
            Table::Bricked => crop_into(&mut self.bricks, sums, touched, &geometry, points, r, t, lim, max_abs),
            Table::Hashed => crop_into(&mut self.hash, sums, touched, &geometry, points, r, t, lim, max_abs),
        };
        counts.unwrap_or_else(|| {
            // Only the bricks refuse, when the points open more than their memory cap: start
            // over with the hash table, whose size follows the cells.
            self.bricks.reset(&[]);
            self.sums.clear();
            self.touched.clear();
            self.table = Table::Hashed;
            self.hash.ensure();
            let (sums, touched) = (&mut self.sums, &mut self.touched);
            crop_into(&mut self.hash, sums, touched, &geometry, points, r, t, lim, max_abs).unwrap_or((0, 0))
        })
    }

    /// Writes the centroids of the cells filled since `begin` and resets the table.
    pub fn finish(&mut self, out: &mut Vec<[f32; 3]>) {
        out.clear();
        match self.table {
            Table::Dense => self.dense.reset(&self.touched),
            Table::Part => self.part.reset(&self.touched),
            Table::Bricked => self.bricks.reset(&self.touched),
            Table::Hashed => self.hash.reset(&self.touched),
        }
        self.touched.clear();
        out.extend(self.sums.iter().map(|s| [s[0] / s[3], s[1] / s[3], s[2] / s[3]]));
    }

    fn sorted(&mut self, points: &[[f32; 3]], inv: f32, lo: [i64; 3], out: &mut Vec<[f32; 3]>) {
        // 21 bits per axis hold 2 * MAX_COORDINATE / 0.001 m cells.
        let key = |p: &[f32; 3]| -> u64 {
            let k = |a: usize| ((cell_of(p[a], inv) - lo[a]).clamp(0, (1 << 21) - 1)) as u64;
            (k(2) << 42) | (k(1) << 21) | k(0)
        };
        self.keyed.clear();
        self.keyed.extend(points.iter().enumerate().map(|(i, p)| (key(p), i as u32)));
        self.keyed.sort_unstable();
        let mut i = 0;
        while i < self.keyed.len() {
            let k = self.keyed[i].0;
            let mut s = [0.0f32; 4];
            while i < self.keyed.len() && self.keyed[i].0 == k {
                let p = points[self.keyed[i].1 as usize];
                s[0] += p[0];
                s[1] += p[1];
                s[2] += p[2];
                s[3] += 1.0;
                i += 1;
            }
            out.push([s[0] / s[3], s[1] / s[3], s[2] / s[3]]);
        }
    }
}

const CHUNK: usize = 128;
const REJECT: u32 = u32::MAX;

/// The cell numbering set up by `begin`: cell `(ix, iy, iz)` is `(iz * nx + ix) * ny + iy`;
/// for bricks, `brick * 64 + local`, with bricks and cells within a brick numbered the same way.
/// y runs fastest because a depth image's rows run across the view: neighbouring pixels mostly
/// differ in y, so their table entries share cache lines.
#[derive(Clone, Copy)]
struct Geometry {
    /// Corner of cell (0, 0, 0).
    origin: [f32; 3],
    inv: f32,
    /// Highest cell index per axis, as f32.
    max: [f32; 3],
    nx: u32,
    ny: u32,
    /// Bricks along x and y.
    bricks: [u32; 2],
    /// Where cell (0, 0, 0) is in the crop box's cells (not 0 for a [`Part`] table, whose
    /// cells are counted from the corner of the ring box around its part), and the crop box's
    /// cells per axis.
    in_crop: [i32; 3],
    crop: [u32; 3],
}

impl Geometry {
    #[inline(always)]
    fn number<T: SlotTable>(&self, ix: u32, iy: u32, iz: u32) -> u32 {
        if T::BRICKED {
            let (b, m) = (BRICK_BITS, (1 << BRICK_BITS) - 1);
            let brick = ((iz >> b) * self.bricks[0] + (ix >> b)) * self.bricks[1] + (iy >> b);
            (brick << (3 * b)) | ((iz & m) << (2 * b)) | ((ix & m) << b) | (iy & m)
        } else {
            (iz * self.nx + ix) * self.ny + iy
        }
    }

    /// The cell of transformed point `q` in the crop box's own numbering (rows), on the same
    /// basis as `number`'s (so two points of one cell get one number whichever table saw
    /// them): for a point beyond a [`Part`] table's part.
    fn crop_number(&self, q: [f32; 3]) -> u32 {
        let mut cell = [0u32; 3];
        for a in 0..3 {
            let c = cell_of(q[a] - self.origin[a], self.inv) + i64::from(self.in_crop[a]);
            cell[a] = c.clamp(0, i64::from(self.crop[a]) - 1) as u32;
        }
        (cell[2] * self.crop[0] + cell[0]) * self.crop[1] + cell[1]
    }
}

/// The part of the crop box that the sampled points kept fall in, widened by `SAMPLE_MARGIN`
/// cells each side and rounded out to `PART_QUANTUM`, with a ring of one cell around it (the
/// ring box kept within one cell of the crop box): the ring box's lowest cell in crop box
/// cells, and its highest relative to that, if its cells fit a dense table of
/// `MAX_PART_CELLS`. This only picks the table: a point beyond the part still gets its own
/// cell, through the slower hash table.
fn sampled_part(
    g: &Geometry,
    points: CloudView<'_>,
    r: [[f32; 3]; 3],
    t: [f32; 3],
    lim: [[f32; 2]; 3],
    max_abs: f32,
) -> Option<([i32; 3], [u32; 3])> {
    let (mut lo, mut hi) = ([u32::MAX; 3], [0u32; 3]);
    let len = points.len();
    let sampled = (0..len).step_by(SAMPLE_STRIDE).flat_map(|start| start..(start + SAMPLE_RUN).min(len));
    // Plain loops: an array `map` here stayed an out-of-line call per point.
    for p in sampled.filter_map(|i| points.get(i)) {
        let zero = p[0] == 0.0 && p[1] == 0.0 && p[2] == 0.0;
        let mut cell = [0u32; 3];
        let mut inside = !zero;
        for a in 0..3 {
            let q = r[a][0] * p[0] + r[a][1] * p[1] + r[a][2] * p[2] + t[a];
            inside &= q.abs() <= max_abs && q >= lim[a][0] && q <= lim[a][1];
            cell[a] = to_cell((q - g.origin[a]) * g.inv, g.max[a]);
        }
        if inside {
            for a in 0..3 {
                lo[a] = lo[a].min(cell[a]);
                hi[a] = hi[a].max(cell[a]);
            }
        }
    }
    if lo[0] > hi[0] {
        return None;
    }
    let q = PART_QUANTUM;
    let ring_lo = lo.map(|l| ((i64::from(l) - SAMPLE_MARGIN).div_euclid(q) * q - 1).max(-1));
    let ring_hi =
        [0, 1, 2].map(|a| ((i64::from(hi[a]) + SAMPLE_MARGIN + q).div_euclid(q) * q).min(i64::from(g.crop[a])));
    let ring_max = [0, 1, 2].map(|a| (ring_hi[a] - ring_lo[a]) as u32);
    let cells = ring_max.iter().map(|&m| u64::from(m) + 1).product::<u64>();
    (cells <= MAX_PART_CELLS).then(|| (ring_lo.map(|v| v as i32), ring_max))
}

/// The loop of [`VoxelGrid::crop_accumulate`] for one kind of slot table.
///
/// Works in chunks: a branch-free, vectorisable loop computes each point's cell (or a reject
/// marker), then a short scalar loop adds the kept points to their cells' sums. `sums` and
/// `touched` are indexed by slot and grown ahead of each chunk, so the scalar loop neither
/// pushes nor calls: otherwise the compiler reloads every vector's length and pointer per point.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn crop_into<T: SlotTable>(
    table: &mut T,
    sums: &mut Vec<[f32; 4]>,
    touched: &mut Vec<u32>,
    g: &Geometry,
    points: CloudView<'_>,
    r: [[f32; 3]; 3],
    t: [f32; 3],
    lim: [[f32; 2]; 3],
    max_abs: f32,
) -> Option<(usize, usize)> {
    let [lx, ly, lz] = lim;
    let (mut kept, mut invalid) = (0usize, 0usize);
    let mut used = sums.len();
    let mut cells = [REJECT; CHUNK];
    // Structure of arrays per chunk: the compiler vectorises the per-point arithmetic (and the
    // de-interleaving copy); on the interleaved [x, y, z] input it did not, at ~2x the cost.
    let (mut xs, mut ys, mut zs) = ([0.0f32; CHUNK], [0.0f32; CHUNK], [0.0f32; CHUNK]);
    for start in (0..points.len()).step_by(CHUNK) {
        let n = fill_chunk(&points, start, &mut xs, &mut ys, &mut zs);
        // The last chunk's spare lanes become (0, 0, 0): rejected, and counted as invalid
        // below, which is cheaper than masking every lane of every chunk.
        let padding = CHUNK - n;
        xs[n..].fill(0.0);
        ys[n..].fill(0.0);
        zs[n..].fill(0.0);
        let mut bad = 0u32;
        for i in 0..CHUNK {
            let (x, y, z) = (xs[i], ys[i], zs[i]);
            let qx = r[0][0] * x + r[0][1] * y + r[0][2] * z + t[0];
            let qy = r[1][0] * x + r[1][1] * y + r[1][2] * z + t[1];
            let qz = r[2][0] * x + r[2][1] * y + r[2][2] * z + t[2];
            // NaN and inf fail every comparison (inf * 0 gives NaN).
            let zero = (x == 0.0) & (y == 0.0) & (z == 0.0);
            let small = (qx.abs() <= max_abs) & (qy.abs() <= max_abs) & (qz.abs() <= max_abs);
            let inside =
                (qx >= lx[0]) & (qx <= lx[1]) & (qy >= ly[0]) & (qy <= ly[1]) & (qz >= lz[0]) & (qz <= lz[1]) & !zero;
            bad += u32::from(zero | !small);
            let ix = to_cell((qx - g.origin[0]) * g.inv, g.max[0]);
            let iy = to_cell((qy - g.origin[1]) * g.inv, g.max[1]);
            let iz = to_cell((qz - g.origin[2]) * g.inv, g.max[2]);
            cells[i] = if inside { g.number::<T>(ix, iy, iz) } else { REJECT };
            xs[i] = qx;
            ys[i] = qy;
            zs[i] = qz;
        }
        invalid += bad as usize - padding;
        if sums.len() < used + CHUNK {
            sums.resize(used + CHUNK, [0.0; 4]);
            touched.resize(used + CHUNK, 0);
        }
        if !table.reserve(CHUNK) {
            return None;
        }
        let (k, u) = add_chunk(table, sums, touched, g, used, &cells[..n], &xs, &ys, &zs);
        kept += k;
        used = u;
    }
    sums.truncate(used);
    touched.truncate(used);
    Some((kept, invalid))
}

/// Copies up to `CHUNK` points from `start` into `xs`, `ys`, `zs`; returns how many. A
/// driver's records are read where they are, in the same pass (realsense2_camera's layout as
/// `[f32; 4]` when aligned, else with its offsets known to the compiler).
#[inline(always)]
fn fill_chunk(
    points: &CloudView<'_>,
    start: usize,
    xs: &mut [f32; CHUNK],
    ys: &mut [f32; CHUNK],
    zs: &mut [f32; CHUNK],
) -> usize {
    let lanes = xs.iter_mut().zip(ys.iter_mut()).zip(zs.iter_mut());
    match points {
        CloudView::Packed(p) => {
            let chunk = p.get(start..).unwrap_or(&[]);
            let chunk = &chunk[..chunk.len().min(CHUNK)];
            for (((x, y), z), p) in lanes.zip(chunk) {
                (*x, *y, *z) = (p[0], p[1], p[2]);
            }
            chunk.len()
        }
        CloudView::Strided(s) => {
            if let Some(quads) = s.as_xyz_rgb() {
                let chunk = quads.get(start..).unwrap_or(&[]);
                let chunk = &chunk[..chunk.len().min(CHUNK)];
                for (((x, y), z), q) in lanes.zip(chunk) {
                    (*x, *y, *z) = (q[0], q[1], q[2]);
                }
                return chunk.len();
            }
            let layout = s.layout();
            let stride = layout.stride;
            let chunk = s.bytes().get(start * stride..).unwrap_or(&[]);
            let chunk = &chunk[..chunk.len().min(CHUNK * stride)];
            if layout == PointLayout::XYZ_RGB {
                for (((x, y), z), r) in lanes.zip(chunk.chunks_exact(16)) {
                    [*x, *y, *z] = StridedPoints::read(r, [0, 4, 8]);
                }
            } else {
                for (((x, y), z), r) in lanes.zip(chunk.chunks_exact(stride)) {
                    [*x, *y, *z] = StridedPoints::read(r, layout.offsets);
                }
            }
            chunk.len() / stride
        }
    }
}

/// Adds one chunk's kept points to their cells; slots from `used` on are new. Returns the
/// points kept and the new `used`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn add_chunk<T: SlotTable>(
    table: &mut T,
    sums: &mut [[f32; 4]],
    touched: &mut [u32],
    g: &Geometry,
    mut used: usize,
    cells: &[u32],
    xs: &[f32; CHUNK],
    ys: &[f32; CHUNK],
    zs: &[f32; CHUNK],
) -> (usize, usize) {
    let mut kept = 0;
    for i in 0..cells.len().min(CHUNK) {
        let c = cells[i];
        if c == REJECT {
            continue;
        }
        kept += 1;
        let slot = table.lookup(c);
        if slot < RING {
            let s = &mut sums[slot as usize];
            s[0] += xs[i];
            s[1] += ys[i];
            s[2] += zs[i];
            s[3] += 1.0;
        } else if !T::RING || slot == EMPTY {
            table.insert(c, used as u32);
            sums[used] = [xs[i], ys[i], zs[i], 1.0];
            touched[used] = c;
            used += 1;
        } else {
            used = beyond_part(table, sums, touched, g, used, [xs[i], ys[i], zs[i]]);
        }
    }
    (kept, used)
}

/// Point `q` fell on the ring of a [`Part`] table: it is beyond the part, and its true cell is
/// in the hash table (its slot found, or `used` given to it; returns the next free slot). The
/// ring entry stays as it is. Out of line: rare, and kept out of the per-point loop's registers.
#[cold]
#[inline(never)]
fn beyond_part<T: SlotTable>(
    table: &mut T,
    sums: &mut [[f32; 4]],
    touched: &mut [u32],
    g: &Geometry,
    used: usize,
    q: [f32; 3],
) -> usize {
    let whole = g.crop_number(q);
    let slot = table.lookup_beyond(whole);
    if slot != EMPTY {
        let s = &mut sums[slot as usize];
        s[0] += q[0];
        s[1] += q[1];
        s[2] += q[2];
        s[3] += 1.0;
        return used;
    }
    table.insert_beyond(whole, used as u32);
    sums[used] = [q[0], q[1], q[2], 1.0];
    // Nothing to reset in the part's table for it.
    touched[used] = EMPTY;
    used + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bounds_of(points: &[[f32; 3]]) -> Bounds {
        let mut b = Bounds::EMPTY;
        points.iter().for_each(|p| b.grow(p));
        b
    }

    #[test]
    fn one_centroid_per_occupied_leaf_aligned_cell() {
        // Two points in cell [0, 0.01), one in [-0.01, 0): alignment to multiples of the leaf.
        let pts = vec![[0.002, 0.0, 0.0], [0.008, 0.0, 0.0], [-0.004, 0.0, 0.0]];
        let mut g = VoxelGrid::new();
        let mut out = Vec::new();
        g.downsample(&pts, &bounds_of(&pts), 0.01, &mut out);
        out.sort_by(|a, b| a[0].total_cmp(&b[0]));
        assert_eq!(out.len(), 2);
        assert!((out[0][0] + 0.004).abs() < 1e-7);
        assert!((out[1][0] - 0.005).abs() < 1e-7);
    }

    #[test]
    fn dense_and_sorted_paths_agree_and_buffers_reset() {
        let pts: Vec<[f32; 3]> = (0..500)
            .map(|i| {
                let f = i as f32;
                [(f * 0.37).sin() * 0.3, (f * 0.11).cos() * 0.2, (f * 0.05) % 0.3]
            })
            .collect();
        let b = bounds_of(&pts);
        let mut g = VoxelGrid::new();
        let (mut a, mut a2, mut s) = (Vec::new(), Vec::new(), Vec::new());
        g.downsample(&pts, &b, 0.02, &mut a);
        g.downsample(&pts, &b, 0.02, &mut a2);
        assert_eq!(a, a2, "second frame must see clean buffers");
        let inv = 1.0 / 0.02f32;
        let lo = [0, 1, 2].map(|k| cell_of(b.min[k], inv));
        g.sorted(&pts, inv, lo, &mut s);
        // Same cells, same centroids (up to summation order in the last bits).
        let sort = |v: &mut Vec<[f32; 3]>| {
            v.sort_by(|p, q| {
                p.iter().zip(q).map(|(a, b)| a.total_cmp(b)).find(|o| o.is_ne()).unwrap_or(std::cmp::Ordering::Equal)
            })
        };
        sort(&mut a);
        sort(&mut s);
        assert_eq!(a.len(), s.len());
        assert!(a.len() > 10);
        for (x, y) in a.iter().zip(s.iter()) {
            for k in 0..3 {
                assert!((x[k] - y[k]).abs() < 1e-6, "{x:?} vs {y:?}");
            }
        }
    }

    /// 40,000 points in a 0.6 x 0.4 x 0.3 m block around `c`.
    fn block(c: [f32; 3]) -> Vec<[f32; 3]> {
        let frac = |v: f64| (v - v.floor()) as f32;
        (0..40_000)
            .map(|i| {
                let f = f64::from(i);
                [
                    c[0] + frac(f * 0.618_034) * 0.6 - 0.3,
                    c[1] + frac(f * 0.414_214) * 0.4 - 0.2,
                    c[2] + frac(f * 0.732_051) * 0.3,
                ]
            })
            .collect()
    }

    /// Whether two centroid sets are the same cells: equal but where f32 rounding of
    /// (v - origin) / leaf differs between two origins within a few ulps of a cell boundary.
    fn same_cells(a: &[[f32; 3]], b: &[[f32; 3]]) {
        let key = |p: &[f32; 3]| p.map(|v| (v * 1e5).round() as i64);
        let mut ka: Vec<_> = a.iter().map(key).collect();
        let mut kb: Vec<_> = b.iter().map(key).collect();
        ka.sort();
        kb.sort();
        let common = ka.iter().filter(|k| kb.binary_search(k).is_ok()).count();
        assert!(ka.len().abs_diff(kb.len()) <= ka.len() / 200, "{} vs {} cells", ka.len(), kb.len());
        assert!(common as f64 >= 0.99 * ka.len() as f64, "{common} of {} centroids shared", ka.len());
    }

    #[test]
    fn wide_box_tables_give_the_same_centroids() {
        let pts = block([0.0; 3]);
        let tight = bounds_of(&pts);
        let mut g = VoxelGrid::new();
        let mut a = Vec::new();
        g.downsample(&pts, &tight, 0.01, &mut a);
        assert_eq!(g.table, Table::Dense);
        assert!(a.len() > 5_000, "enough cells to open many bricks and grow the hash table: {}", a.len());
        // Far wider bounds: more cells than the dense table takes, so a dense table over the
        // part the sample finds. With two points at the box's corners first in the input (so in
        // the sample), the part is the whole box: bricks, or wider still, more bricks than
        // their directory takes: the hash table.
        for (half, corners, table) in
            [(2.0, false, Table::Part), (2.0, true, Table::Bricked), (3.5, true, Table::Hashed)]
        {
            let wide = Bounds { min: [-half; 3], max: [half; 3] };
            let ends = [[-half + 0.001; 3], [half - 0.001; 3]];
            let input: Vec<[f32; 3]> = if corners { ends.iter().chain(&pts).copied().collect() } else { pts.clone() };
            let mut b = Vec::new();
            g.downsample(&input, &wide, 0.01, &mut b);
            assert_eq!(g.table, table, "box of half-size {half}, corners {corners}");
            if corners {
                // A single point is its own centroid, and first seen comes first.
                assert_eq!(b[..2], ends);
                b.drain(..2);
            }
            same_cells(&a, &b);
            // And the table is clean for the next frame.
            let first = b.clone();
            g.downsample(&input, &wide, 0.01, &mut b);
            if corners {
                b.drain(..2);
            }
            assert_eq!(b, first);
        }
    }

    #[test]
    fn points_beyond_the_sampled_part_keep_their_own_cells() {
        // The sample takes runs of SAMPLE_RUN points every SAMPLE_STRIDE: these indices are in
        // none, and their points lie far beyond the block, so beyond the part the sample finds.
        let mut pts = block([0.0; 3]);
        let far = [[1.5, 1.5, 1.5], [1.503, 1.504, 1.505], [-1.7, 0.0, 0.2], [0.0, 1.95, -1.0]];
        for (k, p) in [20, 5_000, 9_999, 30_001].into_iter().zip(far) {
            assert!(k % SAMPLE_STRIDE >= SAMPLE_RUN);
            pts[k] = p;
        }
        let wide = Bounds { min: [-2.0; 3], max: [2.0; 3] };
        let mut g = VoxelGrid::new();
        let mut out = Vec::new();
        g.downsample(&pts, &wide, 0.01, &mut out);
        assert_eq!(g.table, Table::Part);
        // The first two share a cell: one centroid, their mean; the others are their own.
        let mean = [0, 1, 2].map(|a| (far[0][a] + far[1][a]) / 2.0);
        for p in [mean, far[2], far[3]] {
            assert_eq!(
                out.iter().filter(|q| q.iter().zip(&p).all(|(a, b)| (a - b).abs() < 1e-6)).count(),
                1,
                "{p:?} once in the output"
            );
        }
        // The rest are the block's cells, as the dense table over the block gives them.
        let block_only: Vec<[f32; 3]> =
            pts.iter().filter(|p| p[0].abs() < 1.0 && p[1].abs() < 1.0 && p[2].abs() < 1.0).copied().collect();
        let mut reference = Vec::new();
        VoxelGrid::new().downsample(&block_only, &bounds_of(&block_only), 0.01, &mut reference);
        let rest: Vec<[f32; 3]> =
            out.iter().filter(|p| p[0].abs() < 1.0 && p[1].abs() < 1.0 && p[2].abs() < 1.0).copied().collect();
        same_cells(&reference, &rest);
        assert_eq!(out.len(), rest.len() + 3);
        // The next frame sees clean tables, the ring still marked.
        let first = out.clone();
        g.downsample(&pts, &wide, 0.01, &mut out);
        assert_eq!(out, first);
    }

    #[test]
    fn a_new_part_shape_clears_the_old_ring() {
        // Frames whose parts differ in size (so in the table's shape), then the first again:
        // the same output as a fresh grid gives for each.
        let wide = Bounds { min: [-2.0; 3], max: [2.0; 3] };
        let small = block([0.5, 0.0, 0.0]);
        let large: Vec<[f32; 3]> = block([-0.5, 0.0, 0.0]).into_iter().chain(block([0.5, 0.6, 0.4])).collect();
        let fresh = |pts: &[[f32; 3]]| {
            let mut out = Vec::new();
            VoxelGrid::new().downsample(pts, &wide, 0.01, &mut out);
            out
        };
        let mut g = VoxelGrid::new();
        let mut out = Vec::new();
        for pts in [&small, &large, &small, &large] {
            g.downsample(pts, &wide, 0.01, &mut out);
            assert_eq!(g.table, Table::Part);
            assert_eq!(out, fresh(pts));
        }
    }

    #[test]
    fn points_opening_too_many_bricks_fall_back_to_the_hash_table() {
        // One point per brick over a 2 m cube (125,000 bricks, above the cap on open ones).
        let pts: Vec<[f32; 3]> = (0..50u32 * 50 * 50)
            .map(|i| {
                [(i % 50) as f32 * 0.04 - 0.98, (i / 50 % 50) as f32 * 0.04 - 0.98, (i / 2500) as f32 * 0.04 - 0.98]
            })
            .collect();
        let wide = Bounds { min: [-1.0; 3], max: [1.0; 3] };
        let mut g = VoxelGrid::new();
        let mut out = Vec::new();
        g.downsample(&pts, &wide, 0.01, &mut out);
        assert_eq!(g.table, Table::Hashed);
        assert_eq!(out.len(), pts.len());
        assert_eq!(out, pts, "one point per cell is its own centroid, in input order");
    }

    #[test]
    fn empty_input_gives_nothing() {
        let mut g = VoxelGrid::new();
        let mut out = vec![[1.0; 3]];
        g.downsample(&[], &Bounds::EMPTY, 0.01, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn every_vector_level_gives_the_baselines_bits() {
        // Valid, NaN, inf, (0, 0, 0) and far points, in a rotated frame, through every table;
        // 1,000 points is not a multiple of the chunk, so the padded tail is exercised too.
        let frac = |v: f64| (v - v.floor()) as f32;
        let pts: Vec<[f32; 3]> = (0..1_000)
            .map(|i| match i % 50 {
                0 => [f32::NAN, 0.1, 0.2],
                1 => [0.0, 0.0, 0.0],
                2 => [f32::INFINITY, 0.0, 1.0],
                3 => [5e3, 0.0, 0.0],
                _ => {
                    let f = f64::from(i);
                    [frac(f * 0.618_034) - 0.5, frac(f * 0.414_214) - 0.5, frac(f * 0.732_051) * 1.5]
                }
            })
            .collect();
        let (c, s) = (0.8f32, 0.6f32);
        let r = [[0.0, -s, c], [-1.0, 0.0, 0.0], [0.0, -c, -s]];
        let t = [0.1, 0.0, 0.3];
        // The point that lands at q (r is a rotation).
        let at = |q: [f32; 3]| [0, 1, 2].map(|k| (0..3).map(|a| r[a][k] * (q[a] - t[a])).sum::<f32>());
        let wide = [[0.0, 1.5], [-2.0, 2.0], [-2.0, 2.0]];
        let wider = [[-3.5, 3.5]; 3];
        // The first points are the sample that finds the part a wide box's dense table covers:
        // as they are, a part around a few of them, which most points lie beyond; with two
        // points at the box's corners in front, the whole box, too large for that table.
        let corners = |lim: [[f32; 2]; 3]| -> Vec<[f32; 3]> {
            let near = lim.map(|l| l[0] + 0.01);
            let far = lim.map(|l| l[1] - 0.01);
            [at(near), at(far)].into_iter().chain(pts.iter().copied()).collect()
        };
        let cases = [
            ([[0.2, 0.9], [-0.4, 0.4], [-0.3, 0.1]], pts.clone(), Table::Dense),
            (wide, pts.clone(), Table::Part),
            (wide, corners(wide), Table::Bricked),
            (wider, corners(wider), Table::Hashed),
        ];
        for (lim, pts, table) in cases {
            let bounds = Bounds { min: lim.map(|l| l[0]), max: lim.map(|l| l[1]) };
            let run = |level: Level| {
                let mut g = VoxelGrid::new();
                assert!(g.begin(&bounds, 0.01));
                let counts = g.crop_accumulate_at(level, CloudView::Packed(&pts), r, t, lim, 1e3);
                let mut out = Vec::new();
                g.finish(&mut out);
                (counts, g.table, out.iter().flatten().map(|v| v.to_bits()).collect::<Vec<u32>>())
            };
            let a = run(Level::Baseline);
            for level in Level::available() {
                assert_eq!(run(level), a, "{level:?} and the baseline differ");
            }
            assert_eq!(a.1, table);
            assert_eq!(a.0 .1, 4 * 20, "NaN, inf, zero and far points are invalid");
            assert!(a.0 .0 > 100 && a.2.len() > 300, "{:?} kept, {} centroid values", a.0, a.2.len());
        }
    }
}
