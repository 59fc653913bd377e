"""The command line: bad option values are argparse errors, every command has --progress /
--no-progress and every option help text and a shown default, progress off a terminal is whole
lines, a run that collides keeps its partial result, [run] is checked before anything is printed,
the demo explains itself, and every command is there."""
import argparse
import io
import json
import os
import re
import sys

import numpy as np
import pytest

import regiontrack as rt
import regiontrack.plot as plot
from regiontrack import _progress, cli

OURS = ("demo", "paper", "run", "sweep")


def commands(parser):
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return action.choices


# --- option values ---------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, option", [
    (["sweep", "--record-every", "0"], "--record-every"),
    (["sweep", "--t-end", "inf"], "--t-end"),
    (["sweep", "--dt", "0"], "--dt"),
    (["sweep", "--workers", "0"], "--workers"),
    (["sweep", "--threshold", "-1"], "--threshold"),
    (["demo", "--dt", "0"], "--dt"),
    (["demo", "--t-end", "nan"], "--t-end"),
    (["demo", "--record-every", "1.5"], "--record-every"),
    (["paper", "--dt", "-0.01"], "--dt"),
    (["paper", "--dpi", "0"], "--dpi"),
    (["paper", "--t-end", "1e999"], "--t-end"),
    (["run", "x.toml", "--dt", "inf"], "--dt"),
    (["run", "x.toml", "--t-end", "-1"], "--t-end"),
])
def test_bad_option_values_are_argparse_errors(tmp_path, capsys, argv, option):
    out = str(tmp_path / "out")
    with pytest.raises(SystemExit) as exc:
        cli.main(argv + ["--out", out])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and "usage:" in err and "Traceback" not in err
    assert not os.path.exists(out)


def test_every_command_has_progress_flags_and_every_option_help_and_a_default():
    parser = cli.build_parser()
    found = commands(parser)
    assert set(OURS) <= set(found)
    for name in OURS:
        sub = found[name]
        options = {s for a in sub._actions for s in a.option_strings}
        assert {"--progress", "--no-progress"} <= options, name
        formatter = sub._get_formatter()
        for action in sub._actions:
            if not action.option_strings or isinstance(action, argparse._HelpAction):
                continue
            assert action.help, (name, action.option_strings)
            if action.nargs != 0 and not action.required:  # an optional value says its default
                assert "default" in formatter._get_help_string(action), (name, action.option_strings)
        text = sub.format_help()  # renders (every %(default)s fills in)
        assert "(default: 0.01)" in text or name == "run"


