//! Python bindings (feature `python`): conversion only; the value rules live in the maths modules and
//! Python checks types and shapes. Errors are mapped to Python exception types in one place,
//! [`to_py_err`]. [`simulation`] binds the simulator, [`live`] the live controllers, [`motion`] the
//! keyframes and the frames of a motion.
//!
//! Theory: docs/theory.md, section 1 (the Python names of the symbols).

/// The compiled layouts of theta, the one list: `[variant, dimension n, slots P]`, each a whole
/// engine's code (every CPU path's kernels, the integrators, the live controllers). [`layout`] maps
/// a plant of p parameters to the fewest slots P >= p listed for its dimension: p = 2 (Appendix C's
/// plant, gravity, the terrain), 3 (isotropic drag), 2n (per axis) and 3n (per axis with drag), so
/// every plant is stored in exactly its p slots. Calls `$callback!($args... [variant, n, P]...)`.
macro_rules! layouts {
    ($callback:ident ! ($($args:tt)*)) => {
        $callback! {
            $($args)* [D2P2, 2, 2] [D2P3, 2, 3] [D2P4, 2, 4] [D2P6, 2, 6] [D3P2, 3, 2] [D3P3, 3, 3] [D3P6, 3, 6] [D3P9, 3, 9]
        }
    };
}

/// `enum $name { variant($ty<n, P>), ... }`, one variant per layout (through [`layouts`]).
macro_rules! layout_enum {
    ($(#[$meta:meta])* $name:ident, $ty:ident, $([$v:ident, $d:literal, $p:literal])*) => {
        $(#[$meta])*
        enum $name {
            $($v($ty<$d, $p>),)*
        }
    };
}

/// `match $inner` over a [`layout_enum`]: `$body` with `$x` bound to the value and `const $d`, `const
/// $p` its dimension and slots (through [`layouts`]).
macro_rules! layout_match {
    ($inner:expr, $name:ident, $x:ident, $d:ident, $p:ident, $body:block, $([$v:ident, $dd:literal, $pp:literal])*) => {
        match $inner {
            $($name::$v($x) => {
                const $d: usize = $dd;
                const $p: usize = $pp;
                $body
            })*
        }
    };
}

/// The [`layout_enum`] variant of dimension `$dim` and p = `$count` parameters, built by
/// `$make::<n, P>($args...)` (a `crate::Result`): Ok(variant), or the error of `$make` or of a
/// dimension or count no layout holds (through [`layouts`]).
macro_rules! layout_build {
    ($dim:expr, $count:expr, $name:ident, $make:ident, $args:tt, $([$v:ident, $dd:literal, $pp:literal])*) => {
        match crate::bindings::layout($dim, $count) {
            $(Ok(($dd, $pp)) => $make::<$dd, $pp>$args.map($name::$v),)*
            Ok((dim, slots)) => Err(Error::invalid("the layout", "one of LAYOUTS", format!("({dim}, {slots})"))),
            Err(e) => Err(e),
        }
    };
}

mod live;
mod motion;
mod obstacles;
mod simulation;

use crate::plant::{Hill, Plant};
use crate::{
    AgentParams, AgentState, ClosedLoop, CollisionPotential, Error, Keyframes, Motion, PerAgent, Region,
    RegionPotential, Shape,
};
use nalgebra::SVector;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyMemoryError, PyOverflowError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};

pyo3::create_exception!(_core, SimulationError, PyRuntimeError, "A run failed: a non-finite state or term.");
pyo3::create_exception!(_core, CollisionError, SimulationError, "Two agents came to or inside min_distance.");

/// The one place where the crate's errors become Python exceptions.
pub(crate) fn to_py_err(e: Error) -> PyErr {
    let message = e.to_string();
    match e {
        Error::InvalidArgument { .. } => PyValueError::new_err(message),
        Error::Collision { .. } | Error::ObstacleCollision { .. } => CollisionError::new_err(message),
        Error::NonFinite { .. } => SimulationError::new_err(message),
        Error::OutOfMemory { .. } => PyMemoryError::new_err(message),
    }
}

pub(crate) type PyResult<T> = Result<T, PyErr>;

pub(crate) trait OrPyErr<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> OrPyErr<T> for crate::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py_err)
    }
}

