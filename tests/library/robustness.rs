//! Property tests: arbitrary bytes into every decoder, and damaged copies of every fixture into
//! the campaign readers. Whatever the input, the answer is a value or an error, never a panic.

use std::ops::ControlFlow;
use std::path::Path;

use proptest::prelude::*;
use vinept::io::ros::{Dialect, MessageKind};
use vinept::io::Campaign;

const KINDS: [MessageKind; 9] = [
    MessageKind::Image,
    MessageKind::CompressedImage,
    MessageKind::CameraInfo,
    MessageKind::Imu,
    MessageKind::NavSatFix,
    MessageKind::MagneticField,
    MessageKind::Tf,
    MessageKind::Odometry,
    MessageKind::PoseStamped,
];

/// `PROPTEST_CASES` scales a longer fuzzing run; CI uses the defaults here.
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(3000)))]

    #[test]
    fn decoders_never_panic(kind in 0usize..KINDS.len(), cdr in any::<bool>(), mut bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        // A valid encapsulation header half the time, so decoding gets past it.
        if cdr && bytes.len() >= 4 && bytes[0] % 2 == 0 {
            bytes[..4].copy_from_slice(&[0, 1, 0, 0]);
        }
        let dialect = if cdr { Dialect::Cdr } else { Dialect::Ros1 };
        let _ = KINDS[kind].decode(&bytes, dialect);
    }
}

fn read_everything(path: &Path) {
    if let Ok(mut campaign) = Campaign::open(path) {
        let topics = campaign.topics();
        let _ = campaign.read(None, |m| {
            if let (Some(kind), Some(dialect)) = (
                MessageKind::from_schema(&m.channel.schema),
                m.channel.encoding.dialect(),
            ) {
                let _ = kind.decode(m.data, dialect);
            }
            ControlFlow::Continue(())
        });
        // And as the pipeline reads it: images decoded, every sample validated, frames paired.
        if let Ok(roles) = vinept::io::assign_roles(&topics, &Default::default()) {
            let _ = vinept::io::stream::sensor_events(
                &mut campaign,
                &roles,
                &vinept::config::Config::default().input.stream(),
                |_| ControlFlow::Continue(()),
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(400)))]

    #[test]
    fn damaged_recordings_never_panic(
        which in 0usize..8,
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in proptest::option::of(any::<prop::sample::Index>()),
    ) {
        let name = ["campaign.mcap", "uncompressed.mcap", "campaign.bag", "rosbag2_sqlite/rosbag2_sqlite.db3", "hostile/base.mcap", "hostile/png_bomb.mcap", "campaign_bz2.bag", "campaign_lz4.bag"][which];
        let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name);
        let mut bytes = std::fs::read(source).unwrap();
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] ^= value | 1;
        }
        if let Some(cut) = cut {
            bytes.truncate(cut.index(bytes.len()));
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(Path::new(name).file_name().unwrap());
        std::fs::write(&path, &bytes).unwrap();
        read_everything(&path);
    }
}
