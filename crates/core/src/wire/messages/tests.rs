//! The wire messages' tests: decoding, validation, bounds and round trips.

use super::*;
use crate::wire::MAX_REFUSAL_TEXT;
use proptest::prelude::*;

fn pixels() -> Pixels {
    Pixels {
        schema: 1,
        t: 1.5,
        seq: 7,
        detected: true,
        u: Some(12.0),
        v: Some(-40.0),
        f: 700.0,
        width: 1280,
        height: 720,
    }
}

fn state() -> State {
    State {
        schema: 1,
        t: 1.5,
        roll: 0.1,
        pitch: 0.0,
        yaw: 1.57,
        pan: -1.5,
        tilt: -0.6,
        airspeed: 16.0,
        altitude: 50.0,
        x: Some(-85.0),
        y: None,
        target_x: None,
        target_y: None,
        failsafe: Some(false),
        ground_vx: None,
        ground_vy: None,
        wind_x: None,
        wind_y: None,
        cmd_seq: Some(3),
        cmd_station: Some("ground".into()),
        cmd_term: Some(9),
        cmds_refused: Some(0),
        cmd_refusal: None,
        gimbal_control: None,
        rate_limits: Some([0.5, 1.5, 1.5]),
        autopilot_refused: None,
        autopilot_refusal: None,
    }
}

#[test]
fn only_one_json_object_is_a_message() {
    // serde alone would take a struct from an array of its fields.
    let array = serde_json::to_vec(&serde_json::json!([1, 1.5, 7, true, 40.0, -20.0, 700.0, 1280, 720])).unwrap();
    for bytes in [array.as_slice(), b" [1]", b"\"text\"", b"12", b""] {
        let e = decode_pixels(bytes).unwrap_err();
        assert!(e.to_string().contains("one JSON object"), "{e}");
    }
    assert!(decode_state(&encode(&state())).is_ok());
}

#[test]
fn an_error_naming_a_sent_field_cannot_forge_a_log_line() {
    let bytes = br#"{"schema":1,"evil\nWARN station: forged":1}"#;
    let e = decode_state(bytes).unwrap_err().to_string();
    assert!(!e.contains('\n'), "{e:?}");
    assert!(e.contains("evil\\nWARN"), "{e:?}");
    assert_eq!(printable("a\u{1b}[31mb\r"), "a\\u{1b}[31mb\\r");
    assert_eq!(printable("plain"), "plain");
}

#[test]
fn the_new_state_fields_come_in_pairs_and_old_states_still_decode() {
    let old = br#"{"schema":1,"t":1.5,"roll":0.1,"pitch":0.0,"yaw":1.57,"pan":-1.5,"tilt":-0.6,"airspeed":16.0,"altitude":50.0}"#;
    let s = decode_state(old).unwrap();
    assert_eq!(
        (s.ground_vx, s.wind_x, s.cmd_seq, s.cmds_refused),
        (None, None, None, None)
    );
    let mut half = state();
    half.wind_x = Some(3.0);
    assert!(matches!(half.validate(), Err(WireError::Missing("wind_y", _))));
    let mut bad = state();
    bad.cmd_station = Some("../etc".into());
    assert!(bad.validate().is_err());
    let old_cmd =
        br#"{"schema":1,"t":1.5,"seq":7,"yaw_rate":0.1,"pan_rate":0.0,"tilt_rate":0.0,"mode":"J1","valid_ms":500}"#;
    let c = decode_cmd(old_cmd).unwrap();
    assert_eq!((c.station.as_str(), c.term), ("", 0));
}

