//! `vinept diff`, `vinept eval changes` and `vinept merge` end to end on two hand-made maps of
//! one row: every change, id and count below is worked by hand; and `vinept diff` with a
//! recording the simulator made, against the changes its truth sidecar lists.

use std::path::{Path, PathBuf};

use crate::common;

use common::{text, tiny_campaign, vinept};
use serde_json::{json, Value};
use vinept::geo::{Datum, Geodetic};

const DATUM: Geodetic = Geodetic {
    lat: 44.5,
    lon: 11.35,
    alt: 40.0,
};

/// A map.geojson of (id, class, east, north) in the ENU frame of [`DATUM`], each with σ 3 cm.
fn write_map(path: &Path, points: &[(u64, &str, f64, f64)]) {
    let points: Vec<(u64, String, [f64; 3])> = points
        .iter()
        .map(|&(id, class, e, n)| (id, class.to_string(), [e, n, 0.0]))
        .collect();
    write_points(path, &Datum(DATUM), &points, Some(0.03));
}

/// Features of `(id, class, ENU)` in the frame of `datum`, as a map.geojson, with σ east and
/// north where given.
fn write_points(
    path: &Path,
    datum: &Datum,
    points: &[(u64, String, [f64; 3])],
    sigma: Option<f64>,
) {
    let features: Vec<Value> = points
        .iter()
        .map(|(id, class, enu)| {
            let g = datum.to_geodetic(&nalgebra::Vector3::from(*enu));
            let mut properties = json!({"id": id, "class": class});
            if let Some(s) = sigma {
                properties["sigma_e"] = json!(s);
                properties["sigma_n"] = json!(s);
            }
            json!({"type": "Feature",
                   "geometry": {"type": "Point", "coordinates": [g.lon, g.lat, g.alt]},
                   "properties": properties})
        })
        .collect();
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(
        path,
        json!({"type": "FeatureCollection", "features": features}).to_string(),
    )
    .unwrap();
}

/// One row due east: vines every metre at 0…20 m (ids 0–20), posts at 0.5, 5.5, 10.5, 15.5 m
/// (ids 100–103).
fn row() -> Vec<(u64, &'static str, f64, f64)> {
    let mut out: Vec<_> = (0..=20).map(|k| (k, "trunk", k as f64, 0.0)).collect();
    for (k, e) in [0.5, 5.5, 10.5, 15.5].into_iter().enumerate() {
        out.push((100 + k as u64, "pole", e, 0.0));
    }
    out
}

/// Next season: vine 7 taken out, post 101 reset 0.5 m along the row, a post added at 12.5 m,
/// the campaign stopped at 17 m (vines 18–20 unmapped), all on a datum 0.7 m east and 0.3 m
/// south of the old one.
fn next_season() -> Vec<(u64, &'static str, f64, f64)> {
    let mut out: Vec<_> = row()
        .into_iter()
        .filter(|&(id, class, ..)| id != 7 && !(class == "trunk" && id > 17))
        .map(|(id, class, e, n)| (id, class, if id == 101 { e + 0.5 } else { e }, n))
        .collect();
    out.push((200, "pole", 12.5, 0.0));
    out.into_iter()
        .map(|(id, class, e, n)| (id, class, e + 0.7, n - 0.3))
        .collect()
}

/// February's map and March's (next season's) in `dir`.
fn two_seasons(dir: &Path) -> (PathBuf, PathBuf) {
    let (old, new) = (
        dir.join("february/map.geojson"),
        dir.join("march/map.geojson"),
    );
    write_map(&old, &row());
    write_map(&new, &next_season());
    (old, new)
}

