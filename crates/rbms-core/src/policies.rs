//! Built-in policy classes for policy search (`rbms-ps`): families of
//! deterministic policies with a few physically meaningful parameters.
//! Mountain car's switching line lives with its domain
//! ([`crate::domains::mountain_car::SwitchingLine`]); the linear law here
//! serves any domain whose action is a scalar command.

use crate::task::{ActionSet, ParamSpec, PolicyClass, StateSpace};

/// Linear state feedback quantised to the action set:
/// `a = nearest(sum_i k_i s_i)`, with one gain `k_<state name>` per
/// observed dimension in a box the domain chooses. A command exactly
/// between two actions takes the lower one ([`ActionSet::nearest`]).
#[derive(Clone, Debug)]
pub struct LinearFeedback {
    name: String,
    params: Vec<ParamSpec>,
    actions: ActionSet,
}

impl LinearFeedback {
    /// The law over `space` acting on `actions`; `gain_limits[i]` bounds
    /// the gain of dimension `i` to `[-limit, limit]`, so the box centre is
    /// the zero law and either sign of feedback can be learned.
    pub fn new(name: &str, space: &StateSpace, actions: ActionSet, gain_limits: &[f64]) -> Self {
        assert_eq!(
            gain_limits.len(),
            space.dim(),
            "one gain limit per state dimension"
        );
        let params = space
            .names
            .iter()
            .zip(gain_limits)
            .map(|(n, &k)| ParamSpec::new(&format!("k_{n}"), -k, k, false))
            .collect();
        Self {
            name: name.into(),
            params,
            actions,
        }
    }
}

impl PolicyClass for LinearFeedback {
    fn name(&self) -> &str {
        &self.name
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn act(&self, theta: &[f64], s: &[f64]) -> usize {
        let u: f64 = theta.iter().zip(s).map(|(k, x)| k * x).sum();
        self.actions.nearest(u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantises_the_command_to_the_nearest_action() {
        let space = StateSpace::new(&["x", "v"], &[-1.0, -1.0], &[1.0, 1.0]);
        let class = LinearFeedback::new(
            "lf",
            &space,
            ActionSet::new(vec![-1.0, 0.0, 1.0]),
            &[2.0, 2.0],
        );
        let names: Vec<_> = class.params().iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["k_x", "k_v"]);
        assert_eq!(class.act(&[1.0, 0.0], &[0.8, 0.3]), 2, "u = 0.8 -> +1");
        assert_eq!(
            class.act(&[1.0, -1.0], &[0.8, 0.3]),
            1,
            "u = 0.5 ties -> lower"
        );
        assert_eq!(class.act(&[-2.0, 0.0], &[0.8, 0.0]), 0, "u = -1.6 -> -1");
        assert_eq!(
            class.params()[0].from_unit(0.5),
            0.0,
            "the centre is the zero law"
        );
    }
}
