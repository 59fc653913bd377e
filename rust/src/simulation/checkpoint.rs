//! A simulation's whole dynamic state as bytes, for restart files: written and read as a stream
//! (a buffer of [`CHUNK`] bytes, whatever N), so that a checkpoint of a run needs no copy of its
//! state. Python wraps these bytes in the checkpoint file (`regiontrack._checkpoint`, which holds
//! the scenario, the records and the checksums); docs/checkpoints.md has the layout.
//!
//! What is kept is everything the next step reads: the step, the plan, the state, the run's
//! extremes and counts, the integrator's own state (Dormand-Prince's step-size controller, FSAL
//! stage and dense-output terms; the sampled-data loop's held input, estimates' rates and latency
//! queue; its noise is keyed by the seed, so it has no generator state) and the neighbour list's
//! last build, from which the same rows are built again: the pair sums go over them in their order,
//! so a restored simulation continues bitwise. Buffers recomputed at the next step (T, T', the RK4
//! stages, a trial's stages) are not kept.
//!
//! Layout (little-endian; a vector is its length u64 then its f64 values):
//!
//! ```text
//! MAGIC, VERSION u32, D u64, N u64, step u64,
//! plan?      dt f64, total_steps u64, record_every u64, fields u64 (bit k: Fields::NAMES[k]),
//!            method u8 (0 rk4 | 1 dopri5 rtol atol | 2 sampled period_steps u64 noise f64 latency u64 seed u64),
//! state      vector of N (2D + P + 2) (theta_hat in P slots),
//! extremes   peak_tau f64 t f64 agent u64, closest f64 t f64 i u64 j u64, worst f64 t f64,
//!            closest_obstacle f64 t f64 robot u64 obstacle u64 (version 2 on),
//! evaluations u64, last_recorded? u64, deferred? t f64 + an evaluation's extremes (7 values;
//!            10 from version 2 on: closest_obstacle f64 robot u64 obstacle u64),
//! dopri5?    7 f64 (rtol atol t t_prev h h_last err_prev), 3 u64 (accepted rejected evaluations),
//!            5 vectors (y y_prev k_1 f_prev r5),
//! sampled?   last_tick? u64, held input vector (N D), rates vector (N (P + 1)), queue vector (latency N D),
//! neighbours builds u64, cutoff f64, A_ref and A_ref^-1 (D^2 f64 each, column-major), T_ref vector,
//! END
//! ```
//! where `x?` is a byte 0 (absent) or 1 followed by x. Version 1 (before obstacles) is still read:
//! its runs had no obstacles, so their closest obstacle is "none".

use super::{Method, Plan, RunExtremes, Simulation, MAX_STEPS};
use crate::engine::Extremes;
use crate::error::{Error, Result};
use crate::integrator::{Held, Integrator};
use crate::live::EstimateRates;
use crate::recording::Fields;
use crate::state::{self, AgentState};
use nalgebra::{SMatrix, SVector};

/// The first bytes of the engine's part of a checkpoint.
pub const MAGIC: &[u8; 8] = b"RTSTATE\0";
/// The last bytes.
pub const END: &[u8; 8] = b"RTEND\0\0\0";
/// The layout's version written; a reader reads it and version 1, and refuses any other.
pub const VERSION: u32 = 2;
/// Bytes written or read at a time.
pub const CHUNK: usize = 1 << 20;

/// What is wrong with the bytes read, as the error [`Simulation::read_checkpoint`] returns.
fn malformed(what: impl Into<String>, got: impl std::fmt::Display) -> Error {
    Error::invalid("the simulation state", what, got)
}

/// Writes through `out` in chunks of [`CHUNK`] bytes.
struct Sink<'a> {
    out: &'a mut dyn FnMut(&[u8]) -> Result<()>,
    buf: Vec<u8>,
}

