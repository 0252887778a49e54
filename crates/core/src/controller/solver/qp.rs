//! A dense primal active-set method for the small strictly convex
//! quadratic programs of the structured solver (`sqp`):
//!
//! `min_x 1/2 x^T H x + g^T x  s.t.  lb <= x <= ub,  clo <= C x <= chi`
//!
//! with `H` (`n x n`) positive definite, simple bounds on every variable and
//! `m` general rows `C` (dense, `m x n`). It starts from a feasible `x` and
//! the constraints active there (the warm start: an SQP step starts where
//! the previous one left its active set), solves each equality-constrained
//! subproblem by a Cholesky factor of `H` on the free variables (computed
//! once per solve, then updated in `O(k^2)` as a bound joins or leaves the
//! working set) and the Schur complement of the active rows (range space;
//! rows that are prefix sums, [`Rows::Prefix`], cost `O(n)`), takes the longest
//! feasible step and adds the blocking constraint, or drops the active
//! constraint of most negative multiplier (Nocedal and Wright, Numerical
//! Optimization, 2nd ed., Algorithm 16.3). Bounds fix their variable, so the
//! common case (the rate limits of Eq. 13 in the increments of the yaw rate)
//! costs a factor of a smaller matrix, not a larger one. Blocking
//! constraints are independent of the working set by construction; the
//! rows of a warm start are checked for independence as they are factored.
//!
//! Every iterate stays feasible and the objective never increases, so a
//! solve stopped at its iteration cap still returns a feasible descent
//! point. This module owns the linear algebra of one QP; it knows nothing of
//! the MPC, the costs or time. Its buffers are allocated once for `n` and
//! `m`; a solve never allocates.

/// Which side of a constraint is in the working set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Not in the working set.
    Inactive,
    /// At its lower limit (`lb_i` or `clo_r`).
    Lower,
    /// At its upper limit (`ub_i` or `chi_r`).
    Upper,
}

/// How a QP solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpStatus {
    /// The KKT conditions hold to rounding: the unique minimiser.
    Optimal,
    /// The iteration cap stopped it at a feasible point no worse than the
    /// start.
    MaxIterations,
    /// `H` is not positive definite on the free variables (or a factor
    /// broke down): `x` is left where the last step put it.
    NotConvex,
}

/// The general rows `C` of a QP.
#[derive(Debug, Clone, Copy)]
pub enum Rows<'a> {
    /// Dense, row-major `m x n`.
    Dense(&'a [f64]),
    /// The prefix sums `(C x)_r = x_0 + .. + x_r`, `m = n` (the
    /// lower-triangular ones: the SQP's rates from its increments), applied
    /// in `O(n)`.
    Prefix,
}

impl Rows<'_> {
    /// `C_ri`.
    fn coeff(&self, r: usize, i: usize, n: usize) -> f64 {
        match self {
            Rows::Dense(c) => c[r * n + i],
            Rows::Prefix => f64::from(u8::from(i <= r)),
        }
    }

    /// `out = C x`.
    fn times(&self, x: &[f64], out: &mut [f64]) {
        match self {
            Rows::Dense(c) => mat_vec(c, x, out),
            Rows::Prefix => {
                let mut acc = 0.0;
                for (o, xi) in out.iter_mut().zip(x) {
                    acc += xi;
                    *o = acc;
                }
            }
        }
    }

    /// Whether `C` is `m x n`.
    fn sized(&self, m: usize, n: usize) -> bool {
        match self {
            Rows::Dense(c) => c.len() == m * n,
            Rows::Prefix => m == n,
        }
    }
}

/// The data of one QP, borrowed: `h` row-major `n x n`.
#[derive(Debug, Clone, Copy)]
pub struct QpData<'a> {
    /// `H`, positive definite.
    pub h: &'a [f64],
    /// `g`.
    pub g: &'a [f64],
    /// Lower bounds `lb` (`-inf` allowed).
    pub lb: &'a [f64],
    /// Upper bounds `ub` (`+inf` allowed).
    pub ub: &'a [f64],
    /// The general rows `C`.
    pub c: Rows<'a>,
    /// Their lower limits `clo`.
    pub clo: &'a [f64],
    /// Their upper limits `chi`.
    pub chi: &'a [f64],
}

