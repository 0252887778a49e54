//! The two walls of `docs/ARCHITECTURE.md`, as source scans that fail a
//! build:
//!
//! 1. The pure core (the `keepsight-core` crate, `crates/core`) never names
//!    tokio's runtime, zenoh, axum, clap or indicatif, and its manifest
//!    depends on none of the network stack.
//! 2. Imports run one way: every room (a top-level module of either crate)
//!    has a floor in [`FLOORS`], and a `crate::`/`keepsight_core::` path may
//!    name a room on its own floor or below, never above; no two rooms
//!    import each other, directly or round a circle; and no two files of a
//!    room import each other.
//!
//! `docs/ARCHITECTURE.md` draws the same floors; a test checks the drawing
//! against the table. Each scan has a self-test on planted text, so a scan
//! that stopped seeing imports would fail too.

use crate::util::root;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Every room and its floor, bottom first. A room may import rooms on its
/// own floor or lower ones. The core crate's rooms are floors 0 to
/// [`TOP_CORE_FLOOR`], the edges' above it, so a name and a floor say which
/// crate a room is in: `vehicle` is a room of each, the vehicle side's
/// sans-IO core (floor 9) and its Zenoh host (floor 13).
const FLOORS: &[(&str, u32)] = &[
    ("geometry", 0),
    ("limits", 0),
    ("config", 1),
    ("wire", 2),
    ("model", 3),
    ("controller", 4),
    ("telemetry", 5),
    ("team", 5),
    ("control", 6),
    ("record", 7),
    ("schemas", 7),
    ("sim", 8),
    ("vehicle", 9),
    ("shutdown", 10),
    ("shell", 11),
    ("session", 12),
    ("vehicle", 13),
    ("dashboard", 13),
    ("export", 13),
    ("station", 14),
    ("onboard", 15),
    ("bench", 15),
    ("cli", 16),
];

/// The highest floor of the pure core's rooms.
const TOP_CORE_FLOOR: u32 = 9;

/// The network edges, and the terminal's (`clap`, `indicatif`): the core
/// names none of them.
const EDGE_CRATES: [&str; 8] = [
    "tokio",
    "zenoh",
    "axum",
    "tower",
    "hyper",
    "rust_embed",
    "clap",
    "indicatif",
];

/// Packages the core's manifest must not depend on (its `tokio` is allowed
/// only with the `sync` feature).
const EDGE_PACKAGES: [&str; 9] = [
    "zenoh",
    "axum",
    "tower",
    "tower-http",
    "hyper",
    "mavlink",
    "clap",
    "indicatif",
    "rust-embed",
];

