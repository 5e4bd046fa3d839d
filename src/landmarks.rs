//! The paper's landmarks as plain data shared by the stages: a class, an id, the row, a WGS84
//! position — and their GeoJSON form (RFC 7946: one Point per landmark, lon/lat order), read with
//! configurable property names so a user's survey file can be used as it is.

use std::path::Path;

use geojson::{Feature, FeatureCollection, Geometry, GeometryValue, JsonObject, JsonValue};
use serde::{Deserialize, Serialize};

use crate::geo::Geodetic;

mod assignment;
mod files;
mod map_file;
pub use assignment::{assign, AssignmentError};
pub use files::{read_csv, read_landmarks, LandmarkFileError};
pub use map_file::MapFile;

/// c_i of the paper: trunk = 0, pole = 1 (the model's class ids).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LandmarkClass {
    Trunk,
    Pole,
}

impl LandmarkClass {
    pub fn id(self) -> u32 {
        match self {
            LandmarkClass::Trunk => 0,
            LandmarkClass::Pole => 1,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            LandmarkClass::Trunk => "trunk",
            LandmarkClass::Pole => "pole",
        }
    }
}

/// A ground-truth property the simulator writes: in how many camera frames the landmark showed
/// enough pixels to be detected — what a short campaign can fairly be scored on.
pub const FRAMES_VISIBLE: &str = "frames_visible";

/// One landmark on the map.
#[derive(Clone, Debug, PartialEq)]
pub struct MapPoint {
    pub id: u64,
    pub class: LandmarkClass,
    pub row: Option<u32>,
    pub position: Geodetic,
}

/// How a GeoJSON file names its properties; the defaults are vinept's own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PropertyNames {
    pub id: String,
    pub class: String,
    pub row: String,
    /// Values of the class property meaning pole and trunk (compared case-insensitively).
    pub pole: String,
    pub trunk: String,
}

impl PropertyNames {
    /// The class a value of the class property names (compared case-insensitively).
    pub fn parse_class(&self, value: &str) -> Result<LandmarkClass, String> {
        if value.eq_ignore_ascii_case(&self.pole) {
            Ok(LandmarkClass::Pole)
        } else if value.eq_ignore_ascii_case(&self.trunk) {
            Ok(LandmarkClass::Trunk)
        } else {
            Err(format!(
                "{} = {value:?} is neither {:?} nor {:?}",
                self.class, self.pole, self.trunk
            ))
        }
    }
}

