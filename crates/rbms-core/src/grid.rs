//! Uniform grids over 2 to 4 of a state's dimensions, with multilinear
//! interpolation. Nodes are numbered row-major, the last axis fastest.
//!
//! An axis on a periodic dimension spans its state box `[lo, hi]` exactly,
//! so its last node (at `hi`) is the first node's state again: it is
//! stepped and rewarded as that state ([`Grid::node_state`]), and
//! [`Grid::nearest`] names the first. A state is wrapped into `[lo, hi)`
//! before it is located, never clamped, so interpolation across the wrap
//! reads the last cell, whose upper corner is that alias: the interpolated
//! function is continuous round the circle without a wrap-around cell.

use crate::config::{check, ConfigError};
use crate::task::{wrap_into, StateSpace};

/// One grid axis: state dimension `dim` sampled at `points` evenly spaced
/// values from `lo` to `hi` inclusive.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    /// Index of the state dimension; distinct across a grid's axes.
    pub dim: usize,
    /// First node's coordinate, in the state's units; finite.
    pub lo: f64,
    /// Last node's coordinate; finite and above `lo`.
    pub hi: f64,
    /// Nodes along the axis, at least 2.
    pub points: usize,
}

/// The planning grid: its axes, plus `fill`, a full state used for the
/// dimensions the grid does not cover (e.g. the cart position in cart-pole,
/// which the pole's dynamics and the reward ignore).
#[derive(Clone, Debug, PartialEq)]
pub struct GridSpec {
    /// 2 to 4 axes, in node-numbering order (the last varies fastest).
    pub axes: Vec<Axis>,
    /// A full state (the state's dimension); the axes overwrite their
    /// dimensions.
    pub fill: Vec<f64>,
}

/// Largest grid accepted: its successor table (per action, 4 + 4 D bytes a
/// node) then stays within a few GiB for up to ~20 actions.
pub const MAX_NODES: usize = 20_000_000;

/// Fewest points a coarsened grid keeps on an axis: a coarse plan stands in
/// for the fine one only while its grid still resolves the value
/// function's shape, and a few nodes an axis (a 7-point axis halved to 4)
/// do not; such an axis is not coarsened at all.
pub const COARSE_AXIS_FLOOR: usize = 16;

/// Planning dimensions supported by the planner.
pub const GRID_DIMS: std::ops::RangeInclusive<usize> = 2..=4;

impl GridSpec {
    /// Unchecked; see [`GridSpec::validate`].
    pub fn new(axes: Vec<Axis>, fill: Vec<f64>) -> Self {
        Self { axes, fill }
    }

    /// The same box with `factor` times fewer cells along each axis
    /// (rounded up, so an axis keeps its end nodes), but never fewer than
    /// [`COARSE_AXIS_FLOOR`] points on an axis that had more (an axis with
    /// fewer is kept as it is); `factor` 1 is the spec itself.
    pub fn coarsened(&self, factor: usize) -> Self {
        let factor = factor.max(1);
        Self {
            axes: self
                .axes
                .iter()
                .map(|a| Axis {
                    points: (a.points.saturating_sub(1).div_ceil(factor) + 1)
                        .max(a.points.min(COARSE_AXIS_FLOOR)),
                    ..a.clone()
                })
                .collect(),
            fill: self.fill.clone(),
        }
    }

    /// Check the spec against a state of `state_dim` dimensions: 2 to 4
    /// axes on distinct existing dimensions, finite bounds with `lo < hi`,
    /// at least 2 points per axis, at most [`MAX_NODES`] nodes, and `fill`
    /// of the state's dimension.
    pub fn validate(&self, state_dim: usize) -> Result<(), ConfigError> {
        check(
            GRID_DIMS.contains(&self.axes.len()),
            "grid",
            "the planner grid needs 2 to 4 axes",
        )?;
        check(
            self.fill.len() == state_dim,
            "grid.fill",
            "must have the state's dimension",
        )?;
        for (i, a) in self.axes.iter().enumerate() {
            check(
                a.dim < state_dim,
                "grid.axes.dim",
                "names a dimension the state does not have",
            )?;
            check(
                self.axes[..i].iter().all(|b| b.dim != a.dim),
                "grid.axes.dim",
                "a state dimension appears twice",
            )?;
            check(
                a.lo.is_finite() && a.hi.is_finite() && a.lo < a.hi,
                "grid.axes",
                "bounds must be finite with lo < hi",
            )?;
            check(a.points >= 2, "grid.axes.points", "must be >= 2")?;
        }
        let total = self
            .axes
            .iter()
            .try_fold(1usize, |acc, a| acc.checked_mul(a.points));
        check(
            total.is_some_and(|n| n <= MAX_NODES),
            "grid",
            "too many nodes (at most 20,000,000)",
        )?;
        Ok(())
    }
}

