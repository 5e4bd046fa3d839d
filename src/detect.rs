//! `vinept detect`: the segmenter on loose photographs (JPEG, PNG, any size), as a camera frame
//! would meet it. The detections go to COCO results (`detections.json`), numbered as the images
//! of a COCO file the user labelled (matched by file name) or, without one, as `images.json`
//! lists them, so that `vinept eval coco` scores them against the user's own labels; with
//! `annotate`, each image is written again with its masks, classes and scores drawn.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::eval::perception::detection::ScoredRegion;
use crate::eval::perception::formats::{
    read_coco_ground_truth, write_coco_ground_truth, write_coco_results, CocoImage, CocoResults,
};
use crate::eval::EvalError;
use crate::landmarks::LandmarkClass;
use crate::perception::segmenter::Segmenter;
use crate::perception::PerceptionError;

#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error("writing {path}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Perception(#[from] PerceptionError),
    #[error(transparent)]
    Eval(#[from] EvalError),
}

#[derive(Clone, Debug)]
pub struct DetectOptions {
    pub out: PathBuf,
    /// Also write OUT/annotated/<image stem>.png.
    pub annotate: bool,
    /// A COCO file whose image ids the results take (matched by file name).
    pub images: Option<PathBuf>,
    /// Larger images are refused from their header, before they are decoded.
    pub limits: crate::io::sensors::ImageLimits,
}

/// What a run found.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct DetectReport {
    pub images: usize,
    /// Detections per class name.
    pub detections: BTreeMap<&'static str, usize>,
    /// Every file written.
    pub written: Vec<PathBuf>,
}

const EXTENSIONS: [&str; 3] = ["jpg", "jpeg", "png"];

/// The images to run on: the files given, and the JPEG and PNG files directly inside the
/// folders given, each folder's sorted by name.
pub fn image_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, DetectError> {
    let mut files = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let entries = std::fs::read_dir(input).map_err(|e| DetectError::Input {
                path: input.clone(),
                message: e.to_string(),
            })?;
            let mut found: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.is_file()
                        && p.extension()
                            .and_then(|e| e.to_str())
                            .is_some_and(|e| EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
                })
                .collect();
            if found.is_empty() {
                return Err(DetectError::Input {
                    path: input.clone(),
                    message: "no JPEG or PNG file in this folder".into(),
                });
            }
            found.sort();
            files.extend(found);
        } else if input.is_file() {
            files.push(input.clone());
        } else {
            return Err(DetectError::Input {
                path: input.clone(),
                message: "no such file or folder".into(),
            });
        }
    }
    Ok(files)
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Each file's COCO image: from `labelled` by file name (its last path component), sizes
/// checked; or numbered from 1 in order. Two inputs of one name are refused either way: their
/// results could not be told apart.
fn coco_images(
    files: &[PathBuf],
    sizes: &[(u32, u32)],
    labelled: Option<(&Path, &[CocoImage])>,
) -> Result<Vec<CocoImage>, DetectError> {
    let mut seen = BTreeMap::new();
    for f in files {
        if let Some(other) = seen.insert(file_name(f), f) {
            return Err(DetectError::Input {
                path: f.clone(),
                message: format!(
                    "has the same file name as {}; COCO files tell images apart by name",
                    other.display()
                ),
            });
        }
    }
    files
        .iter()
        .zip(sizes)
        .enumerate()
        .map(|(i, (f, &(width, height)))| {
            let name = file_name(f);
            let Some((coco, images)) = labelled else {
                return Ok(CocoImage {
                    id: i as u64 + 1,
                    file_name: name,
                    width,
                    height,
                    ground_truth: Vec::new(),
                });
            };
            let image = images
                .iter()
                .find(|im| {
                    Path::new(&im.file_name)
                        .file_name()
                        .is_some_and(|n| n.to_string_lossy() == name)
                })
                .ok_or_else(|| DetectError::Input {
                    path: f.clone(),
                    message: format!("not among the images of {}", coco.display()),
                })?;
            if (image.width, image.height) != (width, height) {
                return Err(DetectError::Input {
                    path: f.clone(),
                    message: format!(
                        "{width} × {height}, but {} says {} × {}",
                        coco.display(),
                        image.width,
                        image.height
                    ),
                });
            }
            Ok(CocoImage {
                ground_truth: Vec::new(),
                ..image.clone()
            })
        })
        .collect()
}

