//! Frames by motion: which RGB-D frames the perception stage runs on. At 30 Hz a rover moving
//! at walking speed advances 2–3 cm a frame, so consecutive frames see the same trunks from
//! nearly the same place; a frame is perceived when the camera has moved or turned enough since
//! the last perceived one, or when too long has passed (a floor on the rate, so that the tracker
//! keeps its ids). The motion comes from the sensors the pipeline reads before any image: the
//! GNSS fixes (interpolated in time) for the distance, the integrated gyroscope for the angle.
//! Both are rough (a fix's noise, the gyroscope's bias over a fraction of a second), which only
//! errs towards perceiving a frame more.

use std::collections::BTreeMap;

use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

use crate::config::{FrameSelection, Frames};
use crate::geo::{Datum, Geodetic};
use crate::io::sensors::{FixStatus, GnssFix, ImuSample};

/// The thresholds of [`select_frames`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SelectionOptions {
    /// A frame once the GNSS antenna moved this far (m) since the last perceived frame…
    pub min_distance: f64,
    /// …or the camera turned this much (rad)…
    pub min_angle: f64,
    /// …or this long (s) passed.
    pub max_interval: f64,
}

impl SelectionOptions {
    /// The thresholds of the configuration's motion selection; None when it perceives every frame.
    pub fn of(frames: &Frames) -> Option<SelectionOptions> {
        (frames.selection == FrameSelection::Motion).then(|| SelectionOptions {
            min_distance: frames.min_distance,
            min_angle: frames.min_angle.to_radians(),
            max_interval: frames.max_interval,
        })
    }
}

/// Why a frame was perceived.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    First,
    Moved,
    Turned,
    Interval,
}

/// The frames chosen, by colour stamp, with a count per trigger.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Selection {
    /// Colour stamps (ns) of the frames to perceive, ascending.
    #[serde(skip)]
    pub stamps: Vec<u64>,
    /// Colour frames considered (distinct stamps).
    pub considered: u64,
    pub perceived: u64,
    pub by_trigger: BTreeMap<Trigger, u64>,
}

/// The camera's motion over time from the fixes and the gyroscope.
struct Motion {
    /// (stamp, ENU position of the antenna) of each usable fix, by stamp.
    positions: Vec<(u64, Vector3<f64>)>,
    /// (stamp, orientation integrated from the gyroscope since the first sample), by stamp.
    attitudes: Vec<(u64, UnitQuaternion<f64>)>,
}

impl Motion {
    fn new(imu: &[ImuSample], gnss: &[GnssFix]) -> Motion {
        let mut fixes: Vec<&GnssFix> = gnss
            .iter()
            .filter(|f| f.status != FixStatus::NoFix)
            .collect();
        fixes.sort_by_key(|f| f.stamp);
        let geodetic = |f: &GnssFix| Geodetic {
            lat: f.latitude,
            lon: f.longitude,
            alt: f.altitude,
        };
        let positions = match fixes.first() {
            Some(first) => {
                let datum = Datum(geodetic(first));
                fixes
                    .iter()
                    .map(|f| (f.stamp, datum.to_enu(&geodetic(f))))
                    .collect()
            }
            None => Vec::new(),
        };
        let mut samples: Vec<&ImuSample> = imu.iter().collect();
        samples.sort_by_key(|s| s.stamp);
        let mut attitudes = Vec::with_capacity(samples.len());
        let mut q = UnitQuaternion::identity();
        for (i, s) in samples.iter().enumerate() {
            if i > 0 {
                let dt = (s.stamp - samples[i - 1].stamp) as f64 * 1e-9;
                q *= UnitQuaternion::from_scaled_axis(samples[i - 1].angular_velocity * dt);
            }
            attitudes.push((s.stamp, q));
        }
        Motion {
            positions,
            attitudes,
        }
    }

    /// The antenna's position at `t`, linear between the fixes around it (held beyond them).
    fn position(&self, t: u64) -> Option<Vector3<f64>> {
        let i = self.positions.partition_point(|(s, _)| *s <= t);
        match (
            i.checked_sub(1).map(|j| self.positions[j]),
            self.positions.get(i),
        ) {
            (Some((ta, a)), Some(&(tb, b))) => {
                Some(a + (b - a) * ((t - ta) as f64 / (tb - ta) as f64))
            }
            (Some((_, a)), None) => Some(a),
            (None, Some(&(_, b))) => Some(b),
            (None, None) => None,
        }
    }

    /// The integrated attitude at the last gyroscope sample at or before `t`.
    fn attitude(&self, t: u64) -> Option<UnitQuaternion<f64>> {
        let i = self.attitudes.partition_point(|(s, _)| *s <= t);
        self.attitudes.get(i.saturating_sub(1)).map(|(_, q)| *q)
    }
}

