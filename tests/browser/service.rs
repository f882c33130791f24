//! The service as a browser drives it: the release or test binary started on a free port with
//! a fresh data directory, stopped when dropped. Shared by the browser test and the dashboard
//! bench, which include this file.

use std::fs::File;
use std::io::Read;
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::thread::sleep;
use std::time::{Duration, Instant};

/// How long the service may take to open its store and listen; a guard against hanging, not
/// a measurement.
const START_DEADLINE: Duration = Duration::from_secs(60);
/// Another process may take the probed port before the service binds it.
const START_ATTEMPTS: usize = 3;

pub struct Service {
    child: Child,
    pub base: String,
    log: PathBuf,
    _data: tempfile::TempDir,
}

impl Drop for Service {
    fn drop(&mut self) {
        // The child is ours; it may already have exited, in which case kill fails harmlessly.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Service {
    pub fn log_text(&self) -> String {
        let mut text = String::new();
        if let Ok(mut file) = File::open(&self.log) {
            let _ = file.read_to_string(&mut text);
        }
        text
    }
}

fn free_port() -> u16 {
    let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).expect("the loopback interface accepts a listener");
    listener.local_addr().expect("a bound listener has an address").port()
}

/// Starts `mpmscope serve` and waits until it accepts connections, or says why it could not.
pub fn start_service() -> Service {
    let mut last_log = String::new();
    for _ in 0..START_ATTEMPTS {
        let data = tempfile::tempdir().expect("a temporary directory can be made");
        let log = data.path().join("service.log");
        let port = free_port();
        let output = File::create(&log).expect("the log file can be created in the temporary directory");
        let child = Command::new(env!("CARGO_BIN_EXE_mpmscope"))
            .args(["serve", "--host", "127.0.0.1", "--port", &port.to_string(), "--data"])
            .arg(data.path().join("store"))
            .stdin(Stdio::null())
            .stdout(output.try_clone().expect("the log file handle can be duplicated"))
            .stderr(output)
            .spawn()
            .expect("the mpmscope binary starts");
        let mut service = Service { child, base: format!("http://127.0.0.1:{port}"), log, _data: data };
        let address = SocketAddr::from((Ipv4Addr::LOCALHOST, port));
        let started = Instant::now();
        while started.elapsed() < START_DEADLINE {
            if TcpStream::connect_timeout(&address, Duration::from_millis(500)).is_ok() {
                return service;
            }
            if service.child.try_wait().expect("the child's status can be read").is_some() {
                break;
            }
            sleep(Duration::from_millis(100));
        }
        last_log = service.log_text();
    }
    panic!("the service did not start in {START_ATTEMPTS} attempts; its last log:\n{last_log}");
}

pub fn browser_dir() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/browser"))
}
