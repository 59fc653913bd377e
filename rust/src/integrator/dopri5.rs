//! The Dormand-Prince 5(4) integrator with error control, a PI step-size controller and Hairer's
//! continuous extension, over a flat `f64` state.
//!
//! # Method
//!
//! One trial step of size h from (t, y) evaluates the stages
//! k_1 = f(t, y) (the previous step's last stage, "first same as last"),
//! k_i = f(t + c_i h, y + h sum_{j<i} a_ij k_j) for i = 2..7, with the Dormand-Prince tableau
//!
//! ```text
//!  c_i  | a_ij
//!  0    |
//!  1/5  | 1/5
//!  3/10 | 3/40        9/40
//!  4/5  | 44/45       -56/15       32/9
//!  8/9  | 19372/6561  -25360/2187  64448/6561  -212/729
//!  1    | 9017/3168   -355/33      46732/5247  49/176   -5103/18656
//!  1    | 35/384      0            500/1113    125/192  -2187/6784    11/84
//! ```
//!
//! The 5th-order solution is y_new = y + h sum_i b_i k_i with b = the last row (b_7 = 0), so the
//! stage-7 state *is* y_new and k_7 = f(t + h, y_new) is the next step's k_1. The embedded 4th-order
//! solution uses b^_i = b_i - e_i, and the error estimate is
//! err_k = h (e_1 k_1 + e_3 k_3 + e_4 k_4 + e_5 k_5 + e_6 k_6 + e_7 k_7)_k with
//! e = (71/57600, 0, -71/16695, 71/1920, -17253/339200, 22/525, -1/40).
//! Its size is the largest scaled error over the whole state
//! ```text
//!  err = max_k |err_k| / (atol + rtol max(|y_k|, |y_new,k|)),
//! ```
//! (the max norm rather than Hairer's RMS: in a swarm the error concentrates in the few agents that
//! cross a constraint boundary or the sensing range, and an RMS over N agents would dilute it
//! sqrt(N / few)-fold)
//! and the step is accepted when err <= 1.
//!
//! # Step-size control (Hairer, Norsett & Wanner, "Solving ODEs I", II.4, and `dopri5.f`)
//!
//! With beta = 0.04, alpha = 1/5 - 0.75 beta and safety 0.9, an accepted step proposes
//! ```text
//!  h_new = h / clamp( err^alpha / err_prev^beta / 0.9,  1/10,  1/0.2 )
//! ```
//! (the PI law; err_prev = max(err of the previous accepted step, 1e-4), 1e-4 before the first), and
//! never h_new > h right after a rejection. A rejected step retries with
//! h / min(1/0.2, err^alpha / 0.9) and no PI term. A trial step may go no further than `t_max`:
//! when t + 1.01 h >= t_max the step is cut to end exactly at t_max.
//!
//! A right-hand side that fails at a trial step's stage (a collision or a non-finite term at a
//! stage state of a too-large step), or a trial whose y_new or error estimate is not finite, is a
//! rejection too: h shrinks by 4 and the step is retried; the error is returned only once h falls
//! below 1e-12 max(1, |t|) or after 30 such retries in one step. Errors a smaller step cannot cure
//! (an invalid argument, an interruption) are returned at once.
//!
//! # Dense output
//!
//! Hairer's 4th-order continuous extension (`contd5`): with theta = (t - t_prev) / h, theta' = 1 - theta,
//! ```text
//!  y(t) = y_prev + theta (dy + theta' (b + theta (r4 + theta' r5)))
//!  dy = y - y_prev,  b = h f_prev - dy,  r4 = dy - h f - b,
//!  r5 = h (d_1 k_1 + d_3 k_3 + d_4 k_4 + d_5 k_5 + d_6 k_6 + d_7 k_7),
//! ```
//! where f_prev = f(t_prev, y_prev), f = f(t, y) and d = (-12715105075/11282082432, 0,
//! 87487479700/32700410799, -10690763975/1880347072, 701980252875/199316789632,
//! -1453857185/822651844, 69997945/29380423). Only r5 is stored; dy, b and r4 are formed on the fly.
//!
//! # Determinism and memory
//!
//! Elementwise updates run in parallel over fixed chunks of [`CHUNK`] values, and the error norm sums
//! each fixed chunk in order and then the chunk sums in order, so a run is bitwise the same for any
//! number of rayon threads. [`Dopri5::start`] allocates everything (fallibly); [`Dopri5::step`]
//! allocates nothing. The buffers are 12 vectors of the state's length (y, y_prev, y_new, k_1..k_7,
//! f_prev, r5) and one chunk sum per chunk.
//!
//! Theory: docs/theory.md, section 12 (dopri5).

#![warn(missing_docs)]

use crate::error::{check_finite, check_positive, number, Error, Result};
use rayon::prelude::*;

/// State values per parallel task and per partial sum of the error norm. Fixed, so that the
/// error norm's summation order, hence every result, does not depend on the thread count.
pub const CHUNK: usize = 4096;

/// c_i, the stage times as fractions of the step.
const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
/// a_ij of the stages i = 2..7, row i - 2 holding a_i1 .. a_i(i-1); the last row is b_i = a_7i,
/// the 5th-order weights (b_2 = 0, b_7 = 0 left out).
const A: [&[f64]; 6] = [
    &[1.0 / 5.0],
    &[3.0 / 40.0, 9.0 / 40.0],
    &[44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0],
    &[19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0],
    &[9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0],
    &[35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0],
];
/// e_i = b_i - b^_i, the error estimate's weights (e_2 = 0).
const E: [f64; 7] =
    [71.0 / 57600.0, 0.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0];
