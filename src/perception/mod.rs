//! The perception front-end (paper §III-C): per RGB-D frame, the instance masks of trunks and
//! poles ([`segmenter`]), with persistent track ids and a 3-D reference point per mask, the
//! observations O_t = {(p_i^c, s_i, c_i, τ_i)} the mapping stage consumes.

pub mod frame_selection;
pub mod motion;
pub mod observations;
pub mod reference_point;
pub mod segmenter;
pub mod stage;
pub mod tracker;

use std::path::PathBuf;

use crate::landmarks::LandmarkClass;

#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    #[error("ONNX Runtime could not be loaded from {library}: {message} (run scripts/setup, or set ORT_DYLIB_PATH to a libonnxruntime.so of version {version} or later)", version = crate::environment::ONNXRUNTIME_VERSION)]
    Runtime { library: PathBuf, message: String },
    #[error("{model}: {message}")]
    Model { model: PathBuf, message: String },
    #[error("the execution provider {provider} of {library}: {message}")]
    ExecutionProvider {
        provider: &'static str,
        library: PathBuf,
        message: String,
    },
    /// A configuration the stage cannot run with.
    #[error("{0}")]
    Unsupported(String),
}

/// A binary mask over a rectangle of the image.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    pub x0: u32,
    pub y0: u32,
    pub width: u32,
    pub height: u32,
    /// Row-major, `width × height`.
    pub data: Vec<bool>,
}

impl Mask {
    /// The image pixels (u, v) the mask covers.
    pub fn pixels(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        self.data
            .iter()
            .enumerate()
            .filter(|(_, &b)| b)
            .map(|(i, _)| {
                (
                    self.x0 + i as u32 % self.width,
                    self.y0 + i as u32 / self.width,
                )
            })
    }
}

/// One segmented instance in one image.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    pub class: LandmarkClass,
    /// The model's class index.
    pub class_index: usize,
    /// s_i.
    pub confidence: f32,
    /// x0, y0, x1, y1 in image pixels.
    pub bbox: [f32; 4],
    pub mask: Mask,
}
