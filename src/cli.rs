//! The command line: `serve` (the default), `simulate` and `analyze`.
//!
//! `simulate` and `analyze` read the same JSON as the API (a model file is the API's model
//! document, a mismatch the API's mismatch) and go through the same wire types, so the command
//! line and the service cannot disagree about what a request means. Bad arguments give one line
//! on stderr that names the argument, and exit code 2.

use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::{Parser, Subcommand};

use crate::analysis::Method;
use crate::api::ServeSettings;
use crate::app::{AnalysisOptions, StoragePolicy, analysis_report};
use crate::data::{CsvLimits, CsvRows, MissingMarkers, TimeBase, csv_header, read_csv_from};
use crate::detect::DecorrelationFamily;
use crate::document::report::DEFAULT_METHOD;
use crate::document::{
    DisturbanceDto, DisturbanceSignalDto, DisturbanceStepDto, MismatchDto, ModelDto, ModelRef, NoiseDto,
    PaperOptionsDto, PreparationRequest, SimulationRequest, UnitsChoice,
};
use crate::plant::{TfMatrix, preset};
use crate::sim::{ClosedLoopSpec, LoopProgress, run_closed_loop_reporting};

/// The command line as parsed: a command, or the service's settings when none is given.
#[derive(Debug, Parser)]
#[command(
    name = "mpmscope",
    version,
    about = "Finds where an MPC's model is wrong, says why, repairs it and measures the gain."
)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    /// Settings of the service when no command is given.
    #[command(flatten)]
    pub serve: ServeArgs,
    /// The command, if one was given.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the service (the default when no command is given).
    Serve(ServeArgs),
    /// Simulate a plant under MPC and write the dataset CSV to stdout.
    Simulate(SimulateArgs),
    /// Analyse a dataset against a model and write the report JSON to stdout; when the file's
    /// own predictions (ym columns) do not come from the model, say so on stderr too.
    Analyze(AnalyzeArgs),
}

/// The service's settings.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "MPMSCOPE_HOST", default_value = "127.0.0.1")]
    pub host: String,
    /// Port to listen on.
    #[arg(long, env = "MPMSCOPE_PORT", default_value_t = 8080)]
    pub port: u16,
    /// Directory of the embedded database.
    #[arg(long, env = "MPMSCOPE_DATA", default_value = "./data")]
    pub data: PathBuf,
    /// When set, every write needs `Authorization: Bearer <token>`.
    #[arg(long, env = "MPMSCOPE_TOKEN")]
    pub token: Option<String>,
    /// Worker threads for jobs (default: the number of cores).
    #[arg(long, env = "MPMSCOPE_WORKERS")]
    pub workers: Option<usize>,
    /// Jobs that may wait for a worker before submissions get 503.
    #[arg(long, env = "MPMSCOPE_QUEUE")]
    pub queue: Option<usize>,
    /// Largest request body in bytes.
    #[arg(long, env = "MPMSCOPE_MAX_BODY")]
    pub max_body: Option<usize>,
    /// Most samples a dataset or simulation may have.
    #[arg(long, env = "MPMSCOPE_MAX_SAMPLES")]
    pub max_samples: Option<usize>,
    /// Most memory one simulation may need, in bytes, estimated before it is queued
    /// (default 1 GiB).
    #[arg(long, env = "MPMSCOPE_MAX_JOB_BYTES")]
    pub max_job_bytes: Option<usize>,
    /// Starts of one job that restarts may interrupt before it fails (default 3).
    #[arg(long, env = "MPMSCOPE_MAX_ATTEMPTS", value_parser = clap::value_parser!(u32).range(1..))]
    pub max_attempts: Option<u32>,
    /// Largest database in bytes; writes beyond get 507 insufficient_storage (default: none).
    #[arg(long, env = "MPMSCOPE_MAX_STORE_BYTES")]
    pub max_store_bytes: Option<u64>,
    /// Hours to keep datasets (with their analyses) and finished jobs (default: for ever).
    #[arg(long, env = "MPMSCOPE_RETAIN_HOURS", value_parser = clap::value_parser!(u64).range(1..))]
    pub retain_hours: Option<u64>,
    /// Bytes that datasets and jobs may hold before the oldest datasets are deleted with their
    /// analyses (default: no limit).
    #[arg(long, env = "MPMSCOPE_RETAIN_BYTES")]
    pub retain_bytes: Option<u64>,
    /// Host names the service answers to besides localhost, --host and IP addresses, and whose
    /// pages may call it, comma separated (`*`: any).
    #[arg(long, env = "MPMSCOPE_ALLOWED_HOSTS", value_delimiter = ',')]
    pub allowed_hosts: Vec<String>,
    /// Seconds a client has to send a request head, from connecting or from the end of the
    /// previous response (default 10).
    #[arg(long, env = "MPMSCOPE_HEADER_TIMEOUT", value_parser = parse_seconds)]
    pub header_timeout: Option<Duration>,
    /// Longest pause in seconds between two chunks of a request body (default 10).
    #[arg(long, env = "MPMSCOPE_BODY_TIMEOUT", value_parser = parse_seconds)]
    pub body_timeout: Option<Duration>,
    /// Seconds a whole request may take before it gets 408 (default 60).
    #[arg(long, env = "MPMSCOPE_REQUEST_TIMEOUT", value_parser = parse_seconds)]
    pub request_timeout: Option<Duration>,
    /// Connections open at once; beyond, 503 (default 512).
    #[arg(long, env = "MPMSCOPE_MAX_CONNECTIONS", value_parser = clap::value_parser!(u32).range(1..))]
    pub max_connections: Option<u32>,
    /// Longest request head in bytes, request line and header fields together, from 8 KiB to
    /// 1 MiB; beyond, 431 (414 while still in the request line). Each open connection may
    /// hold this much (default 65536).
    #[arg(long, env = "MPMSCOPE_MAX_HEAD_BYTES", value_parser = clap::value_parser!(u32).range(8192..=1_048_576))]
    pub max_head_bytes: Option<u32>,
}

