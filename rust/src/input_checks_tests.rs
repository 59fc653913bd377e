//! Property tests of the input checks of the public Rust API: every constructor, fed wild floats
//! (NaN, +-inf, +-0, subnormals, 1e308), wrong lengths and odd counts, returns `Ok` exactly when the
//! input is valid and an `InvalidArgument` naming the argument otherwise, and never panics. A tiny
//! closed loop built from such inputs either runs, stops with a collision / non-finite error keeping
//! a finite state and a finite recording, or is refused for its memory before its first step.

use crate::*;
use nalgebra::{SVector, Vector2};
use proptest::prelude::*;

/// Floats that break naive code: every class of f64 plus the usual suspects, and some ordinary ones.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => any::<f64>(),
        3 => prop::sample::select(vec![
            0.0, -0.0, 1.0, -1.0, 0.5, 2.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MAX, f64::MIN,
            f64::MIN_POSITIVE, 5e-324, -5e-324, 1e308, -1e308, 1e-300, 1e154, 1e-154,
        ]),
        4 => -10.0..10.0f64,
    ]
}

/// Mostly sensible, sometimes wild: so a run gets going often enough to be tested.
fn mostly(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    prop_oneof![6 => lo..hi, 1 => wild()]
}

/// The core's input bound: finite with |v| <= 1e100 (`error::MAGNITUDE`).
fn finite(v: f64) -> bool {
    v.abs() <= 1e100
}

/// An `InvalidArgument` whose message names the argument and says what was expected and given.
fn assert_named(e: &Error) {
    match e {
        Error::InvalidArgument { name, expected, got } => {
            assert!(!name.is_empty() && !expected.is_empty() && !got.is_empty(), "{e:?}");
            let text = e.to_string();
            assert!(text.starts_with(name.as_str()) && text.contains("expected") && text.contains("got"), "{text}");
        }
        other => panic!("expected InvalidArgument, got {other:?}"),
    }
}

fn check<T: std::fmt::Debug>(result: Result<T>, valid: bool) {
    match (&result, valid) {
        (Ok(_), true) => {}
        (Err(e), false) => assert_named(e),
        _ => panic!("valid = {valid} but got {result:?}"),
    }
}

fn vector<const D: usize>(v: &[f64]) -> SVector<f64, D> {
    SVector::from_fn(|k, _| v[k])
}

/// `cases` cases drawn from a fixed seed: the same inputs on every run, so that CI never fails by
/// chance (a new seed is a deliberate change; failures found are kept in proptest-regressions/).
fn fixed(cases: u32) -> ProptestConfig {
    ProptestConfig { cases, rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_2026), ..ProptestConfig::default() }
}

