//! Streaming, fixed-capacity voxel down-sampling by averaging.
//!
//! Points are fed one at a time; nothing but the per-voxel accumulators is stored, so a raw
//! frame never has to be held in memory. Each occupied voxel is replaced by the mean of its
//! points, as Open3D's `voxel_down_sample` does.
//!
//! # Anchoring
//! - [`Anchor::World`]: voxel index `floor(p / v)` per axis: a fixed world grid, usable while
//!   the frame is still streaming in (the device path).
//! - [`Anchor::Open3d`]: voxel index `floor((p - (min_bound - v/2)) / v)`, Open3D's anchoring,
//!   which needs the cloud's minimum bound up front (the host knows it when reading a file).
//!   The voxel set and centroids then match Open3D's on the same cloud.
//!
//! # Memory and time
//! Storage is a caller-provided slice (or array) of [`Voxel`] cells, [`Voxel::SIZE_BYTES`] = 20
//! bytes each: a 4,096-cell grid costs 80 KiB. The grid is an open-addressing hash table inside
//! that storage; each push probes at most [`MAX_PROBES`] cells, so a push costs O(1) whatever
//! the input. With voxel size 0 (no down-sampling) every valid point takes a cell of its own.
//!
//! Nothing is lost silently: points that are not finite, whose voxel index does not fit an
//! `i16`, that find the grid full, or whose voxel already averages 65,535 points are counted in
//! [`GridStats`].

use crate::error::{ConfigError, Error};

/// Smallest accepted voxel edge, millimetres (0 itself means "no down-sampling").
pub const MIN_VOXEL_MM: f32 = 0.05;
/// Largest accepted voxel edge, millimetres.
pub const MAX_VOXEL_MM: f32 = 50.0;
/// Longest probe sequence one push may walk before the point is counted as dropped.
pub const MAX_PROBES: usize = 128;

/// How the voxel grid is laid over space.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Anchor {
    /// Grid anchored at the camera origin: index `floor(p / v)`.
    World,
    /// Open3D's grid: index `floor((p - (min_bound - v/2)) / v)`, `min_bound` in mm.
    Open3d {
        /// Per-axis minimum of the whole cloud, millimetres.
        min_bound_mm: [f32; 3],
    },
}

/// One accumulator cell: integer voxel key, point count and the sum of the points relative to
/// the voxel's corner (so that f32 sums keep their precision far from the origin). After
/// [`VoxelGrid::finalize`] `sum_mm` holds the absolute centroid instead.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Voxel {
    key: [i16; 3],
    count: u16,
    sum_mm: [f32; 3],
}

impl Voxel {
    /// An unused cell; fill storage with it before handing it to [`VoxelGrid::from_storage`].
    pub const EMPTY: Voxel = Voxel {
        key: [0; 3],
        count: 0,
        sum_mm: [0.0; 3],
    };
    /// RAM cost of one cell, bytes.
    pub const SIZE_BYTES: usize = core::mem::size_of::<Voxel>();

    /// The integer voxel index (meaningless with down-sampling off).
    pub const fn key(&self) -> [i16; 3] {
        self.key
    }
    /// Number of input points averaged into this cell.
    pub const fn count(&self) -> u16 {
        self.count
    }
    /// The key as one integer that orders like the key itself (lexicographic `[x, y, z]`):
    /// one comparison instead of three for sorting and sweeping.
    #[inline]
    pub const fn order_key(&self) -> u64 {
        order_key(self.key)
    }
}

/// [`Voxel::order_key`] of a key: each `i16` offset to `u16` (sign bit flipped), packed
/// `x:y:z` from the high bits down.
#[inline]
pub(crate) const fn order_key(key: [i16; 3]) -> u64 {
    const fn biased(k: i16) -> u64 {
        ((k as u16) ^ 0x8000) as u64
    }
    (biased(key[0]) << 32) | (biased(key[1]) << 16) | biased(key[2])
}

const _: () = assert!(Voxel::SIZE_BYTES == 20);

