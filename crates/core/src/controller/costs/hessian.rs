//! The exact Hessian of the smoothed cost ([`super::smooth_cost`]) with
//! respect to the yaw-rate sequence `U` (rad/s), for the structured solver
//! (`controller::solver::sqp`).
//!
//! With `z_i = (s2(i), u_psi(i), psi(i))` the state, input and heading
//! offset of step `i` of the Euler recursion (Eq. 10 with Eq. 8, plus the
//! target-motion term), `M_i = dz_i / dU` its forward sensitivity and
//! `lambda(i+1)` the costate of the adjoint pass of
//! [`super::smooth_cost_gradient`], the Hessian is the second-order
//! adjoint
//!
//! `H = 2 Q_u D^T D + sum_i M_i^T (W_i + dt sum_k lambda_k(i+1) d2 rate_k / dz_i^2) M_i`
//!
//! where `D` takes the differences `u_i - u_(i-1)` (Eq. 22's input term)
//! and `W_i` is the Hessian of the stage cost of Eqs. 29, 36 or 38 at
//! `s2(i)` (the contraction term of Eqs. 24, 35 or 37 included at `i = 1`),
//! through the horizontal-plane map of Eq. 54 and its second derivatives.
//! Saturated axes (see `PIXEL_LIMIT`) have zero sensitivity and costate,
//! as in the gradient. The hinges' second derivative is `1/mu` inside their
//! quadratic piece and 0 elsewhere, so the Hessian is exact wherever the
//! smoothed cost is twice differentiable (everywhere but on the hinges'
//! two kinks and the soft floor's).
//!
//! The sum is not formed term by term (`O(N_p^3)`): with `x_i[j]` the
//! sensitivity of `(s2(i), psi(i))` to `u_psi(j)`, `x_(i+1)[j] = F_i x_i[j]`
//! for `j < i`, and `P_i = Qxx_i + F_i^T P_(i+1) F_i` accumulated backwards
//! (a Riccati-like pass over `3 x 3` blocks), every entry of a column `b`
//! is one product, `H[a][b] = x_b[a]^T (F_b^T P_(b+1) x_(b+1)[b] +
//! Qxu_b)`: `O(N_p^2)` small products in all.
//!
//! This module owns that arithmetic only. It reads the states, saturation
//! flags and costates the last gradient evaluation left in the
//! [`Workspace`] and never allocates once its [`HessianScratch`] is sized.

use super::{
    CostKind, CostParams, Kin, Problem, Workspace, hinge, horizontal, norm2, range_excess, smooth_cost_gradient,
};
use crate::geometry::Pixel;
use crate::model::TargetMotion;

/// Why a Hessian could not be formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum HessianError {
    /// The workspace does not hold a gradient evaluation of this horizon
    /// (call [`smooth_cost_gradient`] on the same sequence first).
    #[error("the workspace holds no gradient evaluation of a {0}-step sequence")]
    NoGradient(usize),
    /// The output buffer is not `N_p x N_p`.
    #[error("the Hessian buffer holds {got} elements, expected {expected}")]
    Length {
        /// Elements given.
        got: usize,
        /// `N_p^2`.
        expected: usize,
    },
}

/// Preallocated buffers of the Hessian, one entry per step of the
/// horizon: the stage-and-curvature blocks `Q_i`, the sensitivity
/// transitions `F_i`, the accumulated blocks `P_i` and the forward
/// sensitivities `x_i[j] = d (s2(i), psi(i)) / d u_psi(j)` (pixels and rad
/// per rad/s).
#[derive(Debug, Clone, Default)]
pub struct HessianScratch {
    q: Vec<[[f64; 4]; 4]>,
    f: Vec<Block>,
    p: Vec<Block>,
    sens: Vec<[f64; 3]>,
}

/// A 3 x 3 block over `x = (u2, v2, psi)`.
type Block = [[f64; 3]; 3];

impl HessianScratch {
    /// Buffers for a horizon of `horizon` steps.
    pub fn new(horizon: usize) -> Self {
        let mut s = Self::default();
        s.ensure(horizon);
        s
    }

    /// Size the buffers for `horizon` steps (allocates only when it grows).
    fn ensure(&mut self, horizon: usize) {
        self.q.resize(horizon + 1, [[0.0; 4]; 4]);
        self.f.resize(horizon + 1, [[0.0; 3]; 3]);
        self.p.resize(horizon + 2, [[0.0; 3]; 3]);
        self.sens.resize(horizon, [0.0; 3]);
    }
}

