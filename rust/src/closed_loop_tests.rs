//! Properties of the assembled closed loop: the exact derivatives the controller relies on, and
//! results independent of the thread count.

use crate::*;
use nalgebra::{SVector, Vector2};

fn seed_motion<const D: usize>() -> Motion<D> {
    let mut center = vec![0.0; 2 * D];
    center[0] = -4.0;
    center[D] = 96.0;
    let mut scale = vec![1.0; 2 * D];
    scale[D] = 2.0;
    scale[D + 1] = 0.5;
    Motion::new(
        Keyframes::new("c", vec![0.0, 100.0], center, D).unwrap(),
        Keyframes::new("s", vec![0.0, 15.0], scale, D).unwrap(),
        Keyframes::new("a", vec![15.0, 30.0], vec![0.0, std::f64::consts::FRAC_PI_2], 1).unwrap(),
    )
    .unwrap()
}

/// A dense little swarm around x_o(0) with heterogeneous gains, so every term is active.
fn swarm<const D: usize>(potential: RegionPotential, side: usize, spacing: f64) -> (ClosedLoop<D>, Vec<AgentState<D>>) {
    swarm_with(potential, side, spacing, |_, _, _, _| ())
}

/// [`swarm`] after `tweak` has changed its gains, plant, shapes or k_p.
fn swarm_with<const D: usize>(
    potential: RegionPotential,
    side: usize,
    spacing: f64,
    tweak: impl Fn(&mut Vec<Gains>, &mut Vec<PlantParams>, &mut Vec<Shape<D>>, &mut f64),
) -> (ClosedLoop<D>, Vec<AgentState<D>>) {
    let n = side.pow(D as u32);
    let mut states = Vec::with_capacity(n);
    for k in 0..n {
        let mut x = SVector::<f64, D>::zeros();
        let mut rest = k;
        for c in 0..D {
            // Irregular offsets: no pair may sit exactly at the sensing range, where J_ij jumps.
            x[c] = spacing * (rest % side) as f64 + 0.0371 * ((k * 7 + c) % 5) as f64;
            rest /= side;
        }
        x[0] -= 4.0 + 0.5 * spacing * side as f64;
        let v = SVector::<f64, D>::from_fn(|c, _| 0.2 * (((k + c) % 3) as f64 - 1.0));
        states.push(AgentState {
            x,
            v,
            theta_hat: Vector2::new(0.5 + 0.01 * k as f64, 0.1),
            beta_hat: 0.2,
            delta: 5.0,
        });
    }
    let mut gains: Vec<Gains> = (0..n)
        .map(|k| Gains {
            k_g: 0.2 + 0.01 * k as f64,
            k_s: 1.0,
            k_theta: 0.1,
            k_beta: 0.1,
            k_delta: 0.5,
            alpha: 1.0 + 0.02 * k as f64,
            ..Gains::SEED
        })
        .collect();
    let mut plant: Vec<PlantParams> =
        (0..n).map(|k| PlantParams::mass_damper(1.0 + 0.05 * k as f64, 0.5, 0.1, 1.0)).collect();
    let mut shapes = vec![Shape::ring(0.5, 1.5, SVector::zeros()).unwrap()];
    let mut k_p = 0.5;
    tweak(&mut gains, &mut plant, &mut shapes, &mut k_p);
    let region = Region::new(shapes, seed_motion::<D>()).unwrap();
    let closed_loop =
        ClosedLoop::from_rows(region, potential, CollisionPotential::new(k_p, 1.0, 0.4).unwrap(), &gains, &plant)
            .unwrap();
    (closed_loop, states)
}

fn terms<const D: usize>(sim: &mut Simulation<D>, t: f64, state: &[AgentState<D>]) -> Vec<AgentTerms<D>> {
    sim.evaluate(t, state).unwrap()
}

fn check_reference_acceleration<const D: usize>(potential: RegionPotential, t: f64) {
    let (closed_loop, state) = swarm::<D>(potential, 4, 0.83);
    assert_reference_acceleration_is_derivative(closed_loop, state, t);
}

/// Asserts that x_r'' is the central difference of x_r' along the closed loop's own rates at t, for
/// every agent of `state`, and that some pair potential is active there.
pub(crate) fn assert_reference_acceleration_is_derivative<const D: usize>(
    closed_loop: ClosedLoop<D>,
    state: Vec<AgentState<D>>,
    t: f64,
) {
    let mut sim = Simulation::new(closed_loop, state.clone()).unwrap();
    let now = terms(&mut sim, t, &state);
    let h = 1e-6;
    let along = |sign: f64| -> Vec<AgentState<D>> {
        state.iter().zip(&now).map(|(a, tm)| a.advanced(sign * h, &tm.rate)).collect()
    };
    let (plus, minus) = (terms(&mut sim, t + h, &along(1.0)), terms(&mut sim, t - h, &along(-1.0)));
    let mut pairs_active = false;
    for i in 0..state.len() {
        let derivative = (plus[i].reference_velocity - minus[i].reference_velocity) / (2.0 * h);
        let scale = 1.0 + now[i].reference_acceleration.norm();
        assert!(
            (derivative - now[i].reference_acceleration).norm() < 1e-5 * scale,
            "agent {i} at t = {t}: d/dt xr' = {derivative:?}, xr'' = {:?}",
            now[i].reference_acceleration
        );
        pairs_active |= now[i].pair_energy > 0.0;
    }
    assert!(pairs_active);
}

