//! The campaign as the pipeline sees it: time-ordered sensor events (paired RGB-D frames, IMU,
//! GNSS, magnetometer, camera intrinsics, static transforms) decoded from the topics of the
//! assigned roles, with every colour and depth frame accounted for as used or skipped.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::ControlFlow;

use serde::Serialize;

use super::pairing::{Paired, Pairer, Unpaired};
use super::ros::{Message, MessageKind};
use super::sensors::{self, CameraIntrinsics, ColorImage, DepthImage, FrameTransform, GnssFix, ImuSample, MagneticSample};
use super::{Campaign, IoError, Role, Roles};

/// A colour frame with the depth frame paired to it.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdFrame {
    /// Receive time of the later of the two, ns.
    pub log_time: u64,
    pub color: ColorImage,
    pub depth: DepthImage,
}

#[derive(Clone, Debug, PartialEq)]
pub enum SensorEvent {
    Frame(RgbdFrame),
    Imu(ImuSample),
    Gnss(GnssFix),
    Magnetic(MagneticSample),
    /// The colour camera's intrinsics, each time they change.
    Intrinsics(CameraIntrinsics),
    /// The transforms of one static-transform message.
    StaticTransforms(Vec<FrameTransform>),
}

/// Why a message of a role's topic was not turned into an event.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SkipReason {
    Unpaired(Unpaired),
    /// The payload did not decode as its type, or its image encoding is not supported.
    Undecodable(Role),
}

/// What became of every message read.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StreamTally {
    pub color_frames: u64,
    pub depth_frames: u64,
    pub paired_frames: u64,
    pub events: BTreeMap<String, u64>,
    pub skipped: BTreeMap<String, u64>,
    /// The first problem of each kind, with topic and log time, for the run report.
    pub first_problems: Vec<String>,
    pub warnings: Vec<String>,
}

fn skip_key(reason: &SkipReason) -> String {
    match reason {
        SkipReason::Unpaired(Unpaired::ColorWithoutDepth) => "color_without_depth".into(),
        SkipReason::Unpaired(Unpaired::DepthWithoutColor) => "depth_without_color".into(),
        SkipReason::Undecodable(role) => format!("undecodable_{}", role.key()),
    }
}

impl StreamTally {
    fn skip(&mut self, reason: SkipReason, detail: impl FnOnce() -> String) {
        let key = skip_key(&reason);
        let n = self.skipped.entry(key).or_default();
        *n += 1;
        if *n == 1 {
            self.first_problems.push(detail());
        }
    }
}

