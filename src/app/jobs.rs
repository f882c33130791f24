//! The job runner: a fixed pool of worker threads fed by a bounded queue.
//!
//! Jobs are numerical work (closed-loop simulations, analyses) that take milliseconds to
//! minutes of CPU, so they run on dedicated OS threads, never on the async runtime, and the
//! number of workers caps the CPU they take. The queue is bounded: when it is full, `submit`
//! refuses at once (the API answers 503 with `Retry-After`) rather than piling up work that
//! would only time out.
//!
//! A job is persisted as `queued` before `submit` returns, so an acknowledged job is never
//! lost; a worker moves it to `running`, then to `succeeded` with its output or `failed` with a
//! reason. A job's error or panic fails that job only (panics are caught and logged). Progress
//! lives in memory: it is only meaningful while the process that runs the job lives.

use super::store::{JobRow, NewDataset, Store, StoreError, now_millis};
use crate::data::Dataset;
use serde::Serialize;
use std::collections::{HashMap, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Why a job failed, in the shape of an API error detail.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JobFailure {
    pub code: String,
    pub message: String,
    pub field: Option<String>,
}

impl JobFailure {
    pub fn new(code: &str, message: impl Into<String>) -> Self {
        Self { code: code.to_string(), message: message.into(), field: None }
    }

    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }

    fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a struct of strings always serialises")
    }
}

/// What a successful job hands back for storing.
#[derive(Debug, Clone)]
pub enum JobOutput {
    /// A dataset to store; its id becomes the job's `dataset_id`, `summary` its result.
    Dataset { id: String, name: Option<String>, dataset: Box<Dataset>, summary: Option<serde_json::Value> },
    /// A JSON report stored as the job's result (written once, never parsed back into a tree).
    Report(Box<serde_json::value::RawValue>),
}

/// A job's work: runs once on a worker thread.
pub type Work = Box<dyn FnOnce(&Progress) -> Result<JobOutput, JobFailure> + Send + 'static>;

/// The handle a job reports its progress through.
pub struct Progress {
    id: String,
    shared: Arc<Shared>,
}

impl Progress {
    /// Records the share of the work done, clamped to 0–1.
    pub fn set(&self, fraction: f64) {
        let fraction = if fraction.is_nan() { 0.0 } else { fraction.clamp(0.0, 1.0) };
        if let Some(entry) = lock(&self.shared.live).get_mut(&self.id) {
            *entry = fraction;
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SubmitError {
    #[error("the job queue is full ({capacity} jobs wait already)")]
    QueueFull { capacity: usize },
    #[error("the server is shutting down")]
    ShuttingDown,
    #[error("the job could not be stored: {0}")]
    Store(String),
}

/// The reason given to jobs that a shutdown stopped.
pub const INTERRUPTED_BY_SHUTDOWN: &str = "interrupted by a shutdown";
const NOT_STARTED_BEFORE_SHUTDOWN: &str = "the server shut down before the job started";

struct Queued {
    id: String,
    work: Work,
}

#[derive(Default)]
struct QueueState {
    queue: VecDeque<Queued>,
    /// Slots promised to submitters that are still storing their job.
    reserved: usize,
    shutting_down: bool,
}

struct Shared {
    store: Arc<Store>,
    capacity: usize,
    state: Mutex<QueueState>,
    available: Condvar,
    /// Progress of the running jobs.
    live: Mutex<HashMap<String, f64>>,
}

/// A job counts, for health checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunnerCounts {
    pub workers: usize,
    pub queue_capacity: usize,
    pub queued: usize,
    pub running: usize,
}

pub struct JobRunner {
    shared: Arc<Shared>,
    workers: Mutex<Vec<JoinHandle<()>>>,
    n_workers: usize,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    // Jobs run outside every lock (and their panics are caught), so a poisoned lock can only
    // come from a bug in this file's short critical sections, which leave the data consistent.
    mutex.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl JobRunner {
    /// Starts `workers` threads (at least one) behind a queue of `queue_capacity` waiting jobs.
    pub fn start(store: Arc<Store>, workers: usize, queue_capacity: usize) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            store,
            capacity: queue_capacity,
            state: Mutex::new(QueueState::default()),
            available: Condvar::new(),
            live: Mutex::new(HashMap::new()),
        });
        let n_workers = workers.max(1);
        let handles = (0..n_workers)
            .map(|index| {
                let shared = Arc::clone(&shared);
                std::thread::Builder::new().name(format!("mpmscope-job-{index}")).spawn(move || work_loop(&shared))
            })
            .collect::<std::io::Result<Vec<_>>>()?;
        Ok(Self { shared, workers: Mutex::new(handles), n_workers })
    }