#[test]
fn reference_acceleration_is_the_time_derivative_of_reference_velocity() {
    // t = 5: stretching; t = 20: stretched and rotating.
    for t in [5.0, 20.0] {
        check_reference_acceleration::<2>(RegionPotential::LogCosh, t);
        check_reference_acceleration::<2>(RegionPotential::Quadratic, t);
        check_reference_acceleration::<3>(RegionPotential::LogCosh, t);
    }
}

#[test]
fn sliding_variable_satisfies_a_s_equals_t_rate_plus_zeta() {
    let (closed_loop, state) = swarm::<3>(RegionPotential::LogCosh, 3, 0.83);
    let motion = closed_loop.region().motion().clone();
    let mut sim = Simulation::new(closed_loop, state.clone()).unwrap();
    let t = 22.0;
    let frame = motion.frame(t);
    for (a, tm) in state.iter().zip(terms(&mut sim, t, &state)) {
        let t_rate = frame.a_rate * (a.x - frame.center) + frame.a * (a.v - frame.center_rate);
        assert!((frame.a * tm.sliding_variable - (t_rate + tm.zeta)).norm() < 1e-12);
    }
}

#[test]
fn rho_is_the_gradient_of_the_pair_potential_sum() {
    // 1/2 sum_i sum_j U_ij is the total pair energy and rho_i its gradient in T_i. At t = 0,
    // A = I, so moving x_i moves T_i one for one.
    let (closed_loop, state) = swarm::<2>(RegionPotential::LogCosh, 4, 0.83);
    let gains_alpha: Vec<f64> = (0..closed_loop.len()).map(|i| closed_loop.params().agent(i).0.alpha).collect();
    let mut sim = Simulation::new(closed_loop, state.clone()).unwrap();
    let t = 0.0;
    let base = terms(&mut sim, t, &state);
    let h = 1e-6;
    for i in [0, 5, 9] {
        for c in 0..2 {
            let energy = |sign: f64, sim: &mut Simulation<2>| {
                let mut moved = state.clone();
                moved[i].x[c] += sign * h;
                terms(sim, t, &moved).iter().map(|tm| 0.5 * tm.pair_energy).sum::<f64>()
            };
            let gradient = (energy(1.0, &mut sim) - energy(-1.0, &mut sim)) / (2.0 * h);
            // rho_i = zeta_i - alpha_i xi_i.
            let rho = base[i].zeta[c] - gains_alpha[i] * region_force(&mut sim, t, &state, i, c);
            assert!((gradient - rho).abs() < 1e-5 * (1.0 + rho.abs()), "agent {i} axis {c}: {gradient} vs {rho}");
        }
    }
}

/// xi_i[c] alone: the derivative of alpha P_G^i in T_i, by finite differences of region_energy.
fn region_force(sim: &mut Simulation<2>, t: f64, state: &[AgentState<2>], i: usize, c: usize) -> f64 {
    let h = 1e-6;
    let energy = |sign: f64, sim: &mut Simulation<2>| {
        let mut moved = state.to_vec();
        moved[i].x[c] += sign * h;
        terms(sim, t, &moved)[i].region_energy
    };
    (energy(1.0, sim) - energy(-1.0, sim)) / (2.0 * h)
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let run = |threads: usize| {
        // 1600 agents need room: a ball around the lattice and the seed's gains.
        let (closed_loop, state) = swarm_with::<2>(RegionPotential::LogCosh, 40, 1.1, |gains, plant, shapes, _| {
            *shapes = vec![Shape::ball(20.0, SVector::zeros()).unwrap()];
            gains.iter_mut().for_each(|g| (g.k_g, g.alpha) = (0.01, 1.0));
            plant.iter_mut().for_each(|p| p.theta[0] = 1.0);
        });
        let state: Vec<_> = state.into_iter().map(|a| AgentState { theta_hat: Vector2::new(0.5, 0.0), ..a }).collect();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut sim = Simulation::new(closed_loop, state).unwrap();
            sim.run(Plan::new(0.5, 0.01, 10, Fields::ALL).unwrap()).unwrap().clone()
        })
    };
    // Three workers on a two-core machine: the kept workers must share the cores, not hold them.
    let (one, two, three) = (run(1), run(2), run(3));
    assert_eq!(one, two);
    assert_eq!(one, three);
    assert!(one.lyapunov.iter().all(|v| v.is_finite()));
}

#[test]
fn workers_kept_awake_still_take_the_pool_s_work_and_are_released_by_a_panic() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::{Duration, Instant};
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    pool.install(|| {
        // The first half of the join waits for the second, which only the other worker can run
        // (this one is busy waiting): a kept worker that did not take jobs would never set it.
        let set = AtomicBool::new(false);
        let (seen, here, stolen_by) = engine::run_on_busy_pool(usize::MAX, || {
            let here = rayon::current_thread_index();
            let (seen, stolen_by) = rayon::join(
                || {
                    let began = Instant::now();
                    while !set.load(Ordering::Acquire) && began.elapsed() < Duration::from_secs(60) {
                        std::hint::spin_loop();
                    }
                    set.load(Ordering::Acquire)
                },
                || {
                    set.store(true, Ordering::Release);
                    rayon::current_thread_index()
                },
            );
            (seen, here, stolen_by)
        });
        assert!(seen, "the kept worker never ran the stolen half");
        assert!(here.is_some() && stolen_by.is_some() && stolen_by != here, "{here:?} {stolen_by:?}");
        // A panic in the steps reaches the caller, and the workers are let go: the pool still works.
        let unwound = std::panic::catch_unwind(|| engine::run_on_busy_pool(usize::MAX, || panic!("in the steps")));
        assert!(unwound.is_err());
        let sum = engine::run_on_busy_pool(usize::MAX, || {
            use rayon::prelude::*;
            (0..10_000u64).into_par_iter().sum::<u64>()
        });
        assert_eq!(sum, 10_000 * 9_999 / 2);
    });
}

