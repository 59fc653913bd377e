//! The motion's bindings: the keyframe arguments of `_core.Core` (and the live controllers), and
//! `motion_frames` / `keyframes_sample`, which `regiontrack.Motion` and `regiontrack.Keyframes` evaluate
//! through (the same A(t), x_o(t) and rates the law uses).

use super::*;
use crate::motion::Interpolation;
use numpy::PyArrayMethods;

/// One keyframed signal as Python passes it: (times, values) or (times, values, interpolation).
pub(crate) struct KeyframeSpec<'py> {
    times: PyReadonlyArrayDyn<'py, f64>,
    values: PyReadonlyArrayDyn<'py, f64>,
    interpolation: Interpolation,
}

/// The keyframe arguments of a closed loop: centre, scale, and the angle or the rotation vectors.
pub(crate) struct MotionSpec<'py> {
    center: KeyframeSpec<'py>,
    scale: KeyframeSpec<'py>,
    angle: Option<KeyframeSpec<'py>>,
    rotation: Option<KeyframeSpec<'py>>,
}

/// `name`'s (times, values[, interpolation]) tuple.
pub(crate) fn keyframe_spec<'py>(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<KeyframeSpec<'py>> {
    let expected = || {
        PyTypeError::new_err(format!(
            "{name}: expected (times, values) or (times, values, interpolation) with float64 arrays, got {}",
            obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
        ))
    };
    let items: Vec<Bound<'py, PyAny>> = obj.extract().map_err(|_| expected())?;
    if !(items.len() == 2 || items.len() == 3) {
        return Err(expected());
    }
    let interpolation = match items.get(2) {
        None => Interpolation::Linear,
        Some(item) => {
            let text: String = item.extract().map_err(|_| expected())?;
            Interpolation::from_name(&format!("{name}.interpolation"), &text).py()?
        }
    };
    Ok(KeyframeSpec {
        times: items[0].extract().map_err(|_| expected())?,
        values: items[1].extract().map_err(|_| expected())?,
        interpolation,
    })
}

/// The [`MotionSpec`] of the keyword arguments center, scale, angle and rotation (angle or rotation
/// may be None, not both given).
pub(crate) fn motion_spec<'py>(
    center: &Bound<'py, PyAny>,
    scale: &Bound<'py, PyAny>,
    angle: Option<&Bound<'py, PyAny>>,
    rotation: Option<&Bound<'py, PyAny>>,
) -> PyResult<MotionSpec<'py>> {
    let optional = |name: &str, obj: Option<&Bound<'py, PyAny>>| match obj {
        Some(obj) if !obj.is_none() => keyframe_spec(name, obj).map(Some),
        _ => Ok(None),
    };
    let (angle, rotation) = (optional("angle", angle)?, optional("rotation", rotation)?);
    if angle.is_some() && rotation.is_some() {
        return Err(to_py_err(Error::invalid(
            "motion",
            "an angle (about z) or rotation vectors, not both",
            "both angle and rotation",
        )));
    }
    Ok(MotionSpec { center: keyframe_spec("center", center)?, scale: keyframe_spec("scale", scale)?, angle, rotation })
}

fn keyframes(name: &str, spec: &KeyframeSpec<'_>, width: usize) -> crate::Result<Keyframes> {
    let times = values(&format!("{name}.times"), &spec.times, &[None])?.into_owned();
    let shape: Vec<Option<usize>> =
        if width == 1 { vec![Some(times.len())] } else { vec![Some(times.len()), Some(width)] };
    let vals = values(&format!("{name}.values"), &spec.values, &shape)?.into_owned();
    Keyframes::with_interpolation(name, times, vals, width, spec.interpolation)
}

/// The [`Motion`] of a [`MotionSpec`] (no angle and no rotation: angle 0).
pub(crate) fn motion_of<const D: usize>(spec: &MotionSpec<'_>) -> crate::Result<Motion<D>> {
    let center = keyframes("motion.center", &spec.center, D)?;
    let scale = keyframes("motion.scale", &spec.scale, D)?;
    match (&spec.angle, &spec.rotation) {
        (_, Some(rotation)) => {
            if D != 3 {
                return Motion::<D>::with_rotation(center, scale, Keyframes::constant(&[0.0; 3]));
            }
            Motion::with_rotation(center, scale, keyframes("motion.rotation", rotation, 3)?)
        }
        (Some(angle), None) => Motion::new(center, scale, keyframes("motion.angle", angle, 1)?),
        (None, None) => Motion::new(center, scale, Keyframes::constant(&[0.0])),
    }
}

