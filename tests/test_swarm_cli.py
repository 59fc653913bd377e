"""`regiontrack swarm`: a run in segments reduced to per-record statistics gives the numbers of one
`rt.simulate` of the same scenario (run-wide peaks, recorded diagnostics, summarize's rows) and the
bands are numpy's percentiles of that run's recorded arrays; the pictures are written and not blank;
a run that stops early writes what it computed and exits 1; bad options are argparse errors."""
from __future__ import annotations

import argparse
import json
import os
import re

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import cli
from regiontrack.cli import swarm as _swarm_cli
from regiontrack.summary import summarize

FIGURES = ("density", "zeta_tau", "estimates", "safety")


def run_cli(out, n, dim, t_end, *extra):
    return cli.main(["swarm", "--n", str(n), "--dim", str(dim), "--t-end", str(t_end), "--out", str(out),
                     "--no-progress", *extra])


def load(out):
    with open(os.path.join(out, "summary.json")) as fh:
        summary = json.load(fh)
    with np.load(os.path.join(out, "swarm.npz")) as npz:
        arrays = {k: npz[k] for k in npz.files}
    return summary, summary["experiments"]["swarm"], arrays


# n, dim, t_end, record_every: 305 steps with k = 4 end on a step no multiple of k (recorded as the last);
# with ~100 segments of 1 record each (2-D) the run is continued 77 times.
CASES = {"2d": (400, 2, 3.05, 4), "3d": (400, 3, 2.0, 3)}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request, tmp_path_factory):
    n, dim, t_end, every = CASES[request.param]
    out = tmp_path_factory.mktemp(f"swarm_{request.param}")
    assert run_cli(out, n, dim, t_end, "--record-every", str(every), "--sample", "57") == 0
    direct = rt.simulate(rt.scenarios.swarm(n, dim, 0), t_end, 0.01, record_every=every, record=_swarm_cli.RECORD)
    return out, direct


def test_files_are_written_and_the_pictures_are_not_blank(case):
    from PIL import Image

    out, _ = case
    for name in FIGURES:
        with Image.open(os.path.join(out, f"{name}.png")) as image:
            pixels = np.asarray(image.convert("L"), float)
        assert pixels.shape[0] > 200 and pixels.shape[1] > 300
        # Drawn: many grey levels, and a good share of the canvas not white.
        assert len(np.unique(pixels)) > 20 and (pixels < 250).mean() > 0.05, name
    text = open(os.path.join(out, "summary.txt")).read()
    assert text.startswith("regiontrack swarm: 400 robots") and "\nverdict: " in text


def test_recorded_steps_and_diagnostics_are_those_of_one_run(case):
    out, direct = case
    _, _, arrays = load(out)
    np.testing.assert_array_equal(arrays["step"], direct.step)
    np.testing.assert_array_equal(arrays["t"], direct.t)
    # Bitwise: the segmented run continues exactly as one run.
    for name in ("inside_fraction", "nearest_distance", "max_violation", "lyapunov"):
        np.testing.assert_array_equal(arrays[name], getattr(direct, name), err_msg=name)


