//! The service's life on one data directory across processes: killed (SIGKILL) while a job
//! runs, it runs the job again after a restart, a bounded number of times, then fails it with
//! the reason, and a retry runs it once more; jobs that never started run after the restart;
//! everything acknowledged reads back unchanged; and a second server on the same directory
//! names the owner and exits with code 2 without touching the owner's jobs.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

struct Server {
    child: Child,
    base: String,
}

fn serve_command(data: &Path, port: u16, env: &[(&str, &str)]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_mpmscope"));
    command.args(["serve", "--port", &port.to_string(), "--data"]).arg(data).envs(env.iter().copied());
    command
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).unwrap().port()
}

impl Server {
    fn start(data: &Path, env: &[(&str, &str)]) -> Self {
        let port = free_port();
        let child = serve_command(data, port, env).stderr(Stdio::null()).spawn().expect("the server starts");
        let deadline = Instant::now() + Duration::from_secs(20);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(Instant::now() < deadline, "the server did not come up");
            std::thread::sleep(Duration::from_millis(50));
        }
        Self { child, base: format!("http://127.0.0.1:{port}") }
    }

    fn kill(mut self) {
        // SIGKILL: no shutdown hook runs, as when the machine loses the process.
        self.child.kill().expect("the server can be killed");
        self.child.wait().expect("the killed server is reaped");
    }

    fn get(&self, path: &str) -> Value {
        json(&curl(&[&format!("{}{path}", self.base)]))
    }

    /// Status code and body of a POST.
    fn post(&self, path: &str, content_type: &str, body: &str) -> (u16, Value) {
        let out = curl(&[
            "-X",
            "POST",
            &format!("{}{path}", self.base),
            "-H",
            &format!("Content-Type: {content_type}"),
            "--data-binary",
            body,
            "-w",
            "\n%{http_code}",
        ]);
        let (body, status) = out.rsplit_once('\n').expect("curl wrote the status last");
        (status.parse().unwrap(), json(body))
    }

    fn upload(&self, csv: &Path) -> String {
        let (status, dataset) = self.post("/api/v1/datasets", "text/csv", &format!("@{}", csv.display()));
        assert_eq!(status, 201, "{dataset}");
        dataset["id"].as_str().unwrap().to_string()
    }

    fn analyse(&self, dataset_id: &str) -> String {
        let body = format!(r#"{{"dataset_id":"{dataset_id}","model":"wood-berry"}}"#);
        let (status, analysis) = self.post("/api/v1/analyses", "application/json", &body);
        assert_eq!(status, 202, "{analysis}");
        analysis["id"].as_str().unwrap().to_string()
    }

    /// Polls the analysis until `done` holds of it.
    fn wait_for(&self, id: &str, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            let job = self.get(&format!("/api/v1/analyses/{id}"));
            if done(&job) {
                return job;
            }
            assert!(Instant::now() < deadline, "analysis {id} should be {what}: {job}");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

fn curl(args: &[&str]) -> String {
    let out = Command::new("curl").arg("-sS").args(args).output().expect("curl runs");
    assert!(out.status.success(), "curl {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn json(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// A closed-loop dataset of `samples` samples as a CSV file in `dir`; 300 000 make an
/// analysis that is still running when the kill comes.
fn simulate(dir: &Path, samples: usize) -> PathBuf {
    let sim = Command::new(env!("CARGO_BIN_EXE_mpmscope"))
        .args(["simulate", "--samples", &samples.to_string(), "--mismatch", "G11:gain=0.8"])
        .output()
        .unwrap();
    assert!(sim.status.success());
    let path = dir.join(format!("{samples}.csv"));
    std::fs::write(&path, &sim.stdout).unwrap();
    path
}

fn is(status: &str) -> impl Fn(&Value) -> bool + '_ {
    move |job| job["status"] == status
}

#[test]
fn interrupted_jobs_run_again_after_a_restart_up_to_the_attempt_limit_and_a_retry_runs_them_once_more() {
    let dir = tempfile::tempdir().unwrap();
    let (long_csv, short_csv) = (simulate(dir.path(), 300_000), simulate(dir.path(), 2000));
    let data = dir.path().join("data");
    // One worker: the short analysis waits behind the long one, so the kill finds one job
    // running and one that never started.
    let env = [("MPMSCOPE_WORKERS", "1"), ("MPMSCOPE_MAX_ATTEMPTS", "2")];
    let server = Server::start(&data, &env);
    let (long_id, short_id) = (server.upload(&long_csv), server.upload(&short_csv));
    let before = curl(&[&format!("{}/api/v1/datasets/{long_id}/csv", server.base)]);
    let long = server.analyse(&long_id);
    let short = server.analyse(&short_id);
    let first = server.wait_for(&long, "running", is("running"));
    assert_eq!(first["attempts"], 1, "{first}");
    assert_eq!(server.get(&format!("/api/v1/analyses/{short}"))["status"], "queued");
    server.kill();

    let started = Instant::now();
    let server = Server::start(&data, &env);
    let second = server.wait_for(&long, "running its second attempt", |job| job["attempts"] == 2);
    eprintln!("restart 1: the long analysis runs attempt 2 {:?} after the restart began", started.elapsed());
    assert_eq!(second["status"], "running", "{second}");
    assert_eq!(server.get(&format!("/api/v1/analyses/{short}"))["status"], "queued", "still waiting, not failed");
    server.kill();

    let server = Server::start(&data, &env);
    let failed = server.get(&format!("/api/v1/analyses/{long}"));
    assert_eq!((&failed["status"], &failed["attempts"]), (&"failed".into(), &2.into()), "{failed}");
    let reason = failed["error"]["message"].as_str().unwrap();
    assert!(reason.contains("restart") && reason.contains("2 attempts"), "{reason}");
    let started = Instant::now();
    let done = server.wait_for(&short, "succeeded", is("succeeded"));
    eprintln!("restart 2: the analysis queued before both kills succeeded {:?} after the restart", started.elapsed());
    assert_eq!(done["report"]["flagged"], serde_json::json!(["G11"]), "{done}");

    let (status, body) = server.post(&format!("/api/v1/analyses/{short}/retry"), "application/json", "");
    assert_eq!((status, &body["error"]["code"]), (409, &"job_not_failed".into()), "{body}");
    let (status, body) = server.post("/api/v1/analyses/an_0000000000000000/retry", "application/json", "");
    assert_eq!((status, &body["error"]["code"]), (404, &"analysis_not_found".into()), "{body}");
    let (status, body) = server.post(&format!("/api/v1/analyses/{long}/retry"), "application/json", "");
    assert_eq!((status, &body["id"], &body["status"]), (202, &long.as_str().into(), &"queued".into()), "{body}");
    let started = Instant::now();
    let retried = server.wait_for(&long, "succeeded", is("succeeded"));
    eprintln!("retry: the long analysis succeeded {:?} after the retry", started.elapsed());
    assert_eq!((&retried["attempts"], &retried["error"]), (&1.into(), &Value::Null), "{retried}");
    assert_eq!(before, curl(&[&format!("{}/api/v1/datasets/{long_id}/csv", server.base)]), "the data are intact");
    server.kill();
}

#[test]
fn a_second_server_on_the_same_data_directory_names_the_owner_exits_2_and_leaves_its_jobs_alone() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let owner = Server::start(&data, &[]);
    let dataset = owner.upload(&simulate(dir.path(), 300_000));
    let analysis = owner.analyse(&dataset);
    owner.wait_for(&analysis, "running", is("running"));

    let started = Instant::now();
    let second = serve_command(&data, free_port(), &[]).output().expect("the second server runs");
    let stderr = String::from_utf8_lossy(&second.stderr);
    eprintln!("the second server exited after {:?}: {}", started.elapsed(), stderr.trim());
    assert_eq!(second.status.code(), Some(2), "{stderr}");
    let message = stderr.lines().last().unwrap_or_default();
    assert!(message.contains("in use") && message.contains(&format!("process {}", owner.child.id())), "{stderr}");

    let job = owner.get(&format!("/api/v1/analyses/{analysis}"));
    assert_ne!(job["status"], "failed", "{job}");
    owner.wait_for(&analysis, "succeeded", is("succeeded"));
    owner.kill();
}

#[test]
fn a_data_directory_that_cannot_be_made_stops_the_server_with_a_message_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let blocker = dir.path().join("a-file");
    std::fs::write(&blocker, "not a directory").unwrap();
    let data = blocker.join("data");
    let out = serve_command(&data, free_port(), &[]).output().expect("the server runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    let message = stderr.lines().last().unwrap_or_default();
    assert!(
        message.contains("cannot create the data directory") && message.contains(&*data.to_string_lossy()),
        "{stderr}"
    );
}
