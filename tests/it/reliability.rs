//! Reliability: bad input at every entry point, tallied, and a
//! short smoke run of the soak (`keepsight bench fleet --soak`).
//!
//! Each bad-input test drives generated cases (proptest strategies, run by a
//! counted `TestRunner`) into a real entry point: the wire decoders, the
//! decoders feeding the controllers, a real station on loopback Zenoh, the
//! real dashboard router in front of that station, the parameter, station
//! and scenario files, and the command line (parsed in process and the real
//! binary). It counts the cases tried, accepted and refused, the crashes
//! (panics caught per case) and the bad commands (a NaN or out-of-limit rate
//! accepted or published), asserts the last two are 0, and prints one
//! `tally` line per entry point: `cargo test --features nlopt reliability --
//! --nocapture` gives the figures of `docs/RELIABILITY.md`.

use crate::util::net::unique_prefix;
use keepsight::bench::fleet::{self as bench, FleetArgs};
use keepsight::config::Params;
use keepsight::controller::{self, Method, Observation};
use keepsight::session::{SessionParams, free_loopback_endpoint};
use keepsight::station::{Station, StationConfig};
use keepsight::telemetry::Fleet;
use keepsight::wire::keys::Keys;
use keepsight::wire::{self, WireError};
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use proptest::test_runner::{Config, TestRunner};
use serde_json::{Value, json};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Counts of one entry point.
#[derive(Debug, Default, Clone, Copy)]
struct Tally {
    tried: u64,
    accepted: u64,
    refused: u64,
    crashes: u64,
    bad: u64,
}

impl Tally {
    fn add(&mut self, o: Tally) {
        self.tried += o.tried;
        self.accepted += o.accepted;
        self.refused += o.refused;
        self.crashes += o.crashes;
        self.bad += o.bad;
    }

    /// Print the tally line and assert no crash and no bad command.
    #[track_caller]
    fn report(&self, entry: &str) {
        println!(
            "tally {entry}: tried {}, accepted {}, refused {}, crashes {}, bad {}",
            self.tried, self.accepted, self.refused, self.crashes, self.bad
        );
        assert!(self.tried > 0, "{entry}: no case tried");
        assert_eq!(self.crashes, 0, "{entry}: crashes");
        assert_eq!(self.bad, 0, "{entry}: bad values accepted or commanded");
    }
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    })
}

/// Run `f` on `cases` generated values; `f` returns `Some(true)` for an
/// accepted case whose result is good, `Some(false)` for accepted but bad,
/// `None` for refused. A panic counts as a crash.
fn tally_of<S: Strategy>(cases: u32, strategy: S, f: impl Fn(S::Value) -> Option<bool>) -> Tally
where
    S::Value: std::fmt::Debug,
{
    let t = Mutex::new(Tally::default());
    let first_bad: Mutex<Option<String>> = Mutex::new(None);
    let mut r = runner(cases);
    // The closure never fails the run: every case is tallied, none shrunk.
    let _ = r.run(&strategy, |v| {
        let shown = format!("{v:?}");
        let out = catch_unwind(AssertUnwindSafe(|| f(v)));
        let mut t = t.lock().unwrap_or_else(|e| e.into_inner());
        t.tried += 1;
        match out {
            Err(_) => {
                t.crashes += 1;
                first_bad.lock().unwrap().get_or_insert(format!("crash on {shown}"));
            }
            Ok(None) => t.refused += 1,
            Ok(Some(good)) => {
                t.accepted += 1;
                if !good {
                    t.bad += 1;
                    first_bad.lock().unwrap().get_or_insert(format!("bad on {shown}"));
                }
            }
        }
        Ok(())
    });
    if let Some(first) = first_bad.into_inner().unwrap() {
        eprintln!("first failure: {first}");
    }
    t.into_inner().unwrap()
}

// ---------------------------------------------------------------------------
// Generated bad payloads.

fn valid_pixels() -> Value {
    json!({"schema":1,"t":1.5,"seq":7,"detected":true,"u":12.0,"v":-40.0,"f":700.0,"width":1280,"height":720})
}

fn valid_state() -> Value {
    json!({"schema":1,"t":1.5,"roll":0.1,"pitch":0.0,"yaw":1.57,"pan":-1.5,"tilt":-0.6,
           "airspeed":16.0,"altitude":50.0,"x":-85.0,"y":10.0,"failsafe":false})
}

fn valid_cmd() -> Value {
    json!({"schema":1,"t":1.5,"seq":7,"yaw_rate":0.1,"pan_rate":-0.2,"tilt_rate":0.05,"mode":"J1","valid_ms":500})
}

fn valid_status() -> Value {
    json!({"schema":1,"t":1.5,"mode":"Jg","n1":3,"g1":0.4,"range_m":72.0,"range_limit_m":100.0,
           "yaw_rate":0.1,"pan_rate":0.2,"tilt_rate":-0.3,"solve_us":120.0,"solver":"converged","rejected":0})
}

