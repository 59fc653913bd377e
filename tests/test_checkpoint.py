"""Checkpoints: `Simulation.save` / `Simulation.load` continue a run bitwise (RK4, Dormand-Prince, the
sampled-data loop with noise and latency), also after the writing process was killed with SIGKILL;
a damaged or foreign file is a ValueError naming it, and loading never unpickles."""
import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
import zipfile

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import _checkpoint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HANG_GUARD_SECONDS = 120

METHODS = {
    "rk4": dict(),
    "dopri5": dict(method="dopri5", rtol=1e-7, atol=1e-9),
    "sampled": dict(control_period=0.02, measurement_noise=0.01, latency=2, noise_seed=7),
}


def swarm():
    # Interacting pairs (their sums go over the neighbour list's rows in order) and more than one
    # chunk of 512 robots.
    return rt.scenarios.swarm(700)


def assert_same_run(a, b):
    assert a == b  # every recorded array, bitwise, and the scenario
    assert a.info == b.info  # extremes over every step, evaluations, dopri5's step counts
    assert a.complete == b.complete


@pytest.mark.parametrize("method", sorted(METHODS))
def test_a_loaded_simulation_continues_bitwise(tmp_path, method):
    sc, kw = swarm(), METHODS[method]
    whole = rt.simulate(sc, 0.3, 0.005, record_every=4, **kw)
    sim = rt.Simulation(sc)
    sim.run(0.1, 0.005, record_every=4, **kw)
    path = sim.save(tmp_path / "a.rtck")
    again = rt.Simulation.load(path)
    assert again.step == sim.step == 20 and again.time == sim.time
    for name, a in sim.state().items():
        np.testing.assert_array_equal(a, again.state()[name])
    # Saved twice on the way (the second from a loaded one), then to the end: the whole run from t = 0.
    again.run(0.2, 0.005, record_every=4, **kw)
    again = rt.Simulation.load(again.save(tmp_path / "b.rtck"))
    assert_same_run(again.run(0.3, 0.005, record_every=4, **kw), whole)
    # The original goes on unchanged by its save.
    assert_same_run(sim.run(0.3, 0.005, record_every=4, **kw), whole)


def test_a_checkpoint_before_any_run_and_after_the_end(tmp_path):
    sc = rt.scenarios.paper_2d()
    fresh = rt.Simulation.load(rt.Simulation(sc).save(tmp_path / "fresh.rtck"))
    assert fresh.step == 0 and fresh.scenario == sc
    whole = rt.simulate(sc, 0.4, 0.01)
    assert_same_run(fresh.run(0.4, 0.01), whole)
    done = rt.Simulation(sc)
    done.run(0.2, 0.01)
    extended = rt.Simulation.load(done.save(tmp_path / "done.rtck"))
    assert extended.result().complete  # the saved run had reached its end
    assert_same_run(extended.run(0.4, 0.01), whole)


def test_a_checkpoint_is_refused_for_another_dt_or_method(tmp_path):
    sim = rt.Simulation(rt.scenarios.paper_2d())
    sim.run(0.05, 0.01, method="dopri5")
    loaded = rt.Simulation.load(sim.save(tmp_path / "c.rtck"))
    with pytest.raises(ValueError, match="dt"):
        loaded.run(0.1, 0.02, method="dopri5")
    with pytest.raises(ValueError, match="method"):
        loaded.run(0.1, 0.01)


def test_the_write_is_atomic_and_loading_never_unpickles(tmp_path, monkeypatch):
    sim = rt.Simulation(rt.scenarios.paper_2d())
    sim.run(0.05, 0.01)
    path = tmp_path / "c.rtck"
    sim.save(path)
    first = path.read_bytes()

    def refuse(*args, **kwargs):
        raise AssertionError("a checkpoint was unpickled")

    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "Unpickler", refuse)
    monkeypatch.setattr(np.lib.format, "read_array", _no_pickle(np.lib.format.read_array))
    assert rt.Simulation.load(path).step == 5
    # A write that fails (here: the engine's part cannot be written) keeps the old file whole.
    core = sim._core

    class Failing:
        def __getattr__(self, name):
            return getattr(core, name)

        def write_checkpoint(self, out):
            raise OSError(28, "No space left on device")

    sim._core = Failing()
    with pytest.raises(OSError, match="No space left"):
        sim.save(path)
    sim._core = core
    assert path.read_bytes() == first
    assert sorted(os.listdir(tmp_path)) == ["c.rtck"]  # no temporary file left behind


