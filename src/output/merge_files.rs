//! A merged map ([`crate::seasons::merge`]) as files, in the form of `vinept map`'s own so every
//! other command reads it: `map.geojson` (each landmark with its fused σ, `maps`, how many of the
//! input maps saw it, and `sources`, which: `NAME#ID`, NAME the input map's folder), `map.csv`,
//! `map.png` and `run_report.json` (per input map its datum offset and what it added, the frame
//! shift, the parameters). Identical input gives identical bytes.

use std::path::{Path, PathBuf};

use geojson::{JsonObject, JsonValue};
use serde::Serialize;

use super::map_files::{
    csv_bytes, report_bytes, tenth_mm, write_files_atomic, OutputError, MAP_CSV, MAP_GEOJSON,
};
use super::plot::{plot_map, MapView, ViewLandmark, DEFAULT_WIDTH};
use crate::geo::Datum;
use crate::landmarks::{to_geojson, MapPoint};
use crate::seasons::merge::{MapMerge, MergeParams, Merged};

pub const MERGED_CSV_HEADER: [&str; 13] = [
    "id", "class", "east", "north", "up", "lat", "lon", "alt", "sigma_e", "sigma_n", "sigma_h",
    "maps", "sources",
];

/// One input map: its file and the name its landmarks' `sources` give it.
pub struct MergeInput<'a> {
    pub path: &'a Path,
    pub name: String,
}

#[derive(Serialize)]
struct InputReport<'a> {
    path: &'a Path,
    name: &'a str,
    #[serde(flatten)]
    merge: &'a MapMerge,
}

#[derive(Serialize)]
struct Report<'a> {
    maps: Vec<InputReport<'a>>,
    landmarks: usize,
    /// The shift from the first map's frame to the merged map's, east and north, m.
    frame_shift: [f64; 2],
    params: &'a MergeParams,
}

/// Writes the four files into `dir` (which must exist); `datum` is the ENU frame of `merged`,
/// `rows` each merged landmark's row. Returns their paths.
pub fn write_merge(
    dir: &Path,
    inputs: &[MergeInput<'_>],
    datum: &Datum,
    merged: &Merged,
    rows: &[Option<u32>],
    params: &MergeParams,
) -> Result<Vec<PathBuf>, OutputError> {
    let points: Vec<MapPoint> = merged
        .landmarks
        .iter()
        .zip(rows)
        .enumerate()
        .map(|(i, (l, row))| MapPoint {
            id: i as u64,
            class: l.class,
            row: *row,
            position: datum.to_geodetic(&l.enu),
        })
        .collect();
    let sources = |i: usize| -> Vec<String> {
        merged.landmarks[i]
            .sources
            .iter()
            .map(|(k, id)| format!("{}#{id}", inputs[*k].name))
            .collect()
    };
    let maps_seen: Vec<usize> = merged
        .landmarks
        .iter()
        .map(|l| {
            let mut k: Vec<usize> = l.sources.iter().map(|s| s.0).collect();
            k.dedup();
            k.len()
        })
        .collect();
    let sigma_h = |i: usize| merged.landmarks[i].sigma.norm();
    let d = &datum.0;
    let notes = serde_json::json!({
        "coordinates": "WGS84 (EPSG:4979): longitude and latitude in degrees to 1e-9 (0.1 mm), ellipsoidal height in metres to 1e-4",
        "units": "sigma_e, sigma_n, sigma_h: metres; maps: how many input maps saw the landmark; sources: NAME#ID of each input map point fused into it",
        "enu_datum": {"lat": d.lat, "lon": d.lon, "alt": d.alt},
        "merged_from": inputs.iter().map(|m| m.name.clone()).collect::<Vec<_>>(),
        "vinept_version": env!("CARGO_PKG_VERSION"),
    });
    let geojson = to_geojson(
        &points,
        |p| {
            let i = p.id as usize;
            let l = &merged.landmarks[i];
            let mut extra = JsonObject::new();
            extra.insert("sigma_e".into(), JsonValue::from(tenth_mm(l.sigma.x)));
            extra.insert("sigma_n".into(), JsonValue::from(tenth_mm(l.sigma.y)));
            extra.insert("sigma_h".into(), JsonValue::from(tenth_mm(sigma_h(i))));
            extra.insert("maps".into(), JsonValue::from(maps_seen[i]));
            extra.insert("sources".into(), JsonValue::from(sources(i)));
            extra
        },
        JsonObject::from_iter([("vinept".to_string(), notes)]),
    );
    let csv_path = dir.join(MAP_CSV);
    let lines = points.iter().enumerate().map(|(i, p)| {
        let l = &merged.landmarks[i];
        let g = &p.position;
        vec![
            i.to_string(),
            p.class.name().to_string(),
            format!("{:.4}", l.enu.x),
            format!("{:.4}", l.enu.y),
            format!("{:.4}", l.enu.z),
            format!("{:.9}", g.lat),
            format!("{:.9}", g.lon),
            format!("{:.4}", g.alt),
            format!("{:.4}", l.sigma.x),
            format!("{:.4}", l.sigma.y),
            format!("{:.4}", sigma_h(i)),
            maps_seen[i].to_string(),
            sources(i).join(" "),
        ]
    });
    let csv = csv_bytes(&csv_path, &MERGED_CSV_HEADER, lines)?;
    let report = Report {
        maps: inputs
            .iter()
            .zip(&merged.maps)
            .map(|(i, m)| InputReport {
                path: i.path,
                name: &i.name,
                merge: m,
            })
            .collect(),
        landmarks: merged.landmarks.len(),
        frame_shift: [merged.frame_shift.x, merged.frame_shift.y],
        params,
    };

    let mut written = write_files_atomic(vec![
        (dir.join(MAP_GEOJSON), geojson.into_bytes()),
        (csv_path, csv),
        (dir.join(super::set::RUN_REPORT), report_bytes(&report)),
    ])?;
    let picture = dir.join("map.png");
    let view = MapView {
        title: format!(
            "Merged map of {}: {} landmarks",
            inputs
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            merged.landmarks.len()
        ),
        width: DEFAULT_WIDTH,
        trajectory: Vec::new(),
        landmarks: merged
            .landmarks
            .iter()
            .map(|l| ViewLandmark {
                class: l.class,
                xy: [l.enu.x, l.enu.y],
                sigma_h: Some(l.sigma.norm()),
            })
            .collect(),
        ground_truth: None,
        inset: None,
    };
    plot_map(&picture, &view)?;
    written.insert(2, picture);
    Ok(written)
}
