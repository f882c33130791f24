//! The `jobs` table: kind, request, status, result, error, timestamps and attempts.

use super::codec::encode_dataset;
use super::datasets::{NewDataset, dataset_row, insert_dataset_row};
use super::{Deleted, Effect, INTERRUPTED_BY_RESTART, Store, StoreError, now_millis};
use rusqlite::{OptionalExtension, params};

/// What kind of work a job does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum JobKind {
    /// A closed-loop simulation, which produces a dataset.
    Simulation,
    /// An analysis of a stored dataset, which produces a report.
    Analysis,
}

impl JobKind {
    /// The kind's name in the store and in messages.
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
    /// Waiting for a worker.
    Queued,
    /// On a worker now.
    Running,
    /// Done, with its result.
    Succeeded,
    /// Done, with the reason.
    Failed,
}

impl JobStatus {
    const ALL: [JobStatus; 4] = [JobStatus::Queued, JobStatus::Running, JobStatus::Succeeded, JobStatus::Failed];

    /// The status as the store and the API write it.
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
        }
    }

    /// The status written `text`, if it is one.
    pub fn parse(text: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == text)
    }

    /// Whether the job is done (succeeded or failed).
    pub fn is_finished(self) -> bool {
        matches!(self, JobStatus::Succeeded | JobStatus::Failed)
    }
}

/// A stored job. `request`, `error` and `result` are JSON texts.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRow {
    /// The job's id (`sim_…` or `an_…`).
    pub id: String,
    /// What the job does.
    pub kind: JobKind,
    /// Where the job stands.
    pub status: JobStatus,
    /// The share of the work done, 0 to 1.
    pub progress: f64,
    /// What a running job is doing, in words, while a worker of this process runs it; the
    /// store keeps none.
    pub stage: Option<String>,
    /// The request as submitted.
    pub request: String,
    /// Why it failed (`{"code","message","field"}`), once failed.
    pub error: Option<String>,
    /// The report or summary, once succeeded.
    pub result: Option<String>,
    /// Simulations: the dataset produced. Analyses: the dataset analysed.
    pub dataset_id: Option<String>,
    /// When it was submitted (Unix ms).
    pub created_at: i64,
    /// When a worker last started it (Unix ms).
    pub started_at: Option<i64>,
    /// When it succeeded or failed (Unix ms).
    pub finished_at: Option<i64>,
    /// How many times a worker started it (restarts may interrupt a start).
    pub attempts: u32,
}

impl JobRow {
    /// A job of `kind` just submitted: queued now, never started.
    pub fn queued(id: String, kind: JobKind, request: String, dataset_id: Option<String>) -> Self {
        Self {
            id,
            kind,
            status: JobStatus::Queued,
            progress: 0.0,
            stage: None,
            request,
            error: None,
            result: None,
            dataset_id,
            created_at: now_millis(),
            started_at: None,
            finished_at: None,
            attempts: 0,
        }
    }
}

/// The jobs a start found left unfinished by an earlier process.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    /// Queued again, oldest first, to be run by this process.
    pub queued: Vec<JobRow>,
    /// Failed because every attempt allowed was interrupted.
    pub failed: usize,
}

const JOB_COLUMNS: &str =
    "id, kind, status, progress, request, error, result, dataset_id, created_at, started_at, finished_at, attempts";

impl Store {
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

    /// The job `id` of `kind`, with its request and result.
    pub fn job(&self, kind: JobKind, id: &str) -> Result<Option<JobRow>, StoreError> {
        let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?1 AND kind = ?2");
        let row = self.reader().query_row(&sql, params![id, kind.as_str()], read_job_row).optional()?;
        row.transpose()
    }

    /// Newest first, with the request and error but, of the bulky result, only what an
    /// analysis report says of each submodel: `result` holds `{"flagged": [...], "verdicts":
    /// {"G11": "mismatch", ...}}` (each test's verdict) for an analysis that succeeded, `None`
    /// for anything else, so that a listing says what each job was and found without a read per
    /// job.
    pub fn list_jobs(&self, kind: JobKind, limit: usize, offset: usize) -> Result<(Vec<JobRow>, usize), StoreError> {
        let reader = self.reader();
        let sql = "SELECT id, kind, status, progress, request, error, \
                   CASE WHEN ?1 = 'analysis' AND json_valid(result) THEN json_object(\
                     'flagged', json(json_extract(result, '$.flagged')), \
                     'verdicts', (SELECT json_group_object(json_extract(value, '$.submodel'), json_extract(value, '$.verdict')) \
                                  FROM json_each(result, '$.tests'))) END, dataset_id, created_at, \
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

    /// Deletes a finished job; a queued or running one stays.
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
        stage: None,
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
