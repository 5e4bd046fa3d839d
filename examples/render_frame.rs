//! Renders one frame of a campaign and saves colour, depth and instance mask as PNGs, with the
//! render time: `cargo run --release --example render_frame -- campaigns/august.toml 30 /tmp/frame`.

use nalgebra::{Isometry3, Translation3};
use vinept::sim::campaign::CampaignSpec;
use vinept::sim::render::render;
use vinept::sim::scene::{Dressing, Scene};
use vinept::sim::trajectory::Traverse;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let spec = CampaignSpec::from_file(std::path::Path::new(&args[1])).expect("campaign file");
    let t: f64 = args[2].parse().expect("time in s");
    let out = &args[3];
    let layout = spec.vineyard.generate(spec.seed);
    let traverse = Traverse::plan(&layout, &spec.traverse, spec.seed);
    let state = traverse.state(t);
    let c = &spec.camera;
    let base = Isometry3::from_parts(Translation3::from(state.position), state.orientation);
    let camera = base * c.optical_mount();
    let k = c.intrinsics();
    let scene = Scene::new(&layout, Dressing::of(spec.season), spec.seed);
    let start = std::time::Instant::now();
    let n = 20;
    let mut frame = render(&scene, &camera, &k, 20.0);
    for _ in 1..n {
        frame = render(&scene, &camera, &k, 20.0);
    }
    println!("{:.1} frames/s at {}×{}", n as f64 / start.elapsed().as_secs_f64(), c.width, c.height);
    frame.color.save(format!("{out}_color.png")).unwrap();
    let depth = image::GrayImage::from_fn(c.width, c.height, |u, v| {
        let d = frame.depth[(v * c.width + u) as usize];
        image::Luma([if d.is_finite() { (255.0 * (1.0 - (d / 12.0).min(1.0))) as u8 } else { 0 }])
    });
    depth.save(format!("{out}_depth.png")).unwrap();
    let mask = image::RgbImage::from_fn(c.width, c.height, |u, v| {
        let id = frame.instance[(v * c.width + u) as usize];
        if id == 0 {
            image::Rgb([0, 0, 0])
        } else {
            image::Rgb([(id * 67 % 255) as u8, (id * 151 % 255) as u8, (id * 29 % 255) as u8])
        }
    });
    mask.save(format!("{out}_mask.png")).unwrap();
}
