//! The malformed-request corpus: a table of requests that the API must refuse, each with its
//! status, its error code and the field it names, all answered in the error JSON
//! `{"error":{"code","message","field"}}` and none with a 5xx.
//!
//! The table is data: builders make a request (`sim` wraps members into a Wood-Berry
//! simulation, `analysis` into an analysis of a stored dataset, `csv` posts an upload, …) and
//! `gets` states the refusal. `{ds}`, `{small}` and `{irregular}` in a path or body stand for
//! the ids of datasets stored before the cases run.

mod api_support;

use api_support::*;
use axum::body::Body;
use axum::http::{Method, StatusCode};
use std::collections::HashSet;

/// The server a case is sent to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Server {
    /// No token: writes are open.
    Open,
    /// A token is set: writes need `Authorization: Bearer TOKEN`.
    Token,
}

const TOKEN: &str = "s3cret-token";

/// A request of the corpus, as a builder.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Request {
    server: Server,
    method: Method,
    path: String,
    headers: Vec<(&'static str, String)>,
    body: Vec<u8>,
}

/// A malformed request and the refusal it must get; `field: None` means the answer names none.
struct Case {
    what: &'static str,
    request: Request,
    status: StatusCode,
    code: &'static str,
    field: Option<String>,
}

const SIM: &str = "/api/v1/simulations";
const AN: &str = "/api/v1/analyses";
const DS: &str = "/api/v1/datasets";
const PLANTS: &str = "/api/v1/plants";

fn request(method: Method, path: impl Into<String>) -> Request {
    Request { server: Server::Open, method, path: path.into(), headers: Vec::new(), body: Vec::new() }
}

fn get(path: impl Into<String>) -> Request {
    request(Method::GET, path)
}

fn json(path: impl Into<String>, body: impl Into<String>) -> Request {
    request(Method::POST, path).typed("application/json").body(body.into())
}