/// Counters of everything that went into a grid, so that no point is lost silently. Each
/// saturates at `u32::MAX` (after 4 G points without a reset).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct GridStats {
    /// Points offered to [`VoxelGrid::push`].
    pub pushed: u32,
    /// Points stored in a cell (`pushed` minus the four counters below).
    pub accepted: u32,
    /// Points with a NaN or infinite coordinate.
    pub non_finite: u32,
    /// Points whose voxel index does not fit in an `i16` (too far for this voxel size).
    pub out_of_range: u32,
    /// Points dropped because the grid was full (or pushed after [`VoxelGrid::finalize`]):
    /// the cloud is truncated, and [`VoxelGrid::check_capacity`] says so.
    pub dropped_full: u32,
    /// Points not averaged in because their voxel already held `u16::MAX` (65,535) points. The
    /// voxel keeps the mean of its first 65,535, so the cloud is whole: not an error.
    pub saturated: u32,
}

/// The grid's points split at a depth ([`VoxelGrid::means_around_mm`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeansAround {
    /// Mean of the points in front of the depth (count-weighted voxel centroids), mm; `None`
    /// when there are none.
    pub front_mm: Option<[f32; 3]>,
    /// Mean of the points at or behind it, mm; `None` when there are none.
    pub behind_mm: Option<[f32; 3]>,
    /// The deepest voxel centroid's camera z, mm; `-inf` for an empty grid.
    pub deepest_mm: f32,
}

/// A fixed-capacity streaming voxel grid over storage `S` (an array `[Voxel; N]`, a
/// `&mut [Voxel]` or, on a host, a `Vec<Voxel>`).
#[derive(Debug, Clone)]
pub struct VoxelGrid<S> {
    cells: S,
    len: usize,
    voxel_mm: f32,
    inv_voxel: f32,
    origin_mm: [f32; 3],
    finalized: bool,
    stats: GridStats,
}

impl<const N: usize> VoxelGrid<[Voxel; N]> {
    /// An empty grid of `N` cells (`N * 20` bytes) with down-sampling off; `const` so that it
    /// can live in a `static`. Call [`VoxelGrid::reset`] to choose the voxel size.
    pub const fn new() -> Self {
        const {
            assert!(
                N > 0 && N <= u32::MAX as usize,
                "grid capacity must be 1..=u32::MAX"
            )
        };
        VoxelGrid {
            cells: [Voxel::EMPTY; N],
            len: 0,
            voxel_mm: 0.0,
            inv_voxel: 0.0,
            origin_mm: [0.0; 3],
            finalized: false,
            stats: GridStats {
                pushed: 0,
                accepted: 0,
                non_finite: 0,
                out_of_range: 0,
                dropped_full: 0,
                saturated: 0,
            },
        }
    }
}

impl<const N: usize> Default for VoxelGrid<[Voxel; N]> {
    fn default() -> Self {
        Self::new()
    }
}

/// Checks a voxel edge: 0 (off) or within [`MIN_VOXEL_MM`]..=[`MAX_VOXEL_MM`].
pub fn validate_voxel_mm(voxel_mm: f32) -> Result<(), ConfigError> {
    if voxel_mm == 0.0 || (MIN_VOXEL_MM..=MAX_VOXEL_MM).contains(&voxel_mm) {
        Ok(())
    } else {
        Err(ConfigError::VoxelSize)
    }
}

impl<S: AsRef<[Voxel]> + AsMut<[Voxel]>> VoxelGrid<S> {
    /// Wraps caller-provided storage; every cell is cleared. Down-sampling starts off.
    pub fn from_storage(mut cells: S) -> Self {
        cells.as_mut().fill(Voxel::EMPTY);
        VoxelGrid {
            cells,
            len: 0,
            voxel_mm: 0.0,
            inv_voxel: 0.0,
            origin_mm: [0.0; 3],
            finalized: false,
            stats: GridStats::default(),
        }
    }

    /// Empties the grid and sets the voxel edge (`0` = keep every point) and anchoring.
    pub fn reset(&mut self, voxel_mm: f32, anchor: Anchor) -> Result<(), ConfigError> {
        validate_voxel_mm(voxel_mm)?;
        let origin_mm = match anchor {
            Anchor::World => [0.0; 3],
            Anchor::Open3d { min_bound_mm } => {
                if !min_bound_mm.iter().all(|v| v.is_finite()) {
                    return Err(ConfigError::AnchorBound);
                }
                let h = voxel_mm * 0.5;
                [
                    min_bound_mm[0] - h,
                    min_bound_mm[1] - h,
                    min_bound_mm[2] - h,
                ]
            }
        };
        let used = if self.finalized {
            self.len
        } else {
            self.cells.as_ref().len()
        };
        // Before finalize the occupied cells are scattered over the whole table.
        self.cells.as_mut()[..used].fill(Voxel::EMPTY);
        self.len = 0;
        self.voxel_mm = voxel_mm;
        self.inv_voxel = if voxel_mm > 0.0 { 1.0 / voxel_mm } else { 0.0 };
        self.origin_mm = origin_mm;
        self.finalized = false;
        self.stats = GridStats::default();
        Ok(())
    }