/// Streams the sensor events of `roles` in log-time order (frames when they are paired).
pub fn sensor_events(campaign: &mut Campaign, roles: &Roles, pair_tolerance_ns: u64, mut visit: impl FnMut(SensorEvent) -> ControlFlow<()>) -> Result<StreamTally, IoError> {
    let role_of: BTreeMap<&str, Role> = roles.iter().map(|(r, t)| (t.as_str(), *r)).collect();
    let topics: BTreeSet<String> = roles.values().cloned().collect();
    let mut tally = StreamTally::default();
    // A colour frame waits at most a second for its depth.
    let mut pairer: Pairer<ColorAt, DepthAt> = Pairer::new(pair_tolerance_ns, 1_000_000_000);
    let mut paired = Vec::new();
    let mut last_intrinsics: Option<CameraIntrinsics> = None;
    let mut stopped = false;
    let mut pending: Vec<SensorEvent> = Vec::new();
    let mut emit_all = |pending: &mut Vec<SensorEvent>, tally: &mut StreamTally| -> bool {
        for event in pending.drain(..) {
            let key = match &event {
                SensorEvent::Frame(_) => "frame",
                SensorEvent::Imu(_) => "imu",
                SensorEvent::Gnss(_) => "gnss",
                SensorEvent::Magnetic(_) => "magnetic",
                SensorEvent::Intrinsics(_) => "intrinsics",
                SensorEvent::StaticTransforms(_) => "static_transforms",
            };
            *tally.events.entry(key.into()).or_default() += 1;
            if visit(event).is_break() {
                return true;
            }
        }
        false
    };

    let report = campaign.read(Some(&topics), |m| {
        let Some(&role) = role_of.get(m.channel.topic.as_str()) else { return ControlFlow::Continue(()) };
        let where_ = || format!("{} at log time {}", m.channel.topic, m.log_time);
        let decoded = match (MessageKind::from_schema(&m.channel.schema), m.channel.encoding.dialect()) {
            (Some(kind), Some(dialect)) => kind.decode(m.data, dialect).map_err(|e| e.to_string()),
            _ => Err(format!("{} in {:?} encoding is not decodable", m.channel.schema, m.channel.encoding)),
        };
        if role == Role::Color {
            tally.color_frames += 1;
        }
        if role == Role::Depth {
            tally.depth_frames += 1;
        }
        let message = match decoded {
            Ok(message) => message,
            Err(e) => {
                tally.skip(SkipReason::Undecodable(role), || format!("{}: {e}", where_()));
                return ControlFlow::Continue(());
            }
        };
        let converted: Result<Option<SensorEvent>, sensors::SensorError> = match (role, &message) {
            (Role::Color, message) => color_frame(message).map(|c| {
                pairer.push_color(c.stamp, (m.log_time, c), &mut paired);
                None
            }),
            (Role::Depth, message) => depth_frame(message).map(|d| {
                pairer.push_depth(d.stamp, (m.log_time, d), &mut paired);
                None
            }),
            (Role::CameraInfo, Message::CameraInfo(info)) => {
                let intrinsics = CameraIntrinsics::from(info);
                if last_intrinsics.as_ref() == Some(&intrinsics) {
                    Ok(None)
                } else {
                    last_intrinsics = Some(intrinsics.clone());
                    Ok(Some(SensorEvent::Intrinsics(intrinsics)))
                }
            }
            (Role::Imu, Message::Imu(imu)) => Ok(Some(SensorEvent::Imu(imu.into()))),
            (Role::Gnss, Message::NavSatFix(fix)) => Ok(Some(SensorEvent::Gnss(fix.into()))),
            (Role::Magnetometer, Message::MagneticField(mag)) => Ok(Some(SensorEvent::Magnetic(mag.into()))),
            (Role::StaticTf, Message::Tf(tf)) => Ok(Some(SensorEvent::StaticTransforms(tf.transforms.iter().map(FrameTransform::from).collect()))),
            // assign_roles only gives a role to a topic of a fitting type.
            _ => Ok(None),
        };
        match converted {
            Ok(Some(event)) => pending.push(event),
            Ok(None) => {}
            Err(e) => tally.skip(SkipReason::Undecodable(role), || format!("{}: {e}", where_())),
        }
        collect_pairs(&mut paired, &mut pending, &mut tally, pair_tolerance_ns);
        stopped = emit_all(&mut pending, &mut tally);
        if stopped {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    if !stopped {
        pairer.finish(&mut paired);
        collect_pairs(&mut paired, &mut pending, &mut tally, pair_tolerance_ns);
        emit_all(&mut pending, &mut tally);
    }
    tally.warnings = report.warnings;
    Ok(tally)
}

type ColorAt = (u64, ColorImage);
type DepthAt = (u64, DepthImage);

/// Turns the pairer's output into frame events, counting what stayed unpaired.
fn collect_pairs(paired: &mut Vec<Paired<ColorAt, DepthAt>>, pending: &mut Vec<SensorEvent>, tally: &mut StreamTally, tolerance_ns: u64) {
    for p in paired.drain(..) {
        match p {
            Paired::Pair { color: (tc, color), depth: (td, depth) } => {
                tally.paired_frames += 1;
                pending.push(SensorEvent::Frame(RgbdFrame { log_time: tc.max(td), color, depth }));
            }
            Paired::Unpaired(u) => tally.skip(SkipReason::Unpaired(u), || format!("{u:?} (pair tolerance {} ms)", tolerance_ns as f64 * 1e-6)),
        }
    }
}

/// `assign_roles` gives the image roles only Image and CompressedImage topics.
fn color_frame(message: &Message<'_>) -> Result<ColorImage, sensors::SensorError> {
    match message {
        Message::CompressedImage(img) => sensors::color_from_compressed(img),
        Message::Image(img) => sensors::color_from_image(img),
        _ => unreachable!("the colour role is only given to image topics"),
    }
}

fn depth_frame(message: &Message<'_>) -> Result<DepthImage, sensors::SensorError> {
    match message {
        Message::CompressedImage(img) => sensors::depth_from_compressed(img),
        Message::Image(img) => sensors::depth_from_image(img),
        _ => unreachable!("the depth role is only given to image topics"),
    }
}
