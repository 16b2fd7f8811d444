//! Batch data: episodes of transitions `(s, a, r, s', terminated, truncated)`
//! stored as flat, column-wise arrays (one allocation per column, not one per
//! state), which is what the fits, MFMC and the tabular counts stream over.

/// What went wrong when adding a transition. `index` is the transition's
/// position in the dataset, which file readers map back to a line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DatasetError {
    /// A state or next state has the wrong length.
    #[error("transition {index}: expected a state of dimension {expected}, got {got}")]
    Dimension {
        /// Position of the rejected transition.
        index: usize,
        /// The dataset's state dimension.
        expected: usize,
        /// The offending state's length.
        got: usize,
    },
    /// A state component or the reward is NaN or infinite.
    #[error("transition {index}: {field} is not finite ({value})")]
    NonFinite {
        /// Position of the rejected transition.
        index: usize,
        /// Which value: `state[d]`, `next state[d]` or `reward`.
        field: String,
        /// The value itself.
        value: f64,
    },
    /// The action index is not below the dataset's action count.
    #[error("transition {index}: action index {action} is out of range (the domain has {actions} actions)")]
    Action {
        /// Position of the rejected transition.
        index: usize,
        /// The offending action index.
        action: usize,
        /// The dataset's action count.
        actions: usize,
    },
    /// A transition of an episode follows that episode's terminal one.
    #[error(
        "transition {index}: episode {episode} goes on after its terminal transition \
         (`terminated` is 1 on its previous step, {step})"
    )]
    AfterTerminal {
        /// Position of the rejected transition.
        index: usize,
        /// The episode id.
        episode: u32,
        /// The step of the terminal transition before it.
        step: u32,
    },
    /// An operation that needs data got none (see
    /// [`Dataset::require_nonempty`]).
    #[error("the dataset has no transitions")]
    Empty,
}

/// One transition, borrowed from a [`Dataset`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// Id of the episode it belongs to (not necessarily contiguous).
    pub episode: u32,
    /// Its index within the episode, from 0.
    pub step: u32,
    /// The observed state `s` the step leaves.
    pub state: &'a [f64],
    /// The action index taken in `s`.
    pub action: usize,
    /// `R(s)`, the reward of the state left.
    pub reward: f64,
    /// The observed next state `s'`.
    pub next_state: &'a [f64],
    /// `s'` is terminal: the episode ended there (Gymnasium's sense).
    pub terminated: bool,
    /// The episode was cut after this step without reaching a terminal
    /// state (at the horizon, in simulated data).
    pub truncated: bool,
}

/// Check one transition for a dataset of `dim`-dimensional states and
/// `actions` actions, where it would be transition `index`, after one
/// that ended episode `ended.0` at step `ended.1` if it did: dimensions,
/// finite values, the action's range, and that it does not continue an
/// episode past its terminal transition (what [`Dataset::push`] checks,
/// for readers that stream transitions elsewhere).
pub fn check_transition(
    dim: usize,
    actions: usize,
    index: usize,
    ended: Option<(u32, u32)>,
    t: &Transition<'_>,
) -> Result<(), DatasetError> {
    if let Some((_, step)) = ended.filter(|&(episode, _)| episode == t.episode) {
        return Err(DatasetError::AfterTerminal {
            index,
            episode: t.episode,
            step,
        });
    }
    for (s, name) in [(t.state, "state"), (t.next_state, "next state")] {
        if s.len() != dim {
            return Err(DatasetError::Dimension {
                index,
                expected: dim,
                got: s.len(),
            });
        }
        if let Some((d, &v)) = s.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(DatasetError::NonFinite {
                index,
                field: format!("{name}[{d}]"),
                value: v,
            });
        }
    }
    if !t.reward.is_finite() {
        return Err(DatasetError::NonFinite {
            index,
            field: "reward".into(),
            value: t.reward,
        });
    }
    if t.action >= actions {
        return Err(DatasetError::Action {
            index,
            action: t.action,
            actions,
        });
    }
    Ok(())
}

/// A set of transitions over a state of fixed dimension.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    dim: usize,
    actions: usize,
    episode: Vec<u32>,
    step: Vec<u32>,
    states: Vec<f64>,
    action: Vec<u16>,
    reward: Vec<f64>,
    next_states: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
}

