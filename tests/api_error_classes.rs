//! Requests the audit found answered with the wrong class of error, each now with its status,
//! code and field: well-formed JSON of the wrong shape, JSON cut short, compressed bodies, an
//! overlong URI, overlong names, a time column out of order, and simulations that cannot run.

mod api_support;

use api_support::*;
use axum::body::Body;
use axum::http::{Method, StatusCode};
use serde_json::json;

const SIM: &str = "/api/v1/simulations";
const DS: &str = "/api/v1/datasets";

fn assert_error(reply: &Reply, status: StatusCode, code: &str, field: Option<&str>) {
    assert_eq!(reply.status, status, "{}", reply.text());
    let error = &reply.json()["error"];
    assert_eq!(error["code"], code, "{}", reply.text());
    assert_eq!(error["field"].as_str(), field, "{}", reply.text());
}

#[tokio::test]
async fn well_formed_json_with_an_array_for_an_object_is_a_type_error_naming_the_field() {
    let app = TestApp::new();
    let object = "expected an object, found an array";
    let longer = "an array longer than this field takes";
    let cases = [
        (json!({"plant": "wood-berry", "setpoints": [0.004, [[-3, 3], [-0.3, 0.3]]]}), Some("setpoints"), object),
        (json!({"plant": "wood-berry", "mismatches": [["G11", 0.7692]]}), Some("mismatches[0]"), object),
        (json!({"plant": "wood-berry", "noise": [[0.001, 0.0001]]}), Some("noise"), object),
        (json!(["wood-berry"]), None, object),
        (json!(["wood-berry", null, [], 100, 1, null, null, null, null, null, "one too many"]), None, object),
        (
            json!({"plant": "wood-berry", "mpc": {"output_bounds": [[-1, 1, 2], [-1, 1]]}}),
            Some("mpc.output_bounds[0]"),
            longer,
        ),
    ];
    for (body, field, message) in cases {
        let reply = app.post_json(SIM, &body).await;
        assert_error(&reply, StatusCode::UNPROCESSABLE_ENTITY, "invalid_type", field);
        assert!(reply.json()["error"]["message"].as_str().unwrap().contains(message), "{body}: {}", reply.text());
    }
    assert_eq!(app.get(SIM).await.json()["total"], 0, "nothing was queued");
}

