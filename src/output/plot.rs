//! A PNG figure of a map: the trajectory, the estimated poles and trunks (filled markers, their
//! σ_h as circles where those are large enough to see), the ground truth (hollow markers) and,
//! optionally, a magnified second panel of one area, all at one scale in both axes.
//!
//! The image is as wide as asked and as tall as the data's aspect needs (within limits), so a
//! long vineyard row is not a thin line in a square of white. The legend has a strip of its own
//! below the panels and never covers data. Text uses DejaVu Sans embedded in the binary (the
//! `dejavu` crate; plotters' `ab_glyph` backend loads no system fonts), so an installed
//! `vinept` draws the same pixels on any machine.

use std::ops::{Range, RangeInclusive};
use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::map_files::OutputError;
use crate::files::write_atomic;
use crate::geo::EnuRect;
use crate::landmarks::{LandmarkClass, MapPoint};
use crate::mapping::MapResult;

/// A name of our own, so that nobody else's `register_font("sans-serif", …)` changes our pixels.
const FONT_FAMILY: &str = "vinept-dejavu-sans";

/// Estimated poles and trunks (matplotlib's tab:blue and tab:orange, told apart by colour-blind
/// readers too); the ground truth uses the same colour as a ring.
pub const POLE_COLOUR: [u8; 3] = [31, 119, 180];
pub const TRUNK_COLOUR: [u8; 3] = [255, 127, 14];
const TRAJECTORY_COLOUR: RGBColor = RGBColor(64, 64, 64);
const ZOOM_COLOUR: RGBColor = RGBColor(214, 39, 40);

pub const DEFAULT_WIDTH: u32 = 1600;
/// Limits of the image width; a width outside is clamped.
pub const MIN_WIDTH: u32 = 640;
pub const MAX_WIDTH: u32 = 8000;

/// An estimated landmark to draw, in ENU metres.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewLandmark {
    pub class: LandmarkClass,
    pub xy: [f64; 2],
    /// Horizontal σ (DRMS), m, drawn as a circle of that radius.
    pub sigma_h: Option<f64>,
}

/// A ground-truth landmark to draw, in ENU metres.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewTruth {
    pub class: LandmarkClass,
    pub xy: [f64; 2],
}

/// Everything the figure shows, as plain data (build one with [`map_view`] or by hand).
#[derive(Clone, Debug, PartialEq)]
pub struct MapView {
    pub title: String,
    /// Image width in pixels (clamped to MIN_WIDTH..=MAX_WIDTH); the height follows the data.
    pub width: u32,
    /// The robot's path, ENU east/north, m.
    pub trajectory: Vec<[f64; 2]>,
    pub landmarks: Vec<ViewLandmark>,
    /// None: no ground truth (and no legend entries for it).
    pub ground_truth: Option<Vec<ViewTruth>>,
    /// An area shown magnified in a second panel below the map, and outlined on it.
    pub inset: Option<EnuRect>,
}

/// The view of a back-end result: trajectory, landmarks with σ_h, and the ground truth (WGS84)
/// brought into the result's ENU frame. No inset; set `inset` for one, or see
/// [`MapView::with_inset`].
pub fn map_view(result: &MapResult, ground_truth: Option<&[MapPoint]>, title: &str) -> MapView {
    MapView {
        title: title.to_string(),
        width: DEFAULT_WIDTH,
        trajectory: result
            .trajectory
            .iter()
            .map(|k| [k.pose.translation.x, k.pose.translation.y])
            .collect(),
        landmarks: result
            .landmarks
            .iter()
            .map(|l| ViewLandmark {
                class: l.class,
                xy: [l.enu.x, l.enu.y],
                sigma_h: Some(l.sigma_horizontal()),
            })
            .collect(),
        ground_truth: ground_truth.map(|points| {
            points
                .iter()
                .map(|p| {
                    let enu = result.datum.to_enu(&p.position);
                    ViewTruth {
                        class: p.class,
                        xy: [enu.x, enu.y],
                    }
                })
                .collect()
        }),
        inset: None,
    }
}

/// East × north of an automatic inset, m, for rows running east–west (swapped for north–south):
/// a few vines and a pole or two at a scale where a decimetre shows.
pub const INSET_SIZE: (f64, f64) = (8.0, 4.0);

impl MapView {
    /// The view with `configured` as its inset, else [`auto_inset`]'s choice.
    pub fn with_inset(mut self, configured: Option<EnuRect>) -> MapView {
        self.inset = configured.or_else(|| auto_inset(&self));
        self
    }
}

