//! Model-free Monte Carlo policy evaluation (MFMC; Fonteneau et al. 2010,
//! the paper's Algorithm 1).
//!
//! MFMC rebuilds `p` artificial episodes of a policy from batch data: from
//! the current state it takes the policy's action, finds the nearest unused
//! transition under the domain's distance, collects that transition's
//! reward, jumps to its next state, and stops at a terminal transition or
//! after `T` steps. A transition is used at most once across all `p`
//! episodes of one estimate. The estimate is the mean of the `p` returns.
//!
//! [`MfmcIndex`] holds the data's kd-trees (one per action when actions
//! must match exactly, one over state and action otherwise); it is built
//! once per dataset and never mutated: each estimate works on removal state
//! of its own, so the dataset and index are unchanged after a call. The
//! estimator keeps a pool of those states (one per estimate in flight, so
//! concurrent calls never share one); a finished estimate resets its state
//! by its undo log ([`KdTree::reset`]) and returns it, sparing the next
//! call an allocation and initialisation the size of the index.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Mutex, PoisonError};

use rand::Rng;
use rayon::prelude::*;

use crate::config::{check, ConfigError};
use crate::dataset::Dataset;
use crate::distance::{ActionTerm, DistanceSpec};
use crate::kdtree::{KdTree, Removals};
use crate::lack_of_fit::OneStepResiduals;
use crate::monitor::{Interrupted, Monitor};
use crate::rng::{rng_for, SimRng, Stream};
use crate::stats::mean_and_standard_error;
use crate::task::{Dynamics, Policy, StateSpace, Task, DEFAULT_BATCH_ROWS};

/// What to do when the data cannot serve another match.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Exhaustion {
    /// Stop with [`MfmcError::OutOfData`].
    Fail,
    /// End the episode and count every remaining step at the task's worst
    /// reward; the estimate reports how many episodes this happened to.
    Pessimistic,
}

/// Settings of one MFMC estimator.
#[derive(Clone, Debug, PartialEq)]
pub struct MfmcConfig {
    /// Number of artificial episodes `p`.
    pub episodes: usize,
    /// What a step does when no unused transition is left for its action.
    pub on_exhausted: Exhaustion,
    /// Seed of the start states (common to every policy it evaluates).
    pub seed: u64,
    /// Keep the matched transitions of every episode (for plots).
    pub trace: bool,
}

impl Exhaustion {
    /// Both rules.
    pub const ALL: [Exhaustion; 2] = [Exhaustion::Fail, Exhaustion::Pessimistic];

    /// The name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Exhaustion::Fail => "fail",
            Exhaustion::Pessimistic => "pessimistic",
        }
    }

    /// A one-line description.
    pub fn summary(self) -> &'static str {
        match self {
            Exhaustion::Fail => "fail with an error",
            Exhaustion::Pessimistic => {
                "end the episode at the worst reward for the remaining steps (reported)"
            }
        }
    }
}

impl Default for MfmcConfig {
    fn default() -> Self {
        Self {
            episodes: 10,
            on_exhausted: Exhaustion::Fail,
            seed: 0,
            trace: false,
        }
    }
}

impl MfmcConfig {
    /// At least one episode (reported as field `episodes_p`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.episodes >= 1, "episodes_p", "must be >= 1")
    }
}

/// Why an index or an estimate could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MfmcError {
    /// Under [`Exhaustion::Fail`], a step found every transition it may
    /// match already used by this estimate.
    #[error(
        "MFMC ran out of data: episode {episode}, step {step} needs a transition with action {action} and none is left \
         ({available} such transitions in the dataset; p * T = {needed} steps may be needed); \
         use more data, fewer episodes (p), or the pessimistic exhaustion rule"
    )]
    OutOfData {
        /// Artificial episode, from 0.
        episode: usize,
        /// Step within the episode, from 0.
        step: usize,
        /// Index of the policy's action at that step.
        action: usize,
        /// Transitions that action may match in the whole dataset (all of
        /// them when actions are weighted rather than exact).
        available: usize,
        /// `p * T`, the most steps an estimate can take.
        needed: usize,
    },
    /// No transitions to index or probe.
    #[error("the dataset has no transitions")]
    Empty,
    /// The caller's [`Monitor`] asked a bootstrap to stop.
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
    /// Model-corrected MFMC: the correcting model predicted a non-finite
    /// state from an episode's state.
    #[error(
        "model-corrected MFMC: the correcting model predicted a non-finite state at episode {episode}, step {step}"
    )]
    CorrectionDiverged {
        /// Artificial episode, from 0.
        episode: usize,
        /// Step within the episode, from 0.
        step: usize,
    },
    /// The dataset's state dimension is not the task's.
    #[error("the dataset's states have dimension {got}, the distance expects {expected}")]
    Dimension {
        /// The task's state dimension.
        expected: usize,
        /// The dataset's.
        got: usize,
    },
    /// Invalid settings: the estimator's config or the distance.
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// One matched step of an artificial episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// Artificial episode, from 0.
    pub episode: usize,
    /// Step within the episode, from 0.
    pub step: usize,
    /// Index of the matched transition in the dataset.
    pub transition: usize,
    /// Distance from the query `(state, action)` to the transition's, under
    /// the index's distance.
    pub distance: f64,
}

/// The estimate and its diagnostics.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MfmcEstimate {
    /// Mean of the `p` episode returns: the estimate of the policy's return.
    #[serde(with = "crate::float_encoding")]
    pub mean_return: f64,
    /// Standard error over the `p` episode returns.
    #[serde(with = "crate::float_encoding")]
    pub standard_error: f64,
    /// Return of each artificial episode, in start-state order (including
    /// any pessimistic fill).
    #[serde(with = "crate::float_encoding::vec")]
    pub returns: Vec<f64>,
    /// Mean distance over all matched steps (0 if none).
    #[serde(with = "crate::float_encoding")]
    pub mean_match_distance: f64,
    /// Largest distance of any matched step (0 if none).
    #[serde(with = "crate::float_encoding")]
    pub max_match_distance: f64,
    /// Transitions consumed (= matched steps).
    pub transitions_used: usize,
    /// Episodes cut short by [`Exhaustion::Pessimistic`].
    pub exhausted_episodes: usize,
    /// Matches in order, when [`MfmcConfig::trace`] is set.
    #[serde(skip)]
    pub trace: Vec<Match>,
}

impl MfmcEstimate {
    /// Independent estimates of one policy (each on its own start states,
    /// with its own removal state) as one: every episode's return, and the
    /// match statistics over every matched step. `None` if `parts` is
    /// empty.
    pub fn pooled(parts: &[MfmcEstimate]) -> Option<MfmcEstimate> {
        if parts.is_empty() {
            return None;
        }
        let returns: Vec<f64> = parts
            .iter()
            .flat_map(|e| e.returns.iter().copied())
            .collect();
        let (mean_return, standard_error) = mean_and_standard_error(&returns);
        let transitions_used = parts.iter().map(|e| e.transitions_used).sum();
        let distance_sum: f64 = parts
            .iter()
            .map(|e| e.mean_match_distance * e.transitions_used as f64)
            .sum();
        Some(MfmcEstimate {
            mean_return,
            standard_error,
            returns,
            mean_match_distance: if transitions_used > 0 {
                distance_sum / transitions_used as f64
            } else {
                0.0
            },
            max_match_distance: parts
                .iter()
                .map(|e| e.max_match_distance)
                .fold(0.0, f64::max),
            transitions_used,
            exhausted_episodes: parts.iter().map(|e| e.exhausted_episodes).sum(),
            trace: Vec::new(),
        })
    }
}

