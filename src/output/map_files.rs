//! The map and trajectory of a [`MapResult`] as files for GIS tools, spreadsheets and `evo`:
//! `map.geojson`, `map.csv`, `trajectory.csv`, `trajectory.tum`, `trajectory.geojson`,
//! `rows.geojson`, and all of them for Foxglove in `map.mcap` ([`super::foxglove`]).
//!
//! Every file is written whole or not at all (`write_atomic`), and identical input gives
//! identical bytes: rows follow the input order, JSON keys are sorted and nothing of the run
//! (time, host) goes in.

use std::path::{Path, PathBuf};

use geojson::{Feature, FeatureCollection, Geometry, JsonObject, JsonValue};
use nalgebra::Vector3;

use crate::files::write_atomic;
use crate::geo::Geodetic;
use crate::landmarks::{geojson_position, to_geojson, MapPoint};
use crate::mapping::{LandmarkEstimate, MapResult, TrajectoryPose};

/// A result file that could not be made; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Encode { path: PathBuf, message: String },
}

impl OutputError {
    pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
        move |source| OutputError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub(crate) fn encode(path: &Path, message: impl ToString) -> OutputError {
        OutputError::Encode {
            path: path.to_path_buf(),
            message: message.to_string(),
        }
    }
}

pub const MAP_GEOJSON: &str = "map.geojson";
pub const MAP_CSV: &str = "map.csv";
pub const TRAJECTORY_CSV: &str = "trajectory.csv";
pub const TRAJECTORY_TUM: &str = "trajectory.tum";
pub const TRAJECTORY_GEOJSON: &str = "trajectory.geojson";
pub const ROWS_GEOJSON: &str = "rows.geojson";

/// Makes one file's bytes (the path is for error messages).
type Render = fn(&MapResult, &Path) -> Result<Vec<u8>, OutputError>;

/// Writes the seven map and trajectory files into `dir` (which must exist) and returns their
/// paths in the order above. A failure leaves the files written before it in place, each whole.
pub fn write_map_outputs(dir: &Path, result: &MapResult) -> Result<Vec<PathBuf>, OutputError> {
    let [csv, tum, geojson] = TRAJECTORY_FILES;
    write_files(
        dir,
        result,
        &[
            (MAP_GEOJSON, |r, _| Ok(map_geojson(r).into_bytes())),
            (MAP_CSV, map_csv),
            csv,
            tum,
            geojson,
            (ROWS_GEOJSON, |r, _| Ok(rows_geojson(r).into_bytes())),
            (super::foxglove::MAP_MCAP, super::foxglove::map_mcap),
        ],
    )
}

/// The trajectory's three files: CSV, TUM, GeoJSON.
const TRAJECTORY_FILES: [(&str, Render); 3] = [
    (TRAJECTORY_CSV, trajectory_csv),
    (TRAJECTORY_TUM, |r, _| Ok(trajectory_tum(r).into_bytes())),
    (TRAJECTORY_GEOJSON, |r, _| {
        Ok(trajectory_geojson(r).into_bytes())
    }),
];

/// Writes the trajectory's three files into `dir` (`trajectory.csv`, `.tum`, `.geojson`).
pub fn write_trajectory_outputs(
    dir: &Path,
    result: &MapResult,
) -> Result<Vec<PathBuf>, OutputError> {
    write_files(dir, result, &TRAJECTORY_FILES)
}

fn write_files(
    dir: &Path,
    result: &MapResult,
    files: &[(&str, Render)],
) -> Result<Vec<PathBuf>, OutputError> {
    let mut written = Vec::with_capacity(files.len());
    for (name, render) in files {
        let path = dir.join(name);
        let bytes = render(result, &path)?;
        write_atomic(&path, &bytes).map_err(OutputError::io(&path))?;
        written.push(path);
    }
    Ok(written)
}

/// A landmark as the map files write it: WGS84, with its id, class and row.
pub fn map_point(datum: &crate::geo::Datum, l: &LandmarkEstimate) -> MapPoint {
    MapPoint {
        id: l.id,
        class: l.class,
        row: l.row,
        position: datum.to_geodetic(&l.enu),
    }
}