/// The area an inset shows by default (the paper's Fig. 6 zooms into one): an [`INSET_SIZE`]
/// window, its long side along the ground truth's longer extent (the rows' direction), centred
/// midway between a mapped true pole (one with an estimated pole within half the window's short
/// side) and its nearest estimated pole, for the pole whose distance to that estimate is the
/// median one — the lower median, ties by east then north — of the mapped poles whose window
/// also holds an estimated trunk, or of all mapped poles when none does. A typical pole, not the
/// best or the worst, beside its estimate. None without ground truth or without a mapped pole.
pub fn auto_inset(view: &MapView) -> Option<EnuRect> {
    let truth = view.ground_truth.as_deref()?;
    let estimates: Vec<[f64; 2]> = view
        .landmarks
        .iter()
        .filter(|l| l.class == LandmarkClass::Pole)
        .map(|l| l.xy)
        .collect();
    let extent = bounds(truth.iter().map(|t| &t.xy))?;
    let (w, h) = if extent.x.end - extent.x.start >= extent.y.end - extent.y.start {
        INSET_SIZE
    } else {
        (INSET_SIZE.1, INSET_SIZE.0)
    };
    let distance = |a: &[f64; 2], b: &[f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    // (error, truth, window) per mapped true pole.
    let mut poles: Vec<(f64, [f64; 2], EnuRect)> = truth
        .iter()
        .filter(|t| t.class == LandmarkClass::Pole)
        .filter_map(|t| {
            let nearest = estimates
                .iter()
                .min_by(|a, b| distance(a, &t.xy).total_cmp(&distance(b, &t.xy)))?;
            let centre = [(t.xy[0] + nearest[0]) / 2.0, (t.xy[1] + nearest[1]) / 2.0];
            let error = distance(nearest, &t.xy);
            (error <= w.min(h) / 2.0).then(|| {
                (
                    error,
                    t.xy,
                    EnuRect {
                        x: centre[0] - w / 2.0..centre[0] + w / 2.0,
                        y: centre[1] - h / 2.0..centre[1] + h / 2.0,
                    },
                )
            })
        })
        .collect();
    let trunks: Vec<[f64; 2]> = view
        .landmarks
        .iter()
        .filter(|l| l.class == LandmarkClass::Trunk)
        .map(|l| l.xy)
        .collect();
    let holds_trunk = |r: &EnuRect| {
        trunks
            .iter()
            .any(|p| r.x.contains(&p[0]) && r.y.contains(&p[1]))
    };
    if poles.iter().any(|p| holds_trunk(&p.2)) {
        poles.retain(|p| holds_trunk(&p.2));
    }
    poles.sort_by(|a, b| {
        a.0.total_cmp(&b.0)
            .then(a.1[0].total_cmp(&b.1[0]))
            .then(a.1[1].total_cmp(&b.1[1]))
    });
    let median = poles.len().checked_sub(1)? / 2;
    Some(poles.swap_remove(median).2)
}

// Layout, pixels. Each panel: margins, then plotters' label areas left and below the plot.
const TITLE_H: u32 = 50;
const MARGIN_LEFT: u32 = 12;
const MARGIN_RIGHT: u32 = 30; // room for the last x tick label, centred on the plot's edge
const MARGIN_TOP: u32 = 12;
const ZOOM_MARGIN_TOP: u32 = 34; // the zoom panel's heading
const MARGIN_BOTTOM: u32 = 6;
const Y_LABEL_W: u32 = 90;
const X_LABEL_H: u32 = 60;
const MAIN_PLOT_H: RangeInclusive<u32> = 260..=1600;
const ZOOM_PLOT_H: RangeInclusive<u32> = 220..=1000;
const LEGEND_ROW_H: u32 = 30;
const LEGEND_PAD: u32 = 14;
const LEGEND_COLUMN_W: u32 = 310;

/// One chart: where it sits and the data ranges that give it equal scale.
#[derive(Clone, Debug, PartialEq)]
struct Panel {
    top: u32,
    height: u32,
    plot_w: u32,
    plot_h: u32,
    x: Range<f64>,
    y: Range<f64>,
    /// Metres per pixel, both axes.
    scale: f64,
}

#[derive(Clone, Debug, PartialEq)]
struct Layout {
    width: u32,
    height: u32,
    main: Panel,
    /// The magnified panel and the rectangle it shows (outlined on the main panel).
    zoom: Option<(Panel, EnuRect)>,
    legend_top: u32,
    legend_columns: u32,
}

/// The bounding box of finite points, None when there are none.
fn bounds<'a>(points: impl Iterator<Item = &'a [f64; 2]>) -> Option<EnuRect> {
    points
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .fold(None, |acc: Option<EnuRect>, p| {
            Some(match acc {
                None => EnuRect {
                    x: p[0]..p[0],
                    y: p[1]..p[1],
                },
                Some(r) => EnuRect {
                    x: r.x.start.min(p[0])..r.x.end.max(p[0]),
                    y: r.y.start.min(p[1])..r.y.end.max(p[1]),
                },
            })
        })
}

