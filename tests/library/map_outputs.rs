//! The map files and the map figure, end to end on a small hand-made back-end result: a straight
//! 10 m traverse past one row of 3 poles and 4 trunks.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Vector3};
use vinept::geo::EnuRect;
use vinept::geo::{Datum, Geodetic};
use vinept::landmarks::{read_geojson, LandmarkClass, MapPoint, PropertyNames};
use vinept::mapping::{LandmarkEstimate, MapResult, MappingReport, TrajectoryPose};
use vinept::output::map_files::write_map_outputs;
use vinept::output::plot::{map_view, plot_map, plot_size, POLE_COLOUR, TRUNK_COLOUR};

/// Near Modena, 35 m above the ellipsoid.
const DATUM: Datum = Datum(Geodetic {
    lat: 44.65,
    lon: 10.93,
    alt: 35.0,
});
const START_NS: u64 = 1_718_000_000_250_000_000;

fn landmark(
    id: u64,
    class: LandmarkClass,
    enu: [f64; 3],
    sigma: [f64; 3],
    row: Option<u32>,
    members: &[u64],
) -> LandmarkEstimate {
    LandmarkEstimate {
        id,
        class,
        enu: Vector3::from(enu),
        covariance: Matrix3::from_diagonal(&Vector3::from(sigma).map(|s| s * s)),
        observations: 10 + id as usize,
        tracks: 1 + id as usize % 3,
        members: if members.is_empty() {
            vec![id]
        } else {
            members.to_vec()
        },
        row,
    }
}

fn result() -> MapResult {
    use LandmarkClass::{Pole, Trunk};
    let landmarks = vec![
        landmark(0, Pole, [0.0, 1.5, 0.0], [0.021, 0.018, 0.05], Some(3), &[]),
        landmark(
            1,
            Trunk,
            [1.25, 1.4912, 0.3187],
            [0.032, 0.027, 0.06],
            Some(3),
            &[],
        ),
        landmark(
            2,
            Trunk,
            [2.5034, 1.5121, 0.2954],
            [0.03, 0.04, 0.06],
            Some(3),
            &[2, 9],
        ),
        landmark(
            3,
            Pole,
            [5.0012, 1.4987, 0.0123],
            [0.015, 0.016, 0.04],
            Some(3),
            &[],
        ),
        landmark(
            4,
            Trunk,
            [6.2466, 1.5233, 0.3051],
            [0.045, 0.038, 0.07],
            None,
            &[],
        ),
        landmark(
            5,
            Trunk,
            [7.5101, 1.4802, 0.2789],
            [0.028, 0.033, 0.06],
            Some(3),
            &[5, 11, 12],
        ),
        // Hand-checked below: 10 m east, 1.5 m north, on the datum's tangent plane.
        landmark(
            6,
            Pole,
            [10.0, 1.5, 0.0],
            [0.019, 0.022, 0.05],
            Some(3),
            &[],
        ),
    ];
    let trajectory = (0..=10)
        .map(|i| TrajectoryPose {
            stamp: START_NS + i * 500_000_000,
            pose: Isometry3::new(
                Vector3::new(i as f64, 0.0, 0.01 * i as f64),
                Vector3::new(0.0, 0.0, 0.02),
            ),
            velocity: Vector3::new(2.0, 0.0, 0.02),
            position_sigma: (i % 4 != 3).then(|| Vector3::new(0.012, 0.013, 0.025)),
            gnss: i % 4 != 3,
        })
        .collect();
    MapResult {
        datum: DATUM,
        landmarks,
        trajectory,
        report: MappingReport::default(),
    }
}

/// The surveyed positions: a few centimetres off the estimates.
fn ground_truth(r: &MapResult) -> Vec<MapPoint> {
    r.landmarks
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let offset = Vector3::new(
                0.03 * ((i % 3) as f64 - 1.0),
                0.025 * ((i % 2) as f64 * 2.0 - 1.0),
                0.0,
            );
            MapPoint {
                id: l.id,
                class: l.class,
                row: l.row,
                position: DATUM.to_geodetic(&(l.enu + offset)),
            }
        })
        .collect()
}

