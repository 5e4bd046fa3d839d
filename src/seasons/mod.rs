//! One vineyard's maps from several campaigns: brought into one frame ([`align`]), compared
//! ([`diff`]: what was added, removed and moved) and fused into one map ([`merge`]).
//!
//! The skeletal structure of a vineyard is permanent, so two campaigns' maps of it differ by
//! three things only: the datum (each campaign's RTK base or its survey is off by centimetres, or
//! by metres when the base was set up elsewhere), each landmark's estimation error (its σ), and
//! the grower's changes. Every step here keeps the three apart.

pub mod align;
pub mod diff;
pub mod merge;
pub mod recording;
pub mod sightline;

use nalgebra::{Vector2, Vector3};

use crate::geo::Datum;
use crate::landmarks::{LandmarkClass, MapFile};

/// A landmark of one season's map, in the ENU frame the maps are compared in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeasonLandmark {
    /// Its id in its own map.
    pub id: u64,
    pub class: LandmarkClass,
    pub enu: Vector3<f64>,
    /// σ east and north, m.
    pub sigma: Vector2<f64>,
}

impl SeasonLandmark {
    pub fn xy(&self) -> Vector2<f64> {
        self.enu.xy()
    }
}

/// A map file's landmarks in the ENU frame of `datum`; σ from the file, else `default_sigma`
/// (a survey's file gives none).
pub fn season_landmarks(file: &MapFile, datum: &Datum, default_sigma: f64) -> Vec<SeasonLandmark> {
    file.points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let (e, n) = file
                .sigmas
                .get(i)
                .copied()
                .flatten()
                .unwrap_or((default_sigma, default_sigma));
            SeasonLandmark {
                id: p.id,
                class: p.class,
                enu: datum.to_enu(&p.position),
                sigma: Vector2::new(e, n),
            }
        })
        .collect()
}

/// How far apart two maps' points of one landmark may be, per class, m: the paper's merge
/// distances (a trunk's neighbour stands a vine spacing away, a pole's several).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ClassGates {
    pub pole: f64,
    pub trunk: f64,
}

impl ClassGates {
    pub fn of(&self, class: LandmarkClass) -> f64 {
        match class {
            LandmarkClass::Pole => self.pole,
            LandmarkClass::Trunk => self.trunk,
        }
    }
}

/// The classes in the order the results list them.
pub const CLASSES: [LandmarkClass; 2] = [LandmarkClass::Pole, LandmarkClass::Trunk];

/// When two maps' points of one landmark are too far apart for their σ to explain: the
/// squared Mahalanobis distance of their difference beyond the χ² quantile (2 degrees of freedom)
/// and the distance beyond a floor, since a map's σ says its noise and not its bias.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MoveTest {
    /// χ²₂ quantile of the squared Mahalanobis distance: −2 ln(1 − p).
    pub chi2: f64,
    /// m.
    pub min_distance: f64,
}

impl MoveTest {
    pub fn new(probability: f64, min_distance: f64) -> MoveTest {
        MoveTest {
            chi2: -2.0 * (1.0 - probability).ln(),
            min_distance,
        }
    }

    /// The distance and squared Mahalanobis distance between `a` and `b`, and whether they say
    /// the landmark moved.
    pub fn test(&self, a: &SeasonLandmark, b: &SeasonLandmark) -> (f64, f64, bool) {
        let d = b.xy() - a.xy();
        let variance = a.sigma.component_mul(&a.sigma) + b.sigma.component_mul(&b.sigma);
        let mahalanobis = d.x * d.x / variance.x + d.y * d.y / variance.y;
        let distance = d.norm();
        (
            distance,
            mahalanobis,
            distance > self.min_distance && mahalanobis > self.chi2,
        )
    }
}

/// The optimal one-to-one assignment of `a` to `b` class by class within the class's gate:
/// (index in a, index in b), in a's order.
pub fn associate(
    a: &[SeasonLandmark],
    b: &[SeasonLandmark],
    gates: &ClassGates,
) -> Result<Vec<(usize, usize)>, crate::landmarks::AssignmentError> {
    let mut pairs = Vec::new();
    for class in CLASSES {
        let (ia, pa) = of_class(a, class);
        let (ib, pb) = of_class(b, class);
        for (i, j, _) in crate::landmarks::assign(&pa, &pb, gates.of(class))? {
            pairs.push((ia[i], ib[j]));
        }
    }
    pairs.sort_unstable();
    Ok(pairs)
}

/// The indices and horizontal positions of `landmarks` of `class`.
fn of_class(landmarks: &[SeasonLandmark], class: LandmarkClass) -> (Vec<usize>, Vec<Vector2<f64>>) {
    landmarks
        .iter()
        .enumerate()
        .filter(|(_, l)| l.class == class)
        .map(|(i, l)| (i, l.xy()))
        .unzip()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A landmark at (e, n) with 3 cm σ.
    pub fn landmark(id: u64, class: LandmarkClass, e: f64, n: f64) -> SeasonLandmark {
        SeasonLandmark {
            id,
            class,
            enu: Vector3::new(e, n, 0.0),
            sigma: Vector2::new(0.03, 0.03),
        }
    }

    #[test]
    fn a_move_is_beyond_both_the_joint_sigma_and_the_floor() {
        let test = MoveTest::new(0.99, 0.2);
        assert!((test.chi2 - 9.2103).abs() < 1e-3, "χ²₂(0.99) = 9.21");
        let a = landmark(0, LandmarkClass::Pole, 0.0, 0.0);
        // Joint σ per axis √2 · 3 cm = 4.24 cm: 0.15 m is 12.5 in χ² but under the floor.
        let (d, m, moved) = test.test(&a, &landmark(1, LandmarkClass::Pole, 0.15, 0.0));
        assert!((d - 0.15).abs() < 1e-12 && (m - 12.5).abs() < 1e-9 && !moved);
        assert!(test.test(&a, &landmark(1, LandmarkClass::Pole, 0.0, 0.3)).2);
        // A σ of 0.2 m explains 0.3 m (χ² = 0.3² / 0.08 = 1.125).
        let mut loose = landmark(1, LandmarkClass::Pole, 0.3, 0.0);
        loose.sigma = Vector2::new(0.2, 0.2);
        let mut a_loose = a;
        a_loose.sigma = loose.sigma;
        assert!(!test.test(&a_loose, &loose).2);
    }

    #[test]
    fn association_keeps_the_classes_apart() {
        let a = [
            landmark(0, LandmarkClass::Trunk, 0.0, 0.0),
            landmark(1, LandmarkClass::Pole, 0.5, 0.0),
        ];
        // b's trunk stands where a's pole is, and b's pole 0.9 m from a's pole.
        let b = [
            landmark(0, LandmarkClass::Trunk, 0.48, 0.0),
            landmark(1, LandmarkClass::Pole, 1.4, 0.0),
        ];
        let gates = ClassGates {
            pole: 1.0,
            trunk: 0.5,
        };
        assert_eq!(associate(&a, &b, &gates).unwrap(), [(0, 0), (1, 1)]);
        let tight = ClassGates {
            pole: 0.5,
            trunk: 0.3,
        };
        assert!(associate(&a, &b, &tight).unwrap().is_empty());
    }
}