#[test]
fn bad_payloads_are_refused_naming_the_field() {
    let ok = encode(&pixels());
    assert_eq!(decode_pixels(&ok).unwrap(), pixels());
    let cases: &[(&str, &str)] = &[
        ("{", "malformed"),
        (
            r#"{"schema":2,"t":0,"seq":1,"detected":false,"f":700,"width":1280,"height":720}"#,
            "schema",
        ),
        (
            r#"{"t":0,"seq":1,"detected":false,"f":700,"width":1280,"height":720}"#,
            "schema",
        ),
        (
            r#"{"schema":1,"t":0,"seq":1,"detected":false,"f":700,"width":1280,"height":720,"zz":1}"#,
            "zz",
        ),
        (
            r#"{"schema":1,"t":0,"seq":1,"detected":true,"v":1,"f":700,"width":1280,"height":720}"#,
            "`u`",
        ),
        (
            r#"{"schema":1,"t":0,"seq":1,"detected":true,"u":900,"v":1,"f":700,"width":1280,"height":720}"#,
            "`u`",
        ),
        (
            r#"{"schema":1,"t":1e999,"seq":1,"detected":false,"f":700,"width":1280,"height":720}"#,
            "malformed",
        ),
        (
            r#"{"schema":1,"t":0,"seq":-1,"detected":false,"f":700,"width":1280,"height":720}"#,
            "malformed",
        ),
        (
            r#"{"schema":1,"t":0,"seq":1,"detected":false,"f":0,"width":1280,"height":720}"#,
            "`f`",
        ),
    ];
    for (text, needle) in cases {
        let e = decode_pixels(text.as_bytes()).unwrap_err().to_string();
        assert!(e.contains(needle), "{text}: {e}");
    }
    let big = vec![b' '; MAX_PAYLOAD_BYTES + 1];
    assert!(matches!(decode_pixels(&big), Err(WireError::TooLarge { .. })));
    let mut s = state();
    s.altitude = 0.0;
    assert!(decode_state(&encode(&s)).unwrap_err().to_string().contains("altitude"));
    let mut s = state();
    s.roll = f64::NAN; // serialises as null: a type error naming nothing but refused
    assert!(decode_state(&encode(&s)).is_err());
    assert!(s.validate().unwrap_err().to_string().contains("roll"));
    let mut s = state();
    s.gimbal_control = Some("yielded".to_owned());
    assert_eq!(
        decode_state(&encode(&s)).unwrap().gimbal_control.as_deref(),
        Some("yielded")
    );
    s.gimbal_control = Some("mine".to_owned());
    assert!(
        decode_state(&encode(&s))
            .unwrap_err()
            .to_string()
            .contains("gimbal_control")
    );
}

#[test]
fn an_autopilot_refusal_round_trips_and_a_bad_one_is_refused_naming_its_field() {
    // A `state` of today's contract has none: absent means none reported.
    let today = decode_state(&encode(&state())).unwrap();
    assert_eq!((today.autopilot_refused, today.autopilot_refusal), (None, None));
    let mut s = state();
    s.autopilot_refused = Some(3);
    s.autopilot_refusal = Some(AutopilotRefusal::new(
        "SET_MESSAGE_INTERVAL 30 at 50 Hz",
        511,
        2,
        "asked again at 40 Hz, granted",
    ));
    let bytes = encode(&s);
    let text = String::from_utf8(bytes.clone()).unwrap();
    let wire = r#""autopilot_refusal":{"request":"SET_MESSAGE_INTERVAL 30 at 50 Hz","command":511,"result":2,"answer":"asked again at 40 Hz, granted"}"#;
    assert!(text.contains(wire), "{text}");
    assert_eq!(decode_state(&bytes).unwrap(), s);
    let with = |field: &str, value: serde_json::Value| {
        let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        v["autopilot_refusal"][field] = value;
        decode_state(&serde_json::to_vec(&v).unwrap()).unwrap_err().to_string()
    };
    let long = "x".repeat(MAX_REFUSAL_TEXT + 1);
    for (field, value, needle) in [
        ("request", serde_json::json!(long), "autopilot_refusal.request"),
        ("request", serde_json::json!(""), "autopilot_refusal.request"),
        (
            "answer",
            serde_json::json!("granted\nWARN forged"),
            "autopilot_refusal.answer",
        ),
        ("answer", serde_json::json!("caf\u{e9}"), "autopilot_refusal.answer"),
        ("result", serde_json::json!(0), "autopilot_refusal.result"),
        ("result", serde_json::json!(256), "malformed"),
        ("command", serde_json::json!(65536), "malformed"),
        ("extra", serde_json::json!(1), "extra"),
    ] {
        let e = with(field, value.clone());
        assert!(e.contains(needle), "{field} = {value}: {e}");
        assert!(!e.contains('\n'), "{e:?}");
    }
    // A record without a count, or with a count of none, contradicts itself.
    let mut s2 = s.clone();
    for count in [Some(0), None] {
        s2.autopilot_refused = count;
        let e = decode_state(&encode(&s2)).unwrap_err().to_string();
        assert!(e.contains("autopilot_refused"), "{e}");
    }
    // A count alone is fine (a vehicle that keeps no record).
    s2.autopilot_refusal = None;
    s2.autopilot_refused = Some(7);
    assert_eq!(decode_state(&encode(&s2)).unwrap().autopilot_refused, Some(7));
}

