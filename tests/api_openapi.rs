//! The committed OpenAPI document is the one the code generates, so that every change of the
//! HTTP contract shows in review. Regenerate with
//! `MPMSCOPE_WRITE_OPENAPI=1 cargo test --test api_openapi`.

mod api_support;

use api_support::TestApp;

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