/// A positive, finite number of seconds.
fn parse_seconds(text: &str) -> Result<Duration, String> {
    let seconds: f64 = text.trim().parse().map_err(|_| format!("{text:?} is not a number of seconds"))?;
    if !(seconds > 0.0 && seconds <= 86_400.0) {
        return Err(format!("{text:?} is not between 0 and 86400 seconds"));
    }
    Ok(Duration::from_secs_f64(seconds))
}

impl ServeArgs {
    /// The service's settings, the defaults where an argument was not given.
    pub fn settings(&self) -> ServeSettings {
        let defaults = ServeSettings::default();
        ServeSettings {
            host: self.host.clone(),
            port: self.port,
            data_dir: self.data.clone(),
            token: self.token.clone().filter(|t| !t.is_empty()),
            workers: self.workers.unwrap_or(defaults.workers),
            queue_capacity: self.queue.unwrap_or(defaults.queue_capacity),
            max_body_bytes: self.max_body.unwrap_or(defaults.max_body_bytes),
            max_samples: self.max_samples.unwrap_or(defaults.max_samples),
            max_job_bytes: self.max_job_bytes.unwrap_or(defaults.max_job_bytes),
            allowed_hosts: self.allowed_hosts.clone(),
            header_timeout: self.header_timeout.unwrap_or(defaults.header_timeout),
            body_timeout: self.body_timeout.unwrap_or(defaults.body_timeout),
            request_timeout: self.request_timeout.unwrap_or(defaults.request_timeout),
            max_connections: self.max_connections.map_or(defaults.max_connections, |n| n as usize),
            max_head_bytes: self.max_head_bytes.map_or(defaults.max_head_bytes, |n| n as usize),
            storage: StoragePolicy {
                max_attempts: self.max_attempts.unwrap_or(defaults.storage.max_attempts),
                max_bytes: self.max_store_bytes.or(defaults.storage.max_bytes),
                retain_for: self
                    .retain_hours
                    .map(|hours| Duration::from_secs(hours.saturating_mul(3600)))
                    .or(defaults.storage.retain_for),
                retain_bytes: self.retain_bytes.or(defaults.storage.retain_bytes),
            },
            ..defaults
        }
    }
}