impl Sink<'_> {
    fn bytes(&mut self, b: &[u8]) -> Result<()> {
        if self.buf.len() + b.len() > CHUNK {
            self.flush()?;
        }
        self.buf.extend_from_slice(b);
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        if !self.buf.is_empty() {
            (self.out)(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    fn u64(&mut self, v: u64) -> Result<()> {
        self.bytes(&v.to_le_bytes())
    }

    fn index(&mut self, v: usize) -> Result<()> {
        self.u64(if v == usize::MAX { u64::MAX } else { v as u64 })
    }

    fn f64(&mut self, v: f64) -> Result<()> {
        self.bytes(&v.to_le_bytes())
    }

    fn flag(&mut self, present: bool) -> Result<()> {
        self.bytes(&[present as u8])
    }

    /// A vector: its length, then its values.
    fn f64s(&mut self, values: &[f64]) -> Result<()> {
        self.u64(values.len() as u64)?;
        for chunk in values.chunks(CHUNK / 8) {
            self.flush()?;
            self.buf.extend(chunk.iter().flat_map(|v| v.to_le_bytes()));
            self.flush()?;
        }
        Ok(())
    }

    fn matrix<const D: usize>(&mut self, m: &SMatrix<f64, D, D>) -> Result<()> {
        m.iter().try_for_each(|&v| self.f64(v))
    }
}

/// Reads through `input`, which fills the start of its buffer and says how many bytes (0 at the
/// end of the stream), [`CHUNK`] bytes at a time.
struct Source<'a> {
    input: &'a mut dyn FnMut(&mut [u8]) -> Result<usize>,
    buf: Vec<u8>,
    /// buf[at..filled] is read but not used yet
    at: usize,
    filled: usize,
}

impl Source<'_> {
    /// Fills `out` whole; a stream that ends first is truncated.
    fn fill(&mut self, out: &mut [u8]) -> Result<()> {
        let mut done = 0;
        while done < out.len() {
            if self.at == self.filled {
                self.buf.resize(CHUNK, 0);
                self.filled = (self.input)(&mut self.buf)?.min(CHUNK);
                self.at = 0;
                if self.filled == 0 {
                    return Err(malformed("more bytes (the engine's part is truncated)", "the end of the data"));
                }
            }
            let take = (out.len() - done).min(self.filled - self.at);
            out[done..done + take].copy_from_slice(&self.buf[self.at..self.at + take]);
            (done, self.at) = (done + take, self.at + take);
        }
        Ok(())
    }

    /// Whether the stream ends here (reading to its end lets the container check its checksum).
    fn at_end(&mut self) -> Result<bool> {
        if self.at < self.filled {
            return Ok(false);
        }
        self.buf.resize(CHUNK, 0);
        Ok((self.input)(&mut self.buf)? == 0)
    }

    fn array<const K: usize>(&mut self) -> Result<[u8; K]> {
        let mut b = [0u8; K];
        self.fill(&mut b)?;
        Ok(b)
    }

    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array()?))
    }

    /// A count or index below `limit` (inclusive), as usize.
    fn count(&mut self, what: &str, limit: u64) -> Result<usize> {
        let v = self.u64()?;
        if v > limit || usize::try_from(v).is_err() {
            return Err(malformed(format!("{what} at most {limit}"), v));
        }
        Ok(v as usize)
    }

    /// An agent number below n, or "none" (u64::MAX -> usize::MAX).
    fn agent(&mut self, what: &str, n: usize) -> Result<usize> {
        match self.u64()? {
            u64::MAX => Ok(usize::MAX),
            v if v < n as u64 => Ok(v as usize),
            v => Err(malformed(format!("{what}: an agent number below {n}"), v)),
        }
    }

    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    fn flag(&mut self, what: &str) -> Result<bool> {
        match self.array::<1>()?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(malformed(format!("{what}: a flag 0 or 1"), b)),
        }
    }

    /// A vector that must hold `len` values (checked before anything is allocated).
    fn f64s(&mut self, what: &str, len: usize) -> Result<Vec<f64>> {
        let given = self.u64()?;
        if given != len as u64 {
            return Err(malformed(format!("{what}: {len} values"), given));
        }
        self.values(what, len)
    }

    /// `len` f64 values.
    fn values(&mut self, what: &str, len: usize) -> Result<Vec<f64>> {
        let mut values = crate::error::filled(what, len, 0.0)?;
        self.fill_values(&mut values)?;
        Ok(values)
    }

    /// Fills `out` with f64 values, [`CHUNK`] bytes at a time.
    fn fill_values(&mut self, out: &mut [f64]) -> Result<()> {
        let mut bytes = vec![0u8; 8 * out.len().min(CHUNK / 8)];
        for chunk in out.chunks_mut(CHUNK / 8) {
            self.fill(&mut bytes[..8 * chunk.len()])?;
            for (v, b) in chunk.iter_mut().zip(bytes.chunks_exact(8)) {
                *v = f64::from_le_bytes(b.try_into().expect("8 bytes"));
            }
        }
        Ok(())
    }

    fn matrix<const D: usize>(&mut self) -> Result<SMatrix<f64, D, D>> {
        let mut m = SMatrix::<f64, D, D>::zeros();
        for v in m.iter_mut() {
            *v = self.f64()?;
        }
        Ok(m)
    }
}

