//! The MPC's prediction over the horizon (Eq. 10 with Eq. 8) and its three
//! costs, `J_1,soft` (Eq. 29), `J_g,soft` (Eq. 36) and `J_2,soft` (Eq. 38),
//! in two forms: the paper's exact definition ([`exact_cost`], with
//! `max{., 0}` and 2-norms) and the smoothed one the gradient solver
//! minimises ([`smooth_cost`], [`smooth_cost_gradient`]), whose gradient is
//! exact: a hand-written adjoint, a backward pass through the Euler steps
//! with [`ModelParams::rate_jacobian`].
//!
//! `J_g,soft` and `J_2,soft` follow Eqs. 33, 36 and 38 as printed: their
//! stage cost is `|s3|^2_Qs,g + |du|^2_Qu` with `s_d = 0` (so they pull the
//! range down) and no `beta_1 max(g2, 0)` term, which only `J_1,soft`
//! carries (Eq. 28).
//!
//! This module owns the arithmetic of the costs only: it knows nothing of
//! the solver, the switching counter or the vehicle, and it never allocates
//! per evaluation (the predicted states live in a [`Workspace`]).
//!
//! # Smoothing, and how far it moves the cost
//!
//! PANOC needs a cost with a Lipschitz gradient. Three non-smooth pieces of
//! the paper's cost are replaced:
//!
//! - `max(x, 0)` becomes the Huber-like hinge [`hinge`]: 0 for `x <= 0`,
//!   `x^2 / (2 mu)` for `0 < x < mu`, `x - mu/2` beyond. It keeps the exact
//!   penalty's linear growth (a squared hinge `max(x, 0)^2` would grow
//!   quadratically, so a far excursion would weigh far more than the paper
//!   says, and a small one far less), and it under-estimates `max(x, 0)` by
//!   at most `mu / 2`. The width `mu` is `mpc.hinge_smoothing` times the
//!   term's natural scale: `(R_M / H)^2` for `g2` (dimensionless) and the
//!   focal length `f` for the contraction terms (pixels).
//! - The 2-norms and absolute values of the contraction terms (Eqs. 24, 35,
//!   37) become `sqrt(x^2 + eps^2)` with `eps` = [`NORM_EPS_PX`] (1 px): an
//!   over-estimate by at most `eps`, which moves each contraction term by at
//!   most `eps` (the hinge is 1-Lipschitz).
//! - The horizontal-plane pixel `s3` (Eq. 54) divides by
//!   `v2 cos(alpha) + f sin(alpha)`, which vanishes at the horizon. The
//!   smoothed cost floors that denominator softly at
//!   `d0 = 0.1 f sin(alpha)` (an exponential below `d0`, matching value and
//!   slope), so the cost stays finite where a line search wanders; `d0`
//!   corresponds to a range of about 1 km at the defaults, far outside any
//!   tracked state, where the two costs agree exactly.
//!
//! So `|J_exact - J_smooth| <= sum_k w_k (mu_k / 2 + eps)` over the hinge
//! terms of weight `w_k` (the test `smoothing_gap_is_bounded` checks it at
//! random points); for `J_1,soft` that is `0.1 beta_1` per predicted stage
//! with the target beyond `R_M - dR`, and about 1.8e3 for a contraction
//! term at the defaults. Measured on 50 random states and sequences per
//! cost (that test, `--nocapture`, `beta_1 = 3e5`): the largest gap is 6.0e5
//! (15 % of that cost) for `J_1,soft`, where many predicted stages sit
//! beyond `R_M - dR`, and 3.5e3 and 1.8e3 (0.05 %) for `J_2,soft` and
//! `J_g,soft`. The gap of `J_1,soft` is nearly a constant per active stage
//! (`beta_1 mu / 2` once `g2 > mu`), so it barely moves the minimiser; it
//! shrinks linearly with `mpc.hinge_smoothing`, at the price
//! of a stiffer gradient (Lipschitz constant `beta_1 / mu`) for PANOC.
//!
//! Both forms also saturate each predicted pixel at [`PIXEL_LIMIT`] times
//! `f` so that a line search that evaluates a huge yaw rate never overflows;
//! real states never come near it.

