//! `guarded`: `confident`, also guarded against MFMC's bias. A class that
//! fits the data to their noise floor has nothing to win but noise, and a
//! gain must survive the model correction, which removes the bias that
//! match distances put into plain MFMC.

use super::confident::bootstrap_test;
use super::{AcceptanceRule, Evidence, GainTest, KEEPING};
use crate::lack_of_fit::{FitVerdict, LackOfFit};
use crate::method::report::join_numbers;
use crate::method::{MethodError, Selection};

pub(super) struct Guarded;

impl AcceptanceRule for Guarded {
    fn name(&self) -> &'static str {
        "guarded"
    }

    fn summary(&self) -> &'static str {
        "confident, and ML's residuals must exceed the data's noise floor and model-corrected MFMC must confirm the gain, else ML"
    }

    fn decide(&self, e: &Evidence<'_>, selection: &mut Selection) -> Result<(), MethodError> {
        let name = self.name();
        // The cheap test first.
        if let Some(why) = nothing_to_win(e.lack_of_fit) {
            selection.accepted = false;
            selection.reason = format!("{name}: {why}; {KEEPING}");
            return Ok(());
        }
        // One bootstrapper for both tests: the same resamples, drawn over
        // one episode table.
        let policies = e.policies();
        let bootstrapper = e.mfmc.bootstrapper(&policies, e.mfmc_seed, e.monitor);
        let bound = bootstrap_test(name, e, &bootstrapper, selection)?;
        if !selection.accepted {
            return Ok(());
        }
        // The second judge, on the same resamples and start states.
        let Some(correction) = e.correction else {
            selection.accepted = false;
            selection.reason = format!(
                "{name}: {bound}, but ML's model diverges on a logged state, so \
                 model-corrected MFMC cannot confirm it; {KEEPING}"
            );
            return Ok(());
        };
        let (rbms, margin) = (e.settings, e.margin);
        let test = GainTest::run(rbms.bootstrap, rbms.confidence, margin, |r| {
            bootstrapper.corrected_replicates(correction, r)
        })?;
        let lower = test.lower;
        selection.corrected_improvement_mean = Some(test.mean);
        selection.corrected_improvement_lower_bound = Some(lower);
        selection.corrected_resamples = Some(test.resamples);
        selection.accepted = lower > margin;
        let rounds = test.rounds(rbms.bootstrap);
        selection.reason = format!(
            "{name}: {bound}; by model-corrected MFMC it is {lower:.4} ({})",
            if selection.accepted {
                format!("confirmed{rounds}")
            } else {
                format!(
                    "not above {margin:.4}{rounds}: the gain plain MFMC sees may be its bias \
                     where the data are sparse; {KEEPING}"
                )
            }
        );
        Ok(())
    }
}

/// Why the lack-of-fit test leaves nothing for RBMS to win, if it does:
/// the data cannot tell noise from misfit, or ML's class fits them to
/// their noise floor.
fn nothing_to_win(lack_of_fit: Option<&LackOfFit>) -> Option<String> {
    match lack_of_fit {
        None => Some(
            "the data cannot tell noise from misfit (no transition has a near neighbour \
             of its action in another episode)"
                .to_string(),
        ),
        Some(l) if l.verdict != FitVerdict::Misspecified => Some(format!(
            "{} (residual / noise floor F = {}, its lower bound {} is not above 1), so a \
             better model in the class could only be noise",
            l.verdict.describe(),
            join_numbers(&l.ratio),
            join_numbers(&l.lower_bound)
        )),
        Some(_) => None,
    }
}
