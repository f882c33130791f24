//! Use cases, the job runner on a bounded blocking pool and the embedded SQLite store.
//!
//! [`App`] is what the HTTP layer calls: it receives validated domain values (a parsed
//! [`TfMatrix`], a [`ClosedLoopSpec`], CSV bytes), applies the service's limits, stores and
//! schedules. Its methods block (SQLite, CSV parsing), so async callers run them on the
//! blocking pool. It is cheap to clone.

pub mod engine;
mod error;
pub mod jobs;
mod plants;
mod settings;
pub mod store;

use crate::data::{
    ColumnMapping, CsvError, CsvLimits, Dataset, MissingMarkers, PrepareSettings, Prepared, prepare, read_csv_marked,
};
use crate::document::{
    AnalysisRequest, PaperOptionsDto, SettingSource, SimulationRequest, UploadReadingDto, UploadSettings,
};
use crate::plant::TfMatrix;
use crate::sim::{ClosedLoopSpec, SimError};
pub use engine::{ANALYSIS_STAGES, AnalysisOptions, Engine, Numerics, SimulationOutput, analysis_report};
pub use error::AppError;
pub use jobs::{JobFailure, JobOutput, JobRunner, Progress, RunnerCounts, SubmitError, Work};
pub use plants::{ModelSource, PlantInfo};
pub use settings::{AppSettings, StoragePolicy};
use std::sync::Arc;
pub use store::{DatasetRow, Deleted, JobKind, JobRow, JobStatus, NewDataset, PlantRow, Store, StoreError, Usage};

struct Inner {
    store: Arc<Store>,
    runner: JobRunner,
    engine: Arc<dyn Engine>,
    settings: AppSettings,
}

/// The service's use cases over one store and one job runner; cheap to clone.
#[derive(Clone)]
pub struct App {
    inner: Arc<Inner>,
}

fn new_id(prefix: &str) -> String {
    format!("{prefix}_{:016x}", rand::random::<u64>())
}

impl App {
    /// Opens the store, starts the workers and hands them the jobs a previous process left
    /// unfinished (failing those out of attempts).
    pub fn open(settings: AppSettings, engine: Arc<dyn Engine>) -> Result<Self, AppError> {
        let data_dir = |e: StoreError| AppError::DataDir(e.to_string());
        let store = Store::open(&settings.data_dir).map_err(data_dir)?;
        if let Some(bytes) = settings.storage.max_bytes {
            store.limit_size(bytes).map_err(data_dir)?;
        }
        let recovered = store.recover_unfinished(settings.storage.max_attempts).map_err(data_dir)?;
        if recovered.failed > 0 {
            tracing::warn!(jobs = recovered.failed, "failed jobs that restarts interrupted on every attempt");
        }
        let store = Arc::new(store);
        let runner = JobRunner::start(Arc::clone(&store), settings.workers, settings.queue_capacity)
            .map_err(|e| AppError::Internal(format!("cannot start the job workers: {e}")))?;
        tracing::info!(path = %store.path().display(), workers = settings.workers, "store open");
        let app = Self { inner: Arc::new(Inner { store, runner, engine, settings }) };
        app.resume(recovered.queued);
        app.apply_retention();
        Ok(app)
    }

    /// Deletes what the retention limits no longer allow. Run at start and after each write
    /// that adds data, so the store stays within them without a timer; a failure is logged and
    /// left for the next run, since the write that triggered it succeeded.
    fn apply_retention(&self) {
        let policy = &self.inner.settings.storage;
        let created_before = policy
            .retain_for
            .map(|age| store::now_millis().saturating_sub(i64::try_from(age.as_millis()).unwrap_or(i64::MAX)));
        match self.store().evict(created_before, policy.retain_bytes) {
            Ok(evicted) if evicted.datasets + evicted.jobs > 0 => {
                tracing::info!(datasets = evicted.datasets, jobs = evicted.jobs, "retention deleted old data");
            }
            Ok(_) => {}
            Err(e) => tracing::error!(error = %e, "cannot apply the retention limits"),
        }
    }

