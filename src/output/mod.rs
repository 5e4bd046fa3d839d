//! Writing results: every file appears whole or not at all.

pub mod annotate;
pub mod boxplot;
pub mod diff_files;
pub mod diff_strip;
pub mod foxglove;
pub mod inventory_files;
pub mod inventory_strip;
pub mod map_files;
pub mod merge_files;
pub mod plot;
pub mod set;