/// The spatial index over a dataset under a distance.
#[derive(Clone)]
pub struct MfmcIndex {
    distance: DistanceSpec,
    /// The task's state space: which dimensions wrap, and where.
    space: StateSpace,
    /// State dimensions with non-zero weight.
    dims: Vec<usize>,
    /// One tree per action ([`ActionTerm::Exact`]) or a single tree.
    trees: Vec<KdTree>,
    /// Per transition: its tree and position there.
    position: Vec<(u32, u32)>,
}

impl MfmcIndex {
    /// Index every transition of `data` by its state and action under
    /// `distance`: one tree per action of `task` when actions must match
    /// exactly, else one tree with the weighted action value as a
    /// coordinate; zero-weight state dimensions are left out. A periodic
    /// dimension of the task's state space is a periodic coordinate of the
    /// trees (period `weight * (hi - lo)`), its values wrapped into
    /// `[lo, hi)` first, here and in every query. Errors if the
    /// distance does not fit the task, the data's dimension is not the
    /// task's, or the data is empty.
    pub fn new(data: &Dataset, task: &dyn Task, distance: DistanceSpec) -> Result<Self, MfmcError> {
        distance.validate(task.state_dim())?;
        if data.dim() != task.state_dim() {
            return Err(MfmcError::Dimension {
                expected: task.state_dim(),
                got: data.dim(),
            });
        }
        if data.is_empty() {
            return Err(MfmcError::Empty);
        }
        let dims: Vec<usize> = (0..data.dim())
            .filter(|&d| distance.weights[d] > 0.0)
            .collect();
        let action_values = task.actions().values().to_vec();
        let space = task.state_space().clone();
        let mut index = Self {
            distance,
            space,
            dims,
            trees: Vec::new(),
            position: vec![(0, 0); data.len()],
        };
        let groups = match index.distance.action {
            ActionTerm::Exact => task.actions().len(),
            ActionTerm::Weighted(_) => 1,
        };
        let k = index.coords_len();
        let mut points: Vec<Vec<f64>> = vec![Vec::new(); groups];
        let mut ids: Vec<Vec<u32>> = vec![Vec::new(); groups];
        let mut q = vec![0.0; k];
        for i in 0..data.len() {
            let a = data.action(i);
            index.coords(data.state(i), action_values[a], &mut q);
            let g = if groups == 1 { 0 } else { a };
            points[g].extend_from_slice(&q);
            ids[g].push(i as u32);
        }
        let periods = index.periods();
        // One tree per action, each a pure function of its points: built
        // side by side.
        index.trees = points
            .par_iter()
            .zip(&ids)
            .map(|(p, id)| KdTree::build_periodic(k, p, id, &periods))
            .collect();
        for (g, tree) in index.trees.iter().enumerate() {
            for pos in 0..tree.len() {
                index.position[tree.id(pos) as usize] = (g as u32, pos as u32);
            }
        }
        Ok(index)
    }

    fn coords_len(&self) -> usize {
        self.dims.len() + matches!(self.distance.action, ActionTerm::Weighted(_)) as usize
    }

    /// Per coordinate, its period in weighted units (`INFINITY` on a line:
    /// the action value and every non-periodic dimension).
    fn periods(&self) -> Vec<f64> {
        let mut periods = vec![f64::INFINITY; self.coords_len()];
        for (p, &d) in periods.iter_mut().zip(&self.dims) {
            if self.space.periodic[d] {
                *p = self.distance.weights[d] * self.space.range(d);
            }
        }
        periods
    }

    /// The weighted coordinates of `(s, action value)`, periodic dimensions
    /// wrapped into their box; [`periodic_l1`](crate::kdtree::periodic_l1)
    /// on them is the distance.
    fn coords(&self, s: &[f64], action_value: f64, out: &mut [f64]) {
        for (o, &d) in out.iter_mut().zip(&self.dims) {
            *o = self.space.wrap(d, s[d]) * self.distance.weights[d];
        }
        if let ActionTerm::Weighted(w) = self.distance.action {
            out[self.dims.len()] = action_value * w;
        }
    }

    fn group(&self, action: usize) -> usize {
        match self.distance.action {
            ActionTerm::Exact => action,
            ActionTerm::Weighted(_) => 0,
        }
    }

    /// Transitions available to an action.
    fn available(&self, action: usize) -> usize {
        self.trees[self.group(action)].len()
    }

    /// The fewest transitions any action can be matched to: the smallest
    /// tree (one per action under exact action matching, else the whole
    /// dataset).
    pub fn smallest_pool(&self) -> usize {
        self.trees.iter().map(KdTree::len).min().unwrap_or(0)
    }

    /// Removal states with every transition alive, one per tree.
    pub(crate) fn fresh_removals(&self) -> Vec<Removals> {
        self.trees.iter().map(KdTree::removals).collect()
    }

    /// The nearest transition to `(s, action)` (whose value is
    /// `action_value`) that `removals` keeps and `excluded` (by transition
    /// index) does not rule out: `(transition, distance)`.
    pub(crate) fn nearest_among(
        &self,
        s: &[f64],
        action: usize,
        action_value: f64,
        removals: &[Removals],
        excluded: impl Fn(usize) -> bool + Copy,
    ) -> Option<(usize, f64)> {
        let g = self.group(action);
        let mut q = vec![0.0; self.coords_len()];
        self.coords(s, action_value, &mut q);
        let tree = &self.trees[g];
        tree.nearest_live(&q, &removals[g], |pos| excluded(tree.id(pos) as usize))
            .map(|(_, id, d)| (id as usize, d))
    }
}

/// What model-corrected MFMC needs: a model and its residuals on the
/// estimator's data.
pub struct Correction<'a> {
    /// The model whose prediction at an episode's own state replaces the
    /// matched transition's next state (ML's fit, for the guarded rule).
    pub model: &'a dyn Dynamics,
    /// Its one-step residuals on the data: what each match contributes.
    pub residuals: &'a OneStepResiduals,
}

/// One bootstrap resample: each logged episode's draw count, and its
/// estimate's start states.
type Resample = (Vec<u32>, Vec<Vec<f64>>);

/// Resamples run side by side in one model-corrected pass: a class that
/// pays per call is asked once per step for this many resamples' episodes
/// (a removal state in flight is an undo log, small). With 16, the numpy
/// mountain-car class's ML + RBMS fits made 69,490 `predict` calls; with
/// 64, 58,265, with the same numbers.
const CORRECTED_LANES: usize = 64;

