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
//!
//! A shutdown leaves the jobs it did not finish `queued` in the store, and a start hands the
//! queued jobs it finds back to the runner ([`JobRunner::resume`]), so a restart delays work
//! but never drops it; how often one job may be interrupted is the store's to bound.

use super::store::{JobKind, JobRow, NewDataset, Store, StoreError, now_millis};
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
    /// The stable snake_case code.
    pub code: String,
    /// What went wrong, for people.
    pub message: String,
    /// The request field at fault, if one is.
    pub field: Option<String>,
}

impl JobFailure {
    /// A failure with `code` and `message`, naming no field.
    pub fn new(code: &str, message: impl Into<String>) -> Self {
        Self { code: code.to_string(), message: message.into(), field: None }
    }

    /// The same failure naming `field`.
    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }

    pub(super) fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a struct of strings always serialises")
    }
}

/// What a successful job hands back for storing.
#[derive(Debug, Clone)]
pub enum JobOutput {
    /// A dataset to store; its id becomes the job's `dataset_id`, `summary` its result.
    Dataset {
        /// The new dataset's id.
        id: String,
        /// The name it is stored under, if any.
        name: Option<String>,
        /// The samples.
        dataset: Box<Dataset>,
        /// Stored as the job's result.
        summary: Option<serde_json::Value>,
    },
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
        if let Some(entry) = lock(&self.shared.live).get_mut(&self.id) {
            entry.fraction = clamped(fraction);
        }
    }

    /// Records the share of the work done and, in words, what the job is doing.
    pub fn set_stage(&self, fraction: f64, stage: &str) {
        if let Some(entry) = lock(&self.shared.live).get_mut(&self.id) {
            *entry = Live { fraction: clamped(fraction), stage: Some(stage.to_string()) };
        }
    }
}

fn clamped(fraction: f64) -> f64 {
    if fraction.is_nan() { 0.0 } else { fraction.clamp(0.0, 1.0) }
}

/// How far a running job has got.
#[derive(Debug, Clone, Default)]
struct Live {
    fraction: f64,
    stage: Option<String>,
}

/// Why a job was not accepted.
#[derive(Debug, thiserror::Error)]
pub enum SubmitError {
    /// Every slot of the queue is taken.
    #[error("the job queue is full ({capacity} jobs wait already)")]
    QueueFull {
        /// The queue's size.
        capacity: usize,
    },
    /// The runner takes no new jobs once a shutdown began.
    #[error("the server is shutting down")]
    ShuttingDown,
    /// The job could not be recorded as queued.
    #[error("the job could not be stored: {0}")]
    Store(#[from] StoreError),
}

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
    live: Mutex<HashMap<String, Live>>,
    /// Counts the jobs that have ended here, so that a reader waiting on one hears at once.
    ended: tokio::sync::watch::Sender<u64>,
}

/// A job counts, for health checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunnerCounts {
    /// Worker threads.
    pub workers: usize,
    /// Jobs that may wait at once.
    pub queue_capacity: usize,
    /// Jobs waiting now.
    pub queued: usize,
    /// Jobs running now.
    pub running: usize,
}

/// A fixed pool of workers fed by a bounded queue; every job is stored before it is queued.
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
            ended: tokio::sync::watch::Sender::new(0),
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
        self.admit(&row.id, work, |store| store.insert_job(row).map(|()| true)).map(|_| ())
    }

    /// Queues a failed job again with `work`, or refuses when the queue is full; false (and
    /// nothing queued) when the job is not failed.
    pub fn retry(&self, kind: JobKind, id: &str, work: Work) -> Result<bool, SubmitError> {
        self.admit(id, work, |store| store.requeue_failed(kind, id))
    }

    /// Queues `work` for a job the store already holds as queued (one a previous process
    /// accepted), whatever the queue's length: refusing it now would drop acknowledged work.
    pub fn resume(&self, id: &str, work: Work) {
        lock(&self.shared.state).queue.push_back(Queued { id: id.to_string(), work });
        self.shared.available.notify_one();
    }

    /// Reserves a place in the queue, lets `persist` store the job as queued (false: nothing to
    /// queue) and queues `work`. A job stored while a shutdown began stays queued in the
    /// store, for the next start.
    fn admit(
        &self,
        id: &str,
        work: Work,
        persist: impl FnOnce(&Store) -> Result<bool, StoreError>,
    ) -> Result<bool, SubmitError> {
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
        let stored = persist(&self.shared.store);
        let mut state = lock(&self.shared.state);
        state.reserved -= 1;
        if !stored? {
            return Ok(false);
        }
        if state.shutting_down {
            return Err(SubmitError::ShuttingDown);
        }
        state.queue.push_back(Queued { id: id.to_string(), work });
        drop(state);
        self.shared.available.notify_one();
        Ok(true)
    }

    /// Changes each time a job ends here (succeeds or fails), from the moment it is called.
    pub fn job_ends(&self) -> tokio::sync::watch::Receiver<u64> {
        self.shared.ended.subscribe()
    }

    /// The progress of a running job and what it is doing, in words, when it said; `None` when
    /// it is not running here.
    pub fn progress(&self, id: &str) -> Option<(f64, Option<String>)> {
        lock(&self.shared.live).get(id).map(|live| (live.fraction, live.stage.clone()))
    }

    /// The workers, the queue's size and the jobs waiting and running now.
    pub fn counts(&self) -> RunnerCounts {
        let queued = lock(&self.shared.state).queue.len();
        RunnerCounts {
            workers: self.n_workers,
            queue_capacity: self.shared.capacity,
            queued,
            running: lock(&self.shared.live).len(),
        }
    }

    /// Stops taking jobs, leaves those still waiting queued in the store, lets the running
    /// ones finish for up to `grace`, then puts those still running back in the queue: the
    /// next start runs them all. Idempotent.
    pub fn shutdown(&self, grace: Duration) {
        let left = {
            let mut state = lock(&self.shared.state);
            state.shutting_down = true;
            let left = state.queue.len();
            state.queue.clear();
            left
        };
        self.shared.available.notify_all();
        if left > 0 {
            tracing::info!(jobs = left, "jobs not started stay queued for the next start");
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
            record(self.shared.store.return_to_queue(&id), &id);
            tracing::warn!(job = %id, "job still running at the end of the shutdown grace period; queued for the next start");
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
        Ok(false) => return, // deleted while it waited
        Err(e) => {
            tracing::error!(job = %id, error = %e, "cannot mark the job running");
            return;
        }
    }
    lock(&shared.live).insert(id.clone(), Live::default());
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
                reading: None,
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
        let failure = match e {
            StoreError::NoSpace(reason) => JobFailure::new(
                "insufficient_storage",
                format!("{reason}: the result could not be stored; retry the job once space is freed"),
            ),
            _ => {
                tracing::error!(job = %id, error = %e, "cannot store the job's outcome");
                JobFailure::new("internal_error", "the job's result could not be stored (logged by the server)")
            }
        };
        record(shared.store.fail_job(&id, &failure.to_json(), now_millis()), &id);
    }
    tracing::debug!(job = %id, elapsed_ms = started.elapsed().as_millis() as u64, "job done");
    lock(&shared.live).remove(&id);
    shared.ended.send_modify(|ended| *ended += 1);
}

