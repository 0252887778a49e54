//! The wall between the pure core and the edges: `geometry`, `model`,
//! `config`, `limits`, `controller`, the per-vehicle loop `control` and `sim`
//! never name tokio, zenoh or axum
//! (ARCHITECTURE.md). A source scan, so a violation fails here before it
//! can spread.

use crate::util::root;
use std::path::Path;

const CORE: [&str; 7] = [
    "src/geometry.rs",
    "src/model.rs",
    "src/config.rs",
    "src/limits.rs",
    "src/controller",
    "src/control",
    "src/sim",
];
const EDGE_CRATES: [&str; 5] = ["tokio", "zenoh", "axum", "tower", "rust_embed"];

fn rust_files(path: &Path, out: &mut Vec<std::path::PathBuf>) {
    if path.is_dir() {
        let mut entries: Vec<_> = std::fs::read_dir(path).unwrap().map(|e| e.unwrap().path()).collect();
        entries.sort();
        for p in entries {
            rust_files(&p, out);
        }
    } else if path.extension().is_some_and(|e| e == "rs") {
        out.push(path.to_owned());
    }
}

/// Lines that mention an edge crate as a path (`tokio::`, `use zenoh`).
fn offending_lines(text: &str) -> Vec<String> {
    text.lines()
        .filter(|l| {
            let code = l.split("//").next().unwrap_or("");
            EDGE_CRATES
                .iter()
                .any(|c| code.contains(&format!("{c}::")) || code.contains(&format!("use {c}")))
        })
        .map(str::to_owned)
        .collect()
}

#[test]
fn the_core_never_imports_the_edges() {
    let mut files = Vec::new();
    for c in CORE {
        rust_files(&root().join(c), &mut files);
    }
    assert!(files.len() >= 5, "expected the core's files, found {files:?}");
    let mut bad = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for line in offending_lines(&text) {
            bad.push(format!("{}: {}", f.display(), line.trim()));
        }
    }
    assert!(bad.is_empty(), "the core imports an edge crate:\n{}", bad.join("\n"));
}

#[test]
fn the_scan_catches_an_import() {
    assert_eq!(
        offending_lines("use tokio::sync::mpsc;\nlet x = 1; // tokio::spawn").len(),
        1
    );
    assert_eq!(offending_lines("let s = zenoh::open(c);").len(), 1);
    assert!(offending_lines("// axum:: in a comment").is_empty());
}
