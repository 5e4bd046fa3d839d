//! The evaluation stage: how good the perception front-end is (instance segmentation average
//! precision as pycocotools' COCOeval, tracking HOTA as TrackEval) on data read from, or written
//! to, the interchange formats those tools read, so a user's numbers can be reproduced with them.

pub mod ablation;
pub mod gaps;
pub mod map;
pub mod perception;
pub mod trajectory;

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A line of a MOTChallenge text file (1-based).
    #[error("{path}:{line}: {message}")]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A COCO JSON file: `field` names where, e.g. `annotations[3].segmentation`.
    #[error("{path}: {field}: {message}")]
    Field {
        path: PathBuf,
        field: String,
        message: String,
    },
    /// Input handed to an evaluator directly that the reference tools would refuse too.
    #[error("{0}")]
    Input(String),
}
