//! The live controllers' bindings: `regiontrack._core.LiveSwarm` and `LiveRobot`, wrapped by
//! `regiontrack.SwarmController` and `regiontrack.RobotController`. Both are built from the keyword
//! arguments of `_core.Core` (`regiontrack._simulation.core_arguments`), through the simulator's
//! [`build_closed_loop`]. Every command runs without the GIL and reads and writes the NumPy arrays
//! in place.

use super::*;
use crate::live::{Estimates, RobotController, SwarmController};
use numpy::PyReadwriteArrayDyn;

/// A required keyword argument.
fn keyword<'py>(kwargs: &Bound<'py, PyDict>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    kwargs.get_item(name)?.ok_or_else(|| PyTypeError::new_err(format!("missing keyword argument {name:?}")))
}

/// The [`Spec`] of `_core.Core`'s keyword arguments, with N and the dimension.
fn spec_of<'py>(kwargs: Option<&Bound<'py, PyDict>>) -> PyResult<(Spec<'py>, usize, usize)> {
    let kwargs = kwargs.ok_or_else(|| PyTypeError::new_err("expected the keyword arguments of _core.Core"))?;
    let array = |name: &str| -> PyResult<PyReadonlyArrayDyn<'py, f64>> { Ok(keyword(kwargs, name)?.extract()?) };
    let positions = array("positions")?;
    let shape = positions.shape().to_vec();
    if shape.len() != 2 || !(shape[1] == 2 || shape[1] == 3) || shape[0] == 0 {
        return Err(to_py_err(Error::invalid(
            "positions",
            "an (N, 2) or (N, 3) array with N >= 1",
            format!("shape {shape:?}"),
        )));
    }
    let params = keyword(kwargs, "params")?;
    let plant: PlantSpec = match kwargs.get_item("plant")? {
        Some(p) => p.extract()?,
        None => None,
    };
    let names = plant_names(&plant, shape[1]).py()?;
    let (params, theta) = param_columns(params.cast::<PyDict>()?, shape[0], &names)?;
    let spec = Spec {
        positions,
        velocities: array("velocities")?,
        potential: keyword(kwargs, "potential")?.extract()?,
        shapes: shape_specs(&keyword(kwargs, "shapes")?)?,
        motion: super::motion::motion_spec(
            &keyword(kwargs, "center")?,
            &keyword(kwargs, "scale")?,
            kwargs.get_item("angle")?.as_ref(),
            kwargs.get_item("rotation")?.as_ref(),
        )?,
        collision: (
            real("k_p", &keyword(kwargs, "k_p")?)?,
            real("sensing_range", &keyword(kwargs, "sensing_range")?)?,
            real("min_distance", &keyword(kwargs, "min_distance")?)?,
        ),
        params,
        theta,
        plant,
        theta_hat: array("theta_hat")?,
        beta_hat: array("beta_hat")?,
        delta: array("delta")?,
        obstacles: obstacle_spec(
            kwargs.get_item("obstacles")?.as_ref(),
            kwargs.get_item("k_o")?.as_ref(),
            kwargs.get_item("obstacle_range")?.as_ref(),
            kwargs.get_item("clearance")?.as_ref(),
        )?,
    };
    Ok((spec, shape[0], shape[1]))
}

/// A float64 array's values in place, after checking its shape (`None` = any length there) and
/// that it is C-contiguous (the Python wrapper makes it so). Finiteness is checked by the controller.
fn flat<'a>(name: &str, array: &'a PyReadonlyArrayDyn<'_, f64>, shape: &[Option<usize>]) -> PyResult<&'a [f64]> {
    let got = array.shape();
    let matches = got.len() == shape.len() && got.iter().zip(shape).all(|(g, want)| want.is_none_or(|w| *g == w));
    if !matches {
        let expected: Vec<String> = shape.iter().map(|s| s.map_or("K".to_string(), |w| w.to_string())).collect();
        return Err(to_py_err(Error::invalid(
            name,
            format!("an array of shape ({})", expected.join(", ")),
            format!("shape {got:?}"),
        )));
    }
    array
        .as_slice()
        .map_err(|_| PyValueError::new_err(format!("{name}: expected a C-contiguous array, got a strided one")))
}

