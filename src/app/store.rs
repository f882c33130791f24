//! The embedded store: one SQLite file, `<data dir>/mpmscope.sqlite3`, in WAL mode.
//!
//! Three tables: `datasets` (metadata, how an upload was read, and the samples as one
//! little-endian `f64` blob, which is lossless, about as small as the CSV and decodes with no
//! parsing), `jobs` (kind, request,
//! status, result, error, timestamps) and `plants` (user-defined models as their JSON, with
//! the upload settings saved for them).
//!
//! Deleted rows give their pages back to the file system (`auto_vacuum = INCREMENTAL`, run
//! after each delete in rounds of 512 KiB, each written back and the log emptied), and a large
//! write is written back at once, so that the data live in the database file rather than in
//! the log. A full disk gives up `mpmscope.reserve` (4 MiB, taken again once there is room),
//! so that deleting data through the API finds the room to free disk.
//! A write refused for want of space (SQLite's `SQLITE_FULL`, the disk's `ENOSPC`, or the
//! configured size limit, SQLite's `max_page_count`) or because the disk turned read-only is a
//! [`StoreError::NoSpace`]; until a later write that grows or frees the store succeeds,
//! [`Store::space_problem`] says why, for the health check.
//!
//! Retention ([`Store::evict`]) deletes datasets oldest first, each with its analyses, so
//! that no analysis is left pointing at a deleted dataset; a pinned dataset is passed over.
//!
//! Every public method is one transaction that has committed when it returns, so whatever the
//! API acknowledged survives the process. `synchronous = NORMAL` in WAL mode keeps that promise
//! against a killed process (the WAL is in the OS cache); only a power cut can lose the last
//! few commits, a trade that keeps a commit at tens of microseconds instead of an fsync each.
//!
//! One connection writes and another reads, each behind its own mutex: WAL lets the reader see
//! the last commit while the writer works, so a large upload does not stall status polls.
//!
//! One process owns a data directory: [`Store::open`] first takes an exclusive lock on
//! `<data dir>/mpmscope.lock` and writes its process id into it, so that a second server on the
//! same directory stops at once and names the owner instead of failing the owner's jobs and
//! writing the same database. The operating system releases the lock when the process ends,
//! however it ends, so a killed server never leaves a stale lock behind.

use crate::data::{Dataset, TimeBase};
use crate::signal::Signals;
use rusqlite::{Connection, OptionalExtension, params};
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, PoisonError};
use thiserror::Error;

/// The database file inside the data directory.
pub const DATABASE_FILE: &str = "mpmscope.sqlite3";

/// The lock file inside the data directory; it holds the owner's process id.
pub const LOCK_FILE: &str = "mpmscope.lock";

/// Part of the reason recorded on jobs that restarts interrupted on every attempt allowed.
pub const INTERRUPTED_BY_RESTART: &str = "interrupted by a restart";

/// Space kept in `mpmscope.reserve` for the deletes of a full disk: a round of the vacuum
/// (below) and a delete's own pages fit in it several times over.
const RESERVE_FILE: &str = "mpmscope.reserve";
const RESERVE_BYTES: usize = 4 << 20;

/// Pages the vacuum moves per round; each round's log is written back and cut before the
/// next, so freeing space never needs more than about this much of it (512 KiB).
const VACUUM_ROUND_PAGES: i64 = 128;

/// The WAL is cut back to this size after a checkpoint: a large upload leaves no lasting
/// hundred-megabyte file, while a small one stays for the writes (deletes too) of a full disk.
const WAL_SIZE_LIMIT: i64 = 32 << 20;

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum StoreError {
    #[error("cannot create the data directory {path}: {source}")]
    DataDir { path: PathBuf, source: std::io::Error },
    #[error("the data directory {path} is not writable ({source}); mpmscope keeps its database there")]
    NotWritable { path: PathBuf, source: std::io::Error },
    #[error(
        "the data directory {path} is in use by another mpmscope server ({}); stop it or give this one another --data",
        holder.map_or("its process id is not recorded".to_string(), |pid| format!("process {pid}"))
    )]
    InUse { path: PathBuf, holder: Option<u32> },
    #[error("cannot lock the data directory {path}: {source}")]
    Lock { path: PathBuf, source: std::io::Error },
    #[error("database: {0}")]
    Sqlite(#[from] rusqlite::Error),
    /// The disk (or the configured size limit) is full, or the disk became read-only.
    #[error("the store cannot grow: {0}")]
    NoSpace(String),
    #[error("stored data is damaged: {0}")]
    Corrupt(String),
    #[error("a plant named {0:?} already exists")]
    PlantExists(String),
}

/// What kind of work a job does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum JobKind {
    Simulation,
    Analysis,
}

impl JobKind {
    pub fn as_str(self) -> &'static str {
        match self {
            JobKind::Simulation => "simulation",
            JobKind::Analysis => "analysis",
        }
    }

    /// The prefix of this kind's ids.
    pub fn id_prefix(self) -> &'static str {
        match self {
            JobKind::Simulation => "sim",
            JobKind::Analysis => "an",
        }
    }
}

/// `queued` → `running` → `succeeded` | `failed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
}

impl JobStatus {
    const ALL: [JobStatus; 4] = [JobStatus::Queued, JobStatus::Running, JobStatus::Succeeded, JobStatus::Failed];

    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
        }
    }

    pub fn parse(text: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == text)
    }

    pub fn is_finished(self) -> bool {
        matches!(self, JobStatus::Succeeded | JobStatus::Failed)
    }
}

/// A stored dataset's metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetRow {
    pub id: String,
    pub name: Option<String>,
    pub n_samples: usize,
    pub n_inputs: usize,
    pub n_outputs: usize,
    pub has_ym: bool,
    /// `upload` or `simulation`.
    pub source: String,
    pub simulation_id: Option<String>,
    /// Unix milliseconds.
    pub created_at: i64,
    /// How an upload's CSV was read, as JSON text; `None` for simulated data and for uploads
    /// stored before it was kept.
    pub reading: Option<String>,
    /// Kept by the retention limits (a delete still removes it).
    pub pinned: bool,
}

/// A dataset about to be stored.
pub struct NewDataset<'a> {
    pub id: String,
    pub name: Option<String>,
    pub source: &'static str,
    pub simulation_id: Option<String>,
    pub dataset: &'a Dataset,
    /// JSON text, see [`DatasetRow::reading`].
    pub reading: Option<String>,
}

/// A stored job. `request`, `error` and `result` are JSON texts.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRow {
    pub id: String,
    pub kind: JobKind,
    pub status: JobStatus,
    pub progress: f64,
    pub request: String,
    pub error: Option<String>,
    pub result: Option<String>,
    /// Simulations: the dataset produced. Analyses: the dataset analysed.
    pub dataset_id: Option<String>,
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    /// How many times a worker started it (restarts may interrupt a start).
    pub attempts: u32,
}

/// A user-defined plant. `model` is its JSON text, `upload` that of the settings its uploads
/// are read with.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantRow {
    pub name: String,
    pub description: Option<String>,
    pub model: String,
    pub created_at: i64,
    pub upload: Option<String>,
}

/// What deleting a job or a dataset found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Deleted {
    Gone,
    NotFound,
    /// Queued or running jobs stay: a worker still owns them; so does the dataset such a job
    /// analyses.
    Unfinished,
}

/// What the retention limits removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Evicted {
    pub datasets: usize,
    pub jobs: usize,
}

/// What a write does to the store's size, which decides whether its success ends a shortage of
/// space: an update in place may fit where nothing larger would.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Effect {
    Grows,
    Frees,
    InPlace,
}

