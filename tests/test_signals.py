"""SIGTERM and SIGHUP sent to a running `regiontrack run` / `regiontrack swarm`: it stops between two
chunks, writes what it has (summary, figures, the result, a checkpoint), says why in one line and
exits 128 + the signal's number; `--resume` then finishes the run to the uninterrupted result. And
`rt.sweep`'s rows, kept as they finish, so that a rerun runs only what is missing."""
import concurrent.futures as cf
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import _checkpoint
from test_checkpoint import BIG_TOML, HANG_GUARD_SECONDS, wait_for

ENV = dict(os.environ)


def start(command):
    return subprocess.Popen([sys.executable, "-m", "regiontrack", *command], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def signal_when_checkpointed(child, checkpoint, signum):
    """Sends `signum` once the run has written its first checkpoint (it is stepping), then waits."""
    try:
        wait_for(checkpoint, child)
        first = rt.Simulation.load(checkpoint).step
        child.send_signal(signum)
        out, err = child.communicate(timeout=HANG_GUARD_SECONDS)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    return first, out, err


@pytest.mark.parametrize("signum", [signal.SIGTERM, pytest.param(signal.SIGHUP, marks=pytest.mark.slow)])
def test_a_signalled_run_writes_everything_and_exits_128_plus_the_signal(tmp_path, signum):
    toml = tmp_path / "big.toml"
    toml.write_text(BIG_TOML)
    out = tmp_path / "out"
    command = ["run", str(toml), "--out", str(out), "--save-result", "--checkpoint-every", "0.3", "--no-progress",
               "--dpi", "20"]
    child = start(command)
    first, _, err = signal_when_checkpointed(child, out / _checkpoint.FILE_NAME, signum)
    name = signal.Signals(signum).name
    assert child.returncode == 128 + signum, err
    assert len([line for line in err.splitlines() if f"terminated by {name}" in line]) == 1, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and name in summary["stopped"]
    partial = rt.load(out / "big.npz")
    assert not partial.complete and 0 < partial.t[-1] < 300.0
    assert (out / "big_trajectories.png").exists()
    stopped = rt.Simulation.load(out / _checkpoint.FILE_NAME)
    assert stopped.step >= first and stopped.result() == partial  # the checkpoint at the stop
    if signum == signal.SIGTERM:  # and it finishes to the uninterrupted result
        resumed = subprocess.run([sys.executable, "-m", "regiontrack", *command, "--resume"], env=ENV,
                                 capture_output=True, text=True, timeout=600)
        assert resumed.returncode == 0, resumed.stderr
        assert rt.load(out / "big.npz") == rt.simulate(partial.scenario, 300.0, 0.01, record_every=500)


@pytest.mark.slow  # three swarm runs with their figures
def test_a_terminated_swarm_resumes_to_the_uninterrupted_statistics(tmp_path):
    out, whole = tmp_path / "out", tmp_path / "whole"
    command = ["swarm", "--n", "3000", "--t-end", "6", "--dt", "0.01", "--record-every", "10", "--sample", "50",
               "--dpi", "20", "--no-progress", "--checkpoint-every", "0.3"]
    child = start(command + ["--out", str(out)])
    signal_when_checkpointed(child, out / _checkpoint.FILE_NAME, signal.SIGTERM)
    assert child.returncode == 128 + signal.SIGTERM
    assert json.loads((out / "summary.json").read_text())["complete"] is False
    resumed = subprocess.run([sys.executable, "-m", "regiontrack", *command, "--out", str(out), "--resume"],
                             env=ENV, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    ran = subprocess.run([sys.executable, "-m", "regiontrack", *command, "--out", str(whole)], env=ENV,
                         capture_output=True, text=True, timeout=600)
    assert ran.returncode == 0, ran.stderr
    with np.load(out / "swarm.npz") as a, np.load(whole / "swarm.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for name in a.files:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    done = json.loads((out / "summary.json").read_text())
    assert done["complete"] is True
    assert done["experiments"]["swarm"] == json.loads((whole / "summary.json").read_text())["experiments"]["swarm"]


# --- rt.sweep's rows, kept as they finish ---------------------------------------------------------------

class CountingExecutor(cf.ThreadPoolExecutor):
    def __init__(self):
        super().__init__(2)
        self.submitted = 0

    def submit(self, *args, **kwargs):
        self.submitted += 1
        return super().submit(*args, **kwargs)


def scenarios():
    return [rt.scenarios.paper_2d().replace(k_s=k) for k in (0.3, 1.0, 3.0, 10.0)]


def test_a_sweep_rerun_runs_only_the_missing_rows(tmp_path):
    journal = tmp_path / "rows.jsonl"
    kwargs = dict(t_end=0.1, dt=0.01, record_every=2, metrics=[rt.convergence_time(0.5)])
    with CountingExecutor() as ex:
        rows = rt.sweep(scenarios(), executor=ex, checkpoint=journal, **kwargs)
    assert ex.submitted == 4 and all(r["ok"] for r in rows)
    assert len(journal.read_text().splitlines()) == 1 + 4
    with CountingExecutor() as ex:
        assert rt.sweep(scenarios(), executor=ex, checkpoint=journal, **kwargs) == rows
    assert ex.submitted == 0
    # Killed while writing its third row: two whole rows and a cut line; the rerun runs two.
    lines = journal.read_text().splitlines(keepends=True)
    journal.write_text("".join(lines[:3]) + lines[3][: len(lines[3]) // 2])
    with CountingExecutor() as ex:
        assert rt.sweep(scenarios(), executor=ex, checkpoint=journal, **kwargs) == rows
    assert ex.submitted == 2
    # Other arguments are other runs; a changed scenario reruns alone.
    with CountingExecutor() as ex:
        rt.sweep(scenarios(), executor=ex, checkpoint=journal, **dict(kwargs, t_end=0.2))
    assert ex.submitted == 4
    changed = scenarios()
    changed[1] = changed[1].replace(k_theta=0.3)
    with CountingExecutor() as ex:
        again = rt.sweep(changed, executor=ex, checkpoint=journal, **kwargs)
    assert ex.submitted == 1 and again[0] == rows[0] and again[2:] == rows[2:]


def test_a_foreign_sweep_journal_is_a_value_error_naming_it(tmp_path):
    path = tmp_path / "rows.jsonl"
    path.write_text("hello\n")
    with pytest.raises(ValueError, match="not a sweep's rows") as info:
        rt.sweep(scenarios(), t_end=0.1, dt=0.01, executor=cf.ThreadPoolExecutor(1), checkpoint=path)
    assert str(path) in str(info.value)


def test_the_sweep_command_keeps_its_rows(tmp_path):
    command = [sys.executable, "-m", "regiontrack", "sweep", "--out", str(tmp_path), "--k-s", "0.5,1",
               "--k-theta", "0.1", "--t-end", "0.2", "--workers", "1", "--no-progress"]
    first = subprocess.run(command, env=ENV, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    rows = json.loads((tmp_path / "sweep.json").read_text())["rows"]
    assert len((tmp_path / "sweep-rows.jsonl").read_text().splitlines()) == 3
    again = subprocess.run(command, env=ENV, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / "sweep.json").read_text())["rows"] == rows