#[test]
fn a_collision_names_both_agents_and_leaves_the_state_at_the_last_good_step() {
    // Without the repulsion (k_p = 0), agents 0 and 1 head through each other.
    let (closed_loop, mut state) = swarm_with::<2>(RegionPotential::LogCosh, 3, 0.83, |_, _, _, k_p| *k_p = 0.0);
    state[0].v = Vector2::new(3.0, 0.0);
    state[1].v = Vector2::new(-3.0, 0.0);
    let mut sim = Simulation::new(closed_loop, state).unwrap();
    let err = sim.run(Plan::new(2.0, 0.01, 1, Fields::ALL).unwrap()).unwrap_err();
    match err {
        Error::Collision { first, second, .. } => assert_eq!((first, second), (0, 1)),
        other => panic!("expected a collision, got {other:?}"),
    }
    let last = sim.recording().last_step().unwrap();
    assert_eq!(last, sim.step_index());
    assert!(sim.state().iter().all(|a| a.is_finite()));
}

#[test]
fn a_failure_in_a_step_s_last_pass_leaves_the_state_at_the_step_s_start() {
    // The last pass of a step finishes each agent in place (agent i in slot i) and keeps its y in
    // the stage, from which a failure restores every agent. Agents a and a + 1 close at 20 m/s from
    // 0.95 apart (k_p = 0), so the 3rd step starts them 0.55 apart: 0.45 apart at its mid stages
    // and 0.35 (< r = 0.4) at its end, and the collision is found in that step's 4th pass. The pair
    // is placed after agents that are finished in lanes before it: 25 agents with the pair in the
    // third block of eight (the first two blocks in lanes; the failing block and all after it one
    // by one), and 625 agents with the pair in the second chunk of 512 (the whole first chunk in
    // lanes). On every CPU path: the scalar path and the lanes write the state in place apart.
    fn case(side: usize, a: usize) -> (usize, Vec<u64>) {
        // The same gains, plant and estimates for every agent: the fixture's grow with the agent's
        // number, and with 625 agents two far apart (37 and 476) then collide in the first step.
        let (closed_loop, mut state) = swarm_with::<2>(RegionPotential::LogCosh, side, 1.3, |gains, plant, _, k_p| {
            *k_p = 0.0;
            gains.iter_mut().for_each(|g| (g.k_g, g.alpha) = (0.2, 1.0));
            plant.iter_mut().for_each(|p| p.theta[0] = 1.0);
        });
        state.iter_mut().for_each(|agent| agent.theta_hat = Vector2::new(0.5, 0.1));
        assert_ne!(a % side, side - 1, "agent a + 1 is agent a's neighbour in x");
        state[a + 1].x = state[a].x + Vector2::new(0.95, 0.0);
        state[a].v = Vector2::new(10.0, 0.0);
        state[a + 1].v = Vector2::new(-10.0, 0.0);
        let mut sim = Simulation::new(closed_loop.clone(), state.clone()).unwrap();
        let err = sim.run(Plan::new(1.0, 0.01, 1, Fields::ALL).unwrap()).unwrap_err();
        let Error::Collision { first, second, time, .. } = err else { panic!("expected a collision, got {err:?}") };
        assert_eq!((first, second), (a, a + 1));
        let steps = sim.step_index();
        assert_eq!(steps, 2);
        assert_eq!(time, (steps + 1) as f64 * 0.01, "found at the end of the failed step (its 4th pass)");
        // The same run stopped before the failed step.
        let mut before = Simulation::new(closed_loop, state).unwrap();
        before.run(Plan::new(steps as f64 * 0.01, 0.01, 1, Fields::ALL).unwrap()).unwrap();
        assert_eq!(bits(sim.state()), bits(before.state()));
        (steps, bits(sim.state()))
    }
    on_every_cpu_path(|| case(5, 16));
    on_every_cpu_path(|| case(25, 600));
}

#[test]
fn a_recording_that_cannot_fit_is_refused_before_the_run() {
    let (closed_loop, state) = swarm::<2>(RegionPotential::LogCosh, 3, 1.1);
    let mut sim = Simulation::new(closed_loop, state).unwrap();
    // 1e12 steps of 9 agents, all recorded: far beyond any memory.
    let err = sim.start(Plan::new(1.0e10, 0.01, 1, Fields::ALL).unwrap()).unwrap_err();
    assert!(matches!(err, Error::OutOfMemory { ref what, .. } if what.contains("the recording")), "{err:?}");
    assert_eq!(sim.step_index(), 0);
    // A plan that fits still runs.
    sim.run(Plan::new(0.05, 0.01, 1, Fields::ALL).unwrap()).unwrap();
    assert_eq!(sim.recording().len(), 6);
}

