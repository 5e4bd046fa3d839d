//! The simulated vineyard: rows of vines along straight or gently bowed lines, support poles
//! every few metres with slanted anchor posts at the row ends, trunks between them, jitter, gaps
//! and replaced poles — or exactly the points of a surveyed GeoJSON.
//!
//! Geometry is in the local ENU frame of the datum; a landmark's `base` is where it meets the
//! ground, its `axis` the unit direction it grows along (vertical but for anchor posts).

use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::geo::{Datum, Geodetic};
use crate::landmarks::{LandmarkClass, MapPoint};

/// What a pole is made of; it sets its shape and texture in the renderer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Material {
    Concrete,
    Wood,
    Metal,
    /// Vine wood (trunks).
    Vine,
}

#[derive(Clone, Debug, PartialEq)]
pub struct SimLandmark {
    pub id: u64,
    pub class: LandmarkClass,
    pub row: u32,
    pub base: Vector3<f64>,
    pub axis: Vector3<f64>,
    pub height: f64,
    /// Radius at the base, m (trunks taper).
    pub radius: f64,
    pub material: Material,
}

impl SimLandmark {
    /// An upright wooden post 2 m tall at ground point (`east`, `north`), in row 0: a scene built
    /// by hand.
    pub fn wooden_post(id: u64, east: f64, north: f64, radius: f64) -> SimLandmark {
        SimLandmark {
            id,
            class: LandmarkClass::Pole,
            row: 0,
            base: Vector3::new(east, north, 0.0),
            axis: Vector3::z(),
            height: 2.0,
            radius,
            material: Material::Wood,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub id: u32,
    /// The row's centre line, ENU xy, from one end to the other.
    pub line: Vec<Vector2<f64>>,
}

/// A place in a row's planting pattern without its vine (dead, not replanted): the gap an
/// inventory should find.
#[derive(Clone, Debug, PartialEq)]
pub struct MissingVine {
    pub row: u32,
    /// Where the vine would stand, on the row's line, ENU.
    pub base: Vector3<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    pub datum: Datum,
    pub rows: Vec<Row>,
    pub landmarks: Vec<SimLandmark>,
    /// Known for a generated layout; a survey's is empty (a survey lists what stands).
    pub missing_vines: Vec<MissingVine>,
}

/// The knobs of a generated vineyard (a campaign file's `[vineyard]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LayoutParams {
    pub datum: Geodetic,
    pub rows: u32,
    /// Row length, m.
    pub row_length: f64,
    /// Distance between row centre lines, m (≈2.2–2.8).
    pub row_spacing: f64,
    /// Azimuth of the rows, degrees counter-clockwise from east.
    pub row_heading_deg: f64,
    /// Largest sideways bow of a row at its middle, m (0 = straight).
    pub row_bow: f64,
    /// Intermediate pole spacing, m (≈5–6).
    pub pole_spacing: f64,
    /// Trunk spacing, m (≈0.8–1.2).
    pub trunk_spacing: f64,
    /// Position jitter σ along and across the row, m.
    pub jitter: f64,
    /// Probability that an intermediate pole is missing.
    pub missing_pole: f64,
    /// Probability that a pole was replaced by one of another material.
    pub replaced_pole: f64,
    /// Probability that a vine is missing (dead, not replanted).
    pub missing_vine: f64,
    /// Tilt of the anchor posts at the row ends, degrees from vertical, leaning outwards.
    pub anchor_tilt_deg: f64,
}

impl Default for LayoutParams {
    fn default() -> Self {
        LayoutParams {
            datum: Geodetic {
                lat: 44.5,
                lon: 11.35,
                alt: 40.0,
            },
            rows: 4,
            row_length: 100.0,
            row_spacing: 2.5,
            row_heading_deg: 20.0,
            row_bow: 0.4,
            pole_spacing: 5.5,
            trunk_spacing: 1.0,
            jitter: 0.03,
            missing_pole: 0.03,
            replaced_pole: 0.08,
            missing_vine: 0.04,
            anchor_tilt_deg: 25.0,
        }
    }
}

impl LayoutParams {
    /// The same layout for the same parameters and seed, on every machine (ChaCha8 is stable).
    pub fn generate(&self, seed: u64) -> Layout {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let jitter = Normal::new(0.0, self.jitter.max(0.0)).expect("finite σ");
        let heading = self.row_heading_deg.to_radians();
        let along = Vector2::new(heading.cos(), heading.sin());
        let across = Vector2::new(-along.y, along.x);
        let point_at = |row: u32, s: f64, lateral: f64| {
            let bow = self.row_bow * (std::f64::consts::PI * s / self.row_length).sin();
            along * s + across * (row as f64 * self.row_spacing + bow + lateral)
        };
        let mut rows = Vec::new();
        let mut landmarks = Vec::new();
        let mut missing_vines = Vec::new();
        let mut next_id = 0u64;
        for r in 0..self.rows {
            let steps = (self.row_length / 2.0).ceil() as usize;
            rows.push(Row {
                id: r,
                line: (0..=steps)
                    .map(|i| point_at(r, self.row_length * i as f64 / steps as f64, 0.0))
                    .collect(),
            });
            // The vineyard's usual pole material for this row; a replaced pole differs.
            let usual = if r % 2 == 0 {
                Material::Concrete
            } else {
                Material::Wood
            };
            let n_spans = (self.row_length / self.pole_spacing).round().max(1.0) as usize;
            let span = self.row_length / n_spans as f64;
            let mut push = |class,
                            s: f64,
                            axis: Vector3<f64>,
                            height,
                            radius,
                            material,
                            rng: &mut ChaCha8Rng| {
                let p = point_at(r, s + jitter.sample(rng), jitter.sample(rng));
                landmarks.push(SimLandmark {
                    id: next_id,
                    class,
                    row: r,
                    base: Vector3::new(p.x, p.y, 0.0),
                    axis,
                    height,
                    radius,
                    material,
                });
                next_id += 1;
            };
            for k in 0..=n_spans {
                let s = k as f64 * span;
                let is_end = k == 0 || k == n_spans;
                // A missing pole leaves its span's vines in place.
                let missing = !is_end && rng.gen_bool(self.missing_pole);
                let material = if rng.gen_bool(self.replaced_pole) {
                    [Material::Concrete, Material::Wood, Material::Metal]
                        .into_iter()
                        .filter(|m| *m != usual)
                        .nth(rng.gen_range(0..2))
                        .expect("two others")
                } else {
                    usual
                };
                let radius = match material {
                    Material::Metal => 0.025,
                    Material::Wood => 0.05,
                    _ => 0.045,
                };
                let axis = if is_end {
                    // Anchor posts lean outwards, away from the row, to hold the wires' tension.
                    let out = if k == 0 { -along } else { along };
                    let t = self.anchor_tilt_deg.to_radians();
                    Vector3::new(out.x * t.sin(), out.y * t.sin(), t.cos())
                } else {
                    Vector3::z()
                };
                let height = rng.gen_range(1.8..2.1);
                if !missing {
                    push(
                        LandmarkClass::Pole,
                        s,
                        axis,
                        height,
                        radius,
                        material,
                        &mut rng,
                    );
                }
                if k == n_spans {
                    break;
                }
                // Vines fill the span, starting half a spacing after the pole.
                let vines = ((span / self.trunk_spacing).round() as usize).max(1);
                for v in 0..vines {
                    let sv = s + span * (v as f64 + 0.5) / vines as f64;
                    if rng.gen_bool(self.missing_vine) {
                        let p = point_at(r, sv, 0.0);
                        missing_vines.push(MissingVine {
                            row: r,
                            base: Vector3::new(p.x, p.y, 0.0),
                        });
                        continue;
                    }
                    let lean =
                        Vector3::new(rng.gen_range(-0.08..0.08), rng.gen_range(-0.08..0.08), 1.0)
                            .normalize();
                    push(
                        LandmarkClass::Trunk,
                        sv,
                        lean,
                        rng.gen_range(0.6..0.9),
                        rng.gen_range(0.03..0.06),
                        Material::Vine,
                        &mut rng,
                    );
                }
            }
        }
        Layout {
            datum: Datum(self.datum),
            rows,
            landmarks,
            missing_vines,
        }
    }
}

/// What changed in the vineyard since the campaign of its `vineyard_seed` (a campaign file's
/// `[changes]`): a later season of the same rows, as a grower's year changes them. Drawn among
/// the landmarks the camera looks at during the recording (in its field of view, `within_m`
/// in front of it), so that a short campaign sees them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VineyardChanges {
    /// Vines dead and taken out: each leaves a gap.
    pub vines_removed: u32,
    /// Intermediate posts reset `post_move_m` away in a random horizontal direction.
    pub posts_moved: u32,
    pub post_move_m: f64,
    /// Posts added, each midway between two neighbouring vines.
    pub posts_added: u32,
    /// How far in front of the camera (m, along its axis) a landmark in its field of view must
    /// come, at some moment of the recording, to change.
    pub within_m: f64,
}

