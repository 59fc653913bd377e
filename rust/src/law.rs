//! The robust adaptive region-tracking control law (3) of one agent, its adaptation laws and its part
//! of the Lyapunov function (B5). Pure per-agent maths: no threads, no neighbour search, no buffers.
//! The [`engine`](crate::engine) evaluates it for every agent of a swarm; the live controllers of
//! [`live`](crate::live) evaluate it for measured robots. Theory: docs/theory.md, sections 7-10.

use crate::lanes::{dot, Lanes, Real};
use crate::motion::Frame;
use crate::obstacles::ObstacleTerms;
use crate::plant::{Model, Plant, PlantParams};
use crate::potentials::{CollisionPotential, RegionPotential, RegionTerms};
use crate::shapes::Shape;
use crate::state::AgentState;
use nalgebra::SVector;

/// One agent's controller gains, including the optional robustness modifications (0 = the seed's law).
/// `R` = [`Lanes`]: W agents' gains, one per lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains<R = f64> {
    /// k_g, region potential gain
    pub k_g: R,
    /// k_s, sliding-variable feedback gain
    pub k_s: R,
    /// k_theta, parameter adaptation gain
    pub k_theta: R,
    /// k_beta, robust-bound adaptation gain
    pub k_beta: R,
    /// k_delta, decay rate of delta
    pub k_delta: R,
    /// alpha_i, weight of the region force in zeta
    pub alpha: R,
    /// sigma_theta, sigma-modification of the parameter law (0: off)
    pub sigma_theta: R,
    /// sigma_beta, sigma-modification of the robust-bound law (0: off)
    pub sigma_beta: R,
    /// delta_min, the floor delta decays to (0: the seed's decay to zero)
    pub delta_min: R,
}

/// `Gains { field: f(|g| g.field), ... }` for every field.
macro_rules! map_gains {
    ($f:expr) => {
        Gains {
            k_g: $f(|g: &Gains| g.k_g),
            k_s: $f(|g: &Gains| g.k_s),
            k_theta: $f(|g: &Gains| g.k_theta),
            k_beta: $f(|g: &Gains| g.k_beta),
            k_delta: $f(|g: &Gains| g.k_delta),
            alpha: $f(|g: &Gains| g.alpha),
            sigma_theta: $f(|g: &Gains| g.sigma_theta),
            sigma_beta: $f(|g: &Gains| g.sigma_beta),
            delta_min: $f(|g: &Gains| g.delta_min),
        }
    };
}

impl Gains {
    /// These gains in every lane of `R`.
    #[inline(always)]
    pub fn splat<R: Real>(&self) -> Gains<R> {
        map_gains!(|field: fn(&Gains) -> f64| R::splat(field(self)))
    }
}

impl<const W: usize> Gains<Lanes<W>> {
    /// Agent l's gains in lane l.
    #[inline(always)]
    pub fn gather(of: impl Fn(usize) -> Gains) -> Self {
        let g: [Gains; W] = std::array::from_fn(of);
        map_gains!(|field: fn(&Gains) -> f64| Lanes::from_fn(|l| field(&g[l])))
    }
}

impl Gains {
    /// The seed's gains (Appendix C) with no robustness modification.
    pub const SEED: Gains = Gains {
        k_g: 0.2,
        k_s: 1.0,
        k_theta: 0.1,
        k_beta: 0.1,
        k_delta: 0.5,
        alpha: 1.0,
        sigma_theta: 0.0,
        sigma_beta: 0.0,
        delta_min: 0.0,
    };
}

/// The sums over agent i's neighbours j within the sensing range: rho_i = sum_j F_ij, its rate
/// rho_i' = sum_j J_ij (T_i' - T_j'), sum_j U_Rij, and the nearest squared distance listed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairSums<const D: usize> {
    /// rho_i
    pub rho: SVector<f64, D>,
    /// rho_i'
    pub rho_rate: SVector<f64, D>,
    /// sum_j U_Rij (each pair appears for both agents)
    pub energy: f64,
    /// min_j |T_i - T_j|^2 over the neighbours given (infinite when none)
    pub nearest_squared: f64,
    /// the j of `nearest_squared` when neighbours are added with [`PairSums::add_indexed`]
    pub nearest_index: usize,
}