    /// Capacity in cells.
    pub fn capacity(&self) -> usize {
        self.cells.as_ref().len()
    }
    /// Occupied cells (voxels, or points with down-sampling off).
    pub fn len(&self) -> usize {
        self.len
    }
    /// True when no point has been stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Voxel edge in millimetres (0 = off).
    pub fn voxel_mm(&self) -> f32 {
        self.voxel_mm
    }
    /// What happened to every point pushed so far.
    pub fn stats(&self) -> GridStats {
        self.stats
    }

    /// Adds one point (millimetres). Never fails: a point that cannot be stored is counted in
    /// [`GridStats`]. Points pushed after [`VoxelGrid::finalize`] are counted as dropped.
    pub fn push(&mut self, p_mm: [f32; 3]) {
        self.stats.pushed = self.stats.pushed.saturating_add(1);
        if !(p_mm[0].is_finite() && p_mm[1].is_finite() && p_mm[2].is_finite()) {
            self.stats.non_finite = self.stats.non_finite.saturating_add(1);
            return;
        }
        if self.finalized {
            self.stats.dropped_full = self.stats.dropped_full.saturating_add(1);
            return;
        }
        if self.voxel_mm == 0.0 {
            self.push_raw(p_mm);
        } else {
            self.push_voxel(p_mm);
        }
    }

    fn push_raw(&mut self, p_mm: [f32; 3]) {
        let cells = self.cells.as_mut();
        if self.len == cells.len() {
            self.stats.dropped_full = self.stats.dropped_full.saturating_add(1);
            return;
        }
        cells[self.len] = Voxel {
            key: [0; 3],
            count: 1,
            sum_mm: p_mm,
        };
        self.len += 1;
        self.stats.accepted = self.stats.accepted.saturating_add(1);
    }

    fn push_voxel(&mut self, p_mm: [f32; 3]) {
        let mut key = [0i16; 3];
        let mut rel = [0f32; 3];
        for a in 0..3 {
            // Open3D divides; so do we, for bit-compatible voxel membership.
            let q = (p_mm[a] - self.origin_mm[a]) / self.voxel_mm;
            // floor(q) lies in the i16 range exactly when q does in [MIN, MAX + 1); this also
            // rejects NaN.
            if !(q >= f32::from(i16::MIN) && q < f32::from(i16::MAX) + 1.0) {
                self.stats.out_of_range = self.stats.out_of_range.saturating_add(1);
                return;
            }
            let f = floor_in_i16_range(q);
            key[a] = f as i16;
            let corner = self.origin_mm[a] + f * self.voxel_mm;
            rel[a] = p_mm[a] - corner;
        }
        let cells = self.cells.as_mut();
        let n = cells.len();
        let mut slot = hash(key) % n;
        for _ in 0..MAX_PROBES.min(n) {
            let c = &mut cells[slot];
            if c.count == 0 {
                *c = Voxel {
                    key,
                    count: 1,
                    sum_mm: rel,
                };
                self.len += 1;
                self.stats.accepted = self.stats.accepted.saturating_add(1);
                return;
            }
            if c.key == key {
                if c.count == u16::MAX {
                    self.stats.saturated = self.stats.saturated.saturating_add(1);
                    return;
                }
                c.count += 1;
                for a in 0..3 {
                    c.sum_mm[a] += rel[a];
                }
                self.stats.accepted = self.stats.accepted.saturating_add(1);
                return;
            }
            slot += 1;
            if slot == n {
                slot = 0;
            }
        }
        self.stats.dropped_full = self.stats.dropped_full.saturating_add(1);
    }

