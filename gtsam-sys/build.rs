//! Finds GTSAM 4.1/4.2, asks CMake how to compile and link against it, and builds the facade.
//!
//! Where GTSAM is looked for, in order: `GTSAM_DIR` (a directory holding `GTSAMConfig.cmake`),
//! the cache `scripts/setup` builds into (`$VINEPT_CACHE`, else `$XDG_CACHE_HOME/vinept`, else
//! `~/.cache/vinept`), then the usual system prefixes (`/opt/ros/*`, `/usr/local`, `/usr`).
//! The compile flags and the link line come from a small CMake project (`cmake/probe`) that is
//! configured, never built, so whatever GTSAM was built with (Boost, TBB, its own Eigen) is
//! honoured exactly as a CMake user of GTSAM would get it.

use std::env;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

const SETUP_HINT: &str = "run `scripts/setup` from the vinept repository (it builds GTSAM 4.1.1 \
into the cache once), or set GTSAM_DIR to the directory holding GTSAMConfig.cmake of a GTSAM 4.1/4.2";

fn main() {
    for var in ["GTSAM_DIR", "VINEPT_CACHE", "XDG_CACHE_HOME", "HOME"] {
        println!("cargo:rerun-if-env-changed={var}");
    }
    for path in ["cpp", "src/ffi.rs", "cmake/probe"] {
        println!("cargo:rerun-if-changed={path}");
    }

    let config_dir =
        find_gtsam().unwrap_or_else(|| fail(&format!("GTSAM not found; {SETUP_HINT}")));
    println!("cargo:rerun-if-changed={}", config_dir.display());
    let probe = Probe::run(&config_dir);
    if !(probe.version.starts_with("4.1.") || probe.version.starts_with("4.2.")) {
        fail(&format!(
            "GTSAM {} at {} is not supported (4.1 or 4.2 needed); {SETUP_HINT}",
            probe.version,
            config_dir.display()
        ));
    }

    let mut build = cxx_build::bridge("src/ffi.rs");
    build.file("cpp/facade.cpp").std("c++14").warnings(false);
    let mut flags = probe.compile_flags.iter();
    while let Some(flag) = flags.next() {
        if flag.starts_with("-std=") {
            continue; // cxx needs at least C++14; GTSAM's headers are fine with it.
        }
        if flag == "-isystem" {
            if let Some(dir) = flags.next() {
                build.flag("-isystem").flag(dir);
            }
        } else if let Some(def) = flag.strip_prefix("-D") {
            match def.split_once('=') {
                Some((k, v)) => build.define(k, Some(v)),
                None => build.define(def, None),
            };
        } else if let Some(dir) = flag.strip_prefix("-I") {
            build.include(dir);
        } else {
            build.flag(flag);
        }
    }
    build.compile("vinept_gtsam_facade");

    let mut rpaths: Vec<String> = Vec::new();
    for lib in &probe.link_items {
        match lib {
            LinkItem::File(path) => {
                let dir = path.parent().unwrap_or(Path::new("/"));
                let name = library_name(path);
                println!("cargo:rustc-link-search=native={}", dir.display());
                let kind = if path.extension().is_some_and(|e| e == "a") {
                    "static"
                } else {
                    "dylib"
                };
                println!("cargo:rustc-link-lib={kind}={name}");
                let dir = dir.display().to_string();
                if kind == "dylib" && !is_system_dir(&dir) && !rpaths.contains(&dir) {
                    rpaths.push(dir);
                }
            }
            LinkItem::Name(name) => println!("cargo:rustc-link-lib={name}"),
            LinkItem::SearchDir(dir) => println!("cargo:rustc-link-search=native={dir}"),
        }
    }
    // The library is found at run time through an rpath, so nothing needs LD_LIBRARY_PATH.
    // DT_RPATH rather than DT_RUNPATH: only the former also serves libgtsam's own dependencies
    // (libmetis-gtsam beside it). `rustc-link-arg` reaches only this package's own tests;
    // dependents read DEP_GTSAM_RPATH.
    if !rpaths.is_empty() {
        println!("cargo:rustc-link-arg=-Wl,--disable-new-dtags");
    }
    for dir in &rpaths {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
    println!("cargo:rpath={}", rpaths.join(":"));
    println!("cargo:version={}", probe.version);
    println!("cargo:config_dir={}", config_dir.display());
}

fn fail(message: &str) -> ! {
    eprintln!("gtsam-sys: {message}");
    panic!("gtsam-sys: {message}");
}

fn cache_dir() -> Option<PathBuf> {
    if let Some(dir) = env::var_os("VINEPT_CACHE") {
        return Some(PathBuf::from(dir));
    }
    if let Some(dir) = env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return Some(PathBuf::from(dir).join("vinept"));
    }
    env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/vinept"))
}