    /// Queues again the jobs a previous process accepted; one that can no longer run (its
    /// dataset or plant deleted meanwhile) fails with the reason.
    fn resume(&self, jobs: Vec<JobRow>) {
        let count = jobs.len();
        for job in jobs {
            match self.job_work(job.kind, &job.request) {
                Ok(work) => self.inner.runner.resume(&job.id, work),
                Err(e) => {
                    let failure = job_failure(&e);
                    tracing::warn!(job = %job.id, reason = %failure.message, "a job left queued can no longer run");
                    if let Err(e) = self.store().fail_job(&job.id, &failure.to_json(), store::now_millis()) {
                        tracing::error!(job = %job.id, error = %e, "cannot record the job's failure");
                    }
                }
            }
        }
        if count > 0 {
            tracing::info!(jobs = count, "queued the jobs a previous process left unfinished");
        }
    }

    /// Why the store cannot take more data, while it cannot.
    pub fn storage_problem(&self) -> Option<String> {
        self.store().space_problem()
    }

    /// The store's size and what its rows hold.
    pub fn storage_usage(&self) -> Result<Usage, AppError> {
        Ok(self.store().usage()?)
    }

    /// The settings the application was opened with.
    pub fn settings(&self) -> &AppSettings {
        &self.inner.settings
    }

    /// The job runner's load.
    pub fn counts(&self) -> RunnerCounts {
        self.inner.runner.counts()
    }

    /// Fails waiting jobs, lets running ones finish within the grace period, fails the rest.
    pub fn shutdown(&self) {
        self.inner.runner.shutdown(self.inner.settings.shutdown_grace);
    }

    fn store(&self) -> &Store {
        &self.inner.store
    }

    // ---- datasets ----

    /// Stores the data as recorded: missing samples (empty cells, NaN, `markers`, by default
    /// the common historian ones) stay missing until an analysis prepares the data. A mapping
    /// or markers the upload does not give come from the settings saved with `plant`, when it
    /// names one (an unknown name is refused, field `plant`). The dataset keeps how it was
    /// read.
    pub fn upload_dataset(
        &self,
        csv: &[u8],
        mapping: Option<ColumnMapping>,
        markers: Option<MissingMarkers>,
        name: Option<String>,
        plant: Option<&str>,
    ) -> Result<DatasetRow, AppError> {
        let saved = match plant {
            Some(plant) => self.named_plant(plant, "plant")?.upload,
            None => UploadSettings::default(),
        };
        let (columns, columns_source) = given_or_saved(mapping, saved.columns);
        let (missing, missing_source) = given_or_saved(markers, saved.missing);
        let missing = missing.unwrap_or_default();
        let limits = CsvLimits {
            max_samples: self.inner.settings.max_samples,
            max_channels: self.inner.settings.max_channels,
            ..CsvLimits::default()
        };
        let dataset = read_csv_marked(csv, columns.as_ref(), &limits, &missing).map_err(|e| match &e {
            // The client sent no mapping: the plant's is what names a column the file lacks.
            CsvError::MappedColumnMissing { .. } if columns_source == SettingSource::Plant => AppError::invalid(
                "missing_column",
                "plant",
                format!(
                    "{e} (the mapping saved with plant {:?}; give one with the upload to read this file)",
                    plant.unwrap_or_default()
                ),
            ),
            _ => AppError::from(e),
        })?;
        let reading = UploadReadingDto {
            plant: plant.map(str::to_string),
            columns: columns.as_ref().map(Into::into),
            columns_source,
            missing: missing.0,
            missing_source,
        };
        let reading = serde_json::to_string(&reading).expect("names and markers serialise");
        let new = NewDataset {
            id: new_id("ds"),
            name,
            source: "upload",
            simulation_id: None,
            dataset: &dataset,
            reading: Some(reading),
        };
        let row = self.store().insert_dataset(&new)?;
        self.apply_retention();
        Ok(row)
    }

    /// A stored dataset's metadata; 404 when there is none.
    pub fn dataset_meta(&self, id: &str) -> Result<DatasetRow, AppError> {
        self.store().dataset_meta(id)?.ok_or_else(|| not_found("dataset", id, "id"))
    }