    /// Turns the accumulators into centroids, packs them at the front of the storage and sorts
    /// them by voxel key (with down-sampling off, input order is kept), so the output order is
    /// deterministic. Idempotent. Returns the finished cloud.
    pub fn finalize(&mut self) -> &[Voxel] {
        if !self.finalized {
            let (v, origin) = (self.voxel_mm, self.origin_mm);
            let cells = self.cells.as_mut();
            if v > 0.0 {
                let mut w = 0;
                for r in 0..cells.len() {
                    let c = cells[r];
                    if c.count == 0 {
                        continue;
                    }
                    let inv = 1.0 / f32::from(c.count);
                    let mut centroid = [0.0; 3];
                    for a in 0..3 {
                        let corner = origin[a] + f32::from(c.key[a]) * v;
                        centroid[a] = corner + c.sum_mm[a] * inv;
                    }
                    cells[w] = Voxel {
                        key: c.key,
                        count: c.count,
                        sum_mm: centroid,
                    };
                    w += 1;
                }
                cells[w..].fill(Voxel::EMPTY);
                sort_by_key(&mut cells[..w]);
            }
            self.finalized = true;
        }
        &self.cells.as_ref()[..self.len]
    }

    /// The mean of the voxel centroids, each weighted by its point count (the mean of the
    /// points stored so far), mm; `None` when empty. One pass over the storage, before or after
    /// [`VoxelGrid::finalize`].
    pub fn mean_mm(&self) -> Option<[f32; 3]> {
        self.means_around_mm(f32::INFINITY).front_mm
    }

    /// [`VoxelGrid::mean_mm`] of the voxels in front of `depth_mm` (centroid's camera z below
    /// it) and of those at or behind it, and the deepest centroid's depth, in one pass over the
    /// storage.
    pub fn means_around_mm(&self, depth_mm: f32) -> MeansAround {
        let cells = self.cells.as_ref();
        let (v, origin) = (self.voxel_mm, self.origin_mm);
        // Raw points (no down-sampling) fill the front; voxels are spread until finalized.
        let occupied = if v > 0.0 && !self.finalized {
            cells
        } else {
            &cells[..self.len]
        };
        let (mut n, mut sum) = ([0.0f32; 2], [[0.0f32; 3]; 2]);
        let mut deepest_mm = f32::NEG_INFINITY;
        for c in occupied.iter().filter(|c| c.count > 0) {
            let w = f32::from(c.count);
            let mut centroid = [0.0f32; 3];
            for (a, x) in centroid.iter_mut().enumerate() {
                *x = if v > 0.0 && !self.finalized {
                    origin[a] + f32::from(c.key[a]) * v + c.sum_mm[a] / w
                } else {
                    c.sum_mm[a]
                };
            }
            deepest_mm = deepest_mm.max(centroid[2]);
            let side = usize::from(!(centroid[2] < depth_mm));
            for a in 0..3 {
                sum[side][a] += w * centroid[a];
            }
            n[side] += w;
        }
        let mean = |s: [f32; 3], n: f32| (n > 0.0).then(|| [s[0] / n, s[1] / n, s[2] / n]);
        MeansAround {
            front_mm: mean(sum[0], n[0]),
            behind_mm: mean(sum[1], n[1]),
            deepest_mm,
        }
    }

    /// [`VoxelGrid::finalize`], handing out the cells mutably (the estimator reorders them).
    pub(crate) fn finalize_mut(&mut self) -> &mut [Voxel] {
        self.finalize();
        let len = self.len;
        &mut self.cells.as_mut()[..len]
    }

    /// The finished cloud's points (centroids, mm); empty before [`VoxelGrid::finalize`].
    pub fn points(&self) -> impl ExactSizeIterator<Item = [f32; 3]> + Clone + '_ {
        let cells: &[Voxel] = if self.finalized {
            &self.cells.as_ref()[..self.len]
        } else {
            &[]
        };
        cells.iter().map(|c| c.sum_mm)
    }

    /// The typed overflow outcome: `Err(CapacityExceeded)` when any point was dropped for
    /// lack of room, with how many.
    pub fn check_capacity(&self) -> Result<(), Error> {
        if self.stats.dropped_full > 0 {
            Err(Error::CapacityExceeded {
                capacity: self.capacity() as u32,
                dropped: self.stats.dropped_full,
            })
        } else {
            Ok(())
        }
    }
}

