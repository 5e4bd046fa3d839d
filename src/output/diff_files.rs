//! A change report ([`crate::seasons::diff`]) as files: `diff.geojson` (every landmark of both
//! maps as a point where it stands now, with a `change` property: unchanged, moved, removed,
//! added, outside, unmapped, unconfirmed, spurious; and what a recording's depth showed at the
//! place of one a map lacks, `sight_standing`, `sight_clear`, `sight_hidden` frames, and at that
//! of a removal or addition in the recording of the map that has it, `own_standing`,
//! `own_clear`, `own_hidden`), `diff.csv` (the same as a table), `diff.png` (row by row, the old map's strip
//! above the new one's with the changes marked, [`super::diff_strip`]) and `run_report.json`
//! (the datum offset, the counts by class and by row, the parameters). Identical input gives
//! identical bytes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use geojson::{Feature, Geometry, JsonObject, JsonValue};
use nalgebra::Vector2;
use serde::Serialize;

use super::diff_strip::{plot_diff, DIFF_PNG};
use super::map_files::{
    csv_bytes, feature_collection, report_bytes, tenth_mm, write_files_atomic, OutputError,
};
use crate::geo::Datum;
use crate::landmarks::geojson_position;
use crate::seasons::align::Alignment;
use crate::seasons::diff::{Change, Diff, DiffEntry, DiffParams};
use crate::seasons::{SeasonLandmark, CLASSES};

pub const DIFF_GEOJSON: &str = "diff.geojson";
pub const DIFF_CSV: &str = "diff.csv";

pub const DIFF_CSV_HEADER: [&str; 19] = [
    "change",
    "class",
    "row",
    "old_id",
    "new_id",
    "lat",
    "lon",
    "east",
    "north",
    "old_east",
    "old_north",
    "distance_m",
    "mahalanobis2",
    "sight_standing",
    "sight_clear",
    "sight_hidden",
    "own_standing",
    "own_clear",
    "own_hidden",
];

/// The two maps compared, in the diff's ENU frame (the old map's datum).
pub struct DiffInputs<'a> {
    pub old_path: &'a Path,
    pub new_path: &'a Path,
    /// What the picture calls them.
    pub old_name: &'a str,
    pub new_name: &'a str,
    pub old: &'a [SeasonLandmark],
    pub new: &'a [SeasonLandmark],
    pub datum: &'a Datum,
    /// The recordings looked at for the landmarks a map lacks.
    pub sightlines: &'a [SightlineReport],
}

/// One recording looked at ([`crate::seasons::recording`]), for the run report.
#[derive(Clone, Debug, Serialize)]
pub struct SightlineReport {
    /// Whose recording: "old" (looked at for the additions, and its own map's removals) or
    /// "new" (the removals, and its own map's additions).
    pub campaign: &'static str,
    pub recording: PathBuf,
    pub trajectory: PathBuf,
    /// The camera's time offset, mount and depth scale, as its map run estimated them.
    pub camera: crate::seasons::recording::CameraEstimate,
    pub camera_mount: crate::io::transforms::ExtrinsicSource,
    pub frames: u64,
    pub frames_looked_at: u64,
    /// Places its map lacks, and what the frames said of them.
    pub places: usize,
    pub standing: usize,
    pub clear: usize,
    pub unseen: usize,
    /// Places of its own map's points the other lacks or moved, and what the frames said of
    /// them.
    pub own_places: usize,
    pub own_standing: usize,
    pub own_clear: usize,
    pub own_unseen: usize,
    pub params: crate::seasons::sightline::SightParams,
}

#[derive(Serialize)]
struct Report<'a> {
    old: &'a Path,
    new: &'a Path,
    /// The shift added to the new map, m (null: not estimated).
    alignment: Option<&'a Alignment>,
    /// Per class, per change: how many.
    counts: BTreeMap<&'static str, BTreeMap<&'static str, usize>>,
    /// Per row (null: in no row), per change: how many.
    rows: BTreeMap<String, BTreeMap<&'static str, usize>>,
    gates: crate::seasons::ClassGates,
    moved: crate::seasons::MoveTest,
    coverage: f64,
    lateral: f64,
    sightlines: &'a [SightlineReport],
}

/// 0.1 mm, as the map's own files.
fn mm(v: f64) -> String {
    format!("{v:.4}")
}

impl DiffInputs<'_> {
    fn ids(&self, e: &DiffEntry) -> (Option<u64>, Option<u64>) {
        (e.old.map(|i| self.old[i].id), e.new.map(|j| self.new[j].id))
    }

    /// The entry's point now, with the height of the map point it comes from.
    fn geodetic(&self, e: &DiffEntry) -> crate::geo::Geodetic {
        self.datum.to_geodetic(&e.place(self.old, self.new))
    }
}