    /// Stores `row` as queued and queues `work` for it, or refuses when the queue is full.
    pub fn submit(&self, row: &JobRow, work: Work) -> Result<(), SubmitError> {
        {
            let mut state = lock(&self.shared.state);
            if state.shutting_down {
                return Err(SubmitError::ShuttingDown);
            }
            if state.queue.len() + state.reserved >= self.shared.capacity {
                return Err(SubmitError::QueueFull { capacity: self.shared.capacity });
            }
            state.reserved += 1;
        }
        // Stored outside the lock so that a slow commit does not hold up the workers.
        let stored = self.shared.store.insert_job(row);
        let mut state = lock(&self.shared.state);
        state.reserved -= 1;
        stored.map_err(|e| SubmitError::Store(e.to_string()))?;
        if state.shutting_down {
            // The shutdown drained the queue while this job was being stored.
            drop(state);
            let failure = JobFailure::new("interrupted", NOT_STARTED_BEFORE_SHUTDOWN);
            record(self.shared.store.fail_job(&row.id, &failure.to_json(), now_millis()), &row.id);
            return Err(SubmitError::ShuttingDown);
        }
        state.queue.push_back(Queued { id: row.id.clone(), work });
        drop(state);
        self.shared.available.notify_one();
        Ok(())
    }

    /// The progress of a running job, `None` when it is not running here.
    pub fn progress(&self, id: &str) -> Option<f64> {
        lock(&self.shared.live).get(id).copied()
    }

    pub fn counts(&self) -> RunnerCounts {
        let queued = lock(&self.shared.state).queue.len();
        RunnerCounts {
            workers: self.n_workers,
            queue_capacity: self.shared.capacity,
            queued,
            running: lock(&self.shared.live).len(),
        }
    }

    /// Stops taking jobs, fails those still waiting, lets the running ones finish for up to
    /// `grace`, then fails those still running. Idempotent.
    pub fn shutdown(&self, grace: Duration) {
        let abandoned: Vec<Queued> = {
            let mut state = lock(&self.shared.state);
            state.shutting_down = true;
            state.queue.drain(..).collect()
        };
        self.shared.available.notify_all();
        let failure = JobFailure::new("interrupted", NOT_STARTED_BEFORE_SHUTDOWN).to_json();
        for job in abandoned {
            record(self.shared.store.fail_job(&job.id, &failure, now_millis()), &job.id);
        }
        let deadline = Instant::now() + grace;
        let mut workers = lock(&self.workers);
        while workers.iter().any(|w| !w.is_finished()) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        for worker in workers.drain(..).filter(|w| w.is_finished()) {
            // A worker thread only ends by returning: every job panic is caught inside it.
            let _ = worker.join();
        }
        let still_running: Vec<String> = lock(&self.shared.live).keys().cloned().collect();
        for id in still_running {
            let failure = JobFailure::new("interrupted", INTERRUPTED_BY_SHUTDOWN);
            record(self.shared.store.fail_job(&id, &failure.to_json(), now_millis()), &id);
            tracing::warn!(job = %id, "job still running at the end of the shutdown grace period; marked failed");
        }
    }
}

