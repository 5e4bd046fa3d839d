//! The inventory of a map ([`crate::inventory`]) as files: `inventory.csv` (every place of every
//! row in order, gaps included), `inventory_rows.csv` (per row its counts, spacing and length),
//! `gaps.geojson` (the gaps as points, for a GIS tool or a replanting list), `inventory.png`
//! (each row as a strip, [`super::inventory_strip`]) and `run_report.json` (the summary and the
//! parameters). Identical input gives identical bytes.

use std::path::{Path, PathBuf};

use geojson::{Feature, FeatureCollection, Geometry, JsonObject, JsonValue};
use nalgebra::Vector3;
use serde::Serialize;

use super::inventory_strip::{plot_inventory, INVENTORY_PNG};
use super::map_files::{csv_bytes, report_bytes, write_files_atomic, OutputError};
use crate::geo::Datum;
use crate::inventory::{InventoryParams, Item, RowInventory};
use crate::landmarks::geojson_position;

pub const INVENTORY_CSV: &str = "inventory.csv";
pub const INVENTORY_ROWS_CSV: &str = "inventory_rows.csv";
pub const GAPS_GEOJSON: &str = "gaps.geojson";

pub const INVENTORY_CSV_HEADER: [&str; 7] = ["row", "place", "kind", "id", "lat", "lon", "along_m"];
pub const INVENTORY_ROWS_CSV_HEADER: [&str; 7] = [
    "row",
    "trunks",
    "poles",
    "gaps",
    "vine_spacing_m",
    "length_m",
    "irregular",
];

/// What `run_report.json` holds.
#[derive(Serialize)]
struct Report<'a> {
    map: &'a Path,
    params: &'a InventoryParams,
    /// Map points without a row, left out.
    without_row: usize,
    rows: Vec<RowSummary>,
}

#[derive(Serialize)]
struct RowSummary {
    row: u32,
    trunks: usize,
    poles: usize,
    gaps: usize,
    vine_spacing_m: Option<f64>,
    length_m: f64,
    irregular: usize,
}

fn kind(item: &Item) -> (&'static str, String) {
    match item {
        Item::Trunk { id } => ("trunk", id.to_string()),
        Item::Pole { id } => ("pole", id.to_string()),
        Item::Gap => ("gap", String::new()),
    }
}

/// Rounded as the map's own files are: 0.1 mm along the row, 1e-9° of latitude and longitude.
fn mm(v: f64) -> String {
    format!("{v:.4}")
}

/// Writes the five files into `dir` (which must exist); `datum` is the ENU frame of the rows'
/// positions. Returns their paths.
pub fn write_inventory(
    dir: &Path,
    map: &Path,
    datum: &Datum,
    rows: &[RowInventory],
    params: &InventoryParams,
    without_row: usize,
) -> Result<Vec<PathBuf>, OutputError> {
    let geodetic = |xy: &nalgebra::Vector2<f64>| datum.to_geodetic(&Vector3::new(xy.x, xy.y, 0.0));
    let places = rows.iter().flat_map(|r| {
        r.places.iter().enumerate().map(move |(i, p)| {
            let g = geodetic(&p.position);
            let (kind, id) = kind(&p.item);
            vec![
                r.row.to_string(),
                i.to_string(),
                kind.to_string(),
                id,
                format!("{:.9}", g.lat),
                format!("{:.9}", g.lon),
                mm(p.along),
            ]
        })
    });
    let summaries: Vec<RowSummary> = rows
        .iter()
        .map(|r| RowSummary {
            row: r.row,
            trunks: r.trunks,
            poles: r.poles,
            gaps: r.gaps,
            vine_spacing_m: r.vine_spacing.map(|s| (s * 1e4).round() / 1e4),
            length_m: (r.length * 1e4).round() / 1e4,
            irregular: r.irregular,
        })
        .collect();
    let row_lines: Vec<Vec<String>> = summaries
        .iter()
        .map(|s| {
            vec![
                s.row.to_string(),
                s.trunks.to_string(),
                s.poles.to_string(),
                s.gaps.to_string(),
                s.vine_spacing_m.map(mm).unwrap_or_default(),
                mm(s.length_m),
                s.irregular.to_string(),
            ]
        })
        .collect();
    let gaps: Vec<Feature> = rows
        .iter()
        .flat_map(|r| {
            r.places
                .iter()
                .enumerate()
                .filter(|(_, p)| p.item == Item::Gap)
                .map(move |(i, p)| {
                    let mut properties = JsonObject::new();
                    properties.insert("row".into(), JsonValue::from(r.row));
                    properties.insert("place".into(), JsonValue::from(i));
                    properties.insert(
                        "along_m".into(),
                        JsonValue::from((p.along * 1e4).round() / 1e4),
                    );
                    Feature {
                        geometry: Some(Geometry::new_point(geojson_position(&geodetic(
                            &p.position,
                        )))),
                        properties: Some(properties),
                        ..Feature::default()
                    }
                })
        })
        .collect();
    let mut gaps_text = serde_json::to_string_pretty(&FeatureCollection {
        bbox: None,
        features: gaps,
        foreign_members: None,
    })
    .expect("GeoJSON serialises");
    gaps_text.push('\n');
    let report = Report {
        map,
        params,
        without_row,
        rows: summaries,
    };

    let inventory_path = dir.join(INVENTORY_CSV);
    let rows_path = dir.join(INVENTORY_ROWS_CSV);
    let mut written = write_files_atomic(vec![
        (
            inventory_path.clone(),
            csv_bytes(&inventory_path, &INVENTORY_CSV_HEADER, places)?,
        ),
        (
            rows_path.clone(),
            csv_bytes(
                &rows_path,
                &INVENTORY_ROWS_CSV_HEADER,
                row_lines.into_iter(),
            )?,
        ),
        (dir.join(GAPS_GEOJSON), gaps_text.into_bytes()),
        (dir.join(super::set::RUN_REPORT), report_bytes(&report)),
    ])?;
    let picture = dir.join(INVENTORY_PNG);
    let name = map.file_name().map_or_else(
        || map.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    plot_inventory(&picture, rows, &format!("Inventory of {name}"))?;
    written.insert(3, picture);
    Ok(written)
}
