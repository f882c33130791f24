//! The README's curl walk-through, run as it stands (bash, curl and python3) against a fresh
//! server on a free port.

use std::net::TcpListener;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Server(Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    // Bound and released at once: the server binds it a moment later.
    TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).expect("a free port")
}

fn walkthrough() -> String {
    let readme = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let start = readme.find("<!-- walkthrough -->").expect("README marks the walk-through");
    let end = readme.find("<!-- /walkthrough -->").expect("README closes the walk-through");
    let block = &readme[start..end];
    let body_start = block.find("```sh\n").expect("a sh block") + "```sh\n".len();
    let body_end = block.rfind("```").expect("the block closes");
    block[body_start..body_end].to_string()
}

#[test]
fn the_readme_walkthrough_finds_g11_and_its_gain() {
    let dir = std::env::temp_dir().join(format!("mpmscope-readme-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let port = free_port();
    let binary = Path::new(env!("CARGO_BIN_EXE_mpmscope"));
    let _server = Server(
        Command::new(binary)
            .args(["serve", "--port", &port.to_string(), "--data"])
            .arg(dir.join("data"))
            .stderr(Stdio::null())
            .spawn()
            .expect("the server starts"),
    );
    let base = format!("http://127.0.0.1:{port}");
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(Instant::now() < deadline, "the server did not come up");
        std::thread::sleep(Duration::from_millis(50));
    }
    let path = format!("{}:{}", binary.parent().unwrap().display(), std::env::var("PATH").unwrap_or_default());
    let out = Command::new("bash")
        .args(["-euo", "pipefail", "-c", &walkthrough()])
        .current_dir(&dir)
        .env("BASE", &base)
        .env("PATH", path)
        .output()
        .expect("bash runs");
    std::fs::remove_dir_all(&dir).ok();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "stdout: {stdout}\nstderr: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("flagged: G11\n"), "{stdout}");
    let gain_line = stdout.lines().find(|l| l.starts_with("G11 cause: gain estimated gain:")).expect("{stdout}");
    let gain: f64 = gain_line.rsplit(' ').next().unwrap().parse().unwrap();
    assert!((gain / (12.8 * 0.7692) - 1.0).abs() < 0.05, "{gain_line}");
}
