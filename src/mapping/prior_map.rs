//! Localisation against a prior map (`vinept localize`): the landmarks of an earlier map or of a
//! survey become variables of the graph, each held by a prior of its σ, and each track that the
//! association commits (deferred commitment and the MAD rule, as when mapping) is matched to one
//! of them instead of being merged or made a new landmark.
//!
//! A track matches a map landmark of its class when the two are individually compatible: the
//! squared Mahalanobis distance of their horizontal positions, under the sum of the map's, the
//! track's and the robot pose's covariances (and `model_sigma` per axis), is within the χ²
//! gate. With two or more landmarks in the gate the track is ambiguous — a row of identical posts
//! seen from a pose too uncertain to tell them apart — and is left out rather than guessed. With
//! none it is "unmapped", a change hint: something seen where the map has nothing. Heights are
//! not compared: a map's point (a surveyed base, an earlier reference point) and today's
//! reference point sit at different heights, so each landmark's height is held only loosely.

use gtsam_sys::Key;
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use serde::Serialize;

use crate::config::Config;
use crate::geo::Datum;
use crate::landmarks::{LandmarkClass, MapPoint};

/// One landmark of the prior map, in the ENU frame of the localisation's datum.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorLandmark {
    /// The map file's id.
    pub id: u64,
    pub class: LandmarkClass,
    pub row: Option<u32>,
    pub enu: Vector3<f64>,
    /// The prior's covariance: the map's σ east and north, `height_sigma` up.
    pub covariance: Matrix3<f64>,
}

/// The map a traverse is localised against.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorMap {
    /// The ENU origin of the landmarks and of the trajectory.
    pub datum: Datum,
    pub landmarks: Vec<PriorLandmark>,
}

impl PriorMap {
    /// The map of `points` (with each one's σ east and north where the file gives them, else
    /// `localize.map_sigma`) in the ENU frame of `datum`.
    pub fn new(
        config: &Config,
        datum: Datum,
        points: &[MapPoint],
        sigmas: &[Option<(f64, f64)>],
    ) -> PriorMap {
        let c = &config.localize;
        let landmarks = points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let (e, n) = sigmas
                    .get(i)
                    .copied()
                    .flatten()
                    .unwrap_or((c.map_sigma, c.map_sigma));
                PriorLandmark {
                    id: p.id,
                    class: p.class,
                    row: p.row,
                    enu: datum.to_enu(&p.position),
                    covariance: Matrix3::from_diagonal(&Vector3::new(
                        e * e,
                        n * n,
                        c.height_sigma * c.height_sigma,
                    )),
                }
            })
            .collect();
        PriorMap { datum, landmarks }
    }

    /// The graph variable of landmark `index`.
    pub fn key(index: usize) -> Key {
        Key::landmark(index as u64)
    }
}

/// The gate of the association with a prior map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatchParams {
    /// χ² quantile (2 degrees of freedom) of the squared Mahalanobis distance.
    pub gate: f64,
    /// σ per axis added to the covariance of every pair, m.
    pub model_sigma: f64,
    /// How far a match's shift may lie from the recent matches' ([`ShiftConsensus`]), m, and
    /// how recent they must be, ns.
    pub consistency_tolerance: f64,
    pub consistency_horizon_ns: u64,
}

impl MatchParams {
    pub fn from_config(config: &Config) -> MatchParams {
        let c = &config.localize;
        MatchParams {
            // The χ² quantile of 2 degrees of freedom in closed form: −2 ln(1 − p).
            gate: -2.0 * (1.0 - c.gate_probability).ln(),
            model_sigma: c.model_sigma,
            consistency_tolerance: c.consistency_tolerance,
            consistency_horizon_ns: (c.consistency_horizon * 1e9) as u64,
        }
    }
}

/// What a committed track matched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Match {
    /// The one map landmark in the gate (its index).
    Landmark(usize),
    /// This many landmarks in the gate: left out.
    Ambiguous(usize),
    /// None in the gate.
    Unmatched,
    /// One landmark in the gate (its index), but a shift unlike the other matches'
    /// ([`ShiftConsensus`]): left out, as a track the map has no landmark for.
    Inconsistent(usize),
}

