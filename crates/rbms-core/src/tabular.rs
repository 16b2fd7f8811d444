//! The large tabular Markov model fitted by maximum likelihood (the paper's
//! green line): the planner's grid nodes are the states (a continuous state
//! belongs to its nearest node), and `P(node' | node, a)` is the normalised
//! count of data transitions. It is planned with the same backward
//! induction as the parametric models (it is just another [`Backup`]) and
//! acts by looking up the current state's node.

use serde::{Deserialize, Serialize};

use crate::dataset::{Dataset, Transition};
use crate::grid::Grid;
use crate::planner::{Backup, Plan, ValueIteration};
use crate::task::{Policy, Task};

/// What a (node, action) pair never seen in the data leads to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Unvisited {
    /// The worst reward for every remaining step (the default: optimism
    /// about unseen pairs would send the policy into them).
    #[default]
    Pessimistic,
    /// Staying in the same node.
    SelfLoop,
    /// Ending the episode (value 0).
    Terminal,
}

/// Sparse ML transition probabilities over grid nodes.
#[derive(Clone, Debug, PartialEq)]
pub struct TabularModel {
    nodes: usize,
    actions: usize,
    /// Row `node * actions + a` owns `succ[row_start[row]..row_start[row + 1]]`.
    row_start: Vec<u32>,
    /// Successor node, or `nodes` for "terminal" (value 0).
    succ: Vec<u32>,
    prob: Vec<f32>,
    unvisited: Unvisited,
    /// `R_min`, for the pessimistic rule.
    worst_reward: f32,
}

/// Counts transitions into a [`TabularModel`] one at a time, so data that
/// are read from a file need not all be held in memory: 8 bytes per
/// transition instead of a [`Dataset`]'s 52.
pub struct TabularCounter<'g> {
    grid: &'g Grid,
    actions: usize,
    /// One sortable key per transition: (row, outcome).
    keys: Vec<u64>,
}

impl<'g> TabularCounter<'g> {
    /// An empty count on `grid` (the nodes are the states) for `task`'s
    /// actions.
    pub fn new(grid: &'g Grid, task: &dyn Task) -> Self {
        Self {
            grid,
            actions: task.actions().len(),
            keys: Vec::new(),
        }
    }

    /// Count one transition (its action index below the task's count).
    pub fn add(&mut self, t: &Transition<'_>) {
        let nodes = self.grid.len();
        let row = (self.grid.nearest(t.state) * self.actions + t.action) as u64;
        let outcome = if t.terminated {
            nodes
        } else {
            self.grid.nearest(t.next_state)
        } as u64;
        self.keys.push(row << 32 | outcome);
    }

    /// The model of every transition counted.
    pub fn finish(self, task: &dyn Task, unvisited: Unvisited) -> TabularModel {
        TabularModel::from_keys(self.grid.len(), self.actions, self.keys, task, unvisited)
    }
}

impl TabularModel {
    /// Count the transitions of `data` on `grid` (the nodes are the states).
    pub fn fit(grid: &Grid, task: &dyn Task, data: &Dataset, unvisited: Unvisited) -> Self {
        let mut counter = TabularCounter::new(grid, task);
        for t in data.iter() {
            counter.add(&t);
        }
        counter.finish(task, unvisited)
    }

    /// The normalised counts of `keys` (see [`TabularCounter`]).
    fn from_keys(
        nodes: usize,
        actions: usize,
        mut keys: Vec<u64>,
        task: &dyn Task,
        unvisited: Unvisited,
    ) -> Self {
        keys.sort_unstable();
        let rows = nodes * actions;
        let mut row_start = vec![0u32; rows + 1];
        let mut succ = Vec::new();
        let mut prob = Vec::new();
        let mut i = 0;
        while i < keys.len() {
            let row = (keys[i] >> 32) as usize;
            let mut j = i;
            while j < keys.len() && (keys[j] >> 32) as usize == row {
                j += 1;
            }
            let total = (j - i) as f32;
            let mut k = i;
            while k < j {
                let mut l = k;
                while l < j && keys[l] == keys[k] {
                    l += 1;
                }
                succ.push((keys[k] & 0xFFFF_FFFF) as u32);
                prob.push((l - k) as f32 / total);
                k = l;
            }
            row_start[row + 1] = succ.len() as u32;
            i = j;
        }
        // Rows without data keep the previous row's end: make it cumulative.
        for r in 1..=rows {
            row_start[r] = row_start[r].max(row_start[r - 1]);
        }
        Self {
            nodes,
            actions,
            row_start,
            succ,
            prob,
            unvisited,
            worst_reward: task.reward_bounds().0 as f32,
        }
    }