use crate::config::Params;
use crate::geometry::Pixel;
use crate::model::{ModelParams, TargetMotion};

/// The smoothing `eps` of the norms `sqrt(x^2 + eps^2)`, pixels.
pub const NORM_EPS_PX: f64 = 1.0;

/// Predicted pixels are saturated at `PIXEL_LIMIT * f` (pixels) per axis.
pub const PIXEL_LIMIT: f64 = 20.0;

/// Which cost of Eq. 40 a solve minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CostKind {
    /// `J_1,soft` (Eq. 29): `s2` tracking, `beta_1 max(g2, 0)` and `CC_1`.
    J1,
    /// `J_2,soft` (Eq. 38): `s3` tracking and the per-axis `CC_2a`, `CC_2b`.
    J2,
    /// `J_g,soft` (Eq. 36): `s3` tracking and `CC_g`.
    Jg,
}

/// The weights and constants of the three costs, resolved from
/// [`Params`] once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostParams {
    /// `dt`, seconds per prediction step (Eq. 10).
    pub dt: f64,
    /// `Q_s = diag(q1, q2)` on `s2`, 1/px^2 (Eq. 22).
    pub q_s: [f64; 2],
    /// `Q_s,g = diag(q1g, q2g)` on `s3`, 1/px^2 (Eq. 33).
    pub q_s_g: [f64; 2],
    /// `Q_u` on the yaw-rate change, 1/(rad/s)^2 (Eq. 22).
    pub q_u: f64,
    /// `beta_1` on `max(g2, 0)` (Eq. 28), dimensionless weight.
    pub beta_1: f64,
    /// `beta_2` on `max(CC_1, 0)` (Eq. 29), 1/px.
    pub beta_2: f64,
    /// `beta_g` on `max(CC_g, 0)` (Eq. 36), 1/px.
    pub beta_g: f64,
    /// `a_2` on `max(CC_2a, 0) + max(CC_2b, 0)` (Eq. 38), 1/px.
    pub a_2: f64,
    /// `delta` in (0, 1) of Eqs. 24, 35, 37.
    pub delta: f64,
    /// `R_M`, metres (Eq. 20).
    pub range_limit_m: f64,
    /// `dR`, metres (Eq. 27).
    pub range_margin_m: f64,
    /// `mpc.hinge_smoothing`: hinge width relative to each term's scale.
    pub hinge_smoothing: f64,
}

impl CostParams {
    /// The cost constants of validated parameters.
    pub fn from_params(p: &Params) -> Self {
        let m = &p.mpc;
        Self {
            dt: m.dt_s,
            q_s: m.q_s,
            q_s_g: m.q_s_g,
            q_u: m.q_u,
            beta_1: m.beta_1,
            beta_2: m.beta_2,
            beta_g: m.beta_g,
            a_2: m.a_2,
            delta: m.delta,
            range_limit_m: p.perception.range_limit_m,
            range_margin_m: p.perception.range_margin_m,
            hinge_smoothing: m.hinge_smoothing,
        }
    }
}

/// One solve's data: the model constants of this frame, the measured
/// `s2(0|k)` (pixels, ideal-state camera), the previous applied command
/// `u(-1)` (rad/s) and the cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Problem {
    /// Eq. 8's constants for this frame.
    pub model: ModelParams,
    /// `s2(0|k) = (u2, v2)`, pixels.
    pub start: Pixel,
    /// `u_psi(k-1)`: the command applied at the previous step, rad/s.
    pub previous: f64,
    /// The cost to minimise.
    pub kind: CostKind,
    /// The target's ground velocity in the heading frame at `s2(0|k)`, m/s:
    /// zero for the paper's model (Eq. 8, a still target); `proposed+est`
    /// sets it from its estimator, and the prediction then rotates it by the
    /// yaw accumulated over the horizon (`docs/MODEL.md`, "Target motion").
    pub motion: TargetMotion,
}