    /// A stored dataset's samples; 404 when there is none.
    pub fn dataset(&self, id: &str) -> Result<Dataset, AppError> {
        self.store().dataset(id)?.ok_or_else(|| not_found("dataset", id, "id"))
    }

    /// What an analysis of the stored dataset against `model` would make of the data (sample
    /// time, operating point, gaps), without running it.
    pub fn prepare_dataset(
        &self,
        id: &str,
        model: &TfMatrix,
        settings: &PrepareSettings,
    ) -> Result<Prepared, AppError> {
        Ok(prepare(self.dataset(id)?, model, settings)?)
    }

    /// A page of the stored datasets, newest first, with their total count.
    pub fn list_datasets(&self, limit: usize, offset: usize) -> Result<(Vec<DatasetRow>, usize), AppError> {
        Ok(self.store().list_datasets(limit, offset)?)
    }

    /// Pins (or unpins) a dataset: the retention limits keep a pinned dataset and its analyses.
    pub fn pin_dataset(&self, id: &str, pinned: bool) -> Result<DatasetRow, AppError> {
        self.store().set_pinned(id, pinned)?.ok_or_else(|| not_found("dataset", id, "id"))
    }

    /// Deletes the dataset with its analyses; refused while an analysis of it waits or runs.
    pub fn delete_dataset(&self, id: &str) -> Result<(), AppError> {
        match self.store().delete_dataset(id)? {
            Deleted::Gone => Ok(()),
            Deleted::NotFound => Err(not_found("dataset", id, "id")),
            Deleted::Unfinished => Err(AppError::Conflict {
                code: "dataset_in_use",
                field: None,
                message: format!(
                    "an analysis of dataset {id:?} is queued or running; delete it once that has finished"
                ),
            }),
        }
    }

    // ---- jobs ----

    /// The closed loop a simulation request describes: its plant, its controller model (the
    /// plant when absent) and everything else it sets.
    pub fn simulation_spec(&self, request: &SimulationRequest) -> Result<ClosedLoopSpec, AppError> {
        let plant = self.resolve_model(ModelSource::from_ref(request.plant.clone(), "plant")?, "plant")?;
        let model = match &request.model {
            Some(model) => self.resolve_model(ModelSource::from_ref(model.clone(), "model")?, "model")?,
            None => plant.clone(),
        };
        let mut spec = ClosedLoopSpec::for_model(model);
        spec.plant = plant;
        request.apply_to(&mut spec)?;
        Ok(spec)
    }

    /// The loop a stored dataset was simulated in, when it was: an analysis of it then compares
    /// the controllers on that loop's true plant rather than on the extended model. `None` for
    /// uploads, and when the plant the simulation named has since been deleted or changed shape.
    fn origin_spec(&self, dataset: &DatasetRow) -> Option<ClosedLoopSpec> {
        let job = self.store().job(JobKind::Simulation, dataset.simulation_id.as_deref()?).ok()??;
        let request: SimulationRequest = serde_json::from_str(&job.request).ok()?;
        self.simulation_spec(&request).ok()
    }

    /// Queues a closed-loop simulation; its dataset is stored when it succeeds. The request is
    /// kept with the job, to show and to run it again.
    pub fn submit_simulation(&self, request: &SimulationRequest) -> Result<JobRow, AppError> {
        let work = self.simulation_work(request)?;
        let row = new_job(JobKind::Simulation, request_text(request), None);
        self.inner.runner.submit(&row, work)?;
        self.apply_retention();
        Ok(row)
    }

    /// Checks what a job of `kind` with the stored `request` would run, and builds its work.
    fn job_work(&self, kind: JobKind, request: &str) -> Result<Work, AppError> {
        let damaged = |e: serde_json::Error| AppError::Internal(format!("the stored request is damaged: {e}"));
        match kind {
            JobKind::Simulation => self.simulation_work(&serde_json::from_str(request).map_err(damaged)?),
            JobKind::Analysis => self.analysis_work(&serde_json::from_str(request).map_err(damaged)?),
        }
    }

