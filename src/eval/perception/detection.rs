//! COCO average precision of the segmented trunks and poles, as pycocotools 2.0 `COCOeval`
//! computes it (areaRng 'all', maxDets 100, no crowd regions), for masks (`segm`) or boxes
//! (`bbox`).
//!
//! A campaign has thousands of frames, so the evaluator does not keep them: [`DetectionEvaluator::add_image`]
//! matches an image's detections at once (COCOeval.evaluateImg) and keeps per detection only its
//! score and whether it matched at each IoU threshold; [`DetectionEvaluator::summary`] builds the
//! precision–recall curve from those (COCOeval.accumulate). Images must be added in the order of
//! their COCO image ids for ties in score to break as pycocotools breaks them.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::landmarks::LandmarkClass;
use crate::perception::{Detection, Mask};

/// COCOeval's maxDets[-1]: the highest-scoring detections per image and class that count.
pub const MAX_DETECTIONS: usize = 100;

/// The classes evaluated, the categories of the ground truth.
pub const CLASSES: [LandmarkClass; 2] = [LandmarkClass::Trunk, LandmarkClass::Pole];

/// A landmark's region in one image: ground truth, or what was detected.
#[derive(Clone, Debug, PartialEq)]
pub struct Region {
    pub class: LandmarkClass,
    /// x0, y0, x1, y1 in image pixels (COCO's x, y, w, h is x0, y0, x1 − x0, y1 − y0).
    pub bbox: [f64; 4],
    pub mask: Mask,
}

/// A detected region and its confidence s_i.
#[derive(Clone, Debug, PartialEq)]
pub struct ScoredRegion {
    pub region: Region,
    pub score: f64,
}

impl From<&Detection> for ScoredRegion {
    fn from(d: &Detection) -> Self {
        let bbox = d.bbox.map(f64::from);
        ScoredRegion {
            region: Region {
                class: d.class,
                bbox,
                mask: d.mask.clone(),
            },
            score: f64::from(d.confidence),
        }
    }
}

/// What overlap is measured on: COCOeval's iouType.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum IouType {
    Bbox,
    Segm,
}

/// COCOeval's iouThrs, `np.linspace(.5, .95, 10)`, computed as numpy does (i·step + start, the
/// last one the stop itself) so that an IoU on a threshold compares the same.
pub fn iou_thresholds() -> [f64; 10] {
    let step = (0.95 - 0.5) / 9.0;
    std::array::from_fn(|i| if i == 9 { 0.95 } else { i as f64 * step + 0.5 })
}

/// COCOeval's recThrs, `np.linspace(0, 1, 101)`.
pub fn recall_thresholds() -> [f64; 101] {
    let step = 1.0 / 100.0;
    std::array::from_fn(|i| if i == 100 { 1.0 } else { i as f64 * step })
}

/// A detection as accumulate needs it: its score and, bit t, whether it matched a ground-truth
/// region at IoU threshold t.
#[derive(Clone, Copy, Debug)]
struct Outcome {
    score: f64,
    matched: u16,
}

#[derive(Clone, Debug, Default)]
struct ClassRecord {
    outcomes: Vec<Outcome>,
    ground_truth: usize,
}

/// Average precision of one class, or of the mean over the classes with ground truth; `None`
/// (COCO's −1) where there is no ground truth.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AveragePrecision {
    /// AP at IoU 0.5.
    pub ap50: Option<f64>,
    /// AP averaged over IoU 0.50:0.05:0.95.
    pub ap: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectionSummary {
    pub iou_type: IouType,
    pub per_class: BTreeMap<LandmarkClass, AveragePrecision>,
    /// COCO's mAP: the mean over the classes with ground truth.
    pub all: AveragePrecision,
}

/// Accumulates images for COCO AP of one [`IouType`].
#[derive(Clone, Debug)]
pub struct DetectionEvaluator {
    iou_type: IouType,
    classes: BTreeMap<LandmarkClass, ClassRecord>,
}

