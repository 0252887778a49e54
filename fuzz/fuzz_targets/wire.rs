//! Fuzz target `wire`: arbitrary bytes into every decoder of untrusted input
//! (`keepsight_core::wire`'s decoders, key parsing and id validation,
//! and, as UTF-8 text, the controller parameter file and the scenario file).
//!
//! A crash is a panic in a decoder or a broken invariant of what a decoder
//! accepts: a `cmd` that passes must carry finite rates within
//! `wire::MAX_CMD_RATE`, a `state`'s autopilot refusal must be bounded
//! printable text with its count, and every accepted message must pass its own
//! `validate` again and re-decode from its own encoding. It touches no
//! network and no files.

#![no_main]

use keepsight_core::wire::{self, keys};
use libfuzzer_sys::fuzz_target;

/// Re-decoding an accepted message's encoding may only fail on a range
/// bound reached through float re-printing (one ulp) or the size cap
/// (numbers re-printed longer); never on shape or schema.
fn redecodes<T>(r: Result<T, wire::WireError>, kind: &str) {
    if let Err(e) = r {
        assert!(
            matches!(e, wire::WireError::OutOfRange { .. } | wire::WireError::TooLarge { .. }),
            "{kind}: an accepted message does not re-decode: {e}"
        );
    }
}

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = wire::decode_pixels(data) {
        assert!(m.validate().is_ok());
        if let Some(p) = m.pixel() {
            assert!(p.u.is_finite() && p.v.is_finite());
        }
        redecodes(wire::decode_pixels(&wire::encode(&m)), "pixels");
    }
    if let Ok(m) = wire::decode_state(data) {
        assert!(m.validate().is_ok());
        assert!(m.altitude > 0.0 && m.airspeed > 0.0);
        // A refusal record that passes is bounded, printable text (it is
        // logged and shown on the dashboard) and comes with its count.
        if let Some(r) = &m.autopilot_refusal {
            for text in [&r.request, &r.answer] {
                assert!(!text.is_empty() && text.len() <= wire::MAX_REFUSAL_TEXT, "{r:?}");
                assert!(text.bytes().all(|b| (b' '..=b'~').contains(&b)), "{r:?}");
            }
            assert!(m.autopilot_refused.is_some_and(|n| n >= 1), "{m:?}");
        }
        redecodes(wire::decode_state(&wire::encode(&m)), "state");
    }
    if let Ok(m) = wire::decode_cmd(data) {
        for x in [m.yaw_rate, m.pan_rate, m.tilt_rate] {
            assert!(x.is_finite() && x.abs() <= wire::MAX_CMD_RATE, "accepted a bad command {m:?}");
        }
        redecodes(wire::decode_cmd(&wire::encode(&m)), "cmd");
    }
    if let Ok(m) = wire::decode_status(data) {
        assert!(m.validate().is_ok());
        redecodes(wire::decode_status(&wire::encode(&m)), "status");
    }
    if let Ok(m) = wire::decode_change(data) {
        // What the station applies re-encodes to the same change (numbers
        // re-printed longer may reach the size cap).
        match wire::decode_change(&wire::encode(&m)) {
            Ok(back) => assert_eq!(back, m, "a change changed through its encoding"),
            Err(e) => assert!(matches!(e, wire::WireError::TooLarge { .. }), "change: {e}"),
        }
    }
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if keys::validate_id(text).is_ok() {
        assert!(!text.is_empty() && !text.contains('/') && text.len() <= keys::MAX_ID_LEN);
    }
    if let Ok(k) = keys::Keys::new("keepsight") {
        if let Ok((id, _topic)) = k.parse_uav(text) {
            assert!(keys::validate_id(id).is_ok(), "parse_uav returned a bad id {id:?}");
        }
    }
    if text.len() <= 16 * 1024 {
        if let Ok(p) = keepsight_core::config::Params::from_toml(text, "fuzz") {
            assert!(p.validate().is_ok(), "an accepted parameter file does not validate");
        }
        if let Ok(s) = keepsight_core::sim::Scenario::from_toml(text, "fuzz", "fuzz") {
            assert!(s.params().validate().is_ok(), "an accepted scenario's parameters do not validate");
        }
    }
});