/// The store's size, for `GET /api/v1/storage`.
#[derive(Debug, Clone, PartialEq)]
pub struct Usage {
    /// Pages in use, in bytes.
    pub database_bytes: u64,
    /// Free pages inside the file, in bytes, not yet given back.
    pub free_bytes: u64,
    /// The write-ahead log on disk.
    pub wal_bytes: u64,
    pub datasets: usize,
    /// The samples of all datasets (their encoded blobs).
    pub dataset_bytes: u64,
    pub jobs: usize,
    /// Requests, reports and errors of all jobs.
    pub job_bytes: u64,
    /// The configured size limit, if any.
    pub max_bytes: Option<u64>,
}

/// The jobs a start found left unfinished by an earlier process.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    /// Queued again, oldest first, to be run by this process.
    pub queued: Vec<JobRow>,
    /// Failed because every attempt allowed was interrupted.
    pub failed: usize,
}

pub struct Store {
    writer: Mutex<Connection>,
    reader: Mutex<Connection>,
    path: PathBuf,
    /// Why the last write that grew or freed the store failed for want of space, until one
    /// succeeds.
    space_problem: Mutex<Option<String>>,
    max_bytes: Mutex<Option<u64>>,
    /// A file of [`RESERVE_BYTES`] given up when the disk is full, so that the writes of a
    /// delete (its log, the vacuum's moved pages) find room.
    reserve: PathBuf,
    /// Held, never read, for as long as the store lives; declared last so that the
    /// connections close before another process can take the directory.
    _owner: File,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS datasets (
    id TEXT PRIMARY KEY,
    name TEXT,
    n_samples INTEGER NOT NULL,
    n_inputs INTEGER NOT NULL,
    n_outputs INTEGER NOT NULL,
    has_ym INTEGER NOT NULL,
    source TEXT NOT NULL,
    simulation_id TEXT,
    created_at INTEGER NOT NULL,
    data BLOB NOT NULL,
    reading TEXT,
    pinned INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    status TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    request TEXT NOT NULL,
    error TEXT,
    result TEXT,
    dataset_id TEXT,
    created_at INTEGER NOT NULL,
    started_at INTEGER,
    finished_at INTEGER,
    attempts INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS jobs_by_kind ON jobs (kind, created_at);
CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs (status);
CREATE TABLE IF NOT EXISTS plants (
    name TEXT PRIMARY KEY,
    description TEXT,
    model TEXT NOT NULL,
    created_at INTEGER NOT NULL,
    upload TEXT
);
";

/// `user_version` of the current schema: 1 had no `jobs.attempts`, 2 neither `plants.upload`
/// nor `datasets.reading`, 3 no `datasets.pinned`.
const SCHEMA_VERSION: i64 = 4;

const JOB_COLUMNS: &str =
    "id, kind, status, progress, request, error, result, dataset_id, created_at, started_at, finished_at, attempts";
/// What a set of job rows holds: requests, reports and errors.
const JOB_BYTES: &str = "COALESCE(SUM(LENGTH(request) + COALESCE(LENGTH(result), 0) + COALESCE(LENGTH(error), 0)), 0)";
const DATASET_COLUMNS: &str =
    "id, name, n_samples, n_inputs, n_outputs, has_ym, source, simulation_id, created_at, reading, pinned";

impl Store {
    /// Opens (creating when needed) the store in `data_dir` once this process owns the
    /// directory. Jobs left unfinished stay as they were until [`Store::recover_unfinished`].
    pub fn open(data_dir: &Path) -> Result<Self, StoreError> {
        std::fs::create_dir_all(data_dir)
            .map_err(|source| StoreError::DataDir { path: data_dir.to_path_buf(), source })?;
        let owner = lock_data_dir(data_dir)?;
        let path = data_dir.join(DATABASE_FILE);
        let writer = Connection::open(&path)?;
        let version: i64 = writer.pragma_query_value(None, "user_version", |row| row.get(0))?;
        let auto_vacuum: i64 = writer.pragma_query_value(None, "auto_vacuum", |row| row.get(0))?;
        // Takes effect by itself only before the first table exists; an older file is
        // rewritten once by VACUUM.
        writer.pragma_update(None, "auto_vacuum", "INCREMENTAL")?;
        writer.pragma_update(None, "journal_mode", "WAL")?;
        writer.pragma_update(None, "journal_size_limit", WAL_SIZE_LIMIT)?;
        configure(&writer)?;
        writer.execute_batch(SCHEMA)?;
        if version == 1 {
            writer.execute_batch("ALTER TABLE jobs ADD COLUMN attempts INTEGER NOT NULL DEFAULT 0")?;
        }
        if (1..=2).contains(&version) {
            writer.execute_batch(
                "ALTER TABLE plants ADD COLUMN upload TEXT; ALTER TABLE datasets ADD COLUMN reading TEXT;",
            )?;
        }
        if (1..=3).contains(&version) {
            writer.execute_batch("ALTER TABLE datasets ADD COLUMN pinned INTEGER NOT NULL DEFAULT 0")?;
        }
        writer.pragma_update(None, "user_version", SCHEMA_VERSION)?;
        if version > 0 && auto_vacuum != INCREMENTAL_VACUUM {
            writer.execute_batch("VACUUM")?;
        }
        let reader = Connection::open(&path)?;
        configure(&reader)?;
        let store = Self {
            writer: Mutex::new(writer),
            reader: Mutex::new(reader),
            path,
            space_problem: Mutex::new(None),
            max_bytes: Mutex::new(None),
            reserve: data_dir.join(RESERVE_FILE),
            _owner: owner,
        };
        store.restore_reserve();
        Ok(store)
    }

    /// Caps the database file at about `bytes` (whole pages, never below what it holds now);
    /// writes beyond fail as [`StoreError::NoSpace`].
    pub fn limit_size(&self, bytes: u64) -> Result<(), StoreError> {
        let writer = self.writer();
        let page_size: i64 = writer.pragma_query_value(None, "page_size", |row| row.get(0))?;
        let pages = i64::try_from(bytes / page_size as u64).unwrap_or(i64::MAX).max(1);
        writer.pragma_update(None, "max_page_count", pages)?;
        *lock(&self.max_bytes) = Some(bytes);
        Ok(())
    }

    /// Why the store could not grow at its last attempt, while that lasts.
    pub fn space_problem(&self) -> Option<String> {
        lock(&self.space_problem).clone()
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn writer(&self) -> MutexGuard<'_, Connection> {
        // A panic while holding the lock cannot leave a half-done transaction behind: rusqlite
        // rolls back on drop, so the connection is still sound.
        self.writer.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn reader(&self) -> MutexGuard<'_, Connection> {
        self.reader.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Runs `write` on the writer, turning a refusal for want of space into
    /// [`StoreError::NoSpace`] and keeping [`Store::space_problem`] up to date.
    fn write<T>(
        &self,
        effect: Effect,
        write: impl FnOnce(&mut Connection) -> Result<T, StoreError>,
    ) -> Result<T, StoreError> {
        let result = write(&mut self.writer());
        match result {
            Err(StoreError::Sqlite(e)) if is_out_of_space(&e) => {
                let reason = match e.sqlite_error_code() {
                    Some(rusqlite::ErrorCode::ReadOnly) => "the data directory became read-only".to_string(),
                    _ if lock(&self.max_bytes).is_some() => {
                        "the store reached its size limit (MPMSCOPE_MAX_STORE_BYTES) or the disk is full".to_string()
                    }
                    _ => "the disk is full".to_string(),
                };
                tracing::warn!(error = %e, %reason, "a write was refused for want of space");
                *lock(&self.space_problem) = Some(reason.clone());
                self.release_reserve();
                Err(StoreError::NoSpace(reason))
            }
            Ok(value) => {
                if effect != Effect::InPlace && lock(&self.space_problem).take().is_some() {
                    self.restore_reserve();
                }
                Ok(value)
            }
            Err(e) => Err(e),
        }
    }

    /// Gives the pages that deletes freed back to the file system: the vacuum moves them to
    /// the end of the database, the checkpoint writes that shorter database into its file.
    /// Best effort after a commit: what is not given back now is at the next delete, and the
    /// delete itself has happened.
    fn release_free_pages(connection: &Connection) {
        if let Err(e) = vacuum_in_rounds(connection) {
            tracing::warn!(error = %e, "freed pages stay in the database file until a later delete");
        }
    }

    /// Keeps the log short after a large write, so that the data live in the database file and
    /// a full disk later needs no room to write them back before a delete can free space.
    fn write_back(connection: &Connection) {
        if let Err(e) = write_back_log(connection) {
            tracing::debug!(error = %e, "the log is written back at a later checkpoint");
        }
    }

    /// Gives the reserve's space to the writes that free space.
    fn release_reserve(&self) {
        if std::fs::remove_file(&self.reserve).is_ok() {
            tracing::warn!(bytes = RESERVE_BYTES, "released the reserved space so that deletes can free more");
        }
    }

    /// Takes the reserve again once there is room for it; without room it waits for more
    /// deletes.
    fn restore_reserve(&self) {
        if self.reserve.exists() {
            return;
        }
        // Not zeros: a file system that compresses or deduplicates would store them in nothing.
        let filled = File::create(&self.reserve).and_then(|mut file| file.write_all(&[0xA5; RESERVE_BYTES]));
        if let Err(e) = filled {
            let _ = std::fs::remove_file(&self.reserve);
            tracing::debug!(error = %e, "no room yet for the reserved space");
        }
    }

    /// Sizes of the database, its log and what the rows hold.
    pub fn usage(&self) -> Result<Usage, StoreError> {
        let reader = self.reader();
        let pragma = |name: &str| reader.pragma_query_value(None, name, |row| row.get::<_, i64>(0));
        let page_size = pragma("page_size")? as u64;
        let (pages, free) = (pragma("page_count")? as u64, pragma("freelist_count")? as u64);
        let (datasets, dataset_bytes): (i64, i64) =
            reader.query_row("SELECT COUNT(*), COALESCE(SUM(LENGTH(data)), 0) FROM datasets", [], |row| {
                Ok((row.get(0)?, row.get(1)?))
            })?;
        let (jobs, job_bytes): (i64, i64) =
            reader.query_row(&format!("SELECT COUNT(*), {JOB_BYTES} FROM jobs"), [], |row| {
                Ok((row.get(0)?, row.get(1)?))
            })?;
        let mut wal = self.path.clone().into_os_string();
        wal.push("-wal");
        Ok(Usage {
            database_bytes: (pages - free) * page_size,
            free_bytes: free * page_size,
            wal_bytes: std::fs::metadata(wal).map_or(0, |m| m.len()),
            datasets: datasets as usize,
            dataset_bytes: dataset_bytes as u64,
            jobs: jobs as usize,
            job_bytes: job_bytes as u64,
            max_bytes: *lock(&self.max_bytes),
        })
    }

    // ---- datasets ----

    pub fn insert_dataset(&self, new: &NewDataset<'_>) -> Result<DatasetRow, StoreError> {
        let blob = encode_dataset(new.dataset);
        let row = dataset_row(new);
        self.write(Effect::Grows, |writer| {
            insert_dataset_row(writer, &row, &blob)?;
            Self::write_back(writer);
            Ok(())
        })?;
        Ok(row)
    }

    pub fn dataset_meta(&self, id: &str) -> Result<Option<DatasetRow>, StoreError> {
        let sql = format!("SELECT {DATASET_COLUMNS} FROM datasets WHERE id = ?1");
        Ok(self.reader().query_row(&sql, [id], read_dataset_row).optional()?)
    }

    pub fn dataset(&self, id: &str) -> Result<Option<Dataset>, StoreError> {
        let blob: Option<Vec<u8>> =
            self.reader().query_row("SELECT data FROM datasets WHERE id = ?1", [id], |row| row.get(0)).optional()?;
        blob.map(|bytes| decode_dataset(&bytes)).transpose()
    }

    /// Newest first, with the size of the whole collection.
    pub fn list_datasets(&self, limit: usize, offset: usize) -> Result<(Vec<DatasetRow>, usize), StoreError> {
        let reader = self.reader();
        let sql =
            format!("SELECT {DATASET_COLUMNS} FROM datasets ORDER BY created_at DESC, rowid DESC LIMIT ?1 OFFSET ?2");
        let rows = reader
            .prepare_cached(&sql)?
            .query_map(params![limit as i64, offset as i64], read_dataset_row)?
            .collect::<Result<Vec<_>, _>>()?;
        let total: i64 = reader.query_row("SELECT COUNT(*) FROM datasets", [], |row| row.get(0))?;
        Ok((rows, total as usize))
    }

    /// Deletes the dataset with its analyses (a report without its data cannot be checked
    /// or rerun); the simulation that made it keeps its record, without a `dataset_id`.
    pub fn delete_dataset(&self, id: &str) -> Result<Deleted, StoreError> {
        self.write(Effect::Frees, |writer| {
            let tx = writer.transaction()?;
            if tx.query_row("SELECT COUNT(*) FROM datasets WHERE id = ?1", [id], |row| row.get::<_, i64>(0))? == 0 {
                return Ok(Deleted::NotFound);
            }
            if in_use(&tx, id)? {
                return Ok(Deleted::Unfinished);
            }
            let analyses = delete_dataset_and_analyses(&tx, id)?;
            tx.commit()?;
            tracing::debug!(dataset = %id, analyses, "deleted a dataset with its analyses");
            Self::release_free_pages(writer);
            Ok(Deleted::Gone)
        })
    }

    /// Pins or unpins a dataset; `None` when there is no such dataset.
    pub fn set_pinned(&self, id: &str, pinned: bool) -> Result<Option<DatasetRow>, StoreError> {
        let changed = self.write(Effect::InPlace, |writer| {
            Ok(writer.execute("UPDATE datasets SET pinned = ?2 WHERE id = ?1", params![id, pinned])?)
        })?;
        if changed == 0 { Ok(None) } else { self.dataset_meta(id) }
    }

    /// Deletes, oldest first, the datasets (with their analyses) created before `created_before`
    /// (Unix ms) and as many more as it takes to bring datasets and jobs within `max_bytes`,
    /// then the finished jobs older than `created_before`. Pinned datasets stay with their
    /// analyses, and so do datasets that a queued or running analysis needs; their bytes still
    /// count towards `max_bytes`.
    pub fn evict(&self, created_before: Option<i64>, max_bytes: Option<u64>) -> Result<Evicted, StoreError> {
        if created_before.is_none() && max_bytes.is_none() {
            return Ok(Evicted::default());
        }
        let evicted = self.write(Effect::InPlace, |writer| {
            let tx = writer.transaction()?;
            let mut total: u64 = tx.query_row(
                &format!(
                    "SELECT (SELECT COALESCE(SUM(LENGTH(data)), 0) FROM datasets) + (SELECT {JOB_BYTES} FROM jobs)"
                ),
                [],
                |row| row.get::<_, i64>(0),
            )? as u64;
            let candidates: Vec<(String, i64, u64)> = tx
                .prepare(&format!(
                    "SELECT d.id, d.created_at, LENGTH(d.data) + \
                     (SELECT {JOB_BYTES} FROM jobs WHERE kind = 'analysis' AND dataset_id = d.id) \
                     FROM datasets d WHERE d.pinned = 0 AND NOT EXISTS (SELECT 1 FROM jobs WHERE kind = 'analysis' \
                     AND dataset_id = d.id AND status IN ('queued', 'running')) ORDER BY d.created_at, d.rowid"
                ))?
                .query_map([], |row| Ok((row.get(0)?, row.get(1)?, row.get::<_, i64>(2)? as u64)))?
                .collect::<Result<_, _>>()?;
            let mut evicted = Evicted::default();
            for (id, created_at, bytes) in candidates {
                let too_old = created_before.is_some_and(|cutoff| created_at < cutoff);
                let too_much = max_bytes.is_some_and(|max| total > max);
                if !(too_old || too_much) {
                    // Younger datasets are neither too old nor needed to get below the limit.
                    break;
                }
                evicted.jobs += delete_dataset_and_analyses(&tx, &id)?;
                evicted.datasets += 1;
                total = total.saturating_sub(bytes);
            }
            if let Some(cutoff) = created_before {
                evicted.jobs += tx.execute(
                    "DELETE FROM jobs WHERE status IN ('succeeded', 'failed') AND created_at < ?1 \
                     AND NOT (kind = 'analysis' AND dataset_id IN (SELECT id FROM datasets WHERE pinned = 1))",
                    [cutoff],
                )?;
            }
            tx.commit()?;
            if evicted != Evicted::default() {
                Self::release_free_pages(writer);
            }
            Ok(evicted)
        })?;
        if evicted != Evicted::default() && lock(&self.space_problem).take().is_some() {
            self.restore_reserve();
        }
        Ok(evicted)
    }

    // ---- jobs ----

    /// Stores a new job as `queued`.
    pub fn insert_job(&self, job: &JobRow) -> Result<(), StoreError> {
        self.write(Effect::Grows, |writer| {
            writer.execute(
                &format!("INSERT INTO jobs ({JOB_COLUMNS}) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)"),
                params![
                    job.id,
                    job.kind.as_str(),
                    job.status.as_str(),
                    job.progress,
                    job.request,
                    job.error,
                    job.result,
                    job.dataset_id,
                    job.created_at,
                    job.started_at,
                    job.finished_at,
                    job.attempts
                ],
            )?;
            Ok(())
        })
    }

    pub fn job(&self, kind: JobKind, id: &str) -> Result<Option<JobRow>, StoreError> {
        let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?1 AND kind = ?2");
        let row = self.reader().query_row(&sql, params![id, kind.as_str()], read_job_row).optional()?;
        row.transpose()
    }

    /// Newest first, with the request and error but, of the bulky result, only an analysis
    /// report's `flagged` (its JSON array in `result`; `None` for anything else), so that a
    /// listing says what each job was and found without a read per job.
    pub fn list_jobs(&self, kind: JobKind, limit: usize, offset: usize) -> Result<(Vec<JobRow>, usize), StoreError> {
        let reader = self.reader();
        let sql = "SELECT id, kind, status, progress, request, error, \
                   CASE WHEN json_valid(result) THEN json_extract(result, '$.flagged') END, dataset_id, created_at, \
                   started_at, finished_at, attempts FROM jobs WHERE kind = ?1 ORDER BY created_at DESC, rowid DESC \
                   LIMIT ?2 OFFSET ?3";
        let rows = reader
            .prepare_cached(sql)?
            .query_map(params![kind.as_str(), limit as i64, offset as i64], read_job_row)?
            .collect::<Result<Vec<_>, _>>()?
            .into_iter()
            .collect::<Result<Vec<_>, _>>()?;
        let total: i64 =
            reader.query_row("SELECT COUNT(*) FROM jobs WHERE kind = ?1", [kind.as_str()], |row| row.get(0))?;
        Ok((rows, total as usize))
    }

    pub fn delete_job(&self, kind: JobKind, id: &str) -> Result<Deleted, StoreError> {
        self.write(Effect::Frees, |writer| {
            let status: Option<String> = writer
                .query_row("SELECT status FROM jobs WHERE id = ?1 AND kind = ?2", params![id, kind.as_str()], |row| {
                    row.get(0)
                })
                .optional()?;
            match status.as_deref().map(JobStatus::parse) {
                None => Ok(Deleted::NotFound),
                Some(Some(status)) if !status.is_finished() => Ok(Deleted::Unfinished),
                Some(_) => {
                    writer.execute("DELETE FROM jobs WHERE id = ?1", [id])?;
                    Self::release_free_pages(writer);
                    Ok(Deleted::Gone)
                }
            }
        })
    }

    /// `queued` → `running`, counting the attempt; false when the job is no longer queued
    /// (deleted meanwhile), in which case the worker must not run it.
    pub fn mark_running(&self, id: &str, now: i64) -> Result<bool, StoreError> {
        self.write(Effect::InPlace, |writer| {
            let changed = writer.execute(
                "UPDATE jobs SET status = 'running', started_at = ?2, attempts = attempts + 1 \
                 WHERE id = ?1 AND status = 'queued'",
                params![id, now],
            )?;
            Ok(changed > 0)
        })
    }

    /// `running` → `queued`, for a job a shutdown stopped: the next start runs it again.
    pub fn return_to_queue(&self, id: &str) -> Result<bool, StoreError> {
        self.write(Effect::InPlace, |writer| {
            let changed = writer.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL WHERE id = ?1 AND status = 'running'",
                [id],
            )?;
            Ok(changed > 0)
        })
    }

    /// `failed` → `queued` with its attempts counted anew; false when the job is not failed.
    pub fn requeue_failed(&self, kind: JobKind, id: &str) -> Result<bool, StoreError> {
        self.write(Effect::InPlace, |writer| {
            let changed = writer.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, error = NULL, result = NULL, started_at = NULL, \
                 finished_at = NULL, attempts = 0 WHERE id = ?1 AND kind = ?2 AND status = 'failed'",
                params![id, kind.as_str()],
            )?;
            Ok(changed > 0)
        })
    }

    /// Takes over the jobs an earlier process left unfinished: those started `max_attempts`
    /// times already fail with the reason, running ones go back to the queue, and every queued
    /// job is returned, oldest first, for this process to run.
    pub fn recover_unfinished(&self, max_attempts: u32) -> Result<Recovered, StoreError> {
        self.write(Effect::InPlace, |writer| {
            let tx = writer.transaction()?;
            let exhausted: Vec<(String, u32)> = tx
                .prepare("SELECT id, attempts FROM jobs WHERE status IN ('queued', 'running') AND attempts >= ?1")?
                .query_map([max_attempts], |row| Ok((row.get(0)?, row.get(1)?)))?
                .collect::<Result<_, _>>()?;
            for (id, attempts) in &exhausted {
                let reason = format!(
                    "{INTERRUPTED_BY_RESTART} on each of its {attempts} attempts (MPMSCOPE_MAX_ATTEMPTS); retry it to \
                     run it again"
                );
                let error = serde_json::json!({"code": "interrupted", "message": reason, "field": null}).to_string();
                tx.execute(
                    "UPDATE jobs SET status = 'failed', error = ?2, finished_at = ?3 WHERE id = ?1",
                    params![id, error, now_millis()],
                )?;
            }
            tx.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL WHERE status = 'running'",
                [],
            )?;
            let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE status = 'queued' ORDER BY created_at, rowid");
            let queued = tx
                .prepare(&sql)?
                .query_map([], read_job_row)?
                .collect::<Result<Vec<_>, _>>()?
                .into_iter()
                .collect::<Result<Vec<_>, _>>()?;
            tx.commit()?;
            Ok(Recovered { queued, failed: exhausted.len() })
        })
    }

