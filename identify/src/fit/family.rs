//! One family's search and its report: the grid's starts, each direction
//! searched on its own half of the parameters and of the shots, a joint
//! polish, the static levels to their quanta, then the intervals (with the
//! cost's own assumptions, and walked along their valleys for the chosen
//! family).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::controller::Experiment;
use crate::friction::{Direction, FrictionModel};

use super::batch::Residuals;
use super::objective::{
    clusters, misfit_blocks, overdispersion, residuals, residuals_assuming, sum_sq, Assumptions,
    Shots, Stop, MAX_RESIDUAL, MIN_SAMPLED,
};
use super::params::{self, Spec};
use super::search::{nelder_mead, Budget};
use super::shots::{ix, Measured, Shot};
use super::{marquardt, quantum, start, uncertainty};
use super::{Candidate, FitOptions, Objective, ParamEstimate, StopReason};

/// A point of the whole cost: `(cost, z, residuals)`.
type Seen = (f64, Vec<f64>, Vec<f64>);

/// One direction's search: its parameters' indices and their best values,
/// its iterations, whether its simplex converged, its polishes' evaluations.
type Found = (Vec<usize>, Vec<f64>, u64, bool, u64);

/// Levenberg-Marquardt iterations a search start may take...
const START_ITERATIONS: usize = 15;
/// ...of which every start takes this many...
const RACE_ITERATIONS: usize = 8;
/// ...and only this many of the best go on (val_01, with central
/// differences throughout: 5168 evaluations in all with every start run to
/// the end, 4145 raced and with `start`'s smaller scan of the levels). A
/// shorter race loses: after three (or five) iterations the start that
/// ends lowest was not yet among the two (or three) lowest on seeds 11-13
/// of the exponential recovery sweep, whose fits then ended 15-56 higher
/// in χ²; after eight the fits were those of every start run to the end.
const RACE_FINALISTS: usize = 2;

/// Where a family's search ended: its best point (the fitted levels at
/// their quanta' centres), the residuals and the model there, and how the
/// search went.
pub(super) struct FamilySearch {
    z: Vec<f64>,
    r: Vec<f64>,
    pub model: FrictionModel,
    iterations: u64,
    converged: bool,
}

impl FamilySearch {
    /// The search's cost at its best point.
    pub(super) fn cost(&self) -> f64 {
        sum_sq(&self.r)
    }
}

