//! The HTTP contract, in process: every call of DESIGN.md's contract table and the rest of the
//! API, through the router built by `api::app` with `oneshot` (no socket).

mod api_support;
mod common;

use api_support::*;
use axum::body::Body;
use axum::http::{Method, StatusCode};
use common::csv_residual;
use mpmscope::app::Numerics;
use mpmscope::data::{CsvLimits, MissingMarkers, read_csv};
use serde_json::json;
use std::sync::Arc;

fn fixture() -> mpmscope::data::Dataset {
    read_csv(FIXTURE_CSV.as_bytes(), None, &CsvLimits::default()).unwrap()
}

#[tokio::test]
async fn healthz_reports_ok_with_the_version() {
    let app = TestApp::new();
    let reply = app.get("/healthz").await;
    assert_eq!(reply.status, StatusCode::OK);
    let body = reply.json();
    assert_eq!(body["status"], "ok");
    assert_eq!(body["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(body["workers"], 2);
}

#[tokio::test]
async fn openapi_json_is_an_openapi_3_1_document_of_the_contract() {
    let app = TestApp::new();
    let reply = app.get("/openapi.json").await;
    assert_eq!(reply.status, StatusCode::OK);
    let doc = reply.json();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"), "{}", doc["openapi"]);
    for path in [
        "/healthz",
        "/api/v1/datasets",
        "/api/v1/datasets/{id}/csv",
        "/api/v1/simulations/{id}",
        "/api/v1/analyses/{id}",
    ] {
        assert!(doc["paths"].get(path).is_some(), "{path} missing from the document");
    }
}

#[tokio::test]
async fn the_api_reference_and_the_dashboard_are_served() {
    let app = TestApp::new();
    let docs = app.get("/docs/").await;
    assert_eq!(docs.status, StatusCode::OK);
    assert!(docs.text().contains("swagger"), "{}", docs.text());
    let index = app.get("/").await;
    assert_eq!(index.status, StatusCode::OK);
    assert!(index.text().contains("mpmscope"));
}

/// The dashboard comes from the binary, each file with the type a browser needs: a module
/// script served as anything but JavaScript is refused.
#[tokio::test]
async fn the_dashboard_files_are_served_from_the_binary_with_their_content_types() {
    let app = TestApp::new();
    let dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/static"));
    let mut files = vec![
        ("index.html", "text/html"),
        ("style.css", "text/css"),
        ("favicon.svg", "image/svg+xml"),
        ("vendor/uplot/uPlot.iife.min.js", "text/javascript"),
    ];
    let modules: Vec<String> = std::fs::read_dir(dir.join("js"))
        .unwrap()
        .map(|entry| format!("js/{}", entry.unwrap().file_name().to_string_lossy()))
        .collect();
    assert!(modules.contains(&"js/main.js".to_string()), "{modules:?}");
    files.extend(modules.iter().map(|module| (module.as_str(), "text/javascript")));
    for (file, content_type) in files {
        let reply = app.get(&format!("/{file}")).await;
        assert_eq!(reply.status, StatusCode::OK, "{file}: {}", reply.text());
        let served = reply.headers["content-type"].to_str().unwrap();
        assert!(served.starts_with(content_type), "{file} came as {served}");
        assert_eq!(reply.body, std::fs::read(dir.join(file)).unwrap(), "{file} is served as it is in static/");
    }

    let index = app.get("/").await;
    assert!(index.headers["content-type"].to_str().unwrap().starts_with("text/html"));
    assert!(index.text().contains(r#"<script type="module" src="js/main.js">"#), "{}", index.text());
    let tag = index.headers["etag"].to_str().unwrap().to_string();
    let again = app.call_with(Method::GET, "/", &[("if-none-match", &tag)], Body::empty()).await;
    assert_eq!(again.status, StatusCode::NOT_MODIFIED, "a browser revalidating with the tag gets 304");
    assert!(again.body.is_empty());

    let missing = app.get("/js/nowhere.js").await;
    assert_eq!((missing.status, missing.json()["error"]["code"].as_str()), (StatusCode::NOT_FOUND, Some("not_found")));
    let write = app.call(Method::POST, "/index.html", None, Body::empty()).await;
    assert_eq!(write.status, StatusCode::METHOD_NOT_ALLOWED);
    assert_eq!(write.headers["allow"], "GET, HEAD");
}

#[tokio::test]
async fn a_csv_upload_answers_201_and_downloads_unchanged() {
    let app = TestApp::new();
    let reply = app.upload_csv(FIXTURE_CSV).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    let meta = reply.json();
    assert_eq!(meta["n_samples"], 2000);
    assert_eq!((meta["n_inputs"].as_u64(), meta["n_outputs"].as_u64()), (Some(2), Some(2)));
    assert_eq!(meta["has_model_predictions"], true);
    let id = meta["id"].as_str().unwrap();
    assert_eq!(reply.location(), format!("/api/v1/datasets/{id}"));

    let csv = app.get(&format!("/api/v1/datasets/{id}/csv")).await;
    assert_eq!(csv.status, StatusCode::OK);
    assert!(csv.headers["content-type"].to_str().unwrap().starts_with("text/csv"));
    let back = read_csv(&csv.body, None, &CsvLimits::default()).unwrap();
    assert_eq!(back, fixture());

    let json = app.get(&format!("/api/v1/datasets/{id}/json")).await.json();
    assert_eq!(json["y"][1][5].as_f64(), Some(fixture().y.channel(1)[5]));
    assert_eq!(json["ym"].as_array().unwrap().len(), 2);
    let reading = json!({"plant": null, "columns": null, "columns_source": "default",
                         "missing": MissingMarkers::default().0, "missing_source": "default"});
    assert_eq!(meta["reading"], reading, "the standard names, the default markers");
    assert_eq!(app.get(&format!("/api/v1/datasets/{id}")).await.json(), meta);
}

#[tokio::test]
async fn a_multipart_upload_with_a_column_mapping_reads_other_names() {
    let app = TestApp::new();
    let csv = "minute,SP,MV,PV\n0,1,0.5,0.1\n1,1,0.25,0.2\n2,1,0.125,0.3\n";
    let columns = br#"{"r":["SP"],"u":["MV"],"y":["PV"],"time":"minute"}"#;
    let (content_type, body) = multipart(&[
        ("file", Some("plant.csv"), csv.as_bytes()),
        ("columns", None, columns),
        ("name", None, b"unit 3"),
    ]);
    let reply = app.post_form("/api/v1/datasets", &content_type, body).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    let meta = reply.json();
    assert_eq!((meta["n_samples"].as_u64(), meta["name"].as_str()), (Some(3), Some("unit 3")));
    let data = app.get(&format!("/api/v1/datasets/{}/json", meta["id"].as_str().unwrap())).await.json();
    assert_eq!(data["u"], json!([[0.5, 0.25, 0.125]]));
    assert_eq!(data["time"], json!([0.0, 1.0, 2.0]));
}

#[tokio::test]
async fn a_text_csv_upload_takes_its_mapping_from_the_query() {
    let app = TestApp::new();
    let csv = "t,SP1,MV1,PV1\n0,1,2,3\n1,1,2,4\n";
    let reply = app.call(Method::POST, "/api/v1/datasets?r=SP1&u=MV1&y=PV1&time=t&name=q", Some("text/csv"), csv).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    assert_eq!(reply.json()["name"], "q");
}

#[tokio::test]
async fn datasets_are_listed_newest_first_and_deleted() {
    let app = TestApp::new();
    let mut ids = Vec::new();
    for _ in 0..3 {
        ids.push(app.upload_csv("r1,u1,y1\n1,2,3\n1,2,3\n").await.json()["id"].as_str().unwrap().to_string());
    }
    let list = app.get("/api/v1/datasets?limit=2").await.json();
    assert_eq!(list["total"], 3);
    assert_eq!(list["items"].as_array().unwrap().len(), 2);
    let delete = app.call(Method::DELETE, &format!("/api/v1/datasets/{}", ids[0]), None, Body::empty()).await;
    assert_eq!(delete.status, StatusCode::NO_CONTENT);
    assert_eq!(app.get(&format!("/api/v1/datasets/{}", ids[0])).await.status, StatusCode::NOT_FOUND);
    assert_eq!(app.get("/api/v1/datasets").await.json()["total"], 2);
}

#[tokio::test]
async fn a_simulation_answers_202_and_produces_a_dataset() {
    let app = TestApp::new();
    let request = json!({"plant": "wood-berry", "mismatches": [{"submodel": "G11", "gain": 0.7692}],
                         "n_samples": 300, "seed": 1});
    let reply = app.post_json("/api/v1/simulations", &request).await;
    assert_eq!(reply.status, StatusCode::ACCEPTED, "{}", reply.text());
    let accepted = reply.json();
    let id = accepted["id"].as_str().unwrap();
    assert!(["queued", "running", "succeeded"].contains(&accepted["status"].as_str().unwrap()));
    assert_eq!(reply.location(), format!("/api/v1/simulations/{id}"));

    let job = app.finished(&reply.location()).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["request"], request);
    assert_eq!(job["progress"], 1.0);
    let dataset_id = job["dataset_id"].as_str().unwrap();
    let meta = app.get(&format!("/api/v1/datasets/{dataset_id}")).await.json();
    assert_eq!((meta["n_samples"].as_u64(), meta["source"].as_str()), (Some(300), Some("simulation")));
    assert_eq!(meta["simulation_id"], id);
    assert!(meta["reading"].is_null(), "no CSV was read: {meta}");
    let listed = app.get("/api/v1/simulations").await.json();
    assert_eq!(listed["items"][0]["id"], id);
}

#[tokio::test]
async fn the_same_simulation_request_gives_the_same_data() {
    let app = TestApp::new();
    let request = json!({"plant": "wood-berry", "model": "wood-berry", "n_samples": 120, "seed": 9,
                         "noise": {"sigma": [0.01, 0.001]}, "mpc": {"prediction_horizon": 20, "control_horizon": 5}});
    let mut csvs = Vec::new();
    for _ in 0..2 {
        let location = app.post_json("/api/v1/simulations", &request).await.location();
        let job = app.finished(&location).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        csvs.push(app.get(&format!("/api/v1/datasets/{}/csv", job["dataset_id"].as_str().unwrap())).await.text());
    }
    assert_eq!(csvs[0], csvs[1]);
}

#[tokio::test]
async fn a_simulation_with_an_unmeasured_disturbance_is_accepted_and_moves_only_y() {
    let app = TestApp::new();
    let base = json!({"plant": "wood-berry", "n_samples": 200, "seed": 4, "noise": {"sigma": [0.0, 0.0]}});
    let mut disturbed = base.clone();
    disturbed["disturbance"] = json!({"signal": {"kind": "steps", "steps": [{"at": 50, "size": 0.5}]}});
    let mut csvs = Vec::new();
    for request in [&base, &disturbed] {
        let reply = app.post_json("/api/v1/simulations", request).await;
        assert_eq!(reply.status, StatusCode::ACCEPTED, "{}", reply.text());
        let job = app.finished(&reply.location()).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        assert_eq!(&job["request"], request);
        csvs.push(app.get(&format!("/api/v1/datasets/{}/csv", job["dataset_id"].as_str().unwrap())).await.text());
    }
    // Plant == model without noise: y = ym until the step, and y ≠ ym once it has arrived.
    assert!(csv_residual(csvs[0].as_bytes(), 0).iter().all(|e| e.abs() < 1e-9));
    let e1 = csv_residual(csvs[1].as_bytes(), 0);
    assert!(e1[..50].iter().all(|e| e.abs() < 1e-9));
    // F → XD has 8.1 min of dead time and a gain of 3.8.
    assert!(e1[70..].iter().all(|e| e.abs() > 1e-2), "{:?}", &e1[70..75]);

    // A plant of another shape gives its own path.
    let siso = json!({"plant": {"ts": 1, "submodels": [[{"gain": 2, "tau": 5, "delay": 1}]]}, "n_samples": 100,
                      "disturbance": {"signal": {"kind": "random_walk", "sigma": 0.01},
                                      "path": [[{"gain": 1, "tau": 10, "delay": 2}]]}});
    let reply = app.post_json("/api/v1/simulations", &siso).await;
    assert_eq!(reply.status, StatusCode::ACCEPTED, "{}", reply.text());
    assert_eq!(app.finished(&reply.location()).await["status"], "succeeded");
}

#[tokio::test]
async fn an_analysis_answers_202_and_its_report_appears_once_succeeded() {
    let app = TestApp::new();
    let dataset_id = app.upload_csv(FIXTURE_CSV).await.json()["id"].as_str().unwrap().to_string();
    let reply = app.post_json("/api/v1/analyses", &json!({"dataset_id": dataset_id, "model": "wood-berry"})).await;
    assert_eq!(reply.status, StatusCode::ACCEPTED, "{}", reply.text());
    let job = app.finished(&reply.location()).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["dataset_id"], dataset_id.as_str());
    let report = &job["report"];
    assert!(report["flagged"].is_array());
    assert_eq!(report["extended_model"]["submodels"][0][0], json!({"gain": 12.8, "tau": 16.7, "delay": 1.0}));
    assert_eq!(report["improvement"]["outputs"].as_array().unwrap().len(), 2);
    assert_eq!(app.get("/api/v1/analyses").await.json()["total"], 1);
    let delete = app.call(Method::DELETE, &reply.location(), None, Body::empty()).await;
    assert_eq!(delete.status, StatusCode::NO_CONTENT);
    assert_eq!(app.get(&reply.location()).await.status, StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn a_panicking_analysis_fails_its_job_and_the_server_carries_on() {
    let app = TestApp::new();
    let dataset_id = app.upload_csv("r1,u1,y1\n".to_string().as_str()).await;
    assert_eq!(dataset_id.status, StatusCode::UNPROCESSABLE_ENTITY, "a header alone is too few rows");
    let rows: String = (0..200).map(|k| format!("1,{},{}\n", (k % 7) as f64, (k % 5) as f64)).collect();
    let dataset_id = app.upload_csv(&format!("r1,u1,y1\n{rows}")).await.json()["id"].as_str().unwrap().to_string();
    let model = json!({"ts": 1, "inputs": [PANIC_INPUT], "submodels": [[{"gain": 1, "tau": 2}]]});
    let location =
        app.post_json("/api/v1/analyses", &json!({"dataset_id": dataset_id, "model": model})).await.location();
    let job = app.finished(&location).await;
    assert_eq!(job["status"], "failed");
    assert_eq!(job["error"]["code"], "internal_error");
    assert!(job["report"].is_null());
    assert_eq!(app.get("/healthz").await.status, StatusCode::OK);
}

#[tokio::test]
async fn plants_are_created_named_in_simulations_and_deleted() {
    let app = TestApp::new();
    let presets = app.get("/api/v1/presets").await.json();
    assert!(presets["items"].as_array().unwrap().iter().any(|p| p["name"] == "wood-berry"));
    let model = json!({"ts": 1.0, "submodels": [[{"gain": 2.0, "tau": 5.0, "delay": 1.0}]]});
    let reply =
        app.post_json("/api/v1/plants", &json!({"name": "tank", "description": "a tank", "model": model})).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    assert_eq!(reply.location(), "/api/v1/plants/tank");
    let plant = app.get("/api/v1/plants/tank").await.json();
    assert_eq!((plant["kind"].as_str(), plant["n_inputs"].as_u64()), (Some("user"), Some(1)));
    assert_eq!(plant["model"]["submodels"], model["submodels"]);
    let listed = app.get("/api/v1/plants").await.json();
    assert!(listed["items"].as_array().unwrap().iter().any(|p| p["name"] == "tank"));

    let location = app.post_json("/api/v1/simulations", &json!({"plant": "tank", "n_samples": 100})).await.location();
    assert_eq!(app.finished(&location).await["status"], "succeeded");

    let delete = app.call(Method::DELETE, "/api/v1/plants/tank", None, Body::empty()).await;
    assert_eq!(delete.status, StatusCode::NO_CONTENT);
    assert_eq!(app.get("/api/v1/plants/tank").await.status, StatusCode::NOT_FOUND);
}

/// A historian's export of a one-loop unit: its own tag names, an extra column and its own
/// marker of a bad sample.
const HISTORIAN_CSV: &str = "minute,SP,MV,PV,status\n0,1,0.5,0.1,ok\n1,1,No Data,0.2,ok\n2,1,0.125,0.3,ok\n";

async fn create_unit_7(app: &TestApp) -> serde_json::Value {
    let upload = json!({"columns": {"r": ["SP"], "u": ["MV"], "y": ["PV"], "time": "minute"}, "missing": ["No Data"]});
    let model = json!({"ts": 1.0, "submodels": [[{"gain": 2.0, "tau": 5.0, "delay": 1.0}]]});
    let reply = app.post_json("/api/v1/plants", &json!({"name": "unit-7", "model": model, "upload": upload})).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    assert_eq!(reply.json()["upload"], upload);
    assert_eq!(app.get("/api/v1/plants/unit-7").await.json()["upload"], upload);
    upload
}

#[tokio::test]
async fn an_upload_naming_a_plant_is_read_with_the_mapping_saved_with_it() {
    let app = TestApp::new();
    let upload = create_unit_7(&app).await;
    let saved = json!({"plant": "unit-7", "columns": upload["columns"], "columns_source": "plant",
                       "missing": ["No Data"], "missing_source": "plant"});

    let reply = app.call(Method::POST, "/api/v1/datasets?plant=unit-7", Some("text/csv"), HISTORIAN_CSV).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    assert_eq!(reply.json()["reading"], saved);
    let data = app.get(&format!("/api/v1/datasets/{}/json", reply.json()["id"].as_str().unwrap())).await.json();
    assert_eq!((data["u"].clone(), data["time"].clone()), (json!([[0.5, null, 0.125]]), json!([0.0, 1.0, 2.0])));

    let (content_type, body) =
        multipart(&[("file", Some("unit-7.csv"), HISTORIAN_CSV.as_bytes()), ("plant", None, b"unit-7")]);
    let form = app.post_form("/api/v1/datasets", &content_type, body).await;
    assert_eq!(form.status, StatusCode::CREATED, "{}", form.text());
    assert_eq!(form.json()["reading"], saved, "a form names the plant in a part of its own");

    let without = app.upload_csv(HISTORIAN_CSV).await;
    assert_eq!(without.status, StatusCode::UNPROCESSABLE_ENTITY, "without the plant the tags are unknown columns");
    assert_eq!(without.json()["error"]["code"], "unknown_column");
}

#[tokio::test]
async fn a_mapping_or_markers_given_with_the_upload_win_over_the_plants() {
    let app = TestApp::new();
    let upload = create_unit_7(&app).await;
    let uri = "/api/v1/datasets?plant=unit-7&r=A&u=B&y=C&time=k";
    let reply = app.call(Method::POST, uri, Some("text/csv"), "k,A,B,C\n0,1,2,3\n1,1,No Data,4\n").await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    let reading = &reply.json()["reading"];
    assert_eq!(reading["columns"], json!({"r": ["A"], "u": ["B"], "y": ["C"], "time": "k"}));
    assert_eq!(
        (reading["columns_source"].as_str(), reading["missing_source"].as_str()),
        (Some("request"), Some("plant"))
    );
    assert_eq!(reading["missing"], json!(["No Data"]));
    let csv = "k,A,B,C\n0,1,2,3\n1,1,NA,4\n";
    let refused = app.call(Method::POST, uri, Some("text/csv"), csv).await;
    assert_eq!(refused.status, StatusCode::UNPROCESSABLE_ENTITY, "NA is no marker of this plant: {}", refused.text());

    let reply = app.call(Method::POST, &format!("{uri}&missing=NA"), Some("text/csv"), csv).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    let reading = &reply.json()["reading"];
    assert_eq!((reading["missing"].clone(), reading["missing_source"].as_str()), (json!(["NA"]), Some("request")));

    let columns = serde_json::to_vec(&json!({"r": ["A"], "u": ["B"], "y": ["C"]})).unwrap();
    let (content_type, body) = multipart(&[
        ("file", Some("a.csv"), b"A,B,C\n1,2,3\n1,2,4\n"),
        ("columns", None, &columns),
        ("plant", None, b"unit-7"),
    ]);
    let form = app.post_form("/api/v1/datasets", &content_type, body).await;
    assert_eq!(form.status, StatusCode::CREATED, "{}", form.text());
    assert_eq!(form.json()["reading"]["columns_source"], "request");
    assert_ne!(form.json()["reading"]["columns"], upload["columns"]);
}

#[tokio::test]
async fn a_plants_saved_mapping_is_replaced_cleared_and_checked_against_its_model() {
    let app = TestApp::new();
    create_unit_7(&app).await;
    let put = |body: serde_json::Value, plant: &'static str| {
        let app = &app;
        async move {
            app.call(Method::PUT, &format!("/api/v1/plants/{plant}/upload"), Some("application/json"), body.to_string())
                .await
        }
    };
    let renamed = json!({"columns": {"r": ["SP2"], "u": ["MV2"], "y": ["PV2"]}});
    let reply = put(renamed.clone(), "unit-7").await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text());
    assert_eq!(reply.json()["upload"], renamed, "the markers go with the old settings");
    let csv = "SP2,MV2,PV2\n1,2,3\n1,Bad,4\n";
    let reply = app.call(Method::POST, "/api/v1/datasets?plant=unit-7", Some("text/csv"), csv).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    assert_eq!(reply.json()["reading"]["missing_source"], "default");

    let reply = app.call(Method::POST, "/api/v1/datasets?plant=unit-7", Some("text/csv"), HISTORIAN_CSV).await;
    let error = &reply.json()["error"];
    assert_eq!(
        (reply.status, error["code"].as_str(), error["field"].as_str()),
        (StatusCode::UNPROCESSABLE_ENTITY, Some("missing_column"), Some("plant")),
        "{error}"
    );
    assert!(error["message"].as_str().unwrap().contains("saved with plant \"unit-7\""), "{error}");

    let cleared = put(json!({}), "unit-7").await;
    assert_eq!((cleared.status, cleared.json()["upload"].clone()), (StatusCode::OK, serde_json::Value::Null));
    let reply =
        app.call(Method::POST, "/api/v1/datasets?plant=unit-7", Some("text/csv"), "r1,u1,y1\n1,2,3\n1,2,4\n").await;
    assert_eq!(reply.json()["reading"]["columns_source"], "default", "{}", reply.text());

    let two_inputs = json!({"columns": {"r": ["SP"], "u": ["MV1", "MV2"], "y": ["PV"]}});
    let cases = [
        (
            put(two_inputs.clone(), "unit-7").await,
            StatusCode::UNPROCESSABLE_ENTITY,
            "dimension_mismatch",
            Some("columns.u"),
        ),
        (
            put(json!({"missing": ["x".repeat(201)]}), "unit-7").await,
            StatusCode::UNPROCESSABLE_ENTITY,
            "too_long",
            Some("missing[0]"),
        ),
        (
            put(json!({"columns": {"r": [""], "u": ["MV"], "y": ["PV"]}}), "unit-7").await,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_value",
            Some("columns.r[0]"),
        ),
        (put(json!({"colums": {}}), "unit-7").await, StatusCode::UNPROCESSABLE_ENTITY, "unknown_field", Some("colums")),
        (put(json!({}), "wood-berry").await, StatusCode::CONFLICT, "preset_read_only", Some("name")),
        (put(json!({}), "no-such-plant").await, StatusCode::NOT_FOUND, "plant_not_found", Some("name")),
        (
            app.call(
                Method::POST,
                "/api/v1/datasets?plant=no-such-plant",
                Some("text/csv"),
                "r1,u1,y1\n1,2,3\n1,2,4\n",
            )
            .await,
            StatusCode::UNPROCESSABLE_ENTITY,
            "unknown_plant",
            Some("plant"),
        ),
    ];
    for (reply, status, code, field) in cases {
        let error = &reply.json()["error"];
        assert_eq!(
            (reply.status, error["code"].as_str(), error["field"].as_str()),
            (status, Some(code), field),
            "{error}"
        );
    }
    let model = json!({"ts": 1.0, "submodels": [[{"gain": 2.0, "tau": 5.0}]]});
    let misfit =
        app.post_json("/api/v1/plants", &json!({"name": "unit-8", "model": model, "upload": two_inputs})).await;
    let error = &misfit.json()["error"];
    assert_eq!(
        (misfit.status, error["field"].as_str()),
        (StatusCode::UNPROCESSABLE_ENTITY, Some("upload.columns.u")),
        "{error}"
    );
    assert_eq!(app.get("/api/v1/plants/unit-8").await.status, StatusCode::NOT_FOUND, "nothing was stored");
}

#[tokio::test]
async fn a_token_guards_writes_and_leaves_reads_open() {
    let app = TestApp::with(|s| s.token = Some("s3cret".into()));
    let refused = app.upload_csv("r1,u1,y1\n1,2,3\n1,2,3\n").await;
    assert_eq!(refused.status, StatusCode::UNAUTHORIZED);
    assert_eq!(refused.json()["error"]["code"], "unauthorized");
    assert_eq!(refused.headers["www-authenticate"], "Bearer");
    let wrong = axum::http::Request::builder()
        .method(Method::POST)
        .uri("/api/v1/datasets")
        .header("content-type", "text/csv")
        .header("authorization", "Bearer guess")
        .body(Body::from("r1,u1,y1\n1,2,3\n1,2,3\n"))
        .unwrap();
    assert_eq!(app.send(wrong).await.0, StatusCode::UNAUTHORIZED);
    let right = axum::http::Request::builder()
        .method(Method::POST)
        .uri("/api/v1/datasets")
        .header("content-type", "text/csv")
        .header("authorization", "Bearer s3cret")
        .body(Body::from("r1,u1,y1\n1,2,3\n1,2,3\n"))
        .unwrap();
    assert_eq!(app.send(right).await.0, StatusCode::CREATED);
    assert_eq!(app.get("/api/v1/datasets").await.status, StatusCode::OK);
}

#[tokio::test]
async fn the_real_analysis_finds_the_hidden_g11_gain_mismatch_in_an_uploaded_csv() {
    let app = TestApp::with_engine(std::sync::Arc::new(mpmscope::app::Numerics), |_| {});
    let mut reports = Vec::new();
    for csv in [G11_GAIN_CSV, FIXTURE_CSV] {
        let dataset_id = app.upload_csv(csv).await.json()["id"].as_str().unwrap().to_string();
        let location = app
            .post_json("/api/v1/analyses", &json!({"dataset_id": dataset_id, "model": "wood-berry"}))
            .await
            .location();
        let job = app.finished(&location).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        reports.push(job["report"].clone());
    }
    let (mismatched, baseline) = (&reports[0], &reports[1]);
    assert_eq!(mismatched["flagged"], json!(["G11"]), "{mismatched}");
    let finding = &mismatched["findings"][0];
    assert_eq!(finding["submodel"], "G11");
    assert!(finding["causes"].as_array().unwrap().contains(&json!("gain")), "{finding}");
    assert_eq!(finding["model"], json!({"gain": 12.8, "tau": 16.7, "delay": 1.0}));
    let estimate = finding["estimate"]["gain"].as_f64().unwrap();
    assert!(estimate < 12.8, "the plant's gain is lower than the model's: {estimate}");
    let output1 = &mismatched["improvement"]["outputs"][0];
    assert!(output1["residual_variance_after"].as_f64() < output1["residual_variance_before"].as_f64(), "{output1}");
    assert_eq!(baseline["flagged"], json!([]), "{baseline}");
    for report in &reports {
        let predictions = &report["controller_predictions"];
        assert_eq!(predictions["agree"], true, "the files' ym come from the nominal model: {predictions}");
    }
}

#[tokio::test]
async fn analysing_simulated_data_reruns_the_loop_with_the_extended_model() {
    let app = TestApp::with_engine(Arc::new(Numerics), |_| {});
    let simulation = json!({"plant": "wood-berry", "mismatches": [{"submodel": "G11", "gain": 0.6}], "seed": 4});
    let job = app.finished(&app.post_json("/api/v1/simulations", &simulation).await.location()).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let dataset_id = job["dataset_id"].as_str().unwrap();
    let request = json!({"dataset_id": dataset_id, "model": "wood-berry"});
    let analysis = app.finished(&app.post_json("/api/v1/analyses", &request).await.location()).await;
    assert_eq!(analysis["status"], "succeeded", "{analysis}");
    let report = &analysis["report"];
    assert_eq!(report["flagged"], json!(["G11"]));
    let closed_loop = &report["improvement"]["closed_loop"];
    let xd = &closed_loop["outputs"][0];
    assert!(xd["ise_after"].as_f64().unwrap() < xd["ise_before"].as_f64().unwrap(), "{closed_loop}");
    let g11 = &closed_loop["submodels"][0];
    assert_eq!(g11["submodel"], "G11");
    assert!(g11["estimate"].as_f64().unwrap() < 0.1 * g11["model"].as_f64().unwrap(), "{closed_loop}");

    let upload = app.upload_csv(FIXTURE_CSV).await.json()["id"].as_str().unwrap().to_string();
    let uploaded = app
        .finished(
            &app.post_json("/api/v1/analyses", &json!({"dataset_id": upload, "model": "wood-berry"})).await.location(),
        )
        .await;
    assert_eq!(uploaded["report"]["flagged"], json!([]));
    assert!(uploaded["report"]["improvement"]["closed_loop"].is_null(), "nothing flagged, nothing to compare");
}

#[tokio::test]
async fn an_uploaded_record_with_a_mismatch_compares_the_controllers_on_the_extended_model_as_its_plant() {
    let app = TestApp::with_engine(Arc::new(Numerics), |_| {});
    let upload = app.upload_csv(G11_GAIN_CSV).await.json()["id"].as_str().unwrap().to_string();
    let request = json!({"dataset_id": upload, "model": "wood-berry"});
    let analysis = app.finished(&app.post_json("/api/v1/analyses", &request).await.location()).await;
    assert_eq!(analysis["status"], "succeeded", "{analysis}");
    let report = &analysis["report"];
    assert_eq!(report["flagged"], json!(["G11"]));
    let closed_loop = &report["improvement"]["closed_loop"];
    assert_eq!(closed_loop["plant"], "estimate", "{closed_loop}");
    assert_eq!(closed_loop["submodels"], json!([]), "no true submodel to measure the estimate against");
    let outputs = closed_loop["outputs"].as_array().unwrap();
    assert_eq!(outputs.len(), 2);
    for o in outputs {
        let worse = o["ise_after"].as_f64().unwrap() > o["ise_before"].as_f64().unwrap();
        assert_eq!(o["worse"], worse, "{o}");
    }
    let xd = &outputs[0];
    assert!(xd["ise_after"].as_f64().unwrap() < xd["ise_before"].as_f64().unwrap(), "{closed_loop}");
    let stability = &closed_loop["stability"];
    for side in ["before", "after"] {
        let radius = stability[format!("spectral_radius_{side}")].as_f64().expect("a 2×2 loop is small enough");
        assert!(radius > 0.0, "{stability}");
        assert_eq!(stability[format!("stable_{side}")], radius < 1.0, "{stability}");
    }
    assert_eq!(stability["stable_after"], true, "the extended model controls its own plant: {stability}");
}
