//! Finely discretised finite-horizon value iteration (the paper's planner).
//!
//! A model is discretised once: for every (grid node, action) pair its
//! successor is computed and stored as an interpolation cell ([`Successors`]).
//! Backward induction then runs `T - 1` undiscounted sweeps
//!
//! ```text
//! V_0 = 0,   V_{k+1}(n) = R(n) + max_a E[V_k(succ(n, a))]   (non-terminal n)
//! ```
//!
//! where `E` is multilinear interpolation for a deterministic model, or an
//! expectation over a sparse successor list for a stochastic (tabular) one:
//! the sweep is one function, generic over how a row's expectation is read.
//! Successors outside the grid are clamped to it, except along a periodic
//! dimension, where they are wrapped into its box (see [`crate::grid`]), so
//! the value function is continuous round the circle; terminal successors and
//! terminal nodes have value 0. Stationary iteration is not used because it
//! diverges with positive rewards.
//!
//! The loop does no work it can prove redundant, with the full loop's
//! values bit for bit: it stops once a sweep changes nothing, and within a
//! sweep it keeps a block of nodes whose inputs did not change and fills
//! one whose inputs all hold one value (see [`Backup::reads`]).
//!
//! The resulting [`Plan`] keeps `V_{T-1}`, the value with `T - 1` steps to
//! go, and acts by a one-step lookahead with it (a stationary policy: the
//! same value function at every time step). Ties break toward the lowest
//! action index.

use rayon::prelude::*;

use crate::config::{check, ConfigError};
use crate::grid::GRID_DIMS;
use crate::grid::{multilinear, multilinear_unchecked, Grid, GridSpec};
use crate::task::{Dynamics, Policy, Task, ACTION_COUNT_RANGE};

/// Nodes per parallel work item: large enough to amortise scheduling, small
/// enough to balance two to a few dozen cores.
const CHUNK: usize = 2048;

/// Nodes per block of a stationary sweep's skipping: a block none of
/// whose inputs changed in the last sweep is not recomputed. Small, so
/// that a value function converging region by region (mountain car's,
/// nearest the goal first) leaves most blocks idle; runs of blocks that
/// must be recomputed are swept as one, so the vector kernels still run
/// long loops where everything changes. Divides [`CHUNK`].
const SKIP_BLOCK: usize = 32;

/// A stationary backup's sweeps are compared with their input every this
/// many sweeps: on a plan that never stops early, checking every sweep
/// cost 1.7 % more instructions (callgrind), every eighth 0.04 %; the
/// induction then stops at most 7 sweeps after the first unchanged one,
/// with the same values.
const CHECK_EVERY: usize = 8;

/// Why a model could not be discretised.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    /// The model's step returned a NaN or infinite coordinate on part of
    /// the grid.
    #[error("the model predicts a non-finite state for {count} of {rows} grid (node, action) pairs (it diverges)")]
    NonFinite {
        /// Rows whose successor is non-finite.
        count: usize,
        /// All rows: nodes x actions.
        rows: usize,
    },
}

/// How a row `(node, action)` reads the expected next value.
pub trait Backup: Sync {
    /// `E[V_k(succ)]` for row `row = node * actions + action`, where `v`
    /// holds `V_k` and `k` is the number of steps remaining after the move.
    fn expected(&self, row: usize, v: &[f32], k: usize) -> f32;

    /// Whether [`Backup::expected`] ignores `k`. Then a sweep is the same
    /// map every time, so once a sweep leaves every value bit-identical all
    /// later sweeps would too, and backward induction stops (at the next
    /// check, every 8 sweeps) with the exact result of the full loop.
    fn stationary(&self) -> bool {
        false
    }

    /// Calls `read` with the index of every value a sweep of the nodes
    /// `start..start + len` reads (an index may come more than once;
    /// indices from the node count on are the zero block of terminal
    /// successors) and returns `true`, if the backup can tell. A
    /// stationary backup that can lets backward induction skip a block of
    /// nodes none of whose inputs changed in the last sweep: its values
    /// would come out bit-identical. `false`, the default: every node is
    /// recomputed every sweep.
    fn reads(&self, _start: usize, _len: usize, _read: &mut dyn FnMut(usize)) -> bool {
        false
    }

    /// [`Backup::expected`] of a row all of whose reads hold `c` (none in
    /// the zero block), bit for bit, if the backup can tell without
    /// reading: a block whose inputs all hold one value is then filled,
    /// not swept. `None`, the default: such a block is swept.
    fn expected_of_constant(&self, _c: f32) -> Option<f32> {
        None
    }

    /// One sweep over the nodes `start..start + out.len()`: `out[i]` is 0
    /// for a terminal node (NaN in `reward`), else `reward[node] + max_a
    /// expected(row, v, k)`, ties to the lowest action. The default reads
    /// row by row; an implementation may override it with a faster loop
    /// that gives bit-identical values.
    fn sweep(
        &self,
        start: usize,
        reward: &[f32],
        v: &[f32],
        out: &mut [f32],
        actions: usize,
        k: usize,
    ) {
        match actions {
            // The common two-action case with the action loop unrolled.
            2 => sweep_rows::<Self, 2>(self, start, reward, v, out, 2, k),
            _ => sweep_rows::<Self, 0>(self, start, reward, v, out, actions, k),
        }
    }
}

/// Interpolation cells of a deterministic model's successors, one per row,
/// stored by action and then node (`action * nodes + node`), one array per
/// field: a sweep then reads each action's cells for a run of nodes as
/// contiguous vectors, and only the value reads are gathers.
///
/// Terminal successors point at a block of zeros appended after the grid's
/// nodes in the value vector (sized by the crate-private `zero_padding`), so
/// the hot loop has no branch for them. Every cell's corners lie below
/// `value_len`, by construction (`Grid::locate` clamps to the grid).
pub struct InterpolatedSuccessors<const D: usize> {
    nodes: usize,
    actions: usize,
    /// Lowest corner of each row's cell.
    base: Vec<u32>,
    /// Fraction along axis `j` of each row's cell.
    frac: [Vec<f32>; D],
    offs: [usize; 16],
    /// The length a value vector needs for every corner read to be in it.
    value_len: usize,
}

impl<const D: usize> InterpolatedSuccessors<D> {
    /// The row's position in the action-major arrays.
    #[inline(always)]
    fn index(&self, row: usize) -> usize {
        (row % self.actions) * self.nodes + row / self.actions
    }
}

impl<const D: usize> Backup for InterpolatedSuccessors<D> {
    #[inline(always)]
    fn expected(&self, row: usize, v: &[f32], _k: usize) -> f32 {
        let i = self.index(row);
        let t = std::array::from_fn(|j| self.frac[j][i]);
        multilinear::<D>(v, self.base[i] as usize, &self.offs, &t)
    }

    fn stationary(&self) -> bool {
        true
    }

    /// Every corner of the nodes' cells (a terminal successor's are in
    /// the zero block).
    fn reads(&self, start: usize, len: usize, read: &mut dyn FnMut(usize)) -> bool {
        let corners = &self.offs[..1 << D];
        for a in 0..self.actions {
            let at = a * self.nodes + start;
            for &b in &self.base[at..at + len] {
                let b = b as usize;
                if b < self.nodes {
                    corners.iter().for_each(|&o| read(b + o));
                } else {
                    read(b);
                }
            }
        }
        true
    }

    /// Each lerp `c + t (c - c)` is `c + t * 0`, which is `c` for any
    /// finite `t` when `c` is finite and not zero (a zero may change sign).
    fn expected_of_constant(&self, c: f32) -> Option<f32> {
        (c.is_finite() && c != 0.0).then_some(c)
    }