/// Ranges around `r` (centred) with one scale in both axes over a plot of `w` × `h` pixels.
fn equal_scale(r: &EnuRect, w: u32, h: u32) -> (Range<f64>, Range<f64>, f64) {
    // plotters maps a range onto pixels 0..=w−1.
    let (wp, hp) = (f64::from(w.max(2) - 1), f64::from(h.max(2) - 1));
    let scale = ((r.x.end - r.x.start) / wp).max((r.y.end - r.y.start) / hp);
    let (cx, cy) = ((r.x.start + r.x.end) / 2.0, (r.y.start + r.y.end) / 2.0);
    let (hx, hy) = (scale * wp / 2.0, scale * hp / 2.0);
    (cx - hx..cx + hx, cy - hy..cy + hy, scale)
}

fn panel(
    area: &EnuRect,
    top: u32,
    width: u32,
    margin_top: u32,
    heights: &RangeInclusive<u32>,
) -> Panel {
    let plot_w = width - MARGIN_LEFT - MARGIN_RIGHT - Y_LABEL_W;
    let aspect = (area.y.end - area.y.start) / (area.x.end - area.x.start);
    let plot_h =
        ((f64::from(plot_w) * aspect).round() as u32).clamp(*heights.start(), *heights.end());
    let (x, y, scale) = equal_scale(area, plot_w, plot_h);
    Panel {
        top,
        height: margin_top + plot_h + X_LABEL_H + MARGIN_BOTTOM,
        plot_w,
        plot_h,
        x,
        y,
        scale,
    }
}

