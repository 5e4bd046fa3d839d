//! A campaign's back-end inputs without rendering: the simulator's own IMU/AHRS/magnetometer,
//! RTK and wheel odometry models along the traverse (the wheels with the campaign's `[errors]`
//! of them, the rest error-free), and as observations the true landmark reference points seen
//! through the camera model — on the landmark's near surface, as a depth camera sees it — with
//! depth-like noise, broken tracks and outliers (a mask bleeding
//! onto the background puts the point behind the landmark); the centroid (the `rd` ablation)
//! higher up and more often pulled back (canopy and wires touch a mask's upper part). A test bed
//! for the mapping stage in seconds, with exact truth.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::campaign::CampaignSpec;
use super::errors::{Drawn, ErrorSpec, Preset};
use super::layout::Layout;
use super::sensors::{Gnss, Imu, SampleInterval, Wheels};
use super::trajectory::Traverse;
use crate::io::sensors::{GnssFix, ImuSample, MagneticSample, WheelSample};
use crate::perception::observations::Observation;
use crate::perception::reference_point::ReferencePoints;

/// How the observations are made.
#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticOptions {
    /// Seconds of the traverse from its start.
    pub duration: f64,
    pub camera_rate: f64,
    /// Depth range in which a landmark is observed, m.
    pub depth_range: (f64, f64),
    /// Reference point noise: σ across the optical axis, m, and along it σ_lateral + c z².
    pub lateral_sigma: f64,
    pub depth_coefficient: f64,
    /// Share of observations pushed 0.5–1.5 m back along the line of sight.
    pub outliers: f64,
    /// A track breaks (and its landmark comes back under a new id) this often, s.
    pub track_length: f64,
    /// Height of the reference point above the landmark's base (the lowest quarter's centre), m.
    pub reference_height: f64,
    /// Height of the centroid above the base (the middle of the visible part), m.
    pub centroid_height: f64,
    /// Share of the centroids pulled back like an outlier besides those of the outliers.
    pub centroid_outliers: f64,
    pub seed: u64,
}

impl Default for SyntheticOptions {
    fn default() -> Self {
        SyntheticOptions {
            duration: 60.0,
            camera_rate: 10.0,
            depth_range: (0.5, 7.0),
            lateral_sigma: 0.02,
            depth_coefficient: 0.005,
            outliers: 0.1,
            track_length: 2.5,
            reference_height: 0.15,
            centroid_height: 0.6,
            centroid_outliers: 0.3,
            seed: 11,
        }
    }
}

/// The inputs and their truth.
pub struct SyntheticTraverse {
    pub layout: Layout,
    pub traverse: Traverse,
    /// Sensor time of the traverse's t = 0, ns.
    pub t0: u64,
    pub imu: Vec<ImuSample>,
    pub gnss: Vec<GnssFix>,
    pub magnetic: Vec<MagneticSample>,
    /// The wheel odometry (none when the campaign's `wheels.rate_hz` is 0) and its true scale.
    pub wheels: Vec<WheelSample>,
    pub wheel_scale: f64,
    pub observations: Vec<Observation>,
    /// Frames in which each landmark id was observed.
    pub frames_seen: BTreeMap<u64, u32>,
}

