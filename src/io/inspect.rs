//! `vinept inspect`: what a campaign holds and what vinept will make of it, in the manner of
//! `ros2 bag info` / `mcap info`, with the checks that matter to the pipeline.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::ops::ControlFlow;
use std::time::{Duration, UNIX_EPOCH};

use serde::Serialize;

use super::ros::{Message, MessageKind};
use super::{assign_roles, Campaign, IoError, Role};

/// What `inspect` checks against.
#[derive(Clone, Debug)]
pub struct InspectOptions {
    pub overrides: BTreeMap<Role, String>,
    /// Seconds after the start by which a GNSS fix must have arrived.
    pub gnss_fix_within: f64,
    /// IMU rate below which preintegration is too coarse, Hz.
    pub min_imu_rate: f64,
    /// How the pipeline reads the roles' topics: what it would skip is reported too.
    pub stream: super::stream::StreamOptions,
}

#[derive(Clone, Debug, Serialize)]
pub struct TopicReport {
    pub topic: String,
    pub schema: String,
    pub count: u64,
    pub first_ns: Option<u64>,
    pub last_ns: Option<u64>,
    /// Mean rate over the topic's own span, Hz.
    pub rate_hz: Option<f64>,
    /// Largest interval between consecutive messages, s.
    pub max_gap_s: Option<f64>,
    pub role: Option<Role>,
    /// Whether vinept decodes this type (unknown types are listed and skipped).
    pub decoded: bool,
    pub decode_errors: u64,
    /// Header stamps earlier than the previous message's.
    pub stamps_backwards: u64,
    /// Width × height of the first image, for image topics.
    pub image_size: Option<(u32, u32)>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Inspection {
    pub path: String,
    pub format: String,
    pub messages: u64,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub duration_s: f64,
    pub topics: Vec<TopicReport>,
    pub warnings: Vec<String>,
}

#[derive(Default)]
struct Tally {
    count: u64,
    first: Option<u64>,
    last: Option<u64>,
    max_gap: u64,
    last_stamp: u64,
    stamps_backwards: u64,
    decode_errors: u64,
    image_size: Option<(u32, u32)>,
    first_fix: Option<u64>,
}

fn seconds(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// Reads the whole campaign once and reports on it.
pub fn inspect(campaign: &mut Campaign, options: &InspectOptions) -> Result<Inspection, IoError> {
    let topics = campaign.topics();
    let mut warnings = Vec::new();
    let (roles, roles_error) = match assign_roles(&topics, &options.overrides) {
        Ok(r) => (r, None),
        Err(e) => (BTreeMap::new(), Some(e.to_string())),
    };
    warnings.extend(roles_error.clone());
    let mut tallies: HashMap<String, Tally> = HashMap::new();
    let mut first_decode_error: HashMap<String, String> = HashMap::new();
    let report = campaign.read(None, |m| {
        let t = tallies.entry(m.channel.topic.clone()).or_default();
        t.count += 1;
        if let Some(last) = t.last {
            t.max_gap = t.max_gap.max(m.log_time.saturating_sub(last));
        }
        t.first.get_or_insert(m.log_time);
        t.last = Some(m.log_time);
        let (Some(kind), Some(dialect)) = (
            MessageKind::from_schema(&m.channel.schema),
            m.channel.encoding.dialect(),
        ) else {
            return ControlFlow::Continue(());
        };
        match kind.decode(m.data, dialect) {
            Ok(message) => {
                if let Some(h) = message.header() {
                    let stamp = h.stamp.nanos();
                    if stamp < t.last_stamp {
                        t.stamps_backwards += 1;
                    }
                    t.last_stamp = stamp;
                }
                match &message {
                    Message::Image(img) => {
                        t.image_size.get_or_insert((img.width, img.height));
                    }
                    Message::NavSatFix(fix) if fix.status.status >= 0 => {
                        t.first_fix.get_or_insert(m.log_time);
                    }
                    _ => {}
                }
            }
            Err(e) => {
                t.decode_errors += 1;
                first_decode_error
                    .entry(m.channel.topic.clone())
                    .or_insert_with(|| format!("log time {}: {e}", m.log_time));
            }
        }
        ControlFlow::Continue(())
    })?;
    warnings.extend(report.warnings);

    let role_of: HashMap<&str, Role> = roles.iter().map(|(r, t)| (t.as_str(), *r)).collect();
    let start = tallies.values().filter_map(|t| t.first).min();
    let end = tallies.values().filter_map(|t| t.last).max();
    let mut reports = Vec::new();
    for topic in &topics {
        let name = &topic.channel.topic;
        let t = tallies.remove(name).unwrap_or_default();
        let span = t.first.zip(t.last).map(|(a, b)| b - a).filter(|&s| s > 0);
        let decoded = MessageKind::from_schema(&topic.channel.schema).is_some()
            && topic.channel.encoding.dialect().is_some();
        if let Some(e) = first_decode_error.get(name) {
            warnings.push(format!(
                "{name}: {} message(s) could not be decoded, first at {e}",
                t.decode_errors
            ));
        }
        if t.stamps_backwards > 0 {
            warnings.push(format!(
                "{name}: header stamp went backwards {} time(s)",
                t.stamps_backwards
            ));
        }
        let role = role_of.get(name.as_str()).copied();
        let rate = span.map(|s| (t.count - 1) as f64 / seconds(s));
        if role == Some(Role::Imu) {
            if let Some(rate) = rate.filter(|&r| r < options.min_imu_rate) {
                warnings.push(format!(
                    "{name}: IMU at {rate:.1} Hz, below the {:.0} Hz preintegration needs",
                    options.min_imu_rate
                ));
            }
        }
        if role == Some(Role::Gnss) {
            match (t.first_fix, start) {
                (Some(fix), Some(s)) if seconds(fix - s) > options.gnss_fix_within => warnings
                    .push(format!(
                        "{name}: first GNSS fix {:.1} s after the start (more than {:.0} s)",
                        seconds(fix - s),
                        options.gnss_fix_within
                    )),
                (None, _) => warnings.push(format!(
                    "{name}: no GNSS fix in the whole campaign (status is NO_FIX throughout)"
                )),
                _ => {}
            }
        }
        reports.push(TopicReport {
            topic: name.clone(),
            schema: topic.channel.schema.clone(),
            count: t.count,
            first_ns: t.first,
            last_ns: t.last,
            rate_hz: rate,
            max_gap_s: (t.count > 1).then(|| seconds(t.max_gap)),
            role,
            decoded,
            decode_errors: t.decode_errors,
            stamps_backwards: t.stamps_backwards,
            image_size: t.image_size,
        });
    }
    let size_of = |role| {
        roles
            .get(&role)
            .and_then(|name| reports.iter().find(|r| &r.topic == name))
            .and_then(|r| r.image_size)
    };
    if let (Some(c), Some(d)) = (size_of(Role::Color), size_of(Role::Depth)) {
        if c != d {
            warnings.push(format!(
                "depth is {}×{} but colour is {}×{}: depth must be aligned to colour",
                d.0, d.1, c.0, c.1
            ));
        }
    }
    for role in [
        Role::Color,
        Role::Depth,
        Role::CameraInfo,
        Role::Imu,
        Role::Gnss,
    ] {
        if roles_error.is_none() && !roles.contains_key(&role) {
            warnings.push(format!("no {role} topic found"));
        }
    }
    // The roles' topics as the pipeline reads them: every frame, sample and transform it would
    // skip or repair, with a count and the first example.
    if !roles.is_empty() {
        let stream = super::stream::sensor_events(campaign, &roles, &options.stream, |_| {
            ControlFlow::Continue(())
        })?;
        warnings.extend(stream.problems());
    }
    Ok(Inspection {
        path: campaign.path().display().to_string(),
        format: campaign.format().to_string(),
        messages: report.messages,
        start_ns: start,
        end_ns: end,
        duration_s: start.zip(end).map_or(0.0, |(s, e)| seconds(e - s)),
        topics: reports,
        warnings,
    })
}

fn timestamp(ns: Option<u64>) -> String {
    match ns {
        Some(ns) => format!(
            "{} ({}.{:09})",
            humantime::format_rfc3339_nanos(UNIX_EPOCH + Duration::from_nanos(ns)),
            ns / 1_000_000_000,
            ns % 1_000_000_000
        ),
        None => "-".into(),
    }
}

impl fmt::Display for Inspection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "campaign:  {}", self.path)?;
        writeln!(f, "format:    {}", self.format)?;
        writeln!(f, "duration:  {:.3} s", self.duration_s)?;
        writeln!(f, "start:     {}", timestamp(self.start_ns))?;
        writeln!(f, "end:       {}", timestamp(self.end_ns))?;
        writeln!(f, "messages:  {}", self.messages)?;
        writeln!(f)?;
        let width = self
            .topics
            .iter()
            .map(|t| t.topic.len())
            .max()
            .unwrap_or(5)
            .max(5);
        let type_width = self
            .topics
            .iter()
            .map(|t| t.schema.len())
            .max()
            .unwrap_or(4)
            .max(4);
        writeln!(
            f,
            "{:<width$}  {:<type_width$}  {:>7}  {:>9}  {:>9}  role",
            "topic", "type", "count", "rate Hz", "max gap s"
        )?;
        for t in &self.topics {
            let rate = t.rate_hz.map_or("-".into(), |r| format!("{r:.2}"));
            let gap = t.max_gap_s.map_or("-".into(), |g| format!("{g:.3}"));
            let role = match (t.role, t.decoded) {
                (Some(r), _) => r.to_string(),
                (None, true) => "-".into(),
                (None, false) => "(type not read)".into(),
            };
            writeln!(
                f,
                "{:<width$}  {:<type_width$}  {:>7}  {:>9}  {:>9}  {role}",
                t.topic, t.schema, t.count, rate, gap
            )?;
        }
        if !self.warnings.is_empty() {
            writeln!(f, "\nwarnings:")?;
            for w in &self.warnings {
                writeln!(f, "  - {w}")?;
            }
        }
        Ok(())
    }
}
