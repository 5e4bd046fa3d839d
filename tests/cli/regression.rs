//! The four-season regression (`vinept regression campaigns/regression.toml`): the short
//! seasonal campaigns, simulated into the build's temporary folder (or reused from there),
//! mapped with the built-in model and held against the limits of campaigns/regression.toml —
//! the slow tier, which `scripts/test` runs after the others; and the
//! command's own behaviour on a tiny campaign: a figure beyond its limit fails the run with a
//! table, a cached recording is reused.

use crate::common;

use common::{fixture, text, tiny_campaign, vinept};

#[test]
#[ignore = "the slow tier: scripts/test runs it (cargo test --test cli -- --ignored)"]
fn the_four_seasons_stay_within_their_limits() {
    let out = tempfile::tempdir().unwrap();
    let spec = format!("{}/campaigns/regression.toml", env!("CARGO_MANIFEST_DIR"));
    // Kept between runs, outside the work tree: a simulation is reused while its inputs match.
    let cache = format!("{}/regression-campaigns", env!("CARGO_TARGET_TMPDIR"));
    let run = vinept(&[
        "regression",
        &spec,
        "--cache",
        &cache,
        "--out",
        &out.path().to_string_lossy(),
    ]);
    println!("{}", text(&run));
    assert!(
        run.status.success(),
        "the regression failed:\n{}",
        text(&run)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("regression.json")).unwrap())
            .unwrap();
    let names: Vec<&str> = summary["campaigns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "february_short",
            "march_short",
            "august_short",
            "september_short"
        ]
    );
}

#[test]
fn a_figure_beyond_its_limit_fails_the_run_with_a_table() {
    let dir = tempfile::tempdir().unwrap();
    tiny_campaign(dir.path(), "tiny", "february", 3.0);
    // TP can never exceed 100 %; a 1 m trajectory RMSE is far above anything the simulator makes.
    let spec = dir.path().join("regression.toml");
    std::fs::write(&spec, "[[campaign]]\nname = \"tiny\"\nsimulate = \"tiny.toml\"\n[campaign.limits]\ntrunk_tp = 101.0\ntrajectory_rmse = 1.0\n").unwrap();
    let (cache, out) = (dir.path().join("cache"), dir.path().join("out"));
    let args = |spec: &std::path::Path| {
        [
            spec.to_string_lossy(),
            "--model".into(),
            fixture("tiny_seg.onnx").into(),
            "--cache".into(),
            cache.to_string_lossy(),
            "--out".into(),
            out.to_string_lossy(),
        ]
        .map(|s| s.into_owned())
    };
    let run = |a: [String; 7]| {
        vinept(
            &[
                &["regression"],
                a.iter().map(String::as_str).collect::<Vec<_>>().as_slice(),
            ]
            .concat(),
        )
    };
    let first = run(args(&spec));
    let shown = text(&first);
    assert!(!first.status.success(), "{shown}");
    assert!(shown.contains("tiny: simulated"), "{shown}");
    assert!(
        shown.contains("| tiny | trunk TP % |")
            && shown.contains("| ≥ 101.000 |")
            && shown.contains("FAILED"),
        "{shown}"
    );
    assert!(
        shown
            .lines()
            .any(|l| l.starts_with("| tiny | trajectory RMSE m |") && l.ends_with("| ok |")),
        "{shown}"
    );
    assert!(
        shown.contains("1 of 2 figures beyond their limits"),
        "{shown}"
    );
    for file in [
        "tiny/map.geojson",
        "tiny/trajectory.tum",
        "tiny/map.png",
        "tiny/observations.csv",
        "regression.json",
    ] {
        assert!(out.join(file).is_file(), "{file} written");
    }
    assert!(cache.join("tiny.mcap").is_file() && cache.join("tiny_gt.geojson").is_file());

    // The recording is newer than its campaign file and the executable: reused, same figures.
    std::fs::write(&spec, "[[campaign]]\nname = \"tiny\"\nsimulate = \"tiny.toml\"\n[campaign.limits]\ntrajectory_rmse = 1.0\n").unwrap();
    let second = run(args(&spec));
    let shown2 = text(&second);
    assert!(second.status.success(), "{shown2}");
    assert!(shown2.contains("tiny: reused"), "{shown2}");
    let rmse = |s: &str| {
        s.lines()
            .find(|l| l.starts_with("| tiny | trajectory RMSE m |"))
            .map(str::to_string)
    };
    assert_eq!(rmse(&shown), rmse(&shown2));
}
