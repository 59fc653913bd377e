//! The closed loop under the motions of this module's cubic keyframes and rotation vectors: the law's
//! x_r'' is the time derivative of its x_r' (so x_o'' and the full products are in it), the sliding
//! identity holds, and every CPU path gives bitwise the same run (the lanes take the same branch).

use super::{Interpolation, Keyframes, Motion};
use crate::closed_loop_tests::on_every_cpu_path;
use crate::*;
use nalgebra::{SVector, Vector2};

fn cubic(name: &str, times: &[f64], values: &[f64], width: usize) -> Keyframes {
    Keyframes::with_interpolation(name, times.to_vec(), values.to_vec(), width, Interpolation::Cubic).unwrap()
}

/// A region that moves along a curve, breathes and tilts about a turning axis (cubic keyframes).
fn tilting_motion() -> Motion<3> {
    let times = [0.0, 0.8, 2.0, 4.0];
    Motion::with_rotation(
        cubic("c", &times, &[-4.0, 0.0, 0.0, -3.5, 0.4, 0.2, -3.0, 0.2, 0.6, -2.0, -0.3, 0.8], 3),
        cubic("s", &times, &[1.0, 1.0, 1.0, 0.9, 0.8, 0.95, 0.85, 0.9, 0.8, 0.9, 1.0, 1.0], 3),
        cubic("r", &times, &[0.0, 0.0, 0.0, 0.3, -0.2, 0.1, 0.9, 0.5, -0.4, 0.4, 1.2, 0.3], 3),
    )
    .unwrap()
}

/// A 2-D motion with every part cubic.
fn curving_motion() -> Motion<2> {
    let times = [0.0, 1.2, 2.4, 4.0];
    Motion::new(
        cubic("c", &times, &[-4.0, 0.0, -3.4, 0.5, -3.0, 0.2, -2.0, -0.4], 2),
        cubic("s", &times, &[1.0, 1.0, 0.9, 0.8, 0.85, 0.95, 0.8, 1.0], 2),
        cubic("a", &times, &[0.0, 0.6, -0.2, 0.9], 1),
    )
    .unwrap()
}

/// side^D agents `spacing` apart around x_o(0), moving, with per-agent gains and mass.
fn swarm<const D: usize>(motion: Motion<D>, side: usize, spacing: f64) -> (ClosedLoop<D>, Vec<AgentState<D>>) {
    let n = side.pow(D as u32);
    let states: Vec<AgentState<D>> = (0..n)
        .map(|k| {
            let mut x = SVector::<f64, D>::zeros();
            let mut rest = k;
            for c in 0..D {
                x[c] = spacing * ((rest % side) as f64 - 0.5 * side as f64) + 0.0371 * ((k * 7 + c) % 5) as f64;
                rest /= side;
            }
            x[0] -= 4.0;
            AgentState {
                x,
                v: SVector::<f64, D>::from_fn(|c, _| 0.2 * (((k + c) % 3) as f64 - 1.0)),
                theta_hat: Vector2::new(0.5 + 0.01 * k as f64, 0.1),
                beta_hat: 0.2,
                delta: 5.0,
            }
        })
        .collect();
    let gains: Vec<Gains> =
        (0..n).map(|k| Gains { k_g: 0.05 + 0.001 * k as f64, alpha: 1.0 + 0.02 * k as f64, ..Gains::SEED }).collect();
    let plant: Vec<PlantParams> =
        (0..n).map(|k| PlantParams::mass_damper(1.0 + 0.05 * k as f64, 0.5, 0.1, 1.0)).collect();
    let region = Region::new(vec![Shape::ball(1.6, SVector::zeros()).unwrap()], motion).unwrap();
    let closed_loop = ClosedLoop::from_rows(
        region,
        RegionPotential::LogCosh,
        CollisionPotential::new(0.5, 1.0, 0.4).unwrap(),
        &gains,
        &plant,
    )
    .unwrap();
    (closed_loop, states)
}

fn check_reference_acceleration<const D: usize>(motion: Motion<D>, side: usize, t: f64) {
    let (closed_loop, state) = swarm(motion, side, 0.83);
    crate::closed_loop_tests::assert_reference_acceleration_is_derivative(closed_loop, state, t);
}

#[test]
fn reference_acceleration_is_the_time_derivative_of_reference_velocity() {
    for t in [0.5, 1.5, 3.0] {
        check_reference_acceleration(tilting_motion(), 3, t);
        check_reference_acceleration(curving_motion(), 4, t);
    }
}

#[test]
fn sliding_variable_satisfies_a_s_equals_t_rate_plus_zeta() {
    let motion = tilting_motion();
    let (closed_loop, state) = swarm(motion.clone(), 3, 0.83);
    let mut sim = Simulation::new(closed_loop, state.clone()).unwrap();
    let t = 1.5;
    let frame = motion.frame(t);
    for (a, tm) in state.iter().zip(sim.evaluate(t, &state).unwrap()) {
        let t_rate = frame.a_rate * (a.x - frame.center) + frame.a * (a.v - frame.center_rate);
        assert!((frame.a * tm.sliding_variable - (t_rate + tm.zeta)).norm() < 1e-12);
    }
}

fn run_bits<const D: usize>(motion: Motion<D>, side: usize) -> (Vec<u64>, Recording<D>, RunExtremes) {
    let (closed_loop, state) = swarm(motion, side, 1.1);
    let mut sim = Simulation::new(closed_loop, state).unwrap();
    sim.run(Plan::new(0.3, 0.01, 5, Fields::ALL).unwrap()).unwrap();
    let bits = crate::state::as_flat(sim.state()).iter().map(|x| x.to_bits()).collect();
    (bits, sim.recording().clone(), sim.extremes())
}

/// 5^3 = 125 and 7^2 = 49 agents: whole blocks of lanes and a tail.
#[test]
fn every_cpu_path_gives_bitwise_the_same_run() {
    on_every_cpu_path(|| run_bits(tilting_motion(), 5));
    on_every_cpu_path(|| run_bits(curving_motion(), 7));
}
