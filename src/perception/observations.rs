//! The perception stage's observations as a CSV file (`observations.csv`), one row per
//! observation, so the back-end can be re-run without the front-end: `x, y, z` is the base
//! reference point, `centroid_x, _y, _z` the centroid (the `rd` ablation), camera frame, m.

use std::path::Path;

use nalgebra::Vector3;

use super::reference_point::ReferencePoints;
use crate::landmarks::LandmarkClass;

/// One landmark observation of one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Index of the frame in the campaign's paired RGB-D frames, from 0.
    pub frame: u64,
    /// The colour image's header stamp, ns.
    pub stamp: u64,
    /// τ_i.
    pub track_id: u64,
    /// c_i.
    pub class: LandmarkClass,
    /// s_i.
    pub confidence: f32,
    /// The matched detection's box, x0, y0, x1, y1 in image pixels.
    pub bbox: [f32; 4],
    /// p_i^c in the camera optical frame (x right, y down, z forward), m, both ways: the
    /// back-end takes the one `[perception] reference_point` names.
    pub reference: ReferencePoints,
    /// Valid depth points of the mask.
    pub points: usize,
    /// Index of the matched detection in the frame's `FrameResult::segmented` (perception::stage).
    pub detection: usize,
}

/// The file's name in an output folder.
pub const FILE: &str = "observations.csv";

pub const HEADER: [&str; 16] = [
    "frame",
    "stamp_ns",
    "track_id",
    "class",
    "confidence",
    "x0",
    "y0",
    "x1",
    "y1",
    "x",
    "y",
    "z",
    "centroid_x",
    "centroid_y",
    "centroid_z",
    "points",
];

#[derive(Debug, thiserror::Error)]
pub enum ObservationsError {
    #[error("{path}")]
    Csv { path: String, source: csv::Error },
    #[error("{path}: line {line}: {message}")]
    Row {
        path: String,
        line: u64,
        message: String,
    },
    #[error("{path}: the header is not vinept's observations header ({expected})")]
    Header { path: String, expected: String },
}

/// The CSV text of `observations` (header included). Numbers are written in their shortest
/// exact form, so a back-end run from the file equals one from the stage itself.
pub fn to_csv<'a>(observations: impl IntoIterator<Item = &'a Observation>) -> String {
    use std::fmt::Write as _;
    let mut csv = HEADER.join(",");
    csv.push('\n');
    for o in observations {
        let (b, p, c) = (o.bbox, o.reference.base, o.reference.centroid);
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            o.frame,
            o.stamp,
            o.track_id,
            o.class.name(),
            o.confidence,
            b[0],
            b[1],
            b[2],
            b[3],
            p.x,
            p.y,
            p.z,
            c.x,
            c.y,
            c.z,
            o.points
        );
    }
    csv
}

/// Reads a file written by [`to_csv`]; `detection` is 0 (the frame's detections are not kept).
pub fn read_csv(path: &Path) -> Result<Vec<Observation>, ObservationsError> {
    let shown = path.display().to_string();
    let mut reader = csv::Reader::from_path(path).map_err(|source| ObservationsError::Csv {
        path: shown.clone(),
        source,
    })?;
    let header = reader.headers().map_err(|source| ObservationsError::Csv {
        path: shown.clone(),
        source,
    })?;
    if header.iter().ne(HEADER.iter().copied()) {
        return Err(ObservationsError::Header {
            path: shown,
            expected: HEADER.join(","),
        });
    }
    let mut out = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|source| ObservationsError::Csv {
            path: shown.clone(),
            source,
        })?;
        let line = record.position().map_or(0, |p| p.line());
        let fail = |message: String| ObservationsError::Row {
            path: shown.clone(),
            line,
            message,
        };
        let field = |i: usize| record.get(i).unwrap_or("");
        let number = |i: usize| {
            field(i)
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    fail(format!(
                        "{} = {:?} is not a finite number",
                        HEADER[i],
                        field(i)
                    ))
                })
        };
        let integer = |i: usize| {
            field(i).parse::<u64>().map_err(|_| {
                fail(format!(
                    "{} = {:?} is not a whole number",
                    HEADER[i],
                    field(i)
                ))
            })
        };
        let class = match field(3) {
            "trunk" => LandmarkClass::Trunk,
            "pole" => LandmarkClass::Pole,
            other => return Err(fail(format!("class = {other:?} is neither trunk nor pole"))),
        };
        out.push(Observation {
            frame: integer(0)?,
            stamp: integer(1)?,
            track_id: integer(2)?,
            class,
            confidence: number(4)? as f32,
            bbox: [
                number(5)? as f32,
                number(6)? as f32,
                number(7)? as f32,
                number(8)? as f32,
            ],
            reference: ReferencePoints {
                base: Vector3::new(number(9)?, number(10)?, number(11)?),
                centroid: Vector3::new(number(12)?, number(13)?, number(14)?),
            },
            points: integer(15)? as usize,
            detection: 0,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observations_survive_the_file_and_bad_rows_are_named() {
        let o = Observation {
            frame: 3,
            stamp: 1_700_000_000_100_000_000,
            track_id: 12,
            class: LandmarkClass::Pole,
            confidence: 0.9125,
            bbox: [10.0, 20.5, 30.25, 400.0],
            reference: ReferencePoints {
                base: Vector3::new(-0.5, 0.25, 4.125),
                centroid: Vector3::new(-0.5000000000000001, -0.3, 1e-300),
            },
            points: 321,
            detection: 0,
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("observations.csv");
        std::fs::write(&path, to_csv([&o])).unwrap();
        assert_eq!(read_csv(&path).unwrap(), vec![o]);
        std::fs::write(
            &path,
            format!(
                "{}\n1,2,3,tree,0.9,0,0,1,1,0,0,1,0,0,1,40\n",
                HEADER.join(",")
            ),
        )
        .unwrap();
        let e = read_csv(&path).unwrap_err().to_string();
        assert!(
            e.contains("observations.csv: line 2: class = \"tree\""),
            "{e}"
        );
        std::fs::write(
            &path,
            format!(
                "{}\n1,2,3,pole,0.9,0,0,1,1,0,NaN,1,0,0,1,40\n",
                HEADER.join(",")
            ),
        )
        .unwrap();
        assert!(read_csv(&path)
            .unwrap_err()
            .to_string()
            .contains("y = \"NaN\""));
        std::fs::write(
            &path,
            format!(
                "{}\n1,2,3,pole,0.9,0,0,1,1,0,0,1,0,inf,1,40\n",
                HEADER.join(",")
            ),
        )
        .unwrap();
        assert!(read_csv(&path)
            .unwrap_err()
            .to_string()
            .contains("centroid_y = \"inf\""));
        std::fs::write(&path, "a,b\n1,2\n").unwrap();
        assert!(matches!(
            read_csv(&path),
            Err(ObservationsError::Header { .. })
        ));
        // A file of the earlier 13-column format (no centroid) is refused by its header, not misread.
        let old = "frame,stamp_ns,track_id,class,confidence,x0,y0,x1,y1,x,y,z,points\n1,2,3,pole,0.9,0,0,1,1,0,0,1,40\n";
        std::fs::write(&path, old).unwrap();
        assert!(matches!(
            read_csv(&path),
            Err(ObservationsError::Header { .. })
        ));
    }
}