fn read_all(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

fn close(a: f64, b: f64, tolerance: f64) -> bool {
    (a - b).abs() <= tolerance
}

#[test]
fn map_files_hold_the_result_in_wgs84_and_enu() {
    let r = result();
    let dir = tempfile::tempdir().unwrap();
    let paths = write_map_outputs(dir.path(), &r).unwrap();
    // For looking at them: VINEPT_KEEP_OUTPUTS=DIR (an existing directory).
    if let Some(keep) = std::env::var_os("VINEPT_KEEP_OUTPUTS") {
        write_map_outputs(Path::new(&keep), &r).unwrap();
    }
    let names: Vec<_> = paths
        .iter()
        .map(|p| p.file_name().unwrap().to_str().unwrap().to_string())
        .collect();
    assert_eq!(
        names,
        [
            "map.geojson",
            "map.csv",
            "trajectory.csv",
            "trajectory.tum",
            "trajectory.geojson",
            "rows.geojson",
            "map.mcap"
        ]
    );
    assert!(paths.iter().all(|p| p.parent() == Some(dir.path())));

    // map.geojson, read as a survey file would be.
    let points = read_geojson(&dir.path().join("map.geojson"), &PropertyNames::default()).unwrap();
    assert_eq!(points.len(), r.landmarks.len());
    for (p, l) in points.iter().zip(&r.landmarks) {
        assert_eq!((p.id, p.class, p.row), (l.id, l.class, l.row));
        // At the stated precision: 1e-9° (0.1 mm on the ground) and 0.1 mm of height.
        let g = DATUM.to_geodetic(&l.enu);
        let (deg, mm) = (0.5e-9 + 1e-13, 0.5e-4 + 1e-12);
        assert!(
            close(p.position.lat, g.lat, deg)
                && close(p.position.lon, g.lon, deg)
                && close(p.position.alt, g.alt, mm),
            "{p:?} vs {g:?}"
        );
        let back = DATUM.to_enu(&p.position);
        assert!((back - l.enu).norm() < 1e-4, "{} → {back}", l.enu);
    }
    // The same digits as map.csv, so a map re-read from either scores the same.
    let geojson_text = std::fs::read_to_string(dir.path().join("map.geojson")).unwrap();
    let csv_text = std::fs::read_to_string(dir.path().join("map.csv")).unwrap();
    for line in csv_text.lines().skip(1) {
        let fields: Vec<&str> = line.split(',').collect();
        let (lat, lon) = (
            fields[5].trim_end_matches('0'),
            fields[6].trim_end_matches('0'),
        );
        assert!(
            geojson_text.contains(lat) && geojson_text.contains(lon),
            "{lat} {lon} of map.csv in map.geojson"
        );
    }
    // The last pole by hand (WGS84: a = 6 378 137 m, f = 1/298.257 223 563): at latitude φ a
    // step north dn is dn/(M + h) rad, a step east de is de/((N + h) cos φ) rad, with the meridian
    // radius M = a(1−e²)/(1−e² sin²φ)^1.5 and the prime-vertical radius N = a/√(1−e² sin²φ).
    // Second-order terms over 10 m are below 1e-10°.
    let (a, f) = (6_378_137.0f64, 1.0 / 298.257_223_563);
    let e2 = f * (2.0 - f);
    let phi = DATUM.0.lat.to_radians();
    let w = (1.0 - e2 * phi.sin().powi(2)).sqrt();
    let (m, n) = (a * (1.0 - e2) / w.powi(3), a / w);
    let lat = DATUM.0.lat + (1.5 / (m + DATUM.0.alt)).to_degrees();
    let lon = DATUM.0.lon + (10.0 / ((n + DATUM.0.alt) * phi.cos())).to_degrees();
    let hand = &points[6];
    assert!(
        close(hand.position.lat, lat, 1e-9) && close(hand.position.lon, lon, 1e-9),
        "{hand:?} vs {lat} {lon}"
    );
    // The tangent plane rises off the ellipsoid by d²/2R: 8 µm here.
    assert!(close(hand.position.alt, DATUM.0.alt, 1e-4), "{hand:?}");

    // The estimate's quality as properties; members only for merged landmarks.
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("map.geojson")).unwrap()).unwrap();
    let features = json["features"].as_array().unwrap();
    for (feature, l) in features.iter().zip(&r.landmarks) {
        let props = &feature["properties"];
        assert_eq!(props["n_obs"].as_u64(), Some(l.observations as u64));
        assert_eq!(props["tracks"].as_u64(), Some(l.tracks as u64));
        // σ to 0.1 mm, as in map.csv.
        for (name, want) in [
            ("sigma_h", l.sigma_horizontal()),
            ("sigma_e", l.sigma_en().0),
            ("sigma_n", l.sigma_en().1),
        ] {
            assert!(
                close(props[name].as_f64().unwrap(), want, 0.5e-4 + 1e-12),
                "{name}: {props}"
            );
        }
        match l.members.len() {
            1 => assert!(props.get("members").is_none(), "{props}"),
            _ => assert_eq!(props["members"], serde_json::json!(l.members)),
        }
        assert_eq!(
            props.get("row").and_then(|v| v.as_u64()),
            l.row.map(u64::from)
        );
        assert_eq!(
            feature["geometry"]["coordinates"].as_array().unwrap().len(),
            3
        );
    }

    // map.csv equals the inputs to its printed precision.
    let mut csv = csv::Reader::from_path(dir.path().join("map.csv")).unwrap();
    let header: Vec<String> = csv.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(
        header.join(","),
        "id,class,east,north,up,lat,lon,alt,sigma_e,sigma_n,sigma_h,n_obs,tracks,row"
    );
    let records: Vec<csv::StringRecord> = csv.records().map(Result::unwrap).collect();
    assert_eq!(records.len(), r.landmarks.len());
    for (rec, l) in records.iter().zip(&r.landmarks) {
        let num = |i: usize| {
            rec[i]
                .parse::<f64>()
                .unwrap_or_else(|e| panic!("{:?}: {e}", &rec[i]))
        };
        let g = DATUM.to_geodetic(&l.enu);
        let (se, sn) = l.sigma_en();
        assert_eq!(
            (&rec[0], &rec[1]),
            (l.id.to_string().as_str(), l.class.name())
        );
        // Half a unit of the last printed digit, plus rounding of the decimal value itself.
        let (mm, deg) = (0.5e-4 + 1e-12, 0.5e-9 + 1e-13);
        for (i, want, tolerance) in [
            (2, l.enu.x, mm),
            (3, l.enu.y, mm),
            (4, l.enu.z, mm),
            (5, g.lat, deg),
            (6, g.lon, deg),
            (7, g.alt, mm),
            (8, se, mm),
            (9, sn, mm),
            (10, l.sigma_horizontal(), mm),
        ] {
            assert!(
                close(num(i), want, tolerance),
                "{} column {}: {} vs {want}",
                l.id,
                header[i],
                &rec[i]
            );
        }
        assert_eq!(rec[5].split('.').nth(1).map(str::len), Some(9), "{rec:?}");
        assert_eq!(rec[2].split('.').nth(1).map(str::len), Some(4), "{rec:?}");
        assert_eq!(
            (&rec[11], &rec[12]),
            (
                l.observations.to_string().as_str(),
                l.tracks.to_string().as_str()
            )
        );
        assert_eq!(&rec[13], l.row.map(|v| v.to_string()).unwrap_or_default());
    }

    // trajectory.csv: one row a keyframe, σ empty where unknown.
    let mut csv = csv::Reader::from_path(dir.path().join("trajectory.csv")).unwrap();
    assert_eq!(
        csv.headers().unwrap().iter().collect::<Vec<_>>().join(","),
        "stamp_ns,east,north,up,qx,qy,qz,qw,ve,vn,vu,lat,lon,alt,sigma_e,sigma_n,sigma_u,gnss"
    );
    let records: Vec<csv::StringRecord> = csv.records().map(Result::unwrap).collect();
    assert_eq!(records.len(), r.trajectory.len());
    for (rec, k) in records.iter().zip(&r.trajectory) {
        assert_eq!(rec[0].parse::<u64>().unwrap(), k.stamp);
        let q = k.pose.rotation.coords;
        for (i, want) in [
            (1, k.pose.translation.x),
            (3, k.pose.translation.z),
            (6, q.z),
            (7, q.w),
            (8, k.velocity.x),
        ] {
            assert!(close(rec[i].parse().unwrap(), want, 0.5e-4), "{rec:?}");
        }
        let g = DATUM.to_geodetic(&k.pose.translation.vector);
        assert!(
            close(rec[11].parse().unwrap(), g.lat, 0.5e-9 + 1e-13)
                && close(rec[12].parse().unwrap(), g.lon, 0.5e-9 + 1e-13),
            "{rec:?}"
        );
        assert_eq!(rec[14].is_empty(), k.position_sigma.is_none(), "{rec:?}");
        assert_eq!(&rec[17], k.gnss.to_string());
    }

    // trajectory.tum: a datum comment, then 8 numbers a line as evo reads them.
    let tum = std::fs::read_to_string(dir.path().join("trajectory.tum")).unwrap();
    let mut lines = tum.lines();
    assert_eq!(
        lines.next(),
        Some("# vinept ENU datum lat lon alt: 44.650000000 10.930000000 35.0000")
    );
    let rows: Vec<Vec<f64>> = lines
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split(' ').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), r.trajectory.len());
    for (row, k) in rows.iter().zip(&r.trajectory) {
        assert_eq!(row.len(), 8, "{row:?}");
        assert!(
            close(row[0], k.stamp as f64 * 1e-9, 1e-6) && close(row[1], k.pose.translation.x, 1e-6),
            "{row:?}"
        );
        let q = k.pose.rotation.coords;
        assert!(
            (0..4).all(|i| close(row[4 + i], q[i], 1e-9)),
            "{row:?} vs {q}"
        );
    }
    assert!(
        tum.lines()
            .nth(1)
            .unwrap()
            .starts_with("1718000000.250000000 "),
        "{tum}"
    );

    // trajectory.geojson: one LineString through the keyframes.
    let text = std::fs::read_to_string(dir.path().join("trajectory.geojson")).unwrap();
    let collection: geojson::FeatureCollection = text
        .parse::<geojson::GeoJson>()
        .unwrap()
        .try_into()
        .unwrap();
    assert_eq!(collection.features.len(), 1);
    let feature = &collection.features[0];
    let Some(geojson::GeometryValue::LineString { coordinates }) =
        feature.geometry.as_ref().map(|g| &g.value)
    else {
        panic!("{feature:?}")
    };
    assert_eq!(coordinates.len(), r.trajectory.len());
    let last = DATUM.to_geodetic(&r.trajectory[10].pose.translation.vector);
    assert!(
        close(coordinates[10][0], last.lon, 0.5e-9 + 1e-13)
            && close(coordinates[10][1], last.lat, 0.5e-9 + 1e-13)
            && close(coordinates[10][2], last.alt, 0.5e-4 + 1e-12),
        "{:?}",
        coordinates[10]
    );
    // The datum and units are in the file, for a GIS user.
    let notes = &collection.foreign_members.as_ref().unwrap()["vinept"];
    assert_eq!(
        (
            notes["enu_datum"]["lat"].as_f64(),
            notes["enu_datum"]["lon"].as_f64()
        ),
        (Some(44.65), Some(10.93))
    );
    assert!(
        notes["coordinates"].as_str().unwrap().contains("EPSG:4979"),
        "{notes}"
    );

    // rows.geojson: row 3 as a LineString west to east through its six landmarks (4 has no row).
    let text = std::fs::read_to_string(dir.path().join("rows.geojson")).unwrap();
    let rows: geojson::FeatureCollection = text
        .parse::<geojson::GeoJson>()
        .unwrap()
        .try_into()
        .unwrap();
    assert_eq!(rows.features.len(), 1);
    let Some(geojson::GeometryValue::LineString { coordinates }) =
        rows.features[0].geometry.as_ref().map(|g| &g.value)
    else {
        panic!("{:?}", rows.features[0])
    };
    let east: Vec<f64> = coordinates
        .iter()
        .map(|c| {
            DATUM
                .to_enu(&Geodetic {
                    lon: c[0],
                    lat: c[1],
                    alt: c[2],
                })
                .x
        })
        .collect();
    let expected = [0.0, 1.25, 2.5034, 5.0012, 7.5101, 10.0];
    assert!(
        east.iter().zip(expected).all(|(e, x)| close(*e, x, 1e-4)),
        "{east:?}"
    );
    let props = rows.features[0].properties.as_ref().unwrap();
    assert_eq!(
        (
            props["row"].as_u64(),
            props["poles"].as_u64(),
            props["trunks"].as_u64()
        ),
        (Some(3), Some(3), Some(3))
    );
    // Its length worked by hand: the six landmarks' steps in the east–north plane.
    let points: [[f64; 2]; 6] = [
        [0.0, 1.5],
        [1.25, 1.4912],
        [2.5034, 1.5121],
        [5.0012, 1.4987],
        [7.5101, 1.4802],
        [10.0, 1.5],
    ];
    let length: f64 = points
        .windows(2)
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
        .sum();
    assert!(
        close(props["length"].as_f64().unwrap(), length, 0.5e-4 + 1e-12),
        "{props:?} vs {length}"
    );
    let props = feature.properties.as_ref().unwrap();
    assert_eq!(
        (
            props["keyframes"].as_u64(),
            props["start_stamp_ns"].as_u64(),
            props["end_stamp_ns"].as_u64()
        ),
        (Some(11), Some(START_NS), Some(START_NS + 5_000_000_000))
    );

    // Identical input, identical bytes: in another directory, and over the first files.
    let again = tempfile::tempdir().unwrap();
    write_map_outputs(again.path(), &r).unwrap();
    let first = read_all(dir.path());
    assert_eq!(first, read_all(again.path()));
    write_map_outputs(dir.path(), &r).unwrap();
    assert_eq!(first, read_all(dir.path()));
    assert_eq!(first.len(), 7, "no temporary files left behind");
}

