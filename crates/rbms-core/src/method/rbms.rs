//! RBMS as a pipeline of stages, each a function of a few typed inputs:
//! the objective (MFMC over the shared index, the bias bound), the search
//! (kept in the [`Learner`] for the methods that search alike), the
//! finalists' second judgement, ML's baseline, the diagnostics every
//! report carries (lack of fit, model-corrected estimates), the
//! acceptance rule's decision, and the report.

use std::borrow::Cow;
use std::time::Instant;

use crate::lack_of_fit::{lack_of_fit, LackOfFit, OneStepResiduals};
use crate::mfmc::{self, sparsity, Correction, MfmcConfig, MfmcEstimate, MfmcEstimator, MfmcIndex};
use crate::monitor::{After, Monitor, StopOnly};
use crate::planner::ValueIteration;
use crate::rng::{derive_seed, Stream};
use crate::search::{
    Evaluated, EvaluationError, Rbms, RbmsConfig, RbmsObjective, RbmsResult, SearchSpace,
    TraceEntry,
};
use crate::task::{named, named_in, Bound, ParamSpec, Policy, PolicyClass};

use super::accept::{Acceptance, Contender, Evidence};
use super::learner::Learner;
use super::{
    Finalist, MethodError, MlReport, Model, RbmsReport, RbmsSettings, SearchPoint, Selection,
};

/// One RBMS fit's inputs: where it runs, its settings and rule, and (for
/// policy search) the policy class searched instead of the model class.
pub(super) struct RbmsRequest<'a> {
    pub learner: &'a Learner<'a>,
    pub settings: &'a RbmsSettings,
    pub accept: Acceptance,
    pub policies: Option<&'a dyn PolicyClass>,
    pub seed: u64,
}

/// RBMS with ML's fit `start` as the baseline: the search over the
/// domain's model class, or over the policy class when the request has
/// one (model search starts from `start`, policy search from the policy
/// box's centre), then the acceptance rule's choice between its best
/// point and ML's model.
pub(super) fn run(
    req: &RbmsRequest<'_>,
    start: Vec<f64>,
    ml_report: MlReport,
    monitor: &dyn Monitor,
) -> Result<(Model, RbmsReport), MethodError> {
    let started = Instant::now();
    let (domain, rbms) = (req.learner.domain(), req.settings);
    let task = domain.task();
    let index = req.learner.mfmc_index(task, domain.distance())?;
    let mfmc_seed = rbms.mfmc_seed.unwrap_or(req.seed);
    let mfmc = MfmcEstimator::new(
        task,
        req.learner.data(),
        &index,
        rbms.mfmc_config(mfmc_seed),
    )?;
    let (margin, alpha_pt) = bias_bound(req, &mfmc, mfmc_seed)?;
    // Policy search plans nothing (ML's baseline plans with its own planner).
    let (planner, coarse_planner);
    let (space, coarse) = match req.policies {
        None => {
            let models = |planner| SearchSpace::Models {
                task,
                class: domain.model_class(),
                planner,
            };
            let grid = domain.grid();
            // A grid too coarse to coarsen (2 nodes an axis) is searched as is.
            let coarse_grid = Some(grid.coarsened(rbms.coarsen)).filter(|g| *g != grid);
            planner = ValueIteration::new(grid, task)?;
            let coarse = match coarse_grid {
                Some(g) => {
                    coarse_planner = ValueIteration::new(g, task)?;
                    Some(models(&coarse_planner))
                }
                None => None,
            };
            (models(&planner), coarse)
        }
        Some(policies) => (SearchSpace::Policies(policies), None),
    };
    let cx = Context {
        req,
        space,
        coarse,
        index: &index,
        mfmc: &mfmc,
        mfmc_seed,
        margin,
        alpha_pt,
        monitor,
    };
    let search = search(&cx, &start, monitor)?;
    let judges = finalist_judges(&cx)?;
    let objectives: Vec<RbmsObjective<'_>> = judges
        .iter()
        .map(|j| RbmsObjective::over(space, j))
        .collect();
    let (best, finalists) = if objectives.is_empty() {
        (search.best.clone(), Vec::new())
    } else {
        let wanted = rbms.finalists_for(req.policies.is_some());
        // A coarsened search's coarse estimates are of other policies.
        let refined_from = if cx.coarse.is_some() {
            rbms.restarts + 1
        } else {
            0
        };
        judge_finalists(&search, wanted, &objectives, space.params(), refined_from)
    };
    let ml = baseline(&cx, &search, &objectives, &judges, &start)?;
    let choice = choose(&cx, &best, &ml, &start)?;
    let judged = Judged {
        best,
        ml,
        finalists,
    };
    Ok(report(
        &cx, &search, &ml_report, &start, judged, choice, started,
    ))
}

