//! `margin`: the paper's Sec. IV-B rule. Gains below the bias bound
//! `2 C alpha_pT` could be MFMC's bias, so neither a search step nor the
//! final answer may rest on one.

use super::{AcceptanceRule, Evidence};
use crate::method::{MethodError, Selection};

pub(super) struct Margin;

impl AcceptanceRule for Margin {
    fn name(&self) -> &'static str {
        "margin"
    }

    fn summary(&self) -> &'static str {
        "gains must exceed the bias bound 2 C alpha_pT (the paper's Sec. IV-B; needs lipschitz)"
    }

    fn needs_lipschitz(&self) -> bool {
        true
    }

    fn step_margin(&self, margin: f64) -> f64 {
        margin
    }

    fn decide(&self, e: &Evidence<'_>, selection: &mut Selection) -> Result<(), MethodError> {
        let margin = e.margin;
        let gain = e.candidate.evaluated.score() - e.baseline.evaluated.score();
        selection.accepted = gain > margin;
        selection.reason = format!(
            "margin: its estimate beats ML's by {gain:.4}, {} the bias bound {margin:.4}",
            if selection.accepted {
                "above"
            } else {
                "not above"
            }
        );
        Ok(())
    }
}