    /// One pass per action over the chunk, each a run of contiguous cells
    /// (vectorised with gathers where the CPU has them), keeping the
    /// running maximum in `out`; then the reward. The same floating-point
    /// operations in the same order as the row-by-row default, so the
    /// values are bit-identical to it.
    fn sweep(
        &self,
        start: usize,
        reward: &[f32],
        v: &[f32],
        out: &mut [f32],
        actions: usize,
        _k: usize,
    ) {
        debug_assert_eq!(actions, self.actions);
        assert!(
            v.len() >= self.value_len && start + out.len() <= self.nodes,
            "value vector or node range does not fit the successors"
        );
        let len = out.len();
        for a in 0..self.actions {
            let at = a * self.nodes + start;
            let cells = CellRun::<D> {
                base: &self.base[at..at + len],
                frac: std::array::from_fn(|j| &self.frac[j][at..at + len]),
                offs: &self.offs,
            };
            // SAFETY: every cell's corners are below `value_len <= v.len()`
            // (the struct's invariant, checked above for `v`).
            unsafe { cells.expected_into(v, out, a == 0) };
        }
        for (o, &r) in out.iter_mut().zip(&reward[start..start + len]) {
            // `r + o`, or +0.0 (no bits) at a terminal node (NaN reward):
            // a mask rather than a branch, so the loop is vectorised.
            let keep = if r.is_nan() { 0 } else { u32::MAX };
            *o = f32::from_bits((r + *o).to_bits() & keep);
        }
    }
}

/// One action's cells for a run of nodes.
/// The interpolated-successor sweep's kernels, from slowest to fastest.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
enum Kernel {
    Scalar,
    Avx2,
    Avx512,
}

impl Kernel {
    /// Every kernel this CPU can run, slowest first.
    #[cfg(test)]
    fn available() -> Vec<Kernel> {
        let mut kernels = vec![Kernel::Scalar];
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx2") {
                kernels.push(Kernel::Avx2);
            }
            if is_x86_feature_detected!("avx512f") {
                kernels.push(Kernel::Avx512);
            }
        }
        kernels
    }

    /// The kernel sweeps use: the fastest this CPU has, unless a test has
    /// forced one ([`forced_kernel`]).
    fn chosen() -> Kernel {
        #[cfg(test)]
        if let Some(k) = forced_kernel::get() {
            return k;
        }
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f") {
                return Kernel::Avx512;
            }
            if is_x86_feature_detected!("avx2") {
                return Kernel::Avx2;
            }
        }
        Kernel::Scalar
    }
}

/// Tests run whole plans through each kernel in turn, whatever the fastest
/// one is. Process-wide (sweeps run on rayon's threads); a concurrent test
/// that plans meanwhile gets the same values from any kernel, which is the
/// invariant under test.
#[cfg(test)]
mod forced_kernel {
    use super::Kernel;
    use std::sync::Mutex;

    static FORCED: Mutex<Option<Kernel>> = Mutex::new(None);

    pub(super) fn get() -> Option<Kernel> {
        *FORCED.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(super) fn set(kernel: Option<Kernel>) {
        *FORCED.lock().unwrap_or_else(|p| p.into_inner()) = kernel;
    }
}

struct CellRun<'a, const D: usize> {
    base: &'a [u32],
    frac: [&'a [f32]; D],
    offs: &'a [usize; 16],
}

impl<const D: usize> CellRun<'_, D> {
    /// `out[i] = q_i` when `first`, else `out[i] = max(out[i], q_i)` with
    /// the later action winning only if strictly greater, where `q_i` is
    /// the cell's interpolated value.
    ///
    /// # Safety
    /// Every corner `base[i] + offs[c]` must be an index of `v`.
    unsafe fn expected_into(&self, v: &[f32], out: &mut [f32], first: bool) {
        // The vector loop reads the cell arrays by pointer up to `out.len()`,
        // and corners in pairs along the last axis (stride 1 on a `Grid`).
        assert!(
            self.base.len() == out.len() && self.frac.iter().all(|f| f.len() == out.len()),
            "a cell run and its output differ in length"
        );
        let half = 1 << (D - 1);
        assert!(
            (0..half).all(|k| self.offs[k | half] == self.offs[k] + 1),
            "the last axis of the cells' grid must have stride 1"
        );
        #[cfg(target_arch = "x86_64")]
        if v.len() <= i32::MAX as usize {
            match Kernel::chosen() {
                Kernel::Avx512 => return self.expected_into_avx512(v, out, first),
                Kernel::Avx2 => return self.expected_into_avx2(v, out, first),
                Kernel::Scalar => {}
            }
        }
        self.expected_into_scalar(v, out, first, 0);
    }

    /// The scalar loop from node `from` on (the tail of a vector loop, or
    /// all of it): the oracle the vector loop is held to.
    unsafe fn expected_into_scalar(&self, v: &[f32], out: &mut [f32], first: bool, from: usize) {
        for (i, o) in out.iter_mut().enumerate().skip(from) {
            let t = std::array::from_fn(|j| self.frac[j][i]);
            let q = multilinear_unchecked::<D>(v, self.base[i] as usize, self.offs, &t);
            if first || q > *o {
                *o = q;
            }
        }
    }

    /// Eight nodes at a time. The last grid axis has stride 1, so each of
    /// the `2^(D-1)` lower corners along it and its upper neighbour are one
    /// 8-byte pair: half as many gathered elements as corners. The pairs
    /// are folded along that axis first, then along the others, with the
    /// same lerps as `multilinear` in the same order (no fused
    /// multiply-add, so the rounding is the scalar loop's); last comes
    /// `max(q, best)`, which is `q > best ? q : best`.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn expected_into_avx2(&self, v: &[f32], out: &mut [f32], first: bool) {
        use std::arch::x86_64::*;
        let lanes = 8;
        let vectors = out.len() / lanes;
        let last = D - 1;
        let half = 1 << last;
        let offs: [__m256i; 8] = std::array::from_fn(|c| _mm256_set1_epi32(self.offs[c] as i32));
        // Rows 0, 1, 4, 5 in the low half, 2, 3, 6, 7 in the high: after
        // the two 4-pair gathers, `shuffle_ps` leaves rows 0..8 in order.
        let order = _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7);
        let pairs = v.as_ptr().cast::<f64>();
        for b in 0..vectors {
            let i = b * lanes;
            let base = _mm256_loadu_si256(self.base.as_ptr().add(i).cast());
            let base = _mm256_permutevar8x32_epi32(base, order);
            let t = _mm256_loadu_ps(self.frac[last].as_ptr().add(i));
            let mut c = [_mm256_setzero_ps(); 8];
            for (k, c) in c.iter_mut().enumerate().take(half) {
                let idx = _mm256_add_epi32(base, offs[k]);
                let a = _mm256_i32gather_pd::<4>(pairs, _mm256_castsi256_si128(idx));
                let z = _mm256_i32gather_pd::<4>(pairs, _mm256_extracti128_si256::<1>(idx));
                let (a, z) = (_mm256_castpd_ps(a), _mm256_castpd_ps(z));
                let lo = _mm256_shuffle_ps::<0x88>(a, z);
                let hi = _mm256_shuffle_ps::<0xDD>(a, z);
                *c = _mm256_add_ps(lo, _mm256_mul_ps(t, _mm256_sub_ps(hi, lo)));
            }
            for j in (0..last).rev() {
                let t = _mm256_loadu_ps(self.frac[j].as_ptr().add(i));
                for k in 0..(1 << j) {
                    c[k] =
                        _mm256_add_ps(c[k], _mm256_mul_ps(t, _mm256_sub_ps(c[k | 1 << j], c[k])));
                }
            }
            let o = out.as_mut_ptr().add(i);
            let q = if first {
                c[0]
            } else {
                _mm256_max_ps(c[0], _mm256_loadu_ps(o))
            };
            _mm256_storeu_ps(o, q);
        }
        self.expected_into_scalar(v, out, first, vectors * lanes);
    }

    /// Sixteen nodes at a time, as [`CellRun::expected_into_avx2`] but
    /// with 512-bit gathers of eight pairs: half the gather instructions
    /// per node, which is where the 4-axis grids spend their time. The
    /// pairs come back node-interleaved, and one two-source permute per
    /// half separates the lower and upper corners in node order; the lerps
    /// are the same as the scalar loop's, in the same order.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn expected_into_avx512(&self, v: &[f32], out: &mut [f32], first: bool) {
        use std::arch::x86_64::*;
        let lanes = 16;
        let vectors = out.len() / lanes;
        let last = D - 1;
        let half = 1 << last;
        let offs: [__m512i; 8] = std::array::from_fn(|c| _mm512_set1_epi32(self.offs[c] as i32));
        let lower = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        let upper = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
        let pairs = v.as_ptr().cast::<f64>();
        for b in 0..vectors {
            let i = b * lanes;
            let base = _mm512_loadu_si512(self.base.as_ptr().add(i).cast());
            let t = _mm512_loadu_ps(self.frac[last].as_ptr().add(i));
            let mut c = [_mm512_setzero_ps(); 8];
            for (k, c) in c.iter_mut().enumerate().take(half) {
                let idx = _mm512_add_epi32(base, offs[k]);
                let a = _mm512_i32gather_pd::<4>(_mm512_castsi512_si256(idx), pairs.cast());
                let z = _mm512_i32gather_pd::<4>(_mm512_extracti64x4_epi64::<1>(idx), pairs.cast());
                let (a, z) = (_mm512_castpd_ps(a), _mm512_castpd_ps(z));
                let lo = _mm512_permutex2var_ps(a, lower, z);
                let hi = _mm512_permutex2var_ps(a, upper, z);
                *c = _mm512_add_ps(lo, _mm512_mul_ps(t, _mm512_sub_ps(hi, lo)));
            }
            for j in (0..last).rev() {
                let t = _mm512_loadu_ps(self.frac[j].as_ptr().add(i));
                for k in 0..(1 << j) {
                    c[k] =
                        _mm512_add_ps(c[k], _mm512_mul_ps(t, _mm512_sub_ps(c[k | 1 << j], c[k])));
                }
            }
            let o = out.as_mut_ptr().add(i);
            let q = if first {
                c[0]
            } else {
                _mm512_max_ps(c[0], _mm512_loadu_ps(o))
            };
            _mm512_storeu_ps(o, q);
        }
        self.expected_into_scalar(v, out, first, vectors * lanes);
    }
}

