//! A change report (`vinept diff`'s diff.geojson) against the changes a simulated campaign made
//! to its vineyard (`changes` of `<campaign>_truth.json`): per kind of change (removed, moved,
//! added), a one-to-one assignment within a radius, precision and recall.
//!
//! A true change counts only where both campaigns could see it: the old map has a landmark within
//! `extent` of it (its campaign mapped that stretch), and a landmark of the new campaign's ground
//! truth within `extent` of it was in view for `min_frames` frames (the simulator's
//! `frames_visible`: the new campaign looked there). A moved landmark is placed where it stands
//! now, as the report places it.

use std::path::Path;

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use super::gaps::{score_places, PlaceScores};
use super::{field, read, EvalError};
use crate::geo::{Datum, Geodetic};

#[derive(Deserialize)]
struct Placed {
    base_enu: [f64; 3],
}

#[derive(Deserialize)]
struct Moved {
    to_enu: [f64; 3],
}

#[derive(Deserialize)]
struct ChangeLog {
    removed: Vec<Placed>,
    moved: Vec<Moved>,
    added: Vec<Placed>,
}

#[derive(Deserialize)]
struct Truth {
    datum: Geodetic,
    changes: Option<ChangeLog>,
}

/// The true changes of a campaign, horizontal ENU of its datum.
pub struct TrueChanges {
    pub datum: Datum,
    pub removed: Vec<Vector2<f64>>,
    pub moved: Vec<Vector2<f64>>,
    pub added: Vec<Vector2<f64>>,
}

/// The datum and the changes of a `<campaign>_truth.json`.
pub fn read_changes(path: &Path) -> Result<TrueChanges, EvalError> {
    let truth: Truth = serde_json::from_str(&read(path)?).map_err(|e| field(path, "(file)", e))?;
    let changes = truth.changes.ok_or_else(|| {
        field(path, "changes", "absent: the campaign was simulated before vinept recorded its changes; simulate it again")
    })?;
    let xy = |e: &[f64; 3]| Vector2::new(e[0], e[1]);
    Ok(TrueChanges {
        datum: Datum(truth.datum),
        removed: changes.removed.iter().map(|c| xy(&c.base_enu)).collect(),
        moved: changes.moved.iter().map(|c| xy(&c.to_enu)).collect(),
        added: changes.added.iter().map(|c| xy(&c.base_enu)).collect(),
    })
}

/// The claims of one kind of change.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ChangeScores {
    pub change: &'static str,
    #[serde(flatten)]
    pub scores: PlaceScores,
}

/// What the report claims, per kind, and where the campaigns looked.
pub struct Claims {
    pub removed: Vec<Vector2<f64>>,
    pub moved: Vec<Vector2<f64>>,
    pub added: Vec<Vector2<f64>>,
    /// The old map's landmarks.
    pub old: Vec<Vector2<f64>>,
    /// The new campaign's true landmarks in view for enough frames.
    pub seen: Vec<Vector2<f64>>,
}

/// Scores the claims against the true changes in view of both campaigns.
pub fn score_changes(
    claims: &Claims,
    truth: &TrueChanges,
    radius: f64,
    extent: f64,
) -> Result<Vec<ChangeScores>, EvalError> {
    let seen = |p: &&Vector2<f64>| claims.seen.iter().any(|q| (q - *p).norm() <= extent);
    [
        ("removed", &claims.removed, &truth.removed),
        ("moved", &claims.moved, &truth.moved),
        ("added", &claims.added, &truth.added),
    ]
    .into_iter()
    .map(|(change, claimed, actual)| {
        let in_view: Vec<Vector2<f64>> = actual.iter().filter(seen).copied().collect();
        Ok(ChangeScores {
            change,
            scores: score_places(claimed, &in_view, &claims.old, radius, extent)?,
        })
    })
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_worked_by_hand() {
        let v = |x: f64| Vector2::new(x, 0.0);
        // The old map covers 0..10 m; the new campaign saw 0..6 m.
        let claims = Claims {
            removed: vec![v(2.05), v(4.0)],
            moved: vec![v(5.5)],
            added: vec![],
            old: (0..=10).map(|x| v(x as f64)).collect(),
            seen: (0..=6).map(|x| v(x as f64)).collect(),
        };
        let truth = TrueChanges {
            datum: Datum(Geodetic {
                lat: 44.5,
                lon: 11.35,
                alt: 40.0,
            }),
            // 9.0 was removed where the new campaign never looked: not counted.
            removed: vec![v(2.0), v(9.0)],
            moved: vec![v(5.3)],
            added: vec![v(3.5)],
        };
        let s = score_changes(&claims, &truth, 0.5, 1.5).unwrap();
        let r = &s[0].scores;
        assert_eq!(
            (r.truth, r.estimated, r.matched),
            (1, 2, 1),
            "4.0 is a false removal"
        );
        assert_eq!((r.precision, r.recall), (Some(0.5), Some(1.0)));
        assert_eq!((s[1].scores.matched, s[1].scores.recall), (1, Some(1.0)));
        assert_eq!(
            (s[2].scores.truth, s[2].scores.recall, s[2].scores.precision),
            (1, Some(0.0), None)
        );
    }
}