/// A real-number argument: a Python float or int (not a bool). An int beyond the float range is a
/// ValueError, not pyo3's OverflowError, so bad input is always a ValueError or a TypeError.
pub(crate) fn real(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    if obj.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err(format!("{name}: expected a real number, got a bool ({obj})")));
    }
    obj.extract::<f64>().map_err(|e| {
        if e.is_instance_of::<PyOverflowError>(obj.py()) {
            PyValueError::new_err(format!("{name}: expected a finite number, got an integer too large for a float"))
        } else {
            let type_name = obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
            PyTypeError::new_err(format!("{name}: expected a real number, got an object of type {type_name}"))
        }
    })
}

/// A count argument: a Python int in [0, usize::MAX] (not a bool). Out of range is a ValueError.
pub(crate) fn count(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<usize> {
    if obj.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err(format!("{name}: expected an integer, got a bool ({obj})")));
    }
    obj.extract::<usize>().map_err(|e| {
        if e.is_instance_of::<PyOverflowError>(obj.py()) {
            PyValueError::new_err(format!("{name}: expected an integer in [0, {}], got {obj}", usize::MAX))
        } else {
            let type_name = obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
            PyTypeError::new_err(format!("{name}: expected an integer, got an object of type {type_name}"))
        }
    })
}

/// The shapes argument: (kind, parameters) pairs, every parameter checked by [`real`].
pub(crate) fn shape_specs(shapes: &Bound<'_, PyAny>) -> PyResult<Vec<(String, Vec<f64>)>> {
    let items: Vec<(String, Vec<Bound<'_, PyAny>>)> = shapes.extract().map_err(|e: PyErr| {
        if e.is_instance_of::<PyTypeError>(shapes.py()) {
            PyTypeError::new_err(format!("shapes: expected a sequence of (kind, parameters) pairs, got {e}"))
        } else {
            PyValueError::new_err(format!("shapes: expected a sequence of (kind, parameters) pairs, got {e}"))
        }
    })?;
    items
        .into_iter()
        .map(|(kind, params)| {
            let values = params
                .iter()
                .enumerate()
                .map(|(k, p)| real(&format!("{kind} parameters[{k}]"), p))
                .collect::<PyResult<Vec<f64>>>()?;
            Ok((kind, values))
        })
        .collect()
}

/// A float64 array's values, row-major, after checking its shape (`None` = any length there) and
/// that they are finite: borrowed when the array is C-contiguous, else copied into a buffer reserved
/// fallibly (a huge array is a MemoryError, not an abort).
pub(crate) fn values<'a>(
    name: &str,
    array: &'a PyReadonlyArrayDyn<'_, f64>,
    shape: &[Option<usize>],
) -> crate::Result<std::borrow::Cow<'a, [f64]>> {
    let got = array.shape();
    let matches = got.len() == shape.len() && got.iter().zip(shape).all(|(g, want)| want.is_none_or(|w| *g == w));
    if !matches {
        let expected: Vec<String> = shape.iter().map(|s| s.map_or("K".to_string(), |w| w.to_string())).collect();
        return Err(Error::invalid(
            name,
            format!("an array of shape ({})", expected.join(", ")),
            format!("shape {got:?}"),
        ));
    }
    // as_slice also accepts a Fortran-ordered array (column-major data): only C order is borrowed.
    let c_order = if array.is_c_contiguous() { array.as_slice().ok() } else { None };
    let flat = match c_order {
        Some(slice) => std::borrow::Cow::Borrowed(slice),
        None => {
            let view = array.as_array();
            let mut copy = Vec::new();
            crate::error::reserve(name, &mut copy, view.len())?;
            // In a fixed number of dimensions: iterating a dynamic-dimension view costs tens of ns
            // per value, which made a broadcast (N,) array cost as much as the Core's other set-up.
            use numpy::ndarray::{Ix1, Ix2};
            if let Ok(view) = view.view().into_dimensionality::<Ix1>() {
                copy.extend(view.iter().copied());
            } else if let Ok(view) = view.view().into_dimensionality::<Ix2>() {
                copy.extend(view.iter().copied());
            } else {
                copy.extend(view.iter().copied());
            }
            std::borrow::Cow::Owned(copy)
        }
    };
    if let Some(k) = flat.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(name, "finite values", format!("{} at flat index {k}", flat[k])));
    }
    Ok(flat)
}

