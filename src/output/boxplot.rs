//! A PNG box plot, the paper's Fig. 5: one box per series (an ablation configuration), grouped
//! (by campaign). A box spans the quartiles Q1–Q3 with the median as a black line, all three as
//! `stats::quantile` takes them — the sorted sample at index round((n − 1)·q), halves rounded
//! away from zero, no interpolation, so every edge is a measured value (the tables' median is
//! the same); the whiskers reach the farthest values within 1.5 IQR of the box (Tukey) and the
//! values beyond are rings. The y axis is logarithmic when the values span more than
//! [`LOG_SPAN`]× (a centimetre beside a metre and a half), else linear from 0. Text, colours and
//! markers as in `plot`.

use std::ops::Range;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::map_files::OutputError;
use super::plot::{font, register_font, render_png, DrawResult, Mark};
use crate::stats::quantile;

/// Above this ratio of the largest to the smallest value the y axis is logarithmic.
pub const LOG_SPAN: f64 = 30.0;
/// Values drawn on a logarithmic axis are at least this (a zero has no place there).
const LOG_FLOOR: f64 = 1e-3;
pub const DEFAULT_SIZE: (u32, u32) = (1600, 900);
const GRID: RGBColor = RGBColor(215, 215, 215);
const SEPARATOR: RGBColor = RGBColor(242, 242, 242);
const NOTE: RGBColor = RGBColor(90, 90, 90);

/// The statistics of one box.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxStats {
    pub n: usize,
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
    /// The whiskers' ends: the smallest and the largest value within 1.5 IQR of the box.
    pub low: f64,
    pub high: f64,
    /// The values beyond the whiskers, ascending.
    pub outliers: Vec<f64>,
}

/// The box of the finite `values`; None when there are none.
pub fn box_stats(values: &[f64]) -> Option<BoxStats> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let (q1, median, q3) = (
        quantile(&sorted, 0.25),
        quantile(&sorted, 0.5),
        quantile(&sorted, 0.75),
    );
    let reach = 1.5 * (q3 - q1);
    let fences = q1 - reach..=q3 + reach;
    // Q1 and Q3 are samples inside the fences, so both whiskers have an end.
    let low = *sorted.iter().find(|v| fences.contains(v))?;
    let high = *sorted.iter().rev().find(|v| fences.contains(v))?;
    let outliers = sorted
        .iter()
        .copied()
        .filter(|v| !fences.contains(v))
        .collect();
    Some(BoxStats {
        n: sorted.len(),
        q1,
        median,
        q3,
        low,
        high,
        outliers,
    })
}

/// A series: one box in every group.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxSeries {
    pub label: String,
    pub colour: [u8; 3],
}

/// Boxes side by side: per series its values, in the order of [`BoxPlot::series`].
#[derive(Clone, Debug, PartialEq)]
pub struct BoxGroup {
    pub name: String,
    pub values: Vec<Vec<f64>>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct BoxPlot {
    pub title: String,
    pub y_label: String,
    /// Image size, pixels.
    pub width: u32,
    pub height: u32,
    pub series: Vec<BoxSeries>,
    pub groups: Vec<BoxGroup>,
}

// Layout, pixels: title; plot; under it a count per box and the group names; the legend; a note
// on the statistics.
const TITLE_H: i32 = 50;
const PLOT_TOP_GAP: i32 = 10;
const PLOT_LEFT: i32 = 110;
const PLOT_RIGHT_GAP: i32 = 30;
const X_LABEL_H: i32 = 58;
const LEGEND_H: i32 = 40;
const NOTE_H: i32 = 30;
const LEGEND_COLUMN_W: i32 = 230;
/// Shares of a group's width between groups, and of a series' slot the box fills.
const GROUP_PAD: f64 = 0.1;
const BOX_SHARE: f64 = 0.7;
const MIN_SIZE: (u32, u32) = (480, 360);

/// The plot area: x left..right, y top..bottom, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Frame {
    left: i32,
    right: i32,
    top: i32,
    bottom: i32,
}

