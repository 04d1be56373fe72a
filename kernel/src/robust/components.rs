//! Occluder removal by connectivity: a spoon held in front of the mouth is a separate surface,
//! 3-20 mm in front of the lips, and after voxel down-sampling no chain of neighbouring voxels
//! links it to the face except through isolated flying pixels.
//!
//! Voxels are linked to their 26 neighbours when both are *core* voxels (at least
//! [`CORE_NEIGHBOURS`] occupied neighbours: flying pixels and sparse noise are not), by
//! union-find over the key-sorted cells; a non-core voxel joins a core neighbour's component
//! without linking two. The largest component is the face, unless it is background far
//! behind a component with more points (a mask leaking to a wall: there a voxel holds one
//! pixel, on the face several; `background_behind`), or a spoon that hides so much of the
//! mouth that the lips left beside it are the smaller part: then the face is a large
//! component behind it, not background, that it does not surround (`hidden_face`). Every
//! other component of at least [`MIN_OCCLUDER_VOXELS`] voxels (and an eighth of the face's)
//! whose centroid lies [`MIN_FRONT_MM`] in front of the face component's plane is an occluder
//! and is moved to the end of the cloud, out of the slice the estimate works on. Components
//! behind the face (the oral cavity seen through an opening) stay.
//!
//! Bounded: at most [`MAX_CELLS`] voxels (larger clouds are left as they are), two sweeps over
//! the key-sorted voxels with one pointer per neighbouring row. Stack: `MAX_CELLS * 2.125`
//! bytes (8.5 KiB: the union-find array and a bit set) plus a table of [`MAX_CANDIDATES`]
//! components; the 4 KiB of neighbour counts live in a frame of their own before that.

use crate::fit::plane;
use crate::geom::{add, dot, scale, sub};
use crate::voxel::Voxel;

/// Largest cloud (in voxels) the split runs on: the firmware's grid capacity.
pub(crate) const MAX_CELLS: usize = 4096;
/// Components (besides the face) examined as occluders at most: the largest ones found first.
pub(crate) const MAX_CANDIDATES: usize = 32;
/// Occupied neighbours (of 26) that make a voxel a core voxel.
const CORE_NEIGHBOURS: u32 = 5;
/// A component in front of the face must hold this many voxels to count as an occluder.
const MIN_OCCLUDER_VOXELS: u32 = 30;
/// ... and at least an eighth of the face component's; and its centroid must lie this far in
/// front of the face component's plane, mm.
const MIN_FRONT_MM: f32 = 6.0;
/// The face component must spread at least this much (second covariance eigenvalue, mm²) for
/// its plane to count.
const MIN_FACE_SPREAD_MM2: f32 = 16.0;
/// A component behind the largest one, holding at least this share of its voxels and not
/// surrounded by it, is the face, and the largest one an occluder (see [`hidden_face`]).
const HIDDEN_FACE_SHARE: f32 = 0.35;
/// A component behind the face is surrounded by it when its centroid lies within this
/// fraction of the face's RMS radius (in the face's plane) of the face's centroid.
const ENCLOSED_OFFSET: f32 = 0.6;
/// A component in front of background (see [`background_behind`]) must hold this share of
/// the background component's voxels to be taken for the face.
const BACKGROUND_FACE_SHARE: f32 = 0.1;
/// Components examined by [`hidden_face`] at most (at most two can hold 35 % of the largest
/// one's voxels and lie behind it in practice; the cap only bounds the work).
const HIDDEN_CANDIDATES: usize = 4;

/// Half of the 26-neighbourhood (the other half is found from the other side); the tests
/// check the sweep against binary searches over these offsets.
#[cfg(test)]
const FORWARD: [[i16; 3]; 13] = [
    [0, 0, 1],
    [0, 1, -1],
    [0, 1, 0],
    [0, 1, 1],
    [1, -1, -1],
    [1, -1, 0],
    [1, -1, 1],
    [1, 0, -1],
    [1, 0, 0],
    [1, 0, 1],
    [1, 1, -1],
    [1, 1, 0],
    [1, 1, 1],
];

