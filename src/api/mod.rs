//! HTTP: axum routes, wire types, errors and the OpenAPI document.

pub mod wire;