fn record(result: Result<bool, StoreError>, id: &str) {
    if let Err(e) = result {
        tracing::error!(job = %id, error = %e, "cannot record the job's state");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::store::JobStatus;
    use std::sync::mpsc;

    fn raw(value: &serde_json::Value) -> Box<serde_json::value::RawValue> {
        serde_json::value::to_raw_value(value).expect("a JSON value is JSON")
    }

    fn row(id: &str) -> JobRow {
        JobRow::queued(id.into(), JobKind::Analysis, "{}".into(), None)
    }

    fn setup(workers: usize, capacity: usize) -> (tempfile::TempDir, Arc<Store>, JobRunner) {
        let dir = tempfile::tempdir().unwrap();
        let store = Arc::new(Store::open(dir.path()).unwrap());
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
                    progress.set_stage(0.25, "testing");
                    progress.set(0.5);
                    started.send(()).unwrap();
                    gate.recv().unwrap();
                    Ok(JobOutput::Report(raw(&serde_json::json!({}))))
                }),
            )
            .unwrap();
        running.recv().unwrap();
        assert_eq!(runner.progress("busy"), Some((0.5, Some("testing".to_string()))), "a share alone keeps the stage");
        runner.submit(&row("waiting"), Box::new(|_| Ok(JobOutput::Report(raw(&serde_json::json!({})))))).unwrap();
        let refused = runner.submit(&row("refused"), Box::new(|_| Ok(JobOutput::Report(raw(&serde_json::json!({}))))));
        assert!(matches!(refused, Err(SubmitError::QueueFull { capacity: 1 })), "{refused:?}");
        assert!(store.job(JobKind::Analysis, "refused").unwrap().is_none(), "a refused job is not stored");
        release.send(()).unwrap();
        assert_eq!(wait_finished(&store, "waiting").status, JobStatus::Succeeded);
        runner.shutdown(Duration::from_secs(5));
    }

    #[test]
    fn shutdown_leaves_waiting_jobs_and_those_outliving_the_grace_period_queued() {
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
        drop(release);
        for id in ["slow", "waiting"] {
            let job = store.job(JobKind::Analysis, id).unwrap().unwrap();
            assert_eq!((job.status, job.error), (JobStatus::Queued, None), "{id}");
        }
        assert_eq!(store.job(JobKind::Analysis, "slow").unwrap().unwrap().attempts, 1);
        let late = runner.submit(&row("late"), Box::new(|_| Ok(JobOutput::Report(raw(&serde_json::json!({}))))));
        assert!(matches!(late, Err(SubmitError::ShuttingDown)), "{late:?}");
    }

    #[test]
    fn a_retried_job_runs_again_and_one_not_failed_is_not_queued() {
        let (_dir, store, runner) = setup(1, 4);
        runner.submit(&row("flaky"), Box::new(|_| Err(JobFailure::new("internal_error", "first try")))).unwrap();
        assert_eq!(wait_finished(&store, "flaky").status, JobStatus::Failed);
        let again = Box::new(|_: &Progress| Ok(JobOutput::Report(raw(&serde_json::json!({"second": true})))));
        assert!(runner.retry(JobKind::Analysis, "flaky", again).unwrap());
        let done = wait_finished(&store, "flaky");
        assert_eq!((done.status, done.attempts, done.error), (JobStatus::Succeeded, 1, None));
        let never =
            Box::new(|_: &Progress| -> Result<JobOutput, JobFailure> { panic!("a succeeded job must not run again") });
        assert!(!runner.retry(JobKind::Analysis, "flaky", never).unwrap());
        assert_eq!(runner.counts().queued, 0);
        runner.shutdown(Duration::from_secs(5));
    }
}
