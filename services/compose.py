"""docker-compose.yml, generated from the dataflow manifest (services/dataflow.yml).

``python -m services.compose > docker-compose.yml`` writes it; a test checks the committed
file against it. One container per node of the profiles compose offers, the router, the
mission watcher (``flatnav watch``, ending ``up`` with the mission's code), the replay
profile (``flatnav replay`` of the recording, and ``flatnav play`` of it onto the bus with
its live view), the campaign profile (``flatnav sweep`` on a Dask scheduler and workers,
docs/campaigns.md), and access control's credentials (made by the router on the first
start: services/compose_secrets.py).
"""

from __future__ import annotations

import sys

import yaml

from services import compose_secrets
from services.access import PLAY, PLAY_PREFIXES, ROUTER_PORT, WATCH
from services.manifest import LIVE_PROFILE, Manifest, arg_flags, load_manifest

COMPOSE_PROFILES = ("hardware", "live")   # profiles docker compose offers


def _service_command(manifest: Manifest, name: str, scenario: str, args: dict,
                     profiles: list[str]) -> list[str]:
    cmd = ["python", "-m", *manifest.entry_point(name), "--scenario", scenario]
    if profiles:
        cmd += ["--profile", profiles[0]]
    return cmd + arg_flags(args)


IMAGE = "flatnav:latest"   # built locally by the router's service, never pulled
MISSION = "mission"   # the compose service that follows the flight and ends `up` with its code
REPLAY = "replay"     # the compose profile (and service) that replays the recording


def _compose_client(**depends_on: str) -> dict:
    """What every client of the router shares (built anew each time: no YAML anchors)."""
    return {"environment": {"ZENOH_CONNECT": f"tcp/router:{ROUTER_PORT}",
                            "FLATNAV_PREFIX": "flatnav"},
            "depends_on": {name: {"condition": c} for name, c in
                           {"router": "service_healthy", **depends_on}.items()},
            **_compose_stop()}


def _compose_stop() -> dict:
    return {"init": True, "stop_signal": "SIGTERM", "stop_grace_period": "15s"}


def _compose_watch(scenario: str) -> dict:
    """The one-shot service ``docker compose up --exit-code-from mission`` ends with:
    ``flatnav watch`` prints progress and the summary, and exits with the mission's code;
    compose then stops the others (the recorder finishes the file in the volume)."""
    return {"image": IMAGE, "pull_policy": "never",
            "command": ["python", "-m", "flatnav_app.cli", "watch", "--scenario", scenario],
            **_compose_client()}


def _compose_replay(manifest: Manifest, volumes: list[str], out: str) -> dict:
    """``docker compose run --rm replay [--service NAME]``: a recorded flight fed again to a
    fresh node (in its container, no router), its outputs compared with the recording."""
    return {"image": IMAGE, "pull_policy": "never",
            "entrypoint": ["python", "-m", "flatnav_app.cli", "replay", out],
            "command": ["--service", manifest.replayable()[0]],
            "volumes": [f"{v}:ro" for v in volumes], "profiles": [REPLAY], **_compose_stop()}


def _compose_play(manifest: Manifest, volumes: list[str], out: str) -> dict:
    """``docker compose --profile replay up play``: the recording published onto the bus
    again on its timing (``flatnav play``, ``--rate 1`` unless the command says otherwise),
    under the play's own prefix, and shown in Foxglove by the live profile's nodes, run by
    the play in its container (``--live``) on the port and address they take in compose."""
    live = [e for e in manifest.nodes.values() if LIVE_PROFILE in e.profiles]
    ports = [p for e in live for p in e.ports]
    entry = ["python", "-m", "flatnav_app.cli", "play", out, "--prefix", PLAY_PREFIXES[0]]
    if live:
        entry += ["--live", ports[0].rsplit(":", 1)[1] if ports else ""]
        host = [e.compose_args[arg] for e in live for arg, opt in e.run_args.items()
                if opt == "live_host" and arg in e.compose_args]
        entry += ["--live-host", host[0]] if host else []
    svc = {"image": IMAGE, "pull_policy": "never", "entrypoint": [a for a in entry if a],
           "command": ["--rate", "1"], "volumes": [f"{v}:ro" for v in volumes],
           "profiles": [REPLAY], **_compose_client()}
    if ports:
        svc["ports"] = ports
    return svc


