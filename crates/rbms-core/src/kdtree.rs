//! A static kd-tree over weighted coordinates with nearest-neighbour queries
//! under the L1 distance and point removal, the hot loop of MFMC.
//!
//! The tree is built once per dataset; removal state (which points are used,
//! how many live points each subtree holds) is kept in a separate
//! [`Removals`] so that several estimates can run at once over one tree and
//! the tree itself never changes. A `Removals` logs its removals, so
//! [`KdTree::reset`] makes it fresh again in time proportional to the
//! removals rather than to the tree, and one state serves many estimates. Ties in distance are broken toward the
//! lowest point id, which makes the result identical to a brute-force scan
//! ([`brute_force_nearest`]), the test oracle.

/// Points per leaf: small enough that leaf scans are cheap, large enough to
/// keep the tree shallow.
const LEAF: usize = 12;

#[derive(Clone, Debug)]
struct Node {
    /// Range of this node's points in the reordered arrays.
    start: u32,
    end: u32,
    /// Children (0 for leaves; the root is never a child).
    left: u32,
    right: u32,
    parent: u32,
}

/// Points of `k` coordinates in leaves of at most 12, each split at the
/// median of its box's widest dimension. Immutable once built: queries and
/// removals go through a [`Removals`] of the caller's.
#[derive(Clone, Debug)]
pub struct KdTree {
    k: usize,
    /// Point coordinates, reordered so every node's points are contiguous.
    coords: Vec<f64>,
    /// The caller's id of each reordered point.
    ids: Vec<u32>,
    /// Per node: bounding box, `k` minima then `k` maxima.
    bbox: Vec<f64>,
    nodes: Vec<Node>,
    /// Per reordered point: the leaf that holds it.
    leaf_of: Vec<u32>,
}

/// Mutable removal state over one [`KdTree`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Removals {
    used: Vec<bool>,
    alive: Vec<u32>,
    /// Positions removed since the state was fresh (the undo log of
    /// [`KdTree::reset`]); a position restored since may still be listed.
    removed: Vec<u32>,
}

impl KdTree {
    /// Build over `points` (row-major, `k` coordinates each) with ids
    /// `ids[i]` (the caller's index of point `i`).
    pub fn build(k: usize, points: &[f64], ids: &[u32]) -> Self {
        assert!(k >= 1 && points.len() == k * ids.len());
        let n = ids.len();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut tree = KdTree {
            k,
            coords: Vec::with_capacity(points.len()),
            ids: Vec::with_capacity(n),
            bbox: Vec::new(),
            nodes: Vec::new(),
            leaf_of: vec![0; n],
        };
        if n > 0 {
            tree.split(points, &mut order, 0, u32::MAX);
            for &i in &order {
                tree.coords
                    .extend_from_slice(&points[i as usize * k..(i as usize + 1) * k]);
                tree.ids.push(ids[i as usize]);
            }
        }
        tree
    }

    /// Recursively create the node for `order[start..start + len]`.
    fn split(&mut self, points: &[f64], order: &mut [u32], start: usize, parent: u32) -> u32 {
        let k = self.k;
        let me = self.nodes.len() as u32;
        let mut lo = vec![f64::INFINITY; k];
        let mut hi = vec![f64::NEG_INFINITY; k];
        for &i in order.iter() {
            for d in 0..k {
                let v = points[i as usize * k + d];
                lo[d] = lo[d].min(v);
                hi[d] = hi[d].max(v);
            }
        }
        self.bbox.extend_from_slice(&lo);
        self.bbox.extend_from_slice(&hi);
        self.nodes.push(Node {
            start: start as u32,
            end: (start + order.len()) as u32,
            left: 0,
            right: 0,
            parent,
        });
        if order.len() <= LEAF {
            for j in start..start + order.len() {
                self.leaf_of[j] = me;
            }
            return me;
        }
        let d = (0..k)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap_or(0);
        let mid = order.len() / 2;
        order.select_nth_unstable_by(mid, |&a, &b| {
            points[a as usize * k + d]
                .total_cmp(&points[b as usize * k + d])
                .then(a.cmp(&b))
        });
        let (l, r) = order.split_at_mut(mid);
        let left = self.split(points, l, start, me);
        let right = self.split(points, r, start + mid, me);
        self.nodes[me as usize].left = left;
        self.nodes[me as usize].right = right;
        me
    }