fn fields_bits(f: Fields) -> u64 {
    [f.x, f.v, f.tau, f.zeta, f.theta_hat, f.beta_hat, f.delta]
        .iter()
        .enumerate()
        .map(|(k, &on)| (on as u64) << k)
        .sum()
}

fn fields_of(bits: u64) -> Result<Fields> {
    if bits >> Fields::NAMES.len() != 0 {
        return Err(malformed("the recorded fields: 7 bits", bits));
    }
    let mut f = Fields::NONE;
    for (k, name) in Fields::NAMES.iter().enumerate() {
        if bits >> k & 1 == 1 {
            f.enable(name);
        }
    }
    Ok(f)
}

/// The values of vectors of `K` f64 each, flat.
fn flat_vectors<const K: usize>(v: &[SVector<f64, K>]) -> &[f64] {
    // SAFETY: SVector<f64, K> is K f64 in a repr(C) array, alignment that of f64.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<f64>(), v.len() * K) }
}

fn vectors_of<const K: usize>(flat: &[f64]) -> Vec<SVector<f64, K>> {
    flat.chunks_exact(K).map(SVector::<f64, K>::from_column_slice).collect()
}

fn write_extremes(s: &mut Sink<'_>, e: &Extremes) -> Result<()> {
    let ((peak, who), (closest, (i, j)), (worst, whose)) = (e.peak_tau, e.closest_squared, e.worst_violation);
    s.f64(peak)?;
    s.index(who)?;
    s.f64(closest)?;
    [i, j].into_iter().try_for_each(|k| s.index(k))?;
    s.f64(worst)?;
    s.index(whose)?;
    let (distance, (robot, obstacle)) = e.closest_obstacle;
    s.f64(distance)?;
    s.index(robot)?;
    s.index(obstacle)
}

/// The extremes of one evaluation; `obstacles`: the obstacles' count, None for a version 1 layout
/// (which has no closest obstacle).
fn read_extremes(r: &mut Source<'_>, n: usize, obstacles: Option<usize>) -> Result<Extremes> {
    let mut e = Extremes::none();
    e.peak_tau = (r.f64()?, r.agent("the deferred peak |tau|", n)?);
    e.closest_squared =
        (r.f64()?, (r.agent("the deferred closest pair", n)?, r.agent("the deferred closest pair", n)?));
    e.worst_violation = (r.f64()?, r.agent("the deferred worst violation", n)?);
    if let Some(count) = obstacles {
        e.closest_obstacle = (
            r.f64()?,
            (r.agent("the deferred closest obstacle's robot", n)?, r.agent("the deferred closest obstacle", count)?),
        );
    }
    Ok(e)
}

