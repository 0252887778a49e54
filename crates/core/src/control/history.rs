//! A vehicle's recent states and the ordering of its messages: which state
//! goes with a frame (interpolated at its capture time), which messages are
//! out of order, and when a run of refusals means the sender restarted.

use crate::wire::{self, State};
use std::collections::VecDeque;

/// The furthest a frame's `seq` may leap ahead of the previous one.
pub const MAX_SEQ_LEAP: u64 = 1000;

/// Consecutive messages refused for their order, but consistent among
/// themselves, after which the vehicle's clock or sequence is taken to have
/// restarted (its ordering and history are reset).
pub const RESTART_RUN: u32 = 3;

/// The angle `a + w (b - a)` along the shorter way round, radians.
fn lerp_angle(a: f64, b: f64, w: f64) -> f64 {
    a + w * crate::geometry::wrap_pi(b - a)
}

/// The vehicle state at time `t`, interpolated between the two states that
/// bracket it (angles the shorter way round), or the newest one held when
/// `t` leads it by at most `max_lead` seconds.
///
/// # Errors
/// Why no state fits: `t` older than the history, or too far ahead of it.
pub fn state_at(states: &VecDeque<State>, t: f64, max_lead: f64) -> Result<State, &'static str> {
    let (Some(first), Some(last)) = (states.front(), states.back()) else {
        return Err("no vehicle state received yet");
    };
    if t > last.t {
        return if t - last.t <= max_lead {
            Ok(last.clone())
        } else {
            Err("frame is newer than every state by more than max_state_lead_ms")
        };
    }
    if t < first.t {
        return Err("frame is older than the state history (stale frame)");
    }
    let i = states.partition_point(|s| s.t <= t);
    let (Some(a), Some(b)) = (states.get(i.saturating_sub(1)), states.get(i)) else {
        return Ok(last.clone());
    };
    let w = if b.t > a.t { (t - a.t) / (b.t - a.t) } else { 0.0 };
    let lin = |x: f64, y: f64| x + w * (y - x);
    let lin_opt = |x: Option<f64>, y: Option<f64>| match (x, y) {
        (Some(x), Some(y)) => Some(lin(x, y)),
        (x, y) => y.or(x),
    };
    Ok(State {
        schema: wire::SCHEMA,
        t,
        roll: lin(a.roll, b.roll),
        pitch: lin(a.pitch, b.pitch),
        yaw: lerp_angle(a.yaw, b.yaw, w),
        pan: lerp_angle(a.pan, b.pan, w),
        tilt: lin(a.tilt, b.tilt),
        airspeed: lin(a.airspeed, b.airspeed),
        altitude: lin(a.altitude, b.altitude),
        x: lin_opt(a.x, b.x),
        y: lin_opt(a.y, b.y),
        target_x: lin_opt(a.target_x, b.target_x),
        target_y: lin_opt(a.target_y, b.target_y),
        ground_vx: lin_opt(a.ground_vx, b.ground_vx),
        ground_vy: lin_opt(a.ground_vy, b.ground_vy),
        wind_x: lin_opt(a.wind_x, b.wind_x),
        wind_y: lin_opt(a.wind_y, b.wind_y),
        // What the vehicle reports of itself is the newer state's.
        ..b.clone()
    })
}

/// Messages refused for their order in a row, consistent among
/// themselves: after [`RESTART_RUN`] of them the sender restarted its clock
/// or its sequence.
#[derive(Debug, Default, Clone)]
pub struct Restart {
    last: Option<(f64, u64)>,
    run: u32,
}

impl Restart {
    /// A message at `(t, seq)` was refused for its order; true when the run
    /// is long enough to take it as a restart. States carry no `seq`
    /// (`None`).
    pub fn refused(&mut self, t: f64, seq: Option<u64>, max_jump_s: f64) -> bool {
        let seq = seq.unwrap_or(0);
        let consistent = self.last.is_some_and(|(lt, ls)| {
            t > lt && t <= lt + max_jump_s && (seq == 0 || (seq > ls && seq <= ls.saturating_add(MAX_SEQ_LEAP)))
        });
        self.run = if consistent { self.run + 1 } else { 1 };
        self.last = Some((t, seq));
        if self.run >= RESTART_RUN {
            *self = Self::default();
            return true;
        }
        false
    }

    /// A message was accepted: the run is broken.
    pub fn clear(&mut self) {
        self.run = 0;
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(t: f64, yaw: f64) -> State {
        State {
            t,
            roll: t,
            yaw,
            tilt: -0.5,
            x: Some(10.0 * t),
            ..State::default()
        }
    }

    #[test]
    fn interpolation_brackets_wraps_and_refuses_outside() {
        let h: VecDeque<_> = [st(0.0, 3.1), st(0.1, -3.1), st(0.2, -3.0)].into_iter().collect();
        let s = state_at(&h, 0.05, 0.1).unwrap();
        assert!((s.roll - 0.05).abs() < 1e-12);
        assert!((s.x.unwrap() - 0.5).abs() < 1e-12);
        // Halfway from 3.1 to -3.1 the short way is pi, not 0.
        assert!((s.yaw.abs() - std::f64::consts::PI).abs() < 1e-9, "{}", s.yaw);
        assert_eq!(state_at(&h, 0.25, 0.1).unwrap().t, 0.2);
        assert!(state_at(&h, 0.5, 0.1).is_err());
        assert!(state_at(&h, -0.1, 0.1).is_err());
        assert!(state_at(&VecDeque::new(), 0.0, 0.1).is_err());
    }

    #[test]
    fn a_consistent_run_of_refusals_is_a_restart() {
        let mut r = Restart::default();
        assert!(!r.refused(1.0, Some(1), 5.0));
        assert!(!r.refused(1.1, Some(2), 5.0));
        assert!(r.refused(1.2, Some(3), 5.0));
        // An inconsistent run (seq going back) starts over.
        assert!(!r.refused(2.0, Some(10), 5.0));
        assert!(!r.refused(2.1, Some(5), 5.0));
        assert!(!r.refused(2.2, Some(6), 5.0));
        assert!(r.refused(2.3, Some(7), 5.0));
    }
}
