//! Malformed and unacceptable requests, table-driven: each gets its documented status and
//! error code, the error JSON shape, and never a 500.

mod api_support;

use api_support::*;
use axum::body::Body;
use axum::http::{Method, StatusCode};

/// One malformed request and what it must get.
struct Case {
    what: &'static str,
    method: Method,
    path: &'static str,
    content_type: Option<&'static str>,
    /// `{ds}` is replaced by a 2×2 dataset's id, `{small}` by a 30-sample one's.
    body: Vec<u8>,
    status: StatusCode,
    code: &'static str,
    field: Option<&'static str>,
}

#[allow(clippy::too_many_arguments)] // one row of the table, read in place
fn case(
    what: &'static str,
    method: Method,
    path: &'static str,
    content_type: Option<&'static str>,
    body: impl Into<Vec<u8>>,
    status: u16,
    code: &'static str,
    field: Option<&'static str>,
) -> Case {
    let status = StatusCode::from_u16(status).expect("a valid status");
    Case { what, method, path, content_type, body: body.into(), status, code, field }
}

const JSON: Option<&str> = Some("application/json");
const CSV: Option<&str> = Some("text/csv");
const SIM: &str = "/api/v1/simulations";
const AN: &str = "/api/v1/analyses";
const DS: &str = "/api/v1/datasets";

fn post_json(
    what: &'static str,
    path: &'static str,
    body: &str,
    status: u16,
    code: &'static str,
    field: Option<&'static str>,
) -> Case {
    case(what, Method::POST, path, JSON, body.as_bytes().to_vec(), status, code, field)
}

fn post_csv(what: &'static str, body: &[u8], status: u16, code: &'static str, field: Option<&'static str>) -> Case {
    case(what, Method::POST, DS, CSV, body.to_vec(), status, code, field)
}

fn get(what: &'static str, path: &'static str, status: u16, code: &'static str, field: Option<&'static str>) -> Case {
    case(what, Method::GET, path, None, Vec::new(), status, code, field)
}