/// Runs `segmenter` on every image of `inputs` (see [`image_files`]) and writes the results
/// into `options.out`; `progress(done, total)` after each image.
pub fn detect(
    segmenter: &mut Segmenter,
    inputs: &[PathBuf],
    options: &DetectOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<DetectReport, DetectError> {
    let files = image_files(inputs)?;
    let labelled = options
        .images
        .as_deref()
        .map(read_coco_ground_truth)
        .transpose()?;
    // Decoded once each for its size before any inference, so that a bad file or name fails
    // the run before the work.
    let mut sizes = Vec::with_capacity(files.len());
    for f in &files {
        let reader = image::ImageReader::open(f)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| DetectError::Input {
                path: f.clone(),
                message: e.to_string(),
            })?;
        let (width, height) = reader.into_dimensions().map_err(|e| DetectError::Input {
            path: f.clone(),
            message: format!("not an image vinept can read: {e}"),
        })?;
        options
            .limits
            .check(width.into(), height.into())
            .map_err(|e| DetectError::Input {
                path: f.clone(),
                message: e.to_string(),
            })?;
        sizes.push((width, height));
    }
    let images = coco_images(
        &files,
        &sizes,
        options.images.as_deref().zip(labelled.as_deref()),
    )?;
    std::fs::create_dir_all(&options.out).map_err(|source| DetectError::Write {
        path: options.out.clone(),
        source,
    })?;
    let annotated = options.out.join("annotated");
    if options.annotate {
        std::fs::create_dir_all(&annotated).map_err(|source| DetectError::Write {
            path: annotated.clone(),
            source,
        })?;
    }
    let mut report = DetectReport {
        images: files.len(),
        ..Default::default()
    };
    let mut results = CocoResults::new();
    for (i, (f, image)) in files.iter().zip(&images).enumerate() {
        let rgb = image::ImageReader::open(f)
            .and_then(|r| r.with_guessed_format())
            .map_err(|e| e.to_string())
            .and_then(|mut r| {
                r.limits(crate::io::sensors::ImageLimits::decoder_limits(
                    image.width,
                    image.height,
                ));
                r.decode().map_err(|e| e.to_string())
            })
            .map_err(|message| DetectError::Input {
                path: f.clone(),
                message,
            })?
            .to_rgb8();
        let detections = segmenter.segment(&rgb)?;
        for d in &detections {
            *report.detections.entry(d.class.name()).or_default() += 1;
        }
        if options.annotate {
            let path = annotated.join(Path::new(&image.file_name).with_extension("png"));
            write_annotated(&path, &rgb, &detections)?;
            report.written.push(path);
        }
        results.insert(
            image.id,
            detections.iter().map(ScoredRegion::from).collect(),
        );
        progress(i + 1, files.len());
    }
    if labelled.is_none() {
        let path = options.out.join("images.json");
        write_coco_ground_truth(&path, &images)?;
        report.written.push(path);
    }
    let path = options.out.join("detections.json");
    write_coco_results(&path, &images, &results)?;
    report.written.push(path);
    for class in [LandmarkClass::Trunk, LandmarkClass::Pole] {
        report.detections.entry(class.name()).or_default();
    }
    Ok(report)
}

fn write_annotated(
    path: &Path,
    image: &image::RgbImage,
    detections: &[crate::perception::Detection],
) -> Result<(), DetectError> {
    use crate::output::annotate::{annotate, Annotation};
    // Numbered by rank (best first), each in its own colour.
    let items: Vec<Annotation> = detections
        .iter()
        .enumerate()
        .map(|(i, d)| Annotation {
            mask: &d.mask,
            bbox: d.bbox,
            class: d.class,
            confidence: d.confidence,
            track_id: Some(i as u64),
        })
        .collect();
    crate::files::write_png(path, &annotate(image, &items)).map_err(|source| DetectError::Write {
        path: path.into(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_take_the_ids_of_the_labelled_file_by_name_or_are_numbered() {
        let files = [PathBuf::from("a/one.jpg"), PathBuf::from("b/two.png")];
        let sizes = [(640, 480), (320, 240)];
        let numbered = coco_images(&files, &sizes, None).unwrap();
        assert_eq!(
            numbered
                .iter()
                .map(|i| (i.id, i.file_name.as_str(), i.width))
                .collect::<Vec<_>>(),
            [(1, "one.jpg", 640), (2, "two.png", 320)]
        );
        let labelled = [
            CocoImage {
                id: 17,
                file_name: "images/two.png".into(),
                width: 320,
                height: 240,
                ground_truth: vec![],
            },
            CocoImage {
                id: 5,
                file_name: "one.jpg".into(),
                width: 640,
                height: 480,
                ground_truth: vec![],
            },
        ];
        let coco = Path::new("labels.json");
        let ids: Vec<u64> = coco_images(&files, &sizes, Some((coco, &labelled)))
            .unwrap()
            .iter()
            .map(|i| i.id)
            .collect();
        assert_eq!(ids, [5, 17]);
        let err = coco_images(&files, &[(640, 480), (320, 200)], Some((coco, &labelled)))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("320 × 200, but labels.json says 320 × 240"),
            "{err}"
        );
        let err = coco_images(
            &[PathBuf::from("c/three.jpg")],
            &[(1, 1)],
            Some((coco, &labelled)),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("not among the images of labels.json"), "{err}");
        let err = coco_images(
            &[PathBuf::from("a/x.jpg"), PathBuf::from("b/x.jpg")],
            &[(1, 1), (1, 1)],
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("same file name as a/x.jpg"), "{err}");
    }
}