#[test]
fn diff_finds_the_changes_through_a_datum_offset_and_eval_scores_them() {
    let dir = tempfile::tempdir().unwrap();
    let (old, new) = two_seasons(dir.path());
    let out = dir.path().join("diff");
    let run = |out: &Path| {
        vinept(&[
            "diff",
            old.to_str().unwrap(),
            new.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = run(&out);
    assert!(o.status.success(), "{}", text(&o));
    let printed = text(&o);
    assert!(
        printed.contains("east -0.700") && printed.contains("north +0.300"),
        "{printed}"
    );
    // change, class, old id, new id of every line.
    let csv = std::fs::read_to_string(out.join("diff.csv")).unwrap();
    let lines: Vec<(String, String, String, String)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].into(), f[1].into(), f[3].into(), f[4].into())
        })
        .collect();
    let of = |change: &str| -> Vec<(String, String)> {
        lines
            .iter()
            .filter(|l| l.0 == change)
            .map(|l| (l.2.clone(), l.3.clone()))
            .collect()
    };
    let pair = |a: &str, b: &str| (a.to_string(), b.to_string());
    assert_eq!(of("removed"), [pair("7", "")]);
    assert_eq!(of("moved"), [pair("101", "101")]);
    assert_eq!(of("added"), [pair("", "200")]);
    assert_eq!(
        of("outside"),
        [pair("18", ""), pair("19", ""), pair("20", "")]
    );
    assert_eq!(of("unchanged").len(), 17 + 3);
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run_report.json")).unwrap())
            .unwrap();
    assert_eq!(report["counts"]["trunk"]["removed"], 1);
    assert_eq!(report["counts"]["pole"]["moved"], 1);
    let png = image::open(out.join("diff.png")).unwrap();
    assert!(png.width() > 1000 && png.height() > 100);
    let again = dir.path().join("again");
    let o = run(&again);
    assert!(o.status.success(), "{}", text(&o));
    for name in ["diff.geojson", "diff.csv", "diff.png", "run_report.json"] {
        assert_eq!(
            std::fs::read(out.join(name)).unwrap(),
            std::fs::read(again.join(name)).unwrap(),
            "{name}"
        );
    }

    // The truth: vine 7 removed, post 101 moved to 6.0 m, posts added at 12.5 m and at 19.5 m
    // (where the old campaign mapped, but the new one never looked: not counted), in a sidecar
    // and a ground truth with frames_visible as the simulator writes them.
    let truth = dir.path().join("march_truth.json");
    std::fs::write(
        &truth,
        json!({"datum": DATUM,
               "changes": {"removed": [{"base_enu": [7.0, 0.0, 0.0]}],
                           "moved": [{"to_enu": [6.0, 0.0, 0.0]}],
                           "added": [{"base_enu": [12.5, 0.0, 0.0]}, {"base_enu": [19.5, 0.0, 0.0]}]}})
        .to_string(),
    )
    .unwrap();
    let datum = Datum(DATUM);
    let gt: Vec<Value> = (0..=20)
        .map(|k| {
            let g = datum.to_geodetic(&nalgebra::Vector3::new(k as f64, 0.0, 0.0));
            json!({"type": "Feature", "geometry": {"type": "Point", "coordinates": [g.lon, g.lat, g.alt]},
                   "properties": {"class": "trunk", "frames_visible": if k <= 16 { 40 } else { 0 }}})
        })
        .collect();
    std::fs::write(
        dir.path().join("march_gt.geojson"),
        json!({"type": "FeatureCollection", "features": gt}).to_string(),
    )
    .unwrap();
    let o = vinept(&[
        "eval",
        "changes",
        out.join("diff.geojson").to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let scores: Value = serde_json::from_slice(&o.stdout).unwrap();
    let counts: Vec<(String, u64, u64, u64)> = scores
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["change"].as_str().unwrap().to_string(),
                s["estimated"].as_u64().unwrap(),
                s["truth"].as_u64().unwrap(),
                s["matched"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        counts,
        [
            ("removed".to_string(), 1, 1, 1),
            ("moved".to_string(), 1, 1, 1),
            ("added".to_string(), 1, 1, 1)
        ]
    );
}

#[test]
fn merge_fuses_two_seasons_and_says_who_saw_what() {
    let dir = tempfile::tempdir().unwrap();
    let (old, new) = two_seasons(dir.path());
    let out = dir.path().join("merged");
    let run = |out: &Path| {
        vinept(&[
            "merge",
            old.to_str().unwrap(),
            new.to_str().unwrap(),
            "--frame",
            "first",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = run(&out);
    assert!(o.status.success(), "{}", text(&o));
    let map: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("map.geojson")).unwrap()).unwrap();
    let features = map["features"].as_array().unwrap();
    // 25 old landmarks; of the new ones 20 fuse (17 vines, 3 posts), post 101 replaces its old
    // point, post 200 joins.
    assert_eq!(features.len(), 26, "{}", text(&o));
    let by_sources = |sources: &[&str]| {
        features
            .iter()
            .find(|f| f["properties"]["sources"] == json!(sources))
            .unwrap_or_else(|| panic!("no landmark from {sources:?}"))
    };
    let vine = &by_sources(&["february#3", "march#3"])["properties"];
    assert_eq!(vine["maps"], 2);
    // Two 3 cm σ fused: 3 / √2 = 2.12 cm.
    assert_eq!(vine["sigma_e"], 0.0212);
    assert_eq!(by_sources(&["february#18"])["properties"]["maps"], 1);
    assert_eq!(by_sources(&["march#200"])["properties"]["class"], "pole");
    // The moved post stands where March saw it, 6.0 m east in February's frame.
    let post = by_sources(&["february#101", "march#101"]);
    let c = &post["geometry"]["coordinates"];
    let at = Datum(DATUM).to_enu(&Geodetic {
        lon: c[0].as_f64().unwrap(),
        lat: c[1].as_f64().unwrap(),
        alt: 40.0,
    });
    assert!((at.x - 6.0).abs() < 0.01 && at.y.abs() < 0.01, "{at:?}");
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run_report.json")).unwrap())
            .unwrap();
    let second = &report["maps"][1];
    assert_eq!(
        (
            second["fused"].as_u64(),
            second["joined"].as_u64(),
            second["moved"].as_u64()
        ),
        (Some(20), Some(1), Some(1))
    );

    let again = dir.path().join("again");
    assert!(run(&again).status.success());
    for name in ["map.geojson", "map.csv", "map.png"] {
        assert_eq!(
            std::fs::read(out.join(name)).unwrap(),
            std::fs::read(again.join(name)).unwrap(),
            "{name}"
        );
    }
}

#[test]
fn a_recording_tells_a_landmark_its_map_missed_from_one_taken_out() {
    let dir = tempfile::tempdir().unwrap();
    let out = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    // A dormant campaign of 5 s, exact sensors, in which the simulator took out two vines and
    // reset a post 0.5 m away.
    let plain = tiny_campaign(dir.path(), "after", "march", 5.0);
    let campaign = out("after.toml");
    std::fs::write(
        &campaign,
        format!(
            "{}[errors]\npreset = \"ideal\"\n[changes]\nvines_removed = 2\nposts_moved = 1\npost_move_m = 0.5\nposts_added = 0\nwithin_m = 8.0\n",
            std::fs::read_to_string(&plain).unwrap()
        ),
    )
    .unwrap();
    let run = vinept(&["simulate", &campaign, "--out", &out("after.mcap")]);
    assert!(run.status.success(), "{}", text(&run));
    let json_of = |name: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(out(name)).unwrap()).unwrap()
    };
    let truth = json_of("after_truth.json");
    let datum: Datum = Datum(serde_json::from_value(truth["datum"].clone()).unwrap());
    let enu = |v: &Value| -> [f64; 3] {
        let a = v.as_array().unwrap();
        [0, 1, 2].map(|k| a[k].as_f64().unwrap())
    };
    // The vineyard now, exactly, and how often the camera saw each landmark.
    let seen: std::collections::BTreeMap<u64, u64> = json_of("after_gt.geojson")["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["properties"]["id"].as_u64().unwrap(),
                f["properties"]["frames_visible"].as_u64().unwrap(),
            )
        })
        .collect();
    let now: Vec<(u64, String, [f64; 3])> = json_of("after_gt_exact.geojson")["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let c = &f["geometry"]["coordinates"];
            let g = Geodetic {
                lon: c[0].as_f64().unwrap(),
                lat: c[1].as_f64().unwrap(),
                alt: c[2].as_f64().unwrap(),
            };
            let p = datum.to_enu(&g);
            (
                f["properties"]["id"].as_u64().unwrap(),
                f["properties"]["class"].as_str().unwrap().to_string(),
                [p.x, p.y, p.z],
            )
        })
        .collect();
    let changes = &truth["changes"];
    let removed: Vec<u64> = changes["removed"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_u64().unwrap())
        .collect();
    let moved = &changes["moved"][0];
    let moved_id = moved["id"].as_u64().unwrap();
    // The old map: the vineyard before, from the sidecar (the vines back, the post where it was).
    let mut before: Vec<(u64, String, [f64; 3])> = now
        .iter()
        .map(|(id, class, p)| {
            let p = if *id == moved_id {
                enu(&moved["from_enu"])
            } else {
                *p
            };
            (*id, class.clone(), p)
        })
        .collect();
    for c in changes["removed"].as_array().unwrap() {
        before.push((
            c["id"].as_u64().unwrap(),
            "trunk".into(),
            enu(&c["base_enu"]),
        ));
    }
    // The new map: the vineyard now less the trunk the camera saw longest, as a detector that
    // missed it would leave it, beside the campaign's trajectory.
    let missed = now
        .iter()
        .filter(|(id, class, _)| class == "trunk" && !removed.contains(id))
        .max_by_key(|(id, ..)| (seen[id], std::cmp::Reverse(*id)))
        .unwrap()
        .0;
    let mut mapped: Vec<_> = now
        .iter()
        .filter(|(id, ..)| *id != missed)
        .cloned()
        .collect();
    // And a trunk where none stands, as a detector's false positive would put one: midway from
    // the missed trunk to the trunk nearest to it.
    let (_, _, a) = now.iter().find(|(id, ..)| *id == missed).unwrap();
    let distance = |p: &[f64; 3]| (p[0] - a[0]).hypot(p[1] - a[1]);
    let (_, _, b) = now
        .iter()
        .filter(|(_, class, p)| class == "trunk" && distance(p) > 0.0)
        .min_by(|x, y| distance(&x.2).total_cmp(&distance(&y.2)))
        .unwrap();
    let phantom = 9_999;
    mapped.push((
        phantom,
        "trunk".into(),
        [0, 1, 2].map(|k| (a[k] + b[k]) / 2.0),
    ));
    let (old, new) = (out("before/map.geojson"), out("now/map.geojson"));
    write_points(Path::new(&old), &datum, &before, None);
    write_points(Path::new(&new), &datum, &mapped, None);

    let diff_into = |recording: &str, dir: &str| {
        vinept(&[
            "diff",
            &old,
            &new,
            "--new-recording",
            recording,
            "--no-align",
            "--out",
            &out(dir),
        ])
    };
    // Each refusal names what is wrong before any work, and writes nothing.
    let refused = |recording: &str, dir: &str, says: &[&str]| {
        let o = diff_into(recording, dir);
        assert!(!o.status.success());
        assert!(says.iter().all(|s| text(&o).contains(s)), "{}", text(&o));
        assert!(!Path::new(&out(dir)).exists());
    };
    // Without the trajectory beside the new map, the recording cannot be placed.
    refused(
        &out("after.mcap"),
        "d0",
        &["now/trajectory.tum: no trajectory.tum beside the map"],
    );
    std::fs::copy(out("after_trajectory.tum"), out("now/trajectory.tum")).unwrap();
    // Another campaign's recording: no frame in the trajectory's time.
    refused(
        &common::fixture("campaign.mcap"),
        "d1",
        &[
            "campaign.mcap: none of its 3 colour frames",
            "it is not the recording of that map's campaign",
        ],
    );
    // A run report whose camera estimate is nonsense, not divided by.
    let report = out("now/run_report.json");
    std::fs::write(
        &report,
        r#"{"mapping": {"calibration": {"depth_scale": {"estimate": 0.0, "sigma": 0.01, "prior": {"nominal": 1.0, "sigma": 0.02}}}}}"#,
    )
    .unwrap();
    refused(
        &out("after.mcap"),
        "d2",
        &["now/run_report.json: mapping.calibration.depth_scale.estimate is 0"],
    );
    std::fs::remove_file(&report).unwrap();
    let o = diff_into(&out("after.mcap"), "d");
    assert!(o.status.success(), "{}", text(&o));
    let csv = std::fs::read_to_string(out("d/diff.csv")).unwrap();
    let of = |change: &str| -> Vec<u64> {
        let mut ids: Vec<u64> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[0] == change)
            .map(|f| if f[3].is_empty() { f[4] } else { f[3] }.parse().unwrap())
            .collect();
        ids.sort_unstable();
        ids
    };
    let mut taken_out = removed.clone();
    taken_out.sort_unstable();
    // The trunk still stands: unmapped, not removed. The vines taken out are removed where the
    // camera saw their places clear, unconfirmed where it never came close enough, and never
    // unmapped; the post's old place is empty, so it moved. The new map's false trunk is not an
    // addition: its own campaign's depth shows nothing standing there.
    assert_eq!(of("unmapped"), [missed], "{csv}");
    assert_eq!(of("spurious"), [phantom], "{csv}");
    assert!(of("added").is_empty(), "{csv}");
    let mut gone = [of("removed"), of("unconfirmed")].concat();
    gone.sort_unstable();
    assert_eq!(gone, taken_out, "{csv}");
    assert!(!of("removed").is_empty(), "{csv}");
    assert_eq!(of("moved"), [moved_id], "{csv}");
    let report = json_of("d/run_report.json");
    let looked = &report["sightlines"][0];
    assert_eq!(looked["campaign"], "new");
    assert_eq!(
        looked["places"], 4,
        "the two vines, the trunk, the post's old place"
    );
    assert_eq!(looked["standing"], 1);
    // The new map's own points of its two moves: the false trunk (paired with the missed one
    // 0.4 m away, a move until that one was seen standing), seen clear, and the post at its new
    // place (like its old place, never within range in these 5 s).
    assert_eq!(looked["own_places"], 2);
    assert_eq!(looked["own_clear"], 1, "{looked}");
    assert_eq!(looked["own_unseen"], 1, "{looked}");
    assert_eq!(report["counts"]["trunk"]["unmapped"], 1);
}
