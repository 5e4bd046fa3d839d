//! The evaluation stage: how good the perception front-end is (instance segmentation average
//! precision as pycocotools' COCOeval, tracking HOTA as TrackEval) on data read from, or written
//! to, the interchange formats those tools read, so a user's numbers can be reproduced with them.

pub mod ablation;
pub mod calibration;
pub mod changes;
pub mod gaps;
pub mod map;
pub mod perception;
pub mod trajectory;

use std::path::{Path, PathBuf};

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

/// An error in `field` of the JSON file `path`.
fn field(path: &Path, field: &str, message: impl ToString) -> EvalError {
    EvalError::Field {
        path: path.to_path_buf(),
        field: field.to_string(),
        message: message.to_string(),
    }
}

fn read(path: &Path) -> Result<String, EvalError> {
    std::fs::read_to_string(path).map_err(|source| EvalError::Io {
        path: path.to_path_buf(),
        source,
    })
}
