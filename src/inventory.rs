//! The vineyard's inventory from a map: per row its trunks and poles in order along the row, the
//! vine spacing, and the gaps where the planting pattern says a vine is missing.
//!
//! A row's vines are planted at one spacing, and a post stands half a spacing from the vines on
//! either side of it, so
//! 1. the row's direction is the principal axis of its points, and each point's place along the
//!    row its offset along that axis;
//! 2. the vine spacing is the median distance between consecutive trunks (robust to the few gaps);
//! 3. two consecutive trunks k spacings apart (k ≥ 2, within `tolerance` of a whole number) have
//!    k − 1 vines missing between them, spread evenly;
//! 4. at either end of the row's mapped stretch, a post followed by its first trunk k + ½
//!    spacings away has k vines missing next to it.
//!
//! A gap is where the map has no trunk: a vine that died, or one the robot did not map (hidden,
//! not detected). The map alone cannot tell the two apart; `vinept eval gaps` scores the gaps
//! against a simulated layout's known missing vines. Written by hand: it is a median and a few
//! comparisons along each row.

use std::collections::BTreeMap;

use nalgebra::Vector2;
use serde::Serialize;

use crate::landmarks::LandmarkClass;
use crate::mapping::rows::principal_direction;
use crate::stats::median;

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct InventoryParams {
    /// How far from a whole number of spacings (as a fraction of the spacing) a distance may be
    /// and still count as that many spacings; beyond, the stretch is irregular and no gap is
    /// claimed there.
    pub tolerance: f64,
    /// Fewest trunks a row needs for its spacing (and so its gaps) to be estimated.
    pub min_trunks: usize,
}

impl Default for InventoryParams {
    fn default() -> Self {
        InventoryParams {
            tolerance: 0.3,
            min_trunks: 4,
        }
    }
}

/// A map point with its row, in the local ENU frame (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RowPoint {
    pub id: u64,
    pub class: LandmarkClass,
    pub row: u32,
    pub position: Vector2<f64>,
}