/// The output array `out` of `len` values, writable and C-contiguous.
fn output<'a>(out: &'a mut PyReadwriteArrayDyn<'_, f64>, len: usize) -> PyResult<&'a mut [f64]> {
    let shape = out.shape().to_vec();
    let slice = out
        .as_slice_mut()
        .map_err(|_| PyValueError::new_err("out: expected a C-contiguous array, got a strided one"))?;
    if slice.len() != len {
        return Err(PyValueError::new_err(format!("out: expected {len} values, got shape {shape:?}")));
    }
    Ok(slice)
}

fn update_without_command() -> PyErr {
    PyRuntimeError::new_err(
        "update: expected a command since the last update (or set_estimates), got none; call command first",
    )
}

/// Estimates from arrays theta_hat (N, p), beta_hat (N,), delta (N,), theta_hat in P slots.
fn estimates_of<const P: usize>(
    n: usize,
    p: usize,
    theta_hat: &PyReadonlyArrayDyn<'_, f64>,
    beta_hat: &PyReadonlyArrayDyn<'_, f64>,
    delta: &PyReadonlyArrayDyn<'_, f64>,
    shapes: [&[Option<usize>]; 3],
) -> PyResult<Vec<Estimates<P>>> {
    let theta = values("theta_hat", theta_hat, shapes[0]).py()?;
    let beta = values("beta_hat", beta_hat, shapes[1]).py()?;
    let delta = values("delta", delta, shapes[2]).py()?;
    Ok((0..n)
        .map(|i| Estimates {
            theta_hat: SVector::from_fn(|k, _| if k < p { theta[p * i + k] } else { 0.0 }),
            beta_hat: beta[i],
            delta: delta[i],
        })
        .collect())
}

layouts!(layout_enum!(
    /// The swarm controller of each dimension and theta layout ([`layout`]).
    Swarm,
    SwarmController,
));

/// Runs `$body` with `$ctrl` bound to the controller of whichever dimension and layout this is (of
/// the enum `$variant`), as `const $d` (and `const $p`).
macro_rules! with_dim {
    ($inner:expr, $variant:ident, $ctrl:ident, $d:ident, $p:ident => $body:expr) => {
        layouts!(layout_match!($inner, $variant, $ctrl, $d, $p, { $body },))
    };
    ($inner:expr, $variant:ident, $ctrl:ident, $d:ident => $body:expr) => {
        with_dim!($inner, $variant, $ctrl, $d, _P => $body)
    };
}

/// The swarm controller. Built and driven by `regiontrack.SwarmController`.
#[pyclass(module = "regiontrack._core", name = "LiveSwarm")]
struct LiveSwarm {
    inner: Swarm,
}

fn swarm_of<const D: usize, const P: usize>(spec: &Spec<'_>, n: usize) -> crate::Result<SwarmController<D, P>> {
    let (closed_loop, initial) = build_closed_loop::<D, P>(spec, n)?;
    crate::engine::pool::install(|| SwarmController::new(closed_loop, &initial))
}

#[pymethods]
impl LiveSwarm {
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn new(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let (spec, n, dim) = spec_of(kwargs)?;
        let inner = layouts!(layout_build!(dim, spec.theta.len(), Swarm, swarm_of, (&spec, n),)).py()?;
        Ok(Self { inner })
    }

    #[getter]
    fn n_agents(&self) -> usize {
        with_dim!(&self.inner, Swarm, c, _D => c.len())
    }

    #[getter]
    fn dim(&self) -> usize {
        with_dim!(&self.inner, Swarm, _c, D => D)
    }

