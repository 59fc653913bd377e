"""The public API is discoverable: every public name in `__all__` and `dir()`, lazy modules that
resolve after a bare import, a Scenario docstring that documents every parameter with its unit and
the compiled default, and a `_core.pyi` whose names are the compiled module's."""
from __future__ import annotations

import ast
import inspect
import os
import pydoc
import re
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

import regiontrack as rt
from regiontrack import _core


def public(names):
    return {n for n in names if not n.startswith("_")}


# --- the package's names ------------------------------------------------------------------------


def test_all_has_no_duplicates_and_dir_shows_exactly_it():
    assert len(rt.__all__) == len(set(rt.__all__))
    assert set(rt.__all__) <= set(dir(rt))
    assert public(dir(rt)) == public(rt.__all__)


def test_every_name_in_all_resolves_and_the_lazy_ones_are_the_real_objects():
    from regiontrack import _study, _sweep, plot, summary, viewer

    for name in rt.__all__:
        assert getattr(rt, name) is not None, name
    assert rt.plot is plot and rt.viewer is viewer and rt.summary is summary
    assert rt.sweep is _sweep.sweep and rt.convergence_time is _sweep.convergence_time
    assert rt.convergence_study is _study.convergence_study
    assert rt.DIAGNOSTICS == tuple(_core.DIAGNOSTICS)


def test_an_unknown_name_is_an_attribute_error_naming_it():
    with pytest.raises(AttributeError, match="no_such_name"):
        rt.no_such_name  # noqa: B018
    assert not hasattr(rt, "no_such_name")


# A fresh interpreter: what a bare `import regiontrack` gives, whatever this session imported.
BARE_IMPORT = textwrap.dedent("""
    import sys
    import regiontrack as rt
    assert "matplotlib" not in sys.modules, "import regiontrack imported matplotlib"
    lazy = ("plot", "viewer", "summary", "sweep", "convergence_time", "convergence_study")
    assert not any(name in vars(rt) for name in lazy), [name for name in lazy if name in vars(rt)]
    assert callable(rt.summary.summarize)
    rt.viewer, rt.sweep, rt.convergence_time, rt.convergence_study
    assert "matplotlib" not in sys.modules, "a lazy name other than plot imported matplotlib"
    assert callable(rt.plot.save_all) and "matplotlib" in sys.modules
    namespace = {}
    exec("from regiontrack import *", namespace)
    missing = set(rt.__all__) - set(namespace)
    assert not missing, missing
    print("ok")
""")


def test_a_bare_import_resolves_every_name_lazily():
    package_root = os.path.dirname(os.path.dirname(rt.__file__))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([package_root, os.environ.get("PYTHONPATH", "")]),
               MPLBACKEND="Agg")
    child = subprocess.run([sys.executable, "-c", BARE_IMPORT], env=env, capture_output=True, text=True, timeout=120)
    assert child.returncode == 0, child.stderr
    assert child.stdout.strip() == "ok"


PUBLIC_SUBMODULES = ["scenarios", "plot", "viewer", "summary"]
# These modules do not hide their imports yet (they are not this test's files): each needs
# `def __dir__(): return list(__all__)` (summary.py first an `__all__`). Strict, so the mark must
# go when they do.
NOT_YET_CLEAN: set = set()


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=pytest.mark.xfail(strict=True, reason="the module shows its imports in dir()"))
    if n in NOT_YET_CLEAN else n for n in PUBLIC_SUBMODULES])
def test_a_public_submodule_shows_only_its_all(name):
    module = getattr(rt, name)
    assert isinstance(module, types.ModuleType)
    names = getattr(module, "__all__", None)
    assert names is not None, f"regiontrack.{name} has no __all__"
    for n in names:
        getattr(module, n)
    assert public(dir(module)) == set(names)


@pytest.mark.parametrize("name", ["scenarios", "plot", "viewer"])
def test_every_name_in_a_submodules_all_resolves(name):
    module = getattr(rt, name)
    for n in module.__all__:
        assert hasattr(module, n), f"regiontrack.{name}.__all__ names {n!r}, which it does not define"


# --- the Scenario docstring ---------------------------------------------------------------------

HEADER = re.compile(r"^(?P<indent> *)(?P<name>\w+) : (?P<kind>.+?)(?:, default (?P<default>.+))?$")


def parameter_blocks(text: str) -> dict[str, dict[str, str]]:
    """name -> {kind, default (or None), text} of a numpydoc "Parameters" section in `text` at any
    indentation (as in the docstring or in help()'s rendering of it)."""
    lines = text.splitlines()
    start = next(k for k, line in enumerate(lines) if line.strip() == "Parameters") + 2
    indent = None
    blocks: dict[str, dict[str, str]] = {}
    current = None
    for line in lines[start:]:
        if line.strip() and indent is not None and len(line) - len(line.lstrip()) < indent:
            break  # the section is over
        m = HEADER.match(line)
        if m and (indent is None or len(m["indent"]) == indent):
            indent = len(m["indent"])
            current = blocks.setdefault(m["name"], {"kind": m["kind"], "default": m["default"], "text": ""})
        elif line.strip() == "" and current is not None:
            break  # a blank line ends the parameter list
        elif current is not None:
            current["text"] += " " + line.strip()
    return blocks


