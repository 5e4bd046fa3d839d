//! HOTA (Luiten et al., IJCV 2021) of the trunk and pole tracks, as TrackEval's
//! `trackeval/metrics/hota.py` computes it, with box IoU as the similarity
//! (MotChallenge2DBox). One [`HotaEvaluator`] per sequence and class.
//!
//! HOTA needs two passes over a sequence: the global alignment of every ground-truth id with
//! every tracker id (from all frames) weighs the per-frame matching. So the evaluator keeps, per
//! frame, only the ids and their similarities, and matches in [`HotaEvaluator::finish`].

use std::collections::{BTreeMap, HashMap, HashSet};

use serde::Serialize;

use crate::eval::EvalError;

/// The localisation thresholds α, `np.arange(0.05, 0.99, 0.05)` as numpy fills it (start + i·δ
/// with δ = (start + step) − start), so that a similarity on a threshold compares the same.
pub fn alphas() -> [f64; 19] {
    let delta = (0.05 + 0.05) - 0.05;
    std::array::from_fn(|i| 0.05 + i as f64 * delta)
}

const ALPHAS: usize = 19;

/// One object in one frame: ground truth or a track.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackedBox {
    pub id: u64,
    /// x0, y0, x1, y1 in image pixels.
    pub bbox: [f64; 4],
}

/// One frame as the second pass needs it: dense ids and the similarity of every pair.
#[derive(Clone, Debug)]
struct FrameSimilarity {
    truth: Vec<usize>,
    tracks: Vec<usize>,
    /// Row-major, truth × tracks.
    similarity: Vec<f64>,
}

/// Accumulates the frames of one sequence.
#[derive(Clone, Debug, Default)]
pub struct HotaEvaluator {
    frames: Vec<FrameSimilarity>,
    truth_ids: HashMap<u64, usize>,
    track_ids: HashMap<u64, usize>,
}

/// The HOTA counts and association scores at each α, for one sequence or several combined.
#[derive(Clone, Debug, PartialEq)]
pub struct Hota {
    pub true_positives: [u64; ALPHAS],
    pub false_negatives: [u64; ALPHAS],
    pub false_positives: [u64; ALPHAS],
    pub ass_a: [f64; ALPHAS],
    pub ass_re: [f64; ALPHAS],
    pub ass_pr: [f64; ALPHAS],
    pub loc_a: [f64; ALPHAS],
}

/// The scores TrackEval reports: each the mean over α of its value at α.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "PascalCase")]
pub struct HotaScores {
    #[serde(rename = "HOTA")]
    pub hota: f64,
    pub det_a: f64,
    pub ass_a: f64,
    pub loc_a: f64,
    pub det_re: f64,
    pub det_pr: f64,
    pub ass_re: f64,
    pub ass_pr: f64,
}

