"""The TOML scenario reader: no silent type coercion (a boolean is not a number, 2.5 is not a count,
"1.5" is not a spacing), every error names its table and key, a grid too large for memory is a
MemoryError naming it, and a valid file gives the scenario its values describe."""
import math

import numpy as np
import pytest

import regiontrack as rt
from regiontrack._toml import ScenarioFileError, load_scenario

BASE = """
[scenario]
k_g = 0.3
[agents]
grid = { shape = [3, 2], spacing = 1.5, center = [-1, 0] }
[[region.shapes]]
kind = "ball"
radius = 4.0
[region.motion.center]
times = [0, 10]
values = [[0, 0], [5, 0]]
[region.motion.angle]
times = [0, 10]
values = [0, 90]
degrees = true
[run]
t_end = 5.0
dt = 0.01
record_every = 2
"""


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_valid_file_gives_the_scenario_it_describes(tmp_path):
    sc, run = load_scenario(write(tmp_path, BASE))
    assert run == {"t_end": 5.0, "dt": 0.01, "record_every": 2}
    assert type(run["record_every"]) is int
    assert sc.n_agents == 6 and sc.dim == 2
    # The grid: 3 x 2 robots 1.5 apart, centred at (-1, 0).
    np.testing.assert_allclose(sc.positions.mean(axis=0), [-1.0, 0.0])
    assert sorted(set(np.round(sc.positions[:, 0], 9))) == [-2.5, -1.0, 0.5]
    assert sc.k_g[0] == 0.3 and sc.region.shapes == [rt.Ball(4.0)]
    assert sc.region.motion.angle(10.0) == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(sc.region.motion.center(5.0), [2.5, 0.0])


def test_integral_floats_count_as_whole_numbers(tmp_path):
    sc, run = load_scenario(write(tmp_path, BASE.replace("shape = [3, 2]", "shape = [3.0, 2e0]")
                                  .replace("record_every = 2", "record_every = 2.0")))
    assert sc.n_agents == 6 and run["record_every"] == 2 and type(run["record_every"]) is int