/// The changes made, for the truth sidecar: ids and ENU positions (m) in the layout's frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ChangeLog {
    pub removed: Vec<ChangedLandmark>,
    pub moved: Vec<MovedLandmark>,
    pub added: Vec<ChangedLandmark>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChangedLandmark {
    pub id: u64,
    pub class: LandmarkClass,
    pub row: u32,
    pub base_enu: [f64; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MovedLandmark {
    pub id: u64,
    pub row: u32,
    pub from_enu: [f64; 3],
    pub to_enu: [f64; 3],
}

impl Default for VineyardChanges {
    fn default() -> Self {
        VineyardChanges {
            vines_removed: 0,
            posts_moved: 0,
            post_move_m: 0.5,
            posts_added: 0,
            // The depth at which the camera still sees trunks and posts clearly.
            within_m: 5.0,
        }
    }
}

impl VineyardChanges {
    pub fn any(&self) -> bool {
        self.vines_removed > 0 || self.posts_moved > 0 || self.posts_added > 0
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SurveyError {
    #[error(transparent)]
    GeoJson(#[from] crate::landmarks::GeoJsonError),
    #[error("{path}: {message}")]
    Unusable { path: String, message: String },
}

impl Layout {
    /// Loose landmarks at `datum`, without rows or gaps (a scene built by hand).
    pub fn of_landmarks(datum: Geodetic, landmarks: Vec<SimLandmark>) -> Layout {
        Layout {
            datum: Datum(datum),
            rows: vec![],
            landmarks,
            missing_vines: vec![],
        }
    }

    /// The vineyard of a survey: exactly its points (ground truth = the survey), rows from the
    /// row property, each row's line fitted through its points (principal axis, ordered along
    /// it), the datum at the points' mean position on the ground.
    pub fn from_survey(
        path: &std::path::Path,
        names: &crate::landmarks::PropertyNames,
    ) -> Result<Layout, SurveyError> {
        let points = crate::landmarks::read_geojson(path, names)?;
        let unusable = |message: String| SurveyError::Unusable {
            path: path.display().to_string(),
            message,
        };
        if points.is_empty() {
            return Err(unusable("no points".into()));
        }
        let n = points.len() as f64;
        let datum = Datum(Geodetic {
            lat: points.iter().map(|p| p.position.lat).sum::<f64>() / n,
            lon: points.iter().map(|p| p.position.lon).sum::<f64>() / n,
            alt: points.iter().map(|p| p.position.alt).sum::<f64>() / n,
        });
        let mut by_row: std::collections::BTreeMap<u32, Vec<&MapPoint>> =
            std::collections::BTreeMap::new();
        for p in &points {
            let row = p.row.ok_or_else(|| {
                unusable(format!(
                    "point {} has no {:?} property; every point needs its row",
                    p.id, names.row
                ))
            })?;
            by_row.entry(row).or_default().push(p);
        }
        let mut rows = Vec::new();
        let mut landmarks = Vec::new();
        for (row, members) in by_row {
            let xy: Vec<Vector2<f64>> = members
                .iter()
                .map(|p| datum.to_enu(&p.position).xy())
                .collect();
            let mean = xy.iter().sum::<Vector2<f64>>() / xy.len() as f64;
            let scatter = xy.iter().fold(nalgebra::Matrix2::zeros(), |m, p| {
                m + (p - mean) * (p - mean).transpose()
            });
            let eigen = scatter.symmetric_eigen();
            let axis: Vector2<f64> = eigen.eigenvectors.column(eigen.eigenvalues.imax()).into();
            let mut order: Vec<usize> = (0..xy.len()).collect();
            order.sort_by(|&a, &b| {
                (xy[a] - mean)
                    .dot(&axis)
                    .total_cmp(&(xy[b] - mean).dot(&axis))
            });
            rows.push(Row {
                id: row,
                line: order.iter().map(|&i| xy[i]).collect(),
            });
            for &i in &order {
                let p = members[i];
                let (height, radius, material) = match p.class {
                    LandmarkClass::Pole => (1.9, 0.045, Material::Concrete),
                    LandmarkClass::Trunk => (0.75, 0.045, Material::Vine),
                };
                landmarks.push(SimLandmark {
                    id: p.id,
                    class: p.class,
                    row,
                    base: Vector3::new(xy[i].x, xy[i].y, 0.0),
                    axis: Vector3::z(),
                    height,
                    radius,
                    material,
                });
            }
        }
        Ok(Layout {
            datum,
            rows,
            landmarks,
            missing_vines: Vec::new(),
        })
    }

    /// The ground truth map: every landmark's base in WGS84.
    pub fn ground_truth(&self) -> Vec<MapPoint> {
        self.landmarks
            .iter()
            .map(|l| MapPoint {
                id: l.id,
                class: l.class,
                row: Some(l.row),
                position: self.datum.to_geodetic(&l.base),
            })
            .collect()
    }

    /// Leans every vertical pole (not the anchor posts, which lean by design) by `rms_deg` RMS
    /// in a random direction: posts rammed into soil give under the wires' tension.
    pub fn lean_poles(&mut self, rms_deg: f64, rng: &mut ChaCha8Rng) {
        if rms_deg == 0.0 {
            return;
        }
        let per_axis = (rms_deg / std::f64::consts::SQRT_2).to_radians();
        for l in self
            .landmarks
            .iter_mut()
            .filter(|l| l.class == LandmarkClass::Pole && l.axis == Vector3::z())
        {
            let tilt = Vector2::new(
                crate::sim::errors::normal(rng),
                crate::sim::errors::normal(rng),
            ) * per_axis;
            l.axis = Vector3::new(tilt.x.tan(), tilt.y.tan(), 1.0).normalize();
        }
    }

    /// Applies `changes` to the landmarks that `near` (horizontal ENU) holds: vines removed
    /// (each becomes a missing vine), intermediate posts moved, posts added between neighbouring
    /// vines (new ids above the largest). Asks for more than there are and gets what there is.
    pub fn change(
        &mut self,
        changes: &VineyardChanges,
        near: impl Fn(Vector2<f64>) -> bool,
        rng: &mut ChaCha8Rng,
    ) -> ChangeLog {
        use rand::seq::SliceRandom;
        let mut log = ChangeLog::default();
        let candidates = |layout: &Layout, wanted: &dyn Fn(&SimLandmark) -> bool| -> Vec<u64> {
            layout
                .landmarks
                .iter()
                .filter(|l| wanted(l) && near(l.base.xy()))
                .map(|l| l.id)
                .collect()
        };
        let index_of = |layout: &Layout, id: u64| layout.landmarks.iter().position(|l| l.id == id);
        // Added posts first, between vines that still stand side by side.
        let trunk = |l: &SimLandmark| l.class == LandmarkClass::Trunk;
        let first_id = self
            .landmarks
            .iter()
            .map(|l| l.id)
            .max()
            .map_or(0, |m| m + 1);
        // The first vine of each pair of neighbours.
        let mut pairs: Vec<u64> = self
            .landmarks
            .windows(2)
            .filter(|w| trunk(&w[0]) && trunk(&w[1]) && w[0].row == w[1].row)
            .filter(|w| (w[0].base - w[1].base).xy().norm() < 1.6 && near(w[0].base.xy()))
            .map(|w| w[0].id)
            .collect();
        pairs.shuffle(rng);
        for (k, a) in pairs
            .into_iter()
            .take(changes.posts_added as usize)
            .enumerate()
        {
            let i = index_of(self, a).expect("a standing vine");
            let (l, next) = (&self.landmarks[i], &self.landmarks[i + 1]);
            let base = (l.base + next.base) / 2.0;
            // Dressed like the row's nearest post.
            let like = self
                .landmarks
                .iter()
                .filter(|p| p.class == LandmarkClass::Pole && p.row == l.row)
                .min_by(|p, q| (p.base - base).norm().total_cmp(&(q.base - base).norm()));
            let post = SimLandmark {
                id: first_id + k as u64,
                class: LandmarkClass::Pole,
                row: l.row,
                base,
                axis: Vector3::z(),
                height: rng.gen_range(1.8..2.1),
                radius: like.map_or(0.04, |p| p.radius),
                material: like.map_or(Material::Wood, |p| p.material),
            };
            log.added.push(ChangedLandmark {
                id: post.id,
                class: post.class,
                row: post.row,
                base_enu: post.base.into(),
            });
            self.landmarks.insert(i + 1, post);
        }
        let added: Vec<u64> = log.added.iter().map(|a| a.id).collect();
        // Intermediate posts: upright (anchors lean out at the row ends), not one just added.
        let mut posts = candidates(self, &|l| {
            l.class == LandmarkClass::Pole
                && l.axis.z > 10f64.to_radians().cos()
                && !added.contains(&l.id)
        });
        posts.shuffle(rng);
        for id in posts.into_iter().take(changes.posts_moved as usize) {
            let i = index_of(self, id).expect("a candidate");
            let l = &mut self.landmarks[i];
            let angle = rng.gen_range(0.0..std::f64::consts::TAU);
            let from = l.base;
            l.base += Vector3::new(angle.cos(), angle.sin(), 0.0) * changes.post_move_m;
            log.moved.push(MovedLandmark {
                id,
                row: l.row,
                from_enu: from.into(),
                to_enu: l.base.into(),
            });
        }
        let mut vines = candidates(self, &trunk);
        vines.shuffle(rng);
        for id in vines.into_iter().take(changes.vines_removed as usize) {
            let l = self
                .landmarks
                .remove(index_of(self, id).expect("a candidate"));
            self.missing_vines.push(MissingVine {
                row: l.row,
                base: Vector3::new(l.base.x, l.base.y, 0.0),
            });
            log.removed.push(ChangedLandmark {
                id,
                class: l.class,
                row: l.row,
                base_enu: l.base.into(),
            });
        }
        log
    }

    /// Stands every landmark on `terrain`: its base at the ground's height there.
    pub fn drape(&mut self, terrain: &crate::sim::terrain::Terrain) {
        for l in &mut self.landmarks {
            l.base.z = terrain.height(l.base.xy());
        }
    }

    /// The ground truth as a survey of it reads: each landmark's base (RTK) or top (aerial
    /// imagery) with the survey's error, in WGS84.
    pub fn surveyed(
        &self,
        survey: &crate::sim::errors::SurveyErrors,
        rng: &mut ChaCha8Rng,
    ) -> Vec<MapPoint> {
        use crate::sim::errors::{normal, SurveyModel};
        self.landmarks
            .iter()
            .map(|l| {
                let point = match survey.model {
                    SurveyModel::Exact => l.base,
                    SurveyModel::RtkBase => {
                        l.base
                            + Vector3::new(normal(rng), normal(rng), 1.5 * normal(rng))
                                * survey.sigma_m
                    }
                    SurveyModel::AerialTop => {
                        l.base
                            + l.axis * (l.height / l.axis.z)
                            + Vector3::new(normal(rng), normal(rng), 2.0 * normal(rng))
                                * survey.sigma_m
                    }
                };
                MapPoint {
                    id: l.id,
                    class: l.class,
                    row: Some(l.row),
                    position: self.datum.to_geodetic(&point),
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spacings(layout: &Layout, class: LandmarkClass, row: u32) -> Vec<f64> {
        let pts: Vec<Vector3<f64>> = layout
            .landmarks
            .iter()
            .filter(|l| l.class == class && l.row == row)
            .map(|l| l.base)
            .collect();
        pts.windows(2).map(|w| (w[1] - w[0]).norm()).collect()
    }

    #[test]
    fn rows_poles_and_trunks_are_where_the_parameters_say() {
        let params = LayoutParams {
            missing_pole: 0.0,
            missing_vine: 0.0,
            ..LayoutParams::default()
        };
        let layout = params.generate(1);
        assert_eq!(layout.rows.len(), 4);
        // 100 m / 5.5 m → 18 spans of 5.556 m: 19 poles per row, 6 vines per span (0.926 m).
        for row in 0..4 {
            let poles = spacings(&layout, LandmarkClass::Pole, row);
            assert_eq!(poles.len(), 18, "row {row}");
            let mean = poles.iter().sum::<f64>() / poles.len() as f64;
            assert!(
                (mean - 100.0 / 18.0).abs() < 0.02,
                "row {row}: mean pole spacing {mean}"
            );
            let trunks = spacings(&layout, LandmarkClass::Trunk, row);
            assert_eq!(trunks.len() + 1, 18 * 6);
        }
        // Rows are 2.5 m apart across the row direction (bow and jitter aside).
        let heading = 20f64.to_radians();
        let across = Vector2::new(-heading.sin(), heading.cos());
        let offset = |l: &SimLandmark| Vector2::new(l.base.x, l.base.y).dot(&across);
        let first_pole = |row| {
            layout
                .landmarks
                .iter()
                .find(|l| l.row == row && l.class == LandmarkClass::Pole)
                .unwrap()
        };
        assert!((offset(first_pole(1)) - offset(first_pole(0)) - 2.5).abs() < 0.15);
        // End posts lean outwards by 25°; intermediate poles stand upright.
        let p = first_pole(0);
        assert!((p.axis.z.acos().to_degrees() - 25.0).abs() < 1e-9);
        assert!(
            Vector2::new(p.axis.x, p.axis.y).dot(&Vector2::new(heading.cos(), heading.sin())) < 0.0
        );
    }

    #[test]
    fn the_same_seed_gives_the_same_vineyard_and_another_seed_another() {
        let params = LayoutParams::default();
        assert_eq!(params.generate(42), params.generate(42));
        assert_ne!(params.generate(42), params.generate(43));
        let missing = params.generate(42).landmarks.len();
        let full = LayoutParams {
            missing_pole: 0.0,
            missing_vine: 0.0,
            ..params.clone()
        }
        .generate(42)
        .landmarks
        .len();
        assert!(missing < full, "gaps remove landmarks: {missing} vs {full}");
        // Gaps are single missing vines or poles, never whole spans: no two neighbouring trunks
        // are more than two spacings and a bit apart.
        let layout = params.generate(42);
        for row in 0..params.rows {
            let worst = spacings(&layout, LandmarkClass::Trunk, row)
                .into_iter()
                .fold(0.0, f64::max);
            assert!(
                worst < 3.2 * params.trunk_spacing,
                "row {row}: a {worst:.2} m gap between trunks"
            );
        }
    }

    #[test]
    fn a_surveyed_vineyard_is_simulated_with_exactly_its_points() {
        // Survey the generated vineyard, then rebuild it from the survey file.
        let original = LayoutParams::default().generate(9);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("survey.geojson");
        std::fs::write(
            &path,
            crate::landmarks::to_geojson(
                &original.ground_truth(),
                |_| Default::default(),
                Default::default(),
            ),
        )
        .unwrap();
        let names = crate::landmarks::PropertyNames::default();
        let surveyed = Layout::from_survey(&path, &names).unwrap();
        assert_eq!(surveyed.rows.len(), 4);
        let mut gt = surveyed.ground_truth();
        let mut want = original.ground_truth();
        gt.sort_by_key(|p| p.id);
        want.sort_by_key(|p| p.id);
        assert_eq!(gt.len(), want.len());
        for (a, b) in gt.iter().zip(&want) {
            assert_eq!((a.id, a.class, a.row), (b.id, b.class, b.row));
            // The survey file holds positions to 1e-9° (0.1 mm on the ground).
            let d = surveyed.datum.to_enu(&a.position) - surveyed.datum.to_enu(&b.position);
            assert!(d.xy().norm() < 1.5e-4, "{} moved {d}", a.id);
        }
        // Each row's line runs along the rows' 20° heading.
        let line = &surveyed.rows[0].line;
        let dir = (line[line.len() - 1] - line[0]).normalize();
        assert!(
            dir.dot(&Vector2::new(
                20f64.to_radians().cos(),
                20f64.to_radians().sin()
            ))
            .abs()
                > 0.999
        );

        let no_rows = r#"{"type":"FeatureCollection","features":[{"type":"Feature","geometry":{"type":"Point","coordinates":[11.5,44.5]},"properties":{"class":"pole"}}]}"#;
        std::fs::write(&path, no_rows).unwrap();
        let e = Layout::from_survey(&path, &names).unwrap_err().to_string();
        assert!(
            e.contains("survey.geojson") && e.contains("every point needs its row"),
            "{e}"
        );
    }

    #[test]
    fn ground_truth_is_the_landmark_bases_in_wgs84() {
        let layout = LayoutParams::default().generate(3);
        let gt = layout.ground_truth();
        assert_eq!(gt.len(), layout.landmarks.len());
        for (p, l) in gt.iter().zip(&layout.landmarks) {
            assert!((layout.datum.to_enu(&p.position) - l.base).norm() < 1e-6);
        }
    }

    #[test]
    fn changes_remove_vines_move_and_add_posts_near_the_traverse_only() {
        let before = LayoutParams::default().generate(3);
        let changes = VineyardChanges {
            vines_removed: 5,
            posts_moved: 3,
            post_move_m: 0.5,
            posts_added: 2,
            within_m: 4.0,
        };
        // "The traverse": the first 30 m of the vineyard along the rows (heading 20°).
        let along = Vector2::new(20f64.to_radians().cos(), 20f64.to_radians().sin());
        let near = |p: Vector2<f64>| p.dot(&along) < 30.0;
        let mut after = before.clone();
        let log = after.change(&changes, near, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(
            (log.removed.len(), log.moved.len(), log.added.len()),
            (5, 3, 2)
        );
        let by_id = |l: &Layout, id: u64| l.landmarks.iter().find(|x| x.id == id).cloned();
        for r in &log.removed {
            assert_eq!(r.class, LandmarkClass::Trunk);
            assert!(by_id(&after, r.id).is_none(), "vine {} still stands", r.id);
            assert!(near(Vector2::new(r.base_enu[0], r.base_enu[1])));
            assert!(after
                .missing_vines
                .iter()
                .any(|m| (m.base.xy() - Vector2::new(r.base_enu[0], r.base_enu[1])).norm() < 1e-9));
        }
        for m in &log.moved {
            let (was, is) = (by_id(&before, m.id).unwrap(), by_id(&after, m.id).unwrap());
            assert_eq!(was.class, LandmarkClass::Pole);
            assert!(was.axis.z > 0.98, "an intermediate post, not an anchor");
            assert!(((is.base - was.base).xy().norm() - 0.5).abs() < 1e-12);
            assert_eq!(is.base.z, was.base.z);
            assert!(near(was.base.xy()));
        }
        let top = before.landmarks.iter().map(|l| l.id).max().unwrap();
        for a in &log.added {
            assert!(a.id > top, "a new id");
            let i = after.landmarks.iter().position(|l| l.id == a.id).unwrap();
            let (prev, next) = (&after.landmarks[i - 1], &after.landmarks[i + 1]);
            assert!(prev.class == LandmarkClass::Trunk && next.class == LandmarkClass::Trunk);
            assert_eq!((prev.row, next.row), (a.row, a.row));
            let mid = (prev.base + next.base) / 2.0;
            assert!(
                (after.landmarks[i].base - mid).norm() < 1e-12,
                "midway between two vines"
            );
        }
        // Nothing else changed.
        let changed: Vec<u64> = log.moved.iter().map(|m| m.id).collect();
        let unchanged = before
            .landmarks
            .iter()
            .filter(|l| !changed.contains(&l.id) && !log.removed.iter().any(|r| r.id == l.id));
        for l in unchanged {
            assert_eq!(by_id(&after, l.id).as_ref(), Some(l));
        }
        assert_eq!(
            after.landmarks.len(),
            before.landmarks.len() - 5 + 2,
            "5 removed, 2 added"
        );
        // The same stream, the same changes.
        let mut again = before.clone();
        assert_eq!(
            again.change(&changes, near, &mut ChaCha8Rng::seed_from_u64(1)),
            log
        );
        assert_eq!(again, after);
    }
}
