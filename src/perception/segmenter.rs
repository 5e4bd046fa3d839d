//! Instance segmentation with an ultralytics YOLOv8-seg / YOLO11-seg ONNX export through ONNX
//! Runtime (`ort`, loaded at run time from the library `scripts/setup` fetches).
//!
//! The steps follow ultralytics' own predictor so that the same model gives the same detections:
//! letterbox to the model's input (bilinear resize as cv2's INTER_LINEAR, grey 114 padding),
//! scores above θ_conf for an allowed class, per-class non-maximum suppression at θ_IoU, then per
//! kept box the mask logits (coefficients · prototypes) upsampled bilinearly to the input size,
//! > 0 inside the box, and the mask mapped back through the letterbox to the image (bilinear,
//! > 0.5).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use image::RgbImage;
use ort::ep;
use ort::session::builder::SessionBuilder;
use ort::session::Session;
use ort::value::Tensor;

use super::{Detection, Mask, PerceptionError};
use crate::config::ExecutionProvider;
use crate::landmarks::LandmarkClass;

/// What a segmenter keeps.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmenterOptions {
    /// θ_conf.
    pub confidence: f32,
    /// θ_IoU.
    pub iou: f32,
    /// Model class names to keep; each must be "trunk" or "pole" (compared case-insensitively).
    pub allowed_classes: Vec<String>,
    pub max_detections: usize,
    /// Inference threads (0: ONNX Runtime's choice).
    pub threads: usize,
    pub execution_provider: ExecutionProvider,
}

impl Default for SegmenterOptions {
    fn default() -> Self {
        SegmenterOptions {
            confidence: 0.8,
            iou: 0.7,
            allowed_classes: vec!["trunk".into(), "pole".into()],
            max_detections: 300,
            threads: 0,
            execution_provider: ExecutionProvider::Cpu,
        }
    }
}

/// How the letterbox placed the image in the model's input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Letterbox {
    pub gain: f64,
    /// Left and top padding, pixels of the input.
    pub pad: (u32, u32),
    /// The resized image's size inside the input.
    pub size: (u32, u32),
}

impl Letterbox {
    /// ultralytics' LetterBox (no scale-up limit, centred, exact input size).
    pub fn fit(width: u32, height: u32, input_w: u32, input_h: u32) -> Letterbox {
        let gain = (input_h as f64 / height as f64).min(input_w as f64 / width as f64);
        let size = (
            ((width as f64 * gain).round() as u32).max(1),
            ((height as f64 * gain).round() as u32).max(1),
        );
        let (dw, dh) = (
            (input_w - size.0) as f64 / 2.0,
            (input_h - size.1) as f64 / 2.0,
        );
        Letterbox {
            gain,
            pad: ((dw - 0.1).round() as u32, (dh - 0.1).round() as u32),
            size,
        }
    }
}

/// Bilinear sample positions of cv2/torch (half-pixel centres, align_corners = false): for each
/// destination index, the two source indices and the weight of the second.
fn bilinear_taps(dst: usize, src: usize) -> Vec<(usize, usize, f32)> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|d| {
            let x = ((d as f64 + 0.5) * scale - 0.5).max(0.0);
            let i = (x.floor() as usize).min(src - 1);
            let j = (i + 1).min(src - 1);
            (i, j, (x - i as f64) as f32)
        })
        .collect()
}

/// cv2.resize's INTER_LINEAR taps for 8-bit images: per destination index the two source
/// indices and their 11-bit fixed-point weights, computed in f32 and rounded as OpenCV does.
fn cv2_resize_taps(dst: usize, src: usize) -> Vec<(usize, usize, i32, i32)> {
    let scale = 1.0 / (dst as f64 / src as f64);
    (0..dst)
        .map(|d| {
            let x = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let i = x.floor();
            let (i, f) = if i < 0.0 {
                (0, 0.0)
            } else if i as usize >= src - 1 {
                (src - 1, 0.0)
            } else {
                (i as usize, x - i)
            };
            let w0 = ((1.0 - f) * 2048.0).round_ties_even() as i32;
            (i, (i + 1).min(src - 1), w0, 2048 - w0)
        })
        .collect()
}