/// The agents' states from arrays x, v (N, D), theta_hat (N, p), beta_hat, delta (N,), theta_hat
/// stored in P >= p slots (the rest 0); `names` are those of the position and velocity arrays in the
/// caller's signature.
#[allow(clippy::too_many_arguments)]
pub(crate) fn states<const D: usize, const P: usize>(
    names: [&str; 2],
    n: usize,
    p: usize,
    x: &PyReadonlyArrayDyn<'_, f64>,
    v: &PyReadonlyArrayDyn<'_, f64>,
    theta_hat: &PyReadonlyArrayDyn<'_, f64>,
    beta_hat: &PyReadonlyArrayDyn<'_, f64>,
    delta: &PyReadonlyArrayDyn<'_, f64>,
) -> crate::Result<Vec<AgentState<D, P>>> {
    let x = values(names[0], x, &[Some(n), Some(D)])?;
    let v = values(names[1], v, &[Some(n), Some(D)])?;
    let theta = values("theta_hat", theta_hat, &[Some(n), Some(p)])?;
    let beta = values("beta_hat", beta_hat, &[Some(n)])?;
    let delta = values("delta", delta, &[Some(n)])?;
    let mut states = Vec::new();
    crate::error::reserve("the state", &mut states, n)?;
    states.extend((0..n).map(|i| AgentState {
        x: SVector::from_column_slice(&x[i * D..(i + 1) * D]),
        v: SVector::from_column_slice(&v[i * D..(i + 1) * D]),
        theta_hat: SVector::from_fn(|k, _| if k < p { theta[p * i + k] } else { 0.0 }),
        beta_hat: beta[i],
        delta: delta[i],
    }));
    Ok(states)
}

/// The first `p` of the P slots of each theta row, row after row (moved without a copy when p = P).
pub(crate) fn theta_rows<const P: usize>(rows: Vec<SVector<f64, P>>, p: usize) -> Vec<f64> {
    if p == P {
        simulation::flat_rows(rows, P)
    } else {
        rows.iter().flat_map(|r| r.iter().take(p).copied()).collect()
    }
}

/// The plant argument as Python passes it: (kind, per_axis, drag, gravity, hills) with kind
/// "mass_damper" or "terrain", gravity None or its components (the terrain's: [a0]) and each hill
/// (height, centre x, centre y, width). None is Appendix C's plant.
pub(crate) type PlantSpec = Option<(String, bool, bool, Option<Vec<f64>>, Vec<(f64, f64, f64, f64)>)>;

/// The plant of a [`PlantSpec`] in dimension D.
pub(crate) fn plant_of<const D: usize>(spec: &PlantSpec) -> crate::Result<Plant<D>> {
    let Some((kind, per_axis, drag, gravity, hills)) = spec else {
        return Ok(Plant::SEED);
    };
    match kind.as_str() {
        "mass_damper" => Plant::mass_damper(*per_axis, *drag, gravity.as_deref()),
        "terrain" => {
            let a0 = match gravity.as_deref() {
                Some([a0]) => *a0,
                _ => return Err(Error::invalid("gravity", "one number, the terrain's a0", format!("{gravity:?}"))),
            };
            let hills = hills.iter().map(|&(height, x, y, width)| Hill { height, center: [x, y], width }).collect();
            Plant::terrain(hills, a0)
        }
        other => Err(Error::invalid("plant", "'mass_damper' or 'terrain'", format!("{other:?}"))),
    }
}

/// theta's parameter names of a [`PlantSpec`] in dimension `dim` (which checks the plant).
pub(crate) fn plant_names(spec: &PlantSpec, dim: usize) -> crate::Result<Vec<String>> {
    match dim {
        2 => plant_of::<2>(spec).map(|p| p.parameter_names()),
        3 => plant_of::<3>(spec).map(|p| p.parameter_names()),
        _ => Err(Error::invalid("dim", "2 or 3", dim)),
    }
}

/// The compiled (dimension, slots) pairs of [`layouts`].
macro_rules! layout_table {
    ($([$v:ident, $d:literal, $p:literal])*) => {
        &[$(($d, $p)),*]
    };
}
pub(crate) const LAYOUTS: &[(usize, usize)] = layouts!(layout_table!());