CAMPAIGN = "campaign"   # the compose profile (and volume prefix) of flatnav sweep on Dask
CAMPAIGN_SERVICES = ("scheduler", "worker", "sweep")
DASK_PORT = 8786        # the Dask scheduler's, on the compose network only (not published)
CAMPAIGN_OUT = "/data/sweep"


def _compose_campaign(scenario: str) -> dict:
    """``docker compose --profile campaign up --scale worker=N --exit-code-from sweep sweep``:
    a Dask scheduler, N single-threaded workers (``dask worker``, under its nanny) and
    ``flatnav sweep --scheduler`` on them, its files in the ``campaign-data`` volume. No
    router and no Zenoh: a run is an in-process mission."""
    scheduler = f"tcp://scheduler:{DASK_PORT}"

    def common() -> dict:   # anew for each service: no YAML anchors
        return {"image": IMAGE, "pull_policy": "never", "profiles": [CAMPAIGN]}

    return {
        "scheduler": {**common(), "command": ["dask", "scheduler", "--host", "0.0.0.0", "--port",
                                            str(DASK_PORT), "--no-dashboard"],
                      "healthcheck": {"test": ["CMD", "python", "-c", "import socket; socket."
                                               f"create_connection(('127.0.0.1', {DASK_PORT}), 1)"],
                                      "interval": "1s", "timeout": "2s", "retries": 60},
                      **_compose_stop()},
        "worker": {**common(), "command": ["dask", "worker", scheduler, "--nthreads", "1",
                                         "--no-dashboard"],
                   "depends_on": {"scheduler": {"condition": "service_healthy"}},
                   **_compose_stop()},
        "sweep": {**common(),
                  "entrypoint": ["python", "-m", "flatnav_app.cli", "sweep", "--scheduler",
                                 scheduler, "--out", CAMPAIGN_OUT, "--quiet"],
                  "command": ["--scenario", scenario, "--runs", "20"],
                  "volumes": [f"{CAMPAIGN}-data:/data"],
                  "depends_on": {"scheduler": {"condition": "service_healthy"},
                                 "worker": {"condition": "service_started"}},
                  **_compose_stop()},
    }


def _credentials_hook(services: dict, manifest: Manifest) -> dict:
    """Compose's side of access control (services/compose_secrets.py): the router makes
    the credentials on the first start in a volume per user, and reads its config from
    its own; each client mounts its user's volume alone, read-only (a node as itself, the
    mission watcher as ``watch``; the replay and the campaign use no router). The volumes,
    for the compose file's ``volumes``."""
    folders = [compose_secrets.ROUTER, *compose_secrets.users(manifest)]
    root = compose_secrets.ROOT
    router = services["router"]
    router["command"] = [*router["command"], "--credentials", root]
    router["volumes"] = [f"{compose_secrets.volume(f)}:{root}/{f}" for f in folders]
    for name, svc in services.items():
        if name in ("router", REPLAY, *CAMPAIGN_SERVICES):
            continue
        user = WATCH if name == MISSION else name
        svc["environment"].update({"ZENOH_USER": user, "ZENOH_PASSWORD_FILE":
                                   f"{root}/{user}/{compose_secrets.PASSWORD}"})
        svc["volumes"] = [*svc.get("volumes", []),
                          f"{compose_secrets.volume(user)}:{root}/{user}:ro"]
    return {compose_secrets.volume(f): None for f in folders}