fn size(plot: &BoxPlot) -> (u32, u32) {
    (plot.width.max(MIN_SIZE.0), plot.height.max(MIN_SIZE.1))
}

fn frame(plot: &BoxPlot) -> Frame {
    let (w, h) = size(plot);
    Frame {
        left: PLOT_LEFT,
        right: w as i32 - PLOT_RIGHT_GAP,
        top: TITLE_H + PLOT_TOP_GAP,
        bottom: h as i32 - X_LABEL_H - LEGEND_H - NOTE_H,
    }
}

/// The pixel columns of every box, per group in series order (where it is drawn when it has values).
pub fn box_columns(plot: &BoxPlot) -> Vec<Vec<Range<i32>>> {
    let f = frame(plot);
    let group_w = f64::from(f.right - f.left) / plot.groups.len().max(1) as f64;
    let slot = group_w * (1.0 - 2.0 * GROUP_PAD) / plot.series.len().max(1) as f64;
    (0..plot.groups.len())
        .map(|g| {
            (0..plot.series.len())
                .map(|s| {
                    let centre = f64::from(f.left)
                        + group_w * (g as f64 + GROUP_PAD)
                        + slot * (s as f64 + 0.5);
                    let half = slot * BOX_SHARE / 2.0;
                    (centre - half).round() as i32..(centre + half).round() as i32
                })
                .collect()
        })
        .collect()
}

/// The y axis: its range and whether it is logarithmic.
#[derive(Clone, Copy, Debug, PartialEq)]
struct YAxis {
    lo: f64,
    hi: f64,
    log: bool,
}

/// The smallest of 1, 2, 5 × 10^k at least `v` (> 0).
fn nice_up(v: f64) -> f64 {
    let e = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * e)
        .find(|&x| x >= v * (1.0 - 1e-12))
        .unwrap_or(10.0 * e)
}

/// The largest of 1, 2, 5 × 10^k at most `v` (> 0).
fn nice_down(v: f64) -> f64 {
    let e = 10f64.powf(v.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * e)
        .find(|&x| x <= v * (1.0 + 1e-12))
        .unwrap_or(e)
}

fn y_axis(plot: &BoxPlot) -> YAxis {
    let values = || {
        plot.groups
            .iter()
            .flat_map(|g| g.values.iter().flatten())
            .copied()
            .filter(|v| v.is_finite())
    };
    let (min, max) = values().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !(max > 0.0) {
        return YAxis {
            lo: 0.0,
            hi: 1.0,
            log: false,
        };
    }
    let min = min.max(LOG_FLOOR);
    if max / min > LOG_SPAN {
        YAxis {
            lo: nice_down(min),
            hi: nice_up(max),
            log: true,
        }
    } else {
        let step = nice_up(max / 5.0);
        YAxis {
            lo: 0.0,
            hi: (max / step).ceil() * step,
            log: false,
        }
    }
}

impl YAxis {
    /// The pixel row of `v` in `f`.
    fn px(&self, v: f64, f: &Frame) -> f64 {
        let share = if self.log {
            (self.hi.ln() - v.max(LOG_FLOOR).ln()) / (self.hi.ln() - self.lo.ln())
        } else {
            (self.hi - v) / (self.hi - self.lo)
        };
        f64::from(f.top) + share * f64::from(f.bottom - 1 - f.top)
    }

    /// The labelled values: 1, 2, 5 × 10^k on a logarithmic axis, multiples of a 1-2-5 step on a
    /// linear one (the label's decimals follow the step, or the value on a log axis).
    fn ticks(&self) -> Vec<(f64, String)> {
        let label = |v: f64, unit: f64| {
            let decimals = (-(unit.log10() + 1e-9).floor()).clamp(0.0, 6.0) as usize;
            format!("{v:.decimals$}")
        };
        if self.log {
            let (e0, e1) = (
                self.lo.log10().floor() as i32,
                self.hi.log10().ceil() as i32,
            );
            (e0..=e1)
                .flat_map(|e| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(e)))
                .filter(|v| *v >= self.lo * (1.0 - 1e-9) && *v <= self.hi * (1.0 + 1e-9))
                .map(|v| (v, label(v, v)))
                .collect()
        } else {
            let step = nice_up(self.hi / 5.0);
            (0..)
                .map(|k| k as f64 * step)
                .take_while(|v| *v <= self.hi * (1.0 + 1e-9))
                .map(|v| (v, label(v, step)))
                .collect()
        }
    }
}