/// One family's search: grid, Levenberg-Marquardt and Nelder-Mead from
/// the best starts, polish, the levels to their quanta. `nested`: the fits
/// of families this one nests, best first, which start its search beside
/// the grid's best (see below). `None` when the caller cancelled it.
pub(super) fn search_family(
    obj: &Objective,
    spec: &Spec,
    options: &FitOptions,
    budget: &Budget,
    share: u64,
    nested: &[FrictionModel],
) -> Option<FamilySearch> {
    let (m, exp) = (&obj.measured, obj.exp);
    let (searching, reporting) = (budget.search_stop(), budget.report_stop());
    // `None` for a point whose model is invalid, or where `stop` stopped it.
    let raw_res = |z: &[f64], stop: &Stop| -> Option<Vec<f64>> {
        let model = spec.model(z).ok()?;
        residuals(m, exp, &model, Shots::All, stop)
    };
    let worst = MAX_RESIDUAL * MAX_RESIDUAL * m.x.len() as f64;
    // The best point of the whole cost seen so far, with its residuals:
    // where the budget or the clock stops the search, that is the result.
    let seen: Mutex<Option<Seen>> = Mutex::new(None);
    let keep = |z: &[f64], r: &[f64]| {
        let c = sum_sq(r);
        // A point the simulator could not score is no best point: were it
        // kept first, nothing would compare below it.
        if !c.is_finite() {
            return;
        }
        // Points of a batch arrive in the threads' order: a tie goes to
        // the lower point, so that the order never decides.
        let mut b = seen.lock().unwrap_or_else(|e| e.into_inner());
        if b.as_ref()
            .is_none_or(|b| c < b.0 || (c == b.0 && z < b.1.as_slice()))
        {
            *b = Some((c, z.to_vec(), r.to_vec()));
        }
    };
    // What the search evaluates: each run spends from the budget first.
    let spend = || budget.spend();
    let kept = |z: &[f64]| -> Option<Vec<f64>> {
        let r = raw_res(z, &searching)?;
        keep(z, &r);
        Some(r)
    };
    let res = Residuals::new(&spend, &kept);
    // Starts: the best grid points of each direction. The shooting cost is
    // a smooth least-squares problem, and it separates by direction: a slip
    // towards +x is shaped by Fs+ and the positive curve alone. So each
    // direction is searched on its own, over its half of the parameters and
    // its half of the shots: Levenberg-Marquardt takes each start down its
    // valley (the slipping level, the drop, its velocity and the viscous
    // slope trade along narrow, curved valleys that a simplex crawls along
    // and can collapse in), the starts racing (a few iterations each, the
    // best two on to the bottom), Nelder-Mead searches around the best of
    // them, and Levenberg-Marquardt finds the bottom. A joint polish over both
    // directions and every shot (the start-up's included) ends it.
    // A family that nests others starts from their fits as well as from
    // its own grid: each is a point of this family all but on its
    // boundary, and the bottom of this family's cost is at or below every
    // one of them. From the grid alone the general family's search ended
    // above the exponential's best on val_07 (811.8 against 784.4) and on
    // five of six seeds of the exponential recovery sweep (by 202-293),
    // which handed the information criterion a general fit worse than the
    // simpler one it contains. The nested fits take the place of all but
    // the grid's best start: they start where the grid's runners-up could
    // only hope to end.
    let n_starts = options.starts.max(1) + 3;
    let own = if nested.is_empty() {
        n_starts
    } else {
        options.starts.saturating_sub(1).max(1)
    };
    let (grid_starts, scan_evals) =
        start::starts(m, exp, spec, own, (share / 2) as usize, &spend, &searching);
    let starts: Vec<Vec<f64>> = nested
        .iter()
        .map(|model| spec.nesting(model))
        .chain(grid_starts)
        .collect();
    let per_direction = share.saturating_sub(scan_evals).max(80) / 2;
    // One direction's search over its half of the parameters, from `from`,
    // with the other half held at `base`, after `before` evaluations of
    // the other searches' polishes.
    let own = |d: Direction| -> Vec<usize> {
        (0..spec.len())
            .filter(|&i| spec.params[i].kind.direction() == d)
            .collect()
    };
    // Whether a direction has parameters to search and slips to shape them.
    let searched =
        |d: Direction| !own(d).is_empty() && m.shots.iter().any(|s| s.direction() == Some(d));
    let direction = |d: Direction, base: &[f64], from: &[Vec<f64>], budget: &Budget, before| {
        if !searched(d) {
            return None;
        }
        let idx = own(d);
        let embed = |zd: &[f64]| {
            let mut z = base.to_vec();
            for (k, &i) in idx.iter().enumerate() {
                z[i] = zd[k];
            }
            z
        };
        let spend_d = || budget.spend();
        let eval_on = |which: Shots| {
            move |zd: &[f64]| -> Option<Vec<f64>> {
                let model = spec.model(&embed(zd)).ok()?;
                residuals(m, exp, &model, which, &searching)
            }
        };
        let eval_d = eval_on(Shots::Breaking(d));
        let res_d = Residuals::new(&spend_d, &eval_d);
        // The race ranks the starts' valleys, which every other slip shows
        // as well as all of them do, at half the simulation (the grid's
        // scan ranks its points so too); the finalists go on over all of
        // the direction's slips. Where every start goes on there is
        // nothing to rank, and where there are too few slips to halve the
        // race's cost is the whole one: its descents go on as they stand.
        let sampled = from.len() > RACE_FINALISTS
            && m.shots.iter().filter(|s| s.direction() == Some(d)).count() >= MIN_SAMPLED;
        let eval_s = eval_on(Shots::Sampled(d));
        let res_s = Residuals::new(&spend_d, &eval_s);
        let res_race = if sampled { &res_s } else { &res_d };
        // An invalid point costs the worst; a stopped one has no cost.
        let cost_d = |zd: &[f64]| -> Option<f64> {
            match spec.model(&embed(zd)) {
                Ok(model) => {
                    residuals(m, exp, &model, Shots::Breaking(d), &searching).map(|r| sum_sq(&r))
                }
                Err(_) => Some(worst),
            }
        };
        // The starts race: a few iterations each, then the best of them on
        // to the bottom of their valleys. Their Jacobians are forward
        // differences, half the evaluations of central ones (val_01's whole
        // fit: 3127 evaluations, 4145 with central ones), and enough to
        // find the way down; the polishes after them, which find the
        // bottom, take central ones.
        let mut runs: Vec<marquardt::Descent> = Vec::with_capacity(from.len());
        for z0 in from {
            if budget.exhausted() {
                break;
            }
            let zd0: Vec<f64> = idx.iter().map(|&i| z0[i]).collect();
            let mut run = forward_descent(res_race, &zd0);
            run.run(res_race, RACE_ITERATIONS);
            runs.push(run);
        }
        runs.sort_by(|a, b| a.cost.total_cmp(&b.cost));
        let mut evals: u64 = runs.iter().map(|r| r.evaluations).sum();
        let mut finalists = Vec::with_capacity(RACE_FINALISTS);
        for raced in runs.iter().take(RACE_FINALISTS) {
            if budget.exhausted() {
                break;
            }
            let mut run = if sampled {
                evals += 1;
                forward_descent(&res_d, &raced.z)
            } else {
                raced.clone()
            };
            let before = run.evaluations;
            run.run(&res_d, START_ITERATIONS - RACE_ITERATIONS);
            evals += run.evaluations - before;
            finalists.push(run);
        }
        // Cut short by the budget, the race's best stands; a cost over
        // half the slips is none that a whole one could be weighed against.
        let halved = sampled && finalists.is_empty();
        let runs = if finalists.is_empty() {
            runs
        } else {
            finalists
        };
        let (zd, c) = runs
            .into_iter()
            .filter(|r| r.cost.is_finite())
            .min_by(|a, b| a.cost.total_cmp(&b.cost))
            .map(|r| (r.z, if halved { f64::INFINITY } else { r.cost }))?;
        let steps: Vec<f64> = idx
            .iter()
            .map(|&i| {
                if matches!(spec.params[i].kind, params::Kind::Fs(_)) {
                    0.05
                } else {
                    0.3
                }
            })
            .collect();
        let run = nelder_mead(
            &cost_d,
            spec.family,
            budget,
            zd.clone(),
            &steps,
            options.cost_tolerance,
            per_direction.saturating_sub((before + evals) / 2).max(40),
        );
        let (mut zd, c) = if run.cost < c {
            (run.z, run.cost)
        } else {
            (zd, c)
        };
        if !budget.exhausted() {
            let (zp, cp, e) = marquardt::polish(&res_d, &zd, 10);
            evals += e;
            if cp < c {
                zd = zp;
            }
        }
        Some((idx, zd, run.iterations, run.converged, evals))
    };
    let mut z_joint = starts[0].clone();
    let mut iterations = 0;
    let mut converged = true;
    let mut polished = 0;
    let mut apply = |z_joint: &mut Vec<f64>, found: Option<Found>| {
        if let Some((idx, zd, its, conv, evals)) = found {
            for (k, &i) in idx.iter().enumerate() {
                z_joint[i] = zd[k];
            }
            iterations += its;
            converged &= conv;
            polished += evals;
        }
        polished
    };
    let both = searched(Direction::Positive) && searched(Direction::Negative);
    // A start-up shot is shaped by both curves where it moves both ways: a
    // second sweep of both directions, from where the first left them,
    // settles the coupling. Where it moves one way the second sweep stays
    // too: a trial model's start-up can still turn back, and the sweep's
    // fresh Nelder-Mead finds lower points (without it the Coulomb start-up
    // sweep's candidates, seeds 11-28, ended 91 higher in chi-square in sum,
    // one of them 53.5).
    let startup = m.shots.iter().any(|s| s.direction().is_none());
    let coupled = m
        .shots
        .iter()
        .any(|s| s.direction().is_none() && moves_both_ways(m, exp, s));
    let sweeps = if startup { 2 } else { 1 };
    if !both || coupled {
        // The directions in turn, each from where the other left its
        // half: a start-up that hunts across zero is where one direction's
        // fit decides what the other's sees (val_02's Coulomb start-up:
        // searched side by side, its halves ended at 37038 against 304).
        let mut before = 0;
        for sweep in 0..sweeps {
            for d in [Direction::Positive, Direction::Negative] {
                let here = [z_joint.clone()];
                let from: &[Vec<f64>] = if sweep == 0 { &starts } else { &here };
                let found = direction(d, &z_joint, from, budget, before);
                before = apply(&mut z_joint, found);
            }
        }
    } else {
        // The two halves side by side, each from the same point and on
        // half of what the sweep may spend, so that the threads' timing
        // never decides which of them a cap cuts. A start-up that moves
        // one way only is shaped by that way's curve alone, so it adds a
        // constant to the other's cost, and the halves' searches are those
        // they would be in turn but where a trial model's start-up turns
        // back (val_06: every fit the same, its four searches of a family
        // no longer one after another; the Coulomb start-up sweep, seeds
        // 11-28: every verdict the same, the candidates' chi-square within
        // 6.6 and 12.7 lower in sum).
        let mut before = 0;
        for sweep in 0..sweeps {
            let left = budget.remaining();
            // The first of two sweeps searches from every start; the
            // second, from one point, spends far less.
            let pool = if sweep + 1 == sweeps {
                left
            } else {
                left - left / 4
            };
            let (plus, minus) = (budget.share(pool / 2), budget.share(pool - pool / 2));
            let here = [z_joint.clone()];
            let from: &[Vec<f64>] = if sweep == 0 { &starts } else { &here };
            let base = z_joint.clone();
            let (found_plus, found_minus) = rayon::join(
                || direction(Direction::Positive, &base, from, &plus, before),
                || direction(Direction::Negative, &base, from, &minus, before),
            );
            apply(&mut z_joint, found_plus);
            before = apply(&mut z_joint, found_minus);
        }
    }
    // The joint polish, where the budget allows; then the best point seen.
    let _ = res.at(&z_joint);
    if !budget.exhausted() {
        let _ = marquardt::polish(&res, &z_joint, 8);
    }
    let (z, r) = match seen.into_inner().unwrap_or_else(|e| e.into_inner()) {
        Some((_, z, r)) => (z, r),
        None => {
            // The budget ran out before one whole evaluation: report the
            // best start, out of the reserve.
            budget.report(1);
            let r = raw_res(&z_joint, &reporting).unwrap_or_default();
            (z_joint, r)
        }
    };
    // Each fitted level to the centre of an output quantum, where the
    // search's cost is the rig's.
    let (z, r) = if spec.fits_levels() {
        let zs = quantum::snap_levels(m, exp, spec, &z, budget);
        budget.report(1);
        match raw_res(&zs, &reporting) {
            Some(rs) => (zs, rs),
            None => (z, r),
        }
    } else {
        (z, r)
    };
    let model = spec
        .model(&z)
        .expect("the transforms keep parameters valid");
    Some(FamilySearch {
        z,
        r,
        model,
        iterations,
        converged,
    })
}

