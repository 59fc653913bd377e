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


@pytest.fixture(scope="module")
def doorway_run():
    return rt.simulate(rt.scenarios.doorway(), t_end=12.0, dt=0.02, record_every=50)


def test_the_trajectory_figures_draw_the_obstacles(doorway_run):
    pytest.importorskip("matplotlib")
    from regiontrack import plot

    fig = plot.trajectories(doorway_run)
    ax = [a for a in fig.axes if a.get_label() != "<colorbar>"][0]
    patches = [p for p in ax.patches if p.get_gid() == "obstacle"]
    assert len(patches) == 2  # one filled outline per wall
    for patch, wall in zip(patches, doorway_run.scenario.obstacles):
        xy = patch.get_xy()
        # The outline is the wall's boundary: at distance 0 from it, and its radius from its axis.
        np.testing.assert_allclose(wall.distance(xy), 0.0, atol=1e-9)
        assert np.abs(xy[:, 0] - wall.a[0]).max() == pytest.approx(wall.radius, rel=1e-6)


def test_the_viewer_embeds_the_obstacles(doorway_run, tmp_path):
    import base64
    import json
    import re

    from regiontrack import viewer

    page = open(viewer.to_html(doorway_run, tmp_path / "door.html"), encoding="utf-8").read()
    blob = re.search(r'id="rt-obstacles"[^>]*>([^<]*)<', page)
    assert blob is not None
    points = np.frombuffer(base64.b64decode(blob.group(1).strip()), "<f4").reshape(-1, 2).astype(float)
    points = points[np.isfinite(points).all(axis=1)]
    walls = doorway_run.scenario.obstacles
    np.testing.assert_allclose(np.min([w.distance(points) for w in walls], axis=0), 0.0, atol=1e-5)
    assert json.loads(re.search(r'id="rt-meta"[^>]*>([^<]*)<', page).group(1))["dim"] == 2
    # A scenario without obstacles has no such blob.
    plain = rt.simulate(rt.scenarios.paper_2d(), t_end=0.1, dt=0.02)
    assert 'id="rt-obstacles"' not in open(viewer.to_html(plain, tmp_path / "plain.html"), encoding="utf-8").read()