/// What to simulate.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// The true plant: a preset name (`wood-berry`, `ogunnaike-ray`) or a model JSON file.
    #[arg(long, default_value = "wood-berry")]
    pub plant: String,
    /// The controller's model (a preset or a JSON file); the plant itself when absent.
    #[arg(long)]
    pub model: Option<String>,
    /// A mismatch of the plant relative to the model, e.g. `G11:gain=0.7692` or
    /// `G21:tau=1.5,delay=2`; repeat for several.
    #[arg(long = "mismatch", value_parser = parse_mismatch)]
    pub mismatches: Vec<MismatchDto>,
    /// Samples to simulate.
    #[arg(long, default_value_t = 2000)]
    pub samples: usize,
    /// Seed of the setpoints' and the noise's random numbers.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output noise σ per output, comma separated (default: the paper's for a 2×2).
    #[arg(long, value_delimiter = ',')]
    pub noise: Option<Vec<f64>>,
    /// Pole `a` of the noise's colouring filter `1/(1 − a z⁻¹)`, |a| < 1; the noise keeps its
    /// σ (default: white).
    #[arg(long)]
    pub colour: Option<f64>,
    /// An unmeasured load disturbance through the Wood-Berry feed paths (2×2 plants):
    /// `steps:300=0.05,900=-0.03` (sample=size, the steps add up), `random-walk:0.001` (σ of
    /// each increment) or `prbs:0.004:0.1` (band, level ±).
    #[arg(long, value_parser = parse_disturbance)]
    pub disturbance: Option<DisturbanceDto>,
}

/// What to analyse, and how.
#[derive(Debug, clap::Args)]
pub struct AnalyzeArgs {
    /// The dataset CSV (columns r1.., u1.., y1.., optional ym1.., k or t). The controller's own
    /// predictions ym1.. are compared with the model's prediction from u, never used in its
    /// place; the report's `controller_predictions` says whether they come from the model.
    #[arg(long)]
    pub data: PathBuf,
    /// The controller's model: a model JSON file or a preset name.
    #[arg(long)]
    pub model: String,
    /// Whose verdict becomes `flagged` and is diagnosed: `structured` (the default),
    /// `paper-arx` or `paper-fir`; the report shows all three.
    #[arg(long, default_value = DEFAULT_METHOD, value_parser = parse_method)]
    pub method: Method,
    /// What the data's values are: `auto` (decided from the data and the model's operating
    /// point), `absolute` or `deviation`.
    #[arg(long, default_value = "auto", value_parser = parse_units)]
    pub units: UnitsChoice,
    /// Put irregularly spaced samples on a regular grid instead of refusing them.
    #[arg(long)]
    pub resample: bool,
    /// Cell texts that mark a missing sample, comma separated, in place of the default
    /// historian markers (empty cells and NaN always do).
    #[arg(long, value_delimiter = ',')]
    pub missing: Option<Vec<String>>,
    /// ARX orders `na = nb` the paper's method sweeps, `FROM,TO` (default 1,12); from 1 up to
    /// 30. Its ARX and FIR runs are always reported, whichever method gives the verdict.
    #[arg(long, value_name = "FROM,TO", value_parser = parse_order_range)]
    pub arx_orders: Option<[usize; 2]>,
    /// FIR orders the paper's method sweeps, `FROM,TO` (default 1,30); from 1 up to 60.
    #[arg(long, value_name = "FROM,TO", value_parser = parse_order_range)]
    pub fir_orders: Option<[usize; 2]>,
    /// The paper's correlation covers lags −N to N (default 20); 1 to 200.
    #[arg(long, value_name = "N")]
    pub max_lag: Option<usize>,
    /// The paper's limit band ±k/√N, k in standard deviations of the correlation of two white
    /// series (default 3, the paper's); 1 to 10.
    #[arg(long, value_name = "K")]
    pub limit_sigmas: Option<f64>,
}

impl AnalyzeArgs {
    /// The paper's options as the API takes them (`AnalysisRequest.paper`), so that they are
    /// checked, and refused, in the same words.
    fn paper_options(&self) -> PaperOptionsDto {
        PaperOptionsDto {
            arx_orders: self.arx_orders,
            fir_orders: self.fir_orders,
            max_lag: self.max_lag,
            limit_sigmas: self.limit_sigmas,
        }
    }
}

/// `FROM,TO`: two orders; their bounds are checked with the API's.
fn parse_order_range(text: &str) -> Result<[usize; 2], String> {
    let order = |part: &str| part.trim().parse::<usize>().map_err(|_| format!("{part:?} is not an order"));
    match text.split(',').collect::<Vec<_>>()[..] {
        [from, to] => Ok([order(from)?, order(to)?]),
        _ => Err(format!("{text:?} is not like 1,12 (from,to)")),
    }
}

/// The command-line argument behind a `paper.*` request field.
fn paper_argument(field: &str) -> &'static str {
    match field {
        "paper.arx_orders" => "arx-orders",
        "paper.fir_orders" => "fir-orders",
        "paper.max_lag" => "max-lag",
        _ => "limit-sigmas",
    }
}

