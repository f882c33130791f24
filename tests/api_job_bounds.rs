//! Issue 13: no simulation or analysis request may take the service down. Whatever a job would
//! cost is checked before it is accepted, and property tests throw extreme numbers at every
//! numeric field of the simulation request and of the analysis request (its model, fractions
//! and the paper method's options) through the in-process router.

mod api_support;

use api_support::*;
use axum::http::StatusCode;
use proptest::prelude::*;
use serde_json::{Value, json};
use std::time::{Duration, Instant};

/// Posts `request` and returns the status and the error's code and field when refused.
async fn refusal(app: &TestApp, request: &Value) -> (StatusCode, Value) {
    let reply = app.post_json("/api/v1/simulations", request).await;
    let body = reply.json();
    (reply.status, body["error"].clone())
}

fn wood_berry_with(ts: f64, g11: Value) -> Value {
    json!({"ts": ts, "submodels": [
        [g11, {"gain": -18.9, "tau": 21.0, "delay": 3.0}],
        [{"gain": 6.6, "tau": 10.9, "delay": 7.0}, {"gain": -19.4, "tau": 14.4, "delay": 3.0}]]})
}

#[tokio::test]
async fn a_mismatch_delay_of_ten_million_is_refused_before_it_is_queued_naming_the_mismatch() {
    let app = TestApp::new();
    let request = json!({"plant": "wood-berry", "mismatches": [{"submodel": "G12", "delay": 1e7}], "n_samples": 300});
    let (status, error) = refusal(&app, &request).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{error}");
    assert_eq!(
        (error["code"].as_str(), error["field"].as_str()),
        (Some("limit_exceeded"), Some("mismatches[0].delay"))
    );
    assert!(error["message"].as_str().unwrap().contains("10000003 samples"), "{error}");
    assert_eq!(app.get("/api/v1/simulations").await.json()["total"], 0, "nothing was queued");
}

#[tokio::test]
async fn a_plant_sampled_every_microsecond_with_ten_units_of_dead_time_is_refused_naming_the_delay() {
    let app = TestApp::new();
    let plant = wood_berry_with(1e-6, json!({"gain": 12.8, "tau": 16.7, "delay": 10.0}));
    let (status, error) = refusal(&app, &json!({"plant": plant, "n_samples": 300})).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{error}");
    assert_eq!(error["field"], "plant.submodels[0][0].delay");
}

#[tokio::test]
async fn a_negative_mismatch_delay_that_leaves_a_negative_dead_time_is_refused_up_front() {
    let app = TestApp::new();
    let request = json!({"plant": "wood-berry", "mismatches": [{"submodel": "G12", "delay": -5.0}], "n_samples": 300});
    let (status, error) = refusal(&app, &request).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{error}");
    assert_eq!(error["field"], "mismatches[0].delay");
}

#[tokio::test]
async fn a_time_constant_of_1e_300_is_refused_up_front_naming_the_field() {
    let app = TestApp::new();
    let mismatch = json!({"plant": "wood-berry", "mismatches": [{"submodel": "G11", "tau": 1e-300}], "n_samples": 300});
    let (status, error) = refusal(&app, &mismatch).await;
    assert_eq!((status, error["field"].as_str()), (StatusCode::UNPROCESSABLE_ENTITY, Some("mismatches[0].tau")));
    let plant = wood_berry_with(1.0, json!({"gain": 12.8, "tau": 1e-300, "delay": 1.0}));
    let (status, error) = refusal(&app, &json!({"plant": plant, "n_samples": 300})).await;
    assert_eq!(
        (status, error["field"].as_str()),
        (StatusCode::UNPROCESSABLE_ENTITY, Some("plant.submodels[0][0].tau"))
    );
}

#[tokio::test]
async fn a_controller_model_with_thousands_of_samples_of_dead_time_is_refused_for_its_state_dimension() {
    let app = TestApp::new();
    let model = wood_berry_with(1.0, json!({"gain": 12.8, "tau": 16.7, "delay": 5000.0}));
    let request = json!({"plant": "wood-berry", "model": model, "n_samples": 6000});
    let (status, error) = refusal(&app, &request).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{error}");
    assert_eq!(error["field"], "model.submodels[0][0].delay");
    assert!(error["message"].as_str().unwrap().contains("states"), "{error}");
}

#[tokio::test]
async fn a_plant_dead_time_of_thousands_of_samples_runs_as_a_delay_line() {
    let app = TestApp::new();
    let request =
        json!({"plant": "wood-berry", "mismatches": [{"submodel": "G12", "delay": 4000.0}], "n_samples": 4500});
    let started = Instant::now();
    let reply = app.post_json("/api/v1/simulations", &request).await;
    assert_eq!(reply.status, StatusCode::ACCEPTED, "{}", reply.text());
    let job = app.finished(&reply.location()).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    // The state-space plant took 11.3 s and 306 MB for this dead time.
    assert!(started.elapsed() < Duration::from_secs(5), "{:?}", started.elapsed());
}

