//! The paper's Table II: per class and per sequence (one campaign, e.g. one season) Box mAP50,
//! Mask mAP50, HOTA and AssA of the perception front-end, and an "Overall" row per class (all
//! sequences' images pooled for AP, TrackEval's combination of the sequences for HOTA).
//!
//! Frames arrive one at a time as plain data: the ground-truth regions of a frame (landmark id,
//! class, visible-pixel mask) and what the front-end made of it (every segmented detection with
//! its score, and the tracked boxes with their track ids). Optionally everything is kept for
//! [`PerceptionEvaluation::export`], which writes the COCO and MOTChallenge files pycocotools and
//! TrackEval read, so `scripts/check_perception_metrics.py --check` can recompute the table.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;
use serde_json::{json, Value};

use super::detection::{
    AveragePrecision, DetectionEvaluator, DetectionSummary, IouType, Region, ScoredRegion, CLASSES,
};
use super::formats::{
    write_coco_ground_truth, write_coco_results, write_mot, CocoImage, CocoResults, MotRow,
};
use super::tracking::{combine_sequences, Hota, HotaEvaluator, HotaScores, TrackedBox};
use crate::eval::EvalError;
use crate::landmarks::LandmarkClass;
use crate::perception::Mask;

/// One frame's ground truth: each visible landmark's id and region.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthRegion {
    pub id: u64,
    pub region: Region,
}

/// What the front-end gave for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameOutput {
    /// Every segmented detection, down to the evaluation confidence.
    pub detections: Vec<ScoredRegion>,
    /// The tracked objects: track id, class and box.
    pub tracks: Vec<(u64, LandmarkClass, [f64; 4])>,
    /// What the tracker was given, kept for the export so another tracker can be run on it.
    pub tracker_input: TrackerInput,
}

/// One frame's tracker input: the detections above θ_conf in the order the tracker got them and
/// the global motion compensation (previous image → this one), as `scripts/compare_trackers.py`
/// hands them to ultralytics' BoT-SORT.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TrackerInput {
    pub detections: Vec<TrackerInputDetection>,
    pub warp: Option<[[f64; 3]; 2]>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackerInputDetection {
    /// x0, y0, x1, y1, px.
    pub bbox: [f32; 4],
    pub score: f32,
    /// The model's class index (what ultralytics' trackers get as `cls`).
    pub class_index: usize,
    pub class: LandmarkClass,
    /// The id of the track that took this detection, if one did.
    pub track_id: Option<u64>,
}

/// The regions of a ground-truth instance image (`ids[v · width + u]` = landmark id + 1, 0 for
/// none) with at least `min_area` visible pixels; box from pixel edges, x1 = last column + 1.
pub fn truth_regions(
    ids: &[u16],
    width: u32,
    class_of: impl Fn(u64) -> Option<LandmarkClass>,
    min_area: usize,
) -> Vec<TruthRegion> {
    let mut boxes: BTreeMap<u16, ([u32; 4], usize)> = BTreeMap::new();
    for (i, &value) in ids.iter().enumerate().filter(|(_, &v)| v != 0) {
        let (u, v) = (i as u32 % width, i as u32 / width);
        let (b, n) = boxes.entry(value).or_insert(([u, v, u, v], 0));
        *b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
        *n += 1;
    }
    boxes
        .into_iter()
        .filter(|(_, (_, n))| *n >= min_area)
        .filter_map(|(value, ([u0, v0, u1, v1], _))| {
            let id = u64::from(value - 1);
            let class = class_of(id)?;
            let (w, h) = (u1 - u0 + 1, v1 - v0 + 1);
            let data = (v0..=v1)
                .flat_map(|v| (u0..=u1).map(move |u| ids[(v * width + u) as usize] == value))
                .collect();
            let mask = Mask {
                x0: u0,
                y0: v0,
                width: w,
                height: h,
                data,
            };
            Some(TruthRegion {
                id,
                region: Region {
                    class,
                    bbox: [u0 as f64, v0 as f64, (u1 + 1) as f64, (v1 + 1) as f64],
                    mask,
                },
            })
        })
        .collect()
}

/// One sequence's accumulators.
struct Sequence {
    name: String,
    image_size: (u32, u32),
    boxes: DetectionEvaluator,
    masks: DetectionEvaluator,
    tracking: BTreeMap<LandmarkClass, HotaEvaluator>,
    frames: u64,
    /// Kept for the export: per frame (from 1) ground truth and tracks, as MOT rows per class.
    mot: BTreeMap<LandmarkClass, (Vec<MotRow>, Vec<MotRow>)>,
    /// Kept for the export: the tracker's input per frame and its settings.
    tracker_input: Vec<TrackerInput>,
    tracker: Value,
}

