//! The policy a fitted model gives: planned on the domain's grid, or a
//! policy class bound to its fitted parameters.

use crate::domains::Domain;
use crate::planner::{Plan, ValueIteration};
use crate::tabular::{TabularModel, TabularPolicy};
use crate::task::{named, named_in, Bound, BoundPolicy, Dynamics, Named, Policy};

use super::{policy_class, true_dynamics, MethodError, Model};

/// How a fitted model's policy acts, with the plan it acts on.
enum Acting<'a> {
    /// One-step lookahead through these dynamics on the plan.
    Lookahead(Plan, Lookahead<'a>),
    /// The greedy action of the state's nearest node.
    Tabular(Plan, &'a TabularModel),
    /// A policy class at fixed parameters (nothing was planned).
    Direct(BoundPolicy<'a>),
}

enum Lookahead<'a> {
    True(&'a dyn Dynamics),
    Class(Bound<'a>),
}

impl Lookahead<'_> {
    fn dynamics(&self) -> &dyn Dynamics {
        match self {
            Lookahead::True(d) => *d,
            Lookahead::Class(b) => b,
        }
    }
}

/// The policy a fitted model gives: planned on the domain's grid, or (for
/// [`Model::Policy`]) the policy class at the fitted parameters.
pub struct PlannedPolicy<'a> {
    domain: &'a dyn Domain,
    acting: Acting<'a>,
}

impl PlannedPolicy<'_> {
    /// The value function the policy acts on (`None` for a direct policy).
    pub fn plan(&self) -> Option<&Plan> {
        match &self.acting {
            Acting::Lookahead(plan, _) | Acting::Tabular(plan, _) => Some(plan),
            Acting::Direct(_) => None,
        }
    }
}

impl PlannedPolicy<'_> {
    /// `f` applied to the policy this one acts as.
    fn with<R>(&self, f: impl FnOnce(&dyn Policy) -> R) -> R {
        match &self.acting {
            Acting::Lookahead(plan, m) => f(&plan.policy(self.domain.task(), m.dynamics())),
            Acting::Tabular(plan, model) => f(&TabularPolicy { model, plan }),
            Acting::Direct(policy) => f(policy),
        }
    }
}

impl Policy for PlannedPolicy<'_> {
    fn act(&self, s: &[f64]) -> usize {
        self.with(|p| p.act(s))
    }

    fn act_batch(&self, states: &[f64], actions: &mut [usize]) {
        self.with(|p| p.act_batch(states, actions))
    }

    fn batch_rows(&self) -> usize {
        self.with(|p| p.batch_rows())
    }
}

impl Model {
    /// Plan with this model on the domain's grid (a [`Model::Policy`] is
    /// only bound to its parameters).
    pub fn plan<'a>(&'a self, domain: &'a dyn Domain) -> Result<PlannedPolicy<'a>, MethodError> {
        let task = domain.task();
        let planner = || ValueIteration::new(domain.grid(), task);
        let acting = match self {
            Model::TrueModel => {
                let m = true_dynamics(domain)?;
                Acting::Lookahead(planner()?.plan(task, m)?, Lookahead::True(m))
            }
            Model::Parametric(theta) => {
                let m = Bound {
                    class: domain.model_class(),
                    theta,
                };
                Acting::Lookahead(planner()?.plan(task, &m)?, Lookahead::Class(m))
            }
            Model::Tabular(model) => Acting::Tabular(model.plan(&planner()?, task), model),
            Model::Policy(theta) => Acting::Direct(BoundPolicy {
                class: policy_class(domain)?,
                theta,
            }),
        };
        Ok(PlannedPolicy { domain, acting })
    }

    /// The fitted parameters: a parametric model's, or a direct policy's.
    pub fn theta(&self) -> Option<&[f64]> {
        match self {
            Model::Parametric(theta) | Model::Policy(theta) => Some(theta),
            Model::TrueModel | Model::Tabular(_) => None,
        }
    }

    /// The fitted parameters by the names of the class they belong to (the
    /// domain's model class, or its policy class for a direct policy).
    pub fn named_theta(&self, domain: &dyn Domain) -> Result<Option<Named>, MethodError> {
        Ok(match self {
            Model::Parametric(theta) => Some(named(domain.model_class(), theta)),
            Model::Policy(theta) => Some(named_in(policy_class(domain)?.params(), theta)),
            Model::TrueModel | Model::Tabular(_) => None,
        })
    }
}