fn rust_files(path: &Path, out: &mut Vec<PathBuf>) {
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

/// The code of a file with `//` comments removed (line by line).
fn code_of(text: &str) -> String {
    text.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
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

/// The core's sources: `tokio::sync` (the fleet view's channels) is the
/// one tokio path it may name.
#[test]
fn the_core_never_imports_the_edges() {
    let mut files = Vec::new();
    rust_files(&root().join("crates/core/src"), &mut files);
    assert!(files.len() >= 40, "expected the core's files, found {}", files.len());
    let mut bad = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap().replace("tokio::sync::", "");
        for line in offending_lines(&text) {
            bad.push(format!("{}: {}", f.display(), line.trim()));
        }
    }
    assert!(bad.is_empty(), "the core imports an edge crate:\n{}", bad.join("\n"));
}

/// The names of the `[dependencies]` of a manifest that are edge packages,
/// and whether its tokio asks for more than `sync`.
fn edge_dependencies(manifest: &str) -> Vec<String> {
    let doc: toml::Table = toml::from_str(manifest).unwrap();
    let Some(deps) = doc.get("dependencies").and_then(|d| d.as_table()) else {
        return Vec::new();
    };
    let mut bad: Vec<String> = deps
        .keys()
        .filter(|k| EDGE_PACKAGES.contains(&k.as_str()))
        .cloned()
        .collect();
    if let Some(tokio) = deps.get("tokio") {
        let features: Vec<&str> = tokio
            .get("features")
            .and_then(|f| f.as_array())
            .map(|a| a.iter().filter_map(|v| v.as_str()).collect())
            .unwrap_or_default();
        if features.iter().any(|f| *f != "sync") {
            bad.push(format!("tokio with {features:?}"));
        }
    }
    bad
}

#[test]
fn the_cores_manifest_has_no_network_stack() {
    let manifest = std::fs::read_to_string(root().join("crates/core/Cargo.toml")).unwrap();
    let bad = edge_dependencies(&manifest);
    assert!(bad.is_empty(), "crates/core depends on edge packages: {bad:?}");
}

#[test]
fn the_scans_catch_an_edge_import_and_an_edge_dependency() {
    assert_eq!(
        offending_lines("use tokio::sync::mpsc;\nlet x = 1; // tokio::spawn").len(),
        1
    );
    assert_eq!(offending_lines("let s = zenoh::open(c);").len(), 1);
    assert_eq!(offending_lines("#[derive(Debug, clap::Args)]").len(), 1);
    assert!(offending_lines("// axum:: in a comment").is_empty());
    let planted =
        "[dependencies]\nserde = \"1\"\nzenoh = \"1.10\"\ntokio = { version = \"1\", features = [\"sync\", \"rt\"] }\n";
    assert_eq!(edge_dependencies(planted), ["zenoh", "tokio with [\"sync\", \"rt\"]"]);
    assert!(edge_dependencies("[dependencies]\ntokio = { version = \"1\", features = [\"sync\"] }\n").is_empty());
}

/// The module path of a source file under a crate's `src/`: `src/a/b.rs`
/// and `src/a/b/mod.rs` are `["a", "b"]`, `src/lib.rs` is `[]`.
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

/// Which crate a source file belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Crate {
    /// `crates/core`, the pure core.
    Core,
    /// `src/`, the edges.
    Edges,
}

/// A room: a top-level module of one crate.
type Room = (Crate, String);

/// One source file: its path (for messages), crate, module path and text.
struct Source {
    name: String,
    krate: Crate,
    module: Vec<String>,
    text: String,
}

/// Every module path that `text` (the file of module `own`) names through
/// `crate::`, `keepsight_core::` or `super::` paths, outside `//` comments,
/// with whether it named the core explicitly (`keepsight_core::`). Below a
/// file's `#[cfg(test)]`, `super::` is the file itself (its test module's
/// parent), not the file's parent.
fn named_paths(text: &str, own: &[String]) -> Vec<(bool, Vec<String>)> {
    let code = code_of(text);
    let tests_from = code.find("#[cfg(test)]").unwrap_or(code.len());
    let mut out = Vec::new();
    for (at, _) in code.match_indices("::") {
        let head_start = code[..at]
            .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .map_or(0, |k| k + 1);
        let (core, base): (bool, Vec<String>) = match &code[head_start..at] {
            "crate" => (false, Vec::new()),
            "keepsight_core" => (true, Vec::new()),
            "super" if head_start < 2 || &code[head_start - 2..head_start] != "::" => {
                if at > tests_from {
                    (false, own.to_vec())
                } else {
                    (false, own[..own.len().saturating_sub(1)].to_vec())
                }
            }
            _ => continue,
        };
        let (paths, _) = paths_at(&code[at + 2..]);
        out.extend(paths.into_iter().map(|p| (core, [base.clone(), p].concat())));
    }
    out
}

