//! The reference kernel the planner is held against: the same plan as
//! `ValueIteration` on a 2-D grid (bilinear interpolation, `f32` values,
//! the same successor cells, ties to the lowest action, all `T - 1`
//! sweeps), written as the straightforward scalar, single-threaded loop one
//! would write in C. Shared by the `planning` bench (the speed ratio, in
//! one criterion run) and `tests/planner_reference.rs` (bit-identical
//! values: it is also the planner's brute-force oracle).

use rbms_core::grid::Grid;
use rbms_core::task::{Dynamics, Task};

/// Marks a terminal successor (value 0).
const TERMINAL: u32 = u32::MAX;

/// A discretised 2-D model, one successor per (node, action) row.
pub struct Reference {
    nodes: usize,
    actions: usize,
    sweeps: usize,
    /// Stride of the first grid axis (the second's is 1).
    stride: usize,
    /// Per node: `R(n)`, and whether the node is terminal (value 0).
    reward: Vec<f32>,
    terminal: Vec<bool>,
    /// Per row: the successor cell's lowest corner (or [`TERMINAL`]) and
    /// its fractions along the two axes.
    base: Vec<u32>,
    frac: Vec<[f32; 2]>,
}

impl Reference {
    /// Discretise `model` on `grid` the way the planner does: successors
    /// located (clamped) by `Grid::locate`, terminal successors valued 0.
    pub fn new(grid: &Grid, task: &dyn Task, model: &dyn Dynamics) -> Self {
        assert_eq!(grid.dims(), 2, "the reference kernel is bilinear");
        assert_eq!(grid.strides()[1], 1);
        let actions = task.actions().len();
        let mut r = Reference {
            nodes: grid.len(),
            actions,
            sweeps: task.horizon().saturating_sub(1),
            stride: grid.strides()[0],
            reward: Vec::new(),
            terminal: Vec::new(),
            base: Vec::new(),
            frac: Vec::new(),
        };
        let mut s = vec![0.0; task.state_dim()];
        let mut next = vec![0.0; task.state_dim()];
        for n in 0..grid.len() {
            grid.node_state(n, &mut s);
            r.terminal.push(task.is_terminal(&s));
            r.reward.push(task.reward(&s) as f32);
            for a in 0..actions {
                model.step(&s, a, &mut next);
                assert!(next.iter().all(|x| x.is_finite()), "diverging model");
                let mut frac = [0f32; 2];
                let base = if task.is_terminal(&next) {
                    TERMINAL
                } else {
                    grid.locate(&next, &mut frac)
                };
                assert!(base == TERMINAL || (base as usize) + r.stride + 1 < grid.len());
                r.base.push(base);
                r.frac.push(frac);
            }
        }
        r
    }

    /// `V_{T-1}` at every node.
    pub fn solve(&self) -> Vec<f32> {
        let mut v = vec![0f32; self.nodes];
        let mut next = vec![0f32; self.nodes];
        let rows = self
            .base
            .chunks_exact(self.actions)
            .zip(self.frac.chunks_exact(self.actions));
        for _ in 0..self.sweeps {
            for (((out, &r), &terminal), (base, frac)) in next
                .iter_mut()
                .zip(&self.reward)
                .zip(&self.terminal)
                .zip(rows.clone())
            {
                if terminal {
                    *out = 0.0;
                    continue;
                }
                let mut best = 0.0;
                for (a, (&b, &[fx, fy])) in base.iter().zip(frac).enumerate() {
                    let q = if b == TERMINAL {
                        0.0
                    } else {
                        let b = b as usize;
                        // Unchecked, as in C. SAFETY: `new` checked that
                        // every cell's highest corner, `b + stride + 1`,
                        // is a node, and `v` has a value per node.
                        let at = |i: usize| unsafe { *v.get_unchecked(i) };
                        let lo = at(b) + fy * (at(b + 1) - at(b));
                        let s = b + self.stride;
                        let hi = at(s) + fy * (at(s + 1) - at(s));
                        lo + fx * (hi - lo)
                    };
                    if a == 0 || q > best {
                        best = q;
                    }
                }
                *out = r + best;
            }
            std::mem::swap(&mut v, &mut next);
        }
        v
    }
}
