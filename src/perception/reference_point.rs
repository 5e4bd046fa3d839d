//! Landmark projection (paper §III-C): a mask's depth pixels back-projected through the pinhole
//! model, and one reference point per instance — the base of the trunk or pole, robust to the
//! canopy that hides its upper part: the lowest quarter of the points along the camera's
//! downward y axis, [mean x, mean y, median z]. The plain centroid is the ablation (`rd` off);
//! both are computed for every mask, so that the back-end can choose without a second pass.
//!
//! Beyond the paper, the base is also no taller than `base_height`. The survey places a post at
//! the ground, and a leaning one (an end post's anchor lean is 20–30°) is off that by h·tan(lean)
//! at height h: a quarter of a 2 m post is 0.25 m high, 12 cm off at 25°. And where the image's
//! top edge cuts a post, the length in view grows with range, so a quarter of it would ride
//! higher the farther the camera is.
//!
//! Beyond the paper, both are moved from the surface to the axis (`surface_to_axis`): the depth
//! pixels lie on the face of the trunk or post turned to the camera, the survey on its axis, a
//! radius (3–6 cm) behind, and a rover that sees a row from one side would carry that bias into
//! every landmark of the row.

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
    /// Share of the points, lowest first, that make the base…
    pub base_fraction: f64,
    /// …and no higher than this (m, along the camera's y) above its lowest points.
    pub base_height: f64,
    /// Move both points from the visible surface to the cylinder's axis.
    pub surface_to_axis: bool,
}

/// No trunk or post is thicker than this: a wider mask took in the background or a wall, and is
/// not moved (it is not a cylinder).
const MAX_AXIS_RADIUS: f64 = 0.15;

/// The base's height is measured from the point this share of the way up from the lowest, so
/// that a stray pixel below the rest (the ground behind the mask's edge) does not set it.
const BASE_ANCHOR_SHARE: f64 = 0.02;

/// A mask fewer pixels wide does not resolve its radius (a pixel either way is a sixth of it or
/// more), and is not moved.
const MIN_RESOLVED_WIDTH_PX: f64 = 6.0;

/// p_i^c both ways, in the camera optical frame, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferencePoints {
    /// [mean x, mean y, median z] of the lowest `base_fraction` of the points (the paper's), of
    /// those only the ones within `base_height` of the lowest.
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

/// p_i^c of the paper for one mask, as the base and as the centroid, through a camera of focal
/// length `fx` (px).
pub fn reference_points(
    points: &[Vector3<f64>],
    options: &ProjectionOptions,
    fx: f64,
) -> Result<ReferencePoints, NoReference> {
    if points.len() < options.min_points {
        return Err(NoReference::TooFewPoints(points.len()));
    }
    let n = points.len() as f64;
    // Largest y first: the camera's y axis points down, so these are the lowest points.
    let mut lowest: Vec<&Vector3<f64>> = points.iter().collect();
    lowest.sort_by(|a, b| b.y.total_cmp(&a.y));
    let anchor = lowest[((n * BASE_ANCHOR_SHARE) as usize).min(points.len() - 1)].y;
    let within = lowest.partition_point(|p| p.y >= anchor - options.base_height);
    let keep = ((n * options.base_fraction).ceil() as usize)
        .min(within)
        .clamp(1, points.len());
    let base = &lowest[..keep];
    let m = keep as f64;
    let mut z: Vec<f64> = base.iter().map(|p| p.z).collect();
    let depth = median(&mut z);
    let surface = ReferencePoints {
        base: Vector3::new(
            base.iter().map(|p| p.x).sum::<f64>() / m,
            base.iter().map(|p| p.y).sum::<f64>() / m,
            depth,
        ),
        centroid: points.iter().sum::<Vector3<f64>>() / n,
    };
    let axis = options
        .surface_to_axis
        .then(|| radius(base, depth, fx))
        .flatten();
    Ok(axis.map_or(surface, |r| surface.moved_to_axis(r)))
}

/// The cylinder's radius from the base's spread across the line of sight: the pixels cover its
/// width evenly, so their offset across it is uniform on [−r, r], whose median absolute deviation
/// is r / 2. The median keeps the edge pixels that took the background's depth out of it. None
/// where the mask is no trunk or post, or too narrow to tell at the base's median `depth`.
fn radius(base: &[&Vector3<f64>], depth: f64, fx: f64) -> Option<f64> {
    let sight = base
        .iter()
        .map(|p| Vector3::new(p.x, 0.0, p.z))
        .sum::<Vector3<f64>>()
        .normalize();
    let mut across: Vec<f64> = base.iter().map(|p| p.x * sight.z - p.z * sight.x).collect();
    let centre = median(&mut across);
    let mut deviation: Vec<f64> = across.iter().map(|s| (s - centre).abs()).collect();
    let r = 2.0 * median(&mut deviation);
    let width_px = 2.0 * r * fx / depth;
    (r <= MAX_AXIS_RADIUS && width_px >= MIN_RESOLVED_WIDTH_PX).then_some(r)
}

