//! `map.mcap`: the run as Foxglove opens it, in Foxglove's own protobuf schemas (the
//! `foxglove` crate's, so nobody's copy of them can drift):
//!
//! - `/vinept/map`, `/vinept/rows`, `/vinept/trajectory_line`: `foxglove.GeoJSON` for the Map
//!   panel, the same features as `map.geojson`, `rows.geojson` and `trajectory.geojson`, each
//!   with a `name` (the panel's tooltip) and a per-class `style`;
//! - `/vinept/trajectory`: one `foxglove.LocationFix` per keyframe, with its σ as a diagonal
//!   covariance, its heading and velocity;
//! - `/vinept/scene`: one `foxglove.SceneUpdate` in the ENU frame [`ENU_FRAME`] for the 3D
//!   panel: each landmark as a cylinder of its class with its covariance ellipsoid and a label,
//!   and the keyframes as a line with an arrow and an ellipsoid each;
//! - `/tf`: `foxglove.FrameTransform` from [`ENU_FRAME`] to `base_link` at each keyframe, so
//!   that the 3D panel can follow the rover.
//!
//! The map messages are stamped at the first keyframe, so that they show from the start of
//! playback. Nothing of the run (time, host) goes in: same result, same bytes.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use foxglove::messages::{
    location_fix::PositionCovarianceType, ArrowPrimitive, Color, CylinderPrimitive, FrameTransform,
    GeoJson, KeyValuePair, LinePrimitive, LocationFix, Point3, Pose, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3 as FoxVector3,
};
use foxglove::Encode;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};

use super::map_files::{map_geojson, rows_geojson, trajectory_geojson, OutputError};
use super::plot::class_colour;
use crate::landmarks::LandmarkClass;
use crate::mapping::{LandmarkEstimate, MapResult, TrajectoryPose};

pub const MAP_MCAP: &str = "map.mcap";
/// The frame of the scene: east, north, up from the map's datum, in metres.
pub const ENU_FRAME: &str = "enu";
pub const BASE_FRAME: &str = "base_link";
/// Each ellipsoid spans this many σ along each principal axis, either side of its centre.
pub const ELLIPSOID_SIGMA: f64 = 3.0;

pub const MAP_TOPIC: &str = "/vinept/map";
pub const ROWS_TOPIC: &str = "/vinept/rows";
pub const TRAJECTORY_LINE_TOPIC: &str = "/vinept/trajectory_line";
pub const TRAJECTORY_TOPIC: &str = "/vinept/trajectory";
pub const SCENE_TOPIC: &str = "/vinept/scene";
pub const TF_TOPIC: &str = "/tf";

/// Drawn sizes, m: vine trunks are a few cm thick and pruned below the wire at about 1 m; support
/// poles stand higher.
const TRUNK_DIAMETER: f64 = 0.08;
const TRUNK_HEIGHT: f64 = 1.0;
const POLE_DIAMETER: f64 = 0.10;
const POLE_HEIGHT: f64 = 2.0;
const ROW_COLOUR: [u8; 3] = [44, 160, 44];
const TRAJECTORY_COLOUR: [u8; 3] = [64, 64, 64];

