//! The change report as a picture (`diff.png`): row by row, the old map's landmarks on one strip
//! and the new map's on the strip under it, at one scale along the row, trunks and poles as
//! discs in the map picture's colours; removed landmarks ringed red on the old strip, added ones
//! green on the new, moved ones purple on both and joined by a line, unmapped ones grey (a faint
//! disc when unconfirmed); landmarks on a stretch the other campaign did not map, and a map's
//! spurious ones, drawn faint.

use std::path::Path;

use nalgebra::Vector2;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::inventory_strip::draw_axis;
use super::map_files::OutputError;
use super::plot::{class_colour, font, register_font, render_png, DrawResult, Mark};
use crate::landmarks::LandmarkClass;
use crate::seasons::diff::{Change, Diff, DiffEntry};

pub const DIFF_PNG: &str = "diff.png";

const REMOVED: [u8; 3] = [214, 39, 40];
const ADDED: [u8; 3] = [44, 160, 44];
const MOVED: [u8; 3] = [148, 103, 189];
const UNMAPPED: [u8; 3] = [150, 150, 150];
const LINE: RGBColor = RGBColor(190, 190, 190);
// Layout, pixels.
const TITLE_H: i32 = 50;
const LANE: i32 = 30;
const ROW_GAP: i32 = 22;
const LEFT: i32 = 360;
const RIGHT_GAP: i32 = 30;
const AXIS_H: i32 = 46;
const PLOT_W: i32 = 1400;

/// One row's entries and where its strip starts along the row, m.
struct RowStrip<'a> {
    row: u32,
    start: f64,
    entries: Vec<&'a DiffEntry>,
}

fn label(r: &RowStrip<'_>) -> String {
    let count = |c| r.entries.iter().filter(|e| e.change == c).count();
    format!(
        "row {}: {} removed, {} added, {} moved",
        r.row,
        count(Change::Removed),
        count(Change::Added),
        count(Change::Moved)
    )
}

/// Draws the rows of `diff` (entries in no row are left out) along `direction` and writes the
/// PNG to `path`, whole or not at all.
pub fn plot_diff(
    path: &Path,
    diff: &Diff,
    direction: Vector2<f64>,
    title: &str,
) -> Result<(), OutputError> {
    register_font();
    let mut rows: Vec<u32> = diff.entries.iter().filter_map(|e| e.row).collect();
    rows.sort_unstable();
    rows.dedup();
    let along = |p: Vector2<f64>| p.dot(&direction);
    let points = |e: &DiffEntry| {
        [e.old_xy, e.new_xy]
            .into_iter()
            .flatten()
            .map(along)
            .collect::<Vec<_>>()
    };
    let strips: Vec<RowStrip<'_>> = rows
        .iter()
        .map(|&row| {
            let entries: Vec<&DiffEntry> =
                diff.entries.iter().filter(|e| e.row == Some(row)).collect();
            let start = entries
                .iter()
                .flat_map(|e| points(e))
                .fold(f64::INFINITY, f64::min);
            RowStrip {
                row,
                start,
                entries,
            }
        })
        .collect();
    let length = strips
        .iter()
        .flat_map(|s| {
            s.entries
                .iter()
                .flat_map(|e| points(e))
                .map(move |a| a - s.start)
        })
        .fold(1.0, f64::max);
    let row_h = 2 * LANE + ROW_GAP;
    let height = TITLE_H + row_h * strips.len().max(1) as i32 + AXIS_H;
    let width = LEFT + PLOT_W + RIGHT_GAP;
    render_png(path, (width as u32, height as u32), |root| {
        draw(root, &strips, &along, title, length, (width, height))
    })
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    strips: &[RowStrip<'_>],
    along: &impl Fn(Vector2<f64>) -> f64,
    title: &str,
    length: f64,
    (width, height): (i32, i32),
) -> DrawResult<DB, Vec<Mark>> {
    root.fill(&WHITE)?;
    let x = |a: f64| LEFT as f64 + a / length * PLOT_W as f64;
    root.draw(&Text::new(
        title.to_string(),
        (width / 2, TITLE_H / 2 + 4),
        font(22.0).pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;
    let clip = [0, 0, width, height];
    let mut marks = Vec::new();
    let row_h = 2 * LANE + ROW_GAP;
    for (i, s) in strips.iter().enumerate() {
        let top = TITLE_H + row_h * i as i32;
        let (y_old, y_new) = (top + LANE / 2, top + LANE + LANE / 2);
        root.draw(&Text::new(
            label(s),
            (12, y_old),
            font(16.0).pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
        for (y, lane) in [(y_old, "old"), (y_new, "new")] {
            root.draw(&Text::new(
                lane,
                (LEFT - 40, y),
                font(15.0).pos(Pos::new(HPos::Left, VPos::Center)),
            ))?;
            let end = s
                .entries
                .iter()
                .flat_map(|e| [e.old_xy, e.new_xy].into_iter().flatten())
                .map(|p| along(p) - s.start)
                .fold(0.0, f64::max);
            root.draw(&PathElement::new(
                vec![(x(0.0) as i32, y), (x(end) as i32, y)],
                LINE.stroke_width(2),
            ))?;
        }
        for e in &s.entries {
            let place = |p: Vector2<f64>| x(along(p) - s.start);
            if let (Change::Moved, Some(a), Some(b)) = (e.change, e.old_xy, e.new_xy) {
                root.draw(&PathElement::new(
                    vec![(place(a) as i32, y_old), (place(b) as i32, y_new)],
                    RGBColor(MOVED[0], MOVED[1], MOVED[2]).stroke_width(2),
                ))?;
            }
            let radius = match e.class {
                LandmarkClass::Trunk => 4.5,
                LandmarkClass::Pole => 6.0,
            };
            let opacity = if matches!(
                e.change,
                Change::Outside | Change::Unconfirmed | Change::Spurious
            ) {
                0.3
            } else {
                1.0
            };
            for (point, y, ring) in [
                (
                    e.old_xy,
                    y_old,
                    matches!(
                        e.change,
                        Change::Removed | Change::Moved | Change::Unmapped | Change::Unconfirmed
                    ),
                ),
                (
                    e.new_xy,
                    y_new,
                    matches!(
                        e.change,
                        Change::Added | Change::Moved | Change::Unmapped | Change::Unconfirmed
                    ),
                ),
            ] {
                let Some(p) = point else { continue };
                let (px, py) = (place(p), y as f64);
                marks.push(Mark {
                    x: px,
                    y: py,
                    outer: radius,
                    inner: 0.0,
                    colour: class_colour(e.class),
                    opacity,
                    clip,
                });
                if ring {
                    let colour = match e.change {
                        Change::Removed => REMOVED,
                        Change::Added => ADDED,
                        Change::Unmapped | Change::Unconfirmed => UNMAPPED,
                        _ => MOVED,
                    };
                    marks.push(Mark {
                        x: px,
                        y: py,
                        outer: radius + 5.0,
                        inner: radius + 2.5,
                        colour,
                        opacity: 1.0,
                        clip,
                    });
                }
            }
        }
    }
    let axis_y = TITLE_H + row_h * strips.len().max(1) as i32 + 8;
    draw_axis(root, &x, axis_y, length)?;
    Ok(marks)
}