/// Preallocated buffers for the predicted states (pixels) and their
/// saturation flags. One per solver; evaluations never allocate once it is
/// sized for the horizon.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    states: Vec<Pixel>,
    clamped: Vec<[bool; 2]>,
    /// The costates `lambda(i)` of the last [`smooth_cost_gradient`]
    /// (zero on saturated axes), read by the Hessian (`hessian`).
    costates: Vec<[f64; 2]>,
    /// Whether `states`, `clamped` and `costates` are those of the last
    /// [`smooth_cost_gradient`] (any other evaluation clears it).
    costates_valid: bool,
}

impl Workspace {
    /// Buffers for a horizon of `horizon` steps.
    pub fn new(horizon: usize) -> Self {
        let mut w = Self::default();
        w.ensure(horizon);
        w
    }

    fn ensure(&mut self, horizon: usize) {
        if self.states.len() != horizon + 1 {
            self.states.resize(horizon + 1, Pixel::default());
            self.clamped.resize(horizon + 1, [false; 2]);
            self.costates.resize(horizon + 1, [0.0; 2]);
        }
    }

    /// The states of the last prediction, `s2(0|k) .. s2(N_p|k)`, pixels.
    pub fn states(&self) -> &[Pixel] {
        &self.states
    }
}

/// The Huber-like hinge, a C1 stand-in for `max(x, 0)` with a gradient of
/// Lipschitz constant `1/mu`: 0 for `x <= 0`, `x^2 / (2 mu)` for
/// `0 < x < mu`, `x - mu/2` beyond. Returns the value and the derivative.
pub fn hinge(x: f64, mu: f64) -> (f64, f64) {
    if x <= 0.0 {
        (0.0, 0.0)
    } else if x < mu {
        (x * x / (2.0 * mu), x / mu)
    } else {
        (x - 0.5 * mu, 1.0)
    }
}

/// Eq. 8 with the trigonometry of `alpha` computed once per evaluation
/// (the same arithmetic as [`ModelParams::rate`] and
/// [`ModelParams::rate_jacobian`], which recompute `sin`/`cos` per call).
#[derive(Debug, Clone, Copy)]
struct Kin {
    f: f64,
    sa: f64,
    ca: f64,
    h: f64,
    v: f64,
    /// The target motion at `psi = 0` (heading frame of `s2(0|k)`), m/s.
    m: TargetMotion,
    /// Whether `m` is non-zero (otherwise Eq. 8 exactly, no heading state).
    moving: bool,
}

impl Kin {
    fn new(m: &ModelParams) -> Self {
        Self::with_motion(m, TargetMotion::default())
    }

    fn with_motion(m: &ModelParams, motion: TargetMotion) -> Self {
        let (sa, ca) = m.alpha.sin_cos();
        let finite = motion.forward.is_finite() && motion.left.is_finite();
        let motion = if finite { motion } else { TargetMotion::default() };
        Self {
            f: m.focal_px,
            sa,
            ca,
            h: m.altitude,
            v: m.airspeed,
            m: motion,
            moving: !motion.is_still(),
        }
    }

    /// The motion term of the extended model at heading offset `psi`
    /// (rad): `(du, dv)` of [`ModelParams::motion_rate`] with the motion
    /// rotated by `-psi`, and its derivative in `psi`.
    fn motion(&self, s: Pixel, psi: f64) -> ([f64; 2], [f64; 2]) {
        let m = self.m.rotated(psi);
        let d = s.v * self.ca + self.f * self.sa;
        let term = |fw: f64, lf: f64| {
            [
                -d / self.h * fw + s.u * self.ca * d / (self.h * self.f) * lf,
                d * d / (self.h * self.f) * lf,
            ]
        };
        (term(m.forward, m.left), term(m.left, -m.forward))
    }

    /// The extended rate at heading offset `psi`.
    fn rate_at(&self, s: Pixel, u_psi: f64, psi: f64) -> [f64; 2] {
        let mut r = self.rate(s, u_psi);
        if self.moving {
            let (t, _) = self.motion(s, psi);
            r[0] += t[0];
            r[1] += t[1];
        }
        r
    }

    /// The state Jacobian of the extended rate at heading offset `psi`.
    fn state_jacobian_at(&self, s: Pixel, u_psi: f64, psi: f64) -> [[f64; 2]; 2] {
        let mut a = self.state_jacobian(s, u_psi);
        if self.moving {
            let j = self.motion_jacobian(s, self.m.rotated(psi));
            for (row, add) in a.iter_mut().zip(j) {
                row[0] += add[0];
                row[1] += add[1];
            }
        }
        a
    }