/// Each of these once ran forever or reported on infinities: nalgebra's exponential of a lag
/// 10^50 times faster than the sampling, a count to 10^300 for the samples a delay of 1 at
/// ts = 1e-300 needs (the job's check; the submission's, which knows the record's length, refuses
/// it at once), and every method on the overflowing prediction of a gain of 1e308.
#[tokio::test]
async fn an_analysis_of_a_model_at_the_edge_of_floating_point_ends_with_its_answer_or_an_error_naming_the_model() {
    let app = TestApp::with_engine(std::sync::Arc::new(mpmscope::app::Numerics), |_| {});
    let dataset = app.upload_csv(G11_GAIN_CSV).await.json()["id"].clone();
    let request = |g11: Value, ts: f64| json!({"dataset_id": dataset, "model": wood_berry_with(ts, g11)});

    let fast_lag =
        app.post_json("/api/v1/analyses", &request(json!({"gain": 12.8, "tau": 1e-50, "delay": 1.0}), 1.0)).await;
    assert_eq!(fast_lag.status, StatusCode::ACCEPTED, "{}", fast_lag.text());
    let job = app.finished(&fast_lag.location()).await;
    assert_eq!(job["status"], "succeeded", "{job}");

    let long_delay =
        app.post_json("/api/v1/analyses", &request(json!({"gain": 12.8, "tau": 16.7, "delay": 1.0}), 1e-300)).await;
    assert_eq!(long_delay.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", long_delay.text());
    assert_eq!(long_delay.json()["error"]["code"], "too_few_samples");

    let huge_gain =
        app.post_json("/api/v1/analyses", &request(json!({"gain": 1e308, "tau": 16.7, "delay": 1.0}), 1.0)).await;
    assert_eq!(huge_gain.status, StatusCode::ACCEPTED, "{}", huge_gain.text());
    let job = app.finished(&huge_gain.location()).await;
    assert_eq!((job["status"].as_str(), job["error"]["code"].as_str()), (Some("failed"), Some("invalid_model")));
    assert_eq!(job["error"]["field"], "model", "{job}");
}

#[tokio::test]
async fn a_simulation_above_the_job_memory_limit_is_refused_naming_the_limit() {
    let app = TestApp::with(|settings| settings.max_job_bytes = 1_000_000);
    let (status, error) = refusal(&app, &json!({"plant": "wood-berry", "n_samples": 20_000})).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{error}");
    assert_eq!((error["code"].as_str(), error["field"].as_str()), (Some("limit_exceeded"), Some("n_samples")));
    assert!(error["message"].as_str().unwrap().contains("MPMSCOPE_MAX_JOB_BYTES"), "{error}");
    let (small, _) = refusal(&app, &json!({"plant": "wood-berry", "n_samples": 200})).await;
    assert_eq!(small, StatusCode::ACCEPTED);
}

/// Finite numbers from the harmless to the absurd, either sign.
fn extreme() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        Just(1e-300),
        Just(-1e-300),
        Just(f64::MIN_POSITIVE),
        Just(1e308),
        Just(-1e308),
        Just(-1.0),
        prop::num::f64::NORMAL,
    ]
}

/// Mostly an ordinary value from `ordinary`, one time in seven an extreme one: a case then
/// often has a single absurd field among sensible ones, which is what reaches deep into a run.
fn mostly(ordinary: std::ops::Range<f64>) -> impl Strategy<Value = f64> {
    prop_oneof![6 => ordinary, 1 => extreme()]
}

fn mostly_count(ordinary: std::ops::Range<u64>) -> impl Strategy<Value = u64> {
    prop_oneof![6 => ordinary, 1 => prop_oneof![Just(0), Just(3000), Just(100_000), Just(u64::MAX), any::<u64>()]]
}