/// A start's descent: its Jacobians by forward differences, half the
/// evaluations of central ones and enough to find the way down a valley.
fn forward_descent(res: &Residuals, z0: &[f64]) -> marquardt::Descent {
    let mut run = marquardt::Descent::start(res, z0);
    run.differences = marquardt::Differences::Forward;
    run
}

/// Whether the log of `shot` moves both ways: rises and falls, each by
/// more than the log's resolution (two position quanta, or five of its
/// standard errors), so that neither is a reading's flicker.
fn moves_both_ways(m: &Measured, exp: &Experiment, shot: &Shot) -> bool {
    let step = (2.0 * exp.quantization.position_m).max(5.0 * m.sigma_x_m);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut rose, mut fell) = (false, false);
    for &x in &m.x[shot.first..shot.last] {
        lo = lo.min(x);
        hi = hi.max(x);
        rose |= x - lo > step;
        fell |= hi - x > step;
    }
    rose && fell
}

/// A searched family's candidate: its cost as the rig's, its intervals and
/// goodness, out of the reserve. `None` when the caller cancelled it.
pub(super) fn report_family(
    obj: &Objective,
    spec: &Spec,
    budget: &Budget,
    found: FamilySearch,
) -> Option<(Candidate, Linearized)> {
    let (m, exp) = (&obj.measured, obj.exp);
    let reporting = budget.report_stop();
    let k = spec.len();
    let FamilySearch {
        z,
        r,
        model,
        iterations,
        converged,
    } = found;
    // The cost reported is the rig's (the same, but for rounding, where the
    // levels were snapped; a level given from the sticking limits need not
    // be a quantum's centre).
    budget.report(1);
    let c = sum_sq(&residuals_assuming(
        m,
        exp,
        &model,
        Shots::All,
        &Assumptions::PHYSICS,
        &reporting,
    )?);
    let at = linearize(obj, spec, z, r, budget);
    let (parameters, c_hat) = intervals(obj, spec, &at, budget, None)?;
    let goodness = obj.goodness(&model, k, &reporting)?;
    Some((
        Candidate {
            family: spec.family,
            model,
            cost: c,
            aic: c + 2.0 * k as f64,
            parameters,
            goodness,
            evaluations: 0,
            iterations,
            overdispersion: c_hat,
            stop_reason: budget.reason().unwrap_or(if converged {
                StopReason::Converged
            } else {
                StopReason::MaxEvaluations
            }),
        },
        at,
    ))
}

