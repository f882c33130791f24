//! What the application is told at start: where its data live, how much it runs at once, the
//! limits of every request and how long the store keeps what it holds.

use std::path::PathBuf;
use std::time::Duration;

/// What the application needs to run: where it keeps its data, how much it runs at once, and
/// the limits it enforces on every request.
#[derive(Debug, Clone, PartialEq)]
pub struct AppSettings {
    /// Where the store keeps its database.
    pub data_dir: PathBuf,
    /// Worker threads running jobs.
    pub workers: usize,
    /// Jobs that may wait for a worker before submissions are refused.
    pub queue_capacity: usize,
    /// Most samples in a dataset or a simulation.
    pub max_samples: usize,
    /// Most inputs and most outputs in a dataset or model.
    pub max_channels: usize,
    /// Highest order (denominator degree) of a rational submodel in a model.
    pub max_order: usize,
    /// Longest MPC prediction horizon a simulation may ask for (its QP grows with the square).
    pub max_horizon: usize,
    /// Most memory one simulation may need by [`crate::sim::JobCost::bytes`]; larger ones are
    /// refused before they are queued.
    pub max_job_bytes: usize,
    /// How long a shutdown waits for running jobs before leaving them for the next start.
    pub shutdown_grace: Duration,
    /// Attempts, size limit and retention of the store.
    pub storage: StoragePolicy,
}

/// How the store treats its jobs and its size.
#[derive(Debug, Clone, PartialEq)]
pub struct StoragePolicy {
    /// Starts of one job that restarts may interrupt before the job fails with the reason
    /// (`MPMSCOPE_MAX_ATTEMPTS`); a retry counts anew.
    pub max_attempts: u32,
    /// Largest database file in bytes (`MPMSCOPE_MAX_STORE_BYTES`); a write beyond gets 507,
    /// as on a full disk.
    pub max_bytes: Option<u64>,
    /// Datasets older than this are deleted with their analyses, and finished jobs older than
    /// this too (`MPMSCOPE_RETAIN_HOURS`).
    pub retain_for: Option<Duration>,
    /// Datasets are deleted with their analyses, oldest first, while datasets and jobs hold
    /// more than this many bytes (`MPMSCOPE_RETAIN_BYTES`).
    pub retain_bytes: Option<u64>,
}

impl Default for StoragePolicy {
    fn default() -> Self {
        // A job that a restart interrupts twice is more likely the restarts' cause than their
        // victim: a third try is its last.
        Self { max_attempts: 3, max_bytes: None, retain_for: None, retain_bytes: None }
    }
}

impl Default for AppSettings {
    fn default() -> Self {
        Self {
            data_dir: PathBuf::from("./data"),
            workers: std::thread::available_parallelism().map_or(1, usize::from),
            queue_capacity: 1024,
            max_samples: 1_000_000,
            max_channels: 32,
            max_order: 50,
            max_horizon: 200,
            // A 2×2 loop of the most samples (10⁶) needs about 200 MB; a worker per core each
            // holding this much must still fit a small server.
            max_job_bytes: 1 << 30,
            shutdown_grace: Duration::from_secs(30),
            storage: StoragePolicy::default(),
        }
    }
}
