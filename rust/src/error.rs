//! The crate's one error type. Every fallible function returns [`Result`]; the Python bindings map
//! each variant to one Python exception type in a single place (`bindings::errors`).
//!
//! Theory: docs/theory.md, sections 5 and 11.

/// What can go wrong building or running a closed loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// An argument has the wrong shape, sign, range or value.
    #[error("{name}: expected {expected}, got {got}")]
    InvalidArgument {
        /// the argument, as the caller spells it
        name: String,
        /// what it must be
        expected: String,
        /// what it was
        got: String,
    },

    /// Two agents came to or inside the minimum distance in T-space, where the collision potential
    /// is singular.
    #[error(
        "collision at t = {time:?}: agents {first} and {second} are {distance:?} apart in T-space, \
         at or inside min_distance = {min_distance:?}; a smaller dt or gentler gains may help"
    )]
    Collision {
        /// the lower-numbered agent
        first: usize,
        /// the other agent
        second: usize,
        /// when
        time: f64,
        /// their T-distance |T_i - T_j|
        distance: f64,
        /// r
        min_distance: f64,
    },

    /// A robot came to or inside the clearance of an obstacle, where the obstacle potential is
    /// singular.
    #[error(
        "obstacle collision at t = {time:?}: robot {robot} is {distance:?} from obstacle {obstacle}, \
         at or inside clearance = {clearance:?}; a smaller dt, a larger obstacle_range or gentler gains may help"
    )]
    ObstacleCollision {
        /// the robot
        robot: usize,
        /// the obstacle's index in the scenario's list
        obstacle: usize,
        /// when
        time: f64,
        /// its distance d from the obstacle (0 inside)
        distance: f64,
        /// r_o
        clearance: f64,
    },

    /// A state or a term became NaN or infinite (a diverging run).
    #[error("non-finite {what} of agent {agent} at t = {time:?}; a smaller dt or gentler gains may help")]
    NonFinite {
        /// the quantity that overflowed
        what: &'static str,
        /// the lowest-numbered agent where it did
        agent: usize,
        /// when
        time: f64,
    },

    /// A buffer could not be reserved: nothing was changed.
    #[error("out of memory: {what} needs {bytes} bytes ({:.3} GB), more than can be allocated", *bytes as f64 / 1e9)]
    OutOfMemory {
        /// what the memory was for
        what: String,
        /// how much was asked for
        bytes: usize,
    },
}

/// `Result` with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An [`Error::InvalidArgument`] naming the argument, the expected form and what was given.
    pub fn invalid(name: impl Into<String>, expected: impl Into<String>, got: impl std::fmt::Display) -> Self {
        Error::InvalidArgument { name: name.into(), expected: expected.into(), got: got.to_string() }
    }
}

/// Reserves room for `additional` more elements of `v` without aborting: an allocation failure (or a
/// size beyond the address space) is an [`Error::OutOfMemory`] naming `what`.
pub fn reserve<T>(what: &str, v: &mut Vec<T>, additional: usize) -> Result<()> {
    let bytes = additional.saturating_mul(std::mem::size_of::<T>());
    v.try_reserve_exact(additional).map_err(|_| Error::OutOfMemory { what: what.to_string(), bytes })
}

/// [`reserve`] so that `v` holds `len` elements in all (`additional` is relative to `v.len()`, so a
/// buffer reused at the same size would otherwise double its capacity).
pub fn reserve_len<T>(what: &str, v: &mut Vec<T>, len: usize) -> Result<()> {
    reserve(what, v, len.saturating_sub(v.len()))
}

/// A vector of `n` copies of `value`, allocated fallibly (see [`reserve`]).
pub fn filled<T: Clone>(what: &str, n: usize, value: T) -> Result<Vec<T>> {
    let mut v = Vec::new();
    reserve(what, &mut v, n)?;
    v.resize(n, value);
    Ok(v)
}

/// The largest magnitude (and, for a positive number, the inverse of the smallest) an input may have:
/// the closed loop multiplies inputs by each other up to four times (A'' = 2 s'^2 / s^3, the outer
/// product of a gradient, a gain times a Hessian), and 1e100 keeps every such product finite.
pub const MAGNITUDE: f64 = 1e100;

/// Checks that `value` is finite, |value| <= [`MAGNITUDE`].
pub fn check_finite(name: &str, value: f64) -> Result<f64> {
    if value.abs() <= MAGNITUDE {
        Ok(value)
    } else {
        Err(Error::invalid(name, "a finite number (|x| <= 1e100)", number(value)))
    }
}

/// Checks that `value` is finite and > 0, in [1/[`MAGNITUDE`], [`MAGNITUDE`]].
pub fn check_positive(name: &str, value: f64) -> Result<f64> {
    if (1.0 / MAGNITUDE..=MAGNITUDE).contains(&value) {
        Ok(value)
    } else {
        Err(Error::invalid(name, "a finite number > 0 (between 1e-100 and 1e100)", number(value)))
    }
}

/// Checks that `value` is finite and >= 0, at most [`MAGNITUDE`].
pub fn check_non_negative(name: &str, value: f64) -> Result<f64> {
    if (0.0..=MAGNITUDE).contains(&value) {
        Ok(value)
    } else {
        Err(Error::invalid(name, "a finite number >= 0 (at most 1e100)", number(value)))
    }
}

/// A number as an error message shows it: short (1e308, not 309 digits), and exact (it round-trips).
pub fn number(value: f64) -> String {
    format!("{value:?}")
}
