//! The files pycocotools and TrackEval read, so that vinept's numbers can be reproduced with
//! them and a user's own data evaluated:
//!
//! * MOTChallenge text, `frame,id,x,y,w,h,conf,class,visibility` per line, frames from 1; one
//!   file per sequence and class, as `vinept simulate --export-yolo` writes the ground truth;
//! * COCO JSON: the ground truth (`images`, `categories` named trunk and pole, `annotations`
//!   with a polygon or an RLE, compressed or not, as segmentation) and the results list
//!   (`image_id`, `category_id`, `bbox`, `score`, `segmentation`). Written masks are uncompressed
//!   RLE, `{"size": [h, w], "counts": [...]}`, column-major as pycocotools expects.
//!
//! Boxes are x0, y0, x1, y1 inside vinept, x, y, w, h in both formats.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::eval::perception::detection::{
    DetectionEvaluator, DetectionSummary, IouType, Region, ScoredRegion,
};
use crate::eval::perception::tracking::{Hota, HotaEvaluator, TrackedBox};
use crate::eval::EvalError;
use crate::files::write_atomic;
use crate::landmarks::LandmarkClass;
use crate::perception::Mask;

/// One line of a MOTChallenge file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotRow {
    /// From 1.
    pub frame: u32,
    pub id: u64,
    /// x0, y0, x1, y1.
    pub bbox: [f64; 4],
    /// In ground truth 0 marks an object not to evaluate (TrackEval's zero_marked); in tracker
    /// output the track's confidence.
    pub confidence: f64,
    pub class: i64,
    pub visibility: f64,
}

/// Reads a MOTChallenge file; the columns after the box may be missing (confidence 1, class
/// −1, visibility 1).
pub fn read_mot(path: &Path) -> Result<Vec<MotRow>, EvalError> {
    let text = std::fs::read_to_string(path).map_err(|source| EvalError::Io {
        path: path.into(),
        source,
    })?;
    let mut rows = Vec::new();
    for (index, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let fail = |message: String| EvalError::Line {
            path: path.into(),
            line: index + 1,
            message,
        };
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() < 6 {
            return Err(fail(format!(
                "{} fields, expected frame,id,x,y,w,h[,conf,class,visibility]",
                fields.len()
            )));
        }
        const NAMES: [&str; 9] = [
            "frame",
            "id",
            "x",
            "y",
            "w",
            "h",
            "conf",
            "class",
            "visibility",
        ];
        let number = |i: usize, default: f64| -> Result<f64, EvalError> {
            match fields.get(i) {
                None => Ok(default),
                Some(f) => f
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| fail(format!("{}: not a finite number: {f:?}", NAMES[i]))),
            }
        };
        let whole = |i: usize, min: f64| -> Result<f64, EvalError> {
            let v = number(i, 0.0)?;
            if v.fract() != 0.0 || v < min {
                return Err(fail(format!(
                    "{}: not a whole number ≥ {min}: {}",
                    NAMES[i], fields[i]
                )));
            }
            Ok(v)
        };
        let (x, y, w, h) = (
            number(2, 0.0)?,
            number(3, 0.0)?,
            number(4, 0.0)?,
            number(5, 0.0)?,
        );
        rows.push(MotRow {
            frame: whole(0, 1.0)? as u32,
            id: whole(1, 0.0)? as u64,
            bbox: [x, y, x + w, y + h],
            confidence: number(6, 1.0)?,
            class: number(7, -1.0)? as i64,
            visibility: number(8, 1.0)?,
        });
    }
    Ok(rows)
}

/// Writes rows as MOTChallenge text, numbers in their shortest exact form.
pub fn write_mot(path: &Path, rows: &[MotRow]) -> Result<(), EvalError> {
    let text: String = rows
        .iter()
        .map(|r| {
            let [x0, y0, x1, y1] = r.bbox;
            format!(
                "{},{},{},{},{},{},{},{},{}\n",
                r.frame,
                r.id,
                x0,
                y0,
                x1 - x0,
                y1 - y0,
                r.confidence,
                r.class,
                r.visibility
            )
        })
        .collect();
    write_atomic(path, text.as_bytes()).map_err(|source| EvalError::Io {
        path: path.into(),
        source,
    })
}