    /// Writes every robot's tau at (t, x, v) into `out` (N, n), without the GIL.
    fn command<'py>(
        &mut self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        x: PyReadonlyArrayDyn<'py, f64>,
        v: PyReadonlyArrayDyn<'py, f64>,
        mut out: PyReadwriteArrayDyn<'py, f64>,
    ) -> PyResult<()> {
        let t = real("t", t)?;
        with_dim!(&mut self.inner, Swarm, ctrl, D => {
            let n = ctrl.len();
            let (x, v) = (flat("x", &x, &[Some(n), Some(D)])?, flat("v", &v, &[Some(n), Some(D)])?);
            let out = output(&mut out, n * D)?;
            py.detach(|| {
                let tau = crate::engine::pool::install(|| ctrl.command(t, x, v))?;
                for (row, tau) in out.chunks_exact_mut(D).zip(tau) {
                    row.copy_from_slice(tau.as_slice());
                }
                Ok(())
            })
            .py()
        })
    }

    /// Advances the estimates over one control period dt.
    fn update(&mut self, py: Python<'_>, dt: &Bound<'_, PyAny>) -> PyResult<()> {
        let dt = real("dt", dt)?;
        with_dim!(&mut self.inner, Swarm, ctrl, _D => {
            if !ctrl.commanded() {
                return Err(update_without_command());
            }
            py.detach(|| crate::engine::pool::install(|| ctrl.update(dt))).py()
        })
    }

    /// The estimates as arrays theta_hat (N, p), beta_hat (N,), delta (N,).
    fn estimates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        with_dim!(&self.inner, Swarm, ctrl, _D => {
            let e = ctrl.estimates();
            let n = e.len();
            let p = ctrl.closed_loop().plant().parameter_count();
            let d = PyDict::new(py);
            let theta = theta_rows(e.iter().map(|e| e.theta_hat).collect(), p);
            d.set_item("theta_hat", PyArray1::from_vec(py, theta).reshape([n, p])?)?;
            d.set_item("beta_hat", PyArray1::from_vec(py, e.iter().map(|e| e.beta_hat).collect()))?;
            d.set_item("delta", PyArray1::from_vec(py, e.iter().map(|e| e.delta).collect()))?;
            Ok(d)
        })
    }

    /// Replaces every robot's estimates.
    fn set_estimates(
        &mut self,
        theta_hat: PyReadonlyArrayDyn<'_, f64>,
        beta_hat: PyReadonlyArrayDyn<'_, f64>,
        delta: PyReadonlyArrayDyn<'_, f64>,
    ) -> PyResult<()> {
        with_dim!(&mut self.inner, Swarm, ctrl, _D => {
            let n = ctrl.len();
            let p = ctrl.closed_loop().plant().parameter_count();
            let shapes: [&[Option<usize>]; 3] = [&[Some(n), Some(p)], &[Some(n)], &[Some(n)]];
            let estimates = estimates_of(n, p, &theta_hat, &beta_hat, &delta, shapes)?;
            ctrl.set_estimates(&estimates).py()
        })
    }
}

layouts!(layout_enum!(
    /// The robot controller of each dimension and theta layout ([`layout`]).
    Robot,
    RobotController,
));

/// One robot's controller. Built and driven by `regiontrack.RobotController`.
#[pyclass(module = "regiontrack._core", name = "LiveRobot")]
struct LiveRobot {
    inner: Robot,
}

fn robot_of<const D: usize, const P: usize>(
    spec: &Spec<'_>,
    n: usize,
    index: usize,
) -> crate::Result<RobotController<D, P>> {
    let (closed_loop, initial) = build_closed_loop::<D, P>(spec, n)?;
    crate::engine::pool::install(|| RobotController::new(closed_loop, &initial, index))
}

/// A robot controller's error: a collision names the neighbour by its row in neighbour_x.
fn robot_error(e: Error) -> PyErr {
    match e {
        Error::Collision { first, second, time, distance, min_distance } => CollisionError::new_err(format!(
            "collision at t = {time:?}: robot {first} and its neighbour neighbour_x[{second}] are {distance:?} apart \
             in T-space, at or inside min_distance = {min_distance:?}"
        )),
        other => to_py_err(other),
    }
}