/// What a GIS user needs to read a file right, as the collection's `vinept` member: the
/// coordinates' reference system and precision, the units of the properties, and the datum of
/// the ENU frame the CSV and TUM files share.
pub(crate) fn file_notes(result: &MapResult) -> JsonObject {
    let d = &result.datum.0;
    let notes = serde_json::json!({
        "coordinates": "WGS84 (EPSG:4979): longitude and latitude in degrees to 1e-9 (0.1 mm), ellipsoidal height in metres to 1e-4",
        "units": "sigma_e, sigma_n, sigma_h, length: metres; n_obs, tracks: counts",
        "enu_datum": {"lat": d.lat, "lon": d.lon, "alt": d.alt},
        "vinept_version": env!("CARGO_PKG_VERSION"),
    });
    JsonObject::from_iter([("vinept".to_string(), notes)])
}

/// `map.geojson`: the landmarks through `landmarks::to_geojson`, with the estimate's quality as
/// extra properties.
pub fn map_geojson(result: &MapResult) -> String {
    let points: Vec<MapPoint> = result
        .landmarks
        .iter()
        .map(|l| map_point(&result.datum, l))
        .collect();
    let notes = file_notes(result);
    to_geojson(
        &points,
        |p| {
            // The closure gets a point of `points`; its index finds the estimate even if ids repeat.
            let Some(l) = points
                .iter()
                .position(|q| std::ptr::eq(q, p))
                .map(|i| &result.landmarks[i])
            else {
                return JsonObject::new();
            };
            let (sigma_e, sigma_n) = l.sigma_en();
            let mut extra = JsonObject::new();
            extra.insert("n_obs".into(), JsonValue::from(l.observations));
            extra.insert("tracks".into(), JsonValue::from(l.tracks));
            extra.insert(
                "sigma_h".into(),
                JsonValue::from(tenth_mm(l.sigma_horizontal())),
            );
            extra.insert("sigma_e".into(), JsonValue::from(tenth_mm(sigma_e)));
            extra.insert("sigma_n".into(), JsonValue::from(tenth_mm(sigma_n)));
            if l.members.len() > 1 {
                extra.insert("members".into(), JsonValue::from(l.members.clone()));
            }
            extra
        },
        notes,
    )
}

/// σ to 0.1 mm, as in `map.csv`: all the digits of an f64 are noise in a GIS attribute table.
pub(crate) fn tenth_mm(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}

/// Writes each file whole (atomically), in order; returns their paths.
pub(crate) fn write_files_atomic(
    files: Vec<(PathBuf, Vec<u8>)>,
) -> Result<Vec<PathBuf>, OutputError> {
    let mut written = Vec::with_capacity(files.len() + 1);
    for (path, bytes) in files {
        write_atomic(&path, &bytes).map_err(OutputError::io(&path))?;
        written.push(path);
    }
    Ok(written)
}

/// A run report as its file holds it: pretty JSON and a final newline.
pub(crate) fn report_bytes(report: &impl serde::Serialize) -> Vec<u8> {
    let mut text = serde_json::to_string_pretty(report).expect("the report serialises");
    text.push('\n');
    text.into_bytes()
}

pub(crate) fn csv_bytes(
    path: &Path,
    header: &[&str],
    rows: impl Iterator<Item = Vec<String>>,
) -> Result<Vec<u8>, OutputError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(header)
        .map_err(|e| OutputError::encode(path, e))?;
    for row in rows {
        w.write_record(&row)
            .map_err(|e| OutputError::encode(path, e))?;
    }
    w.into_inner()
        .map_err(|e| OutputError::encode(path, e.error()))
}

pub const MAP_CSV_HEADER: [&str; 14] = [
    "id", "class", "east", "north", "up", "lat", "lon", "alt", "sigma_e", "sigma_n", "sigma_h",
    "n_obs", "tracks", "row",
];

/// `map.csv`: ENU to 0.1 mm, lat/lon to 1e-9° (0.1 mm), heights and σ to 0.1 mm.
fn map_csv(result: &MapResult, path: &Path) -> Result<Vec<u8>, OutputError> {
    let rows = result.landmarks.iter().map(|l| {
        let g = result.datum.to_geodetic(&l.enu);
        let (sigma_e, sigma_n) = l.sigma_en();
        let mut row = vec![l.id.to_string(), l.class.name().to_string()];
        row.extend(enu_fields(&l.enu));
        row.extend(geodetic_fields(&g));
        row.extend([sigma_e, sigma_n, l.sigma_horizontal()].map(|s| format!("{s:.4}")));
        row.extend([
            l.observations.to_string(),
            l.tracks.to_string(),
            l.row.map(|r| r.to_string()).unwrap_or_default(),
        ]);
        row
    });
    csv_bytes(path, &MAP_CSV_HEADER, rows)
}

fn enu_fields(enu: &Vector3<f64>) -> [String; 3] {
    [enu.x, enu.y, enu.z].map(|v| format!("{v:.4}"))
}

