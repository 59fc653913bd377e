//! The simulator's binding: `regiontrack._core.Core`, driven by `regiontrack.Simulation`.

use super::*;
use crate::{AgentTerms, Fields, Method, Plan, Recording, Simulation};

fn simulation_of<const D: usize, const P: usize>(spec: &Spec<'_>, n: usize) -> crate::Result<Simulation<D, P>> {
    let (closed_loop, initial) = build_closed_loop::<D, P>(spec, n)?;
    Simulation::new(closed_loop, initial)
}

layouts!(layout_enum!(
    /// The simulation of each dimension and theta layout ([`layout`]).
    Inner,
    Simulation,
));

/// Runs `$body` with `$sim` bound to the simulation of whichever dimension and layout this is, as
/// `const $d` and `const $p`.
macro_rules! with_sim {
    ($inner:expr, $sim:ident, $d:ident, $p:ident => $body:expr) => {
        layouts!(layout_match!($inner, Inner, $sim, $d, $p, { $body },))
    };
    ($inner:expr, $sim:ident, $d:ident => $body:expr) => {
        with_sim!($inner, $sim, $d, _P => $body)
    };
}

/// The compiled closed loop with its state and recording. Built and driven by `regiontrack.Simulation`.
#[pyclass(module = "regiontrack._core", name = "Core")]
struct Core {
    inner: Inner,
}

fn flat_vectors<'py, const D: usize>(
    py: Python<'py>,
    v: Vec<SVector<f64, D>>,
    lead: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    // Moved into the array, not copied: a copy is fresh pages to fault in at every call.
    let flat = flat_rows(v, D);
    let mut shape = lead.to_vec();
    shape.push(D);
    Ok(PyArray1::from_vec(py, flat).reshape(shape)?.into_any())
}

fn flat_scalars<'py>(py: Python<'py>, v: Vec<f64>, lead: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v).reshape(lead.to_vec())?.into_any())
}

fn terms_dict<'py, const D: usize, const P: usize>(
    py: Python<'py>,
    terms: &[AgentTerms<D, P>],
    p: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let n = terms.len();
    let d = PyDict::new(py);
    let pick = |f: fn(&AgentTerms<D, P>) -> SVector<f64, D>| terms.iter().map(f).collect::<Vec<_>>();
    d.set_item("zeta", flat_vectors(py, pick(|t| t.zeta), &[n])?)?;
    d.set_item("xr_dot", flat_vectors(py, pick(|t| t.reference_velocity), &[n])?)?;
    d.set_item("xr_ddot", flat_vectors(py, pick(|t| t.reference_acceleration), &[n])?)?;
    d.set_item("s", flat_vectors(py, pick(|t| t.sliding_variable), &[n])?)?;
    d.set_item("tau", flat_vectors(py, pick(|t| t.tau), &[n])?)?;
    d.set_item("v_dot", flat_vectors(py, pick(|t| t.rate.v), &[n])?)?;
    let theta = theta_rows(terms.iter().map(|t| t.rate.theta_hat).collect(), p);
    d.set_item("theta_hat_dot", PyArray1::from_vec(py, theta).reshape([n, p])?)?;
    d.set_item("beta_hat_dot", flat_scalars(py, terms.iter().map(|t| t.rate.beta_hat).collect(), &[n])?)?;
    d.set_item("delta_dot", flat_scalars(py, terms.iter().map(|t| t.rate.delta).collect(), &[n])?)?;
    d.set_item("region_energy", flat_scalars(py, terms.iter().map(|t| t.region_energy).collect(), &[n])?)?;
    d.set_item("obstacle", flat_vectors(py, pick(|t| t.obstacle_gradient), &[n])?)?;
    d.set_item("obstacle_energy", flat_scalars(py, terms.iter().map(|t| t.obstacle_energy).collect(), &[n])?)?;
    Ok(d)
}