/// Union-find over at most [`MAX_CELLS`] voxels: `parent[i] >= 0` links to a parent, a negative
/// value marks a root and holds minus the component's size.
struct Components<'a> {
    parent: &'a mut [i16],
}

impl Components<'_> {
    /// The root of `i`, halving the path. Each step moves up the tree, so at most `len` steps.
    fn find(&mut self, mut i: usize) -> usize {
        for _ in 0..self.parent.len() {
            let Ok(p) = usize::try_from(self.parent[i]) else {
                return i;
            };
            if let Ok(gp) = usize::try_from(self.parent[p]) {
                self.parent[i] = gp as i16;
            }
            i = p;
        }
        i
    }
    /// The root of `i` without changing the tree.
    fn root(&self, mut i: usize) -> usize {
        for _ in 0..self.parent.len() {
            match usize::try_from(self.parent[i]) {
                Ok(p) => i = p,
                Err(_) => return i,
            }
        }
        i
    }
    /// Points every voxel straight at its root, so that [`Components::root`] takes one step.
    fn flatten(&mut self) {
        for i in 0..self.parent.len() {
            let r = self.find(i);
            if r != i {
                self.parent[i] = r as i16;
            }
        }
    }
    fn size(&self, root: usize) -> u32 {
        u32::from(self.parent[root].unsigned_abs())
    }
    /// Union by size.
    fn union(&mut self, a: usize, b: usize) {
        let (mut ra, mut rb) = (self.find(a), self.find(b));
        if ra == rb {
            return;
        }
        if self.size(ra) < self.size(rb) {
            core::mem::swap(&mut ra, &mut rb);
        }
        self.parent[ra] = self.parent[ra].saturating_add(self.parent[rb]);
        self.parent[rb] = ra as i16;
    }
}

#[cfg(test)]
fn lookup(cells: &[Voxel], key: [i16; 3]) -> Option<usize> {
    cells.binary_search_by_key(&key, |c| c.key()).ok()
}

#[cfg(test)]
fn neighbour(key: [i16; 3], d: [i16; 3]) -> Option<[i16; 3]> {
    Some([
        key[0].checked_add(d[0])?,
        key[1].checked_add(d[1])?,
        key[2].checked_add(d[2])?,
    ])
}

/// Forward-neighbour rows `(di, dj)`: with `(0, 0)` for `k + 1` these cover the forward half of
/// the 26-neighbourhood (the tests' `FORWARD`).
const ROWS: [[i16; 2]; 4] = [[0, 1], [1, -1], [1, 0], [1, 1]];

/// The (x, y) part of [`crate::voxel::order_key`]: the rows of the key-sorted cells, in
/// ascending order.
#[inline(always)]
fn row_key(x: i16, y: i16) -> u32 {
    (u32::from((x as u16) ^ 0x8000) << 16) | u32::from((y as u16) ^ 0x8000)
}

/// Calls `f(i, j)` for every pair of 26-neighbours `i < j`-in-key-order, each pair once, in one
/// sweep: as the voxels are visited in key order, the keys sought in each neighbouring row grow
/// monotonically, so one pointer per row suffices (O(n) for the whole cloud, no searches).
fn for_each_neighbour_pair(cells: &[Voxel], mut f: impl FnMut(usize, usize)) {
    let n = cells.len();
    let mut ptr = [0usize; ROWS.len()];
    for i in 0..n {
        let [a, b, c] = cells[i].key();
        // Same row, next k: the next cell if it is adjacent.
        if i + 1 < n
            && c.checked_add(1)
                .is_some_and(|c1| cells[i + 1].key() == [a, b, c1])
        {
            f(i, i + 1);
        }
        for (r, [di, dj]) in ROWS.iter().enumerate() {
            let (Some(ra), Some(rb)) = (a.checked_add(*di), b.checked_add(*dj)) else {
                continue;
            };
            // Row (ra, rb), z from c - 1 to c + 1. Rows compare as one packed u32 and z on
            // its own: 64-bit keys cost twice the instructions on the M4F.
            let row = row_key(ra, rb);
            let (z_lo, z_hi) = (c.saturating_sub(1), c.saturating_add(1));
            while ptr[r] < n {
                let [x, y, z] = cells[ptr[r]].key();
                let at = row_key(x, y);
                if at > row || (at == row && z >= z_lo) {
                    break;
                }
                ptr[r] += 1;
            }
            let mut q = ptr[r];
            while q < n {
                let [x, y, z] = cells[q].key();
                if row_key(x, y) != row || z > z_hi {
                    break;
                }
                if q != i {
                    f(i, q);
                }
                q += 1;
            }
        }
    }
}