/// A constraint counts as active at a point within this distance.
pub const ACTIVE_TOLERANCE: f64 = 1e-12;

/// A subproblem step no longer than this times `max(1, |x|_inf)` is
/// rounding: the subproblem's minimiser is the current point.
const STEP_ROUNDING: f64 = 1e-13;

/// A row whose change along a step is at most this times `|q|_inf` times
/// its 1-norm moves by the solves' rounding only (it is spanned by the
/// working set): it never blocks. Skipping a row that truly moves that
/// little can violate it by at most that much, 1e-9 of the step.
const ROW_ROUNDING: f64 = 1e-9;

/// One QP solver: the working set and every buffer, sized once.
#[derive(Debug, Clone)]
pub struct ActiveSetQp {
    n: usize,
    m: usize,
    bound: Vec<Side>,
    row: Vec<Side>,
    /// Rows of the working set found to depend on the others (dropped):
    /// a step in the working set's null space cannot move them.
    dependent: Vec<bool>,
    /// The free variables, in the order of the factor's rows.
    free: Vec<usize>,
    rows: Vec<usize>,
    /// Cholesky factor of `H` on the free variables (lower, stride `n`).
    chol: Vec<f64>,
    /// `L^-1 C_(r,F)^T` of the k-th active row at `v[k n ..]`.
    v: Vec<f64>,
    /// Cholesky factor of the Schur complement `V^T V` (lower, stride `m`).
    schur: Vec<f64>,
    grad: Vec<f64>,
    step: Vec<f64>,
    work: Vec<f64>,
    cx: Vec<f64>,
    /// `(C_r q, sum_(i free) |C_ri|)` of each row (prefix rows only).
    row_step: Vec<(f64, f64)>,
    mu: Vec<f64>,
    z: Vec<f64>,
    bound_mult: Vec<f64>,
    row_mult: Vec<f64>,
}

impl ActiveSetQp {
    /// Buffers for `n` variables and `m` general rows.
    pub fn new(n: usize, m: usize) -> Self {
        Self {
            n,
            m,
            bound: vec![Side::Inactive; n],
            row: vec![Side::Inactive; m],
            dependent: vec![false; m],
            free: Vec::with_capacity(n),
            rows: Vec::with_capacity(m),
            chol: vec![0.0; n * n],
            v: vec![0.0; m * n],
            schur: vec![0.0; m * m],
            grad: vec![0.0; n],
            step: vec![0.0; n],
            work: vec![0.0; n],
            cx: vec![0.0; m],
            row_step: vec![(0.0, 0.0); m],
            mu: vec![0.0; m],
            z: vec![0.0; m],
            bound_mult: vec![0.0; n],
            row_mult: vec![0.0; m],
        }
    }

    /// The multipliers of the last solve, in the convention
    /// `H x + g + nu + C^T mu = 0`: `nu_i >= 0` at an upper bound, `<= 0` at
    /// a lower one, 0 when free; the same for `mu_r` and the rows.
    pub fn multipliers(&self) -> (&[f64], &[f64]) {
        (&self.bound_mult, &self.row_mult)
    }

    /// The working set of the last solve: bounds, then rows.
    pub fn working_set(&self) -> (&[Side], &[Side]) {
        (&self.bound, &self.row)
    }