/// A vector of fixed-size f64 rows as one flat Vec<f64>, without copying.
pub(super) fn flat_rows<T: Copy>(rows: Vec<T>, width: usize) -> Vec<f64> {
    assert!(std::mem::size_of::<T>() == 8 * width && std::mem::align_of::<T>() == 8, "rows of f64");
    let mut rows = std::mem::ManuallyDrop::new(rows);
    // SAFETY: T is `width` f64 values (nalgebra's repr(C) vectors), with f64's alignment (asserted),
    // so the allocation holds len * width f64 and has room for capacity * width; it is freed as
    // f64s with the same size and alignment.
    unsafe { Vec::from_raw_parts(rows.as_mut_ptr().cast::<f64>(), rows.len() * width, rows.capacity() * width) }
}

/// The recording as arrays, moving every buffer into its array (no copy): (K,), (K, N) or (K, N, w).
fn recording_dict<'py, const D: usize, const P: usize>(
    py: Python<'py>,
    r: Recording<D, P>,
    n: usize,
    p: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let k = r.len();
    let d = PyDict::new(py);
    d.set_item("step", PyArray1::from_vec(py, r.steps.iter().map(|&s| s as i64).collect()))?;
    d.set_item("t", PyArray1::from_vec(py, r.t))?;
    let shaped = |flat: Vec<f64>, shape: Vec<usize>| -> PyResult<Bound<'py, PyAny>> {
        Ok(PyArray1::from_vec(py, flat).reshape(shape)?.into_any())
    };
    for (name, field) in [("x", r.x), ("v", r.v), ("tau", r.tau), ("zeta", r.zeta)] {
        if !field.is_empty() {
            d.set_item(name, shaped(flat_rows(field, D), vec![k, n, D])?)?;
        }
    }
    if !r.theta_hat.is_empty() {
        d.set_item("theta_hat", shaped(theta_rows(r.theta_hat, p), vec![k, n, p])?)?;
    }
    for (name, field) in [("beta_hat", r.beta_hat), ("delta", r.delta)] {
        if !field.is_empty() {
            d.set_item(name, shaped(field, vec![k, n])?)?;
        }
    }
    d.set_item("lyapunov", PyArray1::from_vec(py, r.lyapunov))?;
    d.set_item("nearest_distance", PyArray1::from_vec(py, r.nearest_distance))?;
    d.set_item("inside_fraction", PyArray1::from_vec(py, r.inside_fraction))?;
    d.set_item("max_violation", PyArray1::from_vec(py, r.max_violation))?;
    Ok(d)
}

/// The run's extremes and counts, as the JSON-ready scalars of `Result.info`.
fn run_info<'py, const D: usize, const P: usize>(
    py: Python<'py>,
    sim: &Simulation<D, P>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let e = sim.extremes();
    let known = |i: usize| (i != usize::MAX).then_some(i);
    let finite = |x: f64| x.is_finite().then_some(x);
    d.set_item("peak_tau", finite(e.peak_tau.0))?;
    d.set_item("peak_tau_time", finite(e.peak_tau.1))?;
    d.set_item("peak_tau_agent", known(e.peak_tau.2))?;
    d.set_item("closest_distance", finite(e.closest.0))?;
    d.set_item("closest_time", finite(e.closest.1))?;
    d.set_item("closest_pair", known(e.closest.2 .0).map(|i| (i, e.closest.2 .1)))?;
    d.set_item("worst_violation", finite(e.worst_violation.0))?;
    d.set_item("worst_violation_time", finite(e.worst_violation.1))?;
    if sim.closed_loop().obstacles().is_some() {
        let (distance, time, (robot, obstacle)) = e.closest_obstacle;
        d.set_item("closest_obstacle_distance", finite(distance))?;
        d.set_item("closest_obstacle_time", finite(time))?;
        d.set_item("closest_obstacle_robot", known(robot))?;
        d.set_item("closest_obstacle", known(obstacle))?;
    }
    d.set_item("evaluations", sim.evaluations())?;
    if let Some(Method::Dopri5 { .. }) = sim.plan().map(|p| p.method()) {
        let (accepted, rejected) = sim.adaptive_steps();
        d.set_item("accepted_steps", accepted)?;
        d.set_item("rejected_steps", rejected)?;
    }
    Ok(d)
}

