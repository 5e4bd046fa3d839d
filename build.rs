// gtsam-sys links libgtsam from wherever scripts/setup or the system put it; its directory is
// added to this package's binaries and tests as an rpath so they run without LD_LIBRARY_PATH.
fn main() {
    println!("cargo:rerun-if-env-changed=DEP_GTSAM_RPATH");
    if let Ok(rpath) = std::env::var("DEP_GTSAM_RPATH") {
        if !rpath.is_empty() {
            // DT_RPATH also serves libgtsam's own dependencies; DT_RUNPATH would not.
            println!("cargo:rustc-link-arg=-Wl,--disable-new-dtags");
        }
        for dir in rpath.split(':').filter(|d| !d.is_empty()) {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        }
    }
}
