//! `always`: the paper's experiments' rule.

use super::{AcceptanceRule, Evidence};
use crate::method::{MethodError, Selection};

pub(super) struct Always;

impl AcceptanceRule for Always {
    fn name(&self) -> &'static str {
        "always"
    }

    fn summary(&self) -> &'static str {
        "any higher MFMC estimate wins (the paper's experiments)"
    }

    fn uses_bias_bound(&self) -> bool {
        false
    }

    fn decide(&self, _: &Evidence<'_>, selection: &mut Selection) -> Result<(), MethodError> {
        selection.reason = "always: the highest estimate wins".into();
        Ok(())
    }
}
