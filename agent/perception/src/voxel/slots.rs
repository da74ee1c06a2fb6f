//! Cell number -> accumulator slot for the voxel grid: a dense table when the crop box has few
//! enough cells; when it is wide and mostly empty, a dense table over the part of it the
//! frame's points fill, else bricks, else open addressing. Slots are numbered in the order
//! cells are first seen, so the centroids come out in that order whichever table is used.

/// A cell with no slot yet.
pub(super) const EMPTY: u32 = u32::MAX;
/// A [`Part`] table's entry for the ring of cells around its part: points beyond the part are
/// clamped onto it. Above every slot, like [`EMPTY`], so the per-point loop's one test
/// `slot < RING` sends both to the new-cell path.
pub(super) const RING: u32 = u32::MAX - 1;

/// Where a cell's accumulator is. Generic, so the first pass's per-point loop is compiled once
/// per table kind with no per-point "which table" test.
///
/// Split into a read-only `lookup` and a separate `insert` because nearly every point falls in
/// a cell seen before: the hot path is then a load or two and one well-predicted test, and the
/// table is written only on the cold path of a new cell.
pub(super) trait SlotTable {
    /// Cells are numbered brick by brick ([`Bricked`]) rather than row by row.
    const BRICKED: bool;
    /// Entries may hold [`RING`] (a [`Part`] table).
    const RING: bool = false;

    /// Makes room for `extra` more cells, so `insert` never reallocates: with no call in the
    /// per-point loop the compiler keeps the table's pointer and size in registers. False
    /// when that would take the table over its memory cap.
    fn reserve(&mut self, extra: usize) -> bool;

    /// The slot of cell `c`, or [`EMPTY`] for a cell not seen since the last reset (or, in a
    /// [`Part`] table, [`RING`]).
    fn lookup(&self, c: u32) -> u32;

    /// Gives cell `c`, for which `lookup` returned [`EMPTY`], the slot `slot`. At most `extra`
    /// (of the last `reserve`) new cells.
    fn insert(&mut self, c: u32, slot: u32);

    /// Forgets every cell; `cells` are those seen since the last reset, by slot.
    fn reset(&mut self, cells: &[u32]);

    /// `lookup` and `insert` for a cell beyond a [`Part`] table's part, numbered over the whole
    /// crop box; other tables have no such cells.
    fn lookup_beyond(&self, _c: u32) -> u32 {
        EMPTY
    }

    fn insert_beyond(&mut self, _c: u32, _slot: u32) {}
}

#[derive(Debug, Default)]
pub(super) struct Dense {
    /// Kept all-empty between frames by resetting only the cells a frame saw.
    slots: Vec<u32>,
}

impl Dense {
    pub(super) fn ensure(&mut self, cells: usize) {
        if self.slots.len() < cells {
            self.slots.resize(cells, EMPTY);
        }
    }
}

impl SlotTable for Dense {
    const BRICKED: bool = false;

    /// Every cell of the box already has an entry.
    fn reserve(&mut self, _extra: usize) -> bool {
        true
    }

    #[inline(always)]
    fn lookup(&self, c: u32) -> u32 {
        self.slots[c as usize]
    }

    #[inline(always)]
    fn insert(&mut self, c: u32, slot: u32) {
        self.slots[c as usize] = slot;
    }

    fn reset(&mut self, cells: &[u32]) {
        for &c in cells {
            self.slots[c as usize] = EMPTY;
        }
    }
}

/// For a crop box too wide for a dense table: a dense table over the part of it that a frame's
/// points fill (estimated from a sample, see `sampled_part`) and a ring of one cell around it,
/// whose entries hold [`RING`]. A lookup is one load, where bricks take two. A point beyond the
/// part is clamped onto the ring and finds its true cell, numbered over the whole box, in the
/// hash table `beyond`.
#[derive(Debug, Default)]
pub(super) struct Part {
    table: Dense,
    /// The ring marked in `table`: its highest cell per axis relative to its lowest (the
    /// table's shape), if any.
    marked: Option<[u32; 3]>,
    beyond: Hashed,
}

impl Part {
    /// Shapes the table for a ring box of `max + 1` cells per axis, marking its ring. Keeps the
    /// marks when the shape is the previous frame's (a slowly moving view keeps its part).
    pub(super) fn shape(&mut self, max: [u32; 3]) {
        self.beyond.ensure();
        if self.marked == Some(max) {
            return;
        }
        if let Some(old) = self.marked.take() {
            mark_ring(&mut self.table.slots, old, EMPTY);
        }
        self.table.ensure(max.iter().map(|&m| m as usize + 1).product());
        mark_ring(&mut self.table.slots, max, RING);
        self.marked = Some(max);
    }
}

