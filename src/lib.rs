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
pub mod inventory;
pub mod io;
pub mod landmarks;
pub mod localize;
pub mod mapping;
pub mod output;
pub mod perception;
pub mod pipeline;
pub mod regression;
pub mod seasons;
pub mod sim;
pub mod stats;

/// Every error states only its own part and leaves its cause to `source()`, so a printer of the
/// chain (the CLI's `{:#}`) names each cause once.
#[cfg(test)]
mod error_messages {
    use std::error::Error;
    use std::path::PathBuf;

    fn disk() -> std::io::Error {
        std::io::Error::other("disk on fire")
    }

    /// Walks the chain: no link's message may hold its cause's, and the leaf appears once.
    fn states_each_cause_once(e: &(dyn Error + 'static), leaf: &str) {
        let mut line = Vec::new();
        let mut link = Some(e);
        while let Some(l) = link {
            let own = l.to_string();
            if let Some(cause) = l.source() {
                assert!(
                    !own.contains(&cause.to_string()),
                    "{own:?} repeats its cause {cause:?}"
                );
            }
            line.push(own);
            link = l.source();
        }
        let line = line.join(": ");
        assert_eq!(line.matches(leaf).count(), 1, "{line}");
    }

    #[test]
    fn each_cause_is_stated_once_along_the_chain() {
        let p = || PathBuf::from("f");
        let s = || "f".to_string();
        let gtsam = || gtsam_sys::Error {
            operation: "ISAM2::update",
            message: "indeterminant system".into(),
        };
        let sqlite = rusqlite::Error::InvalidQuery.to_string();
        let chains: Vec<(Box<dyn Error + 'static>, &str)> = vec![
            (
                Box::new(crate::config::ConfigError::Read {
                    path: p(),
                    source: disk(),
                }),
                "disk on fire",
            ),
            (
                Box::new(crate::pipeline::PipelineError::Io(
                    crate::io::IoError::Open {
                        path: p(),
                        source: disk(),
                    },
                )),
                "disk on fire",
            ),
            (
                Box::new(crate::pipeline::PipelineError::Mapping {
                    path: p(),
                    source: crate::mapping::MappingError::Gtsam(gtsam()),
                }),
                "indeterminant system",
            ),
            (
                Box::new(crate::io::IoError::Sqlite {
                    path: p(),
                    source: rusqlite::Error::InvalidQuery,
                }),
                &sqlite,
            ),
            (
                Box::new(crate::sim::SimError::Write {
                    path: p(),
                    source: disk(),
                }),
                "disk on fire",
            ),
            (
                Box::new(crate::sim::layout::SurveyError::GeoJson(
                    crate::landmarks::GeoJsonError::Io {
                        path: s(),
                        source: disk(),
                    },
                )),
                "disk on fire",
            ),
            (
                Box::new(crate::output::set::SetError::Io {
                    path: p(),
                    source: disk(),
                }),
                "disk on fire",
            ),
            (
                Box::new(crate::output::map_files::OutputError::Io {
                    path: p(),
                    source: disk(),
                }),
                "disk on fire",
            ),
            (
                Box::new(crate::perception::observations::ObservationsError::Csv {
                    path: s(),
                    source: csv::Error::from(disk()),
                }),
                "disk on fire",
            ),
            (
                Box::new(crate::eval::ablation::AblationError::Eval(
                    crate::eval::EvalError::Io {
                        path: p(),
                        source: disk(),
                    },
                )),
                "disk on fire",
            ),
            (
                Box::new(crate::landmarks::LandmarkFileError::Io {
                    path: s(),
                    source: disk(),
                }),
                "disk on fire",
            ),
            (
                Box::new(crate::regression::RegressionError::Io {
                    path: p(),
                    source: disk(),
                }),
                "disk on fire",
            ),
            (
                Box::new(crate::regression::RunError::Write {
                    path: p(),
                    source: disk(),
                }),
                "disk on fire",
            ),
            (
                Box::new(crate::io::tum::TumError::Io {
                    path: s(),
                    source: disk(),
                }),
                "disk on fire",
            ),
            (
                Box::new(crate::detect::DetectError::Write {
                    path: p(),
                    source: disk(),
                }),
                "disk on fire",
            ),
        ];
        for (e, leaf) in &chains {
            states_each_cause_once(e.as_ref(), leaf);
        }
    }
}
