//! `vinept detect`: the segmenter on photographs.

use std::path::PathBuf;

use anyhow::{bail, Result};
use vinept::config::Config;
use vinept::detect::DetectOptions;
use vinept::perception::segmenter::{Segmenter, SegmenterOptions};

use super::args::ModelArgs;
use super::progress::PhaseBar;

/// Run the segmenter on photographs (JPEG, PNG, any size; folders take the images directly
/// in them): writes DIR/detections.json (COCO results, for `vinept eval coco` against your
/// own labels), DIR/images.json (the COCO images they refer to) and, with --annotate, each
/// image with its masks, classes and scores drawn (DIR/annotated/).
#[derive(clap::Args)]
pub struct Args {
    /// Images, or folders of them.
    #[arg(required = true, value_name = "IMAGE|DIR")]
    inputs: Vec<PathBuf>,
    #[command(flatten)]
    pub(crate) model: ModelArgs,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "out/detect")]
    out: PathBuf,
    /// Also write each image with its detections drawn, as DIR/annotated/<name>.png.
    #[arg(long)]
    annotate: bool,
    /// Lowest confidence kept (default: the configuration's θ_conf, what a map is made
    /// from); for AP against your labels use a low one, as ultralytics' val does (0.001).
    #[arg(long)]
    confidence: Option<f32>,
    /// Number the images as this COCO file does (matched by file name; sizes checked), so
    /// that `vinept eval coco DIR/detections.json --gt FILE` scores them.
    #[arg(long, value_name = "COCO")]
    images: Option<PathBuf>,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let p = &config.perception;
    let confidence = args.confidence.unwrap_or(p.confidence_threshold as f32);
    if !(confidence.is_finite() && (0.0..=1.0).contains(&confidence)) {
        bail!("--confidence {confidence}: must lie in [0, 1]");
    }
    let perception = args.model.resolve()?;
    let mut segmenter = Segmenter::load(
        &perception.model,
        &perception.library,
        SegmenterOptions {
            confidence,
            iou: p.iou_threshold as f32,
            allowed_classes: p.allowed_classes.clone(),
            execution_provider: p.execution_provider,
            ..Default::default()
        },
    )?;
    let options = DetectOptions {
        out: args.out,
        annotate: args.annotate,
        images: args.images,
        limits: config.input.stream().limits,
    };
    let phases = PhaseBar::new(6);
    let report = vinept::detect::detect(&mut segmenter, &args.inputs, &options, |done, total| {
        phases.show("detect", done as u64, total as u64)
    })?;
    phases.bar.finish_and_clear();
    let counts: Vec<String> = report
        .detections
        .iter()
        .map(|(class, n)| format!("{n} {class}"))
        .collect();
    println!(
        "{} images: {} at confidence ≥ {confidence}",
        report.images,
        counts.join(", ")
    );
    for path in &report.written {
        if path.extension().is_some_and(|e| e == "json") {
            println!("  wrote {}", path.display());
        }
    }
    if options.annotate {
        println!(
            "  wrote {} annotated images into {}",
            report.images,
            options.out.join("annotated").display()
        );
    }
    Ok(())
}