    /// Minimise from the feasible point `x` (within [`ACTIVE_TOLERANCE`]);
    /// on return `x` holds the solution (or the last feasible iterate) and
    /// [`ActiveSetQp::multipliers`] its multipliers. Returns the status and
    /// the iterations (one per subproblem solved).
    ///
    /// The caller guarantees the sizes (`n`, `m` of [`ActiveSetQp::new`]);
    /// a mismatch returns [`QpStatus::NotConvex`] with `x` untouched.
    pub fn solve(&mut self, d: &QpData<'_>, x: &mut [f64]) -> (QpStatus, usize) {
        let (n, m) = (self.n, self.m);
        let sized = d.h.len() == n * n
            && d.g.len() == n
            && d.lb.len() == n
            && d.ub.len() == n
            && d.c.sized(m, n)
            && d.clo.len() == m
            && d.chi.len() == m
            && x.len() == n;
        if !sized {
            return (QpStatus::NotConvex, 0);
        }
        self.start_working_set(d, x);
        let g_scale = d.g.iter().fold(1.0_f64, |a, v| a.max(v.abs()));
        let max_iterations = 3 * (n + m) + 10;
        // After a zero-length step (a degenerate vertex, e.g. a magnitude
        // row of Eq. 12 reached exactly by rate-limited increments) the
        // least-index rule picks the constraint to drop: no cycling.
        let mut degenerate = false;
        // One factor per solve; each change of the free set updates it.
        if !self.factor_free(d.h) {
            return (QpStatus::NotConvex, 1);
        }
        for it in 1..=max_iterations {
            mat_vec(d.h, x, &mut self.grad);
            for (gi, bi) in self.grad.iter_mut().zip(d.g) {
                *gi += bi;
            }
            d.c.times(x, &mut self.cx);
            self.factor_rows(d.c);
            self.subproblem_step();
            // A step at rounding level (the subproblem's minimiser is `x`)
            // is no step.
            let x_scale = x.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
            let moving = self.step.iter().any(|q| q.abs() > STEP_ROUNDING * x_scale);
            if moving {
                let (alpha, blocking) = self.ratio_test(d, x);
                for &i in &self.free {
                    x[i] += alpha * self.step[i];
                }
                degenerate |= alpha <= 0.0;
                if let Some(b) = blocking {
                    self.add_blocking(b, d, x);
                    if let Blocking::Bound(i, _) = b {
                        self.remove_free(i);
                    }
                    continue;
                }
            }
            // A full step (or none): the subproblem's minimiser. Its
            // multipliers decide.
            self.multipliers_at_step(d);
            match self.to_drop(g_scale, degenerate) {
                None => return (QpStatus::Optimal, it),
                Some(Blocking::Bound(i, _)) => {
                    self.bound[i] = Side::Inactive;
                    if !self.append_free(i, d.h) {
                        return (QpStatus::NotConvex, it);
                    }
                }
                Some(Blocking::Row(r, _)) => self.row[r] = Side::Inactive,
            }
        }
        self.multipliers_at_step(d);
        (QpStatus::MaxIterations, max_iterations)
    }

    /// The working set of a warm start: every bound and row active at `x`
    /// (bounds snapped onto their limit); rows are checked for
    /// independence when factored.
    fn start_working_set(&mut self, d: &QpData<'_>, x: &mut [f64]) {
        for (i, (xi, side)) in x.iter_mut().zip(self.bound.iter_mut()).enumerate() {
            *side = if *xi - d.lb[i] <= ACTIVE_TOLERANCE {
                *xi = d.lb[i];
                Side::Lower
            } else if d.ub[i] - *xi <= ACTIVE_TOLERANCE {
                *xi = d.ub[i];
                Side::Upper
            } else {
                Side::Inactive
            };
        }
        d.c.times(x, &mut self.cx);
        for r in 0..self.m {
            self.row[r] = if self.cx[r] - d.clo[r] <= ACTIVE_TOLERANCE {
                Side::Lower
            } else if d.chi[r] - self.cx[r] <= ACTIVE_TOLERANCE {
                Side::Upper
            } else {
                Side::Inactive
            };
        }
    }

    /// Cholesky factor of `H` on the free variables (in index order; the
    /// updates of [`Self::remove_free`] and [`Self::append_free`] keep the
    /// order of the factor's rows in `free`); false if it breaks
    /// down (not positive definite).
    fn factor_free(&mut self, h: &[f64]) -> bool {
        let n = self.n;
        self.free.clear();
        self.free.extend((0..n).filter(|&i| self.bound[i] == Side::Inactive));
        let k = self.free.len();
        for (a, &i) in self.free.iter().enumerate() {
            for (b, &j) in self.free.iter().enumerate().take(a + 1) {
                self.chol[a * n + b] = h[i * n + j];
            }
        }
        cholesky(&mut self.chol, k, n)
    }