/// Runs `run` once on every CPU path this CPU has and asserts that all give bitwise the same
/// result as the scalar path (a path changed by another test meanwhile gives the same bits too).
pub(crate) fn on_every_cpu_path<T: PartialEq + std::fmt::Debug>(run: impl Fn() -> T) {
    use crate::lanes::{cpu_path, set_cpu_path, CpuPath};
    let before = cpu_path();
    let mut results = vec![];
    for path in CpuPath::ALL.into_iter().filter(|p| p.available()) {
        set_cpu_path(path).unwrap();
        results.push((path, run()));
    }
    set_cpu_path(before).unwrap();
    assert!(results.len() >= 2, "at least the scalar and the baseline lanes");
    for (path, result) in &results[1..] {
        assert_eq!(&results[0].1, result, "{path:?} differs from the scalar path");
    }
}

/// The bits of every state value, so that -0.0 != 0.0 and NaN == NaN.
fn bits<const D: usize>(states: &[AgentState<D>]) -> Vec<u64> {
    crate::state::as_flat(states).iter().map(|x| x.to_bits()).collect()
}

#[test]
fn every_cpu_path_gives_bitwise_the_same_run() {
    // 7^2 = 49 and 5^3 = 125 agents: whole blocks of lanes and a tail; a ring the swarm starts
    // partly outside of (both potentials' region terms active), pairs in range, per-agent gains and
    // plant, sigma-modifications on some agents (theta_hat(0) anchors) and not on others.
    fn case<const D: usize>(potential: RegionPotential, side: usize) -> (Vec<u64>, Recording<D>, RunExtremes) {
        let (closed_loop, state) = swarm_with::<D>(potential, side, 1.1, |gains, plant, shapes, _| {
            *shapes = vec![Shape::ball(2.5, SVector::zeros()).unwrap()];
            for (k, g) in gains.iter_mut().enumerate() {
                // The quadratic potential's force grows with the distance outside: keep it gentle.
                let scale = if potential == RegionPotential::Quadratic { 1e-3 } else { 1.0 };
                g.k_g = scale * (0.01 + 0.001 * k as f64);
                if k % 3 == 0 {
                    (g.sigma_theta, g.sigma_beta, g.delta_min) = (0.01, 0.1, 1e-3);
                }
            }
            plant.iter_mut().for_each(|p| p.theta[0] = 1.0);
        });
        let outside = |sim: &Simulation<D>| {
            let frame = sim.closed_loop().region().motion().frame(0.0);
            let inside = |t: SVector<f64, D>| sim.closed_loop().region().shapes().iter().all(|s| s.contains(&t));
            sim.state().iter().filter(|a| !inside(frame.a * (a.x - frame.center))).count()
        };
        let mut sim = Simulation::new(closed_loop, state).unwrap();
        assert!(outside(&sim) > 0, "some agents start outside the region");
        sim.run(Plan::new(0.3, 0.01, 5, Fields::ALL).unwrap()).unwrap();
        (bits(sim.state()), sim.recording().clone(), sim.extremes())
    }
    on_every_cpu_path(|| case::<2>(RegionPotential::LogCosh, 7));
    on_every_cpu_path(|| case::<2>(RegionPotential::Quadratic, 7));
    on_every_cpu_path(|| case::<3>(RegionPotential::LogCosh, 5));
}

#[test]
fn every_cpu_path_reports_the_same_collision() {
    on_every_cpu_path(|| {
        let (closed_loop, mut state) = swarm_with::<2>(RegionPotential::LogCosh, 5, 0.83, |_, _, _, k_p| *k_p = 0.0);
        state[0].v = Vector2::new(3.0, 0.0);
        state[1].v = Vector2::new(-3.0, 0.0);
        let mut sim = Simulation::new(closed_loop, state).unwrap();
        let err = sim.run(Plan::new(2.0, 0.01, 1, Fields::ALL).unwrap()).unwrap_err();
        (format!("{err:?}"), bits(sim.state()), sim.step_index())
    });
}

/// `closed_loop`'s agents and `state` in a scrambled order (a fixed shuffle), so that the input order
/// has no locality and the engine's renumbering has work to do.
fn scrambled<const D: usize>(
    closed_loop: &ClosedLoop<D>,
    state: &[AgentState<D>],
) -> (ClosedLoop<D>, Vec<AgentState<D>>) {
    let n = state.len();
    let mut order: Vec<usize> = (0..n).collect();
    let mut s = 12345u64;
    for k in (1..n).rev() {
        order.swap(k, (crate::presets::splitmix64(&mut s) % (k as u64 + 1)) as usize);
    }
    let rows: Vec<_> = order.iter().map(|&i| closed_loop.params().agent(i)).collect();
    let (gains, plant): (Vec<_>, Vec<_>) = rows.into_iter().unzip();
    let scrambled = ClosedLoop::from_rows(
        closed_loop.region().clone(),
        closed_loop.potential(),
        *closed_loop.collision(),
        &gains,
        &plant,
    )
    .unwrap();
    (scrambled, order.iter().map(|&i| state[i]).collect())
}

