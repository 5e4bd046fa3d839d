//! One map from several campaigns' maps of one vineyard, oldest first.
//!
//! Map by map: its datum offset to the landmarks merged so far ([`super::align`]); per class the
//! optimal one-to-one assignment within the class's gate; each pair fused by its σ (the
//! information-weighted mean, east and north apart, as the maps give σ per axis); an unpaired
//! landmark joins as a new one. A pair that [`MoveTest`] says moved is not averaged: the later
//! map's point replaces it (the vineyard as it is now), and it is counted.
//!
//! Each campaign's RTK base (or survey) puts its map off by its own datum error. Aligned to the
//! first map, the merged map keeps the first campaign's error; [`MergeFrame::Mean`] shifts it to
//! the mean of the maps' datums instead, whose error is the campaigns' errors averaged (1/√n of
//! one, if independent). A fused point's σ is its information's: what the maps' σ say, no more.
//!
//! Positions are fused rather than the campaigns' graphs re-optimised together: the maps are all
//! a merge needs, from whatever tool made them.

use nalgebra::{Vector2, Vector3};
use serde::Serialize;

use super::align::{align, shifted, AlignError, AlignParams, Alignment};
use super::{associate, ClassGates, MoveTest, SeasonLandmark};
use crate::landmarks::LandmarkClass;

/// Which frame the merged map is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum MergeFrame {
    /// The mean of the maps' datums.
    Mean,
    /// The first map's.
    First,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MergeParams {
    pub gates: ClassGates,
    pub moved: MoveTest,
    /// None: the maps share their datum as they are.
    pub align: Option<AlignParams>,
    pub frame: MergeFrame,
}

/// A landmark of the merged map.
#[derive(Clone, Debug, PartialEq)]
pub struct MergedLandmark {
    pub class: LandmarkClass,
    pub enu: Vector3<f64>,
    /// σ east and north, m.
    pub sigma: Vector2<f64>,
    /// (map index, the landmark's id in that map) of every map point fused into it.
    pub sources: Vec<(usize, u64)>,
}

/// What one map added to the merge.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MapMerge {
    /// The shift that brought it onto the first map (None for the first, or unaligned).
    pub alignment: Option<Alignment>,
    pub landmarks: usize,
    /// Its landmarks fused with one merged before it, joined as new ones, and paired with one
    /// that had moved (the merged point replaced by this map's).
    pub fused: usize,
    pub joined: usize,
    pub moved: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Merged {
    pub landmarks: Vec<MergedLandmark>,
    pub maps: Vec<MapMerge>,
    /// The shift from the first map's frame to the merged map's, m.
    pub frame_shift: Vector2<f64>,
}

/// A merged landmark's information: Σ 1/σ² per axis and the weighted sums of its coordinates
/// (the height weighted by the mean of the two axes' weights).
#[derive(Clone, Debug)]
struct Fusion {
    class: LandmarkClass,
    information: Vector2<f64>,
    weighted: Vector2<f64>,
    height_weight: f64,
    height: f64,
    sources: Vec<(usize, u64)>,
}

impl Fusion {
    fn new(map: usize, l: &SeasonLandmark) -> Fusion {
        let mut f = Fusion {
            class: l.class,
            information: Vector2::zeros(),
            weighted: Vector2::zeros(),
            height_weight: 0.0,
            height: 0.0,
            sources: Vec::new(),
        };
        f.add(map, l);
        f
    }

    fn add(&mut self, map: usize, l: &SeasonLandmark) {
        let w = l.sigma.map(|s| 1.0 / (s * s));
        self.information += w;
        self.weighted += l.xy().component_mul(&w);
        let wh = (w.x + w.y) / 2.0;
        self.height_weight += wh;
        self.height += wh * l.enu.z;
        self.sources.push((map, l.id));
    }

    /// The later map's point in place of the fused one, keeping the record of the earlier.
    fn replace(&mut self, map: usize, l: &SeasonLandmark) {
        let sources = std::mem::take(&mut self.sources);
        *self = Fusion::new(map, l);
        self.sources = sources;
        self.sources.push((map, l.id));
        self.sources.dedup();
    }

    fn landmark(&self) -> SeasonLandmark {
        let xy = self.weighted.component_div(&self.information);
        SeasonLandmark {
            id: 0,
            class: self.class,
            enu: Vector3::new(xy.x, xy.y, self.height / self.height_weight),
            sigma: self.information.map(|i| 1.0 / i.sqrt()),
        }
    }
}

