//! The inventory of a generated vineyard's exact ground truth against the vines its generator
//! left out (the simulator's own record, not the inventory's reasoning).

use nalgebra::Vector2;
use vinept::eval::gaps::score_places;
use vinept::inventory::{inventory, InventoryParams, Item, RowPoint};
use vinept::sim::campaign::CampaignSpec;

#[test]
fn the_gaps_of_the_seasons_layouts_are_the_vines_their_generator_left_out() {
    let mut total = (0, 0, 0);
    for season in ["february", "march", "august", "september"] {
        let spec = CampaignSpec::from_file(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(format!("campaigns/{season}.toml")),
        )
        .unwrap();
        let layout = spec.vineyard.generate(spec.seed);
        let points: Vec<RowPoint> = layout
            .landmarks
            .iter()
            .map(|l| RowPoint {
                id: l.id,
                class: l.class,
                row: l.row,
                position: l.base.xy(),
            })
            .collect();
        let rows = inventory(&points, &InventoryParams::default());
        let gaps: Vec<Vector2<f64>> = rows
            .iter()
            .flat_map(|r| {
                r.places
                    .iter()
                    .filter(|p| p.item == Item::Gap)
                    .map(|p| p.position)
            })
            .collect();
        let missing: Vec<Vector2<f64>> = layout.missing_vines.iter().map(|m| m.base.xy()).collect();
        let mapped: Vec<Vector2<f64>> = points.iter().map(|p| p.position).collect();
        let s = score_places(&gaps, &missing, &mapped, 0.5, 1.5).unwrap();
        eprintln!(
            "{season}: {} rows, {} trunks; {} missing vines, {} gaps found, {} matched (mean error {:.3} m)",
            rows.len(),
            rows.iter().map(|r| r.trunks).sum::<usize>(),
            s.truth,
            s.estimated,
            s.matched,
            s.mean_error.unwrap_or(f64::NAN)
        );
        assert!(
            s.truth > 5,
            "{season}: the layout has missing vines to find"
        );
        total = (
            total.0 + s.truth,
            total.1 + s.estimated,
            total.2 + s.matched,
        );
    }
    let (truth, estimated, matched) = total;
    let (precision, recall) = (
        matched as f64 / estimated as f64,
        matched as f64 / truth as f64,
    );
    eprintln!("all four: precision {precision:.3}, recall {recall:.3}");
    // On exact positions (3 cm of planting jitter against a 30 cm tolerance) every gap is found
    // and nothing else.
    assert!(
        precision >= 0.98 && recall >= 0.98,
        "precision {precision}, recall {recall}"
    );
}