/// (n, P): where theta of p parameters in dimension n is stored, the fewest slots P >= p of
/// [`LAYOUTS`] (the one place that maps a plant to its storage); Err for a dimension or count that no
/// layout holds.
pub(crate) fn layout(dim: usize, p: usize) -> crate::Result<(usize, usize)> {
    LAYOUTS.iter().filter(|&&(d, slots)| d == dim && slots >= p).min_by_key(|&&(_, slots)| slots).copied().ok_or_else(
        || {
            let widest = LAYOUTS.iter().filter(|&&(d, _)| d == dim).map(|&(_, slots)| slots).max();
            match widest {
                Some(widest) => Error::invalid("plant", format!("at most {widest} parameters in {dim}-D"), p),
                None => Error::invalid("dim", "2 or 3", dim),
            }
        },
    )
}

/// Everything a closed loop is built from, as it comes from Python.
pub(crate) struct Spec<'py> {
    pub(crate) positions: PyReadonlyArrayDyn<'py, f64>,
    pub(crate) velocities: PyReadonlyArrayDyn<'py, f64>,
    pub(crate) potential: String,
    pub(crate) shapes: Vec<(String, Vec<f64>)>,
    pub(crate) motion: motion::MotionSpec<'py>,
    pub(crate) collision: (f64, f64, f64),
    pub(crate) params: Vec<PerAgent>,
    /// theta's true values, one column per parameter of `plant`
    pub(crate) theta: Vec<PerAgent>,
    pub(crate) plant: PlantSpec,
    pub(crate) theta_hat: PyReadonlyArrayDyn<'py, f64>,
    pub(crate) beta_hat: PyReadonlyArrayDyn<'py, f64>,
    pub(crate) delta: PyReadonlyArrayDyn<'py, f64>,
    /// the obstacles with k_o, obstacle_range and clearance (None: no obstacles)
    pub(crate) obstacles: Option<ObstacleSpec<'py>>,
}

/// Static obstacles as Python passes them, with (k_o, obstacle_range, clearance).
pub(crate) type ObstacleSpec<'py> = (Vec<obstacles::Spec<'py>>, (f64, f64, f64));

/// The `obstacles`, `k_o`, `obstacle_range` and `clearance` keywords (None when `obstacles` is
/// None or empty: the numbers are then not read).
pub(crate) fn obstacle_spec<'py>(
    obstacles: Option<&Bound<'py, PyAny>>,
    k_o: Option<&Bound<'py, PyAny>>,
    obstacle_range: Option<&Bound<'py, PyAny>>,
    clearance: Option<&Bound<'py, PyAny>>,
) -> PyResult<Option<ObstacleSpec<'py>>> {
    let Some(obstacles) = obstacles.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let list: Vec<obstacles::Spec<'py>> = obstacles.extract().map_err(|e: PyErr| {
        PyTypeError::new_err(format!("obstacles: expected a sequence of (kind, parameters, points), got {e}"))
    })?;
    if list.is_empty() {
        return Ok(None);
    }
    let number = |name: &str, value: Option<&Bound<'py, PyAny>>| -> PyResult<f64> {
        real(name, value.ok_or_else(|| PyTypeError::new_err(format!("missing keyword argument {name:?}")))?)
    };
    let numbers = (number("k_o", k_o)?, number("obstacle_range", obstacle_range)?, number("clearance", clearance)?);
    Ok(Some((list, numbers)))
}