/// Zeros kept after the nodes of a value vector: enough that every corner
/// of a cell based at index `len` reads a zero. Index `len` itself is the
/// value-0 "terminal" target of any [`Backup`].
fn zero_padding(grid: &Grid) -> usize {
    grid.strides().iter().sum::<usize>() + 1
}

/// A discretised deterministic model, one variant per grid dimension so the
/// interpolation kernel is specialised.
pub enum Successors {
    /// A grid of 2 axes.
    D2(InterpolatedSuccessors<2>),
    /// A grid of 3 axes.
    D3(InterpolatedSuccessors<3>),
    /// A grid of 4 axes.
    D4(InterpolatedSuccessors<4>),
}

/// The value-iteration planner over one grid and horizon.
#[derive(Clone, Debug)]
pub struct ValueIteration {
    grid: Grid,
    horizon: usize,
}

impl ValueIteration {
    /// A planner over `spec`, validated against the task's state dimension,
    /// with the task's horizon `T` (at least 1; `T = 1` plans zero sweeps).
    pub fn new(spec: GridSpec, task: &dyn Task) -> Result<Self, ConfigError> {
        let horizon = task.horizon();
        check(horizon >= 1, "horizon", "must be >= 1")?;
        Ok(Self {
            grid: Grid::new(spec, task.state_space())?,
            horizon,
        })
    }

    /// The grid whose nodes are planned.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// `T`, in steps: backward induction runs at most `T - 1` sweeps.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Number of backups one `solve` performs (sweeps x nodes x actions).
    pub fn backups(&self, actions: usize) -> u64 {
        (self.horizon.saturating_sub(1) * self.grid.len() * actions) as u64
    }

    /// Discretise `model`: the successor of every (node, action), once.
    /// A model that predicts a non-finite state anywhere on the grid is an
    /// error: its plan would be meaningless.
    pub fn successors(
        &self,
        task: &dyn Task,
        model: &dyn Dynamics,
    ) -> Result<Successors, PlanError> {
        Ok(match self.grid.dims() {
            2 => Successors::D2(self.interpolated::<2>(task, model)?),
            3 => Successors::D3(self.interpolated::<3>(task, model)?),
            4 => Successors::D4(self.interpolated::<4>(task, model)?),
            _ => unreachable!("validated: 2 to 4 axes"),
        })
    }

    fn interpolated<const D: usize>(
        &self,
        task: &dyn Task,
        model: &dyn Dynamics,
    ) -> Result<InterpolatedSuccessors<D>, PlanError> {
        let actions = task.actions().len();
        let dim = task.state_dim();
        let rows = self.grid.len() * actions;
        let nodes = self.grid.len();
        let zeros = nodes as u32;
        // Node-major (the order models are stepped in), transposed below.
        let mut cells = vec![(0u32, [0f32; D]); rows];
        // Whole nodes per block, as many as the model wants in one call.
        let block = (model.batch_rows() / actions).max(1) * actions;
        let non_finite: usize = cells
            .par_chunks_mut(block)
            .enumerate()
            .map(|(c, cells)| {
                let first = c * block;
                // Each node's state once, then a row of it per action.
                let mut node_states = vec![0.0; cells.len() / actions * dim];
                self.grid.node_states(first / actions, &mut node_states);
                let mut states = vec![0.0; cells.len() * dim];
                let mut acts = vec![0; cells.len()];
                for ((rows, node), acts) in states
                    .chunks_exact_mut(actions * dim)
                    .zip(node_states.chunks_exact(dim))
                    .zip(acts.chunks_exact_mut(actions))
                {
                    for (a, (row, act)) in rows.chunks_exact_mut(dim).zip(acts).enumerate() {
                        row.copy_from_slice(node);
                        *act = a;
                    }
                }
                let mut next = vec![0.0; states.len()];
                model.step_batch(&states, &acts, &mut next);
                // Before the terminal test, which then sees the state the
                // grid locates (and the cells of the sweep are the wrapped
                // ones: the vector kernels need nothing of their own).
                task.state_space().wrap_rows(&mut next);
                let mut terminal = vec![false; cells.len()];
                task.terminal_batch(&next, &mut terminal);
                let mut bad = 0;
                for ((cell, next), &terminal) in
                    cells.iter_mut().zip(next.chunks_exact(dim)).zip(&terminal)
                {
                    if next.iter().any(|v| !v.is_finite()) {
                        bad += 1;
                        cell.0 = zeros;
                    } else if terminal {
                        cell.0 = zeros;
                    } else {
                        cell.0 = self.grid.locate(next, &mut cell.1);
                    }
                }
                bad
            })
            .sum();
        if non_finite > 0 {
            return Err(PlanError::NonFinite {
                count: non_finite,
                rows,
            });
        }
        let mut base = vec![0u32; rows];
        let mut frac: [Vec<f32>; D] = std::array::from_fn(|_| vec![0f32; rows]);
        for (row, (b, t)) in cells.into_iter().enumerate() {
            let i = (row % actions) * nodes + row / actions;
            base[i] = b;
            for (frac, t) in frac.iter_mut().zip(t) {
                frac[i] = t;
            }
        }
        Ok(InterpolatedSuccessors {
            nodes,
            actions,
            base,
            frac,
            offs: self.grid.corner_offsets::<D>(),
            value_len: nodes + zero_padding(&self.grid),
        })
    }

    /// Backward induction over precomputed successors.
    pub fn solve(&self, task: &dyn Task, successors: &Successors) -> Plan {
        match successors {
            Successors::D2(s) => self.solve_with(task, s),
            Successors::D3(s) => self.solve_with(task, s),
            Successors::D4(s) => self.solve_with(task, s),
        }
    }

    /// Discretise and solve in one call.
    pub fn plan(&self, task: &dyn Task, model: &dyn Dynamics) -> Result<Plan, PlanError> {
        Ok(self.solve(task, &self.successors(task, model)?))
    }