def test_summary_equals_the_direct_runs_numbers(case):
    out, direct = case
    summary, row, _ = load(out)
    # The peaks over every step: the direct run's run-wide extremes.
    assert row["peak_tau"] == direct.peak_tau and row["peak_tau_time"] == direct.peak_tau_time
    assert row["peak_tau_agent"] == direct.peak_tau_agent
    assert row["nearest_distance"] == direct.closest_distance and row["nearest_distance_time"] == direct.closest_time
    assert tuple(row["nearest_pair"]) == direct.closest_pair
    assert row["worst_violation"] == direct.worst_violation
    assert row["worst_violation_time"] == direct.worst_violation_time
    # The peaks over every step bound those over the recorded steps.
    assert direct.peak_tau >= direct.tau_norm.max() and direct.closest_distance <= direct.nearest_distance.min()
    # The recorded numbers: summarize's, of the direct run.
    expected = summarize(direct)
    for key in ("n_agents", "dim", "potential", "t_end", "zeta_max_10s", "zeta_max_final", "mass_hat_mean",
                "damping_hat_mean", "beta_hat_mean", "all_inside_time", "final_inside_fraction", "final_max_violation"):
        assert row[key] == expected[key], key
    assert row["final_inside_fraction"] == direct.inside_fraction[-1]
    n = direct.scenario.n_agents
    assert summary["n"] == n and summary["steps"] == direct.step[-1] and summary["complete"] is True
    assert summary["records"] == len(direct.t) and summary["sample"] == 57
    assert summary["time_scale"] == pytest.approx(rt.scenarios.mission_time(n, direct.scenario.dim) / 40.0)
    rate = summary["agent_steps_per_second"]
    assert rate == pytest.approx(n * summary["steps"] / summary["run_seconds"], rel=1e-12)


def test_bands_are_numpy_percentiles_of_the_recorded_arrays(case):
    out, direct = case
    _, _, arrays = load(out)
    q = list(arrays["percentiles"])
    assert q == [0.0, 5.0, 50.0, 95.0, 100.0]
    recorded = {"zeta": direct.zeta_norm, "tau": direct.tau_norm, "mass_hat": direct.theta_hat[:, :, 0],
                "damping_hat": direct.theta_hat[:, :, 1], "beta_hat": direct.beta_hat}
    for name, values in recorded.items():
        bands = arrays[name]
        assert bands.shape == (len(direct.t), 5)
        np.testing.assert_array_equal(bands, np.percentile(values, q, axis=1).T, err_msg=name)
        np.testing.assert_array_equal(bands[:, 0], values.min(axis=1))
        np.testing.assert_array_equal(bands[:, 4], values.max(axis=1))
        assert (np.diff(bands, axis=1) >= 0).all(), name
        np.testing.assert_allclose(arrays[name + "_mean"], values.mean(axis=1), rtol=1e-15, atol=0)
    index = arrays["sample_index"]
    assert len(index) == 57 and index[0] == 0 and index[-1] == direct.scenario.n_agents - 1
    assert (np.diff(index) > 0).all()
    np.testing.assert_array_equal(arrays["sample_x"], direct.x[:, index].astype(np.float32))


def test_density_counts_every_robot(case):
    """The cloud-in-cell deposit keeps each robot's unit: the density integrates to N."""
    out, direct = case
    sc = direct.scenario
    snapshots = [(float(direct.t[k]), direct.x[k, :, :2].astype(np.float32)) for k in (0, -1)]
    fig = _swarm_cli.density_figure(sc, snapshots)
    for ax in fig.axes[:2]:
        (mesh,) = [c for c in ax.collections if c.get_gid() == "density"]
        x_edges, y_edges = mesh.get_coordinates()[0, :, 0], mesh.get_coordinates()[:, 0, 1]
        area = np.diff(x_edges)[None, :] * np.diff(y_edges)[:, None]
        density = mesh.get_array().filled(0.0).reshape(area.shape)
        assert (density * area).sum() == pytest.approx(sc.n_agents, rel=1e-9)


