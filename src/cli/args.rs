//! Argument groups that several commands share, and their parsers.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use vinept::config::ExecutionProvider;
use vinept::environment;
use vinept::io::Role;

/// The built-in model, embedded so that an installed `vinept` needs no file beside it.
const BUILT_IN_MODEL: &[u8] = include_bytes!("../../models/vinept-yolov8n-seg.onnx");
const BUILT_IN_NAME: &str = "vinept-yolov8n-seg";

/// `--model`, `--execution-provider`: the segmenter every perceiving command runs, and where.
#[derive(clap::Args, Clone, Debug)]
pub struct ModelArgs {
    /// The YOLO-seg ONNX export (default: $VINEPT_MODEL, else the built-in model, which is
    /// models/vinept-yolov8n-seg.onnx of the source tree the binary was built from).
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// Where ONNX Runtime runs the model (default: [perception] execution_provider of the
    /// configuration, "cpu"); fails at the start when this onnxruntime lacks it.
    #[arg(long, value_name = "PROVIDER")]
    pub execution_provider: Option<ExecutionProvider>,
}

/// The recording a perceiving command reads, the model it runs over it, and where it writes.
#[derive(clap::Args, Clone, Debug)]
pub struct RecordingArgs {
    /// An .mcap file, a ROS1 .bag, or a rosbag2 directory.
    pub campaign: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Output folder (default: out/<campaign name>/; for localize out/<campaign name>_localized/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// A model on disk and the onnxruntime library that runs it.
pub struct Perception {
    pub model: PathBuf,
    pub library: PathBuf,
}

impl ModelArgs {
    /// The model's file (the built-in one written once into the cache, named by its hash) and
    /// the onnxruntime library.
    pub fn resolve(&self) -> Result<Perception> {
        let model = match self
            .model
            .clone()
            .or_else(|| std::env::var_os("VINEPT_MODEL").map(PathBuf::from))
        {
            Some(model) if model.is_file() => model,
            Some(model) => {
                anyhow::bail!("no model at {}; pass --model or set VINEPT_MODEL to a YOLO-seg ONNX export (scripts/train_detector trains one), or neither for the built-in model", model.display())
            }
            None => built_in_model()?,
        };
        let library = environment::onnxruntime_library()
            .with_context(|| format!("onnxruntime library not found: run scripts/setup, or set ORT_DYLIB_PATH to a libonnxruntime.so ≥ {}", environment::ONNXRUNTIME_VERSION))?;
        Ok(Perception { model, library })
    }
}

/// The embedded model as a file ONNX Runtime can open: `<cache>/models/<name>-<sha256 prefix>.onnx`,
/// written atomically the first time.
fn built_in_model() -> Result<PathBuf> {
    use sha2::Digest;
    let digest = format!("{:x}", sha2::Sha256::digest(BUILT_IN_MODEL));
    let cache = environment::cache_dir()
        .context("no cache folder for the built-in model (HOME is not set): pass --model")?;
    let path = cache
        .join("models")
        .join(format!("{BUILT_IN_NAME}-{}.onnx", &digest[..12]));
    if std::fs::metadata(&path).is_ok_and(|m| m.len() == BUILT_IN_MODEL.len() as u64) {
        return Ok(path);
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| {
        format!(
            "creating {} for the built-in model (or pass --model)",
            dir.display()
        )
    })?;
    vinept::files::write_atomic(&path, BUILT_IN_MODEL).with_context(|| {
        format!(
            "writing the built-in model to {} (or pass --model)",
            path.display()
        )
    })?;
    Ok(path)
}

/// `--topic ROLE=NAME`, repeatable: topics chosen for roles over the configuration's [topics].
#[derive(clap::Args, Clone, Debug, Default)]
pub struct TopicArgs {
    /// Choose a topic for a role, e.g. `--topic gnss=/gps/fix` (roles: color, depth,
    /// camera_info, imu, gnss, magnetometer, static_tf). Overrides [topics] of the config.
    #[arg(long = "topic", value_name = "ROLE=NAME", value_parser = parse_topic)]
    pub topics: Vec<(Role, String)>,
}

impl TopicArgs {
    /// The configuration's topic choices with these laid over them.
    pub fn overrides(&self, config: &vinept::config::Config) -> vinept::io::Roles {
        let mut overrides = config.topics.overrides();
        overrides.extend(self.topics.iter().cloned());
        overrides
    }
}

pub fn parse_share(arg: &str) -> Result<f64, String> {
    match arg.parse::<f64>() {
        Ok(share) if (0.0..=1.0).contains(&share) => Ok(share),
        _ => Err(format!("expected a number from 0 to 1, got {arg:?}")),
    }
}

fn parse_topic(arg: &str) -> Result<(Role, String), String> {
    let (role, name) = arg.split_once('=').ok_or("expected ROLE=NAME")?;
    let role = Role::from_key(role).ok_or_else(|| {
        let keys: Vec<&str> = Role::ALL.iter().map(|r| r.key()).collect();
        format!("unknown role {role:?} (roles: {})", keys.join(", "))
    })?;
    Ok((role, name.to_string()))
}

/// Three finite numbers separated by commas, named `names` (e.g. "E,N,YAW") in the error.
pub fn parse_three(arg: &str, names: &str) -> Result<[f64; 3], String> {
    let values: Vec<f64> = arg
        .split(',')
        .map(|v| v.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| format!("expected three numbers {names}"))?;
    values
        .try_into()
        .map_err(|_| format!("expected three numbers {names}"))
}

pub fn parse_datum(arg: &str) -> Result<vinept::geo::Datum, String> {
    match parse_three(arg, "LAT,LON,ALT")? {
        [lat, lon, alt] if lat.abs() <= 90.0 && lon.abs() <= 180.0 => {
            Ok(vinept::geo::Datum(vinept::geo::Geodetic { lat, lon, alt }))
        }
        _ => Err(
            "expected LAT,LON,ALT: latitude and longitude in degrees, ellipsoidal height in metres"
                .into(),
        ),
    }
}

/// A campaign's name: its file name without the extension.
pub fn campaign_name(path: &Path) -> String {
    path.file_stem()
        .unwrap_or(path.as_os_str())
        .to_string_lossy()
        .into_owned()
}

/// `--no-align`: the maps' datum offset, estimated unless the user says the maps share one.
#[derive(clap::Args, Clone, Debug)]
pub struct SeasonArgs {
    /// Take the maps' datums as they are instead of estimating the offset between them (maps
    /// from one RTK base whose position was surveyed once).
    #[arg(long)]
    pub no_align: bool,
}

/// The maps of several campaigns: each one's file read, and the comparison's parameters from
/// [seasons] of the configuration.
pub struct SeasonMaps {
    /// The first map's datum: the frame the maps are compared in.
    pub datum: vinept::geo::Datum,
    pub maps: Vec<Vec<vinept::seasons::SeasonLandmark>>,
    pub gates: vinept::seasons::ClassGates,
    pub moved: vinept::seasons::MoveTest,
    pub align: Option<vinept::seasons::align::AlignParams>,
}

impl SeasonArgs {
    pub fn read(&self, config: &vinept::config::Config, paths: &[PathBuf]) -> Result<SeasonMaps> {
        let s = &config.seasons;
        let mut files = Vec::with_capacity(paths.len());
        for path in paths {
            let file = vinept::landmarks::MapFile::read(path, &config.ground_truth)
                .with_context(|| format!("the map {}", path.display()))?;
            if file.points.is_empty() {
                anyhow::bail!("{}: no landmarks", path.display());
            }
            files.push(file);
        }
        let datum = files[0].datum().expect("a map with landmarks has a datum");
        Ok(SeasonMaps {
            datum,
            maps: files
                .iter()
                .map(|f| vinept::seasons::season_landmarks(f, &datum, s.default_sigma))
                .collect(),
            gates: vinept::seasons::ClassGates {
                pole: s.gate_pole,
                trunk: s.gate_trunk,
            },
            moved: vinept::seasons::MoveTest::new(s.moved_probability, s.moved_min),
            align: (!self.no_align).then_some(vinept::seasons::align::AlignParams {
                max_offset: s.max_offset,
                tolerance: s.align_tolerance,
                min_support: s.align_min_support,
            }),
        })
    }
}

/// The names of map files for a report: each one's folder (`out/february_short/map.geojson` is
/// "february_short"), with as many folders above it as it takes to tell the files apart
/// (`x/march/map/map.geojson` and `x/august/map/map.geojson`: "march/map", "august/map").
pub fn map_names(paths: &[PathBuf]) -> Vec<String> {
    let folders = |p: &Path, k: usize| -> String {
        let parts: Vec<String> = p
            .parent()
            .map(|d| {
                d.components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        let from = parts.len().saturating_sub(k);
        match parts[from..].join("/") {
            name if name.is_empty() => p.display().to_string(),
            name => name,
        }
    };
    let deepest = paths
        .iter()
        .map(|p| p.components().count())
        .max()
        .unwrap_or(1);
    (1..=deepest)
        .map(|k| paths.iter().map(|p| folders(p, k)).collect::<Vec<_>>())
        .find(|names| (1..names.len()).all(|i| !names[..i].contains(&names[i])))
        .unwrap_or_else(|| paths.iter().map(|p| p.display().to_string()).collect())
}
