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
use crate::rng::{rng_for, Stream};
use crate::stats::mean_and_standard_error;
use crate::task::{Policy, Task, DEFAULT_BATCH_ROWS};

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
    /// coordinate; zero-weight state dimensions are left out. Errors if the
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
        let mut index = Self {
            distance,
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
        index.trees = points
            .iter()
            .zip(&ids)
            .map(|(p, id)| KdTree::build(k, p, id))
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

    /// The weighted coordinates of `(s, action value)`; L1 on them is the distance.
    fn coords(&self, s: &[f64], action_value: f64, out: &mut [f64]) {
        for (o, &d) in out.iter_mut().zip(&self.dims) {
            *o = s[d] * self.distance.weights[d];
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
}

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
        let mut removals = self.take_removals();
        let memo = self.batched_memo(policy);
        let estimate = self.estimate_with(policy, &mut removals, &self.starts, None, memo.as_ref());
        // Given back on success and on error alike (a panic drops it).
        self.give_back(removals);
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
    /// result does not depend on the thread count.
    pub fn bootstrap(
        &self,
        policies: &[&dyn Policy],
        resamples: usize,
        seed: u64,
    ) -> Result<Vec<Vec<f64>>, MfmcError> {
        let runs = episode_runs(self.data);
        // Resamples revisit the same logged states: each policy's action at
        // a transition's next state is computed once for all of them.
        let memos: Vec<ActionMemo> = policies
            .iter()
            .map(|p| {
                self.batched_memo(*p)
                    .unwrap_or_else(|| ActionMemo::new(self.data.len()))
            })
            .collect();
        // Per tree and position, the logged episode of the transition: a
        // resample is then its episodes' draw counts, with no per-transition
        // table to fill for each resample.
        let mut run_of: Vec<Vec<u32>> = self.index.trees.iter().map(|t| vec![0; t.len()]).collect();
        for (r, run) in runs.iter().enumerate() {
            for i in run.clone() {
                let (g, pos) = self.index.position[i];
                run_of[g as usize][pos as usize] = r as u32;
            }
        }
        let by_resample: Vec<Vec<f64>> = (0..resamples)
            .into_par_iter()
            .map(|b| {
                let mut rng = rng_for(seed, Stream::Bootstrap, b as u64);
                let mut draws = vec![0u32; runs.len()];
                for _ in 0..runs.len() {
                    draws[rng.random_range(0..runs.len())] += 1;
                }
                let starts: Vec<Vec<f64>> = (0..self.config.episodes)
                    .map(|_| {
                        let mut s = vec![0.0; self.task.state_dim()];
                        self.task.sample_start(&mut rng, &mut s);
                        s
                    })
                    .collect();
                policies
                    .iter()
                    .zip(&memos)
                    .map(|(policy, memo)| {
                        let mut removals = self.take_removals();
                        let mut drawn = Drawn {
                            draws: &draws,
                            run_of: &run_of,
                            matched: HashMap::new(),
                        };
                        let e = self.estimate_with(
                            *policy,
                            &mut removals,
                            &starts,
                            Some(&mut drawn),
                            Some(memo),
                        );
                        self.give_back(removals);
                        e.map(|e| e.mean_return)
                    })
                    .collect::<Result<Vec<f64>, MfmcError>>()
            })
            .collect::<Result<_, _>>()?;
        Ok((0..policies.len())
            .map(|k| by_resample.iter().map(|r| r[k]).collect())
            .collect())
    }

    /// One estimate with fresh removal state `removals` from `starts`;
    /// with `drawn` (a bootstrap resample) only drawn transitions match,
    /// each as often as drawn.
    fn estimate_with(
        &self,
        policy: &dyn Policy,
        removals: &mut [Removals],
        starts: &[Vec<f64>],
        mut drawn: Option<&mut Drawn<'_>>,
        memo: Option<&ActionMemo>,
    ) -> Result<MfmcEstimate, MfmcError> {
        let index = self.index;
        let horizon = self.task.horizon();
        let worst = self.task.reward_bounds().0;
        let values = self.task.actions().values();
        let mut q = vec![0.0; index.coords_len()];
        let mut returns = Vec::with_capacity(starts.len());
        let mut trace = Vec::new();
        let (mut used, mut exhausted, mut dist_sum, mut dist_max) =
            (0usize, 0usize, 0.0f64, 0.0f64);
        for (episode, start) in starts.iter().enumerate() {
            let mut s: &[f64] = start;
            // The transition whose next state `s` is (none at the start).
            let mut at: Option<usize> = None;
            let mut ret = 0.0;
            for step in 0..horizon {
                let a = match (memo, at) {
                    (Some(memo), Some(i)) => memo.act(i, policy, self.data),
                    _ => policy.act(s),
                };
                let g = index.group(a);
                index.coords(s, values[a], &mut q);
                let tree = &index.trees[g];
                let found = match drawn.as_deref() {
                    Some(d) => tree.nearest_live(&q, &removals[g], |j| d.copies(g, j) == 0),
                    None => tree.nearest(&q, &removals[g]),
                };
                let Some((pos, id, d)) = found else {
                    match self.config.on_exhausted {
                        Exhaustion::Fail => {
                            return Err(MfmcError::OutOfData {
                                episode,
                                step,
                                action: a,
                                available: index.available(a),
                                needed: starts.len().saturating_mul(horizon),
                            })
                        }
                        Exhaustion::Pessimistic => {
                            ret += worst * (horizon - step) as f64;
                            exhausted += 1;
                            break;
                        }
                    }
                };
                if !drawn.as_deref_mut().is_some_and(|d| d.keeps_a_copy(g, pos)) {
                    tree.remove(pos, &mut removals[g]);
                }
                let i = id as usize;
                used += 1;
                dist_sum += d;
                dist_max = dist_max.max(d);
                if self.config.trace {
                    trace.push(Match {
                        episode,
                        step,
                        transition: i,
                        distance: d,
                    });
                }
                ret += self.data.reward(i);
                if self.data.terminated(i) {
                    break;
                }
                s = self.data.next_state(i);
                at = Some(i);
            }
            returns.push(ret);
        }
        let (mean_return, standard_error) = mean_and_standard_error(&returns);
        Ok(MfmcEstimate {
            mean_return,
            standard_error,
            returns,
            mean_match_distance: if used > 0 {
                dist_sum / used as f64
            } else {
                0.0
            },
            max_match_distance: dist_max,
            transitions_used: used,
            exhausted_episodes: exhausted,
            trace,
        })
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

impl Drawn<'_> {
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

/// The `k`-sparsity `alpha_k(D)` of a dataset (Fonteneau et al.): the
/// largest, over the state-action box, distance from a point to its `k`-th
/// nearest sample. Estimated as the maximum over `probes` random points of
/// the box per action (a lower bound on the supremum that tightens with
/// more probes); MFMC's bias is at most `C * alpha_{pT}(D)` for a
/// Lipschitz constant `C`.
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
                    .map(|d| distance.weights[d] * (s[d] - st[d]).abs())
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
        let data = d.simulator().unwrap().collect(40, 3);
        let config = MfmcConfig {
            episodes: 6,
            on_exhausted: Exhaustion::Pessimistic,
            ..MfmcConfig::default()
        };
        let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
        let mfmc = MfmcEstimator::new(task, &data, &index, config.clone()).unwrap();
        let (resamples, seed) = (12, 7);
        let fast = mfmc.bootstrap(&[&WithVelocity], resamples, seed).unwrap();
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
            let mut removals = own.take_removals();
            let oracle = own
                .estimate_with(&WithVelocity, &mut removals, &starts, None, None)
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