impl Dataset {
    /// An empty dataset for states of dimension `dim` and `actions` actions.
    pub fn new(dim: usize, actions: usize) -> Self {
        Self {
            dim,
            actions,
            episode: Vec::new(),
            step: Vec::new(),
            states: Vec::new(),
            action: Vec::new(),
            reward: Vec::new(),
            next_states: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
        }
    }

    /// The state dimension every transition has.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The number of actions; every action index is below it.
    pub fn action_count(&self) -> usize {
        self.actions
    }

    /// The number of transitions.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// Whether there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// Number of distinct episode ids.
    pub fn episode_count(&self) -> usize {
        let mut ids = self.episode.clone();
        ids.sort_unstable();
        ids.dedup();
        ids.len()
    }

    /// Append one transition after validating it ([`check_transition`]);
    /// on error nothing is added.
    pub fn push(&mut self, t: Transition<'_>) -> Result<(), DatasetError> {
        let ended = self
            .len()
            .checked_sub(1)
            .filter(|&i| self.terminated[i])
            .map(|i| (self.episode[i], self.step[i]));
        check_transition(self.dim, self.actions, self.len(), ended, &t)?;
        self.episode.push(t.episode);
        self.step.push(t.step);
        self.states.extend_from_slice(t.state);
        self.action.push(t.action as u16);
        self.reward.push(t.reward);
        self.next_states.extend_from_slice(t.next_state);
        self.terminated.push(t.terminated);
        self.truncated.push(t.truncated);
        Ok(())
    }

    /// Append every transition of `other` (same dimension and actions).
    pub fn extend(&mut self, other: &Dataset) {
        assert_eq!((self.dim, self.actions), (other.dim, other.actions));
        self.episode.extend_from_slice(&other.episode);
        self.step.extend_from_slice(&other.step);
        self.states.extend_from_slice(&other.states);
        self.action.extend_from_slice(&other.action);
        self.reward.extend_from_slice(&other.reward);
        self.next_states.extend_from_slice(&other.next_states);
        self.terminated.extend_from_slice(&other.terminated);
        self.truncated.extend_from_slice(&other.truncated);
    }

    /// Transition `i`, borrowing its states; panics if `i >= len()`.
    pub fn get(&self, i: usize) -> Transition<'_> {
        Transition {
            episode: self.episode[i],
            step: self.step[i],
            state: self.state(i),
            action: self.action[i] as usize,
            reward: self.reward[i],
            next_state: self.next_state(i),
            terminated: self.terminated[i],
            truncated: self.truncated[i],
        }
    }

    /// Every transition, in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Transition<'_>> + '_ {
        (0..self.len()).map(|i| self.get(i))
    }

    /// The state `s` of transition `i`.
    pub fn state(&self, i: usize) -> &[f64] {
        &self.states[i * self.dim..(i + 1) * self.dim]
    }

    /// The next state `s'` of transition `i`.
    pub fn next_state(&self, i: usize) -> &[f64] {
        &self.next_states[i * self.dim..(i + 1) * self.dim]
    }

    /// The action index of transition `i`.
    pub fn action(&self, i: usize) -> usize {
        self.action[i] as usize
    }

    /// The reward `R(s)` of transition `i`.
    pub fn reward(&self, i: usize) -> f64 {
        self.reward[i]
    }

    /// Whether transition `i` ends in a terminal state.
    pub fn terminated(&self, i: usize) -> bool {
        self.terminated[i]
    }

    /// All states, row-major `len() x dim()`.
    pub fn states(&self) -> &[f64] {
        &self.states
    }

    /// All next states, row-major `len() x dim()`.
    pub fn next_states(&self) -> &[f64] {
        &self.next_states
    }

    /// The transitions for which `keep` holds, in order.
    pub fn filter(&self, mut keep: impl FnMut(&Transition<'_>) -> bool) -> Dataset {
        let mut out = Dataset::new(self.dim, self.actions);
        for t in self.iter() {
            if keep(&t) {
                out.push(t)
                    .expect("a valid dataset's transitions stay valid");
            }
        }
        out
    }

    /// The transitions of the first `n` distinct episode ids, by order of
    /// first appearance, for data-size sweeps. Ids are counted as
    /// [`Dataset::episode_count`] counts them, so interleaved or repeated
    /// runs of one id are one episode: `first_episodes(n).episode_count()`
    /// is `min(n, episode_count())`.
    pub fn first_episodes(&self, n: usize) -> Dataset {
        let mut kept = std::collections::HashSet::new();
        self.filter(|t| kept.contains(&t.episode) || (kept.len() < n && kept.insert(t.episode)))
    }

    /// Error unless the dataset has at least one transition.
    pub fn require_nonempty(&self) -> Result<(), DatasetError> {
        if self.is_empty() {
            Err(DatasetError::Empty)
        } else {
            Ok(())
        }
    }
}