    /// The one backward-induction loop, for any [`Backup`].
    pub fn solve_with<B: Backup>(&self, task: &dyn Task, backup: &B) -> Plan {
        let actions = task.actions().len();
        let n = self.grid.len();
        // Per node: its reward, or NaN for terminal nodes (value always 0).
        let mut reward = vec![0f32; n];
        let dim = task.state_dim();
        reward
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, chunk)| {
                let mut states = vec![0.0; chunk.len() * dim];
                self.grid.node_states(c * CHUNK, &mut states);
                let mut rewards = vec![0.0; chunk.len()];
                let mut terminal = vec![false; chunk.len()];
                task.reward_batch(&states, &mut rewards);
                task.terminal_batch(&states, &mut terminal);
                for ((r, &value), &terminal) in chunk.iter_mut().zip(&rewards).zip(&terminal) {
                    *r = if terminal { f32::NAN } else { value as f32 };
                }
            });
        let mut v = vec![0f32; n + zero_padding(&self.grid)];
        let mut next = v.clone();
        let stationary = backup.stationary();
        let blocks = n.div_ceil(SKIP_BLOCK);
        let inputs = stationary
            .then(|| BlockInputs::of(backup, &reward))
            .flatten();
        // Per block: whether its values changed in the last sweep (tracked
        // when blocks can be skipped, or on a sweep that checks for the
        // fixed point; all, before the first sweep), and the one value all
        // its nodes hold, if they do (tracked when blocks can be skipped).
        let mut state = vec![BlockState::UNKNOWN; blocks];
        let mut state_next = state.clone();
        let mut summary = SweepSummary::default();
        let (mut sweeps, mut node_backups) = (0, 0u64);
        for k in 0..self.horizon.saturating_sub(1) {
            let check = stationary && k % CHECK_EVERY == CHECK_EVERY - 1;
            let (v_now, state_now) = (&v, &state);
            if inputs.is_some() {
                summary.update(state_now);
            }
            let last = inputs.as_ref().map(|_| LastSweep {
                states: state_now,
                summary: &summary,
            });
            // The first sweep computes everything (below, `k > 0`): a
            // block reading only terminal successors has no inputs, but
            // its values change.
            node_backups += next[..n]
                .par_chunks_mut(CHUNK)
                .zip(state_next.par_chunks_mut(CHUNK / SKIP_BLOCK))
                .enumerate()
                .map(|(c, (out, states))| {
                    let first = c * (CHUNK / SKIP_BLOCK);
                    let mut steps = [BlockStep::Sweep; CHUNK / SKIP_BLOCK];
                    let steps = &mut steps[..states.len()];
                    // One look for a chunk that settled or moves in lockstep.
                    match (&inputs, &last) {
                        (Some(inputs), Some(last)) if k > 0 => {
                            match inputs.chunk_step(c, last, backup) {
                                Some(whole) => steps.fill(whole),
                                None => {
                                    for (j, step) in steps.iter_mut().enumerate() {
                                        *step = inputs.step(first + j, last, backup);
                                    }
                                }
                            }
                        }
                        _ => {}
                    }
                    let mut backed_up = 0;
                    let mut j = 0;
                    while j < states.len() {
                        // Blocks alike are handled as one run, so the
                        // vector kernels run long loops where everything
                        // changes.
                        let this = steps[j];
                        let run = (j + 1..states.len())
                            .find(|&i| steps[i] != this)
                            .unwrap_or(states.len());
                        let (from, to) = (j * SKIP_BLOCK, (run * SKIP_BLOCK).min(out.len()));
                        let start = c * CHUNK + from;
                        let (out, old) = (&mut out[from..to], &v_now[start..start + to - from]);
                        if this == BlockStep::Sweep {
                            backup.sweep(start, &reward, v_now, out, actions, k);
                            backed_up += out.len() as u64;
                        }
                        if let BlockStep::Fill(value) = this {
                            out.fill(value);
                        }
                        let blocks = out.chunks_mut(SKIP_BLOCK).zip(old.chunks(SKIP_BLOCK));
                        for ((state, before), (out, old)) in states[j..run]
                            .iter_mut()
                            .zip(&state_now[first + j..])
                            .zip(blocks)
                        {
                            *state = match this {
                                BlockStep::Sweep if inputs.is_some() => BlockState::of(out, old),
                                BlockStep::Sweep => BlockState {
                                    changed: check && changed(out, old),
                                    constant: None,
                                },
                                BlockStep::Keep => {
                                    // Its values stay; `out` holds them
                                    // unless they changed in the last sweep.
                                    if before.changed {
                                        out.copy_from_slice(old);
                                    }
                                    BlockState {
                                        changed: false,
                                        ..*before
                                    }
                                }
                                BlockStep::Fill(value) => BlockState {
                                    changed: before.constant.map(f32::to_bits)
                                        != Some(value.to_bits()),
                                    constant: Some(value),
                                },
                            };
                        }
                        j = run;
                    }
                    backed_up
                })
                .sum::<u64>();
            std::mem::swap(&mut v, &mut next);
            std::mem::swap(&mut state, &mut state_next);
            sweeps += 1;
            if check && !state.iter().any(|s| s.changed) {
                break;
            }
        }
        Plan {
            grid: self.grid.clone(),
            values: v,
            horizon: self.horizon,
            sweeps,
            node_backups,
        }
    }
}

/// What a sweep knows of a block of [`SKIP_BLOCK`] nodes after it.
#[derive(Clone, Copy, Debug)]
struct BlockState {
    /// Whether the sweep changed any of its values.
    changed: bool,
    /// The value every node of the block holds, if one does (bitwise).
    constant: Option<f32>,
}

impl BlockState {
    /// Before the first sweep: every block to compute.
    const UNKNOWN: Self = Self {
        changed: true,
        constant: None,
    };

    /// A block swept from `old` to `new`.
    fn of(new: &[f32], old: &[f32]) -> Self {
        // One branch-free pass for both.
        let first = new[0].to_bits();
        let (diff, spread) = new.iter().zip(old).fold((0, 0), |(diff, spread), (a, b)| {
            (
                diff | (a.to_bits() ^ b.to_bits()),
                spread | (a.to_bits() ^ first),
            )
        });
        Self {
            changed: diff != 0,
            constant: (spread == 0).then_some(new[0]),
        }
    }
}

/// How a sweep computes a block's values. Fills are equal when their
/// values' bits are.
#[derive(Clone, Copy, Debug)]
enum BlockStep {
    /// Through the backup.
    Sweep,
    /// None of its inputs changed: its values stay.
    Keep,
    /// Its inputs all hold one value and its nodes one reward: each node's
    /// value is this.
    Fill(f32),
}

impl PartialEq for BlockStep {
    fn eq(&self, other: &Self) -> bool {
        match (self, other) {
            (Self::Fill(a), Self::Fill(b)) => a.to_bits() == b.to_bits(),
            (Self::Sweep, Self::Sweep) | (Self::Keep, Self::Keep) => true,
            _ => false,
        }
    }
}

/// Per block of [`SKIP_BLOCK`] nodes, what its sweep reads, from
/// [`Backup::reads`]: the blocks holding its inputs, as ascending runs of
/// consecutive blocks, and the reward its nodes share if they share one,
/// are not terminal and read no terminal successor (what a block needs
/// for [`BlockStep::Fill`]).
struct BlockInputs {
    /// Block `b`'s inputs are the runs `runs[offsets[b]..offsets[b + 1]]`,
    /// each `start..end` in blocks.
    offsets: Vec<usize>,
    runs: Vec<(u32, u32)>,
    shared_reward: Vec<Option<f32>>,
    /// Per chunk of [`CHUNK`] nodes: the span of blocks its blocks read
    /// (from the lowest run's start to the highest run's end), and the
    /// reward all its blocks share for a fill, if they share one.
    chunks: Vec<((u32, u32), Option<f32>)>,
}

/// One block's input runs and shared reward, as [`BlockInputs`] keeps them.
type OneBlock = (Vec<(u32, u32)>, Option<f32>);