def _no_pickle(read_array):
    def reading(*args, **kwargs):
        assert kwargs.get("allow_pickle", False) is False
        return read_array(*args, **kwargs)
    return reading


def damaged(tmp_path, change):
    sim = rt.Simulation(rt.scenarios.paper_2d())
    sim.run(0.05, 0.01, method="dopri5")
    path = tmp_path / "d.rtck"
    sim.save(path)
    data = bytearray(path.read_bytes())
    path.write_bytes(bytes(change(data, path)))
    return path


def _engine_offset(path):
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("checkpoint/engine.bin")
    return info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)


@pytest.mark.parametrize("change, words", [
    (lambda data, path: data[: len(data) // 2], "truncated or corrupted"),
    (lambda data, path: data[:-1], "truncated or corrupted"),
    (lambda data, path: b"", "truncated or corrupted"),
    (lambda data, path: data[:_engine_offset(path) + 100] + bytes([data[_engine_offset(path) + 100] ^ 1])
     + data[_engine_offset(path) + 101:], "CRC"),
    (lambda data, path: b"#!/bin/sh\necho hello\n" * 100, "truncated or corrupted"),
])
def test_a_damaged_checkpoint_is_a_value_error_naming_the_file(tmp_path, change, words):
    path = damaged(tmp_path, change)
    with pytest.raises(ValueError, match=words) as info:
        rt.Simulation.load(path)
    assert str(path) in str(info.value)


def test_a_foreign_file_is_refused(tmp_path):
    res = rt.simulate(rt.scenarios.paper_2d(), 0.05, 0.01)
    saved = res.save(tmp_path / "result.npz")
    with pytest.raises(ValueError, match="expected a regiontrack checkpoint") as info:
        rt.Simulation.load(saved)
    assert saved in str(info.value)
    with pytest.raises(FileNotFoundError):
        rt.Simulation.load(tmp_path / "missing.rtck")


def _rewritten(path, replace):
    """The checkpoint with some members replaced (valid zip, valid CRCs: only our checks can refuse it)."""
    with zipfile.ZipFile(path) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    members.update(replace(members))
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as zf:
        for name, data in members.items():
            if data is not None:
                zf.writestr(name, data)


@pytest.mark.parametrize("replace, words", [
    (lambda m: {"checkpoint/engine.bin": b"RTSTATE\0" + m["checkpoint/engine.bin"][8:-3]}, "truncated"),
    (lambda m: {"checkpoint/engine.bin": b"NOTSTATE" + m["checkpoint/engine.bin"][8:]}, "magic"),
    (lambda m: {"checkpoint/engine.bin": m["checkpoint/engine.bin"][:8] + b"\x63\0\0\0"
                + m["checkpoint/engine.bin"][12:]}, "version"),
    (lambda m: {"checkpoint/engine.bin": m["checkpoint/engine.bin"] + b"x"}, "end marker"),
    (lambda m: {"checkpoint/engine.bin": None}, "engine.bin"),
    (lambda m: {"scenario/positions.npy": _npy(np.zeros((49, 2)))}, "fingerprint"),
    (lambda m: {"checkpoint/extra/x.pkl": pickle.dumps(1)}, "unexpected member"),
])
def test_a_forged_checkpoint_is_refused_by_its_own_checks(tmp_path, replace, words):
    sim = rt.Simulation(rt.scenarios.paper_2d())
    sim.run(0.05, 0.01)
    path = tmp_path / "f.rtck"
    sim.save(path)
    _rewritten(path, replace)
    with pytest.raises(ValueError, match=words) as info:
        rt.Simulation.load(path)
    assert str(path) in str(info.value)


def test_the_engine_state_of_another_scenario_is_refused(tmp_path):
    a = rt.Simulation(rt.scenarios.paper_2d())
    a.run(0.02, 0.01)
    b = rt.Simulation(rt.scenarios.paper_3d())
    b.run(0.02, 0.01)
    a.save(tmp_path / "a.rtck")
    b.save(tmp_path / "b.rtck")
    with zipfile.ZipFile(tmp_path / "b.rtck") as zf:
        engine_3d = zf.read("checkpoint/engine.bin")
    _rewritten(tmp_path / "a.rtck", lambda m: {"checkpoint/engine.bin": engine_3d})
    with pytest.raises(ValueError, match="49 agents in 2-D"):
        rt.Simulation.load(tmp_path / "a.rtck")


def _npy(array):
    import io

    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


# --- kill -9 while checkpointing, then resume ----------------------------------------------------------

# Each long enough that the first checkpoint (after 0.3 s) comes mid-run.
KILLED = {
    "rk4": (20.0, {}),
    "dopri5": (0.5, dict(method="dopri5", rtol=1e-5, atol=1e-8)),
    "sampled": (30.0, METHODS["sampled"]),
}

CHILD = textwrap.dedent("""
    import json, sys
    import regiontrack as rt
    from regiontrack._checkpoint import Checkpointer

    path, t_end, kw = sys.argv[1], float(sys.argv[2]), json.loads(sys.argv[3])
    sim = rt.Simulation(rt.scenarios.swarm(700))
    Checkpointer(sim, path, 0.3, {"command": "test"})
    sim.run(t_end, 0.005, record_every=40, **kw)
""")


def wait_for(path, child, timeout=HANG_GUARD_SECONDS):
    """Until `path` exists (the child wrote its first checkpoint); fails if the child ends first."""
    deadline = time.monotonic() + timeout
    while not os.path.exists(path):
        if child.poll() is not None:
            pytest.fail(f"the child ended (status {child.returncode}) before writing {path}: "
                        f"{child.stderr.read()[-2000:]}")
        if time.monotonic() > deadline:
            pytest.fail(f"no checkpoint {path} after {timeout} s")
        time.sleep(0.02)


@pytest.mark.parametrize("method", sorted(KILLED))
def test_a_run_killed_with_sigkill_resumes_to_the_uninterrupted_result(tmp_path, method):
    t_end, kw = KILLED[method]
    path = str(tmp_path / "run.rtck")
    env = dict(os.environ)
    child = subprocess.Popen([sys.executable, "-c", CHILD, path, str(t_end), json.dumps(kw)], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(path, child)
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=HANG_GUARD_SECONDS)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    sim = rt.Simulation.load(path)
    assert 0 < sim.step < round(t_end / 0.005), "the child was killed mid-run"
    resumed = sim.run(t_end, 0.005, record_every=40, **kw)
    assert_same_run(resumed, rt.simulate(swarm(), t_end, 0.005, record_every=40, **kw))


@pytest.mark.slow  # two CLI runs with their figures
def test_the_cli_resumes_a_run_killed_with_sigkill(tmp_path):
    toml = tmp_path / "big.toml"
    toml.write_text(BIG_TOML)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "regiontrack", "run", str(toml), "--out", str(out), "--save-result",
               "--checkpoint-every", "0.3", "--no-progress", "--dpi", "20"]
    env = dict(os.environ)
    child = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(out / _checkpoint.FILE_NAME, child)
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=HANG_GUARD_SECONDS)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert not (out / "big.npz").exists()
    step = rt.Simulation.load(out / _checkpoint.FILE_NAME).step
    assert 0 < step < 30000
    done = subprocess.run(command + ["--resume"], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    resumed = rt.load(out / "big.npz")
    assert resumed.complete and resumed == rt.simulate(resumed.scenario, 300.0, 0.01, record_every=500)
    # Another command's checkpoint, or another scenario's, is refused.
    other = tmp_path / "other.toml"
    other.write_text(BIG_TOML.replace("k_g = 0.3", "k_g = 0.4"))
    refused = subprocess.run([sys.executable, "-m", "regiontrack", "run", str(other), "--out", str(out), "--resume"],
                             env=env, capture_output=True, text=True, timeout=600)
    assert refused.returncode == 2 and "another scenario" in refused.stderr, refused.stderr
    refused = subprocess.run([sys.executable, "-m", "regiontrack", "swarm", "--n", "100", "--out", str(out),
                              "--resume"], env=env, capture_output=True, text=True, timeout=600)
    assert refused.returncode == 2 and "regiontrack run" in refused.stderr, refused.stderr


BIG_TOML = """
[scenario]
potential = "logcosh"
gains = "default"
k_g = 0.3

[agents]
grid = { shape = [12, 12], spacing = 1.0, center = [0, 0] }

[[region.shapes]]
kind = "ball"
radius = 12.0

[region.motion.center]
times = [0, 30]
values = [[0, 0], [15, 5]]

[run]
t_end = 300.0
dt = 0.01
record_every = 500
"""
