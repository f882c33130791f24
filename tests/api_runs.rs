//! The history of runs and the first look at the data, in process: an analysis's name and
//! parent (a re-run with another analysis's extended model), the listing's lineage and
//! per-submodel verdicts, and a dataset's preview (first rows, column summaries, thinned plot).

mod api_support;

use api_support::*;
use axum::body::Body;
use axum::http::{Method, StatusCode};
use mpmscope::app::Numerics;
use serde_json::{Value, json};
use std::sync::Arc;

async fn upload(app: &TestApp, csv: &str) -> String {
    let reply = app.upload_csv(csv).await;
    assert_eq!(reply.status, StatusCode::CREATED, "{}", reply.text());
    reply.json()["id"].as_str().unwrap().to_string()
}

async fn analyse(app: &TestApp, request: &Value) -> Value {
    let reply = app.post_json("/api/v1/analyses", request).await;
    assert_eq!(reply.status, StatusCode::ACCEPTED, "{}", reply.text());
    let job = app.finished(&reply.location()).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    job
}

fn listed<'a>(listing: &'a Value, id: &str) -> &'a Value {
    listing["items"]
        .as_array()
        .unwrap()
        .iter()
        .find(|item| item["id"] == id)
        .unwrap_or_else(|| panic!("{id} is not listed"))
}

#[tokio::test]
async fn a_rerun_names_its_parent_and_the_listing_shows_the_lineage_and_every_verdict() {
    let app = TestApp::with_engine(Arc::new(Numerics), |_| {});
    let dataset_id = upload(&app, G11_GAIN_CSV).await;
    let first = analyse(&app, &json!({"dataset_id": dataset_id, "model": "wood-berry", "name": "paper case"})).await;
    let first_id = first["id"].as_str().unwrap();
    let extended = first["report"]["extended_model"].clone();
    let rerun = analyse(
        &app,
        &json!({"dataset_id": dataset_id, "model": extended, "parent_id": first_id, "name": "paper case, re-run"}),
    )
    .await;
    assert_eq!(rerun["request"]["parent_id"], first_id, "the view keeps the parent: {}", rerun["request"]);

    let listing = app.get("/api/v1/analyses").await.json();
    let parent = listed(&listing, first_id);
    let child = listed(&listing, rerun["id"].as_str().unwrap());
    assert_eq!(parent["request"]["name"], "paper case");
    assert!(parent["request"].get("parent_id").is_none(), "{}", parent["request"]);
    assert_eq!(child["request"]["parent_id"], first_id);
    assert_eq!(child["request"]["name"], "paper case, re-run");
    assert_eq!(parent["flagged"], json!(["G11"]));
    let verdicts = parent["verdicts"].as_object().expect("a succeeded analysis lists its verdicts");
    let tests = first["report"]["tests"].as_array().unwrap();
    assert_eq!(verdicts.len(), tests.len(), "{verdicts:?}");
    for test in tests {
        let name = test["submodel"].as_str().unwrap();
        assert_eq!(verdicts[name], test["verdict"], "the listed verdict of {name} is its test's");
    }
    assert_eq!(verdicts["G11"], "mismatch");
    assert_eq!(child["flagged"], json!([]), "the extended model explains the data: {child}");
}

#[tokio::test]
async fn a_parent_that_is_not_a_stored_analysis_is_refused_with_its_field_named() {
    let app = TestApp::new();
    let dataset_id = upload(&app, FIXTURE_CSV).await;
    let simulation = app.post_json("/api/v1/simulations", &json!({"plant": "wood-berry", "n_samples": 200})).await;
    let simulation_id = simulation.json()["id"].as_str().unwrap().to_string();
    for parent in ["an_0000000000000000", simulation_id.as_str(), ""] {
        let request = json!({"dataset_id": dataset_id, "model": "wood-berry", "parent_id": parent});
        let reply = app.post_json("/api/v1/analyses", &request).await;
        assert_eq!(reply.status, StatusCode::NOT_FOUND, "parent {parent:?}: {}", reply.text());
        let error = &reply.json()["error"];
        assert_eq!((error["code"].as_str(), error["field"].as_str()), (Some("analysis_not_found"), Some("parent_id")));
    }
    assert_eq!(app.get("/api/v1/analyses").await.json()["total"], 0, "nothing was queued");
}

