//! Whole perception stage throughput at 640 × 480: frames per second of reading and decoding,
//! segmentation (letterbox, ONNX Runtime, masks), sparse-optical-flow motion compensation,
//! BoT-SORT and back-projection, run serially and pipelined, with the mean time of each part and
//! ONNX Runtime alone.
//!
//!     vinept simulate campaigns/august_short.toml --out /tmp/bench     # once (10 s, 301 frames)
//!     VINEPT_BENCH_CAMPAIGN=/tmp/bench/august_short.mcap cargo bench --bench perception
//!
//! VINEPT_BENCH_MODEL: the YOLOv8-seg export (default models/vinept-yolov8n-seg.onnx, else the
//! interim checkpoint ~/.cache/vinept/interim/epoch5.onnx when it exists); VINEPT_BENCH_FRAMES:
//! at most this many frames per run; VINEPT_BENCH_THREADS: the ONNX Runtime intra-op thread
//! counts to try, comma-separated (default "1,2"); VINEPT_BENCH_CONFIDENCE: θ_conf instead of
//! the configuration's (an under-trained model may find nothing at 0.8, leaving the tracker and
//! the projection idle); VINEPT_BENCH_SCHEDULES: "serial,pipelined" (default) or either alone.
//!
//! Besides wall-clock time the table gives the process's CPU time per frame (all threads,
//! /proc/self/stat) and the cores it kept busy on average: on a machine shared with other jobs,
//! the CPU times and the shares of the parts are steadier than the wall-clock rates.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use image::RgbImage;
use vinept::config::Config;
use vinept::io::stream::{sensor_events, SensorEvent};
use vinept::io::{assign_roles, Campaign, Role, Roles};
use vinept::perception::segmenter::{letterbox, Segmenter, SegmenterOptions};
use vinept::perception::stage::{
    FrameResult, PerceptionStage, PerceptionTally, Schedule, StageOptions,
};

fn env_path(name: &str) -> Option<PathBuf> {
    std::env::var_os(name)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
}

fn fail(message: String) -> ! {
    eprintln!("{message}");
    std::process::exit(2)
}

fn model() -> PathBuf {
    if let Some(m) = env_path("VINEPT_BENCH_MODEL") {
        return m;
    }
    let default = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/vinept-yolov8n-seg.onnx");
    if default.is_file() {
        return default;
    }
    if let Some(interim) = vinept::environment::cache_dir()
        .map(|c| c.join("interim/epoch5.onnx"))
        .filter(|p| p.is_file())
    {
        println!(
            "model: {} is not there yet; timing the interim export {}",
            default.display(),
            interim.display()
        );
        return interim;
    }
    fail(format!(
        "no model: {} does not exist; set VINEPT_BENCH_MODEL to a YOLOv8-seg ONNX export",
        default.display()
    ))
}

/// Colour, depth and camera info roles, as `vinept perceive` picks them.
fn roles(campaign: &Campaign) -> Roles {
    let roles = assign_roles(&campaign.topics(), &Config::default().topics.overrides())
        .unwrap_or_else(|e| fail(format!("roles: {e}")));
    roles
        .into_iter()
        .filter(|(r, _)| matches!(r, Role::Color | Role::Depth | Role::CameraInfo))
        .collect()
}

/// Feeds the campaign's events to `emit`, stopping after `limit` frames.
fn feed(
    path: &Path,
    roles: &Roles,
    limit: usize,
    emit: &mut dyn FnMut(SensorEvent) -> ControlFlow<()>,
) -> usize {
    let mut campaign = Campaign::open(path).unwrap();
    let mut frames = 0;
    sensor_events(
        &mut campaign,
        roles,
        &Config::default().input.stream(),
        |event| {
            if matches!(event, SensorEvent::Frame(_)) {
                if frames == limit {
                    return ControlFlow::Break(());
                }
                frames += 1;
            }
            emit(event)
        },
    )
    .unwrap();
    frames
}