DOC = inspect.getdoc(rt.Scenario) or ""
BLOCKS = parameter_blocks(DOC)
SIGNATURE = inspect.signature(rt.Scenario.__init__).parameters


def test_every_init_parameter_is_documented_in_signature_order():
    assert list(BLOCKS) == [p for p in SIGNATURE if p != "self"]


def test_documented_defaults_equal_the_signatures_and_the_compiled_core():
    assert set(_core.SCENARIO_DEFAULTS) <= set(BLOCKS)
    for name, block in BLOCKS.items():
        default = SIGNATURE[name].default
        if default is inspect.Parameter.empty:
            assert block["default"] is None, f"{name} has no default but is documented with one"
            continue
        assert block["default"] is not None, f"{name}: its default {default!r} is not documented"
        documented = ast.literal_eval(block["default"])
        assert documented == default and type(documented) is type(default), (name, documented, default)
        if name in _core.SCENARIO_DEFAULTS:
            assert documented == _core.SCENARIO_DEFAULTS[name], name


def test_every_parameter_has_a_unit_and_a_meaning():
    for name, block in BLOCKS.items():
        assert re.search(r"Unit: \S", block["text"]), f"{name}: no unit"
        assert len(block["text"].split("Unit:")[0].split()) >= 3, f"{name}: no meaning before its unit"


# Base SI dimensions (kg, m, s) of the unit symbols the docstring uses.
SYMBOLS = {"1": (0, 0, 0), "rad": (0, 0, 0), "kg": (1, 0, 0), "m": (0, 1, 0), "s": (0, 0, 1),
           "N": (1, 1, -2), "J": (1, 2, -2), "W": (1, 2, -3)}
POWERS = {"": 1, "²": 2, "³": 3}


def dimension(unit: str) -> tuple[int, ...]:
    """(kg, m, s) exponents of a unit such as "N·s/m", "kg·s²/m²" or "m²/(kg·s³)"."""
    numerator, _, denominator = unit.partition("/")
    total = [0, 0, 0]
    for sign, part in ((1, numerator), (-1, denominator.strip("()"))):
        for factor in filter(None, part.split("·")):
            m = re.fullmatch(r"(1|rad|kg|m|s|N|J|W)([²³]?)", factor)
            assert m, f"unknown unit factor {factor!r} in {unit!r}"
            for k, e in enumerate(SYMBOLS[m[1]]):
                total[k] += sign * POWERS[m[2]] * e
    return tuple(total)


def documented_unit(name: str, blocks=BLOCKS) -> tuple[int, ...]:
    """The dimension of the first unit after "Unit:" in `name`'s description."""
    unit = blocks[name]["text"].split("Unit: ", 1)[1].split()[0].rstrip(".,;")
    return dimension(unit)