/// The bytes of `map.mcap` (the path is for error messages).
pub fn map_mcap(result: &MapResult, path: &Path) -> Result<Vec<u8>, OutputError> {
    let fail = |e: mcap::McapError| OutputError::encode(path, e);
    let mut file = Mcap {
        writer: mcap::WriteOptions::new()
            .library(concat!("vinept ", env!("CARGO_PKG_VERSION")))
            .create(Cursor::new(Vec::new()))
            .map_err(fail)?,
        channels: BTreeMap::new(),
        path,
    };
    let start = result.trajectory.first().map_or(0, |k| k.stamp);
    let datum = &result.datum.0;
    let notes = BTreeMap::from([
        (
            "vinept_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
        ("enu_frame".to_string(), ENU_FRAME.to_string()),
        (
            "enu_datum".to_string(),
            format!(
                "lat {:.9} lon {:.9} alt {:.4} (WGS84)",
                datum.lat, datum.lon, datum.alt
            ),
        ),
        ("ellipsoid_sigma".to_string(), ELLIPSOID_SIGMA.to_string()),
    ]);
    file.writer
        .write_metadata(&mcap::records::Metadata {
            name: "vinept".into(),
            metadata: notes,
        })
        .map_err(fail)?;

    let styled = |text: String, style: &dyn Fn(&Value) -> (String, Value)| GeoJson {
        geojson: with_names_and_styles(&text, style),
    };
    file.write(
        MAP_TOPIC,
        start,
        &styled(map_geojson(result), &|p| landmark_style(p)),
    )?;
    file.write(
        ROWS_TOPIC,
        start,
        &styled(rows_geojson(result), &|p| {
            (format!("row {}", p["row"]), line_style(ROW_COLOUR, 3.0))
        }),
    )?;
    file.write(
        TRAJECTORY_LINE_TOPIC,
        start,
        &styled(trajectory_geojson(result), &|p| {
            (
                format!("trajectory, {} keyframes", p["keyframes"]),
                line_style(TRAJECTORY_COLOUR, 2.0),
            )
        }),
    )?;
    file.write(SCENE_TOPIC, start, &scene(result, start))?;
    for k in &result.trajectory {
        file.write(TRAJECTORY_TOPIC, k.stamp, &location_fix(result, k))?;
        file.write(TF_TOPIC, k.stamp, &frame_transform(k))?;
    }
    file.writer.finish().map_err(fail)?;
    Ok(file.writer.into_inner().into_inner())
}

/// The writer and one channel per topic, each with the schema of its message type and the
/// sequence number of its next message (from 0, as recorders number them).
struct Mcap<'a> {
    writer: mcap::Writer<Cursor<Vec<u8>>>,
    channels: BTreeMap<&'static str, (u16, u32)>,
    path: &'a Path,
}

impl Mcap<'_> {
    fn write<M: Encode>(
        &mut self,
        topic: &'static str,
        log_time: u64,
        message: &M,
    ) -> Result<(), OutputError> {
        let fail =
            |e: &dyn std::fmt::Display| OutputError::encode(self.path, format!("{topic}: {e}"));
        if !self.channels.contains_key(topic) {
            let schema = M::get_schema().ok_or_else(|| fail(&"no schema"))?;
            let schema_id = self
                .writer
                .add_schema(&schema.name, &schema.encoding, &schema.data)
                .map_err(|e| fail(&e))?;
            let id = self
                .writer
                .add_channel(
                    schema_id,
                    topic,
                    &M::get_message_encoding(),
                    &BTreeMap::new(),
                )
                .map_err(|e| fail(&e))?;
            self.channels.insert(topic, (id, 0));
        }
        let (channel_id, sequence) = self.channels[topic];
        self.channels.insert(topic, (channel_id, sequence + 1));
        let mut data = Vec::with_capacity(message.encoded_len().unwrap_or(256));
        message.encode(&mut data).map_err(|e| fail(&e))?;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time,
            publish_time: log_time,
        };
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| fail(&e))
    }
}

/// Adds a `name` and a `style` to the properties of every feature of a GeoJSON text.
fn with_names_and_styles(text: &str, style: &dyn Fn(&Value) -> (String, Value)) -> String {
    let mut collection: Value = serde_json::from_str(text).expect("vinept's own GeoJSON parses");
    if let Some(features) = collection["features"].as_array_mut() {
        for feature in features {
            let (name, style) = style(&feature["properties"]);
            if let Some(properties) = feature["properties"].as_object_mut() {
                properties.insert("name".into(), Value::from(name));
                properties.insert("style".into(), style);
            }
        }
    }
    serde_json::to_string(&collection).expect("JSON serialises")
}

fn hex([r, g, b]: [u8; 3]) -> String {
    format!("#{r:02x}{g:02x}{b:02x}")
}

