//! Writing results: every file appears whole or not at all.

pub mod annotate;
pub mod boxplot;
pub mod foxglove;
pub mod inventory_files;
pub mod map_files;
pub mod plot;
pub mod set;
