//! The campaign readers against fixtures written by other tools (Python `rosbags`, `mcap` and
//! `mcap-ros2-support`; see scripts/make_fixtures.py): every decoded field must equal the value
//! the script wrote, recorded in tests/fixtures/expected.json.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use serde_json::Value;
use vinept::io::ros::MessageKind;
use vinept::io::{Campaign, Format};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

struct Decoded {
    topic: String,
    schema: String,
    log_time: u64,
    message: Value,
}

fn expected() -> Vec<Value> {
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    serde_json::from_str::<Vec<Value>>(&text).unwrap()
}

fn decode_all(path: &Path) -> (Vec<Decoded>, Vec<String>) {
    let mut campaign = Campaign::open(path).unwrap_or_else(|e| panic!("{e}"));
    let mut out = Vec::new();
    let report = campaign
        .read(None, |m| {
            let kind = MessageKind::from_schema(&m.channel.schema)
                .unwrap_or_else(|| panic!("unknown schema {}", m.channel.schema));
            let dialect = m.channel.encoding.dialect().expect("a ROS encoding");
            let message = kind
                .decode(m.data, dialect)
                .unwrap_or_else(|e| panic!("{} at {}: {e}", m.channel.topic, m.log_time));
            out.push(Decoded {
                topic: m.channel.topic.clone(),
                schema: m.channel.schema.clone(),
                log_time: m.log_time,
                message: serde_json::to_value(&message).unwrap(),
            });
            ControlFlow::Continue(())
        })
        .unwrap();
    assert_eq!(report.messages as usize, out.len());
    (out, report.warnings)
}

/// JSON equality where numbers compare as f64 (Python writes `0` where Rust writes `0.0`).
fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => x.as_f64() == y.as_f64(),
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same(p, q))
        }
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
        }
        _ => a == b,
    }
}

fn assert_matches_expected(decoded: &[Decoded], label: &str) {
    let expected = expected();
    assert_eq!(decoded.len(), expected.len(), "{label}: message count");
    for (d, e) in decoded.iter().zip(&expected) {
        assert_eq!(d.topic, e["topic"].as_str().unwrap(), "{label}");
        assert_eq!(
            d.log_time,
            e["log_time"].as_u64().unwrap(),
            "{label}: {}",
            d.topic
        );
        let kind = MessageKind::from_schema(e["type"].as_str().unwrap()).unwrap();
        assert_eq!(
            MessageKind::from_schema(&d.schema),
            Some(kind),
            "{label}: {} schema {}",
            d.topic,
            d.schema
        );
        assert!(
            same(&d.message, &e["message"]),
            "{label}: {} at {}\n decoded  {}\n expected {}",
            d.topic,
            d.log_time,
            d.message,
            e["message"]
        );
    }
    assert!(
        decoded.windows(2).all(|w| w[0].log_time <= w[1].log_time),
        "{label}: not in log-time order"
    );
}

#[test]
fn standalone_mcap_from_mcap_ros2_support() {
    let (decoded, warnings) = decode_all(&fixture("campaign.mcap"));
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_matches_expected(&decoded, "campaign.mcap");
}

#[test]
fn rosbag2_sqlite3_from_rosbags() {
    let path = fixture("rosbag2_sqlite");
    assert_eq!(
        Campaign::open(&path).unwrap().format(),
        &Format::Rosbag2 {
            storage: "sqlite3".into(),
            files: 1
        }
    );
    let (decoded, warnings) = decode_all(&path);
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_matches_expected(&decoded, "rosbag2 sqlite3");
}

#[test]
fn rosbag2_mcap_storage_from_rosbags() {
    let (decoded, warnings) = decode_all(&fixture("rosbag2_mcap"));
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_matches_expected(&decoded, "rosbag2 mcap");
}

#[test]
fn split_rosbag2_reads_as_one_stream() {
    let path = fixture("rosbag2_split");
    assert_eq!(
        Campaign::open(&path).unwrap().format(),
        &Format::Rosbag2 {
            storage: "sqlite3".into(),
            files: 2
        }
    );
    let (decoded, warnings) = decode_all(&path);
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_matches_expected(&decoded, "split rosbag2");
}