/// A family's best point with what its intervals are worked out from
/// there: the residuals, their Jacobian, the systematic variance of each
/// parameter. The chosen family's valley walk starts from the same, so it
/// is taken once.
pub(super) struct Linearized {
    pub z: Vec<f64>,
    pub r: Vec<f64>,
    j: Option<DMatrix<f64>>,
    systematic: Option<Vec<f64>>,
}

/// The Jacobian of the residuals `r` at `z` and the parameters' systematic
/// variance there, out of the reserve.
fn linearize(
    obj: &Objective,
    spec: &Spec,
    z: Vec<f64>,
    r: Vec<f64>,
    budget: &Budget,
) -> Linearized {
    let (m, exp) = (&obj.measured, obj.exp);
    let model = spec
        .model(&z)
        .expect("the transforms keep parameters valid");
    let stop = budget.report_stop();
    let raw_res = |z: &[f64]| -> Option<Vec<f64>> {
        let model = spec.model(z).ok()?;
        residuals(m, exp, &model, Shots::All, &stop)
    };
    budget.report(2 * spec.len() as u64 + ASSUMPTIONS as u64 + level_shifts(spec) as u64);
    let j = uncertainty::jacobian(&Residuals::free(&raw_res), &z, r.len());
    let systematic = j.as_ref().and_then(|j| {
        let shifted: Vec<Option<Vec<f64>>> = assumption_shifts(m, exp)
            .par_iter()
            .map(|a| residuals_assuming(m, exp, &model, Shots::All, a, &stop))
            .collect();
        let mut var = uncertainty::systematic_variance(j, &r, &shifted)?;
        for (v, l) in var
            .iter_mut()
            .zip(level_variance(obj, spec, &z, j, &r, &stop))
        {
            *v += l;
        }
        Some(var)
    });
    Linearized {
        z,
        r,
        j,
        systematic,
    }
}

