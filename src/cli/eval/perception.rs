//! `vinept eval perception`: the front-end against per-pixel ground truth (Table II).

use std::collections::{BTreeMap, BTreeSet};
use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use vinept::config::Config;
use vinept::eval::perception::detection::ScoredRegion;
use vinept::eval::perception::table::{
    truth_regions, FrameOutput, PerceptionEvaluation, TrackerInput, TrackerInputDetection,
    TruthRegion,
};
use vinept::io::ros::{Message, MessageKind};
use vinept::io::stream::FrameFilter;
use vinept::io::Campaign;
use vinept::perception::stage::{PerceptionStage, StageOptions};
use vinept::pipeline::{camera_topics, run_perception};

use crate::cli::args::{campaign_name, ModelArgs, TopicArgs};
use crate::cli::progress::frame_bar;

/// The perception front-end against per-pixel ground truth (the paper's Table II): per class
/// and campaign Box and Mask mAP50 (as pycocotools) and HOTA, AssA, DetA (as TrackEval).
/// Campaigns are simulated ones, or any with an instance-image topic (16UC1, landmark id + 1
/// per pixel) and a GeoJSON giving each id's class. Writes DIR/table.md, DIR/table.json and
/// DIR/metrics.json.
#[derive(clap::Args)]
pub struct Args {
    /// Campaigns (.mcap, .bag, rosbag2 directories), e.g. one per season.
    #[arg(required = true)]
    campaigns: Vec<PathBuf>,
    #[command(flatten)]
    pub(crate) model: ModelArgs,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "out/eval_perception")]
    out: PathBuf,
    /// The ground-truth instance-image topic.
    #[arg(long, value_name = "TOPIC", default_value = "/vinept/gt/instances")]
    gt_topic: String,
    /// Ground-truth classes by landmark id (default: <campaign>_gt.geojson beside each campaign).
    #[arg(long, value_name = "GEOJSON")]
    gt: Vec<PathBuf>,
    /// Lowest confidence kept for mAP (the tracker still gets θ_conf and above), as
    /// ultralytics' val.
    #[arg(long, default_value_t = 0.001)]
    confidence: f32,
    /// Ground truth smaller than this many visible pixels is left out (the dataset export's
    /// labelling threshold; a recording has no silhouettes, so its visibility rule is not
    /// applied here).
    #[arg(long, value_name = "PX", default_value_t = vinept::sim::export::LabelRule::default().min_area as usize)]
    min_area: usize,
    /// mAP over every N-th frame (neighbouring frames of a 30 Hz camera are near duplicates);
    /// HOTA always over every frame.
    #[arg(long, value_name = "N", default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..))]
    every: u64,
    /// Also write the inputs of the metrics as COCO and MOTChallenge files under DIR/export,
    /// for scripts/check_perception_metrics.py --check.
    #[arg(long)]
    export: bool,
    #[command(flatten)]
    topics: TopicArgs,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    if !args.gt.is_empty() && args.gt.len() != args.campaigns.len() {
        bail!("--gt given {} times for {} campaigns: give it once per campaign, in their order, or not at all", args.gt.len(), args.campaigns.len());
    }
    let perception = args.model.resolve()?;
    let overrides = args.topics.overrides(config);
    let mut evaluation = PerceptionEvaluation::new(args.every, args.export);
    let mut reports = Vec::new();
    for (k, path) in args.campaigns.iter().enumerate() {
        let name = campaign_name(path);
        let gt_map = args
            .gt
            .get(k)
            .cloned()
            .unwrap_or_else(|| path.with_file_name(format!("{name}_gt.geojson")));
        let classes: BTreeMap<u64, vinept::landmarks::LandmarkClass> =
            vinept::landmarks::read_geojson(&gt_map, &config.ground_truth)
                .with_context(|| format!("the ground truth of {} (pass --gt)", path.display()))?
                .into_iter()
                .map(|p| (p.id, p.class))
                .collect();
        let camera = camera_topics(config, path, &overrides)?;
        let mut campaign = Campaign::open_with(path, &config.input.read_limits())?;
        let Some(topic) = campaign
            .topics()
            .into_iter()
            .find(|t| t.channel.topic == args.gt_topic)
        else {
            bail!(
                "{}: no ground-truth topic {} (choose it with --gt-topic)",
                path.display(),
                args.gt_topic
            );
        };
        let dialect = topic.channel.encoding.dialect().with_context(|| {
            format!(
                "{}: {} is not CDR or ROS1-encoded",
                path.display(),
                args.gt_topic
            )
        })?;

        // Pass 1: the ground truth, kept as regions (a few kB a frame) by stamp.
        let mut truth: BTreeMap<u64, Vec<TruthRegion>> = BTreeMap::new();
        let (mut size, mut problem) = (None, None);
        campaign.read(Some(&BTreeSet::from([args.gt_topic.clone()])), |m| {
            let decoded = MessageKind::Image
                .decode(m.data, dialect)
                .map_err(|e| e.to_string())
                .and_then(|msg| match msg {
                    Message::Image(image) => vinept::io::sensors::instances_from_image(
                        &image,
                        &config.input.stream().limits,
                    )
                    .map_err(|e| e.to_string()),
                    _ => Err("not an image".into()),
                });
            match decoded {
                Ok(image) => {
                    size = Some((image.width, image.height));
                    truth.insert(
                        image.stamp,
                        truth_regions(
                            &image.ids,
                            image.width,
                            |id| classes.get(&id).copied(),
                            args.min_area,
                        ),
                    );
                    ControlFlow::Continue(())
                }
                Err(e) => {
                    problem = Some(format!(
                        "{}: {} at log time {}: {e}",
                        path.display(),
                        args.gt_topic,
                        m.log_time
                    ));
                    ControlFlow::Break(())
                }
            }
        })?;
        if let Some(problem) = problem {
            bail!(problem);
        }
        let Some((width, height)) = size else {
            bail!("{}: {} has no messages", path.display(), args.gt_topic)
        };

        // Pass 2: the front-end, frame by frame against the ground truth of the same stamp.
        let options = StageOptions {
            evaluation_confidence: Some(args.confidence),
            ..Default::default()
        };
        let stage =
            PerceptionStage::with_options(config, &perception.model, &perception.library, options)?;
        evaluation.begin_sequence(&name, width, height);
        let bar = frame_bar("evaluate", camera.frames);
        let (mut evaluated, mut without_truth, mut failure) = (0u64, 0u64, None);
        let tally = run_perception(config, path, &camera, FrameFilter::All, stage, |result| {
            bar.inc(1);
            let Some(gt) = truth.get(&result.stamp) else {
                without_truth += 1;
                return ControlFlow::Continue(());
            };
            let detections = result.segmented.iter().map(ScoredRegion::from).collect();
            let tracked: BTreeMap<usize, u64> = result
                .observations
                .iter()
                .map(|o| (o.detection, o.track_id))
                .chain(result.dropped.iter().map(|d| (d.detection, d.track_id)))
                .collect();
            let tracks = tracked
                .iter()
                .map(|(&d, &id)| {
                    (
                        id,
                        result.segmented[d].class,
                        result.segmented[d].bbox.map(f64::from),
                    )
                })
                .collect();
            let handed = result.segmented[..result.detections].iter().enumerate();
            let tracker_input = TrackerInput {
                detections: handed
                    .map(|(i, d)| TrackerInputDetection {
                        bbox: d.bbox,
                        score: d.confidence,
                        class_index: d.class_index,
                        class: d.class,
                        track_id: tracked.get(&i).copied(),
                    })
                    .collect(),
                warp: result.warp,
            };
            match evaluation.add_frame(
                gt,
                &FrameOutput {
                    detections,
                    tracks,
                    tracker_input,
                },
            ) {
                Ok(()) => evaluated += 1,
                Err(e) => {
                    failure = Some(e);
                    return ControlFlow::Break(());
                }
            }
            ControlFlow::Continue(())
        })?;
        bar.finish_and_clear();
        if let Some(e) = failure {
            return Err(e).with_context(|| path.display().to_string());
        }
        evaluation.set_tracker_settings(serde_json::json!({"options": config.tracking, "frame_rate": tally.tracker_frame_rate, "frames_without_ground_truth": without_truth}));
        eprintln!("{}: {evaluated} frames evaluated, {without_truth} without ground truth, {} ground-truth images", path.display(), truth.len());
        reports.push(serde_json::json!({"campaign": path.display().to_string(), "ground_truth": gt_map.display().to_string(), "frames_evaluated": evaluated, "frames_without_ground_truth": without_truth, "tally": tally}));
    }

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let table = evaluation.markdown();
    let summary = serde_json::json!({
        "model": perception.model.display().to_string(),
        "evaluation_confidence": args.confidence,
        "min_area": args.min_area,
        "detection_every": args.every,
        "rows": evaluation.table(),
        "campaigns": reports,
    });
    for (file, bytes) in [
        ("table.md", table.clone().into_bytes()),
        ("table.json", serde_json::to_vec_pretty(&summary)?),
        (
            "metrics.json",
            serde_json::to_vec_pretty(&evaluation.metrics_json())?,
        ),
    ] {
        let path = args.out.join(file);
        vinept::files::write_atomic(&path, &bytes)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.export {
        evaluation.export(&args.out.join("export"))?;
    }
    print!("{table}");
    println!(
        "  wrote {}/table.md, table.json, metrics.json{}",
        args.out.display(),
        if args.export { " and export/" } else { "" }
    );
    Ok(())
}