    /// `running` → `succeeded`, storing the produced dataset (if any) in the same transaction
    /// so that a crash never leaves a job pointing at a missing dataset. False when the job was
    /// no longer running (a shutdown failed it meanwhile); nothing is stored then.
    pub fn succeed_job(
        &self,
        id: &str,
        result: Option<&str>,
        dataset: Option<&NewDataset<'_>>,
        now: i64,
    ) -> Result<bool, StoreError> {
        let blob = dataset.map(|new| (dataset_row(new), encode_dataset(new.dataset)));
        self.write(Effect::Grows, |writer| {
            let tx = writer.transaction()?;
            let changed = tx.execute(
                "UPDATE jobs SET status = 'succeeded', progress = 1, result = ?2, \
                 dataset_id = COALESCE(?3, dataset_id), finished_at = ?4 WHERE id = ?1 AND status = 'running'",
                params![id, result, blob.as_ref().map(|(row, _)| row.id.as_str()), now],
            )?;
            if changed == 0 {
                return Ok(false);
            }
            if let Some((row, bytes)) = &blob {
                insert_dataset_row(&tx, row, bytes)?;
            }
            tx.commit()?;
            if blob.is_some() {
                Self::write_back(writer);
            }
            Ok(true)
        })
    }

    /// `queued` or `running` → `failed` with `error` (JSON); false when already finished.
    pub fn fail_job(&self, id: &str, error: &str, now: i64) -> Result<bool, StoreError> {
        self.write(Effect::InPlace, |writer| {
            let changed = writer.execute(
                "UPDATE jobs SET status = 'failed', error = ?2, finished_at = ?3 \
                 WHERE id = ?1 AND status IN ('queued', 'running')",
                params![id, error, now],
            )?;
            Ok(changed > 0)
        })
    }

