//! The MFMC distance between state-action pairs (the paper's Eq. 8):
//!
//! ```text
//! Delta((s, a), (s', a')) = sum_d w_d |s_d - s'_d|  +  action term
//! ```
//!
//! with `w_d = 1 / range_d` for range normalisation (0 leaves a dimension
//! out), and the action term either infinite when the actions differ
//! ([`ActionTerm::Exact`]) or `w_a |a - a'|` on the action values
//! ([`ActionTerm::Weighted`], for many ordered actions).
//!
//! On a dimension the task's [`StateSpace`] declares periodic, `|s_d - s'_d|`
//! is the shorter way round its circle ([`StateSpace::difference`]); the
//! weights are the same, so the periodic part of the distance is read from
//! the task, never from the spec.

use crate::config::{check, ConfigError};
use crate::task::StateSpace;

/// How actions enter the distance.
#[derive(Clone, Debug, PartialEq)]
pub enum ActionTerm {
    /// Only transitions with the same action match.
    Exact,
    /// `weight * |a - a'|` on action values.
    Weighted(f64),
}

/// The weights of the MFMC distance.
#[derive(Clone, Debug, PartialEq)]
pub struct DistanceSpec {
    /// Per state dimension weight (`1 / range`, or 0 to ignore it).
    pub weights: Vec<f64>,
    /// How the actions of the two pairs are compared.
    pub action: ActionTerm,
}

impl DistanceSpec {
    /// `sum_d |s_d - s'_d| / range_d` over every dimension, exact actions.
    pub fn range_normalised(space: &StateSpace) -> Self {
        Self {
            weights: (0..space.dim()).map(|d| 1.0 / space.range(d)).collect(),
            action: ActionTerm::Exact,
        }
    }

    /// Check the weights against a state of dimension `state_dim`: one per
    /// dimension, finite and `>= 0`, at least one positive (else every
    /// transition would tie).
    pub fn validate(&self, state_dim: usize) -> Result<(), ConfigError> {
        check(
            self.weights.len() == state_dim,
            "distance.weights",
            "needs one weight per state dimension",
        )?;
        check(
            self.weights.iter().all(|w| w.is_finite() && *w >= 0.0),
            "distance.weights",
            "weights must be finite and >= 0",
        )?;
        check(
            self.weights.iter().any(|w| *w > 0.0),
            "distance.weights",
            "at least one dimension must count",
        )?;
        if let ActionTerm::Weighted(w) = self.action {
            check(
                w.is_finite() && w >= 0.0,
                "distance.action",
                "weight must be finite and >= 0",
            )?;
        }
        Ok(())
    }
}