fn parse_units(text: &str) -> Result<UnitsChoice, String> {
    match text {
        "auto" => Ok(UnitsChoice::Auto),
        "absolute" => Ok(UnitsChoice::Absolute),
        "deviation" => Ok(UnitsChoice::Deviation),
        other => Err(format!("{other:?} is not one of auto, absolute, deviation")),
    }
}

/// A failure of a command, with the argument at fault when there is one.
#[derive(Debug)]
pub struct CliError {
    /// The argument at fault, without its `--`.
    pub argument: Option<&'static str>,
    /// What is wrong.
    pub message: String,
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.argument {
            Some(argument) => write!(f, "error: --{argument}: {}", self.message),
            None => write!(f, "error: {}", self.message),
        }
    }
}

impl CliError {
    fn at(argument: &'static str, message: impl Into<String>) -> Self {
        Self { argument: Some(argument), message: message.into() }
    }
}

fn parse_method(text: &str) -> Result<Method, String> {
    match text {
        "structured" => Ok(Method::Structured),
        "paper-arx" | "paper_arx" => Ok(Method::Paper(DecorrelationFamily::Arx)),
        "paper-fir" | "paper_fir" => Ok(Method::Paper(DecorrelationFamily::Fir)),
        other => Err(format!("{other:?} is not one of structured, paper-arx, paper-fir")),
    }
}

/// `G11:gain=0.7692[,tau=1.5][,delay=2]`.
fn parse_mismatch(text: &str) -> Result<MismatchDto, String> {
    let (submodel, changes) = text.split_once(':').ok_or_else(|| format!("{text:?} is not like G11:gain=0.7692"))?;
    let mut mismatch = MismatchDto { submodel: submodel.to_string(), gain: None, tau: None, delay: None };
    for change in changes.split(',') {
        let (key, value) = change.split_once('=').ok_or_else(|| format!("{change:?} is not like gain=0.7692"))?;
        let value: f64 = value.parse().map_err(|_| format!("{value:?} is not a number"))?;
        let slot = match key {
            "gain" => &mut mismatch.gain,
            "tau" => &mut mismatch.tau,
            "delay" => &mut mismatch.delay,
            other => return Err(format!("{other:?} is not one of gain, tau, delay")),
        };
        *slot = Some(value);
    }
    Ok(mismatch)
}

/// `steps:AT=SIZE[,AT=SIZE…]`, `random-walk:SIGMA` or `prbs:BAND:LEVEL`.
fn parse_disturbance(text: &str) -> Result<DisturbanceDto, String> {
    let (kind, rest) = text
        .split_once(':')
        .ok_or_else(|| format!("{text:?} is not like steps:300=0.05, random-walk:0.001 or prbs:0.004:0.1"))?;
    let number = |value: &str| value.parse::<f64>().map_err(|_| format!("{value:?} is not a number"));
    let signal = match kind {
        "steps" => {
            let steps = rest
                .split(',')
                .map(|step| {
                    let (at, size) =
                        step.split_once('=').ok_or_else(|| format!("{step:?} is not like 300=0.05 (sample=size)"))?;
                    let at = at.parse().map_err(|_| format!("{at:?} is not a sample index"))?;
                    Ok(DisturbanceStepDto { at, size: number(size)? })
                })
                .collect::<Result<_, String>>()?;
            DisturbanceSignalDto::Steps { steps }
        }
        "random-walk" => DisturbanceSignalDto::RandomWalk { sigma: number(rest)? },
        "prbs" => {
            let (band, level) =
                rest.split_once(':').ok_or_else(|| format!("{rest:?} is not like 0.004:0.1 (band:level)"))?;
            let level = number(level)?;
            DisturbanceSignalDto::Prbs { band: number(band)?, levels: [-level, level] }
        }
        other => return Err(format!("{other:?} is not one of steps, random-walk, prbs")),
    };
    Ok(DisturbanceDto { signal, path: None })
}

/// A preset name or a model JSON file (the API's model document).
fn load_model(source: &str, argument: &'static str) -> Result<TfMatrix, CliError> {
    if let Some(model) = preset(source) {
        return Ok(model);
    }
    let path = Path::new(source);
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::at(argument, format!("{source:?} is neither a preset nor a readable file ({e})")))?;
    let dto: ModelDto = serde_json::from_str(&text)
        .map_err(|e| CliError::at(argument, format!("{source}: not a model document: {e}")))?;
    dto.into_tf_matrix(argument).map_err(|e| CliError::at(argument, format!("{}: {}", e.field, e.message)))
}