/// Evaluates policies on one dataset from a fixed set of start states.
pub struct MfmcEstimator<'a> {
    task: &'a dyn Task,
    data: &'a Dataset,
    index: &'a MfmcIndex,
    config: MfmcConfig,
    starts: Vec<Vec<f64>>,
    /// Fresh removal states (one per tree) for the next estimates.
    pool: Mutex<Vec<Vec<Removals>>>,
}

impl<'a> MfmcEstimator<'a> {
    /// Draw the `p` start states from the task's start distribution with
    /// the config's seed: every policy evaluated by this estimator starts
    /// from the same states (common random numbers).
    pub fn new(
        task: &'a dyn Task,
        data: &'a Dataset,
        index: &'a MfmcIndex,
        config: MfmcConfig,
    ) -> Result<Self, MfmcError> {
        config.validate()?;
        let starts = (0..config.episodes)
            .map(|n| {
                let mut rng = rng_for(config.seed, Stream::MfmcStarts, n as u64);
                let mut s = vec![0.0; task.state_dim()];
                task.sample_start(&mut rng, &mut s);
                s
            })
            .collect();
        Ok(Self {
            task,
            data,
            index,
            config,
            starts,
            pool: Mutex::new(Vec::new()),
        })
    }

    /// The `p` start states, in episode order; shared by every policy this
    /// estimator evaluates.
    pub fn starts(&self) -> &[Vec<f64>] {
        &self.starts
    }

    /// The settings it was built with.
    pub fn config(&self) -> &MfmcConfig {
        &self.config
    }

    /// `p T`: the transitions `p` artificial episodes that run the whole
    /// horizon consume. Each action's match pool must hold that many for
    /// `alpha_pT(D)`, and so MFMC's bias bound, to be finite (see
    /// [`sparsity`]); with fewer, a policy that never ends an episode
    /// cannot be told from one that fails late, because its episodes run
    /// out of distinct nearby transitions and are stitched from far ones.
    pub fn full_horizon_need(&self) -> usize {
        self.config.episodes.saturating_mul(self.task.horizon())
    }

    /// The index it matches in.
    pub fn index(&self) -> &MfmcIndex {
        self.index
    }

    /// Estimate the return of `policy`.
    pub fn estimate(&self, policy: &dyn Policy) -> Result<MfmcEstimate, MfmcError> {
        let mut matcher = self.matcher(None);
        let memo = self.batched_memo(policy);
        let estimate = self.estimate_with(policy, &mut matcher, &self.starts, memo.as_ref());
        // Given back on success and on error alike (a panic drops it).
        self.give_back(matcher.removals);
        estimate
    }

    /// For a policy that pays per call ([`Policy::batch_rows`] above the
    /// native block, as a Python class does): a memo that asks for the
    /// actions at every next state of a logged episode in one call, the
    /// first time the estimate needs one of them. MFMC episodes follow
    /// logged episodes for stretches, so this makes a call per logged
    /// episode visited instead of one per step, and never asks about
    /// episodes the estimate does not reach. The actions are the ones `act`
    /// gives, so the estimate is the same.
    fn batched_memo(&self, policy: &dyn Policy) -> Option<ActionMemo> {
        (policy.batch_rows() > DEFAULT_BATCH_ROWS).then(|| ActionMemo::by_episode(self.data))
    }

    /// A removal state for one estimate, from the pool or fresh. The lock
    /// is held only to pop and push, which cannot panic, so a poisoned
    /// pool is still consistent.
    fn take_removals(&self) -> Vec<Removals> {
        let taken = self
            .pool
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .pop();
        taken.unwrap_or_else(|| self.index.trees.iter().map(KdTree::removals).collect())
    }