impl<const D: usize> PairSums<D> {
    /// No neighbour yet.
    pub fn empty() -> Self {
        Self {
            rho: SVector::zeros(),
            rho_rate: SVector::zeros(),
            energy: 0.0,
            nearest_squared: f64::INFINITY,
            nearest_index: usize::MAX,
        }
    }

    /// [`PairSums::add`] for neighbour number `j`, remembering which neighbour is nearest (the first
    /// of equals).
    #[inline(always)]
    pub fn add_indexed(
        &mut self,
        collision: &CollisionPotential,
        j: usize,
        offset: &SVector<f64, D>,
        relative_rate: &SVector<f64, D>,
    ) -> Result<(), f64> {
        let before = self.nearest_squared;
        let result = self.add(collision, offset, relative_rate);
        if self.nearest_squared < before {
            self.nearest_index = j;
        }
        result
    }

    /// Adds neighbour j at offset dT = T_i - T_j with relative rate dT' = T_i' - T_j':
    /// F_ij = g dT, J_ij dT' = g dT' + 2 g' (dT . dT') dT. Returns `Err(q)` when the pair is at or inside
    /// the minimum distance (q = |dT|^2 <= r^2), where U_R is singular.
    #[inline(always)]
    pub fn add(
        &mut self,
        collision: &CollisionPotential,
        offset: &SVector<f64, D>,
        relative_rate: &SVector<f64, D>,
    ) -> Result<(), f64> {
        let q = dot(offset, offset);
        self.nearest_squared = self.nearest_squared.min(q);
        if q >= collision.range_squared() {
            return Ok(());
        }
        if q <= collision.min_distance_squared() {
            return Err(q);
        }
        let (force, jacobian_rate, energy) = pair_contribution(collision, q, offset, relative_rate);
        self.rho += force;
        self.rho_rate += jacobian_rate;
        self.energy += energy;
        Ok(())
    }
}

/// One pair's contribution at dT = T_i - T_j, dT' = T_i' - T_j', q = |dT|^2 in (r^2, R^2):
/// (F_ij = g dT, J_ij dT' = g dT' + 2 g' (dT . dT') dT, U_Rij), lane by lane for `R` = `Lanes<W>`.
#[inline(always)]
pub fn pair_contribution<R: Real, const D: usize>(
    collision: &CollisionPotential,
    q: R,
    offset: &SVector<R, D>,
    relative_rate: &SVector<R, D>,
) -> (SVector<R, D>, SVector<R, D>, R) {
    let (force, jacobian_rate) = pair_force(collision.force_factors(q), offset, relative_rate);
    (force, jacobian_rate, collision.energy(q))
}

/// (F_ij = g dT, J_ij dT' = g dT' + 2 g' (dT . dT') dT) from the force factors (g, g')
/// ([`CollisionPotential::force_factors`]).
#[inline(always)]
pub fn pair_force<R: Real, const D: usize>(
    (g, g_prime): (R, R),
    offset: &SVector<R, D>,
    relative_rate: &SVector<R, D>,
) -> (SVector<R, D>, SVector<R, D>) {
    let jacobian_rate = relative_rate * g + offset * (R::splat(2.0) * g_prime * dot(offset, relative_rate));
    (offset * g, jacobian_rate)
}

/// The region potential of the intersection at T moving at T' (summed over every constraint of every
/// shape), with max_l f_l(T), how far outside the agent is (<= 0 inside).
/// Lane by lane for `R` = `Lanes<W>`.
#[inline(always)]
pub fn region_terms<R: Real, const D: usize>(
    shapes: &[Shape<D>],
    potential: RegionPotential,
    k_g: R,
    position: &SVector<R, D>,
    position_rate: &SVector<R, D>,
) -> (RegionTerms<D, R>, R) {
    let mut region = RegionTerms::zero();
    let mut violation = R::splat(f64::NEG_INFINITY);
    for shape in shapes {
        for c in shape.constraints(position).iter() {
            violation = violation.max(c.f);
            potential.accumulate(k_g, c, position_rate, &mut region);
        }
    }
    (region, violation)
}