/// The camera of `spec` is the observer; its mount and intrinsics are `spec.camera`'s.
pub fn synthetic_traverse(spec: &CampaignSpec, options: &SyntheticOptions) -> SyntheticTraverse {
    let layout = spec.vineyard.generate(spec.seed);
    // An error-free world: the ground's relief, no cross-slope, no side-slip.
    let traverse = Traverse::plan(
        &layout,
        &spec.traverse,
        &ErrorSpec::preset(Preset::Ideal).terrain,
        spec.seed,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    // The centroids draw from a generator of their own: the base observations stay as they were.
    let mut centroid_rng = ChaCha8Rng::seed_from_u64(options.seed ^ 0xce47_901d);
    let mut imu = Imu::new(&spec.imu, &mut rng);
    let mut gnss = Gnss::new(&spec.gnss, layout.datum);
    let drawn = Drawn::draw(spec);
    let mut wheels = Wheels::new(
        &spec.wheels,
        &spec.errors.wheels,
        drawn.wheel_scale,
        drawn.track_factor,
    );
    // The wheels draw from a generator of their own: the other inputs stay as they were.
    let mut wheel_rng = ChaCha8Rng::seed_from_u64(options.seed ^ 0x3bee_1500);
    let mount = spec.camera.optical_mount();
    let k = spec.camera.intrinsics();
    let t0 = 1_739_354_400_000_000_000u64;
    let ns = |t: f64| t0 + (t * 1e9).round() as u64;
    let mut out = SyntheticTraverse {
        layout,
        traverse,
        t0,
        imu: Vec::new(),
        gnss: Vec::new(),
        magnetic: Vec::new(),
        wheels: Vec::new(),
        wheel_scale: drawn.wheel_scale,
        observations: Vec::new(),
        frames_seen: BTreeMap::new(),
    };
    let (mut next_fix, mut next_frame, mut next_wheels, mut frame) = (0.0, 0.0, 0.0, 0u64);
    let dt = 1.0 / spec.imu.rate_hz;
    let duration = options.duration.min(out.traverse.duration());
    for step in 0..=(duration / dt) as u64 {
        let t = step as f64 * dt;
        let interval = SampleInterval::ending_at(t, dt, |t| out.traverse.state(t));
        let (sample, mag) = imu.sample(&interval, ns(t), &mut rng);
        let state = interval.end;
        out.imu.push(sample);
        out.magnetic.push(mag);
        if t + 1e-9 >= next_fix {
            out.gnss.push(gnss.sample(&state, ns(t), &mut rng));
            next_fix += 1.0 / spec.gnss.rate_hz;
        }
        if spec.wheels.rate_hz > 0.0 && t + 1e-9 >= next_wheels {
            out.wheels
                .push(wheels.sample(&state, ns(t), &mut wheel_rng));
            next_wheels += 1.0 / spec.wheels.rate_hz;
        }
        if t + 1e-9 < next_frame {
            continue;
        }
        next_frame += 1.0 / options.camera_rate;
        let camera =
            Isometry3::from_parts(Translation3::from(state.position), state.orientation) * mount;
        for l in &out.layout.landmarks {
            let axis = l.base + Vector3::new(0.0, 0.0, options.reference_height);
            let towards = Vector3::new(
                camera.translation.x - axis.x,
                camera.translation.y - axis.y,
                0.0,
            )
            .normalize();
            // The lowest quarter's median depth lies on the near surface: 0.87 r in front of the
            // axis for a cylinder (the median of r cos θ over its visible half, uniform in sin θ);
            // the centroid's mean depth π/4 r (the mean of r cos θ).
            let surface = axis + towards * (0.75f64.sqrt() * l.radius);
            let centroid = axis
                + Vector3::new(0.0, 0.0, options.centroid_height - options.reference_height)
                + towards * (std::f64::consts::FRAC_PI_4 * l.radius);
            let mut p = camera
                .inverse_transform_point(&Point3::from(surface))
                .coords;
            let (u, v) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
            let inside = u >= 0.0 && u < k.width as f64 && v >= 0.0 && v < k.height as f64;
            if !(p.z >= options.depth_range.0 && p.z <= options.depth_range.1 && inside) {
                continue;
            }
            let mut c = camera
                .inverse_transform_point(&Point3::from(centroid))
                .coords;
            let sigma = options.lateral_sigma + options.depth_coefficient * p.z * p.z;
            p += noise(&mut rng, options.lateral_sigma, sigma);
            c += noise(&mut centroid_rng, options.lateral_sigma, sigma);
            let bleeds = rng.gen_bool(options.outliers);
            if bleeds {
                p *= 1.0 + rng.gen_range(0.5..1.5) / p.norm();
            }
            if bleeds || centroid_rng.gen_bool(options.centroid_outliers) {
                c *= 1.0 + centroid_rng.gen_range(0.5..1.5) / c.norm();
            }
            *out.frames_seen.entry(l.id).or_default() += 1;
            out.observations.push(Observation {
                frame,
                stamp: ns(t),
                track_id: l.id * 1000 + (t / options.track_length) as u64,
                class: l.class,
                confidence: 0.9,
                bbox: [u as f32, v as f32, u as f32, v as f32],
                reference: ReferencePoints {
                    base: p,
                    centroid: c,
                },
                points: 500,
                detection: 0,
            });
        }
        frame += 1;
    }
    out
}

/// Camera-frame noise: σ_lateral across the optical axis, σ_depth along it.
fn noise(rng: &mut ChaCha8Rng, lateral: f64, depth: f64) -> Vector3<f64> {
    Vector3::new(
        rng.sample::<f64, _>(StandardNormal) * lateral,
        rng.sample::<f64, _>(StandardNormal) * lateral,
        rng.sample::<f64, _>(StandardNormal) * depth,
    )
}