#[test]
fn ros1_bags_from_rosbags_uncompressed_bz2_and_lz4() {
    for name in ["campaign.bag", "campaign_bz2.bag", "campaign_lz4.bag"] {
        let path = fixture(name);
        assert_eq!(Campaign::open(&path).unwrap().format(), &Format::Ros1);
        let (decoded, warnings) = decode_all(&path);
        assert!(warnings.is_empty(), "{name}: {warnings:?}");
        assert_matches_expected(&decoded, name);
    }
}

#[test]
fn a_ros1_bag_cut_short_is_scanned_and_keeps_its_prefix() {
    let dir = tempfile::tempdir().unwrap();
    let source = fixture("campaign_lz4.bag");
    let len = std::fs::metadata(&source).unwrap().len() as usize;
    let expected = expected();
    // The fixture's four chunks end before 45 % of the file; its index section (connections
    // with their definitions, then chunk infos) is the last half: a cut there loses no message.
    for (at, all_kept) in [(len * 3 / 8, false), (len / 2, false), (len - 100, true)] {
        let path = truncated(&source, at, dir.path());
        let mut campaign = Campaign::open(&path).unwrap_or_else(|e| panic!("cut at {at}: {e}"));
        // Without the index the counts are unknown, not zero.
        assert!(
            campaign.topics().iter().all(|t| t.message_count.is_none()),
            "cut at {at}"
        );
        let mut kept = Vec::new();
        let report = campaign
            .read(None, |m| {
                kept.push((m.channel.topic.clone(), m.log_time));
                ControlFlow::Continue(())
            })
            .unwrap();
        assert!(
            report.warnings[0].contains("scanning the file from the start"),
            "cut at {at}: {:?}",
            report.warnings
        );
        assert_eq!(
            report
                .warnings
                .iter()
                .any(|w| w.contains("stopped at byte")),
            !all_kept,
            "cut at {at}: {:?}",
            report.warnings
        );
        assert!(
            !kept.is_empty() && (kept.len() == expected.len()) == all_kept,
            "cut at {at}: kept {} of {}",
            kept.len(),
            expected.len()
        );
        for (got, e) in kept.iter().zip(&expected) {
            assert_eq!(
                (got.0.as_str(), got.1),
                (
                    e["topic"].as_str().unwrap(),
                    e["log_time"].as_u64().unwrap()
                ),
                "cut at {at}"
            );
        }
    }
}

#[test]
fn big_endian_cdr_decodes_like_little_endian() {
    let (decoded, _) = decode_all(&fixture("big_endian.mcap"));
    let imu = expected()
        .into_iter()
        .find(|e| e["type"] == "sensor_msgs/msg/Imu")
        .unwrap();
    assert_eq!(decoded.len(), 1);
    assert!(
        same(&decoded[0].message, &imu["message"]),
        "{}",
        decoded[0].message
    );
}

#[test]
fn topics_are_listed_with_types_and_counts() {
    let expected = expected();
    for name in [
        "campaign.mcap",
        "rosbag2_sqlite",
        "rosbag2_split",
        "campaign.bag",
        "campaign_lz4.bag",
    ] {
        let campaign = Campaign::open(&fixture(name)).unwrap();
        let topics = campaign.topics();
        for t in &topics {
            let n = expected
                .iter()
                .filter(|e| e["topic"] == t.channel.topic.as_str())
                .count() as u64;
            assert_eq!(t.message_count, Some(n), "{name}: {}", t.channel.topic);
            assert!(
                MessageKind::from_schema(&t.channel.schema).is_some(),
                "{name}: {}",
                t.channel.schema
            );
        }
        let mut names: Vec<&str> = topics.iter().map(|t| t.channel.topic.as_str()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 10, "{name}: {names:?}");
    }
}

