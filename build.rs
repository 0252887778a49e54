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
    // The installed file, not its folder: a folder that did not exist
    // before this script ran counts as changed on the next build, which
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
        Ok(s) if s.success() && dist.exists() => {}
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