/// The closed loop and initial state of a [`Spec`] of `n` agents, theta in P slots.
pub(crate) fn build_closed_loop<const D: usize, const P: usize>(
    spec: &Spec<'_>,
    n: usize,
) -> crate::Result<(ClosedLoop<D, P>, Vec<AgentState<D, P>>)> {
    let plant = plant_of::<D>(&spec.plant)?;
    let p = plant.parameter_count();
    let motion = motion::motion_of::<D>(&spec.motion)?;
    let shapes =
        spec.shapes.iter().map(|(kind, p)| Shape::<D>::from_parameters(kind, p)).collect::<crate::Result<Vec<_>>>()?;
    let region = Region::new(shapes, motion)?;
    let (k_p, range, min_distance) = spec.collision;
    let collision = CollisionPotential::new(k_p, range, min_distance)?;
    let params = AgentParams::for_plant(spec.params.clone(), spec.theta.clone(), &plant, n)?;
    let potential = RegionPotential::from_name(&spec.potential)?;
    let mut closed_loop = ClosedLoop::with_plant(region, potential, collision, plant, params, n)?;
    if let Some((list, (k_o, range, clearance))) = &spec.obstacles {
        let mut built = vec![];
        for (o, item) in list.iter().enumerate() {
            built.push(obstacles::obstacle::<D>(item).map_err(|e| {
                let kind = &item.0;
                Error::invalid(format!("obstacles[{o}] ({kind})"), "a valid obstacle", e.to_string())
            })?);
        }
        closed_loop =
            closed_loop.with_obstacles(crate::obstacles::ObstacleField::new(built, *k_o, *range, *clearance)?);
    }
    let initial = states::<D, P>(
        ["positions", "velocities"],
        n,
        p,
        &spec.positions,
        &spec.velocities,
        &spec.theta_hat,
        &spec.beta_hat,
        &spec.delta,
    )?;
    Ok((closed_loop, initial))
}

/// The per-agent parameters from a dict name -> float or (N,) array (Python passes a float for a
/// parameter every agent shares): the gains' and the disturbance's in [`AgentParams::FIXED_NAMES`]
/// order, then theta's columns `theta_names`.
pub(crate) fn param_columns(
    params: &Bound<'_, PyDict>,
    n: usize,
    theta_names: &[String],
) -> PyResult<(Vec<PerAgent>, Vec<PerAgent>)> {
    let fixed = columns_named(params, n, AgentParams::<2>::FIXED_NAMES.iter().copied())?;
    let theta = columns_named(params, n, theta_names.iter().map(String::as_str))?;
    Ok((fixed, theta))
}

fn columns_named<'a>(
    params: &Bound<'_, PyDict>,
    n: usize,
    names: impl Iterator<Item = &'a str>,
) -> PyResult<Vec<PerAgent>> {
    names
        .map(|name| {
            let value = params
                .get_item(name)?
                .ok_or_else(|| PyValueError::new_err(format!("params: expected a value for {name:?}, got none")))?;
            if let Ok(array) = value.extract::<PyReadonlyArrayDyn<'_, f64>>() {
                Ok(PerAgent::Each(values(name, &array, &[Some(n)]).py()?.into_owned()))
            } else {
                Ok(PerAgent::Uniform(real(name, &value)?))
            }
        })
        .collect()
}

/// The Scenario keywords' defaults, the seed's values (Appendix C): the one copy Python reads.
pub(crate) fn scenario_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    let g = crate::Gains::SEED;
    let p = crate::PlantParams::SEED;
    let numbers = [
        ("k_g", g.k_g),
        ("k_p", CollisionPotential::SEED.gain()),
        ("sensing_range", CollisionPotential::SEED.sensing_range()),
        ("min_distance", CollisionPotential::SEED.min_distance()),
        ("k_s", g.k_s),
        ("k_theta", g.k_theta),
        ("k_beta", g.k_beta),
        ("k_delta", g.k_delta),
        ("alpha", g.alpha),
        ("sigma_theta", g.sigma_theta),
        ("sigma_beta", g.sigma_beta),
        ("delta_min", g.delta_min),
        ("mass", p.mass()),
        ("damping", p.damping()),
        ("mass_hat", AgentState::<2>::SEED.theta_hat[0]),
        ("damping_hat", AgentState::<2>::SEED.theta_hat[1]),
        ("drag", 0.0),
        ("drag_hat", 0.0),
        ("beta_hat", AgentState::<2>::SEED.beta_hat),
        ("delta", AgentState::<2>::SEED.delta),
        ("disturbance_amplitude", p.disturbance_amplitude),
        ("disturbance_frequency", p.disturbance_frequency),
    ];
    let (k_o, obstacle_range, clearance) = crate::obstacles::ObstacleField::<2>::DEFAULTS;
    d.set_item("k_o", k_o)?;
    d.set_item("obstacle_range", obstacle_range)?;
    d.set_item("clearance", clearance)?;
    d.set_item("potential", RegionPotential::LogCosh.name())?;
    for (name, value) in numbers {
        d.set_item(name, value)?;
    }
    Ok(d)
}

