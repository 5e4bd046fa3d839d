//! vinept: georeferenced maps of vine trunks and support poles from vineyard robot campaigns,
//! after the VinePT-Map paper. One module per pipeline stage; stages talk through plain data.
//!
//! - [`config`]: `cli.toml` and flags, validated into one struct before any work starts;
//! - [`environment`]: where the native libraries (GTSAM, onnxruntime) are, and a self-check.

pub mod config;
pub mod detect;
pub mod environment;
pub mod eval;
pub mod files;
pub mod geo;
pub mod io;
pub mod landmarks;
pub mod mapping;
pub mod output;
pub mod perception;
pub mod pipeline;
pub mod regression;
pub mod sim;
pub mod stats;