    /// A fresh matching state for one estimate (over `drawn`'s resample,
    /// if given), tracing when the settings ask for it.
    fn matcher<'r>(&self, drawn: Option<Drawn<'r>>) -> Matcher<'r> {
        Matcher {
            removals: self.take_removals(),
            drawn,
            query: vec![0.0; self.index.coords_len()],
            tally: Tally::default(),
            trace: self.config.trace.then(Vec::new),
        }
    }

    /// Reset `removals` and return it to the pool.
    fn give_back(&self, mut removals: Vec<Removals>) {
        for (tree, rm) in self.index.trees.iter().zip(&mut removals) {
            tree.reset(rm);
        }
        self.pool
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(removals);
    }

    /// Bootstrap replicates of the estimates of `policies`: for each of
    /// `resamples` resamples of the dataset's episodes (drawn with
    /// replacement, as many as it has) and fresh start states, each
    /// policy's MFMC mean, so `out[k][b]` is policy `k` on resample `b`.
    /// The policies share every resample and start state (paired), so
    /// differences of their replicates give the interval of their
    /// difference. A transition drawn `m` times can be matched `m` times;
    /// the kd-trees are reused (undrawn transitions are skipped, not
    /// removed). Resample `b` draws from stream `(seed, b)` alone, so the
    /// result does not depend on the thread count. `monitor` is asked
    /// before each resample whether to stop ([`MfmcError::Interrupted`]).
    pub fn bootstrap(
        &self,
        policies: &[&dyn Policy],
        resamples: usize,
        seed: u64,
        monitor: &dyn Monitor,
    ) -> Result<Vec<Vec<f64>>, MfmcError> {
        self.bootstrapper(policies, seed, monitor)
            .replicates(0..resamples)
    }

    /// [`MfmcEstimator::bootstrap`] a range of resamples at a time: a
    /// test that may stop once its answer is clear draws resamples `0..m`,
    /// then `m..n`, and gets the replicates one call for `0..n` would (the
    /// policies' actions at logged states are kept between calls).
    pub fn bootstrapper<'b>(
        &'b self,
        policies: &'b [&'b dyn Policy],
        seed: u64,
        monitor: &'b dyn Monitor,
    ) -> Bootstrapper<'b> {
        let runs = episode_runs(self.data);
        // Resamples revisit the same logged states: each policy's action at
        // a transition's next state is computed once for all of them.
        let memos = policies
            .iter()
            .map(|p| {
                self.batched_memo(*p)
                    .unwrap_or_else(|| ActionMemo::new(self.data.len()))
            })
            .collect();
        Bootstrapper {
            mfmc: self,
            policies,
            memos,
            run_of: self.run_of(&runs),
            runs: runs.len(),
            seed,
            monitor,
        }
    }

    /// Per tree and position, the logged episode (index into `runs`) of
    /// the transition: a resample is then its episodes' draw counts, with
    /// no per-transition table to fill for each resample.
    fn run_of(&self, runs: &[std::ops::Range<usize>]) -> Vec<Vec<u32>> {
        let mut run_of: Vec<Vec<u32>> = self.index.trees.iter().map(|t| vec![0; t.len()]).collect();
        for (r, run) in runs.iter().enumerate() {
            for i in run.clone() {
                let (g, pos) = self.index.position[i];
                run_of[g as usize][pos as usize] = r as u32;
            }
        }
        run_of
    }

    /// Bootstrap resample `b` under `seed`: each of the `runs` logged
    /// episodes' draw count, then the `p` fresh start states, from stream
    /// `(seed, Bootstrap, b)` alone.
    fn resample(&self, seed: u64, b: usize, runs: usize) -> Resample {
        let mut rng = rng_for(seed, Stream::Bootstrap, b as u64);
        let mut draws = vec![0u32; runs];
        for _ in 0..runs {
            draws[rng.random_range(0..runs)] += 1;
        }
        (draws, self.draw_starts(&mut rng))
    }

    /// `p` start states from the task's start distribution.
    fn draw_starts(&self, rng: &mut SimRng) -> Vec<Vec<f64>> {
        (0..self.config.episodes)
            .map(|_| {
                let mut s = vec![0.0; self.task.state_dim()];
                self.task.sample_start(rng, &mut s);
                s
            })
            .collect()
    }

    /// Estimate `policy`'s return by *model-corrected* MFMC. Each step
    /// matches the nearest unused transition `(s_i, a, s'_i)` to the query
    /// `(x, a)` as MFMC does, but the episode moves to
    /// `f(x, a) + (s'_i - f(s_i, a))` rather than jumping to `s'_i`: the
    /// match lends the model's error at a nearby logged state (its
    /// residual), not its whole next state, so the distance of a match no
    /// longer displaces the episode. Rewards and terminal tests are the
    /// task's at the episode's own states. With a model that holds the
    /// truth this simulates it with the logged noise; with a wrong one the
    /// residuals correct it, up to how fast its error varies over a match
    /// distance. Plain MFMC's bias comes from the distances themselves
    /// (stitched episodes drift where the data are sparse), so the two
    /// disagree where the data cannot be trusted.
    ///
    /// The `p` episodes advance together a step at a time (matching in
    /// episode order within a step), so a policy or model that pays per
    /// call is asked once per step.
    pub fn estimate_corrected(
        &self,
        policy: &dyn Policy,
        correction: &Correction<'_>,
    ) -> Result<MfmcEstimate, MfmcError> {
        let mut lanes = [Lane {
            matcher: self.matcher(None),
            starts: &self.starts,
        }];
        let estimate = self.corrected_lanes(policy, correction, &mut lanes);
        let [lane] = lanes;
        self.give_back(lane.matcher.removals);
        estimate.map(|mut e| e.remove(0))
    }

    /// Model-corrected MFMC over several estimates at once, each a `lane`
    /// with its own removal state, resample and start states. Within a
    /// step, rows are the lanes' live episodes in order; lanes match in
    /// parallel (each alone, in episode order), and the policy and model
    /// see all rows in one batch.
    fn corrected_lanes(
        &self,
        policy: &dyn Policy,
        correction: &Correction<'_>,
        lanes: &mut [Lane<'_, '_>],
    ) -> Result<Vec<MfmcEstimate>, MfmcError> {
        let (dim, horizon) = (self.task.state_dim(), self.task.horizon());
        let mut pass = CorrectedPass::new(lanes);
        for step in 0..horizon {
            let acting = pass.acting(self.task);
            if acting.is_empty() {
                break;
            }
            let states = gather(&pass.x, &acting, dim);
            let mut actions = vec![0usize; acting.len()];
            in_blocks(
                policy.batch_rows(),
                dim,
                &states,
                &mut actions,
                |_, s, a| policy.act_batch(s, a),
            );
            let found = self.match_lanes(lanes, &pass.rows, &acting, &states, &actions, step)?;
            let steps_left = (horizon - step) as f64;
            let moving = pass.settle(
                lanes,
                &acting,
                &found,
                self.task.reward_bounds().0 * steps_left,
            );
            pass.advance(
                self,
                correction,
                (&acting, &states, &actions),
                &moving,
                step,
            )?;
        }
        Ok(lanes
            .iter_mut()
            .enumerate()
            .map(|(l, lane)| {
                let first = pass.rows.partition_point(|&(rl, _)| rl < l);
                let returns = pass.returns[first..first + lane.starts.len()].to_vec();
                lane.matcher.estimate(returns)
            })
            .collect())
    }

    /// Match each acting row (`acting`, lane-major, at `states` taking
    /// `actions`) in its lane: the lanes in parallel, each in row order.
    /// `None` for a row whose lane has no transition left for its action
    /// (an error instead under [`Exhaustion::Fail`]).
    fn match_lanes(
        &self,
        lanes: &mut [Lane<'_, '_>],
        rows: &[(usize, usize)],
        acting: &[usize],
        states: &[f64],
        actions: &[usize],
        step: usize,
    ) -> Result<Vec<Option<(usize, f64)>>, MfmcError> {
        let (index, dim) = (self.index, self.task.state_dim());
        let values = self.task.actions().values();
        // Each lane's rows are a contiguous run of `acting`.
        let bounds: Vec<usize> = (0..=lanes.len())
            .map(|l| acting.partition_point(|&r| rows[r].0 < l))
            .collect();
        let per_lane = lanes
            .par_iter_mut()
            .enumerate()
            .map(|(l, lane)| {
                (bounds[l]..bounds[l + 1])
                    .map(|k| {
                        let a = actions[k];
                        let state = &states[k * dim..(k + 1) * dim];
                        let m = lane.matcher.take_nearest(index, state, a, values[a]);
                        if m.is_none() {
                            let needed = lane.starts.len().saturating_mul(self.task.horizon());
                            self.on_exhausted(rows[acting[k]].1, step, a, needed)?;
                        }
                        Ok::<_, MfmcError>(m)
                    })
                    .collect::<Result<Vec<_>, _>>()
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(per_lane.into_iter().flatten().collect())
    }

    /// What a step does when nothing is left to match `action`: an error
    /// under [`Exhaustion::Fail`], else `Ok` (the caller ends the episode
    /// pessimistically).
    fn on_exhausted(
        &self,
        episode: usize,
        step: usize,
        action: usize,
        needed: usize,
    ) -> Result<(), MfmcError> {
        match self.config.on_exhausted {
            Exhaustion::Fail => Err(MfmcError::OutOfData {
                episode,
                step,
                action,
                available: self.index.available(action),
                needed,
            }),
            Exhaustion::Pessimistic => Ok(()),
        }
    }

    /// One estimate from `starts` with `matcher`'s fresh matching state
    /// (with a resample, only drawn transitions match, each as often as
    /// drawn).
    fn estimate_with(
        &self,
        policy: &dyn Policy,
        matcher: &mut Matcher<'_>,
        starts: &[Vec<f64>],
        memo: Option<&ActionMemo>,
    ) -> Result<MfmcEstimate, MfmcError> {
        let needed = starts.len().saturating_mul(self.task.horizon());
        let returns = starts
            .iter()
            .enumerate()
            .map(|(episode, start)| {
                self.plain_episode(policy, matcher, start, episode, needed, memo)
            })
            .collect::<Result<Vec<f64>, _>>()?;
        Ok(matcher.estimate(returns))
    }

    /// The return of artificial episode `episode` from `start`: match,
    /// collect the logged reward, jump to the logged next state.
    fn plain_episode(
        &self,
        policy: &dyn Policy,
        matcher: &mut Matcher<'_>,
        start: &[f64],
        episode: usize,
        needed: usize,
        memo: Option<&ActionMemo>,
    ) -> Result<f64, MfmcError> {
        let horizon = self.task.horizon();
        let values = self.task.actions().values();
        let mut s: &[f64] = start;
        // The transition whose next state `s` is (none at the start).
        let mut at: Option<usize> = None;
        let mut ret = 0.0;
        for step in 0..horizon {
            let a = match (memo, at) {
                (Some(memo), Some(i)) => memo.act(i, policy, self.data),
                _ => policy.act(s),
            };
            let Some((i, distance)) = matcher.take_nearest(self.index, s, a, values[a]) else {
                self.on_exhausted(episode, step, a, needed)?;
                matcher.tally.exhausted += 1;
                return Ok(ret + self.task.reward_bounds().0 * (horizon - step) as f64);
            };
            if let Some(trace) = matcher.trace.as_mut() {
                trace.push(Match {
                    episode,
                    step,
                    transition: i,
                    distance,
                });
            }
            ret += self.data.reward(i);
            if self.data.terminated(i) {
                break;
            }
            s = self.data.next_state(i);
            at = Some(i);
        }
        Ok(ret)
    }
}

/// The shared state of one model-corrected pass over several lanes: a
/// row per (lane, episode), lane-major, with its current state, whether
/// it is still running and its return so far.
struct CorrectedPass {
    rows: Vec<(usize, usize)>,
    /// Row-major current states.
    x: Vec<f64>,
    live: Vec<bool>,
    returns: Vec<f64>,
}

impl CorrectedPass {
    fn new(lanes: &[Lane<'_, '_>]) -> Self {
        let rows: Vec<(usize, usize)> = lanes
            .iter()
            .enumerate()
            .flat_map(|(l, lane)| (0..lane.starts.len()).map(move |e| (l, e)))
            .collect();
        let x = lanes
            .iter()
            .flat_map(|lane| lane.starts.iter().flatten().copied())
            .collect();
        CorrectedPass {
            live: vec![true; rows.len()],
            returns: vec![0.0; rows.len()],
            rows,
            x,
        }
    }

    /// The rows that act this step: those still running whose state is not
    /// terminal (the terminal ones stop here).
    fn acting(&mut self, task: &dyn Task) -> Vec<usize> {
        let alive: Vec<usize> = (0..self.rows.len()).filter(|&r| self.live[r]).collect();
        if alive.is_empty() {
            return alive;
        }
        let mut terminal = vec![false; alive.len()];
        task.terminal_batch(&gather(&self.x, &alive, task.state_dim()), &mut terminal);
        for (&r, &t) in alive.iter().zip(&terminal) {
            self.live[r] &= !t;
        }
        alive
            .into_iter()
            .zip(terminal)
            .filter_map(|(r, t)| (!t).then_some(r))
            .collect()
    }

    /// Book this step's matches: a row with none ends with `fill` (the
    /// worst reward over the steps left); the rest move. Returns the moving
    /// rows as (position in `acting`, matched transition).
    fn settle(
        &mut self,
        lanes: &mut [Lane<'_, '_>],
        acting: &[usize],
        found: &[Option<(usize, f64)>],
        fill: f64,
    ) -> Vec<(usize, usize)> {
        let mut moving = Vec::with_capacity(acting.len());
        for (k, (&r, m)) in acting.iter().zip(found).enumerate() {
            match m {
                None => {
                    self.returns[r] += fill;
                    lanes[self.rows[r].0].matcher.tally.exhausted += 1;
                    self.live[r] = false;
                }
                Some((i, _)) => moving.push((k, *i)),
            }
        }
        moving
    }

    /// Move the `moving` rows: collect the task's reward at the episode's
    /// own state, then step the correction's model and add the matched
    /// transition's residual. `acting` is this step's (rows, states,
    /// actions).
    fn advance(
        &mut self,
        estimator: &MfmcEstimator<'_>,
        correction: &Correction<'_>,
        (acting, states, actions): (&[usize], &[f64], &[usize]),
        moving: &[(usize, usize)],
        step: usize,
    ) -> Result<(), MfmcError> {
        if moving.is_empty() {
            return Ok(());
        }
        let task = estimator.task;
        let dim = task.state_dim();
        let moved: Vec<usize> = moving.iter().map(|&(k, _)| k).collect();
        let from = gather(states, &moved, dim);
        let mut rewards = vec![0.0; moved.len()];
        task.reward_batch(&from, &mut rewards);
        let moved_actions: Vec<usize> = moved.iter().map(|&k| actions[k]).collect();
        let mut next = vec![0.0; from.len()];
        in_blocks(
            correction.model.batch_rows(),
            dim,
            &from,
            &mut next,
            |first, s, n| {
                let rows = first..first + s.len() / dim;
                correction.model.step_batch(s, &moved_actions[rows], n)
            },
        );
        let space = task.state_space();
        for (m, &(k, i)) in moving.iter().enumerate() {
            let r = acting[k];
            self.returns[r] += rewards[m];
            let target = &mut self.x[r * dim..(r + 1) * dim];
            for (d, ((t, &y), &e)) in target
                .iter_mut()
                .zip(&next[m * dim..(m + 1) * dim])
                .zip(correction.residuals.of(i))
                .enumerate()
            {
                *t = space.wrap(d, y + e);
            }
            if !target.iter().all(|v| v.is_finite()) {
                return Err(MfmcError::CorrectionDiverged {
                    episode: self.rows[r].1,
                    step,
                });
            }
        }
        Ok(())
    }
}

/// Bootstrap resamples of a set of policies' estimates, plain or
/// model-corrected, drawn a range at a time
/// ([`MfmcEstimator::bootstrapper`]); the episode table a resample is
/// drawn over and the policies' action memos are built once for all.
pub struct Bootstrapper<'b> {
    mfmc: &'b MfmcEstimator<'b>,
    policies: &'b [&'b dyn Policy],
    memos: Vec<ActionMemo>,
    run_of: Vec<Vec<u32>>,
    runs: usize,
    seed: u64,
    /// Asked before each resample (each chunk of them, corrected) whether
    /// to stop.
    monitor: &'b dyn Monitor,
}