/// d_i, the continuous extension's weights (d_2 = 0).
const DENSE: [f64; 7] = [
    -12715105075.0 / 11282082432.0,
    0.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

/// beta of the PI law.
const BETA: f64 = 0.04;
/// alpha = 1/5 - 0.75 beta, the exponent of the current error.
const ALPHA: f64 = 0.2 - 0.75 * BETA;
const SAFETY: f64 = 0.9;
/// h_new / h is kept in [FAC_MIN, FAC_MAX].
const FAC_MIN: f64 = 0.2;
const FAC_MAX: f64 = 10.0;
/// The smallest previous error the PI term uses, and its value before the first step.
const ERR_PREV_MIN: f64 = 1e-4;
/// A failed trial (error from f, non-finite state) retries with h / FAIL_SHRINK ...
const FAIL_SHRINK: f64 = 4.0;
/// ... at most this many times per step ...
const MAX_FAIL_RETRIES: usize = 30;
/// ... and not below FAIL_H_MIN max(1, |t|).
const FAIL_H_MIN: f64 = 1e-12;

/// A right-hand side dy/dt = f(t, y) over a flat state.
pub trait System {
    /// Writes f(t, y) into `rate` (same length as y). `observe` is true when y is a step point
    /// (the first evaluation of a run and the FSAL evaluation at a step's end); the system may
    /// keep running extremes from such evaluations as *pending*.
    fn rates(&mut self, t: f64, y: &[f64], rate: &mut [f64], observe: bool) -> Result<()>;
    /// The last observed evaluation belongs to an accepted step: fold its pending extremes in.
    fn accept(&mut self) {}
}

/// The Dormand-Prince 5(4) integrator (see the module documentation for the formulas).
///
/// Use: [`Dopri5::new`] with the tolerances, [`Dopri5::start`] at the initial point, then
/// [`Dopri5::step`] repeatedly; between steps [`Dopri5::dense`] gives the solution anywhere in
/// [`Dopri5::t_prev`], [`Dopri5::t`].
#[derive(Debug, Clone)]
pub struct Dopri5 {
    rtol: f64,
    atol: f64,
    started: bool,
    /// The last accepted point and the one before it.
    t: f64,
    t_prev: f64,
    /// The next step's proposal, and the length of the last accepted step (t - t_prev).
    h: f64,
    h_last: f64,
    /// max(err of the last accepted step, ERR_PREV_MIN), the PI law's memory.
    err_prev: f64,
    y: Vec<f64>,
    y_prev: Vec<f64>,
    /// A trial's stage states, at the end its 5th-order solution.
    y_new: Vec<f64>,
    /// k[0] = f(t, y) (FSAL), k[1..7] the trial's stages 2..7.
    k: [Vec<f64>; 7],
    /// f(t_prev, y_prev), and r5 of the dense output.
    f_prev: Vec<f64>,
    r5: Vec<f64>,
    /// One sum of squared scaled errors per chunk.
    chunk_sums: Vec<f64>,
    accepted: usize,
    rejected: usize,
    evaluations: usize,
}

impl Dopri5 {
    /// An integrator with relative and absolute tolerances: finite, `atol` >= 0, `rtol` > 0
    /// (or `rtol` = 0 with `atol` > 0).
    pub fn new(rtol: f64, atol: f64) -> Result<Self> {
        check_finite("rtol", rtol)?;
        check_finite("atol", atol)?;
        if rtol < 0.0 {
            return Err(Error::invalid("rtol", "a finite number >= 0", number(rtol)));
        }
        if atol < 0.0 {
            return Err(Error::invalid("atol", "a finite number >= 0", number(atol)));
        }
        if rtol == 0.0 && atol == 0.0 {
            return Err(Error::invalid("rtol", "a number > 0 when atol = 0", number(rtol)));
        }
        Ok(Self {
            rtol,
            atol,
            started: false,
            t: 0.0,
            t_prev: 0.0,
            h: 0.0,
            h_last: 0.0,
            err_prev: ERR_PREV_MIN,
            y: Vec::new(),
            y_prev: Vec::new(),
            y_new: Vec::new(),
            k: Default::default(),
            f_prev: Vec::new(),
            r5: Vec::new(),
            chunk_sums: Vec::new(),
            accepted: 0,
            rejected: 0,
            evaluations: 0,
        })
    }

    /// Starts at (t0, y0) with a first step guess h0 > 0 (one f evaluation, observed+accepted).
    /// Allocates every buffer, fallibly (an allocation failure is an [`Error::InvalidArgument`]
    /// naming `y0`), and resets the counters. Refused arguments change nothing; an allocation failure
    /// or an error from f leaves the integrator unstarted.
    pub fn start<S: System>(&mut self, sys: &mut S, t0: f64, y0: &[f64], h0: f64) -> Result<()> {
        check_finite("t0", t0)?;
        check_positive("h0", h0)?;
        if y0.is_empty() {
            return Err(Error::invalid("y0", "a non-empty state", "0 values"));
        }
        if let Some(i) = y0.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(format!("y0[{i}]"), "a finite number", number(y0[i])));
        }
        // From here on the buffers change: a failure leaves the integrator unstarted.
        self.started = false;
        let n = y0.len();
        let n_chunks = n.div_ceil(CHUNK);
        let buffers = [&mut self.y, &mut self.y_prev, &mut self.y_new, &mut self.f_prev, &mut self.r5]
            .into_iter()
            .chain(self.k.iter_mut())
            .map(|buffer| (buffer, n))
            .chain(std::iter::once((&mut self.chunk_sums, n_chunks)));
        for (buffer, len) in buffers {
            buffer.clear();
            buffer.try_reserve_exact(len).map_err(|_| {
                Error::invalid("y0", "a state small enough for the integrator's 12 buffers", format!("{n} values"))
            })?;
            buffer.resize(len, 0.0);
        }
        self.y.copy_from_slice(y0);
        self.y_prev.copy_from_slice(y0);
        self.t = t0;
        self.t_prev = t0;
        self.h = h0;
        self.h_last = 0.0;
        self.err_prev = ERR_PREV_MIN;
        self.accepted = 0;
        self.rejected = 0;
        self.evaluations = 1;
        sys.rates(t0, &self.y, &mut self.k[0], true)?;
        sys.accept();
        self.f_prev.copy_from_slice(&self.k[0]);
        self.started = true;
        Ok(())
    }

    /// One accepted step (retrying rejected ones), never past t_max; afterwards t(), y() are the new point and
    /// dense(t, out) interpolates anywhere in [t_prev, t]. On error the integrator keeps the last accepted point
    /// (and its dense output). `t_max` must be > t() (it may be +infinity).
    ///
    /// # Panics
    /// If [`Dopri5::start`] has not succeeded.
    pub fn step<S: System>(&mut self, sys: &mut S, t_max: f64) -> Result<()> {
        assert!(self.started, "Dopri5::step before a successful Dopri5::start");
        let t = self.t;
        if t_max.is_nan() || t_max <= t {
            return Err(Error::invalid("t_max", format!("a time > t = {}", number(t)), number(t_max)));
        }
        let mut h = self.h;
        let mut after_rejection = false;
        let mut failures = 0;
        loop {
            let (h_try, t_new) = if t + 1.01 * h >= t_max { (t_max - t, t_max) } else { (h, t + h) };
            // Hairer's test for a step size lost in the rounding of t.
            if 0.1 * h_try <= t.abs() * f64::EPSILON || h_try < f64::MIN_POSITIVE {
                return Err(Error::invalid(
                    "rtol",
                    format!(
                        "a tolerance the step size can meet at t = {} (it fell to {} after rejections)",
                        number(t),
                        number(h_try)
                    ),
                    number(self.rtol),
                ));
            }
            let failure = match self.trial(sys, t, h_try, t_new) {
                Ok(err) if !err.is_nan() => {
                    let fac_err = err.powf(ALPHA);
                    if err <= 1.0 {
                        let fac = (fac_err / self.err_prev.powf(BETA) / SAFETY).clamp(1.0 / FAC_MAX, 1.0 / FAC_MIN);
                        let mut h_new = h_try / fac;
                        if after_rejection {
                            h_new = h_new.min(h_try);
                        }
                        self.err_prev = err.max(ERR_PREV_MIN);
                        self.accept(sys, h_try, t_new);
                        self.h = h_new;
                        return Ok(());
                    }
                    self.rejected += 1;
                    after_rejection = true;
                    h = h_try / (1.0 / FAC_MIN).min(fac_err / SAFETY);
                    continue;
                }
                Ok(_) => self.non_finite_trial(t_new),
                Err(e @ (Error::Collision { .. } | Error::ObstacleCollision { .. } | Error::NonFinite { .. })) => e,
                Err(e) => return Err(e),
            };
            self.rejected += 1;
            after_rejection = true;
            failures += 1;
            h = h_try / FAIL_SHRINK;
            if failures > MAX_FAIL_RETRIES || h < FAIL_H_MIN * t.abs().max(1.0) {
                return Err(failure);
            }
        }
    }

    /// The stages 2..7 of a trial step of size h from (t, y) ending at t_new; y_new is left holding the
    /// 5th-order solution and k[6] = f(t_new, y_new). Returns the max-norm scaled error (NaN when y_new or the
    /// error estimate is not finite).
    fn trial<S: System>(&mut self, sys: &mut S, t: f64, h: f64, t_new: f64) -> Result<f64> {
        let y = &self.y[..];
        // Stage times: t + c_i h, except that the stages with c_i = 1 are at t_new exactly.
        let stage_t = |i: usize| if C[i] == 1.0 { t_new } else { t + C[i] * h };
        for (stage, weights) in A.iter().enumerate().map(|(row, weights)| (row + 1, weights)) {
            let (done, next) = self.k.split_at_mut(stage);
            combine(&mut self.y_new, y, h, weights, done);
            self.evaluations += 1;
            // The last stage's state is y_new, a step point.
            sys.rates(stage_t(stage), &self.y_new, &mut next[0], stage == 6)?;
        }

        let (rtol, atol) = (self.rtol, self.atol);
        let [k1, _, k3, k4, k5, k6, k7] = &self.k;
        let y_new = &self.y_new[..];
        let chunk_sum = |c: usize, sum: &mut f64| {
            let range = c * CHUNK..((c + 1) * CHUNK).min(y.len());
            let mut acc = 0.0;
            let mut finite = true;
            for i in range {
                let err = h * (E[0] * k1[i] + E[2] * k3[i] + E[3] * k4[i] + E[4] * k5[i] + E[5] * k6[i] + E[6] * k7[i]);
                let scale = atol + rtol * y[i].abs().max(y_new[i].abs());
                // An exactly met component (err = 0) counts 0 even at scale 0 (atol = 0, y = 0).
                let scaled = if err == 0.0 { 0.0 } else { err / scale };
                finite &= y_new[i].is_finite() && err.is_finite();
                acc = f64::max(acc, scaled.abs());
            }
            *sum = if finite { acc } else { f64::NAN };
        };
        if self.chunk_sums.len() == 1 {
            chunk_sum(0, &mut self.chunk_sums[0]);
        } else {
            self.chunk_sums.par_iter_mut().enumerate().for_each(|(c, sum)| chunk_sum(c, sum));
        }
        // The max is exact in any order; a NaN chunk (a non-finite trial) makes the result NaN.
        let total =
            self.chunk_sums.iter().fold(0.0, |m: f64, &c| if c.is_nan() || m.is_nan() { f64::NAN } else { m.max(c) });
        Ok(total)
    }

    /// The error for a trial whose y_new or error estimate is not finite, naming the first such component.
    fn non_finite_trial(&self, t_new: f64) -> Error {
        let index = (0..self.y_new.len())
            .find(|&i| !self.y_new[i].is_finite() || self.k.iter().any(|k| !k[i].is_finite()))
            .unwrap_or(0);
        Error::NonFinite {
            what: "Dormand-Prince trial state (index is the state component)",
            agent: index,
            time: t_new,
        }
    }

    /// Makes the trial (h, t_new, y_new, k) the new point: the dense output's r5 from the stages, then
    /// y_prev <- y <- y_new, f_prev <- k_1 <- k_7, and tells the system its pending extremes are accepted.
    fn accept<S: System>(&mut self, sys: &mut S, h: f64, t_new: f64) {
        {
            let [k1, _, k3, k4, k5, k6, k7] = &self.k;
            for_chunks(&mut self.r5, |range, r5| {
                for (j, i) in range.enumerate() {
                    let d = &DENSE;
                    r5[j] =
                        h * (d[0] * k1[i] + d[2] * k3[i] + d[3] * k4[i] + d[4] * k5[i] + d[5] * k6[i] + d[6] * k7[i]);
                }
            });
        }
        std::mem::swap(&mut self.y_prev, &mut self.y);
        std::mem::swap(&mut self.y, &mut self.y_new);
        std::mem::swap(&mut self.f_prev, &mut self.k[0]);
        self.k.swap(0, 6);
        self.t_prev = self.t;
        self.t = t_new;
        self.h_last = h;
        self.accepted += 1;
        sys.accept();
    }

    /// The last accepted time.
    pub fn t(&self) -> f64 {
        self.t
    }

    /// The accepted time before [`Dopri5::t`] (t0 before the first step).
    pub fn t_prev(&self) -> f64 {
        self.t_prev
    }

    /// The state at [`Dopri5::t`].
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// Writes the continuous extension at `t` into `out` (the state's length): exact copies of y_prev and
    /// y at t_prev and t, Hairer's 4th-order interpolant in between (and, outside [t_prev, t], its
    /// extrapolation, whose error is not controlled).
    ///
    /// # Panics
    /// If `out` is not as long as the state.
    pub fn dense(&self, t: f64, out: &mut [f64]) {
        assert_eq!(out.len(), self.y.len(), "Dopri5::dense: out must be as long as the state");
        if t == self.t || self.h_last == 0.0 {
            out.copy_from_slice(&self.y);
            return;
        }
        if t == self.t_prev {
            out.copy_from_slice(&self.y_prev);
            return;
        }
        let h = self.h_last;
        let theta = (t - self.t_prev) / h;
        let theta1 = 1.0 - theta;
        let (y, y_prev, f, f_prev, r5) =
            (&self.y[..], &self.y_prev[..], &self.k[0][..], &self.f_prev[..], &self.r5[..]);
        for_chunks(out, |range, out| {
            for (j, i) in range.enumerate() {
                let dy = y[i] - y_prev[i];
                let b = h * f_prev[i] - dy;
                let r4 = dy - h * f[i] - b;
                out[j] = y_prev[i] + theta * (dy + theta1 * (b + theta * (r4 + theta1 * r5[i])));
            }
        });
    }

    /// Steps accepted since [`Dopri5::start`].
    pub fn accepted_steps(&self) -> usize {
        self.accepted
    }

    /// Trial steps rejected since [`Dopri5::start`]: by the error test, or because f failed or the trial
    /// state was not finite.
    pub fn rejected_steps(&self) -> usize {
        self.rejected
    }

    /// Evaluations of f since [`Dopri5::start`] (including the first and any that failed).
    pub fn evaluations(&self) -> usize {
        self.evaluations
    }

    /// The next step's proposal.
    pub fn step_size(&self) -> f64 {
        self.h
    }
}