/// The search's best point (after the finalists' second look, when there
/// was one) and ML's fit, by the same judge, with the finalists' numbers.
struct Judged {
    best: Evaluated,
    ml: Evaluated,
    finalists: Vec<Finalist>,
}

/// The answer and the fit's report.
fn report(
    cx: &Context<'_>,
    search: &RbmsResult,
    ml_report: &MlReport,
    start: &[f64],
    judged: Judged,
    choice: Choice,
    started: Instant,
) -> (Model, RbmsReport) {
    let (req, space) = (cx.req, cx.space);
    let (domain, rbms) = (req.learner.domain(), req.settings);
    let Judged {
        best,
        ml,
        finalists,
    } = judged;
    let chosen = if choice.selection.accepted {
        &best
    } else {
        &ml
    };
    let report = RbmsReport {
        value: chosen.value(),
        value_ml: ml.value(),
        ml_parameters: named(domain.model_class(), start),
        ml_mse: ml_report.mse,
        ml_undetermined: ml_report.undetermined.clone(),
        search: rbms.search_for(req.policies.is_some()),
        restarts: rbms.restarts,
        budget: rbms.budget,
        evaluations: search.evaluations,
        failed_evaluations: search.failed_evaluations,
        episodes_p: rbms.episodes_p,
        mfmc_seed: cx.mfmc_seed,
        mfmc: chosen.outcome.clone().ok(),
        seed: req.seed,
        wall_seconds: Some(started.elapsed().as_secs_f64()),
        trace: search
            .trace
            .iter()
            .map(|t| SearchPoint {
                start: t.start,
                theta: named_in(space.params(), &t.theta),
                value: t.value,
            })
            .collect(),
        selection: Some(choice.selection),
        finalists,
        lack_of_fit: choice.lack_of_fit,
        value_corrected: choice.chosen_corrected,
        value_ml_corrected: choice.ml_corrected,
    };
    (choice.model, report)
}

/// What the stages after the objective share: the request, the space
/// searched, the search's MFMC estimator (over the shared index) and its
/// seed, and the bias bound.
struct Context<'a> {
    req: &'a RbmsRequest<'a>,
    space: SearchSpace<'a>,
    /// The space on the coarsened grid the search climbs first, if the
    /// settings coarsen it.
    coarse: Option<SearchSpace<'a>>,
    index: &'a MfmcIndex,
    mfmc: &'a MfmcEstimator<'a>,
    mfmc_seed: u64,
    /// `2 C alpha_pT`, or 0 without a Lipschitz constant.
    margin: f64,
    /// `alpha_pT`, where the rule uses the bias bound.
    alpha_pt: Option<f64>,
    /// The fit's monitor, asked by the acceptance rule's tests whether to
    /// stop.
    monitor: &'a dyn Monitor,
}

/// The answer, the rule's selection, and the diagnostics every report
/// carries.
struct Choice {
    model: Model,
    selection: Selection,
    lack_of_fit: Option<LackOfFit>,
    /// Model-corrected MFMC of the chosen policy and of ML's.
    chosen_corrected: Option<f64>,
    ml_corrected: Option<f64>,
}