impl Bootstrapper<'_> {
    /// The replicates of resamples `resamples`: `out[k][i]` is policy `k`
    /// on resample `resamples.start + i`, as in [`MfmcEstimator::bootstrap`].
    pub fn replicates(
        &self,
        resamples: std::ops::Range<usize>,
    ) -> Result<Vec<Vec<f64>>, MfmcError> {
        let mfmc = self.mfmc;
        let by_resample: Vec<Vec<f64>> = resamples
            .into_par_iter()
            .map(|b| {
                if self.monitor.should_stop() {
                    return Err(Interrupted.into());
                }
                let (draws, starts) = mfmc.resample(self.seed, b, self.runs);
                self.policies
                    .iter()
                    .zip(&self.memos)
                    .map(|(policy, memo)| {
                        let mut matcher = mfmc.matcher(Some(Drawn::new(&draws, &self.run_of)));
                        let e = mfmc.estimate_with(*policy, &mut matcher, &starts, Some(memo));
                        mfmc.give_back(matcher.removals);
                        e.map(|e| e.mean_return)
                    })
                    .collect::<Result<Vec<f64>, MfmcError>>()
            })
            .collect::<Result<_, _>>()?;
        Ok((0..self.policies.len())
            .map(|k| by_resample.iter().map(|r| r[k]).collect())
            .collect())
    }

    /// [`Bootstrapper::replicates`] by model-corrected MFMC: the same
    /// resamples and start states, so a policy's plain and corrected
    /// replicates are paired too.
    pub fn corrected_replicates(
        &self,
        correction: &Correction<'_>,
        resamples: std::ops::Range<usize>,
    ) -> Result<Vec<Vec<f64>>, MfmcError> {
        let (mfmc, policies) = (self.mfmc, self.policies);
        let count = resamples.len();
        let draws: Vec<Resample> = resamples
            .map(|b| mfmc.resample(self.seed, b, self.runs))
            .collect();
        // Every (policy, chunk of resamples) pass is independent: they run
        // side by side (a pass's steps are serial around its batched calls,
        // so one pass alone keeps one core busy), collected in order.
        let passes: Vec<(usize, &[Resample])> = (0..policies.len())
            .flat_map(|p| draws.chunks(CORRECTED_LANES).map(move |chunk| (p, chunk)))
            .collect();
        let chunk_means = passes
            .into_par_iter()
            .map(|(p, chunk)| {
                if self.monitor.should_stop() {
                    return Err(Interrupted.into());
                }
                let mut lanes: Vec<Lane<'_, '_>> = chunk
                    .iter()
                    .map(|(draws, starts)| Lane {
                        matcher: mfmc.matcher(Some(Drawn::new(draws, &self.run_of))),
                        starts,
                    })
                    .collect();
                let estimates = mfmc.corrected_lanes(policies[p], correction, &mut lanes);
                for lane in lanes {
                    mfmc.give_back(lane.matcher.removals);
                }
                Ok((
                    p,
                    estimates?.iter().map(|e| e.mean_return).collect::<Vec<_>>(),
                ))
            })
            .collect::<Result<Vec<_>, MfmcError>>()?;
        let mut means = vec![Vec::with_capacity(count); policies.len()];
        for (p, chunk) in chunk_means {
            means[p].extend(chunk);
        }
        Ok(means)
    }
}