/// Everything the law computes for one agent at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentTerms<const D: usize, const P: usize = 2> {
    /// zeta_i = alpha_i xi_i + rho_i
    pub zeta: SVector<f64, D>,
    /// xr_i' = x_o' - A^-1 w_i, the reference velocity
    pub reference_velocity: SVector<f64, D>,
    /// xr_i'' = x_o'' + A^-1 A' A^-1 w_i - A^-1 w_i', its exact time derivative
    pub reference_acceleration: SVector<f64, D>,
    /// s_i = x_i' - xr_i', the sliding variable
    pub sliding_variable: SVector<f64, D>,
    /// tau_i, the control input
    pub tau: SVector<f64, D>,
    /// (x', x'', theta_hat', beta_hat', delta') of the closed loop
    pub rate: AgentState<D, P>,
    /// P_G^i
    pub region_energy: f64,
    /// sum_j U_Rij over the agent's neighbours in range
    pub pair_energy: f64,
    /// min q = |T_i - T_j|^2 over listed neighbours (infinite when there are none)
    pub nearest_squared: f64,
    /// the neighbour j of `nearest_squared` (usize::MAX when there is none or it is not tracked)
    pub nearest_index: usize,
    /// max_l f_l(T_i): how far outside the region the agent is (<= 0 inside)
    pub violation: f64,
    /// g_O,i = sum_o dU_O/dx_i, the obstacle potential's gradient in the world frame (0 without
    /// obstacles)
    pub obstacle_gradient: SVector<f64, D>,
    /// sum_o U_O(x_i)
    pub obstacle_energy: f64,
    /// min_o d_o(x_i) and its o (infinite and usize::MAX without obstacles)
    pub nearest_obstacle: (f64, usize),
}

impl<const D: usize, const P: usize> AgentTerms<D, P> {
    /// Whether every constraint holds at T_i.
    pub fn inside(&self) -> bool {
        self.violation <= 0.0
    }

    /// Terms of no agent (a placeholder for buffers about to be filled).
    pub fn placeholder() -> Self {
        Self {
            zeta: SVector::zeros(),
            reference_velocity: SVector::zeros(),
            reference_acceleration: SVector::zeros(),
            sliding_variable: SVector::zeros(),
            tau: SVector::zeros(),
            rate: AgentState::zero(),
            region_energy: 0.0,
            pair_energy: 0.0,
            nearest_squared: f64::INFINITY,
            nearest_index: usize::MAX,
            violation: f64::INFINITY,
            obstacle_gradient: SVector::zeros(),
            obstacle_energy: 0.0,
            nearest_obstacle: (f64::INFINITY, usize::MAX),
        }
    }
}

/// What the law needs of one agent besides its state: its gains, plant, the region terms at T_i, the
/// pair sums, T_i' and the disturbance tau_d,i = d 1_n acting on it now.
#[derive(Debug, Clone, Copy)]
pub struct AgentInputs<'a, const D: usize, const P: usize = 2, M = &'a Plant<D>> {
    /// the agent's gains
    pub gains: &'a Gains,
    /// the plant's structure (Y, M(x), ...), which the controller knows: a [`Plant`], or
    /// a kind of plant for a kernel compiled for it ([`crate::plant::MassDamper`], ...)
    pub model: M,
    /// the agent's true plant (used only for the plant's acceleration, never by the controller)
    pub plant: &'a PlantParams<f64, P>,
    /// P_G, xi and xi' = H_G T' at T_i, and max_l f_l(T_i)
    pub region: &'a (RegionTerms<D>, f64),
    /// rho_i, rho_i' and the pair energy
    pub pairs: &'a PairSums<D>,
    /// T_i' = A' (x_i - x_o) + A (x_i' - x_o')
    pub position_rate: SVector<f64, D>,
    /// d in tau_d,i = d 1_n
    pub disturbance: f64,
    /// sum_o U_O at x_i with its gradient and Hessian (None without obstacles)
    pub obstacle: Option<&'a ObstacleTerms<D>>,
}

