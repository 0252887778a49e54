//! The fused filter against rays made from a known geometry: members on a
//! circle round a moving target, each ray the true line of sight turned by
//! Gaussian noise of the stated 1-sigma (seeded, so each bound is checked
//! on the same draws every run).

use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const ANGLE_STD: f64 = 0.01;
const FRAME_S: f64 = 0.0625;

fn params() -> FuseParams {
    FuseParams::from_estimator(&crate::config::Params::default().estimator, FRAME_S)
}

/// The target at `t`: from the origin eastwards at 7 m/s, `height` metres up.
fn target(t: f64, height: f64) -> Vector3<f64> {
    Vector3::new(7.0 * t, 0.0, height)
}

/// Member `i` of `n` at `t`: 50 m up on a 70 m circle round the target,
/// spaced evenly, going round clockwise at 16 / 70 rad/s.
fn member(i: usize, n: usize, t: f64, height: f64) -> Vector3<f64> {
    let phase = 2.0 * std::f64::consts::PI * i as f64 / n as f64 - 16.0 / 70.0 * t;
    let p = target(t, height);
    Vector3::new(p.x + 70.0 * phase.cos(), p.y + 70.0 * phase.sin(), 50.0)
}

/// Member `i`'s ray at `t`: the true direction turned by the noise.
fn ray(i: usize, n: usize, t: f64, height: f64, rng: &mut ChaCha8Rng) -> Ray {
    let c = member(i, n, t, height);
    let d = (target(t, height) - c).normalize();
    let probe = Ray {
        member: i,
        t,
        origin: [c.x, c.y, c.z],
        direction: [d.x, d.y, d.z],
        angle_std_rad: ANGLE_STD,
        origin_std_m: 0.5,
        height_std_m: 0.5,
    };
    let (e1, e2) = probe.basis();
    let a: f64 = StandardNormal.sample(rng);
    let b: f64 = StandardNormal.sample(rng);
    let d = (d + ANGLE_STD * (a * e1 + b * e2)).normalize();
    Ray {
        direction: [d.x, d.y, d.z],
        ..probe
    }
}

/// Where member `i`'s ray meets the flat ground `z = 0`: what a single
/// member's flat-ground geolocation makes of it.
fn flat_fix(r: &Ray) -> [f64; 2] {
    let s = -r.origin[2] / r.direction[2];
    [r.origin[0] + s * r.direction[0], r.origin[1] + s * r.direction[1]]
}

/// RMS of the horizontal position and velocity errors of `members` of an
/// `n`-member team over frames after `settle` seconds of `secs`.
fn fly(members: &[usize], n: usize, height: f64, secs: f64, settle: f64) -> (f64, f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut f = Fuser::new(params(), n);
    let (mut ep, mut ev, mut eh, mut k) = (0.0, 0.0, 0.0, 0.0);
    let frames = (secs / FRAME_S) as usize;
    for j in 0..frames {
        let t = j as f64 * FRAME_S;
        for &i in members {
            assert!(f.push(ray(i, n, t, height, &mut rng)));
        }
        let e = f.estimate(t).unwrap();
        if t >= settle {
            let p = target(t, height);
            ep += (e.position[0] - p.x).powi(2) + (e.position[1] - p.y).powi(2);
            ev += (e.velocity[0] - 7.0).powi(2) + e.velocity[1].powi(2);
            eh += (e.position[2] - height).powi(2);
            k += 1.0;
        }
    }
    ((ep / k).sqrt(), (ev / k).sqrt(), (eh / k).sqrt())
}

/// Two members across the orbit from each other fix a target standing on a
/// 15 m rise: the fused height within 2 m RMS and the position within
/// 1.5 m, where either member's flat-ground geolocation is off by some
/// 20 m (the rise over the ray's slope). A filter that assumed flat ground
/// could not pass.
#[test]
fn two_crossing_rays_need_no_flat_ground() {
    let (pos, vel, height) = fly(&[0, 1], 2, 15.0, 40.0, 10.0);
    assert!(pos < 1.5, "position RMS {pos:.2} m");
    assert!(vel < 0.8, "velocity RMS {vel:.2} m/s");
    assert!(height < 2.0, "height RMS {height:.2} m");
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let r = ray(0, 2, 20.0, 15.0, &mut rng);
    let fix = flat_fix(&r);
    let p = target(20.0, 15.0);
    let flat = (fix[0] - p.x).hypot(fix[1] - p.y);
    assert!(flat > 15.0, "the flat-ground fix is only {flat:.1} m off");
}

/// On flat ground, three members' fused estimate is better than one
/// member's alone through the same filter by at least half, in position
/// and in velocity.
#[test]
fn three_members_beat_one() {
    let (p1, v1, _) = fly(&[0], 3, 0.0, 60.0, 20.0);
    let (p3, v3, _) = fly(&[0, 1, 2], 3, 0.0, 60.0, 20.0);
    assert!(p3 < 1.0, "three: position RMS {p3:.2} m");
    assert!(p3 <= 0.5 * p1, "three {p3:.2} m against one {p1:.2} m");
    assert!(v3 <= 0.5 * v1, "three {v3:.2} m/s against one {v1:.2} m/s");
}

