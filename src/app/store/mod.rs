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
//! Each table's records and SQL sit in a file of their own (`datasets`, `jobs`, `plants`);
//! the samples' blob format in `codec`, and the instants the rows carry in `time`.
//!
//! One process owns a data directory: [`Store::open`] first takes an exclusive lock on
//! `<data dir>/mpmscope.lock` and writes its process id into it, so that a second server on the
//! same directory stops at once and names the owner instead of failing the owner's jobs and
//! writing the same database. The operating system releases the lock when the process ends,
//! however it ends, so a killed server never leaves a stale lock behind.

mod codec;
mod datasets;
mod jobs;
mod plants;
#[cfg(test)]
mod tests;
mod time;

pub use datasets::{DatasetRow, NewDataset};
pub use jobs::{JobKind, JobRow, JobStatus, Recovered};
pub use plants::PlantRow;
pub use time::{now_millis, rfc3339};

use rusqlite::Connection;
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

/// Why the store could not open, read or write.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum StoreError {
    /// The data directory does not exist and cannot be created.
    #[error("cannot create the data directory {path}: {source}")]
    DataDir {
        /// The data directory.
        path: PathBuf,
        /// Why it cannot be created.
        source: std::io::Error,
    },
    /// The data directory cannot be written.
    #[error("the data directory {path} is not writable ({source}); mpmscope keeps its database there")]
    NotWritable {
        /// The data directory.
        path: PathBuf,
        /// Why it cannot be written.
        source: std::io::Error,
    },
    /// Another server owns the data directory.
    #[error(
        "the data directory {path} is in use by another mpmscope server ({}); stop it or give this one another --data",
        holder.map_or("its process id is not recorded".to_string(), |pid| format!("process {pid}"))
    )]
    InUse {
        /// The data directory.
        path: PathBuf,
        /// The owner's process id, when it has written it.
        holder: Option<u32>,
    },
    /// The data directory's lock cannot be taken for another reason than its owner.
    #[error("cannot lock the data directory {path}: {source}")]
    Lock {
        /// The data directory.
        path: PathBuf,
        /// Why the lock failed.
        source: std::io::Error,
    },
    /// SQLite failed.
    #[error("database: {0}")]
    Sqlite(#[from] rusqlite::Error),
    /// The disk (or the configured size limit) is full, or the disk became read-only.
    #[error("the store cannot grow: {0}")]
    NoSpace(String),
    /// A stored row cannot be read back (an unknown kind or status, a damaged blob).
    #[error("stored data is damaged: {0}")]
    Corrupt(String),
    /// A plant of that name is stored already.
    #[error("a plant named {0:?} already exists")]
    PlantExists(String),
}

/// What deleting a job or a dataset found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Deleted {
    /// Deleted.
    Gone,
    /// There was no such row.
    NotFound,
    /// Queued or running jobs stay: a worker still owns them; so does the dataset such a job
    /// analyses.
    Unfinished,
}

/// What the retention limits removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Evicted {
    /// Datasets deleted.
    pub datasets: usize,
    /// Jobs deleted, the analyses that went with their datasets among them.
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
    /// Datasets stored.
    pub datasets: usize,
    /// The samples of all datasets (their encoded blobs).
    pub dataset_bytes: u64,
    /// Jobs stored.
    pub jobs: usize,
    /// Requests, reports and errors of all jobs.
    pub job_bytes: u64,
    /// The configured size limit, if any.
    pub max_bytes: Option<u64>,
}

/// The embedded SQLite store of one data directory, which it owns while it lives.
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

/// What a set of job rows holds: requests, reports and errors.
const JOB_BYTES: &str = "COALESCE(SUM(LENGTH(request) + COALESCE(LENGTH(result), 0) + COALESCE(LENGTH(error), 0)), 0)";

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

    /// The database file.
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