    /// The state Jacobian of the motion term for the heading-frame motion
    /// `m` (linear in `m`, so `m = (left, -forward)` gives its derivative in
    /// `psi`).
    fn motion_jacobian(&self, s: Pixel, m: TargetMotion) -> [[f64; 2]; 2] {
        let (f, ca, h) = (self.f, self.ca, self.h);
        let d = s.v * ca + f * self.sa;
        [
            [
                ca * d / (h * f) * m.left,
                -ca / h * m.forward + s.u * ca * ca / (h * f) * m.left,
            ],
            [0.0, 2.0 * d * ca / (h * f) * m.left],
        ]
    }

    fn yaw_column(&self, s: Pixel) -> [f64; 2] {
        [
            (self.f * self.f + s.u * s.u) / self.f * self.ca - s.v * self.sa,
            s.u * s.v / self.f * self.ca + s.u * self.sa,
        ]
    }

    fn rate(&self, s: Pixel, u_psi: f64) -> [f64; 2] {
        let j = self.yaw_column(s);
        let drift = (s.v * self.ca + self.f * self.sa) / self.h * self.v;
        [j[0] * u_psi + drift, j[1] * u_psi]
    }

    fn state_jacobian(&self, s: Pixel, u_psi: f64) -> [[f64; 2]; 2] {
        let (f, sa, ca) = (self.f, self.sa, self.ca);
        [
            [2.0 * s.u / f * ca * u_psi, -sa * u_psi + self.v * ca / self.h],
            [(s.v / f * ca + sa) * u_psi, s.u / f * ca * u_psi],
        ]
    }
}

/// Forward Euler prediction (Eq. 10 with Eq. 8): `out[0] = start`,
/// `out[i+1] = out[i] + dt * rate(out[i], u[i])`, each axis saturated at
/// `PIXEL_LIMIT * f`. `out` must hold `u.len() + 1` pixels.
pub fn predict(model: &ModelParams, start: Pixel, u: &[f64], dt: f64, out: &mut [Pixel]) {
    let mut flags = [[false; 2]; 1];
    predict_inner(&Kin::new(model), start, u, dt, out, &mut flags, false);
}

/// As [`predict`], with the extended model: Eq. 8 plus the target motion
/// `motion` (m/s, heading frame at `s2(0|k)`), rotated at each step by the
/// heading accumulated so far, `psi(i) = dt (u(0) + .. + u(i-1))`.
pub fn predict_moving(model: &ModelParams, motion: TargetMotion, start: Pixel, u: &[f64], dt: f64, out: &mut [Pixel]) {
    let mut flags = [[false; 2]; 1];
    predict_inner(&Kin::with_motion(model, motion), start, u, dt, out, &mut flags, false);
}

fn predict_inner(
    model: &Kin,
    start: Pixel,
    u: &[f64],
    dt: f64,
    out: &mut [Pixel],
    clamped: &mut [[bool; 2]],
    record: bool,
) {
    let lim = PIXEL_LIMIT * model.f;
    if let Some(first) = out.first_mut() {
        *first = start;
    }
    let mut psi = 0.0;
    for i in 0..u.len().min(out.len().saturating_sub(1)) {
        let s = out[i];
        let r = model.rate_at(s, u[i], psi);
        psi += dt * u[i];
        let next = [s.u + dt * r[0], s.v + dt * r[1]];
        let cu = next[0].abs() > lim || !next[0].is_finite();
        let cv = next[1].abs() > lim || !next[1].is_finite();
        let sat = |x: f64| if x.is_nan() { lim } else { x.clamp(-lim, lim) };
        out[i + 1] = Pixel::new(sat(next[0]), sat(next[1]));
        if record {
            if let Some(c) = clamped.get_mut(i + 1) {
                *c = [cu, cv];
            }
        }
    }
}

