//! The service killed (SIGKILL) while a job runs: after a restart on the same data directory
//! the job is marked failed with a reason, never left running, and everything acknowledged
//! before the kill reads back unchanged.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

struct Server {
    child: Child,
    base: String,
}

impl Server {
    fn start(data: &Path) -> Self {
        let port = std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).unwrap().port();
        let child = Command::new(env!("CARGO_BIN_EXE_mpmscope"))
            .args(["serve", "--port", &port.to_string(), "--data"])
            .arg(data)
            .stderr(Stdio::null())
            .spawn()
            .expect("the server starts");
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
}

fn curl(args: &[&str]) -> String {
    let out = Command::new("curl").arg("-sS").args(args).output().expect("curl runs");
    assert!(out.status.success(), "curl {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn json(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

#[test]
fn a_job_running_when_the_server_is_killed_is_failed_after_restart_and_stored_data_are_intact() {
    let dir = std::env::temp_dir().join(format!("mpmscope-kill-{}", std::process::id()));
    let data = dir.join("data");
    std::fs::create_dir_all(&dir).unwrap();
    // A long dataset makes an analysis that is still running when the kill comes.
    let csv_path = dir.join("long.csv");
    let sim = Command::new(env!("CARGO_BIN_EXE_mpmscope"))
        .args(["simulate", "--samples", "300000", "--mismatch", "G11:gain=0.8"])
        .output()
        .unwrap();
    assert!(sim.status.success());
    std::fs::write(&csv_path, &sim.stdout).unwrap();

    let server = Server::start(&data);
    let upload = json(&curl(&[
        "-X",
        "POST",
        &format!("{}/api/v1/datasets", server.base),
        "-H",
        "Content-Type: text/csv",
        "--data-binary",
        &format!("@{}", csv_path.display()),
    ]));
    let dataset_id = upload["id"].as_str().unwrap().to_string();
    let before = curl(&[&format!("{}/api/v1/datasets/{dataset_id}/csv", server.base)]);
    let body = format!(r#"{{"dataset_id":"{dataset_id}","model":"wood-berry"}}"#);
    let analysis = json(&curl(&[
        "-X",
        "POST",
        &format!("{}/api/v1/analyses", server.base),
        "-H",
        "Content-Type: application/json",
        "-d",
        &body,
    ]));
    let analysis_id = analysis["id"].as_str().unwrap().to_string();
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let status = json(&curl(&[&format!("{}/api/v1/analyses/{analysis_id}", server.base)]))["status"].clone();
        if status == "running" {
            break;
        }
        assert!(status == "queued" && Instant::now() < deadline, "the analysis should be running, is {status}");
        std::thread::sleep(Duration::from_millis(20));
    }
    server.kill();

    let server = Server::start(&data);
    let job = json(&curl(&[&format!("{}/api/v1/analyses/{analysis_id}", server.base)]));
    assert_eq!(job["status"], "failed", "{job}");
    assert!(job["error"]["message"].as_str().unwrap().contains("restart"), "{job}");
    let after = curl(&[&format!("{}/api/v1/datasets/{dataset_id}/csv", server.base)]);
    assert_eq!(before, after, "the acknowledged dataset reads back unchanged");
    server.kill();
    std::fs::remove_dir_all(&dir).ok();
}
