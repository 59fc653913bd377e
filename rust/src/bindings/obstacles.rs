//! The obstacle geometry's queries (`rust/src/obstacles/`): an obstacle's checks and hull, the
//! distance from points to it, and the obstacle potential's terms at points. Conversion only.

use super::{values, OrPyErr, PyResult};
use crate::obstacles::{Obstacle, ObstacleField, ObstacleTerms};
use crate::Error;
use nalgebra::SVector;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// The dimension n of a (m, n) array of points: 2 or 3.
fn dimension(name: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<usize> {
    match array.shape() {
        [_, n @ (2 | 3)] => Ok(*n),
        got => Err(Error::invalid(name, "an array of shape (m, 2) or (m, 3)", format!("shape {got:?}"))).py(),
    }
}

/// Rows of a checked (m, D) array as points.
fn points<const D: usize>(name: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<SVector<f64, D>>> {
    let flat = values(name, array, &[None, Some(D)]).py()?;
    Ok(flat.chunks_exact(D).map(SVector::from_column_slice).collect())
}

/// One obstacle as Python passes it: (kind, fixed parameters, points).
pub(crate) type Spec<'py> = (String, Vec<f64>, PyReadonlyArrayDyn<'py, f64>);

pub(crate) fn obstacle<const D: usize>((kind, parameters, vertices): &Spec<'_>) -> PyResult<Obstacle<D>> {
    let vertices = if vertices.len() == 0 { vec![] } else { points::<D>(&format!("{kind} points"), vertices)? };
    Obstacle::from_parameters(kind, parameters, &vertices).py()
}

/// `obstacle_geometry(kind, parameters, points, dim)`: checks an obstacle and returns its vertices
/// (k, dim) and faces (lists of vertex indices) - a polygon's vertices counter-clockwise, a hull's
/// vertices and faces; none for the other kinds. ValueError naming the argument when it is bad.
#[pyfunction]
fn obstacle_geometry<'py>(
    py: Python<'py>,
    kind: String,
    parameters: Vec<f64>,
    points: PyReadonlyArrayDyn<'py, f64>,
    dim: usize,
) -> PyResult<(Bound<'py, PyAny>, Vec<Vec<u32>>)> {
    let spec = (kind, parameters, points);
    let (flat, faces) = match dim {
        2 => {
            let o = obstacle::<2>(&spec)?;
            (o.vertices().iter().flat_map(|v| v.iter().copied().collect::<Vec<_>>()).collect::<Vec<f64>>(), o.faces())
        }
        3 => {
            let o = obstacle::<3>(&spec)?;
            (o.vertices().iter().flat_map(|v| v.iter().copied().collect::<Vec<_>>()).collect::<Vec<f64>>(), o.faces())
        }
        _ => return Err(Error::invalid("dim", "2 or 3", dim)).py(),
    };
    let rows = flat.len() / dim;
    Ok((PyArray1::from_vec(py, flat).reshape([rows, dim])?.into_any(), faces))
}

/// `obstacle_distances(kind, parameters, points, at)`: d from each row of `at` (m, n) to the
/// obstacle, 0 inside.
#[pyfunction]
fn obstacle_distances<'py>(
    py: Python<'py>,
    kind: String,
    parameters: Vec<f64>,
    points: PyReadonlyArrayDyn<'py, f64>,
    at: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let spec = (kind, parameters, points);
    let distances = match dimension("points", &at)? {
        2 => {
            let (o, x) = (obstacle::<2>(&spec)?, self::points::<2>("points", &at)?);
            py.detach(|| x.iter().map(|x| o.distance(x)).collect::<Vec<f64>>())
        }
        _ => {
            let (o, x) = (obstacle::<3>(&spec)?, self::points::<3>("points", &at)?);
            py.detach(|| x.iter().map(|x| o.distance(x)).collect::<Vec<f64>>())
        }
    };
    Ok(PyArray1::from_vec(py, distances))
}

/// The terms at every point, or the first point at or inside a clearance (its index, the
/// violation).
fn field_terms<const D: usize>(
    obstacles: &[Spec<'_>],
    at: &PyReadonlyArrayDyn<'_, f64>,
    gain: f64,
    range: f64,
    clearance: f64,
) -> PyResult<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let list = obstacles.iter().map(obstacle::<D>).collect::<PyResult<Vec<_>>>()?;
    let field = ObstacleField::new(list, gain, range, clearance).py()?;
    let x = points::<D>("points", at)?;
    let (mut u, mut g, mut h) = (vec![], vec![], vec![]);
    for (i, x) in x.iter().enumerate() {
        let ObstacleTerms { potential, gradient, hessian, .. } = field.terms(x).map_err(|v| {
            let kind = field.obstacles()[v.obstacle].kind();
            super::CollisionError::new_err(format!(
                "point {i} is {:?} from obstacle {} ({kind}), at or inside clearance = {clearance:?}",
                v.distance, v.obstacle
            ))
        })?;
        u.push(potential);
        g.extend(gradient.iter());
        // Row-major: hessian is symmetric, so its column-major values are its rows too.
        h.extend(hessian.iter());
    }
    Ok((u, g, h))
}

/// `obstacle_terms(obstacles, points, k_o, obstacle_range, clearance)`: at each row x of `points`
/// (m, n), (sum_o U_O, sum_o dU_O/dx (m, n), sum_o d^2 U_O/dx^2 (m, n, n)) over `obstacles`, a
/// list of (kind, parameters, points). CollisionError naming the point and the obstacle for a
/// point at or inside the clearance.
#[pyfunction]
fn obstacle_terms<'py>(
    py: Python<'py>,
    obstacles: Vec<Spec<'py>>,
    points: PyReadonlyArrayDyn<'py, f64>,
    k_o: f64,
    obstacle_range: f64,
    clearance: f64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let n = dimension("points", &points)?;
    let m = points.shape()[0];
    let (u, g, h) = match n {
        2 => field_terms::<2>(&obstacles, &points, k_o, obstacle_range, clearance)?,
        _ => field_terms::<3>(&obstacles, &points, k_o, obstacle_range, clearance)?,
    };
    Ok((
        PyArray1::from_vec(py, u).into_any(),
        PyArray1::from_vec(py, g).reshape([m, n])?.into_any(),
        PyArray1::from_vec(py, h).reshape([m, n, n])?.into_any(),
    ))
}

pub(super) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let layouts = pyo3::types::PyDict::new(m.py());
    for (kind, params) in Obstacle::<2>::KINDS {
        layouts.set_item(kind, params.to_vec())?;
    }
    m.add("OBSTACLE_LAYOUTS", layouts)?;
    m.add_function(wrap_pyfunction!(obstacle_geometry, m)?)?;
    m.add_function(wrap_pyfunction!(obstacle_distances, m)?)?;
    m.add_function(wrap_pyfunction!(obstacle_terms, m)?)
}
