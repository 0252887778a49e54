//! The station records every accepted message, every published command and
//! every control step: a real `keepsight demo` process records a session,
//! and the recording reads back whole.

use crate::util::net::free_tcp_port;
use keepsight::record::{self, EntryKind};
use std::collections::BTreeMap;
use std::process::Command;

#[test]
fn a_demo_session_is_recorded_and_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let listen = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let prefix = format!("rec{}", std::process::id());
    let out = Command::new(env!("CARGO_BIN_EXE_keepsight"))
        .args([
            "demo",
            "--headless",
            "--vehicles",
            "2",
            "--duration",
            "8",
            "--speed",
            "4",
        ])
        .args(["--listen", &listen, "--prefix", &prefix, "--json", "--record"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "demo failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let entries = record::read_all(dir.path()).unwrap();
    let mut count: BTreeMap<(String, String), u64> = BTreeMap::new();
    for e in &entries {
        *count.entry((e.id.clone(), format!("{:?}", e.kind))).or_default() += 1;
    }
    for id in ["uav1", "uav2"] {
        let n = |k: EntryKind| count.get(&(id.to_owned(), format!("{k:?}"))).copied().unwrap_or(0);
        let frames = report["vehicles"][id]["frames"].as_u64().unwrap();
        assert!(frames >= 100, "{id}: {frames} frames");
        // Every frame the station accepted is recorded, with its command and
        // its control step; a frame sent before the station knew the vehicle
        // may be missing.
        assert!(
            n(EntryKind::Pixels) + 5 >= frames,
            "{id}: {} pixels of {frames} frames",
            n(EntryKind::Pixels)
        );
        assert_eq!(
            n(EntryKind::Sample),
            n(EntryKind::Pixels),
            "{id}: a sample per accepted frame"
        );
        assert_eq!(
            n(EntryKind::Command),
            n(EntryKind::Pixels),
            "{id}: a command per accepted frame"
        );
        assert!(
            n(EntryKind::State) >= 2 * frames,
            "{id}: {} states",
            n(EntryKind::State)
        );
        assert_eq!(n(EntryKind::Vehicle), 1, "{id}");
    }
    let mut seqs: Vec<u64> = entries.iter().map(|e| e.seq).collect();
    seqs.sort_unstable();
    assert!(
        seqs.iter().enumerate().all(|(i, s)| *s == i as u64),
        "sequence numbers have gaps"
    );
}
