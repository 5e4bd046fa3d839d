//! Training and tracking data from simulated frames (`vinept simulate --export-yolo DIR`):
//!
//! * an ultralytics YOLO-seg dataset — `images/{train,val,test}/<campaign>_<frame>.jpg`,
//!   `labels/{…}/<same>.txt` with one `class x1 y1 x2 y2 …` line per labelled landmark (polygon
//!   normalised to the image, classes trunk = 0, pole = 1) and `data.yaml`;
//! * MOTChallenge ground truth per campaign and class — `mot/<campaign>_<class>/gt/gt.txt` and
//!   `seqinfo.ini`, every camera frame (frame n = the n-th image of the recording), boxes of the
//!   visible part, visibility = visible / unoccluded pixels, class 1 so that TrackEval's
//!   MOTChallenge reader takes it as is; `mot/seqmap.txt` lists the sequences. Without a
//!   recording only the kept frames are rendered, and the tracking ground truth has those.
//!
//! The split is by blocks of consecutive frames (1 s by default), eight train, one val, one test
//! in every ten, so neighbouring, nearly identical frames rarely straddle two splits.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use image::GrayImage;
use imageproc::contours::{find_contours, BorderType};
use imageproc::geometry::approximate_polygon_dp;
use imageproc::point::Point;
use serde::Serialize;

use super::render::Frame;
use super::SimError;
use crate::files::write_atomic;
use crate::landmarks::LandmarkClass;

/// Smallest visible area (pixels) for a landmark to count as seen in a frame.
pub const MIN_AREA: u32 = 25;

/// Which landmarks a frame labels, in the manner of KITTI's difficulty levels: the rest are left
/// out of the dataset and marked "ignore" (conf 0) in the tracking ground truth, so a detector
/// is neither trained nor scored on slivers whose masks no depth back-projection could use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelRule {
    /// Smallest visible area, pixels. The default, 100, is less than a whole trunk at z_max
    /// (8 m: 4–7 px wide, 35–50 px tall with the default camera); smaller masks are slivers of
    /// mostly hidden or distant landmarks, a few cells of the segmenter's quarter-resolution
    /// prototypes, too coarse to score at IoU 0.5.
    pub min_area: u32,
    /// Smallest visible share of the landmark's unoccluded silhouette. The default, 0.5, is where
    /// a mask of the whole silhouette still overlaps the visible part at IoU 0.5 (their IoU is
    /// the visibility): below it the target is the canopy's pattern of gaps, fragments seen
    /// through the leaves, rather than the object.
    pub min_visibility: f64,
}

impl Default for LabelRule {
    fn default() -> Self {
        LabelRule {
            min_area: 100,
            min_visibility: 0.5,
        }
    }
}

impl LabelRule {
    pub fn labels(&self, area: u32, visibility: f64) -> bool {
        area >= self.min_area && visibility >= self.min_visibility
    }
}

#[derive(Clone, Debug)]
pub struct DatasetOptions {
    /// Keep one camera frame in `every` as a training image.
    pub every: u64,
    /// Frames per split block.
    pub block: u64,
    pub jpeg_quality: u8,
    pub label: LabelRule,
    /// Share of the training images rendered as a domain-randomised variant
    /// ([`super::randomise`]); 0: every image in the campaign's own look.
    pub randomise: f64,
}

impl Default for DatasetOptions {
    fn default() -> Self {
        DatasetOptions {
            every: 10,
            block: 30,
            jpeg_quality: 92,
            label: LabelRule::default(),
            randomise: 0.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }

    /// Block `b` of campaign `name`: eight in ten train, one val, one test, the pattern shifted
    /// per campaign so short campaigns still get all three.
    fn of_block(name: &str, b: u64) -> Split {
        let shift = name
            .bytes()
            .fold(0u64, |h, c| h.wrapping_mul(31).wrapping_add(c as u64));
        match (b + shift) % 10 {
            8 => Split::Val,
            9 => Split::Test,
            _ => Split::Train,
        }
    }
}

/// One landmark as seen in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Instance {
    pub id: u64,
    pub class: LandmarkClass,
    /// Visible pixels.
    pub area: u32,
    /// Box of the visible pixels: u0, v0, u1, v1 inclusive.
    pub bbox: [u32; 4],
}