/// HOTA of one sequence from its MOTChallenge ground truth and tracker rows, frames 1 to the last
/// frame of either; ground truth marked 0 is left out, as TrackEval's MotChallenge2DBox does.
pub fn mot_hota(ground_truth: &[MotRow], tracker: &[MotRow]) -> Result<Hota, EvalError> {
    let frames = ground_truth
        .iter()
        .chain(tracker)
        .map(|r| r.frame)
        .max()
        .unwrap_or(0) as usize;
    let by_frame = |rows: &[MotRow], keep: fn(&MotRow) -> bool| {
        let mut frames = vec![Vec::new(); frames];
        for r in rows.iter().filter(|r| keep(r)) {
            frames[r.frame as usize - 1].push(TrackedBox {
                id: r.id,
                bbox: r.bbox,
            });
        }
        frames
    };
    // TrackEval reads the mark as an integer: 0.4 marks too.
    let truth = by_frame(ground_truth, |r| r.confidence.trunc() != 0.0);
    let tracks = by_frame(tracker, |_| true);
    let mut evaluator = HotaEvaluator::new();
    for (g, t) in truth.iter().zip(&tracks) {
        evaluator.add_frame(g, t)?;
    }
    Ok(evaluator.finish())
}

/// One image of a COCO dataset and its ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct CocoImage {
    pub id: u64,
    pub file_name: String,
    pub width: u32,
    pub height: u32,
    pub ground_truth: Vec<Region>,
}

/// Detections per COCO image id.
pub type CocoResults = BTreeMap<u64, Vec<ScoredRegion>>;

#[derive(Serialize, Deserialize)]
struct CocoFile {
    images: Vec<ImageEntry>,
    categories: Vec<CategoryEntry>,
    annotations: Vec<AnnotationEntry>,
}

#[derive(Serialize, Deserialize)]
struct ImageEntry {
    id: u64,
    #[serde(default)]
    file_name: String,
    width: u32,
    height: u32,
}

#[derive(Serialize, Deserialize)]
struct CategoryEntry {
    id: u64,
    name: String,
}

#[derive(Serialize, Deserialize)]
struct AnnotationEntry {
    id: u64,
    image_id: u64,
    category_id: u64,
    bbox: [f64; 4],
    area: f64,
    #[serde(default)]
    iscrowd: u8,
    segmentation: Segmentation,
}

#[derive(Serialize, Deserialize)]
struct ResultEntry {
    image_id: u64,
    category_id: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    bbox: Option<[f64; 4]>,
    score: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    segmentation: Option<Segmentation>,
}

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum Segmentation {
    Polygons(Vec<Vec<f64>>),
    Rle { size: [u32; 2], counts: RleCounts },
}

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum RleCounts {
    Runs(Vec<u64>),
    Compressed(String),
}

