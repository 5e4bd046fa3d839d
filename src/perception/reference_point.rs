//! Landmark projection (paper §III-C): a mask's depth pixels back-projected through the pinhole
//! model, and one reference point per instance — the base of the trunk or pole, robust to the
//! canopy that hides its upper part: the lowest quarter of the points along the camera's
//! downward y axis, [mean x, mean y, median z]. The plain centroid is the ablation (`rd` off);
//! both are computed for every mask, so that the back-end can choose without a second pass.

use nalgebra::Vector3;

use super::Mask;
use crate::config::ReferencePoint;
use crate::io::sensors::{CameraIntrinsics, DepthImage};
use crate::stats::median;

/// How points are chosen and summarised.
#[derive(Clone, Debug, PartialEq)]
pub struct ProjectionOptions {
    /// z_min, z_max (m): depth outside is rejected.
    pub depth_range: (f64, f64),
    /// N_min: fewer valid points and the mask gives no reference point.
    pub min_points: usize,
    /// Share of the points, lowest first, that make the base.
    pub base_fraction: f64,
}

/// p_i^c both ways, in the camera optical frame, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferencePoints {
    /// [mean x, mean y, median z] of the lowest `base_fraction` of the points (the paper's).
    pub base: Vector3<f64>,
    /// The mean of all the points.
    pub centroid: Vector3<f64>,
}

impl ReferencePoints {
    /// The one `method` names (`[perception] reference_point`).
    pub fn get(&self, method: ReferencePoint) -> Vector3<f64> {
        match method {
            ReferencePoint::Base => self.base,
            ReferencePoint::Centroid => self.centroid,
        }
    }
}

/// Why a mask gave no reference point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoReference {
    /// Fewer valid depth points than N_min (the count).
    TooFewPoints(usize),
}

/// The camera-frame points of the mask's pixels with a valid depth (pinhole, no distortion: the
/// depth is aligned to a rectified colour image).
pub fn back_project(
    mask: &Mask,
    depth: &DepthImage,
    k: &CameraIntrinsics,
    range: (f64, f64),
) -> Vec<Vector3<f64>> {
    mask.pixels()
        .filter(|&(u, v)| u < depth.width && v < depth.height)
        .filter_map(|(u, v)| {
            let z = depth.at(u, v) as f64;
            (z.is_finite() && z >= range.0 && z <= range.1).then(|| {
                Vector3::new(
                    (u as f64 - k.cx) * z / k.fx,
                    (v as f64 - k.cy) * z / k.fy,
                    z,
                )
            })
        })
        .collect()
}

/// p_i^c of the paper for one mask, as the base and as the centroid.
pub fn reference_points(
    points: &[Vector3<f64>],
    options: &ProjectionOptions,
) -> Result<ReferencePoints, NoReference> {
    if points.len() < options.min_points {
        return Err(NoReference::TooFewPoints(points.len()));
    }
    let n = points.len() as f64;
    // Largest y first: the camera's y axis points down, so these are the lowest points.
    let mut lowest: Vec<&Vector3<f64>> = points.iter().collect();
    lowest.sort_by(|a, b| b.y.total_cmp(&a.y));
    let keep = ((n * options.base_fraction).ceil() as usize).clamp(1, points.len());
    let base = &lowest[..keep];
    let m = keep as f64;
    let mut z: Vec<f64> = base.iter().map(|p| p.z).collect();
    Ok(ReferencePoints {
        base: Vector3::new(
            base.iter().map(|p| p.x).sum::<f64>() / m,
            base.iter().map(|p| p.y).sum::<f64>() / m,
            median(&mut z),
        ),
        centroid: points.iter().sum::<Vector3<f64>>() / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPTIONS: ProjectionOptions = ProjectionOptions {
        depth_range: (0.3, 8.0),
        min_points: 3,
        base_fraction: 0.25,
    };

    #[test]
    fn the_base_is_the_lowest_quarter_mean_xy_median_z() {
        // Eight points up a pole: y from 0.7 (lowest) to 0.0, z 2.0 … 2.7, x alternating.
        let points: Vec<Vector3<f64>> = (0..8)
            .map(|k| {
                Vector3::new(
                    if k % 2 == 0 { 0.1 } else { 0.2 },
                    0.7 - 0.1 * k as f64,
                    2.0 + 0.1 * k as f64,
                )
            })
            .collect();
        // The lowest quarter: k = 0, 1 (y 0.7, 0.6): x̄ = 0.15, ȳ = 0.65, median z of {2.0, 2.1} = 2.05.
        let r = reference_points(&points, &OPTIONS).unwrap();
        assert!(
            (r.base - Vector3::new(0.15, 0.65, 2.05)).norm() < 1e-12,
            "{r:?}"
        );
        // The centroid: x̄ 0.15, ȳ 0.35, z̄ 2.35.
        assert!(
            (r.centroid - Vector3::new(0.15, 0.35, 2.35)).norm() < 1e-12,
            "{r:?}"
        );
        assert_eq!(
            (r.get(ReferencePoint::Base), r.get(ReferencePoint::Centroid)),
            (r.base, r.centroid)
        );
        // A ninth point makes the quarter ⌈9/4⌉ = 3 points: k = 0, 1 and the new lowest.
        let mut nine = points.clone();
        nine.push(Vector3::new(0.0, 0.8, 1.9));
        let p = reference_points(&nine, &OPTIONS).unwrap().base;
        assert!((p - Vector3::new(0.1, 0.7, 2.0)).norm() < 1e-12, "{p}");
        assert_eq!(
            reference_points(&points[..2], &OPTIONS),
            Err(NoReference::TooFewPoints(2))
        );
    }

    #[test]
    fn masked_pixels_back_project_through_the_pinhole_and_bad_depth_is_dropped() {
        let k = CameraIntrinsics {
            width: 4,
            height: 2,
            fx: 100.0,
            fy: 200.0,
            cx: 1.5,
            cy: 0.5,
            distortion_model: "plumb_bob".into(),
            distortion: vec![0.0; 5],
            frame_id: String::new(),
        };
        // Depth row 0: 2 m, NaN, 9 m (beyond z_max), 0.1 m (too near); row 1: 1 m everywhere.
        let depth = DepthImage {
            stamp: 0,
            width: 4,
            height: 2,
            meters: vec![2.0, f32::NAN, 9.0, 0.1, 1.0, 1.0, 1.0, 1.0],
        };
        let mask = Mask {
            x0: 0,
            y0: 0,
            width: 4,
            height: 2,
            data: vec![true, true, true, true, false, false, false, true],
        };
        let points = back_project(&mask, &depth, &k, (0.3, 8.0));
        // (0, 0) at 2 m: x = (0 − 1.5)·2/100 = −0.03, y = (0 − 0.5)·2/200 = −0.005; (3, 1) at 1 m.
        assert_eq!(points.len(), 2);
        assert!((points[0] - Vector3::new(-0.03, -0.005, 2.0)).norm() < 1e-12);
        assert!((points[1] - Vector3::new(0.015, 0.0025, 1.0)).norm() < 1e-12);
    }
}