fn find_gtsam() -> Option<PathBuf> {
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(dir) = env::var_os("GTSAM_DIR") {
        candidates.push(PathBuf::from(dir));
    }
    if let Some(cache) = cache_dir() {
        candidates.push(cache.join("gtsam-4.1.1/lib/cmake/GTSAM"));
    }
    if let Ok(ros) = fs::read_dir("/opt/ros") {
        let mut distros: Vec<PathBuf> = ros
            .flatten()
            .map(|e| e.path().join("lib/cmake/GTSAM"))
            .collect();
        distros.sort();
        candidates.extend(distros);
    }
    candidates.extend(
        [
            "/usr/local/lib/cmake/GTSAM",
            "/usr/lib/cmake/GTSAM",
            "/usr/lib/x86_64-linux-gnu/cmake/GTSAM",
        ]
        .map(PathBuf::from),
    );
    candidates
        .into_iter()
        .find(|d| d.join("GTSAMConfig.cmake").is_file())
}

fn is_system_dir(dir: &str) -> bool {
    [
        "/usr/lib",
        "/lib",
        "/usr/lib64",
        "/lib64",
        "/usr/lib/x86_64-linux-gnu",
        "/lib/x86_64-linux-gnu",
    ]
    .contains(&dir)
}

/// `libboost_serialization.so.1.74.0` -> `boost_serialization`.
fn library_name(path: &Path) -> String {
    let file = path
        .file_name()
        .and_then(|f| f.to_str())
        .unwrap_or_default();
    let stem = file.strip_prefix("lib").unwrap_or(file);
    let end = stem
        .find(".so")
        .or_else(|| stem.rfind(".a"))
        .unwrap_or(stem.len());
    stem[..end].to_string()
}

enum LinkItem {
    File(PathBuf),
    Name(String),
    SearchDir(String),
}

struct Probe {
    version: String,
    compile_flags: Vec<String>,
    link_items: Vec<LinkItem>,
}

impl Probe {
    fn run(config_dir: &Path) -> Probe {
        let out =
            PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("gtsam-probe");
        let source = PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("cargo sets it"))
            .join("cmake/probe");
        let _ = fs::remove_dir_all(&out);
        let result = Command::new("cmake")
            .arg("-S")
            .arg(&source)
            .arg("-B")
            .arg(&out)
            .args(["-G", "Unix Makefiles", "-DCMAKE_BUILD_TYPE=Release"])
            .arg(format!("-DGTSAM_DIR={}", config_dir.display()))
            .output()
            .unwrap_or_else(|e| fail(&format!("cannot run cmake ({e}); {SETUP_HINT}")));
        if !result.status.success() {
            fail(&format!(
                "cmake could not use GTSAM at {}:\n{}\n{SETUP_HINT}",
                config_dir.display(),
                String::from_utf8_lossy(&result.stderr)
            ));
        }
        let read = |p: &str| {
            fs::read_to_string(out.join(p))
                .unwrap_or_else(|e| fail(&format!("cmake probe wrote no {p}: {e}")))
        };
        let version = read("gtsam_version.txt").trim().to_string();
        let flags_make = read("CMakeFiles/probe.dir/flags.make");
        let mut compile_flags = Vec::new();
        for line in flags_make.lines() {
            for prefix in ["CXX_DEFINES = ", "CXX_INCLUDES = ", "CXX_FLAGS = "] {
                if let Some(rest) = line.strip_prefix(prefix) {
                    compile_flags.extend(rest.split_whitespace().map(str::to_string));
                }
            }
        }
        let link_txt = read("CMakeFiles/probe.dir/link.txt");
        let link_items = parse_link_line(&link_txt);
        Probe {
            version,
            compile_flags,
            link_items,
        }
    }
}

/// The libraries of CMake's link command for the probe, in order, without the compiler, the
/// object file and the output name.
fn parse_link_line(line: &str) -> Vec<LinkItem> {
    let mut items = Vec::new();
    let mut tokens = line.split_whitespace().skip(1);
    while let Some(tok) = tokens.next() {
        if tok == "-o" {
            tokens.next();
        } else if let Some(name) = tok.strip_prefix("-l") {
            items.push(LinkItem::Name(name.to_string()));
        } else if let Some(dir) = tok.strip_prefix("-L") {
            items.push(LinkItem::SearchDir(dir.to_string()));
        } else if tok.starts_with('/') && (tok.contains(".so") || tok.ends_with(".a")) {
            items.push(LinkItem::File(PathBuf::from(tok)));
        }
        // Object files, -Wl,… options (CMake's own rpath among them) and compiler flags are ours.
    }
    items
}
