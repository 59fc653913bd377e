"""Obstacles and crescents through every way in and out: TOML, dicts, saved results, checkpoints and
pickles."""
import pickle
import textwrap

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import _toml
from regiontrack import obstacles as ob


def small_room():
    """The seed's swarm with a post in its way and a wall behind it (the obstacle term acts within 3 s)."""
    return rt.scenarios.paper_2d().replace(obstacles=[ob.Sphere(0.3, [1.3, 0.75]),
                                                      ob.Capsule([-9.2, -3.0], [-9.2, 3.0], 0.1)])


def test_a_checkpoint_with_obstacles_continues_bitwise_and_keeps_the_closest_approach(tmp_path):
    sc = small_room()
    whole = rt.simulate(sc, t_end=3.0, dt=0.01, record_every=50)
    first = rt.Simulation(sc)
    first.run(2.5, 0.01, record_every=50)
    loaded = rt.Simulation.load(first.save(tmp_path / "room.rtck"))
    assert loaded.scenario == sc and loaded.scenario.obstacles == sc.obstacles
    rest = loaded.run(3.0, 0.01, record_every=50)
    np.testing.assert_array_equal(rest.x, whole.x)
    for key in ("closest_obstacle_distance", "closest_obstacle_time", "closest_obstacle_robot", "closest_obstacle"):
        assert rest.info[key] == whole.info[key], key
    # The closest approach came before the checkpoint: only the saved extreme can have reported it.
    assert whole.closest_obstacle_time < 2.5
    assert whole.closest_obstacle_distance < sc.obstacle_range


def test_results_and_pickles_keep_the_obstacles(tmp_path):
    sc = small_room()
    res = rt.simulate(sc, t_end=0.5, dt=0.01, record_every=10)
    back = rt.load(res.save(tmp_path / "room.npz"))
    assert back.scenario == sc and back.closest_obstacle == res.closest_obstacle
    sim = pickle.loads(pickle.dumps(rt.Simulation(sc)))
    assert sim.scenario.obstacles == sc.obstacles


def test_a_toml_scenario_has_obstacles_and_crescents(tmp_path):
    path = tmp_path / "room.toml"
    path.write_text(textwrap.dedent("""
        [scenario]
        k_o = 0.4
        obstacle_range = 0.7
        clearance = 0.12

        [agents]
        grid = { shape = [3, 3], spacing = 1.5, center = [0, 0] }

        [[region.shapes]]
        kind = "crescent"
        radius = 4.0
        hole_radius = 1.0
        hole_center = [3.5, 0]

        [[obstacles]]
        kind = "capsule"
        a = [6, 2.15]
        b = [6, 12]
        radius = 0.15

        [[obstacles]]
        kind = "box"
        half_extents = [0.5, 0.25]
        center = [-4, 3]
        angle = 0.3
    """))
    sc, run = _toml.load_scenario(path)
    assert sc.k_o == 0.4 and sc.obstacle_range == 0.7 and sc.clearance == 0.12
    assert sc.obstacles == (ob.Capsule([6, 2.15], [6, 12], 0.15), ob.Box([0.5, 0.25], [-4, 3], angle=0.3))
    assert isinstance(sc.region.shapes[0], rt.Crescent)
    rt.simulate(sc, t_end=0.2, dt=0.01)
    path.write_text(path.read_text().replace("angle = 0.3", "angle = true"))
    with pytest.raises(_toml.ScenarioFileError, match=r"\[\[obstacles\]\] #2"):
        _toml.load_scenario(path)
    path.write_text(path.read_text().replace('kind = "box"', 'kind = "torus"'))
    with pytest.raises(_toml.ScenarioFileError, match=r"\[\[obstacles\]\] #2.*'kind'"):
        _toml.load_scenario(path)


def test_the_crescent_is_a_registered_shape():
    crescent = rt.Crescent(4.0, hole_radius=1.5, hole_center=[3.0, 0.0])
    sc = rt.scenarios.paper_2d(region=rt.Region([crescent], rt.scenarios.seed_motion(2)))
    assert rt.Scenario.from_dict(sc.to_dict()) == sc
    res = rt.simulate(sc, t_end=1.0, dt=0.01, record_every=100)
    # The hole is part of the region's constraints: a robot in it violates the second one.
    T_hole = np.array([[3.0, 0.0]])
    assert crescent.constraints(T_hole)[0, 1] > 0
    assert np.isfinite(res.lyapunov).all()