impl BlockInputs {
    /// `None` when the backup cannot tell what it reads. `reward` is the
    /// sweep's (NaN at terminal nodes).
    fn of<B: Backup + ?Sized>(backup: &B, reward: &[f32]) -> Option<Self> {
        let nodes = reward.len();
        let blocks = nodes.div_ceil(SKIP_BLOCK);
        let per_block: Vec<Option<OneBlock>> = reward
            .par_chunks(SKIP_BLOCK)
            .enumerate()
            .map_init(
                || vec![0u64; blocks.div_ceil(64)],
                |read_blocks, (b, rewards)| {
                    // The blocks read, marked in a bitmap, then collected
                    // (and the bitmap cleared) between the lowest and highest.
                    let (mut lo, mut hi, mut reads_terminal) = (usize::MAX, 0, false);
                    let known = backup.reads(b * SKIP_BLOCK, rewards.len(), &mut |i| {
                        if i >= nodes {
                            reads_terminal = true;
                        } else {
                            let block = i / SKIP_BLOCK;
                            read_blocks[block / 64] |= 1 << (block % 64);
                            lo = lo.min(block);
                            hi = hi.max(block);
                        }
                    });
                    let mut runs: Vec<(u32, u32)> = Vec::new();
                    for block in lo..=hi.min(blocks.saturating_sub(1)) {
                        let (word, bit) = (block / 64, 1 << (block % 64));
                        if read_blocks[word] & bit != 0 {
                            read_blocks[word] &= !bit;
                            match runs.last_mut() {
                                Some(run) if run.1 as usize == block => run.1 += 1,
                                _ => runs.push((block as u32, block as u32 + 1)),
                            }
                        }
                    }
                    let r = rewards[0];
                    let shared = !reads_terminal
                        && !r.is_nan()
                        && rewards.iter().all(|x| x.to_bits() == r.to_bits());
                    known.then_some((runs, shared.then_some(r)))
                },
            )
            .collect();
        let mut offsets = vec![0];
        let mut runs = Vec::new();
        let mut shared_reward = Vec::with_capacity(per_block.len());
        for block in per_block {
            let (block, shared) = block?;
            runs.extend(block);
            offsets.push(runs.len());
            shared_reward.push(shared);
        }
        let per_chunk = CHUNK / SKIP_BLOCK;
        let chunks = (0..blocks.div_ceil(per_chunk))
            .map(|c| {
                let members = c * per_chunk..((c + 1) * per_chunk).min(blocks);
                let runs = members.clone().filter_map(|b| {
                    let runs = &runs[offsets[b]..offsets[b + 1]];
                    Some((runs.first()?.0, runs.last()?.1))
                });
                let span = runs
                    .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
                    .unwrap_or((0, 0));
                let r = shared_reward[members.start];
                let shared = members.map(|b| shared_reward[b].map(f32::to_bits));
                let reward = r.filter(|_| shared.clone().all(|x| x == r.map(f32::to_bits)));
                (span, reward)
            })
            .collect();
        Some(Self {
            offsets,
            runs,
            shared_reward,
            chunks,
        })
    }

    /// Chunk `c`'s step when one step serves all its blocks: kept when
    /// nothing it reads changed, filled when all it reads holds one value
    /// and its blocks share a reward (`None`: ask block by block).
    fn chunk_step<B: Backup + ?Sized>(
        &self,
        c: usize,
        last: &LastSweep,
        backup: &B,
    ) -> Option<BlockStep> {
        let ((start, end), reward) = self.chunks[c];
        if !last.changed_in(start, end) {
            return Some(BlockStep::Keep);
        }
        let r = reward?;
        let e = backup.expected_of_constant(last.constant_over(start, end)?)?;
        Some(BlockStep::Fill(r + e))
    }

    /// Block `b`'s step, given what the last sweep left (`last`).
    fn step<B: Backup + ?Sized>(&self, b: usize, last: &LastSweep, backup: &B) -> BlockStep {
        let runs = &self.runs[self.offsets[b]..self.offsets[b + 1]];
        let (Some(&(first, _)), Some(&(_, end))) = (runs.first(), runs.last()) else {
            return BlockStep::Keep;
        };
        // The whole span first (one look where a region has settled or
        // moves in lockstep), then run by run.
        if !last.changed_in(first, end) || !runs.iter().any(|&(s, e)| last.changed_in(s, e)) {
            return BlockStep::Keep;
        }
        let Some(r) = self.shared_reward[b] else {
            return BlockStep::Sweep;
        };
        let shared = last.constant_over(first, end).or_else(|| {
            let mut shared: Option<f32> = None;
            for &(s, e) in runs {
                let c = last.constant_over(s, e)?;
                if shared.is_some_and(|d| d.to_bits() != c.to_bits()) {
                    return None;
                }
                shared = Some(c);
            }
            shared
        });
        match shared.and_then(|c| backup.expected_of_constant(c)) {
            Some(e) => BlockStep::Fill(r + e),
            None => BlockStep::Sweep,
        }
    }
}

/// The blocks' states after a sweep, summarised so that a run of blocks
/// is asked about in constant time: how many blocks before each changed,
/// and for each the first block of the longest stretch ending at it whose
/// blocks all hold one same value.
struct LastSweep<'a> {
    states: &'a [BlockState],
    summary: &'a SweepSummary,
}

/// [`LastSweep`]'s counts, kept from sweep to sweep (one pass per sweep
/// rewrites them in place).
#[derive(Default)]
struct SweepSummary {
    changed_before: Vec<u32>,
    constant_from: Vec<u32>,
}

impl SweepSummary {
    fn update(&mut self, states: &[BlockState]) {
        let blocks = states.len();
        self.changed_before.resize(blocks + 1, 0);
        self.constant_from.resize(blocks, 0);
        let (mut count, mut from, mut previous) = (0, 0, None);
        for (b, state) in states.iter().enumerate() {
            count += state.changed as u32;
            self.changed_before[b + 1] = count;
            let bits = state.constant.map(f32::to_bits);
            if bits.is_none() || bits != previous {
                from = b as u32;
            }
            self.constant_from[b] = from;
            previous = bits;
        }
    }
}

impl LastSweep<'_> {
    /// Whether any of the blocks `start..end` changed.
    fn changed_in(&self, start: u32, end: u32) -> bool {
        let before = &self.summary.changed_before;
        before[end as usize] > before[start as usize]
    }

    /// The value all of the blocks `start..end` hold, if they hold one.
    fn constant_over(&self, start: u32, end: u32) -> Option<f32> {
        let last = end as usize - 1;
        if self.summary.constant_from[last] <= start {
            self.states[last].constant
        } else {
            None
        }
    }
}

/// [`Backup::sweep`]'s default, row by row. Not inlined into the caller on
/// purpose: as a function of its own, its reference arguments carry
/// no-alias information, so the backup's fields stay in registers while
/// `out` is written. `A` is the action count when known at compile time, 0
/// otherwise.
#[inline(never)]
fn sweep_rows<B: Backup + ?Sized, const A: usize>(
    backup: &B,
    start: usize,
    reward: &[f32],
    v: &[f32],
    out: &mut [f32],
    actions: usize,
    k: usize,
) {
    let actions = if A > 0 { A } else { actions };
    for (i, o) in out.iter_mut().enumerate() {
        let node = start + i;
        let r = reward[node];
        *o = if r.is_nan() {
            0.0
        } else {
            let row = node * actions;
            let mut best = backup.expected(row, v, k);
            for a in 1..actions {
                let q = backup.expected(row + a, v, k);
                if q > best {
                    best = q;
                }
            }
            r + best
        };
    }
}

/// Whether any value of a sweep's output `new` differs bitwise from its
/// input `old`. A pass of its own, so the sweep loop stays as tight as
/// without it: blocks of 64 values compared without branches (vectorised),
/// up to the first block with a change.
fn changed(new: &[f32], old: &[f32]) -> bool {
    new.chunks(64).zip(old.chunks(64)).any(|(new, old)| {
        new.iter()
            .zip(old)
            .fold(0, |diff, (a, b)| diff | (a.to_bits() ^ b.to_bits()))
            != 0
    })
}

/// A solved plan: `V_{T-1}` on the grid.
#[derive(Clone, Debug)]
pub struct Plan {
    grid: Grid,
    /// `V_{T-1}` at the nodes, followed by the block of zeros that terminal
    /// successors point at.
    values: Vec<f32>,
    horizon: usize,
    /// Sweeps run: `T - 1`, or fewer when a stationary backup reached its
    /// fixed point.
    sweeps: usize,
    /// Nodes backed up, summed over the sweeps: `sweeps x nodes` less the
    /// blocks skipped because their inputs had not changed.
    node_backups: u64,
}