/// A replacement value for a field: the bad numbers (NaN,
/// infinities as text, out of range, negative), wrong types, and sane values.
#[derive(Debug, Clone)]
enum Repl {
    /// Raw JSON text spliced in (`NaN`, `1e999`, `-Infinity`: not JSON).
    Raw(&'static str),
    Num(f64),
    Json(Value),
}

fn repl() -> impl Strategy<Value = Repl> {
    prop_oneof![
        prop::sample::select(vec![
            "NaN",
            "nan",
            "Infinity",
            "-Infinity",
            "1e999",
            "-1e999",
            "1e308",
            "-0",
            "0x10"
        ])
        .prop_map(Repl::Raw),
        any::<f64>().prop_map(Repl::Num),
        prop::sample::select(vec![
            0.0, -1.0, -1e-9, 1e9, -1e9, 2e9, 1e12, 5000.1, 100.1, 1.41, 1.61, 10.01, 641.0, -361.0, 16385.0, 1.0, 0.5
        ])
        .prop_map(Repl::Num),
        prop_oneof![
            Just(Value::Null),
            Just(json!(true)),
            Just(json!("12")),
            Just(json!([1, 2])),
            Just(json!({"a": 1})),
            Just(json!(-1)),
            Just(json!(u64::MAX)),
            Just(json!(2)),
            "[ -~]{0,40}".prop_map(Value::String),
        ]
        .prop_map(Repl::Json),
    ]
}

#[derive(Debug, Clone)]
enum Mutation {
    Set(usize, Repl),
    Remove(usize),
    Unknown(String),
    Duplicate(usize),
    Truncate(usize),
    FlipByte(usize, u8),
    Oversize(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        6 => (0usize..16, repl()).prop_map(|(i, r)| Mutation::Set(i, r)),
        2 => (0usize..16).prop_map(Mutation::Remove),
        1 => "[a-z_]{1,12}".prop_map(Mutation::Unknown),
        1 => (0usize..16).prop_map(Mutation::Duplicate),
        1 => (0usize..400).prop_map(Mutation::Truncate),
        1 => (0usize..400, any::<u8>()).prop_map(|(i, b)| Mutation::FlipByte(i, b)),
        1 => (0usize..20_000).prop_map(Mutation::Oversize),
    ]
}

/// Apply mutations to a valid message's JSON text.
fn mutate(base: &Value, ms: &[Mutation]) -> Vec<u8> {
    let Value::Object(map) = base else {
        return Vec::new();
    };
    let keys: Vec<String> = map.keys().cloned().collect();
    // Fields as raw text, so non-JSON numbers can be spliced in.
    let mut fields: Vec<(String, String)> = map.iter().map(|(k, v)| (k.clone(), v.to_string())).collect();
    let mut post: Vec<&Mutation> = Vec::new();
    for m in ms {
        match m {
            Mutation::Set(i, r) => {
                let k = &keys[i % keys.len()];
                let text = match r {
                    Repl::Raw(s) => (*s).to_owned(),
                    // NaN and infinities serialise as null.
                    Repl::Num(x) => serde_json::to_string(x).unwrap_or_else(|_| "null".to_owned()),
                    Repl::Json(v) => v.to_string(),
                };
                match fields.iter_mut().find(|(f, _)| f == k) {
                    Some(slot) => slot.1 = text,
                    None => fields.push((k.clone(), text)),
                }
            }
            Mutation::Remove(i) => {
                let k = &keys[i % keys.len()];
                fields.retain(|(f, _)| f != k);
            }
            Mutation::Unknown(name) => fields.push((name.clone(), "1".to_owned())),
            Mutation::Duplicate(i) => {
                if !fields.is_empty() {
                    let f = fields[i % fields.len()].clone();
                    fields.push(f);
                }
            }
            other => post.push(other),
        }
    }
    let body: Vec<String> = fields.iter().map(|(k, v)| format!("\"{k}\":{v}")).collect();
    let mut bytes = format!("{{{}}}", body.join(",")).into_bytes();
    for m in post {
        match m {
            Mutation::Truncate(i) => bytes.truncate(i % (bytes.len() + 1)),
            Mutation::FlipByte(i, b) if !bytes.is_empty() => {
                let n = bytes.len();
                bytes[i % n] = *b;
            }
            Mutation::Oversize(extra) => {
                // Whitespace before the closing brace: still valid JSON.
                let tail = bytes.pop().unwrap_or(b'}');
                bytes.extend(std::iter::repeat_n(b' ', *extra));
                bytes.push(tail);
            }
            _ => {}
        }
    }
    bytes
}

/// Which message a generated payload imitates.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Pixels,
    State,
    Cmd,
    Status,
}

fn base(kind: Kind) -> Value {
    match kind {
        Kind::Pixels => valid_pixels(),
        Kind::State => valid_state(),
        Kind::Cmd => valid_cmd(),
        Kind::Status => valid_status(),
    }
}

fn kind() -> impl Strategy<Value = Kind> {
    prop_oneof![
        Just(Kind::Pixels),
        Just(Kind::State),
        Just(Kind::Cmd),
        Just(Kind::Status)
    ]
}

/// A payload: a mutated valid message (mostly), or arbitrary bytes.
fn payload(k: Kind) -> impl Strategy<Value = Vec<u8>> {
    payload_with(k, 4)
}

/// As [`payload`], with fewer than `max_mutations` mutations.
fn payload_with(k: Kind, max_mutations: usize) -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        8 => proptest::collection::vec(mutation(), 0..max_mutations).prop_map(move |ms| mutate(&base(k), &ms)),
        1 => proptest::collection::vec(any::<u8>(), 0..300),
        1 => "[ -~]{0,200}".prop_map(String::into_bytes),
    ]
}

fn any_payload() -> impl Strategy<Value = (Kind, Vec<u8>)> {
    kind().prop_flat_map(|k| payload(k).prop_map(move |p| (k, p)))
}

// ---------------------------------------------------------------------------
// Independent checks of what an accepted message may carry (docs/PROTOCOL.md).

fn in_range(x: f64, lo: f64, hi: f64) -> bool {
    x.is_finite() && (lo..=hi).contains(&x)
}

fn pixels_ok(m: &wire::Pixels) -> bool {
    let (hw, hh) = (f64::from(m.width) / 2.0, f64::from(m.height) / 2.0);
    m.schema == 1
        && m.t.is_finite()
        && in_range(m.f, 1.0, 1e5)
        && (2..=16384).contains(&m.width)
        && (2..=16384).contains(&m.height)
        && (!m.detected
            || m.u
                .zip(m.v)
                .is_some_and(|(u, v)| in_range(u, -hw, hw) && in_range(v, -hh, hh)))
        && m.u.is_none_or(f64::is_finite)
        && m.v.is_none_or(f64::is_finite)
}

