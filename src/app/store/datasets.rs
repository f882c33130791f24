//! The `datasets` table: metadata, how an upload was read, and the samples as one blob.

use super::codec::{decode_dataset, encode_dataset};
use super::{Deleted, Effect, Evicted, JOB_BYTES, Store, StoreError, lock, now_millis};
use crate::data::Dataset;
use rusqlite::{Connection, OptionalExtension, params};

/// A stored dataset's metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetRow {
    /// The dataset's id (`ds_…`).
    pub id: String,
    /// The name it was given, if any.
    pub name: Option<String>,
    /// Samples per channel.
    pub n_samples: usize,
    /// Inputs `u`.
    pub n_inputs: usize,
    /// Outputs `y` (and setpoints `r`).
    pub n_outputs: usize,
    /// Whether it carries the controller's predictions `ym`.
    pub has_ym: bool,
    /// `upload` or `simulation`.
    pub source: String,
    /// The simulation that made it, for simulated data.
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
    /// The id to store it under.
    pub id: String,
    /// The name it was given, if any.
    pub name: Option<String>,
    /// `upload` or `simulation`.
    pub source: &'static str,
    /// The simulation that made it, for simulated data.
    pub simulation_id: Option<String>,
    /// The samples.
    pub dataset: &'a Dataset,
    /// JSON text, see [`DatasetRow::reading`].
    pub reading: Option<String>,
}

const DATASET_COLUMNS: &str =
    "id, name, n_samples, n_inputs, n_outputs, has_ym, source, simulation_id, created_at, reading, pinned";

impl Store {
    /// Stores a new dataset and answers its metadata.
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

    /// A dataset's metadata, without decoding its samples.
    pub fn dataset_meta(&self, id: &str) -> Result<Option<DatasetRow>, StoreError> {
        let sql = format!("SELECT {DATASET_COLUMNS} FROM datasets WHERE id = ?1");
        Ok(self.reader().query_row(&sql, [id], read_dataset_row).optional()?)
    }

    /// A dataset's samples.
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
}

/// Whether a queued or running analysis needs the dataset.
pub(super) fn in_use(connection: &Connection, dataset_id: &str) -> Result<bool, rusqlite::Error> {
    connection.query_row(
        "SELECT EXISTS (SELECT 1 FROM jobs WHERE kind = 'analysis' AND dataset_id = ?1 AND status IN ('queued', 'running'))",
        [dataset_id],
        |row| row.get(0),
    )
}

/// Deletes a dataset and its analyses, and forgets it in the simulation that made it; returns
/// how many analyses went with it.
pub(super) fn delete_dataset_and_analyses(connection: &Connection, id: &str) -> Result<usize, rusqlite::Error> {
    let analyses = connection.execute("DELETE FROM jobs WHERE kind = 'analysis' AND dataset_id = ?1", [id])?;
    connection.execute("UPDATE jobs SET dataset_id = NULL WHERE kind = 'simulation' AND dataset_id = ?1", [id])?;
    connection.execute("DELETE FROM datasets WHERE id = ?1", [id])?;
    Ok(analyses)
}

pub(super) fn dataset_row(new: &NewDataset<'_>) -> DatasetRow {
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

pub(super) fn insert_dataset_row(
    connection: &Connection,
    row: &DatasetRow,
    blob: &[u8],
) -> Result<(), rusqlite::Error> {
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

pub(super) fn read_dataset_row(row: &rusqlite::Row<'_>) -> rusqlite::Result<DatasetRow> {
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