fn landmark_style(properties: &Value) -> (String, Value) {
    let class = properties["class"].as_str().unwrap_or_default();
    let colour = class_colour(if class == LandmarkClass::Pole.name() {
        LandmarkClass::Pole
    } else {
        LandmarkClass::Trunk
    });
    let name = format!(
        "{class} {} (σ {} m, {} observations)",
        properties["id"], properties["sigma_h"], properties["n_obs"]
    );
    (
        name,
        json!({"color": hex(colour), "fillColor": hex(colour), "opacity": 1.0, "fillOpacity": 0.9, "weight": 1, "radius": 4}),
    )
}

fn line_style(colour: [u8; 3], weight: f64) -> Value {
    json!({"color": hex(colour), "opacity": 0.9, "weight": weight})
}

fn timestamp(stamp_ns: u64) -> Timestamp {
    // u32 seconds reach 2106; a stamp beyond is no sensor time.
    Timestamp::new(
        (stamp_ns / 1_000_000_000).min(u32::MAX as u64) as u32,
        (stamp_ns % 1_000_000_000) as u32,
    )
}

fn colour([r, g, b]: [u8; 3], a: f64) -> Color {
    Color {
        r: r as f64 / 255.0,
        g: g as f64 / 255.0,
        b: b as f64 / 255.0,
        a,
    }
}

fn vector(v: &Vector3<f64>) -> FoxVector3 {
    FoxVector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn pose(position: &Vector3<f64>, orientation: &UnitQuaternion<f64>) -> Pose {
    Pose {
        position: Some(vector(position)),
        orientation: Some(quaternion(orientation)),
    }
}

fn key_value(key: &str, value: impl ToString) -> KeyValuePair {
    KeyValuePair {
        key: key.into(),
        value: value.to_string(),
    }
}

/// The ellipsoid of a covariance at [`ELLIPSOID_SIGMA`]: its principal axes (a right-handed
/// rotation) and its diameters along them.
fn ellipsoid(centre: &Vector3<f64>, covariance: &Matrix3<f64>, rgb: [u8; 3]) -> SpherePrimitive {
    let eigen = covariance.symmetric_eigen();
    let mut axes = eigen.eigenvectors;
    if axes.determinant() < 0.0 {
        axes.set_column(2, &-axes.column(2));
    }
    let orientation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(axes));
    let size = eigen
        .eigenvalues
        .map(|v| 2.0 * ELLIPSOID_SIGMA * v.max(0.0).sqrt());
    SpherePrimitive {
        pose: Some(pose(centre, &orientation)),
        size: Some(vector(&size)),
        color: Some(colour(rgb, 0.35)),
    }
}

fn landmark_entity(l: &LandmarkEstimate, stamp: Timestamp) -> SceneEntity {
    let rgb = class_colour(l.class);
    let (diameter, height) = match l.class {
        LandmarkClass::Pole => (POLE_DIAMETER, POLE_HEIGHT),
        LandmarkClass::Trunk => (TRUNK_DIAMETER, TRUNK_HEIGHT),
    };
    let upright = UnitQuaternion::identity();
    // ℓ_j is the stem's foot (the lowest quarter of its mask): the cylinder stands on it.
    let centre = l.enu + Vector3::new(0.0, 0.0, height / 2.0);
    let label = l.enu + Vector3::new(0.0, 0.0, height + 0.2);
    let (sigma_e, sigma_n) = l.sigma_en();
    let mut metadata = vec![
        key_value("class", l.class.name()),
        key_value("sigma_e", format!("{sigma_e:.4}")),
        key_value("sigma_n", format!("{sigma_n:.4}")),
        key_value("n_obs", l.observations),
        key_value("tracks", l.tracks),
    ];
    if let Some(row) = l.row {
        metadata.push(key_value("row", row));
    }
    SceneEntity {
        timestamp: Some(stamp),
        frame_id: ENU_FRAME.into(),
        id: format!("{} {}", l.class.name(), l.id),
        metadata,
        cylinders: vec![CylinderPrimitive {
            pose: Some(pose(&centre, &upright)),
            size: Some(vector(&Vector3::new(diameter, diameter, height))),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(colour(rgb, 1.0)),
        }],
        spheres: vec![ellipsoid(&l.enu, &l.covariance, rgb)],
        texts: vec![TextPrimitive {
            pose: Some(pose(&label, &upright)),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: Some(colour(rgb, 1.0)),
            text: format!("{} {}", l.class.name(), l.id),
        }],
        ..SceneEntity::default()
    }
}