#[test]
fn renumbering_the_slots_changes_no_bit_of_a_run() {
    // A scrambled swarm whose list is rebuilt during the run: with renumbering the slots follow the
    // cell order, without it the input order; the state, every record and the extremes agree bit
    // for bit, on every CPU path.
    fn case<const D: usize>(side: usize, renumbering: bool) -> (Vec<u64>, Recording<D>, RunExtremes) {
        let (closed_loop, state) = swarm_with::<D>(RegionPotential::LogCosh, side, 1.1, |gains, plant, shapes, _| {
            *shapes = vec![Shape::ball(2.5, SVector::zeros()).unwrap()];
            plant.iter_mut().for_each(|p| p.theta[0] = 1.0);
            for (k, g) in gains.iter_mut().enumerate() {
                g.k_g = 0.01 + 0.001 * k as f64;
                if k % 3 == 0 {
                    (g.sigma_theta, g.sigma_beta, g.delta_min) = (0.01, 0.1, 1e-3);
                }
            }
        });
        // An exact lattice (spacing 0.875): rows full of exactly equal distances, whose order is
        // then decided by the agents' numbers alone.
        // Velocities without a pattern, so that the order of a row's tied terms shows in their sum.
        let mut state = state;
        let mut s = 99u64;
        for (k, agent) in state.iter_mut().enumerate() {
            let mut rest = k;
            for c in 0..D {
                agent.x[c] = 0.875 * (rest % side) as f64 - if c == 0 { 8.0 } else { 0.0 };
                rest /= side;
                let unit = (crate::presets::splitmix64(&mut s) >> 11) as f64 / (1u64 << 53) as f64;
                agent.v[c] = 0.4 * (unit - 0.5);
            }
        }
        let (closed_loop, state) = scrambled(&closed_loop, &state);
        let mut sim = Simulation::new(closed_loop, state).unwrap();
        sim.set_renumbering(renumbering);
        if renumbering {
            sim.always_renumber();
        }
        if renumbering {
            // A first run leaves the slots in a cell order, so the second run's list is built at
            // the tied start with slots unlike the input order.
            sim.run(Plan::new(1.0, 0.01, 10, Fields::ALL).unwrap()).unwrap();
            sim.reset();
        }
        sim.run(Plan::new(1.0, 0.01, 10, Fields::ALL).unwrap()).unwrap();
        let moved = sim.slot_order().iter().enumerate().filter(|&(k, &i)| k != i as usize).count();
        assert_eq!(moved > 0, renumbering, "renumbered slots: {moved}");
        assert!(sim.neighbour_builds() >= 2, "the list is rebuilt during the run");
        (bits(sim.state()), sim.recording().clone(), sim.extremes())
    }
    fn same<const D: usize>(side: usize) -> (Vec<u64>, Recording<D>, RunExtremes) {
        let (on, off) = (case::<D>(side, true), case::<D>(side, false));
        // Compared part by part: a failure prints the part, not the whole run.
        assert!(on.0 == off.0, "the final states differ");
        assert!(on.1 == off.1, "the recordings differ");
        assert_eq!(on.2, off.2);
        on
    }
    on_every_cpu_path(|| same::<2>(9));
    on_every_cpu_path(|| same::<3>(5));
}

#[test]
fn renumbering_the_slots_changes_no_reported_collision() {
    // Without repulsion two pairs head through each other; the agents the error names (the lowest
    // failing agent's pair) do not depend on the slots' order.
    let run = |renumbering: bool| {
        let (closed_loop, mut state) = swarm_with::<2>(RegionPotential::LogCosh, 6, 0.83, |_, _, _, k_p| *k_p = 0.0);
        for (a, b) in [(20, 21), (3, 4)] {
            state[a].v = Vector2::new(3.0, 0.0);
            state[b].v = Vector2::new(-3.0, 0.0);
        }
        let (closed_loop, state) = scrambled(&closed_loop, &state);
        let mut sim = Simulation::new(closed_loop, state).unwrap();
        sim.set_renumbering(renumbering);
        if renumbering {
            sim.always_renumber();
        }
        let err = sim.run(Plan::new(2.0, 0.01, 1, Fields::ALL).unwrap()).unwrap_err();
        assert!(matches!(err, Error::Collision { .. }), "{err:?}");
        (format!("{err:?}"), bits(sim.state()), sim.step_index())
    };
    on_every_cpu_path(|| {
        let on = run(true);
        assert_eq!(on, run(false));
        on
    });
}

#[test]
fn carrying_t_over_to_the_next_step_changes_no_bit() {
    // Each step starts from the T, T' its predecessor's last pass computed, unless anything has used
    // the workspace since: a run whose steps are each preceded by an evaluation (which recomputes
    // them) is the same run, bit for bit, on every CPU path.
    fn case<const D: usize>(side: usize, interrupted: bool) -> (Vec<u64>, RunExtremes, usize) {
        let (closed_loop, state) = swarm_with::<D>(RegionPotential::LogCosh, side, 1.1, |gains, plant, shapes, _| {
            *shapes = vec![Shape::ball(2.5, SVector::zeros()).unwrap()];
            plant.iter_mut().for_each(|p| p.theta[0] = 1.0);
            gains.iter_mut().enumerate().for_each(|(k, g)| g.k_g = 0.01 + 0.001 * k as f64);
        });
        let mut sim = Simulation::new(closed_loop, state).unwrap();
        sim.start(Plan::new(1.0, 0.01, usize::MAX, Fields::NONE).unwrap()).unwrap();
        while !sim.finished() {
            if interrupted {
                let state = sim.state().to_vec();
                sim.evaluate(sim.time(), &state).unwrap();
            }
            sim.advance(1).unwrap();
        }
        (bits(sim.state()), sim.extremes(), sim.neighbour_builds())
    }
    fn same<const D: usize>(side: usize) -> (Vec<u64>, RunExtremes, usize) {
        let (carried, recomputed) = (case::<D>(side, false), case::<D>(side, true));
        assert!(carried.2 >= 2, "the list is rebuilt during the run");
        assert!(carried.0 == recomputed.0, "the final states differ");
        assert_eq!(carried.1, recomputed.1);
        carried
    }
    on_every_cpu_path(|| same::<2>(9));
    on_every_cpu_path(|| same::<3>(5));
}