/// The shifts (map landmark − track, ENU xy) of the latest matches. The pose's error moves every
/// track seen within a few seconds alike, so their shifts agree to the tracks' and the map's own
/// errors; a track whose landmark is missing from the map finds at best a neighbour in a gate the
/// pose's uncertainty has widened, a spacing away, and asks for a shift a spacing unlike theirs.
/// Taken, it would pull the pose a spacing and every later track onto the neighbours of their
/// landmarks. With fewer than [`Self::CONSENSUS`] matches in the horizon (at the start, after a
/// gap, after a lock-on) the shift is held against none, the pose as it stands: a lone landmark
/// in the gate is taken only when it is within the tolerance, under half the closest vine
/// spacing, so that it cannot be a missing landmark's neighbour; farther, it waits with the
/// ambiguous tracks for a lock-on.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShiftConsensus {
    /// (stamp ns, shift) of the matches taken, oldest first.
    recent: std::collections::VecDeque<(u64, Vector2<f64>)>,
}

/// What the shift of a match says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Agreement {
    /// Within the tolerance of the consensus (of no shift, without one): taken.
    Agrees,
    /// Beyond it, against the consensus of the recent matches.
    Contradicts,
    /// Beyond it, with no consensus to hold it against: as uncertain as an ambiguous match.
    Unconfirmed,
}

impl ShiftConsensus {
    /// Fewest matches in the horizon that make a consensus.
    pub const CONSENSUS: usize = 2;

    /// Whether a match at `stamp` asking for `shift` agrees with the matches of the last
    /// horizon (the component-wise median of their shifts; without a consensus, the pose as it
    /// stands: no shift); one that does joins them.
    pub fn offer(&mut self, stamp: u64, shift: Vector2<f64>, params: &MatchParams) -> Agreement {
        while self
            .recent
            .front()
            .is_some_and(|(s, _)| s.saturating_add(params.consistency_horizon_ns) < stamp)
        {
            self.recent.pop_front();
        }
        let consensus = (self.recent.len() >= Self::CONSENSUS).then(|| {
            let mut e: Vec<f64> = self.recent.iter().map(|(_, d)| d.x).collect();
            let mut n: Vec<f64> = self.recent.iter().map(|(_, d)| d.y).collect();
            Vector2::new(crate::stats::median(&mut e), crate::stats::median(&mut n))
        });
        if (shift - consensus.unwrap_or_else(Vector2::zeros)).norm() <= params.consistency_tolerance
        {
            self.recent.push_back((stamp, shift));
            Agreement::Agrees
        } else if consensus.is_some() {
            Agreement::Contradicts
        } else {
            Agreement::Unconfirmed
        }
    }

    /// Forgets the shifts: the pose moved (a lock-on).
    pub fn reset(&mut self) {
        self.recent.clear();
    }
}

/// Whether a track at horizontal `position` (covariance `covariance`, the track's and the pose's,
/// m²) is compatible with `landmark`: their squared Mahalanobis distance within the χ² gate.
fn in_gate(
    landmark: &PriorLandmark,
    position: &Vector2<f64>,
    covariance: &Matrix2<f64>,
    params: &MatchParams,
) -> bool {
    let model = Matrix2::identity() * params.model_sigma * params.model_sigma;
    let s = covariance + landmark.covariance.fixed_view::<2, 2>(0, 0) + model;
    let d = landmark.enu.xy() - position;
    s.try_inverse()
        .is_some_and(|inverse| (d.transpose() * inverse * d)[0] <= params.gate)
}

/// Matches a track of `class` at horizontal `position` (covariance `covariance`, the track's and
/// the pose's, m²) against the landmarks of `map`.
pub fn match_track(
    map: &PriorMap,
    class: LandmarkClass,
    position: &Vector2<f64>,
    covariance: &Matrix2<f64>,
    params: &MatchParams,
) -> Match {
    let mut inside = map
        .landmarks
        .iter()
        .enumerate()
        .filter(|(_, l)| l.class == class && in_gate(l, position, covariance, params))
        .map(|(i, _)| i);
    match (inside.next(), inside.count()) {
        (None, _) => Match::Unmatched,
        (Some(i), 0) => Match::Landmark(i),
        (Some(_), others) => Match::Ambiguous(others + 1),
    }
}