/// What the law needs of one agent (or of W agents, one per lane) besides its state and the frame.
#[derive(Debug, Clone, Copy)]
pub struct LawInputs<'a, R, const D: usize, const P: usize = 2, M = &'a Plant<D>> {
    /// the agents' gains
    pub gains: &'a Gains<R>,
    /// the plant's structure (Y, M(x), ...), which the controller knows (as in [`AgentInputs`])
    pub model: M,
    /// the true plant (used only for the plant's acceleration, never by the controller)
    pub plant: &'a PlantParams<R, P>,
    /// xi = dP_G/dT at T_i
    pub region_force: SVector<R, D>,
    /// xi' = H_G T' at T_i, with H_G = d xi/dT
    pub region_force_rate: SVector<R, D>,
    /// rho_i
    pub rho: SVector<R, D>,
    /// rho_i'
    pub rho_rate: SVector<R, D>,
    /// T_i'
    pub position_rate: SVector<R, D>,
    /// d in tau_d,i = d 1_n
    pub disturbance: R,
    /// theta_hat_i(0), the anchor of the sigma-modification (read only where sigma_theta != 0)
    pub theta_hat0: SVector<R, P>,
    /// the obstacle potential's world-frame terms at x_i (None without obstacles)
    pub obstacle: Option<ObstacleInputs<R, D>>,
}

/// What the law reads of the obstacle potential sum_o U_O at x_i: g_O = dU_O/dx_i and its rate
/// g_O' = H_O x_i', with H_O = d^2 U_O/dx_i^2 (docs/theory.md, section "Static obstacles").
#[derive(Debug, Clone, Copy)]
pub struct ObstacleInputs<R, const D: usize> {
    /// g_O
    pub gradient: SVector<R, D>,
    /// H_O x_i'
    pub gradient_rate: SVector<R, D>,
}

/// The law's outputs for one agent (or W agents, one per lane).
#[derive(Debug, Clone, Copy)]
pub struct LawOutputs<R, const D: usize, const P: usize = 2> {
    /// zeta_i
    pub zeta: SVector<R, D>,
    /// xr_i'
    pub reference_velocity: SVector<R, D>,
    /// xr_i''
    pub reference_acceleration: SVector<R, D>,
    /// s_i
    pub sliding_variable: SVector<R, D>,
    /// tau_i
    pub tau: SVector<R, D>,
    /// (x', x'', theta_hat', beta_hat', delta')
    pub rate: AgentState<D, P, R>,
}

/// The controller (3) and the adaptation laws, written once for one agent (`R = f64`) and for W agents
/// in SIMD lanes (`R = Lanes<W>`, bitwise the same per agent):
///
/// ```text
/// zeta = alpha xi + rho [+ A^-T g_O],    zeta' = alpha xi' + rho' [+ A^-T (H_O x' - A'^T A^-T g_O)]
/// w = A' dx + zeta,                      w' = A'' dx + A' dx' + zeta'
/// xr' = x_o' - A^-1 w,                   xr'' = x_o'' + A^-1 (A' A^-1 w - w')
/// s = x' - xr',                          v = -beta_hat^2 s / (beta_hat |s| + delta)
/// tau = -k_s s - A^T zeta + Y theta_hat + v,   Y = Y(x, x', xr', xr'') (the plant's, [`Plant`])
/// theta_hat' = -k_theta (Y^T s + sigma_theta (theta_hat - theta_hat(0)))
/// beta_hat'  = k_beta (|s| - sigma_beta beta_hat),   delta' = -k_delta (delta - delta_min)
/// ```
///
/// with dx = x - x_o and xi' = H_G T'. The bracketed obstacle terms (g_O = sum_o dU_O/dx, H_O its
/// Hessian, in the world frame) are there only when `inputs.obstacle` is: A^T zeta then gains g_O,
/// and d(A^-T)/dt = -A^-T A'^T A^-T. A term whose sigma is 0 is left out exactly (not added as 0),
/// and so is x_o'' unless the frame is `full` ([`Frame::full`]: x_o'' = 0 for piecewise-linear
/// centre keyframes).
#[inline(always)]
pub fn closed_loop<R: Real, const D: usize, const P: usize, M: Model<D>>(
    frame: &Frame<D, R>,
    agent: &AgentState<D, P, R>,
    inputs: &LawInputs<'_, R, D, P, M>,
) -> LawOutputs<R, D, P> {
    // One branch per call: a frame that turns about z takes the plane-block products (in 3-D, 5
    // products where the full ones take 9), a rotation vector's frame the full ones.
    if D == 3 && frame.full {
        closed_loop_with::<R, D, P, M, true>(frame, agent, inputs)
    } else {
        closed_loop_with::<R, D, P, M, false>(frame, agent, inputs)
    }
}

