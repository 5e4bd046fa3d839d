//! The reference point against the renderer's geometry: wooden posts (cylinders) ray-cast by the
//! simulator at known places through a D435-like lens, their ground-truth masks back-projected
//! through the rendered depth. The paper's point lies on the face the camera sees, √3/2 · r in
//! front of the axis; moved (`surface_to_axis`), it is on the axis. Where the image's top edge
//! cuts a post, the paper's base rides higher with range; limited to `base_height`, it does not.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use vinept::geo::Geodetic;
use vinept::io::sensors::{CameraIntrinsics, DepthImage};
use vinept::perception::reference_point::{back_project, reference_points, ProjectionOptions};
use vinept::perception::Mask;
use vinept::sim::layout::{Layout, SimLandmark};
use vinept::sim::lens::Lens;
use vinept::sim::render::render;
use vinept::sim::scene::{Dressing, Scene};
use vinept::sim::terrain::Terrain;

/// Wooden posts (east, north, radius) rendered from a camera `height` m above flat bare ground,
/// looking east; the depth points of each post's ground-truth mask, in the optical frame (z =
/// east, x = −north, y = −up), through a D435-like lens of f = 612 px.
struct RenderedPosts {
    k: CameraIntrinsics,
    depth: DepthImage,
    instance: Vec<u32>,
}

const DEPTH_RANGE: (f64, f64) = (0.3, 8.0);

impl RenderedPosts {
    fn new(posts: &[(f64, f64, f64)], height: f64) -> RenderedPosts {
        let datum = Geodetic {
            lat: 44.5,
            lon: 11.35,
            alt: 0.0,
        };
        let layout = Layout::of_landmarks(
            datum,
            posts
                .iter()
                .enumerate()
                .map(|(i, &(x, y, r))| SimLandmark::wooden_post(i as u64, x, y, r))
                .collect(),
        );
        let camera = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, height),
            UnitQuaternion::from_matrix(&Matrix3::new(
                0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
            )),
        );
        let k = CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 612.0,
            fy: 612.0,
            cx: 319.5,
            cy: 239.5,
            distortion_model: "plumb_bob".into(),
            distortion: vec![0.0; 5],
            frame_id: String::new(),
        };
        let scene = Scene::new(&layout, Dressing::bare(false), Terrain::flat(), 0);
        let frame = render(&scene, &camera, &Lens::new(&k), 20.0);
        RenderedPosts {
            depth: DepthImage {
                stamp: 0,
                width: k.width,
                height: k.height,
                meters: frame.depth,
            },
            k,
            instance: frame.instance,
        }
    }

    /// The depth points of post `i`'s mask.
    fn points(&self, i: usize) -> Vec<Vector3<f64>> {
        let mask = Mask {
            x0: 0,
            y0: 0,
            width: self.k.width,
            height: self.k.height,
            data: self.instance.iter().map(|&id| id == i as u32 + 1).collect(),
        };
        back_project(&mask, &self.depth, &self.k, DEPTH_RANGE)
    }
}

const PAPER: ProjectionOptions = ProjectionOptions {
    depth_range: DEPTH_RANGE,
    min_points: 30,
    base_fraction: 0.25,
    base_height: f64::INFINITY,
    surface_to_axis: false,
};

#[test]
fn a_rendered_posts_reference_point_moves_from_its_face_to_its_axis() {
    // All in view, none behind another.
    let posts = [(2.5, 0.4, 0.05), (3.5, -0.6, 0.03), (1.8, -0.2, 0.045)];
    let rendered = RenderedPosts::new(&posts, 1.0);
    let moved = ProjectionOptions {
        surface_to_axis: true,
        ..PAPER
    };
    let fx = rendered.k.fx;
    for (i, &(x, y, r)) in posts.iter().enumerate() {
        let points = rendered.points(i);
        let on_face = reference_points(&points, &PAPER, fx).unwrap();
        let on_axis = reference_points(&points, &moved, fx).unwrap();
        // The axis in the optical frame, level.
        let axis = Vector3::new(-y, 0.0, x);
        let level = |p: Vector3<f64>| Vector3::new(p.x, 0.0, p.z);
        let pixel = x / fx;
        // The paper's base: in front of the axis by √3/2 · r, to a pixel's footprint.
        let front = (level(on_face.base) - axis).norm();
        assert!(
            (front - 0.866 * r).abs() < pixel,
            "post {i}: the base {front:.4} m in front, r {r}"
        );
        // Moved, base and centroid are on the axis to 1.5 footprints (the width counted in
        // whole pixels).
        for p in [on_axis.base, on_axis.centroid] {
            let off = (level(p) - axis).norm();
            assert!(off < 1.5 * pixel, "post {i}: {off:.4} m off the axis");
        }
    }
}

#[test]
fn a_post_cut_by_the_images_top_edge_keeps_its_base_height_at_every_range() {
    // 2 m posts 1.8, 2.5 and 3.3 m ahead of a level camera 0.6 m up: the image's top row looks
    // up by 239.5 / 612, so each is in view from the ground to 0.6 + 0.391·d: 1.30, 1.58 and
    // 1.89 m at the face (d less the radius). Uniform in height, the lowest quarter's mean
    // height is an eighth of that, 0.163, 0.197 and 0.236 m: 7 cm higher at the far one.
    let posts = [(1.8, 0.6, 0.04), (2.5, -0.1, 0.04), (3.3, -0.8, 0.04)];
    let rendered = RenderedPosts::new(&posts, 0.6);
    let band = ProjectionOptions {
        base_height: 0.2,
        ..PAPER
    };
    let fx = rendered.k.fx;
    let height = |p: Vector3<f64>| 0.6 - p.y;
    for (i, &(x, _, r)) in posts.iter().enumerate() {
        let points = rendered.points(i);
        let in_view = 0.6 + 239.5 / 612.0 * (x - r);
        let quarter = height(reference_points(&points, &PAPER, fx).unwrap().base);
        assert!(
            (quarter - in_view / 8.0).abs() < 0.01,
            "post {i}: the quarter's height {quarter:.3} m, {in_view:.3} m in view"
        );
        // Limited to 0.2 m above the point 2 % of the way up (2 % of what is in view), the
        // base's mean height is half of that: 0.113, 0.116 and 0.119 m.
        let limited = height(reference_points(&points, &band, fx).unwrap().base);
        let expected = (0.02 * in_view + 0.2) / 2.0;
        assert!(
            (limited - expected).abs() < 0.01,
            "post {i}: the limited base's height {limited:.3} m, expected {expected:.3} m"
        );
    }
}