fn legend_entries(view: &MapView, layout_sigma: bool) -> Vec<(LegendMark, String)> {
    let count = |class| view.landmarks.iter().filter(|l| l.class == class).count();
    // A map without a path (a merge of several campaigns' maps) has no line to name.
    let line = (!view.trajectory.is_empty()).then(|| (LegendMark::Line, "trajectory".to_string()));
    let mut entries: Vec<(LegendMark, String)> = line.into_iter().collect();
    entries.extend([
        (
            LegendMark::Estimate(LandmarkClass::Pole),
            format!("estimated poles ({})", count(LandmarkClass::Pole)),
        ),
        (
            LegendMark::Estimate(LandmarkClass::Trunk),
            format!("estimated trunks ({})", count(LandmarkClass::Trunk)),
        ),
    ]);
    if let Some(truth) = &view.ground_truth {
        for (class, name) in [
            (LandmarkClass::Pole, "poles"),
            (LandmarkClass::Trunk, "trunks"),
        ] {
            entries.push((
                LegendMark::Truth(class),
                format!(
                    "ground-truth {name} ({})",
                    truth.iter().filter(|t| t.class == class).count()
                ),
            ));
        }
    }
    if layout_sigma {
        entries.push((LegendMark::Sigma, "σ_h circle (DRMS)".to_string()));
    }
    if view.inset.is_some() {
        entries.push((LegendMark::Zoom, "magnified area (lower panel)".to_string()));
    }
    entries
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum LegendMark {
    Line,
    Estimate(LandmarkClass),
    Truth(LandmarkClass),
    Sigma,
    Zoom,
}

/// The inset with its ends in order, or why it cannot be drawn.
fn checked_inset(view: &MapView) -> Result<Option<EnuRect>, String> {
    let Some(r) = &view.inset else {
        return Ok(None);
    };
    let (x0, x1, y0, y1) = (
        r.x.start.min(r.x.end),
        r.x.start.max(r.x.end),
        r.y.start.min(r.y.end),
        r.y.start.max(r.y.end),
    );
    // Under a millimetre a side, plotters' tick search has nothing sensible to find.
    if ![x0, x1, y0, y1, x1 - x0, y1 - y0]
        .iter()
        .all(|v| v.is_finite())
        || x1 - x0 < 1e-3
        || y1 - y0 < 1e-3
    {
        return Err(format!(
            "the inset east {:?}, north {:?} m is not a finite rectangle of 1 mm × 1 mm or more",
            r.x, r.y
        ));
    }
    Ok(Some(EnuRect {
        x: x0..x1,
        y: y0..y1,
    }))
}

fn layout(view: &MapView) -> Result<Layout, String> {
    let width = view.width.clamp(MIN_WIDTH, MAX_WIDTH);
    let inset = checked_inset(view)?;
    let truth = view.ground_truth.iter().flatten().map(|t| &t.xy);
    let corners = inset
        .iter()
        .flat_map(|r| [[r.x.start, r.y.start], [r.x.end, r.y.end]]);
    let corners: Vec<[f64; 2]> = corners.collect();
    let data = bounds(
        view.trajectory
            .iter()
            .chain(view.landmarks.iter().map(|l| &l.xy))
            .chain(truth)
            .chain(corners.iter()),
    );
    let data = data.unwrap_or(EnuRect {
        x: -5.0..5.0,
        y: -5.0..5.0,
    });
    // A margin of 4 % of the larger side (at least 0.5 m) keeps markers off the frame.
    let pad = (0.04 * (data.x.end - data.x.start).max(data.y.end - data.y.start)).max(0.5);
    let padded = EnuRect {
        x: data.x.start - pad..data.x.end + pad,
        y: data.y.start - pad..data.y.end + pad,
    };
    // Finite coordinates can still span more than an f64 (and plotters asserts on NaN ranges).
    if ![
        padded.x.start,
        padded.x.end,
        padded.y.start,
        padded.y.end,
        padded.x.end - padded.x.start,
        padded.y.end - padded.y.start,
    ]
    .iter()
    .all(|v| v.is_finite())
    {
        return Err(format!(
            "the data span east {:?}, north {:?} m, too wide to plot",
            data.x, data.y
        ));
    }
    let main = panel(&padded, TITLE_H, width, MARGIN_TOP, &MAIN_PLOT_H);
    let zoom = inset.map(|r| {
        (
            panel(
                &r,
                main.top + main.height,
                width,
                ZOOM_MARGIN_TOP,
                &ZOOM_PLOT_H,
            ),
            r,
        )
    });
    let last = zoom.as_ref().map_or(&main, |z| &z.0);
    let legend_top = last.top + last.height;
    let sigma =
        sigma_visible(view, &main) || zoom.as_ref().is_some_and(|z| sigma_visible(view, &z.0));
    let entries = legend_entries(view, sigma).len() as u32;
    let legend_columns = ((width - 2 * LEGEND_PAD) / LEGEND_COLUMN_W).clamp(1, entries);
    let legend_h = entries.div_ceil(legend_columns) * LEGEND_ROW_H + 2 * LEGEND_PAD;
    Ok(Layout {
        width,
        height: legend_top + legend_h,
        main,
        zoom,
        legend_top,
        legend_columns,
    })
}

/// Whether a σ_h circle would show outside its marker in `panel`.
fn sigma_radius_px(sigma: f64, panel: &Panel) -> Option<f64> {
    let r = sigma / panel.scale;
    (r.is_finite() && r >= EST_RADIUS + 2.0).then_some(r)
}

fn sigma_visible(view: &MapView, panel: &Panel) -> bool {
    view.landmarks.iter().any(|l| {
        inside(&l.xy, panel) && l.sigma_h.and_then(|s| sigma_radius_px(s, panel)).is_some()
    })
}

fn inside(p: &[f64; 2], panel: &Panel) -> bool {
    panel.x.contains(&p[0]) && panel.y.contains(&p[1])
}

/// The image size `plot_map` makes for `view`; None when it cannot plot it (a bad inset, or
/// coordinates spanning more than an f64).
pub fn plot_size(view: &MapView) -> Option<(u32, u32)> {
    layout(view).ok().map(|l| (l.width, l.height))
}

/// Draws `view` and writes it as a PNG to `path`, whole or not at all.
pub fn plot_map(path: &Path, view: &MapView) -> Result<(), OutputError> {
    register_font();
    let layout = layout(view).map_err(|e| OutputError::encode(path, e))?;
    render_png(path, (layout.width, layout.height), |root| {
        draw(root, view, &layout)
    })
}

/// A `size` figure: `draw` with plotters, then the marks it returns painted over; written as a
/// PNG to `path`, whole or not at all. The font must be registered.
pub(super) fn render_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(
        &DrawingArea<BitMapBackend<'_>, Shift>,
    ) -> DrawResult<BitMapBackend<'static>, Vec<Mark>>,
) -> Result<(), OutputError> {
    let (w, h) = size;
    let mut pixels = vec![0u8; w as usize * h as usize * 3];
    let marks = {
        let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
        let marks = draw(&root).map_err(|e| OutputError::encode(path, format!("drawing: {e}")))?;
        root.present()
            .map_err(|e| OutputError::encode(path, format!("drawing: {e}")))?;
        marks
    };
    for mark in &marks {
        mark.paint(&mut pixels, w, h);
    }
    let mut png = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut png),
        &pixels,
        w,
        h,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| OutputError::encode(path, e))?;
    write_atomic(path, &png).map_err(OutputError::io(path))
}

pub(super) fn font(size: f64) -> TextStyle<'static> {
    TextStyle::from((FONT_FAMILY, size).into_font()).color(&BLACK)
}

pub(crate) fn class_colour(class: LandmarkClass) -> [u8; 3] {
    match class {
        LandmarkClass::Pole => POLE_COLOUR,
        LandmarkClass::Trunk => TRUNK_COLOUR,
    }
}

/// A disc or ring drawn after plotters, anti-aliased: plotters' circles are aliased and its
/// thick rings ragged at marker sizes. Pixel coordinates, pixel centres at integers.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Mark {
    pub x: f64,
    pub y: f64,
    pub outer: f64,
    /// 0 for a disc.
    pub inner: f64,
    pub colour: [u8; 3],
    pub opacity: f64,
    /// Drawn only inside x0..x1, y0..y1 (a panel's plot).
    pub clip: [i32; 4],
}

