"""Result.save writes one .npz atomically (temp file, fsync, rename), compactly (format 2: the JSON
holds only the structure), keeping the target's mode and following symlinks; rt.load reads it (and
format-1 files) back equal and refuses every malformed file with a ValueError naming it."""
import errno
import io
import json
import math
import os
import stat
import tracemalloc
import zipfile

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import _io


@pytest.fixture(scope="module")
def result():
    return rt.simulate(rt.scenarios.paper_2d(), 0.2, 0.01, record_every=3)


def leftovers(folder):
    return [f for f in os.listdir(folder) if f.startswith(".regiontrack-")]


# --- reading and rewriting the members of a saved file, whichever format it is in --------------------

def members(path):
    """(metadata dict, {name: array}) of a saved file; the metadata decoded from either encoding."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    raw = arrays.pop("__meta__")
    text = str(raw) if raw.dtype.kind == "U" else raw.tobytes().decode("utf-8")
    return json.loads(text), arrays


def rewrite(src, dst, meta=None, arrays=None, meta_text=None):
    """Writes dst as src with its metadata and arrays changed (meta/arrays: callables editing them in
    place), the metadata encoded as in src."""
    with np.load(src) as data:
        encoded_as_unicode = data["__meta__"].dtype.kind == "U"
    m, a = members(src)
    if meta is not None:
        meta(m)
    if arrays is not None:
        arrays(a)
    text = json.dumps(m) if meta_text is None else meta_text
    encoded = np.array(text) if encoded_as_unicode else np.frombuffer(text.encode(), dtype=np.uint8)
    np.savez(dst, __meta__=encoded, **a)
    return dst


def old_format_save(res, path):
    """The format-1 writer of regiontrack 0.1.0: the scenario expanded to JSON lists in a unicode array
    (without the obstacles' keys, which came later)."""
    scenario = {k: val for k, val in res.scenario.to_dict().items()
                if k not in ("obstacles", "k_o", "obstacle_range", "clearance")}
    meta = json.dumps({"format": 1, "scenario": scenario, "dt": res.dt, "complete": res.complete},
                      allow_nan=False)
    np.savez(path, __meta__=np.array(meta), **res.arrays())


# --- round trips -------------------------------------------------------------------------------------

def test_round_trip(tmp_path, result):
    path = tmp_path / "run.npz"
    result.save(path)
    back = rt.load(path)
    assert back == result
    assert back.complete and back.dt == result.dt and back.scenario == result.scenario
    for name, array in result.arrays().items():
        assert getattr(back, name).dtype == array.dtype, name
    assert leftovers(tmp_path) == []
    meta, arrays = members(path)
    assert meta["format"] == 2 and meta["dt"] == 0.01 and meta["complete"] is True
    # The recording and the scenario's state arrays are members; its uniform gains JSON numbers.
    assert set(arrays) == {*result.arrays(), "scenario/positions", "scenario/velocities"}
    np.testing.assert_array_equal(arrays["scenario/positions"], result.scenario.positions)
    assert meta["scenario"]["k_g"] == 0.2 and meta["scenario"]["potential"] == "logcosh"


def test_path_with_a_suffix_is_used_as_given(tmp_path, result):
    path = str(tmp_path / "run.result")
    assert _io.save_result(result, path) == path
    assert os.listdir(tmp_path) == ["run.result"]
    assert rt.load(path) == result


def test_npz_is_added_to_a_name_without_suffix(tmp_path, result):
    assert _io.save_result(result, tmp_path / "run") == str(tmp_path / "run.npz")
    result.save(tmp_path / "other")
    assert sorted(os.listdir(tmp_path)) == ["other.npz", "run.npz"]
    assert rt.load(tmp_path / "run.npz") == result == rt.load(tmp_path / "other.npz")


def test_info_round_trips(tmp_path, result):
    info = {"peak_tau": 12.5, "peak_tau_agent": 7, "closest_distance": math.inf, "method": "rk4",
            "complete_steps": np.int64(20), "closest_pair": [3, 4], "note": None}
    res = rt.Result(result.scenario, result.dt, result.arrays(), True, info={**info, "unknown": math.nan})
    res.save(tmp_path / "r.npz")
    back = rt.load(tmp_path / "r.npz")
    assert math.isnan(back.info.pop("unknown"))
    assert back.info == {**info, "complete_steps": 20, "closest_pair": (3, 4)}  # a pair reads back as a tuple
    assert type(back.info["peak_tau_agent"]) is int and back.info["closest_distance"] == math.inf
    with pytest.raises(TypeError, match="info"):
        rt.Result(result.scenario, result.dt, result.arrays(), info={"bad": object()}).save(tmp_path / "s.npz")
    assert not (tmp_path / "s.npz").exists() and leftovers(tmp_path) == []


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
    sc = rt.scenarios.paper_3d().replace(mass=np.linspace(0.5, 2.0, 125), potential="quadratic",
                                         k_s=np.full(125, 0.7))
    shapes = [rt.Ellipsoid([4.0, 4.0, 3.0]), rt.Halfspace([0.0, 0.0, 1.0], 2.0)]
    sc = sc.replace(region=rt.Region(shapes, sc.region.motion))
    res = rt.simulate(sc, 0.03, 0.01)
    res.save(tmp_path / "r.npz")
    back = rt.load(tmp_path / "r.npz")
    assert back == res and back.scenario.region == sc.region
    meta, arrays = members(tmp_path / "r.npz")
    # A parameter that differs between agents is a member; an explicit all-equal one a number.
    assert meta["scenario"]["mass"] == {"array": "scenario/mass"}
    np.testing.assert_array_equal(arrays["scenario/mass"], sc.mass)
    assert meta["scenario"]["k_s"] == 0.7 and "scenario/k_s" not in arrays


def test_a_failed_run_saves_as_incomplete(tmp_path):
    with pytest.raises(rt.SimulationError) as info:
        rt.simulate(rt.scenarios.paper_2d(), 40.0, 0.5)
    partial = info.value.result
    partial.save(tmp_path / "p.npz")
    back = rt.load(tmp_path / "p.npz")
    assert back == partial and back.complete is False


def test_a_result_without_records_round_trips(tmp_path):
    empty = rt.Simulation(rt.scenarios.paper_2d()).result()
    empty.save(tmp_path / "e.npz")
    back = rt.load(tmp_path / "e.npz")
    assert back == empty and len(back.t) == 0


def test_format_1_files_still_load(tmp_path):
    sc = rt.scenarios.paper_2d().replace(mass=np.linspace(0.8, 1.2, 49))
    res = rt.simulate(sc, 0.1, 0.01, record_every=2)
    old_format_save(res, tmp_path / "old.npz")
    back = rt.load(tmp_path / "old.npz")
    assert back == res and back.complete and back.info == {}


def test_a_file_is_about_the_size_of_its_arrays(tmp_path):
    # Format 1 spent ~35 bytes per agent and parameter on JSON text (4 bytes a character): here
    # 14 x 1e5 of them, some 40 MB beside 16 MB of arrays.
    n, records = 100_000, 4
    rng = np.random.default_rng(0)
    sc = rt.Scenario(rng.uniform(-50, 50, (n, 2)), rt.Region([rt.Ball(60.0)]), mass=rng.uniform(0.5, 2.0, n))
    t = np.arange(records) * 0.1
    arrays = {"step": np.arange(records) * 10, "t": t, "x": rng.uniform(-50, 50, (records, n, 2)),
              **{k: np.zeros(records) for k in ("lyapunov", "nearest_distance", "inside_fraction", "max_violation")}}
    res = rt.Result(sc, 0.01, arrays, True)
    path = tmp_path / "big.npz"
    res.save(path)
    data_bytes = sum(a.nbytes for a in arrays.values()) + sc.positions.nbytes + sc.velocities.nbytes + sc.mass.nbytes
    assert os.path.getsize(path) <= 1.2 * data_bytes
    meta, _ = members(path)
    assert len(json.dumps(meta)) < 4000
    assert rt.load(path) == res


def test_equality_sees_differences(result):
    other = rt.Result(result.scenario, result.dt, {**result.arrays(), "x": result.x + 1e-300})
    assert other != result or np.array_equal(result.x + 1e-300, result.x)
    assert rt.Result(result.scenario, 0.02, result.arrays()) != result
    fewer = dict(result.arrays())
    fewer.pop("tau")
    assert rt.Result(result.scenario, result.dt, fewer) != result


# --- save semantics ----------------------------------------------------------------------------------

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


def test_a_full_disk_names_the_target_and_leaves_no_temp_file(tmp_path, result, monkeypatch):
    def no_space(fh, *args, **kwargs):
        fh.write(b"PK partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", no_space)
    with pytest.raises(OSError) as info:
        result.save(tmp_path / "run.npz")
    assert info.value.errno == errno.ENOSPC
    assert info.value.filename == str(tmp_path / "run.npz") and "run.npz" in str(info.value)
    assert os.listdir(tmp_path) == []


def test_a_failing_rename_leaves_no_temp_file(tmp_path, result, monkeypatch):
    def no_rename(src, dst):
        raise OSError(errno.EROFS, "Read-only file system", src, dst)

    monkeypatch.setattr(os, "replace", no_rename)
    with pytest.raises(OSError) as info:
        result.save(tmp_path / "run.npz")
    # The error is about the file asked for, not the temporary one.
    assert info.value.filename == str(tmp_path / "run.npz") and ".regiontrack-" not in str(info.value)
    assert os.listdir(tmp_path) == []


def test_saving_over_a_file_replaces_it_whole_and_keeps_its_mode(tmp_path, result):
    path = tmp_path / "run.npz"
    path.write_bytes(b"not a result" * 1000)
    os.chmod(path, 0o600)
    result.save(path)
    assert rt.load(path) == result
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    os.chmod(path, 0o640)
    result.save(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o640
    assert leftovers(tmp_path) == []


def test_saving_through_a_symlink_replaces_its_target(tmp_path, result):
    (tmp_path / "store").mkdir()
    target = tmp_path / "store" / "real.npz"
    target.write_bytes(b"old")
    os.chmod(target, 0o600)
    link = tmp_path / "latest.npz"
    link.symlink_to(target)
    result.save(link)
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert rt.load(target) == result and stat.S_IMODE(os.stat(target).st_mode) == 0o600
    assert leftovers(tmp_path) == [] and leftovers(tmp_path / "store") == []
    # A link to a file that does not exist yet creates that file.
    dangling = tmp_path / "next.npz"
    dangling.symlink_to(tmp_path / "store" / "new.npz")
    result.save(dangling)
    assert dangling.is_symlink() and rt.load(tmp_path / "store" / "new.npz") == result


def test_save_to_a_folder_or_a_missing_folder(tmp_path, result):
    with pytest.raises(IsADirectoryError):
        result.save(tmp_path)
    with pytest.raises(FileNotFoundError) as info:
        result.save(tmp_path / "missing" / "r.npz")
    assert info.value.filename == str(tmp_path / "missing" / "r.npz") and ".regiontrack-" not in str(info.value)
    assert os.listdir(tmp_path) == []


# --- loading what is not a well-formed result ---------------------------------------------------------

def test_load_rejects_what_is_not_a_result(tmp_path):
    (tmp_path / "text.npz").write_text("hello")
    np.save(tmp_path / "one.npy", np.zeros(3))
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    for name in ("text.npz", "one.npy", "other.npz"):
        with pytest.raises(ValueError, match=name):
            rt.load(tmp_path / name)
    with pytest.raises(FileNotFoundError):
        rt.load(tmp_path / "missing.npz")


def _set(key, value):
    def change(d):
        d[key] = value
    return change


def _drop(key):
    return lambda d: d.pop(key)


def _scenario(key, value):
    def change(m):
        m["scenario"][key] = value
    return change


# (name, change of the metadata, change of the arrays, words the message must hold)
MALFORMED = [
    ("no t", None, _drop("t"), "'t'"),
    ("no step", None, _drop("step"), "step"),
    ("no lyapunov", None, _drop("lyapunov"), "lyapunov"),
    ("x of another N", None, _set("x", np.zeros((7, 7, 5))), "'x'"),
    ("x of another K", None, lambda a: a.update(x=a["x"][:-1]), "'x'"),
    ("tau 2-D", None, lambda a: a.update(tau=a["tau"][:, :, 0]), "'tau'"),
    ("string t", None, lambda a: a.update(t=a["t"].astype(str)), "'t'"),
    ("float step", None, lambda a: a.update(step=a["step"].astype(float)), "'step'"),
    ("float32 x", None, lambda a: a.update(x=a["x"].astype(np.float32)), "'x'"),
    ("NaN x", None, lambda a: a["x"].__setitem__((1, 3, 0), np.nan), "x: expected finite"),
    ("inf v", None, lambda a: a["v"].__setitem__((0, 0, 1), np.inf), "v: expected finite"),
    ("decreasing t", None, lambda a: a.update(t=a["t"][::-1].copy()), "t: expected"),
    ("repeated step", None, lambda a: a["step"].__setitem__(1, a["step"][0]), "step: expected"),
    ("NaN lyapunov", None, lambda a: a["lyapunov"].__setitem__(0, np.nan), "lyapunov"),
    ("inside fraction 2", None, lambda a: a["inside_fraction"].__setitem__(0, 2.0), "inside_fraction"),
    ("unknown member", None, _set("secret", np.zeros(3)), "secret"),
    ("dt string", _set("dt", "0.5"), None, "dt"),
    ("dt negative", _set("dt", -1), None, "dt"),
    ("dt zero", _set("dt", 0), None, "dt"),
    ("dt true", _set("dt", True), None, "dt"),
    ("dt missing", _drop("dt"), None, "dt"),
    ("complete string", _set("complete", "no"), None, "complete"),
    ("complete 1", _set("complete", 1), None, "complete"),
    ("format 999", _set("format", 999), None, "format"),
    ("format string", _set("format", "1"), None, "format"),
    ("format true", _set("format", True), None, "format"),
    ("format missing", _drop("format"), None, "format"),
    ("extra key", _set("owner", "me"), None, "owner"),
    ("no scenario", _drop("scenario"), None, "scenario"),
    ("scenario a list", _set("scenario", [1, 2]), None, "scenario"),
    ("scenario without region", lambda m: m["scenario"].pop("region"), None, "region"),
    ("region shapes a dict", lambda m: m["scenario"]["region"].update(shapes={"kind": "ball"}), None, "shapes"),
    ("unknown shape", lambda m: m["scenario"]["region"]["shapes"][0].update(kind="torus"), None, "kind"),
    ("shape extra key", lambda m: m["scenario"]["region"]["shapes"][0].update(colour="red"), None, "colour"),
    ("shape radius string", lambda m: m["scenario"]["region"]["shapes"][0].update(radius="4"), None, "radius"),
    ("motion a number", lambda m: m["scenario"]["region"].update(motion=5), None, "motion"),
    ("keyframes without values", lambda m: m["scenario"]["region"]["motion"]["scale"].pop("values"), None, "scale"),
    ("potential unknown", _scenario("potential", "cubic"), None, "potential"),
    ("k_s a string", _scenario("k_s", "1.0"), None, "k_s"),
    ("k_s negative", _scenario("k_s", -1.0), None, "k_s"),
    ("mass zero", _scenario("mass", 0.0), None, "mass"),
    ("k_g a dict", _scenario("k_g", {"a": 1}), None, "k_g"),
    ("k_p a list", _scenario("k_p", [0.5, 0.6]), None, "k_p"),
]


@pytest.mark.parametrize("name, meta, arrays, words", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_files_are_value_errors_naming_the_file(tmp_path, result, name, meta, arrays, words):
    good = tmp_path / "good.npz"
    result.save(good)
    bad = rewrite(good, tmp_path / "bad_file.npz", meta=meta, arrays=arrays)
    with pytest.raises(ValueError) as info:
        rt.load(bad)
    text = str(info.value)
    assert "bad_file.npz" in text and words in text, text


def test_format_2_member_checks(tmp_path, result):
    sc = result.scenario.replace(mass=np.linspace(1, 2, 49))
    res = rt.Result(sc, result.dt, result.arrays(), True)
    good = tmp_path / "good.npz"
    res.save(good)
    cases = {
        "positions (N, 4)": dict(arrays=_set("scenario/positions", np.zeros((49, 4)))),
        "velocities missing": dict(arrays=_drop("scenario/velocities")),
        "mass member missing": dict(arrays=_drop("scenario/mass")),
        "mass of 48": dict(arrays=lambda a: a.update({"scenario/mass": a["scenario/mass"][:48]})),
        "mass names another member": dict(meta=_scenario("mass", {"array": "scenario/damping"})),
        "an unreferenced member": dict(arrays=_set("scenario/k_g", np.ones(49))),
        "NaN position": dict(arrays=lambda a: a["scenario/positions"].__setitem__((0, 0), np.nan)),
    }
    for _case, change in cases.items():
        bad = rewrite(good, tmp_path / "bad.npz", **change)
        with pytest.raises(ValueError, match="bad.npz"):
            rt.load(bad)


@pytest.mark.parametrize("text", ["{", "[1, 2]", "null", '"x"', "[" * 100_000 + "]" * 100_000,
                                  '{"format": 2, "dt": NaN}', "\udcff"])
def test_metadata_that_is_not_a_result_object(tmp_path, result, text):
    good = tmp_path / "good.npz"
    result.save(good)
    if text == "\udcff":  # not UTF-8 at all
        m, a = members(good)
        np.savez(tmp_path / "bad.npz", __meta__=np.frombuffer(b"\xff\xfe{}", dtype=np.uint8), **a)
        bad = tmp_path / "bad.npz"
    else:
        bad = rewrite(good, tmp_path / "bad.npz", meta_text=text)
    with pytest.raises(ValueError, match="bad.npz"):
        rt.load(bad)


def test_a_pickled_member_is_refused_without_unpickling(tmp_path, result):
    good = tmp_path / "good.npz"
    result.save(good)
    m, a = members(good)
    a["x"] = np.array([{"evil": 1}], dtype=object)
    np.savez(tmp_path / "bad.npz", __meta__=np.frombuffer(json.dumps(m).encode(), dtype=np.uint8), **a)
    with pytest.raises(ValueError, match="bad.npz"):
        rt.load(tmp_path / "bad.npz")


def _npy_header(shape):
    """The .npy header of a float64 array of `shape`."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _bomb(good, path, member, shape, fill_bytes):
    """`good` with `member` replaced by a deflated one: a header claiming `shape`, then `fill_bytes` zeros."""
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED,
                                                        compresslevel=9) as dst:
        for info in src.infolist():
            if info.filename != member + ".npy":
                dst.writestr(info.filename, src.read(info), compress_type=zipfile.ZIP_STORED)
        with dst.open(member + ".npy", "w", force_zip64=True) as fh:
            fh.write(_npy_header(shape))
            chunk = bytes(2**20)
            for start in range(0, fill_bytes, len(chunk)):
                fh.write(chunk[: fill_bytes - start])
    return path


@pytest.mark.parametrize("shape_of, fill_mb", [
    ("consistent", 200),   # 200 MB of zeros, header shape (K', N, 2) agreeing with the data, K' != K
    ("lying", 1),          # a header claiming 4 GB over 1 MB of data
])
def test_a_zip_bomb_is_refused_before_it_expands(tmp_path, result, shape_of, fill_mb):
    good = tmp_path / "good.npz"
    result.save(good)
    n = result.scenario.n_agents
    rows = fill_mb * 2**20 // (n * 2 * 8) if shape_of == "consistent" else 4 * 2**30 // (n * 2 * 8)
    fill = rows * n * 2 * 8 if shape_of == "consistent" else fill_mb * 2**20
    bomb = _bomb(good, tmp_path / "bomb.npz", "x", (rows, n, 2), fill)
    assert os.path.getsize(bomb) < 2**20
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match="bomb.npz") as info:
            rt.load(bomb)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert "'x'" in str(info.value)
    assert peak < 20 * 2**20, peak  # NumPy reports its allocations to tracemalloc


def test_a_bomb_beyond_every_shape_check_is_refused_from_the_directory(tmp_path, result):
    # A member that would expand 1000-fold past 256 MB is refused from the central directory alone.
    good = tmp_path / "good.npz"
    result.save(good)
    n = result.scenario.n_agents
    rows = 300 * 2**20 // (n * 2 * 8)
    bomb = _bomb(good, tmp_path / "huge.npz", "x", (rows, n, 2), rows * n * 2 * 8)
    with pytest.raises(ValueError, match=r"huge\.npz.*zip bomb"):
        rt.load(bomb)