/// A set of voxel indices below [`MAX_CELLS`], one bit each.
type Bits = [u32; MAX_CELLS / 32];

fn is_set(bits: &Bits, i: usize) -> bool {
    bits[i / 32] & (1 << (i % 32)) != 0
}

/// The core voxels of `cells` (at least [`CORE_NEIGHBOURS`] occupied 26-neighbours), as a bit
/// set. Never inlined, so that its 4 KiB of neighbour counts are off the stack before
/// [`split_occluders`] allocates its 8 KiB union-find array.
#[inline(never)]
fn core_voxels(cells: &[Voxel]) -> Bits {
    let n = cells.len().min(MAX_CELLS);
    let cells = &cells[..n];
    // Occupied neighbours of every voxel (saturating at 255; 26 at most).
    let mut count = [0u8; MAX_CELLS];
    for_each_neighbour_pair(cells, |i, j| {
        count[i] = count[i].saturating_add(1);
        count[j] = count[j].saturating_add(1);
    });
    let mut bits = [0u32; MAX_CELLS / 32];
    for (i, c) in count[..n].iter().enumerate() {
        if u32::from(*c) >= CORE_NEIGHBOURS {
            bits[i / 32] |= 1 << (i % 32);
        }
    }
    bits
}

/// The TLS plane of one component, if it spreads enough to be a face: a strip (one lip on
/// its own) does not define a plane to be in front of.
fn component_plane(cells: &[Voxel], cc: &Components<'_>, root: usize) -> Option<plane::PlaneFit> {
    let pts = (0..cells.len())
        .filter(|&i| cc.root(i) == root)
        .map(|i| cells[i].centroid_mm());
    let fit = plane::fit_tls(pts).ok()?;
    (fit.eigenvalues_mm2[1] >= MIN_FACE_SPREAD_MM2).then_some(fit)
}

/// When the largest component (in voxels) is background, the face: a component of at least
/// [`BACKGROUND_FACE_SHARE`] of its voxels whose centroid lies more than
/// [`crate::skin::BACKGROUND_BEHIND_MM`] in front of the largest one's and which holds more
/// points. Far from the camera a voxel holds one pixel, on the face several (a 2 mm voxel at
/// 1 m holds about one D405 pixel, at 300 mm about ten): a mask that leaks to a wall puts as
/// many voxels on the wall as on the face or more, at 2 and 3 mm, and the face was then
/// dropped as an occluder in front of the wall. A spoon or the cavity lies within 60 mm of the
/// face, so this never looks at them.
///
/// Bounded: at most [`HIDDEN_CANDIDATES`] candidates, one pass over the cloud each, and one
/// for the largest component's points; none unless a component's root voxel lies half that
/// distance in front of the largest one's.
fn background_behind(cells: &[Voxel], cc: &Components<'_>, largest: usize) -> Option<usize> {
    let n = cells.len();
    let min_size =
        ((BACKGROUND_FACE_SHARE * cc.size(largest) as f32) as u32).max(MIN_OCCLUDER_VOXELS);
    // Depths relative to one of the largest component's voxels (f32 sums of raw depths of a
    // few thousand voxels at 1 m would lose the millimetres).
    let z0 = cells[largest].centroid_mm()[2];
    let depth_and_points = |r: usize| {
        let (mut dz, mut k, mut points) = (0.0f32, 0u32, 0u32);
        for c in cells.iter().enumerate().filter(|(i, _)| cc.root(*i) == r) {
            dz += c.1.centroid_mm()[2] - z0;
            k += 1;
            points += u32::from(c.1.count());
        }
        (dz / k.max(1) as f32, points)
    };
    let mut largest_depth_points = None;
    let mut best: Option<(usize, u32)> = None;
    let mut examined = 0;
    for r in 0..n {
        if r == largest || cc.parent[r] >= 0 || cc.size(r) < min_size {
            continue;
        }
        // A quick look first, at the two roots' own voxels (each lies within its component's
        // depth, a face's 30-60 mm deep): a spoon or the cavity costs no pass.
        if cells[r].centroid_mm()[2] - z0 > -0.5 * crate::skin::BACKGROUND_BEHIND_MM {
            continue;
        }
        if examined == HIDDEN_CANDIDATES {
            break;
        }
        examined += 1;
        let (dz, points) = depth_and_points(r);
        let (largest_dz, largest_points) =
            *largest_depth_points.get_or_insert_with(|| depth_and_points(largest));
        let in_front = largest_dz - dz > crate::skin::BACKGROUND_BEHIND_MM;
        if in_front && points > largest_points && best.is_none_or(|b| points > b.1) {
            best = Some((r, points));
        }
    }
    best.map(|b| b.0)
}

