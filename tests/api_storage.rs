//! The store's limits through the API: a full store (the size limit stands in for a full
//! disk: both are SQLite's `SQLITE_FULL`) refuses writes with 507 `insufficient_storage`,
//! `/healthz` says `degraded` and why, reads go on, and deleting frees room for new data and
//! shrinks the database file.

mod api_support;

use api_support::*;
use axum::body::Body;
use axum::http::{Method, StatusCode};

async fn delete(app: &TestApp, id: &str) -> StatusCode {
    app.call(Method::DELETE, &format!("/api/v1/datasets/{id}"), None, Body::empty()).await.status
}

#[tokio::test]
async fn a_full_store_answers_507_says_degraded_and_deleting_makes_room_again() {
    let limit: u64 = 2 << 20;
    let app = TestApp::with(|s| s.storage.max_bytes = Some(limit));
    let mut ids = Vec::new();
    let refused = loop {
        let reply = app.upload_csv(G11_GAIN_CSV).await;
        if reply.status != StatusCode::CREATED {
            break reply;
        }
        ids.push(reply.json()["id"].as_str().unwrap().to_string());
        assert!(ids.len() < 100, "a 2 MiB store took 100 datasets of 2000 samples");
    };
    let database = app.dir.path().join("mpmscope.sqlite3");
    let usage = app.get("/api/v1/storage").await.json();
    eprintln!("{} uploads fit in {limit} bytes, then: {}; usage {usage}", ids.len(), refused.text());
    assert_eq!(refused.status, StatusCode::INSUFFICIENT_STORAGE);
    let error = refused.json()["error"].clone();
    assert_eq!(error["code"], "insufficient_storage");
    assert!(error["message"].as_str().unwrap().contains("size limit"), "{error}");
    assert_eq!((&usage["datasets"], &usage["max_bytes"]), (&ids.len().into(), &limit.into()), "{usage}");
    let per_dataset = usage["dataset_bytes"].as_u64().unwrap() / ids.len() as u64;
    assert!(ids.len() as u64 >= limit / per_dataset - 2, "the limit, not something else, refused: {usage}");

    let health = app.get("/healthz").await.json();
    assert_eq!(health["status"], "degraded", "{health}");
    assert!(health["reason"].as_str().unwrap().contains("size limit"), "{health}");
    let first = app.get(&format!("/api/v1/datasets/{}/csv", ids[0])).await;
    assert_eq!(first.status, StatusCode::OK, "reads go on");

    // The pages in use: the file itself lags behind in the write-ahead log until a checkpoint.
    let full_file = usage["database_bytes"].as_u64().unwrap();
    assert_eq!(delete(&app, &ids.pop().unwrap()).await, StatusCode::NO_CONTENT);
    let health = app.get("/healthz").await.json();
    assert_eq!((&health["status"], health.get("reason")), (&"ok".into(), None), "{health}");
    assert_eq!(app.upload_csv(G11_GAIN_CSV).await.status, StatusCode::CREATED, "the freed room takes new data");

    for id in ids {
        assert_eq!(delete(&app, &id).await, StatusCode::NO_CONTENT);
    }
    let emptied_file = std::fs::metadata(&database).unwrap().len();
    let usage = app.get("/api/v1/storage").await.json();
    eprintln!("database: {full_file} bytes full, a file of {emptied_file} bytes after the deletes; usage {usage}");
    assert!(emptied_file * 4 < full_file, "deleting gave the pages back: {full_file} → {emptied_file} bytes");
    assert_eq!(usage["datasets"], 1, "{usage}");
}

#[tokio::test]
async fn retention_keeps_the_newest_datasets_within_the_byte_limit_and_a_deleted_dataset_takes_its_analyses() {
    let app = TestApp::with(|s| s.storage.retain_bytes = Some(500_000));
    let mut ids = Vec::new();
    for _ in 0..6 {
        let reply = app.upload_csv(G11_GAIN_CSV).await;
        assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
        ids.push(reply.json()["id"].as_str().unwrap().to_string());
    }
    let usage = app.get("/api/v1/storage").await.json();
    let per_dataset = usage["dataset_bytes"].as_u64().unwrap() / usage["datasets"].as_u64().unwrap();
    let kept = (500_000 / per_dataset) as usize;
    eprintln!("6 uploads of {per_dataset} bytes under a 500 000-byte limit keep {kept}: {usage}");
    assert_eq!((&usage["datasets"], &usage["retain_bytes"]), (&kept.into(), &500_000.into()), "{usage}");
    for (i, id) in ids.iter().enumerate() {
        let expected = if i < ids.len() - kept { StatusCode::NOT_FOUND } else { StatusCode::OK };
        assert_eq!(app.get(&format!("/api/v1/datasets/{id}")).await.status, expected, "dataset {i}, oldest first");
    }

    let newest = ids.last().unwrap();
    let analysis =
        app.post_json("/api/v1/analyses", &serde_json::json!({"dataset_id": newest, "model": "wood-berry"})).await;
    assert_eq!(analysis.status, StatusCode::ACCEPTED, "{}", analysis.text());
    let location = analysis.location();
    assert_eq!(app.finished(&location).await["status"], "succeeded");
    assert_eq!(delete(&app, newest).await, StatusCode::NO_CONTENT);
    let gone = app.get(&location).await;
    assert_eq!((gone.status, &gone.json()["error"]["code"]), (StatusCode::NOT_FOUND, &"analysis_not_found".into()));
}