/// How ambiguous tracks are matched together when the pose is too uncertain to match them one
/// by one ([`lock_on`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LockOnParams {
    /// How far the tracks, moved by the offset, may lie from their landmarks, m.
    pub tolerance: f64,
    /// Tracks the offset must bring onto landmarks of their class.
    pub min_tracks: usize,
    /// How many more tracks than any rival offset it must bring (one more can be a detection
    /// of the wrong class).
    pub margin: usize,
}

impl LockOnParams {
    pub fn from_config(config: &Config) -> LockOnParams {
        let c = &config.localize;
        LockOnParams {
            tolerance: c.lock_tolerance,
            min_tracks: c.lock_min_tracks,
            margin: c.lock_margin,
        }
    }
}

/// One move of the tracks onto the map: a turn of `turn` rad (counter-clockwise) about the
/// newest track, then the offset (ENU xy), and, per track it brings within the tolerance of a
/// landmark of its class, (track index, landmark index).
#[derive(Clone, Debug, PartialEq)]
pub struct LockOn {
    pub offset: Vector2<f64>,
    pub turn: f64,
    pub matches: Vec<(usize, usize)>,
}

/// An ambiguous track waiting for a lock-on: its class, horizontal position and covariance (the
/// track's and its pose's, m²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaitingTrack {
    pub class: LandmarkClass,
    pub position: Vector2<f64>,
    pub covariance: Matrix2<f64>,
}

