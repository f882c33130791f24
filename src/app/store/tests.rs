use super::codec::{BLOB_MAGIC_V1, decode_dataset, encode_dataset};
use super::datasets::dataset_row;
use super::*;
use crate::data::{Dataset, TimeBase};
use crate::signal::Signals;
use rusqlite::params;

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
    JobRow::queued(id.into(), kind, "{}".into(), None)
}

/// An upload of `dataset` without a name or a reading.
fn upload(id: impl Into<String>, dataset: &Dataset) -> NewDataset<'_> {
    NewDataset { id: id.into(), name: None, source: "upload", simulation_id: None, dataset, reading: None }
}

/// A dataset of `n` samples of one setpoint, input and output.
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
    let plant = PlantRow { name: "column".into(), description: None, model: "{}".into(), created_at: 0, upload: None };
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