/// The intervals of `spec`'s parameters at the point `at` was linearized
/// at, and the overdispersion of its residuals. `walk`: the
/// interval threshold of the cost (`Δχ²`) out to which each parameter's
/// valley is walked (see [`uncertainty::walk_valley`]); linear intervals
/// only without it. `None` when the caller cancelled it.
pub(super) fn intervals(
    obj: &Objective,
    spec: &Spec,
    at: &Linearized,
    budget: &Budget,
    walk: Option<f64>,
) -> Option<(Vec<ParamEstimate>, f64)> {
    let (m, exp) = (&obj.measured, obj.exp);
    let Linearized {
        z,
        r,
        j,
        systematic,
    } = at;
    let k = spec.len();
    let model = spec.model(z).expect("the transforms keep parameters valid");
    let stop = budget.report_stop();
    let raw_res = |z: &[f64]| -> Option<Vec<f64>> {
        let model = spec.model(z).ok()?;
        residuals(m, exp, &model, Shots::All, &stop)
    };
    let c = sum_sq(r);
    let dof = r.len().saturating_sub(k).max(1);
    let s2 = (c / dof as f64).max(1.0);
    let cl = clusters(m, r.len());
    let walked = match (walk, j.as_ref()) {
        (Some(threshold), Some(j)) => {
            let spent = AtomicU64::new(0);
            let counted = |z: &[f64]| {
                spent.fetch_add(1, Ordering::Relaxed);
                raw_res(z)
            };
            let w = uncertainty::walk_valley(&counted, z, c, j, threshold);
            budget.report(spent.load(Ordering::Relaxed));
            w
        }
        _ => None,
    };
    let best = uncertainty::AtBest {
        j: j.as_ref(),
        s2,
        r,
        clusters: &cl,
        systematic: systematic.as_deref(),
        walked: walked.as_deref(),
    };
    if budget.cancelled() {
        return None;
    }
    Some((
        uncertainty::estimates(spec, z, &model, &best),
        overdispersion(r, &misfit_blocks(m, r.len())),
    ))
}

