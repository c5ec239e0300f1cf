//! Fit jobs: a table of fits claimed by workers in this process.
//!
//! - A worker claims the oldest queued fit (or a running one whose lease has
//!   expired: its worker died) and holds a lease on it, renewed by a
//!   heartbeat that also records progress and picks up cancel requests made
//!   through any instance.
//! - The fit itself runs in `spawn_blocking` ([`crate::pipeline::run_fit`]),
//!   never on the async runtime. It polls an `AtomicBool`; that flag is set
//!   by a cancel request, by the time budget, by a graceful shutdown whose
//!   grace period ran out, or when the lease was lost. Which one set it first
//!   decides the outcome (cancelled, failed "time budget exceeded", re-queued,
//!   or nothing written).
//! - Fits are deterministic given their stored seed, so a re-claimed fit
//!   restarts from scratch and produces the same result.
//!
//! [`run_one_job`] claims and runs one job to its end, in three steps:
//! [`claim`] (a job that needs no run, cancelled before its claim or given
//! up on, is finished there), `supervise` (the fit off the runtime, under
//! heartbeat, budget and shutdown) and `record` (one final write while the
//! lease is held). Workers loop on it, and tests call it to drain the queue
//! without sleeping.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::{watch, Notify};

use crate::pipeline::{self, FitFailure, FitInputs, FitProgressUpdate, Identification};
use crate::store::{now_ms, DynStore, Fit, FitStatus, NewModel, Progress};

/// After this many claims a fit is failed instead of retried (its workers
/// keep dying on it).
pub const MAX_ATTEMPTS: i64 = 5;

/// How long past its time budget a fit job may run before it is stopped
/// and failed: the search has stopped itself by then; this covers a design
/// and verification that overrun.
const BACKSTOP_GRACE: Duration = Duration::from_secs(2);

/// Why a running fit's cancel flag was set. The first reason given wins,
/// and decides how the job ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StopReason {
    /// A cancel request (here or, through the heartbeat, elsewhere).
    Cancel = 1,
    /// The fit's time budget ran out: it fails.
    TimeBudget = 2,
    /// A graceful shutdown whose grace period ran out: it is re-queued.
    Shutdown = 3,
    /// Another worker owns the job now: nothing is written.
    LeaseLost = 4,
}

impl StopReason {
    fn from_u8(v: u8) -> Option<StopReason> {
        Some(match v {
            1 => StopReason::Cancel,
            2 => StopReason::TimeBudget,
            3 => StopReason::Shutdown,
            4 => StopReason::LeaseLost,
            _ => return None,
        })
    }
}

/// The cancel flag of a running fit and why it was set.
pub struct RunningFit {
    pub cancel: AtomicBool,
    /// A [`StopReason`] as `u8`; 0 while none.
    reason: AtomicU8,
}

impl RunningFit {
    fn new() -> Self {
        RunningFit {
            cancel: AtomicBool::new(false),
            reason: AtomicU8::new(0),
        }
    }
    /// Sets the flag; the first reason given wins.
    fn stop(&self, reason: StopReason) {
        let _ = self
            .reason
            .compare_exchange(0, reason as u8, Ordering::SeqCst, Ordering::SeqCst);
        self.cancel.store(true, Ordering::SeqCst);
    }
    fn reason(&self) -> Option<StopReason> {
        StopReason::from_u8(self.reason.load(Ordering::SeqCst))
    }
}

/// The fits running in this process, by id.
#[derive(Default)]
pub struct Registry {
    running: Mutex<HashMap<String, Arc<RunningFit>>>,
}