def test_a_run_that_stops_writes_what_it_computed_and_exits_1(tmp_path, monkeypatch, capsys):
    # Two neighbours thrown at each other at 8 m/s: the control input overflows within a few steps.
    sc = rt.scenarios.swarm(400, 2, 0)
    velocities = np.zeros_like(sc.positions)
    velocities[0], velocities[1] = [0.0, 8.0], [0.0, -8.0]
    throw = rt.Scenario(sc.positions, sc.region, velocities=velocities, k_g=float(sc.k_g[0]))
    with pytest.raises(rt.SimulationError) as direct:
        rt.simulate(throw, 1.0, 0.01, record=_swarm_cli.RECORD)
    partial = direct.value.result
    monkeypatch.setattr(rt.scenarios, "swarm", lambda n, dim, seed: throw)
    assert run_cli(tmp_path, 400, 2, 1.0, "--record-every", "1") == 1
    err = capsys.readouterr().err
    stopped = [line for line in err.splitlines() if "partial result" in line]
    assert len(stopped) == 1 and stopped[0].startswith(f"regiontrack swarm: {type(direct.value).__name__}: ")
    assert str(direct.value).splitlines()[0] in stopped[0]
    summary, row, arrays = load(tmp_path)
    assert summary["complete"] is False and summary["stopped"].startswith(type(direct.value).__name__)
    np.testing.assert_array_equal(arrays["step"], partial.step)
    np.testing.assert_array_equal(arrays["tau"], np.percentile(partial.tau_norm, list(arrays["percentiles"]), axis=1).T)
    assert row["peak_tau"] == partial.peak_tau and row["t_end"] == partial.t[-1]
    for name in FIGURES:
        assert os.path.getsize(tmp_path / f"{name}.png") > 0
    assert "stopped early" in open(tmp_path / "summary.txt").read()


