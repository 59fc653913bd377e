"""The seed's 2-D experiment (49 robots, Ball(4), 40 s, dt = 0.01 s) with its piecewise-linear motion
and with cubic keyframes through the same waypoints (`scenarios.seed_motion(2, interpolation="cubic")`):
how far V(t) rises inside the run and at the keyframe knots, and each run's peak input.

    PYTHONPATH=python python examples/cubic_seed.py

docs/motion.md section 5 gives its output.
"""
from __future__ import annotations

import numpy as np

import regiontrack as rt


def largest(values: np.ndarray, t: np.ndarray, where: np.ndarray) -> tuple[float, float]:
    """The largest of `values` where `where`, and its time."""
    k = int(np.argmax(np.where(where, values, -np.inf)))
    return float(values[k]), float(t[k])


def main() -> None:
    cubic = rt.Region([rt.Ball(4.0)], rt.scenarios.seed_motion(2, interpolation="cubic"))
    for label, sc in (("piecewise-linear", rt.scenarios.paper_2d()), ("cubic", rt.scenarios.paper_2d(region=cubic))):
        res = rt.simulate(sc, t_end=40.0, dt=0.01)
        rise, t_rise = largest(np.diff(res.lyapunov), res.t[1:], np.ones(len(res.t) - 1, bool))
        peak = res.tau_norm.max(axis=1)
        print(f"{label}: V(0) = {res.lyapunov[0]:.6g}, V(40) = {res.lyapunov[-1]:.6g}; largest rise of V in a step "
              f"{rise:.3g} at t = {t_rise:g} s")
        print(f"  peak input max_i |tau_i| {largest(peak, res.t, res.t >= 0)[0]:.4g} N at "
              f"t = {largest(peak, res.t, res.t >= 0)[1]:g} s")
        for lo, hi in ((5.0, 40.0), (14.0, 16.0), (29.0, 31.0)):
            value, at = largest(peak, res.t, (res.t >= lo) & (res.t <= hi))
            print(f"  peak input on [{lo:g}, {hi:g}] s: {value:.4g} N at t = {at:g} s")


if __name__ == "__main__":
    main()
