//! The two walls of `docs/ARCHITECTURE.md`: the pure core (`geometry`,
//! `model`, `config`, `limits`, `controller`, `control`, `sim`) never names tokio,
//! zenoh or axum (nor clap or indicatif), and imports run one way (no two
//! files of `src/` import each other). Source scans, so a violation fails
//! here before it can spread.

use crate::util::root;
use std::path::Path;

/// The pure core, the per-vehicle loop `src/control` included.
const CORE: [&str; 7] = [
    "src/geometry.rs",
    "src/model.rs",
    "src/config.rs",
    "src/limits.rs",
    "src/controller",
    "src/control",
    "src/sim",
];
/// The network edges, and the terminal's (`clap`, `indicatif`): the
/// command line lives in `cli/`, and progress leaves the simulator as a
/// plain callback.
const EDGE_CRATES: [&str; 7] = ["tokio", "zenoh", "axum", "tower", "rust_embed", "clap", "indicatif"];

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
    assert_eq!(offending_lines("#[derive(Debug, clap::Args)]").len(), 1);
    assert!(offending_lines("// axum:: in a comment").is_empty());
}

/// The module path of a source file under `src/`: `src/a/b.rs` and
/// `src/a/b/mod.rs` are `["a", "b"]`, `src/lib.rs` is `[]`.
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap().with_extension("");
    let mut m: Vec<String> = rel.iter().map(|c| c.to_string_lossy().into_owned()).collect();
    if m.last().is_some_and(|l| l == "mod" || l == "lib" || l == "main") {
        m.pop();
    }
    m
}

/// The paths a `crate::`/`super::` path written at the start of `s` names,
/// braces expanded: `a::{b, c::d}` gives `[a, b]` and `[a, c, d]`. Returns
/// them and the bytes read.
fn paths_at(s: &str) -> (Vec<Vec<String>>, usize) {
    let b = s.as_bytes();
    let mut i = 0;
    let mut prefix = Vec::new();
    loop {
        while i < b.len() && b[i].is_ascii_whitespace() {
            i += 1;
        }
        if i < b.len() && b[i] == b'{' {
            i += 1;
            let mut out = Vec::new();
            loop {
                let (inner, used) = paths_at(&s[i..]);
                i += used;
                out.extend(inner.into_iter().map(|p| [prefix.clone(), p].concat()));
                while i < b.len() && (b[i].is_ascii_whitespace() || b[i] == b',') {
                    i += 1;
                }
                if i >= b.len() || b[i] == b'}' {
                    return (out, (i + 1).min(b.len()));
                }
                if !(b[i].is_ascii_alphanumeric() || b[i] == b'_' || b[i] == b'{') {
                    return (out, i);
                }
            }
        }
        let start = i;
        while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
            i += 1;
        }
        if start == i {
            return (vec![prefix], i);
        }
        prefix.push(s[start..i].to_owned());
        if s[i..].starts_with("::") {
            i += 2;
        } else {
            return (vec![prefix], i);
        }
    }
}

/// The other files of `modules` that `text` (the file of module `own`)
/// names through `crate::...` or `super::...` paths, outside `//`
/// comments: each path goes to the longest module prefix that is a file.
fn imported_files(text: &str, own: &[String], modules: &[Vec<String>]) -> std::collections::BTreeSet<Vec<String>> {
    let code: String = text
        .lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n");
    let mut out = std::collections::BTreeSet::new();
    for (at, _) in code.match_indices("::") {
        let head_start = code[..at]
            .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .map_or(0, |k| k + 1);
        let base: Vec<String> = match &code[head_start..at] {
            "crate" => Vec::new(),
            "super" if head_start < 2 || &code[head_start - 2..head_start] != "::" => {
                own[..own.len().saturating_sub(1)].to_vec()
            }
            _ => continue,
        };
        let (paths, _) = paths_at(&code[at + 2..]);
        for p in paths {
            let full = [base.clone(), p].concat();
            if let Some(m) = (0..=full.len())
                .rev()
                .map(|k| full[..k].to_vec())
                .find(|m| modules.contains(m))
            {
                if m != own {
                    out.insert(m);
                }
            }
        }
    }
    out
}

/// No two files of `src/` import each other (`a.rs` naming `crate::b` while
/// `b.rs` names `crate::a`, or the same through `super::`): the shared piece
/// goes down into a third file both import, so the one-way flow of
/// `docs/ARCHITECTURE.md` holds inside each room too. The scan reads
/// `crate::` and `super::` paths (braced `use` groups expanded) outside `//`
/// comments; a path counts for the longest module prefix that is a file.
/// It does not see a parent naming its child by a bare relative path.
#[test]
fn no_two_files_import_each_other() {
    let src = root().join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let modules: Vec<Vec<String>> = files.iter().map(|f| module_of(&src, f)).collect();
    let imports: Vec<_> = files
        .iter()
        .zip(&modules)
        .map(|(f, m)| imported_files(&std::fs::read_to_string(f).unwrap(), m, &modules))
        .collect();
    let mut circles = Vec::new();
    for (i, a) in modules.iter().enumerate() {
        for b in &imports[i] {
            let j = modules.iter().position(|m| m == b).unwrap();
            if i < j && imports[j].contains(a) {
                circles.push(format!("{} <-> {}", files[i].display(), files[j].display()));
            }
        }
    }
    assert!(
        imports.iter().map(|s| s.len()).sum::<usize>() > 50,
        "the scan found almost no imports"
    );
    assert!(
        circles.is_empty(),
        "files that import each other:\n{}",
        circles.join("\n")
    );
}

#[test]
fn the_circle_scan_reads_groups_and_super() {
    let modules: Vec<Vec<String>> = [vec![], vec!["a"], vec!["a", "b"], vec!["a", "c"], vec!["d"]]
        .iter()
        .map(|m| m.iter().map(|s| (*s).to_owned()).collect())
        .collect();
    let own = &modules[2];
    let found = imported_files(
        "use crate::{d::X, a::c::{self, Y}};\nuse super::Z; // crate::a::b is me\nfn f() { crate::a::b::g() }",
        own,
        &modules,
    );
    let names: Vec<String> = found.iter().map(|m| m.join("::")).collect();
    assert_eq!(names, ["a", "a::c", "d"]);
}
