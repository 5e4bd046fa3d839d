//! Whether a landmark one map lacks still stands where the other map has it, from the depth
//! frames of the campaign that did not map it.
//!
//! A map holds what its campaign *detected*: a post the detector missed between the leaves is,
//! to the maps, a post taken out ([`super::diff`]). The depth sensor does not depend on the
//! detector. Looked at along the camera's line of sight to the landmark's place, a trunk or post
//! that stands there returns its own range in a vertical strip as wide as it is; where it was
//! taken out the pixels return what stands behind (the next row, the headland) or nothing, and
//! where leaves or grass hang in front they return less. Each frame that has the place in view
//! is one [`Sight`] of it; the frames together give the [`Verdict`].

use nalgebra::{Isometry3, Point3, Vector3};
use serde::Serialize;

use crate::io::sensors::{CameraIntrinsics, DepthImage};

/// How a place is looked at. All lengths in m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SightParams {
    /// The stretch of the landmark's axis looked at, above its map point (the base of its
    /// mask, a few centimetres above the ground): above the grass, below the canopy.
    pub heights: (f64, f64),
    /// Half the width looked at across the line of sight: the landmark's radius, its lean over
    /// the stretch and the misregistration of the two campaigns (trajectory, calibration).
    pub half_width: f64,
    /// A return within this of the place's range is the landmark (its radius and the depth
    /// noise).
    pub range_tolerance: f64,
    /// Only frames in which the place is at most this far from the camera.
    pub max_range: f64,
    /// A verdict needs at least this many frames that say it.
    pub min_frames: u32,
    /// The landmark stands when at least this share of the frames that saw it standing or
    /// clear saw it standing: the misregistration moves the strip out of the window in some
    /// frames, while a place where nothing stands shows no strip at all.
    pub standing_share: f64,
}

/// A column of the window is part of a strip when this share of its pixels with a return are
/// at the place's range: a trunk or post is continuous over the stretch, leaves are not.
const STRIP_COLUMN_SHARE: f64 = 0.7;

/// A strip this wide or wider is a trunk or post: under the 5 cm of the thinnest stake or young
/// vine's trunk, over a wire's or a drip line's width seen end on.
const MIN_STRIP_WIDTH: f64 = 0.03;

/// A frame says nothing when fewer than this share of the window's pixels have a return.
const MIN_RETURN_SHARE: f64 = 0.3;

/// What one depth frame shows at the place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sight {
    /// A vertical strip at the place's range: something as thin as a trunk stands there.
    Standing,
    /// Most returns beyond the place's range: the camera sees past it.
    Clear,
    /// Not seen past: most returns in front of it or at its range without a strip (leaves,
    /// grass, another landmark across the window).
    Hidden,
}

/// The frames that saw a place, by what they saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Sightings {
    pub standing: u32,
    pub clear: u32,
    pub hidden: u32,
    /// Frames with the place in view and too few returns to say anything.
    pub no_return: u32,
}

/// What the frames together say of a place.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// A trunk or post stands there.
    Standing,
    /// Nothing stands there.
    Clear,
    /// Hidden, or seen too seldom to tell.
    Unseen,
}

impl Sightings {
    pub fn add(&mut self, sight: Option<Sight>) {
        match sight {
            Some(Sight::Standing) => self.standing += 1,
            Some(Sight::Clear) => self.clear += 1,
            Some(Sight::Hidden) => self.hidden += 1,
            None => self.no_return += 1,
        }
    }

    pub fn verdict(&self, params: &SightParams) -> Verdict {
        let seen = self.standing + self.clear;
        if self.standing >= params.min_frames
            && self.standing as f64 >= params.standing_share * seen as f64
        {
            Verdict::Standing
        } else if self.clear >= params.min_frames {
            Verdict::Clear
        } else {
            Verdict::Unseen
        }
    }
}

/// The place's stretch of axis in the camera's optical frame, when the camera has it in view
/// within range: its bottom and top points.
fn stretch_in_camera(
    place: &Vector3<f64>,
    world_from_camera: &Isometry3<f64>,
    k: &CameraIntrinsics,
    params: &SightParams,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let at = |h: f64| {
        world_from_camera
            .inverse_transform_point(&Point3::from(place + Vector3::z() * h))
            .coords
    };
    let (bottom, top) = (at(params.heights.0), at(params.heights.1));
    let in_image = |p: &Vector3<f64>| {
        let u = k.fx * p.x / p.z + k.cx;
        let v = k.fy * p.y / p.z + k.cy;
        p.z > 0.0
            && p.z <= params.max_range
            && (0.0..k.width as f64).contains(&u)
            && (0.0..k.height as f64).contains(&v)
    };
    (in_image(&bottom) || in_image(&top)).then_some((bottom, top))
}