/// The acceptance rule's choice between the search's `best` point and
/// ML's fit `start` (evaluated as `ml`), after the diagnostics: ML's
/// residuals against the data's noise floor, and model-corrected MFMC
/// (ML's model carrying each match) of both policies.
fn choose(
    cx: &Context<'_>,
    best: &Evaluated,
    ml: &Evaluated,
    start: &[f64],
) -> Result<Choice, MethodError> {
    let (domain, data) = (cx.req.learner.domain(), cx.req.learner.data());
    let candidate = match cx.space {
        SearchSpace::Models { .. } => Model::Parametric(best.theta.clone()),
        SearchSpace::Policies(_) => Model::Policy(best.theta.clone()),
    };
    let baseline = Model::Parametric(start.to_vec());
    let (candidate_policy, baseline_policy) = (candidate.plan(domain)?, baseline.plan(domain)?);
    let ml_model = Bound {
        class: domain.model_class(),
        theta: start,
    };
    let residuals = OneStepResiduals::new(&ml_model, data, domain.task().state_space());
    let finite = residuals.all_finite();
    let lack = finite
        .then(|| {
            let config = cx.req.settings.lack_of_fit_config(cx.mfmc_seed);
            lack_of_fit(&residuals, data, domain.task(), cx.index, &config)
        })
        .flatten();
    let correction = finite.then_some(Correction {
        model: &ml_model,
        residuals: &residuals,
    });
    let corrected = |policy: &dyn Policy| {
        let c = correction.as_ref()?;
        cx.mfmc
            .estimate_corrected(policy, c)
            .ok()
            .map(|e| e.mean_return)
    };
    let evidence = Evidence {
        candidate: Contender {
            evaluated: best,
            policy: &candidate_policy,
        },
        baseline: Contender {
            evaluated: ml,
            policy: &baseline_policy,
        },
        mfmc: cx.mfmc,
        correction: correction.as_ref(),
        lack_of_fit: lack.as_ref(),
        margin: cx.margin,
        settings: cx.req.settings,
        mfmc_seed: cx.mfmc_seed,
        monitor: &StopOnly(cx.monitor),
    };
    let selection = decide(cx, &evidence, candidate == baseline)?;
    let (candidate_corrected, ml_corrected) =
        (corrected(&candidate_policy), corrected(&baseline_policy));
    Ok(Choice {
        chosen_corrected: if selection.accepted {
            candidate_corrected
        } else {
            ml_corrected
        },
        model: if selection.accepted {
            candidate
        } else {
            baseline
        },
        selection,
        lack_of_fit: lack,
        ml_corrected,
    })
}

/// The bias bound `2 C alpha_pT` a gain must exceed (0 without a
/// Lipschitz constant), and `alpha_pT` where the rule uses the bound.
fn bias_bound(
    req: &RbmsRequest<'_>,
    mfmc: &MfmcEstimator<'_>,
    mfmc_seed: u64,
) -> Result<(f64, Option<f64>), MethodError> {
    let (rbms, domain) = (req.settings, req.learner.domain());
    let Some(c) = rbms
        .lipschitz
        .filter(|_| req.accept.rule().uses_bias_bound())
    else {
        return Ok((0.0, None));
    };
    let alpha = sparsity(
        req.learner.data(),
        domain.task(),
        &domain.distance(),
        mfmc.full_horizon_need(),
        rbms.sparsity_probes,
        mfmc_seed,
    )?;
    Ok((2.0 * mfmc::bias_bound(c, alpha), Some(alpha)))
}

/// The search over `space` from ML's fit `start` (policy search: from the
/// policy box's centre), kept in the request's [`Learner`]: every rule
/// with the same step margin searches alike, so `rbms` and `rbms-safe`
/// share one search.
fn search<'s>(
    cx: &Context<'s>,
    start: &[f64],
    monitor: &dyn Monitor,
) -> Result<Cow<'s, RbmsResult>, MethodError> {
    let (req, space) = (cx.req, cx.space);
    let rbms = req.settings;
    let step_margin = req.accept.rule().step_margin(cx.margin);
    let first: Vec<f64> = match space {
        SearchSpace::Models { .. } => start.to_vec(),
        SearchSpace::Policies(policies) => {
            policies.params().iter().map(|p| p.from_unit(0.5)).collect()
        }
    };
    let space_name = match space {
        SearchSpace::Models { class, .. } => format!("models {}", class.name()),
        SearchSpace::Policies(policies) => format!("policies {}", policies.name()),
    };
    let strategy = rbms
        .search_for(req.policies.is_some())
        .strategy_with_margin(step_margin);
    let key = (
        space_name,
        rbms.without_rule(),
        step_margin.to_bits(),
        first.clone(),
        req.seed,
    );
    let climb =
        |objective: &RbmsObjective<'_>, from: &[f64], restarts, budget, monitor: &dyn Monitor| {
            Rbms {
                objective,
                strategy: strategy.as_ref(),
                config: RbmsConfig {
                    restarts,
                    budget,
                    seed: req.seed,
                },
            }
            .run(from, monitor)
        };
    Ok(req.learner.search.get_or_compute(key, || {
        let objective = RbmsObjective::over(space, cx.mfmc);
        let Some(coarse_space) = cx.coarse else {
            return climb(&objective, &first, rbms.restarts, rbms.budget, monitor);
        };
        let coarse_objective = RbmsObjective::over(coarse_space, cx.mfmc);
        let coarse = climb(
            &coarse_objective,
            &first,
            rbms.restarts,
            rbms.budget,
            monitor,
        )?;
        let monitor = &After {
            monitor,
            before: coarse_objective.computed(),
        };
        // On the domain's grid: ML's fit first (charged, so the climb
        // reuses it when the coarse answer is ML's), then a climb from the
        // coarse answer.
        let (mut at_ml, ml_fresh) = objective.evaluate_batch(std::slice::from_ref(&first));
        let ml = at_ml.remove(0);
        let fine = climb(
            &objective,
            &coarse.best.theta,
            0,
            rbms.refine_budget - 1,
            monitor,
        )?;
        Ok(refined(coarse, (ml, ml_fresh), fine, rbms.restarts + 1))
    })?)
}