/// `(u3, v3)` of Eq. 54 and its Jacobian `d s3 / d s2` (`[[du3/du2,
/// du3/dv2], [dv3/du2, dv3/dv2]]`), pixels. With `smooth`, the denominator
/// is floored softly at `d0 = 0.1 f sin(alpha)`; without, `None` at or
/// above the horizon.
fn horizontal(s: Pixel, k: &Kin, smooth: bool) -> Option<(Pixel, [[f64; 2]; 2])> {
    let (f, sa, ca) = (k.f, k.sa, k.ca);
    let raw = s.v * ca + f * sa;
    let (den, dden) = if smooth {
        let d0 = 0.1 * f * sa;
        if raw >= d0 {
            (raw, ca)
        } else {
            let e = ((raw - d0) / d0).exp();
            (d0 * e, e * ca)
        }
    } else {
        if raw <= 1e-9 {
            return None;
        }
        (raw, ca)
    };
    let num_v = f * (s.v * sa - f * ca);
    let u3 = f * s.u / den;
    let v3 = num_v / den;
    let jac = [
        [f / den, -f * s.u * dden / (den * den)],
        [0.0, (f * sa * den - num_v * dden) / (den * den)],
    ];
    Some((Pixel::new(u3, v3), jac))
}

/// The 2-norm of `(a, b)`, exact or smoothed, with its gradient.
fn norm2(a: f64, b: f64, smooth: bool) -> (f64, [f64; 2]) {
    let n = if smooth {
        (a * a + b * b + NORM_EPS_PX * NORM_EPS_PX).sqrt()
    } else {
        a.hypot(b)
    };
    if n > 0.0 {
        (n, [a / n, b / n])
    } else {
        (0.0, [0.0, 0.0])
    }
}

fn pos(x: f64, mu: f64, smooth: bool) -> (f64, f64) {
    if smooth {
        hinge(x, mu)
    } else if x > 0.0 {
        (x, 1.0)
    } else {
        (0.0, 0.0)
    }
}

/// `g2` of Eq. 27 at the horizontal-plane pixel `s3` (dimensionless:
/// `|s3|^2 / f^2 - (R_M - dR)^2 / H^2`) and the width of its hinge.
fn range_excess(s3: Pixel, m: &ModelParams, c: &CostParams) -> (f64, f64) {
    let f2 = m.focal_px * m.focal_px;
    let h2 = m.altitude * m.altitude;
    let rm = c.range_limit_m - c.range_margin_m;
    let g2 = (s3.u * s3.u + s3.v * s3.v) / f2 - rm * rm / h2;
    (g2, c.hinge_smoothing * (c.range_limit_m * c.range_limit_m / h2))
}

/// The per-stage cost at a predicted state and its gradient with respect
/// to that state. `None` (exact form only) when `s3` is undefined.
fn stage(s: Pixel, pb: &Problem, k: &Kin, c: &CostParams, smooth: bool) -> Option<(f64, [f64; 2])> {
    let m = &pb.model;
    match pb.kind {
        CostKind::J1 => {
            let mut val = c.q_s[0] * s.u * s.u + c.q_s[1] * s.v * s.v;
            let mut g = [2.0 * c.q_s[0] * s.u, 2.0 * c.q_s[1] * s.v];
            if c.beta_1 > 0.0 {
                let (s3, j) = horizontal(s, k, smooth)?;
                let f2 = m.focal_px * m.focal_px;
                let (g2, mu) = range_excess(s3, m, c);
                let (hv, hd) = pos(g2, mu, smooth);
                val += c.beta_1 * hv;
                if hd != 0.0 {
                    let dg = [2.0 * s3.u / f2, 2.0 * s3.v / f2];
                    let k = c.beta_1 * hd;
                    g[0] += k * (dg[0] * j[0][0] + dg[1] * j[1][0]);
                    g[1] += k * (dg[0] * j[0][1] + dg[1] * j[1][1]);
                }
            }
            Some((val, g))
        }
        CostKind::J2 | CostKind::Jg => {
            let (s3, j) = horizontal(s, k, smooth)?;
            let val = c.q_s_g[0] * s3.u * s3.u + c.q_s_g[1] * s3.v * s3.v;
            let d = [2.0 * c.q_s_g[0] * s3.u, 2.0 * c.q_s_g[1] * s3.v];
            Some((val, [d[0] * j[0][0] + d[1] * j[1][0], d[0] * j[0][1] + d[1] * j[1][1]]))
        }
    }
}