/// One bootstrap resample as one estimate sees it: how often each
/// transition was drawn (its logged episode's draw count) and how many of
/// those copies the estimate has matched. The last copy is removed from
/// the kd-tree like an ordinary match, so only the earlier ones are
/// counted here (at most `p T` entries).
struct Drawn<'a> {
    /// Draws of each logged episode.
    draws: &'a [u32],
    /// Per tree and position, the logged episode of the transition.
    run_of: &'a [Vec<u32>],
    /// Copies matched so far, by (tree, position), while more remain.
    matched: HashMap<(usize, usize), u32>,
}

impl<'a> Drawn<'a> {
    /// A resample with `draws` of each logged episode, none matched yet.
    fn new(draws: &'a [u32], run_of: &'a [Vec<u32>]) -> Self {
        Drawn {
            draws,
            run_of,
            matched: HashMap::new(),
        }
    }

    /// The copies the resample drew of the transition at `pos` in tree `g`.
    fn copies(&self, g: usize, pos: usize) -> u32 {
        self.draws[self.run_of[g][pos] as usize]
    }

    /// Match one copy of it: whether another copy is left to match (else
    /// this was the last, and the caller removes it from the tree).
    fn keeps_a_copy(&mut self, g: usize, pos: usize) -> bool {
        let copies = self.copies(g, pos);
        let matched = self.matched.entry((g, pos)).or_insert(0);
        *matched += 1;
        *matched < copies
    }
}

/// One estimate of a model-corrected pass: its matching state and its
/// start states.
struct Lane<'r, 's> {
    matcher: Matcher<'r>,
    starts: &'s [Vec<f64>],
}

/// One estimate's matching state: the transitions it has used up (its
/// removal state and, over a bootstrap resample, the copies matched), its
/// match statistics and, when traced, its matches.
struct Matcher<'r> {
    removals: Vec<Removals>,
    drawn: Option<Drawn<'r>>,
    /// Scratch for the query's index coordinates.
    query: Vec<f64>,
    tally: Tally,
    trace: Option<Vec<Match>>,
}

impl Matcher<'_> {
    /// Match `(s, a)` to the nearest unused transition, using it up:
    /// `(transition, distance)`, or `None` when none is left.
    fn take_nearest(
        &mut self,
        index: &MfmcIndex,
        s: &[f64],
        a: usize,
        action_value: f64,
    ) -> Option<(usize, f64)> {
        let g = index.group(a);
        index.coords(s, action_value, &mut self.query);
        let tree = &index.trees[g];
        let found = match self.drawn.as_ref() {
            Some(d) => tree.nearest_live(&self.query, &self.removals[g], |j| d.copies(g, j) == 0),
            None => tree.nearest(&self.query, &self.removals[g]),
        };
        let (pos, id, d) = found?;
        if !self.drawn.as_mut().is_some_and(|d| d.keeps_a_copy(g, pos)) {
            tree.remove(pos, &mut self.removals[g]);
        }
        self.tally.used += 1;
        self.tally.distance_sum += d;
        self.tally.distance_max = self.tally.distance_max.max(d);
        Some((id as usize, d))
    }

    /// The estimate with these episode `returns` and the statistics of
    /// the matches made so far (the trace is taken).
    fn estimate(&mut self, returns: Vec<f64>) -> MfmcEstimate {
        let (mean_return, standard_error) = mean_and_standard_error(&returns);
        let t = &self.tally;
        MfmcEstimate {
            mean_return,
            standard_error,
            returns,
            mean_match_distance: if t.used > 0 {
                t.distance_sum / t.used as f64
            } else {
                0.0
            },
            max_match_distance: t.distance_max,
            transitions_used: t.used,
            exhausted_episodes: t.exhausted,
            trace: self.trace.take().unwrap_or_default(),
        }
    }
}

/// One estimate's match statistics.
#[derive(Clone, Default)]
struct Tally {
    used: usize,
    exhausted: usize,
    distance_sum: f64,
    distance_max: f64,
}

/// The rows `picks` of a row-major matrix of `dim` columns, in order.
fn gather(matrix: &[f64], picks: &[usize], dim: usize) -> Vec<f64> {
    picks
        .iter()
        .flat_map(|&r| &matrix[r * dim..(r + 1) * dim])
        .copied()
        .collect()
}

/// `f(first row, rows, out)` over blocks of at most `block` rows of
/// `states` (`dim` columns) and the matching rows of `out`: one call when
/// the callee pays per call (a block above the native size), parallel
/// native blocks otherwise. Each row is computed alone, so the blocking
/// never changes a number.
fn in_blocks<T: Send>(
    block: usize,
    dim: usize,
    states: &[f64],
    out: &mut [T],
    f: impl Fn(usize, &[f64], &mut [T]) + Sync,
) {
    let rows = states.len() / dim.max(1);
    if rows == 0 {
        return;
    }
    let per_row = out.len() / rows;
    let block = block.clamp(1, rows);
    states
        .par_chunks(block * dim)
        .zip(out.par_chunks_mut(block * per_row))
        .enumerate()
        .for_each(|(b, (s, o))| f(b * block, s, o));
}

