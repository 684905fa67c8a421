"""The import contract: the core is pure, and the layers only look down.

    flatnav/       the core: no services, no entry points, no zenoh, no clocks, sockets,
                   processes, threads or environment
    services/      adapters: may import flatnav, never flatnav_app
    flatnav_app/   entry points (cli, bench, plots): may import both

The installed packages also name no file of tests/ (a non-editable install has none), and
the core keeps no manifest node's name in a constant (a node's part is its manifest entry's).

Two checks, both on the source (every import statement, also inside functions), so a lazy
import cannot hide a dependency: import-linter's contracts in pyproject.toml (the layers, the
core's third-party libraries, and the flight software never importing the simulated world,
flatnav/sim/), and below, for what import-linter does not see, the standard library modules
the core must not use. One check runs the code: what a service imports to start, where a
node's configuration decides it (an idle estimator builds no filter).
"""
import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from importlinter import configuration
from importlinter.application import use_cases

from conftest import ROOT

FORBIDDEN = {"flatnav": {"time", "socket", "subprocess", "threading", "signal", "os", "datetime",
                         "asyncio"}}


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def _violations(package: str) -> list[str]:
    out = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for name in sorted(imported_modules(path)):
            if name.split(".")[0] in FORBIDDEN[package]:
                out.append(f"{path.relative_to(ROOT)} imports {name}")
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_layers_import_only_downwards(package):
    assert _violations(package) == []


def test_the_contract_catches_a_violation(tmp_path, monkeypatch):
    # the check itself can fail: a core module that reads the clock is reported
    core = tmp_path / "flatnav"
    core.mkdir()
    (core / "bad.py").write_text("def f():\n    import time\n    return time.time()\n")
    monkeypatch.setattr("test_layering.ROOT", tmp_path)
    assert _violations("flatnav") == ["flatnav/bad.py imports time"]


def lint_imports(config: Path) -> bool:
    """import-linter's check, without its command line (which reconfigures logging and so
    disables every logger made before it: the other tests' caplog would see nothing)."""
    configuration.configure()
    return use_cases.lint_imports(str(config), cache_dir=None, no_logo=True)


def test_the_import_linter_contracts_are_kept():
    assert lint_imports(ROOT / "pyproject.toml")


def test_the_world_contract_catches_a_violation(tmp_path, monkeypatch):
    # the core copied under another name (the real one is imported already), and control
    # importing the renderer inside a function: the contract of pyproject.toml breaks
    copy = tmp_path / "core_copy"
    shutil.copytree(ROOT / "flatnav", copy, ignore=shutil.ignore_patterns("__pycache__"))
    for path in copy.rglob("*.py"):
        path.write_text(path.read_text().replace("flatnav.", "core_copy."))
    with open(copy / "control.py", "a") as f:
        f.write("\n\ndef _view():\n    from core_copy.sim.render import Renderer\n"
                "    return Renderer\n")
    (tmp_path / "contracts.toml").write_text(
        '[tool.importlinter]\nroot_packages = ["core_copy"]\n\n'
        '[[tool.importlinter.contracts]]\nname = "world"\ntype = "forbidden"\n'
        'source_modules = ["core_copy.*"]\nforbidden_modules = ["core_copy.sim"]\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    config = tmp_path / "contracts.toml"
    assert not lint_imports(config)
    (copy / "control.py").write_text((copy / "control.py").read_text().split("\n\ndef _view")[0])
    assert lint_imports(config)
    sys.modules.pop("core_copy", None)


PACKAGES = ("flatnav", "services", "flatnav_app")   # what pyproject.toml installs
TEST_PATH = re.compile(r"(\.\./)*(tests|fixtures)(/[\w./-]*)?")


def _test_paths(package: str) -> list[str]:
    """String constants of the package's code (docstrings aside) that name tests/ or a
    fixture: a path joined from ``"tests"``, or written ``"tests/fixtures/..."``."""
    out = []
    for path in sorted((ROOT / package).rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        docstrings = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Expr)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                    and id(node) not in docstrings and TEST_PATH.fullmatch(node.value):
                out.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.value!r}")
    return out


@pytest.mark.parametrize("package", PACKAGES)
def test_the_installed_packages_read_no_test_files(package):
    assert _test_paths(package) == []