#[test]
fn every_cpu_path_evaluates_and_integrates_adaptively_bitwise_the_same() {
    // Evaluations run in lanes too (records, Dormand-Prince's stages, the sampled-data loop): every
    // term of every agent, at states where the slots are renumbered (so a block's agents sit in
    // scattered slots) and some pairs are in range, and a Dormand-Prince run, whose every stage is
    // an evaluation, give the scalar path's bits.
    fn term_bits<const D: usize>(terms: &[AgentTerms<D>]) -> Vec<u64> {
        let mut out = vec![];
        for t in terms {
            let vectors = [t.zeta, t.reference_velocity, t.reference_acceleration, t.sliding_variable, t.tau];
            out.extend(vectors.iter().flat_map(|v| v.iter().map(|x| x.to_bits())));
            out.extend(bits(&[t.rate]));
            let scalars = [t.region_energy, t.pair_energy, t.nearest_squared, t.violation];
            out.extend(scalars.iter().map(|x| x.to_bits()));
            out.push(t.nearest_index as u64);
        }
        out
    }
    fn case<const D: usize>(side: usize) -> (Vec<u64>, Vec<u64>, Recording<D>) {
        let (closed_loop, state) = swarm_with::<D>(RegionPotential::LogCosh, side, 1.1, |gains, plant, shapes, _| {
            *shapes = vec![Shape::ball(2.5, SVector::zeros()).unwrap()];
            for (k, g) in gains.iter_mut().enumerate() {
                g.k_g = 0.01 + 0.001 * k as f64;
                if k % 4 == 0 {
                    (g.sigma_theta, g.sigma_beta, g.delta_min) = (0.01, 0.1, 1e-3);
                }
            }
            plant.iter_mut().for_each(|p| p.theta[0] = 1.0);
        });
        let mut state = state;
        let mut s = 7u64;
        for agent in state.iter_mut() {
            for c in 0..D {
                agent.v[c] = 0.4 * ((crate::presets::splitmix64(&mut s) >> 11) as f64 / (1u64 << 53) as f64 - 0.5);
            }
        }
        let (closed_loop, state) = scrambled(&closed_loop, &state);
        let mut sim = Simulation::new(closed_loop.clone(), state.clone()).unwrap();
        sim.always_renumber();
        // As in `renumbering_the_slots_changes_no_bit_of_a_run`: the first run leaves the slots in a cell order, which
        // the second run's build at its start renumbers.
        sim.run(Plan::new(1.0, 0.01, 10, Fields::ALL).unwrap()).unwrap();
        sim.reset();
        sim.run(Plan::new(1.0, 0.01, 10, Fields::ALL).unwrap()).unwrap();
        assert!(sim.slot_order().iter().enumerate().any(|(k, &i)| k != i as usize), "renumbered slots");
        let now = sim.state().to_vec();
        let terms = sim.evaluate(1.0, &now).unwrap();
        assert!(terms.iter().any(|t| t.pair_energy > 0.0), "some pairs in range");
        let mut adaptive = Simulation::new(closed_loop, state).unwrap();
        let plan = Plan::new(0.2, 0.01, 5, Fields::ALL).unwrap().with_method(Method::Dopri5 { rtol: 1e-6, atol: 1e-9 });
        adaptive.run(plan.unwrap()).unwrap();
        (term_bits(&terms), bits(adaptive.state()), adaptive.recording().clone())
    }
    on_every_cpu_path(|| case::<2>(9));
    on_every_cpu_path(|| case::<3>(5));
}

#[test]
fn the_record_of_step_0_is_the_evaluation_of_the_state_it_records() {
    // The first record of step 0 reuses the terms of `Simulation::new`'s check at t = 0: they must
    // be those of an evaluation of the initial state, and a reset or restored state must be
    // evaluated afresh.
    let (closed_loop, state) = swarm::<2>(RegionPotential::LogCosh, 4, 0.83);
    let plan = Plan::new(0.05, 0.01, 1, Fields::ALL).unwrap();
    let first_record = |sim: &Simulation<2>, t: f64, state: &[AgentState<2>]| {
        let mut fresh = Simulation::new(sim.closed_loop().clone(), state.to_vec()).unwrap();
        let terms = fresh.evaluate(t, state).unwrap();
        let recording = sim.recording();
        let n = state.len();
        let tau: Vec<_> = terms.iter().map(|term| term.tau).collect();
        assert_eq!(recording.tau[..n], tau[..], "tau at step 0");
        let lyapunov = fresh.lyapunov(t, state).unwrap();
        assert!((recording.lyapunov[0] - lyapunov).abs() <= 1e-12 * lyapunov.abs(), "V at step 0");
        assert!(terms.iter().any(|term| term.pair_energy > 0.0), "pairs in range");
    };
    let mut sim = Simulation::new(closed_loop, state.clone()).unwrap();
    // An evaluation elsewhere in between uses the workspace, not the check's terms.
    let moved: Vec<_> = state.iter().map(|a| AgentState { x: a.x * 1.01, ..*a }).collect();
    sim.evaluate(0.3, &moved).unwrap();
    sim.run(plan).unwrap();
    first_record(&sim, 0.0, &state);
    let once = sim.recording().clone();
    sim.reset();
    sim.run(plan).unwrap();
    assert_eq!(*sim.recording(), once, "a reset run records what the first did");
    // Restored before anything was recorded: the check's terms are of another state.
    let mut restored = Simulation::new(sim.closed_loop().clone(), state.clone()).unwrap();
    restored.restore(0.01, 0, moved.clone()).unwrap();
    restored.run(plan).unwrap();
    first_record(&restored, 0.0, &moved);
    assert_ne!(restored.recording().tau, once.tau);
}