/// A started integrator between two steps, as a checkpoint holds it: everything the next step and
/// the dense output read (the step-size controller's h, h_last and err_prev, the FSAL stage k_1 =
/// f(t, y), f_prev and r5 of the dense output) and the counters; a trial's stage buffers are not
/// state. Vectors: [y, y_prev, k_1, f_prev, r5].
#[derive(Debug, Clone, PartialEq)]
pub struct Dopri5State {
    /// rtol, atol, t, t_prev, h, h_last, err_prev
    pub scalars: [f64; 7],
    /// accepted, rejected, evaluations
    pub counts: [usize; 3],
    /// y, y_prev, k_1, f_prev, r5
    pub vectors: [Vec<f64>; 5],
}

impl Dopri5 {
    /// The state a checkpoint keeps (None before a successful [`Dopri5::start`]), vectors borrowed.
    #[allow(clippy::type_complexity)]
    pub fn saved(&self) -> Option<([f64; 7], [usize; 3], [&[f64]; 5])> {
        self.started.then(|| {
            (
                [self.rtol, self.atol, self.t, self.t_prev, self.h, self.h_last, self.err_prev],
                [self.accepted, self.rejected, self.evaluations],
                [&self.y[..], &self.y_prev, &self.k[0], &self.f_prev, &self.r5],
            )
        })
    }

