//! The reference point against the renderer's geometry: wooden posts (cylinders) ray-cast by the
//! simulator at known places through a D435-like lens, their ground-truth masks back-projected
//! through the rendered depth. The paper's point lies on the face the camera sees, √3/2 · r in
//! front of the axis; moved (`surface_to_axis`), it is on the axis.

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

#[test]
fn a_rendered_posts_reference_point_moves_from_its_face_to_its_axis() {
    // (east, north, radius) of each post; all in view, none behind another.
    let posts = [(2.5, 0.4, 0.05), (3.5, -0.6, 0.03), (1.8, -0.2, 0.045)];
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
    // 1 m above the ground looking east: optical z = east, x = −north, y = −up.
    let camera = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 1.0),
        UnitQuaternion::from_matrix(&Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0)),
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
    let depth = DepthImage {
        stamp: 0,
        width: k.width,
        height: k.height,
        meters: frame.depth.clone(),
    };
    let paper = ProjectionOptions {
        depth_range: (0.3, 8.0),
        min_points: 30,
        base_fraction: 0.25,
        surface_to_axis: false,
    };
    let moved = ProjectionOptions {
        surface_to_axis: true,
        ..paper.clone()
    };
    for (i, &(x, y, r)) in posts.iter().enumerate() {
        let mask = Mask {
            x0: 0,
            y0: 0,
            width: k.width,
            height: k.height,
            data: frame
                .instance
                .iter()
                .map(|&id| id == i as u32 + 1)
                .collect(),
        };
        let points = back_project(&mask, &depth, &k, paper.depth_range);
        let on_face = reference_points(&points, &paper, k.fx).unwrap();
        let on_axis = reference_points(&points, &moved, k.fx).unwrap();
        // The axis in the optical frame, level.
        let axis = Vector3::new(-y, 0.0, x);
        let level = |p: Vector3<f64>| Vector3::new(p.x, 0.0, p.z);
        let pixel = x / k.fx;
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