/// What stands at one place of a row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Item {
    Trunk {
        id: u64,
    },
    Pole {
        id: u64,
    },
    /// A place of the planting pattern without a trunk on the map.
    Gap,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Place {
    pub item: Item,
    pub position: Vector2<f64>,
    /// Distance along the row from its first item, m.
    pub along: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RowInventory {
    pub row: u32,
    /// Every item in order along the row, gaps included.
    pub places: Vec<Place>,
    pub trunks: usize,
    pub poles: usize,
    pub gaps: usize,
    /// The median distance between consecutive trunks, m; None with too few trunks.
    pub vine_spacing: Option<f64>,
    /// From the first item to the last, m.
    pub length: f64,
    /// Trunk-to-trunk distances that are no whole number of spacings (no gap claimed there).
    pub irregular: usize,
}

/// The inventory of every row of `points` (points without a row are for the caller to drop),
/// rows in ascending number.
pub fn inventory(points: &[RowPoint], params: &InventoryParams) -> Vec<RowInventory> {
    let mut rows: BTreeMap<u32, Vec<&RowPoint>> = BTreeMap::new();
    for p in points {
        rows.entry(p.row).or_default().push(p);
    }
    rows.into_iter()
        .map(|(row, members)| row_inventory(row, &members, params))
        .collect()
}

/// The whole number of spacings `distance` is, when it is within `tolerance` of one.
fn whole_spacings(distance: f64, spacing: f64, tolerance: f64) -> Option<u32> {
    let k = (distance / spacing).round();
    ((distance / spacing - k).abs() <= tolerance && k >= 0.0).then_some(k as u32)
}

fn row_inventory(row: u32, members: &[&RowPoint], params: &InventoryParams) -> RowInventory {
    let xy: Vec<Vector2<f64>> = members.iter().map(|p| p.position).collect();
    let axis = principal_direction(&xy);
    let mut order: Vec<usize> = (0..members.len()).collect();
    order.sort_by(|&a, &b| {
        xy[a]
            .dot(&axis)
            .total_cmp(&xy[b].dot(&axis))
            .then(members[a].id.cmp(&members[b].id))
    });
    let origin = order.first().map_or(0.0, |&i| xy[i].dot(&axis));
    let mut places: Vec<Place> = order
        .iter()
        .map(|&i| Place {
            item: match members[i].class {
                LandmarkClass::Trunk => Item::Trunk { id: members[i].id },
                LandmarkClass::Pole => Item::Pole { id: members[i].id },
            },
            position: xy[i],
            along: xy[i].dot(&axis) - origin,
        })
        .collect();
    let trunks: Vec<Place> = places
        .iter()
        .filter(|p| matches!(p.item, Item::Trunk { .. }))
        .copied()
        .collect();
    let poles = places.len() - trunks.len();
    let spacing = (trunks.len() >= params.min_trunks)
        .then(|| {
            let mut distances: Vec<f64> =
                trunks.windows(2).map(|w| w[1].along - w[0].along).collect();
            median(&mut distances)
        })
        .filter(|s| *s > 0.0);
    let mut gaps = Vec::new();
    let mut irregular = 0;
    if let Some(spacing) = spacing {
        let gap_at = |from: &Place, towards: Vector2<f64>, steps: f64| {
            let direction = (towards - from.position)
                .try_normalize(1e-9)
                .unwrap_or(axis);
            Place {
                item: Item::Gap,
                position: from.position + direction * steps * spacing,
                along: from.along + steps * spacing,
            }
        };
        for w in trunks.windows(2) {
            let distance = w[1].along - w[0].along;
            match whole_spacings(distance, spacing, params.tolerance) {
                Some(k) if k >= 2 => {
                    // Evenly between the two trunks, following the row if it bows.
                    for j in 1..k {
                        let t = j as f64 / k as f64;
                        gaps.push(Place {
                            item: Item::Gap,
                            position: w[0].position + (w[1].position - w[0].position) * t,
                            along: w[0].along + distance * t,
                        });
                    }
                }
                Some(_) => {}
                None => irregular += 1,
            }
        }
        // A post at an end of the stretch stands half a spacing from the vine next to it.
        let ends = [
            (places.first().copied(), trunks.first().copied(), 1.0),
            (places.last().copied(), trunks.last().copied(), -1.0),
        ];
        for (end, trunk, sign) in ends {
            let (Some(post), Some(trunk)) = (end, trunk) else {
                continue;
            };
            if !matches!(post.item, Item::Pole { .. }) {
                continue;
            }
            let distance = (trunk.along - post.along).abs() - spacing / 2.0;
            if let Some(k) = whole_spacings(distance, spacing, params.tolerance) {
                for j in 0..k {
                    let mut gap = gap_at(&post, trunk.position, 0.5 + j as f64);
                    gap.along = post.along + sign * (0.5 + j as f64) * spacing;
                    gaps.push(gap);
                }
            }
        }
    }
    let gap_count = gaps.len();
    places.extend(gaps);
    places.sort_by(|a, b| a.along.total_cmp(&b.along));
    RowInventory {
        row,
        length: places.last().map_or(0.0, |p| p.along),
        places,
        trunks: trunks.len(),
        poles,
        gaps: gap_count,
        vine_spacing: spacing,
        irregular,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row along azimuth `heading` (rad), posts every 5 vines from s = 0, vines at 0.5, 1.5, …
    /// spacings from each post, leaving out the vines at the indices in `missing`.
    fn row(heading: f64, spacing: f64, vines: usize, missing: &[usize]) -> Vec<RowPoint> {
        let along = Vector2::new(heading.cos(), heading.sin());
        let mut points = Vec::new();
        let mut id = 0;
        for v in 0..vines {
            if v % 5 == 0 {
                points.push(RowPoint {
                    id,
                    class: LandmarkClass::Pole,
                    row: 3,
                    position: along * (v as f64 * spacing),
                });
                id += 1;
            }
            if !missing.contains(&v) {
                points.push(RowPoint {
                    id,
                    class: LandmarkClass::Trunk,
                    row: 3,
                    position: along * ((v as f64 + 0.5) * spacing),
                });
                id += 1;
            }
        }
        points
    }

    fn gap_positions(inventory: &RowInventory) -> Vec<f64> {
        inventory
            .places
            .iter()
            .filter(|p| p.item == Item::Gap)
            .map(|p| p.along)
            .collect()
    }

    #[test]
    fn gaps_are_found_where_the_vines_are_missing_and_nowhere_else() {
        // 30 vines 1.1 m apart; missing: one alone (7), two together (12, 13), one beside a
        // post (15, half a spacing after the post at 15 × 1.1 m) and the first of the row (0).
        let points = row(0.35, 1.1, 30, &[0, 7, 12, 13, 15]);
        let found = inventory(&points, &InventoryParams::default());
        assert_eq!(found.len(), 1);
        let r = &found[0];
        assert_eq!((r.row, r.trunks, r.poles, r.gaps), (3, 25, 6, 5));
        assert!((r.vine_spacing.unwrap() - 1.1).abs() < 1e-9);
        let expected: Vec<f64> = [0, 7, 12, 13, 15]
            .iter()
            .map(|&v| (v as f64 + 0.5) * 1.1)
            .collect();
        let got = gap_positions(r);
        assert_eq!(got.len(), expected.len(), "{got:?}");
        for (g, e) in got.iter().zip(&expected) {
            assert!((g - e).abs() < 1e-9, "{got:?} vs {expected:?}");
        }
        assert_eq!(r.irregular, 0);
        // In order along the row: the post at 0, the gap of vine 0, then the trunk of vine 1.
        assert!(matches!(r.places[0].item, Item::Pole { .. }));
        assert_eq!(r.places[1].item, Item::Gap);
        assert!(matches!(r.places[2].item, Item::Trunk { .. }));
    }

    #[test]
    fn a_complete_row_has_no_gap_and_a_crooked_stretch_claims_none() {
        let complete = row(-1.2, 0.9, 20, &[]);
        let r = &inventory(&complete, &InventoryParams::default())[0];
        assert_eq!((r.gaps, r.irregular), (0, 0));
        // A trunk moved 0.45 spacings towards its neighbour: 0.55 and 1.45 spacings, no whole
        // number either way, so no gap is claimed, and both stretches are irregular.
        let mut crooked = complete.clone();
        let moved = crooked
            .iter_mut()
            .find(|p| p.class == LandmarkClass::Trunk && p.id == 11)
            .unwrap();
        let along = Vector2::new((-1.2f64).cos(), (-1.2f64).sin());
        moved.position -= along * 0.45 * 0.9;
        let r = &inventory(&crooked, &InventoryParams::default())[0];
        assert_eq!((r.gaps, r.irregular), (0, 2));
    }

    #[test]
    fn rows_are_inventoried_apart_and_a_short_row_gets_no_spacing() {
        let mut points = row(0.0, 1.0, 12, &[6]);
        points.extend(row(0.0, 1.0, 3, &[]).into_iter().map(|p| RowPoint {
            row: 4,
            id: p.id + 100,
            position: p.position + Vector2::new(0.0, 2.5),
            ..p
        }));
        let found = inventory(&points, &InventoryParams::default());
        assert_eq!(
            found.iter().map(|r| (r.row, r.gaps)).collect::<Vec<_>>(),
            [(3, 1), (4, 0)]
        );
        assert_eq!(found[1].vine_spacing, None);
    }
}
