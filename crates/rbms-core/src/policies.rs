//! Built-in policy classes for policy search (`rbms-ps`): families of
//! deterministic policies with a few physically meaningful parameters.
//! Mountain car's switching line lives with its domain
//! ([`crate::domains::mountain_car::SwitchingLine`]); the linear law here
//! serves any domain whose action is a scalar command.

use crate::distance::DistanceSpec;
use crate::task::{ActionSet, ParamSpec, PolicyClass, StateSpace};

/// Linear state feedback quantised to the action set:
/// `a = nearest(sum_i k_i s_i)`, with one gain `k_<state name>` per
/// dimension the MFMC distance weighs, in a box the domain chooses. A
/// command exactly between two actions takes the lower one
/// ([`ActionSet::nearest`]).
///
/// The law reads no dimension the distance ignores (weight 0): MFMC
/// matches on the weighed ones only, so it would act on an unrelated
/// logged value of such a dimension and estimate a law that the true
/// system runs quite differently (cart-pole's `x`, which drifts on the
/// true system but stays near its logged start in every match).
#[derive(Clone, Debug)]
pub struct LinearFeedback {
    name: String,
    params: Vec<ParamSpec>,
    /// The state dimension each gain multiplies.
    reads: Vec<usize>,
    actions: ActionSet,
}

impl LinearFeedback {
    /// The law over the dimensions of `space` that `distance` weighs,
    /// acting on `actions`; `gain_limits[i]` bounds the gain of dimension
    /// `i` to `[-limit, limit]`, so the box centre is the zero law and
    /// either sign of feedback can be learned.
    pub fn new(
        name: &str,
        space: &StateSpace,
        actions: ActionSet,
        gain_limits: &[f64],
        distance: &DistanceSpec,
    ) -> Self {
        assert_eq!(
            (gain_limits.len(), distance.weights.len()),
            (space.dim(), space.dim()),
            "one gain limit and one distance weight per state dimension"
        );
        let reads: Vec<usize> = (0..space.dim())
            .filter(|&d| distance.weights[d] > 0.0)
            .collect();
        let params = reads
            .iter()
            .map(|&d| {
                ParamSpec::new(
                    &format!("k_{}", space.names[d]),
                    -gain_limits[d],
                    gain_limits[d],
                    false,
                )
            })
            .collect();
        Self {
            name: name.into(),
            params,
            reads,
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
        let u: f64 = theta.iter().zip(&self.reads).map(|(k, &d)| k * s[d]).sum();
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
            &DistanceSpec::range_normalised(&space),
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

    #[test]
    fn reads_only_the_dimensions_mfmc_matches_on() {
        let space = StateSpace::new(&["x", "v", "w"], &[-1.0; 3], &[1.0; 3]);
        let mut distance = DistanceSpec::range_normalised(&space);
        distance.weights[0] = 0.0;
        let class = LinearFeedback::new(
            "lf",
            &space,
            ActionSet::new(vec![-1.0, 1.0]),
            &[2.0, 3.0, 4.0],
            &distance,
        );
        let names: Vec<_> = class.params().iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["k_v", "k_w"], "no gain on the ignored x");
        assert_eq!(class.params()[1].hi, 4.0, "w keeps its own limit");
        // u = 1 * v - 1 * w, whatever x is.
        for x in [-1.0, 0.0, 1.0] {
            assert_eq!(class.act(&[1.0, -1.0], &[x, 0.5, 0.1]), 1);
            assert_eq!(class.act(&[1.0, -1.0], &[x, 0.1, 0.5]), 0);
        }
    }
}