fn geodetic_fields(g: &Geodetic) -> [String; 3] {
    [
        format!("{:.9}", g.lat),
        format!("{:.9}", g.lon),
        format!("{:.4}", g.alt),
    ]
}

pub const TRAJECTORY_CSV_HEADER: [&str; 18] = [
    "stamp_ns", "east", "north", "up", "qx", "qy", "qz", "qw", "ve", "vn", "vu", "lat", "lon",
    "alt", "sigma_e", "sigma_n", "sigma_u", "gnss",
];

/// `trajectory.csv`: one row per keyframe; σ empty where the marginal was not computed.
fn trajectory_csv(result: &MapResult, path: &Path) -> Result<Vec<u8>, OutputError> {
    let rows = result.trajectory.iter().map(|k| {
        let t = k.pose.translation.vector;
        let mut row = vec![k.stamp.to_string()];
        row.extend(enu_fields(&t));
        row.extend(quaternion_fields(k));
        row.extend([k.velocity.x, k.velocity.y, k.velocity.z].map(|v| format!("{v:.4}")));
        row.extend(geodetic_fields(&result.datum.to_geodetic(&t)));
        match k.position_sigma {
            Some(s) => row.extend([s.x, s.y, s.z].map(|v| format!("{v:.4}"))),
            None => row.extend([String::new(), String::new(), String::new()]),
        }
        row.push(k.gnss.to_string());
        row
    });
    csv_bytes(path, &TRAJECTORY_CSV_HEADER, rows)
}

fn quaternion_fields(k: &TrajectoryPose) -> [String; 4] {
    let q = k.pose.rotation.coords; // [i, j, k, w]
    [q.x, q.y, q.z, q.w].map(|v| format!("{v:.9}"))
}

/// Nanoseconds as decimal seconds, exactly (a u64 of ns does not fit an f64's 53 bits).
fn seconds(stamp_ns: u64) -> String {
    format!(
        "{}.{:09}",
        stamp_ns / 1_000_000_000,
        stamp_ns % 1_000_000_000
    )
}

/// `trajectory.tum`: `timestamp tx ty tz qx qy qz qw` in ENU for `evo`, after a `#` line giving
/// the datum (evo skips comment lines).
pub fn trajectory_tum(result: &MapResult) -> String {
    let mut text = crate::io::tum::datum_line(&result.datum);
    for k in &result.trajectory {
        let t = k.pose.translation.vector;
        let [qx, qy, qz, qw] = quaternion_fields(k);
        text.push_str(&format!(
            "{} {:.6} {:.6} {:.6} {qx} {qy} {qz} {qw}\n",
            seconds(k.stamp),
            t.x,
            t.y,
            t.z
        ));
    }
    text
}

/// `trajectory.geojson`: one LineString feature `[lon, lat, alt]` of the keyframes. RFC 7946
/// wants two positions or more in a LineString, so a shorter trajectory gets a null geometry.
pub fn trajectory_geojson(result: &MapResult) -> String {
    let coords: Vec<Vec<f64>> = result
        .trajectory
        .iter()
        .map(|k| geojson_position(&result.datum.to_geodetic(&k.pose.translation.vector)))
        .collect();
    let mut properties = JsonObject::new();
    properties.insert("keyframes".into(), JsonValue::from(result.trajectory.len()));
    if let (Some(first), Some(last)) = (result.trajectory.first(), result.trajectory.last()) {
        properties.insert("start_stamp_ns".into(), JsonValue::from(first.stamp));
        properties.insert("end_stamp_ns".into(), JsonValue::from(last.stamp));
    }
    let geometry = (coords.len() >= 2).then(|| Geometry::new_line_string(coords));
    let feature = Feature {
        geometry,
        properties: Some(properties),
        ..Feature::default()
    };
    feature_collection(vec![feature], file_notes(result))
}

pub(crate) fn feature_collection(features: Vec<Feature>, notes: JsonObject) -> String {
    let collection = FeatureCollection {
        bbox: None,
        features,
        foreign_members: Some(notes),
    };
    let mut text = serde_json::to_string_pretty(&collection).expect("GeoJSON serialises");
    text.push('\n');
    text
}

