//! TUM trajectory files (`timestamp tx ty tz qx qy qz qw`, as `evo` reads them), with vinept's
//! comment line naming the ENU datum the positions are in, so trajectories in different local
//! frames can be compared.

use std::path::Path;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::geo::{Datum, Geodetic};

const DATUM_PREFIX: &str = "# vinept ENU datum lat lon alt:";

/// The comment line (with its newline) that records `datum`.
pub fn datum_line(datum: &Datum) -> String {
    let d = &datum.0;
    format!("{DATUM_PREFIX} {:.9} {:.9} {:.4}\n", d.lat, d.lon, d.alt)
}

/// The datum a line records when it is vinept's datum comment: None for any other line, an
/// error message when it is one but malformed. Other files in an ENU frame (an ENU CSV of ground
/// truth) carry the same line.
pub fn parse_datum_line(line: &str) -> Option<Result<Datum, String>> {
    let rest = line.strip_prefix(DATUM_PREFIX)?;
    Some(match finite_numbers(rest).as_deref() {
        Some(&[lat, lon, alt]) => Ok(Datum(Geodetic { lat, lon, alt })),
        _ => Err(format!("the datum line needs three numbers: {line:?}")),
    })
}

/// The whitespace-separated numbers of `s`, None when one is not a finite number.
fn finite_numbers(s: &str) -> Option<Vec<f64>> {
    s.split_whitespace()
        .map(|w| w.parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect()
}

#[derive(Clone, Debug, PartialEq)]
pub struct TumPose {
    /// Seconds.
    pub time: f64,
    pub position: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
}

/// The pose at `time`, interpolated linearly (the position) and spherically (the rotation)
/// between the poses on either side of it; None outside the poses' time span. `poses` are in
/// increasing time.
pub fn pose_at(poses: &[TumPose], time: f64) -> Option<(Vector3<f64>, UnitQuaternion<f64>)> {
    let i = poses.partition_point(|p| p.time <= time);
    if i == 0 || i == poses.len() && poses[i - 1].time < time {
        return None;
    }
    let (a, b) = if i == poses.len() {
        (&poses[i.checked_sub(2)?], &poses[i - 1])
    } else {
        (&poses[i - 1], &poses[i])
    };
    let s = (time - a.time) / (b.time - a.time);
    Some((
        a.position.lerp(&b.position, s),
        a.rotation.slerp(&b.rotation, s),
    ))
}

#[derive(Debug, thiserror::Error)]
pub enum TumError {
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Line {
        path: String,
        line: usize,
        message: String,
    },
}

/// A TUM file: its datum (when it has vinept's comment) and its poses, in file order.
pub fn read_tum(path: &Path) -> Result<(Option<Datum>, Vec<TumPose>), TumError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| TumError::Io {
        path: shown.clone(),
        source,
    })?;
    let mut datum = None;
    let mut poses = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let fail = |message: String| TumError::Line {
            path: shown.clone(),
            line: i + 1,
            message,
        };
        if let Some(parsed) = parse_datum_line(line) {
            datum = Some(parsed.map_err(fail)?);
            continue;
        }
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        match finite_numbers(line).as_deref() {
            Some(&[time, x, y, z, qx, qy, qz, qw]) => poses.push(TumPose {
                time,
                position: Vector3::new(x, y, z),
                rotation: UnitQuaternion::from_quaternion(Quaternion::new(qw, qx, qy, qz)),
            }),
            _ => {
                return Err(fail(format!(
                    "expected 8 finite numbers (timestamp tx ty tz qx qy qz qw): {line:?}"
                )))
            }
        }
    }
    Ok((datum, poses))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_datum_and_the_poses_and_names_a_bad_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.tum");
        let datum = Datum(Geodetic {
            lat: 44.5,
            lon: 11.35,
            alt: 40.0,
        });
        std::fs::write(
            &path,
            format!(
                "{}# other comment\n1.5 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n",
                datum_line(&datum)
            ),
        )
        .unwrap();
        let (d, poses) = read_tum(&path).unwrap();
        assert_eq!(d, Some(datum));
        assert_eq!(poses.len(), 1);
        assert_eq!(
            (poses[0].time, poses[0].position),
            (1.5, Vector3::new(1.0, 2.0, 3.0))
        );
        assert!((poses[0].rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        std::fs::write(&path, "1 2 3\n").unwrap();
        assert!(read_tum(&path)
            .unwrap_err()
            .to_string()
            .contains("t.tum:1: expected 8 finite numbers"));
    }
}