/// A validated grid with precomputed strides.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    spec: GridSpec,
    strides: Vec<usize>,
    step: Vec<f64>,
    /// Per axis, whether its dimension is periodic.
    periodic: Vec<bool>,
    len: usize,
}

impl Grid {
    /// Validate `spec` against `space` (see [`GridSpec::validate`]; an axis
    /// on a periodic dimension must also run from exactly its box's `lo`
    /// to its `hi`) and precompute strides and node spacing.
    pub fn new(spec: GridSpec, space: &StateSpace) -> Result<Self, ConfigError> {
        spec.validate(space.dim())?;
        for a in &spec.axes {
            check(
                !space.periodic[a.dim] || (a.lo == space.lo[a.dim] && a.hi == space.hi[a.dim]),
                "grid.axes",
                "an axis on a periodic dimension must span its state box, lo to hi",
            )?;
        }
        let periodic = spec.axes.iter().map(|a| space.periodic[a.dim]).collect();
        let d = spec.axes.len();
        let mut strides = vec![1usize; d];
        for j in (0..d - 1).rev() {
            strides[j] = strides[j + 1] * spec.axes[j + 1].points;
        }
        let len = strides[0] * spec.axes[0].points;
        let step = spec
            .axes
            .iter()
            .map(|a| (a.hi - a.lo) / (a.points - 1) as f64)
            .collect();
        Ok(Self {
            spec,
            strides,
            step,
            periodic,
            len,
        })
    }

    /// The validated spec.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// The axes, in node-numbering order.
    pub fn axes(&self) -> &[Axis] {
        &self.spec.axes
    }

    /// Number of axes (2 to 4), not the state's dimension.
    pub fn dims(&self) -> usize {
        self.spec.axes.len()
    }