/// The smoothed cost, its gradient (into `grad`, `N_p` elements) and its
/// exact Hessian (into `hess`, row-major `N_p x N_p`, symmetric) at `u`.
///
/// # Errors
/// A `hess` or `grad` of the wrong length.
pub fn smooth_cost_hessian(
    pb: &Problem,
    c: &CostParams,
    u: &[f64],
    ws: &mut Workspace,
    scratch: &mut HessianScratch,
    grad: &mut [f64],
    hess: &mut [f64],
) -> Result<f64, HessianError> {
    let value = smooth_cost_gradient(pb, c, u, ws, grad);
    if grad.len() != u.len() {
        return Err(HessianError::NoGradient(u.len()));
    }
    hessian_after_gradient(pb, c, u, ws, scratch, hess)?;
    Ok(value)
}

/// The exact Hessian at `u` (row-major `N_p x N_p` into `hess`), from the
/// states and costates that [`smooth_cost_gradient`] left in `ws` for the
/// same problem, cost constants and `u`: the cheap second half of
/// [`smooth_cost_hessian`] when the gradient is already there.
///
/// # Errors
/// No gradient evaluation in `ws` (or one of another horizon, or one
/// followed by another cost evaluation), or a `hess` of the wrong length.
pub fn hessian_after_gradient(
    pb: &Problem,
    c: &CostParams,
    u: &[f64],
    ws: &Workspace,
    scratch: &mut HessianScratch,
    hess: &mut [f64],
) -> Result<(), HessianError> {
    let n = u.len();
    if !ws.costates_valid || ws.states.len() != n + 1 {
        return Err(HessianError::NoGradient(n));
    }
    if hess.len() != n * n {
        return Err(HessianError::Length {
            got: hess.len(),
            expected: n * n,
        });
    }
    scratch.ensure(n);
    hess.fill(0.0);
    // 2 Q_u D^T D (upper triangle; mirrored at the end).
    for i in 0..n {
        hess[i * n + i] += 2.0 * c.q_u * if i + 1 < n { 2.0 } else { 1.0 };
        if i + 1 < n {
            hess[i * n + i + 1] -= 2.0 * c.q_u;
        }
    }
    let kin = Kin::with_motion(&pb.model, pb.motion);
    let dt = c.dt;
    let HessianScratch { q, f, p, sens } = scratch;
    // The blocks of every step: `Q_i` over `(u2, v2, u_psi, psi)` and the
    // transition `F_i` of the sensitivities from step i to i + 1.
    let mut psi = 0.0;
    for i in 1..=n {
        let s = ws.states[i];
        psi += dt * u[i - 1];
        q[i] = step_block(pb, c, &kin, i, u, psi, ws);
        if i < n {
            f[i] = transition(&kin, s, u[i], psi, ws.clamped[i + 1], dt);
        }
    }
    // P_i = sum_(k >= i) Phi_(k,i)^T Qxx_k Phi_(k,i), backwards:
    // P_i = Qxx_i + F_i^T P_(i+1) F_i.
    p[n + 1] = [[0.0; 3]; 3];
    for i in (1..=n).rev() {
        let mut blk = state_part(&q[i]);
        if i < n {
            let fpf = congruence(&f[i], &p[i + 1]);
            for (row, add) in blk.iter_mut().zip(fpf) {
                for (x, a) in row.iter_mut().zip(add) {
                    *x += a;
                }
            }
        }
        p[i] = blk;
    }
    // Column b: its sensitivity enters at step b + 1 as `y`, so
    // H[b][b] = y^T P_(b+1) y + Q_b[u][u] and, for a < b,
    // H[a][b] = x_b[a]^T (F_b^T P_(b+1) y + Q_b[x][u]).
    for b in 0..n {
        let y = input_column(&kin, ws.states[b], ws.clamped[b + 1], dt);
        let py = mul(&p[b + 1], y);
        hess[b * n + b] += dot(y, py);
        if b >= 1 {
            hess[b * n + b] += q[b][2][2];
            let fp = mul_transposed(&f[b], py);
            let w = [fp[0] + q[b][0][2], fp[1] + q[b][1][2], fp[2] + q[b][3][2]];
            for (a, x) in sens.iter_mut().enumerate().take(b) {
                hess[a * n + b] += dot(*x, w);
                *x = mul(&f[b], *x);
            }
        }
        sens[b] = y;
    }
    for a in 0..n {
        for b in 0..a {
            hess[a * n + b] = hess[b * n + a];
        }
    }
    Ok(())
}