/// serde_json's default float parser is within one ulp, not exact: compare
/// two messages field by field with a relative tolerance of 1e-14.
fn same<T: Serialize>(a: &T, b: &T) -> bool {
    fn eq(a: &serde_json::Value, b: &serde_json::Value) -> bool {
        use serde_json::Value as V;
        match (a, b) {
            (V::Number(x), V::Number(y)) => match (x.as_f64(), y.as_f64()) {
                (Some(x), Some(y)) => (x - y).abs() <= 1e-14 * x.abs().max(y.abs()),
                _ => x == y,
            },
            (V::Object(x), V::Object(y)) => {
                x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| eq(v, w)))
            }
            (V::Array(x), V::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(v, w)| eq(v, w)),
            _ => a == b,
        }
    }
    match (serde_json::to_value(a), serde_json::to_value(b)) {
        (Ok(x), Ok(y)) => eq(&x, &y),
        _ => false,
    }
}

fn finite(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    lo..hi
}

/// Any valid refusal record: printable texts of every allowed length, any
/// command, any result but the two that accept.
fn autopilot_refusal() -> impl Strategy<Value = AutopilotRefusal> {
    let text = "[ -~]{1,80}";
    let result = any::<u8>().prop_filter("a refusal", |r| !matches!(r, 0 | 5));
    (text, any::<u16>(), result, text).prop_map(|(request, command, result, answer)| AutopilotRefusal {
        request,
        command,
        result,
        answer,
    })
}

proptest! {
    #[test]
    fn pixels_round_trip(t in finite(-1e6, 1e6), seq in any::<u64>(), det in any::<bool>(),
                         u in finite(-640.0, 640.0), v in finite(-360.0, 360.0)) {
        let m = Pixels { schema: 1, t, seq, detected: det, u: det.then_some(u), v: det.then_some(v),
                         f: 700.0, width: 1280, height: 720 };
        let back = decode_pixels(&encode(&m)).unwrap();
        prop_assert!(same(&back, &m), "{:?} vs {:?}", back, m);
    }

    #[test]
    fn state_round_trip(t in finite(-1e6, 1e6), roll in finite(-1.4, 1.4), yaw in finite(-100.0, 100.0),
                        tilt in finite(-1.6, 1.6), alt in finite(1.0, 5000.0), x in proptest::option::of(finite(-1e6, 1e6)),
                        fs in proptest::option::of(any::<bool>()), refusal in proptest::option::of(autopilot_refusal())) {
        let m = State { schema: 1, t, roll, pitch: roll / 2.0, yaw, pan: -yaw, tilt, airspeed: 16.0,
                        altitude: alt, x, y: x, target_x: None, target_y: x, failsafe: fs,
                        ground_vx: x.map(|v| v / 1e5), ground_vy: x.map(|v| -v / 1e5), wind_x: None, wind_y: None,
                        cmd_seq: None, cmd_station: None, cmd_term: None, cmds_refused: fs.map(u64::from), cmd_refusal: None,
                        gimbal_control: fs.map(|f| if f { "yielded" } else { "held" }.to_owned()), rate_limits: None,
                        autopilot_refused: refusal.as_ref().map(|r| u64::from(r.command) + 1),
                        autopilot_refusal: refusal };
        let back = decode_state(&encode(&m)).unwrap();
        prop_assert!(same(&back, &m), "{:?} vs {:?}", back, m);
    }

    #[test]
    fn cmd_round_trip(t in finite(0.0, 1e6), seq in any::<u64>(), r in finite(-10.0, 10.0), ms in 1u32..60_000) {
        let m = Cmd { schema: 1, t, seq, yaw_rate: r, pan_rate: -r, tilt_rate: r / 3.0, mode: Mode::J1, valid_ms: ms,
                       station: "ground".into(), term: seq / 2 };
        let back = decode_cmd(&encode(&m)).unwrap();
        prop_assert!(same(&back, &m), "{:?} vs {:?}", back, m);
    }

    #[test]
    fn status_round_trip(t in finite(0.0, 1e6), g1 in proptest::option::of(finite(-10.0, 10.0)), n1 in proptest::option::of(0u32..100)) {
        let m = Status { schema: 1, t, mode: Mode::Jg, n1, g1, range_m: g1.map(f64::abs), range_limit_m: 100.0,
                         yaw_rate: 0.1, pan_rate: 0.2, tilt_rate: -0.3, solve_us: 120.0, solver: "converged".into(), rejected: 3 };
        let back = decode_status(&encode(&m)).unwrap();
        prop_assert!(same(&back, &m), "{:?} vs {:?}", back, m);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = decode_pixels(&bytes);
        let _ = decode_state(&bytes);
        let _ = decode_cmd(&bytes);
        let _ = crate::wire::decode_change(&bytes);
    }
}
