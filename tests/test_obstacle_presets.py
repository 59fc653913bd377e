"""The obstacle presets: the doorway (2-D) and the pillars (3-D) run collision-free with the
obstacle term active and end with the swarm inside, past the obstacles."""
import numpy as np
import pytest

import regiontrack as rt


def robots_in_range(result, scenario):
    """How many robots came within obstacle_range of an obstacle at some recorded step."""
    x = result.x.reshape(-1, scenario.dim)
    d = np.min([o.distance(x) for o in scenario.obstacles], axis=0).reshape(result.x.shape[:2])
    return int(np.sum(d.min(axis=0) < scenario.obstacle_range)), float(d.min())


def test_the_doorway_preset_squeezes_the_swarm_through_the_gap():
    sc = rt.scenarios.doorway()
    assert sc.n_agents == 49 and len(sc.obstacles) == 2
    res = rt.simulate(sc, t_end=rt.scenarios.DOORWAY_T_END, dt=0.01, record_every=50)
    assert res.complete
    active, recorded_min = robots_in_range(res, sc)
    assert active >= 5, "the walls should act on the robots at the region's edge"
    assert sc.clearance < res.closest_obstacle_distance < sc.obstacle_range
    assert res.closest_obstacle_distance <= recorded_min
    assert res.closest_obstacle in (0, 1) and 0 <= res.closest_obstacle_robot < 49
    assert res.inside_fraction[-1] >= 0.9
    wall_x = sc.obstacles[0].a[0]
    assert np.all(res.x[-1][:, 0] > wall_x + sc.obstacle_range), "every robot ends past the walls"


def test_the_doorway_without_the_obstacle_term_collides_with_a_wall():
    # The same mission with k_o = 0: the robots at the squeezed region's edge graze the walls.
    with pytest.raises(rt.CollisionError, match="from obstacle [01]"):
        rt.simulate(rt.scenarios.doorway(k_o=0.0, clearance=0.3, obstacle_range=0.6),
                    t_end=rt.scenarios.DOORWAY_T_END, dt=0.01, record_every=1000)


@pytest.mark.slow
def test_the_pillars_preset_goes_round_the_pillars():
    sc = rt.scenarios.pillars_3d()
    assert sc.dim == 3 and len(sc.obstacles) == 3
    res = rt.simulate(sc, t_end=rt.scenarios.PILLARS_T_END, dt=0.01, record_every=100)
    active, _ = robots_in_range(res, sc)
    assert active >= 20
    assert sc.clearance < res.closest_obstacle_distance < sc.obstacle_range
    assert res.inside_fraction[-1] >= 0.9
    assert np.all(res.x[-1][:, 0] > 9.0 + 0.3)
