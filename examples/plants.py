"""The seed's controller on the robots of its eq. (1) beyond Appendix C (regiontrack.plants):

- a 2-D swarm of ground robots driving over hills (`scenarios.paper_hills()`, a `Terrain` with
  M(x) = m (I + grad h grad h^T)), and
- a 3-D swarm of aerial robots under gravity with quadratic drag (`scenarios.paper_aerial()`, a
  `MassDamper(drag=True, gravity=(0, 0, -9.81))`), whose law compensates gravity through the mass
  estimate.

For each: V(0) and V(end), the closest pair (m, in T-space) against min_distance, the peak input and
the final estimates by name. Writes plants_<name>_estimates.png (the estimates' mean over robots).

    PYTHONPATH=python python examples/plants.py [--t-end 40]
"""
from __future__ import annotations

import argparse

import regiontrack as rt


def report(name: str, sc: rt.Scenario, t_end: float) -> None:
    res = rt.simulate(sc, t_end=t_end, dt=0.01, record_every=10, record=("x", "tau", "theta_hat"))
    print(f"{name}: {sc!r}")
    print(f"  V(0) = {res.lyapunov[0]:.6g}, V({t_end:g}) = {res.lyapunov[-1]:.6g}; closest pair "
          f"{res.info['closest_distance']:.3f} m (min_distance {sc.min_distance:g} m); peak |tau| "
          f"{res.info['peak_tau']:.3f} N")
    final = res.theta_hat[-1].mean(axis=0)
    truth = sc.theta().mean(axis=0)
    for k, label in enumerate(sc.parameter_names):
        print(f"  {label}_hat: mean {final[k]:.4f} (true {truth[k]:.4f})")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - matplotlib is an optional extra
        return
    fig, ax = plt.subplots()
    for k, label in enumerate(sc.parameter_names):
        ax.plot(res.t, res.theta_hat[:, :, k].mean(axis=1), label=f"{label} estimate (mean)")
        ax.axhline(truth[k], ls="--", lw=0.8, color=ax.lines[-1].get_color())
    ax.set_xlabel("t (s)")
    ax.set_title(f"{name}: estimates (dashed: true values)")
    ax.legend()
    fig.savefig(f"plants_{name}_estimates.png", dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-end", type=float, default=40.0)
    args = parser.parse_args()
    report("hills", rt.scenarios.paper_hills(), args.t_end)
    report("aerial", rt.scenarios.paper_aerial(), args.t_end)


if __name__ == "__main__":
    main()