/// The other files of `modules` (one crate's) that `text` names through
/// its own crate's paths: each path goes to the longest module prefix that
/// is a file.
fn imported_files(text: &str, own: &[String], modules: &[Vec<String>]) -> BTreeSet<Vec<String>> {
    let mut out = BTreeSet::new();
    for (core, full) in named_paths(text, own) {
        if core {
            continue;
        }
        if let Some(m) = (0..=full.len())
            .rev()
            .map(|k| full[..k].to_vec())
            .find(|m| modules.contains(m))
            && m != own
        {
            out.insert(m);
        }
    }
    out
}

/// Every source file of both crates.
fn read_sources() -> Vec<Source> {
    let mut out = Vec::new();
    for (dir, krate) in [("crates/core/src", Crate::Core), ("src", Crate::Edges)] {
        let src = root().join(dir);
        if !src.is_dir() {
            continue;
        }
        let mut files = Vec::new();
        rust_files(&src, &mut files);
        for f in files {
            out.push(Source {
                name: f.strip_prefix(root()).unwrap_or(&f).display().to_string(),
                krate,
                module: module_of(&src, &f),
                text: std::fs::read_to_string(&f).unwrap(),
            });
        }
    }
    out
}

/// The rooms of the sources.
fn rooms_of(files: &[Source]) -> BTreeSet<Room> {
    files
        .iter()
        .filter_map(|f| f.module.first().map(|r| (f.krate, r.clone())))
        .collect()
}

/// The room-to-room imports of the sources: `room -> {rooms it names}`,
/// each with one file that does it. The edges re-export the core's rooms
/// under their own names, so the edges' `crate::sim` is the core's `sim`
/// unless the edges have a room of that name.
fn room_imports(files: &[Source]) -> BTreeMap<Room, BTreeMap<Room, String>> {
    let rooms = rooms_of(files);
    let mut out: BTreeMap<Room, BTreeMap<Room, String>> = BTreeMap::new();
    for f in files {
        let Some(name) = f.module.first() else { continue };
        let room = (f.krate, name.clone());
        for (core, path) in named_paths(&f.text, &f.module) {
            let Some(target) = path.first() else { continue };
            let krate = if core || !rooms.contains(&(f.krate, target.clone())) {
                Crate::Core
            } else {
                f.krate
            };
            let target = (krate, target.clone());
            if target != room && rooms.contains(&target) {
                out.entry(room.clone())
                    .or_default()
                    .entry(target)
                    .or_insert_with(|| f.name.clone());
            }
        }
    }
    out
}

/// The floor of a room in `floors`: the entry of its name in its crate's
/// range of floors, else the one entry of its name (a room that moved
/// between the crates keeps its floor, and is still checked against it).
fn floor_of(floors: &[(&str, u32)], room: &Room) -> Option<u32> {
    let named = || floors.iter().filter(|(name, _)| *name == room.1);
    named()
        .find(|(_, floor)| (*floor <= TOP_CORE_FLOOR) == (room.0 == Crate::Core))
        .or_else(|| if named().count() == 1 { named().next() } else { None })
        .map(|(_, floor)| *floor)
}