proptest! {
    #![proptest_config(fixed(400))]

    #[test]
    fn keyframes_accept_exactly_valid_input(
        times in prop::collection::vec(wild(), 0..5),
        sorted in any::<bool>(),
        values in prop::collection::vec(wild(), 0..10),
        width in 0usize..4,
        t in wild(),
    ) {
        let mut times = times;
        if sorted {
            times.sort_by(f64::total_cmp);
        }
        let valid = !times.is_empty()
            && width > 0
            && values.len() == times.len() * width
            && times.iter().all(|&t| finite(t))
            && times.windows(2).all(|w| w[1] > w[0])
            && values.iter().all(|&v| finite(v))
            && (0..times.len().saturating_sub(1)).all(|k| (0..width).all(|c| {
                finite((values[(k + 1) * width + c] - values[k * width + c]) / (times[k + 1] - times[k]))
            }));
        let result = Keyframes::new("kf", times, values, width);
        if let Ok(kf) = &result {
            // Sampling anywhere, NaN included, never panics.
            let (mut value, mut rate) = (vec![0.0; width], vec![0.0; width]);
            kf.sample(t, &mut value, &mut rate);
        }
        check(result, valid);
    }

    #[test]
    fn motion_checks_widths_and_scales(
        center_width in 1usize..4, scale_width in 1usize..4, angle_width in 1usize..3,
        scale in prop::collection::vec(wild(), 3),
    ) {
        let scale_ok = scale.iter().all(|&s| finite(s));
        let scale_values: Vec<f64> = if scale_ok { scale[..scale_width].to_vec() } else { vec![1.0; scale_width] };
        let positive = scale_values.iter().all(|&s| (1e-30..=1e30).contains(&s));
        let motion = Motion::<2>::new(
            Keyframes::constant(&vec![0.0; center_width]),
            Keyframes::new("scale", vec![0.0], scale_values, scale_width).unwrap(),
            Keyframes::constant(&vec![0.0; angle_width]),
        );
        check(motion, center_width == 2 && scale_width == 2 && angle_width == 1 && positive);
    }

    #[test]
    fn shapes_accept_exactly_valid_input(a in wild(), b in wild(), c in prop::collection::vec(wild(), 3), m in prop::collection::vec(wild(), 3)) {
        let all_finite = |v: &[f64]| v.iter().all(|&x| finite(x));
        let positive = |x: f64| (1e-100..=1e100).contains(&x);
        check(Shape::<3>::ball(a, vector(&c)), positive(a) && a <= 1e50 && all_finite(&c));
        check(
            Shape::<2>::ellipsoid(vector(&m), vector(&c)),
            m[..2].iter().all(|&x| (1e-50..=1e50).contains(&x)) && all_finite(&c[..2]),
        );
        check(Shape::<3>::ring(a, b, vector(&c)), positive(a) && positive(b) && a < b && all_finite(&c));
        check(
            Shape::<3>::halfspace(vector(&m), a),
            m.iter().all(|&x| x.abs() <= 1e50) && m.iter().any(|&x| x != 0.0) && finite(a),
        );
    }

    #[test]
    fn collision_potential_accepts_exactly_valid_input(k_p in wild(), range in wild(), min_distance in wild()) {
        let positive = |x: f64| (1e-100..=1e100).contains(&x);
        let valid = finite(k_p) && k_p >= 0.0 && positive(range) && positive(min_distance) && min_distance < range;
        check(CollisionPotential::new(k_p, range, min_distance), valid);
    }

    #[test]
    fn potential_names(name in "[a-z]{0,10}") {
        check(RegionPotential::from_name(&name), name == "logcosh" || name == "quadratic");
    }

    #[test]
    fn plan_accepts_exactly_valid_input(t_end in wild(), dt in wild(), record_every in prop_oneof![Just(0usize), Just(usize::MAX), 1usize..10]) {
        let valid = (1e-100..=1e100).contains(&dt) && t_end.is_finite() && t_end >= 0.0 && (t_end / dt).round() <= 1e12 && record_every >= 1;
        check(Plan::new(t_end, dt, record_every, Fields::ALL), valid);
    }

    #[test]
    fn closed_loop_checks_every_gain_and_plant(
        gains in prop::collection::vec(wild(), 6),
        plant in prop::collection::vec(wild(), 4),
        n_gains in 0usize..3, n_plant in 0usize..3,
    ) {
        let g = Gains { k_g: gains[0], k_s: gains[1], k_theta: gains[2], k_beta: gains[3], k_delta: gains[4], alpha: gains[5], ..Gains::SEED };
        let p = PlantParams::mass_damper(plant[0], plant[1], plant[2], plant[3]);
        let valid = n_gains == n_plant
            && (n_gains == 0
                || (gains.iter().all(|&x| finite(x) && x >= 0.0)
                    && (1e-100..=1e100).contains(&p.mass()) && finite(p.damping()) && p.damping() >= 0.0
                    && finite(p.disturbance_amplitude) && finite(p.disturbance_frequency)));
        let region = Region::new(vec![Shape::ball(1.0, SVector::<f64, 2>::zeros()).unwrap()], Motion::fixed()).unwrap();
        let collision = CollisionPotential::new(0.5, 1.0, 0.4).unwrap();
        check(ClosedLoop::from_rows(region, RegionPotential::LogCosh, collision, &vec![g; n_gains], &vec![p; n_plant]), valid);
    }
}