/// `map.mcap` read back with the `mcap` crate and decoded with Foxglove's schemas, against the
/// hand-made result (`scripts/check_foxglove_mcap.py` reads a real run with Python's `mcap` and
/// Foxglove's published protobuf classes).
#[test]
fn map_mcap_holds_the_map_and_trajectory_in_foxglove_schemas() {
    use foxglove::messages::{FrameTransform, GeoJson, LocationFix, SceneUpdate};
    use foxglove::Decode;
    let r = result();
    let dir = tempfile::tempdir().unwrap();
    write_map_outputs(dir.path(), &r).unwrap();
    let bytes = std::fs::read(dir.path().join("map.mcap")).unwrap();
    let mut messages: std::collections::BTreeMap<String, Vec<(String, u64, Vec<u8>)>> =
        Default::default();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(
            (
                schema.encoding.as_str(),
                m.channel.message_encoding.as_str()
            ),
            ("protobuf", "protobuf")
        );
        messages.entry(m.channel.topic.clone()).or_default().push((
            schema.name.clone(),
            m.log_time,
            m.data.into_owned(),
        ));
    }
    let schemas: Vec<(&str, &str, usize)> = messages
        .iter()
        .map(|(t, m)| (t.as_str(), m[0].0.as_str(), m.len()))
        .collect();
    assert_eq!(
        schemas,
        [
            ("/tf", "foxglove.FrameTransform", 11),
            ("/vinept/map", "foxglove.GeoJSON", 1),
            ("/vinept/rows", "foxglove.GeoJSON", 1),
            ("/vinept/scene", "foxglove.SceneUpdate", 1),
            ("/vinept/trajectory", "foxglove.LocationFix", 11),
            ("/vinept/trajectory_line", "foxglove.GeoJSON", 1),
        ]
    );
    // The map, named and styled for the Map panel; shown from the first keyframe on.
    let (_, t, data) = &messages["/vinept/map"][0];
    assert_eq!(*t, START_NS);
    let map: serde_json::Value =
        serde_json::from_str(&GeoJson::decode(data.as_slice()).unwrap().geojson).unwrap();
    let last = &map["features"][6]["properties"];
    assert_eq!(
        (last["class"].as_str(), last["style"]["color"].as_str()),
        (Some("pole"), Some("#1f77b4"))
    );
    assert!(
        last["name"].as_str().unwrap().starts_with("pole 6"),
        "{last}"
    );
    let rows: serde_json::Value = serde_json::from_str(
        &GeoJson::decode(messages["/vinept/rows"][0].2.as_slice())
            .unwrap()
            .geojson,
    )
    .unwrap();
    assert_eq!(rows["features"][0]["properties"]["name"], "row 3");

    // The scene: per landmark a cylinder standing on ℓ_j and its 3σ ellipsoid; the trajectory.
    let scene = SceneUpdate::decode(messages["/vinept/scene"][0].2.as_slice()).unwrap();
    assert_eq!(scene.entities.len(), 8);
    let pole = scene.entities.iter().find(|e| e.id == "pole 6").unwrap();
    assert_eq!(pole.frame_id, "enu");
    let centre = pole.cylinders[0].pose.unwrap().position.unwrap();
    assert_eq!((centre.x, centre.y, centre.z), (10.0, 1.5, 1.0));
    let size = pole.spheres[0].size.unwrap();
    let mut diameters = [size.x, size.y, size.z];
    diameters.sort_by(f64::total_cmp);
    for (got, want) in diameters.iter().zip([6.0 * 0.019, 6.0 * 0.022, 6.0 * 0.05]) {
        assert!(close(*got, want, 1e-12), "{diameters:?}");
    }
    let trajectory = scene
        .entities
        .iter()
        .find(|e| e.id == "trajectory")
        .unwrap();
    // Keyframes 3 and 7 have no marginal, so no ellipsoid.
    assert_eq!(
        (
            trajectory.lines[0].points.len(),
            trajectory.arrows.len(),
            trajectory.spheres.len()
        ),
        (11, 11, 9)
    );

    // The keyframes: stamp, position, σ, and heading clockwise from north (the body faces 0.02
    // rad left of east, so north-east-ward at 90° − 0.02 rad).
    for (i, ((_, t, fix), (_, t_tf, tf))) in messages["/vinept/trajectory"]
        .iter()
        .zip(&messages["/tf"])
        .enumerate()
    {
        let stamp = START_NS + i as u64 * 500_000_000;
        assert_eq!((*t, *t_tf), (stamp, stamp));
        let fix = LocationFix::decode(fix.as_slice()).unwrap();
        let ts = fix.timestamp.unwrap();
        assert_eq!(ts.sec() as u64 * 1_000_000_000 + ts.nsec() as u64, stamp);
        assert!(
            close(
                fix.heading.unwrap(),
                std::f64::consts::FRAC_PI_2 - 0.02,
                1e-12
            ),
            "{:?}",
            fix.heading
        );
        let known = i % 4 != 3;
        assert_eq!(fix.position_covariance_type, if known { 2 } else { 0 });
        if known {
            assert!(
                close(fix.position_covariance[0], 0.012 * 0.012, 1e-15)
                    && close(fix.position_covariance[8], 0.025 * 0.025, 1e-15)
            );
        }
        let tf = FrameTransform::decode(tf.as_slice()).unwrap();
        assert_eq!(
            (
                tf.parent_frame_id.as_str(),
                tf.child_frame_id.as_str(),
                tf.translation.unwrap().x
            ),
            ("enu", "base_link", i as f64)
        );
    }
    let first = LocationFix::decode(messages["/vinept/trajectory"][0].2.as_slice()).unwrap();
    assert!(
        close(first.latitude, DATUM.0.lat, 1e-12) && close(first.longitude, DATUM.0.lon, 1e-12),
        "{first:?}"
    );

    // Same result, same bytes.
    let again = tempfile::tempdir().unwrap();
    write_map_outputs(again.path(), &r).unwrap();
    assert_eq!(std::fs::read(again.path().join("map.mcap")).unwrap(), bytes);
}