/// The one move that brings the most of `tracks` onto map landmarks of their class, when it
/// brings at least `min_tracks` and `margin` more than any move whose offset lies more than
/// twice the tolerance from it: a row of trunks at one spacing, which offsets of one spacing fit
/// alike, locks on only once its poles, its end or another row tell the shifts apart. The
/// tracks' positions relative to one another come from the robot's motion, and are far better
/// known than where the robot is, once all are taken through the graph's present estimate of
/// their poses (the caller's part: a single-point fix's error wanders, and so did the poses it
/// gave them).
///
/// The offsets tried are those that put a track on a landmark in the newest track's gate: the
/// pose's present covariance, not a fixed radius, bounds how far it can be off (a single-point
/// fix's error reaches metres). Each is then refined, with the tracks it fits, to the least
/// squares turn about the newest track and offset, and scored by the tracks the refined move
/// fits. The heading the tracks were dead-reckoned under is off by up to degrees, which bends
/// tracks ten metres back by tens of centimetres, past the tolerance; the turn is bounded by
/// the gate's quantile of `heading_sigma` (rad, the newest pose's).
pub fn lock_on(
    map: &PriorMap,
    tracks: &[WaitingTrack],
    heading_sigma: f64,
    match_params: &MatchParams,
    params: &LockOnParams,
) -> Option<LockOn> {
    let newest = tracks.last()?;
    let pivot = newest.position;
    let max_turn = match_params.gate.sqrt() * heading_sigma;
    let nearest = |class: LandmarkClass, p: &Vector2<f64>| -> Option<(usize, f64)> {
        map.landmarks
            .iter()
            .enumerate()
            .filter(|(_, l)| l.class == class)
            .map(|(j, l)| (j, (l.enu.xy() - p).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    };
    let moved = |t: &WaitingTrack, turn: f64, offset: &Vector2<f64>| {
        pivot + nalgebra::Rotation2::new(turn) * (t.position - pivot) + offset
    };
    let fit = |turn: f64, offset: &Vector2<f64>| -> Vec<(usize, usize)> {
        tracks
            .iter()
            .enumerate()
            .filter_map(|(i, t)| {
                nearest(t.class, &moved(t, turn, offset))
                    .filter(|&(_, d)| d <= params.tolerance)
                    .map(|(j, _)| (i, j))
            })
            .collect()
    };
    // The least squares turn about the pivot (within the bound) and offset that take the
    // matched tracks onto their landmarks; the matches it then makes.
    let refine = |matches: &[(usize, usize)]| -> LockOn {
        let n = matches.len() as f64;
        let from: Vec<Vector2<f64>> = matches
            .iter()
            .map(|&(i, _)| tracks[i].position - pivot)
            .collect();
        let to: Vec<Vector2<f64>> = matches
            .iter()
            .map(|&(_, j)| map.landmarks[j].enu.xy() - pivot)
            .collect();
        let (from_mean, to_mean) = (
            from.iter().sum::<Vector2<f64>>() / n,
            to.iter().sum::<Vector2<f64>>() / n,
        );
        let (mut cross, mut dot) = (0.0, 0.0);
        for (a, b) in from.iter().zip(&to) {
            let (a, b) = (a - from_mean, b - to_mean);
            cross += a.perp(&b);
            dot += a.dot(&b);
        }
        let turn = cross.atan2(dot).clamp(-max_turn, max_turn);
        let offset = to_mean - nalgebra::Rotation2::new(turn) * from_mean;
        LockOn {
            matches: fit(turn, &offset),
            offset,
            turn,
        }
    };
    // Every offset that puts one track on a landmark of its class that the pose allows, refined
    // and scored.
    let mut scored: Vec<LockOn> = Vec::new();
    for t in tracks {
        for l in map.landmarks.iter().filter(|l| l.class == t.class) {
            // The offset is the landmark's distance from this track: allowed when the pose's
            // present covariance puts the track's landmark that far off.
            if in_gate(l, &t.position, &newest.covariance, match_params) {
                let matches = fit(0.0, &(l.enu.xy() - t.position));
                scored.push(refine(&matches));
            }
        }
    }
    let best = scored
        .iter()
        .max_by(|a, b| {
            a.matches
                .len()
                .cmp(&b.matches.len())
                .then(b.offset.norm().total_cmp(&a.offset.norm()))
        })?
        .clone();
    let rival = scored
        .iter()
        .filter(|o| (o.offset - best.offset).norm() > 2.0 * params.tolerance)
        .map(|o| o.matches.len())
        .max()
        .unwrap_or(0);
    let score = best.matches.len();
    if score < params.min_tracks || score < rival + params.margin {
        return None;
    }
    Some(best)
}

/// The association's account of one keyframe's commits (only keyframes with any).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct KeyframeMatches {
    pub stamp_ns: u64,
    pub matched: u32,
    pub ambiguous: u32,
    pub unmatched: u32,
    pub inconsistent: u32,
}

/// One lock-on as the run report gives it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LockOnMove {
    /// The stamp of the keyframe after which it came, ns.
    pub stamp_ns: u64,
    /// How it moved the waiting tracks onto the map: the offset (E, N, m) after the turn about
    /// the newest track (degrees, counter-clockwise), and the tracks it matched.
    pub offset: [f64; 2],
    pub turn_deg: f64,
    pub tracks: usize,
}

/// What became of the committed tracks.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MatchTally {
    pub tracks_matched: u64,
    pub tracks_ambiguous: u64,
    pub tracks_unmatched: u64,
    /// Tracks whose one landmark in the gate asked for a shift unlike the recent matches'.
    pub tracks_inconsistent: u64,
    /// Map landmarks matched by at least one track.
    pub landmarks_matched: u64,
    /// Times the ambiguous tracks were matched together by one offset ([`lock_on`]), and the
    /// tracks so matched (counted in `tracks_ambiguous` when they came).
    pub lock_ons: u64,
    pub tracks_locked_on: u64,
    /// Each lock-on, in order.
    pub lock_on_moves: Vec<LockOnMove>,
    pub per_keyframe: Vec<KeyframeMatches>,
}

