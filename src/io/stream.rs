//! The campaign as the pipeline sees it: time-ordered sensor events (paired RGB-D frames, IMU,
//! GNSS, magnetometer, wheel odometry, camera intrinsics, static transforms) decoded from the topics of the
//! assigned roles, with every colour and depth frame accounted for as used or skipped.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::ControlFlow;

use serde::Serialize;

use super::pairing::{Paired, Pairer, Unpaired};
use super::ros::{Dialect, Message, MessageKind};
use super::sensors::{
    self, CameraIntrinsics, ColorImage, DepthImage, FrameTransform, GnssFix, ImageLimits,
    ImuSample, MagneticSample, WheelSample,
};
use super::validate::{self, Repair};
use super::{Campaign, IoError, Role, Roles};

/// How the stream reads: pairing, and what it refuses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamOptions {
    /// A colour frame pairs with the depth frame nearest in stamp within this.
    pub pair_tolerance_ns: u64,
    /// A header stamp farther than this from its message's log time is refused.
    pub max_stamp_offset_ns: u64,
    pub limits: ImageLimits,
}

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
    Wheel(WheelSample),
    /// The colour camera's intrinsics, each time they change.
    Intrinsics(CameraIntrinsics),
    /// The transforms of one static-transform message.
    StaticTransforms(Vec<FrameTransform>),
    /// A colour frame's header stamp (ns), when the stream reads [`FrameFilter::StampsOnly`].
    ColorStamp(u64),
}

/// Which colour and depth frames the stream decodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FrameFilter<'a> {
    /// Every frame, decoded and paired.
    All,
    /// Only the colour frames' header stamps, each as a [`SensorEvent::ColorStamp`]; no image
    /// decoded, nothing paired, no depth read.
    StampsOnly,
    /// Only the colour frames whose header stamps are in this ascending list, and the depth
    /// frames those pair with. The others are paired by their stamps as ever, never decoded,
    /// and counted in [`StreamTally::not_selected`].
    Selected(&'a [u64]),
}

/// Why a message of a role's topic was not turned into an event.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SkipReason {
    Unpaired(Unpaired),
    /// The payload did not decode as its type, or its image encoding is not supported.
    Undecodable(Role),
    /// It decoded, but holds what no working sensor sends ([`validate`]).
    Invalid(Role),
    /// A depth frame of another size than the colour frame it pairs with: not registered to
    /// the colour camera, so its pixels are not the colour pixels.
    DepthSizeDiffersFromColor,
    /// A colour frame of another size than the camera info's: the intrinsics are not its own.
    ColorSizeDiffersFromCameraInfo,
}

/// What became of every message read.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StreamTally {
    pub color_frames: u64,
    pub depth_frames: u64,
    pub paired_frames: u64,
    /// Pairs left undecoded because their colour stamp was not among [`FrameFilter::Selected`].
    pub not_selected: u64,
    pub events: BTreeMap<String, u64>,
    pub skipped: BTreeMap<String, u64>,
    /// Messages that said again what the last one of their topic said (a driver republishing
    /// its camera info with every frame), by role.
    pub repeated: BTreeMap<String, u64>,
    /// Samples used after a repair ([`Repair`]), by kind.
    pub repaired: BTreeMap<String, u64>,
    /// The first problem of each kind of `skipped` and `repaired`, with topic and log time.
    pub first_problems: BTreeMap<String, String>,
    pub warnings: Vec<String>,
}

fn skip_key(reason: &SkipReason) -> String {
    match reason {
        SkipReason::Unpaired(Unpaired::ColorWithoutDepth) => "color_without_depth".into(),
        SkipReason::Unpaired(Unpaired::DepthWithoutColor) => "depth_without_color".into(),
        SkipReason::Undecodable(role) => format!("undecodable_{}", role.key()),
        SkipReason::Invalid(role) => format!("invalid_{}", role.key()),
        SkipReason::DepthSizeDiffersFromColor => "depth_size_differs_from_color".into(),
        SkipReason::ColorSizeDiffersFromCameraInfo => "color_size_differs_from_camera_info".into(),
    }
}

impl StreamTally {
    fn skip(&mut self, reason: SkipReason, detail: impl FnOnce() -> String) {
        let key = skip_key(&reason);
        Self::count(&mut self.skipped, &mut self.first_problems, key, detail);
    }

    fn repair(&mut self, repair: Repair, role: Role, detail: impl FnOnce() -> String) {
        Self::count(
            &mut self.repaired,
            &mut self.first_problems,
            repair.key(role.key()),
            detail,
        );
    }

