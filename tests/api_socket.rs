//! The service over a real socket (port 0): uploads and downloads, jobs, a restart on the same
//! data directory, a shutdown while a job runs, and 50 simultaneous analyses.
//!
//! Killing the process (SIGKILL) while a job runs needs the binary: `api_kill_restart`. The
//! store's side of it (jobs left running are queued again on the next open, up to a number
//! of attempts) is tested in `app::store`.

mod api_support;

use api_support::socket::*;
use api_support::*;
use mpmscope::api::Server;
use mpmscope::data::{CsvLimits, read_csv};
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::sync::Arc;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn csv_uploaded_over_a_socket_comes_back_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |_| {}).await;
    let (status, health) = server.get_json("/healthz").await;
    assert_eq!((status, health["status"].as_str()), (StatusCode::OK, Some("ok")));

    let meta = server.upload(FIXTURE_CSV).await;
    assert_eq!(meta["n_samples"], 2000);
    let csv = server.get_text(&format!("/api/v1/datasets/{}/csv", meta["id"].as_str().unwrap())).await;
    let original = read_csv(FIXTURE_CSV.as_bytes(), None, &CsvLimits::default()).unwrap();
    assert_eq!(read_csv(csv.as_bytes(), None, &CsvLimits::default()).unwrap(), original);

    let form = reqwest::multipart::Form::new()
        .part("file", reqwest::multipart::Part::bytes(FIXTURE_CSV.as_bytes().to_vec()).file_name("baseline.csv"));
    let response = server
        .client
        .post(server.url("/api/v1/datasets"))
        .header(FORM_HEADER.0, FORM_HEADER.1)
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::CREATED);
    let second: Value = response.json().await.unwrap();
    assert_ne!(second["id"], meta["id"]);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_simulation_and_an_analysis_run_over_a_socket() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |_| {}).await;
    let request = json!({"plant": "wood-berry", "mismatches": [{"submodel": "G11", "gain": 0.7692}], "n_samples": 400});
    let (status, location, accepted) = server.post("/api/v1/simulations", &request).await;
    assert_eq!(status, StatusCode::ACCEPTED, "{accepted}");
    let simulation = server.finished(&location.unwrap()).await;
    assert_eq!(simulation["status"], "succeeded", "{simulation}");
    let dataset_id = simulation["dataset_id"].as_str().unwrap();

    let (status, location, _) =
        server.post("/api/v1/analyses", &json!({"dataset_id": dataset_id, "model": "wood-berry"})).await;
    assert_eq!(status, StatusCode::ACCEPTED);
    let analysis = server.finished(&location.unwrap()).await;
    assert_eq!(analysis["status"], "succeeded", "{analysis}");
    assert_eq!(analysis["report"]["n_samples"], 400);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_on_the_same_data_directory_loses_nothing_acknowledged() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |_| {}).await;
    let meta = server.upload(FIXTURE_CSV).await;
    let dataset_id = meta["id"].as_str().unwrap().to_string();
    let (_, location, _) =
        server.post("/api/v1/analyses", &json!({"dataset_id": dataset_id, "model": "wood-berry"})).await;
    let location = location.unwrap();
    let analysis = server.finished(&location).await;
    assert_eq!(analysis["status"], "succeeded");
    let csv = server.get_text(&format!("/api/v1/datasets/{dataset_id}/csv")).await;
    server.stop().await;

    let server = start(dir.path(), |_| {}).await;
    assert_eq!(server.get_json(&format!("/api/v1/datasets/{dataset_id}")).await.1, meta);
    assert_eq!(server.get_text(&format!("/api/v1/datasets/{dataset_id}/csv")).await, csv);
    assert_eq!(server.get_json(&location).await.1, analysis);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_still_running_at_shutdown_is_queued_again_and_runs_after_the_restart() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path(), |s| s.shutdown_grace = Duration::from_millis(100)).await;
    let rows: String = (0..200).map(|k| format!("1,{},{}\n", k % 7, k % 5)).collect();
    let dataset_id = server.upload(&format!("r1,u1,y1\n{rows}")).await["id"].as_str().unwrap().to_string();
    let held =
        json!({"dataset_id": dataset_id, "model": {"ts": 1, "inputs": [HOLD_INPUT], "submodels": [[{"gain": 1}]]}});
    let (_, location, _) = server.post("/api/v1/analyses", &held).await;
    let location = location.unwrap();
    while server.get_json(&location).await.1["status"] != "running" {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    server.stop().await;

    // The abandoned worker thread still owns the store (a process would have ended): let it
    // end, then the directory is free for the next server.
    release_held();
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let server = loop {
        match Server::bind_with_engine(settings_for(dir.path()), Arc::new(TestEngine)).await {
            Ok(server) => break serve(server),
            Err(e) => assert!(std::time::Instant::now() < deadline, "the directory stays locked: {e}"),
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    let job = loop {
        let (_, job) = server.get_json(&location).await;
        if job["status"].as_str().is_some_and(|s| s != "queued" && s != "running") {
            break job;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    assert_eq!((&job["status"], &job["attempts"]), (&"succeeded".into(), &2.into()), "{job}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifty_simultaneous_analyses_each_succeed_or_get_503_and_none_is_lost_or_duplicated() {
    let dir = tempfile::tempdir().unwrap();
    let server = Arc::new(start(dir.path(), |s| s.queue_capacity = 8).await);
    let dataset_id = server.upload(FIXTURE_CSV).await["id"].as_str().unwrap().to_string();
    let tasks: Vec<_> = (0..50)
        .map(|_| {
            let server = Arc::clone(&server);
            let body = json!({"dataset_id": dataset_id, "model": "wood-berry"});
            tokio::spawn(async move { server.post("/api/v1/analyses", &body).await })
        })
        .collect();
    let mut accepted = Vec::new();
    for task in tasks {
        let (status, location, body) = task.await.unwrap();
        match status {
            StatusCode::ACCEPTED => accepted.push((body["id"].as_str().unwrap().to_string(), location.unwrap())),
            StatusCode::SERVICE_UNAVAILABLE => assert_eq!(body["error"]["code"], "busy"),
            other => panic!("unexpected {other}: {body}"),
        }
    }
    assert!(!accepted.is_empty());
    let mut ids: Vec<&String> = accepted.iter().map(|(id, _)| id).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), accepted.len(), "every accepted job has its own id");
    for (_, location) in &accepted {
        assert_eq!(server.finished(location).await["status"], "succeeded");
    }
    let (_, listed) = server.get_json("/api/v1/analyses?limit=1000").await;
    assert_eq!(listed["total"].as_u64(), Some(accepted.len() as u64), "only the accepted jobs are stored");
    let mut listed_ids: Vec<String> =
        listed["items"].as_array().unwrap().iter().map(|j| j["id"].as_str().unwrap().to_string()).collect();
    listed_ids.sort();
    assert_eq!(listed_ids.iter().collect::<Vec<_>>(), ids);
    Arc::try_unwrap(server).ok().expect("every task has ended").stop().await;
}