/// What breaks the floors: a room with no floor, an import of a room
/// above, and every circle between rooms. Empty when the house stands.
fn floor_violations(files: &[Source], floors: &[(&str, u32)]) -> Vec<String> {
    let imports = room_imports(files);
    let rooms = rooms_of(files);
    let mut bad = Vec::new();
    for room in &rooms {
        if floor_of(floors, room).is_none() {
            bad.push(format!("room `{}` ({:?}) has no floor in the table", room.1, room.0));
        }
    }
    for (room, targets) in &imports {
        for (target, file) in targets {
            if let (Some(a), Some(b)) = (floor_of(floors, room), floor_of(floors, target))
                && b > a
            {
                bad.push(format!(
                    "{file}: `{}` (floor {a}) imports `{}` (floor {b}), upwards",
                    room.1, target.1
                ));
            }
        }
    }
    for (room, targets) in &imports {
        for target in targets.keys() {
            if room < target && imports.get(target).is_some_and(|t| t.contains_key(room)) {
                bad.push(format!("rooms that import each other: {} <-> {}", room.1, target.1));
            }
        }
    }
    // Circles: rooms that reach each other through imports (the strongly
    // connected components of more than one room), by transitive closure.
    let names: Vec<&Room> = rooms.iter().collect();
    let n = names.len();
    let mut reach = vec![vec![false; n]; n];
    for (i, a) in names.iter().enumerate() {
        for (j, b) in names.iter().enumerate() {
            reach[i][j] = imports.get(*a).is_some_and(|t| t.contains_key(*b));
        }
    }
    for k in 0..n {
        for i in 0..n {
            for j in 0..n {
                reach[i][j] = reach[i][j] || (reach[i][k] && reach[k][j]);
            }
        }
    }
    let mut seen = BTreeSet::new();
    for (i, row) in reach.iter().enumerate() {
        let circle: Vec<&str> = (0..n)
            .filter(|&j| j == i || (row[j] && reach[j][i]))
            .map(|j| names[j].1.as_str())
            .collect();
        if circle.len() > 1 && seen.insert(circle.clone()) {
            bad.push(format!("a circle of rooms: {}", circle.join(", ")));
        }
    }
    bad
}

#[test]
fn imports_follow_the_floors() {
    let files = read_sources();
    let imports = room_imports(&files);
    let edges: usize = imports.values().map(BTreeMap::len).sum();
    assert!(edges >= 60, "the scan found only {edges} room-to-room imports");
    let bad = floor_violations(&files, FLOORS);
    assert!(bad.is_empty(), "the floors do not hold:\n{}", bad.join("\n"));
}

#[test]
fn the_floor_scan_catches_an_upward_import_and_a_circle() {
    let file = |name: &str, krate: Crate, module: &[&str], text: &str| Source {
        name: name.to_owned(),
        krate,
        module: module.iter().map(|s| (*s).to_owned()).collect(),
        text: text.to_owned(),
    };
    let floors = [("low", 0), ("mid", 1), ("high", 10)];
    let fine = [
        file(
            "high.rs",
            Crate::Edges,
            &["high"],
            "use crate::mid::X;\nuse keepsight_core::low::Y;",
        ),
        file(
            "mid.rs",
            Crate::Core,
            &["mid"],
            "use crate::low::{self, Z}; // crate::high::W",
        ),
        file(
            "low.rs",
            Crate::Core,
            &["low"],
            "#[cfg(test)]\nmod tests { use super::*; }",
        ),
    ];
    assert!(floor_violations(&fine, &floors).is_empty());
    let upward = [
        file("low.rs", Crate::Core, &["low"], "fn f() { crate::mid::g() }"),
        file("mid.rs", Crate::Core, &["mid"], ""),
    ];
    let found = floor_violations(&upward, &floors);
    assert_eq!(found, ["low.rs: `low` (floor 0) imports `mid` (floor 1), upwards"]);
    let circle = [
        file(
            "a.rs",
            Crate::Core,
            &["low", "a"],
            "use super::b::X; use crate::mid::Y;",
        ),
        file("mid.rs", Crate::Core, &["mid"], "use crate::high::Z;"),
        file("high.rs", Crate::Core, &["high"], "use crate::low::a::W;"),
    ];
    let same_floor = [("low", 0), ("mid", 0), ("high", 0)];
    let found = floor_violations(&circle, &same_floor);
    assert_eq!(found, ["a circle of rooms: high, low, mid"], "{found:?}");
    let pair = [
        file("a.rs", Crate::Core, &["low"], "use crate::mid::Y;"),
        file("b.rs", Crate::Core, &["mid"], "use crate::low::Z;"),
    ];
    let found = floor_violations(&pair, &same_floor);
    assert_eq!(
        found,
        [
            "rooms that import each other: low <-> mid",
            "a circle of rooms: low, mid"
        ],
        "{found:?}"
    );
    let unknown = [file("new.rs", Crate::Edges, &["new"], "use crate::low::X;")];
    assert_eq!(
        floor_violations(&unknown, &floors),
        ["room `new` (Edges) has no floor in the table"]
    );
}

