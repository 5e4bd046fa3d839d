//! The inventory as a picture (`inventory.png`): each row a horizontal strip, its places at one
//! scale along it — trunks and poles as discs in the map picture's colours, gaps as red rings —
//! with the row's counts and spacing beside it and a distance axis under the strips.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::map_files::OutputError;
use super::plot::{font, register_font, render_png, DrawResult, Mark, POLE_COLOUR, TRUNK_COLOUR};
use crate::inventory::{Item, RowInventory};

pub const INVENTORY_PNG: &str = "inventory.png";

const GAP_COLOUR: [u8; 3] = [214, 39, 40];
const LINE: RGBColor = RGBColor(190, 190, 190);
// Layout, pixels.
const TITLE_H: i32 = 50;
const STRIP_H: i32 = 56;
const LEFT: i32 = 450;
const RIGHT_GAP: i32 = 30;
const AXIS_H: i32 = 46;
/// The strips' length, pixels, whatever the rows' length in metres.
const PLOT_W: i32 = 1400;

fn label(r: &RowInventory) -> String {
    let spacing = r
        .vine_spacing
        .map_or_else(|| "no spacing".to_string(), |s| format!("{s:.2} m apart"));
    format!(
        "row {}: {} vines, {} posts, {} gaps, {spacing}",
        r.row, r.trunks, r.poles, r.gaps
    )
}

/// A tick step (1, 2 or 5 × 10ⁿ m) giving about ten ticks over `length`.
fn tick_step(length: f64) -> f64 {
    let rough = (length / 10.0).max(1e-3);
    let power = 10f64.powf(rough.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * power)
        .find(|s| *s >= rough)
        .unwrap_or(10.0 * power)
}

/// Draws the rows of `rows` and writes the PNG to `path`, whole or not at all.
pub fn plot_inventory(path: &Path, rows: &[RowInventory], title: &str) -> Result<(), OutputError> {
    register_font();
    let length = rows.iter().map(|r| r.length).fold(0.0, f64::max).max(1.0);
    let height = TITLE_H + STRIP_H * rows.len().max(1) as i32 + AXIS_H;
    let width = LEFT + PLOT_W + RIGHT_GAP;
    render_png(path, (width as u32, height as u32), |root| {
        draw(root, rows, title, length, (width, height))
    })
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    rows: &[RowInventory],
    title: &str,
    length: f64,
    (width, height): (i32, i32),
) -> DrawResult<DB, Vec<Mark>> {
    root.fill(&WHITE)?;
    let x = |along: f64| LEFT as f64 + along / length * PLOT_W as f64;
    root.draw(&Text::new(
        title.to_string(),
        (width / 2, TITLE_H / 2 + 4),
        font(24.0).pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;
    let clip = [0, 0, width, height];
    let mut marks = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        let y = TITLE_H + STRIP_H * i as i32 + STRIP_H / 2;
        root.draw(&Text::new(
            label(r),
            (12, y),
            font(17.0).pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
        root.draw(&PathElement::new(
            vec![(x(0.0) as i32, y), (x(r.length) as i32, y)],
            LINE.stroke_width(2),
        ))?;
        for p in &r.places {
            let (outer, inner, colour) = match p.item {
                Item::Trunk { .. } => (4.5, 0.0, TRUNK_COLOUR),
                Item::Pole { .. } => (6.0, 0.0, POLE_COLOUR),
                Item::Gap => (8.0, 5.5, GAP_COLOUR),
            };
            marks.push(Mark {
                x: x(p.along),
                y: y as f64,
                outer,
                inner,
                colour,
                opacity: 1.0,
                clip,
            });
        }
    }
    let axis_y = TITLE_H + STRIP_H * rows.len().max(1) as i32 + 8;
    draw_axis(root, &x, axis_y, length)?;
    Ok(marks)
}

/// The distance axis under the strips at `axis_y`: a line from 0 to `length` m and a tick every
/// [`tick_step`], `x` mapping metres along to pixels.
pub(super) fn draw_axis<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    x: &impl Fn(f64) -> f64,
    axis_y: i32,
    length: f64,
) -> DrawResult<DB, ()> {
    root.draw(&PathElement::new(
        vec![(x(0.0) as i32, axis_y), (x(length) as i32, axis_y)],
        BLACK,
    ))?;
    let step = tick_step(length);
    for k in 0..=(length / step).floor() as i32 {
        let along = k as f64 * step;
        let px = x(along) as i32;
        root.draw(&PathElement::new(
            vec![(px, axis_y), (px, axis_y + 6)],
            BLACK,
        ))?;
        root.draw(&Text::new(
            format!("{along} m"),
            (px, axis_y + 20),
            font(15.0).pos(Pos::new(HPos::Center, VPos::Center)),
        ))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn ticks_come_at_one_two_or_five() {
        assert_eq!(super::tick_step(100.0), 10.0);
        assert_eq!(super::tick_step(49.9), 5.0);
        assert_eq!(super::tick_step(12.0), 2.0);
    }
}
