//! Static transforms (`/tf_static`) as a tree, to find the camera's pose on the rover.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::sensors::FrameTransform;

/// Where the camera extrinsic came from, for the run report.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ExtrinsicSource {
    StaticTf,
    Config,
}

#[derive(Clone, Debug, Default)]
pub struct TransformTree {
    edges: Vec<FrameTransform>,
}

fn isometry(t: &FrameTransform) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(t.translation), t.rotation)
}

impl TransformTree {
    /// Adds transforms; a later one for the same child replaces the earlier.
    pub fn extend(&mut self, transforms: impl IntoIterator<Item = FrameTransform>) {
        for t in transforms {
            self.edges.retain(|e| e.child != t.child);
            self.edges.push(t);
        }
    }

    /// The pose of frame `child` in frame `parent` (maps child coordinates to parent ones),
    /// through any chain of transforms in either direction.
    pub fn lookup(&self, parent: &str, child: &str) -> Option<Isometry3<f64>> {
        let (parent, child) = (
            parent.trim_start_matches('/'),
            child.trim_start_matches('/'),
        );
        // Breadth-first from `parent`, carrying parent_T_frame.
        let mut frontier = vec![(parent.to_string(), Isometry3::identity())];
        let mut seen = vec![parent.to_string()];
        while let Some((frame, pose)) = (!frontier.is_empty()).then(|| frontier.remove(0)) {
            if frame == child {
                return Some(pose);
            }
            for e in &self.edges {
                let next = if e.parent == frame {
                    Some((e.child.clone(), pose * isometry(e)))
                } else if e.child == frame {
                    Some((e.parent.clone(), pose * isometry(e).inverse()))
                } else {
                    None
                };
                if let Some((name, p)) = next.filter(|(n, _)| !seen.contains(n)) {
                    seen.push(name.clone());
                    frontier.push((name, p));
                }
            }
        }
        None
    }
}

/// A sensor's pose in `base_link`: from the static transforms when they reach the sensor's
/// frame, else the configured one (translation, roll–pitch–yaw as `static_transform_publisher`).
pub fn extrinsic(
    tree: &TransformTree,
    base_frame: &str,
    sensor_frame: &str,
    translation: [f64; 3],
    rpy: [f64; 3],
) -> (Isometry3<f64>, ExtrinsicSource) {
    match (!sensor_frame.is_empty())
        .then(|| tree.lookup(base_frame, sensor_frame))
        .flatten()
    {
        Some(pose) => (pose, ExtrinsicSource::StaticTf),
        None => (
            Isometry3::from_parts(
                Translation3::from(Vector3::from(translation)),
                UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
            ),
            ExtrinsicSource::Config,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn tf(parent: &str, child: &str, t: [f64; 3], rpy: [f64; 3]) -> FrameTransform {
        FrameTransform {
            parent: parent.into(),
            child: child.into(),
            translation: Vector3::from(t),
            rotation: UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        }
    }

    #[test]
    fn a_realsense_chain_resolves_to_the_optical_frame() {
        let mut tree = TransformTree::default();
        tree.extend([
            tf(
                "base_link",
                "camera_link",
                [0.35, 0.0, 0.5],
                [0.0, 0.0, 0.0],
            ),
            tf(
                "camera_link",
                "camera_color_frame",
                [0.0, 0.015, 0.0],
                [0.0, 0.0, 0.0],
            ),
            tf(
                "camera_color_frame",
                "camera_color_optical_frame",
                [0.0, 0.0, 0.0],
                [-FRAC_PI_2, 0.0, -FRAC_PI_2],
            ),
            tf("base_link", "gps_link", [-0.25, 0.0, 0.75], [0.0, 0.0, 0.0]),
        ]);
        let (pose, source) = extrinsic(
            &tree,
            "base_link",
            "camera_color_optical_frame",
            [0.0; 3],
            [0.0; 3],
        );
        assert_eq!(source, ExtrinsicSource::StaticTf);
        // Optical z (forward) is base x, optical x (right) is base -y, optical y (down) is base -z.
        let forward = pose.rotation * Vector3::z();
        let right = pose.rotation * Vector3::x();
        let down = pose.rotation * Vector3::y();
        assert!(
            (forward - Vector3::x()).norm() < 1e-12
                && (right + Vector3::y()).norm() < 1e-12
                && (down + Vector3::z()).norm() < 1e-12
        );
        assert!((pose.translation.vector - Vector3::new(0.35, 0.015, 0.5)).norm() < 1e-12);
        // Across the tree, through base_link: the camera seen from the GPS antenna.
        let gps_camera = tree.lookup("gps_link", "camera_link").unwrap();
        assert!((gps_camera.translation.vector - Vector3::new(0.6, 0.0, -0.25)).norm() < 1e-12);
    }

    #[test]
    fn without_the_camera_frame_the_configured_extrinsic_is_used() {
        let (pose, source) = extrinsic(
            &TransformTree::default(),
            "base_link",
            "cam",
            [0.3, 0.0, 0.4],
            [0.0, 0.0, FRAC_PI_2],
        );
        assert_eq!(source, ExtrinsicSource::Config);
        assert!(
            (pose * nalgebra::Point3::new(1.0, 0.0, 0.0) - nalgebra::Point3::new(0.3, 1.0, 0.4))
                .norm()
                < 1e-12
        );
    }
}
