"""A regular (non-editable) install carries every file the services read: the wheel built
from a copy of the project holds each file of its packages, and an installed copy, imported
from outside the repository, loads the scenarios and the dataflow manifest from itself.

Offline: the wheel is built without build isolation, by the setuptools of this environment
(the ``test`` extra), and pip is given no index.
"""
import json
import os
import shutil
import site
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from conftest import FIXTURES, ROOT
from services.manifest import load_manifest
from services.scenarios import available

pytestmark = pytest.mark.integration

PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PACKAGES = [p.rstrip("*") for p in PROJECT["tool"]["setuptools"]["packages"]["find"]["include"]]
PIP_TIMEOUT_S = 240

# Run in the installed copy, with nothing of the repository on the path.
PROBE = """
import json, sys
import flatnav, flatnav_app, services
from services.manifest import DEFAULT_MANIFEST, load_manifest
from services.scenarios import available, load_scenario, scenario_path
print(json.dumps({
    "modules": [m.__file__ for m in (flatnav, flatnav_app, services)],
    "paper": str(scenario_path("paper")), "paper_name": load_scenario("paper")[0],
    "through_a_file": load_scenario(sys.argv[1])[0], "available": available(),
    "manifest": str(DEFAULT_MANIFEST), "nodes": sorted(load_manifest(everything=True).nodes)}))
"""


def _pip(*args: str, cwd: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "pip", *args, "--no-index", "-q"], cwd=cwd,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          timeout=PIP_TIMEOUT_S)
    assert proc.returncode == 0, f"pip {args[0]}: {proc.stdout[-1500:]}{proc.stderr[-1500:]}"


def _package_files(src: Path) -> set[str]:
    return {p.relative_to(src).as_posix() for pkg in PACKAGES for p in (src / pkg).rglob("*")
            if p.is_file()}


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, Path, set[str]]:
    """(wheel, the folder it is installed in, the package files of the copy it was built
    from). A copy: a build in the tree writes build/ and an egg-info whose file list a
    later build would reuse, hiding a missing package-data entry."""
    tmp = tmp_path_factory.mktemp("packaging")
    src = tmp / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, src / pkg, ignore=ignore)
    for name in ("pyproject.toml", PROJECT["project"]["readme"]):
        shutil.copy(ROOT / name, src / name)
    _pip("wheel", "--no-deps", "--no-build-isolation", "-w", str(tmp / "wheel"), str(src),
         cwd=tmp)
    (wheel,) = (tmp / "wheel").glob("flatnav-*.whl")
    _pip("install", "--no-deps", "--target", str(tmp / "site"), str(wheel), cwd=tmp)
    return wheel, tmp / "site", _package_files(src)


def test_the_wheel_holds_every_file_of_the_packages(built):
    wheel, _, files = built
    assert {"services/dataflow.yml", "services/scenarios/paper.toml"} <= files
    with zipfile.ZipFile(wheel) as z:
        missing = files - set(z.namelist())
    assert not missing, f"not in the wheel (pyproject.toml, package-data): {sorted(missing)}"


def test_the_installed_copy_reads_its_scenarios_and_manifest_from_any_folder(built, tmp_path):
    _, installed, _ = built
    # -S: no site-packages .pth, so the editable install of the repository cannot answer;
    # the dependencies come from this environment's site-packages, named explicitly
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = os.pathsep.join([str(installed), *site.getsitepackages()])
    proc = subprocess.run([sys.executable, "-S", "-c", PROBE, str(FIXTURES / "short.toml")],
                          cwd=tmp_path, env=env, stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout)
    inside = installed.resolve()
    for path in (*got["modules"], got["paper"], got["manifest"]):
        assert inside in Path(path).resolve().parents, f"{path}: not from the installed copy"
    assert got["paper_name"] == "paper" and got["through_a_file"] == "short"
    assert got["available"] == available()
    assert got["nodes"] == sorted(load_manifest(everything=True).nodes)