fn work_loop(shared: &Arc<Shared>) {
    loop {
        let job = {
            let mut state = lock(&shared.state);
            while state.queue.is_empty() && !state.shutting_down {
                state = shared.available.wait(state).unwrap_or_else(|poisoned| poisoned.into_inner());
            }
            if state.shutting_down {
                // `shutdown` failed whatever was waiting.
                return;
            }
            state.queue.pop_front().expect("the wait loop only ends on a non-empty queue or shutdown")
        };
        run(shared, job);
    }
}

fn run(shared: &Arc<Shared>, job: Queued) {
    let Queued { id, work } = job;
    match shared.store.mark_running(&id, now_millis()) {
        Ok(true) => {}
        Ok(false) => return, // failed or deleted while it waited
        Err(e) => {
            tracing::error!(job = %id, error = %e, "cannot mark the job running");
            return;
        }
    }
    lock(&shared.live).insert(id.clone(), 0.0);
    let started = Instant::now();
    let progress = Progress { id: id.clone(), shared: Arc::clone(shared) };
    let outcome = catch_unwind(AssertUnwindSafe(move || work(&progress)));
    let now = now_millis();
    let stored = match outcome {
        Ok(Ok(JobOutput::Report(report))) => shared.store.succeed_job(&id, Some(report.get()), None, now),
        Ok(Ok(JobOutput::Dataset { id: dataset_id, name, dataset, summary })) => {
            let new = NewDataset {
                id: dataset_id,
                name,
                source: "simulation",
                simulation_id: Some(id.clone()),
                dataset: &dataset,
            };
            let summary = summary.map(|s| s.to_string());
            shared.store.succeed_job(&id, summary.as_deref(), Some(&new), now)
        }
        Ok(Err(failure)) => {
            tracing::info!(job = %id, code = %failure.code, message = %failure.message, "job failed");
            shared.store.fail_job(&id, &failure.to_json(), now)
        }
        Err(panic) => {
            let message = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic without a message".into());
            tracing::error!(job = %id, panic = %message, "job panicked");
            let failure =
                JobFailure::new("internal_error", "the job stopped on an internal error (logged by the server)");
            shared.store.fail_job(&id, &failure.to_json(), now)
        }
    };
    if let Err(e) = &stored {
        // The result could not be stored: fail the job so that it does not stay `running`.
        tracing::error!(job = %id, error = %e, "cannot store the job's outcome");
        let failure = JobFailure::new("internal_error", "the job's result could not be stored (logged by the server)");
        record(shared.store.fail_job(&id, &failure.to_json(), now_millis()), &id);
    }
    tracing::debug!(job = %id, elapsed_ms = started.elapsed().as_millis() as u64, "job done");
    lock(&shared.live).remove(&id);
}