#[pymethods]
impl LiveRobot {
    #[new]
    #[pyo3(signature = (index, **kwargs))]
    fn new(index: &Bound<'_, PyAny>, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let index = count("i", index)?;
        let (spec, n, dim) = spec_of(kwargs)?;
        let inner = layouts!(layout_build!(dim, spec.theta.len(), Robot, robot_of, (&spec, n, index),)).py()?;
        Ok(Self { inner })
    }

    #[getter]
    fn index(&self) -> usize {
        with_dim!(&self.inner, Robot, c, _D => c.index())
    }

    #[getter]
    fn dim(&self) -> usize {
        with_dim!(&self.inner, Robot, _c, D => D)
    }

    /// Writes the robot's tau at (t, x, v) with its neighbours (K, n) into `out` (n,), without the GIL.
    #[allow(clippy::too_many_arguments)]
    fn command<'py>(
        &mut self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        x: PyReadonlyArrayDyn<'py, f64>,
        v: PyReadonlyArrayDyn<'py, f64>,
        neighbour_x: PyReadonlyArrayDyn<'py, f64>,
        neighbour_v: PyReadonlyArrayDyn<'py, f64>,
        mut out: PyReadwriteArrayDyn<'py, f64>,
    ) -> PyResult<()> {
        let t = real("t", t)?;
        with_dim!(&mut self.inner, Robot, ctrl, D => {
            let (x, v) = (flat("x", &x, &[Some(D)])?, flat("v", &v, &[Some(D)])?);
            let others = flat("neighbour_x", &neighbour_x, &[None, Some(D)])?;
            let rows = others.len() / D;
            let others_v = flat("neighbour_v", &neighbour_v, &[Some(rows), Some(D)])?;
            let out = output(&mut out, D)?;
            py.detach(|| {
                let tau = crate::engine::pool::install(|| ctrl.command(t, x, v, others, others_v))?;
                out.copy_from_slice(tau.as_slice());
                Ok(())
            })
            .map_err(robot_error)
        })
    }

    /// Advances the estimates over one control period dt.
    fn update(&mut self, dt: &Bound<'_, PyAny>) -> PyResult<()> {
        let dt = real("dt", dt)?;
        with_dim!(&mut self.inner, Robot, ctrl, _D => {
            if !ctrl.commanded() {
                return Err(update_without_command());
            }
            crate::engine::pool::install(|| ctrl.update(dt)).py()
        })
    }

    /// The estimates: theta_hat (p,), beta_hat and delta (floats).
    fn estimates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        with_dim!(&self.inner, Robot, ctrl, _D => {
            let e = ctrl.estimates();
            let p = ctrl.closed_loop().plant().parameter_count();
            let d = PyDict::new(py);
            d.set_item("theta_hat", PyArray1::from_vec(py, theta_rows(vec![e.theta_hat], p)))?;
            d.set_item("beta_hat", e.beta_hat)?;
            d.set_item("delta", e.delta)?;
            Ok(d)
        })
    }

    /// Replaces the estimates: theta_hat (p,), beta_hat and delta as arrays of shape ().
    fn set_estimates(
        &mut self,
        theta_hat: PyReadonlyArrayDyn<'_, f64>,
        beta_hat: PyReadonlyArrayDyn<'_, f64>,
        delta: PyReadonlyArrayDyn<'_, f64>,
    ) -> PyResult<()> {
        with_dim!(&mut self.inner, Robot, ctrl, _D => {
            let p = ctrl.closed_loop().plant().parameter_count();
            let shapes: [&[Option<usize>]; 3] = [&[Some(p)], &[], &[]];
            let estimates = estimates_of(1, p, &theta_hat, &beta_hat, &delta, shapes)?;
            ctrl.set_estimates(estimates[0]).py()
        })
    }
}

/// Adds the live controllers' classes to the module.
pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<LiveSwarm>()?;
    m.add_class::<LiveRobot>()
}