    /// A started integrator continuing from a checkpoint's state: the next step is bitwise the one
    /// the saved integrator would have taken. Checks the tolerances as [`Dopri5::new`] does, equal
    /// non-empty finite vectors, finite times with t_prev <= t, h > 0 finite and h_last, err_prev
    /// >= 0; allocates the trial's buffers fallibly.
    pub fn resumed(state: Dopri5State) -> Result<Self> {
        let [rtol, atol, t, t_prev, h, h_last, err_prev] = state.scalars;
        let mut d = Self::new(rtol, atol)?;
        let n = state.vectors[0].len();
        let bad = |what: &str, got: String| Error::invalid("the Dormand-Prince state", what.to_string(), got);
        if n == 0 || state.vectors.iter().any(|v| v.len() != n) {
            return Err(bad(
                "five vectors of one non-zero length",
                format!("lengths {:?}", state.vectors.each_ref().map(Vec::len)),
            ));
        }
        if let Some(k) = state.vectors.iter().position(|v| v.iter().any(|x| !x.is_finite())) {
            return Err(bad("finite vectors", format!("a non-finite value in vector {k}")));
        }
        if !(t.is_finite()
            && t_prev.is_finite()
            && t_prev <= t
            && h.is_finite()
            && h > 0.0
            && h_last >= 0.0
            && h_last.is_finite()
            && err_prev >= 0.0
            && err_prev.is_finite())
        {
            return Err(bad(
                "finite t_prev <= t, h > 0, h_last >= 0, err_prev >= 0",
                format!("t_prev {t_prev}, t {t}, h {h}, h_last {h_last}, err_prev {err_prev}"),
            ));
        }
        let [y, y_prev, k1, f_prev, r5] = state.vectors;
        for buffer in [&mut d.y_new].into_iter().chain(d.k[1..].iter_mut()) {
            *buffer = crate::error::filled("the Dormand-Prince buffers", n, 0.0)?;
        }
        d.chunk_sums = crate::error::filled("the Dormand-Prince buffers", n.div_ceil(CHUNK), 0.0)?;
        (d.y, d.y_prev, d.k[0], d.f_prev, d.r5) = (y, y_prev, k1, f_prev, r5);
        (d.t, d.t_prev, d.h, d.h_last, d.err_prev) = (t, t_prev, h, h_last, err_prev);
        [d.accepted, d.rejected, d.evaluations] = state.counts;
        d.started = true;
        Ok(d)
    }
}