async fn status_of(app: &TestApp, id: &str) -> StatusCode {
    app.get(&format!("/api/v1/datasets/{id}")).await.status
}

async fn upload(app: &TestApp) -> String {
    app.upload_csv(G11_GAIN_CSV).await.json()["id"].as_str().unwrap().to_string()
}

async fn pin(app: &TestApp, id: &str, method: Method) -> Reply {
    app.call(method, &format!("/api/v1/datasets/{id}/pin"), None, Body::empty()).await
}

#[tokio::test]
async fn byte_retention_keeps_pinned_datasets_and_evicts_the_oldest_unpinned_first() {
    let app = TestApp::with(|s| s.storage.retain_bytes = Some(500_000));
    let mut ids = Vec::new();
    for i in 0..4 {
        let reply = app.upload_csv(G11_GAIN_CSV).await;
        assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
        let id = reply.json()["id"].as_str().unwrap().to_string();
        assert_eq!(reply.json()["pinned"], false);
        if i < 2 {
            let pinned = pin(&app, &id, Method::PUT).await;
            assert_eq!((pinned.status, &pinned.json()["pinned"]), (StatusCode::OK, &true.into()), "{}", pinned.text());
        }
        ids.push(id);
    }
    let usage = app.get("/api/v1/storage").await.json();
    let per_dataset = usage["dataset_bytes"].as_u64().unwrap() / usage["datasets"].as_u64().unwrap();
    let kept = (500_000 / per_dataset) as usize;
    assert!((2..4).contains(&kept), "the test needs a limit between two and four datasets: {usage}");
    eprintln!("4 uploads of {per_dataset} bytes, the two oldest pinned, under 500 000 bytes: {usage}");
    assert_eq!(status_of(&app, &ids[0]).await, StatusCode::OK, "pinned, though the oldest");
    assert_eq!(status_of(&app, &ids[1]).await, StatusCode::OK, "pinned");
    assert_eq!(status_of(&app, &ids[2]).await, StatusCode::NOT_FOUND, "the oldest unpinned went first");
    let newest = if kept == 3 { StatusCode::OK } else { StatusCode::NOT_FOUND };
    assert_eq!(status_of(&app, &ids[3]).await, newest, "the newest stays while the limit allows");

    // Unpinned, the oldest is the first to go at the next write.
    let unpinned = pin(&app, &ids[0], Method::DELETE).await;
    assert_eq!((unpinned.status, &unpinned.json()["pinned"]), (StatusCode::OK, &false.into()), "{}", unpinned.text());
    assert_eq!(app.upload_csv(G11_GAIN_CSV).await.status, StatusCode::CREATED);
    assert_eq!(status_of(&app, &ids[0]).await, StatusCode::NOT_FOUND, "unpinned, the oldest went");
    assert_eq!(status_of(&app, &ids[1]).await, StatusCode::OK, "still pinned");
    let missing = pin(&app, "ds_nope", Method::PUT).await;
    assert_eq!((missing.status, &missing.json()["error"]["field"]), (StatusCode::NOT_FOUND, &"id".into()));
}

#[tokio::test]
async fn age_retention_keeps_a_pinned_dataset_with_its_analyses() {
    let age = std::time::Duration::from_secs(1);
    let app = TestApp::with(|s| s.storage.retain_for = Some(age));
    let pinned = upload(&app).await;
    assert_eq!(pin(&app, &pinned, Method::PUT).await.status, StatusCode::OK);
    let unpinned = upload(&app).await;
    let analysis =
        app.post_json("/api/v1/analyses", &serde_json::json!({"dataset_id": pinned, "model": "wood-berry"})).await;
    assert_eq!(analysis.status, StatusCode::ACCEPTED, "{}", analysis.text());
    let location = analysis.location();
    assert_eq!(app.finished(&location).await["status"], "succeeded");
    tokio::time::sleep(age + std::time::Duration::from_millis(100)).await;
    // Retention runs after each write: this upload finds both datasets and the analysis too old.
    upload(&app).await;
    assert_eq!(status_of(&app, &unpinned).await, StatusCode::NOT_FOUND);
    assert_eq!(status_of(&app, &pinned).await, StatusCode::OK);
    assert_eq!(app.get(&location).await.status, StatusCode::OK, "the pinned dataset's analysis stays");
}
