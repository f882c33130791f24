//! The committed OpenAPI document is the one the code generates, so that every change of the
//! HTTP contract shows in review. Regenerate with
//! `MPMSCOPE_WRITE_OPENAPI=1 cargo test --test api_openapi`.

mod api_support;

use api_support::TestApp;
use axum::http::Method;

const COMMITTED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json");

fn generated() -> String {
    let document = mpmscope::api::openapi();
    serde_json::to_string_pretty(&document).expect("the document serialises") + "\n"
}

#[test]
fn the_committed_openapi_document_matches_the_code() {
    let generated = generated();
    if std::env::var_os("MPMSCOPE_WRITE_OPENAPI").is_some() {
        std::fs::write(COMMITTED, &generated).expect("openapi/openapi.json is writable");
        return;
    }
    let committed = std::fs::read_to_string(COMMITTED).unwrap_or_default();
    assert!(
        committed == generated,
        "openapi/openapi.json differs from the generated document; review the change, then run \
         MPMSCOPE_WRITE_OPENAPI=1 cargo test --test api_openapi"
    );
}

#[tokio::test]
async fn the_served_document_is_the_generated_one() {
    let app = TestApp::new();
    let served = app.get("/openapi.json").await.json();
    let generated: serde_json::Value = serde_json::from_str(&generated()).unwrap();
    assert_eq!(served, generated);
    assert!(served["openapi"].as_str().unwrap().starts_with("3.1"));
}

fn document() -> serde_json::Value {
    serde_json::to_value(mpmscope::api::openapi()).expect("the document is JSON")
}

#[test]
fn the_document_states_the_limits_the_server_enforces() {
    use mpmscope::api::routes::{MAX_DESCRIPTION_CHARS, MAX_NAME_CHARS};
    use mpmscope::api::wire::Page;
    let document = document();
    for list in ["/api/v1/datasets", "/api/v1/simulations", "/api/v1/analyses"] {
        let parameters = document["paths"][list]["get"]["parameters"].as_array().unwrap();
        let limit = &parameters.iter().find(|p| p["name"] == "limit").unwrap()["schema"];
        assert_eq!((limit["minimum"].as_u64(), limit["maximum"].as_u64()), (Some(1), Some(Page::MAX_LIMIT as u64)));
    }
    let schemas = &document["components"]["schemas"];
    let simulation = &schemas["SimulationRequest"]["properties"];
    assert_eq!(simulation["n_samples"]["minimum"], 1);
    assert_eq!(simulation["name"]["maxLength"].as_u64(), Some(MAX_NAME_CHARS as u64));
    assert_eq!(schemas["UploadForm"]["properties"]["name"]["maxLength"].as_u64(), Some(MAX_NAME_CHARS as u64));
    let upload = document["paths"]["/api/v1/datasets"]["post"]["parameters"].as_array().unwrap();
    let name = &upload.iter().find(|p| p["name"] == "name").unwrap()["schema"];
    assert_eq!(name["maxLength"].as_u64(), Some(MAX_NAME_CHARS as u64));
    assert!(upload.iter().any(|p| p["name"] == "X-Requested-With" && p["in"] == "header"));
    let plant = &schemas["PlantCreate"]["properties"];
    assert_eq!(plant["description"]["maxLength"].as_u64(), Some(MAX_DESCRIPTION_CHARS as u64));
    assert!(plant["name"]["pattern"].is_string());
    assert_eq!(schemas["ModelDto"]["properties"]["ts"]["exclusiveMinimum"], 0);
    let mpc = &schemas["MpcDto"]["properties"];
    for bounds in ["input_bounds", "input_rate_bounds", "output_bounds"] {
        let pair = &mpc[bounds]["items"];
        assert_eq!((pair["minItems"].as_u64(), pair["maxItems"].as_u64()), (Some(2), Some(2)), "{bounds}");
    }
    assert_eq!(schemas["SetpointsDto"]["properties"]["levels"]["items"]["maxItems"], 2);
    for horizon in ["prediction_horizon", "control_horizon"] {
        assert_eq!(mpc[horizon]["minimum"], 1, "{horizon}");
    }
}

#[tokio::test]
async fn the_server_refuses_just_past_the_documented_limits_and_takes_them() {
    let app = TestApp::new();
    for (query, status) in [("limit=0", 400), ("limit=1", 200), ("limit=1000", 200), ("limit=1001", 400)] {
        let reply = app.get(&format!("/api/v1/datasets?{query}")).await;
        assert_eq!(reply.status.as_u16(), status, "{query}: {}", reply.text());
    }
    let reply = app.post_json("/api/v1/simulations", &serde_json::json!({"plant": "wood-berry", "n_samples": 0})).await;
    assert_eq!((reply.status.as_u16(), reply.json()["error"]["field"].as_str()), (422, Some("n_samples")));
    let zero_ts = serde_json::json!({"name": "zero-ts", "model": {"ts": 0, "submodels": [[{"gain": 1}]]}});
    assert_eq!(app.post_json("/api/v1/plants", &zero_ts).await.status.as_u16(), 422);
}

#[tokio::test]
async fn every_request_example_in_the_document_is_accepted() {
    let app = TestApp::new();
    let document = document();
    let csv = document["paths"]["/api/v1/datasets"]["post"]["requestBody"]["content"]["text/csv"]["example"]
        .as_str()
        .unwrap()
        .to_string();
    let upload = app.upload_csv(&csv).await;
    assert_eq!(upload.status.as_u16(), 201, "the text/csv example: {}", upload.text());

    let schemas = &document["components"]["schemas"];
    let simulation = app.post_json("/api/v1/simulations", &schemas["SimulationRequest"]["example"]).await;
    assert_eq!(simulation.status.as_u16(), 202, "the simulation example: {}", simulation.text());
    let plant = serde_json::json!({"name": "example-model", "model": schemas["ModelDto"]["example"]});
    let created = app.post_json("/api/v1/plants", &plant).await;
    assert_eq!(created.status.as_u16(), 201, "the model example: {}", created.text());
    let upload = schemas["UploadSettingsDto"]["example"].to_string();
    let saved = app.call(Method::PUT, "/api/v1/plants/example-model/upload", Some("application/json"), upload).await;
    assert_eq!(saved.status.as_u16(), 200, "the upload settings example: {}", saved.text());
    // The examples name a dataset that exists on no server; a stored run of the paper's
    // length stands in.
    let dataset_id = app.upload_csv(api_support::FIXTURE_CSV).await.json()["id"].as_str().unwrap().to_string();
    let mut analysis = schemas["AnalysisRequest"]["example"].clone();
    analysis["dataset_id"] = dataset_id.clone().into();
    let analysed = app.post_json("/api/v1/analyses", &analysis).await;
    assert_eq!(analysed.status.as_u16(), 202, "the analysis example: {}", analysed.text());
    let preparation = &schemas["PreparationCheck"]["example"];
    let checked = app.post_json(&format!("/api/v1/datasets/{dataset_id}/preparation"), preparation).await;
    assert_eq!(checked.status.as_u16(), 200, "the preparation example: {}", checked.text());
}