    /// Take the free variable `i` out of the factor: its row goes, and
    /// Givens rotations of the columns after it restore the triangle
    /// (`L Q` with `Q` orthogonal factors the same matrix), `O(k^2)`.
    fn remove_free(&mut self, i: usize) {
        let n = self.n;
        let Some(p) = self.free.iter().position(|&j| j == i) else {
            return;
        };
        let k = self.free.len();
        self.free.remove(p);
        for r in p + 1..k {
            self.chol.copy_within(r * n..r * n + r + 1, (r - 1) * n);
        }
        // Rows p..k-1 now reach one column past the diagonal.
        for j in p..k - 1 {
            let (a, b) = (self.chol[j * n + j], self.chol[j * n + j + 1]);
            let r = a.hypot(b);
            if r == 0.0 {
                continue;
            }
            let (c, s) = (a / r, b / r);
            for row in j..k - 1 {
                let (x, y) = (self.chol[row * n + j], self.chol[row * n + j + 1]);
                self.chol[row * n + j] = c * x + s * y;
                self.chol[row * n + j + 1] = c * y - s * x;
            }
            self.chol[j * n + j] = r;
            self.chol[j * n + j + 1] = 0.0;
        }
    }

    /// Bring the variable `i` into the factor as its last row: `L l =
    /// H_(F,i)`, pivot `sqrt(H_ii - l^T l)`, `O(k^2)`; false if the pivot
    /// is not positive (`H` not positive definite on the new free set).
    fn append_free(&mut self, i: usize, h: &[f64]) -> bool {
        let n = self.n;
        let k = self.free.len();
        let (before, rest) = self.chol.split_at_mut(k * n);
        let row = &mut rest[..=k];
        for (a, &j) in self.free.iter().enumerate() {
            row[a] = h[i * n + j];
        }
        forward(before, n, &mut row[..k]);
        let pivot = h[i * n + i] - row[..k].iter().map(|x| x * x).sum::<f64>();
        // A NaN pivot fails too.
        let positive = pivot > 0.0 && pivot.is_finite();
        if !positive {
            return false;
        }
        row[k] = pivot.sqrt();
        self.free.push(i);
        true
    }

    /// `v_k = L^-1 C_(r,F)^T` for each active row and the Cholesky factor
    /// of their Schur complement, dropping a row that depends on the others
    /// (a warm start's redundant constraint).
    fn factor_rows(&mut self, c: Rows<'_>) {
        let (n, m) = (self.n, self.m);
        let k = self.free.len();
        self.rows.clear();
        self.dependent.fill(false);
        for r in 0..m {
            if self.row[r] == Side::Inactive {
                continue;
            }
            let slot = self.rows.len();
            let (before, rest) = self.v.split_at_mut(slot * n);
            let v = &mut rest[..k];
            for (a, &i) in self.free.iter().enumerate() {
                v[a] = c.coeff(r, i, n);
            }
            forward(&self.chol, n, v);
            let vv: f64 = v.iter().map(|x| x * x).sum();
            // Row `slot` of the Schur factor: L_S l = V_prev^T v.
            let mut ll = 0.0;
            for p in 0..slot {
                let vp = &before[p * n..p * n + k];
                let mut s: f64 = vp.iter().zip(v.iter()).map(|(a, b)| a * b).sum();
                for q in 0..p {
                    s -= self.schur[slot * m + q] * self.schur[p * m + q];
                }
                let l = s / self.schur[p * m + p];
                self.schur[slot * m + p] = l;
                ll += l * l;
            }
            let pivot = vv - ll;
            // Also false for a NaN pivot.
            let independent = pivot > 1e-10 * vv && pivot.is_finite();
            if !independent {
                self.row[r] = Side::Inactive;
                self.dependent[r] = true;
                continue;
            }
            self.schur[slot * m + slot] = pivot.sqrt();
            self.rows.push(r);
        }
    }