/// The model input: the letterboxed image as planar RGB in [0, 1], `input_h × input_w`. The
/// resize is cv2's 8-bit INTER_LINEAR bit for bit (horizontal sums of 11-bit weights, then the
/// vertical pass rounded as its SSE2/NEON kernel rounds), so that the model sees the very pixels
/// it sees under ultralytics: exact when shrinking, as camera images into the model's input are;
/// when enlarging, OpenCV 5.1 differs from it by one grey level on ≈ 0.1 % of the pixels.
pub fn letterbox(image: &RgbImage, input_w: u32, input_h: u32) -> (Vec<f32>, Letterbox) {
    let (w, h) = image.dimensions();
    let lb = Letterbox::fit(w, h, input_w, input_h);
    let plane = (input_w * input_h) as usize;
    let mut data = vec![114.0 / 255.0; 3 * plane];
    let (xs, ys) = (
        cv2_resize_taps(lb.size.0 as usize, w as usize),
        cv2_resize_taps(lb.size.1 as usize, h as usize),
    );
    let raw = image.as_raw();
    // The horizontal pass of every source row, as i32 sums scaled by 2048.
    let rows: Vec<Vec<i32>> = (0..h as usize)
        .map(|y| {
            let row = &raw[y * w as usize * 3..(y + 1) * w as usize * 3];
            xs.iter()
                .flat_map(|&(x0, x1, a0, a1)| {
                    (0..3).map(move |c| {
                        i32::from(row[x0 * 3 + c]) * a0 + i32::from(row[x1 * 3 + c]) * a1
                    })
                })
                .collect()
        })
        .collect();
    for (dy, &(y0, y1, b0, b1)) in ys.iter().enumerate() {
        let (top, bottom) = (&rows[y0], &rows[y1]);
        for dx in 0..xs.len() {
            let at = (dy + lb.pad.1 as usize) * input_w as usize + dx + lb.pad.0 as usize;
            for c in 0..3 {
                let (s0, s1) = (top[dx * 3 + c], bottom[dx * 3 + c]);
                let v = (((b0 * (s0 >> 4)) >> 16) + ((b1 * (s1 >> 4)) >> 16) + 2) >> 2;
                data[c * plane + at] = v.clamp(0, 255) as f32 / 255.0;
            }
        }
    }
    (data, lb)
}

/// A box before suppression: xyxy in input pixels, its score, class index and mask coefficients.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub bbox: [f32; 4],
    pub score: f32,
    pub class: usize,
    pub coefficients: Vec<f32>,
}

/// Reads `output0` ([1, 4 + nc + nm, N], channel-major) into the candidates above `confidence`
/// whose best class is kept.
pub fn candidates(
    output: &[f32],
    anchors: usize,
    classes: usize,
    keep: &[bool],
    confidence: f32,
) -> Vec<Candidate> {
    let channels = output.len() / anchors;
    let nm = channels - 4 - classes;
    let at = |c: usize, a: usize| output[c * anchors + a];
    let mut out = Vec::new();
    for a in 0..anchors {
        let (class, score) = (0..classes)
            .map(|c| (c, at(4 + c, a)))
            .fold((0, f32::MIN), |best, x| if x.1 > best.1 { x } else { best });
        if score <= confidence || !keep[class] {
            continue;
        }
        let (cx, cy, w, h) = (at(0, a), at(1, a), at(2, a), at(3, a));
        let bbox = [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0];
        out.push(Candidate {
            bbox,
            score,
            class,
            coefficients: (0..nm).map(|k| at(4 + classes + k, a)).collect(),
        });
    }
    out
}

fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Greedy non-maximum suppression within each class, highest score first (ties by index, as
/// a stable sort gives), at most `max` kept.
pub fn non_maximum_suppression(
    mut candidates: Vec<Candidate>,
    threshold: f32,
    max: usize,
) -> Vec<Candidate> {
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<Candidate> = Vec::new();
    for c in candidates {
        if kept.len() >= max {
            break;
        }
        if kept
            .iter()
            .all(|k| k.class != c.class || iou(&k.bbox, &c.bbox) <= threshold)
        {
            kept.push(c);
        }
    }
    kept
}

/// The mask of one kept box in image pixels: logits from the prototypes (`[nm, mh, mw]`),
/// upsampled bilinearly to the input, > 0 inside the box (input pixels), then mapped back through
/// the letterbox (bilinear, > 0.5) — only over the box, since nothing outside it can be set.
/// `None` when the mask is empty at the input's resolution, where ultralytics drops the box; a
/// mask can still come out empty in the image, for a box under a pixel wide there.
pub fn instance_mask(
    c: &Candidate,
    protos: &[f32],
    proto_hw: (usize, usize),
    input_hw: (u32, u32),
    lb: &Letterbox,
    image_wh: (u32, u32),
) -> Option<Mask> {
    let (mh, mw) = proto_hw;
    let (ih, iw) = (input_hw.0 as usize, input_hw.1 as usize);
    // The box in input pixels, as crop_mask tests columns r ≥ x1 and r < x2.
    let cols =
        (c.bbox[0].max(0.0).ceil() as usize).min(iw)..(c.bbox[2].max(0.0).ceil() as usize).min(iw);
    let rows =
        (c.bbox[1].max(0.0).ceil() as usize).min(ih)..(c.bbox[3].max(0.0).ceil() as usize).min(ih);
    let logits: Vec<f32> = (0..mh * mw)
        .map(|i| {
            c.coefficients
                .iter()
                .enumerate()
                .map(|(k, w)| w * protos[k * mh * mw + i])
                .sum()
        })
        .collect();
    let (xs, ys) = (bilinear_taps(iw, mw), bilinear_taps(ih, mh));
    let l = |xx: usize, yy: usize| logits[yy * mw + xx];
    let crop: Vec<f32> = rows
        .clone()
        .flat_map(|y| cols.clone().map(move |x| (x, y)))
        .map(|(x, y)| {
            let ((x0, x1, fx), (y0, y1, fy)) = (xs[x], ys[y]);
            let v = (l(x0, y0) * (1.0 - fx) + l(x1, y0) * fx) * (1.0 - fy)
                + (l(x0, y1) * (1.0 - fx) + l(x1, y1) * fx) * fy;
            f32::from(u8::from(v > 0.0))
        })
        .collect();
    if !crop.iter().any(|&v| v > 0.0) {
        return None;
    }
    let inside = |x: usize, y: usize| {
        if cols.contains(&x) && rows.contains(&y) {
            crop[(y - rows.start) * cols.len() + x - cols.start]
        } else {
            0.0
        }
    };
    // Back to the image: the unpadded region of the input, resized to the image's size.
    let (w, h) = image_wh;
    let (tx, ty) = (
        bilinear_taps(w as usize, lb.size.0 as usize),
        bilinear_taps(h as usize, lb.size.1 as usize),
    );
    let to_image = |v: f32, pad: u32| ((v - pad as f32) / lb.gain as f32).floor() as i64;
    let u0 = (to_image(c.bbox[0], lb.pad.0) - 1).clamp(0, w as i64 - 1) as u32;
    let v0 = (to_image(c.bbox[1], lb.pad.1) - 1).clamp(0, h as i64 - 1) as u32;
    let u1 = (to_image(c.bbox[2], lb.pad.0) + 2).clamp(0, w as i64 - 1) as u32;
    let v1 = (to_image(c.bbox[3], lb.pad.1) + 2).clamp(0, h as i64 - 1) as u32;
    let (mw_out, mh_out) = (u1 - u0 + 1, v1 - v0 + 1);
    let mut data = vec![false; (mw_out * mh_out) as usize];
    for v in v0..=v1 {
        let (y0, y1, fy) = ty[v as usize];
        for u in u0..=u1 {
            let (x0, x1, fx) = tx[u as usize];
            let s = |x: usize, y: usize| inside(x + lb.pad.0 as usize, y + lb.pad.1 as usize);
            let value = (s(x0, y0) * (1.0 - fx) + s(x1, y0) * fx) * (1.0 - fy)
                + (s(x0, y1) * (1.0 - fx) + s(x1, y1) * fx) * fy;
            data[((v - v0) * mw_out + (u - u0)) as usize] = value > 0.5;
        }
    }
    Some(Mask {
        x0: u0,
        y0: v0,
        width: mw_out,
        height: mh_out,
        data,
    })
}

/// ultralytics writes `names` as a Python dict literal, e.g. `{0: 'trunk', 1: 'pole'}`.
pub fn parse_names(text: &str) -> Option<Vec<String>> {
    let inner = text.trim().strip_prefix('{')?.strip_suffix('}')?;
    let mut names: Vec<(usize, String)> = Vec::new();
    for entry in inner.split(',').filter(|e| !e.trim().is_empty()) {
        let (k, v) = entry.split_once(':')?;
        let v = v.trim().trim_matches(|c| c == '\'' || c == '"');
        names.push((k.trim().parse().ok()?, v.to_string()));
    }
    names.sort();
    names
        .iter()
        .enumerate()
        .all(|(i, (k, _))| i == *k)
        .then(|| names.into_iter().map(|(_, v)| v).collect())
}

/// ONNX Runtime, loaded once per process from `library`.
fn environment(library: &Path) -> Result<&'static ort::environment::Environment, PerceptionError> {
    static ENV: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let builder = ort::init_from(library).map_err(|e| e.to_string())?;
        builder
            .with_name("vinept")
            .build()
            .map_err(|e| e.to_string())
    })
    .as_ref()
    .map_err(|message| PerceptionError::Runtime {
        library: library.to_path_buf(),
        message: message.clone(),
    })
}