#[test]
fn topic_filter_keeps_only_the_asked_topics_in_order() {
    let wanted: std::collections::BTreeSet<String> =
        ["/imu/data".to_string(), "/fix".to_string()].into();
    for name in ["campaign.mcap", "rosbag2_sqlite", "campaign.bag"] {
        let mut campaign = Campaign::open(&fixture(name)).unwrap();
        let mut seen = Vec::new();
        campaign
            .read(Some(&wanted), |m| {
                seen.push((m.channel.topic.clone(), m.log_time));
                ControlFlow::Continue(())
            })
            .unwrap();
        let expected: Vec<(String, u64)> = expected()
            .iter()
            .filter(|e| wanted.contains(e["topic"].as_str().unwrap()))
            .map(|e| {
                (
                    e["topic"].as_str().unwrap().to_string(),
                    e["log_time"].as_u64().unwrap(),
                )
            })
            .collect();
        assert_eq!(seen, expected, "{name}");
    }
}

/// Cuts a file at `at` bytes into a temporary copy.
fn truncated(path: &Path, at: usize, dir: &Path) -> PathBuf {
    let bytes = std::fs::read(path).unwrap();
    let out = dir.join(format!(
        "cut_{at}_{}",
        path.file_name().unwrap().to_string_lossy()
    ));
    std::fs::write(&out, &bytes[..at.min(bytes.len())]).unwrap();
    out
}

#[test]
fn truncated_mcap_keeps_a_prefix_and_warns_with_the_offset() {
    let dir = tempfile::tempdir().unwrap();
    let source = fixture("campaign.mcap");
    let len = std::fs::metadata(&source).unwrap().len() as usize;
    let expected = expected();
    let mut kept_some = false;
    for at in [
        0,
        5,
        8,
        20,
        200,
        len / 4,
        len / 2,
        3 * len / 4,
        len - 30,
        len - 1,
    ] {
        let path = truncated(&source, at, dir.path());
        let mut campaign = match Campaign::open(&path) {
            Ok(c) => c,
            Err(e) => {
                assert!(
                    e.to_string().contains(path.to_str().unwrap()),
                    "cut at {at}: {e}"
                );
                continue;
            }
        };
        let mut topics = Vec::new();
        let report = campaign
            .read(None, |m| {
                topics.push((m.channel.topic.clone(), m.log_time));
                ControlFlow::Continue(())
            })
            .unwrap_or_else(|e| panic!("cut at {at}: {e}"));
        // A cut in the summary section loses no message; one in the data section names where
        // the scan stopped.
        assert!(!report.warnings.is_empty(), "cut at {at}: no warning");
        if topics.len() < expected.len() {
            assert!(
                report
                    .warnings
                    .iter()
                    .any(|w| w.contains("stopped at byte")),
                "cut at {at}: {:?}",
                report.warnings
            );
        }
        kept_some |= !topics.is_empty();
        // File order is log-time order in this recording: what is kept is a prefix.
        for (got, e) in topics.iter().zip(&expected) {
            assert_eq!(got.0, e["topic"].as_str().unwrap(), "cut at {at}");
        }
    }
    assert!(kept_some, "no cut kept any message");
}