    fn count(
        counts: &mut BTreeMap<String, u64>,
        first: &mut BTreeMap<String, String>,
        key: String,
        detail: impl FnOnce() -> String,
    ) {
        let n = counts.entry(key.clone()).or_default();
        *n += 1;
        if *n == 1 {
            first.insert(key, detail());
        }
    }

    /// One line per kind of problem: what was skipped or repaired, how often, the first example.
    pub fn problems(&self) -> Vec<String> {
        problems(&self.skipped, &self.repaired, &self.first_problems, |_| {
            true
        })
    }
}

/// One line per kind of problem whose key `wanted`: the count, what became of them, the first.
pub fn problems(
    skipped: &BTreeMap<String, u64>,
    repaired: &BTreeMap<String, u64>,
    first: &BTreeMap<String, String>,
    wanted: impl Fn(&str) -> bool,
) -> Vec<String> {
    let skipped = skipped.iter().map(|(k, n)| (k, n, "skipped"));
    let repaired = repaired.iter().map(|(k, n)| (k, n, "repaired"));
    skipped
        .chain(repaired)
        .filter(|(k, _, _)| wanted(k))
        .map(|(k, n, what)| {
            format!(
                "{n} {what} ({k}), the first: {}",
                first.get(k.as_str()).map_or("", String::as_str)
            )
        })
        .collect()
}

/// Streams the sensor events of `roles` in log-time order (frames when they are paired).
pub fn sensor_events(
    campaign: &mut Campaign,
    roles: &Roles,
    options: &StreamOptions,
    visit: impl FnMut(SensorEvent) -> ControlFlow<()>,
) -> Result<StreamTally, IoError> {
    sensor_events_of(campaign, roles, options, FrameFilter::All, visit)
}