/// Writes the four files into `dir` (which must exist). Returns their paths.
pub fn write_diff(
    dir: &Path,
    inputs: &DiffInputs<'_>,
    diff: &Diff,
    params: &DiffParams,
) -> Result<Vec<PathBuf>, OutputError> {
    let features: Vec<Feature> = diff
        .entries
        .iter()
        .map(|e| {
            let (old_id, new_id) = inputs.ids(e);
            let mut properties = JsonObject::new();
            properties.insert("change".into(), JsonValue::from(e.change.name()));
            properties.insert("class".into(), JsonValue::from(e.class.name()));
            if let Some(row) = e.row {
                properties.insert("row".into(), JsonValue::from(row));
            }
            if let Some(id) = old_id {
                properties.insert("old_id".into(), JsonValue::from(id));
            }
            if let Some(id) = new_id {
                properties.insert("new_id".into(), JsonValue::from(id));
            }
            if let Some(d) = e.distance {
                properties.insert("distance_m".into(), JsonValue::from(tenth_mm(d)));
            }
            if let Some(m) = e.mahalanobis {
                properties.insert("mahalanobis2".into(), JsonValue::from(tenth_mm(m)));
            }
            for (prefix, seen) in [("sight", e.sightings), ("own", e.own_sightings)] {
                let Some(seen) = seen else { continue };
                for (key, n) in [
                    ("standing", seen.standing),
                    ("clear", seen.clear),
                    ("hidden", seen.hidden),
                ] {
                    properties.insert(format!("{prefix}_{key}"), JsonValue::from(n));
                }
            }
            if let (Change::Moved, Some(from)) = (e.change, e.old_xy) {
                let up = e.old.map_or(0.0, |i| inputs.old[i].enu.z);
                let g = inputs.datum.to_geodetic(&from.push(up));
                properties.insert("from".into(), JsonValue::from(geojson_position(&g)));
            }
            Feature {
                geometry: Some(Geometry::new_point(geojson_position(&inputs.geodetic(e)))),
                properties: Some(properties),
                ..Feature::default()
            }
        })
        .collect();
    let d = &inputs.datum.0;
    let notes = serde_json::json!({
        "coordinates": "WGS84 (EPSG:4979): where each landmark stands now (the new map's point, brought onto the old map's datum), else where it stood; a moved one's old point in `from`",
        "units": "distance_m: metres; mahalanobis2: the squared Mahalanobis distance of the two maps' points by their σ",
        "enu_datum": {"lat": d.lat, "lon": d.lon, "alt": d.alt},
        "vinept_version": env!("CARGO_PKG_VERSION"),
    });
    let geojson = feature_collection(
        features,
        JsonObject::from_iter([("vinept".to_string(), notes)]),
    );

    let lines = diff.entries.iter().map(|e| {
        let (old_id, new_id) = inputs.ids(e);
        let g = inputs.geodetic(e);
        let p = e.position();
        let old = e.old_xy.filter(|_| e.new_xy.is_some());
        let text = |v: Option<String>| v.unwrap_or_default();
        vec![
            e.change.name().to_string(),
            e.class.name().to_string(),
            text(e.row.map(|r| r.to_string())),
            text(old_id.map(|i| i.to_string())),
            text(new_id.map(|i| i.to_string())),
            format!("{:.9}", g.lat),
            format!("{:.9}", g.lon),
            mm(p.x),
            mm(p.y),
            text(old.map(|o| mm(o.x))),
            text(old.map(|o| mm(o.y))),
            text(e.distance.map(mm)),
            text(e.mahalanobis.map(mm)),
            text(e.sightings.map(|s| s.standing.to_string())),
            text(e.sightings.map(|s| s.clear.to_string())),
            text(e.sightings.map(|s| s.hidden.to_string())),
            text(e.own_sightings.map(|s| s.standing.to_string())),
            text(e.own_sightings.map(|s| s.clear.to_string())),
            text(e.own_sightings.map(|s| s.hidden.to_string())),
        ]
    });
    let csv_path = dir.join(DIFF_CSV);
    let csv = csv_bytes(&csv_path, &DIFF_CSV_HEADER, lines)?;

    let tally = |entries: &mut dyn Iterator<Item = &DiffEntry>| {
        let mut counts: BTreeMap<&'static str, usize> =
            Change::ALL.iter().map(|c| (c.name(), 0)).collect();
        for e in entries {
            *counts.entry(e.change.name()).or_default() += 1;
        }
        counts
    };
    let counts = CLASSES
        .iter()
        .map(|&c| {
            (
                c.name(),
                tally(&mut diff.entries.iter().filter(|e| e.class == c)),
            )
        })
        .collect();
    let mut row_keys: Vec<Option<u32>> = diff.entries.iter().map(|e| e.row).collect();
    row_keys.sort_unstable();
    row_keys.dedup();
    let rows = row_keys
        .iter()
        .map(|&r| {
            let key = r.map_or_else(|| "none".to_string(), |r| format!("{r:03}"));
            (key, tally(&mut diff.entries.iter().filter(|e| e.row == r)))
        })
        .collect();
    let report = Report {
        old: inputs.old_path,
        new: inputs.new_path,
        alignment: diff.alignment.as_ref(),
        counts,
        rows,
        gates: params.gates,
        moved: params.moved,
        coverage: params.coverage,
        lateral: params.lateral,
        sightlines: inputs.sightlines,
    };

    let mut written = write_files_atomic(vec![
        (dir.join(DIFF_GEOJSON), geojson.into_bytes()),
        (csv_path, csv),
        (dir.join(super::set::RUN_REPORT), report_bytes(&report)),
    ])?;
    let picture = dir.join(DIFF_PNG);
    let direction = Vector2::new(diff.azimuth.cos(), diff.azimuth.sin());
    plot_diff(
        &picture,
        diff,
        direction,
        &format!("Changes from {} to {}", inputs.old_name, inputs.new_name),
    )?;
    written.insert(2, picture);
    Ok(written)
}