/// The colour frames to perceive among `color_stamps` (ns, in any order): the first, then each
/// one at which the motion since the last perceived frame reaches a threshold of `options`.
pub fn select_frames(
    color_stamps: &[u64],
    imu: &[ImuSample],
    gnss: &[GnssFix],
    options: &SelectionOptions,
) -> Selection {
    let motion = Motion::new(imu, gnss);
    let mut stamps: Vec<u64> = color_stamps.to_vec();
    stamps.sort_unstable();
    stamps.dedup();
    let mut selection = Selection {
        considered: stamps.len() as u64,
        ..Default::default()
    };
    let mut last: Option<u64> = None;
    for t in stamps {
        let trigger = match last {
            None => Some(Trigger::First),
            Some(l) => {
                let moved = motion
                    .position(l)
                    .zip(motion.position(t))
                    .map_or(0.0, |(a, b)| (b - a).norm());
                let turned = motion
                    .attitude(l)
                    .zip(motion.attitude(t))
                    .map_or(0.0, |(a, b)| a.angle_to(&b));
                if moved >= options.min_distance {
                    Some(Trigger::Moved)
                } else if turned >= options.min_angle {
                    Some(Trigger::Turned)
                } else if (t - l) as f64 * 1e-9 >= options.max_interval {
                    Some(Trigger::Interval)
                } else {
                    None
                }
            }
        };
        if let Some(trigger) = trigger {
            *selection.by_trigger.entry(trigger).or_default() += 1;
            selection.stamps.push(t);
            last = Some(t);
        }
    }
    selection.perceived = selection.stamps.len() as u64;
    selection
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn imu(stamp: u64, yaw_rate: f64) -> ImuSample {
        ImuSample {
            stamp,
            orientation: None,
            orientation_covariance: None,
            angular_velocity: Vector3::new(0.0, 0.0, yaw_rate),
            angular_velocity_covariance: None,
            linear_acceleration: Vector3::new(0.0, 0.0, 9.81),
            linear_acceleration_covariance: None,
            frame_id: "imu".into(),
        }
    }

    /// A fix `east` metres east of (45°, 10°): one degree of longitude there is 78 846.8 m
    /// (WGS84: π a cos φ / (180 √(1 − e² sin² φ))).
    fn fix(stamp: u64, east: f64) -> GnssFix {
        GnssFix {
            stamp,
            status: FixStatus::Gbas,
            latitude: 45.0,
            longitude: 10.0 + east / 78_846.8,
            altitude: 100.0,
            covariance: None,
            covariance_type: crate::io::sensors::CovarianceType::Unknown,
            frame_id: "gps".into(),
        }
    }

    fn options() -> SelectionOptions {
        SelectionOptions {
            min_distance: 0.1,
            min_angle: 3f64.to_radians(),
            max_interval: 0.5,
        }
    }

    #[test]
    fn a_rover_at_one_metre_a_second_is_perceived_every_tenth_of_a_metre() {
        // 30 Hz frames over 2 s at 1 m/s, fixes at 5 Hz, no turning: a frame once 0.1 m is
        // passed, i.e. every 100 ms: frames 0, 3, 6, … (frame 3 is 0.1 m on, to rounding, so the
        // step is 3 or 4 frames); 2 s / 0.1 s = 20 steps, so 18–21 frames perceived.
        let frames: Vec<u64> = (0..60).map(|i| i * S / 30).collect();
        let fixes: Vec<GnssFix> = (0..=10).map(|i| fix(i * S / 5, 0.2 * i as f64)).collect();
        let gyro: Vec<ImuSample> = (0..=200).map(|i| imu(i * S / 100, 0.0)).collect();
        let s = select_frames(&frames, &gyro, &fixes, &options());
        assert!((16..=21).contains(&s.perceived), "{s:?}");
        assert_eq!(s.by_trigger.get(&Trigger::First), Some(&1));
        assert_eq!(
            s.by_trigger.get(&Trigger::Moved).copied().unwrap_or(0),
            s.perceived - 1
        );
        for w in s.stamps.windows(2) {
            let metres = (w[1] - w[0]) as f64 * 1e-9;
            assert!(
                (0.099..0.14).contains(&metres),
                "{metres} m between perceived frames"
            );
        }
    }

    #[test]
    fn a_rover_turning_on_the_spot_is_perceived_by_angle_and_a_still_one_by_the_rate_floor() {
        // 1 s turning at 30°/s (3° every 0.1 s), then 1 s still: 10 frames by angle in the
        // first second, 2 by the 0.5 s floor in the second.
        let frames: Vec<u64> = (0..60).map(|i| i * S / 30).collect();
        let fixes: Vec<GnssFix> = (0..=10).map(|i| fix(i * S / 5, 0.0)).collect();
        let gyro: Vec<ImuSample> = (0..=200)
            .map(|i| imu(i * S / 100, if i < 100 { 30f64.to_radians() } else { 0.0 }))
            .collect();
        let s = select_frames(&frames, &gyro, &fixes, &options());
        let turned = s.by_trigger.get(&Trigger::Turned).copied().unwrap_or(0);
        let interval = s.by_trigger.get(&Trigger::Interval).copied().unwrap_or(0);
        assert!((8..=10).contains(&turned), "{s:?}");
        assert!((1..=3).contains(&interval), "{s:?}");
        assert_eq!(s.considered, 60);
    }

    #[test]
    fn without_motion_sensors_only_the_rate_floor_selects() {
        let frames: Vec<u64> = (0..31).map(|i| i * S / 30).collect();
        let s = select_frames(&frames, &[], &[], &options());
        // Frames 0, 15 and 30: 0.5 s apart.
        assert_eq!(s.stamps, vec![0, 15 * S / 30, 30 * S / 30]);
    }
}