    /// The step `q` to the minimiser of the subproblem on the working set
    /// (`q_B = 0`, `C_G q = 0`) and its row multipliers `mu`:
    /// `y = L^-1 grad_F`, `S mu = -V^T y`, `q_F = -L^-T (y + V mu)`.
    fn subproblem_step(&mut self) {
        let (n, m) = (self.n, self.m);
        let k = self.free.len();
        let y = &mut self.work[..k];
        for (a, &i) in self.free.iter().enumerate() {
            y[a] = self.grad[i];
        }
        forward(&self.chol, n, y);
        let g = self.rows.len();
        for p in 0..g {
            let vp = &self.v[p * n..p * n + k];
            self.z[p] = -vp.iter().zip(y.iter()).map(|(a, b)| a * b).sum::<f64>();
        }
        let mu = &mut self.mu[..g];
        mu.copy_from_slice(&self.z[..g]);
        forward(&self.schur, m, mu);
        backward(&self.schur, m, mu);
        for (p, &mp) in mu.iter().enumerate() {
            for (ya, va) in y.iter_mut().zip(&self.v[p * n..p * n + k]) {
                *ya += mp * va;
            }
        }
        backward(&self.chol, n, y);
        self.step.fill(0.0);
        for (a, &i) in self.free.iter().enumerate() {
            self.step[i] = -y[a];
        }
    }

    /// The longest step `alpha` in `[0, 1]` along `q` that keeps `x`
    /// feasible, and the constraint that stops it (if `alpha < 1`).
    fn ratio_test(&mut self, d: &QpData<'_>, x: &[f64]) -> (f64, Option<Blocking>) {
        let n = self.n;
        let mut alpha = 1.0;
        let mut blocking = None;
        // Changes at rounding level relative to the step never block (a
        // row the working set already spans, e.g. a redundant row of the
        // warm start, moves by the solves' rounding only).
        let q_inf = self.free.iter().fold(0.0_f64, |m, &i| m.max(self.step[i].abs()));
        let noise = STEP_ROUNDING * q_inf;
        for &i in &self.free {
            let q = self.step[i];
            if q.abs() <= noise {
                continue;
            }
            let (a, side) = if q < 0.0 {
                ((d.lb[i] - x[i]) / q, Side::Lower)
            } else if q > 0.0 {
                ((d.ub[i] - x[i]) / q, Side::Upper)
            } else {
                continue;
            };
            let a = a.max(0.0);
            if a < alpha {
                alpha = a;
                blocking = Some(Blocking::Bound(i, side));
            }
        }
        if let Rows::Prefix = d.c {
            // C q and the free count of each row, as running sums.
            let (mut q, mut size) = (0.0, 0.0);
            for r in 0..self.m {
                if self.bound[r] == Side::Inactive {
                    q += self.step[r];
                    size += 1.0;
                }
                self.row_step[r] = (q, size);
            }
        }
        for r in 0..self.m {
            if self.row[r] != Side::Inactive || self.dependent[r] {
                continue;
            }
            let (cq, size) = match d.c {
                Rows::Dense(c) => self.free.iter().fold((0.0, 0.0), |(q, s), &i| {
                    (q + c[r * n + i] * self.step[i], s + c[r * n + i].abs())
                }),
                // The step is zero off the free set.
                Rows::Prefix => self.row_step[r],
            };
            if cq.abs() <= ROW_ROUNDING * q_inf * size {
                continue;
            }
            let (a, side) = if cq < 0.0 {
                ((d.clo[r] - self.cx[r]) / cq, Side::Lower)
            } else if cq > 0.0 {
                ((d.chi[r] - self.cx[r]) / cq, Side::Upper)
            } else {
                continue;
            };
            let a = a.max(0.0);
            if a < alpha {
                alpha = a;
                blocking = Some(Blocking::Row(r, side));
            }
        }
        (alpha, blocking)
    }

    fn add_blocking(&mut self, b: Blocking, d: &QpData<'_>, x: &mut [f64]) {
        match b {
            Blocking::Bound(i, side) => {
                self.bound[i] = side;
                x[i] = if side == Side::Lower { d.lb[i] } else { d.ub[i] };
            }
            Blocking::Row(r, side) => self.row[r] = side,
        }
    }