impl<const D: usize, const P: usize> Simulation<D, P> {
    /// Writes the simulation's dynamic state (the module doc's layout) through `out`, in chunks of
    /// at most [`CHUNK`] bytes; nothing is copied whole. The recording is not part of it (Python
    /// keeps the records and writes them beside).
    pub fn write_checkpoint(&self, out: &mut dyn FnMut(&[u8]) -> Result<()>) -> Result<()> {
        let mut s = Sink { out, buf: Vec::with_capacity(CHUNK) };
        let n = self.state.len();
        s.bytes(MAGIC)?;
        s.bytes(&VERSION.to_le_bytes())?;
        s.u64(D as u64)?;
        s.u64(n as u64)?;
        s.u64(self.step as u64)?;
        s.flag(self.plan.is_some())?;
        if let Some(p) = self.plan {
            s.f64(p.dt)?;
            s.u64(p.total_steps as u64)?;
            s.u64(p.record_every as u64)?;
            s.u64(fields_bits(p.fields))?;
            match p.method {
                Method::Rk4 => s.bytes(&[0])?,
                Method::Dopri5 { rtol, atol } => {
                    s.bytes(&[1])?;
                    s.f64(rtol)?;
                    s.f64(atol)?;
                }
                Method::Sampled { period_steps, measurement_noise, latency, seed } => {
                    s.bytes(&[2])?;
                    s.u64(period_steps as u64)?;
                    s.f64(measurement_noise)?;
                    s.u64(latency as u64)?;
                    s.u64(seed)?;
                }
            }
        }
        s.f64s(state::as_flat(&self.state))?;
        let RunExtremes {
            peak_tau: (peak, t_peak, who), closest: (closest, t_closest, (i, j)), worst_violation, ..
        } = self.extremes;
        [peak, t_peak].into_iter().try_for_each(|v| s.f64(v))?;
        s.index(who)?;
        [closest, t_closest].into_iter().try_for_each(|v| s.f64(v))?;
        [i, j].into_iter().try_for_each(|k| s.index(k))?;
        [worst_violation.0, worst_violation.1].into_iter().try_for_each(|v| s.f64(v))?;
        let (distance, t_obstacle, (robot, obstacle)) = self.extremes.closest_obstacle;
        [distance, t_obstacle].into_iter().try_for_each(|v| s.f64(v))?;
        [robot, obstacle].into_iter().try_for_each(|k| s.index(k))?;
        s.u64(self.evaluations as u64)?;
        s.flag(self.last_recorded.is_some())?;
        if let Some(step) = self.last_recorded {
            s.u64(step as u64)?;
        }
        let held =
            self.integrator.as_ref().map_or(Held { deferred: None, dopri5: None, sampled: None }, Integrator::saved);
        s.flag(held.deferred.is_some())?;
        if let Some((t, extremes)) = &held.deferred {
            s.f64(*t)?;
            write_extremes(&mut s, extremes)?;
        }
        s.flag(held.dopri5.is_some())?;
        if let Some((scalars, counts, vectors)) = held.dopri5 {
            scalars.iter().try_for_each(|&v| s.f64(v))?;
            counts.iter().try_for_each(|&c| s.u64(c as u64))?;
            vectors.iter().try_for_each(|v| s.f64s(v))?;
        }
        s.flag(held.sampled.is_some())?;
        if let Some((last_tick, applied, rates, queue)) = held.sampled {
            s.flag(last_tick.is_some())?;
            if let Some(tick) = last_tick {
                s.u64(tick as u64)?;
            }
            s.f64s(flat_vectors(applied))?;
            s.u64(((P + 1) * rates.len()) as u64)?;
            for r in rates {
                r.theta_hat.iter().try_for_each(|v| s.f64(*v))?;
                s.f64(r.beta_hat)?;
            }
            s.f64s(flat_vectors(queue))?;
        }
        s.u64(self.ws.neighbour_builds() as u64)?;
        // T_ref in agent order, streamed: its length first (0 or N), counted in a first pass.
        let mut count = 0usize;
        let (cutoff, a, a_inv) = self.ws.neighbour_build(|_| count += 1);
        s.f64(cutoff)?;
        s.matrix(&a)?;
        s.matrix(&a_inv)?;
        s.u64((count * D) as u64)?;
        let mut failed = Ok(());
        self.ws.neighbour_build(|t| {
            if failed.is_ok() {
                failed = t.iter().try_for_each(|&v| s.f64(v));
            }
        });
        failed?;
        s.bytes(END)?;
        s.flush()
    }