/// `mpmscope simulate`: the dataset CSV of one closed-loop run.
pub fn simulate(args: &SimulateArgs, out: impl std::io::Write) -> Result<(), CliError> {
    write_while_simulating(&simulation_spec(args)?, out)
}

/// The closed loop `args` ask for.
fn simulation_spec(args: &SimulateArgs) -> Result<ClosedLoopSpec, CliError> {
    let plant = load_model(&args.plant, "plant")?;
    let model = match &args.model {
        Some(source) => load_model(source, "model")?,
        None => plant.clone(),
    };
    let mut spec = ClosedLoopSpec::for_model(model);
    spec.plant = plant.clone();
    // A colour alone colours the default noise.
    let noise = match (&args.noise, args.colour) {
        (None, None) => None,
        (sigma, colour) => Some(NoiseDto { sigma: sigma.clone().unwrap_or_else(|| spec.noise.sigma.clone()), colour }),
    };
    // The same request the API would take, so that it means the same; plant and model are
    // already loaded, and the request carries the plant as the model document it is.
    let request = SimulationRequest {
        plant: ModelRef::Model(ModelDto::from(&plant)),
        model: None,
        mismatches: args.mismatches.clone(),
        n_samples: Some(args.samples),
        seed: Some(args.seed),
        noise,
        disturbance: args.disturbance.clone(),
        setpoints: None,
        mpc: None,
        name: None,
    };
    request.apply_to(&mut spec).map_err(|e| CliError::at(cli_argument(&e.field), e.message))?;
    Ok(spec)
}

/// The closed loop's CSV, as `write_csv` would write its dataset, written while the loop runs:
/// each block of finished samples is formatted on the pool while the loop (one thread's work)
/// goes on, and the blocks are written in order: formatted after the loop, the numbers took
/// about a fifth of the command's time. The header goes out once the loop has started, so a
/// request the loop refuses writes nothing; samples finished before a failure during the loop
/// stay written, and the error names the sample.
fn write_while_simulating(spec: &ClosedLoopSpec, out: impl std::io::Write) -> Result<(), CliError> {
    let mut csv = RowsInOrder::new(out);
    let mut from = 0;
    let run = run_closed_loop_reporting(spec, &mut |progress: LoopProgress<'_>| {
        if progress.done == 0 {
            csv.write(Ok(csv_header(TimeBase::Index, progress.finished_columns(0).map(|(kind, _)| kind))));
        }
        if progress.done > from {
            csv.format(CsvRows {
                time_base: TimeBase::Index,
                time: (from..progress.done).map(|k| k as f64).collect(),
                columns: progress.finished_columns(from).map(|(_, values)| values.to_vec()).collect(),
            });
            from = progress.done;
        }
        csv.write_arrived();
    });
    let written = csv.finish();
    run.map_err(|e| CliError::at(cli_argument(&e.field()), e.to_string()))?;
    written.map_err(|e| CliError { argument: None, message: format!("writing the CSV: {e}") })
}

/// Blocks of CSV rows formatted on the pool and written in the order they were given; after a
/// failed write nothing more is formatted or written.
struct RowsInOrder<W: std::io::Write> {
    out: std::io::BufWriter<W>,
    written: std::io::Result<()>,
    /// One per block still to be written, in order.
    pending: std::collections::VecDeque<std::sync::mpsc::Receiver<std::io::Result<Vec<u8>>>>,
}

impl<W: std::io::Write> RowsInOrder<W> {
    fn new(out: W) -> Self {
        Self { out: std::io::BufWriter::with_capacity(1 << 16, out), written: Ok(()), pending: Default::default() }
    }

    fn format(&mut self, rows: CsvRows) {
        if self.written.is_err() {
            return;
        }
        let (sender, receiver) = std::sync::mpsc::channel();
        rayon::spawn(move || {
            // The receiver is only gone once the writer has given up.
            let _ = sender.send(rows.lines());
        });
        self.pending.push_back(receiver);
    }

    fn write(&mut self, text: std::io::Result<Vec<u8>>) {
        if self.written.is_ok() {
            self.written = text.and_then(|text| std::io::Write::write_all(&mut self.out, &text));
        }
    }

    /// Writes the leading blocks whose text has arrived.
    fn write_arrived(&mut self) {
        while let Some(text) = self.pending.front().and_then(|front| front.try_recv().ok()) {
            self.pending.pop_front();
            self.write(text);
        }
    }