# BASE's [agents] line.
GRID = "grid = { shape = [3, 2], spacing = 1.5, center = [-1, 0] }"
# (what replaces what in BASE, words the error must hold: the table and the key)
REFUSED = [
    ("degrees = true", 'degrees = "no"', ["[region.motion.angle]", "degrees"]),
    ("degrees = true", "degrees = 1", ["[region.motion.angle]", "degrees"]),
    ("shape = [3, 2]", "shape = [2.7, 3.9]", ["[agents] grid", "shape"]),
    ("shape = [3, 2]", "shape = [true, true, true]", ["[agents] grid", "shape"]),
    ("shape = [3, 2]", 'shape = "33"', ["[agents] grid", "shape"]),
    ("shape = [3, 2]", "shape = 7", ["[agents] grid", "shape"]),
    ("shape = [3, 2]", "shape = [3, 0]", ["[agents] grid", "shape"]),
    ("shape = [3, 2]", "shape = [3, 2, 2, 2]", ["[agents] grid", "shape"]),
    ("spacing = 1.5", "spacing = true", ["[agents] grid", "spacing"]),
    ("spacing = 1.5", 'spacing = "1.5"', ["[agents] grid", "spacing"]),
    ("spacing = 1.5", "spacing = -1.0", ["[agents] grid", "spacing"]),
    ("spacing = 1.5", "spacing = inf", ["[agents] grid", "spacing"]),
    ("center = [-1, 0]", "center = [-1, 0, 0]", ["[agents] grid", "center"]),
    ("center = [-1, 0]", 'center = ["-1", 0]', ["[agents] grid", "center"]),
    ("record_every = 2", "record_every = 2.5", ["[run]", "record_every"]),
    ("record_every = 2", "record_every = true", ["[run]", "record_every"]),
    ("record_every = 2", "record_every = 0", ["[run]", "record_every"]),
    ("t_end = 5.0", 't_end = "40"', ["[run]", "t_end"]),
    ("t_end = 5.0", "t_end = nan", ["[run]", "t_end"]),
    ("t_end = 5.0", "t_end = -1.0", ["[run]", "t_end"]),
    ("dt = 0.01", "dt = 0", ["[run]", "dt"]),
    ("dt = 0.01", "dt = false", ["[run]", "dt"]),
    ("values = [0, 90]", "values = [true, false]", ["[region.motion.angle]", "values"]),
    ("values = [0, 90]", 'values = ["0", "1.5"]', ["[region.motion.angle]", "values"]),
    ("values = [0, 90]", "values = [0, 90, 180]", ["[region.motion.angle]", "values"]),
    ("values = [[0, 0], [5, 0]]", "values = [[0, 0, 0], [5, 0, 0]]", ["[region.motion.center]", "values"]),
    ("values = [[0, 0], [5, 0]]", "values = [[0, true], [5, 0]]", ["[region.motion.center]", "values"]),
    ("times = [0, 10]\nvalues = [[0, 0]", "times = [10, 0]\nvalues = [[0, 0]", ["[region.motion.center]", "times"]),
    ("radius = 4.0", "radius = true", ["[[region.shapes]] #1", "radius"]),
    ("radius = 4.0", 'radius = "4"', ["[[region.shapes]] #1", "radius"]),
    ("radius = 4.0", "radius = 4.0\ncenter = [1, 2, 3]", ["[[region.shapes]] #1", "center"]),
    ("radius = 4.0", "radius = -4.0", ["[[region.shapes]] #1", "radius"]),
    ('kind = "ball"', 'kind = "torus"', ["[[region.shapes]] #1", "kind"]),
    ("k_g = 0.3", 'k_g = "0.3"', ["[scenario]", "k_g"]),
    ("k_g = 0.3", "k_g = true", ["[scenario]", "k_g"]),
    ("k_g = 0.3", "k_g = -0.3", ["[scenario]", "k_g"]),
    ("k_g = 0.3", "k_g = [0.1, 0.2]", ["[scenario]", "k_g"]),
    ("k_g = 0.3", "k_g = [[0.1]]", ["[scenario]", "k_g"]),
    ("k_g = 0.3", "potential = 3", ["[scenario]", "potential"]),
    ("k_g = 0.3", 'potential = "cubic"', ["[scenario]", "potential"]),
    ("k_g = 0.3", "gains = true", ["[scenario]", "gains"]),
    ("k_g = 0.3", "min_distance = 2.0", ["[scenario]", "min_distance"]),
    (GRID, "positions = [[0, 0], [1]]", ["[agents]", "positions"]),
    (GRID, "positions = [[0, true]]", ["[agents]", "positions"]),
    (GRID, "positions = [[0, 0, 0, 0]]", ["[agents]", "positions"]),
    (GRID,
     "grid = { shape = [3, 2] }\nvelocities = [[0, 0]]", ["[agents]", "velocities"]),
    (GRID, "grid = 5", ["[agents] grid"]),
    ("[run]", "[run]\nsteps = 3", ["[run]", "steps"]),
]


@pytest.mark.parametrize("old, new, words", REFUSED, ids=[r[1].replace("\n", " ") for r in REFUSED])
def test_coercions_are_refused_naming_the_table_and_key(tmp_path, old, new, words):
    assert old in BASE
    path = write(tmp_path, BASE.replace(old, new, 1), "bad_scenario.toml")
    with pytest.raises(ScenarioFileError) as info:
        load_scenario(path)
    text = str(info.value)
    assert "bad_scenario.toml" in text and all(w in text for w in words), text


def test_a_motion_that_is_not_a_table(tmp_path):
    no_motion = BASE[: BASE.index("[region.motion.center]")] + BASE[BASE.index("[run]"):]
    path = write(tmp_path, no_motion.replace("[[region.shapes]]", "[region]\nmotion = 5\n[[region.shapes]]"))
    with pytest.raises(ScenarioFileError, match=r"s\.toml: \[region\.motion\]: expected a table, got 5"):
        load_scenario(path)
    sc, _ = load_scenario(write(tmp_path, no_motion, "still.toml"))  # no motion: a region at rest
    np.testing.assert_array_equal(sc.region.motion.center(3.0), [0.0, 0.0])