impl HotaEvaluator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the next frame; an id twice in one frame is refused, as TrackEval refuses it.
    pub fn add_frame(
        &mut self,
        ground_truth: &[TrackedBox],
        tracker: &[TrackedBox],
    ) -> Result<(), EvalError> {
        let frame = self.frames.len() + 1;
        let truth = dense_ids(&mut self.truth_ids, ground_truth).ok_or_else(|| {
            EvalError::Input(format!("frame {frame}: a ground-truth id appears twice"))
        })?;
        let tracks = dense_ids(&mut self.track_ids, tracker).ok_or_else(|| {
            EvalError::Input(format!("frame {frame}: a tracker id appears twice"))
        })?;
        let similarity = ground_truth
            .iter()
            .flat_map(|g| tracker.iter().map(|t| box_iou(g.bbox, t.bbox)))
            .collect();
        self.frames.push(FrameSimilarity {
            truth,
            tracks,
            similarity,
        });
        Ok(())
    }

    /// HOTA.eval_sequence over the frames so far.
    pub fn finish(&self) -> Hota {
        let alphas = alphas();
        let mut hota = Hota::empty();
        let truth_detections: usize = self.frames.iter().map(|f| f.truth.len()).sum();
        let track_detections: usize = self.frames.iter().map(|f| f.tracks.len()).sum();
        if truth_detections == 0 || track_detections == 0 {
            hota.false_negatives = [truth_detections as u64; ALPHAS];
            hota.false_positives = [track_detections as u64; ALPHAS];
            hota.loc_a = [1.0; ALPHAS];
            return hota;
        }
        // First pass: per id pair the potential matches, each frame's similarity normalised by
        // the competing similarities of both ids in that frame.
        let mut potential: BTreeMap<(usize, usize), f64> = BTreeMap::new();
        let mut truth_count = vec![0.0f64; self.truth_ids.len()];
        let mut track_count = vec![0.0f64; self.track_ids.len()];
        for f in &self.frames {
            let m = f.tracks.len();
            let row_sum: Vec<f64> = f
                .similarity
                .chunks(m.max(1))
                .map(|r| r.iter().sum())
                .collect();
            let col_sum: Vec<f64> = (0..m)
                .map(|j| f.similarity.iter().skip(j).step_by(m).sum())
                .collect();
            for (i, &g) in f.truth.iter().enumerate() {
                for (j, &t) in f.tracks.iter().enumerate() {
                    let s = f.similarity[i * m + j];
                    let denominator = col_sum[j] + row_sum[i] - s;
                    let normalised = if denominator > f64::EPSILON {
                        s / denominator
                    } else {
                        0.0
                    };
                    *potential.entry((g, t)).or_default() += normalised;
                }
            }
            f.truth.iter().for_each(|&g| truth_count[g] += 1.0);
            f.tracks.iter().for_each(|&t| track_count[t] += 1.0);
        }
        let alignment = |g: usize, t: usize| {
            potential
                .get(&(g, t))
                .map_or(0.0, |&p| p / (truth_count[g] + track_count[t] - p))
        };

        // Second pass: per frame the assignment maximising alignment × similarity, counted at
        // each α where the pair is similar enough.
        let mut matches: BTreeMap<(usize, usize), [u64; ALPHAS]> = BTreeMap::new();
        let mut similarity_sum = [0.0f64; ALPHAS];
        for f in &self.frames {
            let (n, m) = (f.truth.len(), f.tracks.len());
            let pairs = if n == 0 || m == 0 {
                Vec::new()
            } else {
                let score: Vec<f64> = (0..n * m)
                    .map(|k| alignment(f.truth[k / m], f.tracks[k % m]) * f.similarity[k])
                    .collect();
                max_score_assignment(&score, n, m)
            };
            for (a, &alpha) in alphas.iter().enumerate() {
                let matched: Vec<(usize, usize)> = pairs
                    .iter()
                    .copied()
                    .filter(|&(i, j)| f.similarity[i * m + j] >= alpha - f64::EPSILON)
                    .collect();
                hota.true_positives[a] += matched.len() as u64;
                hota.false_negatives[a] += (n - matched.len()) as u64;
                hota.false_positives[a] += (m - matched.len()) as u64;
                for &(i, j) in &matched {
                    similarity_sum[a] += f.similarity[i * m + j];
                    matches
                        .entry((f.truth[i], f.tracks[j]))
                        .or_insert([0; ALPHAS])[a] += 1;
                }
            }
        }
        for a in 0..ALPHAS {
            let (mut ass_a, mut ass_re, mut ass_pr) = (0.0, 0.0, 0.0);
            for (&(g, t), counts) in &matches {
                let c = counts[a] as f64;
                ass_a += c * (c / (truth_count[g] + track_count[t] - c).max(1.0));
                ass_re += c * (c / truth_count[g].max(1.0));
                ass_pr += c * (c / track_count[t].max(1.0));
            }
            let tp = (hota.true_positives[a] as f64).max(1.0);
            hota.ass_a[a] = ass_a / tp;
            hota.ass_re[a] = ass_re / tp;
            hota.ass_pr[a] = ass_pr / tp;
            hota.loc_a[a] =
                similarity_sum[a].max(1e-10) / (hota.true_positives[a] as f64).max(1e-10);
        }
        hota
    }
}