    /// Points the tree was built over; removals do not change it.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether it was built over no points (then every query is `None`).
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Fresh removal state with every point alive.
    pub fn removals(&self) -> Removals {
        Removals {
            used: vec![false; self.len()],
            alive: self.nodes.iter().map(|n| n.end - n.start).collect(),
            removed: Vec::new(),
        }
    }

    /// Restore every point removed from `rm`, leaving it equal to a fresh
    /// [`KdTree::removals`] (it must come from this tree).
    pub fn reset(&self, rm: &mut Removals) {
        let mut log = std::mem::take(&mut rm.removed);
        for &p in &log {
            if rm.used[p as usize] {
                self.restore(p as usize, rm);
            }
        }
        log.clear();
        rm.removed = log;
    }

    /// The nearest live point to `q`: `(position, id, distance)`, or `None`
    /// if every point is removed. Ties go to the lowest id.
    pub fn nearest(&self, q: &[f64], rm: &Removals) -> Option<(usize, u32, f64)> {
        self.nearest_live(q, rm, |_| false)
    }

    /// [`KdTree::nearest`] among the live points that `absent` (by
    /// position) does not exclude: how a bootstrap resample leaves out the
    /// transitions it did not draw without removing them first. Subtree
    /// counts still include absent points, which only weakens pruning.
    pub fn nearest_live(
        &self,
        q: &[f64],
        rm: &Removals,
        absent: impl Fn(usize) -> bool + Copy,
    ) -> Option<(usize, u32, f64)> {
        if self.is_empty() || rm.alive[0] == 0 {
            return None;
        }
        let mut best = (f64::INFINITY, u32::MAX, usize::MAX);
        self.search(0, q, rm, absent, &mut best);
        (best.2 != usize::MAX).then_some((best.2, best.1, best.0))
    }

    /// Lower bound of the L1 distance from `q` to node `n`'s box. Each term
    /// is a rounded difference that is never larger than the rounded
    /// difference to any point in the box, so the bound never exceeds a
    /// computed distance.
    #[inline]
    fn bound(&self, n: usize, q: &[f64]) -> f64 {
        let k = self.k;
        let b = &self.bbox[n * 2 * k..(n + 1) * 2 * k];
        let mut s = 0.0;
        for d in 0..k {
            let (lo, hi) = (b[d], b[k + d]);
            s += if q[d] < lo {
                lo - q[d]
            } else if q[d] > hi {
                q[d] - hi
            } else {
                0.0
            };
        }
        s
    }

    fn search(
        &self,
        n: usize,
        q: &[f64],
        rm: &Removals,
        absent: impl Fn(usize) -> bool + Copy,
        best: &mut (f64, u32, usize),
    ) {
        let node = &self.nodes[n];
        if node.left == 0 {
            let k = self.k;
            for j in node.start as usize..node.end as usize {
                if rm.used[j] || absent(j) {
                    continue;
                }
                let d = l1(q, &self.coords[j * k..(j + 1) * k]);
                let id = self.ids[j];
                if d < best.0 || (d == best.0 && id < best.1) {
                    *best = (d, id, j);
                }
            }
            return;
        }
        let (l, r) = (node.left as usize, node.right as usize);
        let (bl, br) = (self.bound(l, q), self.bound(r, q));
        let (first, bf, second, bs) = if bl <= br {
            (l, bl, r, br)
        } else {
            (r, br, l, bl)
        };
        // `<=` keeps tied subtrees in play: they may hold a lower id.
        if rm.alive[first] > 0 && bf <= best.0 {
            self.search(first, q, rm, absent, best);
        }
        if rm.alive[second] > 0 && bs <= best.0 {
            self.search(second, q, rm, absent, best);
        }
    }

    /// Remove the point at `position` (as returned by [`KdTree::nearest`]).
    pub fn remove(&self, position: usize, rm: &mut Removals) {
        debug_assert!(!rm.used[position]);
        rm.used[position] = true;
        rm.removed.push(position as u32);
        let mut n = self.leaf_of[position];
        while n != u32::MAX {
            rm.alive[n as usize] -= 1;
            n = self.nodes[n as usize].parent;
        }
    }