impl Voxel {
    /// The centroid, millimetres (valid after [`VoxelGrid::finalize`]).
    pub const fn centroid_mm(&self) -> [f32; 3] {
        self.sum_mm
    }
}

/// `floor(q)` for `q` in `[i16::MIN, i16::MAX + 1)`: exact, and equal to `libm::floorf` there
/// (but for the sign of a zero), without its software bit manipulation (~55 instructions on
/// the M4F).
#[inline]
fn floor_in_i16_range(q: f32) -> f32 {
    let t = q as i32 as f32; // truncation towards zero, exact for |q| < 2^23
    if t > q {
        t - 1.0
    } else {
        t
    }
}

fn hash(key: [i16; 3]) -> usize {
    let h = (key[0] as u16 as u32).wrapping_mul(0x9E37_79B1)
        ^ (key[1] as u16 as u32).wrapping_mul(0x85EB_CA77)
        ^ (key[2] as u16 as u32).wrapping_mul(0xC2B2_AE3D);
    (h ^ (h >> 15)) as usize
}

/// Buckets of [`sort_by_key`]'s counting passes: an x or y key range (in voxels) up to this
/// wide is bucketed; a wider one goes to [`heap_sort`].
const SORT_BUCKETS: usize = 256;
/// Rows (cells of one x and y) up to this long are insertion-sorted along z.
const SORT_SHORT_ROW: usize = 32;

/// Sorts cells by [`Voxel::order_key`], as `sort_unstable_by_key` would (keys are unique, so
/// the order is the same), in O(n) for a mouth-sized cloud: a counting sort into x slabs, in
/// each slab a counting sort into y rows, an insertion sort of each row along z. On the M4F
/// the library sort cost about 1,400 instructions per voxel (its 20-byte moves are `memmove`
/// calls at opt-level "s"). A key range wider than [`SORT_BUCKETS`] or a row longer than
/// [`SORT_SHORT_ROW`] falls back to a heapsort for that part ([`heap_sort`]). Bounded: each counting
/// pass places every cell with at most one swap. Stack: 2 KiB (two bucket tables), in a frame
/// of its own so that it never sits under the estimate's.
#[inline(never)]
fn sort_by_key(cells: &mut [Voxel]) {
    let mut start = [0u32; SORT_BUCKETS];
    let mut end = [0u32; SORT_BUCKETS];
    if !bucket(cells, 0, &mut start, &mut end) {
        heap_sort(cells);
        return;
    }
    for_each_run(cells, 0, |slab| {
        if !bucket(slab, 1, &mut start, &mut end) {
            heap_sort(slab);
            return;
        }
        for_each_run(slab, 1, |row| {
            if row.len() > SORT_SHORT_ROW {
                heap_sort(row);
                return;
            }
            for i in 1..row.len() {
                let mut j = i;
                while j > 0 && row[j - 1].key[2] > row[j].key[2] {
                    row.swap(j - 1, j);
                    j -= 1;
                }
            }
        });
    });
}

/// In-place heapsort by [`Voxel::order_key`], O(n log n) and bounded: [`sort_by_key`]'s
/// fallback for clouds wider than a mouth. Not the library sort, which linked 3 KB of
/// quicksort, heapsort and small-sort code into the firmware for this one rare case.
fn heap_sort(cells: &mut [Voxel]) {
    fn sift_down(cells: &mut [Voxel], mut root: usize, end: usize) {
        loop {
            let mut child = 2 * root + 1;
            if child >= end {
                return;
            }
            if child + 1 < end && cells[child].order_key() < cells[child + 1].order_key() {
                child += 1;
            }
            if cells[root].order_key() >= cells[child].order_key() {
                return;
            }
            cells.swap(root, child);
            root = child;
        }
    }
    let n = cells.len();
    for root in (0..n / 2).rev() {
        sift_down(cells, root, n);
    }
    for end in (1..n).rev() {
        cells.swap(0, end);
        sift_down(cells, 0, end);
    }
}