/// `Q_i` over `z = (u2, v2, u_psi, psi)` at step `i` (1 to `N_p`): the
/// stage cost's Hessian in `s2(i)` (the contraction term's too at `i = 1`)
/// and, when `i < N_p`, `dt` times the dynamics' curvature weighted by the
/// costate `lambda(i+1)`.
fn step_block(pb: &Problem, c: &CostParams, kin: &Kin, i: usize, u: &[f64], psi: f64, ws: &Workspace) -> [[f64; 4]; 4] {
    let s = ws.states[i];
    let mut q = [[0.0_f64; 4]; 4];
    let mut w = stage_hessian(s, pb, kin, c);
    if i == 1 {
        let wc = contraction_hessian(s, pb.start, pb, kin, c);
        for (row, add) in w.iter_mut().zip(wc) {
            row[0] += add[0];
            row[1] += add[1];
        }
    }
    for a in 0..2 {
        for b in 0..2 {
            q[a][b] = w[a][b];
        }
    }
    if i < u.len() {
        let lam = dynamics_curvature(kin, s, u[i], psi, ws.costates[i + 1]);
        for a in 0..4 {
            for b in 0..4 {
                q[a][b] += c.dt * lam[a][b];
            }
        }
    }
    q
}

/// `F_i`: `x_(i+1) = F_i x_i` for the sensitivity `x = (u2, v2, psi)` of
/// an earlier input, `C_(i+1) ((I + dt A_i) s + dt m_i psi)` and `psi`,
/// with `A_i`, `m_i` the state and heading Jacobians of the rate at step
/// `i` and `C_(i+1)` zeroing saturated axes.
fn transition(kin: &Kin, s: Pixel, u_i: f64, psi: f64, clamped: [bool; 2], dt: f64) -> Block {
    let a = kin.state_jacobian_at(s, u_i, psi);
    let m = if kin.moving { kin.motion(s, psi).1 } else { [0.0; 2] };
    let mut out = [[0.0; 3]; 3];
    for r in 0..2 {
        if !clamped[r] {
            out[r] = [dt * a[r][0], dt * a[r][1], dt * m[r]];
            out[r][r] += 1.0;
        }
    }
    out[2][2] = 1.0;
    out
}

/// The sensitivity of step `i + 1` to `u_psi(i)`: `(C_(i+1) dt b_i, dt)`.
fn input_column(kin: &Kin, s: Pixel, clamped: [bool; 2], dt: f64) -> [f64; 3] {
    let b = kin.yaw_column(s);
    let keep = |axis: usize| if clamped[axis] { 0.0 } else { dt * b[axis] };
    [keep(0), keep(1), dt]
}

/// The `(u2, v2, psi)` block of `Q`.
fn state_part(q: &[[f64; 4]; 4]) -> Block {
    const IDX: [usize; 3] = [0, 1, 3];
    let mut out = [[0.0; 3]; 3];
    for (a, &i) in IDX.iter().enumerate() {
        for (b, &j) in IDX.iter().enumerate() {
            out[a][b] = q[i][j];
        }
    }
    out
}

/// `F^T P F`.
fn congruence(f: &Block, p: &Block) -> Block {
    let mut pf = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            pf[r][c] = p[r][0] * f[0][c] + p[r][1] * f[1][c] + p[r][2] * f[2][c];
        }
    }
    let mut out = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            out[r][c] = f[0][r] * pf[0][c] + f[1][r] * pf[1][c] + f[2][r] * pf[2][c];
        }
    }
    out
}

fn mul(m: &Block, x: [f64; 3]) -> [f64; 3] {
    [dot(m[0], x), dot(m[1], x), dot(m[2], x)]
}