/// The rise of chi-square (in units of the criterion's scale) that bounds
/// a 95 % interval of one parameter.
pub(super) const INTERVAL_DELTA_CHI2: f64 = 3.84;

/// The budget walks the chosen family's intervals only where it is at
/// least this many times what the reports and the walk take.
pub(super) const WALK_ROOM: u64 = 5;

/// Evaluations a valley walk of `k` parameters takes at most.
pub(super) fn walk_reserve(k: usize) -> u64 {
    (k * 2 * uncertainty::WALK_PROBES * 2) as u64
}

/// How many fixed levels [`level_variance`] moves: those known only to an
/// uncertainty.
pub(super) fn level_shifts(spec: &Spec) -> usize {
    if spec.fits_levels() {
        0
    } else {
        spec.level_sd_n.iter().filter(|&&u| u > 0.0).count()
    }
}

/// The variance per parameter (in `z`) that the fixed static levels'
/// uncertainty carries: each level moved out by its standard uncertainty,
/// the curve refitted to it by one Gauss-Newton step, and the refitted
/// curve's parameters read back as the same forces (N) against the levels
/// as given. A curve fitted against a level that is off compensates for
/// it: the PD sticking limits lie a little inside the true limits (the
/// operator stops before the mass slips), and the drop below the static
/// level or the start of the slipping curve takes up the difference.
fn level_variance(
    obj: &Objective,
    spec: &Spec,
    z: &[f64],
    j: &nalgebra::DMatrix<f64>,
    r: &[f64],
    stop: &Stop,
) -> Vec<f64> {
    let (m, exp) = (&obj.measured, obj.exp);
    let mut var = vec![0.0; z.len()];
    if level_shifts(spec) == 0 {
        return var;
    }
    let Ok(model) = spec.model(z) else {
        return var;
    };
    for d in [Direction::Positive, Direction::Negative] {
        let sd = spec.level_sd_n[ix(d)];
        if sd <= 0.0 {
            continue;
        }
        let moved = spec.with_level_moved(d, sd);
        let Ok(shifted_model) = moved.model(z) else {
            continue;
        };
        let Some(rk) = residuals(m, exp, &shifted_model, Shots::All, stop) else {
            continue;
        };
        let Some(Some(step)) = uncertainty::gauss_newton_steps(j, r, &[Some(rk)])
            .map(|s| s.into_iter().next().flatten())
        else {
            continue;
        };
        let zk: Vec<f64> = z
            .iter()
            .zip(&step)
            .map(|(a, b)| (a + b).clamp(-params::Z_SATURATED, params::Z_SATURATED))
            .collect();
        let Ok(refit) = moved.model(&zk) else {
            continue;
        };
        let vals = moved.values(&zk);
        for (i, p) in spec.params.iter().enumerate() {
            let force = moved.reported(p, vals[i], &refit);
            let ze = p.z(spec.internal(p, force, &model));
            var[i] += (ze - z[i]).powi(2);
        }
    }
    var
}