/// Table II over several sequences.
pub struct PerceptionEvaluation {
    sequences: Vec<Sequence>,
    boxes: DetectionEvaluator,
    masks: DetectionEvaluator,
    /// Frames whose AP is measured: every `detection_every`-th of each sequence.
    detection_every: u64,
    keep: bool,
    coco: (Vec<CocoImage>, CocoResults),
}

/// One row of Table II.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TableRow {
    pub class: LandmarkClass,
    /// The sequence's name, or "Overall".
    pub sequence: String,
    pub frames: u64,
    pub box_ap50: Option<f64>,
    pub mask_ap50: Option<f64>,
    #[serde(flatten)]
    pub tracking: HotaScores,
}

impl PerceptionEvaluation {
    /// `detection_every`: AP over every n-th frame (consecutive frames of a 30 Hz camera are near
    /// duplicates); HOTA always over every frame. `keep`: keep everything for [`Self::export`].
    pub fn new(detection_every: u64, keep: bool) -> Self {
        PerceptionEvaluation {
            sequences: Vec::new(),
            boxes: DetectionEvaluator::new(IouType::Bbox),
            masks: DetectionEvaluator::new(IouType::Segm),
            detection_every: detection_every.max(1),
            keep,
            coco: Default::default(),
        }
    }

    /// Starts the next sequence, of images `width × height`; its frames follow.
    pub fn begin_sequence(&mut self, name: &str, width: u32, height: u32) {
        self.sequences.push(Sequence {
            name: name.to_string(),
            image_size: (width, height),
            boxes: DetectionEvaluator::new(IouType::Bbox),
            masks: DetectionEvaluator::new(IouType::Segm),
            tracking: CLASSES.iter().map(|&c| (c, HotaEvaluator::new())).collect(),
            frames: 0,
            mot: BTreeMap::new(),
            tracker_input: Vec::new(),
            tracker: Value::Null,
        });
    }

    /// The settings the current sequence's tracker ran with (thresholds, frame rate), written
    /// beside its input by [`Self::export`].
    pub fn set_tracker_settings(&mut self, settings: Value) {
        if let Some(seq) = self.sequences.last_mut() {
            seq.tracker = settings;
        }
    }

    /// The next frame of the current sequence.
    pub fn add_frame(
        &mut self,
        truth: &[TruthRegion],
        output: &FrameOutput,
    ) -> Result<(), EvalError> {
        let Some(seq) = self.sequences.last_mut() else {
            return Err(EvalError::Input("a frame before any sequence".into()));
        };
        let index = seq.frames;
        seq.frames += 1;
        if index % self.detection_every == 0 {
            let regions: Vec<Region> = truth.iter().map(|t| t.region.clone()).collect();
            for evaluator in [
                &mut seq.boxes,
                &mut seq.masks,
                &mut self.boxes,
                &mut self.masks,
            ] {
                evaluator.add_image(&regions, &output.detections);
            }
            if self.keep {
                let id = self.coco.0.len() as u64 + 1;
                let (w, h) = seq.image_size;
                self.coco.0.push(CocoImage {
                    id,
                    file_name: format!("{}_{index:06}", seq.name),
                    width: w,
                    height: h,
                    ground_truth: regions,
                });
                self.coco.1.insert(id, output.detections.clone());
            }
        }
        for &class in &CLASSES {
            let gt: Vec<TrackedBox> = truth
                .iter()
                .filter(|t| t.region.class == class)
                .map(|t| TrackedBox {
                    id: t.id + 1,
                    bbox: t.region.bbox,
                })
                .collect();
            let tracks: Vec<TrackedBox> = output
                .tracks
                .iter()
                .filter(|t| t.1 == class)
                .map(|&(id, _, bbox)| TrackedBox { id, bbox })
                .collect();
            seq.tracking
                .get_mut(&class)
                .expect("every class")
                .add_frame(&gt, &tracks)?;
            if self.keep {
                let row = |b: &TrackedBox| MotRow {
                    frame: index as u32 + 1,
                    id: b.id,
                    bbox: b.bbox,
                    confidence: 1.0,
                    class: 1,
                    visibility: 1.0,
                };
                let (g, t) = seq.mot.entry(class).or_default();
                g.extend(gt.iter().map(row));
                t.extend(tracks.iter().map(row));
            }
        }
        if self.keep {
            seq.tracker_input.push(output.tracker_input.clone());
        }
        Ok(())
    }