/// A deterministic policy's actions at the next states of a dataset's
/// transitions, filled as they are asked for, one at a time or a logged
/// episode at a time; shared by concurrent estimates (a race only computes
/// an action twice, with the same result).
struct ActionMemo {
    actions: Vec<AtomicU8>,
    /// With these (the dataset's episodes), a miss fills its whole episode
    /// in one `act_batch` call.
    episodes: Option<Vec<std::ops::Range<usize>>>,
}

impl ActionMemo {
    const UNKNOWN: u8 = u8::MAX;

    /// Filled one action at a time.
    fn new(transitions: usize) -> Self {
        Self {
            actions: (0..transitions)
                .map(|_| AtomicU8::new(Self::UNKNOWN))
                .collect(),
            episodes: None,
        }
    }

    /// Filled a logged episode of `data` at a time.
    fn by_episode(data: &Dataset) -> Self {
        Self {
            episodes: Some(episode_runs(data)),
            ..Self::new(data.len())
        }
    }

    /// `policy`'s action at transition `i`'s next state.
    fn act(&self, i: usize, policy: &dyn Policy, data: &Dataset) -> usize {
        let known = self.actions[i].load(Ordering::Relaxed);
        if known != Self::UNKNOWN {
            return known as usize;
        }
        // Action sets hold at most 21 actions, so each fits below UNKNOWN.
        let Some(episodes) = &self.episodes else {
            let a = policy.act(data.next_state(i));
            self.actions[i].store(a as u8, Ordering::Relaxed);
            return a;
        };
        let run = episodes[episodes.partition_point(|r| r.end <= i)].clone();
        let d = data.dim();
        let mut out = vec![0; run.len()];
        policy.act_batch(&data.next_states()[run.start * d..run.end * d], &mut out);
        for (j, &a) in run.clone().zip(&out) {
            self.actions[j].store(a as u8, Ordering::Relaxed);
        }
        out[i - run.start]
    }
}

/// The index ranges of a dataset's episodes (runs of one episode id).
fn episode_runs(data: &Dataset) -> Vec<std::ops::Range<usize>> {
    let mut runs = Vec::new();
    let mut start = 0;
    for i in 1..=data.len() {
        if i == data.len() || data.get(i).episode != data.get(i - 1).episode {
            runs.push(start..i);
            start = i;
        }
    }
    runs
}

/// MFMC's bias bound `C alpha_pT` for a Lipschitz constant `C >= 0`: 0
/// when `C = 0` (a return that does not vary with the state has no bias to
/// bound), even where the data are too sparse for `alpha_pT` to be finite.
pub fn bias_bound(lipschitz: f64, alpha_pt: f64) -> f64 {
    if lipschitz == 0.0 {
        0.0
    } else {
        lipschitz * alpha_pt
    }
}