/// [`closed_loop`] with the full matrix products (`FULL`) or the plane-block ones.
#[inline(always)]
fn closed_loop_with<R: Real, const D: usize, const P: usize, M: Model<D>, const FULL: bool>(
    frame: &Frame<D, R>,
    agent: &AgentState<D, P, R>,
    inputs: &LawInputs<'_, R, D, P, M>,
) -> LawOutputs<R, D, P> {
    use crate::lanes::{dot, full_mat_t_vec, full_mat_vec, plane_block_mat_t_vec, plane_block_mat_vec};
    let mat_vec = |m: &nalgebra::SMatrix<R, D, D>, v: &SVector<R, D>| {
        if FULL {
            full_mat_vec(m, v)
        } else {
            plane_block_mat_vec(m, v)
        }
    };
    let mat_t_vec = |m: &nalgebra::SMatrix<R, D, D>, v: &SVector<R, D>| {
        if FULL {
            full_mat_t_vec(m, v)
        } else {
            plane_block_mat_t_vec(m, v)
        }
    };
    let gains = inputs.gains;
    let zeta = inputs.region_force * gains.alpha + inputs.rho;
    let zeta_rate = inputs.region_force_rate * gains.alpha + inputs.rho_rate;
    // The obstacle potential lives in the world frame: A^-T g_O in zeta puts g_O into A^T zeta.
    let (zeta, zeta_rate) = match &inputs.obstacle {
        None => (zeta, zeta_rate),
        Some(o) => {
            let pulled = mat_t_vec(&frame.a_inv, &o.gradient);
            let pulled_rate = mat_t_vec(&frame.a_inv, &(o.gradient_rate - mat_t_vec(&frame.a_rate, &pulled)));
            (zeta + pulled, zeta_rate + pulled_rate)
        }
    };

    let dx = agent.x - frame.center;
    let dx_rate = agent.v - frame.center_rate;
    let w = mat_vec(&frame.a_rate, &dx) + zeta;
    let w_rate = mat_vec(&frame.a_accel, &dx) + mat_vec(&frame.a_rate, &dx_rate) + zeta_rate;
    let a_inv_w = mat_vec(&frame.a_inv, &w);
    let reference_velocity = frame.center_rate - a_inv_w;
    let reference_acceleration = mat_vec(&frame.a_inv, &(mat_vec(&frame.a_rate, &a_inv_w) - w_rate));
    let reference_acceleration =
        if frame.full { frame.center_accel + reference_acceleration } else { reference_acceleration };
    let sliding_variable = agent.v - reference_velocity;

    // A zero denominator means beta_hat |s| = 0 and delta = 0: the robust term is then 0.
    let s_norm = dot(&sliding_variable, &sliding_variable).sqrt();
    let denominator = agent.beta_hat * s_norm + agent.delta;
    let robust_factor = -agent.beta_hat * agent.beta_hat / denominator;
    let robust = sliding_variable.map(|s| denominator.select_nonzero(s * robust_factor, R::zero()));
    let a_t_zeta = mat_t_vec(&frame.a, &zeta);
    let model = inputs.model;
    let regressor = model.regressor(&agent.x, &agent.v, &reference_velocity, &reference_acceleration);
    let tau = -sliding_variable * gains.k_s - a_t_zeta + model.product(&regressor, &agent.theta_hat) + robust;

    let theta_rate: SVector<R, P> = model.transpose_product(&regressor, &sliding_variable);
    let pulled = theta_rate + (agent.theta_hat - inputs.theta_hat0) * gains.sigma_theta;
    let theta_rate = theta_rate.zip_map(&pulled, |plain, pulled| gains.sigma_theta.select_nonzero(pulled, plain));
    let beta_rate = gains
        .sigma_beta
        .select_nonzero(gains.k_beta * (s_norm - gains.sigma_beta * agent.beta_hat), gains.k_beta * s_norm);
    let rate = AgentState {
        x: agent.v,
        v: model.acceleration(&inputs.plant.theta, &agent.x, &agent.v, &tau, inputs.disturbance),
        theta_hat: -theta_rate * gains.k_theta,
        beta_hat: beta_rate,
        delta: -gains.k_delta * (agent.delta - gains.delta_min),
    };
    LawOutputs { zeta, reference_velocity, reference_acceleration, sliding_variable, tau, rate }
}

