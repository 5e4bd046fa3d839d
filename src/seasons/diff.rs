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
//! 4. With a campaign's recording ([`super::sightline`]), a landmark its map lacks is looked for
//!    in its depth frames: where a trunk or post stands at the place, it is **unmapped** (that
//!    campaign's detector missed it); where the frames never saw the place well enough to
//!    tell, the removal or addition is **unconfirmed**; only a place seen clear stays removed
//!    or added.
//!
//! The rows are found on both maps together ([`crate::mapping::rows`]), so the row numbers of a
//! change report are the same for both maps.
//!
//! A map holds what its campaign detected, so without its recording a trunk the new campaign
//! missed among the leaves is, to the maps, a removed vine; the false changes of both ways on
//! campaigns of an unchanged vineyard are measured (docs/results.md).

use nalgebra::{Vector2, Vector3};
use serde::Serialize;

use super::align::{align, shifted, AlignError, AlignParams, Alignment};
use super::sightline::{SightParams, Sightings, Verdict};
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
    /// In one map only, where the other campaign's depth frames show a trunk or post standing:
    /// that campaign's detector missed it.
    Unmapped,
    /// In one map only, where the other campaign's depth frames never saw the place well
    /// enough to tell (hidden by leaves, too seldom in view within range): a removal or an
    /// addition no sensor confirms.
    Unconfirmed,
}

impl Change {
    pub const ALL: [Change; 7] = [
        Change::Unchanged,
        Change::Moved,
        Change::Removed,
        Change::Added,
        Change::Outside,
        Change::Unmapped,
        Change::Unconfirmed,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Change::Unchanged => "unchanged",
            Change::Moved => "moved",
            Change::Removed => "removed",
            Change::Added => "added",
            Change::Outside => "outside",
            Change::Unmapped => "unmapped",
            Change::Unconfirmed => "unconfirmed",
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
    /// What the recording of the campaign whose map lacks it saw at its place, when looked at.
    pub sightings: Option<Sightings>,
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

/// The two campaigns compared.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Old,
    New,
}

impl DiffEntry {
    /// Where it stands now (the new map's point), else where it stood.
    pub fn position(&self) -> Vector2<f64> {
        self.new_xy
            .or(self.old_xy)
            .expect("every entry has a point")
    }

