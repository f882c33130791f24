//! A server on a real socket (port 0) for the test binaries that need one.

use super::{TestEngine, settings_for};
use mpmscope::api::{ServeSettings, Server};
use reqwest::StatusCode;
use serde_json::Value;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::oneshot;

pub struct Running {
    pub address: SocketAddr,
    pub base: String,
    stop: oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<(), mpmscope::api::ServeError>>,
    pub client: reqwest::Client,
}

pub async fn start(dir: &Path, adjust: impl FnOnce(&mut ServeSettings)) -> Running {
    let mut settings = settings_for(dir);
    adjust(&mut settings);
    serve(Server::bind_with_engine(settings, Arc::new(TestEngine)).await.expect("the server binds"))
}

/// Runs a bound server until [`Running::stop`].
pub fn serve(server: Server) -> Running {
    let address: SocketAddr = server.local_addr().unwrap();
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(server.run_until(async move {
        let _ = stopped.await;
    }));
    Running { address, base: format!("http://{address}"), stop, task, client: reqwest::Client::new() }
}

impl Running {
    pub async fn stop(self) {
        self.stop.send(()).expect("the server is still running");
        self.task.await.expect("the server task ends").expect("the server stops cleanly");
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn get_json(&self, path: &str) -> (StatusCode, Value) {
        let response = self.client.get(self.url(path)).send().await.unwrap();
        (response.status(), response.json().await.unwrap())
    }

    pub async fn get_text(&self, path: &str) -> String {
        let response = self.client.get(self.url(path)).send().await.unwrap();
        assert_eq!(response.status(), StatusCode::OK);
        response.text().await.unwrap()
    }

    pub async fn upload(&self, csv: &str) -> Value {
        let response = self
            .client
            .post(self.url("/api/v1/datasets"))
            .header("content-type", "text/csv")
            .body(csv.to_string())
            .send()
            .await
            .unwrap();
        assert_eq!(response.status(), StatusCode::CREATED);
        response.json().await.unwrap()
    }

    pub async fn post(&self, path: &str, body: &Value) -> (StatusCode, Option<String>, Value) {
        let response = self.client.post(self.url(path)).json(body).send().await.unwrap();
        let location = response.headers().get("location").map(|v| v.to_str().unwrap().to_string());
        (response.status(), location, response.json().await.unwrap())
    }

    pub async fn finished(&self, location: &str) -> Value {
        for _ in 0..6000 {
            let (status, job) = self.get_json(location).await;
            assert_eq!(status, StatusCode::OK);
            if job["status"] == "succeeded" || job["status"] == "failed" {
                return job;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        panic!("job {location} did not finish within a minute");
    }
}