/// Dense indices for the ids of one frame, new ids numbered as they come; `None` on a repeat.
fn dense_ids(ids: &mut HashMap<u64, usize>, objects: &[TrackedBox]) -> Option<Vec<usize>> {
    let mut seen = HashSet::new();
    if !objects.iter().all(|o| seen.insert(o.id)) {
        return None;
    }
    Some(
        objects
            .iter()
            .map(|o| {
                let next = ids.len();
                *ids.entry(o.id).or_insert(next)
            })
            .collect(),
    )
}

/// TrackEval's `_calculate_box_ious` on x0, y0, x1, y1 boxes: empty boxes and unions give 0.
pub fn box_iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let eps = f64::EPSILON;
    let intersection =
        (a[2].min(b[2]) - a[0].max(b[0])).max(0.0) * (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let area = |x: [f64; 4]| (x[2] - x[0]) * (x[3] - x[1]);
    let union = area(a) + area(b) - intersection;
    if area(a) <= eps || area(b) <= eps || union <= eps {
        return 0.0;
    }
    intersection / union
}

/// The (row, column) pairs of the assignment of an n × m score matrix with the highest total, as
/// scipy's linear_sum_assignment(−score): min(n, m) pairs, padded to a square for LAPJV with
/// zero-score rows or columns.
fn max_score_assignment(score: &[f64], n: usize, m: usize) -> Vec<(usize, usize)> {
    let k = n.max(m);
    let cost = lapjv::Matrix::from_shape_fn((k, k), |(i, j)| {
        if i < n && j < m {
            -score[i * m + j]
        } else {
            0.0
        }
    });
    // LAPJV fails only on non-finite costs, which box IoUs never give.
    let Ok((row_to_col, _)) = lapjv::lapjv(&cost) else {
        return Vec::new();
    };
    (0..n)
        .filter(|&i| row_to_col[i] < m)
        .map(|i| (i, row_to_col[i]))
        .collect()
}

impl Hota {
    fn empty() -> Self {
        Hota {
            true_positives: [0; ALPHAS],
            false_negatives: [0; ALPHAS],
            false_positives: [0; ALPHAS],
            ass_a: [0.0; ALPHAS],
            ass_re: [0.0; ALPHAS],
            ass_pr: [0.0; ALPHAS],
            loc_a: [0.0; ALPHAS],
        }
    }

    pub fn det_re(&self, a: usize) -> f64 {
        self.true_positives[a] as f64
            / ((self.true_positives[a] + self.false_negatives[a]) as f64).max(1.0)
    }

    pub fn det_pr(&self, a: usize) -> f64 {
        self.true_positives[a] as f64
            / ((self.true_positives[a] + self.false_positives[a]) as f64).max(1.0)
    }

    pub fn det_a(&self, a: usize) -> f64 {
        self.true_positives[a] as f64
            / ((self.true_positives[a] + self.false_negatives[a] + self.false_positives[a]) as f64)
                .max(1.0)
    }

    /// HOTA_α = √(DetA_α · AssA_α).
    pub fn hota(&self, a: usize) -> f64 {
        (self.det_a(a) * self.ass_a[a]).sqrt()
    }

    pub fn scores(&self) -> HotaScores {
        let mean = |f: &dyn Fn(usize) -> f64| (0..ALPHAS).map(f).sum::<f64>() / ALPHAS as f64;
        HotaScores {
            hota: mean(&|a| self.hota(a)),
            det_a: mean(&|a| self.det_a(a)),
            ass_a: mean(&|a| self.ass_a[a]),
            loc_a: mean(&|a| self.loc_a[a]),
            det_re: mean(&|a| self.det_re(a)),
            det_pr: mean(&|a| self.det_pr(a)),
            ass_re: mean(&|a| self.ass_re[a]),
            ass_pr: mean(&|a| self.ass_pr[a]),
        }
    }
}