#[pymethods]
impl Core {
    #[new]
    #[pyo3(signature = (*, positions, velocities, potential, shapes, center, scale, angle, k_p, sensing_range,
                        min_distance, params, theta_hat, beta_hat, delta, rotation=None, obstacles=None,
                        k_o=None, obstacle_range=None, clearance=None, plant=None))]
    #[allow(clippy::too_many_arguments)]
    fn new<'py>(
        positions: PyReadonlyArrayDyn<'py, f64>,
        velocities: PyReadonlyArrayDyn<'py, f64>,
        potential: String,
        shapes: &Bound<'py, PyAny>,
        center: &Bound<'py, PyAny>,
        scale: &Bound<'py, PyAny>,
        angle: Option<&Bound<'py, PyAny>>,
        k_p: &Bound<'py, PyAny>,
        sensing_range: &Bound<'py, PyAny>,
        min_distance: &Bound<'py, PyAny>,
        params: &Bound<'py, PyDict>,
        theta_hat: PyReadonlyArrayDyn<'py, f64>,
        beta_hat: PyReadonlyArrayDyn<'py, f64>,
        delta: PyReadonlyArrayDyn<'py, f64>,
        rotation: Option<&Bound<'py, PyAny>>,
        obstacles: Option<&Bound<'py, PyAny>>,
        k_o: Option<&Bound<'py, PyAny>>,
        obstacle_range: Option<&Bound<'py, PyAny>>,
        clearance: Option<&Bound<'py, PyAny>>,
        plant: PlantSpec,
    ) -> PyResult<Self> {
        let shape = positions.shape().to_vec();
        if shape.len() != 2 || !(shape[1] == 2 || shape[1] == 3) || shape[0] == 0 {
            return Err(to_py_err(Error::invalid(
                "positions",
                "an (N, 2) or (N, 3) array with N >= 1",
                format!("shape {shape:?}"),
            )));
        }
        let mut spec = Spec {
            positions,
            velocities,
            potential,
            shapes: shape_specs(shapes)?,
            motion: super::motion::motion_spec(center, scale, angle, rotation)?,
            collision: (real("k_p", k_p)?, real("sensing_range", sensing_range)?, real("min_distance", min_distance)?),
            params: vec![],
            theta: vec![],
            plant,
            theta_hat,
            beta_hat,
            delta,
            obstacles: obstacle_spec(obstacles, k_o, obstacle_range, clearance)?,
        };
        let names = plant_names(&spec.plant, shape[1]).py()?;
        (spec.params, spec.theta) = param_columns(params, shape[0], &names)?;
        let n = shape[0];
        let inner = layouts!(layout_build!(shape[1], names.len(), Inner, simulation_of, (&spec, n),)).py()?;
        Ok(Self { inner })
    }

    /// Number of agents.
    #[getter]
    fn n_agents(&self) -> usize {
        with_sim!(&self.inner, sim, _D => sim.state().len())
    }

    /// Dimension, 2 or 3.
    #[getter]
    fn dim(&self) -> usize {
        with_sim!(&self.inner, _sim, D => D)
    }

    #[getter]
    fn step(&self) -> usize {
        with_sim!(&self.inner, sim, _D => sim.step_index())
    }

    #[getter]
    fn time(&self) -> f64 {
        with_sim!(&self.inner, sim, _D => sim.time())
    }

    #[getter]
    fn total_steps(&self) -> Option<usize> {
        with_sim!(&self.inner, sim, _D => sim.plan().map(|p| p.total_steps()))
    }

    #[getter]
    fn finished(&self) -> bool {
        with_sim!(&self.inner, sim, _D => sim.finished())
    }

    #[getter]
    fn neighbour_builds(&self) -> usize {
        with_sim!(&self.inner, sim, _D => sim.neighbour_builds())
    }

    /// Every controller term at (t, x, v, theta_hat, beta_hat, delta).
    #[allow(clippy::too_many_arguments)]
    fn evaluate<'py>(
        &mut self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        x: PyReadonlyArrayDyn<'py, f64>,
        v: PyReadonlyArrayDyn<'py, f64>,
        theta_hat: PyReadonlyArrayDyn<'py, f64>,
        beta_hat: PyReadonlyArrayDyn<'py, f64>,
        delta: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        with_sim!(&mut self.inner, sim, D, P => {
            let p = sim.closed_loop().plant().parameter_count();
            let n = sim.state().len();
            let state = states::<D, P>(["x", "v"], n, p, &x, &v, &theta_hat, &beta_hat, &delta).py()?;
            let t = real("t", t)?;
            let terms = py.detach(|| crate::engine::pool::install(|| sim.evaluate(t, &state))).py()?;
            terms_dict(py, &terms, p)
        })
    }

    /// The Lyapunov function V (B5) at a state.
    #[allow(clippy::too_many_arguments)]
    fn lyapunov<'py>(
        &mut self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        x: PyReadonlyArrayDyn<'py, f64>,
        v: PyReadonlyArrayDyn<'py, f64>,
        theta_hat: PyReadonlyArrayDyn<'py, f64>,
        beta_hat: PyReadonlyArrayDyn<'py, f64>,
        delta: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<f64> {
        with_sim!(&mut self.inner, sim, D, P => {
            let p = sim.closed_loop().plant().parameter_count();
            let n = sim.state().len();
            let state = states::<D, P>(["x", "v"], n, p, &x, &v, &theta_hat, &beta_hat, &delta).py()?;
            let t = real("t", t)?;
            py.detach(|| crate::engine::pool::install(|| sim.lyapunov(t, &state))).py()
        })
    }

    /// Plans a run (or the continuation of one) and records its first state.
    #[pyo3(signature = (t_end, dt, record_every, fields, method="rk4", rtol=1e-6, atol=1e-9, control_period=None,
                        measurement_noise=0.0, latency=0, noise_seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn start(
        &mut self,
        py: Python<'_>,
        t_end: &Bound<'_, PyAny>,
        dt: &Bound<'_, PyAny>,
        record_every: &Bound<'_, PyAny>,
        fields: Vec<String>,
        method: &str,
        rtol: f64,
        atol: f64,
        control_period: Option<f64>,
        measurement_noise: f64,
        latency: usize,
        noise_seed: u64,
    ) -> PyResult<()> {
        let (t_end, dt, record_every) = (real("t_end", t_end)?, real("dt", dt)?, count("record_every", record_every)?);
        let mut chosen = Fields::NONE;
        for f in &fields {
            if !chosen.enable(f) {
                return Err(to_py_err(Error::invalid(
                    "record",
                    format!("field names among {:?}", Fields::NAMES),
                    format!("{f:?}"),
                )));
            }
        }
        let method = match (method, control_period) {
            ("rk4", Some(h)) => Method::sampled(h, dt, measurement_noise, latency, noise_seed).py()?,
            (_, Some(_)) => {
                return Err(to_py_err(Error::invalid(
                    "method",
                    "'rk4' with a control_period (the sampled loop integrates the plant with RK4)",
                    format!("{method:?}"),
                )));
            }
            ("rk4", None) => Method::Rk4,
            ("dopri5", None) => Method::Dopri5 { rtol, atol },
            (other, None) => {
                return Err(to_py_err(Error::invalid("method", "'rk4' or 'dopri5'", format!("{other:?}"))));
            }
        };
        let plan = Plan::new(t_end, dt, record_every, chosen).and_then(|p| p.with_method(method)).py()?;
        with_sim!(&mut self.inner, sim, _D => py.detach(|| sim.start(plan)).py())
    }

    /// Takes up to `max_steps` steps without the GIL; returns how many it took.
    fn advance(&mut self, py: Python<'_>, max_steps: &Bound<'_, PyAny>) -> PyResult<usize> {
        let max_steps = count("max_steps", max_steps)?;
        with_sim!(&mut self.inner, sim, _D => py.detach(|| crate::engine::pool::install(|| sim.advance(max_steps))).py())
    }

    /// What has been recorded since the last call, as arrays that own the buffers (moved, not
    /// copied); the simulation records on into empty buffers.
    fn take_recording<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        with_sim!(&mut self.inner, sim, _D => {
            let n = sim.state().len();
            let p = sim.closed_loop().plant().parameter_count();
            recording_dict(py, sim.take_recording(), n, p)
        })
    }

    /// The run's extremes over every step and its evaluation counts.
    fn run_info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        with_sim!(&self.inner, sim, _D => run_info(py, sim))
    }

    /// The current state as arrays x, v, theta_hat, beta_hat, delta.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        with_sim!(&self.inner, sim, _D => {
            let s = sim.state();
            let n = s.len();
            let d = PyDict::new(py);
            d.set_item("x", flat_vectors(py, s.iter().map(|a| a.x).collect(), &[n])?)?;
            d.set_item("v", flat_vectors(py, s.iter().map(|a| a.v).collect(), &[n])?)?;
            let p = sim.closed_loop().plant().parameter_count();
            let theta = theta_rows(s.iter().map(|a| a.theta_hat).collect(), p);
            d.set_item("theta_hat", PyArray1::from_vec(py, theta).reshape([n, p])?)?;
            d.set_item("beta_hat", flat_scalars(py, s.iter().map(|a| a.beta_hat).collect(), &[n])?)?;
            d.set_item("delta", flat_scalars(py, s.iter().map(|a| a.delta).collect(), &[n])?)?;
            Ok(d)
        })
    }

    /// Puts the simulation at `step` of a run with `dt`, in the given state (used by unpickling).
    #[allow(clippy::too_many_arguments)]
    fn restore<'py>(
        &mut self,
        dt: &Bound<'py, PyAny>,
        step: &Bound<'py, PyAny>,
        x: PyReadonlyArrayDyn<'py, f64>,
        v: PyReadonlyArrayDyn<'py, f64>,
        theta_hat: PyReadonlyArrayDyn<'py, f64>,
        beta_hat: PyReadonlyArrayDyn<'py, f64>,
        delta: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<()> {
        with_sim!(&mut self.inner, sim, D, P => {
            let p = sim.closed_loop().plant().parameter_count();
            let n = sim.state().len();
            let state = states::<D, P>(["x", "v"], n, p, &x, &v, &theta_hat, &beta_hat, &delta).py()?;
            sim.restore(real("dt", dt)?, count("step", step)?, state).py()
        })
    }

    /// Writes the simulation's state (a checkpoint's engine part) into `out`, a binary file object,
    /// a chunk at a time; an error of `out.write` is raised as it is.
    fn write_checkpoint(&self, py: Python<'_>, out: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut failure = None;
        let done = {
            let mut write = |bytes: &[u8]| {
                out.call_method1("write", (pyo3::types::PyBytes::new(py, bytes),)).map(drop).map_err(|e| {
                    failure = Some(e);
                    Error::invalid("out", "a writable binary file", "an error")
                })
            };
            with_sim!(&self.inner, sim, _D => sim.write_checkpoint(&mut write))
        };
        failure.map_or_else(|| done.py(), Err)
    }

    /// Reads a state `write_checkpoint` wrote from `input`, a binary file object (`read(n)` returns
    /// bytes), to its end; a malformed state is a ValueError and changes nothing.
    fn read_checkpoint(&mut self, input: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut failure = None;
        let done = {
            let mut read = |buf: &mut [u8]| {
                let got =
                    input.call_method1("read", (buf.len(),)).and_then(|b| Ok(b.cast_into::<pyo3::types::PyBytes>()?));
                match got {
                    Ok(bytes) => {
                        let bytes = bytes.as_bytes();
                        let n = bytes.len().min(buf.len());
                        buf[..n].copy_from_slice(&bytes[..n]);
                        Ok(n)
                    }
                    Err(e) => {
                        failure = Some(e);
                        Err(Error::invalid("input", "a readable binary file", "an error"))
                    }
                }
            };
            with_sim!(&mut self.inner, sim, _D => sim.read_checkpoint(&mut read))
        };
        failure.map_or_else(|| done.py(), Err)
    }

    /// The names of theta's parameters, in its layout.
    #[getter]
    fn parameter_names(&self) -> Vec<String> {
        with_sim!(&self.inner, sim, _D => sim.closed_loop().plant().parameter_names())
    }

    /// Back to the initial state, with nothing recorded.
    fn reset(&mut self) {
        with_sim!(&mut self.inner, sim, _D => sim.reset())
    }
}

/// Adds the simulator's class to the module.
pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Core>()
}