    // ---- plants ----

    pub fn insert_plant(&self, plant: &PlantRow) -> Result<(), StoreError> {
        self.write(Effect::Grows, |writer| {
            let result = writer.execute(
                "INSERT INTO plants (name, description, model, created_at, upload) VALUES (?1, ?2, ?3, ?4, ?5)",
                params![plant.name, plant.description, plant.model, plant.created_at, plant.upload],
            );
            match result {
                Err(rusqlite::Error::SqliteFailure(e, _)) if e.code == rusqlite::ErrorCode::ConstraintViolation => {
                    Err(StoreError::PlantExists(plant.name.clone()))
                }
                other => other.map(|_| ()).map_err(StoreError::from),
            }
        })
    }

    pub fn plant(&self, name: &str) -> Result<Option<PlantRow>, StoreError> {
        Ok(self
            .reader()
            .query_row(
                "SELECT name, description, model, created_at, upload FROM plants WHERE name = ?1",
                [name],
                read_plant_row,
            )
            .optional()?)
    }

    pub fn list_plants(&self) -> Result<Vec<PlantRow>, StoreError> {
        let reader = self.reader();
        let rows = reader
            .prepare_cached("SELECT name, description, model, created_at, upload FROM plants ORDER BY name")?
            .query_map([], read_plant_row)?
            .collect::<Result<Vec<_>, _>>()?;
        Ok(rows)
    }

