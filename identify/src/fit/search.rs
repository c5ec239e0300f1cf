//! The search: argmin's Nelder-Mead in the unconstrained coordinates, under
//! the fit's budget, cancel flag and progress callback.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use argmin::core::{CostFunction, Executor, State, TerminationReason, TerminationStatus};
use argmin::solver::neldermead::NelderMead;

use super::objective::{Stop, MAX_RESIDUAL};
use super::{FitControl, FitProgress, StopReason};
use crate::friction::Family;

/// What every run of a fit shares: the evaluation budget, the clock, the
/// counters the progress reports, the caller's control.
///
/// The budget is a hard cap: every simulator run of the search asks
/// [`Budget::spend`] first, and the evaluations each family needs to report
/// its best point (its residuals, its goodness, the Jacobian of its
/// intervals) are set aside from the start, so the total never passes
/// `max_evaluations`.
///
/// Each family searches on a share of its own ([`Budget::share`]), counted
/// in the whole fit's budget too: families run side by side, and a pool
/// they drew from together would let the threads' timing decide which of
/// them the cap cuts, and so the fit.
pub(crate) struct Budget<'a> {
    pub control: &'a FitControl<'a>,
    /// What the searches may spend: `max_evaluations` less the reports'
    /// (a family's share of it, for a share).
    pub search_max: u64,
    /// The time budget's end: the search ends before it, leaving what
    /// reporting takes (see [`Budget::past_deadline`]), and an evaluation
    /// still running at it is abandoned.
    pub deadline: Option<Instant>,
    /// When the fit began, and the evaluations its reports take after the
    /// search: the pace so far says how long those will take.
    started: Instant,
    time_reserve: u64,
    /// Spent on this budget (a share's own; the whole fit's counts every
    /// share's).
    pub evaluations: AtomicU64,
    iterations: AtomicU64,
    best: Mutex<f64>,
    /// Whether the cap refused an evaluation the search asked for.
    refused: AtomicBool,
    /// Whether the time budget ended a search of this budget.
    timed_out: AtomicBool,
    parent: Option<&'a Budget<'a>>,
}

impl<'a> Budget<'a> {
    /// `reserve` evaluations of `max_evaluations` are set aside for the
    /// reports, of which the search leaves time for `time_reserve` before
    /// the deadline.
    pub(crate) fn new(
        control: &'a FitControl<'a>,
        max_evaluations: u64,
        reserve: u64,
        time_reserve: u64,
        deadline: Option<Instant>,
    ) -> Self {
        Budget {
            control,
            search_max: max_evaluations.saturating_sub(reserve),
            deadline,
            started: Instant::now(),
            time_reserve,
            evaluations: AtomicU64::new(0),
            iterations: AtomicU64::new(0),
            best: Mutex::new(f64::INFINITY),
            refused: AtomicBool::new(false),
            timed_out: AtomicBool::new(false),
            parent: None,
        }
    }

    /// A share of `search_max` evaluations of this budget, a hard cap of
    /// its own: what one family (or one direction of a family's search)
    /// may spend whatever the others do. What a share spends counts in
    /// every budget above it.
    pub(crate) fn share(&'a self, search_max: u64) -> Budget<'a> {
        Budget {
            control: self.control,
            search_max,
            deadline: self.deadline,
            started: self.started,
            time_reserve: self.time_reserve,
            evaluations: AtomicU64::new(0),
            iterations: AtomicU64::new(0),
            best: Mutex::new(f64::INFINITY),
            refused: AtomicBool::new(false),
            timed_out: AtomicBool::new(false),
            parent: Some(self),
        }
    }

    /// This budget and those it is a share of, up to the whole fit's.
    fn lineage(&self) -> impl Iterator<Item = &Budget<'a>> {
        std::iter::successors(Some(self), |b| b.parent)
    }