def _node_name_constants(package: str) -> list[str]:
    """Module-level constants of the package that hold the name of a manifest node (such as
    ``ESTIMATOR = "estimator"``): a node's name and part belong to services/dataflow.yml."""
    from services.manifest import load_manifest

    names = set(load_manifest(everything=True).names)
    out = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.parse(path.read_text(), str(path)).body:
            value = node.value if isinstance(node, (ast.Assign, ast.AnnAssign)) else None
            if isinstance(value, ast.Constant) and value.value in names:
                out.append(f"{path.relative_to(ROOT)}:{node.lineno} {value.value!r}")
    return out


def test_the_core_names_no_node():
    assert _node_name_constants("flatnav") == []


# What ``python -m services.node NAME`` builds before its liveliness token (services/runtime.py:
# the node and its driver's class), for each NAME, in a fresh interpreter: the heavy
# libraries it has then imported.
_STARTED = """
import sys
import services.runtime
from services.bus import InprocBus
from services.manifest import load_class, load_manifest
from services.scenarios import load_scenario
_, cfg = load_scenario(sys.argv[1])
manifest = load_manifest()
for name in sys.argv[2:]:
    manifest.build_node(name, cfg, InprocBus(), manifest.typed_args(name), in_process=False)
    if manifest.nodes[name].driver:
        load_class(manifest.nodes[name].driver)
print(" ".join(sorted({m.split(".")[0] for m in sys.modules} & {"filterpy", "scipy"})))
"""


def _heavy_imports_at_start(scenario: str, names: list[str]) -> str:
    return subprocess.run([sys.executable, "-c", _STARTED, scenario, *names], cwd=ROOT,
                          capture_output=True, text=True, check=True).stdout.strip()


@pytest.mark.flight   # fresh interpreters
def test_only_a_kalman_filter_flown_imports_filterpy_at_start():
    from services.manifest import load_manifest

    # paper: control flies on the truth, so the estimator is idle and builds no filter, and
    # vision builds its tracker's at the first detection: neither has filterpy (about 0.7 s
    # of filterpy's and scipy's imports) before its token
    names = load_manifest().names
    assert {"estimator", "vision"} <= set(names)
    assert _heavy_imports_at_start("paper", names) == ""
    # the check sees a filter's imports: an estimator flown on (paper-estimate) has them
    assert _heavy_imports_at_start("paper-estimate", ["estimator"]) == "filterpy scipy"


_WARMED = """
import logging, sys
from services.manifest import load_manifest
from services.runtime import warm_up
warm_up(load_manifest().nodes["vision"].warm, logging.getLogger()).join()
print(" ".join(sorted({m.split(".")[0] for m in sys.modules} & {"filterpy", "scipy"})))
"""


@pytest.mark.flight   # a fresh interpreter
def test_vision_imports_its_filter_after_its_token():
    """What vision's ``warm`` imports in the background is the filter its tracker builds."""
    got = subprocess.run([sys.executable, "-c", _WARMED], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.strip()
    assert got == "filterpy scipy"


_FIRST_FILTERPY_IMPORT = """
import builtins
from flatnav.tracker import _new_filter
seen, real = [], builtins.__import__
def record(name, globals=None, locals=None, fromlist=(), level=0):
    if name.startswith("filterpy") and level == 0:
        seen.append((name, tuple(fromlist or ())))
    return real(name, globals, locals, fromlist, level)
builtins.__import__ = record
_new_filter()
print(seen[0])
"""


@pytest.mark.flight   # a fresh interpreter
def test_the_tracker_imports_filterpys_package_before_its_filter():
    """A warm import of filterpy on another thread and the first detection's import must
    not take its modules' locks in opposite orders (a deadlock that lost vision once in a
    fresh-clone CI run): the tracker imports the package, whose lock waits for a warm
    import whole, before ``filterpy.kalman``."""
    first = subprocess.run([sys.executable, "-c", _FIRST_FILTERPY_IMPORT], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.strip()
    assert first == "('filterpy', ())"


def test_a_failed_warm_import_is_logged_and_nothing_is_warmed_without_modules(caplog):
    import logging

    from services.runtime import warm_up

    assert warm_up([], logging.getLogger("t")) is None
    with caplog.at_level(logging.INFO):
        warm_up(["json", "flatnav.no_such_module"], logging.getLogger("t")).join(timeout=10)
    assert "warm import of flatnav.no_such_module failed" in caplog.text