def times(*units: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(sum(e) for e in zip(*units))


def per(a: tuple[int, ...], b: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(x - y for x, y in zip(a, b))


def test_the_documented_units_make_the_law_consistent():
    # Each line is an equation of docs/theory.md read with the documented units.
    u = documented_unit
    one, metre, second, newton, joule = (dimension(x) for x in ("1", "m", "s", "N", "J"))
    speed, acceleration, rate = per(metre, second), per(metre, times(second, second)), per(one, second)
    assert u("positions") == u("sensing_range") == u("min_distance") == metre
    assert u("velocities") == speed
    # The plant M x'' + eta x' + tau_d = tau, tau_d = a sin(w i t) 1_n.
    assert times(u("mass"), acceleration) == times(u("damping"), speed) == u("disturbance_amplitude") == newton
    assert times(u("disturbance_frequency"), second) == one
    # The estimates are of the plant's M, eta and the bound beta = |a| sqrt(n) on |tau_d|.
    assert (u("mass_hat"), u("damping_hat"), u("beta_hat")) == (u("mass"), u("damping"), u("disturbance_amplitude"))
    # tau = -k_s s - ...: a force; v = -beta_hat^2 s / (beta_hat |s| + delta): delta adds to beta_hat |s|.
    assert times(u("k_s"), speed) == newton
    assert u("delta") == u("delta_min") == times(u("beta_hat"), speed)
    # zeta = alpha xi + rho, a T-space velocity; the pair force g(q) dT with g ~ k_p / m^2.
    assert u("alpha") == one
    assert per(u("k_p"), metre) == speed
    assert times(u("k_g"), metre) == speed  # logcosh with a Ball: xi = k_g tanh(f) 2 (T - c)
    # The adaptation laws: beta_hat' = k_beta |s|, delta' = -k_delta (delta - delta_min),
    # M_hat' = -k_theta (xr'' . s) (the first unit given for k_theta is the mass estimate's).
    assert times(u("k_beta"), speed) == per(u("beta_hat"), second)
    assert u("k_delta") == rate
    assert times(u("k_theta"), acceleration, speed) == per(u("mass_hat"), second)
    # The leakage rates k_theta sigma_theta and k_beta sigma_beta (theory section 10).
    assert times(u("k_theta"), u("sigma_theta")) == times(u("k_beta"), u("sigma_beta")) == rate
    # V's terms are energies: M |s|^2 / 2, M_tilde^2 / (2 k_theta), beta_tilde^2 / (2 k_beta), delta / k_delta.
    assert times(u("mass"), speed, speed) == joule
    assert per(times(u("mass_hat"), u("mass_hat")), u("k_theta")) == joule
    assert per(times(u("beta_hat"), u("beta_hat")), u("k_beta")) == joule
    assert per(u("delta"), u("k_delta")) == joule


def test_help_shows_the_units_of_alpha_delta_k_beta_and_k_delta():
    text = pydoc.plain(pydoc.render_doc(rt.Scenario))  # what help(rt.Scenario) prints
    shown = parameter_blocks(re.sub(r"^ \|  ", "", text, flags=re.MULTILINE))  # help()'s margin of a class
    for name in ("alpha", "delta", "k_beta", "k_delta"):
        assert name in shown, f"help(rt.Scenario) does not show {name}"
        assert documented_unit(name, shown) == documented_unit(name)
    assert documented_unit("delta", shown) == dimension("W")
    assert documented_unit("k_delta", shown) == dimension("1/s")


# --- the stub against the compiled module ---------------------------------------------------------

STUB = ast.parse(Path(_core.__file__).with_name("_core.pyi").read_text(encoding="utf-8"))


def stub_classes() -> dict[str, dict[str, str]]:
    """Public class name -> {member: "property" or "method"} declared in _core.pyi."""
    out = {}
    for node in STUB.body:
        if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            members = {}
            for item in node.body:
                if isinstance(item, ast.FunctionDef) and not item.name.startswith("_"):
                    decorators = {d.id for d in item.decorator_list if isinstance(d, ast.Name)}
                    members[item.name] = "property" if "property" in decorators else "method"
            out[node.name] = members
    return out


def test_the_stubs_names_are_the_compiled_modules():
    declared = next(ast.literal_eval(node.value) for node in STUB.body if isinstance(node, ast.Assign)
                    and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets))
    assert set(declared) == set(_core.__all__)


# The exceptions add no members of their own.
@pytest.mark.parametrize("name", sorted(n for n in stub_classes() if not n.endswith("Error")))
def test_the_stubs_members_are_the_compiled_classes(name):
    compiled = getattr(_core, name, None)
    assert isinstance(compiled, type), f"_core.pyi declares {name}, which the compiled module does not define"
    members = stub_classes()[name]
    assert set(members) == public(vars(compiled)), name
    for member, kind in members.items():
        is_property = inspect.isdatadescriptor(inspect.getattr_static(compiled, member))
        assert is_property == (kind == "property"), f"{name}.{member} is not a {kind} in the compiled module"


# --- the table of recorded arrays ---------------------------------------------------------------


def test_the_recorded_arrays_table_is_the_compiled_cores():
    from regiontrack import _fields

    assert rt.FIELDS == _fields.FIELDS == tuple(_core.FIELDS)
    assert rt.DIAGNOSTICS == _fields.DIAGNOSTICS == tuple(_core.DIAGNOSTICS)
    # What a run hands over is exactly the table's arrays, each of the table's shape and kind.
    positions = [[-6.0, 0, 0], [-4, 1, 0], [-4, -1, 0], [-2, 0, 1], [-3, 0, -1]]
    sc = rt.Scenario(positions, rt.Region(rt.Ball(4.0), rt.scenarios.seed_motion(3)))
    res = rt.simulate(sc, 0.05, 0.01)
    arrays = res.arrays()
    assert tuple(arrays) == _fields.ARRAYS
    for name, values in arrays.items():
        r = _fields.BY_NAME[name]
        assert values.shape == _fields.shape(name, len(res.t), 5, 3), name
        assert values.dtype == (np.int64 if r.kind == "int" else np.float64), name
        low, high = r.bounds
        assert low is None or values.min() >= low, name
        assert high is None or values.max() <= high, name
    # Result's documentation lists every array.
    assert all(f"    {name} (" in rt.Result.__doc__ for name in _fields.ARRAYS)
