//! Installs the web UI's npm dependencies (uPlot, pinned by
//! `web/package-lock.json`) when `web/node_modules` is missing, so that a
//! fresh clone builds with `cargo build` alone. The files are embedded by
//! `src/dashboard/assets.rs`. The fuzz crate builds only the pure core
//! (`crates/core`), so npm is never run there.

use std::path::Path;
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-changed=web/package.json");
    println!("cargo:rerun-if-changed=web/package-lock.json");
    // The installed file, not its folder; `settle` dates it back, since
    // cargo takes a file written while this script runs as changed, which
    // would rebuild the crate once more after every fresh install.
    println!("cargo:rerun-if-changed=web/node_modules/uplot/dist/uPlot.iife.min.js");
    println!("cargo:rerun-if-changed=web/app");
    let dist = Path::new("web/node_modules/uplot/dist/uPlot.iife.min.js");
    if dist.exists() {
        return;
    }
    let status = Command::new("npm")
        .args(["ci", "--prefix", "web", "--no-audit", "--no-fund"])
        .status();
    match status {
        Ok(s) if s.success() && dist.exists() => settle(dist),
        Ok(s) => {
            eprintln!("`npm ci --prefix web` failed ({s}); the dashboard needs uPlot from npm");
            std::process::exit(1);
        }
        Err(e) => {
            eprintln!(
                "cannot run npm ({e}): install Node.js and npm (Debian: `apt-get install -y npm`); \
                 the dashboard embeds uPlot from web/node_modules"
            );
            std::process::exit(1);
        }
    }
}

/// Date the installed file back to the lock file's time: it is what the
/// lock file pins, and a file newer than this script's start would make
/// cargo run the script, and rebuild keepsight, once more.
fn settle(dist: &Path) {
    let lock = std::fs::metadata("web/package-lock.json").and_then(|m| m.modified());
    let file = std::fs::File::options().write(true).open(dist);
    if let (Ok(t), Ok(f)) = (lock, file) {
        let _ = f.set_modified(t);
    }
}