    /// The whole fit's budget, which progress reports.
    fn root(&self) -> &Budget<'a> {
        self.lineage().last().unwrap_or(self)
    }

    /// What this budget's searches may still spend.
    pub(crate) fn remaining(&self) -> u64 {
        self.search_max
            .saturating_sub(self.evaluations.load(Ordering::Relaxed))
    }

    /// Whether this budget's cap cut the search: it refused an evaluation.
    pub(crate) fn capped(&self) -> bool {
        self.refused.load(Ordering::Relaxed)
    }

    /// Counts a run's `n` iterations, which progress reports.
    pub(crate) fn add_iterations(&self, n: u64) {
        self.root().iterations.fetch_add(n, Ordering::Relaxed);
    }

    pub(crate) fn cancelled(&self) -> bool {
        self.control.cancel.load(Ordering::Relaxed)
    }

    /// What stops one of the search's evaluations part-way: the cancel
    /// flag and the deadline.
    pub(crate) fn search_stop(&self) -> Stop<'a> {
        Stop {
            cancel: Some(self.control.cancel),
            deadline: self.deadline,
        }
    }

    /// What stops a report's evaluation part-way: the cancel flag only.
    /// The deadline ends the search; the reserve reports its best point.
    pub(crate) fn report_stop(&self) -> Stop<'a> {
        Stop {
            cancel: Some(self.control.cancel),
            deadline: None,
        }
    }

    /// Whether the time budget ends the search: the time left is what
    /// the reports' evaluations take at the pace of those so far, so that
    /// the whole fit, reports included, keeps to it.
    fn past_deadline(&self) -> bool {
        let Some(deadline) = self.deadline else {
            return false;
        };
        let now = Instant::now();
        if now >= deadline {
            return true;
        }
        let root = self.root();
        let done = root.evaluations.load(Ordering::Relaxed);
        if done == 0 {
            return false;
        }
        let pace_s = now.duration_since(root.started).as_secs_f64() / done as f64;
        pace_s * root.time_reserve as f64 >= deadline.duration_since(now).as_secs_f64()
    }

    /// [`Budget::past_deadline`], remembered where it ends a search.
    fn out_of_time(&self) -> bool {
        let late = self.past_deadline();
        if late {
            for b in self.lineage() {
                b.timed_out.store(true, Ordering::Relaxed);
            }
        }
        late
    }

    /// Whether the budget is spent, the time is up or the caller cancelled.
    pub(crate) fn exhausted(&self) -> bool {
        self.cancelled()
            || self.evaluations.load(Ordering::Relaxed) >= self.search_max
            || self.out_of_time()
    }

    /// Takes one evaluation from the search's budget; false (and nothing
    /// taken) when it is spent, the time is up or the caller cancelled.
    pub(crate) fn spend(&self) -> bool {
        if self.cancelled() || self.out_of_time() {
            return false;
        }
        let n = self.evaluations.fetch_add(1, Ordering::Relaxed);
        if n >= self.search_max {
            self.evaluations.fetch_sub(1, Ordering::Relaxed);
            for b in self.lineage() {
                b.refused.store(true, Ordering::Relaxed);
            }
            return false;
        }
        for b in self.lineage().skip(1) {
            b.evaluations.fetch_add(1, Ordering::Relaxed);
        }
        true
    }

    /// Counts `n` evaluations of a report, which the reserve covers.
    pub(crate) fn report(&self, n: u64) {
        for b in self.lineage() {
            b.evaluations.fetch_add(n, Ordering::Relaxed);
        }
    }

    /// Why the fit stopped, as far as the budget knows.
    pub(crate) fn reason(&self) -> Option<StopReason> {
        if self.timed_out.load(Ordering::Relaxed) {
            Some(StopReason::TimeBudget)
        } else if self.capped() {
            Some(StopReason::MaxEvaluations)
        } else {
            None
        }
    }

    /// Reports progress after an evaluation of `family` that cost `cost`.
    pub(crate) fn count(&self, family: Family, cost: f64) {
        let root = self.root();
        let total = root.evaluations.load(Ordering::Relaxed);
        let best = {
            let mut b = root.best.lock().unwrap_or_else(|e| e.into_inner());
            if cost < *b {
                *b = cost;
            }
            *b
        };
        if total.is_multiple_of(16) {
            (self.control.progress)(&FitProgress {
                family,
                evaluations: total,
                iterations: root.iterations.load(Ordering::Relaxed),
                best_cost: best,
            });
        }
    }
}

/// The result of one run.
#[derive(Debug, Clone)]
pub(crate) struct RunResult {
    pub cost: f64,
    pub z: Vec<f64>,
    pub iterations: u64,
    pub converged: bool,
}

/// A distinct error tells the driver that the budget or the caller stopped
/// the run; the best point so far is kept.
#[derive(Debug, thiserror::Error)]
#[error("stopped")]
struct Stopped;

struct Problem<'f, 'b> {
    /// `None` where the evaluation was stopped part-way.
    cost: &'f (dyn Fn(&[f64]) -> Option<f64> + Sync),
    budget: &'f Budget<'b>,
    family: Family,
    /// Evaluations of this run; the first `k + 1` build argmin's simplex,
    /// whose costs it unwraps, so those are always answered.
    local: AtomicU64,
    dims: u64,
    best: Mutex<(f64, Vec<f64>)>,
}

impl CostFunction for Problem<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, z: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        let n = self.local.fetch_add(1, Ordering::Relaxed);
        let c = if self.budget.spend() {
            (self.cost)(z)
        } else {
            None
        };
        let Some(c) = c else {
            if n <= self.dims {
                return Ok(MAX_RESIDUAL * MAX_RESIDUAL);
            }
            return Err(Stopped.into());
        };
        let c = if c.is_finite() { c } else { f64::MAX / 4.0 };
        self.budget.count(self.family, c);
        let mut b = self.best.lock().unwrap_or_else(|e| e.into_inner());
        if c < b.0 {
            *b = (c, z.clone());
        }
        Ok(c)
    }
}

