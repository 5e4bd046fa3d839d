//! Streaming read throughput on a ≥ 1 GB MCAP of RGB-D images, and the memory it takes.
//!
//!     cargo bench --bench read_throughput            # writes the MCAP once under target/
//!     VINEPT_BENCH_MCAP=/path/to/big.mcap cargo bench --bench read_throughput
//!
//! Two passes: raw (reader + CDR decode, images borrowed) and full (decode to RGB and metres,
//! colour/depth pairing). Memory: the peak anonymous RSS (heap), read from /proc, must not grow
//! with the file; file-backed RSS is the mapped recording itself, page cache the kernel reclaims.

use std::collections::BTreeMap;
use std::fs;
use std::io::BufWriter;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use vinept::io::ros::MessageKind;
use vinept::io::{assign_roles, stream, Campaign};

const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;
const PAIRS: u64 = 700; // 700 × (921 600 + 614 400) bytes ≈ 1.07 GB

/// The CDR bytes of a sensor_msgs/Image (little-endian); written here, the reader is vinept's.
fn image_cdr(stamp_ns: u64, encoding: &str, step: u32, data: &[u8]) -> Vec<u8> {
    let mut b = vec![0, 1, 0, 0];
    let align = |b: &mut Vec<u8>, n: usize| {
        while (b.len() - 4) % n != 0 {
            b.push(0);
        }
    };
    let string = |b: &mut Vec<u8>, s: &str| {
        align(b, 4);
        b.extend((s.len() as u32 + 1).to_le_bytes());
        b.extend(s.as_bytes());
        b.push(0);
    };
    b.extend(((stamp_ns / 1_000_000_000) as i32).to_le_bytes());
    b.extend(((stamp_ns % 1_000_000_000) as u32).to_le_bytes());
    string(&mut b, "camera_color_optical_frame");
    align(&mut b, 4);
    b.extend(HEIGHT.to_le_bytes());
    b.extend(WIDTH.to_le_bytes());
    string(&mut b, encoding);
    b.push(0);
    align(&mut b, 4);
    b.extend(step.to_le_bytes());
    b.extend((data.len() as u32).to_le_bytes());
    b.extend(data);
    b
}

fn write_mcap(path: &Path) {
    let file = BufWriter::new(fs::File::create(path).unwrap());
    let mut writer = mcap::WriteOptions::new()
        .compression(None)
        .chunk_size(Some(8 << 20))
        .create(file)
        .unwrap();
    let schema = writer
        .add_schema("sensor_msgs/msg/Image", "ros2msg", b"")
        .unwrap();
    let color_ch = writer
        .add_channel(schema, "/camera/color/image_raw", "cdr", &BTreeMap::new())
        .unwrap();
    let depth_ch = writer
        .add_channel(
            schema,
            "/camera/aligned_depth_to_color/image_raw",
            "cdr",
            &BTreeMap::new(),
        )
        .unwrap();
    let color: Vec<u8> = (0..WIDTH * HEIGHT * 3).map(|i| (i % 251) as u8).collect();
    let depth: Vec<u8> = (0..WIDTH * HEIGHT)
        .flat_map(|i| ((1000 + i % 3000) as u16).to_le_bytes())
        .collect();
    for k in 0..PAIRS {
        let t = 1_700_000_000_000_000_000 + k * 33_333_333;
        for (channel, data, enc, step, dt) in [
            (color_ch, &color, "rgb8", WIDTH * 3, 0),
            (depth_ch, &depth, "16UC1", WIDTH * 2, 2_000_000),
        ] {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: k as u32,
                log_time: t + dt + 5_000_000,
                publish_time: t + dt,
            };
            writer
                .write_to_known_channel(&header, &image_cdr(t + dt, enc, step, data))
                .unwrap();
        }
    }
    writer.finish().unwrap();
}

fn status_kb(field: &str) -> u64 {
    let status = fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with(field))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

fn main() {
    let path = std::env::var_os("VINEPT_BENCH_MCAP")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench-rgbd-1GB.mcap");
            if !p.exists() {
                eprintln!("writing {} …", p.display());
                write_mcap(&p);
            }
            p
        });
    let bytes = fs::metadata(&path).unwrap().len();
    println!("file: {} ({:.2} GB)", path.display(), bytes as f64 / 1e9);

    // Pass 1: read and CDR-decode every message, images borrowed.
    let mut campaign = Campaign::open(&path).unwrap();
    let anon_before = status_kb("RssAnon:");
    let mut peak_anon = anon_before;
    let start = Instant::now();
    let mut n = 0u64;
    let mut payload = 0u64;
    campaign
        .read(None, |m| {
            let kind = MessageKind::from_schema(&m.channel.schema).unwrap();
            let msg = kind
                .decode(m.data, m.channel.encoding.dialect().unwrap())
                .unwrap();
            if let vinept::io::ros::Message::Image(img) = msg {
                payload += img.data.len() as u64;
            }
            n += 1;
            if n % 64 == 0 {
                peak_anon = peak_anon.max(status_kb("RssAnon:"));
            }
            ControlFlow::Continue(())
        })
        .unwrap();
    let secs = start.elapsed().as_secs_f64();
    println!("raw decode:  {n} messages in {secs:.2} s = {:.0} MB/s, {:.0} messages/s; heap RSS {} → peak {} MB", bytes as f64 / 1e6 / secs, n as f64 / secs, anon_before / 1024, peak_anon / 1024);
    println!(
        "             {:.2} GB of image payload borrowed, not copied",
        payload as f64 / 1e9
    );

    drop(campaign); // unmap, so the second pass maps the file afresh

    // Pass 2: the sensor stream the pipeline consumes (RGB + metres, paired).
    let mut campaign = Campaign::open(&path).unwrap();
    let roles = assign_roles(&campaign.topics(), &BTreeMap::new()).unwrap();
    let mut peak_anon = status_kb("RssAnon:");
    let start = Instant::now();
    let mut frames = 0u64;
    let tally = stream::sensor_events(
        &mut campaign,
        &roles,
        &vinept::config::Config::default().input.stream(),
        |_| {
            frames += 1;
            if frames % 16 == 0 {
                peak_anon = peak_anon.max(status_kb("RssAnon:"));
            }
            ControlFlow::Continue(())
        },
    )
    .unwrap();
    let secs = start.elapsed().as_secs_f64();
    println!(
        "sensor stream: {} RGB-D frames in {secs:.2} s = {:.0} MB/s, {:.1} frames/s; peak heap RSS {} MB; peak RSS incl. mapped file {} MB",
        tally.paired_frames,
        bytes as f64 / 1e6 / secs,
        tally.paired_frames as f64 / secs,
        peak_anon / 1024,
        status_kb("VmHWM:") / 1024
    );
    assert_eq!(tally.paired_frames, PAIRS.min(tally.color_frames));
}
