"""Theorem 1 made visible: V (B5) does not rise between keyframe knots."""
import numpy as np
import pytest

import regiontrack as rt


def rises_between_knots(sc, t_end, dt, every):
    res = rt.simulate(sc, t_end, dt, record_every=every, record=("x",))
    knots = sc.region.motion.knots()
    # A sample interval that contains a knot may jump (s depends on A'); elsewhere V' <= 0.
    spans_knot = np.array([np.any((knots > a) & (knots <= b)) for a, b in zip(res.t[:-1], res.t[1:])])
    return res, np.diff(res.lyapunov)[~spans_knot], spans_knot


@pytest.mark.parametrize("potential", ["logcosh", "quadratic"])
def test_lyapunov_does_not_rise_between_knots_on_the_seed_run(potential):
    sc = rt.scenarios.paper_2d(potential=potential)
    res, rises, spans_knot = rises_between_knots(sc, 40.0, 0.01, 5)
    V = res.lyapunov
    assert np.all(np.isfinite(V)) and V[0] > 0
    assert spans_knot.sum() >= 2  # the run does cross T1 = 15 and T2 = 30
    # Only integration error may make V rise: the Hessians of the potentials jump where a
    # constraint or a pair's range is crossed, so RK4 is first order there (see the next test).
    assert rises.max() <= 1e-6 * V[0], rises.max()
    assert V[-1] < 0.5 * V[0]  # and it falls substantially


def test_lyapunov_rises_are_integration_error_and_shrink_with_dt():
    sc = rt.scenarios.paper_2d()
    worst = [rises_between_knots(sc, 36.0, dt, int(round(0.05 / dt)))[1].max() for dt in (0.01, 0.005)]
    assert worst[1] < 0.7 * worst[0], worst


def test_lyapunov_matches_its_definition_at_a_state():
    sc = rt.scenarios.paper_2d()
    sim = rt.Simulation(sc)
    state = sim.state()
    terms = sim.evaluate(0.0, **state)
    s2 = np.sum(terms.s ** 2, axis=1)
    theta = np.column_stack([sc.mass, sc.damping])
    beta = sc.disturbance_amplitude * np.sqrt(2)
    expected = np.sum(0.5 * sc.mass * s2 + np.sum((state["theta_hat"] - theta) ** 2, axis=1) / (2 * sc.k_theta)
                      + sc.alpha * terms.region_energy + (state["beta_hat"] - beta) ** 2 / (2 * sc.k_beta)
                      + state["delta"] / sc.k_delta)
    # The seed grid starts with no pair inside the sensing range (spacing 1.5 > R = 1): U = 0.
    assert sim.lyapunov(0.0, **state) == pytest.approx(expected, rel=1e-12)