#[test]
fn a_missing_output_directory_is_an_error_naming_it_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("campaign/out");
    let e = write_map_outputs(&missing, &result())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&missing.join("map.geojson").display().to_string()),
        "{e}"
    );
    let png = missing.join("map.png");
    let e = plot_map(&png, &map_view(&result(), None, "x"))
        .unwrap_err()
        .to_string();
    assert!(e.contains(&png.display().to_string()), "{e}");
    assert!(!missing.exists());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn the_map_figure_is_a_png_of_both_classes_at_the_view_size() {
    let r = result();
    let truth = ground_truth(&r);
    let mut view = map_view(&r, Some(&truth), "vinept map: test row (3 poles, 4 trunks)");
    view.inset = Some(EnuRect {
        x: 4.0..8.5,
        y: 0.6..2.4,
    });
    assert_eq!(view.landmarks.len(), 7);
    let truth_enu = &view.ground_truth.as_ref().unwrap()[2];
    assert!(
        close(truth_enu.xy[0], r.landmarks[2].enu.x + 0.03, 1e-6)
            && close(truth_enu.xy[1], r.landmarks[2].enu.y - 0.025, 1e-6),
        "{truth_enu:?}"
    );

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.png");
    plot_map(&path, &view).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    if let Some(keep) = std::env::var_os("VINEPT_KEEP_OUTPUTS") {
        std::fs::write(Path::new(&keep).join("map.png"), &bytes).unwrap();
    }
    let image = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .unwrap()
        .to_rgb8();
    assert_eq!(image.dimensions(), plot_size(&view).unwrap());
    assert_eq!(image.width(), view.width);
    let count = |colour: [u8; 3]| image.pixels().filter(|p| p.0 == colour).count();
    // Each filled marker is some 50 pixels of exactly its class's colour.
    assert!(
        count(POLE_COLOUR) > 3 * 20 && count(TRUNK_COLOUR) > 4 * 20,
        "poles {} trunks {}",
        count(POLE_COLOUR),
        count(TRUNK_COLOUR)
    );
    let ink = image
        .pixels()
        .filter(|p| p.0.iter().all(|&c| c < 100))
        .count();
    assert!(ink > 2000, "text and axes: {ink} dark pixels");

    plot_map(&path, &view).unwrap();
    assert_eq!(
        std::fs::read(&path).unwrap(),
        bytes,
        "identical view, identical bytes"
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

    // Without ground truth or inset: a single panel, still both colours.
    let plain = map_view(&r, None, "");
    plot_map(&path, &plain).unwrap();
    let image = image::open(&path).unwrap().to_rgb8();
    assert_eq!(image.dimensions(), plot_size(&plain).unwrap());
    assert!(image.height() < plot_size(&view).unwrap().1);
}