    /// Replaces the upload settings of plant `name` (`None` forgets them); `false` when there
    /// is no such plant.
    pub fn set_plant_upload(&self, name: &str, upload: Option<&str>) -> Result<bool, StoreError> {
        self.write(Effect::InPlace, |writer| {
            Ok(writer.execute("UPDATE plants SET upload = ?2 WHERE name = ?1", params![name, upload])? > 0)
        })
    }

    pub fn delete_plant(&self, name: &str) -> Result<bool, StoreError> {
        self.write(Effect::Frees, |writer| Ok(writer.execute("DELETE FROM plants WHERE name = ?1", [name])? > 0))
    }
}

/// Takes the data directory's lock without waiting and records this process as its owner.
fn lock_data_dir(data_dir: &Path) -> Result<File, StoreError> {
    let path = data_dir.join(LOCK_FILE);
    let dir = || data_dir.to_path_buf();
    let mut file = File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(|source| StoreError::NotWritable { path: dir(), source })?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut text = String::new();
            // The owner may not have written its id yet; the message then says so.
            let holder = file.read_to_string(&mut text).ok().and_then(|_| text.trim().parse().ok());
            return Err(StoreError::InUse { path: dir(), holder });
        }
        Err(std::fs::TryLockError::Error(source)) => return Err(StoreError::Lock { path: dir(), source }),
    }
    file.set_len(0)
        .and_then(|()| file.write_all(format!("{}\n", std::process::id()).as_bytes()))
        .map_err(|source| StoreError::NotWritable { path: dir(), source })?;
    Ok(file)
}

/// Gives the pages that deletes freed back to the file system: the vacuum moves them to the
/// end of the database, the checkpoint writes the shorter database into its file and empties
/// the log; in rounds, so that a full disk can afford each.
fn vacuum_in_rounds(connection: &Connection) -> Result<(), rusqlite::Error> {
    let mut free = i64::MAX;
    loop {
        if !write_back_log(connection)? {
            return Ok(()); // a reader holds the log; the next delete carries on
        }
        let left: i64 = connection.pragma_query_value(None, "freelist_count", |row| row.get(0))?;
        if left == 0 || left >= free {
            return Ok(());
        }
        free = left;
        // The pragma moves one page per step (each answers an empty row): step to the end.
        let mut statement = connection.prepare_cached(&format!("PRAGMA incremental_vacuum({VACUUM_ROUND_PAGES})"))?;
        let mut steps = statement.raw_query();
        while steps.next()?.is_some() {}
    }
}

/// Writes the log back into the database file and empties it; false when a reader kept the
/// checkpoint from finishing.
fn write_back_log(connection: &Connection) -> Result<bool, rusqlite::Error> {
    let busy: i64 = connection.query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |row| row.get(0))?;
    Ok(busy == 0)
}

/// Whether a queued or running analysis needs the dataset.
fn in_use(connection: &Connection, dataset_id: &str) -> Result<bool, rusqlite::Error> {
    connection.query_row(
        "SELECT EXISTS (SELECT 1 FROM jobs WHERE kind = 'analysis' AND dataset_id = ?1 AND status IN ('queued', 'running'))",
        [dataset_id],
        |row| row.get(0),
    )
}

/// Deletes a dataset and its analyses, and forgets it in the simulation that made it; returns
/// how many analyses went with it.
fn delete_dataset_and_analyses(connection: &Connection, id: &str) -> Result<usize, rusqlite::Error> {
    let analyses = connection.execute("DELETE FROM jobs WHERE kind = 'analysis' AND dataset_id = ?1", [id])?;
    connection.execute("UPDATE jobs SET dataset_id = NULL WHERE kind = 'simulation' AND dataset_id = ?1", [id])?;
    connection.execute("DELETE FROM datasets WHERE id = ?1", [id])?;
    Ok(analyses)
}

/// `PRAGMA auto_vacuum`'s value for `INCREMENTAL`.
const INCREMENTAL_VACUUM: i64 = 2;