fn record(result: Result<bool, StoreError>, id: &str) {
    if let Err(e) = result {
        tracing::error!(job = %id, error = %e, "cannot record the job's failure");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::store::{JobKind, JobStatus};
    use std::sync::mpsc;

    fn raw(value: &serde_json::Value) -> Box<serde_json::value::RawValue> {
        serde_json::value::to_raw_value(value).expect("a JSON value is JSON")
    }

    fn row(id: &str) -> JobRow {
        JobRow {
            id: id.into(),
            kind: JobKind::Analysis,
            status: JobStatus::Queued,
            progress: 0.0,
            request: "{}".into(),
            error: None,
            result: None,
            dataset_id: None,
            created_at: now_millis(),
            started_at: None,
            finished_at: None,
        }
    }

    fn setup(workers: usize, capacity: usize) -> (tempfile::TempDir, Arc<Store>, JobRunner) {
        let dir = tempfile::tempdir().unwrap();
        let store = Arc::new(Store::open(dir.path()).unwrap().0);
        let runner = JobRunner::start(Arc::clone(&store), workers, capacity).unwrap();
        (dir, store, runner)
    }

    fn wait_finished(store: &Store, id: &str) -> JobRow {
        loop {
            let job = store.job(JobKind::Analysis, id).unwrap().unwrap();
            if job.status.is_finished() {
                return job;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn results_errors_and_panics_each_end_their_own_job() {
        let (_dir, store, runner) = setup(2, 8);
        let report = serde_json::json!({"flagged": ["G11"]});
        let answer = report.clone();
        runner.submit(&row("ok"), Box::new(move |_| Ok(JobOutput::Report(raw(&answer))))).unwrap();
        runner.submit(&row("err"), Box::new(|_| Err(JobFailure::new("too_few_samples", "need more")))).unwrap();
        runner.submit(&row("panic"), Box::new(|_| panic!("deliberate test panic"))).unwrap();
        let ok = wait_finished(&store, "ok");
        assert_eq!(ok.status, JobStatus::Succeeded);
        assert_eq!(serde_json::from_str::<serde_json::Value>(&ok.result.unwrap()).unwrap(), report);
        let err = wait_finished(&store, "err");
        assert!(err.error.unwrap().contains("too_few_samples"));
        let panicked = wait_finished(&store, "panic");
        assert_eq!(panicked.status, JobStatus::Failed);
        assert!(panicked.error.unwrap().contains("internal_error"));
        // The pool survived the panic.
        runner.submit(&row("after"), Box::new(|_| Ok(JobOutput::Report(raw(&serde_json::json!({})))))).unwrap();
        assert_eq!(wait_finished(&store, "after").status, JobStatus::Succeeded);
        runner.shutdown(Duration::from_secs(5));
    }

    #[test]
    fn a_full_queue_refuses_and_progress_is_visible_while_running() {
        let (_dir, store, runner) = setup(1, 1);
        let (release, gate) = mpsc::channel::<()>();
        let (started, running) = mpsc::channel::<()>();
        runner
            .submit(
                &row("busy"),
                Box::new(move |progress| {
                    progress.set(0.25);
                    started.send(()).unwrap();
                    gate.recv().unwrap();
                    Ok(JobOutput::Report(raw(&serde_json::json!({}))))
                }),
            )
            .unwrap();
        running.recv().unwrap();
        assert_eq!(runner.progress("busy"), Some(0.25));
        runner.submit(&row("waiting"), Box::new(|_| Ok(JobOutput::Report(raw(&serde_json::json!({})))))).unwrap();
        let refused = runner.submit(&row("refused"), Box::new(|_| Ok(JobOutput::Report(raw(&serde_json::json!({}))))));
        assert_eq!(refused, Err(SubmitError::QueueFull { capacity: 1 }));
        assert!(store.job(JobKind::Analysis, "refused").unwrap().is_none(), "a refused job is not stored");
        release.send(()).unwrap();
        assert_eq!(wait_finished(&store, "waiting").status, JobStatus::Succeeded);
        runner.shutdown(Duration::from_secs(5));
    }

    #[test]
    fn shutdown_fails_waiting_jobs_and_those_outliving_the_grace_period() {
        let (_dir, store, runner) = setup(1, 4);
        let (release, gate) = mpsc::channel::<()>();
        let (started, running) = mpsc::channel::<()>();
        runner
            .submit(
                &row("slow"),
                Box::new(move |_| {
                    started.send(()).unwrap();
                    // Ends when the test drops `release`, after the shutdown gave up on it.
                    let _ = gate.recv();
                    Ok(JobOutput::Report(raw(&serde_json::json!({}))))
                }),
            )
            .unwrap();
        running.recv().unwrap();
        runner.submit(&row("waiting"), Box::new(|_| Ok(JobOutput::Report(raw(&serde_json::json!({})))))).unwrap();
        runner.shutdown(Duration::from_millis(50));
        let slow = store.job(JobKind::Analysis, "slow").unwrap().unwrap();
        assert_eq!(slow.status, JobStatus::Failed);
        assert!(slow.error.unwrap().contains(INTERRUPTED_BY_SHUTDOWN));
        drop(release);
        let waiting = wait_finished(&store, "waiting");
        assert!(waiting.error.unwrap().contains(NOT_STARTED_BEFORE_SHUTDOWN));
        assert_eq!(
            runner.submit(&row("late"), Box::new(|_| Ok(JobOutput::Report(raw(&serde_json::json!({})))))),
            Err(SubmitError::ShuttingDown)
        );
    }
}