/// Inputs of a tiny closed loop: positions, velocities and the scalar parameters.
#[derive(Debug, Clone)]
struct Tiny {
    x: Vec<f64>,
    v: Vec<f64>,
    scale_end: f64,
    radius: f64,
    k_g: f64,
    k_s: f64,
    mass: f64,
    delta: f64,
    dt: f64,
    t: f64,
    quadratic: bool,
}

fn tiny(n: usize, d: usize) -> impl Strategy<Value = Tiny> {
    (
        prop::collection::vec(mostly(-3.0, 3.0), n * d),
        prop::collection::vec(mostly(-1.0, 1.0), n * d),
        (mostly(0.1, 3.0), mostly(0.5, 4.0), mostly(0.0, 5.0), mostly(0.0, 5.0)),
        (mostly(0.1, 3.0), mostly(0.0, 20.0), mostly(0.001, 0.5), wild(), any::<bool>()),
    )
        .prop_map(|(x, v, (scale_end, radius, k_g, k_s), (mass, delta, dt, t, quadratic))| Tiny {
            x,
            v,
            scale_end,
            radius,
            k_g,
            k_s,
            mass,
            delta,
            dt,
            t,
            quadratic,
        })
}

fn build<const D: usize>(p: &Tiny) -> Result<Simulation<D>> {
    let motion = Motion::<D>::new(
        Keyframes::new("center", vec![0.0, 0.05], vec![0.0; 2 * D], D)?,
        Keyframes::new("scale", vec![0.0, 0.05], [vec![1.0; D], vec![p.scale_end; D]].concat(), D)?,
        Keyframes::new("angle", vec![0.0, 0.05], vec![0.0, 1.0], 1)?,
    )?;
    let region = Region::new(vec![Shape::ball(p.radius, SVector::zeros())?], motion)?;
    let n = p.x.len() / D;
    let gains =
        vec![Gains { k_g: p.k_g, k_s: p.k_s, k_theta: 0.1, k_beta: 0.1, k_delta: 0.5, alpha: 1.0, ..Gains::SEED }; n];
    let plant = vec![PlantParams::mass_damper(p.mass, 0.5, 0.1, 1.0); n];
    let potential = if p.quadratic { RegionPotential::Quadratic } else { RegionPotential::LogCosh };
    let closed_loop =
        ClosedLoop::from_rows(region, potential, CollisionPotential::new(0.5, 1.0, 0.4)?, &gains, &plant)?;
    let initial = (0..n)
        .map(|i| AgentState {
            x: SVector::from_column_slice(&p.x[i * D..(i + 1) * D]),
            v: SVector::from_column_slice(&p.v[i * D..(i + 1) * D]),
            theta_hat: Vector2::new(0.5, 0.0),
            beta_hat: 0.0,
            delta: p.delta,
        })
        .collect();
    Simulation::new(closed_loop, initial)
}