/// Whether the onnxruntime at `library` has each execution provider vinept can ask for.
pub fn execution_providers(
    library: &Path,
) -> Result<Vec<(ExecutionProvider, bool)>, PerceptionError> {
    environment(library)?;
    let known = |r: ort::Result<bool>| {
        r.map_err(|e| PerceptionError::Runtime {
            library: library.to_path_buf(),
            message: e.to_string(),
        })
    };
    Ok(vec![
        (
            ExecutionProvider::Cpu,
            known(<ep::CPU as ep::ExecutionProvider>::is_available())?,
        ),
        (
            ExecutionProvider::Cuda,
            known(<ep::CUDA as ep::ExecutionProvider>::is_available())?,
        ),
        (
            ExecutionProvider::TensorRt,
            known(<ep::TensorRT as ep::ExecutionProvider>::is_available())?,
        ),
    ])
}

/// `builder` running on `provider`: an error, not a silent fall-back to the CPU, when the
/// library at `library` lacks it or it fails to start (no GPU, no CUDA or TensorRT libraries).
fn with_execution_provider(
    builder: SessionBuilder,
    provider: ExecutionProvider,
    library: &Path,
) -> Result<SessionBuilder, PerceptionError> {
    fn register<E: ep::ExecutionProvider>(
        builder: SessionBuilder,
        provider: E,
        dispatch: fn(E) -> ep::ExecutionProviderDispatch,
        library: &Path,
    ) -> Result<SessionBuilder, PerceptionError> {
        let unavailable = |message: String| PerceptionError::ExecutionProvider {
            provider: E::NAME,
            library: library.to_path_buf(),
            message,
        };
        if !E::is_available().map_err(|e| unavailable(e.to_string()))? {
            return Err(unavailable("not in this onnxruntime build (for CUDA, set ORT_DYLIB_PATH to the libonnxruntime.so of the onnxruntime-gpu wheel; or --execution-provider cpu)".into()));
        }
        builder
            .with_execution_providers([dispatch(provider).error_on_failure()])
            .map_err(|e| unavailable(e.to_string()))
    }
    match provider {
        ExecutionProvider::Cpu => Ok(builder),
        ExecutionProvider::Cuda => register(builder, ep::CUDA::default(), |e| e.build(), library),
        ExecutionProvider::TensorRt => {
            register(builder, ep::TensorRT::default(), |e| e.build(), library)
        }
    }
}