/// COCO category ids vinept writes: trunk 1, pole 2.
fn category_id(class: LandmarkClass) -> u64 {
    u64::from(class.id()) + 1
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, EvalError> {
    let text = std::fs::read(path).map_err(|source| EvalError::Io {
        path: path.into(),
        source,
    })?;
    serde_json::from_slice(&text).map_err(|e| EvalError::Line {
        path: path.into(),
        line: e.line(),
        message: format!("column {}: {e}", e.column()),
    })
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), EvalError> {
    let bytes = serde_json::to_vec(value)
        .map_err(|e| EvalError::Input(format!("{}: {e}", path.display())))?;
    write_atomic(path, &bytes).map_err(|source| EvalError::Io {
        path: path.into(),
        source,
    })
}

/// Reads COCO ground truth, images by increasing id (the order COCOeval takes them in).
pub fn read_coco_ground_truth(path: &Path) -> Result<Vec<CocoImage>, EvalError> {
    let file: CocoFile = read_json(path)?;
    let fail = |field: String, message: String| EvalError::Field {
        path: path.into(),
        field,
        message,
    };
    let mut classes = BTreeMap::new();
    for (i, c) in file.categories.iter().enumerate() {
        let class = match c.name.to_ascii_lowercase().as_str() {
            "trunk" => LandmarkClass::Trunk,
            "pole" => LandmarkClass::Pole,
            other => {
                return Err(fail(
                    format!("categories[{i}].name"),
                    format!("{other:?} is neither trunk nor pole"),
                ))
            }
        };
        classes.insert(c.id, class);
    }
    let mut images: BTreeMap<u64, CocoImage> = BTreeMap::new();
    for (i, im) in file.images.iter().enumerate() {
        let image = CocoImage {
            id: im.id,
            file_name: im.file_name.clone(),
            width: im.width,
            height: im.height,
            ground_truth: Vec::new(),
        };
        if images.insert(im.id, image).is_some() {
            return Err(fail(
                format!("images[{i}].id"),
                format!("image id {} twice", im.id),
            ));
        }
    }
    for (i, a) in file.annotations.iter().enumerate() {
        let field = |name: &str| format!("annotations[{i}].{name}");
        // COCOeval takes a match to the ground truth of id 0 for a false positive.
        if a.id == 0 {
            return Err(fail(
                field("id"),
                "0; COCO annotation ids start at 1".into(),
            ));
        }
        if a.iscrowd != 0 {
            return Err(fail(
                field("iscrowd"),
                "crowd regions are not supported".into(),
            ));
        }
        let class = *classes.get(&a.category_id).ok_or_else(|| {
            fail(
                field("category_id"),
                format!("no category {}", a.category_id),
            )
        })?;
        let image = images
            .get_mut(&a.image_id)
            .ok_or_else(|| fail(field("image_id"), format!("no image {}", a.image_id)))?;
        let mask = decode(&a.segmentation, image.width, image.height)
            .map_err(|m| fail(field("segmentation"), m))?;
        image.ground_truth.push(Region {
            class,
            bbox: from_xywh(a.bbox),
            mask,
        });
    }
    Ok(images.into_values().collect())
}

/// Reads a COCO results list for the images of `ground_truth`. A result without segmentation
/// gets its box as the mask, one without a box its mask's box, as pycocotools' loadRes.
pub fn read_coco_results(
    path: &Path,
    ground_truth: &[CocoImage],
) -> Result<CocoResults, EvalError> {
    let entries: Vec<ResultEntry> = read_json(path)?;
    let fail = |field: String, message: String| EvalError::Field {
        path: path.into(),
        field,
        message,
    };
    let mut results = CocoResults::new();
    for (i, r) in entries.iter().enumerate() {
        let field = |name: &str| format!("[{i}].{name}");
        let image = ground_truth
            .iter()
            .find(|im| im.id == r.image_id)
            .ok_or_else(|| {
                fail(
                    field("image_id"),
                    format!("no image {} in the ground truth", r.image_id),
                )
            })?;
        let class = [LandmarkClass::Trunk, LandmarkClass::Pole]
            .into_iter()
            .find(|&c| category_id(c) == r.category_id)
            .ok_or_else(|| {
                fail(
                    field("category_id"),
                    format!(
                        "{}: vinept's categories are trunk 1 and pole 2",
                        r.category_id
                    ),
                )
            })?;
        if !r.score.is_finite() {
            return Err(fail(field("score"), format!("{} is not finite", r.score)));
        }
        let (bbox, mask) = match (r.bbox, &r.segmentation) {
            (Some(b), Some(s)) => (
                from_xywh(b),
                decode(s, image.width, image.height).map_err(|m| fail(field("segmentation"), m))?,
            ),
            (None, Some(s)) => {
                let mask = decode(s, image.width, image.height)
                    .map_err(|m| fail(field("segmentation"), m))?;
                (mask_box(&mask), mask)
            }
            (Some(b), None) => {
                let [x0, y0, x1, y1] = from_xywh(b);
                (
                    from_xywh(b),
                    polygon_mask(
                        &[vec![x0, y0, x0, y1, x1, y1, x1, y0]],
                        image.width,
                        image.height,
                    ),
                )
            }
            (None, None) => {
                return Err(fail(
                    format!("[{i}]"),
                    "neither bbox nor segmentation".into(),
                ))
            }
        };
        results.entry(r.image_id).or_default().push(ScoredRegion {
            region: Region { class, bbox, mask },
            score: r.score,
        });
    }
    Ok(results)
}

/// Writes COCO ground truth: annotations numbered from 1 in image order, area the mask's pixels.
pub fn write_coco_ground_truth(path: &Path, images: &[CocoImage]) -> Result<(), EvalError> {
    let categories = [LandmarkClass::Trunk, LandmarkClass::Pole]
        .map(|c| CategoryEntry {
            id: category_id(c),
            name: c.name().into(),
        })
        .into();
    let mut annotations = Vec::new();
    for im in images {
        for g in &im.ground_truth {
            let segmentation = encode(&g.mask, im.width, im.height).map_err(|m| {
                EvalError::Input(format!("{}: image {}: {m}", path.display(), im.id))
            })?;
            let area = g.mask.data.iter().filter(|&&p| p).count() as f64;
            annotations.push(AnnotationEntry {
                id: annotations.len() as u64 + 1,
                image_id: im.id,
                category_id: category_id(g.class),
                bbox: to_xywh(g.bbox),
                area,
                iscrowd: 0,
                segmentation,
            });
        }
    }
    let images = images
        .iter()
        .map(|im| ImageEntry {
            id: im.id,
            file_name: im.file_name.clone(),
            width: im.width,
            height: im.height,
        })
        .collect();
    write_json(
        path,
        &CocoFile {
            images,
            categories,
            annotations,
        },
    )
}

/// Writes a COCO results list for the images of `ground_truth`.
pub fn write_coco_results(
    path: &Path,
    ground_truth: &[CocoImage],
    results: &CocoResults,
) -> Result<(), EvalError> {
    let mut entries = Vec::new();
    for (&image_id, detections) in results {
        let image = ground_truth
            .iter()
            .find(|im| im.id == image_id)
            .ok_or_else(|| {
                EvalError::Input(format!(
                    "{}: no image {image_id} in the ground truth",
                    path.display()
                ))
            })?;
        for d in detections {
            let segmentation = encode(&d.region.mask, image.width, image.height).map_err(|m| {
                EvalError::Input(format!("{}: image {image_id}: {m}", path.display()))
            })?;
            entries.push(ResultEntry {
                image_id,
                category_id: category_id(d.region.class),
                bbox: Some(to_xywh(d.region.bbox)),
                score: d.score,
                segmentation: Some(segmentation),
            });
        }
    }
    write_json(path, &entries)
}

/// COCO AP of ground truth and results read from COCO files, images in id order.
pub fn coco_summary(
    ground_truth: &[CocoImage],
    results: &CocoResults,
    iou_type: IouType,
) -> DetectionSummary {
    let mut evaluator = DetectionEvaluator::new(iou_type);
    for im in ground_truth {
        evaluator.add_image(
            &im.ground_truth,
            results.get(&im.id).map_or(&[][..], Vec::as_slice),
        );
    }
    evaluator.summary()
}

fn from_xywh([x, y, w, h]: [f64; 4]) -> [f64; 4] {
    [x, y, x + w, y + h]
}

fn to_xywh([x0, y0, x1, y1]: [f64; 4]) -> [f64; 4] {
    [x0, y0, x1 - x0, y1 - y0]
}

/// The box of a mask's pixels as pycocotools' toBbox gives it: whole pixels, all 0 when empty.
fn mask_box(mask: &Mask) -> [f64; 4] {
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for (x, y) in mask.pixels() {
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
    }
    if x0 == u32::MAX {
        return [0.0; 4];
    }
    [x0, y0, x1, y1].map(f64::from)
}

/// A segmentation as a mask cropped to its pixels.
fn decode(segmentation: &Segmentation, width: u32, height: u32) -> Result<Mask, String> {
    match segmentation {
        Segmentation::Polygons(polygons) => {
            if let Some(p) = polygons
                .iter()
                .find(|p| p.len() < 6 || p.len() % 2 != 0 || p.iter().any(|v| !v.is_finite()))
            {
                return Err(format!(
                    "a polygon of {} coordinates; at least three finite x, y pairs expected",
                    p.len()
                ));
            }
            Ok(polygon_mask(polygons, width, height))
        }
        Segmentation::Rle {
            size: [h, w],
            counts,
        } => {
            if (*h, *w) != (height, width) {
                return Err(format!(
                    "RLE size [{h}, {w}] is not the image's [{height}, {width}]"
                ));
            }
            let runs = match counts {
                RleCounts::Runs(runs) => runs.clone(),
                RleCounts::Compressed(text) => decompress(text)?,
            };
            mask_from_runs(&runs, width, height)
        }
    }
}

/// The runs of a compressed COCO RLE string (pycocotools' rleFrString: six-bit groups, each run
/// after the second stored as the difference to the run two before).
fn decompress(text: &str) -> Result<Vec<u64>, String> {
    let bytes = text.as_bytes();
    let mut runs: Vec<i64> = Vec::new();
    let mut p = 0;
    while p < bytes.len() {
        let (mut x, mut k, mut more) = (0i64, 0u32, true);
        while more {
            let c = i64::from(
                *bytes
                    .get(p)
                    .ok_or("a compressed RLE ends inside a number")?,
            ) - 48;
            if !(0..64).contains(&c) || k > 12 {
                return Err("not a compressed COCO RLE".into());
            }
            x |= (c & 0x1f) << (5 * k);
            more = c & 0x20 != 0;
            p += 1;
            k += 1;
            if !more && c & 0x10 != 0 {
                x |= -1i64 << (5 * k);
            }
        }
        if runs.len() > 2 {
            x += runs[runs.len() - 2];
        }
        runs.push(x);
    }
    runs.into_iter()
        .map(|r| u64::try_from(r).map_err(|_| "a negative run in a compressed RLE".to_string()))
        .collect()
}

/// A mask from column-major runs (zeros first) over a width × height image.
fn mask_from_runs(runs: &[u64], width: u32, height: u32) -> Result<Mask, String> {
    let total: u64 = runs.iter().sum();
    if total != u64::from(width) * u64::from(height) {
        return Err(format!(
            "the RLE covers {total} pixels, the image {}",
            u64::from(width) * u64::from(height)
        ));
    }
    let mut spans = Vec::new();
    let mut at = 0u64;
    for (i, &r) in runs.iter().enumerate() {
        if i % 2 == 1 && r > 0 {
            spans.push((at, at + r));
        }
        at += r;
    }
    let h = u64::from(height);
    Ok(mask_from_pixels(spans.iter().flat_map(|&(a, b)| {
        (a..b).map(move |i| ((i / h) as u32, (i % h) as u32))
    })))
}

/// The mask of the pixels (x, y) given, cropped to them.
fn mask_from_pixels(pixels: impl Iterator<Item = (u32, u32)> + Clone) -> Mask {
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for (x, y) in pixels.clone() {
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
    }
    if x0 == u32::MAX {
        return Mask {
            x0: 0,
            y0: 0,
            width: 0,
            height: 0,
            data: Vec::new(),
        };
    }
    let (width, height) = (x1 - x0, y1 - y0);
    let mut data = vec![false; (width * height) as usize];
    for (x, y) in pixels {
        data[((y - y0) * width + x - x0) as usize] = true;
    }
    Mask {
        x0,
        y0,
        width,
        height,
        data,
    }
}

/// Uncompressed COCO RLE of a mask over a width × height image.
fn encode(mask: &Mask, width: u32, height: u32) -> Result<Segmentation, String> {
    if mask.x0 + mask.width > width
        || mask.y0 + mask.height > height
        || mask.data.len() != (mask.width * mask.height) as usize
    {
        return Err(format!(
            "a mask of {}×{} at ({}, {}) does not fit the {width}×{height} image",
            mask.width, mask.height, mask.x0, mask.y0
        ));
    }
    let mut runs = vec![0u64];
    let mut value = false;
    let mut push = |pixel: bool, count: u64| {
        if pixel != value {
            runs.push(0);
            value = pixel;
        }
        *runs.last_mut().unwrap() += count;
    };
    for x in 0..width {
        if x < mask.x0 || x >= mask.x0 + mask.width {
            push(false, u64::from(height));
            continue;
        }
        push(false, u64::from(mask.y0));
        for y in 0..mask.height {
            push(mask.data[(y * mask.width + x - mask.x0) as usize], 1);
        }
        push(false, u64::from(height - mask.y0 - mask.height));
    }
    Ok(Segmentation::Rle {
        size: [height, width],
        counts: RleCounts::Runs(runs),
    })
}

/// The union of polygons rasterised exactly as pycocotools' rleFrPoly: the outline upsampled ×5,
/// a pixel inside where its centre is crossed an odd number of times down its column.
fn polygon_mask(polygons: &[Vec<f64>], width: u32, height: u32) -> Mask {
    let (w, h) = (i64::from(width), i64::from(height));
    let mut inside = vec![false; (w * h) as usize];
    for xy in polygons {
        let scale = 5.0;
        let k = xy.len() / 2;
        // C's (int)(v + .5): truncation toward zero.
        let mut xs: Vec<i64> = (0..k).map(|j| (scale * xy[2 * j] + 0.5) as i64).collect();
        let mut ys: Vec<i64> = (0..k)
            .map(|j| (scale * xy[2 * j + 1] + 0.5) as i64)
            .collect();
        xs.push(xs[0]);
        ys.push(ys[0]);
        let (mut u, mut v) = (Vec::new(), Vec::new());
        for j in 0..k {
            let (mut xs0, mut xe, mut ys0, mut ye) = (xs[j], xs[j + 1], ys[j], ys[j + 1]);
            let (dx, dy) = ((xe - xs0).abs(), (ys0 - ye).abs());
            let flip = (dx >= dy && xs0 > xe) || (dx < dy && ys0 > ye);
            if flip {
                (xs0, xe, ys0, ye) = (xe, xs0, ye, ys0);
            }
            if dx == 0 && dy == 0 {
                // A repeated vertex: C's (int) of 0/0 in rleFrPoly is x86's INT_MIN.
                u.push(xs0);
                v.push(i64::from(i32::MIN));
            } else if dx >= dy {
                let s = (ye - ys0) as f64 / dx as f64;
                for d in 0..=dx {
                    let t = if flip { dx - d } else { d };
                    u.push(t + xs0);
                    v.push((ys0 as f64 + s * t as f64 + 0.5) as i64);
                }
            } else {
                let s = (xe - xs0) as f64 / dy as f64;
                for d in 0..=dy {
                    let t = if flip { dy - d } else { d };
                    v.push(t + ys0);
                    u.push((xs0 as f64 + s * t as f64 + 0.5) as i64);
                }
            }
        }
        // Where the outline changes column: the boundary points, down-sampled to pixel centres.
        let mut boundary = Vec::new();
        for j in 1..u.len() {
            if u[j] == u[j - 1] {
                continue;
            }
            let xd = (if u[j] < u[j - 1] { u[j] } else { u[j] - 1 }) as f64;
            let xd = (xd + 0.5) / scale - 0.5;
            if xd.floor() != xd || xd < 0.0 || xd > (w - 1) as f64 {
                continue;
            }
            let yd = (if v[j] < v[j - 1] { v[j] } else { v[j - 1] }) as f64;
            let yd = ((yd + 0.5) / scale - 0.5).clamp(0.0, h as f64).ceil();
            boundary.push(xd as i64 * h + yd as i64);
        }
        // Each boundary point toggles inside/outside down the column-major pixel order.
        boundary.push(w * h);
        boundary.sort_unstable();
        for pair in boundary.chunks_exact(2) {
            for i in pair[0]..pair[1].min(w * h) {
                inside[i as usize] = true;
            }
        }
    }
    let h = h as usize;
    mask_from_pixels(
        inside
            .iter()
            .enumerate()
            .filter(|(_, &p)| p)
            .map(|(i, _)| ((i / h) as u32, (i % h) as u32)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rle_round_trip_and_compressed_runs() {
        let mask = Mask {
            x0: 1,
            y0: 2,
            width: 2,
            height: 2,
            data: vec![true, false, true, true],
        };
        let Segmentation::Rle {
            counts: RleCounts::Runs(runs),
            ..
        } = encode(&mask, 4, 5).unwrap()
        else {
            panic!()
        };
        // Column-major over 4 × 5: column 0 empty, column 1 rows 2–3, column 2 row 3.
        assert_eq!(runs, [7, 2, 4, 1, 6]);
        assert_eq!(mask_from_runs(&runs, 4, 5).unwrap(), mask);
        // pycocotools writes a run after the third as its difference to the run two before: 7 2 4 (1 − 2).
        assert_eq!(decompress("724O"), Ok(vec![7, 2, 4, 1]));
        assert!(mask_from_runs(&[7, 2], 4, 5).is_err());
        assert!(encode(&mask, 2, 2).is_err());
    }

    #[test]
    fn bad_files_are_errors_with_their_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gt.txt");
        std::fs::write(&path, "1,1,0,0,10,10,1,1,1\n2,x,0,0,10,10\n").unwrap();
        assert_eq!(
            read_mot(&path).unwrap_err().to_string(),
            format!("{}:2: id: not a finite number: \"x\"", path.display())
        );
        std::fs::write(&path, "0,1,0,0,10,10\n").unwrap();
        assert!(read_mot(&path)
            .unwrap_err()
            .to_string()
            .contains(":1: frame"));
        let json = dir.path().join("gt.json");
        std::fs::write(&json, "{\"images\": [], \"categories\": [{\"id\": 1, \"name\": \"vine\"}], \"annotations\": []}").unwrap();
        assert!(read_coco_ground_truth(&json)
            .unwrap_err()
            .to_string()
            .contains("categories[0].name"));
        std::fs::write(&json, "{\"images\": [\n}").unwrap();
        assert!(read_coco_ground_truth(&json)
            .unwrap_err()
            .to_string()
            .contains("gt.json:2:"));
    }

    #[test]
    fn mot_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tracker.txt");
        let rows = [MotRow {
            frame: 3,
            id: 7,
            bbox: [1.25, 2.0, 11.25, 32.5],
            confidence: 0.875,
            class: -1,
            visibility: 1.0,
        }];
        write_mot(&path, &rows).unwrap();
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            "3,7,1.25,2,10,30.5,0.875,-1,1\n"
        );
        assert_eq!(read_mot(&path).unwrap(), rows);
    }
}