fn run_tiny<const D: usize>(p: &Tiny) {
    let mut sim = match build::<D>(p) {
        Ok(sim) => sim,
        Err(e) => return assert_named(&e),
    };
    // evaluate() at any time: terms or an error, never a panic.
    let state = sim.state().to_vec();
    match sim.evaluate(p.t, &state) {
        Ok(terms) => assert!(terms.iter().all(|t| t.tau.iter().all(|c| c.is_finite()))),
        Err(Error::InvalidArgument { .. } | Error::NonFinite { .. } | Error::Collision { .. }) => {}
        Err(e) => panic!("{e:?}"),
    }
    let Ok(plan) = Plan::new(0.1, p.dt, 1, Fields::ALL) else { return };
    let outcome = sim.run(plan).map(|_| ());
    match outcome {
        Ok(()) => assert!(sim.finished()),
        // A tiny dt asks for a recording of every one of its steps, more than memory holds: refused
        // before the first step, and nothing changed.
        Err(Error::OutOfMemory { .. }) => {
            assert_eq!(sim.step_index(), 0);
            assert_eq!(sim.state(), &state[..]);
            assert!(sim.recording().t.is_empty());
            return;
        }
        Err(Error::NonFinite { time, .. }) | Err(Error::Collision { time, .. }) => {
            assert!(time.is_finite());
            // Stopped: the state is finite and a second attempt fails the same way, cleanly.
            assert!(sim.state().iter().all(|a| a.is_finite()));
            let again = sim.run(plan).map(|_| ());
            assert!(matches!(again, Err(Error::NonFinite { .. }) | Err(Error::Collision { .. })), "{again:?}");
        }
        Err(e) => panic!("{e:?}"),
    }
    let r = sim.recording();
    assert!(r.x.iter().chain(&r.v).chain(&r.tau).chain(&r.zeta).all(|x| x.iter().all(|c| c.is_finite())));
    assert!(r.t.iter().all(|t| t.is_finite()));
}

proptest! {
    #![proptest_config(fixed(150))]

    #[test]
    fn tiny_runs_in_2d_end_in_a_result_or_a_clean_error(p in (1usize..6).prop_flat_map(|n| tiny(n, 2))) {
        run_tiny::<2>(&p);
    }

    #[test]
    fn tiny_runs_in_3d_end_in_a_result_or_a_clean_error(p in (1usize..6).prop_flat_map(|n| tiny(n, 3))) {
        run_tiny::<3>(&p);
    }
}

#[test]
fn simulation_rejects_empty_and_mismatched_swarms() {
    let region = Region::new(vec![Shape::ball(1.0, SVector::<f64, 2>::zeros()).unwrap()], Motion::fixed()).unwrap();
    let collision = CollisionPotential::new(0.5, 1.0, 0.4).unwrap();
    let g = Gains { k_g: 0.2, k_s: 1.0, k_theta: 0.1, k_beta: 0.1, k_delta: 0.5, alpha: 1.0, ..Gains::SEED };
    let p = PlantParams::mass_damper(1.0, 0.5, 0.1, 1.0);
    let agent = |x: f64| AgentState {
        x: SVector::<f64, 2>::new(x, 0.0),
        v: SVector::zeros(),
        theta_hat: Vector2::zeros(),
        beta_hat: 0.0,
        delta: 1.0,
    };
    let make = |n: usize| {
        ClosedLoop::from_rows(region.clone(), RegionPotential::LogCosh, collision, &vec![g; n], &vec![p; n]).unwrap()
    };
    assert_named(&Simulation::new(make(0), vec![]).unwrap_err());
    assert_named(&Simulation::new(make(2), vec![agent(0.0)]).unwrap_err());
    // Two agents at or inside min_distance in T-space at t = 0.
    let e = Simulation::new(make(2), vec![agent(0.0), agent(0.4)]).unwrap_err();
    assert_named(&e);
    assert!(e.to_string().contains("agents 0 and 1"), "{e}");
    let mut nan = agent(1.0);
    nan.delta = f64::NAN;
    assert_named(&Simulation::new(make(2), vec![agent(0.0), nan]).unwrap_err());
}

#[test]
fn keyframes_sample_at_non_finite_times_without_panicking() {
    let kf = Keyframes::new("kf", vec![0.0, 1.0, 2.0], vec![0.0, 1.0, 4.0], 1).unwrap();
    let (mut value, mut rate) = ([0.0], [0.0]);
    for t in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.0, 5e-324, f64::MAX] {
        kf.sample(t, &mut value, &mut rate);
        assert!(value[0].is_finite() && rate[0].is_finite(), "t = {t}");
    }
}