/// The instances of a frame's mask, by landmark id.
pub fn instances(
    frame: &Frame,
    width: u32,
    class_of: &impl Fn(u64) -> Option<LandmarkClass>,
) -> Vec<Instance> {
    let mut by_id: BTreeMap<u64, Instance> = BTreeMap::new();
    for (i, &value) in frame.instance.iter().enumerate() {
        if value == 0 {
            continue;
        }
        let id = u64::from(value - 1);
        let (u, v) = (i as u32 % width, i as u32 / width);
        let Some(class) = class_of(id) else { continue };
        let entry = by_id.entry(id).or_insert(Instance {
            id,
            class,
            area: 0,
            bbox: [u, v, u, v],
        });
        entry.area += 1;
        let b = &mut entry.bbox;
        *b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
    }
    by_id.into_values().collect()
}

/// The outline of an instance as one polygon in pixel coordinates (pixel centres at +0.5): each
/// separate visible piece traced, simplified to within half a pixel, and the pieces joined
/// through zero-width bridges between their nearest points, as ultralytics' own converters do.
pub fn polygon(frame: &Frame, width: u32, instance: &Instance) -> Vec<[f64; 2]> {
    let [u0, v0, u1, v1] = instance.bbox;
    let value = instance.id as u32 + 1;
    // One pixel of margin so that outlines close inside the crop.
    let (w, h) = (u1 - u0 + 3, v1 - v0 + 3);
    let mask = GrayImage::from_fn(w, h, |x, y| {
        let (u, v) = (x as i64 + u0 as i64 - 1, y as i64 + v0 as i64 - 1);
        let inside = u >= 0 && v >= 0 && u <= u1 as i64 && v <= v1 as i64;
        image::Luma([
            if inside && frame.instance[(v as u32 * width + u as u32) as usize] == value {
                255
            } else {
                0
            },
        ])
    });
    let mut pieces: Vec<Vec<[f64; 2]>> = find_contours::<i32>(&mask)
        .into_iter()
        .filter(|c| c.border_type == BorderType::Outer)
        .map(|c| {
            let points = if c.points.len() > 3 {
                approximate_polygon_dp(&c.points, 0.5, true)
            } else {
                c.points
            };
            points
                .iter()
                .map(|p: &Point<i32>| {
                    [
                        (p.x + u0 as i32 - 1) as f64 + 0.5,
                        (p.y + v0 as i32 - 1) as f64 + 0.5,
                    ]
                })
                .collect()
        })
        .collect();
    pieces.sort_by_key(|p| std::cmp::Reverse(p.len()));
    join_pieces(pieces)
}

fn nearest(a: &[[f64; 2]], b: &[[f64; 2]]) -> (usize, usize) {
    let mut best = (0, 0, f64::INFINITY);
    for (i, p) in a.iter().enumerate() {
        for (j, q) in b.iter().enumerate() {
            let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
            if d < best.2 {
                best = (i, j, d);
            }
        }
    }
    (best.0, best.1)
}

/// Chains the pieces (largest first, then each nearest to the last) and walks them as one ring:
/// around each piece from where it was entered, detouring into the next at its bridge point.
fn join_pieces(mut pieces: Vec<Vec<[f64; 2]>>) -> Vec<[f64; 2]> {
    if pieces.is_empty() {
        return Vec::new();
    }
    let mut chain = vec![pieces.remove(0)];
    while !pieces.is_empty() {
        let last = chain.last().expect("not empty");
        let k = (0..pieces.len())
            .min_by(|&a, &b| dist(last, &pieces[a]).total_cmp(&dist(last, &pieces[b])))
            .expect("not empty");
        chain.push(pieces.remove(k));
    }
    let mut out = Vec::new();
    walk(&chain, 0, 0, &mut out);
    out
}

fn dist(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let (i, j) = nearest(a, b);
    (a[i][0] - b[j][0]).hypot(a[i][1] - b[j][1])
}

fn walk(chain: &[Vec<[f64; 2]>], k: usize, entry: usize, out: &mut Vec<[f64; 2]>) {
    let piece = &chain[k];
    let bridge = chain.get(k + 1).map(|next| nearest(piece, next));
    for step in 0..piece.len() {
        let i = (entry + step) % piece.len();
        out.push(piece[i]);
        if let Some((exit, next_entry)) = bridge.filter(|b| b.0 == i) {
            walk(chain, k + 1, next_entry, out);
            out.push(piece[exit]);
        }
    }
    if k > 0 {
        // Close this piece where it was entered, so the way back is the bridge itself.
        out.push(piece[entry]);
    }
}

/// A dataset being written; several campaigns may add to it.
pub struct Dataset {
    root: PathBuf,
    options: DatasetOptions,
    images: BTreeMap<Split, u64>,
    labels: BTreeMap<LandmarkClass, u64>,
    sequences: Vec<String>,
}