/// A coarsened search's result: the coarse climbs' trace, then (as start
/// `refine_start`) ML's fit (with the evaluations it took: 1) and the
/// climb from the coarse answer on the domain's grid, whose best point
/// (ML's on ties) is the answer. Only the domain's grid's numbers are
/// compared with one another. (A measured alternative, judging the coarse
/// climbs' best three distinct points on the domain's grid and climbing
/// from the best of them, gave the same answers on mountain car.)
fn refined(
    coarse: RbmsResult,
    (ml, ml_fresh): (Evaluated, usize),
    fine: RbmsResult,
    refine_start: usize,
) -> RbmsResult {
    let best = if fine.best.score() > ml.score() {
        fine.best
    } else {
        ml.clone()
    };
    // The climb counts its own failures; ML's counts here unless the
    // climb passed it too.
    let ml_failed =
        usize::from(ml.value().is_none() && !fine.trace.iter().any(|t| t.theta == ml.theta));
    let mut trace = coarse.trace;
    trace.push(TraceEntry {
        start: refine_start,
        theta: ml.theta.clone(),
        value: ml.value(),
    });
    trace.extend(fine.trace.into_iter().map(|t| TraceEntry {
        start: refine_start,
        ..t
    }));
    RbmsResult {
        best,
        first_start: ml,
        trace,
        evaluations: coarse.evaluations + ml_fresh + fine.evaluations,
        failed_evaluations: coarse.failed_evaluations + fine.failed_evaluations + ml_failed,
    }
}

/// The judges of the finalists' second look when more than one is wanted:
/// replicates of the search's estimator on fresh start states. (With a
/// fixed start state, as cart-pole's, every replicate is the search's own
/// estimate, and the search's best stays.)
fn finalist_judges<'a>(cx: &Context<'a>) -> Result<Vec<MfmcEstimator<'a>>, MethodError> {
    let (req, mfmc_seed) = (cx.req, cx.mfmc_seed);
    let rbms = req.settings;
    if rbms.finalists_for(req.policies.is_some()) <= 1 {
        return Ok(Vec::new());
    }
    (0..rbms.finalist_replicates)
        .map(|r| {
            let seed = derive_seed(mfmc_seed, Stream::Finalists, r as u64);
            let config = MfmcConfig {
                seed,
                ..rbms.mfmc_config(mfmc_seed)
            };
            Ok(MfmcEstimator::new(
                req.learner.domain().task(),
                req.learner.data(),
                cx.index,
                config,
            )?)
        })
        .collect()
}