@pytest.mark.parametrize("shape", ["[1e9, 1e9]", "[1000000000, 1000000000]", "[100000, 100000, 100000]"])
def test_a_huge_grid_is_a_memory_error_naming_the_key(tmp_path, shape):
    path = write(tmp_path, BASE.replace("shape = [3, 2]", f"shape = {shape}").replace("center = [-1, 0]",
                 "center = [0, 0, 0]" if shape.count(",") == 2 else "center = [-1, 0]"))
    with pytest.raises(MemoryError, match=r"\[agents\] grid shape.*robots") as info:
        load_scenario(path)
    assert "s.toml" in str(info.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(ScenarioFileError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioFileError, match="not valid TOML"):
        load_scenario(write(tmp_path, "[scenario\nk_g = "))
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe[scenario]")
    with pytest.raises(ScenarioFileError):
        load_scenario(tmp_path / "bin.toml")


# --- one decoder for the file and for a saved result ---------------------------------------------


def test_the_file_and_a_saved_result_are_decoded_by_scenario_from_dict(tmp_path, monkeypatch):
    seen = []
    decode = rt.Scenario.from_dict.__func__

    def spy(cls, d, place=None):
        seen.append(sorted(d))
        return decode(cls, d, place)

    monkeypatch.setattr(rt.Scenario, "from_dict", classmethod(spy))
    sc, _ = load_scenario(write(tmp_path, BASE))
    res = rt.simulate(sc, 0.02, 0.01)
    res.save(tmp_path / "r.npz")
    assert rt.load(tmp_path / "r.npz").scenario == sc
    assert len(seen) == 2 and all({"positions", "region", "k_g"} <= set(keys) for keys in seen)


@pytest.mark.parametrize("change, words", [
    (lambda d: d["region"]["shapes"][0].update(radius=True), ["region.shapes[0].radius", "expected a number"]),
    (lambda d: d["region"]["shapes"][0].update(radius="4"), ["region.shapes[0].radius", "expected a number"]),
    (lambda d: d["region"]["shapes"][0].update(radius=-4.0), ["region.shapes[0]", "radius"]),
    (lambda d: d["region"]["shapes"][0].update(center=[1, 2, 3]), ["region.shapes[0].center", "2 numbers"]),
    (lambda d: d["region"]["shapes"][0].update(colour="red"), ["region.shapes[0]", "colour"]),
    (lambda d: d["region"]["motion"].update(angle={"times": [0, 1], "values": [0, "1"]}),
     ["region.motion.angle.values[1]"]),
    (lambda d: d["region"]["motion"].update(center={"times": [1, 0], "values": [[0, 0], [1, 0]]}),
     ["region.motion.center", "increasing"]),
    (lambda d: d["region"].update(shapes=[]), ["region.shapes", "at least one"]),
    (lambda d: d.update(k_g=[[0.1]]), ["scenario.k_g[0]", "a number here"]),
    (lambda d: d.update(k_s=False), ["scenario.k_s", "expected numbers"]),
    (lambda d: d.update(k_s=-1.0), ["scenario.k_s", ">= 0"]),
    (lambda d: d.update(positions=[[0, 0], [1]]), ["scenario.positions", "rows"]),
    (lambda d: d.update(owner="me"), ["scenario", "owner"]),
    (lambda d: d.pop("region"), ["scenario", "'region'"]),
])
def test_scenario_from_dict_is_strict_and_names_the_place(change, words):
    sc, _ = load_scenario_text(BASE)
    d = sc.to_dict()
    assert rt.Scenario.from_dict(d) == sc  # the round trip
    change(d)
    with pytest.raises(ValueError) as info:
        rt.Scenario.from_dict(d)
    assert all(w in str(info.value) for w in words), str(info.value)


def test_degrees_and_a_missing_motion_decode_as_in_the_file():
    sc, _ = load_scenario_text(BASE)
    d = sc.to_dict()
    d["region"]["motion"]["angle"] = {"times": [0, 10], "values": [0, 90], "degrees": True}
    assert rt.Scenario.from_dict(d) == sc
    del d["region"]["motion"]
    assert rt.Scenario.from_dict(d).region.motion == rt.Motion().resolved(2)


def load_scenario_text(text):
    import pathlib
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        return load_scenario(write(pathlib.Path(folder), text))
