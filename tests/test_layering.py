"""The import contract: the core is pure, and the layers only look down.

    flatnav/       the core: no services, no entry points, no zenoh, no clocks, sockets,
                   processes, threads or environment
    services/      adapters: may import flatnav, never flatnav_app
    flatnav_app/   entry points (cli, bench, plots): may import both

Checked on the source (every import statement, also inside functions), so a lazy
import cannot hide a dependency.
"""
import ast
from pathlib import Path

import pytest

from conftest import ROOT

FORBIDDEN = {
    "flatnav": {"services", "flatnav_app", "zenoh", "time", "socket", "subprocess",
                "threading", "signal", "os", "datetime", "asyncio", "mcap"},
    "services": {"flatnav_app"},
}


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