def compose_file(manifest: Manifest, scenario: str = "paper") -> str:
    """docker-compose.yml for the manifest: the router, one container per node, the
    mission watcher and the replay profile."""
    services = {"router": {
        "build": ".", "image": IMAGE, "pull_policy": "build",
        "command": ["python", "-m", "services.router"],
        "environment": {"ZENOH_LISTEN": f"tcp/0.0.0.0:{ROUTER_PORT}"},
        "healthcheck": {"test": ["CMD", "python", "-c", "import socket; socket.create_connection"
                                 f"(('127.0.0.1', {ROUTER_PORT}), 1)"],
                        "interval": "1s", "timeout": "2s", "retries": 30},
        **_compose_stop()},
        MISSION: _compose_watch(scenario)}
    volumes = {}
    for name, e in manifest.nodes.items():
        profiles = [p for p in e.profiles if p in COMPOSE_PROFILES]
        if e.profiles and not profiles:
            continue   # hardware in the loop: the launcher wires it (a pseudo-terminal)
        args = {**e.args, **(e.profile_args.get(profiles[0], {}) if profiles else {}),
                **e.compose_args}
        # the leader starts after the watcher: it is subscribed before the first state
        after = {MISSION: "service_started"} if name == manifest.leader else {}
        svc = {"image": IMAGE, "pull_policy": "never",
               "command": _service_command(manifest, name, scenario, args, profiles),
               **_compose_client(**after)}
        if e.volumes:
            svc["volumes"] = list(e.volumes)
            volumes.update({v.split(":", 1)[0]: None for v in e.volumes})
        if profiles:
            svc["profiles"] = profiles
        if e.devices:
            svc["devices"] = list(e.devices)
        if e.ports:
            svc["ports"] = list(e.ports)
        services[name] = svc
    recorder = manifest.nodes[manifest.recorders[0]] if manifest.recorders else None
    if recorder is not None and recorder.volumes and manifest.replayable():
        services[REPLAY] = _compose_replay(manifest, recorder.volumes,
                                           str(recorder.args[recorder.records]))
        services[PLAY] = _compose_play(manifest, recorder.volumes,
                                       str(recorder.args[recorder.records]))
    services.update(_compose_campaign(scenario))
    volumes[f"{CAMPAIGN}-data"] = None
    volumes.update(_credentials_hook(services, manifest))
    header = ("# Generated from services/dataflow.yml by `python -m services.compose`;\n"
              "# tests/test_deploy_files.py checks that it is up to date. Do not edit by hand.\n"
              "#   docker compose up --exit-code-from mission   # builds the image the first\n"
              "#       time, flies the `paper` mission, prints progress and the summary, ends\n"
              "#       with the mission's exit code\n"
              "#   docker compose --profile hardware up --exit-code-from mission   # + the radio\n"
              "#   docker compose --profile live up --exit-code-from mission   # + the Foxglove\n"
              "#       live view on ws://127.0.0.1:8765\n"
              "#   docker compose run --rm replay [--service NAME]   # replay the recording\n"
              "#   docker compose --profile replay up play   # play it onto the bus, on its\n"
              "#       timing, in Foxglove on ws://127.0.0.1:8765 (docs/services.md, play)\n"
              "#   docker compose --profile campaign up --scale worker=4 --exit-code-from sweep\n"
              "#       sweep   # flatnav sweep on a Dask scheduler and 4 workers (docs/campaigns.md)\n"
              "#   docker compose down -v   # remove the containers, the recording and the\n"
              "#       credentials (fresh ones on the next up)\n"
              "# One image, built once by the router service, shared by every service\n"
              "# (pull_policy: never on the others: nothing is pulled from a registry). The\n"
              "# router listens on 0.0.0.0 inside its container, on the compose network only.\n"
              "# docs/deploy.md: several hosts, routers per site, TLS.\n"
              "# Access control (services/access.py): the router makes a password per service\n"
              "# on the first up, in a volume per service; each service mounts its own\n"
              "# (services/compose_secrets.py).\n")
    body = yaml.safe_dump({"services": services, "volumes": volumes},
                          sort_keys=False, default_flow_style=None, width=100)
    return header + body.replace("null\n", "{}\n")


def main(argv: list[str]) -> int:
    if len(argv) > 1 or argv[:1] == ["-h"] or argv[:1] == ["--help"]:
        print("usage: python -m services.compose [MANIFEST]", file=sys.stderr)
        return 2
    sys.stdout.write(compose_file(load_manifest(argv[0] if argv else None, everything=True)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))


