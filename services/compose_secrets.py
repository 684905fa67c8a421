"""docker compose's credentials, made on the deployment's first start and kept in volumes.

A bare ``docker compose up`` needs no step before it: the router's container runs
``python -m services.router --credentials /secrets``, which calls :func:`ensure` before it
opens the router. The first time, it writes a fresh password for every user of the
manifest (services/access.py: each node, ``watch``, the launcher) and the router's
dictionary and config; later starts find them and keep them. They live in named volumes,
one per user and one for the router, never in the image:

- ``/secrets/<user>/password`` in the volume ``secrets-<user>``, which the router mounts
  (it writes it) and that user's container mounts read-only, alone: a service sees its
  own password and no other;
- ``/secrets/router/router.json5`` and ``users.txt`` in ``secrets-router``, the router's.

The image holds the empty folders (:func:`folders`, owned by its unprivileged user), so
each new volume starts with that owner. ``docker compose down -v`` removes the volumes,
and the next ``up`` makes fresh credentials.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from services.access import (DICTIONARY, ROUTER_CONFIG, Role, dictionary_text,
                             fresh_passwords, observer_roles, roles, router_config,
                             write_private)
from services.manifest import Manifest, load_manifest

ROOT = "/secrets"      # where every container mounts its volume(s)
ROUTER = "router"      # the router's folder: its config and the dictionary
PASSWORD = "password"  # the file in each user's folder


def users(manifest: Manifest) -> dict[str, Role]:
    """Every user a deployment's router admits: the nodes of every profile and the
    observers (``watch``, the launcher)."""
    return {**roles(manifest), **observer_roles(manifest)}


def volume(user: str) -> str:
    """The named volume of ``user``'s folder (or the router's)."""
    return f"secrets-{user}"


def folders(root: Path, manifest: Manifest) -> list[Path]:
    """The folders the volumes are mounted on: the router's, then one per user."""
    return [root / ROUTER, *(root / u for u in users(manifest))]


def make_folders(root: Path, manifest: Manifest) -> None:
    """Each of :func:`folders`, mode 0700 (the image's build, and a first start)."""
    for folder in folders(root, manifest):
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(folder, 0o700)


def ensure(root: Path, manifest: Manifest, prefix: str, listen: str) -> tuple[Path, bool]:
    """(the router's config, made now): the credentials under ``root`` as they are when
    the config and every user's password are there, else fresh ones for every user."""
    config = root / ROUTER / ROUTER_CONFIG
    admitted = users(manifest)
    if config.exists() and all((root / u / PASSWORD).exists() for u in admitted):
        return config, False
    # the config goes first and comes back last: a start interrupted between makes
    # everything fresh again, never keeps passwords the dictionary does not hold
    config.unlink(missing_ok=True)
    make_folders(root, manifest)
    passwords = fresh_passwords(admitted)
    for user, password in passwords.items():
        write_private(root / user / PASSWORD, password)
    dictionary = root / ROUTER / DICTIONARY
    write_private(dictionary, dictionary_text(passwords))
    conf = router_config(admitted, prefix, [listen], str(dictionary))
    write_private(config, json.dumps(conf, indent=2) + "\n")
    return config, True


def main(argv: list[str]) -> int:
    """``python -m services.compose_secrets folders ROOT``: make the empty folders (the
    image's build)."""
    p = argparse.ArgumentParser(prog="python -m services.compose_secrets",
                                description="the folders docker compose's credential "
                                            "volumes are mounted on")
    p.add_argument("action", choices=["folders"])
    p.add_argument("root", type=Path)
    a = p.parse_args(argv)
    make_folders(a.root, load_manifest(None, everything=True))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
