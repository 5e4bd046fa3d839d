//! Tests of the library's stages against independent truth: files other tools wrote, the
//! simulator's sidecar, GTSAM's own results, numbers worked by hand.

mod campaign_input;
mod inventory;
mod map_outputs;
mod mapping_backend;
mod motion;
mod perception;
mod reference_point;
mod robustness;
mod segmenter_agreement;
mod sim_sensors;
mod tracking;