impl MatchTally {
    /// Counts `m`, committed after the keyframe stamped `stamp`.
    pub fn count(&mut self, stamp: u64, m: Match) {
        if self.per_keyframe.last().is_none_or(|k| k.stamp_ns != stamp) {
            self.per_keyframe.push(KeyframeMatches {
                stamp_ns: stamp,
                ..Default::default()
            });
        }
        let k = self.per_keyframe.last_mut().expect("pushed above");
        match m {
            Match::Landmark(_) => {
                k.matched += 1;
                self.tracks_matched += 1;
            }
            Match::Ambiguous(_) => {
                k.ambiguous += 1;
                self.tracks_ambiguous += 1;
            }
            Match::Unmatched => {
                k.unmatched += 1;
                self.tracks_unmatched += 1;
            }
            Match::Inconsistent(_) => {
                k.inconsistent += 1;
                self.tracks_inconsistent += 1;
            }
        }
    }
}

/// A track that matched nothing: where it was seen, ENU.
#[derive(Clone, Debug, PartialEq)]
pub struct UnmappedTrack {
    pub class: LandmarkClass,
    pub enu: Vector3<f64>,
    pub observations: usize,
}

/// What a localisation says may have changed since the map was made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Change {
    /// A map landmark the camera passed close by, with it in view, and never matched: gone, or
    /// hidden.
    Unseen,
    /// Tracks of one class, near one another, that matched no map landmark: new, or moved.
    Unmapped,
}

/// One change hint, ENU.
#[derive(Clone, Debug, PartialEq)]
pub struct ChangeHint {
    pub change: Change,
    pub class: LandmarkClass,
    pub enu: Vector3<f64>,
    /// The map landmark's id (unseen ones).
    pub map_id: Option<u64>,
    /// Its row in the map (unseen ones).
    pub row: Option<u32>,
    /// Tracks and observations behind it (unmapped ones).
    pub tracks: usize,
    pub observations: usize,
    /// Keyframes at which it was close by and in the camera's view (unseen ones).
    pub keyframes_in_view: usize,
}