/// `rows.geojson`: per vine row the mapper assigned, a LineString through its landmarks in order
/// along the row (by their projection on the row's principal direction), with the row number, its
/// counts of poles and trunks, and its length. A row of one landmark has a null geometry.
pub fn rows_geojson(result: &MapResult) -> String {
    let mut rows: std::collections::BTreeMap<u32, Vec<&LandmarkEstimate>> =
        std::collections::BTreeMap::new();
    for l in &result.landmarks {
        if let Some(row) = l.row {
            rows.entry(row).or_default().push(l);
        }
    }
    let features = rows
        .into_iter()
        .map(|(row, mut members)| {
            let xy: Vec<nalgebra::Vector2<f64>> = members.iter().map(|l| l.enu.xy()).collect();
            let mean = xy.iter().sum::<nalgebra::Vector2<f64>>() / xy.len() as f64;
            let along = crate::mapping::rows::principal_direction(&xy);
            members.sort_by(|a, b| {
                (a.enu.xy() - mean)
                    .dot(&along)
                    .total_cmp(&(b.enu.xy() - mean).dot(&along))
                    .then(a.id.cmp(&b.id))
            });
            let coords: Vec<Vec<f64>> = members
                .iter()
                .map(|l| geojson_position(&result.datum.to_geodetic(&l.enu)))
                .collect();
            let length: f64 = members
                .windows(2)
                .map(|w| (w[1].enu.xy() - w[0].enu.xy()).norm())
                .sum();
            let count = |class| members.iter().filter(|l| l.class == class).count();
            let mut properties = JsonObject::new();
            properties.insert("row".into(), JsonValue::from(row));
            properties.insert(
                "poles".into(),
                JsonValue::from(count(crate::landmarks::LandmarkClass::Pole)),
            );
            properties.insert(
                "trunks".into(),
                JsonValue::from(count(crate::landmarks::LandmarkClass::Trunk)),
            );
            properties.insert("length".into(), JsonValue::from(tenth_mm(length)));
            Feature {
                geometry: (coords.len() >= 2).then(|| Geometry::new_line_string(coords)),
                properties: Some(properties),
                ..Feature::default()
            }
        })
        .collect();
    feature_collection(features, file_notes(result))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::Datum;
    use crate::landmarks::LandmarkClass;
    use crate::mapping::MappingReport;
    use nalgebra::{Isometry3, Matrix3};

    fn result(keyframes: usize) -> MapResult {
        let trajectory = (0..keyframes)
            .map(|i| TrajectoryPose {
                stamp: 1_700_000_000_123_456_789 + i as u64 * 500_000_000,
                pose: Isometry3::translation(i as f64, 0.0, 0.0),
                velocity: Vector3::new(2.0, 0.0, 0.0),
                position_sigma: None,
                gnss: i % 2 == 0,
            })
            .collect();
        let landmark = LandmarkEstimate {
            id: 4,
            class: LandmarkClass::Pole,
            enu: Vector3::new(1.0, 2.0, 0.5),
            covariance: Matrix3::from_diagonal(&Vector3::new(0.0009, 0.0016, 0.01)),
            observations: 12,
            tracks: 2,
            members: vec![4, 9],
            row: None,
        };
        MapResult {
            datum: Datum(Geodetic {
                lat: 44.5,
                lon: 11.3,
                alt: 40.0,
            }),
            landmarks: vec![landmark],
            trajectory,
            report: MappingReport::default(),
        }
    }

    #[test]
    fn output_formats() {
        assert_eq!(seconds(1_700_000_000_000_000_001), "1700000000.000000001");
        assert_eq!(seconds(5), "0.000000005");
        let r = result(3);
        let tum = trajectory_tum(&r);
        assert_eq!(tum.lines().nth(1).unwrap(), "1700000000.123456789 0.000000 0.000000 0.000000 0.000000000 0.000000000 0.000000000 1.000000000");
        let csv = String::from_utf8(map_csv(&r, Path::new("map.csv")).unwrap()).unwrap();
        assert!(
            csv.lines()
                .nth(1)
                .unwrap()
                .ends_with(",0.0300,0.0400,0.0500,12,2,"),
            "{csv}"
        );
        let json: serde_json::Value = serde_json::from_str(&map_geojson(&r)).unwrap();
        let props = &json["features"][0]["properties"];
        assert_eq!(
            (props["members"].clone(), props["sigma_h"].as_f64()),
            (serde_json::json!([4, 9]), Some(0.05))
        );
        assert!(props.get("row").is_none());
        // One keyframe is no LineString (RFC 7946 §3.1.4) but still a feature with its count.
        let json: serde_json::Value =
            serde_json::from_str(&trajectory_geojson(&result(1))).unwrap();
        assert!(json["features"][0]["geometry"].is_null());
        assert_eq!(json["features"][0]["properties"]["keyframes"], 1);
    }
}