    /// Puts a failed job of `kind` back in the queue, checked as at its submission (its
    /// dataset or plant may be gone meanwhile).
    pub fn retry(&self, kind: JobKind, id: &str) -> Result<JobRow, AppError> {
        let job = self.store().job(kind, id)?.ok_or_else(|| not_found(kind.as_str(), id, "id"))?;
        let not_failed = |status: JobStatus| AppError::Conflict {
            code: "job_not_failed",
            field: None,
            message: format!("{} {id:?} is {}; only a failed job can be retried", kind.as_str(), status.as_str()),
        };
        if job.status != JobStatus::Failed {
            return Err(not_failed(job.status));
        }
        let work = self.job_work(kind, &job.request)?;
        if !self.inner.runner.retry(kind, id, work)? {
            // Retried (or deleted) by another request meanwhile.
            let now = self.store().job(kind, id)?.ok_or_else(|| not_found(kind.as_str(), id, "id"))?;
            return Err(not_failed(now.status));
        }
        // As the store holds it once queued again; a worker may have started it since.
        Ok(JobRow {
            status: JobStatus::Queued,
            progress: 0.0,
            stage: None,
            error: None,
            result: None,
            started_at: None,
            finished_at: None,
            attempts: 0,
            ..job
        })
    }

    fn simulation_work(&self, request: &SimulationRequest) -> Result<Work, AppError> {
        let spec = self.simulation_spec(request)?;
        let limit = self.inner.settings.max_samples;
        if spec.n_samples > limit {
            return Err(AppError::invalid(
                "limit_exceeded",
                "n_samples",
                format!("n_samples is {}, the limit is {limit}", spec.n_samples),
            ));
        }
        let horizon = self.inner.settings.max_horizon;
        if spec.mpc.prediction_horizon > horizon {
            return Err(AppError::invalid(
                "limit_exceeded",
                "mpc.prediction_horizon",
                format!("prediction_horizon is {}, the limit is {horizon}", spec.mpc.prediction_horizon),
            ));
        }
        spec.check_cost(self.inner.settings.max_job_bytes).map_err(|e| {
            let code = match e {
                SimError::TooLarge { .. } | SimError::DeadTime { .. } | SimError::ModelStates { .. } => {
                    "limit_exceeded"
                }
                _ => "invalid_simulation",
            };
            let message = match e {
                SimError::TooLarge { .. } => format!("{e} (MPMSCOPE_MAX_JOB_BYTES)"),
                _ => e.to_string(),
            };
            AppError::invalid(code, e.field(), message)
        })?;
        let engine = Arc::clone(&self.inner.engine);
        let name = request.name.clone();
        Ok(Box::new(move |progress| {
            let output = engine.simulate(&spec, progress)?;
            // A new id at each run: a retried simulation's dataset is a new dataset.
            Ok(JobOutput::Dataset {
                id: new_id("ds"),
                name,
                dataset: Box::new(output.dataset),
                summary: Some(output.summary),
            })
        }))
    }

    /// Checks the dataset exists and fits the model and the settings, then queues the analysis.
    pub fn submit_analysis(&self, request: &AnalysisRequest) -> Result<JobRow, AppError> {
        // Checked only here: a retry must not fail because the parent was deleted meanwhile.
        if let Some(parent) = request.parent_id.as_deref()
            && self.store().job(JobKind::Analysis, parent)?.is_none()
        {
            return Err(not_found("analysis", parent, "parent_id"));
        }
        let work = self.analysis_work(request)?;
        let row = new_job(JobKind::Analysis, request_text(request), Some(request.dataset_id.clone()));
        self.inner.runner.submit(&row, work)?;
        self.apply_retention();
        Ok(row)
    }