impl Mark {
    fn paint(&self, pixels: &mut [u8], width: u32, height: u32) {
        if !(self.x.is_finite() && self.y.is_finite() && self.outer.is_finite()) {
            return;
        }
        let [cx0, cy0, cx1, cy1] = self.clip;
        let span = |c: f64, lo: i32, hi: i32, size: u32| {
            (
                (c - self.outer - 1.0).floor().max(f64::from(lo.max(0))) as i32,
                (c + self.outer + 1.0)
                    .ceil()
                    .min(f64::from(hi.min(size as i32) - 1)) as i32,
            )
        };
        let ((x0, x1), (y0, y1)) = (
            span(self.x, cx0, cx1, width),
            span(self.y, cy0, cy1, height),
        );
        for py in y0..=y1 {
            for px in x0..=x1 {
                let d = (f64::from(px) - self.x).hypot(f64::from(py) - self.y);
                let mut cover = (self.outer + 0.5 - d).clamp(0.0, 1.0);
                if self.inner > 0.0 {
                    cover *= (d - self.inner + 0.5).clamp(0.0, 1.0);
                }
                let a = cover * self.opacity;
                if a <= 0.0 {
                    continue;
                }
                let i = (py as usize * width as usize + px as usize) * 3;
                for (c, &m) in pixels[i..i + 3].iter_mut().zip(&self.colour) {
                    *c = (f64::from(*c) * (1.0 - a) + f64::from(m) * a).round() as u8;
                }
            }
        }
    }
}

const EST_RADIUS: f64 = 4.5;
const TRUTH_RADII: (f64, f64) = (8.5, 6.5);
const SIGMA_OPACITY: f64 = 0.75;

fn estimate_mark(x: f64, y: f64, class: LandmarkClass, clip: [i32; 4]) -> Mark {
    Mark {
        x,
        y,
        outer: EST_RADIUS,
        inner: 0.0,
        colour: class_colour(class),
        opacity: 1.0,
        clip,
    }
}

fn truth_mark(x: f64, y: f64, class: LandmarkClass, clip: [i32; 4]) -> Mark {
    Mark {
        x,
        y,
        outer: TRUTH_RADII.0,
        inner: TRUTH_RADII.1,
        colour: class_colour(class),
        opacity: 1.0,
        clip,
    }
}

fn sigma_mark(x: f64, y: f64, radius: f64, colour: [u8; 3], clip: [i32; 4]) -> Mark {
    Mark {
        x,
        y,
        outer: radius + 0.5,
        inner: radius - 0.5,
        colour,
        opacity: SIGMA_OPACITY,
        clip,
    }
}

pub(super) type DrawResult<DB, T> =
    Result<T, DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Draws what plotters draws well (text, axes, lines) and returns the markers to paint over it.
fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    view: &MapView,
    layout: &Layout,
) -> DrawResult<DB, Vec<Mark>> {
    root.fill(&WHITE)?;
    if !view.title.is_empty() {
        let style = font(26.0).pos(Pos::new(HPos::Center, VPos::Center));
        root.draw(&Text::new(
            view.title.clone(),
            (layout.width as i32 / 2, TITLE_H as i32 / 2 + 4),
            style,
        ))?;
    }
    let area = |p: &Panel| root.clone().shrink((0, p.top), (layout.width, p.height));
    let mut marks = draw_panel(
        &area(&layout.main),
        view,
        &layout.main,
        MARGIN_TOP,
        layout.zoom.as_ref().map(|z| &z.1),
    )?;
    if let Some((zoom, _)) = &layout.zoom {
        let zoom_area = area(zoom);
        let heading = format!("magnified ×{:.1}", layout.main.scale / zoom.scale);
        let style = font(20.0)
            .pos(Pos::new(HPos::Left, VPos::Center))
            .color(&ZOOM_COLOUR);
        zoom_area.draw(&Text::new(
            heading,
            (
                (MARGIN_LEFT + Y_LABEL_W) as i32,
                ZOOM_MARGIN_TOP as i32 / 2 + 2,
            ),
            style,
        ))?;
        marks.extend(draw_panel(&zoom_area, view, zoom, ZOOM_MARGIN_TOP, None)?);
        // The zoom panel's frame in the outline's colour ties the two together.
        let (x0, y0) = ((MARGIN_LEFT + Y_LABEL_W) as i32, ZOOM_MARGIN_TOP as i32);
        zoom_area.draw(&Rectangle::new(
            [
                (x0 - 1, y0 - 1),
                (x0 + zoom.plot_w as i32, y0 + zoom.plot_h as i32),
            ],
            ZOOM_COLOUR.stroke_width(2),
        ))?;
    }
    marks.extend(draw_legend(
        &root.clone().shrink(
            (0, layout.legend_top),
            (layout.width, layout.height - layout.legend_top),
        ),
        view,
        layout,
    )?);
    Ok(marks)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    view: &MapView,
    panel: &Panel,
    margin_top: u32,
    outline: Option<&EnuRect>,
) -> DrawResult<DB, Vec<Mark>> {
    let mut chart = ChartBuilder::on(area)
        .margin_left(MARGIN_LEFT)
        .margin_right(MARGIN_RIGHT)
        .margin_top(margin_top)
        .margin_bottom(MARGIN_BOTTOM)
        .x_label_area_size(X_LABEL_H)
        .y_label_area_size(Y_LABEL_W)
        .build_cartesian_2d(panel.x.clone(), panel.y.clone())?;
    let (x_ticks, y_ticks) = (
        (panel.plot_w / 110).max(2) as usize,
        (panel.plot_h / 70).max(2) as usize,
    );
    let (x_format, y_format) = (
        tick_format(&panel.x, x_ticks),
        tick_format(&panel.y, y_ticks),
    );
    chart
        .configure_mesh()
        .x_desc("east [m]")
        .y_desc("north [m]")
        .x_labels(x_ticks)
        .y_labels(y_ticks)
        .x_label_formatter(&x_format)
        .y_label_formatter(&y_format)
        .label_style(font(17.0))
        .axis_desc_style(font(20.0))
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(242, 242, 242))
        .draw()?;
    for piece in clipped_polyline(&view.trajectory, panel) {
        chart.draw_series(std::iter::once(PathElement::new(
            piece,
            TRAJECTORY_COLOUR.stroke_width(2),
        )))?;
    }
    if let Some(r) = outline {
        chart.draw_series(std::iter::once(Rectangle::new(
            [(r.x.start, r.y.end), (r.x.end, r.y.start)],
            ZOOM_COLOUR.stroke_width(2),
        )))?;
    }

    // Markers, clipped to the plot: σ_h rings under ground truth under estimates.
    let (left, top) = (
        f64::from(MARGIN_LEFT + Y_LABEL_W),
        f64::from(panel.top + margin_top),
    );
    let clip = [
        left as i32,
        top as i32,
        left as i32 + panel.plot_w as i32,
        top as i32 + panel.plot_h as i32,
    ];
    let pixel = |xy: &[f64; 2]| {
        (
            left + (xy[0] - panel.x.start) / panel.scale,
            top + (panel.y.end - xy[1]) / panel.scale,
        )
    };
    let mut marks = Vec::new();
    for l in view.landmarks.iter().filter(|l| inside(&l.xy, panel)) {
        if let Some(r) = l.sigma_h.and_then(|s| sigma_radius_px(s, panel)) {
            let (x, y) = pixel(&l.xy);
            marks.push(sigma_mark(x, y, r, class_colour(l.class), clip));
        }
    }
    for t in view.ground_truth.iter().flatten() {
        let (x, y) = pixel(&t.xy);
        marks.push(truth_mark(x, y, t.class, clip));
    }
    for l in &view.landmarks {
        let (x, y) = pixel(&l.xy);
        marks.push(estimate_mark(x, y, l.class, clip));
    }
    Ok(marks)
}

/// Tick labels with as many decimals as plotters' tick step needs, the same on every tick of
/// an axis ("10", "20"; "2.5", "3.0"), and no "-0".
fn tick_format(range: &Range<f64>, ticks: usize) -> impl Fn(&f64) -> String {
    use plotters::coord::ranged1d::Ranged;
    let points = plotters::coord::types::RangedCoordf64::from(range.clone()).key_points(ticks);
    let step = points
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min);
    let decimals = if step.is_finite() && step > 0.0 {
        (-step.log10() - 1e-9).ceil().clamp(0.0, 9.0) as usize
    } else {
        1
    };
    move |v: &f64| {
        let v = if v.abs() < step / 2.0 { 0.0 } else { *v };
        format!("{v:.decimals$}")
    }
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    view: &MapView,
    layout: &Layout,
) -> DrawResult<DB, Vec<Mark>> {
    let sigma = sigma_visible(view, &layout.main)
        || layout
            .zoom
            .as_ref()
            .is_some_and(|z| sigma_visible(view, &z.0));
    let entries = legend_entries(view, sigma);
    let columns = layout.legend_columns.max(1);
    // Columns of one width, the block centred: entries stay together on a wide image.
    let column_w = LEGEND_COLUMN_W as i32;
    let left = (layout.width as i32 - columns as i32 * column_w) / 2;
    let everywhere = [0, 0, layout.width as i32, layout.height as i32];
    let mut marks = Vec::new();
    for (i, (mark, label)) in entries.into_iter().enumerate() {
        let (row, column) = (i as u32 / columns, i as u32 % columns);
        let x = left + column as i32 * column_w;
        let y = (LEGEND_PAD + row * LEGEND_ROW_H + LEGEND_ROW_H / 2) as i32;
        // Marks are painted in image pixels, the area's origin is the legend's top.
        let (mx, my) = (
            f64::from(x + 18),
            f64::from(y) + f64::from(layout.legend_top),
        );
        match mark {
            LegendMark::Line => area.draw(&PathElement::new(
                vec![(x, y), (x + 36, y)],
                TRAJECTORY_COLOUR.stroke_width(2),
            ))?,
            LegendMark::Estimate(class) => marks.push(estimate_mark(mx, my, class, everywhere)),
            LegendMark::Truth(class) => marks.push(truth_mark(mx, my, class, everywhere)),
            LegendMark::Sigma => marks.push(sigma_mark(mx, my, 11.0, [90, 90, 90], everywhere)),
            LegendMark::Zoom => area.draw(&Rectangle::new(
                [(x + 4, y - 8), (x + 32, y + 8)],
                ZOOM_COLOUR.stroke_width(2),
            ))?,
        }
        area.draw(&Text::new(
            label,
            (x + 48, y + 2),
            font(18.0).pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    Ok(marks)
}

/// The parts of a polyline inside the panel's ranges (Liang–Barsky per segment); non-finite
/// vertices break the line.
fn clipped_polyline(points: &[[f64; 2]], panel: &Panel) -> Vec<Vec<(f64, f64)>> {
    let mut pieces: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    let mut flush = |current: &mut Vec<(f64, f64)>| {
        if current.len() >= 2 {
            pieces.push(std::mem::take(current));
        }
        current.clear();
    };
    for pair in points.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if !(a.iter().chain(&b).all(|v| v.is_finite())) {
            flush(&mut current);
            continue;
        }
        match clip_segment(a, b, panel) {
            Some((p, q)) => {
                if current.last() != Some(&p) {
                    flush(&mut current);
                    current.push(p);
                }
                current.push(q);
            }
            None => flush(&mut current),
        }
    }
    flush(&mut current);
    pieces
}

fn clip_segment(a: [f64; 2], b: [f64; 2], panel: &Panel) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a[0] - panel.x.start),
        (dx, panel.x.end - a[0]),
        (-dy, a[1] - panel.y.start),
        (dy, panel.y.end - a[1]),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    let at = |t: f64| {
        if t == 0.0 {
            (a[0], a[1])
        } else if t == 1.0 {
            (b[0], b[1])
        } else {
            (a[0] + t * dx, a[1] + t * dy)
        }
    };
    (t0 <= t1).then(|| (at(t0), at(t1)))
}

