"""`python benches/compare.py --check`: the benchmark's NumPy and Numba peers against tests/reference.py
and regiontrack (one random state and a 40-step trajectory, both potentials, N = 300), within
peers/checking.py's tolerance. Run as the command it is, one dimension per test; skipped without the
peers' optional dependencies (Numba is in the dev extra, which scripts/test.sh installs).

Almost all of each test's time is Numba compiling the peer's kernels for the dimension (tens of
seconds); the check itself takes about a second.
"""
import os
import subprocess
import sys

import pytest

COMPARE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benches", "compare.py")


@pytest.mark.slow  # Numba's compilation of the peer
@pytest.mark.parametrize("dim", [2, 3])
def test_peers_agree_with_reference_and_regiontrack(dim):
    pytest.importorskip("numba")
    pytest.importorskip("scipy")  # the NumPy peer's cKDTree
    out = subprocess.run([sys.executable, COMPARE, "--check", "--dims", str(dim)], capture_output=True, text=True,
                         timeout=900)
    report = out.stdout + out.stderr
    assert out.returncode == 0, report
    assert "largest error" in out.stdout and ": within " in out.stdout, report
    # every row of the table: both peers, both potentials, a random state and a trajectory
    rows = [line for line in out.stdout.splitlines() if line.startswith(f"| {dim} |")]
    assert len(rows) == 2 * 2 * 2, report