/// ML's evaluation, by the same judge as the candidate's: the search's
/// first start in model search, an extra estimate in policy search; the
/// finalists' judges' when there are any.
fn baseline(
    cx: &Context<'_>,
    search: &RbmsResult,
    objectives: &[RbmsObjective<'_>],
    judges: &[MfmcEstimator<'_>],
    start: &[f64],
) -> Result<Evaluated, MethodError> {
    Ok(match cx.space {
        SearchSpace::Models { .. } if objectives.is_empty() => search.first_start.clone(),
        SearchSpace::Models { .. } => pooled(
            start,
            objectives
                .iter()
                .map(|o| o.evaluate_uncached(start))
                .collect(),
        ),
        SearchSpace::Policies(_) => {
            let baseline = Model::Parametric(start.to_vec());
            let policy = baseline.plan(cx.req.learner.domain())?;
            let estimate = |m: &MfmcEstimator<'_>| Evaluated {
                theta: start.to_vec(),
                outcome: m.estimate(&policy).map_err(EvaluationError::from),
            };
            if judges.is_empty() {
                estimate(cx.mfmc)
            } else {
                pooled(start, judges.iter().map(estimate).collect())
            }
        }
    })
}

/// The acceptance rule's choice between the evidence's candidate and ML's
/// fit; `same` when the search's best point is ML's fit (nothing to
/// decide).
fn decide(cx: &Context<'_>, evidence: &Evidence<'_>, same: bool) -> Result<Selection, MethodError> {
    let (accept, best) = (cx.req.accept, evidence.candidate.evaluated);
    let mut selection = Selection {
        rule: accept,
        candidate: named_in(cx.space.params(), &best.theta),
        candidate_value: best.value(),
        alpha_pt: cx.alpha_pt,
        margin: evidence.margin,
        improvement_mean: None,
        improvement_lower_bound: None,
        resamples: None,
        confidence: None,
        smallest_pool: None,
        full_horizon_need: None,
        corrected_improvement_mean: None,
        corrected_improvement_lower_bound: None,
        corrected_resamples: None,
        accepted: true,
        reason: String::new(),
    };
    if same {
        selection.reason = "the search's best point is ML's fit".into();
    } else {
        accept.rule().decide(evidence, &mut selection)?;
    }
    Ok(selection)
}

/// One point's independent estimates as one (the first failure, if any).
fn pooled(theta: &[f64], replicates: Vec<Evaluated>) -> Evaluated {
    let outcome = replicates
        .into_iter()
        .map(|e| e.outcome)
        .collect::<Result<Vec<_>, _>>()
        .map(|parts| MfmcEstimate::pooled(&parts).expect("at least one replicate"));
    Evaluated {
        theta: theta.to_vec(),
        outcome,
    }
}

/// The best `k` distinct points of the search by their estimate, judged
/// again by the replicate `objectives` (fresh start states, pooled): the
/// best of them (the first on ties, so the search's order decides) and
/// every finalist's numbers. If every finalist's new estimate fails, the
/// search's best point stays. Only trace entries of starts from
/// `refined_from` on are candidates.
fn judge_finalists(
    search: &RbmsResult,
    k: usize,
    objectives: &[RbmsObjective<'_>],
    specs: &[ParamSpec],
    refined_from: usize,
) -> (Evaluated, Vec<Finalist>) {
    let mut points: Vec<(&[f64], f64)> = Vec::new();
    for t in search.trace.iter().filter(|t| t.start >= refined_from) {
        if let Some(v) = t.value {
            if !points.iter().any(|(theta, _)| *theta == t.theta.as_slice()) {
                points.push((&t.theta, v));
            }
        }
    }
    // Stable: equal estimates keep the search's order.
    points.sort_by(|a, b| b.1.total_cmp(&a.1));
    points.truncate(k);
    let thetas: Vec<Vec<f64>> = points.iter().map(|(theta, _)| theta.to_vec()).collect();
    let replicates: Vec<Vec<Evaluated>> = objectives
        .iter()
        .map(|o| o.evaluate_batch(&thetas).0)
        .collect();
    let judged: Vec<Evaluated> = thetas
        .iter()
        .enumerate()
        .map(|(i, theta)| pooled(theta, replicates.iter().map(|r| r[i].clone()).collect()))
        .collect();
    let finalists = points
        .iter()
        .zip(&judged)
        .map(|((theta, v), e)| Finalist {
            theta: named_in(specs, theta),
            search_value: *v,
            final_value: e.value(),
        })
        .collect();
    let winner =
        judged
            .iter()
            .filter(|e| e.value().is_some())
            .fold(None, |best: Option<&Evaluated>, e| {
                if best.is_none_or(|b| e.score() > b.score()) {
                    Some(e)
                } else {
                    best
                }
            });
    (winner.unwrap_or(&search.best).clone(), finalists)
}