#[tokio::test]
async fn an_analysis_name_past_200_characters_is_refused() {
    let app = TestApp::new();
    let dataset_id = upload(&app, FIXTURE_CSV).await;
    let request = json!({"dataset_id": dataset_id, "model": "wood-berry", "name": "x".repeat(201)});
    let reply = app.post_json("/api/v1/analyses", &request).await;
    assert_eq!(reply.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", reply.text());
    assert_eq!(reply.json()["error"]["field"], "name");
}

#[tokio::test]
async fn deleting_a_parent_leaves_its_rerun_and_the_reruns_record_of_it() {
    let app = TestApp::new();
    let dataset_id = upload(&app, FIXTURE_CSV).await;
    let parent = analyse(&app, &json!({"dataset_id": dataset_id, "model": "wood-berry"})).await;
    let parent_id = parent["id"].as_str().unwrap();
    let child = analyse(&app, &json!({"dataset_id": dataset_id, "model": "wood-berry", "parent_id": parent_id})).await;
    let deleted = app.call(Method::DELETE, &format!("/api/v1/analyses/{parent_id}"), None, Body::empty()).await;
    assert_eq!(deleted.status, StatusCode::NO_CONTENT);
    let view = app.get(&format!("/api/v1/analyses/{}", child["id"].as_str().unwrap())).await;
    assert_eq!(view.status, StatusCode::OK);
    assert_eq!(view.json()["request"]["parent_id"], parent_id);
}

/// The column `name` of a CSV text, as numbers.
fn csv_column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    let index = lines.next().unwrap().split(',').position(|c| c == name).unwrap();
    lines.map(|line| line.split(',').nth(index).unwrap().parse().unwrap()).collect()
}