impl Registry {
    /// Flips the cancel flag of a fit running here; false if it is not running here.
    pub fn cancel(&self, fit_id: &str) -> bool {
        let r = self
            .running
            .lock()
            .ok()
            .and_then(|m| m.get(fit_id).cloned());
        match r {
            Some(r) => {
                r.stop(StopReason::Cancel);
                true
            }
            None => false,
        }
    }
    pub fn len(&self) -> usize {
        self.running.lock().map(|m| m.len()).unwrap_or(0)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn insert(&self, id: &str, r: Arc<RunningFit>) {
        if let Ok(mut m) = self.running.lock() {
            m.insert(id.to_string(), r);
        }
    }
    fn remove(&self, id: &str) {
        if let Ok(mut m) = self.running.lock() {
            m.remove(id);
        }
    }
}

/// What a worker needs.
#[derive(Clone)]
pub struct WorkerContext {
    pub store: DynStore,
    /// Lease owner name: unique per process and worker.
    pub owner: String,
    pub lease: Duration,
    /// How often progress is written and the lease renewed.
    pub heartbeat: Duration,
    pub shutdown_grace: Duration,
    pub registry: Arc<Registry>,
    /// `true` once shutdown has begun.
    pub shutdown: watch::Receiver<bool>,
}

impl WorkerContext {
    /// A context with its own registry and no shutdown signal (for tests).
    pub fn standalone(store: DynStore, owner: impl Into<String>, lease: Duration) -> Self {
        let (tx, rx) = watch::channel(false);
        // Keep the sender alive for the life of the process: a dropped sender
        // would read as "changed" to `changed()` waiters.
        std::mem::forget(tx);
        WorkerContext {
            store,
            owner: owner.into(),
            lease,
            heartbeat: heartbeat_for(lease),
            shutdown_grace: Duration::from_secs(10),
            registry: Arc::new(Registry::default()),
            shutdown: rx,
        }
    }
}

/// Progress writes: a few per second, and at least three per lease.
pub fn heartbeat_for(lease: Duration) -> Duration {
    (lease / 3)
        .min(Duration::from_millis(250))
        .max(Duration::from_millis(20))
}

/// How a job ended.
#[derive(Debug, Clone, PartialEq)]
pub enum JobOutcome {
    Succeeded {
        fit_id: String,
        model_id: String,
    },
    Failed {
        fit_id: String,
        reason: String,
    },
    Cancelled {
        fit_id: String,
    },
    /// Given back to the queue (shutdown).
    Requeued {
        fit_id: String,
    },
    /// Another worker owns it now; nothing was written.
    LeaseLost {
        fit_id: String,
    },
}

fn progress_from(p: &FitProgressUpdate) -> Progress {
    Progress {
        iterations: p.iterations.min(i64::MAX as u64) as i64,
        evaluations: p.evaluations.min(i64::MAX as u64) as i64,
        best_cost: Some(p.best_cost).filter(|c| c.is_finite()),
        phase: Some(p.phase.clone()),
    }
}

/// Loads the stored inputs of a fit; the error is the fit's failure reason.
pub(crate) async fn load_inputs(store: &DynStore, fit: &Fit) -> Result<FitInputs, String> {
    let trace = store
        .get_dataset(&fit.lab_id, &fit.trace_id)
        .await
        .map_err(|e| format!("database: {e}"))?
        .ok_or("the trace is gone")?;
    let trace_csv = String::from_utf8(trace.raw_body)
        .map_err(|_| "the stored trace is not UTF-8".to_string())?;
    // Stored validated and canonical at upload; validated again on the way in.
    let experiment = crate::wire::parse_experiment_json(
        trace
            .experiment
            .as_deref()
            .ok_or("the trace has no experiment metadata")?,
    )
    .map_err(|e| format!("invalid input: {e}"))?;
    let sticking_limits_csv = match &fit.sticking_limits_id {
        Some(id) => {
            let d = store
                .get_dataset(&fit.lab_id, id)
                .await
                .map_err(|e| format!("database: {e}"))?
                .ok_or("the sticking limits are gone")?;
            Some(
                String::from_utf8(d.raw_body)
                    .map_err(|_| "the stored sticking limits are not UTF-8".to_string())?,
            )
        }
        None => None,
    };
    Ok(FitInputs {
        trace_csv,
        experiment,
        sticking_limits_csv,
        family: fit.family.clone(),
        seed: fit.seed_u64(),
        max_evaluations: fit.max_evaluations.max(1) as u64,
        // The search ends itself with its best model at 80 % of the job's
        // budget, leaving the rest for the compensator's design and its
        // verification; the job's own timer is the backstop.
        time_budget_s: Some(0.8 * fit.time_budget_ms.max(1) as f64 / 1000.0),
    })
}

fn no_progress() -> Progress {
    Progress {
        iterations: 0,
        evaluations: 0,
        best_cost: None,
        phase: None,
    }
}

/// What [`claim`] found.
pub enum Claim {
    /// The queue is empty.
    Empty,
    /// A job claimed and finished without a run (cancelled before its
    /// claim, given up on, or its inputs are gone or invalid).
    Finished(JobOutcome),
    /// A job claimed, with its inputs, to run.
    Run(Box<(Fit, FitInputs)>),
}

/// Claims the oldest runnable job and loads its inputs.
pub async fn claim(ctx: &WorkerContext) -> anyhow::Result<Claim> {
    let store = &ctx.store;
    let Some(fit) = store
        .claim_fit(&ctx.owner, now_ms(), ctx.lease.as_millis() as i64)
        .await?
    else {
        return Ok(Claim::Empty);
    };
    tracing::info!(fit_id = %fit.id, attempt = fit.attempts, family = %fit.family, "fit claimed");
    let zero = no_progress();
    if fit.cancel_requested {
        let outcome = finish(
            ctx,
            &fit.id,
            FitStatus::Cancelled,
            &zero,
            "cancelled by request",
        )
        .await?;
        return Ok(Claim::Finished(outcome));
    }
    if fit.attempts > MAX_ATTEMPTS {
        let reason =
            format!("gave up after {MAX_ATTEMPTS} attempts: the workers running it kept stopping");
        let outcome = finish(ctx, &fit.id, FitStatus::Failed, &zero, &reason).await?;
        return Ok(Claim::Finished(outcome));
    }
    match load_inputs(store, &fit).await {
        Ok(inputs) => Ok(Claim::Run(Box::new((fit, inputs)))),
        Err(reason) => {
            let outcome = finish(ctx, &fit.id, FitStatus::Failed, &zero, &reason).await?;
            Ok(Claim::Finished(outcome))
        }
    }
}

/// How a supervised run ended.
struct Run {
    joined: Result<Result<Identification, FitFailure>, tokio::task::JoinError>,
    /// The last progress the fit reported.
    progress: Progress,
    /// Why its flag was set, if it was.
    stopped: Option<StopReason>,
}

/// Runs the fit off the runtime while renewing the lease (recording
/// progress and picking up cancel requests), and stops it at its time
/// budget or at the end of a shutdown's grace period.
async fn supervise(ctx: &WorkerContext, fit: &Fit, inputs: FitInputs) -> Run {
    let store = &ctx.store;
    let id = fit.id.clone();
    let running = Arc::new(RunningFit::new());
    ctx.registry.insert(&id, running.clone());
    metrics::gauge!("stickslip_fit_workers_busy").increment(1.0);
    let latest: Arc<Mutex<Progress>> = Arc::new(Mutex::new(no_progress()));
    let handle = {
        let running = running.clone();
        let latest = latest.clone();
        tokio::task::spawn_blocking(move || {
            let report = |p: FitProgressUpdate| {
                if let Ok(mut l) = latest.lock() {
                    *l = progress_from(&p);
                }
            };
            pipeline::run_fit(&inputs, &running.cancel, &report)
        })
    };
    tokio::pin!(handle);
    let current = || {
        latest
            .lock()
            .map(|l| l.clone())
            .unwrap_or_else(|_| no_progress())
    };

    // The search ends itself at 80 % of the budget with its best model
    // (`load_inputs`); this timer is the backstop for what follows it.
    let deadline = tokio::time::Instant::now()
        + Duration::from_millis(fit.time_budget_ms.max(1) as u64)
        + BACKSTOP_GRACE;
    let mut ticker = tokio::time::interval(ctx.heartbeat);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut shutdown = ctx.shutdown.clone();
    let mut grace_deadline: Option<tokio::time::Instant> = if *shutdown.borrow() {
        Some(tokio::time::Instant::now() + ctx.shutdown_grace)
    } else {
        None
    };
    let mut reported_evals = 0i64;

    let joined = loop {
        tokio::select! {
            r = &mut handle => break r,
            _ = ticker.tick() => {
                let p = current();
                metrics::counter!("stickslip_fit_evaluations_total").increment((p.evaluations - reported_evals).max(0) as u64);
                reported_evals = reported_evals.max(p.evaluations);
                let until = now_ms() + ctx.lease.as_millis() as i64;
                match store.heartbeat(&id, &ctx.owner, &p, until).await {
                    Ok(hb) if !hb.lease_held => running.stop(StopReason::LeaseLost),
                    Ok(hb) if hb.cancel_requested => running.stop(StopReason::Cancel),
                    Ok(_) => {}
                    Err(e) => tracing::warn!(fit_id = %id, error = %e, "heartbeat failed"),
                }
            }
            _ = tokio::time::sleep_until(deadline) => running.stop(StopReason::TimeBudget),
            _ = async {
                match grace_deadline {
                    Some(d) => tokio::time::sleep_until(d).await,
                    None => std::future::pending::<()>().await,
                }
            } => {
                // Whatever the fit is doing, the job goes back to the queue
                // now: a re-run gives the same result (a fit is a function of
                // its inputs and seed), so nothing is gained by waiting for
                // the thread, and one mid-evaluation could keep the process
                // past its grace. The flag still stops the detached thread.
                running.stop(StopReason::Shutdown);
                break Ok(Err(FitFailure::Cancelled));
            }
            changed = shutdown.changed(), if grace_deadline.is_none() => {
                if changed.is_err() || *shutdown.borrow() {
                    grace_deadline = Some(tokio::time::Instant::now() + ctx.shutdown_grace);
                }
            }
        }
    };

    ctx.registry.remove(&id);
    metrics::gauge!("stickslip_fit_workers_busy").decrement(1.0);
    let progress = current();
    metrics::counter!("stickslip_fit_evaluations_total")
        .increment((progress.evaluations - reported_evals).max(0) as u64);
    Run {
        joined,
        progress,
        stopped: running.reason(),
    }
}

/// Writes how the run ended: the model, a failure, a cancellation, or the
/// job given back to the queue; nothing when the lease was lost.
async fn record(ctx: &WorkerContext, fit: &Fit, run: Run) -> anyhow::Result<JobOutcome> {
    let store = &ctx.store;
    let id = &fit.id;
    let mut progress = run.progress;
    let failed = |reason: String| (FitStatus::Failed, reason);
    let (status, reason) = match run.joined {
        Ok(Ok(identification)) => {
            let result = identification.document(fit.seed_u64());
            progress.evaluations = progress
                .evaluations
                .max(result.evaluations.min(i64::MAX as u64) as i64);
            if let Some(cost) = result.cost {
                progress.best_cost = Some(cost);
            }
            progress.phase = Some("done".into());
            let model = NewModel {
                id: crate::store::new_id(),
                lab_id: fit.lab_id.clone(),
                rig_id: fit.rig_id.clone(),
                fit_id: id.clone(),
                family: identification.report.family.name().to_string(),
                body: serde_json::to_string(&result)?,
                created_at_ms: now_ms(),
            };
            return Ok(
                if store
                    .complete_fit(id, &ctx.owner, &progress, &model)
                    .await?
                {
                    JobOutcome::Succeeded {
                        fit_id: id.clone(),
                        model_id: model.id,
                    }
                } else {
                    JobOutcome::LeaseLost { fit_id: id.clone() }
                },
            );
        }
        Ok(Err(FitFailure::Cancelled)) => match run.stopped {
            Some(StopReason::TimeBudget) => failed("time budget exceeded".into()),
            Some(StopReason::Shutdown) => {
                return Ok(if store.release_fit(id, &ctx.owner).await? {
                    JobOutcome::Requeued { fit_id: id.clone() }
                } else {
                    JobOutcome::LeaseLost { fit_id: id.clone() }
                });
            }
            Some(StopReason::LeaseLost) => return Ok(JobOutcome::LeaseLost { fit_id: id.clone() }),
            Some(StopReason::Cancel) | None => {
                (FitStatus::Cancelled, "cancelled by request".to_string())
            }
        },
        Ok(Err(FitFailure::Invalid(m))) => failed(format!("invalid input: {m}")),
        Ok(Err(FitFailure::Failed(m))) => failed(m),
        Err(join) => {
            tracing::error!(fit_id = %id, error = %join, "fit panicked");
            failed("internal error: the fit aborted".into())
        }
    };
    finish(ctx, id, status, &progress, &reason).await
}

/// Claims one job and runs it to its end. `Ok(None)` when the queue is empty.
pub async fn run_one_job(ctx: &WorkerContext) -> anyhow::Result<Option<JobOutcome>> {
    let (fit, inputs) = match claim(ctx).await? {
        Claim::Empty => return Ok(None),
        Claim::Finished(outcome) => return Ok(Some(outcome)),
        Claim::Run(job) => *job,
    };
    let started = Instant::now();
    let run = supervise(ctx, &fit, inputs).await;
    let evaluations = run.progress.evaluations;
    let outcome = record(ctx, &fit, run).await?;
    let elapsed = started.elapsed().as_secs_f64();
    let label = match &outcome {
        JobOutcome::Succeeded { .. } => "succeeded",
        JobOutcome::Failed { .. } => "failed",
        JobOutcome::Cancelled { .. } => "cancelled",
        JobOutcome::Requeued { .. } => "requeued",
        JobOutcome::LeaseLost { .. } => "lease_lost",
    };
    metrics::histogram!("stickslip_fit_duration_seconds", "outcome" => label).record(elapsed);
    tracing::info!(fit_id = %fit.id, outcome = label, elapsed_s = elapsed, evaluations, "fit ended");
    Ok(Some(outcome))
}

async fn finish(
    ctx: &WorkerContext,
    id: &str,
    status: FitStatus,
    progress: &Progress,
    reason: &str,
) -> anyhow::Result<JobOutcome> {
    if !ctx
        .store
        .finish_fit(id, &ctx.owner, status, progress, Some(reason))
        .await?
    {
        return Ok(JobOutcome::LeaseLost {
            fit_id: id.to_string(),
        });
    }
    Ok(match status {
        FitStatus::Cancelled => JobOutcome::Cancelled {
            fit_id: id.to_string(),
        },
        _ => JobOutcome::Failed {
            fit_id: id.to_string(),
            reason: reason.to_string(),
        },
    })
}

/// Runs a worker until shutdown: claims jobs, runs them, and waits for a
/// wake-up (a new fit in this process) or the poll interval when idle.
pub async fn worker_loop(ctx: WorkerContext, wake: Arc<Notify>, poll: Duration) {
    let mut shutdown = ctx.shutdown.clone();
    loop {
        if *shutdown.borrow() {
            break;
        }
        match run_one_job(&ctx).await {
            Ok(Some(_)) => continue,
            Ok(None) => {}
            Err(e) => tracing::warn!(worker = %ctx.owner, error = %e, "worker error"),
        }
        tokio::select! {
            _ = wake.notified() => {}
            _ = tokio::time::sleep(poll) => {}
            _ = shutdown.changed() => {}
        }
    }
    tracing::info!(worker = %ctx.owner, "worker stopped");
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::{new_id, sqlite::SqliteStore, DatasetKind, NewDataset, NewFit, Rig};

    async fn store() -> (tempfile::TempDir, DynStore) {
        let dir = tempfile::tempdir().unwrap();
        let s = SqliteStore::connect(dir.path().join("j.sqlite").to_str().unwrap(), 2)
            .await
            .unwrap();
        (dir, Arc::new(s))
    }

    async fn queue_fit(
        s: &DynStore,
        trace_csv: &str,
        experiment: &str,
        budget_ms: i64,
    ) -> (String, String) {
        let lab = s.ensure_lab("lab").await.unwrap().id;
        let rig = Rig {
            id: new_id(),
            lab_id: lab.clone(),
            name: "r".into(),
            defaults: "{}".into(),
            created_at_ms: now_ms(),
        };
        s.insert_rig(&rig).await.unwrap();
        let trace = NewDataset {
            id: new_id(),
            lab_id: lab.clone(),
            rig_id: rig.id.clone(),
            kind: DatasetKind::Trace,
            content_type: "text/csv".into(),
            raw_body: trace_csv.as_bytes().to_vec(),
            metadata_raw: None,
            experiment: Some(experiment.into()),
            created_at_ms: now_ms(),
        };
        s.insert_dataset(&trace).await.unwrap();
        let fit = NewFit {
            id: new_id(),
            lab_id: lab.clone(),
            rig_id: rig.id,
            trace_id: trace.id,
            sticking_limits_id: None,
            family: "auto".into(),
            seed: 1,
            max_evaluations: 100,
            time_budget_ms: budget_ms,
            created_at_ms: now_ms(),
            request_warnings: None,
        };
        s.insert_fit(&fit).await.unwrap();
        (lab, fit.id)
    }

    #[tokio::test]
    async fn run_one_job_drains_the_queue_and_reports_bad_input() {
        let (_dir, s) = store().await;
        let ctx = WorkerContext::standalone(s.clone(), "test-worker", Duration::from_secs(5));
        assert_eq!(run_one_job(&ctx).await.unwrap(), None, "empty queue");
        let (lab, id) = queue_fit(&s, "t,x,u\n0,0,0\n", "{\"mass_kg\": -1}", 60_000).await;
        match run_one_job(&ctx).await.unwrap() {
            Some(JobOutcome::Failed { fit_id, reason }) => {
                assert_eq!(fit_id, id);
                assert!(reason.starts_with("invalid input"), "{reason}");
            }
            o => panic!("{o:?}"),
        }
        let f = s.get_fit(&lab, &id).await.unwrap().unwrap();
        assert_eq!(f.status(), FitStatus::Failed);
        assert!(f.failure.unwrap().starts_with("invalid input"));
        assert_eq!(run_one_job(&ctx).await.unwrap(), None, "drained");
        assert!(ctx.registry.is_empty());
    }

    #[tokio::test]
    async fn a_fit_cancelled_before_its_claim_is_not_run() {
        let (_dir, s) = store().await;
        let ctx = WorkerContext::standalone(s.clone(), "w", Duration::from_secs(5));
        let (lab, id) = queue_fit(&s, "t,x,u\n0,0,0\n", "{}", 60_000).await;
        // Claimed by a worker that then died, with a cancel requested meanwhile.
        s.claim_fit("dead", now_ms() - 10_000, 1)
            .await
            .unwrap()
            .unwrap();
        assert!(matches!(
            s.request_cancel(&lab, &id).await.unwrap(),
            crate::store::CancelOutcome::Requested(_)
        ));
        assert_eq!(
            run_one_job(&ctx).await.unwrap(),
            Some(JobOutcome::Cancelled { fit_id: id.clone() })
        );
        assert_eq!(
            s.get_fit(&lab, &id).await.unwrap().unwrap().status(),
            FitStatus::Cancelled
        );
    }
}