prop_compose! {
    fn request()(
        ts in mostly(0.5..2.0), gain in mostly(-20.0..20.0), tau in mostly(1.0..30.0), delay in mostly(0.0..10.0),
        mismatch in (mostly(0.5..2.0), mostly(0.5..2.0), mostly(-1.0..5.0)),
        n_samples in mostly_count(50..400),
        sigma in (mostly(0.0..0.01), mostly(0.0..0.01)), colour in mostly(-0.9..0.9),
        walk in mostly(0.0..0.01),
        (prediction, control) in (mostly_count(10..40), mostly_count(1..10)),
        weights in (mostly(0.1..5.0), mostly(0.1..5.0)), slack in mostly(1.0..1e4),
    ) -> Value {
        json!({
            "plant": wood_berry_with(ts, json!({"gain": gain, "tau": tau, "delay": delay})),
            "mismatches": [{"submodel": "G12", "gain": mismatch.0, "tau": mismatch.1, "delay": mismatch.2}],
            "n_samples": n_samples,
            "noise": {"sigma": [sigma.0, sigma.1], "colour": colour},
            "disturbance": {"signal": {"kind": "random_walk", "sigma": walk}},
            "mpc": {"prediction_horizon": prediction, "control_horizon": control,
                    "output_weights": [weights.0, weights.1], "slack_weight": slack},
        })
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn no_simulation_request_gets_a_server_error_or_a_job_that_does_not_end(request in request()) {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
        runtime.block_on(async {
            let app = TestApp::with(|settings| settings.max_samples = 2000);
            let reply = app.post_json("/api/v1/simulations", &request).await;
            prop_assert!(!reply.status.is_server_error(), "{} for {request}: {}", reply.status, reply.text());
            if reply.status == StatusCode::ACCEPTED {
                let deadline = Instant::now() + Duration::from_secs(20);
                let job = loop {
                    let job = app.get(&reply.location()).await.json();
                    if job["status"] == "succeeded" || job["status"] == "failed" {
                        break job;
                    }
                    prop_assert!(Instant::now() < deadline, "still {} for {request}", job["status"]);
                    tokio::time::sleep(Duration::from_millis(5)).await;
                };
                if job["status"] == "failed" {
                    prop_assert!(job["error"]["code"].is_string() && job["error"]["message"].is_string(), "{job}");
                }
            } else {
                let body = reply.json();
                prop_assert!(reply.status.is_client_error(), "{}", reply.status);
                prop_assert!(body["error"]["code"].is_string(), "{body}");
            }
            prop_assert_eq!(app.get("/healthz").await.status, StatusCode::OK);
            Ok(())
        })?;
    }
}

prop_compose! {
    fn analysis_request()(
        ts in mostly(0.5..2.0), gain in mostly(5.0..20.0), tau in mostly(5.0..30.0), delay in mostly(0.0..3.0),
        identification_fraction in mostly(0.3..0.7), family_alpha in mostly(0.01..0.1),
        arx in (mostly_count(1..4), mostly_count(4..8)), fir in (mostly_count(1..5), mostly_count(5..15)),
        max_lag in mostly_count(5..40), limit_sigmas in mostly(1.0..5.0),
    ) -> Value {
        json!({
            "model": wood_berry_with(ts, json!({"gain": gain, "tau": tau, "delay": delay})),
            "identification_fraction": identification_fraction,
            "family_alpha": family_alpha,
            "paper": {"arx_orders": [arx.0, arx.1], "fir_orders": [fir.0, fir.1], "max_lag": max_lag,
                      "limit_sigmas": limit_sigmas},
        })
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn no_analysis_request_gets_a_server_error_or_a_job_that_does_not_end(mut request in analysis_request()) {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
        runtime.block_on(async {
            let app = TestApp::with_engine(std::sync::Arc::new(mpmscope::app::Numerics), |_| {});
            let uploaded = app.upload_csv(G11_GAIN_CSV).await;
            prop_assert_eq!(uploaded.status, StatusCode::CREATED);
            request["dataset_id"] = uploaded.json()["id"].clone();
            let reply = app.post_json("/api/v1/analyses", &request).await;
            prop_assert!(!reply.status.is_server_error(), "{} for {request}: {}", reply.status, reply.text());
            if reply.status == StatusCode::ACCEPTED {
                let deadline = Instant::now() + Duration::from_secs(60);
                let job = loop {
                    let job = app.get(&reply.location()).await.json();
                    if job["status"] == "succeeded" || job["status"] == "failed" {
                        break job;
                    }
                    prop_assert!(Instant::now() < deadline, "still {} for {request}", job["status"]);
                    tokio::time::sleep(Duration::from_millis(10)).await;
                };
                if job["status"] == "failed" {
                    prop_assert!(job["error"]["code"].is_string() && job["error"]["message"].is_string(), "{job}");
                }
            } else {
                let body = reply.json();
                prop_assert!(reply.status.is_client_error(), "{}", reply.status);
                prop_assert!(body["error"]["code"].is_string() && body["error"]["field"].is_string(), "{body}");
            }
            prop_assert_eq!(app.get("/healthz").await.status, StatusCode::OK);
            Ok(())
        })?;
    }
}