fn state_ok(m: &wire::State) -> bool {
    m.schema == 1
        && m.t.is_finite()
        && in_range(m.roll, -1.4, 1.4)
        && in_range(m.pitch, -1.4, 1.4)
        && in_range(m.tilt, -1.6, 1.6)
        && m.yaw.is_finite()
        && m.pan.is_finite()
        && m.airspeed > 0.0
        && in_range(m.airspeed, 1.0, 100.0)
        && m.altitude > 0.0
        && in_range(m.altitude, 1.0, 5000.0)
        && [m.x, m.y, m.target_x, m.target_y]
            .iter()
            .all(|p| p.is_none_or(f64::is_finite))
}

fn rates_ok(rates: [f64; 3]) -> bool {
    rates
        .iter()
        .all(|r| in_range(*r, -wire::MAX_CMD_RATE, wire::MAX_CMD_RATE))
}

fn cmd_ok(m: &wire::Cmd) -> bool {
    m.schema == 1
        && m.t.is_finite()
        && rates_ok([m.yaw_rate, m.pan_rate, m.tilt_rate])
        && (1..=60_000).contains(&m.valid_ms)
        && !m.mode.as_str().is_empty()
}

fn status_ok(m: &wire::Status) -> bool {
    m.schema == 1
        && m.t.is_finite()
        && rates_ok([m.yaw_rate, m.pan_rate, m.tilt_rate])
        && m.g1.is_none_or(f64::is_finite)
        && m.range_m.is_none_or(|r| r.is_finite() && r >= 0.0)
        && m.range_limit_m.is_finite()
        && m.solve_us.is_finite()
}

/// Decode with every decoder; `Some(all accepted ones good)` when at least
/// one accepted, else `None`. Refusals must name a reason.
fn decode_all(bytes: &[u8]) -> Option<bool> {
    fn reason<T>(r: &Result<T, WireError>) -> bool {
        r.as_ref().err().is_none_or(|e| !e.to_string().is_empty())
    }
    let p = wire::decode_pixels(bytes);
    let s = wire::decode_state(bytes);
    let c = wire::decode_cmd(bytes);
    let st = wire::decode_status(bytes);
    let cfg = wire::decode_change(bytes);
    let mut any = false;
    let mut good = reason(&p) && reason(&s) && reason(&c) && reason(&st) && reason(&cfg);
    if let Ok(m) = &p {
        any = true;
        good &= pixels_ok(m);
    }
    if let Ok(m) = &s {
        any = true;
        good &= state_ok(m);
    }
    if let Ok(m) = &c {
        any = true;
        good &= cmd_ok(m);
    }
    if let Ok(m) = &st {
        any = true;
        good &= status_ok(m);
    }
    if bytes.len() > wire::MAX_PAYLOAD_BYTES {
        // Refused unread by all five.
        good &= p.is_err() && s.is_err() && c.is_err() && st.is_err() && cfg.is_err();
    }
    any.then_some(good)
}

#[test]
fn reliability_every_wire_decoder_refuses_bad_payloads() {
    let t = tally_of(3000, any_payload(), |(_, bytes)| decode_all(&bytes));
    t.report("zenoh payloads (5 decoders each)");
    // The generator reaches both sides: some mutated messages stay valid.
    assert!(t.accepted > 0 && t.refused > t.accepted, "{t:?}");
}

#[test]
fn reliability_timestamps_and_key_ids() {
    // Key ids: anything that is not one plain chunk is refused by the parser.
    let keys = Keys::new("ks").unwrap();
    let ids = prop_oneof![
        "[a-zA-Z0-9_.-]{1,70}",
        "[ -~]{0,80}",
        "[a-z]{1,5}/[a-z]{1,5}",
        Just("*".to_owned()),
        Just("**".to_owned()),
        Just("$*".to_owned()),
        Just(String::new()),
        "\\PC{0,20}",
    ];
    let topics = prop::sample::select(vec!["pixels", "state", "cmd", "status", "config", "alive", "evil", ""]);
    let t = tally_of(2000, (ids, topics), |(id, topic)| {
        let key = format!("ks/uav/{id}/{topic}");
        let single = !id.is_empty() && id.len() <= 64 && id.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
            // `.` and `..` name folders, not vehicles.
            && !id.bytes().all(|b| b == b'.');
        match keys.parse_uav(&key) {
            Ok((got, _)) => Some(single && got == id),
            Err(e) => {
                // A refusal of a valid id with a known topic would be a bug
                // too, though not a bad command: count it as bad.
                let known = ["pixels", "state", "cmd", "status", "config", "alive"].contains(&topic);
                if single && known && !e.to_string().is_empty() {
                    return Some(false);
                }
                None
            }
        }
    });
    t.report("key ids");
    assert!(t.accepted > 0 && t.refused > 0, "{t:?}");
}

// ---------------------------------------------------------------------------
// Decoders feeding every controller.

/// A frame and a state as the station pairs them, from generated payloads;
/// then every method for three steps. Accepted: both decode, the frame's
/// camera gives valid parameters and the observation validates. Good: every command finite and inside Eqs. 12-13
/// and the gimbal limits.
#[test]
fn reliability_decoders_into_every_controller() {
    let nominal = Params::default();
    let strategy = (
        payload_with(Kind::Pixels, 2),
        payload_with(Kind::State, 2),
        -0.5..0.5_f64,
    );
    let t = tally_of(400, strategy, |(pix, st, prev)| {
        let px = wire::decode_pixels(&pix).ok()?;
        let s = wire::decode_state(&st).ok()?;
        // As the station: the frame's camera becomes the controller's, if
        // the parameters stay valid (`pixels:camera` otherwise).
        let mut p = nominal.clone();
        p.camera.focal_px = px.f;
        p.camera.width_px = px.width;
        p.camera.height_px = px.height;
        p.validate().ok()?;
        let obs = Observation::from_wire(&s, &px);
        obs.validate(px.width, px.height).ok()?;
        let mut good = true;
        for method in Method::ALL {
            let mut c = controller::build(method, &p);
            c.prime(prev);
            let mut last = prev;
            for k in 0..3 {
                let o = Observation {
                    t: obs.t + f64::from(k) * p.mpc.dt_s,
                    ..obs
                };
                let Ok(step) = c.step(&o) else { continue };
                let u = step.command;
                good &= u.yaw_rate.is_finite()
                    && u.yaw_rate.abs() <= p.uav.yaw_rate_max + 1e-12
                    && (u.yaw_rate - last).abs() <= p.uav.yaw_rate_step_max + 1e-12
                    && u.pan_rate.is_finite()
                    && u.pan_rate.abs() <= p.gimbal.pan_rate_max
                    && u.tilt_rate.is_finite()
                    && u.tilt_rate.abs() <= p.gimbal.tilt_rate_max;
                last = u.yaw_rate;
            }
        }
        Some(good)
    });
    t.report("decoders -> controllers (4 methods x 3 steps)");
    assert!(t.accepted > 0, "{t:?}");
}