/// Sets the entries of the outer layer of a box of `max + 1` cells per axis, numbered
/// `(z * nx + x) * ny + y`.
fn mark_ring(slots: &mut [u32], max: [u32; 3], value: u32) {
    let [nx, ny, nz] = max.map(|m| m as usize + 1);
    for z in 0..nz {
        for x in 0..nx {
            let row = &mut slots[(z * nx + x) * ny..(z * nx + x + 1) * ny];
            if z == 0 || z == nz - 1 || x == 0 || x == nx - 1 {
                row.fill(value);
            } else {
                row[0] = value;
                row[ny - 1] = value;
            }
        }
    }
}

impl SlotTable for Part {
    const BRICKED: bool = false;
    const RING: bool = true;

    fn reserve(&mut self, extra: usize) -> bool {
        self.beyond.reserve(extra)
    }

    #[inline(always)]
    fn lookup(&self, c: u32) -> u32 {
        self.table.lookup(c)
    }

    #[inline(always)]
    fn insert(&mut self, c: u32, slot: u32) {
        self.table.insert(c, slot);
    }

    fn lookup_beyond(&self, c: u32) -> u32 {
        self.beyond.lookup(c)
    }

    fn insert_beyond(&mut self, c: u32, slot: u32) {
        self.beyond.insert(c, slot);
    }

    /// `cells` hold [`EMPTY`] for a cell beyond the part: its ring entry stays marked.
    fn reset(&mut self, cells: &[u32]) {
        for &c in cells {
            if c != EMPTY {
                self.table.insert(c, EMPTY);
            }
        }
        self.beyond.reset(cells);
    }
}

/// Open addressing with linear probing, at most half full. An entry belongs to the current
/// frame only if its stamp is the current one, so a reset is one increment instead of a pass
/// over the table.
#[derive(Debug, Default)]
pub(super) struct Hashed {
    /// (cell, stamp, slot); a power-of-two length.
    entries: Vec<[u32; 3]>,
    /// log2 of `entries.len()`.
    bits: u32,
    stamp: u32,
    len: usize,
}

/// Fibonacci hashing: the high `bits` bits of the 32-bit product.
#[inline(always)]
fn bucket(c: u32, bits: u32) -> usize {
    ((u64::from(c.wrapping_mul(0x9E37_79B1)) << bits) >> 32) as usize
}

impl Hashed {
    pub(super) fn ensure(&mut self) {
        if self.entries.is_empty() {
            self.bits = 16;
            self.entries = vec![[0, 0, 0]; 1 << self.bits];
            self.stamp = 1;
            self.len = 0;
        }
    }

    fn place(&mut self, c: u32, slot: u32) {
        let mask = self.entries.len() - 1;
        let mut h = bucket(c, self.bits);
        while self.entries[h][1] == self.stamp {
            h = (h + 1) & mask;
        }
        self.entries[h] = [c, self.stamp, slot];
    }

    /// Doubles the table, keeping this frame's entries.
    #[cold]
    fn grow(&mut self) {
        let stamp = self.stamp;
        let live: Vec<[u32; 3]> = self.entries.iter().copied().filter(|e| e[1] == stamp).collect();
        self.bits += 1;
        self.entries.clear();
        self.entries.resize(1 << self.bits, [0, 0, 0]);
        for e in live {
            self.place(e[0], e[2]);
        }
    }
}

impl SlotTable for Hashed {
    const BRICKED: bool = false;

    fn reserve(&mut self, extra: usize) -> bool {
        while (self.len + extra) * 2 > self.entries.len() {
            self.grow();
        }
        true
    }

    #[inline(always)]
    fn lookup(&self, c: u32) -> u32 {
        let mask = self.entries.len() - 1;
        let mut h = bucket(c, self.bits);
        loop {
            let [k, s, v] = self.entries[h];
            if s != self.stamp {
                return EMPTY;
            }
            if k == c {
                return v;
            }
            h = (h + 1) & mask;
        }
    }

    #[inline(always)]
    fn insert(&mut self, c: u32, slot: u32) {
        self.place(c, slot);
        self.len += 1;
    }

    fn reset(&mut self, _cells: &[u32]) {
        self.len = 0;
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            // Wrapped after 2^32 frames: stamp 0 is what empty entries hold.
            self.entries.fill([0, 0, 0]);
            self.stamp = 1;
        }
    }
}

/// log2 of the cells per brick side: bricks of 4 x 4 x 4 cells.
pub(super) const BRICK_BITS: u32 = 2;
const BRICK_CELLS: usize = 1 << (3 * BRICK_BITS);
/// Bricks a directory may cover (16 MB of directory).
pub(super) const MAX_BRICKS: u64 = 1 << 22;
/// Bricks a frame may open (16 MB of slots). A depth image is a surface and opens a few
/// thousand; points scattered through a whole wide box could open them all.
const MAX_OPEN: usize = 1 << 16;