impl DetectionEvaluator {
    pub fn new(iou_type: IouType) -> Self {
        DetectionEvaluator {
            iou_type,
            classes: CLASSES
                .iter()
                .map(|&c| (c, ClassRecord::default()))
                .collect(),
        }
    }

    /// Matches one image's detections to its ground truth, class by class (COCOeval.evaluateImg).
    pub fn add_image(&mut self, ground_truth: &[Region], detections: &[ScoredRegion]) {
        let thresholds = iou_thresholds();
        for (&class, record) in self.classes.iter_mut() {
            let truth: Vec<&Region> = ground_truth.iter().filter(|g| g.class == class).collect();
            let mut found: Vec<&ScoredRegion> = detections
                .iter()
                .filter(|d| d.region.class == class)
                .collect();
            // A stable sort by descending score, as np.argsort(-score, kind='mergesort'); + 0.0
            // makes −0 and +0 one score, as they are to numpy.
            found.sort_by(|a, b| (b.score + 0.0).total_cmp(&(a.score + 0.0)));
            found.truncate(MAX_DETECTIONS);
            let ious: Vec<Vec<f64>> = found
                .iter()
                .map(|d| {
                    truth
                        .iter()
                        .map(|g| iou(self.iou_type, &d.region, g))
                        .collect()
                })
                .collect();
            let mut taken = vec![0u16; truth.len()];
            let mut matched = vec![0u16; found.len()];
            for (t, &threshold) in thresholds.iter().enumerate() {
                for (d, row) in ious.iter().enumerate() {
                    // The unmatched ground truth of highest IoU ≥ threshold, the last of equals.
                    let mut best = threshold.min(1.0 - 1e-10);
                    let mut chosen = None;
                    for (g, &overlap) in row.iter().enumerate() {
                        if taken[g] & (1 << t) != 0 || overlap < best {
                            continue;
                        }
                        best = overlap;
                        chosen = Some(g);
                    }
                    if let Some(g) = chosen {
                        taken[g] |= 1 << t;
                        matched[d] |= 1 << t;
                    }
                }
            }
            record
                .outcomes
                .extend(found.iter().zip(matched).map(|(d, matched)| Outcome {
                    score: d.score,
                    matched,
                }));
            record.ground_truth += truth.len();
        }
    }

    /// AP per class and over the classes, from the images so far (COCOeval.accumulate and the
    /// first two lines of summarize).
    pub fn summary(&self) -> DetectionSummary {
        let per_class: BTreeMap<LandmarkClass, AveragePrecision> = self
            .classes
            .iter()
            .map(|(&c, r)| (c, r.average_precision()))
            .collect();
        let mean = |pick: fn(&AveragePrecision) -> Option<f64>| {
            let values: Vec<f64> = per_class.values().filter_map(pick).collect();
            (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
        };
        let all = AveragePrecision {
            ap50: mean(|a| a.ap50),
            ap: mean(|a| a.ap),
        };
        DetectionSummary {
            iou_type: self.iou_type,
            per_class,
            all,
        }
    }
}

impl ClassRecord {
    fn average_precision(&self) -> AveragePrecision {
        if self.ground_truth == 0 {
            return AveragePrecision {
                ap50: None,
                ap: None,
            };
        }
        let mut ranked = self.outcomes.clone();
        // All images' detections by descending score, stable: image order, then rank in image.
        ranked.sort_by(|a, b| (b.score + 0.0).total_cmp(&(a.score + 0.0)));
        let per_threshold: Vec<f64> = (0..iou_thresholds().len())
            .map(|t| self.precision_at(&ranked, t))
            .collect();
        AveragePrecision {
            ap50: Some(per_threshold[0]),
            ap: Some(per_threshold.iter().sum::<f64>() / per_threshold.len() as f64),
        }
    }

