//! Batch data: episodes of transitions `(s, a, r, s', terminated, truncated)`
//! stored as flat, column-wise arrays (one allocation per column, not one per
//! state), which is what the fits, MFMC and the tabular counts stream over.

use std::collections::HashMap;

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
    /// A transition of an episode comes after that episode's last one
    /// (terminated or truncated), at once or after other episodes' (two
    /// logs numbered from the same ids, concatenated).
    #[error(
        "transition {index}: episode {episode} goes on after it ended (`{flag}` is 1 at its step \
         {step}); give each episode its own id"
    )]
    AfterEnd {
        /// Position of the rejected transition.
        index: usize,
        /// The episode id.
        episode: u32,
        /// The step of the episode's last transition.
        step: u32,
        /// How it ended: `terminated` or `truncated`.
        flag: &'static str,
    },
    /// A transition's step is not after its episode's previous one: a
    /// row given twice, or rows out of order.
    #[error(
        "transition {index}: episode {episode}'s step {step} comes after its step {previous}; \
         steps must increase within an episode (a row given twice, or out of order?)"
    )]
    StepOrder {
        /// Position of the rejected transition.
        index: usize,
        /// The episode id.
        episode: u32,
        /// The rejected transition's step.
        step: u32,
        /// The step of the episode's transition before it.
        previous: u32,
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

/// Where each episode of a stream of transitions stands: its last step so
/// far and whether it has ended. A transition must come after its
/// episode's last one (a larger `step`), and none may come after the
/// episode's end: a repeated or reordered row, or an id that comes back
/// after its end (another episode under a reused id, which MFMC's
/// bootstrap, [`Dataset::episode_count`] and [`Dataset::first_episodes`]
/// would take for one), would otherwise be counted as data.
///
/// The state is a function of the transitions taken (so that two datasets
/// of the same transitions compare equal): `current` holds the last
/// transition's episode while it goes on, and `seen` every other episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeOrder {
    /// Every episode taken but `current`'s: its last step, and how it
    /// ended if it has.
    seen: HashMap<u32, (u32, Option<&'static str>)>,
    /// The last transition's episode and step, while that episode goes
    /// on: the common case (episodes in runs) then needs no lookup.
    current: Option<(u32, u32)>,
}

impl EpisodeOrder {
    /// Error if `t`, transition `index` of the stream, continues an
    /// episode that has ended or does not come after its episode's last
    /// transition.
    pub fn check(&self, index: usize, t: &Transition<'_>) -> Result<(), DatasetError> {
        let (last, end) = match self.current {
            Some((episode, step)) if episode == t.episode => (step, None),
            _ => match self.seen.get(&t.episode) {
                Some(&known) => known,
                None => return Ok(()),
            },
        };
        if let Some(flag) = end {
            return Err(DatasetError::AfterEnd {
                index,
                episode: t.episode,
                step: last,
                flag,
            });
        }
        if t.step <= last {
            return Err(DatasetError::StepOrder {
                index,
                episode: t.episode,
                step: t.step,
                previous: last,
            });
        }
        Ok(())
    }

    /// Take `t` (checked) as the stream's next transition.
    pub fn record(&mut self, t: &Transition<'_>) {
        match self.current {
            Some((episode, _)) if episode == t.episode => {}
            left => {
                if let Some((episode, step)) = left {
                    self.seen.insert(episode, (step, None));
                }
                self.seen.remove(&t.episode);
            }
        }
        let end = if t.terminated {
            Some("terminated")
        } else if t.truncated {
            Some("truncated")
        } else {
            None
        };
        self.current = match end {
            None => Some((t.episode, t.step)),
            Some(_) => {
                self.seen.insert(t.episode, (t.step, end));
                None
            }
        };
    }

    /// Take a whole stream `later` whose every transition this one would
    /// take (checked where each of its episodes first appears).
    fn append(&mut self, later: &EpisodeOrder) {
        if let Some((episode, step)) = self.current.take() {
            self.seen.insert(episode, (step, None));
        }
        self.seen.extend(later.seen.iter().map(|(&k, &v)| (k, v)));
        self.current = later.current;
        if let Some((episode, _)) = self.current {
            self.seen.remove(&episode);
        }
    }
}

/// Check one transition for a dataset of `dim`-dimensional states and
/// `actions` actions, where it would be transition `index` of a stream
/// whose episodes stand at `order`: dimensions, finite values, the action's
/// range, and that it comes after its episode's last transition (what
/// [`Dataset::push`] checks, for readers that stream transitions
/// elsewhere; they [`EpisodeOrder::record`] each one they take).
pub fn check_transition(
    dim: usize,
    actions: usize,
    index: usize,
    order: &EpisodeOrder,
    t: &Transition<'_>,
) -> Result<(), DatasetError> {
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
    order.check(index, t)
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
    /// Where the transitions' episodes stand, for [`Dataset::push`].
    order: EpisodeOrder,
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
            order: EpisodeOrder::default(),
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
        check_transition(self.dim, self.actions, self.len(), &self.order, &t)?;
        self.order.record(&t);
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

    /// Append every transition of `other` (same dimension and actions);
    /// an error, and nothing appended, if `other` goes on with an episode
    /// that ended here or at a step not after this dataset's last one of
    /// that episode.
    pub fn extend(&mut self, other: &Dataset) -> Result<(), DatasetError> {
        assert_eq!((self.dim, self.actions), (other.dim, other.actions));
        // `other` is consistent in itself, so only where one of its
        // episodes first appears can it break the order here; every run
        // of an id is checked against this dataset's state before the
        // extension, which is exact since a later run's steps are larger.
        for i in 0..other.len() {
            if i == 0 || other.episode[i] != other.episode[i - 1] {
                self.order.check(self.len() + i, &other.get(i))?;
            }
        }
        if !other.is_empty() {
            self.order.append(&other.order);
        }
        self.episode.extend_from_slice(&other.episode);
        self.step.extend_from_slice(&other.step);
        self.states.extend_from_slice(&other.states);
        self.action.extend_from_slice(&other.action);
        self.reward.extend_from_slice(&other.reward);
        self.next_states.extend_from_slice(&other.next_states);
        self.terminated.extend_from_slice(&other.terminated);
        self.truncated.extend_from_slice(&other.truncated);
        Ok(())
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

    fn t<'a>(ep: u32, step: u32, s: &'a [f64], a: usize, s2: &'a [f64]) -> Transition<'a> {
        Transition {
            episode: ep,
            step,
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
        d.push(t(0, 0, &[0.0, 1.0], 1, &[0.5, 1.0])).unwrap();
        d.push(t(1, 0, &[-2.0, 1.0], 0, &[0.5, 1.0])).unwrap();
        assert!(matches!(
            d.push(t(0, 1, &[0.0], 0, &[0.0, 0.0])),
            Err(DatasetError::Dimension { index: 2, .. })
        ));
        assert!(matches!(
            d.push(t(0, 1, &[0.0, f64::NAN], 0, &[0.0, 0.0])),
            Err(DatasetError::NonFinite { .. })
        ));
        assert!(matches!(
            d.push(t(0, 1, &[0.0, 0.0], 2, &[0.0, 0.0])),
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
        for (ep, step) in [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1)] {
            d.push(t(ep, step, &[0.0, 1.0], 1, &[0.5, 1.0])).unwrap();
        }
        let first = d.first_episodes(2);
        assert_eq!(first.len(), 4);
        assert_eq!(first.episode_count(), 2);
        let ids: Vec<u32> = first.iter().map(|t| t.episode).collect();
        assert_eq!(ids, [0, 1, 0, 1]);
        assert_eq!(d.first_episodes(3).len(), 5);
        assert_eq!(d.first_episodes(0).len(), 0);
    }

    /// A transition `(id, step, end)`: `end` 0 goes on, 1 terminates, 2
    /// truncates.
    fn ended(ep: u32, step: u32, end: u8) -> Transition<'static> {
        Transition {
            terminated: end == 1,
            truncated: end == 2,
            ..t(ep, step, &[0.0, 1.0], 0, &[0.5, 1.0])
        }
    }

    proptest::proptest! {
        /// An episode's transitions may interleave with others', but each
        /// comes after its episode's last one and none after its end:
        /// `push` takes a transition exactly when no transition taken
        /// before it, of its id, ended or had a step as large (the
        /// brute-force definition), and its error says which; `extend` of
        /// two datasets takes the second exactly when pushing its
        /// transitions one by one would, and gives the same error.
        #[test]
        fn each_transition_follows_its_episode_and_none_its_end(
            stream in proptest::collection::vec((0u32..4, 0u32..8, 0u8..6), 0..40),
            split in 0usize..40,
        ) {
            let mut d = Dataset::new(2, 2);
            let mut taken: Vec<(u32, u32, u8)> = Vec::new();
            for &(ep, step, end) in &stream {
                let end = end % 3 * u8::from(end >= 3); // two in three go on
                let before: Vec<_> = taken.iter().filter(|&&(e, ..)| e == ep).collect();
                let over = before.iter().any(|&&(.., x)| x != 0);
                let behind = before.iter().any(|&&(_, s, _)| s >= step);
                match d.push(ended(ep, step, end)) {
                    Ok(()) => {
                        proptest::prop_assert!(!over && !behind);
                        taken.push((ep, step, end));
                    }
                    Err(DatasetError::AfterEnd { episode, .. }) => {
                        proptest::prop_assert!(over && episode == ep);
                    }
                    Err(DatasetError::StepOrder { episode, step: got, .. }) => {
                        proptest::prop_assert!(!over && behind && episode == ep && got == step);
                    }
                    Err(e) => proptest::prop_assert!(false, "{}", e),
                }
            }
            let split = split.min(taken.len());
            let (mut head, mut tail) = (Dataset::new(2, 2), Dataset::new(2, 2));
            let mut one_by_one = Dataset::new(2, 2);
            for (k, &(ep, step, end)) in taken.iter().enumerate() {
                one_by_one.push(ended(ep, step, end)).unwrap();
                if k < split {
                    head.push(ended(ep, step, end)).unwrap();
                }
            }
            // The tail alone is a dataset whenever it is a suffix of one.
            for &(ep, step, end) in &taken[split..] {
                tail.push(ended(ep, step, end)).unwrap();
            }
            let before = head.clone();
            head.extend(&tail).unwrap();
            proptest::prop_assert_eq!(&head, &one_by_one);
            // Joined the other way round, or the tail twice, the parts are
            // a dataset only sometimes: `extend` refuses exactly where
            // pushing one by one would, and then leaves the dataset as it
            // was.
            for (first, second) in [(&tail, &before), (&one_by_one, &tail)] {
                let mut extended = first.clone();
                let result = extended.extend(second);
                let mut by_push = first.clone();
                let expected = second.iter().try_for_each(|t| by_push.push(t));
                proptest::prop_assert_eq!(&result, &expected);
                proptest::prop_assert_eq!(&extended, if result.is_ok() { &by_push } else { first });
            }
        }
    }

    /// Two logs numbered from 0, one after the other: the second's episode
    /// 0 is refused where it starts, by `push` and by `extend` alike.
    #[test]
    fn a_reused_episode_id_is_refused() {
        let log = || {
            let mut d = Dataset::new(2, 2);
            for (ep, step, end) in [(0, 0, 0), (0, 1, 2), (1, 0, 0), (1, 1, 1)] {
                d.push(ended(ep, step, end)).unwrap();
            }
            d
        };
        let mut both = log();
        let e = both.push(ended(0, 0, 0)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "transition 4: episode 0 goes on after it ended (`truncated` is 1 at its step 1); \
             give each episode its own id"
        );
        assert_eq!(both.extend(&log()), Err(e));
        assert_eq!(both.len(), 4);
    }

    /// A row given twice is refused at the copy, naming both steps.
    #[test]
    fn a_repeated_row_is_refused() {
        let mut d = Dataset::new(2, 2);
        d.push(ended(7, 0, 0)).unwrap();
        d.push(ended(7, 1, 0)).unwrap();
        let e = d.push(ended(7, 1, 0)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "transition 2: episode 7's step 1 comes after its step 1; steps must increase within \
             an episode (a row given twice, or out of order?)"
        );
        d.push(ended(7, 5, 1)).unwrap();
        assert_eq!(d.len(), 3);
    }
}