/// The change hints: the map landmarks never matched though in view at `min_keyframes`
/// keyframes or more (`in_view[j]` for landmark j), and the unmatched tracks, those of one
/// class within `merge_distance(class)` of a group's first track taken as one.
pub fn change_hints(
    map: &PriorMap,
    matched: &[bool],
    in_view: &[usize],
    min_keyframes: usize,
    unmapped: &[UnmappedTrack],
    merge_distance: impl Fn(LandmarkClass) -> f64,
) -> Vec<ChangeHint> {
    let mut hints: Vec<ChangeHint> = map
        .landmarks
        .iter()
        .enumerate()
        .filter(|&(j, _)| !matched[j] && in_view[j] >= min_keyframes)
        .map(|(j, l)| ChangeHint {
            change: Change::Unseen,
            class: l.class,
            enu: l.enu,
            map_id: Some(l.id),
            row: l.row,
            tracks: 0,
            observations: 0,
            keyframes_in_view: in_view[j],
        })
        .collect();
    // Groups of unmatched tracks: (first track's position, Σ positions, tracks, observations).
    let mut groups: Vec<(LandmarkClass, Vector3<f64>, Vector3<f64>, usize, usize)> = Vec::new();
    for t in unmapped {
        let near = groups.iter_mut().find(|(class, first, ..)| {
            *class == t.class && (first.xy() - t.enu.xy()).norm() < merge_distance(t.class)
        });
        match near {
            Some(g) => {
                g.2 += t.enu;
                g.3 += 1;
                g.4 += t.observations;
            }
            None => groups.push((t.class, t.enu, t.enu, 1, t.observations)),
        }
    }
    hints.extend(
        groups
            .into_iter()
            .map(|(class, _, sum, tracks, observations)| ChangeHint {
                change: Change::Unmapped,
                class,
                enu: sum / tracks as f64,
                map_id: None,
                row: None,
                tracks,
                observations,
                keyframes_in_view: 0,
            }),
    );
    hints
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::Geodetic;

    fn map() -> PriorMap {
        let datum = Datum(Geodetic {
            lat: 44.5,
            lon: 11.35,
            alt: 40.0,
        });
        // A row of trunks 1 m apart along east, σ 3 cm, and poles at 2.5 and 4.5 m.
        let mut landmarks: Vec<PriorLandmark> = (0..5)
            .map(|i| PriorLandmark {
                id: i,
                class: LandmarkClass::Trunk,
                row: Some(0),
                enu: Vector3::new(i as f64, 0.0, 0.0),
                covariance: Matrix3::from_diagonal(&Vector3::new(9e-4, 9e-4, 0.25)),
            })
            .collect();
        for (id, x) in [(9, 2.5), (10, 4.5)] {
            landmarks.push(PriorLandmark {
                id,
                class: LandmarkClass::Pole,
                row: Some(0),
                enu: Vector3::new(x, 0.0, 0.0),
                covariance: Matrix3::from_diagonal(&Vector3::new(9e-4, 9e-4, 0.25)),
            });
        }
        PriorMap { datum, landmarks }
    }

    #[test]
    fn a_track_matches_the_one_landmark_of_its_class_in_the_gate() {
        let params = MatchParams {
            gate: -2.0 * (0.01f64).ln(), // 9.21
            model_sigma: 0.04,
            consistency_tolerance: 0.35,
            consistency_horizon_ns: 3_000_000_000,
        };
        // σ² per axis: track 0.03² + map 0.03² + model 0.04² = 0.0034; 0.15 m off east is
        // d² = 0.0225 / 0.0034 = 6.6, inside; the next trunk 0.85 m away is 212, outside.
        let tight = Matrix2::identity() * 9e-4;
        let at = |x: f64| Vector2::new(x, 0.0);
        let m = map();
        assert_eq!(
            match_track(&m, LandmarkClass::Trunk, &at(2.15), &tight, &params),
            Match::Landmark(2)
        );
        // 0.2 m off: d² = 11.8, outside every gate.
        assert_eq!(
            match_track(&m, LandmarkClass::Trunk, &at(2.2), &tight, &params),
            Match::Unmatched
        );
        // The pole at 2.5 m is no trunk's, and a pole sees only it.
        assert_eq!(
            match_track(&m, LandmarkClass::Pole, &at(2.45), &tight, &params),
            Match::Landmark(5)
        );
        // A pose uncertain by 0.4 m along the row: σ² 0.1634, the gate reaches 1.23 m: trunks 2
        // (d² 0.14), 3 (4.4) and 1 (8.1) are in it, 4 (20.9) is not.
        let loose = Matrix2::new(0.16 + 9e-4, 0.0, 0.0, 9e-4);
        assert_eq!(
            match_track(&m, LandmarkClass::Trunk, &at(2.15), &loose, &params),
            Match::Ambiguous(3)
        );
    }

    fn lock_params() -> (MatchParams, LockOnParams) {
        (
            MatchParams {
                gate: 9.21,
                model_sigma: 0.04,
                consistency_tolerance: 0.35,
                consistency_horizon_ns: 3_000_000_000,
            },
            LockOnParams {
                tolerance: 0.2,
                min_tracks: 3,
                margin: 2,
            },
        )
    }

    /// Tracks of the map's landmarks at `(class, x)` on the row, seen moved by `off`, each under
    /// a pose uncertain by `sigma` per axis.
    fn seen(at: &[(LandmarkClass, f64)], off: Vector2<f64>, sigma: f64) -> Vec<WaitingTrack> {
        at.iter()
            .map(|&(class, x)| WaitingTrack {
                class,
                position: Vector2::new(x, 0.0) + off,
                covariance: Matrix2::identity() * sigma * sigma,
            })
            .collect()
    }

    #[test]
    fn ambiguous_tracks_lock_on_only_where_one_offset_fits_best() {
        // The row's trunks 1 to 3 and its poles, seen 0.6 m west and 0.1 m north of where they
        // stand (the pose's error, σ 0.5 m: the gate reaches 3.03 · 0.50 = 1.52 m), each 0.4 m
        // from the next trunk's place.
        let m = map();
        let (match_params, params) = lock_params();
        let off = Vector2::new(-0.6, 0.1);
        let (t, p) = (LandmarkClass::Trunk, LandmarkClass::Pole);
        let trunks = seen(&[(t, 1.0), (t, 2.0), (t, 3.0)], off, 0.5);
        // Trunks alone: shifting by (−0.4, −0.1) fits them as well as by (0.6, −0.1).
        assert_eq!(lock_on(&m, &trunks, 0.01, &match_params, &params), None);
        // With one pole the true shift fits one track more: not enough, it may be a trunk.
        let mut tracks = seen(&[(t, 1.0), (t, 2.0), (t, 3.0), (p, 2.5)], off, 0.5);
        assert_eq!(lock_on(&m, &tracks, 0.01, &match_params, &params), None);
        // With both poles only the true shift fits all five (the poles 1 m off at the other).
        tracks.extend(seen(&[(p, 4.5)], off, 0.5));
        let locked =
            lock_on(&m, &tracks, 0.01, &match_params, &params).expect("the poles break the tie");
        assert!((locked.offset + off).norm() < 1e-9, "{:?}", locked.offset);
        assert_eq!(locked.matches, vec![(0, 1), (1, 2), (2, 3), (3, 5), (4, 6)]);
        // Fewer tracks than min_tracks never lock.
        assert_eq!(
            lock_on(&m, &tracks[3..], 0.01, &match_params, &params),
            None
        );
    }

    #[test]
    fn the_pose_covariance_bounds_the_offsets_a_lock_on_tries() {
        let m = map();
        let (match_params, params) = lock_params();
        let (t, p) = (LandmarkClass::Trunk, LandmarkClass::Pole);
        let row = [
            (t, 0.0),
            (t, 1.0),
            (t, 2.0),
            (t, 3.0),
            (t, 4.0),
            (p, 2.5),
            (p, 4.5),
        ];
        // The row seen 4 m north of where it stands (a single-point fix's error). Under a pose
        // σ of 2 m the gate reaches 3.03 · 2.0 = 6.1 m: the true shift, 4 m south, fits all
        // seven tracks.
        let far = Vector2::new(0.0, 4.0);
        let locked = lock_on(&m, &seen(&row, far, 2.0), 0.01, &match_params, &params)
            .expect("the pose allows 4 m");
        assert!((locked.offset + far).norm() < 1e-9, "{:?}", locked.offset);
        assert_eq!(locked.matches.len(), 7);
        // Under σ 0.5 m (1.5 m) no shift that fits is allowed.
        assert_eq!(
            lock_on(&m, &seen(&row, far, 0.5), 0.01, &match_params, &params),
            None
        );
    }

    #[test]
    fn a_lock_on_turns_the_tracks_by_the_heading_they_were_dead_reckoned_under() {
        // A row of 11 trunks 1 m apart along east and poles at 1.5, 4.5 and 7.5 m, seen under a
        // heading 3° off: each track is turned 3° about the newest one (the trunk at 10 m), then
        // moved (0.3, −0.4) m by the pose's error.
        let mut m = map();
        m.landmarks.clear();
        let (t, p) = (LandmarkClass::Trunk, LandmarkClass::Pole);
        let mut row: Vec<(LandmarkClass, f64)> = vec![(p, 1.5), (p, 4.5), (p, 7.5)];
        row.extend((0..=10).map(|i| (t, i as f64)));
        for (id, &(class, x)) in row.iter().enumerate() {
            m.landmarks.push(PriorLandmark {
                id: id as u64,
                class,
                row: Some(0),
                enu: Vector3::new(x, 0.0, 0.0),
                covariance: Matrix3::from_diagonal(&Vector3::new(9e-4, 9e-4, 0.25)),
            });
        }
        let (match_params, params) = lock_params();
        let (pivot, off, heading) = (Vector2::new(10.0, 0.0), Vector2::new(0.3, -0.4), 3f64);
        let turned = nalgebra::Rotation2::new(heading.to_radians());
        let tracks: Vec<WaitingTrack> = seen(&row, Vector2::zeros(), 0.5)
            .into_iter()
            .map(|w| WaitingTrack {
                position: pivot + turned * (w.position - pivot) + off,
                ..w
            })
            .collect();
        // The pose's heading σ 1° allows 3.03°: the turn back, and every track on its landmark.
        let locked = lock_on(&m, &tracks, 1f64.to_radians(), &match_params, &params)
            .expect("the turned row fits");
        assert!(
            (locked.turn + heading.to_radians()).abs() < 1e-9,
            "{locked:?}"
        );
        assert!((locked.offset + off).norm() < 1e-9, "{locked:?}");
        let all: Vec<(usize, usize)> = (0..row.len()).map(|i| (i, i)).collect();
        assert_eq!(locked.matches, all);
        // Under σ 0.005° no turn is allowed: a shift alone leaves track d m along the row from
        // the newest sin 3° · d north of its landmark, less the shift's own north part, so only
        // tracks within 0.4 m / sin 3° = 7.64 m of one another fit within 0.2 m: at most 8
        // trunks and the 3 poles.
        let shifted = lock_on(&m, &tracks, 0.005f64.to_radians(), &match_params, &params);
        assert!(
            shifted.as_ref().map_or(0, |l| l.matches.len()) <= 11,
            "{shifted:?}"
        );
    }

    #[test]
    fn a_match_must_agree_with_the_shifts_of_the_last_seconds() {
        let params = MatchParams {
            gate: 9.21,
            model_sigma: 0.05,
            consistency_tolerance: 0.35,
            consistency_horizon_ns: 3_000_000_000,
        };
        let mut c = ShiftConsensus::default();
        let at = |s: f64| (s * 1e9) as u64;
        let v = Vector2::new;
        // No consensus yet: held against no shift.
        assert_eq!(c.offer(at(0.0), v(0.1, 0.0), &params), Agreement::Agrees);
        assert_eq!(
            c.offer(at(0.5), v(0.5, 0.0), &params),
            Agreement::Unconfirmed
        );
        assert_eq!(c.offer(at(1.0), v(0.05, 0.05), &params), Agreement::Agrees);
        // Two matches make one: median (0.075, 0.025); a neighbour a vine spacing away is refused,
        // a shift of 0.4 m now agrees though it would not against none.
        assert_eq!(
            c.offer(at(1.5), v(1.05, 0.0), &params),
            Agreement::Contradicts
        );
        assert_eq!(c.offer(at(2.0), v(0.4, 0.0), &params), Agreement::Agrees);
        // Three seconds after the last, the consensus is gone.
        assert_eq!(
            c.offer(at(5.5), v(0.9, 0.0), &params),
            Agreement::Unconfirmed
        );
        assert_eq!(c.offer(at(5.6), v(0.3, 0.0), &params), Agreement::Agrees);
        c.offer(at(5.7), v(0.3, 0.1), &params);
        assert_eq!(
            c.offer(at(5.8), v(0.9, 0.0), &params),
            Agreement::Contradicts
        );
        c.reset();
        assert_eq!(
            c.offer(at(5.9), v(0.9, 0.0), &params),
            Agreement::Unconfirmed
        );
    }

    #[test]
    fn the_tally_counts_each_keyframes_commits() {
        let mut t = MatchTally::default();
        t.count(10, Match::Landmark(1));
        t.count(10, Match::Unmatched);
        t.count(20, Match::Ambiguous(2));
        t.count(20, Match::Inconsistent(4));
        assert_eq!(
            t.tracks_matched + t.tracks_unmatched + t.tracks_ambiguous + t.tracks_inconsistent,
            4
        );
        assert_eq!(
            t.per_keyframe,
            vec![
                KeyframeMatches {
                    stamp_ns: 10,
                    matched: 1,
                    ambiguous: 0,
                    unmatched: 1,
                    inconsistent: 0
                },
                KeyframeMatches {
                    stamp_ns: 20,
                    matched: 0,
                    ambiguous: 1,
                    unmatched: 0,
                    inconsistent: 1
                },
            ]
        );
    }
}