/// CPU seconds of this process so far, all threads (utime + stime, in USER_HZ = 100 ticks).
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // The fields after the parenthesised command: state is the 3rd field, utime the 14th.
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map_or("", |(_, rest)| rest)
        .split_whitespace()
        .collect();
    let tick = |i: usize| {
        fields
            .get(i)
            .and_then(|f| f.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (tick(11) + tick(12)) / 100.0
}

struct Run {
    label: String,
    frames: usize,
    wall_s: f64,
    cpu_s: f64,
    tally: PerceptionTally,
    results: Vec<FrameResult>,
}

fn run_stage(
    path: &Path,
    roles: &Roles,
    limit: usize,
    model: &Path,
    library: &Path,
    schedule: Schedule,
    threads: usize,
) -> Run {
    let options = StageOptions {
        threads,
        ..Default::default()
    };
    let mut config = Config::default();
    if let Some(c) = std::env::var("VINEPT_BENCH_CONFIDENCE")
        .ok()
        .and_then(|c| c.parse().ok())
    {
        config.perception.confidence_threshold = c;
    }
    let mut stage = PerceptionStage::with_options(&config, model, library, options)
        .unwrap_or_else(|e| fail(e.to_string()));
    let mut results = Vec::new();
    let (start, cpu) = (Instant::now(), cpu_s());
    let frames = stage
        .run(
            schedule,
            |emit| feed(path, roles, limit, emit),
            |r| {
                results.push(r);
                ControlFlow::Continue(())
            },
        )
        .unwrap();
    let (wall_s, cpu_s) = (start.elapsed().as_secs_f64(), cpu_s() - cpu);
    let label = format!(
        "{} ort×{threads}",
        if schedule == Schedule::Serial {
            "serial"
        } else {
            "pipelined"
        }
    );
    Run {
        label,
        frames,
        wall_s,
        cpu_s,
        tally: stage.into_tally(),
        results,
    }
}

/// Mean ms of `f` over `n` calls after two unmeasured ones.
fn mean_ms(n: usize, mut f: impl FnMut(usize)) -> f64 {
    f(0);
    f(1);
    let t = Instant::now();
    for i in 0..n {
        f(i);
    }
    t.elapsed().as_secs_f64() * 1e3 / n as f64
}

/// ONNX Runtime alone on letterboxed frames, with its own session and the inputs prepared
/// beforehand. ONNX Runtime allows one environment per process, so this runs in a child process
/// (this bench again, with VINEPT_BENCH_ORT_ALONE set to the thread count), printing the mean ms.
fn onnxruntime_ms(threads: usize) -> f64 {
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .env("VINEPT_BENCH_ORT_ALONE", threads.to_string())
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .last()
        .unwrap_or("")
        .trim()
        .parse()
        .unwrap_or_else(|_| {
            fail(format!(
                "onnxruntime alone: {}",
                String::from_utf8_lossy(&out.stderr)
            ))
        })
}

fn onnxruntime_alone(model: &Path, library: &Path, threads: usize, images: &[RgbImage]) -> f64 {
    let env = ort::init_from(library)
        .unwrap()
        .with_name("bench")
        .build()
        .unwrap();
    let mut session = ort::session::Session::builder(&env)
        .unwrap()
        .with_intra_threads(threads)
        .unwrap()
        .commit_from_file(model)
        .unwrap();
    let name = session.inputs()[0].name().to_string();
    let shape: Vec<usize> = session.inputs()[0]
        .dtype()
        .tensor_shape()
        .unwrap()
        .iter()
        .map(|&d| d as usize)
        .collect();
    let inputs: Vec<Vec<f32>> = images
        .iter()
        .map(|im| letterbox(im, shape[3] as u32, shape[2] as u32).0)
        .collect();
    mean_ms(inputs.len(), |i| {
        let tensor = ort::value::Tensor::from_array((
            [1usize, 3, shape[2], shape[3]],
            inputs[i % inputs.len()].clone(),
        ))
        .unwrap();
        std::hint::black_box(session.run(ort::inputs![name.as_str() => tensor]).unwrap());
    })
}

fn first_images(path: &Path, roles: &Roles, n: usize) -> Vec<RgbImage> {
    let mut images = Vec::new();
    feed(path, roles, n, &mut |e| {
        if let SensorEvent::Frame(f) = e {
            images.push(f.color.image);
        }
        ControlFlow::Continue(())
    });
    images
}

fn main() {
    let path = env_path("VINEPT_BENCH_CAMPAIGN").unwrap_or_else(|| {
        fail("set VINEPT_BENCH_CAMPAIGN to a 640 × 480 RGB-D campaign, e.g. after `cargo run --release -- simulate campaigns/august_short.toml --out /tmp/bench`: VINEPT_BENCH_CAMPAIGN=/tmp/bench/august_short.mcap".into())
    });
    if !path.exists() {
        fail(format!("VINEPT_BENCH_CAMPAIGN={}: no such file; simulate one with `cargo run --release -- simulate campaigns/august_short.toml --out /tmp/bench`", path.display()));
    }
    let model = model();
    let library = vinept::environment::onnxruntime_library().unwrap_or_else(|| {
        fail("libonnxruntime.so not found: run scripts/setup or set ORT_DYLIB_PATH".into())
    });
    let limit: usize = std::env::var("VINEPT_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(usize::MAX);
    let threads: Vec<usize> = std::env::var("VINEPT_BENCH_THREADS")
        .unwrap_or("1,2".into())
        .split(',')
        .filter_map(|t| t.trim().parse().ok())
        .collect();
    let roles = roles(&Campaign::open(&path).unwrap());
    // Segmentation and ONNX Runtime alone, on the first frames held in memory.
    let images = first_images(&path, &roles, 20);
    if let Some(n) = std::env::var("VINEPT_BENCH_ORT_ALONE")
        .ok()
        .and_then(|n| n.parse().ok())
    {
        println!("{}", onnxruntime_alone(&model, &library, n, &images));
        return;
    }
    println!(
        "campaign {} ({} cores), model {}",
        path.display(),
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        model.display()
    );
    // Reading and decoding alone.
    let t = Instant::now();
    let frames = feed(&path, &roles, limit, &mut |_| ControlFlow::Continue(()));
    let decode_ms = t.elapsed().as_secs_f64() * 1e3 / frames as f64;
    let probe = Segmenter::load(&model, &library, SegmenterOptions::default())
        .unwrap_or_else(|e| fail(e.to_string()));
    let (ih, iw) = probe.input_size();
    drop(probe);
    let letterbox_ms = mean_ms(images.len(), |i| {
        drop(std::hint::black_box(letterbox(
            &images[i % images.len()],
            iw,
            ih,
        )))
    });
    println!(
        "{} × {} frames into a {iw} × {ih} input; {frames} frames per run\n",
        images[0].width(),
        images[0].height()
    );
    println!("{:<28} {:>9}", "alone (mean of 20 frames)", "ms/frame");
    println!("{:<28} {decode_ms:>9.1}", "read + decode");
    println!("{:<28} {letterbox_ms:>9.1}", "letterbox");
    for &n in &threads {
        println!(
            "{:<28} {:>9.1}",
            format!("onnxruntime ×{n}"),
            onnxruntime_ms(n)
        );
        let mut segmenter = Segmenter::load(
            &model,
            &library,
            SegmenterOptions {
                threads: n,
                ..Default::default()
            },
        )
        .unwrap();
        println!(
            "{:<28} {:>9.1}",
            format!("segment() ×{n}"),
            mean_ms(images.len(), |i| drop(
                segmenter.segment(&images[i % images.len()]).unwrap()
            ))
        );
    }

    let schedules = std::env::var("VINEPT_BENCH_SCHEDULES").unwrap_or("serial,pipelined".into());
    let mut runs = Vec::new();
    for &n in &threads {
        for (name, schedule) in [
            ("serial", Schedule::Serial),
            ("pipelined", Schedule::Pipelined),
        ] {
            if schedules.split(',').any(|s| s.trim() == name) {
                runs.push(run_stage(
                    &path, &roles, limit, &model, &library, schedule, n,
                ));
            }
        }
    }
    println!("\nwhole stage: wall-clock frames/s, and per part the mean busy ms/frame (pipelined: on their own threads, overlapping)");
    println!(
        "{:<18} {:>7} {:>7} {:>8} {:>7} {:>6} {:>8} {:>7} {:>7} {:>8} {:>10}",
        "run",
        "frames",
        "fps",
        "wall ms",
        "cpu ms",
        "cores",
        "segment",
        "motion",
        "track",
        "project",
        "identical"
    );
    let reference = &runs[0].results;
    for r in &runs {
        let t = &r.tally.time_s;
        let per = |s: f64| s * 1e3 / r.frames as f64;
        println!(
            "{:<18} {:>7} {:>7.1} {:>8.1} {:>7.1} {:>6.2} {:>8.1} {:>7.1} {:>7.2} {:>8.2} {:>10}",
            r.label,
            r.frames,
            r.frames as f64 / r.wall_s,
            per(r.wall_s),
            per(r.cpu_s),
            r.cpu_s / r.wall_s,
            per(t.segmentation),
            per(t.motion),
            per(t.tracking),
            per(t.projection),
            if r.results == *reference { "yes" } else { "NO" }
        );
    }
    if let Some(serial) = runs.iter().find(|r| r.label.starts_with("serial")) {
        let t = &serial.tally.time_s;
        let wall = serial.wall_s;
        let rest = wall - t.segmentation - t.motion - t.tracking - t.projection;
        let share = |s: f64| 100.0 * s / wall;
        println!(
            "\nshares of the serial wall time ({}): segmentation {:.0} %, motion {:.0} %, tracking {:.1} %, projection {:.1} %, reading + decoding and the rest {:.0} %",
            serial.label,
            share(t.segmentation),
            share(t.motion),
            share(t.tracking),
            share(t.projection),
            share(rest)
        );
    }
    let t = &runs[0].tally;
    println!(
        "θ_conf {}: {} detections, {} tracked, {} observations in {} frames",
        std::env::var("VINEPT_BENCH_CONFIDENCE").unwrap_or("of the configuration".into()),
        t.detections,
        t.tracked,
        t.observations,
        t.frames_processed
    );
}