    /// The rule for pairs without data.
    pub fn unvisited(&self) -> Unvisited {
        self.unvisited
    }

    /// (node, action) pairs seen in the data.
    pub fn visited_pairs(&self) -> usize {
        self.row_start.windows(2).filter(|w| w[1] > w[0]).count()
    }

    /// Stored (pair, successor) entries.
    pub fn entries(&self) -> usize {
        self.succ.len()
    }

    /// Bytes held by the table.
    pub fn memory_bytes(&self) -> usize {
        self.row_start.len() * 4 + self.succ.len() * 4 + self.prob.len() * 4
    }

    /// Successors and probabilities of `(node, action)`.
    pub fn row(&self, node: usize, action: usize) -> (&[u32], &[f32]) {
        let r = node * self.actions + action;
        let (a, b) = (self.row_start[r] as usize, self.row_start[r + 1] as usize);
        (&self.succ[a..b], &self.prob[a..b])
    }

    /// Plan: the shared backward induction over this model.
    pub fn plan(&self, planner: &ValueIteration, task: &dyn Task) -> Plan {
        planner.solve_with(task, self)
    }
}

impl Backup for TabularModel {
    #[inline]
    fn expected(&self, row: usize, v: &[f32], k: usize) -> f32 {
        let (a, b) = (
            self.row_start[row] as usize,
            self.row_start[row + 1] as usize,
        );
        if a == b {
            return match self.unvisited {
                Unvisited::Pessimistic => self.worst_reward * k as f32,
                Unvisited::SelfLoop => v[row / self.actions],
                Unvisited::Terminal => 0.0,
            };
        }
        let mut e = 0.0;
        for j in a..b {
            e += self.prob[j] * v[self.succ[j] as usize];
        }
        e
    }
}

/// Acts by the greedy action of the state's nearest node.
pub struct TabularPolicy<'a> {
    /// The counts the plan was solved with (its rows are the backup).
    pub model: &'a TabularModel,
    /// The plan of that model ([`TabularModel::plan`]) on the same grid.
    pub plan: &'a Plan,
}