/// Whether SQLite refused a write because the disk, or the database's page limit, is full, or
/// because the file became read-only: errors of the storage, not of the request.
fn is_out_of_space(error: &rusqlite::Error) -> bool {
    matches!(error.sqlite_error_code(), Some(rusqlite::ErrorCode::DiskFull | rusqlite::ErrorCode::ReadOnly))
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    // Both guarded values are plain data that every critical section leaves whole.
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

fn configure(connection: &Connection) -> Result<(), rusqlite::Error> {
    connection.pragma_update(None, "synchronous", "NORMAL")?;
    connection.busy_timeout(std::time::Duration::from_secs(10))?;
    Ok(())
}

/// Milliseconds since the Unix epoch.
pub fn now_millis() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

/// `2024-05-01T12:34:56.789Z` for Unix milliseconds (proleptic Gregorian, UTC).
pub fn rfc3339(millis: i64) -> String {
    let (days, ms_of_day) = (millis.div_euclid(86_400_000), millis.rem_euclid(86_400_000));
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    let (h, m, s, ms) = (ms_of_day / 3_600_000, ms_of_day / 60_000 % 60, ms_of_day / 1000 % 60, ms_of_day % 1000);
    format!("{year:04}-{month:02}-{day:02}T{h:02}:{m:02}:{s:02}.{ms:03}Z")
}

fn dataset_row(new: &NewDataset<'_>) -> DatasetRow {
    DatasetRow {
        id: new.id.clone(),
        name: new.name.clone(),
        n_samples: new.dataset.n_samples(),
        n_inputs: new.dataset.n_inputs(),
        n_outputs: new.dataset.n_outputs(),
        has_ym: new.dataset.ym.is_some(),
        source: new.source.to_string(),
        simulation_id: new.simulation_id.clone(),
        created_at: now_millis(),
        reading: new.reading.clone(),
        pinned: false,
    }
}

fn insert_dataset_row(connection: &Connection, row: &DatasetRow, blob: &[u8]) -> Result<(), rusqlite::Error> {
    connection.execute(
        "INSERT INTO datasets (id, name, n_samples, n_inputs, n_outputs, has_ym, source, simulation_id, created_at, data, \
         reading) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
        params![
            row.id,
            row.name,
            row.n_samples as i64,
            row.n_inputs as i64,
            row.n_outputs as i64,
            row.has_ym,
            row.source,
            row.simulation_id,
            row.created_at,
            blob,
            row.reading
        ],
    )?;
    Ok(())
}

fn read_dataset_row(row: &rusqlite::Row<'_>) -> rusqlite::Result<DatasetRow> {
    Ok(DatasetRow {
        id: row.get(0)?,
        name: row.get(1)?,
        n_samples: row.get::<_, i64>(2)? as usize,
        n_inputs: row.get::<_, i64>(3)? as usize,
        n_outputs: row.get::<_, i64>(4)? as usize,
        has_ym: row.get(5)?,
        source: row.get(6)?,
        simulation_id: row.get(7)?,
        created_at: row.get(8)?,
        reading: row.get(9)?,
        pinned: row.get(10)?,
    })
}

/// The outer result is SQLite's, the inner one a damaged kind or status text.
fn read_job_row(row: &rusqlite::Row<'_>) -> rusqlite::Result<Result<JobRow, StoreError>> {
    let kind: String = row.get(1)?;
    let status: String = row.get(2)?;
    let kind = match kind.as_str() {
        "simulation" => JobKind::Simulation,
        "analysis" => JobKind::Analysis,
        other => return Ok(Err(StoreError::Corrupt(format!("unknown job kind {other:?}")))),
    };
    let Some(status) = JobStatus::parse(&status) else {
        return Ok(Err(StoreError::Corrupt(format!("unknown job status {status:?}"))));
    };
    Ok(Ok(JobRow {
        id: row.get(0)?,
        kind,
        status,
        progress: row.get(3)?,
        request: row.get(4)?,
        error: row.get(5)?,
        result: row.get(6)?,
        dataset_id: row.get(7)?,
        created_at: row.get(8)?,
        started_at: row.get(9)?,
        finished_at: row.get(10)?,
        attempts: row.get(11)?,
    }))
}

fn read_plant_row(row: &rusqlite::Row<'_>) -> rusqlite::Result<PlantRow> {
    Ok(PlantRow {
        name: row.get(0)?,
        description: row.get(1)?,
        model: row.get(2)?,
        created_at: row.get(3)?,
        upload: row.get(4)?,
    })
}

/// Blobs written before datasets knew what their time counts; read as a sample index, which
/// is what every analysis took them for.
const BLOB_MAGIC_V1: &[u8; 4] = b"MPD1";
const BLOB_MAGIC: &[u8; 4] = b"MPD2";
const BLOB_HEADER: usize = 4 + 8 + 4 * 4;

/// `MPD2`, the sample count (u64) and the channel counts of r, u, y, ym (u32; ym 0 when
/// absent), then time, r, u, y, ym channel after channel, little-endian f64 (NaN where a sample
/// is missing), and last one byte: what the time counts (0 index, 1 number, 2 timestamp).
fn encode_dataset(data: &Dataset) -> Vec<u8> {
    let n = data.n_samples();
    let groups = [Some(&data.r), Some(&data.u), Some(&data.y), data.ym.as_ref()];
    let channels: usize = groups.iter().flatten().map(|s| s.n_channels()).sum();
    let mut out = Vec::with_capacity(BLOB_HEADER + 8 * n * (1 + channels) + 1);
    out.extend_from_slice(BLOB_MAGIC);
    out.extend_from_slice(&(n as u64).to_le_bytes());
    for group in groups {
        out.extend_from_slice(&(group.map_or(0, Signals::n_channels) as u32).to_le_bytes());
    }
    let mut put = |values: &[f64]| values.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    put(&data.time);
    for signals in groups.into_iter().flatten() {
        signals.channels().iter().for_each(|ch| put(ch));
    }
    out.push(match data.time_base {
        TimeBase::Index => 0,
        TimeBase::Number => 1,
        TimeBase::Timestamp => 2,
    });
    out
}

fn decode_dataset(bytes: &[u8]) -> Result<Dataset, StoreError> {
    let corrupt = |what: &str| StoreError::Corrupt(format!("dataset blob: {what}"));
    let current = bytes.get(..4) == Some(BLOB_MAGIC.as_slice());
    if bytes.len() < BLOB_HEADER || !(current || &bytes[..4] == BLOB_MAGIC_V1) {
        return Err(corrupt("bad header"));
    }
    let (bytes, time_base) = if current {
        let (samples, tail) = bytes.split_at(bytes.len() - 1);
        let base = match tail[0] {
            0 => TimeBase::Index,
            1 => TimeBase::Number,
            2 => TimeBase::Timestamp,
            _ => return Err(corrupt("unknown time base")),
        };
        (samples, base)
    } else {
        (bytes, TimeBase::Index)
    };
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes sliced"));
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes sliced")) as usize;
    let n = usize::try_from(u64_at(4)).map_err(|_| corrupt("sample count"))?;
    let counts = [u32_at(12), u32_at(16), u32_at(20), u32_at(24)];
    let values = 1 + counts.iter().sum::<usize>();
    let expected = values.checked_mul(n).and_then(|v| v.checked_mul(8)).and_then(|v| v.checked_add(BLOB_HEADER));
    if expected != Some(bytes.len()) {
        return Err(corrupt("length does not match the header"));
    }
    let mut chunks = bytes[BLOB_HEADER..]
        .chunks_exact(8 * n.max(1))
        .map(|chunk| chunk.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8-byte chunk"))).collect());
    let mut take = |count: usize| -> Result<Signals, StoreError> {
        let channels: Vec<Vec<f64>> = (&mut chunks).take(count).collect();
        Signals::from_channels(channels).map_err(|e| corrupt(&e.to_string()))
    };
    let time = take(1)?.into_channels().pop().unwrap_or_default();
    let (r, u, y) = (take(counts[0])?, take(counts[1])?, take(counts[2])?);
    let ym = if counts[3] > 0 { Some(take(counts[3])?) } else { None };
    Ok(Dataset::new(Some(time), r, u, y, ym).map_err(|e| corrupt(&e.to_string()))?.with_time_base(time_base))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_dataset(with_ym: bool) -> Dataset {
        let s = |rows: &[&[f64]]| Signals::from_channels(rows.iter().map(|r| r.to_vec()).collect()).unwrap();
        Dataset::new(
            Some(vec![0.5, 1.5, 2.5]),
            s(&[&[1.0, 2.0, 3.0]]),
            s(&[&[-0.0, 1e-300, 7.25], &[4.0, 5.0, 6.0]]),
            s(&[&[0.1, 0.2, 0.3]]),
            with_ym.then(|| s(&[&[0.11, 0.21, 0.31]])),
        )
        .unwrap()
    }

    fn job(id: &str, kind: JobKind) -> JobRow {
        JobRow {
            id: id.into(),
            kind,
            status: JobStatus::Queued,
            progress: 0.0,
            request: "{}".into(),
            error: None,
            result: None,
            dataset_id: None,
            created_at: now_millis(),
            started_at: None,
            finished_at: None,
            attempts: 0,
        }
    }

    /// A dataset of `n` samples of one setpoint, input and output.
    /// An upload of `dataset` without a name or a reading.
    fn upload(id: impl Into<String>, dataset: &Dataset) -> NewDataset<'_> {
        NewDataset { id: id.into(), name: None, source: "upload", simulation_id: None, dataset, reading: None }
    }

    fn dataset_of(n: usize) -> Dataset {
        let s = |offset: f64| Signals::from_channels(vec![(0..n).map(|k| k as f64 + offset).collect()]).unwrap();
        Dataset::new(None, s(0.0), s(0.25), s(0.5), None).unwrap()
    }

    #[test]
    fn the_dataset_blob_is_lossless_and_rejects_damage() {
        for with_ym in [false, true] {
            let data = sample_dataset(with_ym);
            let blob = encode_dataset(&data);
            assert_eq!(decode_dataset(&blob).unwrap(), data);
            assert!(decode_dataset(&blob[..blob.len() - 1]).is_err());
        }
        let stamped = sample_dataset(false).with_time_base(TimeBase::Timestamp);
        assert_eq!(decode_dataset(&encode_dataset(&stamped)).unwrap(), stamped);
        let mut first_format = encode_dataset(&stamped);
        first_format.pop();
        first_format[..4].copy_from_slice(BLOB_MAGIC_V1);
        assert_eq!(decode_dataset(&first_format).unwrap().time_base, TimeBase::Index, "the first format's time is k");
    }

    #[test]
    fn rfc3339_matches_known_instants() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(rfc3339(951_782_400_000), "2000-02-29T00:00:00.000Z");
        assert_eq!(rfc3339(1_714_566_896_789), "2024-05-01T12:34:56.789Z");
    }

    #[test]
    fn a_reopened_store_keeps_data_queues_interrupted_jobs_again_and_fails_those_out_of_attempts() {
        let dir = tempfile::tempdir().unwrap();
        let data = sample_dataset(true);
        {
            let store = Store::open(dir.path()).unwrap();
            let new = NewDataset {
                id: "ds_1".into(),
                name: None,
                source: "upload",
                simulation_id: None,
                dataset: &data,
                reading: Some("{}".into()),
            };
            store.insert_dataset(&new).unwrap();
            store.insert_job(&job("an_1", JobKind::Analysis)).unwrap();
            store.insert_job(&job("an_2", JobKind::Analysis)).unwrap();
            assert!(store.mark_running("an_2", now_millis()).unwrap());
            store.insert_job(&job("an_3", JobKind::Analysis)).unwrap();
            for _ in 0..2 {
                assert!(store.mark_running("an_3", now_millis()).unwrap());
                assert!(store.return_to_queue("an_3").unwrap());
            }
            assert!(store.mark_running("an_3", now_millis()).unwrap());
            store.insert_job(&job("sim_1", JobKind::Simulation)).unwrap();
            assert!(store.mark_running("sim_1", now_millis()).unwrap());
            assert!(store.succeed_job("sim_1", None, Some(&NewDataset { id: "ds_2".into(), ..new }), 0).unwrap());
        }
        let store = Store::open(dir.path()).unwrap();
        let recovered = store.recover_unfinished(3).unwrap();
        assert_eq!(recovered.failed, 1, "the analysis started three times");
        let queued: Vec<(&str, u32)> = recovered.queued.iter().map(|j| (j.id.as_str(), j.attempts)).collect();
        assert_eq!(queued, [("an_1", 0), ("an_2", 1)], "never started and interrupted once, oldest first");
        assert_eq!(store.job(JobKind::Analysis, "an_2").unwrap().unwrap().status, JobStatus::Queued);
        let failed = store.job(JobKind::Analysis, "an_3").unwrap().unwrap();
        assert_eq!((failed.status, failed.attempts), (JobStatus::Failed, 3));
        let reason = failed.error.unwrap();
        assert!(reason.contains(INTERRUPTED_BY_RESTART) && reason.contains("3 attempts"), "{reason}");
        assert!(store.requeue_failed(JobKind::Analysis, "an_3").unwrap());
        assert!(!store.requeue_failed(JobKind::Analysis, "an_3").unwrap(), "only a failed job goes back");
        let again = store.job(JobKind::Analysis, "an_3").unwrap().unwrap();
        assert_eq!((again.status, again.attempts, again.error), (JobStatus::Queued, 0, None));
        assert_eq!(store.dataset("ds_1").unwrap().unwrap(), data);
        assert_eq!(store.dataset_meta("ds_1").unwrap().unwrap().reading.as_deref(), Some("{}"));
        let sim = store.job(JobKind::Simulation, "sim_1").unwrap().unwrap();
        assert_eq!((sim.status, sim.dataset_id.as_deref()), (JobStatus::Succeeded, Some("ds_2")));
        assert!(store.job(JobKind::Simulation, "an_1").unwrap().is_none(), "kinds do not mix");
    }

    #[test]
    fn a_full_store_refuses_growth_reports_why_and_deleting_frees_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let limit = 1 << 20;
        store.limit_size(limit).unwrap();
        let data = dataset_of(4000); // about 128 kB of samples
        let insert = |i: usize| {
            let new = upload(format!("ds_{i}"), &data);
            store.insert_dataset(&new)
        };
        let stored = (0..).take_while(|&i| insert(i).is_ok()).count();
        let expected = limit as usize / (8 * 4 * 4000);
        assert!(stored > 0 && stored <= expected, "{stored} datasets of 128 kB fit in 1 MiB");
        assert!(matches!(insert(stored), Err(StoreError::NoSpace(_))));
        let reason = store.space_problem().expect("the refusal is remembered");
        assert!(reason.contains("size limit"), "{reason}");
        let reserve = dir.path().join(RESERVE_FILE);
        assert!(!reserve.exists(), "the reserve makes room for the deletes");
        assert!(store.fail_job("none", "{}", 0).is_ok(), "an update in place still works");
        assert!(store.space_problem().is_some(), "and does not end the shortage");
        let full = store.usage().unwrap().database_bytes;
        for i in 0..stored {
            assert_eq!(store.delete_dataset(&format!("ds_{i}")).unwrap(), Deleted::Gone);
        }
        assert_eq!(store.space_problem(), None, "a delete ends the shortage");
        assert_eq!(std::fs::metadata(&reserve).unwrap().len(), RESERVE_BYTES as u64, "and takes the reserve back");
        let emptied = std::fs::metadata(store.path()).unwrap().len();
        assert!(emptied * 4 < full, "the file holds {emptied} bytes after deleting {full} bytes of pages");
        let usage = store.usage().unwrap();
        assert_eq!((usage.datasets, usage.dataset_bytes, usage.max_bytes), (0, 0, Some(limit)));
        assert!(insert(stored).is_ok(), "space freed by deletes is usable again");
    }

    #[test]
    fn a_job_failed_meanwhile_is_not_overwritten_by_its_late_result() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        store.insert_job(&job("an_1", JobKind::Analysis)).unwrap();
        assert!(store.mark_running("an_1", 0).unwrap());
        assert!(store.fail_job("an_1", "{}", 0).unwrap());
        assert!(!store.succeed_job("an_1", Some("{}"), None, 0).unwrap());
        assert_eq!(store.job(JobKind::Analysis, "an_1").unwrap().unwrap().status, JobStatus::Failed);
        assert_eq!(store.delete_job(JobKind::Analysis, "an_1").unwrap(), Deleted::Gone);
        assert_eq!(store.delete_job(JobKind::Analysis, "an_1").unwrap(), Deleted::NotFound);
    }

    #[test]
    fn a_second_store_on_the_same_directory_names_the_owner_and_the_first_keeps_its_jobs() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        store.insert_job(&job("an_1", JobKind::Analysis)).unwrap();
        match Store::open(dir.path()) {
            Err(e @ StoreError::InUse { holder, .. }) => {
                assert_eq!(holder, Some(std::process::id()));
                assert!(e.to_string().contains(&format!("process {}", std::process::id())), "{e}");
            }
            other => panic!("the second open should be refused, got {:?}", other.map(|store| store.path().to_owned())),
        }
        assert_eq!(store.job(JobKind::Analysis, "an_1").unwrap().unwrap().status, JobStatus::Queued);
        drop(store);
        assert!(Store::open(dir.path()).is_ok(), "the lock ends with its store");
    }

    #[test]
    fn retention_evicts_the_oldest_datasets_with_their_analyses_and_keeps_those_in_use() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let data = dataset_of(4000);
        let rows: Vec<DatasetRow> = (0..4)
            .map(|i| {
                // Distinct creation times, so that "oldest" is well defined.
                std::thread::sleep(std::time::Duration::from_millis(2));
                let new = upload(format!("ds_{i}"), &data);
                store.insert_dataset(&new).unwrap()
            })
            .collect();
        let analysis_of =
            |id: &str, dataset: &str| JobRow { dataset_id: Some(dataset.into()), ..job(id, JobKind::Analysis) };
        store.insert_job(&analysis_of("an_0", "ds_0")).unwrap();
        assert!(store.mark_running("an_0", 0).unwrap() && store.succeed_job("an_0", Some("{}"), None, 0).unwrap());
        store.insert_job(&analysis_of("an_1", "ds_1")).unwrap();
        let usage = store.usage().unwrap();
        let blob = usage.dataset_bytes / 4;

        let evicted = store.evict(None, Some(blob * 5 / 2 + usage.job_bytes)).unwrap();
        assert_eq!(evicted, Evicted { datasets: 2, jobs: 1 }, "ds_0 with its analysis, then ds_2");
        let left: Vec<String> = store.list_datasets(10, 0).unwrap().0.into_iter().map(|d| d.id).collect();
        assert_eq!(left, ["ds_3", "ds_1"], "the queued analysis keeps the older ds_1");
        assert!(store.job(JobKind::Analysis, "an_0").unwrap().is_none(), "the analysis went with its dataset");

        let evicted = store.evict(Some(rows[3].created_at + 1), None).unwrap();
        assert_eq!(evicted, Evicted { datasets: 1, jobs: 0 }, "ds_3 is too old now; ds_1 is still in use");
        assert_eq!(store.delete_dataset("ds_1").unwrap(), Deleted::Unfinished);
        assert_eq!(store.evict(None, None).unwrap(), Evicted::default(), "no limits, nothing goes");
    }

    #[test]
    fn a_store_of_schema_3_gains_the_pin_and_keeps_its_datasets_unpinned() {
        let dir = tempfile::tempdir().unwrap();
        let data = dataset_of(10);
        let new = upload("ds_old", &data);
        Store::open(dir.path()).unwrap().insert_dataset(&new).unwrap();
        let old = Connection::open(dir.path().join(DATABASE_FILE)).unwrap();
        old.execute_batch("ALTER TABLE datasets DROP COLUMN pinned; PRAGMA user_version = 3;").unwrap();
        drop(old);
        let store = Store::open(dir.path()).unwrap();
        assert!(!store.dataset_meta("ds_old").unwrap().unwrap().pinned);
        assert!(store.set_pinned("ds_old", true).unwrap().unwrap().pinned);
        assert_eq!(store.set_pinned("ds_missing", true).unwrap(), None);
    }

    #[test]
    fn plant_names_are_unique() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let plant =
            PlantRow { name: "column".into(), description: None, model: "{}".into(), created_at: 0, upload: None };
        store.insert_plant(&plant).unwrap();
        assert!(matches!(store.insert_plant(&plant), Err(StoreError::PlantExists(_))));
        assert_eq!(store.list_plants().unwrap(), vec![plant]);
        assert!(store.delete_plant("column").unwrap());
    }

    #[test]
    fn a_store_of_schema_2_keeps_its_plants_and_datasets_and_saves_upload_settings() {
        let dir = tempfile::tempdir().unwrap();
        let old = Connection::open(dir.path().join(DATABASE_FILE)).unwrap();
        old.execute_batch(
            "CREATE TABLE datasets (id TEXT PRIMARY KEY, name TEXT, n_samples INTEGER NOT NULL, \
             n_inputs INTEGER NOT NULL, n_outputs INTEGER NOT NULL, has_ym INTEGER NOT NULL, source TEXT NOT NULL, \
             simulation_id TEXT, created_at INTEGER NOT NULL, data BLOB NOT NULL);
             CREATE TABLE plants (name TEXT PRIMARY KEY, description TEXT, model TEXT NOT NULL, \
             created_at INTEGER NOT NULL);
             INSERT INTO plants VALUES ('column', 'kept', '{}', 7);
             PRAGMA user_version = 2;",
        )
        .unwrap();
        let data = sample_dataset(false);
        let new = upload("ds_old", &data);
        let row = dataset_row(&new);
        old.execute(
            "INSERT INTO datasets VALUES (?1, NULL, ?2, ?3, ?4, 0, 'upload', NULL, ?5, ?6)",
            params![
                row.id,
                row.n_samples as i64,
                row.n_inputs as i64,
                row.n_outputs as i64,
                row.created_at,
                encode_dataset(&data)
            ],
        )
        .unwrap();
        drop(old);
        let store = Store::open(dir.path()).unwrap();
        assert_eq!(store.dataset_meta("ds_old").unwrap(), Some(row));
        assert_eq!(store.dataset("ds_old").unwrap(), Some(data));
        let kept = PlantRow {
            name: "column".into(),
            description: Some("kept".into()),
            model: "{}".into(),
            created_at: 7,
            upload: None,
        };
        assert_eq!(store.plant("column").unwrap(), Some(kept));
        let settings = r#"{"missing":["Bad"]}"#;
        assert!(store.set_plant_upload("column", Some(settings)).unwrap());
        assert!(!store.set_plant_upload("other", None).unwrap(), "no such plant");
        drop(store);
        let store = Store::open(dir.path()).unwrap();
        assert_eq!(store.plant("column").unwrap().unwrap().upload.as_deref(), Some(settings));
        let version: i64 = store.reader().pragma_query_value(None, "user_version", |row| row.get(0)).unwrap();
        assert_eq!(version, SCHEMA_VERSION);
    }
}
