//! A static kd-tree over weighted coordinates with nearest-neighbour queries
//! under the L1 distance and point removal, the hot loop of MFMC.
//!
//! A coordinate may be periodic (an angle): its difference is then the
//! shorter way round the circle, `min(|x - y|, P - |x - y|)` for period `P`
//! ([`periodic_l1`]). The tree is the same; only the distance and the
//! pruning bound change, and a tree with no periodic coordinate runs the
//! plain L1 code (the choice is made once per query, not per coordinate).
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
    /// Per coordinate, its period (`INFINITY` on a line).
    periods: Vec<f64>,
    /// Whether any period is finite (else queries take the plain L1 path).
    periodic: bool,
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
    /// `ids[i]` (the caller's index of point `i`), every coordinate on a
    /// line.
    pub fn build(k: usize, points: &[f64], ids: &[u32]) -> Self {
        Self::build_periodic(k, points, ids, &vec![f64::INFINITY; k])
    }

    /// [`KdTree::build`] with coordinate `d` periodic of period
    /// `periods[d]` (finite and positive; `INFINITY` for a line). The
    /// caller keeps every point's and every query's periodic coordinates
    /// within one window `[c, c + P)` per coordinate (wraps them there), so
    /// that `|x - y| < P` and the bounding boxes are arcs that do not wrap.
    pub fn build_periodic(k: usize, points: &[f64], ids: &[u32], periods: &[f64]) -> Self {
        assert!(k >= 1 && points.len() == k * ids.len() && periods.len() == k);
        assert!(periods.iter().all(|&p| p > 0.0), "periods must be positive");
        let n = ids.len();
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut tree = KdTree {
            k,
            coords: Vec::with_capacity(points.len()),
            ids: Vec::with_capacity(n),
            bbox: Vec::new(),
            nodes: Vec::new(),
            leaf_of: vec![0; n],
            periods: periods.to_vec(),
            periodic: periods.iter().any(|p| p.is_finite()),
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
        // The common dimensions as compile-time constants, so the distance
        // and bound loops unroll; the same operations in the same order.
        macro_rules! search {
            ($k:literal) => {
                if self.periodic {
                    self.search::<true, $k>(0, q, rm, absent, &mut best)
                } else {
                    self.search::<false, $k>(0, q, rm, absent, &mut best)
                }
            };
        }
        match self.k {
            1 => search!(1),
            2 => search!(2),
            3 => search!(3),
            4 => search!(4),
            _ => search!(0),
        }
        (best.2 != usize::MAX).then_some((best.2, best.1, best.0))
    }

    /// Lower bound of the L1 distance from `q` to node `n`'s box. Each term
    /// is a rounded difference that is never larger than the rounded
    /// difference to any point in the box, so the bound never exceeds a
    /// computed distance.
    ///
    /// With `PERIODIC`, a coordinate outside its box is near the box's
    /// nearer end one way and its farther end the other way round:
    /// [`arc_gap`] of the two rounded differences, each monotone in the
    /// point's position, so again no point of the box computes a smaller
    /// term. On a line (`P` infinite) that term is the plain one, bit for
    /// bit.
    #[inline]
    fn bound<const PERIODIC: bool, const K: usize>(&self, n: usize, q: &[f64]) -> f64 {
        let k = self.dims::<K>();
        let b = &self.bbox[n * 2 * k..(n + 1) * 2 * k];
        let mut s = 0.0;
        for d in 0..k {
            let (lo, hi) = (b[d], b[k + d]);
            s += if q[d] < lo {
                if PERIODIC {
                    arc_gap(lo - q[d], hi - q[d], self.periods[d])
                } else {
                    lo - q[d]
                }
            } else if q[d] > hi {
                if PERIODIC {
                    arc_gap(q[d] - hi, q[d] - lo, self.periods[d])
                } else {
                    q[d] - hi
                }
            } else {
                0.0
            };
        }
        s
    }

    /// `K` if it is given (not 0), else the tree's dimension.
    #[inline(always)]
    fn dims<const K: usize>(&self) -> usize {
        debug_assert!(K == 0 || K == self.k);
        if K == 0 {
            self.k
        } else {
            K
        }
    }

    /// The search below node `n`, in `K` dimensions (0: the tree's own).
    fn search<const PERIODIC: bool, const K: usize>(
        &self,
        n: usize,
        q: &[f64],
        rm: &Removals,
        absent: impl Fn(usize) -> bool + Copy,
        best: &mut (f64, u32, usize),
    ) {
        let node = &self.nodes[n];
        if node.left == 0 {
            let k = self.dims::<K>();
            let q = &q[..k];
            for j in node.start as usize..node.end as usize {
                if rm.used[j] || absent(j) {
                    continue;
                }
                let p = &self.coords[j * k..(j + 1) * k];
                let d = if PERIODIC {
                    periodic_l1(q, p, &self.periods)
                } else {
                    l1(q, p)
                };
                let id = self.ids[j];
                if d < best.0 || (d == best.0 && id < best.1) {
                    *best = (d, id, j);
                }
            }
            return;
        }
        let (l, r) = (node.left as usize, node.right as usize);
        let (bl, br) = (
            self.bound::<PERIODIC, K>(l, q),
            self.bound::<PERIODIC, K>(r, q),
        );
        let (first, bf, second, bs) = if bl <= br {
            (l, bl, r, br)
        } else {
            (r, br, l, bl)
        };
        // `<=` keeps tied subtrees in play: they may hold a lower id.
        if rm.alive[first] > 0 && bf <= best.0 {
            self.search::<PERIODIC, K>(first, q, rm, absent, best);
        }
        if rm.alive[second] > 0 && bs <= best.0 {
            self.search::<PERIODIC, K>(second, q, rm, absent, best);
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

/// The distance along a coordinate of period `period` (`INFINITY` on a
/// line) to the nearest point of an arc whose ends are `near` and `far`
/// away one way round (`near <= far < period`): `near`, or the other way
/// round, `period - far`. Clamped at 0 so a `far` that rounds up to the
/// period cannot give a negative distance; on a line it is `near` exactly.
/// A point is the arc `near = far = |x - y|`.
#[inline]
pub fn arc_gap(near: f64, far: f64, period: f64) -> f64 {
    near.min((period - far).max(0.0))
}

/// L1 distance with coordinate `d` of period `periods[d]` (`INFINITY` on a
/// line): the sum, in coordinate order, of each coordinate's shorter way
/// round, `min(|x - y|, P - |x - y|)`. Both points must lie in one window of
/// width `P` per periodic coordinate. With no finite period it equals
/// [`l1`] bit for bit.
#[inline]
pub fn periodic_l1(a: &[f64], b: &[f64], periods: &[f64]) -> f64 {
    let mut s = 0.0;
    for ((x, y), &p) in a.iter().zip(b).zip(periods) {
        let gap = (x - y).abs();
        s += arc_gap(gap, gap, p);
    }
    s
}

/// The oracle: nearest point among `points` (row-major, `k` each, with
/// `ids`) not in `used`, by a linear scan under [`periodic_l1`] with
/// `periods` (all `INFINITY` for plain L1); ties to the lowest id.
pub fn brute_force_nearest(
    k: usize,
    points: &[f64],
    ids: &[u32],
    used: &[bool],
    q: &[f64],
    periods: &[f64],
) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for i in 0..ids.len() {
        if used[i] {
            continue;
        }
        let d = periodic_l1(q, &points[i * k..(i + 1) * k], periods);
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

    /// The window every periodic coordinate of the property test lies in:
    /// `[-1.5, 1.5)`, period 3.
    const PERIOD: f64 = 3.0;

    proptest! {
        /// Repeated nearest-with-removal agrees with the brute-force scan,
        /// including on heavily duplicated points (exact ties), on a line
        /// and with a random set of coordinates periodic. Points and
        /// queries spread over the whole window, so many nearest points
        /// lie across the wrap. Breaks if the tree prunes with the line's
        /// bound on a circle (misses the neighbour across the wrap), if the
        /// arc's bound takes the far end as its near one, or if ties lose
        /// their order. Dimensions 1 to 4 run the unrolled searches, 5 and
        /// 6 the general one.
        #[test]
        fn matches_brute_force(
            k in 1usize..7,
            mask in prop::collection::vec(any::<bool>(), 6),
            raw in prop::collection::vec(-3i32..3, 6..400),
            queries in prop::collection::vec(-4i32..4, 6..60),
        ) {
            let n = raw.len() / k;
            prop_assume!(n >= 1);
            let periods: Vec<f64> = mask[..k]
                .iter()
                .map(|&p| if p { PERIOD } else { f64::INFINITY })
                .collect();
            let points: Vec<f64> = raw[..n * k].iter().map(|&v| v as f64 * 0.5).collect();
            let ids: Vec<u32> = (0..n as u32).map(|i| (i * 7919) % 100_003).collect();
            let tree = KdTree::build_periodic(k, &points, &ids, &periods);
            let mut rm = tree.removals();
            let mut used = vec![false; n];
            for qs in queries.chunks(k) {
                if qs.len() < k { break; }
                let q: Vec<f64> = qs.iter().map(|&v| v as f64 * 0.37).collect();
                let fast = tree.nearest(&q, &rm);
                let slow = brute_force_nearest(k, &points, &ids, &used, &q, &periods);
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

        /// The same on real-valued points and queries spread over the
        /// whole window of a period that is not a power of two (so the
        /// differences round), some within a few ulps of either end: the
        /// bound on the circle must stay below every rounded distance.
        #[test]
        fn matches_brute_force_on_rounded_circles(
            mask in prop::collection::vec(any::<bool>(), 2),
            raw in prop::collection::vec(0.0f64..1.0, 2..600),
            queries in prop::collection::vec(0.0f64..1.0, 2..60),
        ) {
            let k = 2;
            let period = std::f64::consts::TAU;
            let lo = -std::f64::consts::PI;
            // A tenth of the values on the window's ends: `lo` and the
            // last double below `lo + period`.
            let place = |t: f64| {
                if t < 0.05 {
                    lo
                } else if t > 0.95 {
                    (lo + period).next_down()
                } else {
                    lo + t * period
                }
            };
            let periods: Vec<f64> = mask
                .iter()
                .map(|&p| if p { period } else { f64::INFINITY })
                .collect();
            let n = raw.len() / k;
            let points: Vec<f64> = raw[..n * k].iter().map(|&t| place(t)).collect();
            let ids: Vec<u32> = (0..n as u32).collect();
            let tree = KdTree::build_periodic(k, &points, &ids, &periods);
            let mut rm = tree.removals();
            let mut used = vec![false; n];
            for qs in queries.chunks_exact(k) {
                let q: Vec<f64> = qs.iter().map(|&t| place(t)).collect();
                let fast = tree.nearest(&q, &rm);
                let slow = brute_force_nearest(k, &points, &ids, &used, &q, &periods);
                let (Some((pos, id, d)), Some((i, bd))) = (fast, slow) else {
                    prop_assert!(fast.is_none() && slow.is_none(), "{:?} vs {:?}", fast, slow);
                    break;
                };
                prop_assert_eq!((id, d), (ids[i], bd));
                tree.remove(pos, &mut rm);
                used[i] = true;
            }
        }
    }

    /// Across the wrap: on a circle of period 2 (window `[-1, 1)`), the
    /// point at 0.9 is 0.15 from a query at -0.95 and the one at -0.5 is
    /// 0.45 away; on a line the order flips. Breaks if the tree (or the
    /// oracle) measures a periodic coordinate on the line.
    #[test]
    fn the_nearest_point_may_lie_across_the_wrap() {
        let points = [-0.5, 0.0, 0.9];
        let circle = KdTree::build_periodic(1, &points, &[0, 1, 2], &[2.0]);
        let line = KdTree::build(1, &points, &[0, 1, 2]);
        let (_, id, d) = circle.nearest(&[-0.95], &circle.removals()).unwrap();
        assert_eq!(id, 2);
        assert!((d - 0.15).abs() < 1e-12, "{d}");
        assert_eq!(line.nearest(&[-0.95], &line.removals()).unwrap().1, 0);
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
