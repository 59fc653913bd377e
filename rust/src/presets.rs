//! The seed's experiments and large swarms, defined once here and exported to Python: the seed's
//! motion (Appendix C), the jittered lattice of `regiontrack.scenarios.swarm` and the mission preset
//! built from them. Theory: docs/theory.md, section 15 (experiments).

use crate::*;
use nalgebra::{SVector, Vector2};

/// T1, T2 of the seed's motion: it stretches on [0, T1] and turns on [T1, T2].
pub const SEED_KNOTS: [f64; 2] = [15.0, 30.0];

/// x_o moves at unit speed (over the time scale) for as long as anyone simulates: one far keyframe.
const FAR: f64 = 1.0e6;

/// The seed's motion keyframes with its time axis stretched by `time_scale` (1 = the paper's):
/// x_o(t) = [t/c - 4, 0(, 0)]; s = (1 + t/(15c), 1 - t/(30c)(, 1)) on [0, 15c], then held; phi from 0
/// at 15c to pi/2 at 30c, then held. Returned as (times, row-major values) of centre, scale, angle.
pub fn seed_keyframes(dim: usize, time_scale: f64) -> [(Vec<f64>, Vec<f64>); 3] {
    let c = time_scale;
    let mut center = vec![0.0; 2 * dim];
    center[0] = -4.0;
    center[dim] = FAR - 4.0;
    let mut scale = vec![1.0; 2 * dim];
    scale[dim] = 2.0;
    scale[dim + 1] = 0.5;
    [
        (vec![0.0, FAR * c], center),
        (vec![0.0, SEED_KNOTS[0] * c], scale),
        (vec![SEED_KNOTS[0] * c, SEED_KNOTS[1] * c], vec![0.0, std::f64::consts::FRAC_PI_2]),
    ]
}

/// [`seed_keyframes`] as a [`Motion`].
pub fn seed_motion<const D: usize>(time_scale: f64) -> Result<Motion<D>> {
    let [(ct, cv), (st, sv), (at, av)] = seed_keyframes(D, time_scale);
    Motion::new(
        Keyframes::new("motion.center", ct, cv, D)?,
        Keyframes::new("motion.scale", st, sv, D)?,
        Keyframes::new("motion.angle", at, av, 1)?,
    )
}

/// The largest jitter of [`lattice`], per axis: lattice neighbours (spacing 1) start at least
/// 1 - 2 sqrt(dim) 0.05 >= 0.82 apart, far from min_distance = 0.4 where the repulsion is stiff.
pub const LATTICE_JITTER: f64 = 0.05;

/// splitmix64: a fixed, portable stream of 64-bit numbers (the jitter must be the same everywhere).
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// n positions (row-major (n, dim)) on a lattice of spacing 1 centred at x_o(0) = (-4, 0(, 0)), the last
/// axis fastest, each coordinate jittered uniformly in [-0.05, 0.05) by splitmix64 seeded with `seed`.
pub fn lattice(n: usize, dim: usize, seed: u64) -> Result<Vec<f64>> {
    let side = (n as f64).powf(1.0 / dim as f64).round() as usize;
    let side = if side.pow(dim as u32) < n { side + 1 } else { side };
    let half = (side as f64 - 1.0) / 2.0;
    let mut out = crate::error::filled("the lattice", n * dim, 0.0)?;
    let mut state = seed;
    for (k, x) in out.chunks_exact_mut(dim).enumerate() {
        let mut rest = k;
        for c in (0..dim).rev() {
            let unit = (splitmix64(&mut state) >> 11) as f64 / (1u64 << 53) as f64;
            x[c] = (rest % side) as f64 - half + LATTICE_JITTER * (2.0 * unit - 1.0);
            rest /= side;
        }
        x[0] -= 4.0;
    }
    Ok(out)
}

/// The radius D = 0.75 n^(1/dim) of the mission's Ball: the lattice's corners start inside it.
pub fn mission_radius(n: usize, dim: usize) -> f64 {
    0.75 * (n as f64).powf(1.0 / dim as f64)
}

/// The mission's time scale c = max(1, D/4): the seed's motion slowed c-fold, so that a robot at the
/// edge of a Ball of radius D is asked for the speeds of the seed's (D = 4) at most.
pub fn mission_time_scale(n: usize, dim: usize) -> f64 {
    (mission_radius(n, dim) / 4.0).max(1.0)
}

/// The mission preset of `regiontrack.scenarios.swarm(n, dim, seed)`: [`lattice`] positions at rest in
/// Ball([`mission_radius`]) carried by the seed's motion slowed [`mission_time_scale`]-fold, k_g =
/// 0.2 (4/D)^2, the seed's other gains, plant and initial estimates.
pub fn swarm<const D: usize>(n: usize, seed: u64) -> Result<Simulation<D>> {
    let positions = lattice(n, D, seed)?;
    let agents: Vec<AgentState<D>> = positions
        .chunks_exact(D)
        .map(|x| AgentState {
            x: SVector::from_column_slice(x),
            v: SVector::zeros(),
            theta_hat: Vector2::new(0.5, 0.0),
            beta_hat: 0.0,
            delta: 10.0,
        })
        .collect();
    let radius = mission_radius(n, D);
    let gains = Gains { k_g: 0.2 * (4.0 / radius).powi(2), ..Gains::SEED };
    let plant = PlantParams::mass_damper(1.0, 0.5, 0.1, 1.0);
    let region = Region::new(vec![Shape::ball(radius, SVector::zeros())?], seed_motion(mission_time_scale(n, D))?)?;
    let params = AgentParams::from_rows(&[gains], &[plant])?;
    let uniform = |name: &str| params.column(name).cloned().expect("a known parameter");
    let columns = AgentParams::NAMES.iter().map(|name| uniform(name)).collect();
    let closed_loop = ClosedLoop::new(
        region,
        RegionPotential::LogCosh,
        CollisionPotential::new(0.5, 1.0, 0.4)?,
        AgentParams::new(columns, n)?,
        n,
    )?;
    Simulation::new(closed_loop, agents)
}
