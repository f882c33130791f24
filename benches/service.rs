//! Speed of the service over loopback: `cargo bench --bench service`.
//!
//! Starts the real server (real numerics, SQLite in a temporary directory) on port 0 and
//! prints:
//! - the throughput of upload + analysis of 2000-sample 2×2 datasets (the paper's case), each
//!   client uploading the CSV, submitting the analysis against the nominal Wood-Berry model and
//!   polling until the report is stored, several clients at once;
//! - the median time to upload (parse and store) a 10^6-row CSV;
//! - the median time from the start of that upload to the analysis's report in the client's
//!   hands: upload, submit, poll until it succeeded, the report read;
//! - the median time from submitting a 10^6-sample simulation of the paper's case to its
//!   stored dataset, heard of as the dashboard hears of it (a read that waits for the end).
//!
//! The clients run on the same two cores as the server, so the throughput is that of the whole
//! exchange, not of the server alone. `-- throughput`, `-- upload`, `-- analysis` or
//! `-- simulation` runs one part (for profiling).

use mpmscope::api::{ServeSettings, Server};
use mpmscope::data::write_csv;
use mpmscope::plant::{Submodel, wood_berry};
use mpmscope::sim::{ClosedLoopSpec, run_closed_loop};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::time::{Duration, Instant};
mod support;

use support::median;

const PAPER_CSV: &str = include_str!("../tests/fixtures/paper_case_g11_gain.csv");

#[derive(serde::Deserialize)]
struct View {
    status: String,
    report: Option<Report>,
}

#[derive(serde::Deserialize)]
struct Report {
    flagged: Vec<String>,
}

struct Running {
    base: String,
    client: reqwest::Client,
}

impl Running {
    async fn upload(&self, csv: String) -> String {
        let response = self
            .client
            .post(format!("{}/api/v1/datasets", self.base))
            .header("content-type", "text/csv")
            .body(csv)
            .send()
            .await
            .expect("the server answers");
        assert_eq!(response.status(), reqwest::StatusCode::CREATED, "upload accepted");
        let body: Value = response.json().await.expect("JSON");
        body["id"].as_str().expect("a dataset id").to_string()
    }

    /// Submits a job to `path` (again after a 503) and returns where it can be read.
    async fn submit(&self, path: &str, request: &Value) -> String {
        loop {
            let response = self
                .client
                .post(format!("{}{path}", self.base))
                .json(request)
                .send()
                .await
                .expect("the server answers");
            if response.status() == reqwest::StatusCode::SERVICE_UNAVAILABLE {
                tokio::time::sleep(Duration::from_millis(5)).await;
                continue;
            }
            assert_eq!(response.status(), reqwest::StatusCode::ACCEPTED, "job accepted at {path}");
            return response.headers()["location"].to_str().expect("ASCII").to_string();
        }
    }

    /// The JSON at `path`.
    async fn read<T: serde::de::DeserializeOwned>(&self, path: &str) -> T {
        let response = self.client.get(format!("{}{path}", self.base)).send().await.expect("the server answers");
        response.json().await.expect("JSON")
    }

    /// Uploads, submits the analysis and waits for its report; reads
    /// the flagged submodels as a client would, without building a tree of the whole report.
    async fn upload_and_analyse(&self, csv: String) -> Vec<String> {
        let dataset_id = self.upload(csv).await;
        let request = json!({"dataset_id": dataset_id, "model": "wood-berry"});
        let location = self.submit("/api/v1/analyses", &request).await;
        loop {
            let view: View = self.read(&location).await;
            match (view.status.as_str(), view.report) {
                ("succeeded", Some(report)) => return report.flagged,
                ("failed", _) => panic!("analysis {location} failed"),
                _ => tokio::time::sleep(Duration::from_millis(2)).await,
            }
        }
    }

    /// Submits a simulation of the paper's case (G11's gain 30 % high in the model) and waits
    /// for its dataset with reads that wait for the end, as the dashboard does.
    async fn simulate(&self, samples: usize) {
        let request = json!({
            "plant": "wood-berry",
            "mismatches": [{"submodel": "G11", "gain": 0.7692}],
            "n_samples": samples,
            "seed": 7,
        });
        let location = self.submit("/api/v1/simulations", &request).await;
        loop {
            let job: Value = self.read(&format!("{location}?wait_ms=10000")).await;
            match job["status"].as_str() {
                Some("succeeded") => {
                    assert!(job["dataset_id"].is_string(), "a finished simulation names its dataset");
                    return;
                }
                Some("failed") => panic!("simulation {location} failed"),
                _ => {}
            }
        }
    }
}