    /// Put a removed point back.
    pub fn restore(&self, position: usize, rm: &mut Removals) {
        debug_assert!(rm.used[position]);
        rm.used[position] = false;
        let mut n = self.leaf_of[position];
        while n != u32::MAX {
            rm.alive[n as usize] += 1;
            n = self.nodes[n as usize].parent;
        }
    }

    /// The id at a position.
    pub fn id(&self, position: usize) -> u32 {
        self.ids[position]
    }
}

/// L1 distance, summed in coordinate order (the same order everywhere, so
/// the tree and the brute-force oracle compute bit-identical distances).
#[inline]
pub fn l1(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += (x - y).abs();
    }
    s
}

/// The oracle: nearest point among `points` (row-major, `k` each, with
/// `ids`) not in `used`, by a linear scan; ties to the lowest id.
pub fn brute_force_nearest(
    k: usize,
    points: &[f64],
    ids: &[u32],
    used: &[bool],
    q: &[f64],
) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for i in 0..ids.len() {
        if used[i] {
            continue;
        }
        let d = l1(q, &points[i * k..(i + 1) * k]);
        best = match best {
            Some((b, bd)) if bd < d || (bd == d && ids[b] < ids[i]) => Some((b, bd)),
            _ => Some((i, d)),
        };
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Repeated nearest-with-removal agrees with the brute-force scan,
        /// including on heavily duplicated points (exact ties).
        #[test]
        fn matches_brute_force(
            k in 1usize..4,
            raw in prop::collection::vec(-3i32..3, 3..400),
            queries in prop::collection::vec(-4i32..4, 4..40),
        ) {
            let n = raw.len() / k;
            prop_assume!(n >= 1);
            let points: Vec<f64> = raw[..n * k].iter().map(|&v| v as f64 * 0.5).collect();
            let ids: Vec<u32> = (0..n as u32).map(|i| (i * 7919) % 100_003).collect();
            let tree = KdTree::build(k, &points, &ids);
            let mut rm = tree.removals();
            let mut used = vec![false; n];
            for qs in queries.chunks(k) {
                if qs.len() < k { break; }
                let q: Vec<f64> = qs.iter().map(|&v| v as f64 * 0.37).collect();
                let fast = tree.nearest(&q, &rm);
                let slow = brute_force_nearest(k, &points, &ids, &used, &q);
                match (fast, slow) {
                    (None, None) => {}
                    (Some((pos, id, d)), Some((i, bd))) => {
                        prop_assert_eq!(id, ids[i]);
                        prop_assert_eq!(d, bd);
                        tree.remove(pos, &mut rm);
                        used[i] = true;
                    }
                    other => prop_assert!(false, "mismatch {:?}", other),
                }
            }
            // The undo log restores exactly what was removed.
            tree.reset(&mut rm);
            prop_assert_eq!(rm, tree.removals());
        }
    }

    #[test]
    fn removal_and_restore() {
        let points = [0.0, 1.0, 2.0, 3.0];
        let tree = KdTree::build(1, &points, &[0, 1, 2, 3]);
        let mut rm = tree.removals();
        let (p, id, _) = tree.nearest(&[1.1], &rm).unwrap();
        assert_eq!(id, 1);
        tree.remove(p, &mut rm);
        assert_eq!(tree.nearest(&[1.1], &rm).unwrap().1, 2);
        tree.restore(p, &mut rm);
        assert_eq!(tree.nearest(&[1.1], &rm).unwrap().1, 1);
        let mut all = tree.removals();
        for _ in 0..4 {
            let (p, _, _) = tree.nearest(&[0.0], &all).unwrap();
            tree.remove(p, &mut all);
        }
        assert!(tree.nearest(&[0.0], &all).is_none());
        // Reset undoes removals, including after a restore in between.
        let mut rm = tree.removals();
        let mut last = 0;
        for q in [0.0, 3.0, 1.0] {
            (last, _, _) = tree.nearest(&[q], &rm).unwrap();
            tree.remove(last, &mut rm);
        }
        tree.restore(last, &mut rm);
        tree.remove(last, &mut rm);
        tree.reset(&mut rm);
        assert_eq!(rm, tree.removals());
        assert!(KdTree::build(2, &[], &[])
            .nearest(&[0.0, 0.0], &tree.removals())
            .is_none());
    }
}