/// What a dataset holds.
#[derive(Clone, Debug, Serialize)]
pub struct DatasetReport {
    pub root: PathBuf,
    pub images: BTreeMap<Split, u64>,
    pub labels: BTreeMap<LandmarkClass, u64>,
    pub sequences: Vec<String>,
}

fn write(path: PathBuf, bytes: &[u8]) -> Result<(), SimError> {
    write_atomic(&path, bytes)
        .map(|_| ())
        .map_err(|source| SimError::Write { path, source })
}

impl Dataset {
    pub fn create(root: &Path, options: DatasetOptions) -> Result<Dataset, SimError> {
        for kind in ["images", "labels"] {
            for split in [Split::Train, Split::Val, Split::Test] {
                let dir = root.join(kind).join(split.name());
                std::fs::create_dir_all(&dir)
                    .map_err(|source| SimError::Write { path: dir, source })?;
            }
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            options,
            images: BTreeMap::new(),
            labels: BTreeMap::new(),
            sequences: Vec::new(),
        })
    }

    /// The share of training images rendered as randomised variants.
    pub fn randomise(&self) -> f64 {
        self.options.randomise
    }

    /// Whether camera frame `index` becomes a training image.
    pub fn keeps(&self, index: u64) -> bool {
        index % self.options.every == 0
    }

    /// Starts the tracking ground truth of one campaign.
    pub fn sequence(&self, campaign: &str, width: u32, height: u32, fps: f64) -> Sequence {
        Sequence {
            campaign: campaign.to_string(),
            width,
            height,
            fps,
            frames: 0,
            gt: BTreeMap::new(),
        }
    }

    /// Adds camera frame `index` (from 0) of `sequence`: always to the tracking ground truth, and
    /// as a training image when it falls on the stride. `unoccluded` gives a landmark's
    /// unoccluded area in this frame.
    pub fn add(
        &mut self,
        sequence: &mut Sequence,
        index: u64,
        frame: &Frame,
        instances: &[Instance],
        unoccluded: impl Fn(u64) -> u32,
    ) -> Result<(), SimError> {
        let (visibility, labelled) = self.label(instances, unoccluded);
        sequence.add(index, instances, &visibility, &labelled);
        if !self.keeps(index) {
            return Ok(());
        }
        self.write_image(sequence, index, frame, instances, &labelled)
    }

    /// Adds camera frame `index` of `sequence` as a training image only: a randomised variant,
    /// which belongs to no tracking sequence (its camera jumps from one such frame to the next).
    pub fn add_variant(
        &mut self,
        sequence: &Sequence,
        index: u64,
        frame: &Frame,
        instances: &[Instance],
        unoccluded: impl Fn(u64) -> u32,
    ) -> Result<(), SimError> {
        let (_, labelled) = self.label(instances, unoccluded);
        self.write_image(sequence, index, frame, instances, &labelled)
    }

    /// Each instance's visibility and whether the label rule labels it.
    fn label(
        &self,
        instances: &[Instance],
        unoccluded: impl Fn(u64) -> u32,
    ) -> (Vec<f64>, Vec<bool>) {
        let visibility: Vec<f64> = instances
            .iter()
            .map(|i| (i.area as f64 / unoccluded(i.id).max(i.area) as f64).min(1.0))
            .collect();
        let labelled = instances
            .iter()
            .zip(&visibility)
            .map(|(i, &v)| self.options.label.labels(i.area, v))
            .collect();
        (visibility, labelled)
    }

    fn write_image(
        &mut self,
        sequence: &Sequence,
        index: u64,
        frame: &Frame,
        instances: &[Instance],
        labelled: &[bool],
    ) -> Result<(), SimError> {
        let split = Split::of_block(&sequence.campaign, index / self.options.block);
        let stem = format!("{}_{:06}", sequence.campaign, index);
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, self.options.jpeg_quality)
            .encode_image(&frame.color)
            .map_err(|e| SimError::Write {
                path: self.root.join(&stem),
                source: std::io::Error::other(e),
            })?;
        write(
            self.root
                .join("images")
                .join(split.name())
                .join(format!("{stem}.jpg")),
            &jpeg,
        )?;
        let (w, h) = (sequence.width as f64, sequence.height as f64);
        let mut label = String::new();
        for inst in instances
            .iter()
            .zip(labelled)
            .filter(|(_, &l)| l)
            .map(|(i, _)| i)
        {
            let outline = polygon(frame, sequence.width, inst);
            if outline.len() < 3 {
                continue;
            }
            let _ = write!(label, "{}", inst.class.id());
            for [x, y] in outline {
                let _ = write!(
                    label,
                    " {:.6} {:.6}",
                    (x / w).clamp(0.0, 1.0),
                    (y / h).clamp(0.0, 1.0)
                );
            }
            label.push('\n');
            *self.labels.entry(inst.class).or_default() += 1;
        }
        write(
            self.root
                .join("labels")
                .join(split.name())
                .join(format!("{stem}.txt")),
            label.as_bytes(),
        )?;
        *self.images.entry(split).or_default() += 1;
        Ok(())
    }

    /// Writes a campaign's tracking ground truth, with its map (`ground_truth/<campaign>_gt.geojson`).
    pub fn finish_sequence(&mut self, sequence: Sequence, map: &str) -> Result<(), SimError> {
        let dir = self.root.join("ground_truth");
        std::fs::create_dir_all(&dir).map_err(|source| SimError::Write {
            path: dir.clone(),
            source,
        })?;
        write(
            dir.join(format!("{}_gt.geojson", sequence.campaign)),
            map.as_bytes(),
        )?;
        for (class, rows) in &sequence.gt {
            let name = format!("{}_{}", sequence.campaign, class.name());
            let dir = self.root.join("mot").join(&name);
            let gt_dir = dir.join("gt");
            std::fs::create_dir_all(&gt_dir).map_err(|source| SimError::Write {
                path: gt_dir.clone(),
                source,
            })?;
            write(gt_dir.join("gt.txt"), rows.as_bytes())?;
            let info = format!(
                "[Sequence]\nname={name}\nimDir=img1\nframeRate={}\nseqLength={}\nimWidth={}\nimHeight={}\nimExt=.jpg\n",
                sequence.fps.round(),
                sequence.frames,
                sequence.width,
                sequence.height
            );
            write(dir.join("seqinfo.ini"), info.as_bytes())?;
            self.sequences.push(name);
        }
        Ok(())
    }

    /// Writes `data.yaml` and `mot/seqmap.txt`.
    pub fn finish(self) -> Result<DatasetReport, SimError> {
        // No `path:` key: ultralytics then takes the folder of data.yaml as the dataset root,
        // so the dataset can be moved.
        let yaml = "# vinept simulated vineyard campaigns: instance segmentation of trunks and poles\n\
                    train: images/train\nval: images/val\ntest: images/test\nnames:\n  0: trunk\n  1: pole\n";
        write(self.root.join("data.yaml"), yaml.as_bytes())?;
        let mut seqmap = String::from("name\n");
        let mut sequences = self.sequences.clone();
        sequences.sort();
        for s in &sequences {
            seqmap += s;
            seqmap.push('\n');
        }
        std::fs::create_dir_all(self.root.join("mot")).map_err(|source| SimError::Write {
            path: self.root.join("mot"),
            source,
        })?;
        write(self.root.join("mot").join("seqmap.txt"), seqmap.as_bytes())?;
        Ok(DatasetReport {
            root: self.root,
            images: self.images,
            labels: self.labels,
            sequences,
        })
    }
}