/// [`swarm`] with a small sphere between agents 0 and 1 and a capsule beside agent 2: both within
/// range of some agents at the start.
fn swarm_among_obstacles<const D: usize>(gain: f64) -> (ClosedLoop<D>, Vec<AgentState<D>>) {
    use crate::obstacles::{Obstacle, ObstacleField};
    let (closed_loop, state) = swarm::<D>(RegionPotential::LogCosh, 4, 0.83);
    let middle = (state[0].x + state[1].x) / 2.0;
    let beside = state[2].x + SVector::<f64, D>::from_fn(|c, _| if c == 1 { 0.41 } else { 0.0 });
    // Agent 2 projects inside the capsule's segment (away from the feature boundaries at its ends).
    let half = SVector::<f64, D>::from_fn(|c, _| if c == 0 { 0.15 } else { 0.0 });
    let obstacles = vec![
        Obstacle::sphere(0.1, middle.as_slice()).unwrap(),
        Obstacle::capsule((beside - half).as_slice(), (beside + half).as_slice(), 0.05).unwrap(),
    ];
    (closed_loop.with_obstacles(ObstacleField::new(obstacles, gain, 0.6, 0.05).unwrap()), state)
}

#[test]
fn with_obstacles_reference_acceleration_is_the_time_derivative_of_reference_velocity() {
    for t in [5.0, 20.0] {
        let (closed_loop, state) = swarm_among_obstacles::<2>(0.05);
        let mut sim = Simulation::new(closed_loop.clone(), state.clone()).unwrap();
        assert!(terms(&mut sim, t, &state).iter().filter(|tm| tm.obstacle_energy > 0.0).count() >= 3);
        assert_reference_acceleration_is_derivative(closed_loop, state, t);
        let (closed_loop, state) = swarm_among_obstacles::<3>(0.05);
        assert_reference_acceleration_is_derivative(closed_loop, state, t);
    }
}

#[test]
fn with_obstacles_a_s_equals_t_rate_plus_zeta_and_a_t_zeta_gains_the_obstacle_force() {
    // zeta = alpha xi + rho + A^-T g_O: A^T zeta - A^T zeta_without = g_O, and the sliding identity holds.
    let (with, state) = swarm_among_obstacles::<3>(0.05);
    let (without, _) = swarm::<3>(RegionPotential::LogCosh, 4, 0.83);
    let motion = with.region().motion().clone();
    let t = 22.0;
    let frame = motion.frame(t);
    let got = terms(&mut Simulation::new(with, state.clone()).unwrap(), t, &state);
    let plain = terms(&mut Simulation::new(without, state.clone()).unwrap(), t, &state);
    let mut active = 0;
    for ((a, tm), p) in state.iter().zip(&got).zip(&plain) {
        let t_rate = frame.a_rate * (a.x - frame.center) + frame.a * (a.v - frame.center_rate);
        assert!((frame.a * tm.sliding_variable - (t_rate + tm.zeta)).norm() < 1e-12);
        let pulled = frame.a.transpose() * (tm.zeta - p.zeta);
        assert!((pulled - tm.obstacle_gradient).norm() <= 1e-12 * (1.0 + tm.obstacle_gradient.norm()));
        active += usize::from(tm.obstacle_gradient.norm() > 0.0);
    }
    assert!(active >= 3);
}

#[test]
fn an_empty_obstacle_field_leaves_the_law_as_it_was() {
    let (closed_loop, state) = swarm::<2>(RegionPotential::LogCosh, 3, 0.83);
    let field = crate::obstacles::ObstacleField::new(vec![], 0.5, 0.6, 0.1).unwrap();
    assert!(closed_loop.clone().with_obstacles(field).obstacles().is_none());
    let mut sim = Simulation::new(closed_loop, state.clone()).unwrap();
    assert!(terms(&mut sim, 1.0, &state).iter().all(|tm| tm.nearest_obstacle.1 == usize::MAX));
}