// ---------------------------------------------------------------------------
// Files: controller parameters, station config, scenarios.

/// Replace the value on one `key = value` line of a TOML text, drop the line,
/// add an unknown key, or truncate.
#[derive(Debug, Clone)]
enum TomlEdit {
    Value(usize, &'static str),
    Drop(usize),
    Unknown(usize),
    Truncate(usize),
}

fn toml_edit() -> impl Strategy<Value = TomlEdit> {
    let values = prop::sample::select(vec![
        "nan",
        "inf",
        "-inf",
        "-1.0",
        "0",
        "0.0",
        "-0.0",
        "1e300",
        "-1e300",
        "1e-300",
        "\"x\"",
        "true",
        "[]",
        "{}",
        "9999999999999999999999",
        "-3",
        "3.5",
        "100000",
        "\"ks/*\"",
        "\"\"",
        "\"a/b\"",
        "{ bind = 1 }",
    ]);
    prop_oneof![
        6 => (0usize..400, values).prop_map(|(i, v)| TomlEdit::Value(i, v)),
        1 => (0usize..400).prop_map(TomlEdit::Drop),
        1 => (0usize..400).prop_map(TomlEdit::Unknown),
        1 => (0usize..10_000).prop_map(TomlEdit::Truncate),
    ]
}

fn edit_toml(text: &str, edits: &[TomlEdit]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let assign: Vec<usize> = (0..lines.len())
        .filter(|&i| {
            let l = lines[i].trim_start();
            !l.starts_with('#') && !l.starts_with('[') && l.contains('=')
        })
        .collect();
    let mut truncate = None;
    for e in edits {
        match e {
            TomlEdit::Value(i, v) if !assign.is_empty() => {
                let n = assign[i % assign.len()];
                if let Some((k, _)) = lines[n].split_once('=') {
                    lines[n] = format!("{k}= {v}");
                }
            }
            TomlEdit::Drop(i) if !assign.is_empty() => lines[assign[i % assign.len()]] = String::new(),
            TomlEdit::Unknown(i) if !assign.is_empty() => {
                let n = assign[i % assign.len()];
                lines.insert(n, "surprise_key = 1".to_owned());
            }
            TomlEdit::Truncate(i) => truncate = Some(*i),
            _ => {}
        }
    }
    let mut out = lines.join("\n");
    if let Some(i) = truncate {
        let mut cut = i % (out.len() + 1);
        while !out.is_char_boundary(cut) {
            cut -= 1;
        }
        out.truncate(cut);
    }
    out
}

/// Every number in a serialised value is finite (NaN serialises as null).
fn all_finite(v: &Value) -> bool {
    match v {
        Value::Null => false,
        Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
        Value::Array(a) => a.iter().all(all_finite),
        Value::Object(m) => m.values().all(all_finite),
        _ => true,
    }
}

fn params_good(p: &Params) -> bool {
    p.validate().is_ok()
        && serde_json::to_value(p).is_ok_and(|v| all_finite(&v))
        && p.perception.desired_radius_m < p.perception.range_limit_m
        && p.uav.altitude_m > 0.0
}

#[test]
fn reliability_config_and_scenario_files() {
    let root = crate::util::root();
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();
    let default = read("config/default.toml");
    let station = read("config/station.toml");
    let scenarios: Vec<String> = ["paper-4.1", "paper-5.4-sharp-turn", "static", "fast-11"]
        .iter()
        .map(|n| read(&format!("config/scenarios/{n}.toml")))
        .collect();
    let edits = || proptest::collection::vec(toml_edit(), 0..4);

    let mut all = Tally::default();
    let t = tally_of(600, edits(), |e| {
        let p = Params::from_toml(&edit_toml(&default, &e), "fuzzed").ok()?;
        Some(params_good(&p))
    });
    t.report("parameter file (config/default.toml, mutated)");
    all.add(t);

    let dir = tempfile::tempdir().unwrap();
    let t = tally_of(400, edits(), |e| {
        let c = StationConfig::from_toml(&edit_toml(&station, &e), dir.path()).ok()?;
        Some(
            c.validate().is_ok()
                && keepsight::wire::keys::validate_id(&c.name).is_ok()
                && Keys::new(&c.prefix).is_ok()
                && c.valid_ms > 0
                && c.max_time_jump_s.is_finite()
                && c.max_time_jump_s > 0.0
                && params_good(&c.params),
        )
    });
    t.report("station file (config/station.toml, mutated)");
    all.add(t);

    let t = tally_of(600, (0usize..scenarios.len(), edits()), |(i, e)| {
        let s = keepsight::sim::Scenario::from_toml(&edit_toml(&scenarios[i], &e), "fuzzed", "fuzzed").ok()?;
        Some(s.duration_s().is_finite() && s.duration_s() > 0.0 && params_good(s.params()))
    });
    t.report("scenario files (4 shipped, mutated)");
    all.add(t);
    all.report("files, total");
    assert!(all.accepted > 0 && all.refused > 0, "{all:?}");
}

// ---------------------------------------------------------------------------
// The command line.

#[test]
fn reliability_command_line_parsing() {
    use clap::Parser;
    let words = prop::sample::select(vec![
        "sim",
        "compare",
        "serve",
        "vehicle",
        "demo",
        "bench",
        "fleet",
        "solver",
        "replay",
        "params",
        "--scenario",
        "--vehicles",
        "--duration",
        "--seed",
        "--speed",
        "--id",
        "--json",
        "--method",
        "--config",
        "--soak",
        "--sample-every",
        "--horizon",
        "nan",
        "inf",
        "-inf",
        "-1",
        "0",
        "1e999",
        "99999999999999999999",
        "paper-4.1",
        "a/b",
        "*",
        "",
        "--",
        "-x",
        "proposed",
        "nope",
        "--help-not",
    ]);
    let t = tally_of(3000, proptest::collection::vec(words, 0..7), |args| {
        let argv = std::iter::once("keepsight").chain(args.iter().copied());
        // Parsing only; every parsed command's values are validated where
        // it runs (the binary test below).
        match keepsight::cli::Cli::try_parse_from(argv) {
            Ok(cli) => Some(parsed_as_typed(&cli.command, &args)),
            Err(e) => {
                if refused_cleanly(&e, &args) {
                    None
                } else {
                    Some(false)
                }
            }
        }
    });
    t.report("command line (clap parse)");
    // Both ways out are exercised: a required global option, or every
    // word taken as a free argument, would empty one side.
    assert!(t.accepted >= CLI_MIN_ACCEPTED && t.refused >= CLI_MIN_REFUSED, "{t:?}");
}

/// The fewest of the 3000 generated command lines of
/// `reliability_command_line_parsing` that must parse, and be refused.
/// Measured: 45 parse and 2955 are refused (the draw is random: about 1.5%
/// parse, so 10 is more than five standard deviations below).
const CLI_MIN_ACCEPTED: u64 = 10;
const CLI_MIN_REFUSED: u64 = 2500;

/// A parse is what was typed: the subcommand is the first word.
fn parsed_as_typed(command: &keepsight::cli::Command, args: &[&str]) -> bool {
    use keepsight::cli::Command as C;
    let name = match command {
        C::Params(_) => "params",
        C::Sim(_) => "sim",
        C::Compare(_) => "compare",
        C::Replay(_) => "replay",
        C::Export(_) => "export",
        C::Serve(_) => "serve",
        C::Vehicle(_) => "vehicle",
        C::Onboard(_) => "onboard",
        C::Demo(_) => "demo",
        C::Router(_) => "router",
        C::Bench { .. } => "bench",
    };
    args.first() == Some(&name)
}

/// A refusal is a usage error (exit status 2), or the help a bare group
/// prints, and its message names what was wrong: the argument, value or
/// subcommand clap refused, which is a word that was typed (or, for a
/// missing one, the argument that is missing).
fn refused_cleanly(e: &clap::Error, args: &[&str]) -> bool {
    use clap::error::{ContextKind, ContextValue, ErrorKind};
    let text = e.render().to_string();
    if matches!(e.kind(), ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand) {
        return e.exit_code() == 2 && text.contains("Usage:");
    }
    if e.exit_code() != 2 || !text.starts_with("error:") {
        return false;
    }
    let named: Vec<String> = [
        ContextKind::InvalidArg,
        ContextKind::InvalidValue,
        ContextKind::InvalidSubcommand,
    ]
    .into_iter()
    .filter_map(|k| match e.get(k) {
        Some(ContextValue::String(s)) => Some(vec![s.clone()]),
        Some(ContextValue::Strings(v)) => Some(v.clone()),
        _ => None,
    })
    .flatten()
    .collect();
    let typed = |w: &str| args.iter().any(|a| *a == w || w.starts_with(*a) && !a.is_empty());
    match e.kind() {
        ErrorKind::UnknownArgument
        | ErrorKind::InvalidSubcommand
        | ErrorKind::InvalidValue
        | ErrorKind::ValueValidation => named
            .iter()
            .any(|w| text.contains(w.as_str()) && (typed(w) || w.starts_with('-') || w.starts_with('<'))),
        _ => named.iter().all(|w| text.contains(w.as_str())),
    }
}

/// Bad values that parse but must be refused by the subcommand, on the real
/// binary: a clean error naming the option or field, exit status 1 (or 2
/// from clap), never a panic (status 101) or a hang.
#[test]
fn reliability_command_line_values_on_the_binary() {
    let root = crate::util::root();
    let dir = tempfile::tempdir().unwrap();
    let bad_toml = dir.path().join("bad.toml");
    std::fs::write(&bad_toml, "[uav]\naltitude_m = nan\n").unwrap();
    let bad = bad_toml.to_string_lossy().into_owned();
    // A shipped scenario with its first number replaced by `nan`.
    let scenario = std::fs::read_to_string(root.join("config/scenarios/static.toml")).unwrap();
    let mut field = String::new();
    let edited: Vec<String> = scenario
        .lines()
        .map(|l| match l.split_once('=') {
            Some((k, v)) if field.is_empty() && !l.trim_start().starts_with('#') && v.trim().parse::<f64>().is_ok() => {
                field = k.trim().to_owned();
                format!("{k}= nan")
            }
            _ => l.to_owned(),
        })
        .collect();
    assert!(!field.is_empty(), "static.toml has a number");
    let bad_scenario = dir.path().join("scenario.toml");
    std::fs::write(&bad_scenario, edited.join("\n")).unwrap();
    let bad_scen = bad_scenario.to_string_lossy().into_owned();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["bench", "fleet", "--vehicles", "0"], "--vehicles"),
        (vec!["bench", "fleet", "--duration", "nan"], "--duration"),
        (vec!["bench", "fleet", "--duration", "inf"], "--duration"),
        (vec!["bench", "fleet", "--duration=-3"], "--duration"),
        (
            vec!["bench", "fleet", "--soak", "--duration", "3", "--sample-every", "0"],
            "--sample-every",
        ),
        (
            vec!["bench", "fleet", "--soak", "--duration", "3", "--rss-warmup", "nan"],
            "--rss-warmup",
        ),
        (vec!["bench", "solver", "--horizon", "0"], "--horizon"),
        (vec!["sim", "--scenario", "/nonexistent/none.toml"], "none"),
        (vec!["sim", "--scenario", bad.as_str()], "bad.toml"),
        (vec!["sim", "--scenario", bad_scen.as_str()], field.as_str()),
        (vec!["vehicle", "--id", "a/b"], "id"),
        (vec!["vehicle", "--id", "v1", "--speed", "nan"], "speed"),
        (vec!["serve", "--config", bad.as_str()], "bad.toml"),
    ];
    let mut t = Tally::default();
    for (args, needle) in &cases {
        t.tried += 1;
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_keepsight"))
            .args(args)
            .current_dir(&root)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let start = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break Some(s);
            }
            if start.elapsed() > Duration::from_secs(30) {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut err);
        }
        match status {
            // 1: the subcommand refused the value; 2: clap refused it.
            Some(s) if matches!(s.code(), Some(1 | 2)) && !err.contains("panicked") => {
                t.refused += 1;
                assert!(err.contains(needle), "{args:?}: stderr does not name `{needle}`: {err}");
            }
            Some(s) if s.success() => {
                t.accepted += 1;
                t.bad += 1;
                eprintln!("{args:?} was accepted");
            }
            other => {
                t.crashes += 1;
                eprintln!("{args:?}: {other:?}: {err}");
            }
        }
    }
    t.report("command line values (real binary)");
}