/// The MOTChallenge ground truth of one campaign, by class.
pub struct Sequence {
    campaign: String,
    width: u32,
    height: u32,
    fps: f64,
    frames: u64,
    gt: BTreeMap<LandmarkClass, String>,
}

impl Sequence {
    fn add(&mut self, index: u64, instances: &[Instance], visibility: &[f64], labelled: &[bool]) {
        self.frames = self.frames.max(index + 1);
        for ((inst, visibility), &labelled) in instances.iter().zip(visibility).zip(labelled) {
            let [u0, v0, u1, v1] = inst.bbox;
            let consider = u8::from(labelled);
            // frame, id, left, top, width, height, conf (1 = evaluate), class, visibility; MOT
            // boxes are 1-based.
            let row = format!(
                "{},{},{},{},{},{},{},1,{:.3}\n",
                index + 1,
                inst.id + 1,
                u0 + 1,
                v0 + 1,
                u1 - u0 + 1,
                v1 - v0 + 1,
                consider,
                visibility
            );
            self.gt.entry(inst.class).or_default().push_str(&row);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_with(width: u32, height: u32, paint: &[(u32, [u32; 4])]) -> Frame {
        let mut instance = vec![0u32; (width * height) as usize];
        for &(value, [u0, v0, u1, v1]) in paint {
            for v in v0..=v1 {
                for u in u0..=u1 {
                    instance[(v * width + u) as usize] = value;
                }
            }
        }
        let n = (width * height) as usize;
        Frame {
            color: image::RgbImage::new(width, height),
            depth: vec![1.0; n],
            instance,
            thin: vec![false; n],
        }
    }

    #[test]
    fn a_rectangle_becomes_its_four_corners_and_its_box() {
        // Landmark 4 (value 5) covers columns 10–14, rows 20–39.
        let f = frame_with(64, 48, &[(5, [10, 20, 14, 39])]);
        let insts = instances(&f, 64, &|id| (id == 4).then_some(LandmarkClass::Pole));
        assert_eq!(
            insts,
            vec![Instance {
                id: 4,
                class: LandmarkClass::Pole,
                area: 100,
                bbox: [10, 20, 14, 39]
            }]
        );
        let mut outline = polygon(&f, 64, &insts[0]);
        outline.sort_by(|a, b| a.partial_cmp(b).unwrap());
        // The outline runs through the centres of the corner pixels.
        assert_eq!(
            outline,
            vec![[10.5, 20.5], [10.5, 39.5], [14.5, 20.5], [14.5, 39.5]]
        );
    }

    #[test]
    fn pieces_of_one_landmark_make_one_ring_through_each_piece() {
        // A pole cut in two by a leaf: rows 5–14 and 20–29.
        let f = frame_with(32, 40, &[(1, [8, 5, 11, 14]), (1, [8, 20, 11, 29])]);
        let insts = instances(&f, 32, &|_| Some(LandmarkClass::Pole));
        assert_eq!(insts.len(), 1);
        assert_eq!(insts[0].area, 80);
        let ring = polygon(&f, 32, &insts[0]);
        // Four corners each, plus the bridge visited twice: 4 + 4 + 2.
        assert_eq!(ring.len(), 10, "{ring:?}");
        for corner in [[8.5, 5.5], [11.5, 14.5], [8.5, 20.5], [11.5, 29.5]] {
            assert!(ring.contains(&corner), "{corner:?} missing from {ring:?}");
        }
    }

    #[test]
    fn only_landmarks_large_and_unhidden_enough_are_labelled_the_rest_are_ignored_in_tracking() {
        // Landmark 0: 10 × 20 = 200 px of 200 (labelled); landmark 1: 5 × 10 = 50 px, too small;
        // landmark 2: 10 × 20 = 200 px of a 500 px silhouette (visibility 0.4), too hidden.
        let f = frame_with(
            64,
            48,
            &[
                (1, [0, 0, 9, 19]),
                (2, [20, 0, 24, 9]),
                (3, [40, 0, 49, 19]),
            ],
        );
        let insts = instances(&f, 64, &|_| Some(LandmarkClass::Trunk));
        let root = std::env::temp_dir().join(format!("vinept-label-rule-{}", std::process::id()));
        let mut dataset = Dataset::create(
            &root,
            DatasetOptions {
                every: 1,
                ..Default::default()
            },
        )
        .unwrap();
        let mut sequence = dataset.sequence("august", 64, 48, 30.0);
        dataset
            .add(&mut sequence, 0, &f, &insts, |id| {
                [200, 50, 500][id as usize]
            })
            .unwrap();
        dataset.finish_sequence(sequence, "{}").unwrap();
        let split = Split::of_block("august", 0).name();
        let label =
            std::fs::read_to_string(root.join("labels").join(split).join("august_000000.txt"))
                .unwrap();
        assert_eq!(label.lines().count(), 1, "{label}");
        assert!(label.starts_with("0 0.007812 0.010417 "), "{label}");
        let gt = std::fs::read_to_string(root.join("mot/august_trunk/gt/gt.txt")).unwrap();
        let consider: Vec<(&str, &str)> = gt
            .lines()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .map(|r| (r[6], r[8]))
            .collect();
        assert_eq!(
            consider,
            vec![("1", "1.000"), ("0", "1.000"), ("0", "0.400")]
        );
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn splits_are_blocks_eight_one_one() {
        let splits: Vec<Split> = (0..100).map(|b| Split::of_block("august", b)).collect();
        assert_eq!(splits.iter().filter(|s| **s == Split::Train).count(), 80);
        assert_eq!(splits.iter().filter(|s| **s == Split::Val).count(), 10);
        assert_eq!(splits.iter().filter(|s| **s == Split::Test).count(), 10);
    }
}