/// A record of `samples` samples of the paper's case (G11's gain 20 % low in the model) from
/// the simulator, as CSV. A short record repeated would be periodic, which no plant's record
/// is, and the analysis takes far longer on one (an open problem, not the service's cost).
fn simulated_csv(samples: usize) -> String {
    let model = wood_berry();
    let Submodel::Fopdt(g11) = model.submodel(0, 0).clone() else { unreachable!("Wood-Berry's G11 is first order") };
    let plant = model.with_submodel(0, 0, Submodel::fopdt(g11.gain / 0.8, g11.tau, g11.delay)).expect("a valid plant");
    let spec = ClosedLoopSpec { plant, n_samples: samples, seed: 7, ..ClosedLoopSpec::for_model(model) };
    let run = run_closed_loop(&spec).expect("the paper's loop runs");
    let mut csv = Vec::new();
    write_csv(&run.dataset, &mut csv).expect("writing to memory succeeds");
    String::from_utf8(csv).expect("CSV is UTF-8")
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let settings = ServeSettings { port: 0, data_dir: dir.path().to_path_buf(), ..ServeSettings::default() };
    let server = Server::bind(settings).await.expect("the server binds");
    let address: SocketAddr = server.local_addr().expect("bound");
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(server.run_until(async move {
        let _ = stopped.await;
    }));
    let running = std::sync::Arc::new(Running { base: format!("http://{address}"), client: reqwest::Client::new() });

    let part = std::env::args().nth(1).filter(|a| a != "--bench");
    let runs = |name: &str| part.as_deref().is_none_or(|p| p == name);
    println!("service over loopback, 2 cores shared by server and clients:");
    if runs("throughput") {
        throughput(&running).await;
    }
    // One record for both: simulating 10^6 samples takes longer than a run it serves.
    let large = (runs("upload") || runs("analysis")).then(|| simulated_csv(1_000_000));
    if let Some(csv) = large.as_deref() {
        if runs("upload") {
            large_upload(&running, csv);
        }
        if runs("analysis") {
            large_analysis(&running, csv);
        }
    }
    if runs("simulation") {
        let whole = median(3, || block_on(running.simulate(1_000_000)));
        println!("  simulation of 10^6 samples to its stored dataset, median of 3: {:>7.3} s", whole.as_secs_f64());
    }
    stop.send(()).expect("the server is still running");
    task.await.expect("the server task ends").expect("the server stops cleanly");
}

async fn throughput(running: &std::sync::Arc<Running>) {
    // Warm up (first analysis builds caches, SQLite pages).
    running.upload_and_analyse(PAPER_CSV.to_string()).await;

    let (clients, per_client) = (8, 40);
    let started = Instant::now();
    let mut handles = Vec::new();
    for _ in 0..clients {
        let running = std::sync::Arc::clone(running);
        handles.push(tokio::spawn(async move {
            for _ in 0..per_client {
                let flagged = running.upload_and_analyse(PAPER_CSV.to_string()).await;
                assert_eq!(flagged, ["G11"], "the paper's mismatch found");
            }
        }));
    }
    for handle in handles {
        handle.await.expect("a client finishes");
    }
    let elapsed = started.elapsed();
    let total = clients * per_client;
    println!(
        "  upload + analysis, {total} of 2000 samples by {clients} clients: {:>7.1} per second ({:.1} s)",
        total as f64 / elapsed.as_secs_f64(),
        elapsed.as_secs_f64()
    );
}

/// Runs `request` to its end from this synchronous closure on the bench's runtime.
fn block_on<F: std::future::Future>(request: F) -> F::Output {
    let runtime = tokio::runtime::Handle::current();
    tokio::task::block_in_place(|| runtime.block_on(request))
}

fn large_upload(running: &std::sync::Arc<Running>, csv: &str) {
    let megabytes = csv.len() as f64 / 1e6;
    let upload = median(5, || {
        block_on(running.upload(csv.to_string()));
    });
    println!("  upload of a 10^6-row CSV ({megabytes:.0} MB), median of 5: {:>7.3} s", upload.as_secs_f64());
}

fn large_analysis(running: &std::sync::Arc<Running>, csv: &str) {
    let whole = median(3, || {
        block_on(running.upload_and_analyse(csv.to_string()));
    });
    println!("  upload + analysis + report of a 10^6-row CSV, median of 3: {:>7.3} s", whole.as_secs_f64());
}