/// Groups `cells` by `key[axis]`, ascending, in place (American flag sort), if the key range
/// fits [`SORT_BUCKETS`]; returns whether it did.
fn bucket(
    cells: &mut [Voxel],
    axis: usize,
    next: &mut [u32; SORT_BUCKETS],
    end: &mut [u32; SORT_BUCKETS],
) -> bool {
    let Some(lo) = cells.iter().map(|c| c.key[axis]).min() else {
        return true;
    };
    let hi = cells.iter().map(|c| c.key[axis]).max().unwrap_or(lo);
    let buckets = (i32::from(hi) - i32::from(lo)) as usize + 1;
    if buckets > SORT_BUCKETS || cells.len() > u32::MAX as usize {
        return false;
    }
    let index = |c: &Voxel| (i32::from(c.key[axis]) - i32::from(lo)) as usize;
    let (next, end) = (&mut next[..buckets], &mut end[..buckets]);
    end.fill(0);
    for c in cells.iter() {
        end[index(c)] += 1;
    }
    let mut at = 0u32;
    for (n, e) in next.iter_mut().zip(end.iter_mut()) {
        *n = at;
        at += *e;
        *e = at;
    }
    for b in 0..buckets {
        // Each step either keeps the cell at `next[b]` (it belongs there) or swaps it into its
        // own bucket's next free place: at most two steps per cell in all.
        while next[b] < end[b] {
            let i = next[b] as usize;
            let d = index(&cells[i]);
            if d != b {
                cells.swap(i, next[d] as usize);
            }
            next[d] += 1;
        }
    }
    true
}

