//! Runs RK4 steps of a large swarm for profiling:
//! `cargo run --release --example profile_step -- N STEPS DIM [scalar|baseline|avx2|avx512] [shuffled]
//! [fixed-slots] [evaluate]`. `shuffled` gives the preset's robots in a random order (no locality in
//! the input); `fixed-slots` turns the engine's renumbering at neighbour rebuilds off; `evaluate` runs
//! STEPS evaluations of the law at the start state (`Simulation::evaluate`) instead of RK4 steps.
use regiontrack::presets::swarm;
use regiontrack::{Fields, Plan, Simulation};

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut flag = |name: &str| {
        let found = args.iter().any(|a| a == name);
        args.retain(|a| a != name);
        found
    };
    let (shuffled, fixed_slots, evaluate) = (flag("shuffled"), flag("fixed-slots"), flag("evaluate"));
    if let Some(path) = args.get(3) {
        regiontrack::lanes::set_cpu_path(regiontrack::lanes::CpuPath::from_name(path).expect("a CPU path")).unwrap();
        args.truncate(3);
    }
    let args: Vec<usize> = args.iter().map(|a| a.parse().expect("integer arguments")).collect();
    let (n, steps, dim) = (
        args.first().copied().unwrap_or(100_000),
        args.get(1).copied().unwrap_or(20),
        args.get(2).copied().unwrap_or(2),
    );
    let started = std::time::Instant::now();
    macro_rules! go {
        ($d:literal) => {{
            let mut sim = swarm::<$d>(n, 0).expect("a valid preset");
            if shuffled {
                // A fixed Fisher-Yates shuffle (splitmix64) of the robots; the preset's parameters
                // are the same for every robot.
                let mut state = sim.state().to_vec();
                let mut s = 0x9e37_79b9_7f4a_7c15u64;
                for k in (1..state.len()).rev() {
                    state.swap(k, (regiontrack::presets::splitmix64(&mut s) % (k as u64 + 1)) as usize);
                }
                sim = Simulation::new(sim.closed_loop().clone(), state).expect("the shuffled preset");
            }
            sim.set_renumbering(!fixed_slots);
            let built = started.elapsed();
            if evaluate {
                let state = sim.state().to_vec();
                for _ in 0..steps {
                    std::hint::black_box(sim.evaluate(0.0, &state).unwrap());
                }
            } else {
                sim.run(Plan::new(steps as f64 * 0.01, 0.01, usize::MAX, Fields::NONE).unwrap()).unwrap();
            }
            let ran = started.elapsed() - built;
            println!(
                "N={n} dim={} steps={steps} path={}{}{}{}: build {:.3} s, run {:.3} s, {:.3e} agent-steps/s, {} neighbour builds",
                $d,
                regiontrack::lanes::cpu_path().name(),
                if shuffled { " shuffled" } else { "" },
                if fixed_slots { " fixed-slots" } else { "" },
                if evaluate { " evaluations" } else { "" },
                built.as_secs_f64(),
                ran.as_secs_f64(),
                (n * steps) as f64 / ran.as_secs_f64(),
                sim.neighbour_builds()
            );
        }};
    }
    if dim == 3 {
        go!(3)
    } else {
        go!(2)
    }
}