impl Default for PropertyNames {
    fn default() -> Self {
        PropertyNames {
            id: "id".into(),
            class: "class".into(),
            row: "row".into(),
            pole: "pole".into(),
            trunk: "trunk".into(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum GeoJsonError {
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not GeoJSON: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: feature {index}: {message}")]
    Feature {
        path: String,
        index: usize,
        message: String,
    },
}

/// A GeoJSON position `[lon, lat, alt]` at the precision every vinept file states: 1e-9° (0.1 mm
/// on the ground) and 0.1 mm of height, as in the CSV files, so a map re-read from either scores
/// the same.
pub fn geojson_position(g: &Geodetic) -> Vec<f64> {
    let round = |v: f64, scale: f64| (v * scale).round() / scale;
    vec![round(g.lon, 1e9), round(g.lat, 1e9), round(g.alt, 1e4)]
}

/// The landmarks as a FeatureCollection, 3-D points `[lon, lat, alt]` (see [`geojson_position`]),
/// ids, classes and rows as properties (plus any extra per-point properties from `extra`), and
/// `members` as the collection's foreign members (RFC 7946 §6.1).
pub fn to_geojson(
    points: &[MapPoint],
    extra: impl Fn(&MapPoint) -> JsonObject,
    members: JsonObject,
) -> String {
    let names = PropertyNames::default();
    let features = points
        .iter()
        .map(|p| {
            let mut properties = JsonObject::new();
            properties.insert(names.id.clone(), JsonValue::from(p.id));
            properties.insert(names.class.clone(), JsonValue::from(p.class.name()));
            if let Some(row) = p.row {
                properties.insert(names.row.clone(), JsonValue::from(row));
            }
            properties.extend(extra(p));
            Feature {
                geometry: Some(Geometry::new_point(geojson_position(&p.position))),
                properties: Some(properties),
                ..Feature::default()
            }
        })
        .collect();
    let collection = FeatureCollection {
        bbox: None,
        features,
        foreign_members: (!members.is_empty()).then_some(members),
    };
    let mut text = serde_json::to_string_pretty(&collection).expect("GeoJSON serialises");
    text.push('\n');
    text
}

/// The FeatureCollection of a GeoJSON file.
fn read_feature_collection(path: &Path) -> Result<FeatureCollection, GeoJsonError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| GeoJsonError::Io {
        path: shown.clone(),
        source,
    })?;
    let collection: FeatureCollection = text
        .parse::<geojson::GeoJson>()
        .map_err(|e| GeoJsonError::Parse {
            path: shown.clone(),
            message: e.to_string(),
        })?
        .try_into()
        .map_err(|e: geojson::Error| GeoJsonError::Parse {
            path: shown.clone(),
            message: e.to_string(),
        })?;
    Ok(collection)
}

/// A Point feature's position (GeoJSON's [longitude, latitude, height]), checked to lie on Earth.
fn point_position(feature: &geojson::Feature) -> Result<Geodetic, String> {
    let coords = match feature.geometry.as_ref().map(|g| &g.value) {
        Some(GeometryValue::Point { coordinates: c }) if c.len() >= 2 => c.as_slice(),
        Some(other) => {
            return Err(format!(
                "a {} where a Point was expected",
                other.type_name()
            ))
        }
        None => return Err("no geometry".into()),
    };
    let position = Geodetic {
        lat: coords[1],
        lon: coords[0],
        alt: coords.get(2).copied().unwrap_or(0.0),
    };
    position
        .on_earth()
        .map_err(|e| format!("{e} (GeoJSON coordinates are [longitude, latitude, height])"))?;
    Ok(position)
}

/// The positions of a GeoJSON file's Point features, whatever their properties (others are
/// errors naming the feature).
pub fn read_points(path: &Path) -> Result<Vec<Geodetic>, GeoJsonError> {
    let collection = read_feature_collection(path)?;
    collection
        .features
        .iter()
        .enumerate()
        .map(|(index, feature)| {
            point_position(feature).map_err(|message| GeoJsonError::Feature {
                path: path.display().to_string(),
                index,
                message,
            })
        })
        .collect()
}

/// Reads Point features with a class property (others are errors naming the feature).
pub fn read_geojson(path: &Path, names: &PropertyNames) -> Result<Vec<MapPoint>, GeoJsonError> {
    let shown = path.display().to_string();
    let collection = read_feature_collection(path)?;
    let mut points = Vec::with_capacity(collection.features.len());
    for (index, feature) in collection.features.iter().enumerate() {
        let fail = |message: String| GeoJsonError::Feature {
            path: shown.clone(),
            index,
            message,
        };
        let position = point_position(feature).map_err(fail)?;
        let property = |name: &str| feature.properties.as_ref().and_then(|p| p.get(name));
        let class_value = property(&names.class)
            .and_then(JsonValue::as_str)
            .ok_or_else(|| fail(format!("no string property {:?}", names.class)))?;
        let class = names.parse_class(class_value).map_err(fail)?;
        let number = |v: Option<&JsonValue>| {
            v.and_then(|v| {
                v.as_u64()
                    .or_else(|| v.as_str().and_then(|s| s.trim().parse().ok()))
            })
        };
        points.push(MapPoint {
            id: number(property(&names.id)).unwrap_or(index as u64),
            class,
            row: number(property(&names.row)).map(|r| r as u32),
            position,
        });
    }
    Ok(points)
}

/// The landmarks of a GeoJSON file the camera saw, when the file says (the simulator's
/// [`FRAMES_VISIBLE`] on every feature), else all of them: the ground truth a map picture draws.
pub fn read_seen_geojson(
    path: &Path,
    names: &PropertyNames,
) -> Result<Vec<MapPoint>, GeoJsonError> {
    let points = read_geojson(path, names)?;
    let seen = frames_visible(path)?;
    if seen.len() != points.len() || seen.iter().any(Option::is_none) {
        return Ok(points);
    }
    Ok(points
        .into_iter()
        .zip(seen)
        .filter(|(_, frames)| frames.is_some_and(|n| n > 0))
        .map(|(p, _)| p)
        .collect())
}

/// A GeoJSON file as plain JSON, for the properties and members [`read_geojson`] does not read.
pub fn read_json(path: &Path) -> Result<JsonValue, GeoJsonError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| GeoJsonError::Io {
        path: shown.clone(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| GeoJsonError::Parse {
        path: shown,
        message: e.to_string(),
    })
}

/// Each feature's [`FRAMES_VISIBLE`] property, in the order [`read_geojson`] reads them (None
/// where a feature has none, e.g. in a surveyed file).
pub fn frames_visible(path: &Path) -> Result<Vec<Option<u64>>, GeoJsonError> {
    let shown = path.display().to_string();
    let json = read_json(path)?;
    let features = json["features"]
        .as_array()
        .ok_or_else(|| GeoJsonError::Parse {
            path: shown,
            message: "no features".into(),
        })?;
    Ok(features
        .iter()
        .map(|f| f["properties"][FRAMES_VISIBLE].as_u64())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_picture_draws_the_truth_the_camera_saw_when_the_file_says() {
        let point = |id| MapPoint {
            id,
            class: LandmarkClass::Trunk,
            row: Some(1),
            position: Geodetic {
                lat: 44.5,
                lon: 11.3 + id as f64 * 1e-5,
                alt: 40.0,
            },
        };
        let points = [point(1), point(2), point(3)];
        let dir = tempfile::tempdir().unwrap();
        let (simulated, surveyed) = (
            dir.path().join("sim.geojson"),
            dir.path().join("survey.geojson"),
        );
        let frames = |p: &MapPoint| {
            JsonObject::from_iter([(
                FRAMES_VISIBLE.to_string(),
                JsonValue::from([0, 12, 1][p.id as usize - 1]),
            )])
        };
        std::fs::write(&simulated, to_geojson(&points, frames, JsonObject::new())).unwrap();
        std::fs::write(
            &surveyed,
            to_geojson(&points, |_| JsonObject::new(), JsonObject::new()),
        )
        .unwrap();
        let names = PropertyNames::default();
        let ids = |path: &Path| {
            read_seen_geojson(path, &names)
                .unwrap()
                .iter()
                .map(|p| p.id)
                .collect::<Vec<_>>()
        };
        assert_eq!(ids(&simulated), [2, 3], "landmark 1 was seen in no frame");
        assert_eq!(
            ids(&surveyed),
            [1, 2, 3],
            "a survey says nothing of the camera: all of it"
        );
    }

    #[test]
    fn round_trips_and_reads_foreign_property_names() {
        let points = vec![
            MapPoint {
                id: 7,
                class: LandmarkClass::Pole,
                row: Some(2),
                position: Geodetic {
                    lat: 44.123456789,
                    lon: 11.987654321,
                    alt: 40.5,
                },
            },
            MapPoint {
                id: 8,
                class: LandmarkClass::Trunk,
                row: None,
                position: Geodetic {
                    lat: 44.1,
                    lon: 11.9,
                    alt: 0.0,
                },
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gt.geojson");
        std::fs::write(
            &path,
            to_geojson(&points, |_| JsonObject::new(), JsonObject::new()),
        )
        .unwrap();
        assert_eq!(
            read_geojson(&path, &PropertyNames::default()).unwrap(),
            points
        );

        // A survey as QGIS exports it: 2-D points, Italian property names, row as a string.
        let survey = r#"{"type":"FeatureCollection","features":[
            {"type":"Feature","geometry":{"type":"Point","coordinates":[11.5,44.5]},"properties":{"tipo":"Palo","filare":"3"}},
            {"type":"Feature","geometry":{"type":"Point","coordinates":[11.6,44.6]},"properties":{"tipo":"vite","filare":3}}]}"#;
        std::fs::write(&path, survey).unwrap();
        let names = PropertyNames {
            id: "fid".into(),
            class: "tipo".into(),
            row: "filare".into(),
            pole: "palo".into(),
            trunk: "vite".into(),
        };
        let read = read_geojson(&path, &names).unwrap();
        assert_eq!(
            (read[0].class, read[0].row, read[0].id),
            (LandmarkClass::Pole, Some(3), 0)
        );
        assert_eq!(
            (read[1].class, read[1].position.lon, read[1].position.alt),
            (LandmarkClass::Trunk, 11.6, 0.0)
        );

        let bad = r#"{"type":"FeatureCollection","features":[{"type":"Feature","geometry":{"type":"LineString","coordinates":[[0,0],[1,1]]},"properties":{}}]}"#;
        std::fs::write(&path, bad).unwrap();
        let e = read_geojson(&path, &PropertyNames::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("gt.geojson: feature 0: a LineString where a Point was expected"),
            "{e}"
        );
    }
}