    /// Waits for every block, writes it and flushes.
    fn finish(mut self) -> std::io::Result<()> {
        while let Some(front) = self.pending.pop_front() {
            let text = front.recv().unwrap_or_else(|_| Err(std::io::Error::other("a block of rows was not formatted")));
            self.write(text);
        }
        self.written.and_then(|()| std::io::Write::flush(&mut self.out))
    }
}

/// The command-line argument behind a request field.
fn cli_argument(field: &str) -> &'static str {
    if field == "noise.colour" {
        return "colour";
    }
    match field.split(['.', '[']).next().unwrap_or_default() {
        "disturbance" => "disturbance",
        "mismatches" => "mismatch",
        "n_samples" => "samples",
        "noise" => "noise",
        "seed" => "seed",
        "model" => "model",
        _ => "plant",
    }
}

/// `mpmscope analyze`: the analysis report JSON on `out`, by the same path as the service's
/// jobs; each output whose file predictions do not come from the model gets a line on `notes`,
/// since a person reading the terminal would not look for it in the JSON.
pub fn analyze_command(
    args: &AnalyzeArgs,
    out: impl std::io::Write,
    mut notes: impl std::io::Write,
) -> Result<(), CliError> {
    let model = load_model(&args.model, "model")?;
    let unreadable = |e: &dyn std::fmt::Display| CliError::at("data", format!("{}: {e}", args.data.display()));
    // Streamed: a large file costs the memory of its values, not of its text as well.
    let file = std::fs::File::open(&args.data).map_err(|e| unreadable(&e))?;
    let size = file.metadata().map_err(|e| unreadable(&e))?.len();
    let markers = args.missing.clone().map(MissingMarkers).unwrap_or_default();
    let dataset =
        read_csv_from(file, usize::try_from(size).unwrap_or(usize::MAX), None, &CsvLimits::default(), &markers)
            .map_err(|e| unreadable(&e))?;
    let preparation =
        PreparationRequest { units: Some(args.units), resample: Some(args.resample), ..Default::default() };
    let paper = args.paper_options().settings().map_err(|e| CliError::at(paper_argument(&e.field), e.message))?;
    let options = AnalysisOptions {
        method: args.method,
        preparation: preparation.settings(),
        paper,
        ..AnalysisOptions::default()
    };
    let report = analysis_report(dataset, &model, &options, None, &|_, _| {}).map_err(|e| {
        let argument = if e.field.as_deref().is_some_and(|f| f.starts_with("model")) { "model" } else { "data" };
        CliError::at(argument, e.message.clone())
    })?;
    // Standard output flushes at every line, and a pretty report has thousands of them.
    let mut out = std::io::BufWriter::new(out);
    serde_json::to_writer_pretty(&mut out, &report)
        .and_then(|()| std::io::Write::flush(&mut out).map_err(serde_json::Error::io))
        .map_err(|e| CliError { argument: None, message: format!("writing the report: {e}") })?;
    let disagreeing = report.controller_predictions.iter().flat_map(|p| &p.outputs).filter(|o| o.agrees == Some(false));
    for output in disagreeing {
        writeln!(notes, "note: {}", output.message)
            .map_err(|e| CliError { argument: None, message: format!("writing a note: {e}") })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::to_csv_string;
    use crate::sim::{PROGRESS_EVERY, run_closed_loop};

    /// The CSV written block by block while the loop runs is the finished dataset's CSV, byte
    /// for byte, for records shorter than a block, a whole number of blocks and a part more.
    #[test]
    fn the_csv_written_while_simulating_is_the_finished_datasets() {
        for (samples, extra) in [
            (40, &[][..]),
            (PROGRESS_EVERY, &["--mismatch", "G12:delay=+2"][..]),
            (3 * PROGRESS_EVERY + 17, &["--disturbance", "random-walk:0.001", "--colour", "0.8"][..]),
            (2500, &["--plant", "ogunnaike-ray", "--seed", "11"][..]),
        ] {
            let samples = samples.to_string();
            let line = [&["mpmscope", "simulate", "--samples", &samples][..], extra].concat();
            let Some(Command::Simulate(args)) = Cli::try_parse_from(line).expect("the arguments parse").command else {
                panic!("a simulate command")
            };
            let mut written = Vec::new();
            simulate(&args, &mut written).expect("the simulation runs");
            let spec = simulation_spec(&args).expect("the same request");
            let dataset = run_closed_loop(&spec).expect("the same loop").dataset;
            assert_eq!(
                String::from_utf8(written).expect("ASCII"),
                to_csv_string(&dataset),
                "{samples} samples {extra:?}"
            );
        }
    }
}