/// A loaded segmentation model.
pub struct Segmenter {
    model: PathBuf,
    session: Session,
    input: String,
    /// Model input height and width.
    input_hw: (u32, u32),
    /// The model's class names and, for each, the landmark class it is kept as.
    pub names: Vec<String>,
    classes: Vec<Option<LandmarkClass>>,
    options: SegmenterOptions,
}

impl Segmenter {
    /// Loads an ultralytics segmentation export, reading its class names and input size from the
    /// model metadata; `library` is libonnxruntime.so.
    pub fn load(
        model: &Path,
        library: &Path,
        options: SegmenterOptions,
    ) -> Result<Segmenter, PerceptionError> {
        let env = environment(library)?;
        let bad = |message: String| PerceptionError::Model {
            model: model.to_path_buf(),
            message,
        };
        if !model.is_file() {
            return Err(bad("no such file".into()));
        }
        let mut builder = Session::builder(env).map_err(|e| bad(e.to_string()))?;
        if options.threads > 0 {
            builder = builder
                .with_intra_threads(options.threads)
                .map_err(|e| bad(e.to_string()))?;
        }
        builder = with_execution_provider(builder, options.execution_provider, library)?;
        let session = builder
            .commit_from_file(model)
            .map_err(|e| bad(format!("not a model ONNX Runtime can load: {e}")))?;
        let metadata = session.metadata().map_err(|e| bad(e.to_string()))?;
        let task = metadata.custom("task");
        if task.as_deref().is_some_and(|t| t != "segment") {
            return Err(bad(format!(
                "a {:?} model, not an instance segmentation one",
                task.unwrap_or_default()
            )));
        }
        let names = metadata
            .custom("names")
            .and_then(|n| parse_names(&n))
            .ok_or_else(|| {
                bad("no class names in the metadata (is it an ultralytics export?)".into())
            })?;
        drop(metadata);
        if session.inputs().len() != 1 || session.outputs().len() != 2 {
            return Err(bad(format!("{} inputs and {} outputs; a YOLO-seg export has one image input and two outputs (boxes, prototypes)", session.inputs().len(), session.outputs().len())));
        }
        let input = session.inputs()[0].name().to_string();
        let shape: Vec<i64> = session.inputs()[0]
            .dtype()
            .tensor_shape()
            .map(|s| s.to_vec())
            .unwrap_or_default();
        let input_hw = match shape[..] {
            [1, 3, h, w] if h > 0 && w > 0 => (h as u32, w as u32),
            _ => {
                return Err(bad(format!(
                    "input shape {shape:?}; expected [1, 3, H, W] with a fixed size"
                )))
            }
        };
        let allowed: Vec<String> = options
            .allowed_classes
            .iter()
            .map(|c| c.to_lowercase())
            .collect();
        let classes: Vec<Option<LandmarkClass>> = names
            .iter()
            .map(|n| {
                let n = n.to_lowercase();
                allowed.contains(&n).then(|| match n.as_str() {
                    "trunk" => Some(LandmarkClass::Trunk),
                    "pole" => Some(LandmarkClass::Pole),
                    _ => None,
                })
            })
            .map(|c| c.flatten())
            .collect();
        if let Some(a) = allowed
            .iter()
            .find(|a| !names.iter().any(|n| n.to_lowercase() == **a))
        {
            return Err(bad(format!(
                "allowed class {a:?} is not one of the model's classes {names:?}"
            )));
        }
        if let Some(n) = names
            .iter()
            .zip(&classes)
            .find(|(n, c)| c.is_none() && allowed.contains(&n.to_lowercase()))
        {
            return Err(bad(format!(
                "allowed class {:?} is neither trunk nor pole",
                n.0
            )));
        }
        Ok(Segmenter {
            model: model.to_path_buf(),
            session,
            input,
            input_hw,
            names,
            classes,
            options,
        })
    }

