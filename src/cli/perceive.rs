//! `vinept perceive`: the perception stage alone.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use vinept::config::Config;
use vinept::io::stream::FrameFilter;
use vinept::perception::stage::{FrameResult, PerceptionStage};
use vinept::pipeline::{camera_topics, run_perception};

use super::args::{campaign_name, RecordingArgs, TopicArgs};
use super::progress::frame_bar;

/// Run the perception stage over a campaign: per RGB-D frame the trunks and poles the model
/// segments, tracked with BoT-SORT, each with a 3-D reference point in the camera frame.
/// Writes DIR/observations.csv and DIR/perception_report.json.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub(crate) recording: RecordingArgs,
    /// Also write annotated frames (masks in their track's colour, boxes, class, track id,
    /// confidence) as DIR/frame_NNNNNN.png.
    #[arg(long, value_name = "DIR")]
    annotate: Option<PathBuf>,
    /// With --annotate: every N-th frame.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..), requires = "annotate")]
    annotate_every: u64,
    #[command(flatten)]
    topics: TopicArgs,
}

/// Draws one frame's detections and tracks and writes it as DIR/frame_NNNNNN.png.
fn annotated_frame(dir: &Path, result: &FrameResult) -> Result<()> {
    use vinept::output::annotate::{annotate, Annotation};
    let mut tracks = vec![None; result.segmented.len()];
    for (detection, id) in result
        .observations
        .iter()
        .map(|o| (o.detection, o.track_id))
        .chain(result.dropped.iter().map(|d| (d.detection, d.track_id)))
    {
        tracks[detection] = Some(id);
    }
    let items: Vec<Annotation> = result
        .segmented
        .iter()
        .zip(tracks)
        .map(|(d, track_id)| Annotation {
            mask: &d.mask,
            bbox: d.bbox,
            class: d.class,
            confidence: d.confidence,
            track_id,
        })
        .collect();
    let image = annotate(&result.input.color.image, &items);
    let path = dir.join(format!("frame_{:06}.png", result.frame));
    vinept::files::write_png(&path, &image).with_context(|| format!("writing {}", path.display()))
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let path = args.recording.campaign.as_path();
    let perception = args.recording.model.resolve()?;
    let camera = camera_topics(config, path, &args.topics.overrides(config))?;
    let out = args
        .recording
        .out
        .unwrap_or_else(|| PathBuf::from("out").join(campaign_name(path)));
    let stage = PerceptionStage::new(config, &perception.model, &perception.library)?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    if let Some(dir) = &args.annotate {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }

    let bar = frame_bar("perceive", camera.frames);
    let mut failure = None;
    let mut observations = Vec::new();
    let tally = run_perception(config, path, &camera, FrameFilter::All, stage, |result| {
        observations.extend(result.observations.iter().cloned());
        bar.inc(1);
        match &args.annotate {
            Some(dir) if result.frame % args.annotate_every == 0 => {
                match annotated_frame(dir, &result) {
                    Ok(()) => ControlFlow::Continue(()),
                    Err(e) => {
                        failure = Some(e);
                        ControlFlow::Break(())
                    }
                }
            }
            _ => ControlFlow::Continue(()),
        }
    })?;
    bar.finish_and_clear();
    if let Some(e) = failure {
        return Err(e);
    }
    if let Some(why) = tally.no_frames() {
        bail!("{}: {why}", path.display());
    }
    for w in tally.problems().iter().chain(&tally.warnings) {
        eprintln!("vinept: warning: {w}");
    }
    let report = serde_json::json!({
        "vinept_version": env!("CARGO_PKG_VERSION"),
        "campaign": path.display().to_string(),
        "model": perception.model.display().to_string(),
        "topics": camera.roles.iter().map(|(r, t)| (r.key().to_string(), serde_json::Value::from(t.clone()))).collect::<serde_json::Map<_, _>>(),
        "tally": tally,
    });
    let (csv_path, report_path) = (
        out.join("observations.csv"),
        out.join("perception_report.json"),
    );
    let csv = vinept::perception::observations::to_csv(&observations);
    vinept::files::write_atomic(&csv_path, csv.as_bytes())
        .with_context(|| format!("writing {}", csv_path.display()))?;
    vinept::files::write_atomic(
        &report_path,
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )
    .with_context(|| format!("writing {}", report_path.display()))?;
    let skipped: u64 = tally.frames_skipped.values().sum();
    println!(
        "{}: {} frames ({} skipped), {} detections, {} tracked, {} observations, {} dropped (too few depth points)",
        path.display(),
        tally.frames_processed,
        skipped,
        tally.detections,
        tally.tracked,
        tally.observations,
        tally.dropped_too_few_points
    );
    println!("  wrote {}", csv_path.display());
    println!("  wrote {}", report_path.display());
    Ok(())
}