#[test]
fn truncated_sqlite_and_ros1_bags_fail_or_keep_a_prefix_without_panicking() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["rosbag2_sqlite/rosbag2_sqlite.db3", "campaign.bag"] {
        let source = fixture(name);
        let len = std::fs::metadata(&source).unwrap().len() as usize;
        for at in [0, 10, 100, len / 3, len / 2, len - 100, len - 1] {
            let path = truncated(&source, at, dir.path());
            match Campaign::open(&path) {
                Err(e) => assert!(
                    e.to_string().contains(path.to_str().unwrap()),
                    "{name} cut at {at}: {e}"
                ),
                Ok(mut c) => {
                    let result = c.read(None, |_| ControlFlow::Continue(()));
                    if let Err(e) = result {
                        assert!(
                            e.to_string().contains(path.to_str().unwrap()),
                            "{name} cut at {at}: {e}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn bad_paths_are_named_in_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.mcap");
    // The path in the message, the OS's reason as its source (stated once along the chain).
    let e = Campaign::open(&missing).err().unwrap();
    let cause = std::error::Error::source(&e)
        .map(|s| s.to_string())
        .unwrap_or_default();
    assert!(
        e.to_string().contains("nope.mcap") && cause.contains("No such file"),
        "{e}: {cause}"
    );

    let e = Campaign::open(dir.path()).err().unwrap().to_string();
    assert!(e.contains("without metadata.yaml"), "{e}");

    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "hello").unwrap();
    let e = Campaign::open(&text).err().unwrap().to_string();
    assert!(
        e.contains("notes.txt") && e.contains("not a campaign"),
        "{e}"
    );
}

#[test]
fn decoding_a_payload_too_short_for_its_type_is_an_error() {
    let mut campaign = Campaign::open(&fixture("campaign.mcap")).unwrap();
    let mut checked = 0;
    campaign
        .read(None, |m| {
            let kind = MessageKind::from_schema(&m.channel.schema).unwrap();
            let err = kind
                .decode(
                    &m.data[..m.data.len() / 2],
                    m.channel.encoding.dialect().unwrap(),
                )
                .unwrap_err();
            assert!(
                err.message.contains("too short") || err.message.contains("exceeds"),
                "{}: {err}",
                m.channel.topic
            );
            checked += 1;
            ControlFlow::Continue(())
        })
        .unwrap();
    assert_eq!(checked, expected().len());
}

#[test]
fn a_flipped_byte_in_a_compressed_chunk_is_an_error_never_other_messages() {
    // The fixture's chunks are zstd with CRCs of their decompressed records (mcap-ros2-support).
    let original = std::fs::read(fixture("campaign.mcap")).unwrap();
    let raw = |bytes: &[u8]| -> Result<Vec<(String, u64, Vec<u8>)>, String> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("flipped.mcap");
        std::fs::write(&path, bytes).unwrap();
        let mut campaign = Campaign::open(&path).map_err(|e| e.to_string())?;
        let mut out = Vec::new();
        campaign
            .read(None, |m| {
                out.push((m.channel.topic.clone(), m.log_time, m.data.to_vec()));
                ControlFlow::Continue(())
            })
            .map_err(|e| e.to_string())?;
        Ok(out)
    };
    let clean = raw(&original).unwrap();
    let (mut errors, mut crc) = (0, 0);
    // Every byte of the first chunks (the header record ends at byte 70).
    for at in 70..3000 {
        let mut bytes = original.clone();
        bytes[at] ^= 0x10;
        match raw(&bytes) {
            Err(e) => {
                errors += 1;
                crc += usize::from(e.contains("CRC mismatch"));
            }
            // A byte the messages do not depend on (padding, an index's time bound) may flip
            // without an error; the messages must then be those of the intact file.
            Ok(messages) => assert!(
                messages == clean,
                "byte {at} flipped: other messages, no error"
            ),
        }
    }
    println!("{errors} of 2930 flipped bytes are errors, {crc} of them by the chunk CRC");
    assert!(crc > 0, "no flip was caught by the CRC");
}

#[test]
fn uncompressed_mcap_decodes_and_a_flipped_byte_fails_its_chunk_crc() {
    let (decoded, _) = decode_all(&fixture("uncompressed.mcap"));
    assert_matches_expected(&decoded, "uncompressed.mcap");

    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(fixture("uncompressed.mcap")).unwrap();
    // The first chunk record starts at byte 70 (after the header record); its data at 119.
    assert_eq!(bytes[70], 0x06, "chunk opcode");
    bytes[300] ^= 0x40;
    let path = dir.path().join("flipped.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let mut campaign = Campaign::open(&path).unwrap();
    let err = campaign
        .read(None, |_| ControlFlow::Continue(()))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("flipped.mcap") && err.contains("chunk at byte 70: CRC mismatch"),
        "{err}"
    );
}

fn events(
    name: &str,
    tolerance_ns: u64,
) -> (
    Vec<vinept::io::stream::SensorEvent>,
    vinept::io::stream::StreamTally,
) {
    events_of(name, tolerance_ns, vinept::io::stream::FrameFilter::All)
}

fn events_of(
    name: &str,
    tolerance_ns: u64,
    frames: vinept::io::stream::FrameFilter<'_>,
) -> (
    Vec<vinept::io::stream::SensorEvent>,
    vinept::io::stream::StreamTally,
) {
    let mut campaign = Campaign::open(&fixture(name)).unwrap();
    let roles = vinept::io::assign_roles(&campaign.topics(), &Default::default()).unwrap();
    let mut out = Vec::new();
    let options = vinept::io::stream::StreamOptions {
        pair_tolerance_ns: tolerance_ns,
        ..vinept::config::Config::default().input.stream()
    };
    let tally =
        vinept::io::stream::sensor_events_of(&mut campaign, &roles, &options, frames, |e| {
            out.push(e);
            ControlFlow::Continue(())
        })
        .unwrap();
    (out, tally)
}

#[test]
fn frames_not_selected_are_paired_by_stamp_and_never_decoded() {
    use vinept::io::stream::{FrameFilter, RgbdFrame, SensorEvent};
    let frames = |events: Vec<SensorEvent>| {
        events
            .into_iter()
            .filter_map(|e| {
                if let SensorEvent::Frame(f) = e {
                    Some(f)
                } else {
                    None
                }
            })
            .collect::<Vec<RgbdFrame>>()
    };
    for name in ["campaign.mcap", "campaign.bag", "rosbag2_sqlite"] {
        // The colour stamps alone: the header stamps of expected.json's colour messages, no frame.
        let (read, _) = events_of(name, 20_000_000, FrameFilter::StampsOnly);
        let stamps: Vec<u64> = read
            .iter()
            .filter_map(|e| {
                if let SensorEvent::ColorStamp(t) = e {
                    Some(*t)
                } else {
                    None
                }
            })
            .collect();
        let want: Vec<u64> = expected()
            .iter()
            .filter(|e| e["topic"] == "/camera/color/image_raw")
            .map(|e| {
                let stamp = &e["message"]["header"]["stamp"];
                stamp["sec"].as_u64().unwrap() * 1_000_000_000 + stamp["nanosec"].as_u64().unwrap()
            })
            .collect();
        assert_eq!(stamps, want, "{name}");
        assert!(
            !read.iter().any(|e| matches!(e, SensorEvent::Frame(_))),
            "{name}"
        );
        // The second frame alone: the very frame every-frame reading gives, the others counted.
        let (selected, tally) = events_of(name, 20_000_000, FrameFilter::Selected(&stamps[1..2]));
        let (all, _) = events(name, 20_000_000);
        let (one, every) = (frames(selected), frames(all));
        assert_eq!(one.len(), 1, "{name}");
        let bits = |f: &RgbdFrame| {
            f.depth
                .meters
                .iter()
                .map(|m| m.to_bits())
                .collect::<Vec<u32>>()
        };
        assert_eq!(
            (
                one[0].color.stamp,
                one[0].color.image.as_raw(),
                bits(&one[0])
            ),
            (
                every[1].color.stamp,
                every[1].color.image.as_raw(),
                bits(&every[1])
            ),
            "{name}"
        );
        assert_eq!(
            (
                tally.color_frames,
                tally.depth_frames,
                tally.paired_frames,
                tally.not_selected
            ),
            (3, 3, 1, 2),
            "{name}"
        );
        assert!(tally.skipped.is_empty(), "{name}: {:?}", tally.skipped);
    }
    // Colour frames in an encoding vinept cannot decode: every one refused when read, none
    // when none is selected (they are never decoded).
    let (_, tally) = events("hostile/color_yuv422.mcap", 20_000_000);
    assert_eq!(
        (
            tally.skipped.get("undecodable_color").copied(),
            tally.not_selected
        ),
        (Some(15), 0)
    );
    let (_, tally) = events_of(
        "hostile/color_yuv422.mcap",
        20_000_000,
        FrameFilter::Selected(&[]),
    );
    assert_eq!(
        (tally.skipped.len(), tally.paired_frames, tally.not_selected),
        (0, 0, 15),
        "{:?}",
        tally.skipped
    );
}

#[test]
fn sensor_stream_pairs_rgbd_frames_and_accounts_for_every_frame() {
    use vinept::io::sensors::FixStatus;
    use vinept::io::stream::SensorEvent;
    let expected = expected();
    for name in ["campaign.mcap", "campaign.bag", "rosbag2_sqlite"] {
        let (events, tally) = events(name, 20_000_000);
        let count = |k: &str| tally.events.get(k).copied().unwrap_or(0);
        assert_eq!(
            (
                count("frame"),
                count("imu"),
                count("gnss"),
                count("magnetic")
            ),
            (3, 5, 4, 1),
            "{name}: {tally:?}"
        );
        assert_eq!(
            (count("intrinsics"), count("static_transforms")),
            (1, 1),
            "{name}"
        );
        assert_eq!(
            (tally.color_frames, tally.depth_frames, tally.paired_frames),
            (3, 3, 3)
        );
        assert!(tally.skipped.is_empty(), "{name}: {:?}", tally.skipped);
        let frames: Vec<_> = events
            .iter()
            .filter_map(|e| {
                if let SensorEvent::Frame(f) = e {
                    Some(f)
                } else {
                    None
                }
            })
            .collect();
        let colour_msgs: Vec<&Value> = expected
            .iter()
            .filter(|e| e["topic"] == "/camera/color/image_raw")
            .collect();
        for (f, e) in frames.iter().zip(&colour_msgs) {
            let data = e["message"]["data"].as_array().unwrap();
            let step = e["message"]["step"].as_u64().unwrap() as usize;
            for (x, y) in [(0, 0), (3, 0), (1, 2), (3, 2)] {
                let px = f.color.image.get_pixel(x, y).0;
                let at = y as usize * step + 3 * x as usize;
                let want: Vec<u8> = (0..3)
                    .map(|c| data[at + c].as_u64().unwrap() as u8)
                    .collect();
                assert_eq!(px.to_vec(), want, "{name}: pixel {x},{y}");
            }
            assert_eq!(f.depth.at(0, 0), 0.5);
            assert!(f.depth.at(2, 0).is_nan(), "0 mm is no measurement");
            assert_eq!(f.depth.at(3, 0), 65.535);
            assert_eq!(f.depth.stamp - f.color.stamp, 3_000_000);
        }
        let statuses: Vec<FixStatus> = events
            .iter()
            .filter_map(|e| {
                if let SensorEvent::Gnss(g) = e {
                    Some(g.status)
                } else {
                    None
                }
            })
            .collect();
        assert_eq!(
            statuses,
            vec![
                FixStatus::NoFix,
                FixStatus::Fix,
                FixStatus::Sbas,
                FixStatus::Gbas
            ]
        );
        let imu = events
            .iter()
            .find_map(|e| {
                if let SensorEvent::Imu(i) = e {
                    Some(i)
                } else {
                    None
                }
            })
            .unwrap();
        assert!(
            imu.orientation.is_none() && imu.orientation_covariance.is_none(),
            "covariance[0] = -1: orientation not provided"
        );
        assert_eq!(imu.linear_acceleration.z, 9.8125);
        let intrinsics = events
            .iter()
            .find_map(|e| {
                if let SensorEvent::Intrinsics(i) = e {
                    Some(i)
                } else {
                    None
                }
            })
            .unwrap();
        assert_eq!(
            (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy),
            (615.5, 615.75, 320.25, 240.5)
        );
        let tf = events
            .iter()
            .find_map(|e| {
                if let SensorEvent::StaticTransforms(t) = e {
                    Some(t)
                } else {
                    None
                }
            })
            .unwrap();
        assert_eq!(
            (
                tf[0].parent.as_str(),
                tf[0].child.as_str(),
                tf[0].translation.z
            ),
            ("base_link", "camera_link", 0.5)
        );
    }
}

#[test]
fn frames_beyond_the_pair_tolerance_are_counted_not_dropped() {
    // Depth is stamped 3 ms after colour: a 1 ms tolerance pairs nothing.
    let (events, tally) = events("campaign.mcap", 1_000_000);
    assert_eq!(tally.paired_frames, 0);
    assert_eq!(tally.skipped.get("color_without_depth"), Some(&3));
    assert_eq!(tally.skipped.get("depth_without_color"), Some(&3));
    assert!(!events
        .iter()
        .any(|e| matches!(e, vinept::io::stream::SensorEvent::Frame(_))));
}

/// Re-writes every fixture message with vinept's CampaignWriter. `VINEPT_KEEP_REWRITTEN=FILE`
/// keeps the result, for `scripts/check_written_mcap.py` (the `mcap-ros2-support` decoder reading
/// it through vinept's ros2msg schemas).
#[test]
fn campaign_writer_round_trips_every_message_type() {
    use vinept::io::ros::Message;
    use vinept::io::writer::CampaignWriter;
    let dir = tempfile::tempdir().unwrap();
    let out = std::env::var_os("VINEPT_KEEP_REWRITTEN")
        .map(PathBuf::from)
        .unwrap_or_else(|| dir.path().join("rewritten.mcap"));
    let mut writer = CampaignWriter::create(&out).unwrap();
    let mut source = Campaign::open(&fixture("rosbag2_sqlite")).unwrap();
    source
        .read(None, |m| {
            let kind = MessageKind::from_schema(&m.channel.schema).unwrap();
            let topic = &m.channel.topic;
            match kind.decode(m.data, vinept::io::ros::Dialect::Cdr).unwrap() {
                Message::Image(x) => writer.write(topic, kind, m.log_time, &x),
                Message::CameraInfo(x) => writer.write(topic, kind, m.log_time, &x),
                Message::Imu(x) => writer.write(topic, kind, m.log_time, &x),
                Message::NavSatFix(x) => writer.write(topic, kind, m.log_time, &x),
                Message::MagneticField(x) => writer.write(topic, kind, m.log_time, &x),
                Message::Tf(x) => writer.write(topic, kind, m.log_time, &x),
                Message::Odometry(x) => writer.write(topic, kind, m.log_time, &x),
                // vinept reads these but has no reason to write them.
                Message::PoseStamped(_) | Message::CompressedImage(_) => Ok(()),
            }
            .unwrap();
            ControlFlow::Continue(())
        })
        .unwrap();
    writer.finish().unwrap();
    let (decoded, warnings) = decode_all(&out);
    assert!(warnings.is_empty());
    let written: Vec<Value> = expected()
        .into_iter()
        .filter(|e| e["topic"] != "/pose")
        .collect();
    assert_eq!(decoded.len(), written.len());
    for (d, e) in decoded.iter().zip(&written) {
        assert!(same(&d.message, &e["message"]), "{}", d.topic);
    }
}

#[test]
fn rosbag2_rows_on_an_undeclared_topic_id_are_counted_not_dropped_silently() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    for f in std::fs::read_dir(fixture("rosbag2_sqlite")).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, bag.join(f.file_name().unwrap())).unwrap();
    }
    let db = bag.join("rosbag2_sqlite.db3");
    let connection = rusqlite::Connection::open(&db).unwrap();
    for k in 0..3 {
        connection
            .execute(
                "INSERT INTO messages (topic_id, timestamp, data) VALUES (?1, ?2, ?3)",
                rusqlite::params![999, 1_700_000_000_000_000_000i64 + k, vec![0u8; 8]],
            )
            .unwrap();
    }
    drop(connection);
    let mut campaign = Campaign::open(&bag).unwrap();
    let report = campaign.read(None, |_| ControlFlow::Continue(())).unwrap();
    assert_eq!(report.messages as usize, expected().len());
    assert!(
        report.warnings.iter().any(|w| w.contains(
            "3 messages on topic ids [999] that the topics table does not declare, skipped"
        )),
        "{:?}",
        report.warnings
    );
}

#[test]
fn a_chunk_claiming_more_than_max_chunk_bytes_is_damage_not_an_allocation() {
    // The fixture's chunks decompress to about 4 kB: a 1 kB limit refuses every one of them.
    let mut campaign = Campaign::open_with(
        Path::new(&fixture("campaign.mcap")),
        &vinept::io::ReadLimits {
            max_chunk_bytes: 1024,
        },
    )
    .unwrap();
    let report = campaign.read(None, |_| ControlFlow::Continue(())).unwrap();
    assert_eq!(report.messages, 0);
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.contains("more than input.max_chunk_bytes (1024)")),
        "{:?}",
        report.warnings
    );
    let (decoded, _) = decode_all(Path::new(&fixture("campaign.mcap")));
    assert_eq!(
        decoded.len(),
        expected().len(),
        "the default limit reads them all"
    );
}
