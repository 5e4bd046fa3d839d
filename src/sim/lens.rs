//! The simulated camera's lens: the plumb-bob (Brown–Conrady) model of ROS's CameraInfo, used
//! to render through the true lens and to project into it. A lens without distortion is the
//! pinhole, exactly.

use nalgebra::{Point3, Vector3};

use crate::io::sensors::CameraIntrinsics;

/// The plumb-bob coefficients [k1, k2, p1, p2, k3] of `k`, `None` when it is a pinhole.
fn plumb_bob(k: &CameraIntrinsics) -> Option<[f64; 5]> {
    let d: [f64; 5] = std::array::from_fn(|i| k.distortion.get(i).copied().unwrap_or(0.0));
    (d.iter().any(|&c| c != 0.0)).then_some(d)
}

/// Normalised undistorted image coordinates → distorted ones.
fn distort([k1, k2, p1, p2, k3]: [f64; 5], x: f64, y: f64) -> (f64, f64) {
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    (
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// The inverse of [`distort`] by fixed-point iteration, as OpenCV's undistortPoints does; the
/// few-hundredths distortion of a camera lens converges to well below a micro-pixel.
fn undistort(d: [f64; 5], xd: f64, yd: f64) -> (f64, f64) {
    let (mut x, mut y) = (xd, yd);
    for _ in 0..20 {
        let (dx, dy) = distort(d, x, y);
        (x, y) = (x - (dx - xd), y - (dy - yd));
    }
    (x, y)
}

/// Through pixel (u, v) of the image `k` describes (pixel centres at integer coordinates): the
/// ray in the optical frame (z = 1), and where a pinhole camera of the same K would put it.
pub fn pixel_ray(k: &CameraIntrinsics, u: f64, v: f64) -> (Vector3<f64>, [f64; 2]) {
    let (xd, yd) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
    match plumb_bob(k) {
        None => (Vector3::new(xd, yd, 1.0), [u, v]),
        Some(d) => {
            let (x, y) = undistort(d, xd, yd);
            (Vector3::new(x, y, 1.0), [k.fx * x + k.cx, k.fy * y + k.cy])
        }
    }
}

/// The pixel a point in the optical frame projects to through the lens; `None` behind the camera.
pub fn project(k: &CameraIntrinsics, p: &Point3<f64>) -> Option<[f64; 2]> {
    if p.z <= 1e-6 {
        return None;
    }
    let (x, y) = (p.x / p.z, p.y / p.z);
    let (x, y) = plumb_bob(k).map_or((x, y), |d| distort(d, x, y));
    Some([k.fx * x + k.cx, k.fy * y + k.cy])
}

/// A camera's lens with every pixel's ray worked out once (a lens's undistortion is iterative, and
/// every frame of a campaign looks through the same lens).
pub struct Lens {
    pub intrinsics: CameraIntrinsics,
    rays: Vec<(Vector3<f64>, [f64; 2])>,
    margin: f64,
}

impl Lens {
    pub fn new(k: &CameraIntrinsics) -> Lens {
        let (w, h) = (k.width as usize, k.height as usize);
        let rays = (0..w * h)
            .map(|i| pixel_ray(k, (i % w) as f64, (i / w) as f64))
            .collect();
        Lens {
            intrinsics: k.clone(),
            rays,
            margin: pinhole_margin(k),
        }
    }

    /// [`pixel_ray`] of pixel (u, v).
    pub fn ray(&self, u: usize, v: usize) -> &(Vector3<f64>, [f64; 2]) {
        &self.rays[v * self.intrinsics.width as usize + u]
    }

    /// [`pinhole_margin`] of this lens.
    pub fn margin(&self) -> f64 {
        self.margin
    }

    pub fn project(&self, p: &Point3<f64>) -> Option<[f64; 2]> {
        project(&self.intrinsics, p)
    }
}

/// How far (px) a pixel's pinhole position can lie from the pixel itself over the image: the
/// margin a pinhole-projected bounding box needs to cover every ray of the lens.
pub fn pinhole_margin(k: &CameraIntrinsics) -> f64 {
    if plumb_bob(k).is_none() {
        return 0.0;
    }
    let (w, h) = (k.width as f64 - 1.0, k.height as f64 - 1.0);
    let edge = |t: f64| [(t * w, 0.0), (t * w, h), (0.0, t * h), (w, t * h)];
    (0..=16)
        .flat_map(|i| edge(i as f64 / 16.0))
        .map(|(u, v)| {
            let [pu, pv] = pixel_ray(k, u, v).1;
            (pu - u).abs().max((pv - v).abs())
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(distortion: Vec<f64>) -> CameraIntrinsics {
        CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 615.0,
            fy: 612.0,
            cx: 322.0,
            cy: 238.0,
            distortion_model: "plumb_bob".into(),
            distortion,
            frame_id: String::new(),
        }
    }

    #[test]
    fn a_pixel_ray_projects_back_to_its_pixel() {
        let k = camera(vec![-0.04, 0.01, 0.0005, -0.0003, 0.0]);
        for (u, v) in [(0.0, 0.0), (639.0, 479.0), (320.0, 10.0), (17.5, 400.25)] {
            let (ray, _) = pixel_ray(&k, u, v);
            let [pu, pv] = project(&k, &Point3::from(ray * 3.0)).unwrap();
            assert!(
                (pu - u).abs() < 1e-6 && (pv - v).abs() < 1e-6,
                "({u}, {v}) came back at ({pu}, {pv})"
            );
        }
    }

    #[test]
    fn barrel_distortion_pulls_the_corners_in_by_k1_r_squared() {
        // Worked by hand: a point at normalised (0.5, 0) with k1 = −0.04 lands at
        // 0.5 · (1 − 0.04 · 0.25) = 0.495, i.e. u = 322 + 615 · 0.495 = 626.425.
        let k = camera(vec![-0.04, 0.0, 0.0, 0.0, 0.0]);
        let [u, v] = project(&k, &Point3::new(0.5, 0.0, 1.0)).unwrap();
        assert!(
            (u - 626.425).abs() < 1e-9 && (v - 238.0).abs() < 1e-9,
            "({u}, {v})"
        );
        let pinhole = camera(vec![0.0; 5]);
        assert_eq!(
            pixel_ray(&pinhole, 600.0, 7.0),
            (
                Vector3::new((600.0 - 322.0) / 615.0, (7.0 - 238.0) / 612.0, 1.0),
                [600.0, 7.0]
            )
        );
        assert_eq!(pinhole_margin(&pinhole), 0.0);
        // The corner (0, 0) is 0.52 × 0.39 normalised: r² ≈ 0.42, about 0.04 · 0.42 · 420 px ≈ 7 px.
        let m = pinhole_margin(&k);
        assert!((5.0..10.0).contains(&m), "margin {m} px");
    }
}
