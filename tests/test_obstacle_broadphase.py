"""A room of many obstacles (the core sums over the few near each robot through parry's BVH, the
reference over every obstacle): the obstacle terms, the closed-loop terms, a trajectory and the run's
closest approach against tests/reference.py, and a run that does not depend on the thread count."""
import os
import subprocess
import sys
import textwrap
import zlib

import numpy as np

import reference as ref
import regiontrack as rt
from regiontrack import obstacles as ob
from test_against_reference import assert_close, heterogeneous_scenario
from test_determinism import assert_identical
from test_obstacle_law import assert_terms_match_reference, random_states

SPACING = 1.3  # the test swarm's lattice (test_against_reference.heterogeneous_scenario)


def pillars(columns=20, rows=10):
    """columns x rows pillars of three kinds, centred between the test swarm's lattice points (the
    swarm sits around x = -4 on a lattice of spacing 1.3): each robot has four within 1 m."""
    out = []
    for i in range(columns):
        for j in range(rows):
            c = np.array([-4.0 + SPACING * (i - (columns - 1) / 2), SPACING * (j - (rows - 1) / 2)])
            kind = (i + j) % 3
            if kind == 0:
                out.append(ob.Sphere(0.15, c))
            elif kind == 1:
                out.append(ob.Box([0.12, 0.1], c, angle=0.3 * i - 0.2 * j))
            else:
                out.append(ob.Capsule(c - [0.05, 0.02], c + [0.05, 0.02], 0.1))
    return out


def pillar_scenario(seed=0, n=None):
    rng = np.random.default_rng(zlib.crc32(f"pillars-{seed}".encode()))
    sc = heterogeneous_scenario(2, "logcosh", "ball", rng, n=n)
    return sc.replace(obstacles=pillars(), k_o=0.05, obstacle_range=1.0, clearance=0.05), rng


def test_the_obstacle_terms_among_200_pillars_match_the_sum_over_every_obstacle():
    obstacles = pillars()
    assert len(obstacles) == 200
    rng = np.random.default_rng(7)
    x = rng.uniform([-18.0, -8.0], [10.0, 8.0], (4000, 2))
    # Points farther out too (in range of no pillar), and none within a clearance.
    x = np.concatenate([x, rng.uniform(-60.0, 60.0, (200, 2))])
    x = x[np.min([o.distance(x) for o in obstacles], axis=0) > 0.06]
    potential = dict(k_o=0.05, obstacle_range=1.0, clearance=0.05)
    u, gradient, hessian = ob.potential_terms(obstacles, x, **potential)
    ref_u, ref_gradient, ref_hessian = ref.obstacle_terms([o.to_dict() for o in obstacles], x, **potential)
    in_range = np.sum(np.stack([o.distance(x) for o in obstacles]) < 1.0, axis=0)
    assert (in_range >= 4).sum() > 200 and (in_range == 0).sum() > 100
    np.testing.assert_allclose(u, ref_u, rtol=1e-9, atol=1e-300)
    assert_close(gradient, ref_gradient, 1e-9, "sum of dU_O/dx")
    assert_close(hessian, ref_hessian, 1e-9, "sum of d2U_O/dx2")
    assert np.all(u[in_range == 0] == 0.0) and np.all(gradient[in_range == 0] == 0.0)


def test_terms_among_200_pillars_match_the_reference_at_random_states():
    sc, rng = pillar_scenario()
    sim = rt.Simulation(sc)
    for t, state in random_states(sc, rng, 3):
        expected = ref.evaluate(sc, t, *state)
        assert_terms_match_reference(sim.evaluate(t, *state), expected, t)
        assert np.count_nonzero(np.any(expected["obstacle"] != 0, axis=1)) == sc.n_agents


def test_a_run_among_200_pillars_matches_the_reference_trajectory_and_its_closest_approach():
    sc, _ = pillar_scenario(n=12)
    result = rt.simulate(sc, t_end=0.5, dt=0.01, record_every=10)
    expected = ref.rk4(sc, 0.5, 0.01, record_every=10)
    for name in ("x", "v", "tau", "zeta", "theta_hat", "beta_hat"):
        assert_close(getattr(result, name), expected[name], 1e-9, name)
    x = result.x.reshape(-1, 2)
    distances = np.stack([o.distance(x) for o in sc.obstacles])
    # The recorded steps are some of the steps the run-wide extreme is taken over.
    assert sc.clearance < result.closest_obstacle_distance <= distances.min() + 1e-15
    assert result.closest_obstacle_distance < sc.obstacle_range


def test_the_closest_approach_beyond_the_range_is_the_nearest_of_every_obstacle():
    # The swarm far from every pillar: no obstacle term, but the nearest pillar is still reported.
    sc, _ = pillar_scenario(n=6)
    far = sc.replace(obstacles=[ob.Sphere(0.15, np.asarray(o.to_dict().get("center", o.to_dict().get("a")))
                                          + [0.0, 40.0]) for o in sc.obstacles])
    result = rt.simulate(far, t_end=0.2, dt=0.01, record_every=1)
    x = result.x.reshape(-1, 2)
    distances = np.stack([o.distance(x) for o in far.obstacles])
    assert result.closest_obstacle_distance > far.obstacle_range
    assert result.closest_obstacle_distance <= distances.min() + 1e-15
    assert np.isclose(result.closest_obstacle_distance, distances.min(), rtol=1e-3)
    step = np.unravel_index(np.argmin(distances), distances.shape)[1]
    assert result.closest_obstacle == int(np.argmin(distances[:, step]))


CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    import regiontrack as rt
    sc = rt.scenarios.swarm(3000)
    x = sc.positions
    # Pillars at the centres of every sixth robot's lattice cell, clear of every robot.
    centres = [c for c in x[::6] + 0.5 if np.min(np.linalg.norm(x - c, axis=1)) > 0.55]
    pillars = [rt.obstacles.Sphere(0.1, c) if k % 2 else rt.obstacles.Box([0.08, 0.06], c, angle=0.1 * k)
               for k, c in enumerate(centres)]
    sc = sc.replace(obstacles=pillars, k_o=0.5, obstacle_range=0.6, clearance=0.1)
    rt.simulate(sc, 0.2, 0.01, record_every=4).save(sys.argv[1])
""")


def test_a_run_among_hundreds_of_pillars_does_not_depend_on_the_thread_count(tmp_path):
    for threads in (1, 2):
        env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
        # The timeout guards against a hang, not a speed limit.
        subprocess.run([sys.executable, "-c", CHILD, str(tmp_path / f"{threads}.npz")], env=env, check=True,
                       timeout=900)
    one, two = rt.load(tmp_path / "1.npz"), rt.load(tmp_path / "2.npz")
    assert len(one.scenario.obstacles) > 300
    assert one.closest_obstacle_distance < one.scenario.obstacle_range
    assert_identical(one, two)