fn cases() -> Vec<Case> {
    let (form_type, no_file) = multipart(&[("name", None, b"x")]);
    let form_type: &'static str = Box::leak(form_type.into_boxed_str());
    let (_, bad_columns) =
        multipart(&[("file", Some("a.csv"), b"r1,u1,y1\n1,2,3\n1,2,3\n"), ("columns", None, b"{\"r\":")]);
    let (_, unknown_part) =
        multipart(&[("file", Some("a.csv"), b"r1,u1,y1\n1,2,3\n1,2,3\n"), ("comment", None, b"hi")]);
    let (_, typo_columns) = multipart(&[
        ("file", Some("a.csv"), b"r1,u1,y1\n1,2,3\n1,2,3\n"),
        ("columns", None, br#"{"r":["a"],"u":["b"],"y":["c"],"tme":"t"}"#),
    ]);
    vec![
        // ---- JSON syntax and shape ----
        post_json("truncated JSON", SIM, "{", 400, "malformed_json", None),
        post_json("trailing garbage", SIM, r#"{"plant":"wood-berry"} x"#, 400, "malformed_json", None),
        post_json("empty JSON body", SIM, "", 400, "malformed_json", None),
        post_json(
            "unknown top-level field",
            SIM,
            r#"{"plant":"wood-berry","bogus":1}"#,
            422,
            "unknown_field",
            Some("bogus"),
        ),
        post_json(
            "unknown field in a mismatch",
            SIM,
            r#"{"plant":"wood-berry","mismatches":[{"submodel":"G11","gian":0.7}]}"#,
            422,
            "unknown_field",
            Some("mismatches[0].gian"),
        ),
        post_json(
            "unknown field in an inline model",
            SIM,
            r#"{"plant":{"ts":1,"submodels":[[{"gain":1,"tua":3}]]}}"#,
            422,
            "unknown_field",
            Some("plant.submodels[0][0].tua"),
        ),
        post_json("missing plant", SIM, "{}", 422, "missing_field", Some("plant")),
        post_json(
            "n_samples of the wrong type",
            SIM,
            r#"{"plant":"wood-berry","n_samples":"many"}"#,
            422,
            "invalid_type",
            Some("n_samples"),
        ),
        post_json("negative seed", SIM, r#"{"plant":"wood-berry","seed":-1}"#, 422, "invalid_value", Some("seed")),
        post_json("an array instead of an object", SIM, "[1,2]", 422, "invalid_type", None),
        post_json("plant of the wrong type", SIM, r#"{"plant":42}"#, 422, "invalid_type", Some("plant")),
        case(
            "simulation sent as text/plain",
            Method::POST,
            SIM,
            Some("text/plain"),
            br#"{"plant":"wood-berry"}"#.to_vec(),
            415,
            "unsupported_media_type",
            None,
        ),
        case(
            "simulation without a content type",
            Method::POST,
            SIM,
            None,
            br#"{"plant":"wood-berry"}"#.to_vec(),
            415,
            "unsupported_media_type",
            None,
        ),
        // ---- simulation semantics ----
        post_json("unknown preset", SIM, r#"{"plant":"no-such-column"}"#, 422, "unknown_plant", Some("plant")),
        post_json(
            "negative time constant",
            SIM,
            r#"{"plant":{"ts":1,"submodels":[[{"gain":1,"tau":1},{"gain":1,"tau":-2}]]}}"#,
            422,
            "invalid_model",
            Some("plant.submodels[0][1].tau"),
        ),
        post_json(
            "zero sample time",
            SIM,
            r#"{"plant":{"ts":0,"submodels":[[{"gain":1}]]}}"#,
            422,
            "invalid_model",
            Some("plant.ts"),
        ),
        post_json(
            "ragged model",
            SIM,
            r#"{"plant":{"ts":1,"submodels":[[{"gain":1}],[]]}}"#,
            422,
            "invalid_model",
            Some("plant.submodels"),
        ),
        post_json(
            "plant and model of different sizes",
            SIM,
            r#"{"plant":"ogunnaike-ray","model":"wood-berry"}"#,
            422,
            "invalid_simulation",
            Some("plant"),
        ),
        post_json(
            "mismatch outside the matrix",
            SIM,
            r#"{"plant":"wood-berry","mismatches":[{"submodel":"G31","gain":0.5}]}"#,
            422,
            "invalid_value",
            Some("mismatches[0].submodel"),
        ),
        post_json(
            "mismatch that changes nothing",
            SIM,
            r#"{"plant":"wood-berry","mismatches":[{"submodel":"G11"}]}"#,
            422,
            "invalid_value",
            Some("mismatches[0]"),
        ),
        post_json(
            "mismatch with a negative time-constant factor",
            SIM,
            r#"{"plant":"wood-berry","mismatches":[{"submodel":"G12","tau":-1}]}"#,
            422,
            "invalid_simulation",
            Some("mismatches[0].tau"),
        ),
        post_json(
            "no samples",
            SIM,
            r#"{"plant":"wood-berry","n_samples":0}"#,
            422,
            "invalid_simulation",
            Some("n_samples"),
        ),
        post_json(
            "too many samples",
            SIM,
            r#"{"plant":"wood-berry","n_samples":100000000}"#,
            422,
            "limit_exceeded",
            Some("n_samples"),
        ),
        post_json(
            "noise for one output of two",
            SIM,
            r#"{"plant":"wood-berry","noise":{"sigma":[0.1]}}"#,
            422,
            "invalid_simulation",
            Some("noise.sigma"),
        ),
        post_json(
            "a disturbance step past the last sample",
            SIM,
            r#"{"plant":"wood-berry","n_samples":100,"disturbance":{"signal":{"kind":"steps","steps":[{"at":100,"size":0.05}]}}}"#,
            422,
            "invalid_simulation",
            Some("disturbance.signal.steps"),
        ),
        post_json(
            "a random walk of negative sigma",
            SIM,
            r#"{"plant":"wood-berry","disturbance":{"signal":{"kind":"random_walk","sigma":-0.001}}}"#,
            422,
            "invalid_simulation",
            Some("disturbance.signal.sigma"),
        ),
        post_json(
            "a disturbance PRBS of zero band",
            SIM,
            r#"{"plant":"wood-berry","disturbance":{"signal":{"kind":"prbs","band":0,"levels":[-0.1,0.1]}}}"#,
            422,
            "invalid_simulation",
            Some("disturbance.signal.band"),
        ),
        post_json(
            "a disturbance series shorter than the run",
            SIM,
            r#"{"plant":"wood-berry","n_samples":50,"disturbance":{"signal":{"kind":"series","values":[0.0,0.1]}}}"#,
            422,
            "invalid_simulation",
            Some("disturbance.signal.values"),
        ),
        post_json(
            "a disturbance of an unknown kind",
            SIM,
            r#"{"plant":"wood-berry","disturbance":{"signal":{"kind":"ramp","slope":1}}}"#,
            422,
            "invalid_value",
            Some("disturbance.signal.kind"),
        ),
        post_json(
            "a disturbance signal with a field of another kind",
            SIM,
            r#"{"plant":"wood-berry","disturbance":{"signal":{"kind":"random_walk","sigma":0.001,"band":0.1}}}"#,
            422,
            "unknown_field",
            Some("disturbance.signal.band"),
        ),
        post_json(
            "a disturbance without a path on a plant with no default one",
            SIM,
            r#"{"plant":"ogunnaike-ray","disturbance":{"signal":{"kind":"random_walk","sigma":0.001}}}"#,
            422,
            "invalid_value",
            Some("disturbance.path"),
        ),
        post_json(
            "a disturbance path with one row for two outputs",
            SIM,
            r#"{"plant":"wood-berry","disturbance":{"signal":{"kind":"random_walk","sigma":0.001},"path":[[{"gain":1,"tau":5}]]}}"#,
            422,
            "invalid_value",
            Some("disturbance.path"),
        ),
        post_json(
            "a disturbance path of negative time constant",
            SIM,
            r#"{"plant":"wood-berry","disturbance":{"signal":{"kind":"random_walk","sigma":0.001},"path":[[{"gain":1,"tau":5}],[{"gain":1,"tau":-5}]]}}"#,
            422,
            "invalid_model",
            Some("disturbance.path[1][0].tau"),
        ),
        post_json(
            "prediction horizon past the limit",
            SIM,
            r#"{"plant":"wood-berry","mpc":{"prediction_horizon":100000}}"#,
            422,
            "limit_exceeded",
            Some("mpc.prediction_horizon"),
        ),
        post_json(
            "zero control horizon",
            SIM,
            r#"{"plant":"wood-berry","mpc":{"control_horizon":0}}"#,
            422,
            "invalid_simulation",
            Some("mpc.control_horizon"),
        ),
        // ---- analyses ----
        post_json(
            "unknown dataset",
            AN,
            r#"{"dataset_id":"ds_missing","model":"wood-berry"}"#,
            404,
            "dataset_not_found",
            Some("dataset_id"),
        ),
        post_json(
            "model and data of different sizes",
            AN,
            r#"{"dataset_id":"{ds}","model":"ogunnaike-ray"}"#,
            422,
            "dimension_mismatch",
            Some("model.submodels"),
        ),
        post_json(
            "family alpha of zero",
            AN,
            r#"{"dataset_id":"{ds}","model":"wood-berry","family_alpha":0}"#,
            422,
            "invalid_value",
            Some("family_alpha"),
        ),
        post_json(
            "too few samples for the model",
            AN,
            r#"{"dataset_id":"{small}","model":"wood-berry"}"#,
            422,
            "too_few_samples",
            Some("dataset_id"),
        ),
        post_json(
            "identification fraction above 1",
            AN,
            r#"{"dataset_id":"{ds}","model":"wood-berry","identification_fraction":1.5}"#,
            422,
            "invalid_value",
            Some("identification_fraction"),
        ),
        post_json(
            "unknown analysis option",
            AN,
            r#"{"dataset_id":"{ds}","model":"wood-berry","max_order":12}"#,
            422,
            "unknown_field",
            Some("max_order"),
        ),
        post_json(
            "unknown analysis method",
            AN,
            r#"{"dataset_id":"{ds}","model":"wood-berry","method":"magic"}"#,
            422,
            "invalid_value",
            Some("method"),
        ),
        post_json(
            "fraction of the wrong type",
            AN,
            r#"{"dataset_id":"{ds}","model":"wood-berry","identification_fraction":"half"}"#,
            422,
            "invalid_type",
            Some("identification_fraction"),
        ),
        post_json(
            "model denominator past the order limit",
            AN,
            r#"{"dataset_id":"{ds}","model":{"ts":1,"submodels":[[{"num":[1],"den":[1,5,10,10,5,1]}]]}}"#,
            422,
            "limit_exceeded",
            Some("model.submodels[0][0].den"),
        ),
        post_json("analysis without a model", AN, r#"{"dataset_id":"{ds}"}"#, 422, "missing_field", Some("model")),
        post_json(
            "operating point of the wrong size",
            AN,
            r#"{"dataset_id":"{ds}","model":"wood-berry","preparation":{"operating_point":{"inputs":[1.95],"outputs":[96,0.5]}}}"#,
            422,
            "invalid_value",
            Some("preparation.operating_point.inputs"),
        ),
        post_json(
            "units that are no choice",
            AN,
            r#"{"dataset_id":"{ds}","model":"wood-berry","preparation":{"units":"metric"}}"#,
            422,
            "invalid_value",
            Some("preparation.units"),
        ),
        // ---- CSV ----
        post_csv("ragged row", b"r1,u1,y1\n1,2,3\n1,2\n", 422, "ragged_row", Some("csv")),
        post_csv("non-numeric cell", b"r1,u1,y1\n1,2,3\n1,abc,3\n", 422, "not_numeric", Some("u1")),
        post_csv(
            "time that is neither a number nor a timestamp",
            b"t,r1,u1,y1\n0,1,2,3\nnoon,1,2,3\n",
            422,
            "invalid_time",
            Some("t"),
        ),
        post_csv("infinite cell", b"r1,u1,y1\n1,2,3\ninf,2,3\n", 422, "not_finite", Some("r1")),
        post_csv("no output columns", b"r1,u1\n1,2\n1,2\n", 422, "missing_column", Some("y")),
        post_csv("gap in the numbering", b"r1,r2,u1,y1,y3\n1,1,2,3,3\n1,1,2,3,3\n", 422, "missing_column", Some("y2")),
        post_csv(
            "setpoints and outputs disagree",
            b"r1,u1,y1,y2\n1,2,3,4\n1,2,3,4\n",
            422,
            "channel_mismatch",
            Some("r2"),
        ),
        post_csv("a single row", b"r1,u1,y1\n1,2,3\n", 422, "too_few_samples", Some("csv")),
        post_csv("empty body", b"", 400, "empty_csv", Some("csv")),
        post_csv(
            "unknown column without a mapping",
            b"r1,u1,y1,flow\n1,2,3,4\n1,2,3,4\n",
            422,
            "unknown_column",
            Some("flow"),
        ),
        post_csv("header that is not UTF-8", b"r1,u1,y\xff\n1,2,3\n", 400, "malformed_csv", Some("csv")),
        case(
            "CSV sent as JSON",
            Method::POST,
            DS,
            JSON,
            b"r1,u1,y1\n1,2,3\n".to_vec(),
            415,
            "unsupported_media_type",
            None,
        ),
        case(
            "incomplete query mapping",
            Method::POST,
            "/api/v1/datasets?r=SP1",
            CSV,
            b"SP1\n1\n".to_vec(),
            400,
            "invalid_query",
            Some("u"),
        ),
        case(
            "unknown query parameter",
            Method::POST,
            "/api/v1/datasets?colour=red",
            CSV,
            b"r1,u1,y1\n1,2,3\n1,2,3\n".to_vec(),
            400,
            "invalid_query",
            None,
        ),
        case(
            "mapping names a missing column",
            Method::POST,
            "/api/v1/datasets?r=SP&u=MV&y=PV9",
            CSV,
            b"SP,MV,PV\n1,2,3\n1,2,3\n".to_vec(),
            422,
            "missing_column",
            Some("columns.y"),
        ),
        case("form without a file", Method::POST, DS, Some(form_type), no_file, 422, "missing_field", Some("file")),
        case(
            "form with broken columns JSON",
            Method::POST,
            DS,
            Some(form_type),
            bad_columns,
            400,
            "malformed_json",
            None,
        ),
        case(
            "form with a typo in columns",
            Method::POST,
            DS,
            Some(form_type),
            typo_columns,
            422,
            "unknown_field",
            Some("columns.tme"),
        ),
        case(
            "form with an unknown part",
            Method::POST,
            DS,
            Some(form_type),
            unknown_part,
            422,
            "unknown_field",
            Some("comment"),
        ),
        case(
            "multipart without a boundary",
            Method::POST,
            DS,
            Some("multipart/form-data"),
            b"x".to_vec(),
            400,
            "malformed_multipart",
            None,
        ),
        // ---- ids, routes, methods, paging ----
        get("unknown dataset id", "/api/v1/datasets/ds_nope", 404, "dataset_not_found", None),
        get("unknown dataset id for CSV", "/api/v1/datasets/ds_nope/csv", 404, "dataset_not_found", None),
        get("unknown simulation id", "/api/v1/simulations/sim_nope", 404, "simulation_not_found", None),
        get("unknown analysis id", "/api/v1/analyses/an_nope", 404, "analysis_not_found", None),
        get("unknown plant", "/api/v1/plants/nope", 404, "plant_not_found", None),
        get("unknown route", "/api/v1/nowhere", 404, "not_found", None),
        case("wrong method", Method::PUT, DS, CSV, b"r1,u1,y1\n".to_vec(), 405, "method_not_allowed", None),
        get("zero page size", "/api/v1/datasets?limit=0", 400, "invalid_query", Some("limit")),
        get("non-numeric page size", "/api/v1/simulations?limit=abc", 400, "invalid_query", None),
        case(
            "delete unknown dataset",
            Method::DELETE,
            "/api/v1/datasets/ds_nope",
            None,
            Vec::new(),
            404,
            "dataset_not_found",
            None,
        ),
        // ---- plants ----
        post_json(
            "plant name with spaces",
            "/api/v1/plants",
            r#"{"name":"my plant","model":{"ts":1,"submodels":[[{"gain":1}]]}}"#,
            422,
            "invalid_name",
            Some("name"),
        ),
        post_json(
            "plant named like a preset",
            "/api/v1/plants",
            r#"{"name":"wood-berry","model":{"ts":1,"submodels":[[{"gain":1}]]}}"#,
            409,
            "plant_exists",
            Some("name"),
        ),
        post_json(
            "plant with an improper model",
            "/api/v1/plants",
            r#"{"name":"p","model":{"ts":1,"submodels":[[{"num":[1,0,0],"den":[1,1]}]]}}"#,
            422,
            "invalid_model",
            Some("model.submodels[0][0].num"),
        ),
        case(
            "delete a preset",
            Method::DELETE,
            "/api/v1/plants/wood-berry",
            None,
            Vec::new(),
            409,
            "preset_read_only",
            None,
        ),
    ]
}

#[tokio::test]
async fn every_malformed_request_gets_its_status_and_code_and_never_a_500() {
    // An order limit below the fifth-order model of one case; the presets are first order.
    let app = TestApp::with(|s| s.max_order = 4);
    let ds = app.upload_csv(FIXTURE_CSV).await.json()["id"].as_str().unwrap().to_string();
    let small_rows: String = (0..12).map(|k| format!("1,1,{k},{},2,2\n", k % 3)).collect();
    let small =
        app.upload_csv(&format!("r1,r2,u1,u2,y1,y2\n{small_rows}")).await.json()["id"].as_str().unwrap().to_string();
    let cases = cases();
    assert!(cases.len() >= 30, "the table has {} cases", cases.len());
    let mut failures = Vec::new();
    for case in &cases {
        let body = String::from_utf8(case.body.clone())
            .map(|text| text.replace("{ds}", &ds).replace("{small}", &small).into_bytes())
            .unwrap_or_else(|_| case.body.clone());
        // Forms go as the dashboard sends them; their refusal without the header is tested
        // with the other cross-site rules.
        let mut headers: Vec<(&str, &str)> = case.content_type.map(|c| ("content-type", c)).into_iter().collect();
        if case.content_type.is_some_and(|c| c.starts_with("multipart/")) {
            headers.push(FORM_HEADER);
        }
        let reply = app.call_with(case.method.clone(), case.path, &headers, Body::from(body)).await;
        assert!(reply.status.as_u16() < 500, "{}: {} {}", case.what, reply.status, reply.text());
        let Ok(json) = serde_json::from_slice::<serde_json::Value>(&reply.body) else {
            failures.push(format!("{}: not JSON: {}", case.what, reply.text()));
            continue;
        };
        let error = &json["error"];
        let field = error["field"].as_str();
        let shaped = error["message"].is_string() && error.get("field").is_some();
        if reply.status != case.status
            || error["code"] != case.code
            || !shaped
            || (case.field.is_some() && field != case.field)
        {
            failures.push(format!(
                "{}: expected {} {} field {:?}, got {} {}",
                case.what,
                case.status,
                case.code,
                case.field,
                reply.status,
                reply.text()
            ));
        }
    }
    assert!(failures.is_empty(), "{} of {} cases failed:\n{}", failures.len(), cases.len(), failures.join("\n"));
}

#[tokio::test]
async fn an_oversized_body_gets_413_in_the_error_json() {
    let app = TestApp::with(|s| s.max_body_bytes = 64 * 1024);
    let big: String =
        std::iter::once("r1,u1,y1\n".to_string()).chain((0..20_000).map(|k| format!("1,{k},{k}\n"))).collect();
    assert!(big.len() > 64 * 1024);
    let reply = app.upload_csv(&big).await;
    assert_eq!(reply.status, StatusCode::PAYLOAD_TOO_LARGE);
    assert_eq!(reply.json()["error"]["code"], "payload_too_large");
    let (content_type, form) = multipart(&[("file", Some("big.csv"), big.as_bytes())]);
    let reply = app.post_form(DS, &content_type, form).await;
    assert_eq!(reply.status, StatusCode::PAYLOAD_TOO_LARGE);
    assert_eq!(reply.json()["error"]["code"], "payload_too_large");
    let json_body = format!(r#"{{"plant":"wood-berry","name":"{}"}}"#, "x".repeat(70 * 1024));
    let reply = app.call(Method::POST, SIM, JSON, json_body).await;
    assert_eq!(reply.status, StatusCode::PAYLOAD_TOO_LARGE);
    assert_eq!(reply.json()["error"]["code"], "payload_too_large");
}

/// Everything logged while it lives, as text.
#[derive(Clone, Default)]
struct CapturedLog(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for CapturedLog {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(bytes);
        Ok(bytes.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl CapturedLog {
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap()).into_owned()
    }
}

#[tokio::test]
async fn a_full_queue_answers_503_with_retry_after() {
    let log = CapturedLog::default();
    let writer = log.clone();
    let subscriber = tracing_subscriber::fmt().with_ansi(false).with_writer(move || writer.clone()).finish();
    // The test runtime has one thread, so the handlers log where this subscriber is the default.
    let _logging = tracing::subscriber::set_default(subscriber);
    // One worker held by the first analysis, room for one more in the queue: the third and
    // later submissions find the queue full whatever the scheduling.
    let app = TestApp::with(|s| {
        s.workers = 1;
        s.queue_capacity = 1;
    });
    let rows: String = (0..200).map(|k| format!("1,{},{}\n", k % 7, k % 5)).collect();
    let ds = app.upload_csv(&format!("r1,u1,y1\n{rows}")).await.json()["id"].as_str().unwrap().to_string();
    let held =
        serde_json::json!({"dataset_id": ds, "model": {"ts": 1, "inputs": [HOLD_INPUT], "submodels": [[{"gain": 1}]]}});
    let first = app.post_json(AN, &held).await;
    assert_eq!(first.status, StatusCode::ACCEPTED);
    while app.get(&first.location()).await.json()["status"] != "running" {
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    }
    let mut replies = vec![first];
    for _ in 0..3 {
        replies.push(app.post_json(AN, &held).await);
    }
    let statuses: Vec<StatusCode> = replies.iter().map(|r| r.status).collect();
    assert_eq!(
        statuses,
        [StatusCode::ACCEPTED, StatusCode::ACCEPTED, StatusCode::SERVICE_UNAVAILABLE, StatusCode::SERVICE_UNAVAILABLE]
    );
    let busy = &replies[3];
    assert_eq!(busy.json()["error"]["code"], "busy");
    let message = busy.json()["error"]["message"].as_str().unwrap().to_string();
    assert!(message.contains("queue") && !message.contains("internal"), "the 503 says why: {message}");
    let logged = log.text();
    assert!(logged.contains("WARN") && !logged.contains("ERROR"), "a full queue is no error:\n{logged}");
    let retry_after = busy.headers.get("retry-after").expect("a Retry-After header");
    assert!(retry_after.to_str().unwrap().parse::<u64>().unwrap() >= 1);
    release_held();
    for reply in replies.iter().filter(|r| r.status == StatusCode::ACCEPTED) {
        assert_eq!(app.finished(&reply.location()).await["status"], "succeeded");
    }
    assert_eq!(app.get("/api/v1/analyses").await.json()["total"], 2, "refused jobs are not stored");
}