/// `check_values(params, k_p, sensing_range, min_distance, beta_hat, delta, n, plant=None, dim=2)`:
/// the core's value rules for a Scenario's numbers (the one owner of them), without building a
/// simulation. Raises ValueError naming the argument (and the agent).
#[pyfunction]
#[pyo3(signature = (params, k_p, sensing_range, min_distance, beta_hat, delta, n, plant=None, dim=2))]
#[allow(clippy::too_many_arguments)]
fn check_values(
    params: &Bound<'_, PyDict>,
    k_p: &Bound<'_, PyAny>,
    sensing_range: &Bound<'_, PyAny>,
    min_distance: &Bound<'_, PyAny>,
    beta_hat: &Bound<'_, PyAny>,
    delta: &Bound<'_, PyAny>,
    n: usize,
    plant: PlantSpec,
    dim: usize,
) -> PyResult<()> {
    let names = plant_names(&plant, dim).py()?;
    let (fixed, theta) = param_columns(params, n, &names)?;
    match dim {
        2 => AgentParams::<6>::for_plant(fixed, theta, &plant_of::<2>(&plant).py()?, n).map(drop),
        _ => AgentParams::<9>::for_plant(fixed, theta, &plant_of::<3>(&plant).py()?, n).map(drop),
    }
    .py()?;
    CollisionPotential::new(
        real("k_p", k_p)?,
        real("sensing_range", sensing_range)?,
        real("min_distance", min_distance)?,
    )
    .py()?;
    // The robust term -beta_hat^2 s / (beta_hat |s| + delta) needs beta_hat >= 0 and delta >= 0.
    for (name, value) in [("beta_hat", beta_hat), ("delta", delta)] {
        let column = match value.extract::<PyReadonlyArrayDyn<'_, f64>>() {
            Ok(array) => PerAgent::Each(values(name, &array, &[Some(n)]).py()?.into_owned()),
            Err(_) => PerAgent::Uniform(real(name, value)?),
        };
        column.check(name, crate::error::check_non_negative).py()?;
    }
    Ok(())
}

/// `plant_parameters(plant, dim)`: the names of theta's parameters of the plant argument (a
/// [`PlantSpec`]) in dimension `dim`, in their layout; ValueError naming the argument for a bad plant.
#[pyfunction]
#[pyo3(signature = (plant, dim))]
fn plant_parameters(plant: PlantSpec, dim: usize) -> PyResult<Vec<String>> {
    plant_names(&plant, dim).py()
}

/// `theta_slots(plant, dim)`: how many slots a state stores theta of the plant argument (a
/// [`PlantSpec`]) in, in dimension `dim` ([`layout`]); ValueError naming the argument for a bad plant.
#[pyfunction]
#[pyo3(signature = (plant, dim))]
fn theta_slots(plant: PlantSpec, dim: usize) -> PyResult<usize> {
    let p = plant_names(&plant, dim).py()?.len();
    layout(dim, p).map(|(_, slots)| slots).py()
}

/// `check_shape(kind, parameters, dim)`: the core's rules for one shape (its layout in SHAPE_LAYOUTS).
#[pyfunction]
fn check_shape(kind: &str, parameters: Vec<f64>, dim: usize) -> PyResult<()> {
    match dim {
        2 => Shape::<2>::from_parameters(kind, &parameters).map(|_| ()),
        3 => Shape::<3>::from_parameters(kind, &parameters).map(|_| ()),
        _ => Err(Error::invalid("dim", "2 or 3", dim)),
    }
    .py()
}

/// `seed_keyframes(dim, time_scale)`: the seed's motion, ((times, values) of centre, scale, angle).
#[pyfunction]
fn seed_keyframes<'py>(py: Python<'py>, dim: usize, time_scale: f64) -> PyResult<Bound<'py, PyAny>> {
    if !(dim == 2 || dim == 3) {
        return Err(to_py_err(Error::invalid("dim", "2 or 3", dim)));
    }
    crate::error::check_positive("time_scale", time_scale).py()?;
    let parts = crate::presets::seed_keyframes(dim, time_scale);
    let mut out = vec![];
    for (k, (times, values)) in parts.into_iter().enumerate() {
        let rows = times.len();
        let values = PyArray1::from_vec(py, values);
        let values = if k == 2 { values.into_any() } else { values.reshape([rows, dim])?.into_any() };
        out.push((PyArray1::from_vec(py, times), values));
    }
    Ok(pyo3::types::PyTuple::new(py, out)?.into_any())
}