/// `motion_frames(dim, t, center, scale, angle=None, rotation=None)`: A(t), A'(t), A''(t) (K, dim, dim)
/// and x_o(t), x_o'(t), x_o''(t) (K, dim) at the times t (K,), as the law uses them, in a dict.
#[pyfunction]
#[pyo3(signature = (dim, t, center, scale, angle=None, rotation=None))]
fn motion_frames<'py>(
    py: Python<'py>,
    dim: usize,
    t: PyReadonlyArrayDyn<'py, f64>,
    center: &Bound<'py, PyAny>,
    scale: &Bound<'py, PyAny>,
    angle: Option<&Bound<'py, PyAny>>,
    rotation: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let spec = motion_spec(center, scale, angle, rotation)?;
    let times = values("t", &t, &[None]).py()?.into_owned();
    fn frames<const D: usize>(motion: &Motion<D>, times: &[f64]) -> [Vec<f64>; 6] {
        let mut out: [Vec<f64>; 6] = Default::default();
        for &t in times {
            let f = motion.frame(t);
            // Row-major matrices: nalgebra stores them by column.
            for (k, m) in [f.a, f.a_rate, f.a_accel].iter().enumerate() {
                out[k].extend((0..D * D).map(|e| m[(e / D, e % D)]));
            }
            for (k, v) in [f.center, f.center_rate, f.center_accel].iter().enumerate() {
                out[3 + k].extend(v.iter());
            }
        }
        out
    }
    let parts = match dim {
        2 => frames(&motion_of::<2>(&spec).py()?, &times),
        3 => frames(&motion_of::<3>(&spec).py()?, &times),
        _ => return Err(to_py_err(Error::invalid("dim", "2 or 3", dim))),
    };
    let d = PyDict::new(py);
    let k = times.len();
    for (name, flat) in ["A", "A_dot", "A_ddot", "center", "center_dot", "center_ddot"].iter().zip(parts) {
        let array = PyArray1::from_vec(py, flat);
        if name.starts_with('A') {
            d.set_item(*name, array.reshape([k, dim, dim])?)?;
        } else {
            d.set_item(*name, array.reshape([k, dim])?)?;
        }
    }
    Ok(d)
}

/// `keyframes_sample(keyframes, t)`: (value, rate, second derivative) of (times, values[,
/// interpolation]) keyframes at the times t (K,), each (K, m) for values (K', m), (K,) for (K',).
#[pyfunction]
fn keyframes_sample<'py>(
    py: Python<'py>,
    keyframes: &Bound<'py, PyAny>,
    t: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
    let spec = keyframe_spec("keyframes", keyframes)?;
    let shape = spec.values.shape().to_vec();
    let width = if shape.len() == 2 { shape[1] } else { 1 };
    let kf = self::keyframes("Keyframes", &spec, width).py()?;
    let times = values("t", &t, &[None]).py()?.into_owned();
    let mut out: [Vec<f64>; 3] = Default::default();
    let (mut value, mut rate, mut accel) = (vec![0.0; width], vec![0.0; width], vec![0.0; width]);
    for &t in &times {
        kf.sample_with_accel(t, &mut value, &mut rate, &mut accel);
        out[0].extend(&value);
        out[1].extend(&rate);
        out[2].extend(&accel);
    }
    let arrays = out
        .into_iter()
        .map(|flat| {
            let array = PyArray1::from_vec(py, flat);
            if shape.len() == 2 {
                Ok(array.reshape([times.len(), width])?.into_any())
            } else {
                Ok(array.into_any())
            }
        })
        .collect::<PyResult<Vec<_>>>()?;
    pyo3::types::PyTuple::new(py, arrays)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(motion_frames, m)?)?;
    m.add_function(wrap_pyfunction!(keyframes_sample, m)?)?;
    m.add("INTERPOLATIONS", Interpolation::NAMES.to_vec())?;
    Ok(())
}
