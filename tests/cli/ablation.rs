//! `vinept eval ablation` end to end on a tiny simulated campaign. Its observations are the
//! simulator's synthetic ones (`sim::synthetic`: the true reference points with depth noise,
//! outliers, broken tracks, and centroids higher up and more often pulled back), laid where an
//! earlier run leaves them, so the command reuses them instead of running perception (the model
//! it is given does not exist). Every configuration's map, the table and the box plot are
//! written, and against the simulator's truth the full pipeline maps no more spurious poles than
//! ¬rc.

use std::path::Path;

use crate::common;

use common::{tiny_campaign, vinept};
use vinept::perception::observations::{to_csv, FILE};
use vinept::sim::campaign::CampaignSpec;
use vinept::sim::synthetic::{synthetic_traverse, SyntheticOptions};

const CONFIGURATIONS: [&str; 4] = ["no_rc_no_rd", "no_rc", "no_rd", "full"];

#[test]
fn the_ablation_reuses_observations_and_rc_keeps_spurious_poles_out() {
    let dir = tempfile::tempdir().unwrap();
    let seconds = 12.0;
    let campaign = tiny_campaign(dir.path(), "tiny", "february", seconds);
    let mcap = dir.path().join("tiny.mcap").to_string_lossy().into_owned();
    let sim = vinept(&["simulate", &campaign, "--out", &mcap]);
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let spec = CampaignSpec::from_file(Path::new(&campaign)).unwrap();
    let synthetic = synthetic_traverse(
        &spec,
        &SyntheticOptions {
            duration: seconds,
            ..SyntheticOptions::default()
        },
    );
    let out = dir.path().join("ablation");
    std::fs::create_dir_all(out.join("tiny")).unwrap();
    std::fs::write(out.join("tiny").join(FILE), to_csv(&synthetic.observations)).unwrap();

    let run = vinept(&[
        "eval",
        "ablation",
        &mcap,
        "--out",
        &out.to_string_lossy(),
        "--model",
        "/no/such/model.onnx",
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout.contains("tiny: reusing") && stdout.contains("| tiny | VinePT-Map | pole |"),
        "{stdout}"
    );
    for key in CONFIGURATIONS {
        for name in [
            "map.geojson",
            "map.csv",
            "trajectory.tum",
            "map.png",
            "run_report.json",
        ] {
            assert!(
                out.join("tiny").join(key).join(name).is_file(),
                "{key}/{name}"
            );
        }
    }
    for name in ["table.md", "table.json", "ablation.png"] {
        assert!(out.join(name).is_file(), "{name}");
    }
    let image = image::open(out.join("ablation.png")).unwrap();
    assert_eq!(
        (image.width(), image.height()),
        vinept::output::boxplot::DEFAULT_SIZE
    );

    // Per configuration the pole scores: (false positives, matched, the matches' errors).
    let table: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).unwrap()).unwrap();
    let configurations = table["campaigns"][0]["configurations"].as_array().unwrap();
    let keys: Vec<&str> = configurations
        .iter()
        .map(|c| c["configuration"]["key"].as_str().unwrap())
        .collect();
    assert_eq!(keys, CONFIGURATIONS);
    let poles = |key: &str| {
        let c = configurations
            .iter()
            .find(|c| c["configuration"]["key"] == key)
            .unwrap();
        let p = c["classes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["class"] == "pole")
            .unwrap();
        (
            p["false_positives"].as_u64().unwrap(),
            p["matched"].as_u64().unwrap(),
            p["matches"].as_array().unwrap().len() as u64,
        )
    };
    let (full, no_rc) = (poles("full"), poles("no_rc"));
    eprintln!(
        "poles (false positives, matched): {:?}",
        CONFIGURATIONS.map(|k| (k, poles(k).0, poles(k).1))
    );
    assert!(
        full.1 > 0 && full.1 == full.2,
        "the full pipeline maps the poles it passes: {full:?}"
    );
    assert!(full.0 <= no_rc.0, "full {full:?} against ¬rc {no_rc:?}");
}