/// For a box too wide for a dense table of cells (e.g. unlimited lateral axes): a dense
/// directory of 4 x 4 x 4-cell bricks, and slots only for the bricks the frame's points open.
/// Neighbouring pixels mostly share a brick, so the directory entry and the brick's slots stay
/// in cache, and a lookup is two loads where open addressing per cell hashed, probed and
/// scattered neighbouring cells over the whole table.
///
/// Block 0 of the pool is never opened and stays all [`EMPTY`]; a brick not open points at it,
/// so `lookup` needs no test of its own for an unopened brick.
#[derive(Debug, Default)]
pub(super) struct Bricked {
    /// Brick -> its block in `pool` (0: not open); kept all-zero between frames by resetting
    /// only the bricks a frame opened.
    dir: Vec<u32>,
    /// The bricks opened this frame, `opened[..open]`; by index, so `insert` never pushes.
    opened: Vec<u32>,
    open: usize,
    /// `BRICK_CELLS` slots per block; block `k` (from 1) belongs to `opened[k - 1]`.
    pool: Vec<u32>,
}

impl Bricked {
    pub(super) fn ensure(&mut self, bricks: usize) {
        if self.dir.len() < bricks {
            self.dir.resize(bricks, 0);
        }
    }
}

impl SlotTable for Bricked {
    const BRICKED: bool = true;

    fn reserve(&mut self, extra: usize) -> bool {
        let open = self.open + extra;
        if open > MAX_OPEN {
            return false;
        }
        if self.opened.len() < open {
            self.opened.resize(open, 0);
        }
        if self.pool.len() < (open + 1) * BRICK_CELLS {
            self.pool.resize((open + 1) * BRICK_CELLS, EMPTY);
        }
        true
    }

    #[inline(always)]
    fn lookup(&self, c: u32) -> u32 {
        let block = self.dir[(c >> (3 * BRICK_BITS)) as usize] as usize;
        self.pool[block * BRICK_CELLS + (c as usize & (BRICK_CELLS - 1))]
    }

    #[inline(always)]
    fn insert(&mut self, c: u32, slot: u32) {
        let brick = (c >> (3 * BRICK_BITS)) as usize;
        let mut block = self.dir[brick];
        if block == 0 {
            self.opened[self.open] = brick as u32;
            self.open += 1;
            block = self.open as u32;
            self.dir[brick] = block;
            // The block may hold an earlier frame's slots.
            let base = block as usize * BRICK_CELLS;
            self.pool[base..base + BRICK_CELLS].fill(EMPTY);
        }
        self.pool[block as usize * BRICK_CELLS + (c as usize & (BRICK_CELLS - 1))] = slot;
    }

    fn reset(&mut self, _cells: &[u32]) {
        for &b in &self.opened[..self.open] {
            self.dir[b as usize] = 0;
        }
        self.open = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_tables_number_cells_in_first_seen_order_and_reset() {
        // 200,003 is prime, so these 100,000 cells are distinct; enough to grow the hash table.
        let cells: Vec<u32> = (0..100_000u32).map(|i| (i * 7919) % 200_003).collect();
        let mut dense = Dense::default();
        dense.ensure(200_003);
        let mut hashed = Hashed::default();
        hashed.ensure();
        // Any u32 is a cell number to the bricks too: brick c / 64, cell c % 64 in it.
        let mut bricked = Bricked::default();
        bricked.ensure(200_003 / BRICK_CELLS + 1);
        for frame in 0..3 {
            let mut seen = Vec::new();
            // A different subset per frame, each cell twice.
            let subset = &cells[frame * 10_000..];
            assert!(hashed.reserve(subset.len()));
            assert!(bricked.reserve(200_003 / BRICK_CELLS + 1));
            for &c in subset.iter().chain(subset) {
                let next = seen.len() as u32;
                let d = dense.lookup(c);
                assert_eq!(d, hashed.lookup(c), "cell {c}");
                assert_eq!(d, bricked.lookup(c), "cell {c}");
                if d == EMPTY {
                    dense.insert(c, next);
                    hashed.insert(c, next);
                    bricked.insert(c, next);
                    seen.push(c);
                } else {
                    assert!(d < next, "cell {c} has an earlier slot");
                }
            }
            assert_eq!(seen.len(), subset.len());
            dense.reset(&seen);
            hashed.reset(&seen);
            bricked.reset(&seen);
        }
    }

    #[test]
    fn opening_too_many_bricks_is_refused() {
        let mut bricked = Bricked::default();
        assert!(bricked.reserve(MAX_OPEN));
        assert!(!bricked.reserve(MAX_OPEN + 1));
    }

    #[test]
    fn hash_stamp_wrap_clears_the_table() {
        let mut hashed = Hashed::default();
        hashed.ensure();
        assert_eq!(hashed.lookup(5), EMPTY);
        hashed.insert(5, 0);
        assert_eq!(hashed.lookup(5), 0);
        hashed.stamp = u32::MAX;
        hashed.reset(&[]);
        assert_eq!(hashed.stamp, 1);
        assert_eq!(hashed.lookup(5), EMPTY, "an entry of an old frame is gone");
    }
}
