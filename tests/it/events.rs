//! A recording with every kind of event, made by a real station on
//! loopback: the session a station records when a vehicle it stands by for
//! is taken over and handed back, and a vehicle it owns is patched,
//! paused, fed bad frames, restarts its clock, goes uncommanded, stale,
//! alive again and is forgotten. The recording is exported to MCAP and read
//! back by Foxglove's `mcap` reader with the standard `jsonschema`
//! validator (`tests/py/mcap_check.py`), which also holds the native lines
//! against the committed `docs/schemas/record.schema.json`; and a
//! recording made the same way by the station as it was before the events
//! were typed (`tests/data/recording-v1.jsonl`) still reads, maps onto
//! today's kinds and replays to its own commands.
//!
//! What a double could not show: the kinds come from the station's real
//! tasks, ticks and Zenoh callbacks (a standby's takeover is driven by
//! what the vehicle's states say, a forget by the station's own clock),
//! and the checker is a reader this project did not write.

use crate::util::net::unique_prefix;
use crate::util::process::exe;
use crate::util::skip;
use crate::util::station::{RawVehicle, pixels_msg, start_station, state_msg};
use keepsight::control::event::{EntryKind, Event, LinkChange};
use keepsight::record::{self, Entry};
use keepsight::session::SessionParams;
use keepsight::wire::ownership::Roster;
use keepsight::wire::{self, State};
use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// The fixture: a recording of [`drive_every_kind`] made by the station
/// before its events were typed (`link` carried restarts, the uncommanded
/// rule and ownership; the other kinds had today's shapes).
const FIXTURE: &str = "tests/data/recording-v1.jsonl";

/// One pass of a hand-driven vehicle, seconds: a state every pass, a frame
/// every second one (25 Hz and 12.5 Hz: a small recording).
const PASS_S: f64 = 0.04;

/// `passes` passes of `v`: states as `report` shapes them, frames (on
/// every other pass of the vehicle's clock) when `frames`.
async fn fly(v: &mut RawVehicle, passes: usize, frames: bool, report: impl Fn(&mut State)) {
    for _ in 0..passes {
        v.t += PASS_S;
        let mut s = state_msg(v.t);
        report(&mut s);
        v.put_raw(v.keys.state(&v.id), wire::encode(&s)).await;
        if frames && (v.t / PASS_S).round() as u64 % 2 == 1 {
            v.seq += 1;
            let p = pixels_msg(v.t - 0.005, v.seq, true);
            v.put_raw(v.keys.pixels(&v.id), wire::encode(&p)).await;
        }
        tokio::time::sleep(Duration::from_secs_f64(PASS_S)).await;
    }
}

/// A `config` request to the station for vehicle `id` (a patch, a pause);
/// whether it was accepted.
async fn configure(session: &zenoh::Session, v: &RawVehicle, body: &str) -> bool {
    let Ok(replies) = session
        .get(v.keys.config(&v.id))
        .payload(body.to_owned())
        .timeout(Duration::from_secs(3))
        .await
    else {
        return false;
    };
    matches!(
        tokio::time::timeout(Duration::from_secs(4), replies.recv_async()).await,
        Ok(Ok(r)) if r.result().is_ok()
    )
}

/// The first of `uav1`, `uav2`, ... whose first station by the ownership
/// rule among `stations` is `first`.
fn vehicle_owned_by(first: &str, stations: &[&str]) -> String {
    let roster = Roster::of(stations.iter().copied());
    (1..1000)
        .map(|k| format!("uav{k}"))
        .find(|id| roster.order(id).first() == Some(&first))
        .expect("some id is owned by each station")
}