/// Rays out of order by a frame (member 1's arrives after member 0's of the
/// next frame) give the same estimate as in order; a ray older than the
/// committed state is refused and counted.
#[test]
fn rays_out_of_order_by_a_frame_change_nothing() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let rays: Vec<Vec<Ray>> = (0..160)
        .map(|j| (0..2).map(|i| ray(i, 2, j as f64 * FRAME_S, 0.0, &mut rng)).collect())
        .collect();
    let mut ordered = Fuser::new(params(), 2);
    let mut shuffled = Fuser::new(params(), 2);
    for j in 0..rays.len() {
        ordered.push(rays[j][0]);
        ordered.push(rays[j][1]);
        shuffled.push(rays[j][0]);
        if j > 0 {
            shuffled.push(rays[j - 1][1]);
        }
    }
    shuffled.push(rays[rays.len() - 1][1]);
    let t = (rays.len() - 1) as f64 * FRAME_S;
    let (a, b) = (ordered.estimate(t).unwrap(), shuffled.estimate(t).unwrap());
    for k in 0..3 {
        assert!((a.position[k] - b.position[k]).abs() < 1e-9, "{a:?} {b:?}");
    }
    assert_eq!(shuffled.refused().late, 0);
    assert!(!shuffled.push(rays[10][0]), "a ray 9 s late");
    assert_eq!(shuffled.refused().late, 1);
}

/// Member 1's frames stop at 30 s: member 0 alone keeps the estimate alive
/// and within 5 m of the target to the end; when member 0's stop too, the
/// estimate ends `max_gap_s` later.
#[test]
fn a_lost_member_leaves_the_estimate_alive_until_all_are_lost() {
    let p = params();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut f = Fuser::new(p.clone(), 2);
    let mut worst: f64 = 0.0;
    for j in 0..960 {
        let t = j as f64 * FRAME_S;
        f.push(ray(0, 2, t, 0.0, &mut rng));
        if t < 30.0 {
            f.push(ray(1, 2, t, 0.0, &mut rng));
        }
        let e = f.estimate(t).unwrap();
        let q = target(t, 0.0);
        if t > 10.0 {
            worst = worst.max((e.position[0] - q.x).hypot(e.position[1] - q.y));
        }
    }
    assert!(worst < 5.0, "worst error {worst:.2} m");
    let last = 959.0 * FRAME_S;
    assert!(f.estimate(last + p.max_gap_s - 0.01).is_some());
    assert!(f.estimate(last + p.max_gap_s + 0.2).is_none());
}

/// The member's view of the fused estimate is relative to its GPS less
/// its estimated bias, in the estimator's layout.
#[test]
fn a_members_view_is_relative_to_its_position() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut f = Fuser::new(params(), 2);
    f.push(ray(0, 2, 0.0, 0.0, &mut rng));
    let e = f.estimate(0.0).unwrap();
    let m = e.for_member(1, [10.0, -5.0], 0.5, None, 0.3);
    assert!((m.relative[0] - (e.position[0] - 10.0 + e.bias[1][0])).abs() < 1e-12);
    assert!((m.relative[1] - (e.position[1] + 5.0 + e.bias[1][1])).abs() < 1e-12);
    assert!((m.covariance[2][2] - e.covariance[3][3]).abs() < 1e-12);
    let b = params().bias_std_m.powi(2);
    assert!(
        (m.covariance[0][0] - e.covariance[0][0] - b - 0.25).abs() < 1e-9,
        "{m:?}"
    );
    assert!(!f.push(ray(2, 3, 0.1, 0.0, &mut rng)), "a member past the team");
}

/// Each member's GPS is off by its own steady bias (2 m east for one, 2 m
/// north for the other), and the filter estimates the biases: the members' views of the target (relative to
/// their GPS, less the estimated bias) come within 1 m RMS of the truth,
/// where the GPS alone puts them 2 m off.
#[test]
fn the_members_gps_biases_do_not_reach_their_views() {
    let biases = [[2.0, 0.0], [0.0, 2.0]];
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let with_biases = FuseParams {
        bias_std_m: 1.5,
        ..params()
    };
    let mut f = Fuser::new(with_biases, 2);
    let mut sq = [0.0; 2];
    let mut k = 0.0;
    for j in 0..1600 {
        let t = j as f64 * FRAME_S;
        for (i, b) in biases.iter().enumerate() {
            let mut r = ray(i, 2, t, 0.0, &mut rng);
            r.origin[0] += b[0];
            r.origin[1] += b[1];
            f.push(r);
        }
        if t < 40.0 {
            continue;
        }
        let e = f.estimate(t).unwrap();
        for (i, b) in biases.iter().enumerate() {
            let truth = member(i, 2, t, 0.0);
            let gps = [truth.x + b[0], truth.y + b[1]];
            let v = e.for_member(i, gps, 0.5, None, 0.0);
            let q = target(t, 0.0);
            sq[i] += (v.relative[0] - (q.x - truth.x)).powi(2) + (v.relative[1] - (q.y - truth.y)).powi(2);
        }
        k += 1.0;
    }
    for (i, s) in sq.iter().enumerate() {
        let rms = (s / k).sqrt();
        assert!(rms < 1.0, "member {i}: view RMS {rms:.2} m");
    }
}