impl Policy for TabularPolicy<'_> {
    fn act(&self, s: &[f64]) -> usize {
        let node = self.plan.grid().nearest(s);
        self.plan.best_action(self.model, node, self.model.actions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Transition;
    use crate::grid::{Axis, GridSpec};
    use crate::rng::SimRng;
    use crate::task::{ActionSet, Dynamics, StateSpace};

    /// A 2-D lattice walk whose moves map nodes to nodes exactly.
    struct Lattice {
        space: StateSpace,
        actions: ActionSet,
    }

    impl Task for Lattice {
        fn state_space(&self) -> &StateSpace {
            &self.space
        }
        fn actions(&self) -> &ActionSet {
            &self.actions
        }
        fn reward(&self, s: &[f64]) -> f64 {
            -1.0 + 0.1 * s[1]
        }
        fn reward_bounds(&self) -> (f64, f64) {
            (-1.0, -0.6)
        }
        fn is_terminal(&self, s: &[f64]) -> bool {
            s[0] >= 4.0
        }
        fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) {
            s.fill(0.0);
        }
        fn horizon(&self) -> usize {
            8
        }
    }

    impl Dynamics for Lattice {
        fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
            next[0] = s[0] + if a == 0 { 1.0 } else { 0.0 };
            next[1] = if a == 1 { (s[1] + 1.0) % 4.0 } else { s[1] };
            if a == 2 {
                next[0] = (s[0] - 1.0).max(0.0);
            }
        }
    }

    fn setup() -> (Lattice, ValueIteration) {
        let task = Lattice {
            space: StateSpace::new(&["x", "y"], &[0.0, 0.0], &[4.0, 3.0]),
            actions: ActionSet::new(vec![0.0, 1.0, 2.0]),
        };
        let spec = GridSpec::new(
            vec![
                Axis {
                    dim: 0,
                    lo: 0.0,
                    hi: 4.0,
                    points: 5,
                },
                Axis {
                    dim: 1,
                    lo: 0.0,
                    hi: 3.0,
                    points: 4,
                },
            ],
            vec![0.0, 0.0],
        );
        let vi = ValueIteration::new(spec, &task).unwrap();
        (task, vi)
    }

    /// Every (node, action) pair once, from the true dynamics.
    fn full_data(task: &Lattice, vi: &ValueIteration) -> Dataset {
        let mut data = Dataset::new(2, 3);
        let (mut s, mut n) = ([0.0; 2], [0.0; 2]);
        for node in 0..vi.grid().len() {
            vi.grid().node_state(node, &mut s);
            if task.is_terminal(&s) {
                continue;
            }
            for a in 0..3 {
                task.step(&s, a, &mut n);
                // One-step episodes: a pair's transition may be terminal.
                data.push(Transition {
                    episode: (3 * node + a) as u32,
                    step: 0,
                    state: &s,
                    action: a,
                    reward: task.reward(&s),
                    next_state: &n,
                    terminated: task.is_terminal(&n),
                    truncated: false,
                })
                .unwrap();
            }
        }
        data
    }

    #[test]
    fn reproduces_exact_transitions_and_the_exact_plan() {
        let (task, vi) = setup();
        let data = full_data(&task, &vi);
        let model = TabularModel::fit(vi.grid(), &task, &data, Unvisited::Pessimistic);
        let (mut s, mut n) = ([0.0; 2], [0.0; 2]);
        for node in 0..vi.grid().len() {
            vi.grid().node_state(node, &mut s);
            for a in 0..3 {
                let (succ, prob) = model.row(node, a);
                if task.is_terminal(&s) {
                    assert!(succ.is_empty());
                    continue;
                }
                task.step(&s, a, &mut n);
                let want = if task.is_terminal(&n) {
                    vi.grid().len()
                } else {
                    vi.grid().nearest(&n)
                };
                assert_eq!((succ, prob), (&[want as u32][..], &[1.0f32][..]));
            }
        }
        let tabular = model.plan(&vi, &task);
        let exact = vi.plan(&task, &task).unwrap();
        assert_eq!(tabular.values(), exact.values());
        let policy = TabularPolicy {
            model: &model,
            plan: &tabular,
        };
        let lookahead = exact.policy(&task, &task);
        for node in 0..vi.grid().len() {
            vi.grid().node_state(node, &mut s);
            assert_eq!(policy.act(&s), lookahead.act(&s), "node {node}");
        }
    }

    #[test]
    fn probabilities_are_normalised_counts_and_unvisited_rules_apply() {
        let (task, vi) = setup();
        let mut data = Dataset::new(2, 3);
        let mut step = 0;
        let mut push = |s: [f64; 2], a: usize, n: [f64; 2]| {
            step += 1;
            data.push(Transition {
                episode: 0,
                step,
                state: &s,
                action: a,
                reward: -1.0,
                next_state: &n,
                terminated: false,
                truncated: false,
            })
            .unwrap()
        };
        push([1.0, 1.0], 0, [2.0, 1.0]);
        push([1.1, 0.9], 0, [2.0, 1.0]);
        push([0.9, 1.0], 0, [2.0, 2.0]);
        let g = vi.grid();
        let node = g.nearest(&[1.0, 1.0]);
        let model = TabularModel::fit(g, &task, &data, Unvisited::Pessimistic);
        let (succ, prob) = model.row(node, 0);
        assert_eq!(
            succ,
            &[g.nearest(&[2.0, 1.0]) as u32, g.nearest(&[2.0, 2.0]) as u32]
        );
        assert!((prob[0] - 2.0 / 3.0).abs() < 1e-6 && (prob[1] - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(model.visited_pairs(), 1);
        let v = vec![5.0f32; g.len() + 1];
        let row = node * 3 + 1;
        assert_eq!(model.expected(row, &v, 7), -7.0);
        let selfloop = TabularModel::fit(g, &task, &data, Unvisited::SelfLoop);
        assert_eq!(selfloop.expected(row, &v, 7), 5.0);
        let terminal = TabularModel::fit(g, &task, &data, Unvisited::Terminal);
        assert_eq!(terminal.expected(row, &v, 7), 0.0);
    }
}