/// The `k`-sparsity `alpha_k(D)` of a dataset (Fonteneau et al.): the
/// largest, over the state-action box, distance from a point to its `k`-th
/// nearest sample. Estimated as the maximum over `probes` random points of
/// the box per action (a lower bound on the supremum that tightens with
/// more probes); MFMC's bias is at most `C * alpha_{pT}(D)` for a
/// Lipschitz constant `C`. Periodic dimensions are measured round their
/// circle, as MFMC matches them.
pub fn sparsity(
    data: &Dataset,
    task: &dyn Task,
    distance: &DistanceSpec,
    k: usize,
    probes: usize,
    seed: u64,
) -> Result<f64, MfmcError> {
    distance.validate(task.state_dim())?;
    if data.is_empty() {
        return Err(MfmcError::Empty);
    }
    check(k >= 1, "k", "must be >= 1")?;
    let space = task.state_space();
    let values = task.actions().values();
    let mut rng = rng_for(seed, Stream::MfmcStarts, u64::MAX);
    let mut worst: f64 = 0.0;
    let mut dists = Vec::with_capacity(data.len());
    let mut s = vec![0.0; space.dim()];
    for a in 0..values.len() {
        for _ in 0..probes {
            for (d, x) in s.iter_mut().enumerate() {
                // The box is finite (validated by the domain); `lerp` avoids
                // the range-width overflow of `random_range` on huge boxes.
                let t: f64 = rng.random();
                *x = space.lo[d] + t * (space.hi[d] - space.lo[d]);
            }
            dists.clear();
            for i in 0..data.len() {
                let action_term = match distance.action {
                    ActionTerm::Exact if data.action(i) != a => continue,
                    ActionTerm::Exact => 0.0,
                    ActionTerm::Weighted(w) => w * (values[a] - values[data.action(i)]).abs(),
                };
                let st = data.state(i);
                let d: f64 = (0..s.len())
                    .map(|d| distance.weights[d] * space.difference(d, s[d], st[d]))
                    .sum();
                dists.push(d + action_term);
            }
            let alpha = if dists.len() < k {
                f64::INFINITY
            } else {
                *dists.select_nth_unstable_by(k - 1, f64::total_cmp).1
            };
            worst = worst.max(alpha);
        }
    }
    Ok(worst)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::SILENT;

    /// With `C = 0` the bound is 0 even on data too sparse for a finite
    /// `alpha_pT` (not `0 x inf`, which is NaN); otherwise it is `C alpha`.
    #[test]
    fn a_zero_lipschitz_constant_bounds_the_bias_by_zero() {
        assert_eq!(bias_bound(0.0, f64::INFINITY), 0.0);
        assert_eq!(bias_bound(2.0, 0.25), 0.5);
        assert_eq!(bias_bound(2.0, f64::INFINITY), f64::INFINITY);
    }
    use crate::dataset::Transition;
    use crate::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
    use crate::Domain;

    /// Pushes in the direction the car moves (a policy that pumps energy).
    struct WithVelocity;
    impl Policy for WithVelocity {
        fn act(&self, s: &[f64]) -> usize {
            usize::from(s[1] >= 0.0)
        }
    }

    /// With the true model of a deterministic system as the correction,
    /// every residual is zero, so model-corrected MFMC is a simulation of
    /// the true system: each episode's return is the true rollout's from
    /// the same start state, bit for bit, however far its matches are
    /// (200 logged episodes are sparse for mountain car: plain MFMC's
    /// estimate is far off).
    #[test]
    fn corrected_mfmc_with_the_true_model_is_the_true_rollout() {
        let d = MountainCarDomain::new(MountainCarConfig::default()).unwrap();
        let task = d.task();
        let simulator = d.simulator().unwrap();
        let truth = simulator.true_dynamics.unwrap();
        let data = simulator.collect(200, 5).unwrap();
        let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
        let mfmc = MfmcEstimator::new(
            task,
            &data,
            &index,
            MfmcConfig {
                episodes: 8,
                on_exhausted: Exhaustion::Pessimistic,
                ..MfmcConfig::default()
            },
        )
        .unwrap();
        let residuals = OneStepResiduals::new(truth, &data, task.state_space());
        assert!((0..data.len()).all(|i| residuals.of(i).iter().all(|&e| e == 0.0)));
        let correction = Correction {
            model: truth,
            residuals: &residuals,
        };
        let corrected = mfmc.estimate_corrected(&WithVelocity, &correction).unwrap();
        let mut rng = rng_for(0, Stream::Evaluation, 0);
        let rollouts: Vec<f64> = mfmc
            .starts()
            .iter()
            .enumerate()
            .map(|(i, start)| {
                crate::rollout::run_episode(
                    simulator.system,
                    i,
                    start,
                    &mut rng,
                    |s, _| WithVelocity.act(s),
                    |_, _, _, _, _, _, _| {},
                )
                .unwrap()
                .ret
            })
            .collect();
        assert_eq!(corrected.returns, rollouts);
        assert_eq!(corrected.exhausted_episodes, 0);
        let plain = mfmc.estimate(&WithVelocity).unwrap();
        assert_ne!(
            plain.returns, rollouts,
            "plain MFMC is not the rollout here"
        );
    }

    /// Model-corrected bootstrap replicates run resamples side by side in
    /// lanes and match lanes in parallel: the numbers are the same for any
    /// thread count and when drawn a range of resamples at a time, and a
    /// lane's replicate is the single corrected
    /// estimate from its resample when the resample holds every episode
    /// once (the data, unresampled): checked through a bootstrap of a
    /// one-episode dataset, whose only resample is itself.
    #[test]
    fn corrected_bootstrap_is_thread_count_independent_and_matches_the_plain_estimate_path() {
        let d = MountainCarDomain::new(MountainCarConfig::default()).unwrap();
        let task = d.task();
        let data = d.simulator().unwrap().collect(60, 2).unwrap();
        let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
        let config = MfmcConfig {
            episodes: 5,
            on_exhausted: Exhaustion::Pessimistic,
            ..MfmcConfig::default()
        };
        let mfmc = MfmcEstimator::new(task, &data, &index, config.clone()).unwrap();
        let class = d.model_class();
        let theta = [-0.0025, 3.0];
        let model = crate::task::Bound {
            class,
            theta: &theta,
        };
        let residuals = OneStepResiduals::new(&model, &data, task.state_space());
        let correction = Correction {
            model: &model,
            residuals: &residuals,
        };
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    mfmc.bootstrapper(&[&WithVelocity], 3, SILENT)
                        .corrected_replicates(&correction, 0..40)
                        .unwrap()
                })
        };
        let one = run(1);
        assert_eq!(one, run(3));
        assert_eq!(one[0].len(), 40);
        assert!(one[0].iter().any(|&m| m != one[0][0]), "resamples differ");
        // Drawn in rounds (as a gain test draws them), the same replicates.
        let bootstrapper = mfmc.bootstrapper(&[&WithVelocity], 3, SILENT);
        let round = |r| bootstrapper.corrected_replicates(&correction, r).unwrap();
        let mut rounds = round(0..15);
        rounds[0].extend(round(15..40).remove(0));
        assert_eq!(rounds, one);

        let single = data.filter(|t| t.episode == 0);
        let single_index = MfmcIndex::new(&single, task, d.distance()).unwrap();
        let single_mfmc = MfmcEstimator::new(task, &single, &single_index, config).unwrap();
        let single_residuals = OneStepResiduals::new(&model, &single, task.state_space());
        let single_correction = Correction {
            model: &model,
            residuals: &single_residuals,
        };
        let replicate = single_mfmc
            .bootstrapper(&[&WithVelocity], 9, SILENT)
            .corrected_replicates(&single_correction, 0..1)
            .unwrap()[0][0];
        // The resample's start states, as `resample` draws them.
        let (_, starts) = single_mfmc.resample(9, 0, 1);
        let own = MfmcEstimator {
            starts,
            ..MfmcEstimator::new(task, &single, &single_index, single_mfmc.config.clone()).unwrap()
        };
        let estimate = own
            .estimate_corrected(&WithVelocity, &single_correction)
            .unwrap();
        assert_eq!(replicate, estimate.mean_return);
    }

    /// The bootstrap's fast path (draw counts per episode, matched copies
    /// counted sparsely, kd-trees shared with the plain estimate) against
    /// its definition: MFMC from the resample's start states on a dataset
    /// that holds each logged episode as many times as it was drawn, with
    /// its own kd-trees. Multi-step mountain-car episodes, so copies are
    /// matched across steps and artificial episodes.
    #[test]
    fn bootstrap_replicates_equal_mfmc_on_the_materialised_resamples() {
        let d = MountainCarDomain::new(MountainCarConfig::default()).unwrap();
        let task = d.task();
        let data = d.simulator().unwrap().collect(40, 3).unwrap();
        let config = MfmcConfig {
            episodes: 6,
            on_exhausted: Exhaustion::Pessimistic,
            ..MfmcConfig::default()
        };
        let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
        let mfmc = MfmcEstimator::new(task, &data, &index, config.clone()).unwrap();
        let (resamples, seed) = (12, 7);
        let fast = mfmc
            .bootstrap(&[&WithVelocity], resamples, seed, SILENT)
            .unwrap();
        let runs = episode_runs(&data);
        let mut repeated = 0;
        for (b, &replicate) in fast[0].iter().enumerate() {
            // The resample as `bootstrap` defines it: draws, then starts.
            let mut rng = rng_for(seed, Stream::Bootstrap, b as u64);
            let mut draws = vec![0u32; runs.len()];
            for _ in 0..runs.len() {
                draws[rng.random_range(0..runs.len())] += 1;
            }
            let starts: Vec<Vec<f64>> = (0..config.episodes)
                .map(|_| {
                    let mut s = vec![0.0; task.state_dim()];
                    task.sample_start(&mut rng, &mut s);
                    s
                })
                .collect();
            let mut resampled = Dataset::new(data.dim(), data.action_count());
            let mut id = 0;
            for (run, &copies) in runs.iter().zip(&draws) {
                for _ in 0..copies {
                    for i in run.clone() {
                        resampled
                            .push(Transition {
                                episode: id,
                                ..data.get(i)
                            })
                            .unwrap();
                    }
                    id += 1;
                }
            }
            repeated += draws.iter().filter(|&&c| c > 1).count();
            let own_index = MfmcIndex::new(&resampled, task, d.distance()).unwrap();
            let own = MfmcEstimator::new(task, &resampled, &own_index, config.clone()).unwrap();
            let mut matcher = own.matcher(None);
            let oracle = own
                .estimate_with(&WithVelocity, &mut matcher, &starts, None)
                .unwrap();
            assert_eq!(replicate, oracle.mean_return, "resample {b}");
        }
        assert!(repeated > 0, "some episodes are drawn more than once");
        assert!(
            fast[0].iter().any(|&m| m != fast[0][0]),
            "the resamples' estimates differ: {:?}",
            fast[0]
        );
    }
}
