//! The closed-loop engine: a swarm's region, potentials and per-agent parameters, and the parallel
//! evaluation of the control law ([`law`]) for every agent. This is the only module that knows
//! about chunks, threads and lanes. Theory: docs/theory.md, sections 5-7 and 17 (lanes).
//!
//! For agent i, with T_i = A (x_i - x_o) and T_i' = A' (x_i - x_o) + A (x_i' - x_o'), the law reads
//! the region terms xi_i = dP_G/dT (T_i) and xi_i' = H_G T_i', and the pair sums over its listed
//! neighbours j, rho_i = sum_j g(|T_i - T_j|^2) (T_i - T_j) and rho_i' (their rate), then
//! computes tau_i and the closed-loop rate of its state ([`law::closed_loop`]).
//!
//! One room per job:
//! - `pool`: the process's thread pool (fork-safe), kept awake across the parallel passes of a run
//!   of steps;
//! - `params`: every agent's gains and plant, one named column each;
//! - `workspace`: T, T' by slot, the neighbour list, and the renumbering of slots into the
//!   list's cell order;
//! - `kernel`: the law's inputs for BLOCK agents in SIMD lanes, shared by the evaluation and the
//!   fused pass, and the dispatch of a chunk to the code compiled for the CPU path;
//! - `evaluate`: every agent's terms at one (t, state);
//! - `pass`: the RK4 step as four fused parallel passes;
//! - `outcome`: what a chunk of a parallel pass reports (extremes, first failure, drift).
//!
//! Determinism: every agent gathers over its own neighbours in the list's fixed order, agents are split
//! into fixed chunks, and a lane does exactly the scalar law's operations, so results are bitwise the
//! same for any number of threads and any CPU path.

mod evaluate;
mod kernel;
mod outcome;
mod params;
mod pass;
pub mod pool;
mod workspace;

pub use kernel::{Block, BLOCK};
pub use outcome::Extremes;
pub use params::{AgentParams, PerAgent};
pub use pass::Rk4Buffers;
pub use pool::run_on_busy_pool;
pub(crate) use pool::AGENT_CHUNK;
pub use workspace::Workspace;

use crate::error::{Error, Result};
use crate::law::{self, AgentTerms, Gains};
use crate::obstacles::ObstacleField;
use crate::plant::{Plant, PlantParams};
use crate::potentials::{CollisionPotential, RegionPotential};
use crate::region::Region;
use crate::state::AgentState;
use nalgebra::SVector;

/// The closed loop of N agents: region, potentials, the plant and every agent's gains and plant
/// parameters (theta in P slots).
#[derive(Debug, Clone)]
pub struct ClosedLoop<const D: usize, const P: usize = 2> {
    region: Region<D>,
    potential: RegionPotential,
    collision: CollisionPotential,
    plant: Plant<D>,
    params: AgentParams<P>,
    n: usize,
    /// theta_hat(0) of each agent, the anchor of the sigma-modification (empty while no agent uses it)
    theta_anchor: Vec<SVector<f64, P>>,
    /// the static obstacles and their potential U_O (None when there are none: the law is then the
    /// seed's, bit for bit)
    obstacles: Option<ObstacleField<D>>,
}

impl<const D: usize, const P: usize> ClosedLoop<D, P> {
    /// A closed loop of `params`'s agents (validated by [`AgentParams::new`]) with Appendix C's plant.
    pub fn new(
        region: Region<D>,
        potential: RegionPotential,
        collision: CollisionPotential,
        params: AgentParams<P>,
        n: usize,
    ) -> Result<Self> {
        Self::with_plant(region, potential, collision, Plant::SEED, params, n)
    }