    /// The table: per class, each sequence's row, then the overall row.
    pub fn table(&self) -> Vec<TableRow> {
        let (boxes, masks) = (self.boxes.summary(), self.masks.summary());
        let ap = |s: &DetectionSummary, c: LandmarkClass| {
            s.per_class.get(&c).and_then(|a: &AveragePrecision| a.ap50)
        };
        let mut rows = Vec::new();
        for &class in &CLASSES {
            let mut hotas: Vec<Hota> = Vec::new();
            for seq in &self.sequences {
                let hota = seq.tracking[&class].finish();
                let (b, m) = (seq.boxes.summary(), seq.masks.summary());
                rows.push(TableRow {
                    class,
                    sequence: seq.name.clone(),
                    frames: seq.frames,
                    box_ap50: ap(&b, class),
                    mask_ap50: ap(&m, class),
                    tracking: hota.scores(),
                });
                hotas.push(hota);
            }
            let frames = self.sequences.iter().map(|s| s.frames).sum();
            rows.push(TableRow {
                class,
                sequence: "Overall".into(),
                frames,
                box_ap50: ap(&boxes, class),
                mask_ap50: ap(&masks, class),
                tracking: combine_sequences(&hotas).scores(),
            });
        }
        rows
    }

    /// Table II as Markdown, the paper's columns (HOTA and AssA in percent as it prints them).
    pub fn markdown(&self) -> String {
        let mut text = String::from("| Class | Sequence | Frames | Box mAP50 | Mask mAP50 | HOTA | AssA | DetA |\n|---|---|---:|---:|---:|---:|---:|---:|\n");
        let ap = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.3}"));
        for r in self.table() {
            let t = &r.tracking;
            let _ = writeln!(
                text,
                "| {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.1} |",
                r.class.name(),
                r.sequence,
                r.frames,
                ap(r.box_ap50),
                ap(r.mask_ap50),
                100.0 * t.hota,
                100.0 * t.ass_a,
                100.0 * t.det_a
            );
        }
        text
    }

    /// vinept's numbers in the layout `scripts/check_perception_metrics.py --check` compares:
    /// pooled AP per class and over classes, HOTA per `<sequence>_<class>` and per class overall.
    pub fn metrics_json(&self) -> Value {
        let detection = |s: DetectionSummary| {
            let ap = |a: &AveragePrecision| json!({"ap50": a.ap50, "ap": a.ap});
            let mut per: serde_json::Map<String, Value> = s
                .per_class
                .iter()
                .map(|(c, a)| (c.name().to_string(), ap(a)))
                .collect();
            per.insert("all".into(), ap(&s.all));
            Value::Object(per)
        };
        let mut sequences = serde_json::Map::new();
        let mut overall = serde_json::Map::new();
        for &class in &CLASSES {
            let hotas: Vec<Hota> = self
                .sequences
                .iter()
                .map(|s| s.tracking[&class].finish())
                .collect();
            for (seq, h) in self.sequences.iter().zip(&hotas) {
                sequences.insert(format!("{}_{}", seq.name, class.name()), json!(h.scores()));
            }
            overall.insert(
                class.name().to_string(),
                json!(combine_sequences(&hotas).scores()),
            );
        }
        json!({
            "detection": {"segm": detection(self.masks.summary()), "bbox": detection(self.boxes.summary())},
            "tracking": {"sequences": sequences, "overall": overall},
        })
    }

    /// Writes `coco/ground_truth.json`, `coco/results.json`, `mot/<sequence>_<class>/{gt,tracker}.txt`,
    /// `tracker_input/<sequence>.json` and `metrics.json` under `dir` (needs `keep`).
    pub fn export(&self, dir: &Path) -> Result<(), EvalError> {
        if !self.keep {
            return Err(EvalError::Input(
                "the evaluation was made without keeping its inputs".into(),
            ));
        }
        fn io(path: &Path) -> impl FnOnce(std::io::Error) -> EvalError + '_ {
            move |source| EvalError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
        std::fs::create_dir_all(dir.join("coco")).map_err(io(dir))?;
        write_coco_ground_truth(&dir.join("coco/ground_truth.json"), &self.coco.0)?;
        write_coco_results(&dir.join("coco/results.json"), &self.coco.0, &self.coco.1)?;
        for seq in &self.sequences {
            for (class, (gt, tracks)) in &seq.mot {
                let folder = dir
                    .join("mot")
                    .join(format!("{}_{}", seq.name, class.name()));
                std::fs::create_dir_all(&folder).map_err(io(&folder))?;
                write_mot(&folder.join("gt.txt"), gt)?;
                write_mot(&folder.join("tracker.txt"), tracks)?;
            }
            let folder = dir.join("tracker_input");
            std::fs::create_dir_all(&folder).map_err(io(&folder))?;
            let path = folder.join(format!("{}.json", seq.name));
            let input =
                json!({"sequence": seq.name, "tracker": seq.tracker, "frames": seq.tracker_input});
            crate::files::write_atomic(
                &path,
                &serde_json::to_vec(&input).expect("tracker input serialises"),
            )
            .map_err(io(&path))?;
        }
        let metrics = serde_json::to_vec_pretty(&self.metrics_json()).expect("metrics serialise");
        let path = dir.join("metrics.json");
        crate::files::write_atomic(&path, &metrics).map_err(io(&path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_regions_are_the_visible_pixels_of_each_instance() {
        // 4 × 3: landmark 0 (value 1) an L of 4 px, landmark 5 (value 6) 2 px, landmark 9 unknown.
        #[rustfmt::skip]
        let ids = [
            1, 0, 0, 6,
            1, 0, 0, 6,
            1, 1, 10, 0,
        ];
        let class_of = |id: u64| match id {
            0 => Some(LandmarkClass::Trunk),
            5 => Some(LandmarkClass::Pole),
            _ => None,
        };
        let regions = truth_regions(&ids, 4, class_of, 2);
        assert_eq!(regions.len(), 2);
        assert_eq!(
            (
                regions[0].id,
                regions[0].region.class,
                regions[0].region.bbox
            ),
            (0, LandmarkClass::Trunk, [0.0, 0.0, 2.0, 3.0])
        );
        assert_eq!(
            regions[0].region.mask.data,
            vec![true, false, true, false, true, true]
        );
        assert_eq!(
            (regions[1].id, regions[1].region.bbox),
            (5, [3.0, 0.0, 4.0, 2.0])
        );
        // Under the area threshold: left out.
        assert_eq!(truth_regions(&ids, 4, class_of, 3).len(), 1);
    }

    #[test]
    fn a_perfect_front_end_scores_one_everywhere_and_a_swap_costs_association() {
        let region = |class, x: u32| Region {
            class,
            bbox: [x as f64, 0.0, (x + 4) as f64, 8.0],
            mask: Mask {
                x0: x,
                y0: 0,
                width: 4,
                height: 8,
                data: vec![true; 32],
            },
        };
        let mut e = PerceptionEvaluation::new(1, false);
        e.begin_sequence("a", 20, 8);
        for _ in 0..4 {
            let truth = vec![
                TruthRegion {
                    id: 3,
                    region: region(LandmarkClass::Trunk, 0),
                },
                TruthRegion {
                    id: 4,
                    region: region(LandmarkClass::Pole, 10),
                },
            ];
            let detections = truth
                .iter()
                .map(|t| ScoredRegion {
                    region: t.region.clone(),
                    score: 0.9,
                })
                .collect();
            let tracks = truth
                .iter()
                .map(|t| (t.id + 100, t.region.class, t.region.bbox))
                .collect();
            e.add_frame(
                &truth,
                &FrameOutput {
                    detections,
                    tracks,
                    tracker_input: TrackerInput::default(),
                },
            )
            .unwrap();
        }
        // Second sequence: the pole's track id changes half-way, detection still perfect.
        e.begin_sequence("b", 20, 8);
        for k in 0..4 {
            let truth = vec![TruthRegion {
                id: 4,
                region: region(LandmarkClass::Pole, 10),
            }];
            let detections = vec![ScoredRegion {
                region: truth[0].region.clone(),
                score: 0.9,
            }];
            e.add_frame(
                &truth,
                &FrameOutput {
                    detections,
                    tracks: vec![(
                        if k < 2 { 1 } else { 2 },
                        LandmarkClass::Pole,
                        truth[0].region.bbox,
                    )],
                    tracker_input: TrackerInput::default(),
                },
            )
            .unwrap();
        }
        let table = e.table();
        let row = |class, seq: &str| {
            table
                .iter()
                .find(|r| r.class == class && r.sequence == seq)
                .unwrap()
                .clone()
        };
        let a = row(LandmarkClass::Pole, "a");
        assert_eq!(
            (a.box_ap50, a.mask_ap50, a.tracking.hota, a.tracking.ass_a),
            (Some(1.0), Some(1.0), 1.0, 1.0)
        );
        // Each of the 4 true positives matches a track covering half of the ground truth's
        // frames: A = TPA / (TPA + FNA + FPA) = 2 / (2 + 2 + 0) = 0.5, so AssA 0.5, DetA 1,
        // HOTA √0.5.
        let b = row(LandmarkClass::Pole, "b");
        assert!(
            (b.tracking.ass_a - 0.5).abs() < 1e-12
                && (b.tracking.hota - 0.5f64.sqrt()).abs() < 1e-12,
            "{b:?}"
        );
        let trunk_b = row(LandmarkClass::Trunk, "b");
        assert_eq!(trunk_b.box_ap50, None, "no trunk in b");
        // Overall pole: TrackEval weights AssA by the true positives, 4 and 4: 0.75.
        let overall = row(LandmarkClass::Pole, "Overall");
        assert!((overall.tracking.ass_a - 0.75).abs() < 1e-12, "{overall:?}");
        assert_eq!(overall.frames, 8);
    }
}