/// [`sensor_events`] decoding only the image frames `frames` says.
pub fn sensor_events_of(
    campaign: &mut Campaign,
    roles: &Roles,
    options: &StreamOptions,
    frames: FrameFilter<'_>,
    mut visit: impl FnMut(SensorEvent) -> ControlFlow<()>,
) -> Result<StreamTally, IoError> {
    let pair_tolerance_ns = options.pair_tolerance_ns;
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
                SensorEvent::Wheel(_) => "wheel",
                SensorEvent::Intrinsics(_) => "intrinsics",
                SensorEvent::StaticTransforms(_) => "static_transforms",
                SensorEvent::ColorStamp(_) => "color_stamp",
            };
            *tally.events.entry(key.into()).or_default() += 1;
            if visit(event).is_break() {
                return true;
            }
        }
        false
    };

    let report = campaign.read(Some(&topics), |m| {
        let Some(&role) = role_of.get(m.channel.topic.as_str()) else {
            return ControlFlow::Continue(());
        };
        let where_ = || format!("{} at log time {}", m.channel.topic, m.log_time);
        let codec = MessageKind::from_schema(&m.channel.schema).zip(m.channel.encoding.dialect());
        let decoded = match codec {
            Some((kind, dialect)) => kind.decode(m.data, dialect).map_err(|e| e.to_string()),
            None => Err(format!(
                "{} in {:?} encoding is not decodable",
                m.channel.schema, m.channel.encoding
            )),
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
                tally.skip(SkipReason::Undecodable(role), || {
                    format!("{}: {e}", where_())
                });
                return ControlFlow::Continue(());
            }
        };
        let stamp_ok = |stamp: u64| {
            validate::stamp(stamp, m.log_time, options.max_stamp_offset_ns)
                .map_err(Refused::Invalid)
        };
        let mut convert = || -> Result<Option<SensorEvent>, Refused> {
            match (role, &message) {
                (Role::Color, message) => match (frames, image_stamp(message)) {
                    (FrameFilter::StampsOnly, stamp) => Ok(Some(SensorEvent::ColorStamp(stamp))),
                    (FrameFilter::Selected(selected), stamp)
                        if selected.binary_search(&stamp).is_err() =>
                    {
                        stamp_ok(stamp)?;
                        pairer.push_color(stamp, (m.log_time, None), &mut paired);
                        Ok(None)
                    }
                    _ => color_frame(message, &options.limits)
                        .map_err(Refused::Undecodable)
                        .and_then(|c| {
                            stamp_ok(c.stamp)?;
                            pairer.push_color(c.stamp, (m.log_time, Some(c)), &mut paired);
                            Ok(None)
                        }),
                },
                // Selecting, a depth frame is decoded only once it pairs with a selected colour frame.
                (Role::Depth, message) if matches!(frames, FrameFilter::Selected(_)) => {
                    let stamp = image_stamp(message);
                    stamp_ok(stamp)?;
                    let depth = match codec {
                        Some((kind, dialect)) => Depth::Undecoded {
                            kind,
                            dialect,
                            payload: m.data.to_vec(),
                        },
                        None => Depth::Decoded(
                            depth_frame(message, &options.limits).map_err(Refused::Undecodable)?,
                        ),
                    };
                    pairer.push_depth(stamp, (m.log_time, depth), &mut paired);
                    Ok(None)
                }
                (Role::Depth, message) => depth_frame(message, &options.limits)
                    .map_err(Refused::Undecodable)
                    .and_then(|d| {
                        stamp_ok(d.stamp)?;
                        pairer.push_depth(d.stamp, (m.log_time, Depth::Decoded(d)), &mut paired);
                        Ok(None)
                    }),
                (Role::CameraInfo, Message::CameraInfo(info)) => {
                    let intrinsics = CameraIntrinsics::from(info);
                    if last_intrinsics.as_ref() == Some(&intrinsics) {
                        *tally.repeated.entry(role.key().to_string()).or_default() += 1;
                        Ok(None)
                    } else {
                        validate::intrinsics(&intrinsics).map_err(Refused::Invalid)?;
                        last_intrinsics = Some(intrinsics.clone());
                        Ok(Some(SensorEvent::Intrinsics(intrinsics)))
                    }
                }
                (Role::Imu, Message::Imu(imu)) => {
                    let mut sample = ImuSample::from(imu);
                    stamp_ok(sample.stamp)?;
                    if let Some(r) =
                        validate::imu(&mut sample, &validate::raw_quaternion(&imu.orientation))
                            .map_err(Refused::Invalid)?
                    {
                        tally.repair(r, role, || {
                            format!("{}: quaternion {:?}", where_(), imu.orientation)
                        });
                    }
                    Ok(Some(SensorEvent::Imu(sample)))
                }
                (Role::Gnss, Message::NavSatFix(fix)) => {
                    let fix = GnssFix::from(fix);
                    stamp_ok(fix.stamp)?;
                    validate::gnss(&fix).map_err(Refused::Invalid)?;
                    Ok(Some(SensorEvent::Gnss(fix)))
                }
                (Role::Magnetometer, Message::MagneticField(mag)) => {
                    let sample = MagneticSample::from(mag);
                    stamp_ok(sample.stamp)?;
                    validate::magnetic(&sample).map_err(Refused::Invalid)?;
                    Ok(Some(SensorEvent::Magnetic(sample)))
                }
                (Role::WheelOdometry, Message::Odometry(odometry)) => {
                    let sample = WheelSample::from(odometry);
                    stamp_ok(sample.stamp)?;
                    validate::wheel(&sample).map_err(Refused::Invalid)?;
                    Ok(Some(SensorEvent::Wheel(sample)))
                }
                // Static transforms are latched: their stamps say when they were published, not
                // when they hold, so only their values are checked, each transform on its own.
                (Role::StaticTf, Message::Tf(tf)) => {
                    let mut transforms = Vec::new();
                    for raw in &tf.transforms {
                        let t = FrameTransform::from(raw);
                        match validate::transform(
                            &t,
                            &validate::raw_quaternion(&raw.transform.rotation),
                        ) {
                            Ok(repair) => {
                                if let Some(r) = repair {
                                    tally.repair(r, role, || {
                                        format!("{}: {} → {}", where_(), t.parent, t.child)
                                    });
                                }
                                transforms.push(t);
                            }
                            Err(e) => tally
                                .skip(SkipReason::Invalid(role), || format!("{}: {e}", where_())),
                        }
                    }
                    Ok(Some(SensorEvent::StaticTransforms(transforms)))
                }
                // assign_roles only gives a role to a topic of a fitting type.
                _ => Ok(None),
            }
        };
        match convert() {
            Ok(Some(event)) => pending.push(event),
            Ok(None) => {}
            Err(refused) => {
                let (reason, e) = match refused {
                    Refused::Undecodable(e) => (SkipReason::Undecodable(role), e.to_string()),
                    Refused::Invalid(e) => (SkipReason::Invalid(role), e),
                };
                tally.skip(reason, || format!("{}: {e}", where_()));
            }
        }
        collect_pairs(
            &mut paired,
            &mut pending,
            &mut tally,
            options,
            last_intrinsics.as_ref(),
        );
        stopped = emit_all(&mut pending, &mut tally);
        if stopped {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    if !stopped {
        pairer.finish(&mut paired);
        collect_pairs(
            &mut paired,
            &mut pending,
            &mut tally,
            options,
            last_intrinsics.as_ref(),
        );
        emit_all(&mut pending, &mut tally);
    }
    tally.warnings = report.warnings;
    Ok(tally)
}

/// An image message's header stamp (ns).
fn image_stamp(message: &Message<'_>) -> u64 {
    match message {
        Message::CompressedImage(img) => img.header.stamp.nanos(),
        Message::Image(img) => img.header.stamp.nanos(),
        _ => unreachable!("the image roles are only given to image topics"),
    }
}

/// Why a message became no event.
enum Refused {
    Undecodable(sensors::SensorError),
    Invalid(String),
}

/// A colour frame by log time; None when it was not selected (and so not decoded).
type ColorAt = (u64, Option<ColorImage>);
type DepthAt = (u64, Depth);

/// A depth frame decoded on arrival, or (while selecting frames) its payload kept until it pairs.
enum Depth {
    Decoded(DepthImage),
    Undecoded {
        kind: MessageKind,
        dialect: Dialect,
        payload: Vec<u8>,
    },
}

/// Turns the pairer's output into frame events, counting what stayed unpaired, what was not
/// selected and what does not fit the camera's intrinsics (the latest before the frame is used).
fn collect_pairs(
    paired: &mut Vec<Paired<ColorAt, DepthAt>>,
    pending: &mut Vec<SensorEvent>,
    tally: &mut StreamTally,
    options: &StreamOptions,
    intrinsics: Option<&CameraIntrinsics>,
) {
    for p in paired.drain(..) {
        match p {
            Paired::Pair {
                color: (_, None), ..
            } => tally.not_selected += 1,
            Paired::Pair {
                color: (tc, Some(color)),
                depth: (td, depth),
            } => {
                let depth = match depth {
                    Depth::Decoded(d) => d,
                    Depth::Undecoded {
                        kind,
                        dialect,
                        payload,
                    } => {
                        match kind
                            .decode(&payload, dialect)
                            .map_err(|e| e.to_string())
                            .and_then(|m| {
                                depth_frame(&m, &options.limits).map_err(|e| e.to_string())
                            }) {
                            Ok(d) => d,
                            Err(e) => {
                                tally.skip(SkipReason::Undecodable(Role::Depth), || {
                                    format!("depth at log time {td}: {e}")
                                });
                                tally.skip(SkipReason::Unpaired(Unpaired::ColorWithoutDepth), || format!("colour at log time {tc}: its depth frame did not decode"));
                                continue;
                            }
                        }
                    }
                };
                if let Some(size) = intrinsics
                    .map(|k| (k.width, k.height))
                    .filter(|&s| s != color.image.dimensions())
                {
                    tally.skip(SkipReason::ColorSizeDiffersFromCameraInfo, || {
                        format!(
                            "colour frame {:?} at log time {tc} against the camera info's {size:?}",
                            color.image.dimensions()
                        )
                    });
                    continue;
                }
                if color.image.dimensions() != (depth.width, depth.height) {
                    let sizes = (color.image.dimensions(), (depth.width, depth.height));
                    tally.skip(SkipReason::DepthSizeDiffersFromColor, || {
                        format!("colour {:?}, depth {:?} at log time {tc}: record the depth registered to colour (RealSense: align_depth, /camera/aligned_depth_to_color/image_raw)", sizes.0, sizes.1)
                    });
                    continue;
                }
                tally.paired_frames += 1;
                pending.push(SensorEvent::Frame(RgbdFrame {
                    log_time: tc.max(td),
                    color,
                    depth,
                }));
            }
            Paired::Unpaired(u) => tally.skip(SkipReason::Unpaired(u), || {
                format!(
                    "{u:?} (pair tolerance {} ms)",
                    options.pair_tolerance_ns as f64 * 1e-6
                )
            }),
        }
    }
}

/// `assign_roles` gives the image roles only Image and CompressedImage topics.
fn color_frame(
    message: &Message<'_>,
    limits: &ImageLimits,
) -> Result<ColorImage, sensors::SensorError> {
    match message {
        Message::CompressedImage(img) => sensors::color_from_compressed(img, limits),
        Message::Image(img) => sensors::color_from_image(img, limits),
        _ => unreachable!("the colour role is only given to image topics"),
    }
}

fn depth_frame(
    message: &Message<'_>,
    limits: &ImageLimits,
) -> Result<DepthImage, sensors::SensorError> {
    match message {
        Message::CompressedImage(img) => sensors::depth_from_compressed(img, limits),
        Message::Image(img) => sensors::depth_from_image(img, limits),
        _ => unreachable!("the depth role is only given to image topics"),
    }
}