    /// A closed loop of `params`'s agents (validated by [`AgentParams::for_plant`] for `plant`).
    pub fn with_plant(
        region: Region<D>,
        potential: RegionPotential,
        collision: CollisionPotential,
        plant: Plant<D>,
        params: AgentParams<P>,
        n: usize,
    ) -> Result<Self> {
        plant.check_slots::<P>()?;
        if params.theta_names() != plant.parameter_names() {
            return Err(Error::invalid(
                "plant parameters",
                format!("{:?}", plant.parameter_names()),
                format!("{:?}", params.theta_names()),
            ));
        }
        if let Some(name) = params.name_of_other_count(n) {
            return Err(Error::invalid(name, format!("{n} values, one per agent"), "another count"));
        }
        Ok(Self { region, potential, collision, plant, params, n, theta_anchor: vec![], obstacles: None })
    }

    /// This closed loop with the static obstacles of `field` and their potential U_O in the law
    /// (docs/theory.md, section "Static obstacles"); a field without obstacles leaves the law as it
    /// was.
    pub fn with_obstacles(self, field: ObstacleField<D>) -> Self {
        let obstacles = (!field.obstacles().is_empty()).then_some(field);
        Self { obstacles, ..self }
    }

    /// The obstacles and their potential, if there are any.
    pub fn obstacles(&self) -> Option<&ObstacleField<D>> {
        self.obstacles.as_ref()
    }

    /// A closed loop from one [`Gains`] and one [`PlantParams`] per agent.
    pub fn from_rows(
        region: Region<D>,
        potential: RegionPotential,
        collision: CollisionPotential,
        gains: &[Gains],
        plant: &[PlantParams<f64, P>],
    ) -> Result<Self> {
        Self::from_plant_rows(region, potential, collision, Plant::SEED, gains, plant)
    }

    /// A closed loop of `model`'s robots from one [`Gains`] and one [`PlantParams`] per agent.
    pub fn from_plant_rows(
        region: Region<D>,
        potential: RegionPotential,
        collision: CollisionPotential,
        model: Plant<D>,
        gains: &[Gains],
        plant: &[PlantParams<f64, P>],
    ) -> Result<Self> {
        let params = AgentParams::from_plant_rows(gains, plant, &model)?;
        Self::with_plant(region, potential, collision, model, params, gains.len())
    }

    /// Number of agents.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are no agents.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The region.
    pub fn region(&self) -> &Region<D> {
        &self.region
    }

    /// The region potential's form.
    pub fn potential(&self) -> RegionPotential {
        self.potential
    }

    /// The collision potential.
    pub fn collision(&self) -> &CollisionPotential {
        &self.collision
    }

    /// The per-agent parameters.
    pub fn params(&self) -> &AgentParams<P> {
        &self.params
    }

    /// The plant.
    pub fn plant(&self) -> &Plant<D> {
        &self.plant
    }

    /// Sets theta_hat(0) of every agent, the anchor of the sigma-modification; kept only when some
    /// agent has sigma_theta > 0.
    pub fn anchor_estimates(&mut self, initial: &[AgentState<D, P>]) -> Result<()> {
        let used = match self.params.column("sigma_theta") {
            Some(PerAgent::Uniform(s)) => *s != 0.0,
            _ => true,
        };
        self.theta_anchor.clear();
        if used {
            crate::error::reserve("theta_hat(0)", &mut self.theta_anchor, initial.len())?;
            self.theta_anchor.extend(initial.iter().map(|a| a.theta_hat));
        }
        Ok(())
    }

    /// theta_hat_i(0) (zero while no agent uses the sigma-modification).
    #[inline(always)]
    fn anchor(&self, i: usize) -> SVector<f64, P> {
        self.theta_anchor.get(i).copied().unwrap_or_else(SVector::zeros)
    }

    /// Agent i's part of the Lyapunov function (B5), see [`law::lyapunov_part`].
    pub fn lyapunov_part(&self, i: usize, agent: &AgentState<D, P>, terms: &AgentTerms<D, P>) -> f64 {
        let (gains, plant) = self.params.agent(i);
        law::lyapunov_part(&gains, &self.plant, &plant, agent, terms)
    }
}
