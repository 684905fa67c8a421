"""docker compose for real, as a user on a fresh clone: a bare ``up`` builds the image, the
router makes the credentials (access control on: services/compose_secrets.py), the flight
flies ``paper`` and ends by itself with the mission's code; the replay profile replays the
recording, the recording in the volume has the ``sim/state`` of ``flatnav run --inproc`` in
the same image byte for byte, then ``down -v``.

Docker comes from ``../shared/tools/docker-offline start`` (beside the clone, where CI
lays shared/; ``FLATNAV_DOCKER_OFFLINE`` names it elsewhere): Debian's docker.io and
docker-compose (v1) and a local ``python:3.11-slim`` stand-in whose pip installs offline.
Nothing is pulled. When Docker cannot be had, the test fails and says why: it never skips.
A daemon the tool started for this test is stopped again at the end.
"""
import os
import re
import shutil
import subprocess

import pytest

from conftest import ROOT, unique_prefix
from flatnav.messages import SIM_STATE
from services.access import PLAY
from services.compose import MISSION, REPLAY
from services.mcap_log import read_log

pytestmark = [pytest.mark.integration, pytest.mark.timeout(900)]

TOOL = ROOT.parent / "shared" / "tools" / "docker-offline"
START_TIMEOUT_S = 600    # first start: apt packages, debootstrap, wheels (about 3 min)
BUILD_TIMEOUT_S = 600
UP_TIMEOUT_S = 300
DOWN_TIMEOUT_S = 120


def _run(argv, timeout_s, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(argv, cwd=ROOT, stdin=subprocess.DEVNULL, capture_output=True,
                          timeout=timeout_s, **kw)


def _docker_up() -> bool:
    return shutil.which("docker") is not None and _run(["docker", "info"], 60).returncode == 0


def _compose_cli() -> list[str]:
    """``docker compose`` (v2) when the plugin is there, else Debian's ``docker-compose``."""
    if _run(["docker", "compose", "version"], 60).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    pytest.fail("no docker compose: neither the v2 plugin nor docker-compose is installed")


@pytest.fixture(scope="module")
def docker():
    """A running Docker daemon and a base image whose offline wheels match pyproject.toml:
    docker-offline start (idempotent: it starts the daemon if none runs and remakes the
    base image when the dependencies changed). Stopped at the end if this fixture started
    it. Without the tool, a daemon that already runs is used as it is."""
    was_up = _docker_up()
    tool = os.environ.get("FLATNAV_DOCKER_OFFLINE") or str(TOOL)
    if os.path.isfile(tool):
        proc = _run(["bash", tool, "start"], START_TIMEOUT_S, text=True)
        if proc.returncode != 0 or not _docker_up():
            pytest.fail(f"Docker could not be started by {tool} start (exit {proc.returncode}): "
                        f"{(proc.stdout + proc.stderr).strip()[-1500:]}")
    elif not was_up:
        pytest.fail(f"Docker is not running and {tool} (docker-offline, from shared/tools "
                    "beside the clone) is missing: set FLATNAV_DOCKER_OFFLINE to it")
    try:
        yield _compose_cli()
    finally:
        if not was_up:
            _run(["bash", tool, "stop"], 120)


def _volume_file(volume: str, path: str, dest) -> None:
    """A file out of a named volume, through a throw-away container without a network."""
    with open(dest, "wb") as f:
        proc = subprocess.run(["docker", "run", "--rm", "--network", "none", "-v",
                               f"{volume}:/data:ro", "flatnav:latest", "cat", path],
                              stdout=f, stderr=subprocess.PIPE, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()[-1500:]


def _states(path, prefix="flatnav"):
    return [p for k, p, _, _ in read_log(path).records if k == SIM_STATE.full_key(prefix)]


def test_a_bare_compose_up_flies_paper_ends_with_its_code_and_records_the_inproc_states(
        docker, tmp_path):
    compose = [*docker, "-p", f"fn{unique_prefix().lower()}"]
    # a fresh machine has no image: a bare up builds it, and the router makes the credentials
    _run(["docker", "image", "rm", "--force", "flatnav:latest"], 120)
    try:
        up = _run([*compose, "up", "--exit-code-from", MISSION], BUILD_TIMEOUT_S + UP_TIMEOUT_S,
                  text=True)
        out = up.stdout + up.stderr
        assert up.returncode == 0, f"docker compose up exited {up.returncode}:\n{out[-4000:]}"
        assert "fresh credentials in /secrets" in out, out[-4000:]   # the router's log
        assert "mission done" in out and "rms_xy_m" in out, out[-4000:]   # the summary
        assert "phase track" in out, "no progress line"
        ps = _run([*compose, "ps", "-q"], 60, text=True).stdout.split()
        running = [c for c in ps if _run(["docker", "inspect", "-f", "{{.State.Running}}", c],
                                         60, text=True).stdout.strip() == "true"]
        assert running == [], "up returned with containers still running"
        replay = _run([*compose, "run", "--rm", REPLAY], UP_TIMEOUT_S, text=True)
        assert replay.returncode == 0 and "outputs match the recording" in replay.stdout, \
            f"replay profile: exit {replay.returncode}\n{replay.stdout[-2000:]}{replay.stderr[-2000:]}"
        # the recording played onto the bus again (the replay profile's play, at 8x its
        # timing), through the router's access control as the play user, under its prefix
        play = _run([*compose, "--profile", REPLAY, "run", "--rm", PLAY, "--rate", "8"],
                    UP_TIMEOUT_S, text=True)
        played = re.search(r"played: (\d+) messages under \S+", play.stdout)
        assert play.returncode == 0 and played and int(played[1]) > 1000, \
            f"play: exit {play.returncode}\n{play.stdout[-2000:]}{play.stderr[-2000:]}"
        project = compose[-1]
        _volume_file(f"{project}_flight-data", "/data/flight.mcap", tmp_path / "flight.mcap")
    finally:
        down = _run([*compose, "down", "-v", "--remove-orphans"], DOWN_TIMEOUT_S, text=True)
    assert down.returncode == 0, down.stderr[-1500:]
    log = read_log(tmp_path / "flight.mcap")
    assert log.truncated is None, f"the recording was not finished: {log.truncated}"
    # the same flight in process, in the same image: the transport must change no byte. (The
    # host's Python is another build: CPython 3.11.7 here against the image's Debian 3.11.2
    # differ in the last bit of a projection from t = 6.7 s, in process as over Zenoh.)
    inproc = tmp_path / "inproc"
    inproc.mkdir(mode=0o777)
    inproc.chmod(0o777)
    ref = _run(["docker", "run", "--rm", "--network", "none", "-v", f"{inproc}:/out",
                "flatnav:latest", "python", "-m", "flatnav_app.cli", "run", "--inproc",
                "--quiet", "--no-report", "--scenario", "paper", "--out", "/out/flight"],
               UP_TIMEOUT_S, text=True)
    assert ref.returncode == 0, ref.stderr[-1500:]
    inproc = inproc / "flight"
    docker_states, inproc_states = _states(tmp_path / "flight.mcap"), _states(inproc / "flight.mcap")
    assert len(docker_states) > 2000
    assert docker_states == inproc_states
