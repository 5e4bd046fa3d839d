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
//!    or added. The campaign whose map has it is looked at too: where its own depth frames show
//!    the place clear, nothing stood where its map put it, and the removal or addition is
//!    **spurious** (that map's false landmark: a detection of something else, a duplicate).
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

/// How many of a campaign's own map points nearest to a place give its height.
const OWN_HEIGHT_NEIGHBOURS: usize = 3;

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
    /// In one map only, where its own campaign's depth frames show the place clear (and the
    /// other campaign's show nothing standing): that map's false landmark, not a change.
    Spurious,
}

impl Change {
    pub const ALL: [Change; 8] = [
        Change::Unchanged,
        Change::Moved,
        Change::Removed,
        Change::Added,
        Change::Outside,
        Change::Unmapped,
        Change::Unconfirmed,
        Change::Spurious,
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
            Change::Spurious => "spurious",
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
    /// Of a removal or an addition: what the recording of the campaign whose map has it saw at
    /// its place, when looked at.
    pub own_sightings: Option<Sightings>,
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

/// A place a campaign's recording is looked at ([`Diff::sight_places`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SightPlace {
    /// The entry of the change report.
    pub entry: usize,
    /// The campaign's own map has a landmark there (else it lacks one the other has).
    pub own: bool,
    /// ENU of the old map's datum, m.
    pub place: Vector3<f64>,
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

    /// The places the campaign of `side` should show if the maps are right, each with the
    /// map point's height: first where its own map has nothing (for the new campaign the
    /// removals and the old points of the moves, for the old campaign the additions and the new
    /// points of the moves), then where its own map has a landmark the other lacks or moved (the
    /// new campaign's additions and the new points of the moves, the old one's removals and old
    /// points of the moves). A place with another landmark of that campaign's own map within
    /// `clearance` is left out: its window would see that one.
    pub fn sight_places(
        &self,
        side: Side,
        old: &[SeasonLandmark],
        new: &[SeasonLandmark],
        clearance: f64,
    ) -> Vec<SightPlace> {
        // Each of its own map's points: its entry, where it stands, its height.
        let own_point = |e: &DiffEntry| match side {
            Side::New => e.new_xy.zip(e.new.map(|j| new[j].enu.z)),
            Side::Old => e.old_xy.zip(e.old.map(|i| old[i].enu.z)),
        };
        let own_points: Vec<(usize, Vector2<f64>, f64)> = self
            .entries
            .iter()
            .enumerate()
            .filter_map(|(i, e)| own_point(e).map(|(p, up)| (i, p, up)))
            .collect();
        // A map point's height is its own camera's: a degree of pitch is 7 cm at 4 m, and the
        // base of a mask seen across a row sits higher than one seen close. A place the
        // campaign's map lacks is looked at above the base its own camera saw there: the median
        // height of its map's points nearest to it (trunks of a row stand on one ground).
        let own_height = |at: Vector2<f64>| {
            let mut near: Vec<(f64, f64)> = own_points
                .iter()
                .map(|&(_, q, up)| ((q - at).norm(), up))
                .collect();
            near.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut ups: Vec<f64> = near
                .iter()
                .take(OWN_HEIGHT_NEIGHBOURS)
                .map(|n| n.1)
                .collect();
            (!ups.is_empty()).then(|| crate::stats::median(&mut ups))
        };
        let (lacked, had) = match side {
            Side::New => (Change::Removed, Change::Added),
            Side::Old => (Change::Added, Change::Removed),
        };
        let mut places = Vec::new();
        for own in [false, true] {
            for (i, e) in self.entries.iter().enumerate() {
                if e.change != Change::Moved && e.change != if own { had } else { lacked } {
                    continue;
                }
                let place = if own {
                    own_point(e).map(|(xy, up)| xy.push(up))
                } else {
                    let xy = match side {
                        Side::New => e.old_xy,
                        Side::Old => e.new_xy,
                    };
                    let up = xy
                        .and_then(own_height)
                        .unwrap_or_else(|| e.place(old, new).z);
                    xy.map(|xy| xy.push(up))
                };
                let Some(place) = place else { continue };
                if own_points
                    .iter()
                    .all(|&(j, q, _)| (own && j == i) || (q - place.xy()).norm() > clearance)
                {
                    places.push(SightPlace {
                        entry: i,
                        own,
                        place,
                    });
                }
            }
        }
        places
    }

    /// Takes what each campaign's depth frames saw at its places (from
    /// [`Self::sight_places`]). A removal or an addition whose place has a trunk or post
    /// standing is unmapped, one whose place was not seen well enough to tell is unconfirmed,
    /// one seen clear stays; unless the campaign whose map has it saw its place clear and the
    /// other saw nothing standing there: then it is spurious. A move whose old place still has
    /// one standing in the new campaign, or whose new place had one in the old campaign, paired
    /// two landmarks: it is split into the old point (a removal) and the new one (an addition),
    /// each judged so.
    pub fn take_sightings(
        &mut self,
        looked: &[(Side, Vec<SightPlace>, Vec<Sightings>)],
        params: &SightParams,
    ) {
        let n = self.entries.len();
        // Per entry, what the new and the old campaign saw: at a place its map lacks, and at
        // its own map's point.
        let mut seen = [
            [vec![None; n], vec![None; n]],
            [vec![None; n], vec![None; n]],
        ];
        for (side, places, sightings) in looked {
            let by_side = &mut seen[(*side == Side::Old) as usize];
            for (p, s) in places.iter().zip(sightings) {
                by_side[p.own as usize][p.entry] = Some(*s);
            }
        }
        let [[lacked_new, own_new], [lacked_old, own_old]] = seen;
        let verdict = |s: Option<Sightings>| s.map(|s| s.verdict(params));
        let standing = |s| verdict(s) == Some(Verdict::Standing);
        // A landmark one map has, by what the other campaign saw at its place, and its own.
        let judged = |other: Option<Sightings>, own: Option<Sightings>, otherwise: Change| match (
            verdict(other),
            verdict(own),
        ) {
            (Some(Verdict::Standing), _) => Change::Unmapped,
            (_, Some(Verdict::Clear)) => Change::Spurious,
            (Some(Verdict::Unseen), _) => Change::Unconfirmed,
            _ => otherwise,
        };
        for i in 0..n {
            let e = self.entries[i];
            let removal = DiffEntry {
                change: judged(lacked_new[i], own_old[i], Change::Removed),
                sightings: lacked_new[i],
                own_sightings: own_old[i],
                ..e
            };
            let addition = DiffEntry {
                change: judged(lacked_old[i], own_new[i], Change::Added),
                sightings: lacked_old[i],
                own_sightings: own_new[i],
                ..e
            };
            match e.change {
                Change::Removed => self.entries[i] = removal,
                Change::Added => self.entries[i] = addition,
                Change::Moved if standing(lacked_new[i]) || standing(lacked_old[i]) => {
                    self.entries[i] = DiffEntry {
                        new: None,
                        new_xy: None,
                        distance: None,
                        mahalanobis: None,
                        ..removal
                    };
                    self.entries.push(DiffEntry {
                        old: None,
                        old_xy: None,
                        distance: None,
                        mahalanobis: None,
                        ..addition
                    });
                }
                Change::Moved => self.entries[i].sightings = lacked_new[i].or(lacked_old[i]),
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
                    own_sightings: None,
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
                own_sightings: None,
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
            own_sightings: None,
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

    /// Frames that saw a place standing and clear.
    fn seen(standing: u32, clear: u32) -> Sightings {
        Sightings {
            standing,
            clear,
            hidden: 0,
            no_return: 0,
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
        // The new campaign is looked at for the removals and the move's old place (the old map
        // lists its posts after its trunks); the old one for the move's new place (0.5 m north),
        // but not for 300, 0.2 m from vine 3 of the old map, within the 0.3 m clearance. Each
        // campaign's own points come after: the new map's point of the move (300 is within the
        // clearance of its own vine 3), the old map's removals and its point of the move.
        let new_places = d.sight_places(Side::New, &old, &new, 0.3);
        let old_places = d.sight_places(Side::Old, &old, &new, 0.3);
        let at = |places: &[SightPlace]| -> Vec<(f64, f64, bool)> {
            places
                .iter()
                .map(|p| (p.place.x, p.place.y, p.own))
                .collect()
        };
        assert_eq!(
            at(&new_places),
            [
                (7.0, 0.0, false),
                (12.0, 0.0, false),
                (15.0, 0.0, false),
                (5.5, 0.0, false),
                (5.5, 0.5, true)
            ]
        );
        assert_eq!(
            at(&old_places),
            [
                (5.5, 0.5, false),
                (7.0, 0.0, true),
                (12.0, 0.0, true),
                (15.0, 0.0, true),
                (5.5, 0.0, true)
            ]
        );
        // Vine 7 still stands (10 of 40 frames: the 0.2 share), vine 12 is gone (4 of 40), vine
        // 15 was hidden but for 3 frames (under min_frames either way), the post still stands at
        // its old place (and at its new one); nothing stood at its new place before. Each
        // campaign saw its own points standing.
        d.take_sightings(
            &[
                (
                    Side::New,
                    new_places,
                    vec![
                        seen(10, 30),
                        seen(4, 36),
                        seen(1, 2),
                        seen(30, 2),
                        seen(40, 0),
                    ],
                ),
                (
                    Side::Old,
                    old_places,
                    vec![
                        seen(0, 40),
                        seen(40, 0),
                        seen(40, 0),
                        seen(40, 0),
                        seen(40, 0),
                    ],
                ),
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

    #[test]
    fn a_landmark_its_own_recording_shows_clear_is_spurious() {
        let old = row();
        // The new map lacks vines 4 and 9 and has a trunk 0.5 m past vine 13 that the old one
        // lacks.
        let mut new: Vec<SeasonLandmark> = row()
            .into_iter()
            .filter(|l| ![4, 9].contains(&l.id))
            .collect();
        new.push(landmark(400, Trunk, 13.5, 0.0));
        // The new campaign's camera puts the bases 0.2 m lower than the old one's.
        for l in &mut new {
            l.enu.z -= 0.2;
        }
        let mut d = diff(&old, &new, &params(None)).unwrap();
        assert_eq!(by_id(&d, &old, &new, Change::Removed), [4, 9]);
        assert_eq!(by_id(&d, &old, &new, Change::Added), [400]);
        let sight = super::super::sightline::tests::PARAMS;
        let new_places = d.sight_places(Side::New, &old, &new, 0.3);
        let old_places = d.sight_places(Side::Old, &old, &new, 0.3);
        let at = |places: &[SightPlace]| -> Vec<f64> { places.iter().map(|p| p.place.x).collect() };
        // The new campaign: the removals, then its own addition; the old one: the addition,
        // then its own removals.
        assert_eq!(at(&new_places), [4.0, 9.0, 13.5]);
        assert_eq!(at(&old_places), [13.5, 4.0, 9.0]);
        // Each place at the height of the looking campaign's own points: where its map lacks
        // one, that of its three nearest; where its map has it, its own.
        let heights = |places: &[SightPlace]| -> Vec<f64> {
            places
                .iter()
                .map(|p| (p.place.z * 100.0).round() / 100.0)
                .collect()
        };
        let old_up = old[0].enu.z;
        assert_eq!(heights(&new_places), [old_up - 0.2; 3]);
        assert_eq!(heights(&old_places), [old_up; 3]);
        // Vine 4 is gone (the new campaign saw its place clear) and stood in the old one; vine 9
        // was never there (the old campaign saw its own place clear: the old map's false
        // landmark); trunk 400 is the new map's own false landmark: its own campaign saw its
        // place clear, as did the old one.
        d.take_sightings(
            &[
                (
                    Side::New,
                    new_places,
                    vec![seen(0, 40), seen(0, 40), seen(1, 39)],
                ),
                (
                    Side::Old,
                    old_places,
                    vec![seen(0, 40), seen(35, 5), seen(2, 38)],
                ),
            ],
            &sight,
        );
        assert_eq!(by_id(&d, &old, &new, Change::Removed), [4]);
        assert_eq!(by_id(&d, &old, &new, Change::Spurious), [9, 400]);
        assert_eq!(by_id(&d, &old, &new, Change::Added), Vec::<u64>::new());
        let vine_4 = d
            .entries
            .iter()
            .find(|e| e.old.map(|i| old[i].id) == Some(4));
        assert_eq!(
            vine_4.map(|e| (e.sightings, e.own_sightings)),
            Some((Some(seen(0, 40)), Some(seen(35, 5))))
        );
    }
}