    /// Puts the simulation in the state [`Simulation::write_checkpoint`] wrote through `input`
    /// (which fills each buffer whole or fails), for the same closed loop: its next step is bitwise
    /// the one the saved simulation would have taken. Everything is read and checked before
    /// anything changes, so a refused stream changes nothing; nothing is recorded (the records are
    /// Python's).
    pub fn read_checkpoint(&mut self, input: &mut dyn FnMut(&mut [u8]) -> Result<usize>) -> Result<()> {
        let mut r = Source { input, buf: Vec::new(), at: 0, filled: 0 };
        let n = self.state.len();
        if &r.array::<8>()? != MAGIC {
            return Err(malformed("the engine's part to start with its magic bytes", "other bytes"));
        }
        let version = u32::from_le_bytes(r.array()?);
        if version != VERSION && version != 1 {
            return Err(malformed(format!("layout version 1 or {VERSION} (this version reads those)"), version));
        }
        let obstacle_count = self.closed_loop.obstacles().map_or(0, |f| f.obstacles().len());
        let obstacles = (version >= 2).then_some(obstacle_count);
        let (dim, agents) = (r.u64()?, r.u64()?);
        if dim != D as u64 || agents != n as u64 {
            return Err(malformed(format!("{n} agents in {D}-D (this scenario's)"), format!("{agents} in {dim}-D")));
        }
        let step = r.count("the step", MAX_STEPS as u64)?;
        let plan = if r.flag("the plan")? {
            let dt = r.f64()?;
            let total_steps = r.count("the plan's steps", MAX_STEPS as u64)?;
            let record_every = r.count("record_every", u64::MAX)?;
            let fields = fields_of(r.u64()?)?;
            let method = match r.array::<1>()?[0] {
                0 => Method::Rk4,
                1 => Method::Dopri5 { rtol: r.f64()?, atol: r.f64()? },
                2 => Method::Sampled {
                    period_steps: r.count("the control period's steps", MAX_STEPS as u64)?,
                    measurement_noise: r.f64()?,
                    latency: r.count("the latency", u32::MAX as u64)?,
                    seed: r.u64()?,
                },
                m => return Err(malformed("a method 0 (rk4), 1 (dopri5) or 2 (sampled)", m)),
            };
            let plan = Plan::new(total_steps as f64 * dt, dt, record_every.max(1), fields)
                .and_then(|p| p.with_method(method))
                .map_err(|e| malformed("a valid plan", e))?;
            if record_every == 0 || step > total_steps {
                return Err(malformed(
                    "a plan of record_every >= 1 and as many steps as it had, at or past the current one",
                    format!("record_every {record_every}, {total_steps} steps, at step {step}"),
                ));
            }
            Some(Plan { total_steps, ..plan })
        } else {
            None
        };
        if plan.is_none() && step != 0 {
            return Err(malformed("no step taken without a plan", format!("step {step}")));
        }
        // Read into the state's own layout: no second copy of it.
        let given = r.u64()?;
        if given != (n * state::width(D, P)) as u64 {
            return Err(malformed(format!("the state: {} values", n * state::width(D, P)), given));
        }
        let mut states = crate::error::filled("the state", n, AgentState::<D, P>::zero())?;
        r.fill_values(state::as_flat_mut(&mut states))?;
        if let Some(i) = states.iter().position(|a| !a.is_finite()) {
            return Err(malformed("a finite state", format!("a non-finite value at agent {i}")));
        }
        let mut extremes = RunExtremes {
            peak_tau: (r.f64()?, r.f64()?, r.agent("the peak |tau|", n)?),
            closest: (r.f64()?, r.f64()?, (r.agent("the closest pair", n)?, r.agent("the closest pair", n)?)),
            worst_violation: (r.f64()?, r.f64()?),
            closest_obstacle: RunExtremes::none().closest_obstacle,
        };
        if let Some(count) = obstacles {
            extremes.closest_obstacle = (
                r.f64()?,
                r.f64()?,
                (r.agent("the closest obstacle's robot", n)?, r.agent("the closest obstacle", count)?),
            );
        }
        let evaluations = r.count("the evaluations", u64::MAX)?;
        let last_recorded =
            if r.flag("the last record")? { Some(r.count("the last record", step as u64)?) } else { None };
        let deferred =
            if r.flag("the deferred step")? { Some((r.f64()?, read_extremes(&mut r, n, obstacles)?)) } else { None };
        let method = plan.map(|p| p.method);
        let dopri5 = if r.flag("the Dormand-Prince state")? {
            let mut scalars = [0.0; 7];
            for v in &mut scalars {
                *v = r.f64()?;
            }
            let mut counts = [0usize; 3];
            for c in &mut counts {
                *c = r.count("the Dormand-Prince counts", u64::MAX)?;
            }
            let len = n * state::width(D, P);
            let vectors = [
                r.f64s("y", len)?,
                r.f64s("y_prev", len)?,
                r.f64s("k_1", len)?,
                r.f64s("f_prev", len)?,
                r.f64s("r5", len)?,
            ];
            Some((scalars, counts, vectors))
        } else {
            None
        };
        let sampled = if r.flag("the sampled loop's state")? {
            let Some(Method::Sampled { latency, .. }) = method else {
                return Err(malformed("a sampled loop's state only in a sampled run", "another run"));
            };
            let last_tick = if r.flag("the last tick")? { Some(r.count("the last tick", step as u64)?) } else { None };
            let applied = vectors_of::<D>(&r.f64s("the held input", n * D)?);
            let rates = r.f64s("the estimates' rates", (P + 1) * n)?;
            let rates: Vec<EstimateRates<P>> = rates
                .chunks_exact(P + 1)
                .map(|c| EstimateRates { theta_hat: SVector::from_column_slice(&c[..P]), beta_hat: c[P] })
                .collect();
            let queue = vectors_of::<D>(&r.f64s("the commands in flight", latency * n * D)?);
            Some((last_tick, applied, rates, queue))
        } else {
            None
        };
        let held = Held { deferred, dopri5, sampled };
        let integrator = match method {
            Some(method) => {
                Some(Integrator::resumed(method, n, held).map_err(|e| malformed("a state of the plan's method", e))?)
            }
            None if held.deferred.is_some() || held.dopri5.is_some() || held.sampled.is_some() => {
                return Err(malformed("no integrator's state without a plan", "one"));
            }
            None => None,
        };
        let builds = r.count("the neighbour builds", u64::MAX)?;
        let cutoff = r.f64()?;
        let (a, a_inv) = (r.matrix::<D>()?, r.matrix::<D>()?);
        let given = r.u64()?;
        if given != 0 && given != (n * D) as u64 {
            return Err(malformed(format!("the neighbour list's reference positions: 0 or {} values", n * D), given));
        }
        let reference_flat = r.values("the neighbour list's reference positions", given as usize)?;
        if !(cutoff.is_finite() && cutoff >= 0.0)
            || reference_flat.iter().chain(a.iter()).chain(a_inv.iter()).any(|v| !v.is_finite())
        {
            return Err(malformed("a finite neighbour list's build", "a non-finite value"));
        }
        if &r.array::<8>()? != END || !r.at_end()? {
            return Err(malformed("the engine's part to end with its end marker", "other bytes"));
        }
        let reference = vectors_of::<D>(&reference_flat);
        drop(reference_flat);
        // Everything is read and checked: from here on the simulation changes.
        self.reset();
        // The rebuild's passes run on the engine's pool (a forked child has no other).
        let ws = &mut self.ws;
        crate::engine::pool::install(move || ws.restore_neighbours(reference, (cutoff, a, a_inv), builds))?;
        self.state = states;
        self.step = step;
        self.plan = plan;
        self.extremes = extremes;
        self.evaluations = evaluations;
        self.last_recorded = last_recorded;
        self.integrator = integrator;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::Recording;

    fn saved<const D: usize>(sim: &Simulation<D>) -> Vec<u8> {
        let mut bytes = Vec::new();
        sim.write_checkpoint(&mut |chunk| {
            assert!(chunk.len() <= CHUNK);
            bytes.extend_from_slice(chunk);
            Ok(())
        })
        .unwrap();
        bytes
    }

    fn read_into<const D: usize>(sim: &mut Simulation<D>, bytes: &[u8]) -> Result<()> {
        let mut at = 0;
        sim.read_checkpoint(&mut |buf| {
            // Short reads too: a reader may return fewer bytes than asked.
            let n = buf.len().min(bytes.len() - at).min(777);
            buf[..n].copy_from_slice(&bytes[at..at + n]);
            at += n;
            Ok(n)
        })
    }

    fn plan(t_end: f64, method: Method) -> Plan {
        Plan::new(t_end, 0.01, 1, Fields::ALL).unwrap().with_method(method).unwrap()
    }

    fn same_recording<const D: usize>(a: &Recording<D>, b: &Recording<D>) {
        assert_eq!(a.steps, b.steps);
        assert_eq!(a.x, b.x);
        assert_eq!(a.tau, b.tau);
        assert_eq!(a.theta_hat, b.theta_hat);
        assert_eq!(
            a.beta_hat.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.beta_hat.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    /// A layout-1 stream (before obstacles) of an RK4 run: the layout-2 bytes with version 1 and
    /// without the run's closest obstacle (the four words after the worst violation).
    fn as_version_1<const D: usize>(sim: &Simulation<D>, bytes: &[u8]) -> Vec<u8> {
        let n = sim.state().len();
        // magic, version, D, N, step; the plan (flag, dt, steps, record_every, fields, method rk4);
        // the state (its length, then values); peak_tau (3), closest (4), worst (2) words.
        let extremes_end = 8 + 4 + 3 * 8 + (1 + 4 * 8 + 1) + 8 * (1 + n * state::width(D, 2)) + 8 * 9;
        let mut old = bytes[..extremes_end].to_vec();
        old[8..12].copy_from_slice(&1u32.to_le_bytes());
        old.extend_from_slice(&bytes[extremes_end + 32..]);
        old
    }

    #[test]
    fn a_layout_1_checkpoint_is_still_read_and_another_version_is_refused() {
        let mut whole = crate::presets::swarm::<2>(40, 1).unwrap();
        whole.run(plan(0.2, Method::Rk4)).unwrap();
        let mut first = crate::presets::swarm::<2>(40, 1).unwrap();
        first.run(plan(0.1, Method::Rk4)).unwrap();
        let bytes = saved(&first);
        let old = as_version_1(&first, &bytes);
        let mut second = crate::presets::swarm::<2>(40, 1).unwrap();
        read_into(&mut second, &old).unwrap();
        // Read as layout 1, written as layout 2: the same bytes as the original's.
        assert_eq!(saved(&second), bytes);
        second.run(plan(0.2, Method::Rk4)).unwrap();
        assert_eq!(state::as_flat(second.state()), state::as_flat(whole.state()));
        assert_eq!(second.extremes(), whole.extremes());
        let mut future = bytes.clone();
        future[8..12].copy_from_slice(&3u32.to_le_bytes());
        let mut third = crate::presets::swarm::<2>(40, 1).unwrap();
        let err = read_into(&mut third, &future).unwrap_err().to_string();
        assert!(err.contains("layout version 1 or 2"), "{err}");
        assert_eq!(third.step_index(), 0, "a refused stream changes nothing");
    }

    /// The preset swarm's pairs interact (its sensing range covers lattice neighbours), so the pair
    /// sums' order (the neighbour list's rows) matters to the bits.
    ///
    /// Dormand-Prince's tolerances are loose: the disturbance a sin(w i t) of robot i = 600 has a
    /// period of 0.01 s, so at rtol = 1e-6 the controller takes some 20 times as many steps (over
    /// 12,000 evaluations for the whole run), which the debug build runs for minutes. What the test
    /// needs (many accepted and rejected steps, the controller's state across the checkpoint) it
    /// has at either tolerance.
    #[test]
    fn a_restored_simulation_continues_bitwise_for_every_method() {
        let methods = [
            Method::Rk4,
            Method::Dopri5 { rtol: 1e-3, atol: 1e-6 },
            Method::Sampled { period_steps: 2, measurement_noise: 0.01, latency: 2, seed: 3 },
        ];
        for method in methods {
            let mut whole = crate::presets::swarm::<2>(600, 1).unwrap();
            whole.run(plan(0.3, method)).unwrap();
            let mut first = crate::presets::swarm::<2>(600, 1).unwrap();
            first.run(plan(0.1, method)).unwrap();
            let bytes = saved(&first);
            let mut second = crate::presets::swarm::<2>(600, 1).unwrap();
            read_into(&mut second, &bytes).unwrap();
            assert_eq!(saved(&second), bytes, "{method:?}: the restored state writes the same bytes");
            second.run(plan(0.3, method)).unwrap();
            first.run(plan(0.3, method)).unwrap();
            for sim in [&second, &first] {
                assert_eq!(state::as_flat(sim.state()), state::as_flat(whole.state()), "{method:?}");
                assert_eq!(sim.extremes(), whole.extremes(), "{method:?}");
                assert_eq!(sim.evaluations(), whole.evaluations(), "{method:?}");
                assert_eq!(sim.adaptive_steps(), whole.adaptive_steps(), "{method:?}");
            }
            // The records after the checkpoint are those of the whole run.
            let tail = whole.recording().steps.iter().position(|&s| s == second.recording().steps[0]).unwrap();
            assert_eq!(&whole.recording().steps[tail..], &second.recording().steps[..]);
            assert_eq!(&whole.recording().x[tail * 600..], &second.recording().x[..]);
            same_recording(first.recording(), whole.recording());
        }
    }

    #[test]
    fn every_truncation_and_a_foreign_state_are_refused_and_change_nothing() {
        let mut sim = crate::presets::swarm::<2>(30, 2).unwrap();
        sim.run(plan(0.05, Method::Dopri5 { rtol: 1e-6, atol: 1e-9 })).unwrap();
        let bytes = saved(&sim);
        let mut other = crate::presets::swarm::<2>(30, 2).unwrap();
        let before = saved(&other);
        for cut in (0..bytes.len()).step_by(97).chain([bytes.len() - 1]) {
            let err = read_into(&mut other, &bytes[..cut]).unwrap_err();
            assert!(err.to_string().contains("the simulation state"), "{err}");
            assert_eq!(saved(&other), before, "a refused read changed the simulation (cut at {cut})");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(read_into(&mut other, &longer).unwrap_err().to_string().contains("end marker"));
        let mut three = crate::presets::swarm::<3>(30, 2).unwrap();
        assert!(read_into(&mut three, &bytes).unwrap_err().to_string().contains("30 agents in 3-D"));
        let mut fewer = crate::presets::swarm::<2>(29, 2).unwrap();
        assert!(read_into(&mut fewer, &bytes).unwrap_err().to_string().contains("29 agents"));
        // A non-finite value in the state (bytes past the header) is refused by value.
        let mut bad = bytes.clone();
        let state_at = 8 + 4 + 8 * 3 + 1 + 8 * 3 + 8 + 1 + 16 + 8;
        bad[state_at..state_at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(read_into(&mut other, &bad).unwrap_err().to_string().contains("finite"));
        read_into(&mut other, &bytes).unwrap();
        assert_eq!(saved(&other), bytes);
    }
}