#[tokio::test]
async fn a_preview_gives_the_first_rows_every_columns_summary_and_a_thinned_plot() {
    let app = TestApp::new();
    let dataset_id = upload(&app, FIXTURE_CSV).await;
    let reply = app.get(&format!("/api/v1/datasets/{dataset_id}/preview?rows=3&points=100")).await;
    assert_eq!(reply.status, StatusCode::OK, "{}", reply.text());
    let preview = reply.json();
    let columns: Vec<&str> = preview["columns"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    assert_eq!(columns, FIXTURE_CSV.lines().next().unwrap().split(',').collect::<Vec<_>>());
    let rows = preview["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    let second: Vec<f64> = FIXTURE_CSV.lines().nth(2).unwrap().split(',').map(|c| c.parse().unwrap()).collect();
    assert_eq!(rows[1], json!(second), "the rows are the file's");
    for (k, summary) in preview["summary"].as_array().unwrap().iter().enumerate() {
        let values = csv_column(FIXTURE_CSV, columns[k]);
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        assert_eq!(summary["column"], columns[k]);
        assert_eq!(summary["count"], 2000);
        assert_eq!(summary["min"].as_f64().unwrap(), values.iter().copied().fold(f64::INFINITY, f64::min));
        assert_eq!(summary["max"].as_f64().unwrap(), values.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        let tolerance = 1e-12 * (1.0 + mean.abs());
        assert!((summary["mean"].as_f64().unwrap() - mean).abs() <= tolerance, "{summary} against {mean}");
    }
    let plot = &preview["plot"];
    assert_eq!(plot["stride"], 20);
    assert_eq!(plot["time"].as_array().unwrap().len(), 100);
    assert_eq!(plot["time"][1], 20.0);
    assert_eq!(plot["y"].as_array().unwrap().len(), 2);
    assert_eq!(plot["u"][1][1].as_f64().unwrap(), csv_column(FIXTURE_CSV, "u2")[20]);
}

#[tokio::test]
async fn a_preview_leaves_missing_samples_out_of_its_counts_and_shows_them_empty() {
    let app = TestApp::new();
    let csv = "k,r1,u1,y1\n0,1,2,3\n1,1,,4\n2,1,5,\n3,1,8,6\n";
    let dataset_id = upload(&app, csv).await;
    let preview = app.get(&format!("/api/v1/datasets/{dataset_id}/preview")).await.json();
    assert_eq!(preview["rows"][1], json!([1.0, 1.0, null, 4.0]), "{preview}");
    let u1 = &preview["summary"][2];
    assert_eq!((u1["count"].as_u64(), u1["min"].as_f64(), u1["max"].as_f64()), (Some(3), Some(2.0), Some(8.0)), "{u1}");
    assert_eq!(preview["plot"]["stride"], 1);
}

#[tokio::test]
async fn a_preview_refuses_sizes_out_of_bounds_naming_the_parameter() {
    let app = TestApp::new();
    let dataset_id = upload(&app, FIXTURE_CSV).await;
    for (query, field) in [("rows=0", "rows"), ("rows=101", "rows"), ("points=9", "points"), ("points=5001", "points")]
    {
        let reply = app.get(&format!("/api/v1/datasets/{dataset_id}/preview?{query}")).await;
        assert_eq!(reply.status, StatusCode::BAD_REQUEST, "{query}: {}", reply.text());
        assert_eq!(reply.json()["error"]["field"], field, "{query}");
    }
    let unknown = app.get(&format!("/api/v1/datasets/{dataset_id}/preview?colums=3")).await;
    assert_eq!(unknown.status, StatusCode::BAD_REQUEST, "{}", unknown.text());
    let missing = app.get("/api/v1/datasets/ds_0000000000000000/preview").await;
    assert_eq!(missing.status, StatusCode::NOT_FOUND, "{}", missing.text());
}

/// The smallest and largest of `values`, the earlier first.
fn extremes_in_order(values: &[f64]) -> [f64; 2] {
    let (low, high) =
        values.iter().enumerate().fold(((0, f64::INFINITY), (0, f64::NEG_INFINITY)), |(low, high), (k, &v)| {
            (if v < low.1 { (k, v) } else { low }, if v > high.1 { (k, v) } else { high })
        });
    if low.0 <= high.0 { [low.1, high.1] } else { [high.1, low.1] }
}

#[tokio::test]
async fn a_plot_thins_the_record_to_each_groups_extremes_and_a_window_to_every_sample() {
    let app = TestApp::new();
    let dataset_id = upload(&app, FIXTURE_CSV).await;
    let whole = app.get(&format!("/api/v1/datasets/{dataset_id}/plot?points=100")).await;
    assert_eq!(whole.status, StatusCode::OK, "{}", whole.text());
    let whole = whole.json();
    assert_eq!(
        (whole["n_samples"].as_u64(), whole["start"].as_u64(), whole["end"].as_u64()),
        (Some(2000), Some(0), Some(2000))
    );
    assert_eq!(whole["group"], 40);
    let time = whole["time"].as_array().unwrap();
    assert_eq!(time.len(), 100);
    assert_eq!((time[0].as_f64(), time[1].as_f64(), time[99].as_f64()), (Some(0.0), Some(39.0), Some(1999.0)));
    let y1 = csv_column(FIXTURE_CSV, "y1");
    let ym1 = csv_column(FIXTURE_CSV, "ym1");
    let group = 7 * 40..8 * 40;
    assert_eq!(
        whole["y"][0].as_array().unwrap()[14..16],
        *json!(extremes_in_order(&y1[group.clone()])).as_array().unwrap()
    );
    let e1: Vec<f64> = y1[group.clone()].iter().zip(&ym1[group]).map(|(y, m)| y - m).collect();
    assert_eq!(
        whole["residual"][0].as_array().unwrap()[14..16],
        *json!(extremes_in_order(&e1)).as_array().unwrap(),
        "the residual is thinned as itself"
    );
    assert_eq!(whole["r"].as_array().unwrap().len(), 2);
    assert_eq!(whole["ym"][1].as_array().unwrap().len(), 100);

    let zoomed = app.get(&format!("/api/v1/datasets/{dataset_id}/plot?points=100&from=500&to=520")).await.json();
    assert_eq!(
        (zoomed["start"].as_u64(), zoomed["end"].as_u64(), zoomed["group"].as_u64()),
        (Some(499), Some(522), Some(1))
    );
    let u2 = csv_column(FIXTURE_CSV, "u2");
    assert_eq!(zoomed["time"], json!((499..522).map(|k| k as f64).collect::<Vec<_>>()));
    assert_eq!(zoomed["u"][1], json!(u2[499..522]), "every sample of the window");
}

#[tokio::test]
async fn a_plot_refuses_a_window_or_size_it_cannot_draw_naming_the_parameter() {
    let app = TestApp::new();
    let dataset_id = upload(&app, FIXTURE_CSV).await;
    for (query, field) in [
        ("points=9", "points"),
        ("points=20001", "points"),
        ("from=NaN", "from"),
        ("to=inf", "to"),
        ("from=30&to=10", "to"),
        ("from=early", "from"),
        ("colums=3", ""),
    ] {
        let reply = app.get(&format!("/api/v1/datasets/{dataset_id}/plot?{query}")).await;
        assert_eq!(reply.status, StatusCode::BAD_REQUEST, "{query}: {}", reply.text());
        if !field.is_empty() {
            assert_eq!(reply.json()["error"]["field"], field, "{query}: {}", reply.text());
        }
    }
    let missing = app.get("/api/v1/datasets/ds_0000000000000000/plot").await;
    assert_eq!(missing.status, StatusCode::NOT_FOUND, "{}", missing.text());
}

#[tokio::test]
async fn a_read_that_waits_answers_as_the_job_ends_and_otherwise_when_its_wait_is_over() {
    let app = TestApp::new();
    let rows: String = (0..200).map(|k| format!("1,{},{}\n", k % 7, k % 5)).collect();
    let dataset_id = upload(&app, &format!("r1,u1,y1\n{rows}")).await;
    let held =
        json!({"dataset_id": dataset_id, "model": {"ts": 1, "inputs": [HOLD_INPUT], "submodels": [[{"gain": 1}]]}});
    let submitted = app.post_json("/api/v1/analyses", &held).await;
    assert_eq!(submitted.status, StatusCode::ACCEPTED, "{}", submitted.text());
    let location = submitted.location();

    // Held, the job does not end: the wait runs out and the job comes as it stands.
    let waited = app.get(&format!("{location}?wait_ms=150")).await;
    assert_eq!(waited.status, StatusCode::OK, "{}", waited.text());
    let status = waited.json()["status"].clone();
    assert!(status == "queued" || status == "running", "{status}");

    // Released while the read waits: the read answers with the ended job, which a read that
    // did not wait could not have seen (the job was still held when it was asked).
    let release = tokio::spawn(async {
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
        release_held();
    });
    let ended = app.get(&format!("{location}?wait_ms=30000")).await;
    assert_eq!(ended.status, StatusCode::OK, "{}", ended.text());
    assert_eq!(ended.json()["status"], "succeeded", "{}", ended.text());
    release.await.unwrap();

    for query in ["wait_ms=30001", "wait_ms=-1", "wait_ms=soon"] {
        let refused = app.get(&format!("{location}?{query}")).await;
        assert_eq!(refused.status, StatusCode::BAD_REQUEST, "{query}: {}", refused.text());
        assert_eq!(refused.json()["error"]["field"], "wait_ms", "{query}: {}", refused.text());
    }
}