/// Runs `body(range, chunk)` on each fixed chunk of `out` (`range` its indices in the whole slice), in
/// parallel when there is more than one chunk.
fn for_chunks(out: &mut [f64], body: impl Fn(std::ops::Range<usize>, &mut [f64]) + Sync) {
    if out.len() <= CHUNK {
        let n = out.len();
        body(0..n, out);
    } else {
        out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, chunk)| {
            let start = c * CHUNK;
            body(start..start + chunk.len(), chunk)
        });
    }
}

/// out = y + h (sum_j a_j k_j) over the weights a_j != 0 (a zero weight is left out, not added as
/// 0), the sum taken left to right.
fn combine(out: &mut [f64], y: &[f64], h: f64, weights: &[f64], k: &[Vec<f64>]) {
    for_chunks(out, |range, out| {
        let mut terms = weights.iter().zip(k).filter(|(a, _)| **a != 0.0);
        let (&a, k) = terms.next().expect("a nonzero weight");
        for (o, &k) in out.iter_mut().zip(&k[range.clone()]) {
            *o = a * k;
        }
        for (&a, k) in terms {
            for (o, &k) in out.iter_mut().zip(&k[range.clone()]) {
                *o += a * k;
            }
        }
        for (o, &y) in out.iter_mut().zip(&y[range]) {
            *o = y + h * *o;
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y' = lambda y.
    struct Linear {
        lambda: f64,
    }

    impl System for Linear {
        fn rates(&mut self, _t: f64, y: &[f64], rate: &mut [f64], _observe: bool) -> Result<()> {
            for (r, y) in rate.iter_mut().zip(y) {
                *r = self.lambda * y;
            }
            Ok(())
        }
    }

    /// x' = v, v' = -x: from (1, 0), x = cos t, v = -sin t.
    struct Oscillator;

    impl System for Oscillator {
        fn rates(&mut self, _t: f64, y: &[f64], rate: &mut [f64], _observe: bool) -> Result<()> {
            rate[0] = y[1];
            rate[1] = -y[0];
            Ok(())
        }
    }

    fn oscillator_exact(t: f64) -> [f64; 2] {
        [t.cos(), -t.sin()]
    }

    /// y' = -2 t y, y = exp(-t^2): a non-autonomous right-hand side.
    struct Gaussian;

    impl System for Gaussian {
        fn rates(&mut self, t: f64, y: &[f64], rate: &mut [f64], _observe: bool) -> Result<()> {
            rate[0] = -2.0 * t * y[0];
            Ok(())
        }
    }

    /// Steps until t_end is reached exactly (the step is cut there), returning the final state.
    fn run_to<S: System>(integrator: &mut Dopri5, sys: &mut S, t_end: f64) -> Vec<f64> {
        while integrator.t() < t_end {
            integrator.step(sys, t_end).unwrap();
            assert!(integrator.t() <= t_end, "a step went past t_max");
        }
        assert_eq!(integrator.t(), t_end);
        integrator.y().to_vec()
    }

    /// Integrates with steps of exactly h (tolerances so loose that no step is rejected and the proposal
    /// always exceeds h, so `t_max` = the next grid point cuts every step there).
    fn fixed_steps<S: System>(sys: &mut S, y0: &[f64], h: f64, steps: usize) -> Vec<f64> {
        let mut integrator = Dopri5::new(1e3, 1e3).unwrap();
        integrator.start(sys, 0.0, y0, h).unwrap();
        for k in 1..=steps {
            integrator.step(sys, k as f64 * h).unwrap();
            assert_eq!(integrator.t(), k as f64 * h);
        }
        assert_eq!((integrator.accepted_steps(), integrator.rejected_steps()), (steps, 0));
        integrator.y().to_vec()
    }

    fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn tableau_satisfies_the_order_conditions() {
        let a: Vec<&[f64]> = std::iter::once(&[][..]).chain(A).collect();
        for (i, row) in a.iter().enumerate() {
            assert!((row.iter().sum::<f64>() - C[i]).abs() < 1e-14, "row {i} does not sum to c_{i}");
        }
        let b: Vec<f64> = A[5].iter().copied().chain([0.0]).collect();
        let b_hat: Vec<f64> = b.iter().zip(E).map(|(b, e)| b - e).collect();
        // sum_i w_i c_i^(q-1) = 1/q: order 5 for b, 4 for the embedded b^.
        for (weights, order) in [(&b[..], 5), (&b_hat[..], 4)] {
            for q in 1..=order {
                let moment: f64 = weights.iter().zip(C).map(|(w, c)| w * c.powi(q - 1)).sum();
                assert!((moment - 1.0 / q as f64).abs() < 1e-14, "quadrature condition q = {q}, order {order}");
            }
            // sum_ij w_i a_ij c_j = 1/6 (a third-order condition beyond quadrature).
            let ac: f64 = (0..7).map(|i| weights[i] * a[i].iter().zip(C).map(|(a, c)| a * c).sum::<f64>()).sum::<f64>();
            assert!((ac - 1.0 / 6.0).abs() < 1e-14);
        }
        // The dense output's r5 weights sum to 0 (r5 vanishes on a constant rate).
        assert!(DENSE.iter().sum::<f64>().abs() < 1e-14);
    }

    #[test]
    fn first_step_of_exponential_matches_the_stability_polynomial_and_the_pi_law() {
        // For y' = y, one step of size h is R(h) y with, from the tableau in exact rational arithmetic
        // (worked out by hand / with Python's fractions), R(z) = sum_{q<=5} z^q/q! + z^6/600, and the
        // error estimate R(z) - R^(z) = -97/120000 z^5 + 39/120000 z^6 - 1/24000 z^7.
        let h = 0.1f64;
        let (rtol, atol) = (1e-6, 1e-6);
        let mut integrator = Dopri5::new(rtol, atol).unwrap();
        let mut sys = Linear { lambda: 1.0 };
        integrator.start(&mut sys, 0.0, &[1.0], h).unwrap();
        assert_eq!(integrator.evaluations(), 1);
        integrator.step(&mut sys, f64::INFINITY).unwrap();

        let expected =
            1.0 + h + h * h / 2.0 + h.powi(3) / 6.0 + h.powi(4) / 24.0 + h.powi(5) / 120.0 + h.powi(6) / 600.0;
        assert_eq!(integrator.t(), h);
        assert!(
            (integrator.y()[0] - expected).abs() < 4.0 * f64::EPSILON * expected,
            "{} vs {expected}",
            integrator.y()[0]
        );
        assert_eq!((integrator.accepted_steps(), integrator.rejected_steps(), integrator.evaluations()), (1, 0, 7));

        let estimate = (-97.0 / 120000.0 * h.powi(5) + 39.0 / 120000.0 * h.powi(6) - h.powi(7) / 24000.0).abs();
        let err = estimate / (atol + rtol * expected);
        let fac = (err.powf(0.2 - 0.75 * 0.04) / 1e-4f64.powf(0.04) / 0.9).clamp(0.1, 5.0);
        assert!(fac > 0.1 && fac < 5.0, "the check should exercise the PI law, not its bounds");
        let proposal = h / fac;
        assert!(
            (integrator.step_size() - proposal).abs() < 1e-9 * proposal,
            "{} vs {proposal}",
            integrator.step_size()
        );

        // FSAL: the second step costs 6 evaluations, not 7.
        integrator.step(&mut sys, f64::INFINITY).unwrap();
        assert_eq!(integrator.evaluations(), 13);
    }

    #[test]
    fn fixed_steps_converge_at_order_5() {
        let t_end = 2.0;
        let mut orders = Vec::new();
        let errors: Vec<f64> = [0.1, 0.05, 0.025]
            .iter()
            .map(|&h| {
                let y = fixed_steps(&mut Oscillator, &[1.0, 0.0], h, (t_end / h).round() as usize);
                max_abs_diff(&y, &oscillator_exact(t_end))
            })
            .collect();
        for pair in errors.windows(2) {
            orders.push((pair[0] / pair[1]).log2());
        }
        for &order in &orders {
            assert!((4.7..5.3).contains(&order), "observed orders {orders:?} (errors {errors:?})");
        }
        let decay: Vec<f64> = [0.2, 0.1, 0.05]
            .iter()
            .map(|&h| {
                let y = fixed_steps(&mut Linear { lambda: -1.0 }, &[1.0], h, (1.0 / h).round() as usize);
                (y[0] - (-1.0f64).exp()).abs()
            })
            .collect();
        for pair in decay.windows(2) {
            let order = (pair[0] / pair[1]).log2();
            assert!((4.7..5.3).contains(&order), "y' = -y: errors {decay:?}");
        }
    }

    #[test]
    fn adaptive_steps_scale_as_tolerance_to_the_one_fifth_and_errors_follow_the_tolerance() {
        let t_end = 10.0;
        let mut steps = Vec::new();
        let mut errors = Vec::new();
        for tol in [1e-6, 1e-11] {
            let mut integrator = Dopri5::new(tol, tol).unwrap();
            integrator.start(&mut Oscillator, 0.0, &[1.0, 0.0], 0.01).unwrap();
            let y = run_to(&mut integrator, &mut Oscillator, t_end);
            steps.push(integrator.accepted_steps() as f64);
            errors.push(max_abs_diff(&y, &oscillator_exact(t_end)));
        }
        // The local error estimate is O(h^5), so h ~ tol^(1/5): 1e5 times tighter, ~10 times the steps.
        let ratio = steps[1] / steps[0];
        assert!((7.0..14.0).contains(&ratio), "steps {steps:?}");
        // Tolerance proportionality: the global error shrinks about as the tolerance does.
        let error_ratio = errors[0] / errors[1];
        assert!(error_ratio > 1e4 && error_ratio < 1e6, "errors {errors:?}");
        assert!(errors[0] < 1e-4, "errors {errors:?}");
    }

    #[test]
    fn dense_output_error_is_fifth_order_in_the_step() {
        let t0 = 0.5;
        let thetas = [0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 0.9];
        let errors: Vec<f64> = [0.2, 0.1, 0.05]
            .iter()
            .map(|&h| {
                let mut integrator = Dopri5::new(1e3, 1e3).unwrap();
                integrator.start(&mut Gaussian, t0, &[(-t0 * t0).exp()], h).unwrap();
                integrator.step(&mut Gaussian, t0 + h).unwrap();
                let mut out = [0.0];
                thetas
                    .iter()
                    .map(|theta| {
                        let t = t0 + theta * h;
                        integrator.dense(t, &mut out);
                        (out[0] - (-t * t).exp()).abs()
                    })
                    .fold(0.0, f64::max)
            })
            .collect();
        for pair in errors.windows(2) {
            let order = (pair[0] / pair[1]).log2();
            assert!((4.5..5.5).contains(&order), "dense errors {errors:?}");
        }
    }

    #[test]
    fn dense_output_follows_the_solution_between_adaptive_steps() {
        let mut integrator = Dopri5::new(1e-9, 1e-12).unwrap();
        integrator.start(&mut Oscillator, 0.0, &[1.0, 0.0], 0.1).unwrap();
        let mut out = [0.0; 2];
        integrator.dense(0.0, &mut out);
        assert_eq!(out, [1.0, 0.0]);
        let mut worst = 0.0f64;
        while integrator.t() < 6.0 {
            integrator.step(&mut Oscillator, 6.0).unwrap();
            let (t0, t1) = (integrator.t_prev(), integrator.t());
            integrator.dense(t1, &mut out);
            assert_eq!(out[..], *integrator.y(), "dense at t must be y exactly");
            for q in 1..8 {
                let t = t0 + (t1 - t0) * q as f64 / 8.0;
                integrator.dense(t, &mut out);
                worst = worst.max(max_abs_diff(&out, &oscillator_exact(t)));
            }
        }
        assert!(worst < 1e-7, "dense output off by {worst}");
    }

    #[test]
    fn stability_limited_problem_rejects_steps_and_counts_add_up() {
        // y' = -1000 (y - cos t) - sin t, y = cos t from y(0) = 1: the accuracy would allow large steps,
        // stability (|h lambda| within DOPRI5's region, ~3.3) does not: the controller probes past the
        // boundary and is rejected (the PI term keeps that rare, not absent).
        struct Stiff;
        impl System for Stiff {
            fn rates(&mut self, t: f64, y: &[f64], rate: &mut [f64], _observe: bool) -> Result<()> {
                rate[0] = -1000.0 * (y[0] - t.cos()) - t.sin();
                Ok(())
            }
        }
        let mut integrator = Dopri5::new(1e-4, 1e-6).unwrap();
        integrator.start(&mut Stiff, 0.0, &[1.0], 0.1).unwrap();
        let y = run_to(&mut integrator, &mut Stiff, 1.0);
        assert!((y[0] - 1f64.cos()).abs() < 1e-3);
        let (accepted, rejected) = (integrator.accepted_steps(), integrator.rejected_steps());
        assert!(rejected >= 1, "accepted {accepted}, rejected {rejected}");
        // Stability caps the steps at ~3.3/1000: at least ~300 steps over 1 s.
        assert!(accepted > 250, "accepted {accepted}");
        // FSAL: one evaluation to start, six per trial step.
        assert_eq!(integrator.evaluations(), 1 + 6 * (accepted + rejected));

        // The same accuracy on the non-stiff y' = -y needs few steps and hardly any rejection.
        let mut easy = Dopri5::new(1e-4, 1e-6).unwrap();
        easy.start(&mut Linear { lambda: -1.0 }, 0.0, &[1.0], 0.1).unwrap();
        run_to(&mut easy, &mut Linear { lambda: -1.0 }, 1.0);
        assert!(
            easy.accepted_steps() < 20 && easy.rejected_steps() == 0,
            "{} {}",
            easy.accepted_steps(),
            easy.rejected_steps()
        );
    }

    /// y' = -y, failing with NonFinite at any stage state y <= 0 (as a log(y) term would).
    struct PositiveOnly {
        failures: usize,
    }

    impl System for PositiveOnly {
        fn rates(&mut self, _t: f64, y: &[f64], rate: &mut [f64], _observe: bool) -> Result<()> {
            if y[0] <= 0.0 {
                self.failures += 1;
                return Err(Error::NonFinite { what: "log(y)", agent: 0, time: 0.0 });
            }
            rate[0] = -y[0];
            Ok(())
        }
    }

    #[test]
    fn an_error_from_f_shrinks_the_step_and_retries() {
        let mut sys = PositiveOnly { failures: 0 };
        let mut integrator = Dopri5::new(1e-8, 1e-10).unwrap();
        // h0 = 10: the second stage is at y = 1 - 10/5 < 0.
        integrator.start(&mut sys, 0.0, &[1.0], 10.0).unwrap();
        integrator.step(&mut sys, f64::INFINITY).unwrap();
        assert!(sys.failures >= 1);
        assert!(integrator.t() <= 10.0 / 4.0, "the step must have shrunk by 4 at least once: t = {}", integrator.t());
        assert_eq!(integrator.accepted_steps(), 1);
        assert!(integrator.rejected_steps() >= sys.failures);
        let y = run_to(&mut integrator, &mut sys, 20.0);
        assert!((y[0] - (-20f64).exp()).abs() < 1e-10, "{} vs {}", y[0], (-20f64).exp());
    }

    #[test]
    fn a_persistent_error_from_f_is_returned_and_keeps_the_last_accepted_point() {
        // y' = -y with a wall in time: any evaluation past t = 1 is a "collision". Steps approach 1 until
        // the step size falls below 1e-12, then the error comes back.
        struct Wall;
        impl System for Wall {
            fn rates(&mut self, t: f64, y: &[f64], rate: &mut [f64], _observe: bool) -> Result<()> {
                if t > 1.0 {
                    return Err(Error::Collision { first: 0, second: 1, time: t, distance: 0.0, min_distance: 1.0 });
                }
                rate[0] = -y[0];
                Ok(())
            }
        }
        let mut integrator = Dopri5::new(1e-8, 1e-10).unwrap();
        integrator.start(&mut Wall, 0.0, &[1.0], 0.1).unwrap();
        let error = loop {
            let (t, y, accepted) = (integrator.t(), integrator.y().to_vec(), integrator.accepted_steps());
            match integrator.step(&mut Wall, 5.0) {
                Ok(()) => assert!(integrator.t() <= 1.0),
                Err(error) => {
                    assert_eq!((integrator.t(), integrator.y(), integrator.accepted_steps()), (t, &y[..], accepted));
                    break error;
                }
            }
        };
        assert!(matches!(error, Error::Collision { .. }), "{error:?}");
        let t = integrator.t();
        assert!(t < 1.0 && t > 1.0 - 1e-9, "stopped at t = {t}");
        assert!((integrator.y()[0] - (-t).exp()).abs() < 1e-9);
    }

    #[test]
    fn an_error_a_smaller_step_cannot_cure_is_returned_at_once() {
        struct Stop {
            calls: usize,
        }
        impl System for Stop {
            fn rates(&mut self, _t: f64, _y: &[f64], rate: &mut [f64], _observe: bool) -> Result<()> {
                self.calls += 1;
                if self.calls > 1 {
                    return Err(Error::invalid("interrupt", "no interruption", 7));
                }
                rate[0] = 0.0;
                Ok(())
            }
        }
        let mut sys = Stop { calls: 0 };
        let mut integrator = Dopri5::new(1e-6, 1e-9).unwrap();
        integrator.start(&mut sys, 0.0, &[1.0], 0.1).unwrap();
        assert_eq!(integrator.step(&mut sys, 1.0), Err(Error::invalid("interrupt", "no interruption", 7)));
        assert_eq!((sys.calls, integrator.rejected_steps(), integrator.t()), (2, 0, 0.0));
    }

    #[test]
    fn a_non_finite_trial_is_rejected_not_accepted() {
        // y' = y^2 from y(0) = 1 (y = 1/(1 - t)); a first guess of 1e10 overflows the stages to inf/NaN.
        struct Square;
        impl System for Square {
            fn rates(&mut self, _t: f64, y: &[f64], rate: &mut [f64], _observe: bool) -> Result<()> {
                rate[0] = y[0] * y[0];
                Ok(())
            }
        }
        let mut integrator = Dopri5::new(1e-9, 1e-12).unwrap();
        integrator.start(&mut Square, 0.0, &[1.0], 1e10).unwrap();
        let y = run_to(&mut integrator, &mut Square, 0.9);
        assert!((y[0] - 10.0).abs() < 1e-6, "{}", y[0]);
        assert!(integrator.rejected_steps() > 0);
    }

    /// Records what the integrator tells the system: the observed state and the accepted ones.
    struct Observer {
        pending: Option<(f64, f64)>,
        accepted: Vec<(f64, f64)>,
        observed: usize,
    }

    impl System for Observer {
        fn rates(&mut self, t: f64, y: &[f64], rate: &mut [f64], observe: bool) -> Result<()> {
            if observe {
                self.observed += 1;
                self.pending = Some((t, y[0]));
            }
            rate[0] = y[1];
            rate[1] = -50.0 * y[0].sin();
            Ok(())
        }

        fn accept(&mut self) {
            self.accepted.push(self.pending.take().expect("accept without an observed evaluation"));
        }
    }

    #[test]
    fn observed_evaluations_are_step_points_and_accept_follows_each_accepted_step() {
        let mut sys = Observer { pending: None, accepted: Vec::new(), observed: 0 };
        let mut integrator = Dopri5::new(1e-5, 1e-8).unwrap();
        integrator.start(&mut sys, 0.0, &[2.5, 0.0], 1.0).unwrap();
        let mut points = vec![(integrator.t(), integrator.y()[0])];
        while integrator.t() < 3.0 {
            integrator.step(&mut sys, 3.0).unwrap();
            points.push((integrator.t(), integrator.y()[0]));
        }
        assert!(integrator.rejected_steps() > 0, "the test needs rejections (h0 = 1 is far too large)");
        assert_eq!(sys.accepted, points, "accept() must fold exactly the accepted step points");
        assert_eq!(sys.observed, 1 + integrator.accepted_steps() + integrator.rejected_steps());
    }

    /// A coupled nonlinear system large enough for several chunks.
    struct Ring;

    impl System for Ring {
        fn rates(&mut self, t: f64, y: &[f64], rate: &mut [f64], _observe: bool) -> Result<()> {
            let n = y.len();
            for i in 0..n {
                rate[i] = -y[i] + 0.8 * y[(i + 1) % n].sin() + 0.1 * (i % 7) as f64 * (3.0 * t).cos();
            }
            Ok(())
        }
    }

    fn ring_run(threads: usize) -> (Vec<u64>, Vec<u64>, [usize; 3], u64, u64) {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let n = 3 * CHUNK + 123;
            let y0: Vec<f64> = (0..n).map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0).collect();
            let mut integrator = Dopri5::new(1e-7, 1e-9).unwrap();
            integrator.start(&mut Ring, 0.0, &y0, 0.5).unwrap();
            for _ in 0..15 {
                integrator.step(&mut Ring, f64::INFINITY).unwrap();
            }
            let mut mid = vec![0.0; n];
            integrator.dense(0.5 * (integrator.t_prev() + integrator.t()), &mut mid);
            (
                integrator.y().iter().map(|v| v.to_bits()).collect(),
                mid.iter().map(|v| v.to_bits()).collect(),
                [integrator.accepted_steps(), integrator.rejected_steps(), integrator.evaluations()],
                integrator.t().to_bits(),
                integrator.step_size().to_bits(),
            )
        })
    }

    #[test]
    fn results_are_bitwise_the_same_on_one_and_two_threads() {
        let one = ring_run(1);
        let two = ring_run(2);
        assert!(one.2[1] > 0, "the run should include a rejection: {:?}", one.2);
        assert!(one == two, "1 vs 2 threads differ");
    }

    #[test]
    fn arguments_are_checked() {
        let invalid = |r: Result<Dopri5>| match r {
            Err(Error::InvalidArgument { name, .. }) => name,
            other => panic!("expected an invalid argument, got {other:?}"),
        };
        assert_eq!(invalid(Dopri5::new(f64::NAN, 1e-9)), "rtol");
        assert_eq!(invalid(Dopri5::new(-1e-6, 1e-9)), "rtol");
        assert_eq!(invalid(Dopri5::new(1e-6, -1.0)), "atol");
        assert_eq!(invalid(Dopri5::new(1e-6, f64::INFINITY)), "atol");
        assert_eq!(invalid(Dopri5::new(0.0, 0.0)), "rtol");
        assert!(Dopri5::new(0.0, 1e-9).is_ok() && Dopri5::new(1e-6, 0.0).is_ok());

        let mut integrator = Dopri5::new(1e-6, 1e-9).unwrap();
        let mut sys = Linear { lambda: -1.0 };
        let name = |r: Result<()>| match r {
            Err(Error::InvalidArgument { name, .. }) => name,
            other => panic!("expected an invalid argument, got {other:?}"),
        };
        assert_eq!(name(integrator.start(&mut sys, 0.0, &[1.0], 0.0)), "h0");
        assert_eq!(name(integrator.start(&mut sys, 0.0, &[1.0], f64::NAN)), "h0");
        assert_eq!(name(integrator.start(&mut sys, f64::INFINITY, &[1.0], 0.1)), "t0");
        assert_eq!(name(integrator.start(&mut sys, 0.0, &[], 0.1)), "y0");
        assert_eq!(name(integrator.start(&mut sys, 0.0, &[1.0, f64::NAN], 0.1)), "y0[1]");
        integrator.start(&mut sys, 0.0, &[1.0], 0.1).unwrap();
        integrator.step(&mut sys, 1.0).unwrap();
        let before = (integrator.t(), integrator.y().to_vec(), integrator.evaluations());
        assert_eq!(name(integrator.step(&mut sys, integrator.t())), "t_max");
        assert_eq!(name(integrator.step(&mut sys, f64::NAN)), "t_max");
        // A refused call changes nothing, and a refused start keeps a started run.
        assert_eq!(name(integrator.start(&mut sys, 0.0, &[1.0], -1.0)), "h0");
        assert_eq!((integrator.t(), integrator.y().to_vec(), integrator.evaluations()), before);
        integrator.step(&mut sys, 1.0).unwrap();
    }
}