/// When the largest component is an occluder in front of the face, the face (its root, and
/// its centroid relative to the largest one's, mm): the largest
/// component of at least [`HIDDEN_FACE_SHARE`] of the largest one's voxels whose centroid
/// lies [`MIN_FRONT_MM`] behind its plane and which it does not surround. The oral cavity,
/// seen through an opening, also lies behind the lips, but it is smaller (at most 30 % of
/// the lips' voxels on the synthetic sets, against 40-99 % for lips behind a spoon) and the
/// lips surround it: lip voxels in all eight octants around its centroid, which lies near the
/// lips' own centroid (within [`ENCLOSED_OFFSET`] of their RMS radius).
///
/// Bounded: at most [`HIDDEN_CANDIDATES`] candidates, two passes over the cloud each.
fn hidden_face(
    cells: &[Voxel],
    cc: &Components<'_>,
    largest: usize,
    largest_fit: &plane::PlaneFit,
) -> Option<(usize, [f32; 3])> {
    let n = cells.len();
    let front = largest_fit.plane;
    let axes = [largest_fit.axes[2], largest_fit.axes[1]];
    let in_plane = |v: [f32; 3]| (dot(v, axes[0]), dot(v, axes[1]));
    let rms_radius_mm =
        crate::math::sqrt(largest_fit.eigenvalues_mm2[1] + largest_fit.eigenvalues_mm2[2]);
    let min_size = (HIDDEN_FACE_SHARE * cc.size(largest) as f32) as u32;
    let mut best: Option<(usize, [f32; 3])> = None;
    let mut examined = 0;
    for r in 0..n {
        if r == largest || cc.parent[r] >= 0 || cc.size(r) < min_size.max(MIN_OCCLUDER_VOXELS) {
            continue;
        }
        if examined == HIDDEN_CANDIDATES {
            break;
        }
        examined += 1;
        // Relative to the largest component's centroid: f32 sums of raw camera coordinates
        // (200-350 mm) would lose the millimetres.
        let (mut sum, mut k) = ([0.0f32; 3], 0u32);
        for c in cells.iter().enumerate().filter(|(i, _)| cc.root(*i) == r) {
            sum = add(sum, sub(c.1.centroid_mm(), front.point_mm));
            k += 1;
        }
        let offset = scale(sum, 1.0 / k.max(1) as f32);
        // Behind, but not so far behind as background is.
        let behind_mm = -dot(offset, front.normal);
        if !(behind_mm > MIN_FRONT_MM && behind_mm < crate::skin::BACKGROUND_BEHIND_MM) {
            continue;
        }
        let mut octants = 0u8;
        for c in cells
            .iter()
            .enumerate()
            .filter(|(i, _)| cc.root(*i) == largest)
        {
            let (x, y) = in_plane(sub(sub(c.1.centroid_mm(), front.point_mm), offset));
            let o = usize::from(x < 0.0) * 4
                + usize::from(y < 0.0) * 2
                + usize::from(libm::fabsf(x) < libm::fabsf(y));
            octants |= 1 << o;
        }
        let (ox, oy) = in_plane(offset);
        let surrounded =
            octants == 0xff && crate::math::hypot(ox, oy) < ENCLOSED_OFFSET * rms_radius_mm;
        if !surrounded && best.is_none_or(|b| cc.size(r) > cc.size(b.0)) {
            best = Some((r, offset));
        }
    }
    best
}

