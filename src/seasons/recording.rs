//! A campaign's recording looked at again, along the sight lines to places its map lacks
//! ([`super::sightline`]): the camera's pose at each colour frame from the campaign's own
//! trajectory (`trajectory.tum` of its map), its mount from the recording's static transforms
//! (else the configuration's) as the map run corrected it ([`CameraEstimate`]), and only the
//! frames with a place in view decoded.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::sightline::{in_view, sight, SightParams, Sightings};
use crate::config::Config;
use crate::io::sensors::CameraIntrinsics;
use crate::io::stream::{sensor_events_of, FrameFilter, SensorEvent};
use crate::io::transforms::{extrinsic, ExtrinsicSource, TransformTree};
use crate::io::tum::{pose_at, TumPose};
use crate::io::{assign_roles, Campaign, Role};
use crate::pipeline::{camera_topics, PipelineError};

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    #[error("{path}: no camera info on {topic}: the depth cannot be projected")]
    NoIntrinsics { path: PathBuf, topic: String },
    #[error("{path}: none of its {frames} colour frames ({first:.3}–{last:.3} s) falls within the trajectory's {start:.3}–{end:.3} s: it is not the recording of that map's campaign")]
    NoOverlap {
        path: PathBuf,
        frames: usize,
        first: f64,
        last: f64,
        start: f64,
        end: f64,
    },
}

/// What a map run estimated of its camera (its run report's `mapping.calibration`), each at its
/// nominal value where the run did not estimate it: the map's points were placed through these,
/// so its trajectory sees them through these too (a degree of the mount is 6 cm at 3.5 m).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CameraEstimate {
    /// How late the colour frames' stamps are, s.
    pub time_offset: f64,
    /// The rotation vector taking the nominal mount to the true one, in base_link, rad.
    pub mount_rotation: [f64; 3],
    /// Where the optical centre lies from the nominal one, in base_link, m.
    pub mount_translation: [f64; 3],
    /// The reported depth over the true one.
    pub depth_scale: f64,
}

impl Default for CameraEstimate {
    fn default() -> Self {
        CameraEstimate {
            time_offset: 0.0,
            mount_rotation: [0.0; 3],
            mount_translation: [0.0; 3],
            depth_scale: 1.0,
        }
    }
}

impl CameraEstimate {
    /// The mount `nominal` (base_link → optical frame) as estimated.
    fn mount(&self, nominal: &Isometry3<f64>) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(nominal.translation.vector + Vector3::from(self.mount_translation)),
            UnitQuaternion::from_scaled_axis(Vector3::from(self.mount_rotation)) * nominal.rotation,
        )
    }
}

/// What looking along the sight lines found.
#[derive(Clone, Debug, PartialEq)]
pub struct Looked {
    /// Per place, in the order given.
    pub sightings: Vec<Sightings>,
    /// Colour frames in the recording, and those decoded (a place in view, inside the
    /// trajectory's time span).
    pub frames: u64,
    pub frames_looked_at: u64,
    /// Where the camera's mount came from.
    pub mount: ExtrinsicSource,
}

/// Looks at `places` (map points, in the frame of `trajectory`: base_link's poses, s) in the
/// depth frames of `recording`, through the camera as its map run estimated it: a colour frame
/// stamped t shows the scene at t − its time offset (the camera's latency).
pub fn look_along(
    config: &Config,
    recording: &Path,
    overrides: &BTreeMap<Role, String>,
    trajectory: &[TumPose],
    camera_estimate: &CameraEstimate,
    places: &[Vector3<f64>],
    params: &SightParams,
) -> Result<Looked, RecordingError> {
    let camera = camera_topics(config, recording, overrides)?;
    let open = || Campaign::open_with(recording, &config.input.read_limits());
    let options = config.input.stream();

    // First the stamps, the intrinsics and the mount, no image decoded.
    let mut campaign = open().map_err(PipelineError::from)?;
    let all_roles =
        assign_roles(&campaign.topics(), overrides).map_err(|source| PipelineError::Roles {
            path: recording.to_path_buf(),
            source,
        })?;
    let mut header_roles = camera.roles.clone();
    header_roles.remove(&Role::Depth);
    if let Some(topic) = all_roles.get(&Role::StaticTf) {
        header_roles.insert(Role::StaticTf, topic.clone());
    }
    let (mut stamps, mut intrinsics, mut tree) = (Vec::new(), None, TransformTree::default());
    sensor_events_of(
        &mut campaign,
        &header_roles,
        &options,
        FrameFilter::StampsOnly,
        |event| {
            match event {
                SensorEvent::ColorStamp(t) => stamps.push(t),
                SensorEvent::Intrinsics(k) => {
                    intrinsics.get_or_insert(k);
                }
                SensorEvent::StaticTransforms(t) => tree.extend(t),
                _ => {}
            }
            ControlFlow::Continue(())
        },
    )
    .map_err(PipelineError::from)?;
    let k: CameraIntrinsics = intrinsics.ok_or_else(|| RecordingError::NoIntrinsics {
        path: recording.to_path_buf(),
        topic: camera.roles[&Role::CameraInfo].clone(),
    })?;
    let (nominal, source) = extrinsic(
        &tree,
        &config.input.base_frame,
        &k.frame_id,
        config.input.camera_translation,
        config.input.camera_rotation_rpy,
    );
    let mount = camera_estimate.mount(&nominal);
    let camera_at = |stamp: u64| {
        pose_at(
            trajectory,
            stamp as f64 * 1e-9 - camera_estimate.time_offset,
        )
        .map(|(p, q)| Isometry3::from_parts(Translation3::from(p), q) * mount)
    };
    stamps.sort_unstable();
    stamps.dedup();
    if !places.is_empty() && !stamps.iter().any(|&t| camera_at(t).is_some()) {
        let span = |a: Option<f64>, b: Option<f64>| (a.unwrap_or(0.0), b.unwrap_or(0.0));
        let (first, last) = span(
            stamps.first().map(|&t| t as f64 * 1e-9),
            stamps.last().map(|&t| t as f64 * 1e-9),
        );
        let (start, end) = span(
            trajectory.first().map(|p| p.time),
            trajectory.last().map(|p| p.time),
        );
        return Err(RecordingError::NoOverlap {
            path: recording.to_path_buf(),
            frames: stamps.len(),
            first,
            last,
            start,
            end,
        });
    }
    let selected: Vec<u64> = stamps
        .iter()
        .copied()
        .filter(|&t| {
            camera_at(t).is_some_and(|c| places.iter().any(|p| in_view(p, &c, &k, params)))
        })
        .collect();

    // Then the depth of the frames with a place in view; none, and the recording is not read
    // again.
    let mut sightings = vec![Sightings::default(); places.len()];
    if !selected.is_empty() {
        sensor_events_of(
            &mut open().map_err(PipelineError::from)?,
            &camera.roles,
            &options,
            FrameFilter::Selected(&selected),
            |event| {
                if let SensorEvent::Frame(frame) = event {
                    if let Some(c) = camera_at(frame.color.stamp) {
                        for (place, seen) in places.iter().zip(sightings.iter_mut()) {
                            if in_view(place, &c, &k, params) {
                                seen.add(sight(
                                    place,
                                    &frame.depth,
                                    camera_estimate.depth_scale,
                                    &c,
                                    &k,
                                    params,
                                ));
                            }
                        }
                    }
                }
                ControlFlow::Continue(())
            },
        )
        .map_err(PipelineError::from)?;
    }
    Ok(Looked {
        sightings,
        frames: stamps.len() as u64,
        frames_looked_at: selected.len() as u64,
        mount: source,
    })
}
