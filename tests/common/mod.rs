pub mod hidden;
