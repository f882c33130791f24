//! Use cases, the job runner on a bounded blocking pool and the embedded SQLite store.

pub mod jobs;
pub mod store;
