"""Result.save writes one .npz atomically (temp file, fsync, rename); rt.load reads it back equal."""
import json
import os
import stat
import zipfile

import numpy as np
import pytest

import regiontrack as rt


@pytest.fixture(scope="module")
def result():
    return rt.simulate(rt.scenarios.paper_2d(), 0.2, 0.01, record_every=3)


def leftovers(folder):
    return [f for f in os.listdir(folder) if f.startswith(".regiontrack-")]


def test_round_trip(tmp_path, result):
    path = tmp_path / "run.npz"
    result.save(path)
    back = rt.load(path)
    assert back == result
    assert back.complete and back.dt == result.dt and back.scenario == result.scenario
    for name, array in result.arrays().items():
        assert getattr(back, name).dtype == array.dtype, name
    assert leftovers(tmp_path) == []
    # One .npz: the arrays and the scenario as JSON metadata.
    with zipfile.ZipFile(path) as z:
        names = sorted(n[:-4] for n in z.namelist())
    assert names == sorted(["__meta__", *result.arrays()])
    with np.load(path) as data:
        meta = json.loads(str(data["__meta__"]))
    assert meta["scenario"] == json.loads(json.dumps(result.scenario.to_dict()))
    assert meta["dt"] == 0.01


def test_path_is_used_as_given_and_str_works(tmp_path, result):
    path = str(tmp_path / "run.result")
    result.save(path)
    assert os.listdir(tmp_path) == ["run.result"]
    assert rt.load(path) == result


def test_saved_file_gets_the_usual_permissions(tmp_path, result):
    old = os.umask(0o022)
    try:
        result.save(tmp_path / "r.npz")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "r.npz").st_mode) == 0o644


@pytest.mark.parametrize("record", [["x"], ["tau", "beta_hat"], []])
def test_results_with_some_fields_round_trip(tmp_path, record):
    res = rt.simulate(rt.scenarios.paper_2d(), 0.05, 0.01, record=record)
    res.save(tmp_path / "r.npz")
    back = rt.load(tmp_path / "r.npz")
    assert back == res
    for name in rt.FIELDS:
        assert (getattr(back, name) is None) == (name not in record), name


def test_three_d_and_heterogeneous_scenarios_round_trip(tmp_path):
    sc = rt.scenarios.paper_3d().replace(mass=np.linspace(0.5, 2.0, 125), potential="quadratic")
    sc = sc.replace(region=rt.Region([rt.Ellipsoid([4.0, 4.0, 3.0]), rt.Halfspace([0.0, 0.0, 1.0], 2.0)], sc.region.motion))
    res = rt.simulate(sc, 0.03, 0.01)
    res.save(tmp_path / "r.npz")
    back = rt.load(tmp_path / "r.npz")
    assert back == res and back.scenario.region == sc.region


def test_a_failed_run_saves_as_incomplete(tmp_path):
    with pytest.raises(rt.SimulationError) as info:
        rt.simulate(rt.scenarios.paper_2d(), 40.0, 0.5)
    partial = info.value.result
    partial.save(tmp_path / "p.npz")
    back = rt.load(tmp_path / "p.npz")
    assert back == partial and back.complete is False


def test_equality_sees_differences(result):
    other = rt.Result(result.scenario, result.dt, {**result.arrays(), "x": result.x + 1e-300})
    assert other != result or np.array_equal(result.x + 1e-300, result.x)
    assert rt.Result(result.scenario, 0.02, result.arrays()) != result
    fewer = dict(result.arrays())
    fewer.pop("tau")
    assert rt.Result(result.scenario, result.dt, fewer) != result


class Boom(Exception):
    pass


@pytest.mark.parametrize("error", [Boom, KeyboardInterrupt])
def test_a_failing_write_leaves_the_old_file_whole(tmp_path, result, monkeypatch, error):
    path = tmp_path / "run.npz"
    result.save(path)
    before = path.read_bytes()

    def half_then_fail(fh, *args, **kwargs):
        fh.write(before[: len(before) // 2])  # some bytes hit the (temporary) file...
        fh.flush()
        raise error("disk full")              # ...then the write fails

    monkeypatch.setattr(np, "savez", half_then_fail)
    shorter = rt.simulate(rt.scenarios.paper_2d(), 0.05, 0.01)
    with pytest.raises(error):
        shorter.save(path)
    assert path.read_bytes() == before
    assert leftovers(tmp_path) == []
    monkeypatch.undo()
    assert rt.load(path) == result


def test_a_failing_rename_leaves_no_temp_file(tmp_path, result, monkeypatch):
    def no_rename(src, dst):
        raise OSError("read-only")

    monkeypatch.setattr(os, "replace", no_rename)
    with pytest.raises(OSError):
        result.save(tmp_path / "run.npz")
    assert os.listdir(tmp_path) == []


def test_saving_over_a_file_replaces_it_whole(tmp_path, result):
    path = tmp_path / "run.npz"
    path.write_bytes(b"not a result" * 1000)
    result.save(path)
    assert rt.load(path) == result
    assert leftovers(tmp_path) == []


def test_save_to_a_folder_or_a_missing_folder(tmp_path, result):
    with pytest.raises(IsADirectoryError):
        result.save(tmp_path)
    with pytest.raises(FileNotFoundError):
        result.save(tmp_path / "missing" / "r.npz")
    assert os.listdir(tmp_path) == []


def test_load_rejects_what_is_not_a_result(tmp_path):
    (tmp_path / "text.npz").write_text("hello")
    np.save(tmp_path / "one.npy", np.zeros(3))
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    for name in ("text.npz", "one.npy", "other.npz"):
        with pytest.raises(ValueError, match=name):
            rt.load(tmp_path / name)
    with pytest.raises(FileNotFoundError):
        rt.load(tmp_path / "missing.npz")