def test_progress_defaults_to_whether_stderr_is_a_terminal(monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr(sys, "stderr", Terminal())
    assert cli.want_progress(argparse.Namespace(progress=None)) is True
    assert cli.want_progress(argparse.Namespace(progress=False)) is False
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert cli.want_progress(argparse.Namespace(progress=None)) is False
    assert cli.want_progress(argparse.Namespace(progress=True)) is True
    for name in OURS:
        args = cli.build_parser().parse_args([name, "--out", "o"] if name == "sweep" else
                                             [name, "x.toml"] if name == "run" else [name])
        assert args.progress is None
        assert cli.build_parser().parse_args([name, "--no-progress"] + (["--out", "o"] if name == "sweep" else
                                             ["x.toml"] if name == "run" else [])).progress is False


# --- progress off and on a terminal ------------------------------------------------------------------

LINE = re.compile(r"regiontrack: (\d+)/1000 steps \((\d+)%\)")


def test_progress_off_a_terminal_is_whole_lines(capsys):
    bar = _progress.progress_bar(1000, unit="step", desc="regiontrack")
    for _ in range(100):
        bar.update(10)
    bar.close()
    err = capsys.readouterr().err
    assert "\r" not in err and err.endswith("\n")
    lines = err.splitlines()
    counts = [int(LINE.fullmatch(line).group(1)) for line in lines]
    assert counts == sorted(counts) and counts[-1] == 1000
    assert len(lines) <= 11  # a line per tenth, not one per update
    # A bar closed early (Ctrl-C) ends on where it stopped.
    bar = _progress.progress_bar(1000, unit="step", desc="regiontrack")
    bar.update(437)
    bar.close()
    assert capsys.readouterr().err.splitlines()[-1] == "regiontrack: 437/1000 steps (44%)"


def test_a_run_with_progress_off_a_terminal_logs_whole_lines(capsys):
    rt.simulate(rt.scenarios.paper_2d(), 0.5, 0.01, progress=True)
    err = capsys.readouterr().err
    assert "\r" not in err and err.endswith("\n")
    assert err.splitlines()[-1].endswith("50/50 steps (100%)")


def test_progress_on_a_terminal_redraws_one_line(monkeypatch):
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    screen = Terminal()
    monkeypatch.setattr(sys, "stderr", screen)
    bar = _progress._PlainProgress(1000, 0, "step", "regiontrack")  # the fallback without tqdm
    for _ in range(10):
        bar.update(100)
    bar.close()
    text = screen.getvalue()
    assert text.startswith("\r") and text.count("\n") == 1 and text.endswith("1000/1000 steps (100%)\n")


# --- `regiontrack run` ---------------------------------------------------------------------------------

COLLIDING = """
[scenario]
k_p = 0.0
k_s = 0.0
k_g = 0.0
k_theta = 0.0
k_beta = 0.0
damping = 0.0
disturbance_amplitude = 0.0
[agents]
positions = [[-1.0, 0.0], [1.0, 0.0]]
velocities = [[3.0, 0.0], [-3.0, 0.0]]
[[region.shapes]]
kind = "ball"
radius = 5.0
[run]
t_end = 1.0
dt = 0.01
"""


def test_a_colliding_run_writes_its_partial_result_and_exits_1(tmp_path, capsys):
    from regiontrack._toml import load_scenario

    toml = tmp_path / "crash.toml"
    toml.write_text(COLLIDING)
    out = tmp_path / "out"
    assert cli.main(["run", str(toml), "--out", str(out), "--save-result", "--dpi", "40", "--no-progress"]) == 1
    printed = capsys.readouterr()
    assert "Traceback" not in printed.err
    (line,) = [ln for ln in printed.err.splitlines() if "collision" in ln]
    assert line.startswith("regiontrack run: collision at t = ") and "partial result" in line
    # The same partial result as the library gives, saved, with every figure and the summary.
    sc, run = load_scenario(toml)
    with pytest.raises(rt.CollisionError) as info:
        rt.simulate(sc, run["t_end"], run["dt"])
    partial = info.value.result
    saved = rt.load(out / "crash.npz")
    assert saved == partial and saved.complete is False
    assert sorted(p for p in os.listdir(out) if p.endswith(".png")) == sorted(f"crash_{n}.png" for n in plot.FIGURES)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["stopped"].startswith("collision at t = ")
    assert summary["experiments"]["crash"]["t_end"] == pytest.approx(partial.t[-1])
    assert "verdict: stopped early at t = " in printed.out


def test_run_values_are_checked_before_anything_is_printed(tmp_path, capsys):
    toml = tmp_path / "late.toml"
    toml.write_text(COLLIDING.replace("t_end = 1.0", 't_end = "40"'))
    out = tmp_path / "out"
    assert cli.main(["run", str(toml), "--out", str(out)]) == 2
    printed = capsys.readouterr()
    assert printed.out == "" and len(printed.err.splitlines()) == 1
    assert "[run] t_end" in printed.err and "late.toml" in printed.err
    assert not out.exists()


def test_a_huge_grid_is_a_clear_error(tmp_path, capsys):
    toml = tmp_path / "huge.toml"
    toml.write_text(COLLIDING.replace("positions = [[-1.0, 0.0], [1.0, 0.0]]", "grid = { shape = [1e9, 1e9] }")
                    .replace("velocities = [[3.0, 0.0], [-3.0, 0.0]]", ""))
    assert cli.main(["run", str(toml), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "[agents] grid shape" in err and "memory" in err and "Traceback" not in err


def test_the_shipped_example_succeeds_as_its_comment_says(tmp_path, capsys):
    example = os.path.join(os.path.dirname(__file__), "..", "docs", "example_scenario.toml")
    with open(example) as fh:
        (promised,) = [ln.lstrip("# ").strip() for ln in fh if ln.lstrip("# ").startswith("all ")]
    assert cli.main(["run", example, "--out", str(tmp_path / "ring"), "--dpi", "30", "--no-progress"]) == 0
    (verdict,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("verdict: ")]
    assert verdict == "verdict: " + promised
    summary = json.loads((tmp_path / "ring" / "summary.json").read_text())
    row = summary["experiments"]["example_scenario"]
    assert summary["complete"] is True and row["all_inside_time"] < row["t_end"]


# --- `regiontrack demo` ------------------------------------------------------------------------------------

def test_the_demo_explains_itself(capsys):
    assert cli.main(["demo", "--t-end", "12", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    lines = printed.splitlines()
    assert lines[0].startswith("regiontrack demo: ") and set(lines[1]) == {"="}
    assert "where" in lines and "peak_tau" in printed
    for unit in ("(s)", "(m)", "(N)", "(m/s)", "(kg)"):
        assert unit in printed
    (verdict,) = [ln for ln in lines if ln.startswith("verdict: ")]
    # The verdict's numbers, computed here from the recorded arrays (every step is recorded).
    res = rt.simulate(rt.scenarios.paper_2d(), 12.0, 0.01)
    peak = np.linalg.norm(res.tau, axis=-1).max(axis=1)
    k = int(np.argmax(peak))
    closest = res.min_distance[np.isfinite(res.min_distance)].min()
    assert f"peak input {peak[k]:.3g} N at {res.t[k]:.3g} s" in verdict
    assert f"no pair closer than {closest:.3g} m" in verdict
    assert verdict.count(";") == 2


# --- every command ----------------------------------------------------------------------------------

def test_every_command_is_built_in_and_shows_its_defaults():
    parser = cli.build_parser()
    found = commands(parser)
    assert {*OURS, "view", "swarm"} == set(found)
    # The viewer adds its own command; the parser shows its defaults as it does for the others'.
    formatter = found["view"]._get_formatter()
    for a in found["view"]._actions:
        if a.option_strings and a.nargs != 0:
            assert "default" in formatter._get_help_string(a), a.option_strings