    pub fn input_size(&self) -> (u32, u32) {
        self.input_hw
    }

    /// Detections in `image`, best first.
    pub fn segment(&mut self, image: &RgbImage) -> Result<Vec<Detection>, PerceptionError> {
        let (ih, iw) = self.input_hw;
        let (data, lb) = letterbox(image, iw, ih);
        let failed = |message: String| PerceptionError::Model {
            model: self.model.clone(),
            message,
        };
        let tensor = Tensor::from_array(([1usize, 3, ih as usize, iw as usize], data))
            .map_err(|e| failed(e.to_string()))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input.as_str() => tensor])
            .map_err(|e| failed(format!("inference failed: {e}")))?;
        let (boxes_shape, boxes) = outputs[0]
            .try_extract_tensor::<f32>()
            .map_err(|e| failed(e.to_string()))?;
        let (protos_shape, protos) = outputs[1]
            .try_extract_tensor::<f32>()
            .map_err(|e| failed(e.to_string()))?;
        let nc = self.names.len();
        let (channels, anchors) = match boxes_shape[..] {
            [1, c, n] if c as usize > 4 + nc => (c as usize, n as usize),
            _ => {
                return Err(failed(format!(
                    "output0 shape {:?}; expected [1, 4 + {nc} + masks, N]",
                    &boxes_shape[..]
                )))
            }
        };
        let proto_hw = match protos_shape[..] {
            [1, m, h, w] if m as usize == channels - 4 - nc => (h as usize, w as usize),
            _ => {
                return Err(failed(format!(
                    "output1 shape {:?}; expected [1, {}, H/4, W/4]",
                    &protos_shape[..],
                    channels - 4 - nc
                )))
            }
        };
        let keep: Vec<bool> = self.classes.iter().map(Option::is_some).collect();
        let found = candidates(boxes, anchors, nc, &keep, self.options.confidence);
        let kept = non_maximum_suppression(found, self.options.iou, self.options.max_detections);
        let (w, h) = image.dimensions();
        let mut detections = Vec::with_capacity(kept.len());
        for c in &kept {
            // As ultralytics, a box without any mask pixel in the input is no detection.
            let Some(mask) = instance_mask(c, protos, proto_hw, self.input_hw, &lb, (w, h)) else {
                continue;
            };
            let to_image = |v: f32, pad: u32, max: u32| {
                ((v - pad as f32) / lb.gain as f32).clamp(0.0, max as f32)
            };
            let bbox = [
                to_image(c.bbox[0], lb.pad.0, w),
                to_image(c.bbox[1], lb.pad.1, h),
                to_image(c.bbox[2], lb.pad.0, w),
                to_image(c.bbox[3], lb.pad.1, h),
            ];
            detections.push(Detection {
                class: self.classes[c.class].expect("kept classes are landmarks"),
                class_index: c.class,
                confidence: c.score,
                bbox,
                mask,
            });
        }
        Ok(detections)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_letterbox_of_a_camera_frame_is_what_ultralytics_computes() {
        // 640 × 480 into 480 wide, 384 high: gain 0.75, 480 × 360, 12 px bars top and bottom.
        assert_eq!(
            Letterbox::fit(640, 480, 480, 384),
            Letterbox {
                gain: 0.75,
                pad: (0, 12),
                size: (480, 360)
            }
        );
        // Odd padding: 640 × 480 into 640 × 640 leaves 80 px above and below.
        assert_eq!(
            Letterbox::fit(640, 480, 640, 640),
            Letterbox {
                gain: 1.0,
                pad: (0, 80),
                size: (640, 480)
            }
        );
        // Scaling up, as predict allows: 320 × 240 into 640 × 640.
        assert_eq!(Letterbox::fit(320, 240, 640, 640).size, (640, 480));
    }

    #[test]
    fn resizing_takes_half_pixel_centres_like_cv2() {
        // Halving a 4-pixel row: destination 0 samples source 0.5, i.e. the mean of pixels 0 and 1.
        assert_eq!(bilinear_taps(2, 4), vec![(0, 1, 0.5), (2, 3, 0.5)]);
        assert_eq!(
            cv2_resize_taps(2, 4),
            vec![(0, 1, 1024, 1024), (2, 3, 1024, 1024)]
        );
        // Doubling: destination 0 sits at −0.25, clamped to source 0; destination 1 at 0.25.
        assert_eq!(bilinear_taps(4, 2)[0], (0, 1, 0.0));
        assert_eq!(bilinear_taps(4, 2)[1], (0, 1, 0.25));
        assert_eq!(
            cv2_resize_taps(4, 2),
            vec![
                (0, 1, 2048, 0),
                (0, 1, 1536, 512),
                (0, 1, 512, 1536),
                (1, 1, 2048, 0)
            ]
        );
        // 640 → 480: source 1/6 past pixel 0, weight round(5/6 · 2048) = 1707.
        assert_eq!(cv2_resize_taps(480, 640)[0], (0, 1, 1707, 341));
        let img = RgbImage::from_fn(4, 2, |x, _| image::Rgb([x as u8 * 10, 0, 255]));
        let (data, lb) = letterbox(&img, 2, 2);
        assert_eq!(
            lb,
            Letterbox {
                gain: 0.5,
                pad: (0, 0),
                size: (2, 1)
            }
        );
        // The 2 × 1 image sits at pad top = round(0.5 − 0.1) = 0: row 0 is the image, row 1 grey.
        // Pixel 0: row sums 0·1024 + 10·1024 = 10240; ((1024 · (10240 >> 4)) >> 16) = 10 for
        // each of the two rows, (10 + 10 + 2) >> 2 = 5.
        assert_eq!(data[0], 5.0 / 255.0);
        assert_eq!(data[1], 25.0 / 255.0);
        assert_eq!(data[2], 114.0 / 255.0);
    }

    #[test]
    fn suppression_keeps_the_best_of_overlapping_boxes_of_one_class_only() {
        let c = |x: f32, score: f32, class: usize| Candidate {
            bbox: [x, 0.0, x + 10.0, 10.0],
            score,
            class,
            coefficients: vec![],
        };
        // IoU of boxes shifted by 2: 80 / 120 = 0.667; by 1: 90 / 110 = 0.818.
        let kept = non_maximum_suppression(
            vec![
                c(0.0, 0.9, 0),
                c(1.0, 0.95, 0),
                c(2.0, 0.85, 0),
                c(1.0, 0.8, 1),
            ],
            0.7,
            300,
        );
        let summary: Vec<(f32, usize)> = kept.iter().map(|k| (k.bbox[0], k.class)).collect();
        // 0.95 at x=1 wins; x=0 (IoU 0.818) goes, x=2 (IoU 0.818) goes; the other class stays.
        assert_eq!(summary, vec![(1.0, 0), (1.0, 1)]);
        assert_eq!(
            non_maximum_suppression(vec![c(0.0, 0.9, 0), c(2.0, 0.85, 0)], 0.7, 300).len(),
            2,
            "IoU 0.667 < 0.7 keeps both"
        );
        assert_eq!(
            non_maximum_suppression(vec![c(0.0, 0.9, 0), c(30.0, 0.85, 0)], 0.7, 1).len(),
            1,
            "max_det"
        );
    }

    #[test]
    fn candidates_are_read_channel_major_and_filtered() {
        // Two anchors, two classes, one mask coefficient: channels cx, cy, w, h, s0, s1, m0.
        let output = [
            10.0, 50.0, 20.0, 60.0, 4.0, 8.0, 6.0, 8.0, 0.9, 0.1, 0.05, 0.95, 0.3, -0.3,
        ];
        let all = candidates(&output, 2, 2, &[true, true], 0.5);
        assert_eq!(all.len(), 2);
        assert_eq!(
            all[0],
            Candidate {
                bbox: [8.0, 17.0, 12.0, 23.0],
                score: 0.9,
                class: 0,
                coefficients: vec![0.3]
            }
        );
        assert_eq!((all[1].class, all[1].score), (1, 0.95));
        assert_eq!(
            candidates(&output, 2, 2, &[true, false], 0.5).len(),
            1,
            "class 1 not allowed"
        );
        assert_eq!(
            candidates(&output, 2, 2, &[true, true], 0.92).len(),
            1,
            "θ_conf"
        );
    }

    #[test]
    fn a_box_mask_maps_back_through_the_letterbox() {
        // Prototypes 1 × 4 × 4 all +1 with coefficient 1: the mask is the box, cropped. Input
        // 16 × 16 (protos at 1/4), image 32 × 16: gain 0.5, 16 × 8 placed 4 rows down.
        let lb = Letterbox::fit(32, 16, 16, 16);
        assert_eq!(
            lb,
            Letterbox {
                gain: 0.5,
                pad: (0, 4),
                size: (16, 8)
            }
        );
        let c = Candidate {
            bbox: [4.0, 6.0, 8.0, 10.0],
            score: 0.9,
            class: 0,
            coefficients: vec![1.0],
        };
        let mask = instance_mask(&c, &[1.0; 16], (4, 4), (16, 16), &lb, (32, 16)).expect("a mask");
        // Input columns 4..8 and rows 6..10 are image columns 8..16 and rows 4..12.
        let set: Vec<(u32, u32)> = (0..mask.height)
            .flat_map(|y| (0..mask.width).map(move |x| (x, y)))
            .filter(|&(x, y)| mask.data[(y * mask.width + x) as usize])
            .map(|(x, y)| (x + mask.x0, y + mask.y0))
            .collect();
        let (us, vs): (Vec<u32>, Vec<u32>) = set.iter().cloned().unzip();
        assert_eq!(
            (*us.iter().min().unwrap(), *us.iter().max().unwrap()),
            (8, 15),
            "{set:?}"
        );
        assert_eq!(
            (*vs.iter().min().unwrap(), *vs.iter().max().unwrap()),
            (4, 11)
        );
        assert_eq!(set.len(), 64);
        // Negative logits everywhere: no mask, no detection.
        assert_eq!(
            instance_mask(&c, &[-1.0; 16], (4, 4), (16, 16), &lb, (32, 16)),
            None
        );
        // An 8 × 4 image enlarged twice into the input, and a box whose mask is the one input
        // column 5: image column u samples input 2u + 0.5, so columns 4 and 5 at 0.5 each
        // (u = 2), never over 0.5. Kept, with an empty mask in the image, as ultralytics keeps it.
        let lb = Letterbox::fit(8, 4, 16, 16);
        assert_eq!((lb.gain, lb.pad), (2.0, (0, 4)));
        let thin = Candidate {
            bbox: [4.5, 6.0, 5.4, 10.0],
            ..c
        };
        let mask = instance_mask(&thin, &[1.0; 16], (4, 4), (16, 16), &lb, (8, 4)).expect("kept");
        assert_eq!(mask.pixels().count(), 0);
    }

    #[test]
    fn class_names_come_from_the_python_dict_literal() {
        assert_eq!(
            parse_names("{0: 'trunk', 1: 'pole'}"),
            Some(vec!["trunk".to_string(), "pole".to_string()])
        );
        assert_eq!(
            parse_names("{1: 'pole', 0: \"trunk\"}"),
            Some(vec!["trunk".to_string(), "pole".to_string()])
        );
        assert_eq!(parse_names("{0: 'a', 2: 'b'}"), None, "a gap in the ids");
        assert_eq!(parse_names("[trunk, pole]"), None);
    }
}
