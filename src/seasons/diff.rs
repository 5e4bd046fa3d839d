//! What changed between two maps of one vineyard: each landmark of the old map and of the new
//! one is unchanged, moved, removed, added, or outside what the other campaign mapped.
//!
//! 1. The new map is brought onto the old one's datum ([`super::align`]).
//! 2. Per class, the optimal one-to-one assignment within the class's gate pairs the maps'
//!    landmarks; a pair is a **move** when [`MoveTest`] says their σ cannot explain the distance.
//! 3. A landmark left unpaired is a change only where the other campaign mapped: when the other
//!    map has landmarks in the same row within `coverage` on both sides of it along the row.
//!    Else it is **outside** (a stretch one of the campaigns never faced), neither a change nor a
//!    confirmation.
//!
//! The rows are found on both maps together ([`crate::mapping::rows`]), so the row numbers of a
//! change report are the same for both maps.
//!
//! A map holds what its campaign detected, so a trunk the new campaign missed among the leaves
//! is, to the maps, a removed vine: the change report is what the two maps say, and its false
//! changes on two campaigns of an unchanged vineyard are measured (docs/results.md).

use nalgebra::Vector2;
use serde::Serialize;

use super::align::{align, shifted, AlignError, AlignParams, Alignment};
use super::{associate, ClassGates, MoveTest, SeasonLandmark};
use crate::landmarks::LandmarkClass;
use crate::mapping::rows::{assign_rows, RowParams};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiffParams {
    pub gates: ClassGates,
    pub moved: MoveTest,
    /// Along the row, how far the other map's nearest landmark on each side may be for a
    /// landmark's place to count as mapped by it, m.
    pub coverage: f64,
    /// How far across the row a landmark may stand and be in it, for the coverage, m.
    pub lateral: f64,
    pub rows: RowParams,
    /// None: the maps share their datum as they are.
    pub align: Option<AlignParams>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Change {
    Unchanged,
    Moved,
    Removed,
    Added,
    /// In one map, on a stretch the other did not map.
    Outside,
}

impl Change {
    pub const ALL: [Change; 5] = [
        Change::Unchanged,
        Change::Moved,
        Change::Removed,
        Change::Added,
        Change::Outside,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Change::Unchanged => "unchanged",
            Change::Moved => "moved",
            Change::Removed => "removed",
            Change::Added => "added",
            Change::Outside => "outside",
        }
    }
}

/// One line of the change report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiffEntry {
    pub change: Change,
    pub class: LandmarkClass,
    pub row: Option<u32>,
    /// Its index in the old map, and in the new one.
    pub old: Option<usize>,
    pub new: Option<usize>,
    /// The old map's point, and the new map's (aligned), ENU of the old map's datum, m.
    pub old_xy: Option<Vector2<f64>>,
    pub new_xy: Option<Vector2<f64>>,
    /// Of a pair: the distance between the two maps' points, m, and its squared Mahalanobis
    /// distance.
    pub distance: Option<f64>,
    pub mahalanobis: Option<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Diff {
    /// The shift added to the new map, when estimated.
    pub alignment: Option<Alignment>,
    /// The rows' azimuth, rad counter-clockwise from east ([`crate::mapping::rows`]).
    pub azimuth: f64,
    /// The old map's landmarks in its order (paired, removed, outside), then the new map's
    /// unpaired ones in theirs.
    pub entries: Vec<DiffEntry>,
}

impl DiffEntry {
    /// Where it stands now (the new map's point), else where it stood.
    pub fn position(&self) -> Vector2<f64> {
        self.new_xy
            .or(self.old_xy)
            .expect("every entry has a point")
    }
}

impl Diff {
    /// How many entries of `class` say `change`.
    pub fn count(&self, class: LandmarkClass, change: Change) -> usize {
        self.entries
            .iter()
            .filter(|e| e.class == class && e.change == change)
            .count()
    }
}

