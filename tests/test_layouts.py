"""Every plant's theta is stored in exactly its p slots (the compiled layouts of
rust/src/bindings/mod.rs): no state or integrator buffer carries unused slots."""
from __future__ import annotations

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import _core
from regiontrack.plants import MassDamper, Terrain

HILLS = [(0.6, (-1.0, 0.5), 1.2)]
PLANTS = [
    (MassDamper(), (2, 3), 2),
    (MassDamper(gravity=(0.0, -9.81)), (2,), 2),
    (MassDamper(gravity=(0.0, 0.0, -9.81)), (3,), 2),
    (Terrain(HILLS), (2,), 2),
    (MassDamper(drag=True), (2, 3), 3),
    (MassDamper(per_axis=True), (2, 3), "2n"),
    (MassDamper(per_axis=True, drag=True), (2, 3), "3n"),
    (MassDamper(per_axis=True, drag=True, gravity=(0.0, -9.81)), (2,), "3n"),
]


@pytest.mark.parametrize("plant,dims,p", PLANTS, ids=[f"{pl!r}" for pl, _, _ in PLANTS])
def test_every_plant_is_stored_in_its_p_slots(plant, dims, p):
    for dim in dims:
        count = {"2n": 2 * dim, "3n": 3 * dim}.get(p, p)
        assert len(plant.parameter_names(dim)) == count
        assert _core.theta_slots(plant.core_spec(), dim) == count


def test_a_plant_that_does_not_exist_is_a_value_error_naming_it():
    with pytest.raises(ValueError, match="hills"):
        _core.theta_slots(Terrain(HILLS).core_spec(), 3)
    with pytest.raises(ValueError, match="gravity"):
        _core.theta_slots(MassDamper(gravity=(0.0, -9.81)).core_spec(), 3)


@pytest.mark.parametrize("dim", [2, 3])
def test_each_layout_runs_and_reports_p_columns(dim):
    sc0 = rt.scenarios.swarm(30, dim, 0)
    for plant in (MassDamper(drag=True), MassDamper(per_axis=True), MassDamper(per_axis=True, drag=True)):
        sc = sc0.replace(plant=plant)
        p = len(sc.parameter_names)
        res = rt.simulate(sc, 0.2, 0.01, record=("theta_hat",))
        assert res.theta_hat.shape == (len(res.t), sc.n_agents, p)
        np.testing.assert_array_equal(res.theta_hat[0], sc.theta_hat0())
        live = rt.SwarmController(sc)
        assert live.estimates()["theta_hat"].shape == (sc.n_agents, p)