/// A Wood-Berry simulation with `members` added.
fn sim(members: &str) -> Request {
    json(SIM, format!(r#"{{"plant":"wood-berry",{members}}}"#))
}

/// A simulation of the inline `plant` (a model's JSON).
fn sim_plant(plant: &str) -> Request {
    json(SIM, format!(r#"{{"plant":{plant}}}"#))
}

/// An analysis of the 2×2 dataset against Wood-Berry with `members` added.
fn analysis(members: &str) -> Request {
    json(AN, format!(r#"{{"dataset_id":"{{ds}}","model":"wood-berry",{members}}}"#))
}

fn csv(body: impl Into<Vec<u8>>) -> Request {
    request(Method::POST, DS).typed("text/csv").body(body)
}

/// A 1×1 upload whose second row's `u1` cell is `cell`.
fn csv_cell(cell: &str) -> Request {
    csv(format!("r1,u1,y1\n1,2,3\n1,{cell},3\n"))
}

/// A 1×1 upload whose time column `column` holds `first` then `second`.
fn csv_times(column: &str, first: &str, second: &str) -> Request {
    csv(format!("{column},r1,u1,y1\n{first},1,2,3\n{second},1,2,3\n"))
}

/// A multipart upload with the header the dashboard sends.
fn form(parts: &[(&str, Option<&str>, &[u8])]) -> Request {
    let (content_type, body) = multipart(parts);
    request(Method::POST, DS).typed(&content_type).header(FORM_HEADER.0, FORM_HEADER.1).body(body)
}

/// A well-formed 1×1 CSV.
const ONE_BY_ONE: &[u8] = b"r1,u1,y1\n1,2,3\n1,2,4\n";

impl Request {
    fn typed(self, content_type: &str) -> Self {
        let mut request = self;
        request.headers.retain(|(name, _)| *name != "content-type");
        request.header("content-type", content_type)
    }

    fn header(mut self, name: &'static str, value: &str) -> Self {
        self.headers.push((name, value.to_string()));
        self
    }

    fn body(mut self, body: impl Into<Vec<u8>>) -> Self {
        self.body = body.into();
        self
    }

    fn on(mut self, server: Server) -> Self {
        self.server = server;
        self
    }

    fn gets(self, status: u16, code: &'static str, field: Option<&str>) -> Case {
        let status = StatusCode::from_u16(status).expect("a valid status");
        Case { what: "", request: self, status, code, field: field.map(str::to_string) }
    }
}

/// Names a case; the name is what a failure prints.
fn case(what: &'static str, case: Case) -> Case {
    Case { what, ..case }
}

fn json_shape_cases() -> Vec<Case> {
    vec![
        case("truncated JSON", json(SIM, "{").gets(400, "malformed_json", None)),
        case("trailing garbage", json(SIM, r#"{"plant":"wood-berry"} x"#).gets(400, "malformed_json", None)),
        case("empty JSON body", json(SIM, "").gets(400, "malformed_json", None)),
        case(
            "JSON opening with a byte-order mark",
            json(SIM, "\u{feff}{\"plant\":\"wood-berry\"}").gets(400, "malformed_json", None),
        ),
        case(
            "JSON that is not UTF-8",
            json(SIM, "").body(b"{\"plant\":\"wood\xff\"}".to_vec()).gets(400, "malformed_json", None),
        ),
        case(
            "a plant of arrays nested 1000 deep",
            json(SIM, format!(r#"{{"plant":{}{}}}"#, "[".repeat(1000), "]".repeat(1000))).gets(
                422,
                "invalid_type",
                Some("plant"),
            ),
        ),
        case("n_samples past f64", sim(r#""n_samples":1e400"#).gets(422, "invalid_value", Some("n_samples"))),
        case("null instead of an object", json(SIM, "null").gets(422, "invalid_type", None)),
        case("a string instead of an object", json(SIM, r#""wood-berry""#).gets(422, "invalid_type", None)),
        case("a number instead of an object", json(SIM, "42").gets(422, "invalid_type", None)),
        case("an array instead of an object", json(SIM, "[1,2]").gets(422, "invalid_type", None)),
        case(
            "a field given twice",
            json(SIM, r#"{"plant":"wood-berry","plant":"ogunnaike-ray"}"#).gets(422, "invalid_value", Some("plant")),
        ),
        case("unknown top-level field", sim(r#""bogus":1"#).gets(422, "unknown_field", Some("bogus"))),
        case(
            "unknown field in a mismatch",
            sim(r#""mismatches":[{"submodel":"G11","gian":0.7}]"#).gets(
                422,
                "unknown_field",
                Some("mismatches[0].gian"),
            ),
        ),
        case(
            "unknown field in an inline model",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1,"tua":3}]]}"#).gets(
                422,
                "unknown_field",
                Some("plant.submodels[0][0].tua"),
            ),
        ),
        case(
            "unknown field in the MPC tuning",
            sim(r#""mpc":{"horizon":10}"#).gets(422, "unknown_field", Some("mpc.horizon")),
        ),
        case(
            "unknown field in the noise",
            sim(r#""noise":{"sigma":[0.001,0.001],"color":0.5}"#).gets(422, "unknown_field", Some("noise.color")),
        ),
        case(
            "unknown field in the setpoints",
            sim(r#""setpoints":{"amplitude":3}"#).gets(422, "unknown_field", Some("setpoints.amplitude")),
        ),
        case(
            "unknown field in the disturbance",
            sim(r#""disturbance":{"signal":{"kind":"random_walk","sigma":0.001},"gain":2}"#).gets(
                422,
                "unknown_field",
                Some("disturbance.gain"),
            ),
        ),
        case(
            "unknown field in a disturbance step",
            sim(r#""disturbance":{"signal":{"kind":"steps","steps":[{"at":3,"size":1,"when":4}]}}"#).gets(
                422,
                "unknown_field",
                Some("disturbance.signal.steps[0].when"),
            ),
        ),
        case(
            "unknown field in the model's units",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1}]],"units":{"time":"min","flow":"kg"}}"#).gets(
                422,
                "unknown_field",
                Some("plant.units.flow"),
            ),
        ),
        case("missing plant", json(SIM, "{}").gets(422, "missing_field", Some("plant"))),
        case("noise without sigma", sim(r#""noise":{}"#).gets(422, "missing_field", Some("noise.sigma"))),
        case(
            "mismatch without a submodel",
            sim(r#""mismatches":[{"gain":0.5}]"#).gets(422, "missing_field", Some("mismatches[0].submodel")),
        ),
        case(
            "inline model without ts",
            sim_plant(r#"{"submodels":[[{"gain":1}]]}"#).gets(422, "missing_field", Some("plant.ts")),
        ),
        case(
            "inline model without submodels",
            sim_plant(r#"{"ts":1}"#).gets(422, "missing_field", Some("plant.submodels")),
        ),
        case(
            "disturbance signal without a kind",
            sim(r#""disturbance":{"signal":{"sigma":0.001}}"#).gets(
                422,
                "missing_field",
                Some("disturbance.signal.kind"),
            ),
        ),
        case(
            "a random walk without sigma",
            sim(r#""disturbance":{"signal":{"kind":"random_walk"}}"#).gets(
                422,
                "missing_field",
                Some("disturbance.signal.sigma"),
            ),
        ),
        case(
            "a PRBS disturbance of levels as a number",
            sim(r#""disturbance":{"signal":{"kind":"prbs","band":0.1,"levels":1}}"#).gets(
                422,
                "invalid_type",
                Some("disturbance.signal.levels"),
            ),
        ),
        case(
            "disturbance step without a size",
            sim(r#""disturbance":{"signal":{"kind":"steps","steps":[{"at":3}]}}"#).gets(
                422,
                "missing_field",
                Some("disturbance.signal.steps[0].size"),
            ),
        ),
        case("n_samples of the wrong type", sim(r#""n_samples":"many""#).gets(422, "invalid_type", Some("n_samples"))),
        case("negative n_samples", sim(r#""n_samples":-1"#).gets(422, "invalid_value", Some("n_samples"))),
        case("fractional n_samples", sim(r#""n_samples":1.5"#).gets(422, "invalid_type", Some("n_samples"))),
        case(
            "n_samples past u64",
            sim(r#""n_samples":18446744073709551616"#).gets(422, "invalid_type", Some("n_samples")),
        ),
        case("negative seed", sim(r#""seed":-1"#).gets(422, "invalid_value", Some("seed"))),
        case("seed past int64", sim(r#""seed":9223372036854775808"#).gets(422, "invalid_value", Some("seed"))),
        case("fractional seed", sim(r#""seed":0.5"#).gets(422, "invalid_type", Some("seed"))),
        case("seed as a string", sim(r#""seed":"1""#).gets(422, "invalid_type", Some("seed"))),
        case("plant of the wrong type", json(SIM, r#"{"plant":42}"#).gets(422, "invalid_type", Some("plant"))),
        case("plant null", json(SIM, r#"{"plant":null}"#).gets(422, "invalid_type", Some("plant"))),
        case("plant as an array", json(SIM, r#"{"plant":["wood-berry"]}"#).gets(422, "invalid_type", Some("plant"))),
        case(
            "mismatches as an object",
            sim(r#""mismatches":{"submodel":"G11","gain":0.5}"#).gets(422, "invalid_type", Some("mismatches")),
        ),
        case(
            "mismatch gain as a string",
            sim(r#""mismatches":[{"submodel":"G11","gain":"0.5"}]"#).gets(
                422,
                "invalid_type",
                Some("mismatches[0].gain"),
            ),
        ),
        case(
            "noise sigma as a number",
            sim(r#""noise":{"sigma":0.001}"#).gets(422, "invalid_type", Some("noise.sigma")),
        ),
        case(
            "noise sigma holding null",
            sim(r#""noise":{"sigma":[null,0.001]}"#).gets(422, "invalid_type", Some("noise.sigma[0]")),
        ),
        case("MPC tuning as an array", sim(r#""mpc":[10]"#).gets(422, "invalid_type", Some("mpc"))),
        case(
            "setpoint levels of three values",
            sim(r#""setpoints":{"levels":[[-1,0,1],[-1,1]]}"#).gets(422, "invalid_type", Some("setpoints.levels[0]")),
        ),
        case(
            "setpoint levels of one value",
            sim(r#""setpoints":{"levels":[[1],[-1,1]]}"#).gets(422, "invalid_value", Some("setpoints.levels[0]")),
        ),
        case(
            "negative prediction horizon",
            sim(r#""mpc":{"prediction_horizon":-5}"#).gets(422, "invalid_value", Some("mpc.prediction_horizon")),
        ),
        case(
            "disturbance step at a negative sample",
            sim(r#""disturbance":{"signal":{"kind":"steps","steps":[{"at":-1,"size":1}]}}"#).gets(
                422,
                "invalid_value",
                Some("disturbance.signal.steps[0].at"),
            ),
        ),
        case(
            "simulation sent as text/plain",
            sim("\"seed\":2").typed("text/plain").gets(415, "unsupported_media_type", Some("content-type")),
        ),
        case(
            "simulation without a content type",
            request(Method::POST, SIM).body(br#"{"plant":"wood-berry"}"#.to_vec()).gets(
                415,
                "unsupported_media_type",
                Some("content-type"),
            ),
        ),
        case(
            "simulation sent as XML",
            sim("\"seed\":3").typed("application/xml").gets(415, "unsupported_media_type", Some("content-type")),
        ),
        case(
            "simulation sent as a URL-encoded form",
            sim("\"seed\":4").typed("application/x-www-form-urlencoded").gets(
                415,
                "unsupported_media_type",
                Some("content-type"),
            ),
        ),
        case(
            "a content type that only starts like JSON",
            sim("\"seed\":5").typed("application/jsonx").gets(415, "unsupported_media_type", Some("content-type")),
        ),
        case(
            "a gzip-encoded JSON body",
            sim("\"seed\":6").header("content-encoding", "gzip").gets(
                415,
                "unsupported_media_type",
                Some("content-encoding"),
            ),
        ),
        case(
            "gzip bytes sent as JSON",
            json(SIM, "").body(vec![0x1f, 0x8b, 8, 0, 0, 0, 0, 0]).gets(
                415,
                "unsupported_media_type",
                Some("content-encoding"),
            ),
        ),
    ]
}

fn simulation_cases() -> Vec<Case> {
    let long_name = format!(r#""name":"{}""#, "x".repeat(60_000));
    let plant_name = format!(r#"{{"plant":"{}"}}"#, "p".repeat(60_000));
    vec![
        case("unknown preset", json(SIM, r#"{"plant":"no-such-column"}"#).gets(422, "unknown_plant", Some("plant"))),
        case("empty preset name", json(SIM, r#"{"plant":""}"#).gets(422, "unknown_plant", Some("plant"))),
        case("60 000-character plant name", json(SIM, plant_name).gets(422, "unknown_plant", Some("plant"))),
        case("unknown controller model", sim(r#""model":"no-such-model""#).gets(422, "unknown_plant", Some("model"))),
        case(
            "negative time constant",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1,"tau":1},{"gain":1,"tau":-2}]]}"#)
                .gets(422, "invalid_model", Some("plant.submodels[0][1].tau")),
        ),
        case("zero sample time", sim_plant(r#"{"ts":0,"submodels":[[{"gain":1}]]}"#).gets(422, "invalid_model", Some("plant.ts"))),
        case("negative sample time", sim_plant(r#"{"ts":-1,"submodels":[[{"gain":1}]]}"#).gets(422, "invalid_model", Some("plant.ts"))),
        case(
            "sample time as a string",
            sim_plant(r#"{"ts":"1","submodels":[[{"gain":1}]]}"#).gets(422, "invalid_type", Some("plant.ts")),
        ),
        case(
            "gain as a string",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":"big"}]]}"#).gets(422, "invalid_type", Some("plant.submodels[0][0].gain")),
        ),
        case(
            "negative dead time",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1,"tau":5,"delay":-1}]]}"#)
                .gets(422, "invalid_model", Some("plant.submodels[0][0].delay")),
        ),
        case(
            "time constant far below the sample time",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1,"tau":1e-9}]]}"#)
                .gets(422, "invalid_simulation", Some("plant.submodels[0][0].tau")),
        ),
        case(
            "time constant far above the sample time",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1,"tau":1e9}]]}"#)
                .gets(422, "invalid_simulation", Some("plant.submodels[0][0].tau")),
        ),
        case(
            "dead time past the limit",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1,"tau":5,"delay":1e6}]]}"#)
                .gets(422, "limit_exceeded", Some("plant.submodels[0][0].delay")),
        ),
        case("no submodel rows", sim_plant(r#"{"ts":1,"submodels":[]}"#).gets(422, "invalid_model", Some("plant.submodels"))),
        case("an empty submodel row", sim_plant(r#"{"ts":1,"submodels":[[]]}"#).gets(422, "invalid_model", Some("plant.submodels"))),
        case(
            "ragged model",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1}],[]]}"#).gets(422, "invalid_model", Some("plant.submodels")),
        ),
        case(
            "a submodel without a gain",
            sim_plant(r#"{"ts":1,"submodels":[[{}]]}"#).gets(422, "invalid_model", Some("plant.submodels[0][0].gain")),
        ),
        case(
            "a denominator of zeros",
            sim_plant(r#"{"ts":1,"submodels":[[{"num":[1],"den":[0,0]}]]}"#)
                .gets(422, "invalid_model", Some("plant.submodels[0][0].den")),
        ),
        case(
            "a numerator without a denominator",
            sim_plant(r#"{"ts":1,"submodels":[[{"num":[1]}]]}"#).gets(422, "invalid_model", Some("plant.submodels[0][0].den")),
        ),
        case(
            "a submodel mixing both forms",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1,"num":[1],"den":[1,1]}]]}"#)
                .gets(422, "invalid_model", Some("plant.submodels[0][0]")),
        ),
        case(
            "input names for another size",
            sim_plant(r#"{"ts":1,"inputs":["a","b"],"submodels":[[{"gain":1}]]}"#).gets(422, "invalid_model", Some("plant.inputs")),
        ),
        case(
            "operating point of another size",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1}]],"operating_point":{"inputs":[1,2],"outputs":[3]}}"#)
                .gets(422, "invalid_model", Some("plant.operating_point.inputs")),
        ),
        case(
            "a time unit that is none",
            sim_plant(r#"{"ts":1,"submodels":[[{"gain":1}]],"units":{"time":"fortnight"}}"#)
                .gets(422, "invalid_model", Some("plant.units.time")),
        ),
        case(
            "plant and model of different sample times",
            json(
                SIM,
                r#"{"plant":{"ts":1,"submodels":[[{"gain":1,"tau":5,"delay":1}]]},"model":{"ts":2,"submodels":[[{"gain":1,"tau":5,"delay":2}]]}}"#,
            )
            .gets(422, "invalid_simulation", Some("plant.ts")),
        ),
        case(
            "plant and model of different sizes",
            json(SIM, r#"{"plant":"ogunnaike-ray","model":"wood-berry"}"#).gets(422, "invalid_simulation", Some("plant")),
        ),
        case(
            "mismatch outside the matrix",
            sim(r#""mismatches":[{"submodel":"G31","gain":0.5}]"#).gets(422, "invalid_value", Some("mismatches[0].submodel")),
        ),
        case(
            "mismatch of no submodel name",
            sim(r#""mismatches":[{"submodel":"X11","gain":0.5}]"#).gets(422, "invalid_value", Some("mismatches[0].submodel")),
        ),
        case(
            "mismatch of row zero",
            sim(r#""mismatches":[{"submodel":"G01","gain":0.5}]"#).gets(422, "invalid_value", Some("mismatches[0].submodel")),
        ),
        case(
            "mismatch that changes nothing",
            sim(r#""mismatches":[{"submodel":"G11"}]"#).gets(422, "invalid_value", Some("mismatches[0]")),
        ),
        case(
            "the same submodel mismatched twice",
            sim(r#""mismatches":[{"submodel":"G11","gain":0.5},{"submodel":"G11","tau":2}]"#)
                .gets(422, "invalid_simulation", Some("mismatches[1]")),
        ),
        case(
            "mismatch with a negative time-constant factor",
            sim(r#""mismatches":[{"submodel":"G12","tau":-1}]"#).gets(422, "invalid_simulation", Some("mismatches[0].tau")),
        ),
        case(
            "mismatch with a zero time-constant factor",
            sim(r#""mismatches":[{"submodel":"G12","tau":0}]"#).gets(422, "invalid_simulation", Some("mismatches[0].tau")),
        ),
        case(
            "mismatch that makes the dead time negative",
            sim(r#""mismatches":[{"submodel":"G11","delay":-5}]"#).gets(422, "invalid_simulation", Some("mismatches[0].delay")),
        ),
        case(
            "mismatch that adds a dead time past the limit",
            sim(r#""mismatches":[{"submodel":"G11","delay":1e7}]"#).gets(422, "limit_exceeded", Some("mismatches[0].delay")),
        ),
        case(
            "mismatch whose gain overflows",
            sim(r#""mismatches":[{"submodel":"G11","gain":1e308}]"#).gets(422, "invalid_simulation", Some("mismatches[0].gain")),
        ),
        case("no samples", sim(r#""n_samples":0"#).gets(422, "invalid_simulation", Some("n_samples"))),
        case("one sample past the limit", sim(r#""n_samples":10001"#).gets(422, "limit_exceeded", Some("n_samples"))),
        case("too many samples", sim(r#""n_samples":100000000"#).gets(422, "limit_exceeded", Some("n_samples"))),
        case(
            "noise for one output of two",
            sim(r#""noise":{"sigma":[0.1]}"#).gets(422, "invalid_simulation", Some("noise.sigma")),
        ),
        case(
            "negative noise sigma",
            sim(r#""noise":{"sigma":[0.001,-0.001]}"#).gets(422, "invalid_simulation", Some("noise.sigma")),
        ),
        case(
            "noise colour on the unit circle",
            sim(r#""noise":{"sigma":[0.001,0.001],"colour":1}"#).gets(422, "invalid_simulation", Some("noise.colour")),
        ),
        case(
            "noise colour outside the unit circle",
            sim(r#""noise":{"sigma":[0.001,0.001],"colour":-1.5}"#).gets(422, "invalid_simulation", Some("noise.colour")),
        ),
        case("setpoint band of zero", sim(r#""setpoints":{"band":0}"#).gets(422, "invalid_simulation", Some("setpoints.band"))),
        case("setpoint band above one", sim(r#""setpoints":{"band":1.5}"#).gets(422, "invalid_simulation", Some("setpoints.band"))),
        case("negative setpoint band", sim(r#""setpoints":{"band":-0.1}"#).gets(422, "invalid_simulation", Some("setpoints.band"))),
        case(
            "setpoint levels for one output of two",
            sim(r#""setpoints":{"levels":[[-1,1]]}"#).gets(422, "invalid_simulation", Some("setpoints")),
        ),
        case(
            "setpoint series of one channel for two outputs",
            sim(r#""n_samples":10,"setpoints":{"series":[[0,0,0,0,0,1,1,1,1,1]]}"#).gets(422, "invalid_simulation", Some("setpoints")),
        ),
        case(
            "setpoint series shorter than the run",
            sim(r#""n_samples":10,"setpoints":{"series":[[1,2],[1,2]]}"#).gets(422, "invalid_simulation", Some("setpoints")),
        ),
        case(
            "setpoint series of channels of unequal length",
            sim(r#""setpoints":{"series":[[1,2,3],[1,2]]}"#).gets(422, "invalid_value", Some("setpoints.series")),
        ),
        case(
            "setpoint series and a band",
            sim(r#""setpoints":{"series":[[1],[1]],"band":0.1}"#).gets(422, "invalid_value", Some("setpoints")),
        ),
        case(
            "zero prediction horizon",
            sim(r#""mpc":{"prediction_horizon":0}"#).gets(422, "invalid_simulation", Some("mpc.prediction_horizon")),
        ),
        case(
            "prediction horizon past the limit",
            sim(r#""mpc":{"prediction_horizon":100000}"#).gets(422, "limit_exceeded", Some("mpc.prediction_horizon")),
        ),
        case("zero control horizon", sim(r#""mpc":{"control_horizon":0}"#).gets(422, "invalid_simulation", Some("mpc.control_horizon"))),
        case(
            "control horizon past the prediction horizon",
            sim(r#""mpc":{"prediction_horizon":10,"control_horizon":20}"#)
                .gets(422, "invalid_simulation", Some("mpc.control_horizon")),
        ),
        case(
            "negative input weight",
            sim(r#""mpc":{"input_weights":[0,-1]}"#).gets(422, "invalid_simulation", Some("mpc.input_weights[2]")),
        ),
        case(
            "input weights for one input of two",
            sim(r#""mpc":{"input_weights":[0]}"#).gets(422, "invalid_simulation", Some("mpc.input_weights")),
        ),
        case(
            "negative input-rate weight",
            sim(r#""mpc":{"input_rate_weights":[-0.1,0.1]}"#).gets(422, "invalid_simulation", Some("mpc.input_rate_weights[1]")),
        ),
        case(
            "output weights for three outputs of two",
            sim(r#""mpc":{"output_weights":[1,1,1]}"#).gets(422, "invalid_simulation", Some("mpc.output_weights")),
        ),
        case(
            "input-rate bounds that exclude zero",
            sim(r#""mpc":{"input_rate_bounds":[[1,2],[-1,1]]}"#).gets(422, "invalid_simulation", Some("mpc.input_rate_bounds[1]")),
        ),
        case(
            "input bounds low above high",
            sim(r#""mpc":{"input_bounds":[[5,-5],[null,null]]}"#).gets(422, "invalid_simulation", Some("mpc.input_bounds[1]")),
        ),
        case(
            "output bounds for one output of two",
            sim(r#""mpc":{"output_bounds":[[-1,1]]}"#).gets(422, "invalid_simulation", Some("mpc.output_bounds")),
        ),
        case("negative slack weight", sim(r#""mpc":{"slack_weight":-1}"#).gets(422, "invalid_simulation", Some("mpc.slack_weight"))),
        case(
            "a disturbance step past the last sample",
            sim(r#""n_samples":100,"disturbance":{"signal":{"kind":"steps","steps":[{"at":100,"size":0.05}]}}"#)
                .gets(422, "invalid_simulation", Some("disturbance.signal.steps")),
        ),
        case(
            "a random walk of negative sigma",
            sim(r#""disturbance":{"signal":{"kind":"random_walk","sigma":-0.001}}"#)
                .gets(422, "invalid_simulation", Some("disturbance.signal.sigma")),
        ),
        case(
            "a disturbance PRBS of zero band",
            sim(r#""disturbance":{"signal":{"kind":"prbs","band":0,"levels":[-0.1,0.1]}}"#)
                .gets(422, "invalid_simulation", Some("disturbance.signal.band")),
        ),
        case(
            "a disturbance PRBS of band above one",
            sim(r#""disturbance":{"signal":{"kind":"prbs","band":2,"levels":[-0.1,0.1]}}"#)
                .gets(422, "invalid_simulation", Some("disturbance.signal.band")),
        ),
        case(
            "a disturbance series shorter than the run",
            sim(r#""n_samples":50,"disturbance":{"signal":{"kind":"series","values":[0.0,0.1]}}"#)
                .gets(422, "invalid_simulation", Some("disturbance.signal.values")),
        ),
        case(
            "a disturbance of an unknown kind",
            sim(r#""disturbance":{"signal":{"kind":"ramp","slope":1}}"#).gets(422, "invalid_value", Some("disturbance.signal.kind")),
        ),
        case(
            "a disturbance signal with a field of another kind",
            sim(r#""disturbance":{"signal":{"kind":"random_walk","sigma":0.001,"band":0.1}}"#)
                .gets(422, "unknown_field", Some("disturbance.signal.band")),
        ),
        case(
            "a disturbance without a path on a plant with no default one",
            json(SIM, r#"{"plant":"ogunnaike-ray","disturbance":{"signal":{"kind":"random_walk","sigma":0.001}}}"#)
                .gets(422, "invalid_value", Some("disturbance.path")),
        ),
        case(
            "a disturbance path with one row for two outputs",
            sim(r#""disturbance":{"signal":{"kind":"random_walk","sigma":0.001},"path":[[{"gain":1,"tau":5}]]}"#)
                .gets(422, "invalid_value", Some("disturbance.path")),
        ),
        case(
            "a disturbance path row of two submodels",
            sim(r#""disturbance":{"signal":{"kind":"random_walk","sigma":0.001},"path":[[{"gain":1},{"gain":1}],[{"gain":1}]]}"#)
                .gets(422, "invalid_value", Some("disturbance.path[0]")),
        ),
        case(
            "a disturbance path of negative time constant",
            sim(r#""disturbance":{"signal":{"kind":"random_walk","sigma":0.001},"path":[[{"gain":1,"tau":5}],[{"gain":1,"tau":-5}]]}"#)
                .gets(422, "invalid_model", Some("disturbance.path[1][0].tau")),
        ),
        case("a 201-character name", sim(&format!(r#""name":"{}""#, "n".repeat(201))).gets(422, "too_long", Some("name"))),
        case("a 60 000-character name", sim(&long_name).gets(422, "too_long", Some("name"))),
        case("a name of the wrong type", sim(r#""name":7"#).gets(422, "invalid_type", Some("name"))),
    ]
}

fn analysis_cases() -> Vec<Case> {
    let long_id = format!(r#"{{"dataset_id":"{}","model":"wood-berry"}}"#, "d".repeat(60_000));
    vec![
        case(
            "unknown dataset",
            json(AN, r#"{"dataset_id":"ds_missing","model":"wood-berry"}"#).gets(404, "dataset_not_found", Some("dataset_id")),
        ),
        case(
            "empty dataset id",
            json(AN, r#"{"dataset_id":"","model":"wood-berry"}"#).gets(404, "dataset_not_found", Some("dataset_id")),
        ),
        case("60 000-character dataset id", json(AN, long_id).gets(404, "dataset_not_found", Some("dataset_id"))),
        case(
            "dataset id as a number",
            json(AN, r#"{"dataset_id":17,"model":"wood-berry"}"#).gets(422, "invalid_type", Some("dataset_id")),
        ),
        case("analysis without a dataset", json(AN, r#"{"model":"wood-berry"}"#).gets(422, "missing_field", Some("dataset_id"))),
        case("analysis without a model", json(AN, r#"{"dataset_id":"{ds}"}"#).gets(422, "missing_field", Some("model"))),
        case(
            "unknown model name",
            json(AN, r#"{"dataset_id":"{ds}","model":"no-such-model"}"#).gets(422, "unknown_plant", Some("model")),
        ),
        case("model null", json(AN, r#"{"dataset_id":"{ds}","model":null}"#).gets(422, "invalid_type", Some("model"))),
        case(
            "inline model of zero sample time",
            json(AN, r#"{"dataset_id":"{ds}","model":{"ts":0,"submodels":[[{"gain":1},{"gain":1}],[{"gain":1},{"gain":1}]]}}"#)
                .gets(422, "invalid_model", Some("model.ts")),
        ),
        case(
            "model and data of different sizes",
            json(AN, r#"{"dataset_id":"{ds}","model":"ogunnaike-ray"}"#).gets(422, "dimension_mismatch", Some("model.submodels")),
        ),
        case(
            "model denominator past the order limit",
            json(AN, r#"{"dataset_id":"{ds}","model":{"ts":1,"submodels":[[{"num":[1],"den":[1,5,10,10,5,1]}]]}}"#)
                .gets(422, "limit_exceeded", Some("model.submodels[0][0].den")),
        ),
        case(
            "too few samples for the model",
            json(AN, r#"{"dataset_id":"{small}","model":"wood-berry"}"#).gets(422, "too_few_samples", Some("dataset_id")),
        ),
        case("family alpha of zero", analysis(r#""family_alpha":0"#).gets(422, "invalid_value", Some("family_alpha"))),
        case("family alpha of one", analysis(r#""family_alpha":1"#).gets(422, "invalid_value", Some("family_alpha"))),
        case("negative family alpha", analysis(r#""family_alpha":-0.01"#).gets(422, "invalid_value", Some("family_alpha"))),
        case("family alpha above one", analysis(r#""family_alpha":1.5"#).gets(422, "invalid_value", Some("family_alpha"))),
        case("family alpha as a string", analysis(r#""family_alpha":"1%""#).gets(422, "invalid_type", Some("family_alpha"))),
        case(
            "identification fraction of zero",
            analysis(r#""identification_fraction":0"#).gets(422, "invalid_value", Some("identification_fraction")),
        ),
        case(
            "identification fraction of one",
            analysis(r#""identification_fraction":1"#).gets(422, "invalid_value", Some("identification_fraction")),
        ),
        case(
            "negative identification fraction",
            analysis(r#""identification_fraction":-0.5"#).gets(422, "invalid_value", Some("identification_fraction")),
        ),
        case(
            "identification fraction above 1",
            analysis(r#""identification_fraction":1.5"#).gets(422, "invalid_value", Some("identification_fraction")),
        ),
        case(
            "fraction of the wrong type",
            analysis(r#""identification_fraction":"half""#).gets(422, "invalid_type", Some("identification_fraction")),
        ),
        case(
            "an identification fraction that leaves no estimation samples",
            analysis(r#""identification_fraction":1e-9"#).gets(422, "too_few_samples", Some("dataset_id")),
        ),
        case(
            "an identification fraction that holds nothing out",
            analysis(r#""identification_fraction":0.99999999"#).gets(422, "too_few_samples", Some("dataset_id")),
        ),
        case("unknown analysis option", analysis(r#""max_order":12"#).gets(422, "unknown_field", Some("max_order"))),
        case(
            "an ARX order range that runs backwards",
            analysis(r#""paper":{"arx_orders":[8,3]}"#).gets(422, "invalid_value", Some("paper.arx_orders")),
        ),
        case(
            "an ARX order range from order 0",
            analysis(r#""paper":{"arx_orders":[0,4]}"#).gets(422, "invalid_value", Some("paper.arx_orders")),
        ),
        case(
            "FIR orders past what an analysis may cost",
            analysis(r#""paper":{"fir_orders":[1,500]}"#).gets(422, "invalid_value", Some("paper.fir_orders")),
        ),
        case(
            "an ARX order range of one number",
            analysis(r#""paper":{"arx_orders":[4]}"#).gets(422, "invalid_value", Some("paper.arx_orders")),
        ),
        case("a largest lag of zero", analysis(r#""paper":{"max_lag":0}"#).gets(422, "invalid_value", Some("paper.max_lag"))),
        case(
            "a largest lag past the bound",
            analysis(r#""paper":{"max_lag":100000}"#).gets(422, "invalid_value", Some("paper.max_lag")),
        ),
        case(
            "a limit below one sigma",
            analysis(r#""paper":{"limit_sigmas":0.5}"#).gets(422, "invalid_value", Some("paper.limit_sigmas")),
        ),
        case(
            "an unknown setting of the paper's method",
            analysis(r#""paper":{"orders":[1,3]}"#).gets(422, "unknown_field", Some("paper.orders")),
        ),
        case("unknown analysis method", analysis(r#""method":"magic""#).gets(422, "invalid_value", Some("method"))),
        case("a method in capitals", analysis(r#""method":"PAPER_ARX""#).gets(422, "invalid_value", Some("method"))),
        case("a method as a number", analysis(r#""method":1"#).gets(422, "invalid_value", Some("method"))),
        case(
            "operating point of the wrong size",
            analysis(r#""preparation":{"operating_point":{"inputs":[1.95],"outputs":[96,0.5]}}"#)
                .gets(422, "invalid_value", Some("preparation.operating_point.inputs")),
        ),
        case(
            "operating point outputs of the wrong size",
            analysis(r#""preparation":{"operating_point":{"inputs":[1.95,1.71],"outputs":[96]}}"#)
                .gets(422, "invalid_value", Some("preparation.operating_point.outputs")),
        ),
        case(
            "operating point values as strings",
            analysis(r#""preparation":{"operating_point":{"inputs":["1.95","1.71"],"outputs":[96,0.5]}}"#)
                .gets(422, "invalid_type", Some("preparation.operating_point.inputs[0]")),
        ),
        case(
            "units that are no choice",
            analysis(r#""preparation":{"units":"metric"}"#).gets(422, "invalid_value", Some("preparation.units")),
        ),
        case(
            "resample as a string",
            analysis(r#""preparation":{"resample":"yes"}"#).gets(422, "invalid_type", Some("preparation.resample")),
        ),
        case(
            "unknown preparation option",
            analysis(r#""preparation":{"resample_to":2}"#).gets(422, "unknown_field", Some("preparation.resample_to")),
        ),
        case("preparation as an array", analysis(r#""preparation":["absolute"]"#).gets(422, "invalid_type", Some("preparation"))),
        case(
            "analysis sent as a form",
            analysis(r#""seed":1"#).typed("application/x-www-form-urlencoded").gets(
                415,
                "unsupported_media_type",
                Some("content-type"),
            ),
        ),
        case(
            "preparation check of irregular data",
            json("/api/v1/datasets/{irregular}/preparation", r#"{"model":"wood-berry"}"#).gets(
                422,
                "irregular_sampling",
                Some("t"),
            ),
        ),
        case(
            "preparation check of an unknown dataset",
            json("/api/v1/datasets/ds_nope/preparation", r#"{"model":"wood-berry"}"#).gets(404, "dataset_not_found", Some("id")),
        ),
        case(
            "preparation check without a model",
            json("/api/v1/datasets/{ds}/preparation", "{}").gets(422, "missing_field", Some("model")),
        ),
        case(
            "preparation check with an unknown field",
            json("/api/v1/datasets/{ds}/preparation", r#"{"model":"wood-berry","method":"structured"}"#).gets(
                422,
                "unknown_field",
                Some("method"),
            ),
        ),
        case(
            "preparation check of a model of another size",
            json("/api/v1/datasets/{ds}/preparation", r#"{"model":"ogunnaike-ray"}"#).gets(
                422,
                "dimension_mismatch",
                Some("model.submodels"),
            ),
        ),
    ]
}

fn csv_cases() -> Vec<Case> {
    let wide_header: Vec<String> =
        std::iter::once("u1".to_string()).chain((1..=33).flat_map(|i| [format!("r{i}"), format!("y{i}")])).collect();
    let wide_row = vec!["1"; wide_header.len()].join(",");
    let wide = format!("{}\n{wide_row}\n{wide_row}\n", wide_header.join(","));
    let long: String =
        std::iter::once("r1,u1,y1\n".to_string()).chain((0..10_001).map(|k| format!("1,{k},2\n"))).collect();
    let huge_cell = format!("r1,u1,y1\n1,2,3\n1,{},3\n", "9".repeat(100_000));
    vec![
        case("ragged row", csv(b"r1,u1,y1\n1,2,3\n1,2\n".to_vec()).gets(422, "ragged_row", Some("csv"))),
        case(
            "a row longer than the header",
            csv(b"r1,u1,y1\n1,2,3\n1,2,3,4\n".to_vec()).gets(422, "ragged_row", Some("csv")),
        ),
        case("a single row", csv(b"r1,u1,y1\n1,2,3\n".to_vec()).gets(422, "too_few_samples", Some("csv"))),
        case("a header alone", csv(b"r1,u1,y1\n".to_vec()).gets(422, "too_few_samples", Some("csv"))),
        case("one row past the sample limit", csv(long).gets(422, "limit_exceeded", Some("csv"))),
        case("33 outputs past the channel limit", csv(wide).gets(422, "limit_exceeded", Some("y"))),
        case("empty body", csv(b"".to_vec()).gets(400, "empty_csv", Some("csv"))),
        case("a body of blank lines", csv(b"  \n\n".to_vec()).gets(400, "empty_csv", Some("csv"))),
        case("a byte-order mark alone", csv(b"\xef\xbb\xbf".to_vec()).gets(400, "empty_csv", Some("csv"))),
        case(
            "two byte-order marks",
            csv(b"\xef\xbb\xbf\xef\xbb\xbfr1,u1,y1\n1,2,3\n1,2,3\n".to_vec()).gets(
                422,
                "unknown_column",
                Some("\u{feff}r1"),
            ),
        ),
        case(
            "UTF-16 text",
            csv(b"\xff\xfer\x001\x00,\x00u\x001\x00\n\x00".to_vec()).gets(400, "malformed_csv", Some("csv")),
        ),
        case("header that is not UTF-8", csv(b"r1,u1,y\xff\n1,2,3\n".to_vec()).gets(400, "malformed_csv", Some("csv"))),
        case(
            "duplicate output column",
            csv(b"r1,u1,y1,y1\n1,2,3,3\n1,2,3,3\n".to_vec()).gets(422, "duplicate_column", Some("y1")),
        ),
        case(
            "duplicate column in another case",
            csv(b"r1,u1,R1,y1\n1,2,1,3\n1,2,1,3\n".to_vec()).gets(422, "duplicate_column", Some("R1")),
        ),
        case(
            "two sample-index columns",
            csv(b"k,k,r1,u1,y1\n0,0,1,2,3\n1,1,1,2,3\n".to_vec()).gets(422, "duplicate_column", Some("k")),
        ),
        case(
            "an index and a time column",
            csv(b"k,t,r1,u1,y1\n0,0,1,2,3\n1,1,1,2,3\n".to_vec()).gets(422, "duplicate_column", Some("t")),
        ),
        case("channel zero", csv(b"r0,u1,y1\n1,2,3\n1,2,3\n".to_vec()).gets(422, "unknown_column", Some("r0"))),
        case(
            "a channel number with a leading zero",
            csv(b"r01,u1,y1\n1,2,3\n1,2,3\n".to_vec()).gets(422, "unknown_column", Some("r01")),
        ),
        case(
            "a header cell left empty",
            csv(b"r1,,u1,y1\n1,0,2,3\n1,0,2,3\n".to_vec()).gets(422, "unknown_column", Some("")),
        ),
        case(
            "unknown column without a mapping",
            csv(b"r1,u1,y1,flow\n1,2,3,4\n1,2,3,4\n".to_vec()).gets(422, "unknown_column", Some("flow")),
        ),
        case("no output columns", csv(b"r1,u1\n1,2\n1,2\n".to_vec()).gets(422, "missing_column", Some("y"))),
        case("no input columns", csv(b"r1,y1\n1,2\n1,2\n".to_vec()).gets(422, "missing_column", Some("u"))),
        case("no setpoint columns", csv(b"u1,y1\n1,2\n1,2\n".to_vec()).gets(422, "missing_column", Some("r"))),
        case(
            "gap in the numbering",
            csv(b"r1,r2,u1,y1,y3\n1,1,2,3,3\n1,1,2,3,3\n".to_vec()).gets(422, "missing_column", Some("y2")),
        ),
        case(
            "inputs numbered from two",
            csv(b"r1,u2,y1\n1,2,3\n1,2,3\n".to_vec()).gets(422, "missing_column", Some("u1")),
        ),
        case(
            "setpoints and outputs disagree",
            csv(b"r1,u1,y1,y2\n1,2,3,4\n1,2,3,4\n".to_vec()).gets(422, "channel_mismatch", Some("r2")),
        ),
        case(
            "predictions for one output of two",
            csv(b"r1,r2,u1,y1,y2,ym1\n1,1,2,3,4,5\n1,1,2,3,4,5\n".to_vec()).gets(422, "channel_mismatch", Some("ym2")),
        ),
        case("non-numeric cell", csv_cell("abc").gets(422, "not_numeric", Some("u1"))),
        case("a decimal comma", csv_cell("\"2,5\"").gets(422, "not_numeric", Some("u1"))),
        case("a hexadecimal number", csv_cell("0x10").gets(422, "not_numeric", Some("u1"))),
        case("two decimal points", csv_cell("1.2.3").gets(422, "not_numeric", Some("u1"))),
        case("a digit separator", csv_cell("1_000").gets(422, "not_numeric", Some("u1"))),
        case("a doubled sign", csv_cell("+-1").gets(422, "not_numeric", Some("u1"))),
        case("a unit after the number", csv_cell("2 kg").gets(422, "not_numeric", Some("u1"))),
        case("a marker of another list", csv_cell("Comm Failure").gets(422, "not_numeric", Some("u1"))),
        case("infinite cell", csv(b"r1,u1,y1\n1,2,3\ninf,2,3\n".to_vec()).gets(422, "not_finite", Some("r1"))),
        case("negative infinity", csv_cell("-inf").gets(422, "not_finite", Some("u1"))),
        case("Infinity spelled out", csv_cell("Infinity").gets(422, "not_finite", Some("u1"))),
        case("a cell past f64", csv_cell("1e400").gets(422, "not_finite", Some("u1"))),
        case("a 100 000-digit number", csv(huge_cell).gets(422, "not_finite", Some("u1"))),
        case("NaN as a sample index", csv_times("k", "0", "NaN").gets(422, "invalid_time", Some("k"))),
        case("an empty sample index", csv_times("k", "0", "").gets(422, "invalid_time", Some("k"))),
        case("a missing-sample marker as a time", csv_times("t", "0", "NA").gets(422, "invalid_time", Some("t"))),
        case(
            "time that is neither a number nor a timestamp",
            csv_times("t", "0", "noon").gets(422, "invalid_time", Some("t")),
        ),
        case(
            "a timestamp after a numeric time",
            csv_times("t", "0", "2026-12-01T00:01:00Z").gets(422, "invalid_time", Some("t")),
        ),
        case(
            "a numeric time after a timestamp",
            csv_times("t", "2026-12-01T00:00:00Z", "60").gets(422, "invalid_time", Some("t")),
        ),
        case(
            "a timestamp of month 13",
            csv_times("t", "2026-12-01T00:00:00Z", "2026-13-01T00:00:00Z").gets(422, "invalid_time", Some("t")),
        ),
        case(
            "a sample index that goes back",
            csv(b"k,r1,u1,y1\n0,1,2,3\n2,1,2,3\n1,1,2,3\n".to_vec()).gets(422, "time_not_increasing", Some("k")),
        ),
        case("a repeated sample index", csv_times("k", "5", "5").gets(422, "time_not_increasing", Some("k"))),
        case("a repeated time", csv_times("t", "0.5", "0.5").gets(422, "time_not_increasing", Some("t"))),
        case(
            "timestamps that go back",
            csv_times("t", "2026-12-01T00:01:00Z", "2026-12-01T00:00:00Z").gets(422, "time_not_increasing", Some("t")),
        ),
        case(
            "CSV sent as JSON",
            csv(b"r1,u1,y1\n1,2,3\n".to_vec()).typed("application/json").gets(
                415,
                "unsupported_media_type",
                Some("content-type"),
            ),
        ),
        case(
            "CSV sent as text/plain",
            csv(ONE_BY_ONE.to_vec()).typed("text/plain").gets(415, "unsupported_media_type", Some("content-type")),
        ),
        case(
            "CSV sent as octet-stream",
            csv(ONE_BY_ONE.to_vec()).typed("application/octet-stream").gets(
                415,
                "unsupported_media_type",
                Some("content-type"),
            ),
        ),
        case(
            "CSV without a content type",
            request(Method::POST, DS).body(ONE_BY_ONE.to_vec()).gets(
                415,
                "unsupported_media_type",
                Some("content-type"),
            ),
        ),
        case(
            "CSV declared gzip-encoded",
            csv(ONE_BY_ONE.to_vec()).header("content-encoding", "gzip").gets(
                415,
                "unsupported_media_type",
                Some("content-encoding"),
            ),
        ),
        case(
            "CSV declared brotli-encoded",
            csv(ONE_BY_ONE.to_vec()).header("content-encoding", "br").gets(
                415,
                "unsupported_media_type",
                Some("content-encoding"),
            ),
        ),
        case(
            "gzip bytes sent as CSV",
            csv(vec![0x1f, 0x8b, 8, 0, 0, 0, 0, 0]).gets(415, "unsupported_media_type", Some("content-encoding")),
        ),
        case(
            "incomplete query mapping",
            csv(b"SP1\n1\n".to_vec()).gets(400, "invalid_query", Some("u")).at("/api/v1/datasets?r=SP1"),
        ),
        case(
            "a mapping without outputs",
            csv(b"SP,MV\n1,2\n1,2\n".to_vec()).gets(400, "invalid_query", Some("y")).at("/api/v1/datasets?r=SP&u=MV"),
        ),
        case(
            "unknown query parameter",
            csv(ONE_BY_ONE.to_vec()).gets(400, "invalid_query", Some("colour")).at("/api/v1/datasets?colour=red"),
        ),
        case(
            "a query parameter given twice",
            csv(ONE_BY_ONE.to_vec()).gets(400, "invalid_query", Some("name")).at("/api/v1/datasets?name=a&name=b"),
        ),
        case(
            "mapping names a missing column",
            csv(b"SP,MV,PV\n1,2,3\n1,2,3\n".to_vec())
                .gets(422, "missing_column", Some("columns.y"))
                .at("/api/v1/datasets?r=SP&u=MV&y=PV9"),
        ),
        case(
            "mapping names a missing time column",
            csv(b"SP,MV,PV\n1,2,3\n1,2,3\n".to_vec())
                .gets(422, "missing_column", Some("columns.time"))
                .at("/api/v1/datasets?r=SP&u=MV&y=PV&time=clock"),
        ),
        case(
            "mapping names one column twice",
            csv(b"A,B\n1,2\n1,2\n".to_vec())
                .gets(422, "duplicate_column", Some("A"))
                .at("/api/v1/datasets?r=A&u=A&y=B"),
        ),
        case(
            "mapping of two setpoints for one output",
            csv(b"SP1,SP2,MV,PV\n1,1,2,3\n1,1,2,3\n".to_vec())
                .gets(422, "channel_mismatch", Some("y2"))
                .at("/api/v1/datasets?r=SP1,SP2&u=MV&y=PV"),
        ),
        case(
            "a 201-character name in the query",
            csv(ONE_BY_ONE.to_vec())
                .gets(422, "too_long", Some("name"))
                .at(format!("/api/v1/datasets?name={}", "n".repeat(201))),
        ),
        case(
            "a 60 000-character name in the query",
            csv(ONE_BY_ONE.to_vec())
                .gets(414, "uri_too_long", None)
                .at(format!("/api/v1/datasets?name={}", "n".repeat(60_000))),
        ),
    ]
}

impl Case {
    /// The same case sent to `path`.
    fn at(mut self, path: impl Into<String>) -> Self {
        self.request.path = path.into();
        self
    }
}

fn form_cases() -> Vec<Case> {
    let (form_type, no_file) = multipart(&[("name", None, b"x")]);
    let long_name = "x".repeat(60_000);
    let (_, truncated) = multipart(&[("file", Some("a.csv"), ONE_BY_ONE)]);
    let truncated = truncated[..truncated.len() - 30].to_vec();
    vec![
        case("form without a file", form(&[("name", None, b"x")]).gets(422, "missing_field", Some("file"))),
        case(
            "form with broken columns JSON",
            form(&[("file", Some("a.csv"), ONE_BY_ONE), ("columns", None, b"{\"r\":")]).gets(
                400,
                "malformed_json",
                Some("columns"),
            ),
        ),
        case(
            "form with a typo in columns",
            form(&[
                ("file", Some("a.csv"), ONE_BY_ONE),
                ("columns", None, br#"{"r":["a"],"u":["b"],"y":["c"],"tme":"t"}"#),
            ])
            .gets(422, "unknown_field", Some("columns.tme")),
        ),
        case(
            "form columns of the wrong type",
            form(&[("file", Some("a.csv"), ONE_BY_ONE), ("columns", None, br#"{"r":"SP","u":["b"],"y":["c"]}"#)]).gets(
                422,
                "invalid_type",
                Some("columns.r"),
            ),
        ),
        case(
            "form columns without outputs",
            form(&[("file", Some("a.csv"), ONE_BY_ONE), ("columns", None, br#"{"r":["r1"],"u":["u1"]}"#)]).gets(
                422,
                "missing_field",
                Some("columns.y"),
            ),
        ),
        case(
            "form columns and a query mapping",
            form(&[("file", Some("a.csv"), ONE_BY_ONE), ("columns", None, br#"{"r":["r1"],"u":["u1"],"y":["y1"]}"#)])
                .gets(400, "invalid_query", Some("columns"))
                .at("/api/v1/datasets?r=r1&u=u1&y=y1"),
        ),
        case(
            "form with an unknown part",
            form(&[("file", Some("a.csv"), ONE_BY_ONE), ("comment", None, b"hi")]).gets(
                422,
                "unknown_field",
                Some("comment"),
            ),
        ),
        case("form with an empty file", form(&[("file", Some("a.csv"), b"")]).gets(400, "empty_csv", Some("csv"))),
        case(
            "form whose file has a ragged row",
            form(&[("file", Some("a.csv"), b"r1,u1,y1\n1,2,3\n1,2\n")]).gets(422, "ragged_row", Some("csv")),
        ),
        case(
            "form with a gzip file",
            form(&[("file", Some("a.csv.gz"), &[0x1f, 0x8b, 8, 0, 0, 0, 0, 0])]).gets(
                415,
                "unsupported_media_type",
                Some("content-encoding"),
            ),
        ),
        case(
            "form with a name that is not UTF-8",
            form(&[("file", Some("a.csv"), ONE_BY_ONE), ("name", None, b"caf\xe9")]).gets(
                400,
                "malformed_multipart",
                Some("name"),
            ),
        ),
        case(
            "form with a 60 000-character name",
            form(&[("file", Some("a.csv"), ONE_BY_ONE), ("name", None, long_name.as_bytes())]).gets(
                422,
                "too_long",
                Some("name"),
            ),
        ),
        case(
            "form without the X-Requested-With header",
            request(Method::POST, DS).typed(&form_type).body(no_file.clone()).gets(
                415,
                "unsupported_media_type",
                Some("content-type"),
            ),
        ),
        case(
            "multipart without a boundary",
            form(&[]).typed("multipart/form-data").body(b"x".to_vec()).gets(400, "malformed_multipart", None),
        ),
        case(
            "multipart of another boundary",
            form(&[("file", Some("a.csv"), ONE_BY_ONE)]).typed("multipart/form-data; boundary=elsewhere").gets(
                400,
                "malformed_multipart",
                None,
            ),
        ),
        case("multipart cut short", form(&[]).body(truncated).gets(400, "malformed_multipart", None)),
    ]
}

fn route_cases() -> Vec<Case> {
    let long_id = format!("/api/v1/datasets/{}", "d".repeat(9000));
    vec![
        case("unknown dataset id", get("/api/v1/datasets/ds_nope").gets(404, "dataset_not_found", Some("id"))),
        case(
            "unknown dataset id for CSV",
            get("/api/v1/datasets/ds_nope/csv").gets(404, "dataset_not_found", Some("id")),
        ),
        case(
            "unknown dataset id for JSON",
            get("/api/v1/datasets/ds_nope/json").gets(404, "dataset_not_found", Some("id")),
        ),
        case(
            "unknown simulation id",
            get("/api/v1/simulations/sim_nope").gets(404, "simulation_not_found", Some("id")),
        ),
        case("unknown analysis id", get("/api/v1/analyses/an_nope").gets(404, "analysis_not_found", Some("id"))),
        case("unknown plant", get("/api/v1/plants/nope").gets(404, "plant_not_found", Some("name"))),
        case(
            "an id with an encoded slash",
            get("/api/v1/datasets/ds%2F..%2Fx").gets(404, "dataset_not_found", Some("id")),
        ),
        case("an id of spaces", get("/api/v1/datasets/%20%20").gets(404, "dataset_not_found", Some("id"))),
        case("an id that is not UTF-8", get("/api/v1/datasets/%FF%FE").gets(400, "invalid_path", Some("path"))),
        case("a 9000-character id", get(long_id).gets(414, "uri_too_long", None)),
        case(
            "retry of an unknown simulation",
            request(Method::POST, "/api/v1/simulations/sim_nope/retry").gets(404, "simulation_not_found", Some("id")),
        ),
        case(
            "retry of an unknown analysis",
            request(Method::POST, "/api/v1/analyses/an_nope/retry").gets(404, "analysis_not_found", Some("id")),
        ),
        case(
            "delete unknown dataset",
            request(Method::DELETE, "/api/v1/datasets/ds_nope").gets(404, "dataset_not_found", Some("id")),
        ),
        case(
            "delete unknown simulation",
            request(Method::DELETE, "/api/v1/simulations/sim_nope").gets(404, "simulation_not_found", Some("id")),
        ),
        case(
            "delete unknown analysis",
            request(Method::DELETE, "/api/v1/analyses/an_nope").gets(404, "analysis_not_found", Some("id")),
        ),
        case(
            "delete unknown plant",
            request(Method::DELETE, "/api/v1/plants/nope").gets(404, "plant_not_found", Some("name")),
        ),
        case(
            "pin of an unknown dataset",
            request(Method::PUT, "/api/v1/datasets/ds_nope/pin").gets(404, "dataset_not_found", Some("id")),
        ),
        case(
            "unpin of an unknown dataset",
            request(Method::DELETE, "/api/v1/datasets/ds_nope/pin").gets(404, "dataset_not_found", Some("id")),
        ),
        case("POST of a pin", request(Method::POST, "/api/v1/datasets/{ds}/pin").gets(405, "method_not_allowed", None)),
        case("unknown route", get("/api/v1/nowhere").gets(404, "not_found", None)),
        case("another API version", get("/api/v2/datasets").gets(404, "not_found", None)),
        case("a segment past the CSV", get("/api/v1/datasets/{ds}/csv/extra").gets(404, "not_found", None)),
        case("an export format that does not exist", get("/api/v1/datasets/{ds}/xml").gets(404, "not_found", None)),
        case(
            "wrong method",
            request(Method::PUT, DS).typed("text/csv").body(ONE_BY_ONE.to_vec()).gets(405, "method_not_allowed", None),
        ),
        case(
            "PATCH of a dataset",
            request(Method::PATCH, "/api/v1/datasets/{ds}").gets(405, "method_not_allowed", None),
        ),
        case("DELETE of the dataset collection", request(Method::DELETE, DS).gets(405, "method_not_allowed", None)),
        case(
            "PUT of a simulation",
            request(Method::PUT, "/api/v1/simulations/sim_x").gets(405, "method_not_allowed", None),
        ),
        case("POST of the health check", request(Method::POST, "/healthz").gets(405, "method_not_allowed", None)),
        case("GET of a retry", get("/api/v1/analyses/an_x/retry").gets(405, "method_not_allowed", None)),
        case(
            "POST of the storage report",
            request(Method::POST, "/api/v1/storage").gets(405, "method_not_allowed", None),
        ),
        case("DELETE of the presets", request(Method::DELETE, "/api/v1/presets").gets(405, "method_not_allowed", None)),
        case(
            "POST of a dataset's CSV",
            request(Method::POST, "/api/v1/datasets/{ds}/csv").gets(405, "method_not_allowed", None),
        ),
        case(
            "GET of a preparation check",
            get("/api/v1/datasets/{ds}/preparation").gets(405, "method_not_allowed", None),
        ),
        case("zero page size", get("/api/v1/datasets?limit=0").gets(400, "invalid_query", Some("limit"))),
        case("page size past the limit", get("/api/v1/datasets?limit=1001").gets(400, "invalid_query", Some("limit"))),
        case("negative page size", get("/api/v1/datasets?limit=-1").gets(400, "invalid_query", Some("limit"))),
        case("page size as text", get("/api/v1/datasets?limit=ten").gets(400, "invalid_query", Some("limit"))),
        case("fractional page size", get("/api/v1/datasets?limit=1.5").gets(400, "invalid_query", Some("limit"))),
        case("non-numeric page size", get("/api/v1/simulations?limit=abc").gets(400, "invalid_query", Some("limit"))),
        case(
            "simulation page size past the limit",
            get("/api/v1/simulations?limit=1001").gets(400, "invalid_query", Some("limit")),
        ),
        case(
            "negative simulation page size",
            get("/api/v1/simulations?limit=-1").gets(400, "invalid_query", Some("limit")),
        ),
        case("zero analysis page size", get("/api/v1/analyses?limit=0").gets(400, "invalid_query", Some("limit"))),
        case(
            "analysis page size past the limit",
            get("/api/v1/analyses?limit=1001").gets(400, "invalid_query", Some("limit")),
        ),
        case(
            "analysis page size as text",
            get("/api/v1/analyses?limit=many").gets(400, "invalid_query", Some("limit")),
        ),
        case("negative offset", get("/api/v1/datasets?offset=-1").gets(400, "invalid_query", Some("offset"))),
        case(
            "offset past 2^53",
            get("/api/v1/datasets?offset=9007199254740992").gets(400, "invalid_query", Some("offset")),
        ),
        case(
            "offset past usize",
            get("/api/v1/simulations?offset=9299865088318898452824064").gets(400, "invalid_query", Some("offset")),
        ),
        case("offset as text", get("/api/v1/analyses?offset=start").gets(400, "invalid_query", Some("offset"))),
        case("unknown paging parameter", get("/api/v1/simulations?page=2").gets(400, "invalid_query", Some("page"))),
        case(
            "page size given twice",
            get("/api/v1/datasets?limit=1&limit=2").gets(400, "invalid_query", Some("limit")),
        ),
    ]
}

fn plant_cases() -> Vec<Case> {
    let one = r#""model":{"ts":1,"submodels":[[{"gain":1}]]}"#;
    let named = |name: &str| json(PLANTS, format!(r#"{{"name":"{name}",{one}}}"#));
    let wide_row = vec![r#"{"gain":1}"#; 33].join(",");
    vec![
        case("plant name with spaces", named("my plant").gets(422, "invalid_name", Some("name"))),
        case("empty plant name", named("").gets(422, "invalid_name", Some("name"))),
        case("plant name of 65 characters", named(&"p".repeat(65)).gets(422, "invalid_name", Some("name"))),
        case("plant name with a slash", named("a/b").gets(422, "invalid_name", Some("name"))),
        case("plant name of 60 000 characters", named(&"p".repeat(60_000)).gets(422, "invalid_name", Some("name"))),
        case("plant name that is not ASCII", named("pl\u{e4}nt").gets(422, "invalid_name", Some("name"))),
        case("plant named like a preset", named("wood-berry").gets(409, "plant_exists", Some("name"))),
        case("plant named like a stored one", named("stored").gets(409, "plant_exists", Some("name"))),
        case(
            "plant name as a number",
            json(PLANTS, format!(r#"{{"name":5,{one}}}"#)).gets(422, "invalid_type", Some("name")),
        ),
        case("plant without a name", json(PLANTS, format!("{{{one}}}")).gets(422, "missing_field", Some("name"))),
        case("plant without a model", json(PLANTS, r#"{"name":"p"}"#).gets(422, "missing_field", Some("model"))),
        case(
            "plant whose model is a preset name",
            json(PLANTS, r#"{"name":"p","model":"wood-berry"}"#).gets(422, "invalid_type", Some("model")),
        ),
        case(
            "plant with an improper model",
            json(PLANTS, r#"{"name":"p","model":{"ts":1,"submodels":[[{"num":[1,0,0],"den":[1,1]}]]}}"#).gets(
                422,
                "invalid_model",
                Some("model.submodels[0][0].num"),
            ),
        ),
        case(
            "plant model of zero sample time",
            json(PLANTS, r#"{"name":"p","model":{"ts":0,"submodels":[[{"gain":1}]]}}"#).gets(
                422,
                "invalid_model",
                Some("model.ts"),
            ),
        ),
        case(
            "plant model of 33 inputs",
            json(PLANTS, format!(r#"{{"name":"p","model":{{"ts":1,"submodels":[[{wide_row}]]}}}}"#)).gets(
                422,
                "limit_exceeded",
                Some("model.submodels"),
            ),
        ),
        case(
            "plant description of 2001 characters",
            json(PLANTS, format!(r#"{{"name":"p","description":"{}",{one}}}"#, "d".repeat(2001))).gets(
                422,
                "too_long",
                Some("description"),
            ),
        ),
        case(
            "unknown plant field",
            json(PLANTS, format!(r#"{{"name":"p","colour":"red",{one}}}"#)).gets(422, "unknown_field", Some("colour")),
        ),
        case(
            "plant sent as text/plain",
            named("p").typed("text/plain").gets(415, "unsupported_media_type", Some("content-type")),
        ),
        case(
            "delete a preset",
            request(Method::DELETE, "/api/v1/plants/wood-berry").gets(409, "preset_read_only", Some("name")),
        ),
    ]
}

fn guard_cases() -> Vec<Case> {
    let bearer = format!("Bearer {TOKEN}");
    let wrong = format!("Bearer {TOKEN}x");
    let basic = format!("Basic {TOKEN}");
    vec![
        case("a simulation without the token", sim(r#""seed":7"#).on(Server::Token).gets(401, "unauthorized", None)),
        case(
            "a simulation with a wrong token",
            sim(r#""seed":8"#).on(Server::Token).header("authorization", &wrong).gets(401, "unauthorized", None),
        ),
        case(
            "the token under the Basic scheme",
            sim(r#""seed":9"#).on(Server::Token).header("authorization", &basic).gets(401, "unauthorized", None),
        ),
        case(
            "the Bearer scheme without a token",
            sim(r#""seed":10"#).on(Server::Token).header("authorization", "Bearer").gets(401, "unauthorized", None),
        ),
        case(
            "the token in the query",
            sim(r#""seed":11"#).on(Server::Token).gets(401, "unauthorized", None).at(format!("{SIM}?token={TOKEN}")),
        ),
        case("an upload without the token", csv(ONE_BY_ONE.to_vec()).on(Server::Token).gets(401, "unauthorized", None)),
        case(
            "an analysis without the token",
            analysis(r#""family_alpha":0.05"#).on(Server::Token).gets(401, "unauthorized", None),
        ),
        case(
            "a plant without the token",
            json(PLANTS, r#"{"name":"p"}"#).on(Server::Token).gets(401, "unauthorized", None),
        ),
        case(
            "a delete without the token",
            request(Method::DELETE, "/api/v1/datasets/{ds}").on(Server::Token).gets(401, "unauthorized", None),
        ),
        case(
            "a pin without the token",
            request(Method::PUT, "/api/v1/datasets/{ds}/pin").on(Server::Token).gets(401, "unauthorized", None),
        ),
        case(
            "a retry without the token",
            request(Method::POST, "/api/v1/analyses/an_x/retry").on(Server::Token).gets(401, "unauthorized", None),
        ),
        case(
            "a plant delete without the token",
            request(Method::DELETE, "/api/v1/plants/p").on(Server::Token).gets(401, "unauthorized", None),
        ),
        case(
            "a preparation check without the token",
            json("/api/v1/datasets/{ds}/preparation", r#"{"model":"wood-berry"}"#).on(Server::Token).gets(
                401,
                "unauthorized",
                None,
            ),
        ),
        case(
            "a malformed body is refused for the token first",
            json(SIM, "{").on(Server::Token).gets(401, "unauthorized", None),
        ),
        case(
            "the right token with a malformed body",
            json(SIM, "{").on(Server::Token).header("authorization", &bearer).gets(400, "malformed_json", None),
        ),
        case(
            "a host name the server was not given",
            get("/api/v1/datasets").header("host", "rebound.attacker.example").gets(
                421,
                "host_not_allowed",
                Some("host"),
            ),
        ),
        case(
            "a write from a foreign origin",
            sim(r#""seed":12"#).header("origin", "http://attacker.example").gets(
                403,
                "origin_not_allowed",
                Some("origin"),
            ),
        ),
        case(
            "a write from an opaque origin",
            sim(r#""seed":13"#).header("origin", "null").gets(403, "origin_not_allowed", Some("origin")),
        ),
    ]
}

fn cases() -> Vec<Case> {
    [
        json_shape_cases(),
        simulation_cases(),
        analysis_cases(),
        csv_cases(),
        form_cases(),
        route_cases(),
        plant_cases(),
        guard_cases(),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// What is wrong with the answer to `case`, if anything; `ids` fill the placeholders.
async fn check(app: &TestApp, case: &Case, ids: &[(&str, String)]) -> Option<String> {
    let fill = |text: &str| ids.iter().fold(text.to_string(), |text, (key, id)| text.replace(key, id));
    let request = &case.request;
    let body =
        String::from_utf8(request.body.clone()).map_or_else(|_| request.body.clone(), |text| fill(&text).into_bytes());
    let headers: Vec<(&str, &str)> = request.headers.iter().map(|(name, value)| (*name, value.as_str())).collect();
    let reply = app.call_with(request.method.clone(), &fill(&request.path), &headers, Body::from(body)).await;
    let expected = format!("{} {} field {:?}", case.status.as_u16(), case.code, case.field);
    let got = || format!("{}: expected {expected}, got {} {}", case.what, reply.status, truncated(&reply.text()));
    let is_json = reply.headers.get("content-type").is_some_and(|v| v.as_bytes().starts_with(b"application/json"));
    let Ok(json) = serde_json::from_slice::<serde_json::Value>(&reply.body) else {
        return Some(format!("{} (not JSON)", got()));
    };
    let error = &json["error"];
    let keys: HashSet<&str> = error.as_object().map_or_else(HashSet::new, |e| e.keys().map(String::as_str).collect());
    let shaped = json.as_object().is_some_and(|o| o.len() == 1)
        && keys == HashSet::from(["code", "message", "field"])
        && error["message"].as_str().is_some_and(|m| !m.is_empty());
    let field = error["field"].as_str().map(str::to_string);
    let right = reply.status == case.status && error["code"] == case.code && field == case.field;
    (!(right && shaped && is_json)).then(got)
}

fn truncated(text: &str) -> String {
    if text.chars().count() <= 300 {
        text.to_string()
    } else {
        format!("{}…", text.chars().take(300).collect::<String>())
    }
}

#[tokio::test]
async fn every_malformed_request_gets_its_status_code_and_field_in_the_error_json() {
    // An order limit below the fifth-order model of one case (the presets are first order) and
    // a sample limit that a small file can pass.
    let limits = |s: &mut mpmscope::api::ServeSettings| {
        s.max_order = 4;
        s.max_samples = 10_000;
    };
    let open = TestApp::with(limits);
    let token = TestApp::with(|s| {
        limits(s);
        s.token = Some(TOKEN.into());
    });
    let id = |reply: Reply| reply.json()["id"].as_str().expect("an id").to_string();
    let ds = id(open.upload_csv(FIXTURE_CSV).await);
    let small_rows: String = (0..12).map(|k| format!("1,1,{k},{},2,2\n", k % 3)).collect();
    let small = id(open.upload_csv(&format!("r1,r2,u1,u2,y1,y2\n{small_rows}")).await);
    // One spacing of 1.5 among spacings of 1: off the median by far more than 1 %.
    let irregular_rows: String = (0..100)
        .map(|k| format!("{},1,1,{},{},2,2\n", if k < 50 { k as f64 } else { k as f64 + 0.5 }, k % 3, k % 5))
        .collect();
    let irregular = id(open.upload_csv(&format!("t,r1,r2,u1,u2,y1,y2\n{irregular_rows}")).await);
    let stored = open
        .post_json(PLANTS, &serde_json::json!({"name": "stored", "model": {"ts": 1, "submodels": [[{"gain": 1}]]}}))
        .await;
    assert_eq!(stored.status, StatusCode::CREATED, "{}", stored.text());
    let ids = [("{ds}", ds), ("{small}", small), ("{irregular}", irregular)];

    let cases = cases();
    let names: HashSet<&str> = cases.iter().map(|c| c.what).collect();
    let requests: HashSet<&Request> = cases.iter().map(|c| &c.request).collect();
    assert_eq!(names.len(), cases.len(), "every case has a name of its own");
    assert_eq!(requests.len(), cases.len(), "no request appears twice");
    assert!(cases.len() >= 150, "the corpus has {} cases", cases.len());
    let mut failures = Vec::new();
    for case in &cases {
        let app = match case.request.server {
            Server::Open => &open,
            Server::Token => &token,
        };
        failures.extend(check(app, case, &ids).await);
    }
    let stored = open.get("/api/v1/datasets").await.json()["total"].clone();
    assert!(failures.is_empty(), "{} of {} cases failed:\n{}", failures.len(), cases.len(), failures.join("\n"));
    assert_eq!(stored, 3, "no refused upload was stored");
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
    let reply = app.call(Method::POST, SIM, Some("application/json"), json_body).await;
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