    /// The mean of the interpolated precision at the 101 recall thresholds, at IoU threshold t.
    fn precision_at(&self, ranked: &[Outcome], t: usize) -> f64 {
        let ground_truth = self.ground_truth as f64;
        let (mut tp, mut fp) = (0.0, 0.0);
        let mut recall = Vec::with_capacity(ranked.len());
        let mut precision = Vec::with_capacity(ranked.len());
        for outcome in ranked {
            if outcome.matched & (1 << t) != 0 {
                tp += 1.0;
            } else {
                fp += 1.0;
            }
            recall.push(tp / ground_truth);
            precision.push(tp / (fp + tp + f64::EPSILON));
        }
        // The precision envelope: each point the best precision at this recall or beyond.
        for i in (1..precision.len()).rev() {
            if precision[i] > precision[i - 1] {
                precision[i - 1] = precision[i];
            }
        }
        // np.searchsorted(recall, thresholds, 'left'); thresholds past the last recall count 0.
        let samples = recall_thresholds().map(|r| {
            precision
                .get(recall.partition_point(|&x| x < r))
                .copied()
                .unwrap_or(0.0)
        });
        samples.iter().sum::<f64>() / samples.len() as f64
    }
}

/// The IoU of a detection with a ground-truth region, as pycocotools' maskUtils.iou.
pub fn iou(iou_type: IouType, detection: &Region, truth: &Region) -> f64 {
    match iou_type {
        IouType::Bbox => box_iou(detection.bbox, truth.bbox),
        IouType::Segm => mask_iou(&detection.mask, &truth.mask),
    }
}

/// bbIou of pycocotools' maskApi.c on x0, y0, x1, y1 boxes: no +1, an empty overlap 0.
pub fn box_iou(d: [f64; 4], g: [f64; 4]) -> f64 {
    let w = d[2].min(g[2]) - d[0].max(g[0]);
    let h = d[3].min(g[3]) - d[1].max(g[1]);
    if w <= 0.0 || h <= 0.0 {
        return 0.0;
    }
    let area = |b: [f64; 4]| (b[2] - b[0]) * (b[3] - b[1]);
    let intersection = w * h;
    intersection / (area(d) + area(g) - intersection)
}

/// Intersection over union of two masks by pixels, counted over the overlap of their rectangles.
pub fn mask_iou(a: &Mask, b: &Mask) -> f64 {
    let (x0, y0) = (a.x0.max(b.x0), a.y0.max(b.y0));
    let (x1, y1) = (
        (a.x0 + a.width).min(b.x0 + b.width),
        (a.y0 + a.height).min(b.y0 + b.height),
    );
    if x1 <= x0 || y1 <= y0 {
        return 0.0;
    }
    let mut intersection = 0usize;
    fn row(m: &Mask, y: u32, x0: u32, x1: u32) -> &[bool] {
        let start = ((y - m.y0) * m.width) as usize;
        &m.data[start + (x0 - m.x0) as usize..start + (x1 - m.x0) as usize]
    }
    for y in y0..y1 {
        intersection += row(a, y, x0, x1)
            .iter()
            .zip(row(b, y, x0, x1))
            .filter(|(&p, &q)| p && q)
            .count();
    }
    if intersection == 0 {
        return 0.0;
    }
    let area = |m: &Mask| m.data.iter().filter(|&&p| p).count();
    intersection as f64 / (area(a) + area(b) - intersection) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box and its mask, the rectangle filled.
    fn region(class: LandmarkClass, [x0, y0, x1, y1]: [u32; 4]) -> Region {
        let (width, height) = (x1 - x0, y1 - y0);
        let mask = Mask {
            x0,
            y0,
            width,
            height,
            data: vec![true; (width * height) as usize],
        };
        Region {
            class,
            bbox: [x0, y0, x1, y1].map(f64::from),
            mask,
        }
    }

    #[test]
    fn three_ground_truths_four_detections_by_the_101_point_rule() {
        let trunk = |b| region(LandmarkClass::Trunk, b);
        let truth = [
            trunk([0, 0, 10, 10]),
            trunk([20, 0, 30, 10]),
            trunk([40, 0, 50, 10]),
        ];
        // By score: the first region exactly (TP), nothing (FP), the second shifted by 2 px
        // (IoU 80/120 = 0.67, TP at 0.5), the first again, already taken (FP).
        let scored = |score, b| ScoredRegion {
            region: trunk(b),
            score,
        };
        let found = [
            scored(0.6, [0, 0, 10, 10]),
            scored(0.8, [60, 0, 70, 10]),
            scored(0.9, [0, 0, 10, 10]),
            scored(0.7, [22, 0, 32, 10]),
        ];
        // Recall 1/3, 1/3, 2/3, 2/3; precision 1, 1/2, 2/3, 1/2, its envelope 1, 2/3, 2/3, 1/2.
        // Recall thresholds 0.00–0.33 (34) sample 1, 0.34–0.66 (33) 2/3, 0.67–1 (34) nothing:
        // AP50 = (34 + 33 · 2/3) / 101 = 56/101.
        for iou_type in [IouType::Bbox, IouType::Segm] {
            let mut evaluator = DetectionEvaluator::new(iou_type);
            evaluator.add_image(&truth, &found);
            let summary = evaluator.summary();
            let ap = summary.per_class[&LandmarkClass::Trunk];
            assert!(
                (ap.ap50.unwrap() - 56.0 / 101.0).abs() < 1e-12,
                "{iou_type:?}: {ap:?}"
            );
            // No pole in the ground truth: COCO's −1, and the mean is the trunks' alone.
            assert_eq!(
                summary.per_class[&LandmarkClass::Pole],
                AveragePrecision {
                    ap50: None,
                    ap: None
                }
            );
            assert_eq!(summary.all, ap);
        }
    }

    #[test]
    fn split_into_images_the_same_as_one() {
        // The same detections over two images: a TP with score 0.5 in the second image and an FP
        // with the same score in the first; the first image's comes first (recall 0 then 1,
        // precision 0 then 1/2, envelope 1/2, 1/2): AP50 = 1/2.
        let pole = |b| region(LandmarkClass::Pole, b);
        let mut evaluator = DetectionEvaluator::new(IouType::Bbox);
        evaluator.add_image(
            &[],
            &[ScoredRegion {
                region: pole([0, 0, 5, 5]),
                score: 0.5,
            }],
        );
        evaluator.add_image(
            &[pole([0, 0, 5, 5])],
            &[ScoredRegion {
                region: pole([0, 0, 5, 5]),
                score: 0.5,
            }],
        );
        assert_eq!(
            evaluator.summary().per_class[&LandmarkClass::Pole].ap50,
            Some(0.5)
        );
    }

    #[test]
    fn ious_as_pycocotools() {
        assert_eq!(
            box_iou([0.0, 0.0, 10.0, 10.0], [5.0, 0.0, 15.0, 10.0]),
            50.0 / 150.0
        );
        assert_eq!(
            box_iou([0.0, 0.0, 10.0, 10.0], [10.0, 0.0, 15.0, 10.0]),
            0.0
        );
        let a = region(LandmarkClass::Trunk, [0, 0, 4, 4]);
        let mut b = region(LandmarkClass::Trunk, [2, 2, 6, 6]);
        assert_eq!(mask_iou(&a.mask, &b.mask), 4.0 / 28.0);
        b.mask.data[0] = false; // pixel (2, 2), in both rectangles
        assert_eq!(mask_iou(&a.mask, &b.mask), 3.0 / 28.0);
        assert_eq!(
            mask_iou(&a.mask, &region(LandmarkClass::Trunk, [9, 9, 10, 10]).mask),
            0.0
        );
    }
}