/// The contraction term on `s(1|k)` against `s(0|k)` (Eqs. 24, 35, 37) and
/// its gradient with respect to `s(1|k)`.
fn contraction(s1: Pixel, s0: Pixel, pb: &Problem, k: &Kin, c: &CostParams, smooth: bool) -> Option<(f64, [f64; 2])> {
    let m = &pb.model;
    let mu = c.hinge_smoothing * m.focal_px;
    match pb.kind {
        CostKind::J1 => {
            let (n1, dn) = norm2(s1.u, s1.v, smooth);
            let (n0, _) = norm2(s0.u, s0.v, smooth);
            let (hv, hd) = pos(n1 - c.delta * n0, mu, smooth);
            let k = c.beta_2 * hd;
            Some((c.beta_2 * hv, [k * dn[0], k * dn[1]]))
        }
        CostKind::Jg => {
            let (a, j) = horizontal(s1, k, smooth)?;
            let (b, _) = horizontal(s0, k, smooth)?;
            let (n1, dn) = norm2(a.u, a.v, smooth);
            let (n0, _) = norm2(b.u, b.v, smooth);
            let (hv, hd) = pos(n1 - c.delta * n0, mu, smooth);
            let k = c.beta_g * hd;
            let d = [k * dn[0], k * dn[1]];
            Some((
                c.beta_g * hv,
                [d[0] * j[0][0] + d[1] * j[1][0], d[0] * j[0][1] + d[1] * j[1][1]],
            ))
        }
        CostKind::J2 => {
            let (a, j) = horizontal(s1, k, smooth)?;
            let (b, _) = horizontal(s0, k, smooth)?;
            let abs = |x: f64| norm2(x, 0.0, smooth);
            let (nu1, du) = abs(a.u);
            let (nv1, dv) = abs(a.v);
            let (hu, hdu) = pos(nu1 - c.delta * abs(b.u).0, mu, smooth);
            let (hv, hdv) = pos(nv1 - c.delta * abs(b.v).0, mu, smooth);
            let d = [c.a_2 * hdu * du[0], c.a_2 * hdv * dv[0]];
            Some((
                c.a_2 * (hu + hv),
                [d[0] * j[0][0] + d[1] * j[1][0], d[0] * j[0][1] + d[1] * j[1][1]],
            ))
        }
    }
}

fn input_cost(u: &[f64], previous: f64, q_u: f64) -> f64 {
    let mut prev = previous;
    let mut sum = 0.0;
    for &x in u {
        let d = x - prev;
        sum += q_u * d * d;
        prev = x;
    }
    sum
}

fn cost_inner(pb: &Problem, c: &CostParams, u: &[f64], ws: &mut Workspace, smooth: bool) -> f64 {
    let n = u.len();
    ws.ensure(n);
    ws.costates_valid = false;
    let Workspace { states, clamped, .. } = ws;
    let kin = Kin::with_motion(&pb.model, pb.motion);
    predict_inner(&kin, pb.start, u, c.dt, states, clamped, false);
    let mut total = input_cost(u, pb.previous, c.q_u);
    for s in states.iter().skip(1) {
        match stage(*s, pb, &kin, c, smooth) {
            Some((v, _)) => total += v,
            None => return f64::INFINITY,
        }
    }
    if let Some(s1) = states.get(1) {
        match contraction(*s1, pb.start, pb, &kin, c, smooth) {
            Some((v, _)) => total += v,
            None => return f64::INFINITY,
        }
    }
    total
}

/// The paper's cost (Eqs. 29, 36 or 38, with `max{., 0}` and 2-norms) of the
/// sequence `u` (rad/s), the reference definition. `+inf` when a predicted
/// ray reaches the horizon, where `s3` is undefined.
pub fn exact_cost(pb: &Problem, c: &CostParams, u: &[f64], ws: &mut Workspace) -> f64 {
    cost_inner(pb, c, u, ws, false)
}