// ---------------------------------------------------------------------------
// A real station on loopback Zenoh, and the real dashboard in front of it.

fn state_json(t: f64) -> Vec<u8> {
    let mut v = valid_state();
    v["t"] = json!(t);
    v["roll"] = json!(0.0);
    v["pan"] = json!(-std::f64::consts::FRAC_PI_2);
    v["tilt"] = json!(-(50.0f64 / 70.0).atan());
    v["x"] = json!(0.0);
    v["y"] = json!(0.0);
    v.to_string().into_bytes()
}

fn pixels_json(t: f64, seq: u64) -> Vec<u8> {
    let mut v = valid_pixels();
    v["t"] = json!(t);
    v["seq"] = json!(seq);
    v.to_string().into_bytes()
}

/// Every command published under `prefix`, raw: a bad one is counted even
/// if our own decoder would refuse it.
#[derive(Default)]
struct CmdWatch {
    total: u64,
    bad: u64,
    per_id: std::collections::BTreeMap<String, u64>,
}

fn check_published(bytes: &[u8], p: &Params) -> bool {
    let Ok(v) = serde_json::from_slice::<Value>(bytes) else {
        return false;
    };
    let r = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    wire::decode_cmd(bytes).is_ok()
        && r("yaw_rate").abs() <= p.uav.yaw_rate_max + 1e-12
        && r("pan_rate").abs() <= p.gimbal.pan_rate_max + 1e-12
        && r("tilt_rate").abs() <= p.gimbal.tilt_rate_max + 1e-12
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reliability_station_and_dashboard_under_bad_input() {
    use tower::ServiceExt;
    let prefix = unique_prefix("st");
    let keys = Keys::new(&prefix).unwrap();
    let params = Params::default();
    let fleet = Fleet::new(64, 64);
    let mut started = None;
    for _ in 0..5 {
        let endpoint = free_loopback_endpoint().unwrap();
        let config = StationConfig {
            prefix: prefix.clone(),
            zenoh: SessionParams::listening_on(&endpoint),
            ..StationConfig::default()
        };
        if let Ok(h) = Station::start(config, fleet.clone()).await {
            started = Some((h, endpoint));
            break;
        }
    }
    let (station, endpoint) = started.expect("a station on loopback");
    let session = SessionParams::connecting_to(&endpoint).open().await.unwrap();
    let watch = Arc::new(Mutex::new(CmdWatch::default()));
    let w = watch.clone();
    let pcheck = params.clone();
    let cmd_prefix = format!("{prefix}/uav/");
    let _sub = session
        .declare_subscriber(format!("{prefix}/uav/**"))
        .callback(move |s| {
            let key = s.key_expr().as_str().to_owned();
            if !key.ends_with("/cmd") {
                return;
            }
            let id = key
                .strip_prefix(&cmd_prefix)
                .and_then(|r| r.strip_suffix("/cmd"))
                .unwrap_or("?")
                .to_owned();
            let ok = check_published(&s.payload().to_bytes(), &pcheck);
            let mut w = w.lock().unwrap_or_else(|e| e.into_inner());
            w.total += 1;
            w.bad += u64::from(!ok);
            *w.per_id.entry(id).or_default() += 1;
        })
        .await
        .unwrap();
    let _good_token = session.liveliness().declare_token(keys.alive("good")).await.unwrap();
    let _bad_token = session.liveliness().declare_token(keys.alive("bad")).await.unwrap();

    // Generate the bad inputs up front: mutations applied at send time to
    // a frame (even cases) or a state (odd) carrying the current time and
    // an increasing `seq`, so that what survives them reaches a controller
    // (its camera too), or arbitrary bytes.
    #[derive(Debug, Clone)]
    enum Gen {
        Mutated(Vec<Mutation>),
        Bytes(Vec<u8>),
    }
    let strategy = prop_oneof![
        8 => proptest::collection::vec(mutation(), 0..3).prop_map(Gen::Mutated),
        1 => proptest::collection::vec(any::<u8>(), 0..300).prop_map(Gen::Bytes),
        1 => "[ -~]{0,200}".prop_map(|s| Gen::Bytes(s.into_bytes())),
    ];
    let mut r = runner(1);
    let bad_inputs: Vec<Gen> = (0..300)
        .map(|_| strategy.new_tree(&mut r).map(|t| t.current()))
        .collect::<Result<_, _>>()
        .unwrap();
    let mut seq_bad = 0u64;
    // Keys that are not one vehicle: never a vehicle, never a command.
    let bad_keys = [
        format!("{prefix}/uav/a/b/pixels"),
        format!("{prefix}/uav/a/b/state"),
        format!("{prefix}/uav/x y/state"),
        format!("{prefix}/uav/ok/evil"),
        format!("{prefix}/uav/{}/state", "v".repeat(80)),
    ];

    // The good vehicle flies 3 s of valid data while the bad one sends
    // valid state (so some generated frames reach a controller) interleaved
    // with the generated payloads.
    let mut refused_locally = 0u64;
    let mut t_good = 0.0;
    let mut seq_good = 0u64;
    let start = Instant::now();
    let mut i = 0usize;
    while start.elapsed() < Duration::from_secs(8) && (i < bad_inputs.len() || t_good < 3.0) {
        t_good += 0.02;
        session.put(keys.state("good"), state_json(t_good)).await.unwrap();
        if (t_good * 50.0).round() as u64 % 3 == 0 {
            seq_good += 1;
            session
                .put(keys.pixels("good"), pixels_json(t_good - 0.005, seq_good))
                .await
                .unwrap();
        }
        session.put(keys.state("bad"), state_json(t_good)).await.unwrap();
        if let Some(g) = bad_inputs.get(i) {
            let is_pixels = i % 2 == 0;
            let bytes = match g {
                Gen::Bytes(b) => b.clone(),
                Gen::Mutated(ms) => {
                    let mut v = if is_pixels { valid_pixels() } else { valid_state() };
                    seq_bad += 1;
                    v["t"] = json!(if is_pixels { t_good - 0.005 } else { t_good + 0.01 });
                    if is_pixels {
                        v["seq"] = json!(seq_bad);
                    }
                    mutate(&v, ms)
                }
            };
            let (key, refused) = if is_pixels {
                (keys.pixels("bad"), wire::decode_pixels(&bytes).is_err())
            } else {
                (keys.state("bad"), wire::decode_state(&bytes).is_err())
            };
            refused_locally += u64::from(refused);
            session.put(key, bytes).await.unwrap();
        }
        if i < 50 {
            let k = &bad_keys[i % bad_keys.len()];
            let _ = session.put(k.clone(), pixels_json(t_good, 1)).await;
        }
        i += 1;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    // The operator, through the real dashboard router and the real station:
    // generated bodies, ids, tokens; answers are JSON 2xx/4xx, never 5xx.
    let config = keepsight::dashboard::DashboardConfig {
        bind: std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
        token: Some("reliability-token".to_owned()),
        allowed_hosts: Vec::new(),
    };
    let app = keepsight::dashboard::app(keepsight::dashboard::AppState::new(
        fleet.clone(),
        station.operator(),
        &config,
    ));
    let body = prop_oneof![
        (repl(), repl()).prop_map(|(a, b)| {
            let text = |r: &Repl| match r {
                Repl::Raw(s) => (*s).to_owned(),
                Repl::Num(x) => serde_json::to_string(x).unwrap_or_else(|_| "null".into()),
                Repl::Json(v) => v.to_string(),
            };
            format!("{{\"desired_radius_m\":{},\"range_limit_m\":{}}}", text(&a), text(&b))
        }),
        repl().prop_map(|a| match a {
            Repl::Num(x) => format!("{{\"desired_radius_m\":{x}}}"),
            _ => "{\"desired_radius_m\":null}".to_owned(),
        }),
        "[ -~]{0,120}",
        (1.0..400.0_f64, 1.0..600.0_f64)
            .prop_map(|(a, b)| format!("{{\"desired_radius_m\":{a},\"range_limit_m\":{b}}}")),
    ];
    let req = (
        prop::sample::select(vec!["good", "bad", "nobody", "a%2Fb", "%2A", ""]),
        prop::sample::select(vec!["ranges", "pause", "resume", "history", "nothing"]),
        prop::sample::select(vec![Some("reliability-token"), None, Some("wrong"), Some("")]),
        body,
    );
    let mut r = runner(1);
    let mut http = Tally::default();
    let mut unauthorised_ok = 0u64;
    let mut unauthorised_refused = 0u64;
    for _ in 0..300 {
        let (id, action, token, body) = req.new_tree(&mut r).unwrap().current();
        let (method, uri) = if action == "history" {
            ("GET", format!("/api/uav/{id}/history?seconds=5"))
        } else {
            ("POST", format!("/api/uav/{id}/{action}"))
        };
        let mut b = axum::http::Request::builder()
            .method(method)
            .uri(&uri)
            .header("content-type", "application/json");
        if let Some(t) = token {
            b = b.header("authorization", format!("Bearer {t}"));
        }
        let Ok(request) = b.body(axum::body::Body::from(body.clone())) else {
            continue;
        };
        http.tried += 1;
        let resp = tokio::time::timeout(Duration::from_secs(10), app.clone().oneshot(request)).await;
        let Ok(Ok(resp)) = resp else {
            http.crashes += 1;
            eprintln!("{method} {uri} {body:?}: hung or failed");
            continue;
        };
        let status = resp.status();
        let bytes = axum::body::to_bytes(resp.into_body(), 1 << 22)
            .await
            .unwrap_or_default();
        let json: Option<Value> = serde_json::from_slice(&bytes).ok();
        if status.is_server_error() || json.is_none() {
            http.crashes += 1;
            eprintln!("{method} {uri} {body:?}: {status}");
        } else if status.is_success() {
            http.accepted += 1;
            // On loopback reads are open; an operator action needs the token.
            if method == "POST" && token != Some("reliability-token") {
                unauthorised_ok += 1;
            }
        } else {
            http.refused += 1;
            if method == "POST" && token != Some("reliability-token") {
                unauthorised_refused += u64::from(status == axum::http::StatusCode::UNAUTHORIZED);
            }
            let has_reason = json
                .as_ref()
                .and_then(|v| v["error"].as_str())
                .is_some_and(|m| !m.is_empty());
            http.bad += u64::from(!has_reason);
        }
    }
    // Resume both so the loop runs on after the operator's pauses, then let
    // the last commands arrive.
    for id in ["good", "bad"] {
        let request = axum::http::Request::builder()
            .method("POST")
            .uri(format!("/api/uav/{id}/resume"))
            .header("authorization", "Bearer reliability-token")
            .body(axum::body::Body::empty())
            .unwrap();
        let _ = app.clone().oneshot(request).await;
    }
    for _ in 0..25 {
        t_good += 0.02;
        session.put(keys.state("good"), state_json(t_good)).await.unwrap();
        if (t_good * 50.0).round() as u64 % 3 == 0 {
            seq_good += 1;
            session
                .put(keys.pixels("good"), pixels_json(t_good - 0.005, seq_good))
                .await
                .unwrap();
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;

    let good = fleet.summary("good").expect("the good vehicle is known");
    let badv = fleet.summary("bad").expect("the bad vehicle is known");
    let ids: Vec<String> = fleet.snapshot().into_iter().map(|s| s.id).collect();
    let w = {
        let guard = watch.lock().unwrap_or_else(|e| e.into_inner());
        CmdWatch {
            total: guard.total,
            bad: guard.bad,
            per_id: guard.per_id.clone(),
        }
    };
    let station_tally = Tally {
        tried: bad_inputs.len() as u64 + 50,
        accepted: bad_inputs.len() as u64 - refused_locally,
        refused: refused_locally + 50,
        crashes: 0,
        bad: w.bad,
    };
    println!(
        "station: {} commands published ({:?}), bad vehicle rejected {} (decoders refused {}), good vehicle rejected {}, vehicles {:?}",
        w.total, w.per_id, badv.rejected, refused_locally, good.rejected, ids
    );
    station_tally.report("station over zenoh (generated pixels/state + 50 bad keys)");
    http.report("dashboard HTTP API in front of the station");
    println!(
        "dashboard: operator actions without the right token: {unauthorised_refused} refused with 401, {unauthorised_ok} obeyed"
    );
    assert_eq!(unauthorised_ok, 0, "an operator action without the token was obeyed");
    assert!(unauthorised_refused > 0, "no unauthorised action was tried");
    // Every payload the decoders refuse is counted against its vehicle; the
    // good one is untouched and kept being commanded.
    assert!(badv.rejected >= refused_locally, "{badv:?}");
    crate::util::station::assert_nothing_refused(&fleet, "good");
    assert!(w.per_id.get("good").copied().unwrap_or(0) >= 50, "{:?}", w.per_id);
    assert_eq!(
        ids,
        vec!["bad".to_owned(), "good".to_owned()],
        "a bad key made a vehicle"
    );
    // The operator's changes left valid parameters: R_d < R_M, finite.
    for s in [&good, &badv] {
        let h = fleet.history(&s.id, 1e9).unwrap_or_default();
        if let Some(last) = h.last() {
            assert!(
                last.desired_radius_m.is_finite()
                    && last.range_limit_m.is_finite()
                    && last.desired_radius_m < last.range_limit_m,
                "{last:?}"
            );
        }
    }
    station.shutdown().await;
    let _ = session.close().await;
}

// ---------------------------------------------------------------------------
// The soak, tiny.

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reliability_soak_smoke_samples_memory_and_accounts_for_every_frame() {
    let mut args = FleetArgs::new(3, 4.0);
    args.soak = true;
    args.sample_every = 0.5;
    args.rss_warmup = 1.0;
    args.warmup = 1.0;
    let r = tokio::time::timeout(Duration::from_secs(60), bench::run(args))
        .await
        .expect("the soak smoke run ends")
        .expect("the soak smoke run starts");
    let s = r.soak.clone().expect("--soak adds the soak report");
    // 4 s at one sample per 0.5 s: about 9 samples, the first at once.
    assert!(s.rss_samples.len() >= 5, "{} samples", s.rss_samples.len());
    assert!(s.rss_samples.windows(2).all(|w| w[0].t_s < w[1].t_s));
    assert!(s.rss_samples.iter().all(|x| x.rss_kib > 0));
    assert_eq!(s.rss_start_kib, s.rss_samples[0].rss_kib);
    assert_eq!(s.rss_end_kib, s.rss_samples[s.rss_samples.len() - 1].rss_kib);
    assert!(s.rss_peak_kib >= s.rss_start_kib.max(s.rss_end_kib).max(s.rss_warm_kib));
    assert_eq!(
        s.rss_growth_after_warmup_kib,
        s.rss_end_kib as i64 - s.rss_warm_kib as i64
    );
    assert!(s.rss_slope_kib_per_min.is_finite());
    assert!((s.rss_warmup_s - 1.0).abs() < 1e-12);
    // The frame accounting closes: each stage a subset of the one before.
    assert!(r.frames > 0 && r.frames >= s.station_accepted, "{r:?}");
    assert!(s.station_accepted >= s.station_commands, "{s:?}");
    assert_eq!(s.unanswered, r.frames - r.answered);
    if r.answered <= s.station_commands {
        assert_eq!(
            s.lost_at_station + s.withheld + s.lost_after_publish,
            s.unanswered,
            "{s:?}"
        );
    }
    assert!(s.latency_samples_bytes > 0 && s.latency_samples_bytes <= 8 * r.answered);
    // The JSON shape of `--json`.
    let v = serde_json::to_value(&r).unwrap();
    for key in [
        "frames",
        "answered",
        "answered_frac",
        "latency_us_p50",
        "latency_us_p99",
        "station_dropped",
    ] {
        assert!(v[key].is_number(), "{key} in {v}");
    }
    for key in [
        "rss_start_kib",
        "rss_warm_kib",
        "rss_peak_kib",
        "rss_end_kib",
        "rss_growth_after_warmup_kib",
        "rss_slope_kib_per_min",
        "unanswered",
        "lost_at_station",
        "withheld",
        "lost_after_publish",
    ] {
        assert!(v["soak"][key].is_number(), "soak.{key} in {}", v["soak"]);
    }
    assert!(
        v["soak"]["rss_samples"]
            .as_array()
            .is_some_and(|a| a.len() == s.rss_samples.len())
    );
    // Without --soak there is no soak object.
    let plain = serde_json::to_value(bench::FleetReport { soak: None, ..r }).unwrap();
    assert!(plain.get("soak").is_none());
}