#[test]
fn an_obstacle_collision_names_the_robot_and_the_obstacle_and_a_start_inside_is_refused() {
    use crate::obstacles::{Obstacle, ObstacleField};
    // A sparse swarm in Ball(4), which the region carries into a wall that repels nothing (k_o = 0).
    let (closed_loop, state) = swarm_with::<2>(RegionPotential::LogCosh, 3, 1.5, |_, _, shapes, _| {
        *shapes = vec![Shape::ball(4.0, SVector::zeros()).unwrap()];
    });
    let wall = Obstacle::capsule(&[-2.0, -10.0], &[-2.0, 10.0], 0.2).unwrap();
    let field = ObstacleField::new(vec![Obstacle::sphere(0.1, &[50.0, 50.0]).unwrap(), wall], 0.0, 0.6, 0.1).unwrap();
    let mut sim = Simulation::new(closed_loop.clone().with_obstacles(field), state.clone()).unwrap();
    match sim.run(Plan::new(20.0, 0.01, 10, Fields::NONE).unwrap()).unwrap_err() {
        Error::ObstacleCollision { obstacle, distance, clearance, .. } => {
            assert_eq!(obstacle, 1);
            assert!(distance <= clearance);
        }
        other => panic!("expected an obstacle collision, got {other:?}"),
    }
    assert!(sim.state().iter().all(|a| a.is_finite()));
    let on_robot = Obstacle::sphere(0.2, state[4].x.as_slice()).unwrap();
    let field = ObstacleField::new(vec![on_robot], 0.5, 0.6, 0.1).unwrap();
    match Simulation::new(closed_loop.with_obstacles(field), state) {
        Err(Error::InvalidArgument { .. }) => {}
        other => panic!("expected the start inside to be refused, got {other:?}"),
    }
}

#[test]
fn among_obstacles_every_cpu_path_gives_bitwise_the_same_terms_run_and_collision() {
    // With obstacles the blocks run in lanes too (each robot's obstacle query, the lanes' law): the
    // obstacle terms and every rate of an evaluation, a run with its extremes (the closest obstacle
    // included), and an obstacle collision give the scalar path's bits and names.
    fn case<const D: usize>() -> (Vec<u64>, Vec<u64>, Recording<D>, RunExtremes) {
        use crate::obstacles::{Obstacle, ObstacleField};
        // A sparse swarm (6^2 and 4^3 robots: whole blocks and, in 2-D, a tail) with a small sphere
        // between robots 0 and 1 and a capsule beside robot 2, within range of them from the start.
        let side = if D == 2 { 6 } else { 4 };
        let (closed_loop, state) = swarm_with::<D>(RegionPotential::LogCosh, side, 1.1, |gains, plant, shapes, _| {
            *shapes = vec![Shape::ball(3.0, SVector::zeros()).unwrap()];
            for (k, g) in gains.iter_mut().enumerate() {
                g.k_g = 0.01 + 0.001 * k as f64;
            }
            plant.iter_mut().for_each(|p| p.theta[0] = 1.0);
        });
        let middle = (state[0].x + state[1].x) / 2.0;
        let beside = state[2].x + SVector::<f64, D>::from_fn(|c, _| if c == 1 { 0.41 } else { 0.0 });
        let half = SVector::<f64, D>::from_fn(|c, _| if c == 0 { 0.15 } else { 0.0 });
        let obstacles = vec![
            Obstacle::sphere(0.1, middle.as_slice()).unwrap(),
            Obstacle::capsule((beside - half).as_slice(), (beside + half).as_slice(), 0.05).unwrap(),
        ];
        let closed_loop = closed_loop.with_obstacles(ObstacleField::new(obstacles, 0.05, 0.6, 0.05).unwrap());
        let mut sim = Simulation::new(closed_loop, state.clone()).unwrap();
        let terms = terms(&mut sim, 0.0, &state);
        assert!(terms.iter().filter(|tm| tm.obstacle_energy > 0.0).count() >= 3, "obstacles in range");
        let mut term_bits = vec![];
        for tm in &terms {
            let vectors = [tm.obstacle_gradient, tm.zeta, tm.reference_acceleration, tm.tau];
            term_bits.extend(vectors.iter().flat_map(|v| v.iter().map(|x| x.to_bits())));
            term_bits.extend(bits(&[tm.rate]));
            term_bits.extend([
                tm.obstacle_energy.to_bits(),
                tm.nearest_obstacle.0.to_bits(),
                tm.nearest_obstacle.1 as u64,
            ]);
        }
        sim.run(Plan::new(0.3, 0.01, 5, Fields::ALL).unwrap()).unwrap();
        assert!(sim.extremes().closest_obstacle.0.is_finite());
        (term_bits, bits(sim.state()), sim.recording().clone(), sim.extremes())
    }
    on_every_cpu_path(case::<2>);
    on_every_cpu_path(case::<3>);
    on_every_cpu_path(|| {
        use crate::obstacles::{Obstacle, ObstacleField};
        let (closed_loop, state) = swarm_with::<2>(RegionPotential::LogCosh, 4, 1.5, |_, _, shapes, _| {
            *shapes = vec![Shape::ball(4.0, SVector::zeros()).unwrap()];
        });
        let wall = Obstacle::capsule(&[-2.0, -10.0], &[-2.0, 10.0], 0.2).unwrap();
        let field = ObstacleField::new(vec![wall], 0.0, 0.6, 0.1).unwrap();
        let mut sim = Simulation::new(closed_loop.with_obstacles(field), state).unwrap();
        let error = sim.run(Plan::new(20.0, 0.01, 10, Fields::NONE).unwrap()).unwrap_err();
        assert!(matches!(error, Error::ObstacleCollision { .. }), "{error:?}");
        (format!("{error:?}"), bits(sim.state()))
    });
}
