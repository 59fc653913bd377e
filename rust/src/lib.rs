//! regiontrack: robust adaptive time-varying region tracking control of multi-robot systems.
//!
//! The closed loop of docs/theory.md, one module per concept: the region's [`motion`] and [`shapes`]
//! ([`region`]), the [`potentials`], the [`neighbours`] search, the [`plant`], the control [`law`] of
//! one agent (written over the scalar of [`lanes`]: one agent, or eight in SIMD lanes) and the
//! parallel [`engine`] that evaluates it for a swarm, the [`integrator`]s that advance every agent's
//! [`state`] (RK4, Dormand-Prince 5(4), the sampled-data loop of the [`live`] controllers' rule),
//! and the [`simulation`] with its [`recording`]; one [`error`] type throughout, and the seed's
//! experiments in [`presets`]. Maths modules know nothing of Python; the bindings (feature `python`)
//! only convert.

#![warn(missing_docs)]
// `!(x <= bound)` is deliberate throughout: it sends a NaN to the error branch.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod engine;
pub mod error;
pub mod integrator;
pub mod lanes;
pub mod law;
pub mod live;
pub mod memory;
pub mod motion;
pub mod neighbours;
pub mod obstacles;
pub mod plant;
pub mod potentials;
pub mod presets;
pub mod recording;
pub mod region;
pub mod shapes;
pub mod simulation;
pub mod sine;
pub mod state;

#[cfg(feature = "python")]
mod bindings;

#[cfg(test)]
mod closed_loop_tests;

#[cfg(test)]
mod input_checks_tests;

pub use engine::{AgentParams, ClosedLoop, PerAgent};
pub use error::{Error, Result};
pub use integrator::{Method, RunExtremes};
pub use law::{AgentTerms, Gains};
pub use motion::{Frame, Keyframes, Motion};
pub use plant::{Plant, PlantParams};
pub use potentials::{CollisionPotential, RegionPotential};
pub use recording::{Fields, Recording};
pub use region::Region;
pub use shapes::Shape;
pub use simulation::{Plan, Simulation};
pub use state::AgentState;