impl ReferencePoints {
    /// Both points moved away from the camera, level (in the optical x–z plane, so that the
    /// height stays), onto the axis of an upright cylinder of radius `r`. The surface at lateral
    /// offset s from the axis lies √(r² − s²) in front of it; over s uniform on [−r, r] the
    /// median of that is √3/2 · r (the base's median depth) and the mean π/4 · r (the
    /// centroid's).
    fn moved_to_axis(self, r: f64) -> Self {
        let along = |p: Vector3<f64>, d: f64| p + Vector3::new(p.x, 0.0, p.z).normalize() * d;
        ReferencePoints {
            base: along(self.base, 3f64.sqrt() / 2.0 * r),
            centroid: along(self.centroid, std::f64::consts::FRAC_PI_4 * r),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPTIONS: ProjectionOptions = ProjectionOptions {
        depth_range: (0.3, 8.0),
        min_points: 3,
        base_fraction: 0.25,
        base_height: f64::INFINITY,
        surface_to_axis: false,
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
        let r = reference_points(&points, &OPTIONS, 600.0).unwrap();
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
        let p = reference_points(&nine, &OPTIONS, 600.0).unwrap().base;
        assert!((p - Vector3::new(0.1, 0.7, 2.0)).norm() < 1e-12, "{p}");
        assert_eq!(
            reference_points(&points[..2], &OPTIONS, 600.0),
            Err(NoReference::TooFewPoints(2))
        );
    }

    #[test]
    fn the_base_is_no_taller_than_base_height_above_its_lowest_points() {
        // 100 points up a post, y from 0.99 (lowest) to 0.0 in steps of 0.01 m, z = 2 + y.
        let points: Vec<Vector3<f64>> = (0..100)
            .map(|k| Vector3::new(0.1, 0.01 * k as f64, 2.0 + 0.01 * k as f64))
            .collect();
        let limited = |h: f64| {
            let options = ProjectionOptions {
                base_height: h,
                ..OPTIONS
            };
            reference_points(&points, &options, 600.0).unwrap().base
        };
        // Unlimited: the quarter, y 0.75 … 0.99: ȳ = 0.87, median z 2.87 (of 25, the 13th).
        assert!((limited(f64::INFINITY) - Vector3::new(0.1, 0.87, 2.87)).norm() < 1e-9);
        // The anchor is the third lowest (2 % of 100 points up: index 2, y 0.97); 0.105 m above
        // it reaches y 0.865: the 13 points y 0.87 … 0.99, ȳ = 0.93, median z 2.93.
        assert!((limited(0.105) - Vector3::new(0.1, 0.93, 2.93)).norm() < 1e-9);
        // Taller than the quarter, the limit changes nothing.
        assert_eq!(limited(0.5), limited(f64::INFINITY));
    }

    /// The depth pixels of a vertical cylinder, axis at (`x`, `z`) in the camera frame, radius
    /// `r`, as a 600 px focal length camera sees it: each column's ray meets the circle first at
    /// the smaller root of |t·(a, 1) − (x, z)|² = r², a = (u − cx) / fx; rows y 0…0.4 m down.
    fn cylinder(x: f64, z: f64, r: f64) -> Vec<Vector3<f64>> {
        let f = 600.0;
        let mut points = Vec::new();
        for u in -400..400 {
            let a = f64::from(u) / f;
            let (qa, qb, qc) = (a * a + 1.0, -2.0 * (a * x + z), x * x + z * z - r * r);
            let disc = qb * qb - 4.0 * qa * qc;
            if disc < 0.0 {
                continue;
            }
            let t = (-qb - disc.sqrt()) / (2.0 * qa);
            for v in 0..100 {
                points.push(Vector3::new(a * t, 0.004 * f64::from(v), t));
            }
        }
        points
    }

    #[test]
    fn a_cylinders_surface_points_move_to_its_axis() {
        let axis = ProjectionOptions {
            surface_to_axis: true,
            ..OPTIONS
        };
        for (x, z, r) in [(0.3, 2.5, 0.05), (-0.6, 1.8, 0.03), (0.0, 4.0, 0.06)] {
            let points = cylinder(x, z, r);
            let surface = reference_points(&points, &OPTIONS, 600.0).unwrap();
            let moved = reference_points(&points, &axis, 600.0).unwrap();
            let plan = |p: Vector3<f64>| Vector3::new(p.x, 0.0, p.z);
            let on_axis = Vector3::new(x, 0.0, z);
            // The paper's base lies on the face, √3/2 · r in front of the axis (to a pixel's
            // width of r), and the centroid π/4 · r.
            let front = (plan(surface.base) - on_axis).norm();
            assert!((front - 0.866 * r).abs() < 0.1 * r, "{x} {z} {r}: {front}");
            let front = (plan(surface.centroid) - on_axis).norm();
            assert!((front - 0.785 * r).abs() < 0.1 * r, "{x} {z} {r}: {front}");
            // Moved, both are on the axis to within 1.5 pixel footprints (z / f): the width and
            // the median are counted in whole columns, 20-odd of them.
            for p in [moved.base, moved.centroid] {
                assert!(
                    (plan(p) - on_axis).norm() < 1.5 * z / 600.0,
                    "{x} {z} {r}: {p}"
                );
            }
            assert_eq!(moved.base.y, surface.base.y);
        }
        // A wall 0.5 m wide is no cylinder: its points stay where they are.
        let wall: Vec<Vector3<f64>> = (0..50)
            .flat_map(|u| {
                (0..10).map(move |v| Vector3::new(0.01 * f64::from(u), 0.01 * f64::from(v), 2.0))
            })
            .collect();
        assert_eq!(
            reference_points(&wall, &axis, 600.0),
            reference_points(&wall, &OPTIONS, 600.0)
        );
        // Nor do a cylinder's, had a camera of f = 30 px seen it: 1.2 pixels wide.
        let narrow = cylinder(0.3, 2.5, 0.05);
        assert_eq!(
            reference_points(&narrow, &axis, 30.0),
            reference_points(&narrow, &OPTIONS, 30.0)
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
