//! The sampled-data loop: the controller of [`crate::live`] as the simulator runs it. At each tick
//! k (every h = period_steps dt) it measures the state (x and v plus seeded Gaussian noise,
//! [`keyed_gaussian`]), evaluates the law there and sends tau_k, which the plant receives `latency`
//! periods later and holds (zero-order hold; zero before the first command arrives). Between the
//! ticks one classical RK4 step of the plant alone, x' = v, v' = (tau - eta v - d_i(t)) / M, advances
//! each robot per step of dt, and at the end of each period the estimates advance by the
//! controller's rule ([`advance_estimates`]) over h. Theory: docs/theory.md, section 13
//! (sampled-data).

use crate::engine::{ClosedLoop, Extremes, Workspace, AGENT_CHUNK};
use crate::error::{check_non_negative, filled, Error, Result};
use crate::live::{advance_estimates, EstimateRates, Estimates};
use crate::plant::{self, Plant, PlantParams};
use crate::state::AgentState;
use nalgebra::SVector;
use rayon::prelude::*;

/// splitmix64's output function: a 64-bit mix with full avalanche.
#[inline]
fn splitmix64(z: u64) -> u64 {
    let z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A standard normal number keyed by (seed, tick, agent, component): the same for any thread count
/// or order of evaluation. Box-Muller, z = sqrt(-2 ln u1) cos(2 pi u2), with u1 in (0, 1] and u2 in
/// [0, 1) from two splitmix64 hashes of the key.
pub fn keyed_gaussian(seed: u64, tick: u64, agent: u64, component: u64) -> f64 {
    let key = splitmix64(splitmix64(splitmix64(splitmix64(seed) ^ tick) ^ agent) ^ component);
    let unit = |bits: u64| (bits >> 11) as f64 / (1u64 << 53) as f64;
    let u1 = 1.0 - unit(key);
    let u2 = unit(splitmix64(key));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// One classical RK4 step of agent i's plant alone, x' = v, v' = M(x)^-1 (tau - C v - D v - g - d(t))
/// ([`Plant::acceleration`]) with tau held and d(t) = a sin(w (i+1) t) at each stage time, summed as
/// [`super::Rk4`] sums.
#[inline(always)]
fn plant_step<const D: usize, const P: usize>(
    model: &Plant<D>,
    p: &PlantParams<f64, P>,
    i: usize,
    (t, t_next): (f64, f64),
    (x, v): (&SVector<f64, D>, &SVector<f64, D>),
    tau: &SVector<f64, D>,
) -> (SVector<f64, D>, SVector<f64, D>) {
    let dt = t_next - t;
    let t_mid = t + 0.5 * dt;
    let acceleration = |t: f64, x: &SVector<f64, D>, v: &SVector<f64, D>| {
        model.acceleration(&p.theta, x, v, tau, plant::disturbance(p, plant::number(i), t))
    };
    let k1 = (*v, acceleration(t, x, v));
    let (x2, v2) = (x + k1.0 * (0.5 * dt), v + k1.1 * (0.5 * dt));
    let k2 = (v2, acceleration(t_mid, &x2, &v2));
    let (x3, v3) = (x + k2.0 * (0.5 * dt), v + k2.1 * (0.5 * dt));
    let k3 = (v3, acceleration(t_mid, &x3, &v3));
    let (x4, v4) = (x + k3.0 * dt, v + k3.1 * dt);
    let k4 = (v4, acceleration(t_next, &x4, &v4));
    let w = dt / 6.0;
    let sum_x = (k1.0 + k2.0 * 2.0) + k3.0 * 2.0;
    let sum_v = (k1.1 + k2.1 * 2.0) + k3.1 * 2.0;
    (x + (sum_x + k4.0) * w, v + (sum_v + k4.1) * w)
}

/// The sampled-data loop's stepper: the controller runs every `period_steps` simulation steps on a
/// measurement of the state (seeded Gaussian noise on x and v), its input is held (zero-order hold)
/// and reaches the plant `latency` periods later (zero input before the first command arrives),
/// and its estimates advance at the end of each period by [`advance_estimates`].
#[derive(Debug, Clone)]
pub struct SampledData<const D: usize, const P: usize = 2> {
    period_steps: usize,
    measurement_noise: f64,
    latency: usize,
    seed: u64,
    /// the state the controller sees at a tick
    measured: Vec<AgentState<D, P>>,
    /// tau and the estimates' rates computed at the last tick
    commands: Vec<(SVector<f64, D>, EstimateRates<P>)>,
    /// the estimates' rates in force for the current period
    rates: Vec<EstimateRates<P>>,
    /// the input held on the plant, and the one a tick is about to apply
    applied: Vec<SVector<f64, D>>,
    pending: Vec<SVector<f64, D>>,
    /// `latency` blocks of N: block k % latency holds the command of tick k until tick k + latency
    queue: Vec<SVector<f64, D>>,
    /// the state after a step, before it is committed
    next: Vec<AgentState<D, P>>,
    /// the step of the last tick
    last_tick: Option<usize>,
}

impl<const D: usize, const P: usize> SampledData<D, P> {
    /// A stepper for `n` agents; every buffer is reserved here (an OutOfMemory error otherwise).
    pub fn new(period_steps: usize, measurement_noise: f64, latency: usize, seed: u64, n: usize) -> Result<Self> {
        if period_steps == 0 {
            return Err(Error::invalid("control_period", "a whole multiple >= 1 of dt", "0 steps"));
        }
        check_non_negative("measurement_noise", measurement_noise)?;
        let queued = latency
            .checked_mul(n)
            .ok_or_else(|| Error::invalid("latency", "a number of periods whose commands fit in memory", latency))?;
        Ok(Self {
            period_steps,
            measurement_noise,
            latency,
            seed,
            measured: filled("the measured state", n, AgentState::zero())?,
            commands: filled("the commands", n, (SVector::zeros(), EstimateRates::default()))?,
            rates: filled("the estimates' rates", n, EstimateRates::default())?,
            applied: filled("the held input", n, SVector::zeros())?,
            pending: filled("the held input", n, SVector::zeros())?,
            queue: filled("the commands in flight (latency)", queued, SVector::zeros())?,
            next: filled("the next state", n, AgentState::zero())?,
            last_tick: None,
        })
    }

    /// Simulation steps per control period.
    pub fn period_steps(&self) -> usize {
        self.period_steps
    }

    /// Advances `state` by one simulation step of size dt from step index `step` (t = step dt).
    ///
    /// At a tick (step % period_steps == 0, tick k = step / period_steps) the controller measures
    /// the state (x and v plus noise of std `measurement_noise`, keyed by (seed, k, agent, component)
    /// with components 0..D of x then D..2D of v), computes tau and the estimates' rates with the law
    /// (`closed_loop.evaluate_into`) and queues tau; the input of tick k - latency (zero when k <
    /// latency) is then held. One RK4 step of the plant alone follows (true parameters, the
    /// disturbance at each stage time). At the end of a period ((step + 1) % period_steps == 0) the
    /// estimates in `state`, which are the controller's, advance by [`advance_estimates`] over
    /// h = period_steps dt. Steps must follow one another from a tick; a run started again from step
    /// 0 starts afresh (every command in flight is replaced before it is read). On error nothing
    /// changes.
    pub fn step(
        &mut self,
        closed_loop: &ClosedLoop<D, P>,
        ws: &mut Workspace<D>,
        step: usize,
        dt: f64,
        state: &mut Vec<AgentState<D, P>>,
    ) -> Result<Option<Extremes>> {
        let n = state.len();
        if n != self.applied.len() || n != closed_loop.len() {
            return Err(Error::invalid("state", format!("{} agents", self.applied.len()), n));
        }
        let period_start = step - step % self.period_steps;
        let tick = step == period_start;
        if !tick && self.last_tick != Some(period_start) {
            return Err(Error::invalid(
                "step",
                format!("a step of a period whose tick (step {period_start}) this stepper took"),
                step,
            ));
        }
        let (t, t_next) = (step as f64 * dt, (step + 1) as f64 * dt);
        let k = step / self.period_steps;
        let mut observed = None;
        if tick {
            self.measure(state, k as u64);
            observed = Some(closed_loop.evaluate_into(ws, t, &self.measured, &mut self.commands, |_, terms| {
                (terms.tau, EstimateRates::of(terms))
            })?);
            let (commands, queue, latency) = (&self.commands, &self.queue, self.latency);
            let block = if latency > 0 { (k % latency) * n } else { 0 };
            for (i, pending) in self.pending.iter_mut().enumerate() {
                *pending = match latency {
                    0 => commands[i].0,
                    l if k >= l => queue[block + i],
                    _ => SVector::zeros(),
                };
            }
        }
        let held = if tick { &self.pending } else { &self.applied };
        let period_end = (step + 1).is_multiple_of(self.period_steps);
        let h = self.period_steps as f64 * dt;
        let tick_rates: Option<&[(SVector<f64, D>, EstimateRates<P>)]> = if tick { Some(&self.commands) } else { None };
        let held_rates = &self.rates;
        (self.next.par_chunks_mut(AGENT_CHUNK), state.par_chunks(AGENT_CHUNK), held.par_chunks(AGENT_CHUNK))
            .into_par_iter()
            .enumerate()
            .for_each(|(c, (next, now, tau))| {
                for m in 0..next.len() {
                    let i = c * AGENT_CHUNK + m;
                    let (gains, plant_params) = closed_loop.params().agent(i);
                    let (x, v) =
                        plant_step(closed_loop.plant(), &plant_params, i, (t, t_next), (&now[m].x, &now[m].v), &tau[m]);
                    let mut estimates = Estimates::of(&now[m]);
                    if period_end {
                        let rates = tick_rates.map_or(&held_rates[i], |r| &r[i].1);
                        estimates = advance_estimates(&gains, &estimates, rates, h);
                    }
                    next[m] = AgentState {
                        x,
                        v,
                        theta_hat: estimates.theta_hat,
                        beta_hat: estimates.beta_hat,
                        delta: estimates.delta,
                    };
                }
            });
        if let Some(i) = self.next.iter().position(|a| !a.is_finite()) {
            return Err(Error::NonFinite { what: "state", agent: i, time: t_next });
        }
        if tick {
            if self.latency > 0 {
                let block = (k % self.latency) * n;
                for (slot, command) in self.queue[block..block + n].iter_mut().zip(&self.commands) {
                    *slot = command.0;
                }
            }
            std::mem::swap(&mut self.applied, &mut self.pending);
            for (rates, command) in self.rates.iter_mut().zip(&self.commands) {
                *rates = command.1;
            }
            self.last_tick = Some(step);
            // The input the plant gets is the held one (late by the latency): its peak is the run's.
            if let Some(extremes) = observed.as_mut() {
                extremes.peak_tau = (f64::NEG_INFINITY, usize::MAX);
                for (i, tau) in self.applied.iter().enumerate() {
                    if tau.norm() > extremes.peak_tau.0 {
                        extremes.peak_tau = (tau.norm(), i);
                    }
                }
            }
        }
        std::mem::swap(state, &mut self.next);
        Ok(observed)
    }

    /// The inputs tau_i held on the plant during the last step (for the run's peak |tau| and the
    /// recording).
    pub fn applied(&self) -> &[SVector<f64, D>] {
        &self.applied
    }

    /// What a checkpoint keeps of the loop between two steps: the step of the last tick, the input
    /// held on the plant, the estimates' rates in force for the period and the commands in flight
    /// (the latency queue). The measurement noise is keyed by (seed, tick, agent, component), so no
    /// generator state exists beyond the seed.
    #[allow(clippy::type_complexity)]
    pub fn held(&self) -> (Option<usize>, &[SVector<f64, D>], &[EstimateRates<P>], &[SVector<f64, D>]) {
        (self.last_tick, &self.applied, &self.rates, &self.queue)
    }

    /// Puts back what [`SampledData::held`] gave (of a loop with this one's parameters and agents):
    /// the next step is bitwise the one the saved loop would have taken. A refused call changes
    /// nothing.
    pub fn restore_held(
        &mut self,
        last_tick: Option<usize>,
        applied: Vec<SVector<f64, D>>,
        rates: Vec<EstimateRates<P>>,
        queue: Vec<SVector<f64, D>>,
    ) -> Result<()> {
        let n = self.applied.len();
        if applied.len() != n || rates.len() != n || queue.len() != self.queue.len() {
            return Err(Error::invalid(
                "the sampled loop's state",
                format!("{n} held inputs and rates and {} queued commands", self.queue.len()),
                format!("{}, {} and {}", applied.len(), rates.len(), queue.len()),
            ));
        }
        if let Some(tick) = last_tick.filter(|t| !t.is_multiple_of(self.period_steps)) {
            return Err(Error::invalid("the sampled loop's last tick", "a multiple of the control period", tick));
        }
        let finite = applied.iter().chain(&queue).all(|v| v.iter().all(|x| x.is_finite()))
            && rates.iter().all(|r| r.theta_hat.iter().all(|x| x.is_finite()) && r.beta_hat.is_finite());
        if !finite {
            return Err(Error::invalid("the sampled loop's state", "finite inputs and rates", "a non-finite value"));
        }
        (self.last_tick, self.applied, self.rates, self.queue) = (last_tick, applied, rates, queue);
        Ok(())
    }

    /// The state the controller sees at tick k: x and v plus keyed noise, the estimates as they are.
    fn measure(&mut self, state: &[AgentState<D, P>], k: u64) {
        let (std, seed) = (self.measurement_noise, self.seed);
        (self.measured.par_chunks_mut(AGENT_CHUNK), state.par_chunks(AGENT_CHUNK))
            .into_par_iter()
            .enumerate()
            .for_each(|(c, (measured, now))| {
                for m in 0..measured.len() {
                    let mut seen = now[m];
                    if std > 0.0 {
                        let i = (c * AGENT_CHUNK + m) as u64;
                        for d in 0..D {
                            seen.x[d] += std * keyed_gaussian(seed, k, i, d as u64);
                            seen.v[d] += std * keyed_gaussian(seed, k, i, (D + d) as u64);
                        }
                    }
                    measured[m] = seen;
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrator::Rk4;
    use crate::law::AgentTerms;
    use crate::live::tests::{flat, swarm};
    use crate::live::SwarmController;
    use nalgebra::Vector2;

    /// The sampled-data loop written out by hand: tick k measures (with the same keyed noise),
    /// evaluates the law, sends tau_k, which acts from tick k + latency; textbook RK4 of the plant;
    /// Euler and exact decay of the estimates at the end of each period.
    fn hand_written_loop(
        closed_loop: &ClosedLoop<2>,
        initial: &[AgentState<2>],
        (dt, steps, period, latency, noise, seed): (f64, usize, usize, usize, f64, u64),
    ) -> (Vec<AgentState<2>>, Vec<SVector<f64, 2>>) {
        let n = initial.len();
        let mut state = initial.to_vec();
        let mut ws = Workspace::new(0.3);
        let mut sent: Vec<Vec<SVector<f64, 2>>> = vec![];
        let (mut held, mut rates) = (vec![SVector::zeros(); n], vec![(Vector2::zeros(), 0.0); n]);
        for step in 0..steps {
            let t = step as f64 * dt;
            if step % period == 0 {
                let k = (step / period) as u64;
                let mut measured = state.clone();
                for (i, m) in measured.iter_mut().enumerate() {
                    for d in 0..2 {
                        m.x[d] += noise * keyed_gaussian(seed, k, i as u64, d as u64);
                        m.v[d] += noise * keyed_gaussian(seed, k, i as u64, 2 + d as u64);
                    }
                }
                let mut terms = vec![AgentTerms::placeholder(); n];
                closed_loop.evaluate_into(&mut ws, t, &measured, &mut terms, |_, t| *t).unwrap();
                sent.push(terms.iter().map(|t| t.tau).collect());
                rates = terms.iter().map(|t| (t.rate.theta_hat, t.rate.beta_hat)).collect();
                let k = k as usize;
                held = if k >= latency { sent[k - latency].clone() } else { vec![SVector::zeros(); n] };
            }
            for (i, a) in state.iter_mut().enumerate() {
                let (gains, p) = closed_loop.params().agent(i);
                let f = |t: f64, v: SVector<f64, 2>| {
                    let d = p.disturbance_amplitude * (p.disturbance_frequency * (i + 1) as f64 * t).sin();
                    (held[i] - v * p.damping() - SVector::repeat(d)) / p.mass()
                };
                let (v1, a1) = (a.v, f(t, a.v));
                let v2 = a.v + a1 * (dt / 2.0);
                let a2 = f(t + dt / 2.0, v2);
                let v3 = a.v + a2 * (dt / 2.0);
                let a3 = f(t + dt / 2.0, v3);
                let v4 = a.v + a3 * dt;
                let a4 = f(t + dt, v4);
                a.x += (v1 + v2 * 2.0 + v3 * 2.0 + v4) * (dt / 6.0);
                a.v += (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (dt / 6.0);
                if (step + 1) % period == 0 {
                    let h = period as f64 * dt;
                    a.theta_hat += rates[i].0 * h;
                    a.beta_hat += rates[i].1 * h;
                    a.delta = gains.delta_min + (a.delta - gains.delta_min) * (-gains.k_delta * h).exp();
                }
            }
        }
        (state, held)
    }

    fn run_sampled(
        closed_loop: &ClosedLoop<2>,
        initial: &[AgentState<2>],
        (dt, steps, period, latency, noise, seed): (f64, usize, usize, usize, f64, u64),
    ) -> (Vec<AgentState<2>>, Vec<SVector<f64, 2>>) {
        let mut sampled = SampledData::<2>::new(period, noise, latency, seed, initial.len()).unwrap();
        let mut ws = Workspace::new(0.3);
        let mut state = initial.to_vec();
        for step in 0..steps {
            sampled.step(closed_loop, &mut ws, step, dt, &mut state).unwrap();
        }
        (state, sampled.applied().to_vec())
    }

    fn max_difference(a: &[AgentState<2>], b: &[AgentState<2>]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(a, b)| {
                let parts = [
                    (a.x - b.x).amax(),
                    (a.v - b.v).amax(),
                    (a.theta_hat - b.theta_hat).amax(),
                    (a.beta_hat - b.beta_hat).abs(),
                    (a.delta - b.delta).abs(),
                ];
                parts.into_iter().fold(0.0, f64::max)
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn the_sampled_loop_is_the_hand_written_loop() {
        let (closed_loop, initial) = swarm();
        for case in [(0.01, 300, 1, 0, 0.0, 0), (0.01, 301, 3, 2, 0.01, 11), (0.005, 200, 4, 1, 0.02, 5)] {
            let (sampled, applied) = run_sampled(&closed_loop, &initial, case);
            let (by_hand, held) = hand_written_loop(&closed_loop, &initial, case);
            let difference = max_difference(&sampled, &by_hand);
            assert!(difference < 1e-12, "{case:?}: {difference:e}");
            let input_difference = applied.iter().zip(&held).map(|(a, b)| (a - b).amax()).fold(0.0, f64::max);
            assert!(input_difference < 1e-12, "{case:?}: {input_difference:e}");
            assert!(max_difference(&sampled, &initial) > 1e-2, "the swarm moved");
        }
    }

    #[test]
    fn the_swarm_controller_driving_the_plant_is_the_simulators_sampled_loop_to_1e_12_over_5_s() {
        // The lattice shrunk to spacing 0.85: four neighbours in range, so the two orders of the pair
        // sum (the engine's by index, the controller's canonical one) round differently.
        let (closed_loop, mut initial) = swarm();
        let center = initial.iter().map(|a| a.x).sum::<SVector<f64, 2>>() / initial.len() as f64;
        for a in initial.iter_mut() {
            a.x = center + (a.x - center) * 0.85;
        }
        let (h, ticks) = (0.01, 500);
        let (sampled, _) = run_sampled(&closed_loop, &initial, (h, ticks, 1, 0, 0.0, 0));
        let mut ctrl = SwarmController::new(closed_loop.clone(), &initial).unwrap();
        let mut state = initial.clone();
        for k in 0..ticks {
            let (x, v) = (flat(state.iter().map(|a| a.x)), flat(state.iter().map(|a| a.v)));
            let tau = ctrl.command(k as f64 * h, &x, &v).unwrap().to_vec();
            ctrl.update(h).unwrap();
            for (i, a) in state.iter_mut().enumerate() {
                let (_, p) = closed_loop.params().agent(i);
                (a.x, a.v) =
                    plant_step(closed_loop.plant(), &p, i, (k as f64 * h, (k + 1) as f64 * h), (&a.x, &a.v), &tau[i]);
                let e = ctrl.estimates()[i];
                (a.theta_hat, a.beta_hat, a.delta) = (e.theta_hat, e.beta_hat, e.delta);
            }
        }
        let difference = max_difference(&sampled, &state);
        assert!(difference < 1e-12, "{difference:e}");
        assert!(max_difference(&sampled, &initial) > 0.1, "the swarm moved");
    }

    #[test]
    fn the_sampled_loop_approaches_the_continuous_loop_at_first_order_in_the_period() {
        let (closed_loop, initial) = swarm();
        let (dt, steps) = (1e-3, 2000);
        let mut continuous = initial.clone();
        let (mut rk4, mut ws) = (Rk4::new(), Workspace::new(0.3));
        for step in 0..steps {
            rk4.step(&closed_loop, &mut ws, step as f64 * dt, (step + 1) as f64 * dt, &mut continuous).unwrap();
        }
        let errors: Vec<f64> = [5, 10, 20]
            .iter()
            .map(|&period| {
                max_difference(&run_sampled(&closed_loop, &initial, (dt, steps, period, 0, 0.0, 0)).0, &continuous)
            })
            .collect();
        for pair in errors.windows(2) {
            let order = (pair[1] / pair[0]).log2();
            assert!((0.8..1.2).contains(&order), "errors {errors:?}: order {order}");
        }
    }

    #[test]
    fn latency_holds_zero_input_until_the_first_command_arrives_then_each_command_latency_periods_late() {
        let (closed_loop, initial) = swarm();
        let (period, latency, dt) = (2, 3, 0.01);
        let mut sampled = SampledData::<2>::new(period, 0.0, latency, 0, initial.len()).unwrap();
        let (mut ws, mut ws_law) = (Workspace::new(0.3), Workspace::new(0.3));
        let mut state = initial.clone();
        let mut commands: Vec<Vec<SVector<f64, 2>>> = vec![];
        for step in 0..30 {
            let tick = step / period;
            if step % period == 0 {
                let mut tau = vec![SVector::zeros(); initial.len()];
                closed_loop.evaluate_into(&mut ws_law, step as f64 * dt, &state, &mut tau, |_, t| t.tau).unwrap();
                commands.push(tau);
            }
            sampled.step(&closed_loop, &mut ws, step, dt, &mut state).unwrap();
            if tick < latency {
                assert!(sampled.applied().iter().all(|t| *t == SVector::<f64, 2>::zeros()), "step {step}");
            } else {
                assert_eq!(sampled.applied(), &commands[tick - latency][..], "step {step}");
            }
        }
    }

    #[test]
    fn a_run_started_again_from_step_0_starts_afresh() {
        let (closed_loop, initial) = swarm();
        let mut sampled = SampledData::<2>::new(3, 0.01, 2, 5, initial.len()).unwrap();
        let mut ws = Workspace::new(0.3);
        let mut run = |sampled: &mut SampledData<2>, steps: usize| {
            let mut state = initial.clone();
            for step in 0..steps {
                sampled.step(&closed_loop, &mut ws, step, 0.01, &mut state).unwrap();
            }
            state
        };
        let first = run(&mut sampled, 50);
        assert_ne!(run(&mut sampled, 49), first);
        assert_eq!(run(&mut sampled, 50), first, "the commands in flight of the last run are not used");
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let (closed_loop, initial) = swarm();
        let case = (0.01, 120, 3, 1, 0.01, 99);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| run_sampled(&closed_loop, &initial, case))
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn the_keyed_noise_is_standard_normal_and_depends_on_every_part_of_its_key() {
        let draws: Vec<f64> = (0..200_000u64).map(|k| keyed_gaussian(1, k / 1000, k % 1000, k % 4)).collect();
        let n = draws.len() as f64;
        let mean = draws.iter().sum::<f64>() / n;
        let variance = draws.iter().map(|z| (z - mean).powi(2)).sum::<f64>() / n;
        let within_one = draws.iter().filter(|z| z.abs() < 1.0).count() as f64 / n;
        // Standard errors: 1/sqrt(n) = 0.0022 for the mean, sqrt(2/n) = 0.0032 for the variance.
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((variance - 1.0).abs() < 0.015, "{variance}");
        assert!((within_one - 0.682_689).abs() < 0.005, "{within_one}");
        let base = keyed_gaussian(1, 2, 3, 0);
        for other in [
            keyed_gaussian(2, 2, 3, 0),
            keyed_gaussian(1, 3, 3, 0),
            keyed_gaussian(1, 2, 4, 0),
            keyed_gaussian(1, 2, 3, 1),
        ] {
            assert_ne!(base, other);
        }
    }

    #[test]
    fn bad_arguments_are_refused_and_a_step_must_follow_its_tick() {
        assert!(matches!(SampledData::<2>::new(0, 0.0, 0, 0, 4), Err(Error::InvalidArgument { .. })));
        assert!(matches!(SampledData::<2>::new(1, -0.1, 0, 0, 4), Err(Error::InvalidArgument { .. })));
        assert!(matches!(SampledData::<2>::new(1, f64::NAN, 0, 0, 4), Err(Error::InvalidArgument { .. })));
        assert!(SampledData::<2>::new(1, 0.0, usize::MAX, 0, 4).is_err());
        let (closed_loop, initial) = swarm();
        let mut sampled = SampledData::<2>::new(4, 0.0, 0, 0, initial.len()).unwrap();
        let mut ws = Workspace::new(0.3);
        let mut state = initial.clone();
        assert!(sampled.step(&closed_loop, &mut ws, 1, 0.01, &mut state).is_err(), "no tick taken yet");
        assert_eq!(state, initial);
        sampled.step(&closed_loop, &mut ws, 0, 0.01, &mut state).unwrap();
        assert!(sampled.step(&closed_loop, &mut ws, 5, 0.01, &mut state).is_err(), "step 4 was a tick");
        assert!(sampled.step(&closed_loop, &mut ws, 1, 0.01, &mut state[..3].to_vec()).is_err());
    }
}