impl Plan {
    /// The grid the values live on (the planner's).
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// Sweeps backward induction ran (at most `T - 1`; fewer when a sweep
    /// changed nothing, see [`Backup::stationary`]).
    pub fn sweeps(&self) -> usize {
        self.sweeps
    }

    /// Nodes backward induction backed up, over all its sweeps (at most
    /// `sweeps x nodes`; fewer where blocks whose inputs had not changed
    /// were skipped, see [`Backup::reads`]).
    pub fn node_backups(&self) -> u64 {
        self.node_backups
    }

    /// `V_{T-1}` at every node.
    pub fn values(&self) -> &[f32] {
        &self.values[..self.grid.len()]
    }

    /// `V_{T-1}` interpolated at a continuous state.
    pub fn value_at(&self, s: &[f64]) -> f64 {
        self.grid.interpolate(&self.values, s) as f64
    }

    /// `argmax_a E[V_{T-1}(succ(node, a))]` under `backup` (lowest index on
    /// ties): how a policy over a discrete model acts at a node.
    pub fn best_action<B: Backup>(&self, backup: &B, node: usize, actions: usize) -> usize {
        let k = self.horizon.saturating_sub(1);
        let row = node * actions;
        let mut best = (0, backup.expected(row, &self.values, k));
        for a in 1..actions {
            let q = backup.expected(row + a, &self.values, k);
            if q > best.1 {
                best = (a, q);
            }
        }
        best.0
    }

    /// The greedy policy of this plan through `model` (one-step lookahead).
    pub fn policy<'a>(
        &'a self,
        task: &'a dyn Task,
        model: &'a dyn Dynamics,
    ) -> LookaheadPolicy<'a> {
        LookaheadPolicy {
            plan: self,
            task,
            model,
        }
    }
}

/// Acts on a continuous state by `argmax_a V(f(s, a))`, with the model
/// the plan was made for; terminal successors count as 0; ties go to the
/// lowest action index. Periodic dimensions of the state and of its
/// successors are wrapped into their box, as the planner's are, so a model
/// written for the box is only ever asked about states in it.
pub struct LookaheadPolicy<'a> {
    plan: &'a Plan,
    task: &'a dyn Task,
    model: &'a dyn Dynamics,
}

impl LookaheadPolicy<'_> {
    /// `argmax_a V(next_a)` over one state's successors (`next`, one row
    /// per action) with terminal successors at 0; ties to the lowest index.
    fn best(&self, next: &[f64], terminal: &[bool]) -> usize {
        let d = next.len() / terminal.len();
        let mut best = (0, f64::NEG_INFINITY);
        for (a, (next, &terminal)) in next.chunks_exact(d).zip(terminal).enumerate() {
            let q = if terminal {
                0.0
            } else {
                self.plan.value_at(next)
            };
            if q > best.1 {
                best = (a, q);
            }
        }
        best.0
    }
}

