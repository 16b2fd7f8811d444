//! `confident`: the answer must beat ML with confidence on data that can
//! show the whole horizon. It sees MFMC's noise, not its bias.

use super::{AcceptanceRule, Evidence, GainTest, KEEPING};
use crate::method::{MethodError, Selection};
use crate::mfmc::Bootstrapper;

pub(super) struct Confident;

impl AcceptanceRule for Confident {
    fn name(&self) -> &'static str {
        "confident"
    }

    fn summary(&self) -> &'static str {
        "the answer must beat ML with confidence (paired bootstrap) on data that hold p T transitions per action, else ML"
    }

    fn decide(&self, e: &Evidence<'_>, selection: &mut Selection) -> Result<(), MethodError> {
        let policies = e.policies();
        let bootstrapper = e.mfmc.bootstrapper(&policies, e.mfmc_seed, e.monitor);
        bootstrap_test(self.name(), e, &bootstrapper, selection).map(drop)
    }
}

/// The paired bootstrap test of the gain and the pool condition, recorded
/// in `selection` with reasons under the rule `name`: both must hold, a
/// confident gain on data that can show the whole horizon (else the gain
/// may hold only early on). Returns the bound's description, for a rule
/// that goes on to another test.
pub(super) fn bootstrap_test(
    name: &str,
    e: &Evidence<'_>,
    bootstrapper: &Bootstrapper<'_>,
    selection: &mut Selection,
) -> Result<String, MethodError> {
    let (rbms, mfmc, margin) = (e.settings, e.mfmc, e.margin);
    let test = GainTest::run(rbms.bootstrap, rbms.confidence, margin, |r| {
        bootstrapper.replicates(r)
    })?;
    let lower = test.lower;
    selection.improvement_mean = Some(test.mean);
    selection.improvement_lower_bound = Some(lower);
    selection.resamples = Some(test.resamples);
    selection.confidence = Some(rbms.confidence);
    let (pool, need) = (mfmc.index().smallest_pool(), mfmc.full_horizon_need());
    selection.smallest_pool = Some(pool);
    selection.full_horizon_need = Some(need);
    let confident = lower > margin;
    selection.accepted = confident && pool >= need;
    let percent = 100.0 * rbms.confidence;
    let bound = format!(
        "the {percent:.0} % lower bound of its gain over ML is {lower:.4} ({} {margin:.4}{})",
        if confident { "above" } else { "not above" },
        test.rounds(rbms.bootstrap),
    );
    selection.reason = if pool < need {
        format!(
            "{name}: {bound}, but some action can be matched to only {pool} logged \
             transitions, fewer than the p T = {need} that p episodes of the whole \
             horizon need (alpha_pT is infinite), so the data cannot show whether the \
             gain lasts; {KEEPING}"
        )
    } else if !confident {
        format!("{name}: {bound}; {KEEPING}")
    } else {
        format!("{name}: {bound}")
    };
    Ok(bound)
}