/// [`closed_loop`] for one agent, with everything else the engine and the live controllers report.
/// `theta_hat0` is theta_hat(0), used only when sigma_theta > 0.
#[inline(always)]
pub fn agent_terms<const D: usize, const P: usize, M: Model<D>>(
    frame: &Frame<D>,
    agent: &AgentState<D, P>,
    theta_hat0: &SVector<f64, P>,
    inputs: &AgentInputs<'_, D, P, M>,
) -> AgentTerms<D, P> {
    let (region, violation) = inputs.region;
    let law_inputs = LawInputs {
        gains: inputs.gains,
        model: inputs.model,
        plant: inputs.plant,
        region_force: region.force,
        region_force_rate: region.force_rate,
        rho: inputs.pairs.rho,
        rho_rate: inputs.pairs.rho_rate,
        position_rate: inputs.position_rate,
        disturbance: inputs.disturbance,
        theta_hat0: *theta_hat0,
        obstacle: inputs.obstacle.map(|o| ObstacleInputs { gradient: o.gradient, gradient_rate: o.hessian * agent.v }),
    };
    let out = closed_loop(frame, agent, &law_inputs);
    AgentTerms {
        zeta: out.zeta,
        reference_velocity: out.reference_velocity,
        reference_acceleration: out.reference_acceleration,
        sliding_variable: out.sliding_variable,
        tau: out.tau,
        rate: out.rate,
        region_energy: region.energy,
        pair_energy: inputs.pairs.energy,
        nearest_squared: inputs.pairs.nearest_squared,
        nearest_index: inputs.pairs.nearest_index,
        violation: *violation,
        obstacle_gradient: inputs.obstacle.map_or_else(SVector::zeros, |o| o.gradient),
        obstacle_energy: inputs.obstacle.map_or(0.0, |o| o.potential),
        nearest_obstacle: inputs.obstacle.map_or((f64::INFINITY, usize::MAX), |o| (o.nearest, o.nearest_index)),
    }
}

/// |e|^2 of theta's slots, summed in the order nalgebra sums a vector of 3 n values (its dot product
/// of a length above 4 is unrolled, so its order depends on the length; the slots past P are 0 and add
/// nothing): V's bits are the same whatever P (>= p) stores theta, as the layouts of 3 n slots gave.
fn wide_norm_squared<const D: usize, const P: usize>(e: &SVector<f64, P>) -> f64 {
    if P > 9 {
        return e.norm_squared();
    }
    let mut wide = SVector::<f64, 9>::zeros();
    for k in 0..P {
        wide[k] = e[k];
    }
    match D {
        2 => wide.fixed_rows::<6>(0).norm_squared(),
        3 => wide.norm_squared(),
        _ => e.norm_squared(),
    }
}

/// Agent i's part of the Lyapunov function (B5):
/// 1/2 s^T M(x) s + |theta_hat - theta|^2/(2 k_theta) + alpha P_G + (beta_hat - beta)^2/(2 k_beta)
/// `+ (delta - delta_min)/k_delta + 1/2 sum_j U_Rij + sum_o U_O(x_i)`, with beta = a sqrt(n). A term
/// whose gain is 0 (adaptation switched off) is left out, and so is the obstacle term without
/// obstacles.
pub fn lyapunov_part<const D: usize, const P: usize>(
    gains: &Gains,
    model: &Plant<D>,
    plant: &PlantParams<f64, P>,
    agent: &AgentState<D, P>,
    terms: &AgentTerms<D, P>,
) -> f64 {
    let theta_error = agent.theta_hat - plant.theta;
    let beta = plant.disturbance_amplitude.abs() * (D as f64).sqrt();
    let over = |numerator: f64, gain: f64| if gain > 0.0 { numerator / gain } else { 0.0 };
    model.kinetic(&plant.theta, &agent.x, &terms.sliding_variable)
        + over(0.5 * wide_norm_squared::<D, P>(&theta_error), gains.k_theta)
        + gains.alpha * terms.region_energy
        + over(0.5 * (agent.beta_hat - beta).powi(2), gains.k_beta)
        + over(agent.delta - gains.delta_min, gains.k_delta)
        + 0.5 * terms.pair_energy
        + terms.obstacle_energy
}