fn trajectory_entity(trajectory: &[TrajectoryPose], stamp: Timestamp) -> SceneEntity {
    let points = trajectory
        .iter()
        .map(|k| k.pose.translation.vector)
        .map(|t| Point3 {
            x: t.x,
            y: t.y,
            z: t.z,
        })
        .collect();
    let arrows = trajectory
        .iter()
        .map(|k| ArrowPrimitive {
            pose: Some(pose(&k.pose.translation.vector, &k.pose.rotation)),
            shaft_length: 0.3,
            shaft_diameter: 0.03,
            head_length: 0.1,
            head_diameter: 0.08,
            color: Some(colour(TRAJECTORY_COLOUR, 1.0)),
        })
        .collect();
    let spheres = trajectory
        .iter()
        .filter_map(|k| {
            k.position_sigma.map(|s| {
                ellipsoid(
                    &k.pose.translation.vector,
                    &Matrix3::from_diagonal(&s.component_mul(&s)),
                    TRAJECTORY_COLOUR,
                )
            })
        })
        .collect();
    SceneEntity {
        timestamp: Some(stamp),
        frame_id: ENU_FRAME.into(),
        id: "trajectory".into(),
        metadata: vec![key_value("keyframes", trajectory.len())],
        lines: vec![LinePrimitive {
            r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
            thickness: 0.04,
            points,
            color: Some(colour(TRAJECTORY_COLOUR, 1.0)),
            ..LinePrimitive::default()
        }],
        arrows,
        spheres,
        ..SceneEntity::default()
    }
}

fn scene(result: &MapResult, start: u64) -> SceneUpdate {
    let stamp = timestamp(start);
    let mut entities: Vec<SceneEntity> = result
        .landmarks
        .iter()
        .map(|l| landmark_entity(l, stamp))
        .collect();
    entities.push(trajectory_entity(&result.trajectory, stamp));
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

fn location_fix(result: &MapResult, k: &TrajectoryPose) -> LocationFix {
    let t = k.pose.translation.vector;
    let g = result.datum.to_geodetic(&t);
    let (covariance, kind) = match k.position_sigma {
        Some(s) => (
            vec![
                s.x * s.x,
                0.0,
                0.0,
                0.0,
                s.y * s.y,
                0.0,
                0.0,
                0.0,
                s.z * s.z,
            ],
            PositionCovarianceType::DiagonalKnown,
        ),
        None => (vec![0.0; 9], PositionCovarianceType::Unknown),
    };
    // Foxglove's heading is clockwise from north; the body's x axis in ENU gives it.
    let forward = k.pose.rotation * Vector3::x();
    let heading = forward.x.atan2(forward.y).rem_euclid(std::f64::consts::TAU);
    LocationFix {
        timestamp: Some(timestamp(k.stamp)),
        frame_id: BASE_FRAME.into(),
        latitude: g.lat,
        longitude: g.lon,
        altitude: g.alt,
        position_covariance: covariance,
        position_covariance_type: kind as i32,
        heading: Some(heading),
        velocity: Some(vector(&k.velocity)),
        color: Some(colour(TRAJECTORY_COLOUR, 1.0)),
        metadata: vec![key_value("gnss", k.gnss)],
    }
}

fn frame_transform(k: &TrajectoryPose) -> FrameTransform {
    FrameTransform {
        timestamp: Some(timestamp(k.stamp)),
        parent_frame_id: ENU_FRAME.into(),
        child_frame_id: BASE_FRAME.into(),
        translation: Some(vector(&k.pose.translation.vector)),
        rotation: Some(quaternion(&k.pose.rotation)),
    }
}
