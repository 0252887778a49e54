//! What a control step gives out: the last clamps on the command
//! (Eqs. 12-13 and the gimbal rate limits), the command and status to
//! publish while this station commands the vehicle, and the dashboard's
//! and the recording's sample. It decides nothing about ownership or the
//! link; it reads them from the loop (`control`).

use super::{Effect, VehicleLoop};
use crate::controller::{self, Observation, Step};
use crate::wire::{self, Cmd, LinkState, Pixels, Sample, State, Status};

impl VehicleLoop {
    /// The last line of defence: never a NaN or out-of-limit command (the
    /// yaw rate within Eqs. 12-13 of the previous one, the gimbal rates
    /// within their limits), and never beyond the rates the vehicle
    /// announces it applies (its gate would refuse the whole command).
    pub(super) fn clamp(&mut self, step: &mut Step) {
        let pr = &self.params;
        let [yaw_max, pan_max, tilt_max] = self.reported.rate_limits.unwrap_or([f64::INFINITY; 3]);
        let command = &mut step.command;
        command.yaw_rate = controller::enforce_yaw_limits(
            command.yaw_rate,
            self.previous_yaw_rate,
            pr.uav.yaw_rate_max.min(yaw_max),
            pr.uav.yaw_rate_step_max,
        );
        let clip = |x: f64, m: f64| if x.is_finite() { x.clamp(-m, m) } else { 0.0 };
        command.pan_rate = clip(command.pan_rate, pr.gimbal.pan_rate_max.min(pan_max));
        command.tilt_rate = clip(command.tilt_rate, pr.gimbal.tilt_rate_max.min(tilt_max));
        self.previous_yaw_rate = command.yaw_rate;
    }

    /// The step's effects: the command and status (while the link is alive
    /// and this station commands the vehicle) and the sample.
    pub(super) fn publish(&self, p: &Pixels, step: &Step, s: &State, obs: &Observation, out: &mut Vec<Effect>) {
        let pr = &self.params;
        let command = &step.command;
        let commanded = self.link == LinkState::Alive && self.owns();
        if commanded {
            out.push(Effect::Command(Cmd {
                schema: wire::SCHEMA,
                t: p.t,
                seq: p.seq,
                yaw_rate: command.yaw_rate,
                pan_rate: command.pan_rate,
                tilt_rate: command.tilt_rate,
                mode: step.mode,
                valid_ms: self.config.valid_ms,
                station: self.config.station.clone(),
                term: self.ownership.term(),
            }));
        }
        let status = Status {
            schema: wire::SCHEMA,
            t: p.t,
            mode: step.mode,
            n1: step.n1,
            g1: step.perception.map(|q| q.g1),
            range_m: step.perception.map(|q| q.range),
            range_limit_m: pr.perception.range_limit_m,
            yaw_rate: command.yaw_rate,
            pan_rate: command.pan_rate,
            tilt_rate: command.tilt_rate,
            solve_us: step.solve.time_us.max(0.0),
            solver: step.solve.outcome.as_str().to_owned(),
            rejected: self.rejected,
        };
        if commanded {
            out.push(Effect::Status(status.clone()));
        }
        let sample = self.sample(status, step, s, obs);
        out.push(Effect::Sample {
            sample: Box::new(sample),
            commanded,
        });
    }

    /// The step as the dashboard shows it: the status and the picture
    /// around it (pixels, map, estimates).
    fn sample(&self, status: Status, step: &Step, s: &State, obs: &Observation) -> Sample {
        let estimate = self.controller.target_estimate();
        let wind = self.controller.wind_estimate();
        let uav_xy = s.x.zip(s.y).map(|(x, y)| [x, y]);
        let finite2 = |v: [f64; 2]| v.iter().all(|x| x.is_finite()).then_some(v);
        Sample {
            status,
            desired_radius_m: self.params.perception.desired_radius_m,
            pixel: obs.pixel.map(|q| [q.u, q.v]),
            ideal_pixel: step.ideal_pixel.map(|q| [q.u, q.v]),
            uav_xy,
            uav_yaw: Some(s.yaw),
            target_xy: s.target_x.zip(s.target_y).map(|(x, y)| [x, y]),
            target_velocity: estimate.and_then(|e| finite2(e.velocity)),
            target_velocity_std: estimate
                .map(|e| e.velocity_std()[0].max(e.velocity_std()[1]))
                .filter(|x| x.is_finite()),
            target_xy_estimate: estimate.zip(uav_xy).and_then(|(e, u)| finite2(e.target_position(u))),
            wind: wind.and_then(|w| finite2(w.wind)),
            crab_rad: controller::wind::crab_angle(s.yaw, s.airspeed, obs.ground_velocity, wind.map(|w| w.wind)),
            gimbal_control: s.gimbal_control.clone(),
            orbit_band_m: estimate.and_then(|e| self.orbit_band(&e, s.airspeed)),
        }
    }

    /// The radii that can orbit the target of `estimate` at `airspeed`
    /// (m/s; the parameters' airspeed when the state's is unusable):
    /// `[r_min(v), R_M - dR]` ([`Sample::orbit_band_m`]).
    fn orbit_band(&self, estimate: &controller::estimator::TargetEstimate, airspeed: f64) -> Option<[f64; 2]> {
        let p = &self.params;
        let v = if airspeed.is_finite() && airspeed > 0.0 {
            airspeed
        } else {
            p.uav.airspeed_mps
        };
        let [vx, vy] = estimate.air_velocity();
        let tightest = controller::feasible::tightest_orbit_m(vx.hypot(vy), v, p.uav.yaw_rate_max);
        let usable = p.perception.range_limit_m - p.perception.range_margin_m;
        (tightest.is_finite() && usable.is_finite()).then_some([tightest, usable])
    }
}