/// Compares `new` with `old`, both in the ENU frame of the old map's datum.
pub fn diff(
    old: &[SeasonLandmark],
    new: &[SeasonLandmark],
    params: &DiffParams,
) -> Result<Diff, AlignError> {
    let alignment = params
        .align
        .as_ref()
        .map(|a| align(old, new, a))
        .transpose()?;
    let new = match &alignment {
        Some(a) => shifted(new, a.offset()),
        None => new.to_vec(),
    };
    let pairs = associate(old, &new, &params.gates)?;
    let mut new_of_old = vec![None; old.len()];
    let mut paired_new = vec![false; new.len()];
    for &(i, j) in &pairs {
        new_of_old[i] = Some(j);
        paired_new[j] = true;
    }
    let xy: Vec<Vector2<f64>> = old.iter().chain(&new).map(SeasonLandmark::xy).collect();
    let rows = assign_rows(&xy, &params.rows);
    let along = Vector2::new(rows.azimuth.cos(), rows.azimuth.sin());
    let (old_rows, new_rows) = rows.rows.split_at(old.len());
    let covered = |p: Vector2<f64>,
                   row: Option<u32>,
                   other: &[SeasonLandmark],
                   other_rows: &[Option<u32>]| {
        let (mut before, mut after) = (false, false);
        for (q, q_row) in other.iter().zip(other_rows) {
            let d = q.xy() - p;
            let s = d.dot(&along);
            let in_row = match row {
                Some(r) => *q_row == Some(r),
                None => (d - along * s).norm() <= params.lateral,
            };
            if in_row && s.abs() <= params.coverage {
                before |= s < 0.0;
                after |= s > 0.0;
            }
        }
        before && after
    };
    let mut entries = Vec::with_capacity(old.len() + new.len());
    for (i, a) in old.iter().enumerate() {
        let entry = match new_of_old[i] {
            Some(j) => {
                let (distance, mahalanobis, moved) = params.moved.test(a, &new[j]);
                DiffEntry {
                    change: if moved {
                        Change::Moved
                    } else {
                        Change::Unchanged
                    },
                    class: a.class,
                    row: old_rows[i],
                    old: Some(i),
                    new: Some(j),
                    old_xy: Some(a.xy()),
                    new_xy: Some(new[j].xy()),
                    distance: Some(distance),
                    mahalanobis: Some(mahalanobis),
                }
            }
            None => DiffEntry {
                change: if covered(a.xy(), old_rows[i], &new, new_rows) {
                    Change::Removed
                } else {
                    Change::Outside
                },
                class: a.class,
                row: old_rows[i],
                old: Some(i),
                new: None,
                old_xy: Some(a.xy()),
                new_xy: None,
                distance: None,
                mahalanobis: None,
            },
        };
        entries.push(entry);
    }
    for (j, b) in new.iter().enumerate().filter(|(j, _)| !paired_new[*j]) {
        entries.push(DiffEntry {
            change: if covered(b.xy(), new_rows[j], old, old_rows) {
                Change::Added
            } else {
                Change::Outside
            },
            class: b.class,
            row: new_rows[j],
            old: None,
            new: Some(j),
            old_xy: None,
            new_xy: Some(b.xy()),
            distance: None,
            mahalanobis: None,
        });
    }
    Ok(Diff {
        alignment,
        azimuth: rows.azimuth,
        entries,
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::landmark;
    use super::*;
    use LandmarkClass::{Pole, Trunk};

    /// One row due east: vines every metre from 0 to 20 m, posts at 0.5, 5.5, 10.5, 15.5 m.
    fn row() -> Vec<SeasonLandmark> {
        let mut out: Vec<SeasonLandmark> = (0..=20)
            .map(|k| landmark(k, Trunk, k as f64, 0.0))
            .collect();
        for (k, e) in [0.5, 5.5, 10.5, 15.5].into_iter().enumerate() {
            out.push(landmark(100 + k as u64, Pole, e, 0.0));
        }
        out
    }

    fn params(align: Option<AlignParams>) -> DiffParams {
        DiffParams {
            gates: ClassGates {
                pole: 1.0,
                trunk: 0.5,
            },
            moved: MoveTest::new(0.999, 0.2),
            coverage: 2.5,
            lateral: 0.6,
            rows: RowParams {
                gap: 0.8,
                min_landmarks: 3,
            },
            align,
        }
    }

    fn by_id(d: &Diff, old: &[SeasonLandmark], new: &[SeasonLandmark], change: Change) -> Vec<u64> {
        d.entries
            .iter()
            .filter(|e| e.change == change)
            .map(|e| match (e.old, e.new) {
                (Some(i), _) => old[i].id,
                (None, Some(j)) => new[j].id,
                (None, None) => unreachable!("every entry has a landmark"),
            })
            .collect()
    }

    #[test]
    fn removed_moved_added_and_outside_as_built() {
        let old = row();
        let mut new: Vec<SeasonLandmark> = row()
            .into_iter()
            // Vine 7 taken out; the new campaign stopped at 17 m, so vines 18–20 are outside.
            .filter(|l| l.id != 7 && !(l.class == Trunk && l.id > 17))
            .collect();
        // Post 101 reset 0.5 m along the row, post 102 by 8 cm (within the floor: unchanged).
        for l in &mut new {
            match l.id {
                101 => l.enu.x += 0.5,
                102 => l.enu.y += 0.08,
                _ => {}
            }
        }
        // A post added between vines 12 and 13, and a trunk 3 m beyond the old map's end.
        new.push(landmark(200, Pole, 12.5, 0.0));
        new.push(landmark(201, Trunk, 23.0, 0.0));
        // The new datum 12 cm east and 30 cm north of the old.
        let new: Vec<SeasonLandmark> = shifted(&new, Vector2::new(0.12, 0.3));
        let align = AlignParams {
            max_offset: 1.0,
            tolerance: 0.2,
            min_support: 5,
        };
        let d = diff(&old, &new, &params(Some(align))).unwrap();
        let a = d.alignment.unwrap();
        // Post 102's 8 cm is within the alignment's tolerance, so it pulls the shift by ≈ 4 mm.
        assert!(
            (a.offset() - Vector2::new(-0.12, -0.3)).norm() < 0.01,
            "{a:?}"
        );
        assert_eq!(by_id(&d, &old, &new, Change::Removed), [7]);
        assert_eq!(by_id(&d, &old, &new, Change::Moved), [101]);
        assert_eq!(by_id(&d, &old, &new, Change::Added), [200]);
        assert_eq!(by_id(&d, &old, &new, Change::Outside), [18, 19, 20, 201]);
        let moved = d
            .entries
            .iter()
            .find(|e| e.change == Change::Moved)
            .unwrap();
        assert!((moved.distance.unwrap() - 0.5).abs() < 0.01);
        assert!(
            (moved.position() - Vector2::new(6.0, 0.0)).norm() < 0.01,
            "where it stands now"
        );
        assert_eq!(d.count(Trunk, Change::Unchanged), 17);
        assert_eq!(d.count(Pole, Change::Unchanged), 3);
        assert!(d.entries.iter().all(|e| e.row == Some(0)));

        // Unaligned, the 32 cm datum offset is within the gates and beyond the floor: every
        // landmark of both maps "moved".
        let unaligned = diff(&old, &new, &params(None)).unwrap();
        assert_eq!(unaligned.count(Pole, Change::Moved), 4);
        assert_eq!(unaligned.count(Trunk, Change::Unchanged), 0);
    }
}
