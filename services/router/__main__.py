"""``python -m services.router``: a standalone Zenoh router for the services to join.

The launcher embeds its own router; a deployment without it (docker compose,
several machines) runs this one instead. It listens on ``ZENOH_LISTEN``
(comma-separated endpoints, required unless ``ZENOH_CONFIG`` names a config
file), multicast scouting off (services/zenoh_bus.py), until SIGTERM or SIGINT. The
launcher's router reads its ``ZENOH_CONFIG`` (services/access.py: credentials and
access control).

``--standby``: a warm spare. It starts (Python, zenoh, the config) and waits for
SIGUSR1 before it opens the router, so a launcher whose router died has a new one
listening in a few tens of milliseconds instead of a Python start-up (seconds on a
loaded machine, while the vehicle flies on its failsafe).

``--credentials DIR``: docker compose's router. Its config is DIR's, made with fresh
credentials for every user on the deployment's first start and kept after
(services/compose_secrets.py), listening on ``ZENOH_LISTEN`` (default
``tcp/0.0.0.0:7447``) under the key prefix ``FLATNAV_PREFIX`` (default ``flatnav``).

Exit codes (services/runtime.py): 0 stopped by a signal, 2 no endpoint to
listen on, 4 the router session could not be opened.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from pathlib import Path

from flatnav.messages import DEFAULT_PREFIX
from services.access import DEFAULT_LISTEN
from services.compose_secrets import ensure
from services.manifest import load_manifest
from services.priority import router_priority, set_priority
from services.runtime import EXIT_BUS, EXIT_CONFIG, EXIT_OK
from services.zenoh_bus import ZenohConfigError, ZenohSettings, open_session

log = logging.getLogger("flatnav.router")


def main(argv: list[str] | None = None, env=os.environ) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.router",
                                     description="a standalone Zenoh router for flatnav")
    parser.add_argument("--label", default="",
                        help="a tag shown in the process list (the launcher gives its key prefix)")
    parser.add_argument("--standby", action="store_true",
                        help="wait for SIGUSR1 before opening the router (a warm spare)")
    parser.add_argument("--credentials", type=Path, metavar="DIR",
                        help="docker compose's credentials: made in DIR on the first start, "
                             "kept after; the router's config is theirs")
    args = parser.parse_args(argv)
    logging.basicConfig(level="INFO", stream=sys.stderr,
                        format="%(asctime)s router %(levelname)s %(message)s")
    if args.credentials is not None:
        try:
            config, made = ensure(args.credentials,
                                  load_manifest(env.get("FLATNAV_MANIFEST"), everything=True),
                                  env.get("FLATNAV_PREFIX") or DEFAULT_PREFIX,
                                  env.get("ZENOH_LISTEN") or DEFAULT_LISTEN)
        except OSError as exc:
            log.error("the credentials cannot be made in %s: %s", args.credentials, exc)
            return EXIT_CONFIG
        log.info("%s credentials in %s", "fresh" if made else "the deployment's",
                 args.credentials)
        env = {**env, "ZENOH_CONFIG": str(config)}
    settings = ZenohSettings.from_env(env, mode="router")
    if not (settings.listen or settings.config_file):
        log.error("no endpoint to listen on: set ZENOH_LISTEN (e.g. tcp/0.0.0.0:7447) "
                  "or ZENOH_CONFIG")
        return EXIT_CONFIG
    stop = threading.Event()
    go = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):   # before the session: no signal is missed
        signal.signal(sig, lambda signum, _frame: (stop.set(), go.set()))
    if args.standby:
        signal.signal(signal.SIGUSR1, lambda signum, _frame: go.set())
        go.wait()
        if stop.is_set():
            return EXIT_OK
    set_priority(router_priority(load_manifest(env.get("FLATNAV_MANIFEST"), everything=True)),
                 env, log)   # it carries the loop's messages (services/priority.py)
    try:
        session = open_session(settings)
    except ZenohConfigError as exc:
        log.error("%s", exc)
        return EXIT_BUS
    log.info("router up on %s", ", ".join(settings.listen) or settings.config_file)
    try:
        stop.wait()
        log.info("stopping")
    finally:
        session.close()
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