    /// [`Self::position`] with the height of the map point it comes from (`old`, `new`: the
    /// maps compared).
    pub fn place(&self, old: &[SeasonLandmark], new: &[SeasonLandmark]) -> Vector3<f64> {
        let up = self
            .new
            .map(|j| new[j].enu.z)
            .or(self.old.map(|i| old[i].enu.z))
            .unwrap_or(0.0);
        self.position().push(up)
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

    /// The entries whose place the campaign of `side` should show if the maps are right, and
    /// where on its own map it has nothing (for the new campaign the removals and the old
    /// points of the moves, for the old campaign the additions and the new points of the
    /// moves), with those places (the map point's height). A place with a landmark of that
    /// campaign's own map within `clearance` is left out: its window would see that one.
    pub fn sight_places(
        &self,
        side: Side,
        old: &[SeasonLandmark],
        new: &[SeasonLandmark],
        clearance: f64,
    ) -> (Vec<usize>, Vec<Vector3<f64>>) {
        let (wanted, own): (Change, Vec<Vector2<f64>>) = match side {
            Side::New => (
                Change::Removed,
                self.entries.iter().filter_map(|e| e.new_xy).collect(),
            ),
            Side::Old => (
                Change::Added,
                self.entries.iter().filter_map(|e| e.old_xy).collect(),
            ),
        };
        let mut entries = Vec::new();
        let mut places = Vec::new();
        for (i, e) in self.entries.iter().enumerate() {
            if e.change != wanted && e.change != Change::Moved {
                continue;
            }
            let place = match (side, e.old) {
                (Side::New, Some(o)) => old[o].enu,
                _ => e.place(old, new),
            };
            if own.iter().all(|q| (q - place.xy()).norm() > clearance) {
                entries.push(i);
                places.push(place);
            }
        }
        (entries, places)
    }

    /// Takes what each campaign's depth frames saw at the places of its entries (from
    /// [`Self::sight_places`]). A removal or an addition whose place has a trunk or post
    /// standing is unmapped, one whose place was not seen well enough to tell is unconfirmed,
    /// one seen clear stays. A move whose old place still has one standing in the new
    /// campaign, or whose new place had one in the old campaign, paired two landmarks: it is
    /// split into the old point (a removal) and the new one (an addition), each judged so.
    pub fn take_sightings(
        &mut self,
        looked: &[(Side, Vec<usize>, Vec<Sightings>)],
        params: &SightParams,
    ) {
        let n = self.entries.len();
        let (mut by_new, mut by_old) = (vec![None; n], vec![None; n]);
        for (side, entries, sightings) in looked {
            let slot = match side {
                Side::New => &mut by_new,
                Side::Old => &mut by_old,
            };
            for (&i, seen) in entries.iter().zip(sightings) {
                slot[i] = Some(*seen);
            }
        }
        let verdict = |s: Option<Sightings>| s.map(|s| s.verdict(params));
        // What a point one map lacks is, by what the other campaign saw at its place.
        let judged = |seen: Option<Sightings>, otherwise: Change| match verdict(seen) {
            Some(Verdict::Standing) => Change::Unmapped,
            Some(Verdict::Unseen) => Change::Unconfirmed,
            Some(Verdict::Clear) | None => otherwise,
        };
        let standing = |seen| verdict(seen) == Some(Verdict::Standing);
        for i in 0..n {
            let e = self.entries[i];
            match e.change {
                Change::Removed => {
                    self.entries[i].change = judged(by_new[i], Change::Removed);
                    self.entries[i].sightings = by_new[i];
                }
                Change::Added => {
                    self.entries[i].change = judged(by_old[i], Change::Added);
                    self.entries[i].sightings = by_old[i];
                }
                Change::Moved if standing(by_new[i]) || standing(by_old[i]) => {
                    self.entries[i] = DiffEntry {
                        change: judged(by_new[i], Change::Removed),
                        new: None,
                        new_xy: None,
                        distance: None,
                        mahalanobis: None,
                        sightings: by_new[i],
                        ..e
                    };
                    self.entries.push(DiffEntry {
                        change: judged(by_old[i], Change::Added),
                        old: None,
                        old_xy: None,
                        distance: None,
                        mahalanobis: None,
                        sightings: by_old[i],
                        ..e
                    });
                }
                Change::Moved => self.entries[i].sightings = by_new[i].or(by_old[i]),
                _ => {}
            }
        }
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
                    sightings: None,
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
                sightings: None,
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
            sightings: None,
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

    #[test]
    fn sightings_make_a_missed_landmark_unmapped_an_unseen_one_unconfirmed_and_split_a_move() {
        let old = row();
        // Vines 7, 12 and 15 missing from the new map, post 101 paired 0.5 m north of where it
        // was (0.71 m from vines 5 and 6).
        let mut new: Vec<SeasonLandmark> = row()
            .into_iter()
            .filter(|l| ![7, 12, 15].contains(&l.id))
            .collect();
        for l in &mut new {
            if l.id == 101 {
                l.enu.y += 0.5;
            }
        }
        // A post 0.2 m from vine 3's place, which the old map has as vine 3 alone.
        new.push(landmark(300, Pole, 3.2, 0.0));
        let mut d = diff(&old, &new, &params(None)).unwrap();
        assert_eq!(by_id(&d, &old, &new, Change::Removed), [7, 12, 15]);
        assert_eq!(by_id(&d, &old, &new, Change::Moved), [101]);
        assert_eq!(by_id(&d, &old, &new, Change::Added), [300]);
        let sight = super::super::sightline::tests::PARAMS;
        // The new campaign is looked at for the removals and the move's old place (5.5 m, the
        // old map lists its posts after its trunks); the
        // old one for the addition and the move's new place (6.0 m), but 300 stands 0.2 m from
        // vine 3 of the old map, within the 0.3 m clearance: not looked at.
        let (new_entries, new_places) = d.sight_places(Side::New, &old, &new, 0.3);
        let at = |places: &[Vector3<f64>]| -> Vec<f64> { places.iter().map(|p| p.x).collect() };
        assert_eq!(at(&new_places), [7.0, 12.0, 15.0, 5.5]);
        let (old_entries, old_places) = d.sight_places(Side::Old, &old, &new, 0.3);
        assert_eq!(at(&old_places), [5.5]);
        assert_eq!(old_places[0].y, 0.5);
        let seen = |standing, clear| Sightings {
            standing,
            clear,
            hidden: 0,
            no_return: 0,
        };
        // Vine 7 still stands (10 of 40 frames: the 0.2 share), vine 12 is gone (4 of 40), vine
        // 15 was hidden but for 3 frames (under min_frames either way), the post still stands at
        // its old place; nothing stood at its new place before.
        d.take_sightings(
            &[
                (
                    Side::New,
                    new_entries,
                    vec![seen(10, 30), seen(4, 36), seen(1, 2), seen(30, 2)],
                ),
                (Side::Old, old_entries, vec![seen(0, 40)]),
            ],
            &sight,
        );
        assert_eq!(by_id(&d, &old, &new, Change::Removed), [12]);
        assert_eq!(by_id(&d, &old, &new, Change::Unconfirmed), [15]);
        assert_eq!(by_id(&d, &old, &new, Change::Unmapped), [7, 101]);
        assert_eq!(by_id(&d, &old, &new, Change::Added), [300, 101]);
        assert_eq!(by_id(&d, &old, &new, Change::Moved), Vec::<u64>::new());
        let split: Vec<&DiffEntry> = d
            .entries
            .iter()
            .filter(|e| {
                e.old.map(|i| old[i].id) == Some(101) || e.new.map(|j| new[j].id) == Some(101)
            })
            .collect();
        assert_eq!(split.len(), 2);
        assert_eq!(
            (split[0].old_xy, split[0].new_xy),
            (Some(Vector2::new(5.5, 0.0)), None)
        );
        assert_eq!(
            (split[1].old_xy, split[1].new_xy),
            (None, Some(Vector2::new(5.5, 0.5)))
        );
        assert_eq!(split[0].sightings, Some(seen(30, 2)));
        assert_eq!(split[1].sightings, Some(seen(0, 40)));
    }
}