/// HOTA.combine_sequences: the counts summed, the association scores and LocA averaged with the
/// true positives as weights.
pub fn combine_sequences(sequences: &[Hota]) -> Hota {
    let mut combined = Hota::empty();
    for a in 0..ALPHAS {
        combined.true_positives[a] = sequences.iter().map(|s| s.true_positives[a]).sum();
        combined.false_negatives[a] = sequences.iter().map(|s| s.false_negatives[a]).sum();
        combined.false_positives[a] = sequences.iter().map(|s| s.false_positives[a]).sum();
        let tp = combined.true_positives[a] as f64;
        let weighted = |field: fn(&Hota) -> &[f64; ALPHAS]| {
            sequences
                .iter()
                .map(|s| field(s)[a] * s.true_positives[a] as f64)
                .sum::<f64>()
        };
        combined.ass_a[a] = weighted(|s| &s.ass_a) / tp.max(1.0);
        combined.ass_re[a] = weighted(|s| &s.ass_re) / tp.max(1.0);
        combined.ass_pr[a] = weighted(|s| &s.ass_pr) / tp.max(1.0);
        combined.loc_a[a] = weighted(|s| &s.loc_a).max(1e-10) / tp.max(1e-10);
    }
    combined
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn two_frames_by_hand() {
        // One ground-truth object, tracked as 10 in frame 1 (IoU 1) and as 20 in frame 2 (IoU
        // 0.55). Each frame's pair is alone, so both potential matches are 1 and both alignments
        // 1/(2 + 1 − 1) = 1/2. For the 11 α ≤ 0.55 both frames match: DetA 1, AssA (1·½ + 1·½)/2
        // = ½, AssRe ½, AssPr 1, LocA (1 + 0.55)/2. For the 8 α above, frame 1 only: TP 1, FN 1,
        // FP 1, DetA ⅓, AssA ½, LocA 1.
        let truth = [TrackedBox {
            id: 1,
            bbox: [0.0, 0.0, 10.0, 10.0],
        }];
        let mut evaluator = HotaEvaluator::new();
        evaluator
            .add_frame(
                &truth,
                &[TrackedBox {
                    id: 10,
                    bbox: [0.0, 0.0, 10.0, 10.0],
                }],
            )
            .unwrap();
        evaluator
            .add_frame(
                &truth,
                &[TrackedBox {
                    id: 20,
                    bbox: [0.0, 0.0, 10.0, 5.5],
                }],
            )
            .unwrap();
        let s = evaluator.finish().scores();
        assert!(
            close(
                s.hota,
                (11.0 * 0.5f64.sqrt() + 8.0 * (1.0f64 / 6.0).sqrt()) / 19.0
            ),
            "{s:?}"
        );
        assert!(close(s.det_a, (11.0 + 8.0 / 3.0) / 19.0));
        assert!(close(s.ass_a, 0.5) && close(s.ass_re, 0.5) && close(s.ass_pr, 1.0));
        assert!(close(s.det_re, (11.0 + 4.0) / 19.0) && close(s.det_pr, (11.0 + 4.0) / 19.0));
        assert!(close(s.loc_a, (11.0 * 0.775 + 8.0) / 19.0));
        // Two copies of a sequence combine to the sequence itself.
        let one = evaluator.finish();
        assert!(close(
            combine_sequences(&[one.clone(), one]).scores().hota,
            s.hota
        ));
    }

    #[test]
    fn no_tracks_and_repeated_ids() {
        let truth = [TrackedBox {
            id: 1,
            bbox: [0.0, 0.0, 10.0, 10.0],
        }];
        let mut evaluator = HotaEvaluator::new();
        evaluator.add_frame(&truth, &[]).unwrap();
        let h = evaluator.finish();
        assert_eq!(
            (h.false_negatives[0], h.scores().hota, h.scores().loc_a),
            (1, 0.0, 1.0)
        );
        assert!(evaluator.add_frame(&[truth[0], truth[0]], &[]).is_err());
    }
}