/// Nelder-Mead from `z0` with per-coordinate initial steps `steps`, until
/// the simplex's costs spread less than `tol` or `max_iters`.
pub(crate) fn nelder_mead(
    cost: &(dyn Fn(&[f64]) -> Option<f64> + Sync),
    family: Family,
    budget: &Budget,
    z0: Vec<f64>,
    steps: &[f64],
    tol: f64,
    max_iters: u64,
) -> RunResult {
    let mut simplex = vec![z0.clone()];
    for (i, s) in steps.iter().enumerate() {
        let mut v = z0.clone();
        v[i] += s;
        simplex.push(v);
    }
    let problem = Problem {
        cost,
        budget,
        family,
        local: AtomicU64::new(0),
        dims: z0.len() as u64,
        best: Mutex::new((f64::INFINITY, z0.clone())),
    };
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(tol)
        .expect("tolerance is positive");
    let res = Executor::new(&problem, solver)
        .configure(|s| s.max_iters(max_iters))
        .run();
    let (iterations, converged) = match &res {
        Ok(r) => (
            r.state().get_iter(),
            matches!(
                r.state().get_termination_status(),
                TerminationStatus::Terminated(TerminationReason::SolverConverged)
            ),
        ),
        Err(_) => (0, false),
    };
    budget.add_iterations(iterations);
    let (cost, z) = problem.best.into_inner().unwrap_or_else(|e| e.into_inner());
    RunResult {
        cost,
        z,
        iterations,
        converged,
    }
}

impl CostFunction for &Problem<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, z: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        (*self).cost(z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;

    #[test]
    fn finds_the_minimum_of_a_valley_and_honours_the_budget() {
        let cancel = AtomicBool::new(false);
        let control = FitControl::cancelled_by(&cancel);
        let rosen = |z: &[f64]| Some((1.0 - z[0]).powi(2) + 100.0 * (z[1] - z[0] * z[0]).powi(2));
        let budget = Budget::new(&control, 100_000, 0, 0, None);
        let r = nelder_mead(
            &rosen,
            Family::Stiction,
            &budget,
            vec![-1.0, 1.0],
            &[0.5, 0.5],
            1e-12,
            5000,
        );
        assert!(
            (r.z[0] - 1.0).abs() < 1e-3 && (r.z[1] - 1.0).abs() < 1e-3,
            "{:?}",
            r.z
        );
        let small = Budget::new(&control, 30, 0, 0, None);
        let r = nelder_mead(
            &rosen,
            Family::Stiction,
            &small,
            vec![-1.0, 1.0],
            &[0.5, 0.5],
            1e-12,
            5000,
        );
        assert!(small.evaluations.load(Ordering::Relaxed) <= 30);
        assert!(!r.converged && r.cost.is_finite());
    }

    #[test]
    fn an_evaluation_stopped_part_way_ends_the_run_with_its_best_point() {
        let cancel = AtomicBool::new(false);
        let control = FitControl::cancelled_by(&cancel);
        let calls = AtomicU64::new(0);
        // The 41st evaluation is stopped part-way, as a deadline or a
        // cancel inside the simulation would stop it.
        let bowl = |z: &[f64]| {
            (calls.fetch_add(1, Ordering::Relaxed) < 40).then(|| z[0] * z[0] + z[1] * z[1])
        };
        let budget = Budget::new(&control, 100_000, 0, 0, None);
        let r = nelder_mead(
            &bowl,
            Family::Stiction,
            &budget,
            vec![1.0, 1.0],
            &[0.5, 0.5],
            1e-12,
            5000,
        );
        assert_eq!(calls.load(Ordering::Relaxed), 41, "no evaluation after it");
        assert!(!r.converged);
        assert!(r.cost < 2.0 && r.cost.is_finite(), "{}", r.cost);
        assert_eq!(r.cost, r.z[0] * r.z[0] + r.z[1] * r.z[1], "its own point");
    }

    #[test]
    fn the_search_leaves_the_time_its_reports_take() {
        let cancel = AtomicBool::new(false);
        let control = FitControl::cancelled_by(&cancel);
        let hour = Some(Instant::now() + std::time::Duration::from_secs(3600));
        // Reports that take no evaluations leave the whole hour to the search.
        let free = Budget::new(&control, 100, 0, 0, hour);
        assert!(free.spend() && free.spend());
        assert_eq!(free.reason(), None);
        // Reports of 10^15 evaluations, at the pace of the first one, take
        // longer than the hour: the search ends at once, for the clock.
        let heavy = Budget::new(&control, 100, 0, 1_000_000_000_000_000, hour);
        std::thread::sleep(std::time::Duration::from_millis(1));
        assert!(heavy.spend(), "the first evaluation sets the pace");
        assert!(!heavy.spend() && heavy.exhausted());
        assert_eq!(heavy.reason(), Some(StopReason::TimeBudget));
        assert!(!heavy.capped(), "not the evaluation cap");
        let share = heavy.share(50);
        assert!(!share.spend(), "its families' shares end too");
        assert_eq!(share.reason(), Some(StopReason::TimeBudget));
    }
}