    /// Per axis, the node-index distance between neighbours along it (1 for
    /// the last axis).
    pub fn strides(&self) -> &[usize] {
        &self.strides
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: a valid grid has at least 4 nodes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The full state at node `n` (grid coordinates over `fill`); the last
    /// node of a periodic axis is at its first node's coordinate, `lo`.
    pub fn node_state(&self, mut n: usize, out: &mut [f64]) {
        out.copy_from_slice(&self.spec.fill);
        for (j, a) in self.spec.axes.iter().enumerate() {
            let k = n / self.strides[j];
            n -= k * self.strides[j];
            out[a.dim] = a.lo + self.canonical(j, k) as f64 * self.step[j];
        }
    }

    /// The full states of the consecutive nodes `first..`, one row of
    /// `out` each (`out.len()` a multiple of the state's dimension): each
    /// row what [`Grid::node_state`] gives, with the node's axis indices
    /// counted on from the previous node's rather than divided out of its
    /// number (planning fills every node's state for every model).
    pub fn node_states(&self, first: usize, out: &mut [f64]) {
        let dim = self.spec.fill.len();
        let axes = &self.spec.axes;
        let last = axes.len() - 1;
        let mut index = [0usize; 4];
        let mut n = first;
        for (j, k) in index.iter_mut().enumerate().take(axes.len()) {
            *k = n / self.strides[j];
            n -= *k * self.strides[j];
        }
        let coordinate =
            |j: usize, k: usize| axes[j].lo + self.canonical(j, k) as f64 * self.step[j];
        let mut state = self.spec.fill.clone();
        for (j, a) in axes.iter().enumerate() {
            state[a.dim] = coordinate(j, index[j]);
        }
        for row in out.chunks_exact_mut(dim) {
            row.copy_from_slice(&state);
            // The next node: the last axis steps, and an axis that runs
            // past its end wraps to 0 and carries into the one before.
            let mut j = last;
            loop {
                index[j] += 1;
                if index[j] < axes[j].points || j == 0 {
                    state[axes[j].dim] = coordinate(j, index[j]);
                    break;
                }
                index[j] = 0;
                state[axes[j].dim] = coordinate(j, 0);
                j -= 1;
            }
        }
    }

    /// Node index `k` along axis `j`, with a periodic axis's last node
    /// named by its first.
    #[inline]
    fn canonical(&self, j: usize, k: usize) -> usize {
        if self.periodic[j] && k == self.spec.axes[j].points - 1 {
            0
        } else {
            k
        }
    }

    /// Coordinate of `s` along axis `j`: wrapped into `[lo, hi)` on a
    /// periodic axis, as it is otherwise.
    #[inline]
    fn coordinate(&self, j: usize, s: &[f64]) -> f64 {
        let a = &self.spec.axes[j];
        if self.periodic[j] {
            wrap_into(s[a.dim], a.lo, a.hi)
        } else {
            s[a.dim]
        }
    }

    /// The interpolation cell of `s` (wrapped on periodic axes, then
    /// clamped to the grid's box): the index of its lowest corner and the
    /// fractional position along each axis.
    #[inline]
    pub fn locate(&self, s: &[f64], frac: &mut [f32]) -> u32 {
        let mut base = 0usize;
        for (j, a) in self.spec.axes.iter().enumerate() {
            let u =
                ((self.coordinate(j, s) - a.lo) / self.step[j]).clamp(0.0, (a.points - 1) as f64);
            // NaN clamps to NaN; treat it as the lower edge rather than index garbage.
            let u = if u.is_nan() { 0.0 } else { u };
            // `u >= 0` (NaN is 0 by now), so truncation is its floor.
            let k = (u as usize).min(a.points - 2);
            base += k * self.strides[j];
            frac[j] = (u - k as f64) as f32;
        }
        base as u32
    }

    /// The node nearest to `s` (wrapped on periodic axes, then clamped to
    /// the box); on a periodic axis never the last node, whose state is
    /// the first's.
    pub fn nearest(&self, s: &[f64]) -> usize {
        let mut n = 0usize;
        for (j, a) in self.spec.axes.iter().enumerate() {
            let u =
                ((self.coordinate(j, s) - a.lo) / self.step[j]).clamp(0.0, (a.points - 1) as f64);
            let u = if u.is_nan() { 0.0 } else { u };
            n += self.canonical(j, u.round() as usize) * self.strides[j];
        }
        n
    }

    /// Offsets of the `2^D` corners of a cell from its lowest corner; bit `j`
    /// of the corner number selects the upper node along axis `j`.
    pub fn corner_offsets<const D: usize>(&self) -> [usize; 16] {
        let mut offs = [0usize; 16];
        for (c, o) in offs.iter_mut().enumerate().take(1 << D) {
            *o = (0..D)
                .filter(|j| c >> j & 1 == 1)
                .map(|j| self.strides[j])
                .sum();
        }
        offs
    }

    /// Multilinear interpolation of node values `v` at state `s`.
    pub fn interpolate(&self, v: &[f32], s: &[f64]) -> f32 {
        let mut frac = [0f32; 4];
        let base = self.locate(s, &mut frac) as usize;
        let [a, b, c, d] = frac;
        match self.dims() {
            2 => multilinear::<2>(v, base, &self.corner_offsets::<2>(), &[a, b]),
            3 => multilinear::<3>(v, base, &self.corner_offsets::<3>(), &[a, b, c]),
            4 => multilinear::<4>(v, base, &self.corner_offsets::<4>(), &[a, b, c, d]),
            _ => unreachable!("validated: 2 to 4 axes"),
        }
    }
}

/// Multilinear interpolation in a cell: gather the `2^D` corners, then fold
/// them pairwise along the highest axis first. `D` is a constant so the
/// loops unroll in the planner's hot path.
///
/// `offs` must come from [`Grid::corner_offsets`] (hence crate-private).
/// Panics if the cell's highest corner lies outside `v`: that one check
/// covers every corner (`offs` grows with the corner number), so the loads
/// themselves are unchecked.
#[inline(always)]
pub(crate) fn multilinear<const D: usize>(
    v: &[f32],
    base: usize,
    offs: &[usize; 16],
    t: &[f32; D],
) -> f32 {
    let last = base + offs[(1 << D) - 1];
    assert!(
        last < v.len(),
        "interpolation cell outside the value vector"
    );
    // SAFETY: `base + offs[k] <= base + offs[2^D - 1] = last < v.len()`,
    // since the offsets are sums of non-negative strides over subsets of
    // the axes and the last corner's subset contains every other.
    unsafe { multilinear_unchecked(v, base, offs, t) }
}

/// [`multilinear`] without its check, for callers that hold the cell's
/// corners inside `v` by construction (the planner's sweep).
///
/// # Safety
/// `base + offs[2^D - 1]` must be an index of `v`.
#[inline(always)]
pub(crate) unsafe fn multilinear_unchecked<const D: usize>(
    v: &[f32],
    base: usize,
    offs: &[usize; 16],
    t: &[f32; D],
) -> f32 {
    let mut c = [0f32; 16];
    for k in 0..(1 << D) {
        c[k] = *v.get_unchecked(base + offs[k]);
    }
    for j in (0..D).rev() {
        let tj = t[j];
        for k in 0..(1 << j) {
            c[k] += tj * (c[k | 1 << j] - c[k]);
        }
    }
    c[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid3() -> Grid {
        Grid::new(
            GridSpec::new(
                vec![
                    Axis {
                        dim: 1,
                        lo: 0.0,
                        hi: 1.0,
                        points: 3,
                    },
                    Axis {
                        dim: 2,
                        lo: -1.0,
                        hi: 1.0,
                        points: 5,
                    },
                    Axis {
                        dim: 3,
                        lo: 0.0,
                        hi: 2.0,
                        points: 4,
                    },
                ],
                vec![7.0, 0.0, 0.0, 0.0],
            ),
            &StateSpace::new(&["a", "b", "c", "d"], &[0.0; 4], &[1.0; 4]),
        )
        .unwrap()
    }

    /// A coarsened grid spans the same box with its end nodes kept; where
    /// the factor divides an axis's cells, its nodes are every factor-th
    /// node of the original, so a coarse plan samples the same states; no
    /// axis falls below the floor.
    #[test]
    fn a_coarsened_grid_keeps_its_box_and_every_factorth_node() {
        let fine = grid3().spec().clone();
        assert_eq!(fine.coarsened(1), fine);
        let axis = |points| Axis {
            dim: 0,
            lo: -1.2,
            hi: 0.6,
            points,
        };
        let spec = GridSpec::new(vec![axis(501), axis(250), axis(30), axis(7)], vec![0.0; 4]);
        let coarse = spec.coarsened(4);
        let points: Vec<usize> = coarse.axes.iter().map(|a| a.points).collect();
        // 30 points would become 9: the floor keeps 16; 7 are kept as they are.
        assert_eq!(points, [126, 64, COARSE_AXIS_FLOOR, 7]);
        for (c, f) in coarse.axes.iter().zip(&spec.axes) {
            assert_eq!((c.lo, c.hi, c.dim), (f.lo, f.hi, f.dim));
        }
        let node = |a: &Axis, i: usize| a.lo + (a.hi - a.lo) * i as f64 / (a.points - 1) as f64;
        for i in 0..126 {
            let (c, f) = (node(&coarse.axes[0], i), node(&spec.axes[0], 4 * i));
            assert!((c - f).abs() < 1e-12, "node {i}: {c} against {f}");
        }
    }

    #[test]
    fn node_states_round_trip_through_nearest() {
        let g = grid3();
        let mut s = [0.0; 4];
        for n in 0..g.len() {
            g.node_state(n, &mut s);
            assert_eq!(s[0], 7.0);
            assert_eq!(g.nearest(&s), n);
        }
    }

    /// The planner fills node states a run at a time by counting axis
    /// indices on; every run, from any node and across every carry (and a
    /// periodic axis's alias node), holds `node_state`'s bits.
    #[test]
    fn a_run_of_node_states_is_node_state_node_by_node() {
        for g in [grid3(), circle_grid()] {
            let dim = g.spec().fill.len();
            let mut one = vec![0.0; dim];
            for first in 0..g.len() {
                let mut run = vec![0.0; (g.len() - first) * dim];
                g.node_states(first, &mut run);
                for (i, row) in run.chunks_exact(dim).enumerate() {
                    g.node_state(first + i, &mut one);
                    let bits = |s: &[f64]| s.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(row), bits(&one), "node {} from {first}", first + i);
                }
            }
        }
    }

    #[test]
    fn interpolation_is_exact_for_multilinear_functions() {
        let g = grid3();
        let f = |s: &[f64]| 1.0 + 2.0 * s[1] - 3.0 * s[2] + 0.5 * s[3] + s[1] * s[2] * s[3];
        let mut s = [0.0; 4];
        let v: Vec<f32> = (0..g.len())
            .map(|n| {
                g.node_state(n, &mut s);
                f(&s) as f32
            })
            .collect();
        for &p in &[
            [0.0, 0.3, -0.2, 1.7],
            [0.0, 1.0, 1.0, 2.0],
            [0.0, 0.0, -1.0, 0.0],
            [0.0, 0.51, 0.77, 0.01],
        ] {
            assert!((g.interpolate(&v, &p) as f64 - f(&p)).abs() < 1e-5, "{p:?}");
        }
        // Outside the box: clamped to the boundary.
        assert!(
            (g.interpolate(&v, &[0.0, 2.0, 0.0, 1.0]) as f64 - f(&[0.0, 1.0, 0.0, 1.0])).abs()
                < 1e-5
        );
    }

    /// A 2-D grid whose first axis is an angle: 9 nodes over `[-4, 4]`
    /// (period 8, one node per unit; the last node is the first's state).
    fn circle_grid() -> Grid {
        let space = StateSpace::new(&["theta", "v"], &[-4.0, 0.0], &[4.0, 1.0])
            .with_periodic(&[0])
            .unwrap();
        let axes = vec![
            Axis {
                dim: 0,
                lo: -4.0,
                hi: 4.0,
                points: 9,
            },
            Axis {
                dim: 1,
                lo: 0.0,
                hi: 1.0,
                points: 3,
            },
        ];
        Grid::new(GridSpec::new(axes, vec![0.0; 2]), &space).unwrap()
    }

    /// On a periodic axis the last node is stepped as the first, nearest
    /// never names it, and a state whole periods away locates in the same
    /// cell with the same fractions; interpolation across the cut (between
    /// the nodes at 3 and at 4, the latter the one at -4) is continuous.
    /// Breaks if locate or nearest clamp instead of wrapping, or if the
    /// alias node keeps its own state.
    #[test]
    fn a_periodic_axis_wraps() {
        let g = circle_grid();
        let mut s = [0.0; 2];
        g.node_state(8 * 3 + 2, &mut s);
        assert_eq!(s, [-4.0, 1.0], "the last angle node is the first's state");
        assert_eq!(
            g.nearest(&[3.9, 0.0]),
            0,
            "rounds to the alias, named by node 0"
        );
        assert_eq!(g.nearest(&[4.0, 1.0]), 2);
        assert_eq!(
            g.nearest(&[-4.6, 0.0]),
            7 * 3,
            "-4.6 is 3.4 round the circle"
        );
        assert_eq!(g.nearest(&[1.0 + 16.0, 0.5]), g.nearest(&[1.0, 0.5]));
        for x in [-3.75, 0.5, 3.5] {
            let (mut f, mut h) = ([0f32; 2], [0f32; 2]);
            let (a, b) = (
                g.locate(&[x, 0.25], &mut f),
                g.locate(&[x - 24.0, 0.25], &mut h),
            );
            assert_eq!((a, f), (b, h), "{x}");
        }
        // A function of the angle on the circle: equal at -4 and at 4.
        let v: Vec<f32> = (0..g.len() + 8)
            .map(|n| {
                if n >= g.len() {
                    return 0.0;
                }
                g.node_state(n, &mut s);
                (s[0] * std::f64::consts::PI / 4.0).cos() as f32
            })
            .collect();
        let below = g.interpolate(&v, &[4.0 - 1e-9, 0.5]);
        let above = g.interpolate(&v, &[-4.0 + 1e-9, 0.5]);
        assert!((below - above).abs() < 1e-6 && (below + 1.0).abs() < 1e-6);
        // Half way between the nodes at 3 and at 4 (= -4), approached from outside.
        let mid = g.interpolate(&v, &[3.5 - 8.0 * 5.0, 0.5]);
        assert!((mid - 0.5 * (v[7 * 3 + 1] + v[1])).abs() < 1e-6, "{mid}");
    }

    /// A periodic dimension's axis must span exactly its box: else its
    /// ends would not be one state.
    #[test]
    fn a_periodic_axis_must_span_its_box() {
        let space = StateSpace::new(&["theta", "v"], &[-4.0, 0.0], &[4.0, 1.0])
            .with_periodic(&[0])
            .unwrap();
        let mut spec = circle_grid().spec().clone();
        spec.axes[0].hi = 3.0;
        let err = Grid::new(spec.clone(), &space).unwrap_err();
        assert_eq!(err.field, "grid.axes");
        // The same axis on a line is fine.
        let line = StateSpace::new(&["theta", "v"], &[-4.0, 0.0], &[4.0, 1.0]);
        assert!(Grid::new(spec, &line).is_ok());
    }

    #[test]
    fn rejects_bad_specs() {
        let bad = GridSpec::new(
            vec![Axis {
                dim: 0,
                lo: 0.0,
                hi: 1.0,
                points: 3,
            }],
            vec![0.0],
        );
        let line = StateSpace::new(&["x"], &[0.0], &[1.0]);
        assert!(Grid::new(bad, &line).is_err());
        let dup = GridSpec::new(
            vec![
                Axis {
                    dim: 0,
                    lo: 0.0,
                    hi: 1.0,
                    points: 3,
                },
                Axis {
                    dim: 0,
                    lo: 0.0,
                    hi: 1.0,
                    points: 3,
                },
            ],
            vec![0.0],
        );
        assert!(Grid::new(dup, &line)
            .unwrap_err()
            .to_string()
            .contains("twice"));
    }
}