/// The smoothed cost the gradient solver minimises (see the module doc):
/// finite for every finite `u`.
pub fn smooth_cost(pb: &Problem, c: &CostParams, u: &[f64], ws: &mut Workspace) -> f64 {
    cost_inner(pb, c, u, ws, true)
}

/// The smoothed cost and its exact gradient with respect to `u` (written
/// into `grad`, same length as `u`), by the adjoint of the Euler recursion:
/// `lambda(N) = dL/ds(N)`, `lambda(i) = dL/ds(i) + (I + dt A(i))^T
/// lambda(i+1)`, `dJ/du(i) = dt b(i)^T lambda(i+1) + dJ_u/du(i)`, with `A`,
/// `b` the state and input Jacobians of Eq. 8.
pub fn smooth_cost_gradient(pb: &Problem, c: &CostParams, u: &[f64], ws: &mut Workspace, grad: &mut [f64]) -> f64 {
    let n = u.len().min(grad.len());
    ws.ensure(u.len());
    let Workspace {
        states,
        clamped,
        costates,
        costates_valid,
    } = ws;
    let kin = Kin::with_motion(&pb.model, pb.motion);
    predict_inner(&kin, pb.start, u, c.dt, states, clamped, true);
    // Input-change terms.
    let mut total = input_cost(u, pb.previous, c.q_u);
    for i in 0..n {
        let prev = if i == 0 { pb.previous } else { u[i - 1] };
        let mut g = 2.0 * c.q_u * (u[i] - prev);
        if let Some(next) = u.get(i + 1) {
            g -= 2.0 * c.q_u * (next - u[i]);
        }
        grad[i] = g;
    }
    // Backward pass. With target motion the heading offset `psi(i)` is a
    // state too: `psi(i+1) = psi(i) + dt u(i)`, its costate
    // `lambda_psi(i) = lambda_psi(i+1) + dt (d rate(i) / d psi)^T lambda(i+1)`,
    // and `dJ/du(i)` gains `dt lambda_psi(i+1)`.
    let mut lam = [0.0_f64; 2];
    let mut lam_psi = 0.0_f64;
    let mut psi: f64 = if kin.moving {
        c.dt * u[..n].iter().sum::<f64>()
    } else {
        0.0
    };
    for i in (1..=n).rev() {
        let s = states[i];
        let (v, mut g) = stage(s, pb, &kin, c, true).unwrap_or((f64::INFINITY, [0.0; 2]));
        total += v;
        if i == 1 {
            let (cv, cg) = contraction(s, pb.start, pb, &kin, c, true).unwrap_or((f64::INFINITY, [0.0; 2]));
            total += cv;
            g[0] += cg[0];
            g[1] += cg[1];
        }
        // lambda(i) = dL/ds(i) + (I + dt A(i))^T lambda(i+1), then zeroed on
        // saturated axes (the saturation's derivative is 0 there).
        if i < n {
            let a = kin.state_jacobian_at(s, u[i], psi);
            let next = lam;
            lam[0] = g[0] + next[0] + c.dt * (a[0][0] * next[0] + a[1][0] * next[1]);
            lam[1] = g[1] + next[1] + c.dt * (a[0][1] * next[0] + a[1][1] * next[1]);
            if kin.moving {
                let (_, dp) = kin.motion(s, psi);
                lam_psi += c.dt * (dp[0] * next[0] + dp[1] * next[1]);
            }
        } else {
            lam = g;
        }
        let flags = clamped[i];
        if flags[0] {
            lam[0] = 0.0;
        }
        if flags[1] {
            lam[1] = 0.0;
        }
        costates[i] = lam;
        // s(i) = s(i-1) + dt rate(s(i-1), u(i-1)); psi(i) = psi(i-1) + dt u(i-1).
        let b = kin.yaw_column(states[i - 1]);
        grad[i - 1] += c.dt * (b[0] * lam[0] + b[1] * lam[1]);
        if kin.moving {
            grad[i - 1] += c.dt * lam_psi;
            psi -= c.dt * u[i - 1];
        }
    }
    *costates_valid = n == u.len();
    total
}

pub mod hessian;

#[cfg(test)]
mod tests;