    fn analysis_work(&self, request: &AnalysisRequest) -> Result<Work, AppError> {
        let model = self.resolve_model(ModelSource::from_ref(request.model.clone(), "model")?, "model")?;
        let preparation = request.preparation.clone().unwrap_or_default();
        preparation.check(&model)?;
        let defaults = AnalysisOptions::default();
        let options = AnalysisOptions {
            method: request.method.map_or(defaults.method, Into::into),
            identification_fraction: request.identification_fraction.unwrap_or(defaults.identification_fraction),
            family_alpha: request.family_alpha.unwrap_or(defaults.family_alpha),
            preparation: preparation.settings(),
            paper: request.paper.as_ref().map(PaperOptionsDto::settings).transpose()?.unwrap_or(defaults.paper),
        };
        let dataset_id = request.dataset_id.as_str();
        let meta =
            self.store().dataset_meta(dataset_id)?.ok_or_else(|| not_found("dataset", dataset_id, "dataset_id"))?;
        check_sizes(meta.n_inputs, meta.n_outputs, &model)?;
        check_analysis_options(&options, &model, meta.n_samples)?;
        let origin = self.origin_spec(&meta);
        let engine = Arc::clone(&self.inner.engine);
        let store = Arc::clone(&self.inner.store);
        let id = dataset_id.to_string();
        Ok(Box::new(move |progress| {
            let dataset =
                store.dataset(&id).map_err(|e| JobFailure::new("internal_error", e.to_string()))?.ok_or_else(|| {
                    JobFailure::new("dataset_not_found", format!("dataset {id:?} was deleted before the analysis ran"))
                        .with_field("dataset_id")
                })?;
            engine.analyze(dataset, &model, &options, origin.as_ref(), progress).map(JobOutput::Report)
        }))
    }

    /// The job with its live progress when running here.
    pub fn job(&self, kind: JobKind, id: &str) -> Result<JobRow, AppError> {
        let mut row = self.store().job(kind, id)?.ok_or_else(|| not_found(kind.as_str(), id, "id"))?;
        self.overlay_progress(&mut row);
        Ok(row)
    }

    /// Changes each time a job ends (see [`JobRunner::job_ends`]).
    pub fn job_ends(&self) -> tokio::sync::watch::Receiver<u64> {
        self.inner.runner.job_ends()
    }

    fn overlay_progress(&self, row: &mut JobRow) {
        if let (JobStatus::Running, Some((progress, stage))) = (row.status, self.inner.runner.progress(&row.id)) {
            (row.progress, row.stage) = (progress, stage);
        }
    }

    /// A page of the jobs of `kind`, newest first, with their total count.
    pub fn list_jobs(&self, kind: JobKind, limit: usize, offset: usize) -> Result<(Vec<JobRow>, usize), AppError> {
        let (mut rows, total) = self.store().list_jobs(kind, limit, offset)?;
        rows.iter_mut().for_each(|row| self.overlay_progress(row));
        Ok((rows, total))
    }

    /// Deletes a finished job; refused while it is queued or running.
    pub fn delete_job(&self, kind: JobKind, id: &str) -> Result<(), AppError> {
        match self.store().delete_job(kind, id)? {
            Deleted::Gone => Ok(()),
            Deleted::NotFound => Err(not_found(kind.as_str(), id, "id")),
            Deleted::Unfinished => Err(AppError::Conflict {
                code: "job_not_finished",
                field: None,
                message: format!("{} {id:?} is still queued or running", kind.as_str()),
            }),
        }
    }
}

fn check_sizes(n_inputs: usize, n_outputs: usize, model: &TfMatrix) -> Result<(), AppError> {
    if (n_inputs, n_outputs) != (model.n_inputs(), model.n_outputs()) {
        return Err(AppError::invalid(
            "dimension_mismatch",
            "model.submodels",
            format!(
                "the model is {}×{} (outputs × inputs) but the dataset has {n_outputs} outputs and {n_inputs} inputs",
                model.n_outputs(),
                model.n_inputs(),
            ),
        ));
    }
    Ok(())
}

/// Checks the options, and that the data can carry the row fits: the identification part,
/// less the longest dead time of the model (in samples, lost to the lags), needs more samples
/// than a row has parameters (gain, time constant and dead time per input, plus an offset);
/// the held-out part needs at least one sample.
fn check_analysis_options(options: &AnalysisOptions, model: &TfMatrix, n_samples: usize) -> Result<(), AppError> {
    check_fractions(options)?;
    sample_budget(options, model, n_samples)
        .map_err(|message| AppError::invalid("too_few_samples", "dataset_id", message))
}