#[tokio::test]
async fn json_cut_short_is_malformed_even_after_an_unknown_field() {
    let app = TestApp::new();
    for body in [
        r#"{"dataset_id":"x","plant":{"ts":1"#,
        r#"{"plant":"wood-berry","bogus":1,"n_samples":"#,
        r#"{"plant":{"ts":1,"submodels":[[{"gain":1"#,
        r#"{"plant":"wood-berry"} {"plant":"wood-berry"}"#,
    ] {
        let reply = app.call(Method::POST, SIM, Some("application/json"), body).await;
        assert_error(&reply, StatusCode::BAD_REQUEST, "malformed_json", None);
    }
    // Complete, the same unknown field is what it is.
    let reply = app.call(Method::POST, SIM, Some("application/json"), r#"{"plant":"wood-berry","bogus":1}"#).await;
    assert_error(&reply, StatusCode::UNPROCESSABLE_ENTITY, "unknown_field", Some("bogus"));
}

#[tokio::test]
async fn a_compressed_body_is_refused_as_compressed_not_read_as_text() {
    let app = TestApp::new();
    // The opening of any gzip stream: magic, deflate, no flags.
    let gzip: &[u8] = &[0x1f, 0x8b, 0x08, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x03, 0x4b, 0x4c, 0x4a, 0x06, 0x00];
    let said = [("content-type", "text/csv"), ("content-encoding", "gzip")];
    let reply = app.call_with(Method::POST, DS, &said, gzip.to_vec()).await;
    assert_error(&reply, StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", Some("content-encoding"));
    let unsaid = app.call(Method::POST, DS, Some("text/csv"), gzip.to_vec()).await;
    assert_error(&unsaid, StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", Some("content-encoding"));
    assert!(unsaid.json()["error"]["message"].as_str().unwrap().contains("gzip"));
    let (content_type, form) = multipart(&[("file", Some("a.csv.gz"), gzip)]);
    let reply = app.post_form(DS, &content_type, form).await;
    assert_error(&reply, StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", Some("content-encoding"));
    let json_said = [("content-type", "application/json"), ("content-encoding", "br")];
    let reply = app.call_with(Method::POST, SIM, &json_said, gzip.to_vec()).await;
    assert_error(&reply, StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type", Some("content-encoding"));
}

#[tokio::test]
async fn an_overlong_uri_gets_414_in_the_error_json() {
    let app = TestApp::new();
    let uri = format!("/api/v1/datasets?name={}", "n".repeat(mpmscope::api::MAX_URI_BYTES));
    let reply = app.get(&uri).await;
    assert_error(&reply, StatusCode::URI_TOO_LONG, "uri_too_long", None);
    assert_eq!(app.get("/api/v1/datasets?limit=5").await.status, StatusCode::OK);
}

#[tokio::test]
async fn names_and_descriptions_past_their_length_are_refused_naming_the_field() {
    let app = TestApp::new();
    let long = "n".repeat(60_000);
    let reply = app.post_json(SIM, &json!({"plant": "wood-berry", "n_samples": 100, "name": long})).await;
    assert_error(&reply, StatusCode::UNPROCESSABLE_ENTITY, "too_long", Some("name"));
    let (content_type, form) =
        multipart(&[("file", Some("a.csv"), b"r1,u1,y1\n1,2,3\n1,2,4\n"), ("name", None, long.as_bytes())]);
    let reply = app.post_form(DS, &content_type, form).await;
    assert_error(&reply, StatusCode::UNPROCESSABLE_ENTITY, "too_long", Some("name"));
    let plant =
        json!({"name": "long-description", "description": long, "model": {"ts": 1, "submodels": [[{"gain": 1}]]}});
    let reply = app.post_json("/api/v1/plants", &plant).await;
    assert_error(&reply, StatusCode::UNPROCESSABLE_ENTITY, "too_long", Some("description"));
    let fits = "n".repeat(mpmscope::api::routes::MAX_NAME_CHARS);
    let reply = app.post_json(SIM, &json!({"plant": "wood-berry", "n_samples": 100, "name": fits})).await;
    assert_eq!(reply.status, StatusCode::ACCEPTED, "{}", reply.text());
}

#[tokio::test]
async fn a_sample_index_that_repeats_or_goes_back_is_refused_at_its_line() {
    let app = TestApp::new();
    for (csv, line) in
        [("k,r1,u1,y1\n0,1,2,3\n2,1,2,3\n1,1,2,3\n3,1,2,3\n", "line 4"), ("k,r1,u1,y1\n0,1,2,3\n0,1,2,3\n", "line 3")]
    {
        let reply = app.upload_csv(csv).await;
        assert_error(&reply, StatusCode::UNPROCESSABLE_ENTITY, "time_not_increasing", Some("k"));
        assert!(reply.json()["error"]["message"].as_str().unwrap().starts_with(line), "{}", reply.text());
    }
    let reply = app.upload_csv("t,r1,u1,y1\n0,1,2,3\n0.5,1,2,3\n0.25,1,2,3\n").await;
    assert_error(&reply, StatusCode::UNPROCESSABLE_ENTITY, "time_not_increasing", Some("t"));
}

#[tokio::test]
async fn a_simulation_that_cannot_run_is_refused_at_submission_naming_the_field() {
    let app = TestApp::new();
    for (mismatch, field) in [
        (json!({"submodel": "G11", "delay": -5}), "mismatches[0].delay"),
        (json!({"submodel": "G11", "tau": 1e-300}), "mismatches[0].tau"),
    ] {
        let reply =
            app.post_json(SIM, &json!({"plant": "wood-berry", "mismatches": [mismatch], "n_samples": 300})).await;
        assert_error(&reply, StatusCode::UNPROCESSABLE_ENTITY, "invalid_simulation", Some(field));
        assert!(reply.text().len() < 1000, "the message stays short: {}", reply.text());
    }
    let reply = app.post_json(SIM, &json!({"plant": {"ts": 1, "submodels": [[{"gain": 1, "tau": 1e-300}]]}})).await;
    assert_error(&reply, StatusCode::UNPROCESSABLE_ENTITY, "invalid_simulation", Some("plant.submodels[0][0].tau"));
    assert_eq!(app.get(SIM).await.json()["total"], 0, "nothing was queued");
}

#[tokio::test]
async fn an_error_the_router_makes_itself_keeps_the_json_shape() {
    let app = TestApp::new();
    let reply = app.call_with(Method::PUT, "/healthz", &[], Body::empty()).await;
    assert_error(&reply, StatusCode::METHOD_NOT_ALLOWED, "method_not_allowed", None);
}
