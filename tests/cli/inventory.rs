//! `vinept inventory` and `vinept eval gaps` end to end on two hand-made rows in ENU (a CSV
//! with its datum line): every count, spacing and gap position below is worked by hand.

use crate::common;

use common::{text, vinept};
use serde_json::Value;

const DATUM: &str = "# vinept ENU datum lat lon alt: 44.5 11.35 40.0";

/// Row 0 along east at north 0: posts at 0, 5 and 10 m, vines 1 m apart at 0.5 … 9.5 m with
/// those at 0.5, 3.5 and 7.5 m missing. Row 1 at north 2.5: the same, with only the vine at 6.5 m
/// missing (one the truth below does not list: a vine the robot did not map).
fn write_map(path: &std::path::Path) {
    let mut lines = vec![DATUM.to_string(), "id,class,row,east,north".to_string()];
    let mut id = 0;
    for (row, north, missing) in [(0, 0.0, vec![0.5, 3.5, 7.5]), (1, 2.5, vec![6.5])] {
        for post in [0.0, 5.0, 10.0] {
            lines.push(format!("{id},pole,{row},{post},{north}"));
            id += 1;
        }
        for v in 0..10 {
            let east = v as f64 + 0.5;
            if !missing.contains(&east) {
                lines.push(format!("{id},trunk,{row},{east},{north}"));
                id += 1;
            }
        }
    }
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

#[test]
fn rows_spacing_and_gaps_of_a_hand_made_map() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("map.csv");
    write_map(&map);
    let out = dir.path().join("inventory");
    let o = vinept(&[
        "inventory",
        map.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let rows = std::fs::read_to_string(out.join("inventory_rows.csv")).unwrap();
    assert_eq!(
        rows,
        "row,trunks,poles,gaps,vine_spacing_m,length_m,irregular\n\
         0,7,3,3,1.0000,10.0000,0\n\
         1,9,3,1,1.0000,10.0000,0\n",
        "{}",
        text(&o)
    );
    let gaps: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("gaps.geojson")).unwrap()).unwrap();
    let along: Vec<(u64, f64)> = gaps["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let p = &f["properties"];
            (p["row"].as_u64().unwrap(), p["along_m"].as_f64().unwrap())
        })
        .collect();
    assert_eq!(along, [(0, 0.5), (0, 3.5), (0, 7.5), (1, 6.5)]);
    // Row 0 in order: post, gap, trunk (1.5), trunk (2.5), gap (3.5), …
    let inventory = std::fs::read_to_string(out.join("inventory.csv")).unwrap();
    let kinds: Vec<&str> = inventory
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("0,"))
        .map(|l| l.split(',').nth(2).unwrap())
        .collect();
    assert_eq!(kinds[..5], ["pole", "gap", "trunk", "trunk", "gap"]);
    assert_eq!(kinds.len(), 7 + 3 + 3);

    // The picture: two strips of 10 m over 1400 px from x = 450, the first at y = 50 + 28. The
    // gap at 0.5 m is a red ring of radii 5.5–8 px around x = 520; the vine at 1.5 m an orange
    // disc at x = 660; between them only the strip's grey line.
    let png = image::open(out.join("inventory.png")).unwrap().to_rgb8();
    assert_eq!(png.dimensions(), (1880, 208));
    assert_eq!(png.get_pixel(520 + 7, 78).0, [214, 39, 40]);
    assert_eq!(png.get_pixel(520, 78 - 7).0, [214, 39, 40]);
    assert_ne!(
        png.get_pixel(520, 78).0,
        [214, 39, 40],
        "a ring, not a disc"
    );
    assert_eq!(png.get_pixel(660, 78).0, [255, 127, 14]);
    assert_eq!(png.get_pixel(590, 90).0, [255, 255, 255]);

    // The same map again gives the same bytes.
    let again = dir.path().join("again");
    let o = vinept(&[
        "inventory",
        map.to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    for name in [
        "inventory.csv",
        "inventory_rows.csv",
        "gaps.geojson",
        "inventory.png",
    ] {
        assert_eq!(
            std::fs::read(out.join(name)).unwrap(),
            std::fs::read(again.join(name)).unwrap(),
            "{name}"
        );
    }

    // Scored against a truth that lists row 0's three and a fourth missing vine 20 m beyond
    // the mapped stretch (not counted): 3 of 3 found, 3 of the 4 gaps right.
    let truth = dir.path().join("campaign_truth.json");
    std::fs::write(
        &truth,
        r#"{"datum": {"lat": 44.5, "lon": 11.35, "alt": 40.0},
            "missing_vines": [{"row": 0, "base_enu": [0.5, 0.0, 0.0]},
                              {"row": 0, "base_enu": [3.5, 0.0, 0.0]},
                              {"row": 0, "base_enu": [7.6, 0.05, 0.0]},
                              {"row": 0, "base_enu": [30.5, 0.0, 0.0]}]}"#,
    )
    .unwrap();
    let gaps_file = out.join("gaps.geojson");
    let args = [
        "eval",
        "gaps",
        gaps_file.to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--json",
    ];
    let o = vinept(&args);
    assert!(o.status.success(), "{}", text(&o));
    let s: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        [&s["truth"], &s["estimated"], &s["matched"]].map(|v| v.as_u64().unwrap()),
        [3, 4, 3],
        "{s}"
    );
    assert_eq!(s["precision"].as_f64().unwrap(), 0.75);
    assert_eq!(s["recall"].as_f64().unwrap(), 1.0);
    // Errors 0, 0 and √(0.1² + 0.05²).
    let mean = (0.1f64.hypot(0.05)) / 3.0;
    assert!(
        (s["mean_error"].as_f64().unwrap() - mean).abs() < 1e-4,
        "{s}"
    );

    // A truth sidecar from before missing vines were recorded is named as such.
    std::fs::write(
        &truth,
        r#"{"datum": {"lat": 44.5, "lon": 11.35, "alt": 40.0}}"#,
    )
    .unwrap();
    let o = vinept(&args);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("missing_vines") && text(&o).contains("simulate it again"),
        "{}",
        text(&o)
    );
}