fn check_fractions(options: &AnalysisOptions) -> Result<(), AppError> {
    for (field, value) in
        [("identification_fraction", options.identification_fraction), ("family_alpha", options.family_alpha)]
    {
        if !(value > 0.0 && value < 1.0) {
            return Err(AppError::invalid(
                "invalid_value",
                field,
                format!("{field} must lie strictly between 0 and 1, got {value}"),
            ));
        }
    }
    Ok(())
}

/// Why `n_samples` cannot carry the row fits of `model`, if they cannot.
fn sample_budget(options: &AnalysisOptions, model: &TfMatrix, n_samples: usize) -> Result<(), String> {
    let identification = (n_samples as f64 * options.identification_fraction).round() as usize;
    let held_out = n_samples.saturating_sub(identification);
    let longest_delay = model.submodels().iter().flatten().map(|s| (s.delay() / model.ts()).ceil() as usize).max();
    let usable = identification.saturating_sub(longest_delay.unwrap_or(0));
    let parameters = 3 * model.n_inputs() + 1;
    if usable <= parameters || held_out == 0 {
        return Err(format!(
            "{n_samples} samples are too few for this model: estimation gets {identification} samples, {usable} after \
             the longest dead time, and needs more than {parameters}; {held_out} remain held out, at least 1 is needed"
        ));
    }
    Ok(())
}

/// The fewest samples an analysis of `model` with `options` can run on.
fn required_samples(options: &AnalysisOptions, model: &TfMatrix) -> Result<usize, AppError> {
    check_fractions(options)?;
    // The budget grows with the count (the held-out part too, since the fraction is below 1),
    // so the least count that passes is found by bisection: a dead time of 10^300 samples (a
    // delay of 1 at ts = 1e-300) costs some sixty checks, not a count to 10^300.
    let passes = |n| sample_budget(options, model, n).is_ok();
    if !passes(usize::MAX) {
        return Err(AppError::invalid(
            "too_few_samples",
            "model",
            "no record could carry this model: its longest dead time is more samples than a record can hold",
        ));
    }
    let (mut failing, mut passing) = (0, usize::MAX);
    while passing - failing > 1 {
        let middle = failing + (passing - failing) / 2;
        if passes(middle) { passing = middle } else { failing = middle }
    }
    Ok(passing)
}

fn request_text<T: serde::Serialize>(request: &T) -> String {
    serde_json::to_string(request).expect("request documents serialise")
}

/// A use case's refusal as the reason of a job that can no longer run.
fn job_failure(error: &AppError) -> JobFailure {
    let (code, field) = match error {
        AppError::Malformed { code, field, .. }
        | AppError::Invalid { code, field, .. }
        | AppError::Conflict { code, field, .. } => ((*code).to_string(), field.clone()),
        AppError::NotFound { what, field, .. } => (format!("{what}_not_found"), field.clone()),
        AppError::InsufficientStorage { .. } => ("insufficient_storage".into(), None),
        AppError::Busy { .. } | AppError::Internal(_) | AppError::DataDir(_) => {
            tracing::error!(%error, "a job cannot be run again");
            return JobFailure::new("internal_error", "the job cannot be run again (logged by the server)");
        }
    };
    JobFailure { code, message: error.to_string(), field }
}

fn new_job(kind: JobKind, request: String, dataset_id: Option<String>) -> JobRow {
    JobRow::queued(new_id(kind.id_prefix()), kind, request, dataset_id)
}

/// `field` is the request field or path parameter that named the missing item.
fn not_found(what: &'static str, id: &str, field: &str) -> AppError {
    AppError::NotFound { what, id: id.to_string(), field: Some(field.to_string()) }
}

/// An upload's own setting wins over the one saved with its plant.
fn given_or_saved<T>(given: Option<T>, saved: Option<T>) -> (Option<T>, SettingSource) {
    match (given, saved) {
        (Some(given), _) => (Some(given), SettingSource::Request),
        (None, Some(saved)) => (Some(saved), SettingSource::Plant),
        (None, None) => (None, SettingSource::Default),
    }
}