/// Draws `plot` and writes it as a PNG to `path`, whole or not at all.
pub fn plot_boxes(path: &Path, plot: &BoxPlot) -> Result<(), OutputError> {
    register_font();
    if plot
        .groups
        .iter()
        .any(|g| g.values.len() != plot.series.len())
    {
        return Err(OutputError::encode(
            path,
            format!(
                "every group needs values for each of the {} series",
                plot.series.len()
            ),
        ));
    }
    render_png(path, size(plot), |root| draw(root, plot))
}

fn rgb(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    plot: &BoxPlot,
) -> DrawResult<DB, Vec<Mark>> {
    let (w, h) = size(plot);
    let (f, y) = (frame(plot), y_axis(plot));
    root.fill(&WHITE)?;
    let centred = |size: f64| font(size).pos(Pos::new(HPos::Center, VPos::Center));
    if !plot.title.is_empty() {
        root.draw(&Text::new(
            plot.title.clone(),
            (w as i32 / 2, TITLE_H / 2 + 4),
            centred(26.0),
        ))?;
    }
    // Grid and y labels, group separators, then the axes over them.
    for (v, label) in y.ticks() {
        let row = y.px(v, &f).round() as i32;
        root.draw(&PathElement::new(vec![(f.left, row), (f.right, row)], GRID))?;
        root.draw(&Text::new(
            label,
            (f.left - 8, row),
            font(17.0).pos(Pos::new(HPos::Right, VPos::Center)),
        ))?;
    }
    let y_mid = (f.top + f.bottom) / 2;
    root.draw(&Text::new(
        plot.y_label.clone(),
        (22, y_mid),
        centred(20.0).transform(FontTransform::Rotate270),
    ))?;
    let columns = box_columns(plot);
    let group_w = f64::from(f.right - f.left) / plot.groups.len().max(1) as f64;
    for (g, group) in plot.groups.iter().enumerate() {
        let x = |share: f64| (f64::from(f.left) + group_w * (g as f64 + share)).round() as i32;
        if g > 0 {
            root.draw(&PathElement::new(
                vec![(x(0.0), f.top), (x(0.0), f.bottom)],
                SEPARATOR.stroke_width(2),
            ))?;
        }
        root.draw(&Text::new(
            group.name.clone(),
            (x(0.5), f.bottom + 40),
            centred(20.0),
        ))?;
    }
    root.draw(&PathElement::new(
        vec![(f.left, f.top), (f.left, f.bottom), (f.right, f.bottom)],
        BLACK,
    ))?;

    let clip = [f.left, f.top, f.right, f.bottom];
    let mut marks = Vec::new();
    for (group, group_columns) in plot.groups.iter().zip(&columns) {
        for ((values, series), column) in group.values.iter().zip(&plot.series).zip(group_columns) {
            let colour = rgb(series.colour);
            let centre = (column.start + column.end) / 2;
            root.draw(&Text::new(
                format!("n = {}", values.iter().filter(|v| v.is_finite()).count()),
                (centre, f.bottom + 14),
                centred(14.0).color(&NOTE),
            ))?;
            let Some(b) = box_stats(values) else { continue };
            let row = |v: f64| y.px(v, &f).round() as i32;
            let quarter = (column.end - column.start) / 4;
            for (end, edge) in [(b.high, b.q3), (b.low, b.q1)] {
                root.draw(&PathElement::new(
                    vec![(centre, row(end)), (centre, row(edge))],
                    colour.stroke_width(2),
                ))?;
                root.draw(&PathElement::new(
                    vec![(centre - quarter, row(end)), (centre + quarter, row(end))],
                    colour.stroke_width(2),
                ))?;
            }
            let corners = [(column.start, row(b.q3)), (column.end, row(b.q1))];
            root.draw(&Rectangle::new(corners, colour.mix(0.35).filled()))?;
            root.draw(&Rectangle::new(corners, colour.stroke_width(2)))?;
            root.draw(&PathElement::new(
                vec![(column.start, row(b.median)), (column.end, row(b.median))],
                BLACK.stroke_width(3),
            ))?;
            for v in &b.outliers {
                marks.push(Mark {
                    x: f64::from(centre),
                    y: y.px(*v, &f),
                    outer: 4.5,
                    inner: 3.0,
                    colour: series.colour,
                    opacity: 1.0,
                    clip,
                });
            }
        }
    }

    // The legend, one column per series, centred; the note on the statistics below it.
    let legend_y = h as i32 - NOTE_H - LEGEND_H / 2;
    let left = (w as i32 - plot.series.len() as i32 * LEGEND_COLUMN_W) / 2;
    for (i, series) in plot.series.iter().enumerate() {
        let x = left + i as i32 * LEGEND_COLUMN_W;
        root.draw(&Rectangle::new(
            [(x, legend_y - 9), (x + 28, legend_y + 9)],
            rgb(series.colour).mix(0.35).filled(),
        ))?;
        root.draw(&Rectangle::new(
            [(x, legend_y - 9), (x + 28, legend_y + 9)],
            rgb(series.colour).stroke_width(2),
        ))?;
        root.draw(&Text::new(
            series.label.clone(),
            (x + 40, legend_y + 2),
            font(18.0).pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    let scale = if y.log {
        "logarithmic y axis"
    } else {
        "linear y axis"
    };
    let note = format!("box: Q1–Q3, black line: median (sorted sample at rank round((n−1)q), no interpolation); whiskers: farthest values within 1.5 IQR; rings: beyond; {scale}");
    root.draw(&Text::new(
        note,
        (w as i32 / 2, h as i32 - NOTE_H / 2),
        centred(15.0).color(&NOTE),
    ))?;
    Ok(marks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_statistics_by_hand() {
        // Sorted: 1 … 9, 150 (n = 10, (n − 1)q = 2.25, 4.5, 6.75 → ranks 2, 5, 7): Q1 3, median 6,
        // Q3 8; IQR 5, fences −4.5 and 15.5: whiskers 1 and 9, 150 beyond.
        let b = box_stats(&[5.0, 1.0, 3.0, 2.0, 4.0, 6.0, 7.0, 8.0, 9.0, 150.0]).unwrap();
        assert_eq!(
            b,
            BoxStats {
                n: 10,
                q1: 3.0,
                median: 6.0,
                q3: 8.0,
                low: 1.0,
                high: 9.0,
                outliers: vec![150.0]
            }
        );
        // With −20 too (n = 11, ranks round(2.5) = 3, 5, round(7.5) = 8): Q1 3, median 5, Q3 8;
        // the same fences, so −20 is beyond the lower whisker; NaN is left out.
        let b = box_stats(&[
            5.0,
            1.0,
            3.0,
            2.0,
            4.0,
            6.0,
            7.0,
            8.0,
            9.0,
            150.0,
            -20.0,
            f64::NAN,
        ])
        .unwrap();
        assert_eq!(
            b,
            BoxStats {
                n: 11,
                q1: 3.0,
                median: 5.0,
                q3: 8.0,
                low: 1.0,
                high: 9.0,
                outliers: vec![-20.0, 150.0]
            }
        );
        assert_eq!(
            box_stats(&[2.0]),
            Some(BoxStats {
                n: 1,
                q1: 2.0,
                median: 2.0,
                q3: 2.0,
                low: 2.0,
                high: 2.0,
                outliers: vec![]
            })
        );
        assert_eq!(box_stats(&[f64::NAN]), None);
        assert_eq!(box_stats(&[]), None);
    }

    #[test]
    fn the_png_has_its_size_and_each_box_in_its_column() {
        let (red, green) = ([214, 39, 40], [44, 160, 44]);
        let plot = BoxPlot {
            title: "t".into(),
            y_label: "error [m]".into(),
            width: 900,
            height: 500,
            series: vec![
                BoxSeries {
                    label: "a".into(),
                    colour: red,
                },
                BoxSeries {
                    label: "b".into(),
                    colour: green,
                },
            ],
            groups: vec![
                BoxGroup {
                    name: "february".into(),
                    values: vec![vec![0.02, 0.05, 0.08, 0.1, 0.3, 1.4], vec![0.1, 0.12, 0.2]],
                },
                BoxGroup {
                    name: "august".into(),
                    values: vec![vec![0.3, 0.5, 0.6], vec![]],
                },
            ],
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ablation.png");
        plot_boxes(&path, &plot).unwrap();
        let image = image::open(&path).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), (900, 500));
        let f = frame(&plot);
        // Pixels of the series' colour inside the plot, in each box's columns: the box's edges
        // and whiskers; none where a box has no values.
        let coloured = |columns: &Range<i32>, colour: [u8; 3]| {
            columns
                .clone()
                .flat_map(|x| (f.top..f.bottom).map(move |y| (x, y)))
                .filter(|&(x, y)| image.get_pixel(x as u32, y as u32).0 == colour)
                .count()
        };
        let columns = box_columns(&plot);
        for (g, group) in plot.groups.iter().enumerate() {
            for (s, series) in plot.series.iter().enumerate() {
                let n = coloured(&columns[g][s], series.colour);
                assert_eq!(
                    n > 20,
                    !group.values[s].is_empty(),
                    "group {g} series {s}: {n} pixels"
                );
            }
        }
        // Boxes side by side, groups left to right.
        assert!(
            columns[0][0].end <= columns[0][1].start && columns[0][1].end <= columns[1][0].start,
            "{columns:?}"
        );
        let mismatched = BoxPlot {
            groups: vec![BoxGroup {
                name: "x".into(),
                values: vec![vec![1.0]],
            }],
            ..plot
        };
        assert!(plot_boxes(&path, &mismatched).is_err());
    }

    #[test]
    fn the_y_axis_is_logarithmic_for_a_wide_spread() {
        let plot = |values: Vec<f64>| BoxPlot {
            title: String::new(),
            y_label: String::new(),
            width: 800,
            height: 600,
            series: vec![BoxSeries {
                label: "a".into(),
                colour: [0, 0, 0],
            }],
            groups: vec![BoxGroup {
                name: "g".into(),
                values: vec![values],
            }],
        };
        // 1.2 cm to 1.4 m: log, from 0.01 to 2 m, labelled 0.01, 0.02, 0.05 … 1, 2.
        let y = y_axis(&plot(vec![0.012, 0.3, 1.4]));
        assert_eq!(
            y,
            YAxis {
                lo: 0.01,
                hi: 2.0,
                log: true
            }
        );
        let labels: Vec<String> = y.ticks().into_iter().map(|t| t.1).collect();
        assert_eq!(
            labels,
            ["0.01", "0.02", "0.05", "0.1", "0.2", "0.5", "1", "2"]
        );
        // 5 cm to 0.43 m: linear from 0, step 0.1 (0.43 / 5 → 0.1), to 0.5.
        let y = y_axis(&plot(vec![0.05, 0.43]));
        assert!(!y.log && y.lo == 0.0 && (y.hi - 0.5).abs() < 1e-12, "{y:?}");
        assert_eq!(
            y.ticks().into_iter().map(|t| t.1).collect::<Vec<_>>(),
            ["0.0", "0.1", "0.2", "0.3", "0.4", "0.5"]
        );
        let f = frame(&plot(vec![]));
        assert_eq!(
            (y.px(0.5, &f), y.px(0.0, &f)),
            (f64::from(f.top), f64::from(f.bottom - 1))
        );
        assert_eq!(
            y_axis(&plot(vec![])),
            YAxis {
                lo: 0.0,
                hi: 1.0,
                log: false
            }
        );
    }
}
