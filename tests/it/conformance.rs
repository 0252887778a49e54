//! `tests/data/conformance-vectors.json` (a copy of the shared vectors,
//! computed by an independent implementation of `docs/MODEL.md`): every value
//! must match within a relative 1e-6, and the switching sequence exactly.

use crate::util::{assert_close, root};
use keepsight::config::SwitchReading;
use keepsight::controller::lsm::lsm_yaw_rate;
use keepsight::controller::switching::Switch;
use keepsight::geometry::{self, Attitude, GimbalAngles, Pixel};
use keepsight::model::ModelParams;
use keepsight::wire::Mode;
use serde_json::Value;

const REL: f64 = 1e-6;

fn vectors() -> Value {
    let text = std::fs::read_to_string(root().join("tests/data/conformance-vectors.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("missing {k}"))
}

fn model(p: &Value) -> ModelParams {
    ModelParams {
        focal_px: num(p, "f"),
        alpha: num(p, "alpha"),
        altitude: num(p, "H"),
        airspeed: num(p, "V_t"),
    }
}

#[test]
fn alpha_is_atan_h_over_rd() {
    let v = vectors();
    let p = &v["params"];
    assert_close(
        geometry::ideal_tilt(num(p, "H"), num(p, "R_d")),
        num(p, "alpha"),
        REL,
        0.0,
        "alpha",
    );
}

#[test]
fn ideal_state_pixel() {
    let v = vectors();
    let p = &v["params"];
    let cases = v["ideal_state_pixel"].as_array().unwrap();
    assert!(!cases.is_empty());
    for c in cases {
        let att = Attitude {
            roll: num(c, "roll"),
            pitch: num(c, "pitch"),
            yaw: 0.3,
        };
        let g = GimbalAngles {
            pan: num(c, "pan"),
            tilt: num(c, "tilt"),
        };
        let s2 = geometry::ideal_state_pixel(
            Pixel::new(num(c, "u1"), num(c, "v1")),
            att,
            g,
            num(p, "f"),
            num(p, "alpha"),
        )
        .expect("in front of the ideal camera");
        assert_close(s2.u, num(c, "u2"), REL, 1e-9, "u2");
        assert_close(s2.v, num(c, "v2"), REL, 1e-9, "v2");
    }
}

#[test]
fn perception() {
    let v = vectors();
    let p = &v["params"];
    for c in v["perception"].as_array().unwrap() {
        let q = geometry::perception(
            Pixel::new(num(c, "u2"), num(c, "v2")),
            num(p, "f"),
            num(p, "alpha"),
            num(p, "H"),
            num(p, "R_M"),
            num(p, "dR"),
        )
        .unwrap();
        assert_close(q.horizontal.u, num(c, "u3"), REL, 1e-9, "u3");
        assert_close(q.horizontal.v, num(c, "v3"), REL, 1e-9, "v3");
        assert_close(q.g1, num(c, "g1"), REL, 1e-12, "g1");
        assert_close(q.g2, num(c, "g2"), REL, 1e-12, "g2");
        assert_close(q.range, num(c, "R"), REL, 1e-9, "R");
    }
}

#[test]
fn lsm_law() {
    let v = vectors();
    let p = &v["params"];
    let m = model(p);
    for c in v["lsm"].as_array().unwrap() {
        let u = lsm_yaw_rate(
            &m,
            Pixel::new(num(c, "u2"), num(c, "v2")),
            num(p, "lam"),
            num(p, "u_max"),
        );
        assert_close(u, num(c, "u_psi"), REL, 1e-12, "u_psi");
    }
}

#[test]
fn model_step() {
    let v = vectors();
    let p = &v["params"];
    let m = model(p);
    for c in v["model_step"].as_array().unwrap() {
        let next = m.step(Pixel::new(num(c, "u2"), num(c, "v2")), num(c, "u_psi"), num(p, "dt"));
        assert_close(next.u, num(c, "u2_next"), REL, 1e-9, "u2_next");
        assert_close(next.v, num(c, "v2_next"), REL, 1e-9, "v2_next");
    }
}

#[test]
fn switching_sequence() {
    let v = vectors();
    let n_max = v["params"]["n_max"].as_u64().unwrap() as u32;
    for case in v["switching"].as_array().unwrap() {
        assert_eq!(case["reading"], "default");
        let n1_init = case["n1_init"].as_u64().unwrap() as u32;
        let mut s = Switch::with_count(n1_init, n_max, SwitchReading::Default);
        let g1 = case["g1_seq"].as_array().unwrap();
        let want = case["n1_mode"].as_array().unwrap();
        assert_eq!(g1.len(), want.len());
        for (g, w) in g1.iter().zip(want) {
            let (n1, mode) = s.update(g.as_f64().unwrap());
            let want_mode = match w[1].as_str().unwrap() {
                "J1" => Mode::J1,
                "J2" => Mode::J2,
                "Jg" => Mode::Jg,
                other => panic!("unknown mode {other}"),
            };
            assert_eq!((n1, mode), (w[0].as_u64().unwrap() as u32, want_mode));
        }
    }
}