/// Calls `f` on each run of consecutive cells with equal `key[axis]`, in order.
fn for_each_run(cells: &mut [Voxel], axis: usize, mut f: impl FnMut(&mut [Voxel])) {
    let mut at = 0;
    while let Some(first) = cells.get(at).map(|c| c.key[axis]) {
        let len = cells[at..]
            .iter()
            .take_while(|c| c.key[axis] == first)
            .count();
        f(&mut cells[at..at + len]);
        at += len;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distinct random keys: `spread[a]` values along each axis around `base`.
    fn random_cells(n: usize, spread: [i32; 3], base: i16, seed: u32) -> std::vec::Vec<Voxel> {
        let mut x = seed;
        let mut next = |m: i32| {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            ((x >> 8) % m as u32) as i32
        };
        let mut keys = std::vec::Vec::new();
        for _ in 0..n {
            let k = [0, 1, 2].map(|a| (i32::from(base) + next(spread[a])) as i16);
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
        keys.into_iter()
            .map(|key| Voxel {
                key,
                count: 1,
                sum_mm: [0.0; 3],
            })
            .collect()
    }

    #[test]
    fn the_mean_is_the_points_mean_before_and_after_finalizing() {
        let pts: std::vec::Vec<[f32; 3]> = (0..500)
            .map(|i| {
                let t = i as f32 * 0.37;
                [
                    30.0 + 9.0 * libm::cosf(t),
                    -12.0 + 4.0 * libm::sinf(t),
                    310.0 + (i % 7) as f32,
                ]
            })
            .collect();
        let n = pts.len() as f32;
        let want = [0, 1, 2].map(|a| pts.iter().map(|p| p[a]).sum::<f32>() / n);
        for voxel_mm in [0.0, 1.0, 3.0] {
            let mut g = VoxelGrid::from_storage([Voxel::EMPTY; 1024]);
            g.reset(voxel_mm, Anchor::World).unwrap();
            assert_eq!(g.mean_mm(), None);
            let empty = g.means_around_mm(300.0);
            assert_eq!((empty.front_mm, empty.behind_mm), (None, None));
            assert_eq!(empty.deepest_mm, f32::NEG_INFINITY);
            pts.iter().for_each(|p| g.push(*p));
            for stage in ["before", "after"] {
                let m = g.mean_mm().expect("points");
                for a in 0..3 {
                    assert!(
                        (m[a] - want[a]).abs() < 1e-3,
                        "{voxel_mm} {stage}: {m:?} {want:?}"
                    );
                }
                // Split at 313 mm: the means of the points in front and behind, the deepest.
                let split = g.means_around_mm(313.0);
                for (side, got) in [(true, split.front_mm), (false, split.behind_mm)] {
                    let part: Vec<&[f32; 3]> =
                        pts.iter().filter(|p| (p[2] < 313.0) == side).collect();
                    let k = part.len() as f32;
                    let mean = [0, 1, 2].map(|a| part.iter().map(|p| p[a]).sum::<f32>() / k);
                    let got = got.expect("points on both sides");
                    if voxel_mm <= 1.0 {
                        for a in 0..3 {
                            assert!(
                                (got[a] - mean[a]).abs() < 1e-3,
                                "{voxel_mm} {stage} {side}: {got:?} {mean:?}"
                            );
                        }
                    } else {
                        // 3 mm voxels straddle the split: a voxel's points go with its centroid.
                        assert_eq!(got[2] < 313.0, side, "{voxel_mm} {stage}: {got:?}");
                    }
                }
                assert!((split.deepest_mm - 316.0).abs() <= 1.0, "{split:?}");
                g.finalize();
            }
        }
    }

    #[test]
    fn the_bucketed_sort_orders_like_the_library_sort() {
        let cases = [
            (0, [1, 1, 1], 0),                    // empty
            (1, [1, 1, 1], 7),                    // one cell
            (1500, [70, 50, 20], -30),            // a mouth: slabs, rows, short z runs
            (600, [300, 40, 10], 100),            // x wider than the buckets: library sort
            (600, [20, 400, 10], -200),           // y wider than the buckets in some slabs
            (400, [2, 2, 2000], i16::MIN),        // rows longer than the insertion limit
            (900, [256, 256, 3], i16::MAX - 300), // exactly the bucket count
        ];
        for (i, (n, spread, base)) in cases.into_iter().enumerate() {
            let mut ours = random_cells(n, spread, base, 17 + i as u32);
            let mut theirs = ours.clone();
            sort_by_key(&mut ours);
            theirs.sort_unstable_by_key(Voxel::order_key);
            let keys = |v: &[Voxel]| v.iter().map(|c| c.key).collect::<std::vec::Vec<_>>();
            assert_eq!(keys(&ours), keys(&theirs), "case {i}");
        }
    }

    #[test]
    fn order_key_orders_like_the_key() {
        let keys = [
            [i16::MIN, 0, 0],
            [-1, i16::MAX, i16::MAX],
            [-1, 0, -1],
            [0, i16::MIN, 5],
            [0, -1, i16::MAX],
            [0, 0, i16::MIN],
            [0, 0, -1],
            [0, 0, 0],
            [0, 0, 1],
            [i16::MAX, i16::MAX, i16::MAX],
        ];
        for a in keys {
            for b in keys {
                assert_eq!(order_key(a).cmp(&order_key(b)), a.cmp(&b), "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn averages_points_per_voxel_in_key_order() {
        let mut g = VoxelGrid::<[Voxel; 16]>::new();
        g.reset(1.0, Anchor::World).unwrap();
        for p in [
            [0.2, 0.2, 0.2],
            [0.4, 0.6, 0.8],
            [1.5, 0.5, 0.5],
            [-0.5, 0.0, 0.0],
        ] {
            g.push(p);
        }
        let cells = g.finalize();
        assert_eq!(cells.len(), 3);
        assert_eq!(cells[0].key(), [-1, 0, 0]);
        assert_eq!(cells[1].key(), [0, 0, 0]);
        assert_eq!(cells[1].count(), 2);
        let c = cells[1].centroid_mm();
        assert!(
            (c[0] - 0.3).abs() < 1e-6 && (c[1] - 0.4).abs() < 1e-6 && (c[2] - 0.5).abs() < 1e-6
        );
        assert_eq!(cells[2].key(), [1, 0, 0]);
    }

    #[test]
    fn open3d_anchor_is_half_a_voxel_below_the_min_bound() {
        let mut g = VoxelGrid::<[Voxel; 8]>::new();
        // min bound 10: anchor 9.5; 10.0 and 10.4 share voxel 0, 10.6 is voxel 1.
        g.reset(
            1.0,
            Anchor::Open3d {
                min_bound_mm: [10.0; 3],
            },
        )
        .unwrap();
        g.push([10.0; 3]);
        g.push([10.4; 3]);
        g.push([10.6; 3]);
        let cells = g.finalize();
        assert_eq!(cells.len(), 2);
        assert_eq!(cells[0].key(), [0; 3]);
        assert_eq!(cells[1].key(), [1; 3]);
    }

    #[test]
    fn overflow_is_counted_never_silent() {
        let mut g = VoxelGrid::<[Voxel; 2]>::new();
        g.reset(1.0, Anchor::World).unwrap();
        for i in 0..5 {
            g.push([i as f32 * 10.0, 0.0, 0.0]);
        }
        assert_eq!(g.len(), 2);
        assert_eq!(g.stats().dropped_full, 3);
        assert_eq!(
            g.check_capacity(),
            Err(Error::CapacityExceeded {
                capacity: 2,
                dropped: 3
            })
        );
        let s = g.stats();
        assert_eq!(
            s.pushed,
            s.accepted + s.non_finite + s.out_of_range + s.dropped_full + s.saturated
        );
    }

    #[test]
    fn a_saturated_voxel_keeps_its_mean_and_is_no_overflow() {
        let mut g = VoxelGrid::<[Voxel; 4]>::new();
        g.reset(1.0, Anchor::World).unwrap();
        let extra = 5;
        for i in 0..(u32::from(u16::MAX) + extra) {
            // Two alternating points of one voxel: the mean is their midpoint.
            g.push([0.25 + 0.5 * (i % 2) as f32, 0.5, 0.5]);
        }
        let s = g.stats();
        assert_eq!(s.accepted, u32::from(u16::MAX));
        assert_eq!(s.saturated, extra);
        assert_eq!(s.dropped_full, 0);
        assert_eq!(g.check_capacity(), Ok(()));
        let cells = g.finalize();
        assert_eq!(cells.len(), 1);
        assert_eq!(cells[0].count(), u16::MAX);
        let c = cells[0].centroid_mm();
        assert!(
            (c[0] - 0.5).abs() < 1e-3 && (c[1] - 0.5).abs() < 1e-5,
            "{c:?}"
        );
    }

    #[test]
    fn non_finite_and_far_points_are_counted() {
        let mut g = VoxelGrid::<[Voxel; 4]>::new();
        g.reset(0.05, Anchor::World).unwrap();
        g.push([f32::NAN, 0.0, 0.0]);
        g.push([0.0, f32::INFINITY, 0.0]);
        g.push([1.0e6, 0.0, 0.0]);
        g.push([1.0, 1.0, 1.0]);
        let s = g.stats();
        assert_eq!((s.non_finite, s.out_of_range, s.accepted), (2, 1, 1));
    }

    #[test]
    fn voxel_zero_keeps_every_point_in_input_order() {
        let mut g = VoxelGrid::from_storage([Voxel::EMPTY; 4]);
        g.reset(0.0, Anchor::World).unwrap();
        g.push([3.0, 0.0, 0.0]);
        g.push([1.0, 0.0, 0.0]);
        g.finalize();
        let pts: [[f32; 3]; 2] = [[3.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        assert!(g.points().eq(pts.iter().copied()));
    }

    #[test]
    fn bad_voxel_sizes_are_rejected() {
        let mut g = VoxelGrid::<[Voxel; 4]>::new();
        for v in [-1.0, 0.01, 51.0, f32::NAN, f32::INFINITY] {
            assert_eq!(g.reset(v, Anchor::World), Err(ConfigError::VoxelSize));
        }
        assert_eq!(
            g.reset(
                1.0,
                Anchor::Open3d {
                    min_bound_mm: [f32::NAN, 0.0, 0.0]
                }
            ),
            Err(ConfigError::AnchorBound)
        );
    }

    #[test]
    fn reset_after_finalize_clears_everything() {
        let mut g = VoxelGrid::<[Voxel; 8]>::new();
        g.reset(1.0, Anchor::World).unwrap();
        g.push([1.0; 3]);
        g.finalize();
        g.reset(1.0, Anchor::World).unwrap();
        assert!(g.is_empty());
        g.push([1.0; 3]);
        assert_eq!(g.finalize()[0].count(), 1);
    }

    #[test]
    fn fast_floor_equals_libm_floor_over_the_key_range() {
        // Every integer and a spread of fractions across the whole range, both signs.
        for i in i32::from(i16::MIN)..=i32::from(i16::MAX) {
            for frac in [0.0f32, 1.0e-3, 0.25, 0.5, 0.999] {
                let q = i as f32 + frac;
                assert_eq!(floor_in_i16_range(q), libm::floorf(q), "q = {q}");
            }
        }
        for q in [-0.0f32, 0.0, -1.0e-30, 1.0e-30, -32768.0, 32767.99] {
            assert_eq!(floor_in_i16_range(q), libm::floorf(q), "q = {q}");
        }
    }
}