/// Drive a recording station (`ground`, recording into `rec`) through
/// every kind of event. A second station, `alpha`, is only a liveliness
/// token: the vehicle it owns reports alpha's commands, then none (alpha
/// silent: `ground`, its heir, takes command), then alpha's again with a
/// higher term (`ground` hands back).
async fn drive_every_kind(rec: &Path) {
    let prefix = unique_prefix("kinds");
    let (station, _fleet, endpoint) = start_station(&prefix, |c| {
        c.record_dir = Some(rec.to_owned());
        c.forget_stale_s = 1.0;
        // As the simulator: the solver stops on its iteration limits, so
        // the recording replays to the same commands.
        c.params.solver.deadline_us = 1_000_000;
    })
    .await;
    let client = SessionParams::connecting_to(&endpoint);
    let session = client.open().await.unwrap();
    let keys = keepsight::wire::keys::Keys::new(&prefix).unwrap();
    let _alpha = session
        .liveliness()
        .declare_token(keys.station_alive("alpha"))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;

    // Owned by alpha; ground stands by, takes over, hands back.
    let mut a = RawVehicle::new(&client, &prefix, &vehicle_owned_by("alpha", &["ground", "alpha"])).await;
    let alpha = |seq: Option<u64>, term: u64| {
        move |s: &mut State| {
            s.cmd_station = Some("alpha".to_owned());
            s.cmd_term = Some(term);
            s.cmd_seq = seq;
        }
    };
    for k in 0..15 {
        fly(&mut a, 1, true, alpha(Some(k), 1)).await;
    }
    fly(&mut a, 20, true, alpha(Some(14), 1)).await;
    for k in 15..35 {
        fly(&mut a, 1, true, alpha(Some(k), u64::MAX / 2)).await;
    }

    // Owned by ground.
    let mut b = RawVehicle::new(&client, &prefix, &vehicle_owned_by("ground", &["ground", "alpha"])).await;
    fly(&mut b, 25, true, |_| {}).await;
    assert!(configure(&session, &b, r#"{"perception":{"desired_radius_m":75.0}}"#).await);
    assert!(configure(&session, &b, r#"{"paused":true}"#).await);
    fly(&mut b, 8, true, |_| {}).await;
    assert!(configure(&session, &b, r#"{"paused":false}"#).await);
    for _ in 0..3 {
        b.put_raw(b.keys.pixels(&b.id), b"{\"schema\":1,\"t\":\"soon\"}".to_vec())
            .await;
    }
    fly(&mut b, 30, true, |_| {}).await;
    // The vehicle restarts: its clock and its frames' seq start again.
    (b.t, b.seq) = (0.0, 0);
    fly(&mut b, 20, true, |_| {}).await;
    // States only: no frame to answer, so no command within valid_ms.
    fly(&mut b, 20, false, |_| {}).await;
    fly(&mut b, 10, true, |_| {}).await;
    // Silent for 1.4 s: stale; back; silent again until forgotten.
    tokio::time::sleep(Duration::from_millis(1400)).await;
    fly(&mut b, 10, true, |_| {}).await;
    tokio::time::sleep(Duration::from_millis(2600)).await;

    drop(a);
    session.close().await.unwrap();
    station.shutdown().await;
}

/// The kinds of `entries`, and the link changes among them.
fn kinds(entries: &[Entry]) -> (BTreeSet<EntryKind>, BTreeSet<String>) {
    let kinds = entries.iter().map(Entry::kind).collect();
    let links = entries
        .iter()
        .filter_map(|e| match &e.event {
            Event::Link(l) => Some(format!("{:?}", l.link)),
            _ => None,
        })
        .collect();
    (kinds, links)
}

/// `keepsight export --mcap` of `rec`, read back by `mcap_check.py`;
/// panics naming what the checker found.
fn export_and_check(rec: &Path, dir: &Path) -> serde_json::Value {
    let mcap = dir.join("out.mcap");
    let out = Command::new(exe())
        .args(["export", "--mcap"])
        .arg(&mcap)
        .arg(rec)
        .output()
        .unwrap();
    assert!(out.status.success(), "export: {}", String::from_utf8_lossy(&out.stderr));
    let check = Command::new("python3")
        .arg(crate::util::root().join("tests/py/mcap_check.py"))
        .arg("--mcap")
        .arg(&mcap)
        .arg("--recording")
        .arg(rec)
        .arg("--record-schema")
        .arg(crate::util::root().join("docs/schemas/record.schema.json"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&check.stdout).into_owned();
    assert!(
        check.status.success(),
        "mcap_check.py: {stdout}{}",
        String::from_utf8_lossy(&check.stderr)
    );
    serde_json::from_str(&stdout).unwrap()
}

/// Every kind this version writes is in a live session's recording, and
/// its MCAP export validates, message by message, against the schemas it
/// carries (and each native line against `record.schema.json`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_of_every_kind_exports_to_mcap_that_validates_against_its_schemas() {
    if skip::without_python("events::a_recording_of_every_kind_exports", &["mcap", "jsonschema"]) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    drive_every_kind(&rec).await;
    if let Some(keep) = std::env::var_os("KEEPSIGHT_KEEP_RECORDING") {
        for f in record::recording_files(&rec).unwrap() {
            std::fs::copy(&f, Path::new(&keep).join(f.file_name().unwrap())).unwrap();
        }
    }
    let entries = record::read_all(&rec).unwrap();
    let (found, links) = kinds(&entries);
    let missing: Vec<_> = EntryKind::WRITTEN.iter().filter(|k| !found.contains(k)).collect();
    assert!(missing.is_empty(), "kinds never recorded: {missing:?}");
    for l in [LinkChange::Alive, LinkChange::Stale, LinkChange::Forgotten] {
        assert!(links.contains(&format!("{l:?}")), "no `{l:?}` link entry: {links:?}");
    }
    let report = export_and_check(&rec, dir.path());
    eprintln!("every kind: {} entries; mcap_check: {report}", entries.len());
    let schemas = report["schemas"].as_array().unwrap();
    for k in EntryKind::WRITTEN {
        assert!(
            schemas.iter().any(|s| s == k.schema_name()),
            "no channel with schema {}: {report}",
            k.schema_name()
        );
    }
}

/// A recording made by the station before its events were typed
/// ([`FIXTURE`]: [`drive_every_kind`] on that station, committed as it
/// wrote it) reads: every kind of today's is in it, mapped from the old
/// shapes; it replays through today's loop to the commands that station
/// published; and written again by today's recorder it exports to MCAP
/// that validates.
#[test]
fn a_recording_made_before_the_typed_events_reads_and_replays() {
    let path = crate::util::root().join(FIXTURE);
    let text = std::fs::read_to_string(&path).unwrap();
    // The old shapes are there to be mapped: a `link` entry naming each of
    // the kinds that were folded into it (read here as plain JSON).
    let lines: Vec<serde_json::Value> = text.lines().skip(1).map(|l| serde_json::from_str(l).unwrap()).collect();
    for key in ["restarted", "uncommanded", "owner", "commanding"] {
        assert!(
            lines
                .iter()
                .any(|l| l["kind"] == "link" && l["payload"].get("link").is_some() && l["payload"].get(key).is_some()),
            "the fixture has no old `link` entry with `{key}`"
        );
    }
    let entries = record::read_all(&path).unwrap();
    let (found, links) = kinds(&entries);
    // `change` came after the fixture: its changes are in `params` and `paused`.
    let missing: Vec<_> = EntryKind::WRITTEN
        .iter()
        .filter(|k| !found.contains(k) && **k != EntryKind::Change)
        .collect();
    assert!(missing.is_empty(), "kinds not read from the fixture: {missing:?}");
    assert!(!found.contains(&EntryKind::Other), "an entry read as unknown");
    assert_eq!(links.len(), 3, "{links:?}");

    let replayed = keepsight::control::replay::commands(entries.iter().map(Entry::timed)).unwrap();
    assert_eq!(replayed.len(), 2, "{replayed:?}");
    // The vehicle the station owned replays to its 48 recorded commands,
    // and the one it stood by for to its 7: it took it over from a silent
    // owner and handed it back when the vehicle applied the owner's
    // command of a higher term again.
    let own = vehicle_owned_by("ground", &["ground", "alpha"]);
    for (id, n) in [(own, 48), (vehicle_owned_by("alpha", &["ground", "alpha"]), 7)] {
        let v = replayed.iter().find(|v| v.id == id).unwrap();
        assert_eq!(v.recorded.len(), n, "{}", v.id);
        // Count, `seq`, `t` and mode equal, and the same arithmetic on the
        // same inputs (the recording holds each float as the station
        // decoded it).
        let worst = v.max_rate_difference().unwrap();
        assert!(worst <= 1e-9, "{}: rates differ by up to {worst} rad/s", v.id);
    }

    if skip::without_python(
        "events::a_recording_made_before_the_typed_events",
        &["mcap", "jsonschema"],
    ) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    {
        let r = record::Recorder::open(&rec, record::RecordConfig::default()).unwrap();
        for e in &entries {
            r.write(e).unwrap();
        }
    }
    let report = export_and_check(&rec, dir.path());
    assert_eq!(report["entries"], entries.len(), "{report}");
}