def test_progress_off_a_terminal_is_whole_lines_with_rate_and_eta(tmp_path, capsys):
    assert cli.main(["swarm", "--n", "50", "--t-end", "0.5", "--out", str(tmp_path), "--progress"]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    line = re.compile(r"regiontrack swarm: (\d+)/50 steps \(\d+%\), \S+ steps/s, \S+M agent-steps/s, ETA \d+:\d\d")
    counts = [int(m.group(1)) for m in map(line.fullmatch, err.splitlines()) if m]
    assert counts and counts == sorted(counts) and counts[-1] == 50


@pytest.mark.parametrize("argv, option", [
    (["--n", "0"], "--n"),
    (["--n", "10", "--dim", "4"], "--dim"),
    (["--n", "10", "--t-end", "-1"], "--t-end"),
    (["--n", "10", "--t-end", "nan"], "--t-end"),
    (["--n", "10", "--dt", "0"], "--dt"),
    (["--n", "10", "--record-every", "0"], "--record-every"),
    (["--n", "10", "--sample", "-1"], "--sample"),
    (["--n", "10", "--seed", "-1"], "--seed"),
])
def test_bad_options_are_argparse_errors(tmp_path, capsys, argv, option):
    out = str(tmp_path / "out")
    with pytest.raises(SystemExit) as exc:
        cli.main(["swarm", *argv, "--out", out])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and "usage:" in err and "Traceback" not in err
    assert not os.path.exists(out)


def test_a_recording_too_large_to_keep_is_refused_before_anything_is_written(tmp_path, capsys):
    out = str(tmp_path / "out")
    assert cli.main(["swarm", "--n", "400", "--t-end", "1e6", "--record-every", "1", "--out", out]) == 2
    assert "--sample" in capsys.readouterr().err and not os.path.exists(out)


def test_the_command_follows_the_cli_conventions():
    (action,) = [a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    sub = action.choices["swarm"]
    formatter = sub._get_formatter()
    options = {s for a in sub._actions for s in a.option_strings}
    assert {"--progress", "--no-progress", "--n", "--dim", "--t-end", "--out", "--dt", "--seed", "--record-every",
            "--sample", "--dpi"} <= options
    for a in sub._actions:
        if a.option_strings and not isinstance(a, argparse._HelpAction):
            assert a.help, a.option_strings
            if a.nargs != 0 and not a.required:
                assert "default" in formatter._get_help_string(a), a.option_strings
    args = cli.build_parser().parse_args(["swarm", "--n", "100000", "--out", "o"])
    assert args.t_end is None and args.dim == 2 and args.progress is None and args.sample == 20000


def test_the_default_record_interval_keeps_about_max_records():
    for total in (1, 399, 400, 401, 6000, 10**6 + 7):
        every = max(1, -(-total // _swarm_cli.MAX_RECORDS))
        steps = _swarm_cli.record_steps(total, every)
        assert steps[0] == 0 and steps[-1] == total and len(steps) <= _swarm_cli.MAX_RECORDS + 2
        assert set(np.diff(steps[:-1]).tolist()) <= {every}


# A plant other than Appendix C's: the figures and the summary name its parameters.
PLANT_TOMLS = {
    "per_axis_drag": '[plant]\nkind = "mass_damper"\nper_axis = true\ndrag = true\n',
    "terrain": '[plant]\nkind = "terrain"\nhills = [[0.5, [0.0, 0.0], 8.0]]\ngravity = 9.81\n',
}


def _legend_texts(ax):
    legend = ax.get_legend()
    return [] if legend is None else [t.get_text() for t in legend.get_texts()]


@pytest.mark.parametrize("kind", sorted(PLANT_TOMLS))
def test_another_plant_names_its_parameters_in_every_estimate(kind, tmp_path):
    toml = tmp_path / "plant.toml"
    toml.write_text(PLANT_TOMLS[kind])
    out = tmp_path / "out"
    assert run_cli(out, 200, 2, 0.3, "--record-every", "3", "--sample", "10", "--plant", str(toml)) == 0
    plant = _swarm_cli.plant_of(str(toml))
    sc = rt.scenarios.swarm(200, 2, 0).replace(plant=plant)
    names = sc.parameter_names
    assert names == (("mass_x", "mass_y", "damping_x", "damping_y", "drag_x", "drag_y") if kind == "per_axis_drag"
                     else ("mass", "damping"))
    summary, row, arrays = load(out)
    assert summary["parameter_names"] == list(names) and summary["plant"] == plant.to_dict()
    # One kept quantity and one summary row per parameter, equal to those of one direct run.
    direct = rt.simulate(sc, 0.3, 0.01, record_every=3, record=_swarm_cli.RECORD)
    for k, name in enumerate(names):
        values = direct.theta_hat[:, :, k]
        bands = np.percentile(values, list(arrays["percentiles"]), axis=1).T
        np.testing.assert_array_equal(arrays[f"{name}_hat"], bands)
        assert row[f"{name}_hat_mean"] == pytest.approx(float(values[-1].mean()), rel=1e-12)
    text = open(out / "summary.txt").read()
    assert f"theta = [{', '.join(names)}]" in text
    for name in names:
        assert f"{name}_hat_mean" in text
    # The estimates figure: a panel per parameter and beta_hat, labelled by the parameter's symbol, with
    # the true value's legend entry where every robot shares it.
    stats = {k: arrays[k] for k in arrays}
    fig = _swarm_cli.estimates_figure(sc, stats)
    axes = [ax for ax in fig.axes if ax.get_ylabel()]
    assert len(axes) == len(names) + 1
    theta = sc.theta()
    for ax, name, k in zip(axes, names, range(len(names))):
        group, _, axis = name.partition("_")
        symbol = {"mass": "M", "damping": r"\eta", "drag": "c"}[group] + "_{i" + (f",{axis}" if axis else "") + "}"
        assert ax.get_ylabel().startswith(rf"$\hat {symbol}$")
        assert _legend_texts(ax) == [f"true ${symbol} = {theta[0, k]:g}$ " + ax.get_ylabel().split("(")[-1][:-1]]
        (true,) = [ln for ln in ax.get_lines() if ln.get_gid() == "true"]
        assert float(true.get_ydata()[0]) == pytest.approx(theta[0, k])
    assert axes[-1].get_ylabel() == r"$\hat\beta_i$ (N)"
    for name in FIGURES:
        assert os.path.getsize(out / f"{name}.png") > 0


def test_a_bad_plant_file_is_an_error_naming_it(tmp_path, capsys):
    toml = tmp_path / "plant.toml"
    toml.write_text('[plant]\nkind = "terrain"\n')
    assert run_cli(tmp_path / "out", 50, 2, 0.1, "--plant", str(toml)) == 2
    err = capsys.readouterr().err
    assert "regiontrack swarm: error: " in err and "hills" in err and str(toml) in err