/// Merges `maps` (oldest first), each in the ENU frame of the first map's datum.
pub fn merge(
    maps: &[Vec<SeasonLandmark>],
    params: &MergeParams,
) -> Result<Merged, (usize, AlignError)> {
    let mut fused: Vec<Fusion> = Vec::new();
    let mut reports = Vec::with_capacity(maps.len());
    let mut offsets = Vec::with_capacity(maps.len());
    for (k, map) in maps.iter().enumerate() {
        let so_far: Vec<SeasonLandmark> = fused.iter().map(Fusion::landmark).collect();
        let alignment = match &params.align {
            Some(a) if k > 0 => Some(align(&so_far, map, a).map_err(|e| (k, e))?),
            _ => None,
        };
        let offset = alignment.map_or_else(Vector2::zeros, |a| a.offset());
        offsets.push(offset);
        let map = shifted(map, offset);
        let pairs = associate(&so_far, &map, &params.gates).map_err(|e| (k, e.into()))?;
        let mut paired = vec![false; map.len()];
        let mut report = MapMerge {
            alignment,
            landmarks: map.len(),
            fused: 0,
            joined: 0,
            moved: 0,
        };
        for &(i, j) in &pairs {
            paired[j] = true;
            if params.moved.test(&so_far[i], &map[j]).2 {
                fused[i].replace(k, &map[j]);
                report.moved += 1;
            } else {
                fused[i].add(k, &map[j]);
                report.fused += 1;
            }
        }
        for (_, l) in map.iter().enumerate().filter(|(j, _)| !paired[*j]) {
            fused.push(Fusion::new(k, l));
            report.joined += 1;
        }
        reports.push(report);
    }
    let frame_shift = match params.frame {
        MergeFrame::Mean if !offsets.is_empty() => {
            -offsets.iter().sum::<Vector2<f64>>() / offsets.len() as f64
        }
        _ => Vector2::zeros(),
    };
    let landmarks = fused
        .iter()
        .map(|f| {
            let l = f.landmark();
            MergedLandmark {
                class: l.class,
                enu: l.enu + frame_shift.push(0.0),
                sigma: l.sigma,
                sources: f.sources.clone(),
            }
        })
        .collect();
    Ok(Merged {
        landmarks,
        maps: reports,
        frame_shift,
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::landmark;
    use super::*;
    use LandmarkClass::{Pole, Trunk};

    fn params(frame: MergeFrame) -> MergeParams {
        MergeParams {
            gates: ClassGates {
                pole: 1.0,
                trunk: 0.5,
            },
            moved: MoveTest::new(0.999, 0.2),
            align: Some(AlignParams {
                max_offset: 1.0,
                tolerance: 0.2,
                min_support: 3,
            }),
            frame,
        }
    }

    /// Vines every metre at 0..n m east, a post at 2.5 m.
    fn row(n: u64, north: f64, sigma: f64) -> Vec<SeasonLandmark> {
        let mut out: Vec<SeasonLandmark> = (0..n)
            .map(|k| {
                let mut l = landmark(k, Trunk, k as f64, north);
                l.sigma = Vector2::new(sigma, sigma);
                l
            })
            .collect();
        let mut pole = landmark(99, Pole, 2.5, north);
        pole.sigma = Vector2::new(sigma, sigma);
        out.push(pole);
        out
    }

    #[test]
    fn fuses_by_information_and_sets_the_frame_between_the_datums() {
        // Map 0 on its datum, σ 2 cm; map 1 on a datum 10 cm north, σ 4 cm, and it saw two vines
        // more along the row.
        let a = row(6, 0.0, 0.02);
        let b = row(8, 0.10, 0.04);
        let merged = merge(&[a.clone(), b.clone()], &params(MergeFrame::First)).unwrap();
        assert_eq!(
            merged.landmarks.len(),
            9,
            "6 vines and a post fused, 2 vines joined"
        );
        let m1 = &merged.maps[1];
        assert_eq!((m1.fused, m1.joined, m1.moved), (7, 2, 0));
        assert!((m1.alignment.unwrap().offset() - Vector2::new(0.0, -0.10)).norm() < 1e-9);
        let fused = &merged.landmarks[0];
        assert_eq!(fused.sources, [(0, 0), (1, 0)]);
        // 1/σ² = 1/0.02² + 1/0.04² → σ = 0.02 · 0.04 / √(0.02² + 0.04²) = 1.789 cm.
        assert!(
            (fused.sigma.x - 0.0178885).abs() < 1e-6,
            "{:?}",
            fused.sigma
        );
        // In the first map's frame both points are at 0 north.
        assert!(fused.enu.y.abs() < 1e-9);

        // In the mean frame, everything moves half the offset: 5 cm north.
        let mean = merge(&[a, b], &params(MergeFrame::Mean)).unwrap();
        assert!((mean.frame_shift - Vector2::new(0.0, 0.05)).norm() < 1e-9);
        assert!((mean.landmarks[0].enu.y - 0.05).abs() < 1e-9);
    }

    #[test]
    fn a_moved_post_takes_the_later_position() {
        let a = row(6, 0.0, 0.02);
        let mut b = row(6, 0.0, 0.02);
        b.last_mut().unwrap().enu.x += 0.6;
        let merged = merge(&[a, b], &params(MergeFrame::First)).unwrap();
        assert_eq!(merged.maps[1].moved, 1);
        let pole = merged.landmarks.iter().find(|l| l.class == Pole).unwrap();
        assert!((pole.enu.x - 3.1).abs() < 1e-9, "{pole:?}");
        assert_eq!(pole.sources, [(0, 99), (1, 99)]);
        assert!(
            (pole.sigma.x - 0.02).abs() < 1e-12,
            "its own σ, not a fused one"
        );
    }
}