fn mul_transposed(m: &Block, x: [f64; 3]) -> [f64; 3] {
    let col = |c: usize| m[0][c] * x[0] + m[1][c] * x[1] + m[2][c] * x[2];
    [col(0), col(1), col(2)]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `sum_k mu_k d2 rate_k / dz^2` over `z = (u2, v2, u_psi, psi)` at step
/// `i` (without the factor `dt`): the curvature of Eq. 8 (bilinear in the
/// pixel and the yaw rate) and of the target-motion term.
fn dynamics_curvature(kin: &Kin, s: Pixel, w: f64, psi: f64, mu: [f64; 2]) -> [[f64; 4]; 4] {
    let (f, sa, ca, h) = (kin.f, kin.sa, kin.ca, kin.h);
    let mut q = [[0.0; 4]; 4];
    q[0][0] = mu[0] * w * 2.0 * ca / f;
    q[0][1] = mu[1] * w * ca / f;
    q[0][2] = mu[0] * 2.0 * s.u * ca / f + mu[1] * (s.v * ca / f + sa);
    q[1][2] = -mu[0] * sa + mu[1] * s.u * ca / f;
    if kin.moving {
        let m = kin.m.rotated(psi);
        q[0][1] += mu[0] * ca * ca / (h * f) * m.left;
        q[1][1] += mu[1] * 2.0 * ca * ca / (h * f) * m.left;
        let jp = kin.motion_jacobian(
            s,
            TargetMotion {
                forward: m.left,
                left: -m.forward,
            },
        );
        q[0][3] = mu[0] * jp[0][0] + mu[1] * jp[1][0];
        q[1][3] = mu[0] * jp[0][1] + mu[1] * jp[1][1];
        let (t, _) = kin.motion(s, psi);
        q[3][3] = -(mu[0] * t[0] + mu[1] * t[1]);
    }
    // The lower triangle (q[2][3] is zero: the rate is linear in u_psi and
    // psi enters through the motion term only).
    (q[1][0], q[2][0], q[2][1], q[3][0], q[3][1]) = (q[0][1], q[0][2], q[1][2], q[0][3], q[1][3]);
    q
}

/// The second derivative of [`hinge`]: `1/mu` on its quadratic piece, 0
/// elsewhere.
fn hinge_curvature(x: f64, mu: f64) -> f64 {
    if x > 0.0 && x < mu { 1.0 / mu } else { 0.0 }
}

/// The Hessians `[d2 u3 / ds2^2, d2 v3 / ds2^2]` of the smoothed
/// horizontal-plane map of Eq. 54 (see `horizontal`): `u3 = f u2 / den`,
/// `v3 = f (v2 sin(alpha) - f cos(alpha)) / den`, with `den` the softly
/// floored `v2 cos(alpha) + f sin(alpha)`.
fn horizontal_curvature(s: Pixel, k: &Kin) -> [[[f64; 2]; 2]; 2] {
    let (f, sa, ca) = (k.f, k.sa, k.ca);
    let raw = s.v * ca + f * sa;
    let d0 = 0.1 * f * sa;
    let (den, d1, d2) = if raw >= d0 {
        (raw, ca, 0.0)
    } else {
        let e = ((raw - d0) / d0).exp();
        (d0 * e, e * ca, e * ca * ca / d0)
    };
    let num = f * (s.v * sa - f * ca);
    let num1 = f * sa;
    let (den2, den3) = (den * den, den * den * den);
    let u_uv = -f * d1 / den2;
    let u_vv = f * s.u * (2.0 * d1 * d1 / den3 - d2 / den2);
    let v_vv = -num * d2 / den2 - 2.0 * d1 * (num1 * den - num * d1) / den3;
    [[[0.0, u_uv], [u_uv, u_vv]], [[0.0, 0.0], [0.0, v_vv]]]
}

/// The Hessian in `s2` of `phi(s3(s2))` from the gradient `g` and Hessian
/// `gg` of `phi` in `s3`: `J^T gg J + g_u d2 u3 + g_v d2 v3`.
fn through_s3(j: &[[f64; 2]; 2], cur: &[[[f64; 2]; 2]; 2], g: [f64; 2], gg: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let mut out = [[0.0; 2]; 2];
    for a in 0..2 {
        for b in 0..2 {
            let mut v = g[0] * cur[0][a][b] + g[1] * cur[1][a][b];
            for k in 0..2 {
                for l in 0..2 {
                    v += j[k][a] * gg[k][l] * j[l][b];
                }
            }
            out[a][b] = v;
        }
    }
    out
}

/// Gradient and Hessian of `weight * hinge(n(x) - offset, mu)` in `x`, with
/// `n` the smoothed 2-norm of the contraction terms.
fn hinged_norm(x: Pixel, offset: f64, mu: f64, weight: f64) -> ([f64; 2], [[f64; 2]; 2]) {
    let (n, dn) = norm2(x.u, x.v, true);
    let arg = n - offset;
    let (_, hd) = hinge(arg, mu);
    let hc = hinge_curvature(arg, mu);
    let mut gg = [[0.0; 2]; 2];
    for a in 0..2 {
        for b in 0..2 {
            let eye = if a == b { 1.0 } else { 0.0 };
            gg[a][b] = weight * (hd * (eye - dn[a] * dn[b]) / n + hc * dn[a] * dn[b]);
        }
    }
    ([weight * hd * dn[0], weight * hd * dn[1]], gg)
}

/// The Hessian in `s2` of the smoothed stage cost of `pb.kind` at `s`.
fn stage_hessian(s: Pixel, pb: &Problem, k: &Kin, c: &CostParams) -> [[f64; 2]; 2] {
    let m = &pb.model;
    let Some((s3, j)) = horizontal(s, k, true) else {
        return [[0.0; 2]; 2];
    };
    match pb.kind {
        CostKind::J1 => {
            let mut out = [[2.0 * c.q_s[0], 0.0], [0.0, 2.0 * c.q_s[1]]];
            if c.beta_1 > 0.0 {
                let (g2, mu) = range_excess(s3, m, c);
                let (_, hd) = hinge(g2, mu);
                let hc = hinge_curvature(g2, mu);
                if hd != 0.0 || hc != 0.0 {
                    let f2 = m.focal_px * m.focal_px;
                    let dg = [2.0 * s3.u / f2, 2.0 * s3.v / f2];
                    let b = c.beta_1;
                    let gg = [
                        [b * (hd * 2.0 / f2 + hc * dg[0] * dg[0]), b * hc * dg[0] * dg[1]],
                        [b * hc * dg[1] * dg[0], b * (hd * 2.0 / f2 + hc * dg[1] * dg[1])],
                    ];
                    let w = through_s3(&j, &horizontal_curvature(s, k), [b * hd * dg[0], b * hd * dg[1]], gg);
                    for (row, add) in out.iter_mut().zip(w) {
                        row[0] += add[0];
                        row[1] += add[1];
                    }
                }
            }
            out
        }
        CostKind::J2 | CostKind::Jg => {
            let g = [2.0 * c.q_s_g[0] * s3.u, 2.0 * c.q_s_g[1] * s3.v];
            let gg = [[2.0 * c.q_s_g[0], 0.0], [0.0, 2.0 * c.q_s_g[1]]];
            through_s3(&j, &horizontal_curvature(s, k), g, gg)
        }
    }
}

/// The Hessian in `s2(1)` of the smoothed contraction term (Eqs. 24, 35,
/// 37) against `s2(0) = s0`.
fn contraction_hessian(s1: Pixel, s0: Pixel, pb: &Problem, k: &Kin, c: &CostParams) -> [[f64; 2]; 2] {
    let mu = c.hinge_smoothing * pb.model.focal_px;
    match pb.kind {
        CostKind::J1 => {
            let (n0, _) = norm2(s0.u, s0.v, true);
            hinged_norm(s1, c.delta * n0, mu, c.beta_2).1
        }
        CostKind::Jg => {
            let (Some((a, j)), Some((b, _))) = (horizontal(s1, k, true), horizontal(s0, k, true)) else {
                return [[0.0; 2]; 2];
            };
            let (n0, _) = norm2(b.u, b.v, true);
            let (g, gg) = hinged_norm(a, c.delta * n0, mu, c.beta_g);
            through_s3(&j, &horizontal_curvature(s1, k), g, gg)
        }
        CostKind::J2 => {
            let (Some((a, j)), Some((b, _))) = (horizontal(s1, k, true), horizontal(s0, k, true)) else {
                return [[0.0; 2]; 2];
            };
            let mut g = [0.0; 2];
            let mut gg = [[0.0; 2]; 2];
            for (axis, (x, x0)) in [(a.u, b.u), (a.v, b.v)].into_iter().enumerate() {
                let (n, dn) = norm2(x, 0.0, true);
                let arg = n - c.delta * norm2(x0, 0.0, true).0;
                let (_, hd) = hinge(arg, mu);
                let hc = hinge_curvature(arg, mu);
                g[axis] = c.a_2 * hd * dn[0];
                gg[axis][axis] = c.a_2 * (hd * (1.0 - dn[0] * dn[0]) / n + hc * dn[0] * dn[0]);
            }
            through_s3(&j, &horizontal_curvature(s1, k), g, gg)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Params;
    use crate::model::ModelParams;
    use rand::{Rng, SeedableRng};

    /// The Hessian against central differences of the adjoint gradient
    /// (`smooth_cost_gradient`, itself checked against differences of the
    /// cost), for every cost, a still and a moving target, at random states
    /// and sequences. Dropping the dynamics' curvature (the costate terms)
    /// or a stage term makes it fail.
    #[test]
    fn hessian_matches_central_differences_of_the_gradient() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        let p = Params::default();
        let c = CostParams::from_params(&p);
        let n = 20;
        let mut ws = Workspace::new(n);
        let mut scratch = HessianScratch::new(n);
        let (mut g, mut gp, mut gm) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mut hess = vec![0.0; n * n];
        let mut worst = 0.0_f64;
        for kind in [CostKind::J1, CostKind::J2, CostKind::Jg] {
            for trial in 0..30 {
                let motion = if trial % 2 == 0 {
                    TargetMotion::default()
                } else {
                    TargetMotion {
                        forward: rng.random_range(-12.0..12.0),
                        left: rng.random_range(-12.0..12.0),
                    }
                };
                let pb = Problem {
                    model: ModelParams::nominal(&p),
                    start: Pixel::new(rng.random_range(-600.0..600.0), rng.random_range(-340.0..340.0)),
                    previous: rng.random_range(-0.5..0.5),
                    kind,
                    motion,
                };
                let u: Vec<f64> = (0..n).map(|_| rng.random_range(-0.5..0.5)).collect();
                let j = smooth_cost_hessian(&pb, &c, &u, &mut ws, &mut scratch, &mut g, &mut hess).unwrap();
                assert!((j - crate::controller::costs::smooth_cost(&pb, &c, &u, &mut ws)).abs() <= 1e-9 * j.abs());
                let scale = hess.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
                let h = 1e-6;
                let mut up = u.clone();
                for col in 0..n {
                    up[col] = u[col] + h;
                    smooth_cost_gradient(&pb, &c, &up, &mut ws, &mut gp);
                    up[col] = u[col] - h;
                    smooth_cost_gradient(&pb, &c, &up, &mut ws, &mut gm);
                    up[col] = u[col];
                    for row in 0..n {
                        let fd = (gp[row] - gm[row]) / (2.0 * h);
                        let err = (fd - hess[row * n + col]).abs() / scale;
                        worst = worst.max(err);
                        // Differences of a piecewise-C2 gradient: relative
                        // 1e-5 of the Hessian's largest element.
                        assert!(
                            err <= 1e-5,
                            "{kind:?} {motion:?} ({row}, {col}): {} vs fd {fd} (scale {scale})",
                            hess[row * n + col]
                        );
                    }
                }
                for a in 0..n {
                    for b in 0..n {
                        assert_eq!(hess[a * n + b], hess[b * n + a]);
                    }
                }
            }
        }
        println!("largest |H - fd| / max |H|: {worst:.2e}");
    }

    #[test]
    fn a_stale_workspace_is_refused() {
        let p = Params::default();
        let c = CostParams::from_params(&p);
        let pb = Problem {
            model: ModelParams::nominal(&p),
            start: Pixel::new(100.0, -50.0),
            previous: 0.0,
            kind: CostKind::J1,
            motion: TargetMotion::default(),
        };
        let u = vec![0.1; 20];
        let mut ws = Workspace::new(20);
        let mut scratch = HessianScratch::new(20);
        let mut hess = vec![0.0; 400];
        crate::controller::costs::smooth_cost(&pb, &c, &u, &mut ws);
        assert_eq!(
            hessian_after_gradient(&pb, &c, &u, &ws, &mut scratch, &mut hess),
            Err(HessianError::NoGradient(20))
        );
        let mut g = vec![0.0; 20];
        smooth_cost_gradient(&pb, &c, &u, &mut ws, &mut g);
        assert_eq!(
            hessian_after_gradient(&pb, &c, &u, &ws, &mut scratch, &mut hess),
            Ok(())
        );
        let mut short = vec![0.0; 399];
        assert!(matches!(
            hessian_after_gradient(&pb, &c, &u, &ws, &mut scratch, &mut short),
            Err(HessianError::Length { got: 399, .. })
        ));
    }
}
