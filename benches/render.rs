//! Render speed of the simulator's RGB-D renderer, per season, at 640 × 480 on all cores:
//!
//!     cargo bench --bench render
//!     VINEPT_BENCH_SEASON=august cargo bench --bench render     # one season
//!
//! Twelve camera poses spread over each seasonal campaign's traverse, each rendered three times
//! (the first time also traces the ground shadows it needs); frames per second over all renders (the hashing not timed),
//! and a SHA-256 of every frame's colour, depth, instance and thin-structure bytes, so that a
//! change meant to keep the output can be checked to keep it.

use std::time::Instant;

use nalgebra::{Isometry3, Translation3};
use sha2::{Digest, Sha256};
use vinept::sim::campaign::CampaignSpec;
use vinept::sim::lens::Lens;
use vinept::sim::render::render;
use vinept::sim::World;

fn main() {
    println!(
        "{:<10} {:>9} {:>12} {:>12}  {}",
        "season", "frames", "frames/s", "slowest ms", "output sha256 (first 16)"
    );
    let only = std::env::var("VINEPT_BENCH_SEASON").ok();
    for name in ["february", "march", "august", "september"]
        .into_iter()
        .filter(|n| only.as_deref().is_none_or(|o| o == *n))
    {
        let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("campaigns")
            .join(format!("{name}.toml"));
        let spec = CampaignSpec::from_file(&path).expect("campaign file");
        // The campaign's world and its true lens (distortion included), as `vinept simulate` renders.
        let world = World::new(&spec, &Default::default()).expect("the campaign's world");
        let (traverse, scene) = (&world.traverse, &world.scene);
        let lens = Lens::new(&world.drawn.intrinsics);
        let (mut frames, mut slowest) = (0, 0.0f64);
        let mut digest = Sha256::new();
        let mut rendering = 0.0;
        for pose in 0..12 {
            let state = traverse.state(traverse.duration() * (pose as f64 + 0.5) / 12.0);
            let camera =
                Isometry3::from_parts(Translation3::from(state.position), state.orientation)
                    * world.drawn.optical_mount;
            for _ in 0..3 {
                let t = Instant::now();
                let frame = std::hint::black_box(render(scene, &camera, &lens, 20.0));
                let took = t.elapsed().as_secs_f64();
                (rendering, slowest) = (rendering + took, slowest.max(took));
                digest.update(frame.color.as_raw());
                frame
                    .depth
                    .iter()
                    .for_each(|d| digest.update(d.to_le_bytes()));
                frame
                    .instance
                    .iter()
                    .for_each(|i| digest.update(i.to_le_bytes()));
                digest.update(frame.thin.iter().map(|&t| u8::from(t)).collect::<Vec<u8>>());
                frames += 1;
            }
        }
        let fps = frames as f64 / rendering;
        let digest: String = digest.finalize()[..8]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        println!(
            "{name:<10} {frames:>9} {fps:>12.1} {:>12.1}  {digest}",
            slowest * 1e3
        );
    }
}