/// Moves the cells `far` holds for to the end of `cells`, keeping the others' order, and
/// returns how many others there are.
pub(crate) fn move_to_end(cells: &mut [Voxel], far: impl Fn(&Voxel) -> bool) -> usize {
    let mut w = 0;
    for i in 0..cells.len() {
        if !far(&cells[i]) {
            cells.swap(w, i);
            w += 1;
        }
    }
    w
}

/// Moves occluder voxels to the end of `cells` and returns how many voxels remain in front of
/// them (the face and everything behind it). `cells` must be sorted by key (as
/// [`crate::voxel::VoxelGrid::finalize`] leaves them, with down-sampling on); with down-sampling
/// off (`voxel_on == false`) or more than [`MAX_CELLS`] voxels nothing changes.
// Never inlined, nor are the two steps it calls: their 4.1 and 8.6 KiB frames must be gone
// before the estimate's own deep frames start (inlined into `Estimator::finish`, the two add
// up and overflow a 32 KiB MCU stack), and must not be live at the same time.
#[inline(never)]
pub(crate) fn drop_occluders(cells: &mut [Voxel], voxel_on: bool) -> usize {
    let n = cells.len();
    if !voxel_on || n == 0 || n > MAX_CELLS {
        return n;
    }
    // One bit set serves twice: the core voxels while the components are built, then the
    // occluder voxels. The neighbour counts behind it and the union-find array live in two
    // frames, one after the other.
    let mut bits = core_voxels(cells);
    split_occluders(cells, &mut bits)
}