/// Whether the camera at `world_from_camera` (its optical frame) has the place in view.
pub fn in_view(
    place: &Vector3<f64>,
    world_from_camera: &Isometry3<f64>,
    k: &CameraIntrinsics,
    params: &SightParams,
) -> bool {
    stretch_in_camera(place, world_from_camera, k, params).is_some()
}

/// What `depth` (registered to the colour camera of intrinsics `k`, at `world_from_camera`;
/// `depth_scale` the reported depth over the true) shows at the place whose map point is
/// `place`: None when it is out of view or the window has too few returns.
pub fn sight(
    place: &Vector3<f64>,
    depth: &DepthImage,
    depth_scale: f64,
    world_from_camera: &Isometry3<f64>,
    k: &CameraIntrinsics,
    params: &SightParams,
) -> Option<Sight> {
    let (bottom, top) = stretch_in_camera(place, world_from_camera, k, params)?;
    let row_of = |p: &Vector3<f64>| k.fy * p.y / p.z + k.cy;
    let (v0, v1) = (row_of(&bottom), row_of(&top));
    let first = v0.min(v1).ceil().max(0.0) as i64;
    let last = v0.max(v1).floor().min(k.height as f64 - 1.0) as i64;
    if last < first {
        return None;
    }
    // The window, column by column across the line of sight: per image row of the stretch, the
    // pixels within half_width of the axis point at that row, at their offset from it.
    let depth_z = (bottom.z + top.z) / 2.0;
    let columns = (2.0 * params.half_width * k.fx / depth_z).round().max(1.0) as usize;
    let mut at_range = vec![0u32; columns];
    let mut returns = vec![0u32; columns];
    let (mut beyond, mut pixels) = (0u32, 0u32);
    for v in first..=last {
        let s = if v1 == v0 {
            0.0
        } else {
            (v as f64 - v0) / (v1 - v0)
        };
        let p = bottom + (top - bottom) * s;
        let centre = k.fx * p.x / p.z + k.cx;
        let half = params.half_width * k.fx / p.z;
        for (c, (at, ret)) in at_range.iter_mut().zip(returns.iter_mut()).enumerate() {
            pixels += 1;
            let u = centre - half + (c as f64 + 0.5) * 2.0 * half / columns as f64;
            if u < 0.0 {
                continue;
            }
            let d = depth.at(u as u32, v as u32) as f64 / depth_scale;
            if !(d.is_finite() && d > 0.0) {
                continue;
            }
            *ret += 1;
            if (d - p.z).abs() <= params.range_tolerance {
                *at += 1;
            } else if d > p.z {
                beyond += 1;
            }
        }
    }
    let with_return: u32 = returns.iter().sum();
    if (with_return as f64) < MIN_RETURN_SHARE * pixels as f64 {
        return None;
    }
    let rows = (last - first + 1) as f64;
    let mut run = 0usize;
    let mut widest = 0usize;
    for (at, ret) in at_range.iter().zip(&returns) {
        let column = *ret as f64 >= 0.5 * rows && *at as f64 >= STRIP_COLUMN_SHARE * *ret as f64;
        run = if column { run + 1 } else { 0 };
        widest = widest.max(run);
    }
    let column_width = 2.0 * params.half_width / columns as f64;
    Some(if widest as f64 * column_width >= MIN_STRIP_WIDTH {
        Sight::Standing
    } else if 2 * beyond > with_return {
        Sight::Clear
    } else {
        Sight::Hidden
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    pub(crate) const PARAMS: SightParams = SightParams {
        heights: (0.05, 0.35),
        half_width: 0.15,
        range_tolerance: 0.15,
        max_range: 5.0,
        min_frames: 5,
        standing_share: 0.2,
    };

    fn lens() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 160,
            height: 120,
            fx: 100.0,
            fy: 100.0,
            cx: 80.0,
            cy: 60.0,
            distortion_model: String::new(),
            distortion: Vec::new(),
            frame_id: "camera_color_optical_frame".into(),
        }
    }

    /// A camera at the origin, 0.3 m up, looking north (optical z north, x east, y down).
    fn camera() -> Isometry3<f64> {
        let rotation = UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(
            1.0, 0.0, 0.0, //
            0.0, 0.0, 1.0, //
            0.0, -1.0, 0.0,
        ));
        Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.3), rotation)
    }

    /// Depth everywhere `background` m, and a post of half-width `radius` m at east `east`,
    /// `range` m north of the camera (a band of columns at that range), where `post` is Some.
    fn depth(background: f32, post: Option<(f64, f64, f64)>) -> DepthImage {
        let k = lens();
        let mut meters = vec![background; (k.width * k.height) as usize];
        if let Some((east, range, radius)) = post {
            for v in 0..k.height as usize {
                for u in 0..k.width as usize {
                    let x = (u as f64 + 0.5 - k.cx) / k.fx * range;
                    if (x - east).abs() <= radius {
                        meters[v * k.width as usize + u] = range as f32;
                    }
                }
            }
        }
        DepthImage {
            stamp: 0,
            width: k.width,
            height: k.height,
            meters,
        }
    }

    #[test]
    fn a_post_stands_a_gap_is_clear_and_leaves_hide() {
        let (k, cam) = (lens(), camera());
        let place = Vector3::new(0.05, 2.0, 0.0);
        // A post of 3 cm radius 4 cm east of the place (misregistration within half_width):
        // at 2 m, 50 px/m · 0.06 m = 3 px wide, in a window of 15 px.
        let standing = depth(6.0, Some((0.09, 2.0, 0.03)));
        assert_eq!(
            sight(&place, &standing, 1.0, &cam, &k, &PARAMS),
            Some(Sight::Standing)
        );
        // Nothing there: the next row at 6 m.
        let clear = depth(6.0, None);
        assert_eq!(
            sight(&place, &clear, 1.0, &cam, &k, &PARAMS),
            Some(Sight::Clear)
        );
        // Leaves everywhere 0.8 m from the camera.
        let hidden = depth(0.8, None);
        assert_eq!(
            sight(&place, &hidden, 1.0, &cam, &k, &PARAMS),
            Some(Sight::Hidden)
        );
        // No return at all (beyond the sensor's range): nothing said.
        let none = depth(0.0, None);
        assert_eq!(sight(&place, &none, 1.0, &cam, &k, &PARAMS), None);
        // A post beyond half_width (25 cm east of the place) is another landmark's.
        let beside = depth(6.0, Some((0.30, 2.0, 0.03)));
        assert_eq!(
            sight(&place, &beside, 1.0, &cam, &k, &PARAMS),
            Some(Sight::Clear)
        );
        // Behind the camera, or beyond max_range: out of view.
        let behind = Vector3::new(0.0, -2.0, 0.0);
        assert!(!in_view(&behind, &cam, &k, &PARAMS));
        assert!(!in_view(&Vector3::new(0.0, 5.5, 0.0), &cam, &k, &PARAMS));
        assert_eq!(sight(&behind, &standing, 1.0, &cam, &k, &PARAMS), None);
        // A post at 4 m whose camera reports depth 5 % long (4.2 m): beyond the range tolerance
        // as reported, at the place's range once the scale is undone.
        let far = Vector3::new(0.05, 4.0, 0.0);
        let long = depth(6.0, Some((0.09, 4.2, 0.06)));
        assert_eq!(
            sight(&far, &long, 1.0, &cam, &k, &PARAMS),
            Some(Sight::Clear)
        );
        assert_eq!(
            sight(&far, &long, 1.05, &cam, &k, &PARAMS),
            Some(Sight::Standing)
        );
    }

    #[test]
    fn the_frames_together_need_min_frames_and_the_standing_share() {
        let of = |standing, clear, hidden| Sightings {
            standing,
            clear,
            hidden,
            no_return: 0,
        };
        // 5 standing of 25 seen is the 0.2 share: stands; 4 does not reach min_frames.
        assert_eq!(of(5, 20, 100).verdict(&PARAMS), Verdict::Standing);
        assert_eq!(of(4, 20, 100).verdict(&PARAMS), Verdict::Clear);
        // 5 of 26 is under the share.
        assert_eq!(of(5, 21, 0).verdict(&PARAMS), Verdict::Clear);
        // Hidden frames say nothing either way.
        assert_eq!(of(2, 4, 300).verdict(&PARAMS), Verdict::Unseen);
        let mut s = Sightings::default();
        for sight in [
            Some(Sight::Standing),
            Some(Sight::Clear),
            Some(Sight::Hidden),
            None,
        ] {
            s.add(sight);
        }
        assert_eq!(
            s,
            Sightings {
                no_return: 1,
                ..of(1, 1, 1)
            }
        );
    }
}
