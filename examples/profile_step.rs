//! Runs RK4 steps of a large swarm for profiling:
//! `cargo run --release --example profile_step -- N STEPS DIM [scalar|baseline|avx2|avx512]`.
use regiontrack::presets::swarm;
use regiontrack::{Fields, Plan};

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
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
            let built = started.elapsed();
            sim.run(Plan::new(steps as f64 * 0.01, 0.01, usize::MAX, Fields::NONE).unwrap()).unwrap();
            let ran = started.elapsed() - built;
            println!(
                "N={n} dim={} steps={steps} path={}: build {:.3} s, run {:.3} s, {:.3e} agent-steps/s, {} neighbour builds",
                $d,
                regiontrack::lanes::cpu_path().name(),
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