/// [`drop_occluders`] once the core voxels are known (`bits`, which it then reuses).
#[inline(never)]
fn split_occluders(cells: &mut [Voxel], bits: &mut Bits) -> usize {
    let n = cells.len();
    let core = |i: usize| is_set(bits, i);
    let mut parent = [-1i16; MAX_CELLS];
    let mut cc = Components {
        parent: &mut parent[..n],
    };
    for_each_neighbour_pair(cells, |i, j| match (core(i), core(j)) {
        (true, true) => cc.union(i, j),
        // A non-core voxel (an edge, a corner, a flying pixel) joins one core neighbour's
        // component while it is alone, so it never links two.
        (false, true) | (true, false) => {
            let nc = if core(i) { j } else { i };
            if cc.parent[nc] == -1 {
                cc.union(nc, if nc == i { j } else { i });
            }
        }
        (false, false) => {}
    });
    cc.flatten();
    let Some(largest) = (0..n)
        .filter(|&i| cc.parent[i] < 0)
        .max_by_key(|&r| (cc.size(r), core::cmp::Reverse(r)))
    else {
        return n;
    };
    // Background in the mask (a leak to the wall, one voxel per pixel there) can outnumber
    // the face in voxels, not in points: then the face is the component in front.
    let largest = background_behind(cells, &cc, largest).unwrap_or(largest);
    // The face component's plane: an occluder lies well in front of it (the two lips of an
    // open mouth, which may come apart at thin corners, lie in about one plane).
    let Some(largest_fit) = component_plane(cells, &cc, largest) else {
        return n;
    };
    // A spoon can hide so much of the mouth that it is the largest component: the face is
    // then a large component behind it that it does not surround.
    // A face that is only a strip (one lip beside the spoon) gets the occluder's orientation
    // through its own centroid.
    let (face, face_plane) = match hidden_face(cells, &cc, largest, &largest_fit) {
        Some((face, offset)) => match component_plane(cells, &cc, face) {
            Some(fit) => (face, fit.plane),
            None => (
                face,
                plane::Plane {
                    point_mm: add(largest_fit.plane.point_mm, offset),
                    normal: largest_fit.plane.normal,
                },
            ),
        },
        None => (largest, largest_fit.plane),
    };
    let min_size = MIN_OCCLUDER_VOXELS.max(cc.size(face) / 8);
    // Candidate components: (root, sum of offsets in front of the face plane, mm).
    let mut cand = [(usize::MAX, 0.0f32); MAX_CANDIDATES];
    let mut n_cand = 0;
    for r in 0..n {
        if n_cand < MAX_CANDIDATES && r != face && cc.parent[r] < 0 && cc.size(r) >= min_size {
            cand[n_cand] = (r, 0.0);
            n_cand += 1;
        }
    }
    if n_cand == 0 {
        return n;
    }
    let cand = &mut cand[..n_cand];
    for i in 0..n {
        let r = cc.root(i);
        if let Some(c) = cand.iter_mut().find(|c| c.0 == r) {
            c.1 += face_plane.signed_distance_mm(cells[i].centroid_mm());
        }
    }
    // Occluder voxels as a bit set (indices as they are now), then a partition that keeps the
    // order of the remaining voxels.
    bits.fill(0);
    let occluder = bits;
    let mut any = false;
    for i in 0..n {
        let r = cc.root(i);
        if cand
            .iter()
            .any(|c| c.0 == r && c.1 / cc.size(r) as f32 > MIN_FRONT_MM)
        {
            occluder[i / 32] |= 1 << (i % 32);
            any = true;
        }
    }
    if !any {
        return n;
    }
    let mut w = 0;
    for i in 0..n {
        if !is_set(occluder, i) {
            cells.swap(w, i);
            let bw = is_set(occluder, w);
            // Swap the two bits as the cells were swapped.
            if bw {
                occluder[i / 32] |= 1 << (i % 32);
            } else {
                occluder[i / 32] &= !(1 << (i % 32));
            }
            occluder[w / 32] &= !(1 << (w % 32));
            w += 1;
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::voxel::{Anchor, VoxelGrid};

    fn grid_of(points: impl Iterator<Item = [f32; 3]>) -> VoxelGrid<std::vec::Vec<Voxel>> {
        let mut g = VoxelGrid::from_storage(std::vec![Voxel::EMPTY; 8192]);
        g.reset(1.0, Anchor::World).unwrap();
        for p in points {
            g.push(p);
        }
        g
    }

    #[test]
    fn a_plate_in_front_of_a_larger_plate_is_dropped() {
        // Face: 40 x 40 mm at z = 300; "spoon": 15 x 15 mm at z = 290, in front of one corner.
        let face = (0..1600).map(|i| [(i % 40) as f32 + 0.5, (i / 40) as f32 + 0.5, 300.5]);
        let spoon = (0..225).map(|i| [(i % 15) as f32 + 0.5, (i / 15) as f32 + 0.5, 290.5]);
        let mut g = grid_of(face.chain(spoon));
        let cells = g.finalize().to_vec();
        let mut cells = cells;
        let kept = drop_occluders(&mut cells, true);
        assert_eq!(kept, 1600);
        assert!(cells[..kept].iter().all(|c| c.centroid_mm()[2] > 299.0));
        assert!(cells[kept..].iter().all(|c| c.centroid_mm()[2] < 291.0));
    }

    #[test]
    fn a_spoon_larger_than_the_lips_it_hides_is_dropped() {
        // One lip left beside the spoon: a 40 x 12 mm strip, 10 mm behind a 30 x 30 mm spoon
        // that is the largest component and does not surround it.
        let lip = (0..480).map(|i| [(i % 40) as f32 + 0.5, (i / 40) as f32 + 0.5, 300.5]);
        let spoon = (0..900).map(|i| [(i % 30) as f32 + 5.5, (i / 30) as f32 + 14.5, 290.5]);
        let mut cells = grid_of(lip.chain(spoon)).finalize().to_vec();
        let kept = drop_occluders(&mut cells, true);
        assert_eq!(kept, 480);
        assert!(cells[..kept].iter().all(|c| c.centroid_mm()[2] > 299.0));
    }

    #[test]
    fn a_large_cavity_seen_through_the_lips_stays() {
        // A 40 x 40 mm lip ring around a 24 x 24 mm opening, and the cavity 20 mm behind it
        // filling the opening: more than a third of the ring's voxels, but surrounded by it.
        let ring = (0..1600)
            .map(|i| (i % 40, i / 40))
            .filter(|&(x, y)| !((8..32).contains(&x) && (8..32).contains(&y)))
            .map(|(x, y)| [x as f32 + 0.5, y as f32 + 0.5, 300.5]);
        let cavity = (0..576).map(|i| [(i % 24) as f32 + 8.5, (i / 24) as f32 + 8.5, 320.5]);
        let mut cells = grid_of(ring.chain(cavity)).finalize().to_vec();
        assert_eq!(drop_occluders(&mut cells, true), 1600);
    }

    /// `w x h` voxels of 1 mm from `[x0, x0, z]` on, nine points in each (a near surface: a
    /// voxel holds several pixels).
    fn dense_patch(w: u32, h: u32, x0: f32, z: f32) -> impl Iterator<Item = [f32; 3]> {
        (0..w * h * 9).map(move |i| {
            let k = i / 9;
            let d = (i % 9) as f32 * 0.1;
            [(k % w) as f32 + x0 + d, (k / w) as f32 + x0 + d, z + d]
        })
    }

    #[test]
    fn a_face_in_front_of_background_with_more_voxels_stays() {
        // A leak to a wall: the face 30 x 20 mm at 300 mm, nine points per voxel; the wall 700
        // mm behind, 60 x 40 mm of one point per voxel (more voxels, fewer points). Without
        // the point count the wall was the face and the face an occluder in front of it.
        let face = dense_patch(30, 20, 0.1, 300.1);
        let wall = (0..2400).map(|i| [(i % 60) as f32 + 0.5, (i / 60) as f32 + 30.5, 1000.5]);
        let mut cells = grid_of(face.chain(wall)).finalize().to_vec();
        assert_eq!(cells.len(), 3000);
        assert_eq!(drop_occluders(&mut cells, true), 3000);
        // A plate 10 mm in front of a larger one is still an occluder even with more points
        // per voxel: only background far behind gives way.
        let face = (0..1600).map(|i| [(i % 40) as f32 + 0.5, (i / 40) as f32 + 0.5, 300.5]);
        let spoon = dense_patch(15, 15, 0.1, 290.1);
        let mut cells = grid_of(face.chain(spoon)).finalize().to_vec();
        assert_eq!(drop_occluders(&mut cells, true), 1600);
    }

    #[test]
    fn a_cavity_behind_the_face_stays() {
        let face = (0..1600).map(|i| [(i % 40) as f32 + 0.5, (i / 40) as f32 + 0.5, 300.5]);
        let cavity = (0..225).map(|i| [(i % 15) as f32 + 10.5, (i / 15) as f32 + 10.5, 320.5]);
        let mut cells = grid_of(face.chain(cavity)).finalize().to_vec();
        assert_eq!(drop_occluders(&mut cells, true), 1825);
    }

    #[test]
    fn the_sweep_finds_the_same_pairs_as_binary_searches() {
        // A scattered cloud: random-ish voxels in a 12^3 box (deterministic LCG).
        let mut x = 12345u32;
        let mut pts = std::vec::Vec::new();
        for _ in 0..600 {
            let mut r = || {
                x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (x >> 16) as f32 / 65536.0 * 12.0
            };
            pts.push([r(), r() - 6.0, r() + 300.0]);
        }
        let cells = grid_of(pts.into_iter()).finalize().to_vec();
        let mut swept = std::vec::Vec::new();
        for_each_neighbour_pair(&cells, |i, j| swept.push((i.min(j), i.max(j))));
        let mut searched = std::vec::Vec::new();
        for i in 0..cells.len() {
            for d in FORWARD {
                if let Some(j) = neighbour(cells[i].key(), d).and_then(|k| lookup(&cells, k)) {
                    searched.push((i.min(j), i.max(j)));
                }
            }
        }
        swept.sort_unstable();
        searched.sort_unstable();
        assert!(!searched.is_empty());
        assert_eq!(swept, searched);
    }

    #[test]
    fn off_and_oversized_clouds_are_left_alone() {
        let mut cells = grid_of((0..100).map(|i| [i as f32, 0.0, 300.0]))
            .finalize()
            .to_vec();
        assert_eq!(drop_occluders(&mut cells, false), 100);
        assert_eq!(drop_occluders(&mut [], true), 0);
    }
}