/// `docs/ARCHITECTURE.md` draws the floors between two markers, one floor
/// per line, top first: the floor's number, its rooms, then (after two or
/// more spaces) a description. The drawing and [`FLOORS`] must agree.
#[test]
fn the_architecture_doc_draws_the_same_floors() {
    let doc = std::fs::read_to_string(root().join("docs/ARCHITECTURE.md")).unwrap();
    let start = doc
        .find("<!-- floors -->")
        .expect("ARCHITECTURE.md has no <!-- floors --> marker");
    let end = doc
        .find("<!-- /floors -->")
        .expect("ARCHITECTURE.md has no <!-- /floors --> marker");
    let mut drawn = BTreeSet::new();
    for line in doc[start..end].lines() {
        let line = line.trim_start();
        let Some((number, rest)) = line.split_once(' ') else {
            continue;
        };
        let Ok(floor) = number.parse::<u32>() else { continue };
        let rooms = rest.trim_start().split("  ").next().unwrap_or("");
        for room in rooms.split_whitespace() {
            drawn.insert((room.to_owned(), floor));
        }
    }
    let table: BTreeSet<(String, u32)> = FLOORS.iter().map(|(r, f)| ((*r).to_owned(), *f)).collect();
    assert_eq!(
        drawn, table,
        "docs/ARCHITECTURE.md's floors differ from tests/it/layering.rs"
    );
}

/// No two files of a crate import each other (`a.rs` naming `crate::b`
/// while `b.rs` names `crate::a`, or the same through `super::`): the shared
/// piece goes down into a third file both import, so the one-way flow holds
/// inside each room too. A path counts for the longest module prefix that
/// is a file; the crate roots (`lib.rs`), which only declare and re-export,
/// are left out. It does not see a parent naming its child by a bare
/// relative path.
#[test]
fn no_two_files_import_each_other() {
    let files = read_sources();
    let mut circles = Vec::new();
    let mut found = 0;
    for krate in [Crate::Core, Crate::Edges] {
        let mine: Vec<&Source> = files
            .iter()
            .filter(|f| f.krate == krate && !f.module.is_empty())
            .collect();
        let modules: Vec<Vec<String>> = mine.iter().map(|f| f.module.clone()).collect();
        let imports: Vec<_> = mine
            .iter()
            .map(|f| imported_files(&f.text, &f.module, &modules))
            .collect();
        found += imports.iter().map(BTreeSet::len).sum::<usize>();
        for (i, a) in modules.iter().enumerate() {
            for b in &imports[i] {
                for j in (0..modules.len()).filter(|&j| &modules[j] == b) {
                    if i < j && imports[j].contains(a) {
                        circles.push(format!("{} <-> {}", mine[i].name, mine[j].name));
                    }
                }
            }
        }
    }
    assert!(found > 50, "the scan found almost no imports");
    assert!(
        circles.is_empty(),
        "files that import each other:\n{}",
        circles.join("\n")
    );
}

#[test]
fn the_circle_scan_reads_groups_and_super() {
    let modules: Vec<Vec<String>> = [vec!["a"], vec!["a", "b"], vec!["a", "c"], vec!["d"]]
        .iter()
        .map(|m| m.iter().map(|s| (*s).to_owned()).collect())
        .collect();
    let own = &modules[1];
    let found = imported_files(
        "use crate::{d::X, a::c::{self, Y}};\nuse super::Z; // crate::a::b is me\nfn f() { crate::a::b::g() }\n#[cfg(test)]\nmod tests { use super::*; }",
        own,
        &modules,
    );
    let names: Vec<String> = found.iter().map(|m| m.join("::")).collect();
    assert_eq!(names, ["a", "a::c", "d"]);
}