/// A rule that keeps some states: the "relevant region" of trimmed ML.
///
/// ```
/// use rbms_core::dataset::StateFilter;
///
/// /// Keeps states inside a disc around the origin (two dimensions).
/// struct Disc(f64);
/// impl StateFilter for Disc {
///     fn keeps(&self, s: &[f64]) -> bool { s[0].hypot(s[1]) <= self.0 }
/// }
/// assert!(Disc(1.0).keeps(&[0.5, 0.5]));
/// assert!(!Disc(1.0).keeps(&[1.0, 1.0]));
/// ```
pub trait StateFilter: Send + Sync {
    /// Whether a transition leaving state `s` is kept.
    fn keeps(&self, s: &[f64]) -> bool;

    /// The transitions of `data` whose state is kept, in order.
    fn apply(&self, data: &Dataset) -> Dataset {
        data.filter(|t| self.keeps(t.state))
    }
}

/// A one-dimension threshold such as "only transitions with `x >= -pi/2`".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateAtLeast {
    /// The state dimension compared.
    pub dim: usize,
    /// The smallest value kept.
    pub min: f64,
}

impl StateFilter for StateAtLeast {
    fn keeps(&self, s: &[f64]) -> bool {
        s[self.dim] >= self.min
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t<'a>(ep: u32, s: &'a [f64], a: usize, s2: &'a [f64]) -> Transition<'a> {
        Transition {
            episode: ep,
            step: 0,
            state: s,
            action: a,
            reward: -1.0,
            next_state: s2,
            terminated: false,
            truncated: false,
        }
    }

    #[test]
    fn push_validates_and_filters() {
        let mut d = Dataset::new(2, 2);
        d.push(t(0, &[0.0, 1.0], 1, &[0.5, 1.0])).unwrap();
        d.push(t(1, &[-2.0, 1.0], 0, &[0.5, 1.0])).unwrap();
        assert!(matches!(
            d.push(t(0, &[0.0], 0, &[0.0, 0.0])),
            Err(DatasetError::Dimension { index: 2, .. })
        ));
        assert!(matches!(
            d.push(t(0, &[0.0, f64::NAN], 0, &[0.0, 0.0])),
            Err(DatasetError::NonFinite { .. })
        ));
        assert!(matches!(
            d.push(t(0, &[0.0, 0.0], 2, &[0.0, 0.0])),
            Err(DatasetError::Action { action: 2, .. })
        ));
        assert_eq!(d.len(), 2);
        let kept = StateAtLeast { dim: 0, min: -1.0 }.apply(&d);
        assert_eq!(kept.len(), 1);
        assert_eq!(kept.state(0), &[0.0, 1.0]);
        assert_eq!(d.first_episodes(1).len(), 1);
        assert_eq!(d.episode_count(), 2);
    }

    /// `first_episodes` counts distinct ids like `episode_count`: with ids
    /// interleaved (0, 1, 0, 2, 1) the first two episodes are ids 0 and 1,
    /// all four of their transitions (counting runs of consecutive ids would
    /// keep only the first two transitions).
    #[test]
    fn first_episodes_counts_distinct_ids_when_interleaved() {
        let mut d = Dataset::new(2, 2);
        for ep in [0, 1, 0, 2, 1] {
            d.push(t(ep, &[0.0, 1.0], 1, &[0.5, 1.0])).unwrap();
        }
        let first = d.first_episodes(2);
        assert_eq!(first.len(), 4);
        assert_eq!(first.episode_count(), 2);
        let ids: Vec<u32> = first.iter().map(|t| t.episode).collect();
        assert_eq!(ids, [0, 1, 0, 1]);
        assert_eq!(d.first_episodes(3).len(), 5);
        assert_eq!(d.first_episodes(0).len(), 0);
    }
}