/// How many [`assumption_shifts`] an interval is checked against.
pub(super) const ASSUMPTIONS: usize = 6;

/// Each assumption of the cost that the trace cannot settle, moved alone by
/// its standard uncertainty (a uniform error over its range, `w / √3` for a
/// half-width `w`), per direction:
/// - the controller's sum at breakaway: the output's quantum edge that the
///   mean edge stands for lies anywhere within half a quantum of it;
/// - the breakaway reading: the logged force is a staircase of quanta,
///   sampled at the logger's own phase against the controller's periods,
///   so its ramp stands anywhere within half a quantum and half a period's
///   climb of the output the cost predicts;
/// - the start of each slip: the mass stands anywhere within half a
///   position quantum of the reading it is held at. A limit cycle comes to
///   rest at much the same place within the quantum slip after slip, so
///   this is a shift of every slip of a direction at once, which does not
///   average out over slips.
fn assumption_shifts(m: &Measured, exp: &Experiment) -> [Assumptions; ASSUMPTIONS] {
    let q = exp.quantization.force_n;
    let climb = |d: Direction| m.readings[ix(d)].as_ref().map_or(0.0, |r| r.climb_n);
    let uniform = |w: f64| w / 3f64.sqrt();
    let mut out = [Assumptions::NONE; ASSUMPTIONS];
    for d in [Direction::Positive, Direction::Negative] {
        let k = ix(d);
        out[k].sum_shift_n[k] = uniform(0.5 * q);
        out[2 + k].reading_shift_n[k] = uniform(0.5 * (q + climb(d)));
        out[4 + k].start_shift_m[k] = uniform(0.5 * exp.quantization.position_m);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::shots::{ControllerNoise, ShotStart};

    /// A start-up's log, `x` sampled at 100 Hz, as one shot.
    fn startup(x: Vec<f64>) -> Measured {
        let n = x.len();
        Measured {
            t: (0..n).map(|i| 0.01 * i as f64).collect(),
            x,
            sigma_x_m: 1e-4,
            shots: vec![Shot {
                start: ShotStart::Known,
                first: 0,
                last: n,
                mid_t_s: 0.0,
                mid_x_m: 0.0,
                rest_x_m: 0.0,
                departure_s: 0.0,
                force_ramp: None,
                force_noise_n: 0.0,
                force_noise_robust_n: 0.0,
                moving_from: 0,
                rest_from: n,
                start_var_m2: 0.0,
                rest_var_m2: 0.0,
            }],
            readings: [None, None],
            noise: ControllerNoise::default(),
        }
    }

    #[test]
    fn a_start_up_that_hunts_across_zero_moves_both_ways_and_a_flicker_does_not() {
        let exp = Experiment::table_4_10();
        let q = exp.quantization.position_m;
        let at = |m: &Measured| moves_both_ways(m, &exp, &m.shots[0]);
        // From 0.2 m down to rest at -3 mm, then a reading flickering by a
        // quantum: one way.
        let mut x: Vec<f64> = (0..100).map(|i| 0.2 - 0.00203 * i as f64).collect();
        x.extend((0..50).map(|i| -0.003 + q * (i % 2) as f64));
        assert!(!at(&startup(x.clone())));
        // Overshoot past zero and back: both ways.
        x.extend((0..40).map(|i| -0.003 + 0.0002 * i as f64));
        assert!(at(&startup(x)));
    }
}