/// `lattice(n, dim, seed)`: the jittered lattice of the swarm preset, (n, dim).
#[pyfunction]
fn lattice<'py>(py: Python<'py>, n: usize, dim: usize, seed: u64) -> PyResult<Bound<'py, PyAny>> {
    if !(dim == 2 || dim == 3) {
        return Err(to_py_err(Error::invalid("dim", "2 or 3", dim)));
    }
    let flat = py.detach(|| crate::engine::pool::install(|| crate::presets::lattice(n, dim, seed))).py()?;
    Ok(PyArray1::from_vec(py, flat).reshape([n, dim])?.into_any())
}

/// `mission_scales(n, dim)`: (radius D, time scale c) of the swarm preset.
#[pyfunction]
fn mission_scales(n: usize, dim: usize) -> (f64, f64) {
    (crate::presets::mission_radius(n, dim), crate::presets::mission_time_scale(n, dim))
}

/// `cpu_paths()`: the CPU paths this CPU can run, slowest first ("scalar", "baseline", "avx2",
/// "avx512"); every one gives bitwise the same results.
#[pyfunction]
fn cpu_paths() -> Vec<&'static str> {
    crate::lanes::CpuPath::ALL.iter().filter(|p| p.available()).map(|p| p.name()).collect()
}

/// `cpu_path()`: the path the engine runs now.
#[pyfunction]
fn cpu_path() -> &'static str {
    crate::lanes::cpu_path().name()
}

/// `set_cpu_path(name)`: makes the engine run `name` (one of `cpu_paths()`), for comparisons and
/// benchmarks; ValueError naming `cpu_path` otherwise.
#[pyfunction]
fn set_cpu_path(name: &str) -> PyResult<()> {
    crate::lanes::set_cpu_path(crate::lanes::CpuPath::from_name(name).py()?).py()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    simulation::register(m)?;
    live::register(m)?;
    motion::register(m)?;
    obstacles::register(m)?;
    m.add("SimulationError", py.get_type::<SimulationError>())?;
    m.add("CollisionError", py.get_type::<CollisionError>())?;
    m.add("AGENT_PARAM_NAMES", AgentParams::NAMES.to_vec())?;
    m.add("FIXED_PARAM_NAMES", AgentParams::<2>::FIXED_NAMES.to_vec())?;
    m.add("FIELDS", crate::Fields::NAMES.to_vec())?;
    m.add("DIAGNOSTICS", crate::Recording::<2>::DIAGNOSTICS.to_vec())?;
    let layouts = PyDict::new(py);
    for (kind, params) in Shape::<2>::LAYOUTS {
        layouts.set_item(kind, params.to_vec())?;
    }
    m.add("SHAPE_LAYOUTS", layouts)?;
    m.add("SCENARIO_DEFAULTS", scenario_defaults(py)?)?;
    m.add("SEED_KNOTS", crate::presets::SEED_KNOTS.to_vec())?;
    m.add("SKIN_FRACTION", crate::neighbours::SKIN_FRACTION)?;
    m.add_function(wrap_pyfunction!(seed_keyframes, m)?)?;
    m.add_function(wrap_pyfunction!(check_values, m)?)?;
    m.add_function(wrap_pyfunction!(check_shape, m)?)?;
    m.add_function(wrap_pyfunction!(plant_parameters, m)?)?;
    m.add_function(wrap_pyfunction!(theta_slots, m)?)?;
    m.add_function(wrap_pyfunction!(lattice, m)?)?;
    m.add_function(wrap_pyfunction!(mission_scales, m)?)?;
    m.add_function(wrap_pyfunction!(cpu_paths, m)?)?;
    m.add_function(wrap_pyfunction!(cpu_path, m)?)?;
    m.add_function(wrap_pyfunction!(set_cpu_path, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
