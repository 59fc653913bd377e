"""Figures (real properties of what is drawn), the GIF, and the `regiontrack` command."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import reference
import regiontrack as rt
import regiontrack.plot as plot  # importlib-style import: see the note in cli._plot
from regiontrack import cli
from regiontrack.summary import summarize


@pytest.fixture(scope="module")
def res2d():
    return rt.simulate(rt.scenarios.paper_2d(), 40.0, 0.01, record_every=10)


@pytest.fixture(scope="module")
def quad2d():
    return rt.simulate(rt.scenarios.paper_2d("quadratic"), 40.0, 0.01, record_every=10)


def _lines(ax, gid):
    return [ln for ln in ax.get_lines() if ln.get_gid() == gid]


def _main_axes(fig):
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def test_trajectories_2d(res2d):
    fig = plot.trajectories(res2d)
    (ax,) = _main_axes(fig)
    assert len(_lines(ax, "agent")) == res2d.scenario.n_agents == 49
    boundaries = _lines(ax, "boundary")
    assert len(boundaries) == 5  # one closed curve per snapshot: t = 0, 10, 20, 30, 40 s
    assert [b.get_label() for b in boundaries] == [f"region at $t = {t}$ s" for t in (0, 10, 20, 30, 40)]
    robots = _lines(ax, "robots")
    np.testing.assert_allclose(robots[-1].get_xydata(), res2d.x[-1])
    # At t = 40 s the region is Ball(4) scaled by (2, 0.5) and turned by 90 degrees about
    # x_o = (36, 0): an ellipse with semi-axes 2 along x and 8 along y.
    xy = boundaries[-1].get_xydata() - [36.0, 0.0]
    np.testing.assert_allclose((xy[:, 0] / 2.0) ** 2 + (xy[:, 1] / 8.0) ** 2, 1.0, atol=1e-9)
    np.testing.assert_allclose([np.abs(xy[:, 0]).max(), np.abs(xy[:, 1]).max()], [2.0, 8.0], rtol=1e-4)
    # At t = 0 it is the circle of radius 4 about (-4, 0).
    xy0 = boundaries[0].get_xydata() - [-4.0, 0.0]
    np.testing.assert_allclose(np.hypot(*xy0.T), 4.0, atol=1e-9)
    assert "(m)" in ax.get_xlabel() and "(m)" in ax.get_ylabel() and ax.get_title()
    assert fig.legends or ax.get_legend()


@pytest.mark.parametrize("t", [7.5, 22.5, 40.0])
def test_boundary_matches_the_reference_transform(t):
    # Every boundary point maps back, through the independent reference's A(t), onto |T| = 4.
    sc = rt.scenarios.paper_2d()
    (curve,) = plot.boundary(sc.region, t, 2)
    tr = reference.transform(sc.region.motion, t, 2)
    T = (curve - tr["x_o"]) @ tr["A"].T
    np.testing.assert_allclose(np.linalg.norm(T, axis=1), 4.0, atol=1e-9)


def test_boundary_of_an_intersection_and_in_3d():
    motion = rt.Motion(center=rt.Keyframes([0, 10], [[0, 0], [5, 1]]), angle=rt.Keyframes([0, 10], [0, 1.0]))
    region = rt.Region([rt.Ring(2.0, 4.0), rt.Halfspace([0.0, 1.0], 3.0), rt.Ellipsoid([5.0, 5.0])], motion)
    curves = plot.boundary(region, 4.0, 2)
    assert len(curves) == 4  # outer and inner circle, the half-plane's line, the ellipse
    tr = reference.transform(region.resolved(2).motion, 4.0, 2)
    for curve in curves:
        T = (curve - tr["x_o"]) @ tr["A"].T
        T = T[np.isfinite(T).all(axis=1)]
        f = np.stack([np.hypot(*T.T) ** 2 - 16, 4 - np.hypot(*T.T) ** 2, T[:, 1] - 3, (T ** 2).sum(1) / 25 - 1])
        assert np.all(f.max(axis=0) <= 1e-6)  # drawn points are on the intersection's boundary
        assert np.all(np.abs(f).min(axis=0) <= 1e-6)
    # 3-D: wireframe points of a ball lie on the moving sphere.
    sc3 = rt.scenarios.paper_3d()
    tr3 = reference.transform(sc3.region.motion, 20.0, 3)
    for curve in plot.boundary(sc3.region, 20.0, 3):
        T = (curve - tr3["x_o"]) @ tr3["A"].T
        np.testing.assert_allclose(np.linalg.norm(T, axis=1), 4.0, atol=1e-9)


def test_time_series_panels(res2d):
    n = res2d.scenario.n_agents
    fig = plot.zeta(res2d)
    top, bottom = _main_axes(fig)
    assert len(_lines(top, "agent")) == n
    np.testing.assert_allclose(_lines(bottom, "zeta_max")[0].get_ydata(), np.maximum(res2d.zeta_norm.max(axis=1), 1e-8))
    assert bottom.get_yscale() == "log" and "(s)" in bottom.get_xlabel() and "(m/s)" in top.get_ylabel()

    fig = plot.tau(res2d)
    axes = _main_axes(fig)
    assert len(axes) == 2  # tau_x and tau_y
    for c, ax in enumerate(axes):
        lines = _lines(ax, "agent")
        assert len(lines) == n and "(N)" in ax.get_ylabel()
        assert max(np.abs(ln.get_ydata()).max() for ln in lines) == pytest.approx(np.abs(res2d.tau[:, :, c]).max())
    assert "(s)" in axes[-1].get_xlabel()

    for fn, true, unit in ((plot.mass_hat, 1.0, "(kg)"), (plot.damping_hat, 0.5, "(N s/m)"),
                           (plot.beta_hat, 0.1 * math.sqrt(2), "(N)")):
        (ax,) = _main_axes(fn(res2d))
        assert len(_lines(ax, "agent")) == n
        assert _lines(ax, "true")[0].get_ydata()[0] == pytest.approx(true)
        assert unit in ax.get_ylabel() and ax.get_legend() is not None

    (ax,) = _main_axes(plot.lyapunov(res2d))
    assert ax.get_yscale() == "log"
    np.testing.assert_allclose(_lines(ax, "lyapunov")[0].get_ydata(), res2d.lyapunov)
    assert sorted(ln.get_xdata()[0] for ln in _lines(ax, "knot")) == [15.0, 30.0]

    top, bottom = _main_axes(plot.inside(res2d))
    np.testing.assert_allclose(_lines(top, "inside_fraction")[0].get_ydata(), 100 * res2d.inside_fraction)
    np.testing.assert_allclose(_lines(bottom, "max_violation")[0].get_ydata(), res2d.max_violation)
    # the violations recomputed from x agree with the core's max_violation
    np.testing.assert_allclose(plot.violations(res2d).max(axis=1), res2d.max_violation, atol=1e-9)


def test_nearest_distance_masks_inf(res2d):
    arrays = res2d.arrays()
    d = arrays["nearest_distance"].copy()
    d[:5] = np.inf  # "no pair within range"
    res = rt.Result(res2d.scenario, res2d.dt, dict(arrays, nearest_distance=d))
    (ax,) = _main_axes(plot.nearest_distance(res))
    y = _lines(ax, "nearest_distance")[0].get_ydata()
    assert np.all(np.isnan(y[:5])) and np.all(np.isfinite(y[5:]))
    assert _lines(ax, "r")[0].get_ydata()[0] == pytest.approx(0.4)
    assert np.all(y[5:] > 0.4)
    assert ax.get_ylim()[1] < 10  # not stretched by the infinities


def test_figures_and_save_all(res2d, tmp_path):
    figs = plot.figures(res2d, names=["zeta", "lyapunov"])
    assert list(figs) == ["zeta", "lyapunov"]
    paths = plot.save_all(res2d, tmp_path, prefix="a_", names=["lyapunov", "nearest_distance"], dpi=50)
    assert [os.path.basename(p) for p in paths] == ["a_lyapunov.png", "a_nearest_distance.png"]
    assert all(os.path.getsize(p) > 1000 for p in paths)
    with pytest.raises(ValueError, match="unknown figure"):
        plot.figures(res2d, names=["nope"])


def test_compare_peak_input(res2d, quad2d):
    fig = plot.compare_peak_input({"logcosh": res2d, "quadratic": quad2d})
    left = fig.axes[0]
    lines = _lines(left, "peak_input")
    assert [ln.get_label().split()[0] for ln in lines] == ["logcosh", "quadratic"]
    peaks = [ln.get_ydata().max() for ln in lines]
    # The curves draw the recorded inputs; the run-wide peak (over every step) is at least as high.
    assert peaks == pytest.approx([res2d.tau_norm.max(), quad2d.tau_norm.max()])
    assert all(drawn <= summarize(r)["peak_tau"] + 1e-12 for drawn, r in zip(peaks, (res2d, quad2d)))
    assert peaks[1] > 3 * peaks[0]
    assert left.get_yscale() == "log" and "(N)" in left.get_ylabel()


def test_trajectories_3d():
    res = rt.simulate(rt.scenarios.paper_3d(), 4.0, 0.01, record_every=20)
    fig = plot.trajectories(res)
    (ax,) = fig.axes
    assert ax.name == "3d"
    assert len(_lines(ax, "agent")) == 125
    assert len(_lines(ax, "boundary")) == 3 * 8  # a wireframe per snapshot
    assert "(m)" in ax.get_zlabel()


def test_animate_writes_a_gif(tmp_path):
    from PIL import Image

    res = rt.simulate(rt.scenarios.paper_2d(), 6.0, 0.01, record_every=10)
    path = plot.animate(res, tmp_path / "swarm.gif", every=6, dpi=50)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames >= 8  # 61 records, every 6th plus the last


SMALL_TOML = """
[scenario]
potential = "quadratic"
k_g = 0.05
[agents]
positions = [[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]
[[region.shapes]]
kind = "ball"
radius = 2.0
[region.motion.center]
times = [0, 4]
values = [[0, 0], [2, 0]]
[region.motion.angle]
times = [0, 4]
values = [0, 45]
degrees = true
[run]
t_end = 3.0
dt = 0.01
record_every = 5
"""


def test_run_command(tmp_path, capsys):
    toml = tmp_path / "small.toml"
    toml.write_text(SMALL_TOML)
    out = tmp_path / "out"
    assert cli.main(["run", str(toml), "--out", str(out), "--dpi", "40", "--no-progress", "--save-result"]) == 0
    printed = capsys.readouterr().out
    assert "peak_tau" in printed and "small" in printed
    pngs = sorted(p for p in os.listdir(out) if p.endswith(".png"))
    assert len(pngs) == len(plot.FIGURES)
    summary = json.loads((out / "summary.json").read_text())
    row = summary["experiments"]["small"]
    assert row["n_agents"] == 4 and row["potential"] == "quadratic" and row["t_end"] == pytest.approx(3.0)
    res = rt.load(out / "small.npz")
    assert res.scenario.k_g[0] == pytest.approx(0.05)
    assert res.scenario.region.motion.angle(4.0) == pytest.approx(math.pi / 4)


def test_run_command_reports_schema_errors(tmp_path, capsys):
    toml = tmp_path / "bad.toml"
    toml.write_text(SMALL_TOML.replace("k_g = 0.05", "k_gg = 0.05"))
    assert cli.main(["run", str(toml), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "k_gg" in err and "[scenario]" in err


def test_paper_command(tmp_path, capsys, monkeypatch):
    # A stand-in for the viewer: paper writes <experiment>.html through regiontrack.viewer.to_html.
    drawn = []

    def to_html(res, path):
        drawn.append((res.scenario.n_agents, path))
        with open(path, "w") as fh:
            fh.write("<html></html>")
        return path

    monkeypatch.setattr(rt.viewer, "to_html", to_html)
    out = tmp_path / "paper"
    argv = ["paper", "--out", str(out), "--t-end", "12", "--dpi", "40", "--no-animation", "--no-progress"]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    pngs = [p for p in os.listdir(out) if p.endswith(".png")]
    assert len(pngs) >= 20
    assert "compare_peak_input.png" in pngs and "2d_logcosh_trajectories.png" in pngs
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["experiments"]
    assert list(rows) == ["2d_logcosh", "2d_quadratic", "2d_low_gains", "3d_logcosh"]
    assert [rows[k]["n_agents"] for k in rows] == [49, 49, 49, 125]
    assert all(rows[k]["t_end"] == pytest.approx(12.0) for k in rows)
    assert rows["2d_quadratic"]["peak_tau"] > 3 * rows["2d_logcosh"]["peak_tau"]
    assert drawn == [(n, str(out / f"{k}.html")) for k, n in zip(rows, [49, 49, 49, 125])]
    text = (out / "summary.txt").read_text()
    assert text.strip() in printed and "2d_low_gains" in text
    verdicts = [ln for ln in printed.splitlines() if ln.startswith("verdict, ")]
    assert [v.split(":")[0] for v in verdicts] == [f"verdict, {k}" for k in rows]
    # The demo reports the same numbers as paper for the same run.
    assert cli.main(["demo", "--t-end", "12", "--no-progress"]) == 0
    (demo,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("verdict: ")]
    assert demo[len("verdict: "):] == verdicts[0][len("verdict, 2d_logcosh: "):]


def test_help_mentions_every_command(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for command in ("demo", "paper", "run", "sweep"):
        assert command in text
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    text = capsys.readouterr().out
    for key in ("[scenario]", "[agents]", "[[region.shapes]]", "[region.motion.center]", "[run]"):
        assert key in text


def test_console_script():
    proc = subprocess.run([sys.executable, "-m", "regiontrack", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "paper" in proc.stdout


# Plants other than Appendix C's: `regiontrack run` on a TOML with [scenario.plant] draws every figure,
# and the estimates' figures have one panel per parameter of the plant, labelled by its name.
# kind -> ([scenario]'s keys of the plant's true values, the [scenario.plant] table)
PLANT_TABLES = {
    "per_axis_drag": ("mass = [1.0, 1.5]\ndamping = [0.5, 0.25]\ndrag = [0.1, 0.2]\n",
                      '[scenario.plant]\nkind = "mass_damper"\nper_axis = true\ndrag = true\n'),
    "terrain": ("", '[scenario.plant]\nkind = "terrain"\nhills = [[0.6, [1.0, 0.5], 1.5]]\n'),
}
SYMBOLS = {"mass": ("M", "kg"), "damping": (r"\eta", "N s/m"), "drag": ("c", "kg/m")}


def _plant_toml(kind: str) -> str:
    values, plant = PLANT_TABLES[kind]
    # [scenario]'s keys, then its [scenario.plant] sub-table.
    return SMALL_TOML.replace("k_g = 0.05\n", "k_g = 0.05\n" + values + plant, 1)


@pytest.mark.parametrize("kind", sorted(PLANT_TABLES))
def test_run_draws_every_figure_with_the_plants_parameter_names(kind, tmp_path, capsys):
    toml = tmp_path / f"{kind}.toml"
    toml.write_text(_plant_toml(kind))
    out = tmp_path / "out"
    assert cli.main(["run", str(toml), "--out", str(out), "--dpi", "40", "--no-progress", "--save-result"]) == 0
    printed = capsys.readouterr().out
    res = rt.load(out / f"{kind}.npz")
    sc = res.scenario
    names = sc.parameter_names
    assert names == (("mass_x", "mass_y", "damping_x", "damping_y", "drag_x", "drag_y") if kind == "per_axis_drag"
                     else ("mass", "damping"))
    assert sorted(p for p in os.listdir(out) if p.endswith(".png")) == sorted(f"{kind}_{n}.png" for n in plot.FIGURES)
    # The summary: one row per parameter, with its legend line.
    row = json.loads((out / "summary.json").read_text())["experiments"][kind]
    for k, name in enumerate(names):
        assert row[f"{name}_hat_mean"] == pytest.approx(float(res.theta_hat[-1, :, k].mean()))
        assert f"{name}_hat_mean" in printed
    theta = sc.theta()
    for fn, groups in ((plot.mass_hat, ("mass",)), (plot.damping_hat, ("damping", "drag"))):
        columns = [k for g in groups for k in sc.plant.columns(g, sc.dim)]
        axes = _main_axes(fn(res))
        assert len(axes) == len(columns)
        for ax, k in zip(axes, columns):
            group, _, axis = names[k].partition("_")
            symbol = SYMBOLS[group][0] + "_{i" + (f",{axis}" if axis else "") + "}"
            unit = SYMBOLS[group][1]
            assert ax.get_ylabel() == rf"$\hat {symbol}$ ({unit})"
            np.testing.assert_array_equal(np.sort([ln.get_ydata()[-1] for ln in _lines(ax, "agent")]),
                                          np.sort(res.theta_hat[-1, :, k]))
            assert [t.get_text() for t in ax.get_legend().get_texts()] == [f"true ${symbol} = {theta[0, k]:g}$ {unit}"]
            assert _lines(ax, "true")[0].get_ydata()[0] == pytest.approx(theta[0, k])
        title = axes[0].get_title()
        assert ("drag estimates" in title) == (fn is plot.damping_hat and kind == "per_axis_drag")