    /// The multipliers at `x + q` (the subproblem's minimiser): `mu` for
    /// the rows, `nu_B = -(H (x + q) + g + C_G^T mu)_B` for the bounds, from
    /// `grad = H x + g` and `H q`.
    fn multipliers_at_step(&mut self, d: &QpData<'_>) {
        let n = self.n;
        self.row_mult.fill(0.0);
        for (p, &r) in self.rows.iter().enumerate() {
            self.row_mult[r] = self.mu[p];
        }
        for i in 0..n {
            if self.bound[i] == Side::Inactive {
                self.bound_mult[i] = 0.0;
                continue;
            }
            let hq: f64 = self.free.iter().map(|&j| d.h[i * n + j] * self.step[j]).sum();
            let cm: f64 = self.rows.iter().map(|&r| d.c.coeff(r, i, n) * self.row_mult[r]).sum();
            self.bound_mult[i] = -(self.grad[i] + hq + cm);
        }
    }

    /// The working constraint to drop: of those whose signed multiplier
    /// is below `-1e-9 g_scale`, the most negative, or with `least_index`
    /// the first (bounds, then rows: Bland's rule against cycling).
    fn to_drop(&self, g_scale: f64, least_index: bool) -> Option<Blocking> {
        let tol = -1e-9 * g_scale;
        let signed = |side: Side, mult: f64| if side == Side::Upper { mult } else { -mult };
        let bounds = (0..self.n).filter(|&i| self.bound[i] != Side::Inactive).map(|i| {
            (
                signed(self.bound[i], self.bound_mult[i]),
                Blocking::Bound(i, self.bound[i]),
            )
        });
        let rows = self
            .rows
            .iter()
            .map(|&r| (signed(self.row[r], self.row_mult[r]), Blocking::Row(r, self.row[r])));
        let mut candidates = bounds.chain(rows).filter(|(s, _)| *s < tol);
        if least_index {
            candidates.next().map(|(_, b)| b)
        } else {
            candidates.min_by(|a, b| a.0.total_cmp(&b.0)).map(|(_, b)| b)
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Blocking {
    Bound(usize, Side),
    Row(usize, Side),
}

/// `out = A x` for row-major `A` with `out.len()` rows.
fn mat_vec(a: &[f64], x: &[f64], out: &mut [f64]) {
    let n = x.len();
    for (r, o) in out.iter_mut().enumerate() {
        *o = a[r * n..r * n + n].iter().zip(x).map(|(p, q)| p * q).sum();
    }
}

/// In-place Cholesky factor (lower, row-major, stride `stride`) of the
/// leading `k x k` block of `a` (its lower triangle is read). False on a
/// non-positive or non-finite pivot.
pub fn cholesky(a: &mut [f64], k: usize, stride: usize) -> bool {
    for j in 0..k {
        let rj = j * stride;
        let mut dj = a[rj + j];
        for p in 0..j {
            dj -= a[rj + p] * a[rj + p];
        }
        // A NaN pivot fails too.
        let positive = dj > 0.0 && dj.is_finite();
        if !positive {
            return false;
        }
        let dj = dj.sqrt();
        a[rj + j] = dj;
        for i in j + 1..k {
            let ri = i * stride;
            let mut s = a[ri + j];
            for p in 0..j {
                s -= a[ri + p] * a[rj + p];
            }
            a[ri + j] = s / dj;
        }
    }
    true
}

/// Solve `L y = b` in place (`L` lower, stride `stride`, size `b.len()`).
fn forward(l: &[f64], stride: usize, b: &mut [f64]) {
    for i in 0..b.len() {
        let mut s = b[i];
        for p in 0..i {
            s -= l[i * stride + p] * b[p];
        }
        b[i] = s / l[i * stride + i];
    }
}

/// Solve `L^T x = y` in place.
fn backward(l: &[f64], stride: usize, y: &mut [f64]) {
    for i in (0..y.len()).rev() {
        let mut s = y[i];
        for p in i + 1..y.len() {
            s -= l[p * stride + i] * y[p];
        }
        y[i] = s / l[i * stride + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The KKT conditions of a solution, as a certificate: for a strictly
    /// convex QP they hold at the unique minimiser and nowhere else, so
    /// this checks optimality without trusting the solver's own stopping
    /// rule. Returns the largest residual.
    fn kkt(d: &QpData<'_>, x: &[f64], qp: &ActiveSetQp) -> f64 {
        let n = x.len();
        let m = d.clo.len();
        let (nu, mu) = qp.multipliers();
        let mut worst = 0.0_f64;
        for i in 0..n {
            let hx: f64 = d.h[i * n..(i + 1) * n].iter().zip(x).map(|(h, v)| h * v).sum();
            let cm: f64 = mu.iter().enumerate().map(|(k, m)| d.c.coeff(k, i, n) * m).sum();
            let r = d.g[i] + nu[i] + hx + cm;
            worst = worst.max(r.abs());
            // Primal feasibility, sign and complementarity of the bounds.
            worst = worst.max(d.lb[i] - x[i]).max(x[i] - d.ub[i]);
            let slack = if nu[i] > 0.0 { d.ub[i] - x[i] } else { x[i] - d.lb[i] };
            worst = worst.max(nu[i].abs() * slack);
        }
        for (k, &mk) in mu.iter().enumerate().take(m) {
            let cx: f64 = (0..n).map(|i| d.c.coeff(k, i, n) * x[i]).sum();
            worst = worst.max(d.clo[k] - cx).max(cx - d.chi[k]);
            let slack = if mk > 0.0 { d.chi[k] - cx } else { cx - d.clo[k] };
            worst = worst.max(mk.abs() * slack);
        }
        worst
    }

    /// `T`, the lower-triangular ones of the SQP's rows, `n x n`.
    fn cumsum_rows(n: usize) -> Vec<f64> {
        let mut t = vec![0.0; n * n];
        for r in 0..n {
            for i in 0..=r {
                t[r * n + i] = 1.0;
            }
        }
        t
    }

    /// A random positive definite `A^T A + ridge I`.
    fn random_pd(rng: &mut impl Rng, n: usize, ridge: f64) -> Vec<f64> {
        let a: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut h = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                h[i * n + j] = (0..n).map(|k| a[k * n + i] * a[k * n + j]).sum::<f64>();
            }
            h[i * n + i] += ridge;
        }
        h
    }

    /// Solve from `x = 0`, check the status and the KKT certificate (to
    /// 1e-9); the solution and the iterations.
    fn solve_checked(qp: &mut ActiveSetQp, d: &QpData<'_>) -> (Vec<f64>, usize) {
        let mut x = vec![0.0; d.g.len()];
        let (status, it) = qp.solve(d, &mut x);
        assert_eq!(status, QpStatus::Optimal, "after {it} iterations");
        let r = kkt(d, &x, qp);
        assert!(r <= 1e-9, "KKT residual {r}");
        (x, it)
    }

    /// Random strictly convex QPs of the SQP's shape (bounds on every
    /// variable, the cumulative-sum rows `T`), from a feasible interior or
    /// boundary start: the answer satisfies the KKT conditions to 1e-9 and
    /// costs no more than the start.
    #[test]
    fn random_qps_end_at_a_kkt_point() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for n in [1usize, 2, 5, 12, 20] {
            let mut qp = ActiveSetQp::new(n, n);
            let mut prefix = ActiveSetQp::new(n, n);
            let t = cumsum_rows(n);
            let mut active_seen = 0usize;
            for _ in 0..200 {
                let h = random_pd(&mut rng, n, 1e-2);
                let g: Vec<f64> = (0..n).map(|_| rng.random_range(-5.0..5.0)).collect();
                let lb: Vec<f64> = (0..n).map(|_| -rng.random_range(0.0..0.5)).collect();
                let ub: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..0.5)).collect();
                let clo: Vec<f64> = (0..n).map(|_| -rng.random_range(0.0..1.0)).collect();
                let chi: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..1.0)).collect();
                let d = QpData {
                    h: &h,
                    g: &g,
                    lb: &lb,
                    ub: &ub,
                    c: Rows::Dense(&t),
                    clo: &clo,
                    chi: &chi,
                };
                let (x, _) = solve_checked(&mut qp, &d);
                // The prefix rows are the same rows, applied in O(n).
                let (xp, _) = solve_checked(&mut prefix, &QpData { c: Rows::Prefix, ..d });
                let gap = x.iter().zip(&xp).fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
                assert!(gap <= 1e-9, "n {n}: prefix rows differ by {gap}");
                let obj: f64 = (0..n)
                    .map(|i| g[i] * x[i] + 0.5 * x[i] * (0..n).map(|j| h[i * n + j] * x[j]).sum::<f64>())
                    .sum();
                assert!(obj <= 1e-12, "objective {obj} above the start's 0");
                let (b, rows) = qp.working_set();
                active_seen += b.iter().chain(rows).filter(|s| **s != Side::Inactive).count();
            }
            // The sample exercises the active set, not only interior minima.
            assert!(
                active_seen > 50 * n.min(4),
                "n {n}: {active_seen} active constraints in all"
            );
        }
    }

    /// QPs of the SQP's own data at degenerate vertices: increments at the
    /// rate limit `a` whose sum reaches the magnitude limit `10 a` exactly,
    /// so bounds and rows are active together and depend on each other.
    /// Without an anti-cycling rule the active set cycles here.
    #[test]
    fn degenerate_vertices_do_not_cycle() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let (n, a, u_max) = (20usize, 0.05, 0.5);
        let mut qp = ActiveSetQp::new(n, n);
        let t = cumsum_rows(n);
        let mut iterations = Vec::new();
        for _ in 0..300 {
            // u climbs from `prev` at the full rate to the limit, then
            // stays there with zero increments or turns back.
            let start = rng.random_range(0..10usize);
            let prev = u_max - a * start as f64;
            let mut d = vec![0.0; n];
            let mut u = vec![0.0; n];
            let mut acc = prev;
            for i in 0..n {
                d[i] = if i < start {
                    a
                } else if rng.random_bool(0.3) {
                    -a
                } else {
                    0.0
                };
                acc += d[i];
                u[i] = acc;
            }
            let h = random_pd(&mut rng, n, 1e-3);
            let g: Vec<f64> = (0..n).map(|_| rng.random_range(-3.0..1.0)).collect();
            let lb: Vec<f64> = d.iter().map(|x| -a - x).collect();
            let ub: Vec<f64> = d.iter().map(|x| a - x).collect();
            let clo: Vec<f64> = u.iter().map(|x| -u_max - x).collect();
            let chi: Vec<f64> = u.iter().map(|x| u_max - x).collect();
            let data = QpData {
                h: &h,
                g: &g,
                lb: &lb,
                ub: &ub,
                c: Rows::Dense(&t),
                clo: &clo,
                chi: &chi,
            };
            let (_, it) = solve_checked(&mut qp, &data);
            iterations.push(it);
        }
        iterations.sort_unstable();
        println!("iterations: median {}, max {}", iterations[150], iterations[299]);
    }

    /// A warm start on a redundant vertex (a row implied by the bounds)
    /// still ends at the minimiser.
    #[test]
    fn a_redundant_warm_start_is_resolved() {
        let n = 3;
        let h = [2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0];
        let g = [-2.0, 1.0, -1.0];
        let lb = [0.0, 0.0, -1.0];
        let ub = [1.0, 1.0, 1.0];
        // Row 0 (x0 >= 0) duplicates the bound, row 1 (x0 + x1 >= 0) is
        // implied by the bounds: both active at the start x = 0.
        let c = [1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0];
        let clo = [0.0, 0.0, -3.0];
        let chi = [1.0, 2.0, 3.0];
        let d = QpData {
            h: &h,
            g: &g,
            lb: &lb,
            ub: &ub,
            c: Rows::Dense(&c),
            clo: &clo,
            chi: &chi,
        };
        let mut qp = ActiveSetQp::new(n, n);
        let mut x = [0.0; 3];
        let (status, _) = qp.solve(&d, &mut x);
        assert_eq!(status, QpStatus::Optimal);
        assert!(
            (x[0] - 1.0).abs() < 1e-12 && x[1].abs() < 1e-12 && (x[2] - 0.5).abs() < 1e-12,
            "{x:?}"
        );
        assert!(kkt(&d, &x, &qp) <= 1e-12);
    }
}