static FONT: Once = Once::new();

/// Registers DejaVu Sans with plotters once per process.
pub(super) fn register_font() {
    FONT.call_once(|| {
        // Were the embedded bytes ever not a font, drawing the first text would fail, and
        // the error name the PNG being written.
        let _ =
            plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, dejavu::sans::regular());
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(inset: Option<EnuRect>) -> MapView {
        MapView {
            title: "t".into(),
            width: 1000,
            trajectory: vec![[0.0, 0.0], [100.0, 0.0]],
            landmarks: vec![ViewLandmark {
                class: LandmarkClass::Pole,
                xy: [50.0, 2.0],
                sigma_h: Some(0.05),
            }],
            ground_truth: None,
            inset,
        }
    }

    #[test]
    fn output_panels_have_one_scale_in_both_axes() {
        let l = layout(&view(Some(EnuRect {
            x: 48.0..52.0,
            y: 3.0..1.0,
        })))
        .unwrap();
        for p in [&l.main, &l.zoom.as_ref().unwrap().0] {
            let sx = (p.x.end - p.x.start) / f64::from(p.plot_w - 1);
            let sy = (p.y.end - p.y.start) / f64::from(p.plot_h - 1);
            assert!(
                (sx - sy).abs() < 1e-12 * sx && (sx - p.scale).abs() < 1e-12 * sx,
                "{p:?}"
            );
        }
        // A 100 m × 2 m map is wider than tall, so its plot height is the minimum.
        assert_eq!(l.main.plot_h, *MAIN_PLOT_H.start());
        let z = l.zoom.unwrap().0;
        assert!(
            z.x.start <= 48.0 && z.x.end >= 52.0 && z.y.start <= 1.0 && z.y.end >= 3.0,
            "{z:?}"
        );
        assert_eq!(plot_size(&view(None)).map(|s| s.0), Some(1000));
        assert!(layout(&view(Some(EnuRect {
            x: 1.0..1.0,
            y: 0.0..1.0
        })))
        .is_err());
        assert!(plot_size(&view(Some(EnuRect {
            x: f64::NAN..1.0,
            y: 0.0..1.0
        })))
        .is_none());
        let mut huge = view(None);
        huge.trajectory.push([f64::MAX, 0.0]);
        huge.trajectory.push([-f64::MAX, 0.0]);
        assert!(layout(&huge).is_err());
    }

    /// A row along east: true poles every 6 m, estimates 0.1, 0.4, 0.2, 0.3 m off (none near
    /// the last, whose nearest estimate is 6 m away: not mapped), trunks at `trunks` east.
    fn row(trunks: &[f64]) -> MapView {
        let pole = |x: f64, y: f64| ViewLandmark {
            class: LandmarkClass::Pole,
            xy: [x, y],
            sigma_h: None,
        };
        let mut landmarks = vec![
            pole(0.1, 0.0),
            pole(6.0, 0.4),
            pole(12.2, 0.0),
            pole(18.0, -0.3),
        ];
        landmarks.extend(trunks.iter().map(|&x| ViewLandmark {
            class: LandmarkClass::Trunk,
            xy: [x, 0.05],
            sigma_h: None,
        }));
        let mut truth: Vec<ViewTruth> = [0.0, 6.0, 12.0, 18.0, 24.0]
            .iter()
            .map(|&x| ViewTruth {
                class: LandmarkClass::Pole,
                xy: [x, 0.0],
            })
            .collect();
        truth.extend(trunks.iter().map(|&x| ViewTruth {
            class: LandmarkClass::Trunk,
            xy: [x, 0.0],
        }));
        MapView {
            title: String::new(),
            width: 1000,
            trajectory: vec![[-2.0, 1.5], [26.0, 1.5]],
            landmarks,
            ground_truth: Some(truth),
            inset: None,
        }
    }

    fn close(a: &EnuRect, b: &EnuRect) -> bool {
        [
            a.x.start - b.x.start,
            a.x.end - b.x.end,
            a.y.start - b.y.start,
            a.y.end - b.y.end,
        ]
        .iter()
        .all(|d| d.abs() < 1e-9)
    }

    #[test]
    fn output_the_automatic_inset_is_on_the_mapped_pole_of_median_error_with_a_trunk() {
        // Mapped poles' errors 0.1 (x 0), 0.2 (12), 0.3 (18), 0.4 (6); every window holds a trunk:
        // the lower median is the pole at 12, its estimate at (12.2, 0), centred midway, 8 m × 4 m.
        let at_12 = EnuRect {
            x: 8.1..16.1,
            y: -2.0..2.0,
        };
        let r = auto_inset(&row(&[1.0, 3.0, 9.0, 15.0, 21.0])).unwrap();
        assert!(close(&r, &at_12), "{r:?}");
        // No trunk anywhere: all mapped poles count, the same one.
        assert!(close(&auto_inset(&row(&[])).unwrap(), &at_12));
        // A trunk only at 21: only the window of the pole at 18 (estimate (18, −0.3)) holds it.
        let at_18 = EnuRect {
            x: 14.0..22.0,
            y: -2.15..1.85,
        };
        let r = auto_inset(&row(&[21.0])).unwrap();
        assert!(close(&r, &at_18), "{r:?}");
        // A row running north: the window turns, 4 m east × 8 m north.
        let mut turned = row(&[21.0]);
        turned
            .landmarks
            .iter_mut()
            .for_each(|l| l.xy = [l.xy[1], l.xy[0]]);
        turned
            .ground_truth
            .iter_mut()
            .flatten()
            .for_each(|t| t.xy = [t.xy[1], t.xy[0]]);
        assert!(close(
            &auto_inset(&turned).unwrap(),
            &EnuRect {
                x: -2.15..1.85,
                y: 14.0..22.0
            }
        ));
        // None without ground truth, or with no estimated pole within 2 m of a true one.
        let mut bare = row(&[3.0]);
        bare.ground_truth = None;
        assert_eq!(auto_inset(&bare), None);
        let mut astray = row(&[3.0]);
        astray.landmarks.iter_mut().for_each(|l| l.xy[1] += 2.5);
        assert_eq!(auto_inset(&astray), None);
        // A configured inset wins.
        let given = EnuRect {
            x: 0.0..1.0,
            y: 0.0..1.0,
        };
        assert_eq!(
            row(&[3.0]).with_inset(Some(given.clone())).inset,
            Some(given)
        );
        assert!(row(&[3.0]).with_inset(None).inset.is_some());
    }

    #[test]
    fn output_tick_labels_share_their_decimals() {
        let f = tick_format(&(-0.7..10.3), 10);
        assert_eq!(
            (f(&0.0), f(&-1e-17), f(&10.0)),
            ("0".to_string(), "0".to_string(), "10".to_string())
        );
        let f = tick_format(&(0.6..2.4), 8);
        assert_eq!((f(&1.5), f(&2.0)), ("1.5".to_string(), "2.0".to_string()));
    }

    #[test]
    fn output_polylines_are_clipped_to_the_panel() {
        let l = layout(&view(Some(EnuRect {
            x: 0.0..10.0,
            y: 0.0..10.0,
        })))
        .unwrap();
        let z = l.zoom.unwrap().0;
        let pieces = clipped_polyline(
            &[
                [-20.0, 5.0],
                [5.0, 5.0],
                [30.0, 5.0],
                [f64::NAN, 0.0],
                [5.0, 6.0],
                [6.0, 6.0],
            ],
            &z,
        );
        assert_eq!(pieces.len(), 2, "{pieces:?}");
        assert_eq!(
            pieces[0],
            vec![(z.x.start, 5.0), (5.0, 5.0), (z.x.end, 5.0)]
        );
        assert_eq!(pieces[1], vec![(5.0, 6.0), (6.0, 6.0)]);
        assert!(clipped_polyline(&[[-20.0, -20.0], [-10.0, -30.0]], &z).is_empty());
    }
}