impl Policy for LookaheadPolicy<'_> {
    fn act(&self, s: &[f64]) -> usize {
        // Every action's successor in one model call, on the stack: a
        // planned state has at most 4 dimensions (the grid's) and 21 actions.
        const ROWS: usize = *ACTION_COUNT_RANGE.end();
        let (actions, d) = (self.task.actions().len(), s.len());
        let mut states = [0.0; ROWS * *GRID_DIMS.end()];
        for row in states[..actions * d].chunks_exact_mut(d) {
            row.copy_from_slice(s);
        }
        let space = self.task.state_space();
        space.wrap_rows(&mut states[..actions * d]);
        let acts: [usize; ROWS] = std::array::from_fn(|a| a);
        let mut next = [0.0; ROWS * *GRID_DIMS.end()];
        let next = &mut next[..actions * d];
        self.model
            .step_batch(&states[..actions * d], &acts[..actions], next);
        space.wrap_rows(next);
        let mut terminal = [false; ROWS];
        let terminal = &mut terminal[..actions];
        self.task.terminal_batch(next, terminal);
        self.best(next, terminal)
    }

    /// Every action's successor of a block of states in one model call
    /// (blocks of the model's `batch_rows`), then the same choice as `act`.
    fn act_batch(&self, states: &[f64], out: &mut [usize]) {
        let actions = self.task.actions().len();
        let d = states.len() / out.len().max(1);
        let block = (self.model.batch_rows() / actions).max(1);
        let space = self.task.state_space();
        let acts: Vec<usize> = (0..block.min(out.len()) * actions)
            .map(|r| r % actions)
            .collect();
        for (states, out) in states.chunks(block * d).zip(out.chunks_mut(block)) {
            let rows = out.len() * actions;
            let mut repeated = Vec::with_capacity(rows * d);
            for s in states.chunks_exact(d) {
                for _ in 0..actions {
                    repeated.extend_from_slice(s);
                }
            }
            space.wrap_rows(&mut repeated);
            let mut next = vec![0.0; rows * d];
            self.model.step_batch(&repeated, &acts[..rows], &mut next);
            space.wrap_rows(&mut next);
            let mut terminal = vec![false; rows];
            self.task.terminal_batch(&next, &mut terminal);
            for ((o, next), terminal) in out
                .iter_mut()
                .zip(next.chunks_exact(actions * d))
                .zip(terminal.chunks_exact(actions))
            {
                *o = self.best(next, terminal);
            }
        }
    }

    fn batch_rows(&self) -> usize {
        self.model.batch_rows()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Axis;
    use crate::rng::SimRng;
    use crate::task::{ActionSet, StateSpace};

    /// A 2-D toy: move along a lattice; the goal is `x >= 1`. Rewards vary
    /// with the state so that ties are rare and values are informative.
    struct Toy {
        space: StateSpace,
        actions: ActionSet,
        horizon: usize,
        step: [f64; 2],
        exact: bool,
    }

    impl Toy {
        fn new(horizon: usize, exact: bool) -> Self {
            Self {
                space: StateSpace::new(&["x", "y"], &[0.0, 0.0], &[1.0, 1.0]),
                actions: ActionSet::new(vec![0.0, 1.0, 2.0]),
                horizon,
                step: [0.25, 0.5],
                exact,
            }
        }
    }

    impl Task for Toy {
        fn state_space(&self) -> &StateSpace {
            &self.space
        }
        fn actions(&self) -> &ActionSet {
            &self.actions
        }
        fn reward(&self, s: &[f64]) -> f64 {
            -1.0 + 0.3 * s[1] - 0.2 * s[0] * s[1]
        }
        fn reward_bounds(&self) -> (f64, f64) {
            (-1.0, -0.7)
        }
        fn is_terminal(&self, s: &[f64]) -> bool {
            s[0] >= 1.0
        }
        fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) {
            s.fill(0.0);
        }
        fn horizon(&self) -> usize {
            self.horizon
        }
    }

    impl Dynamics for Toy {
        fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
            // Action 0: right; 1: up (wrapping); 2: stay. Off-lattice moves
            // when `exact` is false, to exercise interpolation.
            let jitter = if self.exact { 0.0 } else { 0.07 };
            match a {
                0 => {
                    next[0] = s[0] + self.step[0] - jitter;
                    next[1] = s[1] + jitter;
                }
                1 => {
                    next[0] = s[0] + jitter;
                    next[1] = if s[1] + self.step[1] > 1.0 {
                        0.0
                    } else {
                        s[1] + self.step[1]
                    };
                }
                _ => next.copy_from_slice(s),
            }
        }
    }

    fn toy_grid() -> GridSpec {
        GridSpec::new(
            vec![
                Axis {
                    dim: 0,
                    lo: 0.0,
                    hi: 1.0,
                    points: 5,
                },
                Axis {
                    dim: 1,
                    lo: 0.0,
                    hi: 1.0,
                    points: 3,
                },
            ],
            vec![0.0, 0.0],
        )
    }

    /// Brute force 1: on lattice-exact dynamics, the value of a node is the
    /// best return over every action sequence, by enumeration.
    fn enumerate(task: &Toy, s: &[f64], steps: usize) -> f64 {
        if task.is_terminal(s) || steps == 0 {
            return 0.0;
        }
        let mut best = f64::NEG_INFINITY;
        let mut next = [0.0; 2];
        for a in 0..3 {
            task.step(s, a, &mut next);
            best = best.max(enumerate(task, &next, steps - 1));
        }
        task.reward(s) + best
    }

    #[test]
    fn backward_induction_equals_enumeration_on_exact_lattice() {
        let toy = Toy::new(6, true);
        let vi = ValueIteration::new(toy_grid(), &toy).unwrap();
        let plan = vi.plan(&toy, &toy).unwrap();
        let mut s = [0.0; 2];
        for n in 0..vi.grid().len() {
            vi.grid().node_state(n, &mut s);
            let want = enumerate(&toy, &s, toy.horizon - 1);
            assert!(
                (plan.values()[n] as f64 - want).abs() < 1e-5,
                "node {n}: {} vs {want}",
                plan.values()[n]
            );
        }
    }

    /// Brute force 2: a direct, allocation-heavy transcription of the
    /// recursion with interpolation weights computed from scratch.
    fn naive_values(task: &Toy, grid: &Grid, sweeps: usize) -> Vec<f64> {
        let axes = grid.axes();
        let interp = |v: &[f64], s: &[f64]| -> f64 {
            let mut total = 0.0;
            for c in 0..4usize {
                let mut w = 1.0;
                let mut idx = [0usize; 2];
                for j in 0..2 {
                    let h = (axes[j].hi - axes[j].lo) / (axes[j].points - 1) as f64;
                    let u = ((s[j] - axes[j].lo) / h).clamp(0.0, (axes[j].points - 1) as f64);
                    let k = (u.floor() as usize).min(axes[j].points - 2);
                    let t = u - k as f64;
                    let up = c >> j & 1 == 1;
                    idx[j] = k + up as usize;
                    w *= if up { t } else { 1.0 - t };
                }
                total += w * v[idx[0] * axes[1].points + idx[1]];
            }
            total
        };
        let mut v = vec![0.0; grid.len()];
        let mut s = [0.0; 2];
        let mut next = [0.0; 2];
        for _ in 0..sweeps {
            let mut new = vec![0.0; grid.len()];
            for (n, out) in new.iter_mut().enumerate() {
                grid.node_state(n, &mut s);
                if task.is_terminal(&s) {
                    continue;
                }
                let best = (0..3)
                    .map(|a| {
                        task.step(&s, a, &mut next);
                        if task.is_terminal(&next) {
                            0.0
                        } else {
                            interp(&v, &next)
                        }
                    })
                    .fold(f64::NEG_INFINITY, f64::max);
                *out = task.reward(&s) + best;
            }
            v = new;
        }
        v
    }

    #[test]
    fn fast_path_matches_naive_interpolating_recursion() {
        let toy = Toy::new(9, false);
        let vi = ValueIteration::new(toy_grid(), &toy).unwrap();
        let plan = vi.plan(&toy, &toy).unwrap();
        let want = naive_values(&toy, vi.grid(), toy.horizon - 1);
        for (n, (&a, &b)) in plan.values().iter().zip(&want).enumerate() {
            assert!((a as f64 - b).abs() < 1e-4, "node {n}: {a} vs {b}");
        }
    }

    /// Delegates to a backup but claims to depend on `k`, so
    /// `solve_with` runs every sweep: the oracle for the early stop.
    struct FullLoop<'a, B>(&'a B);

    impl<B: Backup> Backup for FullLoop<'_, B> {
        fn expected(&self, row: usize, v: &[f32], k: usize) -> f32 {
            self.0.expected(row, v, k)
        }
    }

    /// The early stop is exact: stopping when a sweep changes nothing gives
    /// the bit-identical values of all `T - 1` sweeps, both when it
    /// triggers (every node reaches the goal well within the horizon on
    /// the exact lattice) and when it does not.
    #[test]
    fn early_stop_is_bit_identical_to_the_full_loop() {
        for (horizon, exact) in [(40, true), (40, false), (6, true)] {
            let toy = Toy::new(horizon, exact);
            let vi = ValueIteration::new(toy_grid(), &toy).unwrap();
            let Successors::D2(succ) = vi.successors(&toy, &toy).unwrap() else {
                unreachable!("a 2-D grid")
            };
            let early = vi.solve_with(&toy, &succ);
            let full = vi.solve_with(&toy, &FullLoop(&succ));
            assert_eq!(full.sweeps(), horizon - 1);
            let bits = |p: &Plan| p.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&early),
                bits(&full),
                "horizon {horizon}, exact {exact}"
            );
            if exact && horizon == 40 {
                assert!(early.sweeps() < horizon - 1, "{} sweeps", early.sweeps());
            }
        }
    }

    /// Runs every kernel this CPU has (the dispatched one, each vector
    /// loop explicitly) and the scalar loop over the same random cells, at
    /// lengths that leave a tail: each kernel's name and values, and the
    /// scalar loop's values.
    fn vector_and_scalar_runs<const D: usize>(
        seed: u64,
        len: usize,
        first: bool,
    ) -> (Vec<(&'static str, Vec<u32>)>, Vec<u32>) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        // A grid's strides: the last axis has stride 1.
        let mut strides = [1usize; 4];
        for j in (0..D - 1).rev() {
            strides[j] = strides[j + 1] * [5, 7, 9, 11][j + 1];
        }
        let mut offs = [0usize; 16];
        for (c, o) in offs.iter_mut().enumerate().take(1 << D) {
            *o = (0..D).filter(|j| c >> j & 1 == 1).map(|j| strides[j]).sum();
        }
        let values = offs[(1 << D) - 1] + 400;
        // Negative and positive values, and equal neighbours (ties).
        let v: Vec<f32> = (0..values)
            .map(|_| rng.random_range(-8i32..8) as f32 * 0.37)
            .collect();
        let base: Vec<u32> = (0..len).map(|_| rng.random_range(0..400u32)).collect();
        let frac: [Vec<f32>; D] =
            std::array::from_fn(|_| (0..len).map(|_| rng.random::<f32>()).collect());
        let run = CellRun::<D> {
            base: &base,
            frac: std::array::from_fn(|j| &frac[j][..]),
            offs: &offs,
        };
        let start: Vec<f32> = (0..len).map(|_| rng.random_range(-3.0..3.0)).collect();
        let bits = |x: Vec<f32>| x.into_iter().map(f32::to_bits).collect();
        // SAFETY (every call): every base is below 400 and the value vector
        // is longer than 400 plus the last corner's offset.
        let kernel = |name, f: &dyn Fn(&mut [f32])| {
            let mut out = start.clone();
            f(&mut out);
            (name, bits(out))
        };
        let mut kernels = vec![kernel("dispatched", &|o| unsafe {
            run.expected_into(&v, o, first)
        })];
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx2") {
                kernels.push(kernel("avx2", &|o| unsafe {
                    run.expected_into_avx2(&v, o, first)
                }));
            }
            if is_x86_feature_detected!("avx512f") {
                kernels.push(kernel("avx512", &|o| unsafe {
                    run.expected_into_avx512(&v, o, first)
                }));
            }
        }
        let scalar = kernel("scalar", &|o| unsafe {
            run.expected_into_scalar(&v, o, first, 0)
        });
        (kernels, scalar.1)
    }

    proptest::proptest! {
        /// Every vectorised sweep (AVX2 and AVX-512 gathers on x86-64, where
        /// the CPU has them) gives the scalar loop's values bit for bit, for
        /// every grid dimension, with and without a running maximum,
        /// including the scalar tail.
        #[test]
        fn vector_sweep_is_bit_identical_to_the_scalar_loop(seed in 0u64..1000, len in 0usize..70, first: bool) {
            for (kernels, scalar) in [
                vector_and_scalar_runs::<2>(seed, len, first),
                vector_and_scalar_runs::<3>(seed, len, first),
                vector_and_scalar_runs::<4>(seed, len, first),
            ] {
                for (name, values) in kernels {
                    proptest::prop_assert_eq!(&values, &scalar, "{}", name);
                }
            }
        }
    }

    /// Every built-in domain's plan (2-, 3- and 4-axis grids) through the
    /// vectorised sweep equals the row-by-row default loop bit for bit,
    /// at the centre of its model class's box, through each kernel this CPU
    /// has in turn (the scalar loop, AVX2, AVX-512), not only the fastest.
    #[test]
    fn vectorised_plans_of_every_builtin_domain_equal_the_row_by_row_loop() {
        let kernels = Kernel::available();
        for &kernel in &kernels {
            forced_kernel::set(Some(kernel));
            plans_equal_the_row_by_row_loop(&format!("{kernel:?}"));
        }
        forced_kernel::set(None);
        #[cfg(target_arch = "x86_64")]
        assert!(
            !is_x86_feature_detected!("avx2") || kernels.contains(&Kernel::Avx2),
            "the AVX2 kernel was not run on a CPU that has it"
        );
        eprintln!("kernels checked: {kernels:?}");
    }

    fn plans_equal_the_row_by_row_loop(kernel: &str) {
        use crate::domains::registry::Registry;
        use crate::task::Bound;
        let registry = Registry::builtin();
        let mut dims = Vec::new();
        for name in ["mountain-car", "cart-pole", "hydro-cart-pole"] {
            let built = registry.build(name, Default::default()).unwrap();
            let d = &built.domain;
            let (task, class) = (d.task(), d.model_class());
            let theta: Vec<f64> = class.params().iter().map(|p| 0.5 * (p.lo + p.hi)).collect();
            let model = Bound {
                class,
                theta: &theta,
            };
            let vi = ValueIteration::new(d.grid(), task).unwrap();
            let succ = vi.successors(task, &model).unwrap();
            let bits = |p: Plan| p.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            let (fast, rows) = match &succ {
                Successors::D2(s) => (vi.solve_with(task, s), vi.solve_with(task, &FullLoop(s))),
                Successors::D3(s) => (vi.solve_with(task, s), vi.solve_with(task, &FullLoop(s))),
                Successors::D4(s) => (vi.solve_with(task, s), vi.solve_with(task, &FullLoop(s))),
            };
            assert!(
                rows.values.iter().any(|&v| v != 0.0),
                "{name}: a trivial plan"
            );
            assert_eq!(bits(fast), bits(rows), "{name}, kernel {kernel}");
            dims.push(vi.grid().dims());
        }
        dims.sort();
        assert_eq!(dims, [2, 3, 4], "every kernel width is covered");
    }

    /// The plan through `succ` with blocks skipped and filled, and the
    /// same plan through every sweep of every node (`FullLoop` reports no
    /// reads, so nothing is skipped), as bits.
    fn skipping_and_full_loop(
        vi: &ValueIteration,
        task: &dyn Task,
        succ: &Successors,
    ) -> (Plan, Vec<u32>, Vec<u32>) {
        let bits = |p: &Plan| p.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let (fast, full) = match succ {
            Successors::D2(s) => (vi.solve_with(task, s), vi.solve_with(task, &FullLoop(s))),
            Successors::D3(s) => (vi.solve_with(task, s), vi.solve_with(task, &FullLoop(s))),
            Successors::D4(s) => (vi.solve_with(task, s), vi.solve_with(task, &FullLoop(s))),
        };
        let (a, b) = (bits(&fast), bits(&full));
        (fast, a, b)
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        /// Skipping a block whose inputs did not change, and filling one
        /// whose inputs hold one value, leave every value bit for bit what
        /// backward induction over every node computes: mountain car (2
        /// axes) and cart-pole (3) at random parameters of their classes,
        /// on small random grids, including models whose car never reaches
        /// the goal (whole regions then move in lockstep and are filled).
        #[test]
        fn skipping_unchanged_blocks_is_bit_identical_to_the_full_loop(
            u in proptest::collection::vec(0.0f64..1.0, 4),
            points in proptest::collection::vec(5usize..60, 3),
            horizon in 2usize..120,
        ) {
            use crate::domains::cart_pole::{CartPoleConfig, CartPoleDomain};
            use crate::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
            use crate::task::Bound;
            use crate::Domain;
            let car = MountainCarDomain::new(MountainCarConfig {
                grid_x: points[0] * 3,
                grid_v: points[1] * 2,
                horizon,
                ..MountainCarConfig::default()
            })
            .unwrap();
            let pole = CartPoleDomain::new(CartPoleConfig {
                grid_psi: points[0],
                grid_xdot: points[1] / 4 + 2,
                grid_psidot: points[2],
                horizon,
                ..CartPoleConfig::default()
            })
            .unwrap();
            for d in [&car as &dyn Domain, &pole] {
                let (task, class) = (d.task(), d.model_class());
                let theta: Vec<f64> = class
                    .params()
                    .iter()
                    .zip(&u)
                    .map(|(p, u)| p.lo + u * (p.hi - p.lo))
                    .collect();
                let vi = ValueIteration::new(d.grid(), task).unwrap();
                let model = Bound { class, theta: &theta };
                let succ = vi.successors(task, &model).unwrap();
                let (plan, fast, full) = skipping_and_full_loop(&vi, task, &succ);
                proptest::prop_assert_eq!(fast, full, "{} at {:?}", class.name(), theta);
                proptest::prop_assert!(plan.node_backups() <= (plan.sweeps() * vi.grid().len()) as u64);
            }
        }
    }

    /// What the skipping is for: a model whose car reaches the goal
    /// (mountain car's class at the true parameters) converges region by
    /// region, and one whose car never does (the ML fit of the paper's
    /// misspecified data) moves whole regions in lockstep; both plans
    /// back up under half of their sweeps' nodes, with the full loop's
    /// values.
    #[test]
    fn mountain_car_plans_back_up_a_fraction_of_their_nodes() {
        use crate::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
        use crate::task::Bound;
        use crate::Domain;
        let d = MountainCarDomain::new(MountainCarConfig::default()).unwrap();
        let vi = ValueIteration::new(d.grid(), d.task()).unwrap();
        for theta in [[-0.0025, 3.0], [-0.0073, 3.008]] {
            let model = Bound {
                class: d.model_class(),
                theta: &theta,
            };
            let succ = vi.successors(d.task(), &model).unwrap();
            let (plan, fast, full) = skipping_and_full_loop(&vi, d.task(), &succ);
            assert_eq!(fast, full, "theta {theta:?}");
            let dense = (plan.sweeps() * vi.grid().len()) as u64;
            eprintln!(
                "theta {theta:?}: {} of {dense} node backups",
                plan.node_backups()
            );
            assert!(
                plan.node_backups() * 2 < dense,
                "theta {theta:?}: {} of {dense} node backups",
                plan.node_backups()
            );
        }
    }

    /// The lookahead policy's batched acting (what MFMC uses for a model
    /// that pays per call) gives `act`'s action at every state, in blocks
    /// smaller and larger than the batch.
    #[test]
    fn lookahead_act_batch_equals_act_per_state() {
        use crate::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
        use crate::domains::Domain;
        use crate::task::Bound;
        let d = MountainCarDomain::new(MountainCarConfig::default()).unwrap();
        let theta = [-0.0025, 3.0];
        let model = Bound {
            class: d.model_class(),
            theta: &theta,
        };
        let vi = ValueIteration::new(d.grid(), d.task()).unwrap();
        let plan = vi.plan(d.task(), &model).unwrap();
        let policy = plan.policy(d.task(), &model);
        // 3000 states: two blocks of the native model's 4096 rows / 2 actions.
        let states: Vec<f64> = (0..3000)
            .flat_map(|i| {
                let u = (i as f64 * 0.618_034).fract();
                let w = (i as f64 * 0.414_214).fract();
                [-1.2 + 1.8 * u, -0.07 + 0.14 * w]
            })
            .collect();
        let want: Vec<usize> = states.chunks_exact(2).map(|s| policy.act(s)).collect();
        let mut got = vec![9; want.len()];
        policy.act_batch(&states, &mut got);
        assert_eq!(got, want);
        assert!(want.iter().any(|&a| a != want[0]), "a policy that varies");
    }

    #[test]
    fn ties_break_to_the_lowest_action() {
        // With horizon 1 every value is 0: all actions tie.
        let toy = Toy::new(1, true);
        let vi = ValueIteration::new(toy_grid(), &toy).unwrap();
        let plan = vi.plan(&toy, &toy).unwrap();
        assert_eq!(plan.policy(&toy, &toy).act(&[0.3, 0.3]), 0);
        assert_eq!(vi.backups(3), 0);
    }
}
