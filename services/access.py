"""Access control on the bus: a user and password per service, and zenoh's access control.

One source for every router: :func:`router_config` is the JSON5 config the launcher's
router reads (embedded, or ``python -m services.router`` with ``ZENOH_CONFIG``), and the
one ``zenohd -c`` reads in a deployment (``python -m services.access DIR`` writes it with
fresh credentials; docs/services.md, "Access control").

- Authentication: zenoh ``transport/auth/usrpwd``. The router holds a dictionary file
  (``user:password`` per line); each service connects with its own user (its manifest
  name) and password (``ZENOH_USER``, ``ZENOH_PASSWORD_FILE``: services/zenoh_bus.py). A
  client without valid credentials gets no session at all.
- Authorization: zenoh ``access_control``, ``default_permission: deny``. What each
  service may do is derived from its manifest entry (:func:`roles`), never written per
  service: put its ``outputs``; subscribe to its ``inputs`` (the router forwards it those
  puts); answer queries on its ``latched`` outputs (a node reading every key, the
  recorder, is the bus's memory and answers on every key); ask for the latest message
  of its inputs and outputs (a restarted node catches up); hold its liveliness token;
  the leader (the sim) also watches the others' tokens. Every publisher is a zenoh.ext
  advanced publisher whose cache answers on ``<key>/@adv/pub/...`` (services/zenoh_bus.py):
  a node answers there for its ``outputs``, and a node reading every key (the recorder) may
  ask there for every key (``**`` does not match the ``@adv`` chunk). So only control may put
  ``control/command``, and only the nodes with it in their inputs (sim, radio, the
  recorder, the live-view bridge) receive it. The launcher and ``flatnav watch``, which
  follow a flight, may subscribe to what they declare (services/observers.py) and watch
  the tokens.

Rules are on the router's side of each link: ``ingress`` what a client sends to it,
``egress`` what it forwards to a client.
"""

from __future__ import annotations

import json
import os
import secrets
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from services.manifest import LIVE_PROFILE, Manifest, load_manifest
from services.observers import WATCH_INPUTS, launcher_inputs
from services.zenoh_bus import SHARED_MEMORY_OFF

ALL = "**"
ADV = "@adv/**"            # zenoh.ext's own keys under a published key: its cache's queryable
ROUTER_PORT = 7447         # the deployment router's port inside the compose network
LIVE = "live"              # liveliness tokens: <prefix>/live/<service> (flatnav.messages)
DICTIONARY = "users.txt"   # the router's user:password dictionary
PASSWORD_SUFFIX = ".password"
ROUTER_CONFIG = "router.json5"
DEFAULT_LISTEN = f"tcp/0.0.0.0:{ROUTER_PORT}"   # the deployment router (docker compose)


@dataclass(frozen=True)
class Role:
    """What one user may do; keys are topic keys after the prefix (``**``: all)."""
    put: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()
    serve: tuple[str, ...] = ()       # queryables it declares (the latest message, on request)
    query: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()      # liveliness tokens it holds (service names, * : any)
    watch: bool = False               # sees the liveliness tokens of the services
    under: tuple[str, ...] = ()       # its own key prefixes instead of the flights' (play)


LAUNCHER_USER = "launcher"
WATCH = "watch"            # `flatnav watch`, the mission service of docker compose
PLAY = "play"              # `flatnav play`, docker compose's replay profile
PLAY_PREFIXES = ("play", "play/*")   # its --prefix: `play` (compose), `play/<random>` (default)
# a harness on its own private router (tests, replay, benchmarks) drives every node
EVERYTHING = Role(put=(ALL,), subscribe=(ALL,), serve=(ALL,), query=(ALL,), tokens=("*",),
                  watch=True)


def roles(manifest: Manifest) -> dict[str, Role]:
    """Each node's role, from its manifest entry (see the module docstring)."""
    out = {}
    for name in manifest.names:
        e = manifest.nodes[name]
        serve = (ALL,) if ALL in e.inputs else tuple(e.latched)
        out[name] = Role(put=tuple(e.outputs), subscribe=tuple(e.inputs), serve=serve,
                         query=tuple(dict.fromkeys([*e.inputs, *e.outputs])),
                         tokens=(name,), watch=name == manifest.leader)
    return out


def launcher_role(manifest: Manifest) -> Role:
    """The launcher's harness: the flight's progress, its end, and who is alive."""
    return Role(subscribe=tuple(t.key for t in launcher_inputs(manifest)), watch=True)


def watcher_role() -> Role:
    """``flatnav watch``: what the summary is made of, and who is alive."""
    return Role(subscribe=tuple(t.key for t in WATCH_INPUTS), watch=True)


def play_role(manifest: Manifest) -> Role:
    """``flatnav play``: put any recorded topic, and its live view (the live profile's
    nodes, run by the play under its own user) reads theirs; only under the play's own
    prefixes (:data:`PLAY_PREFIXES`), never a flight's: a recording played on a router
    cannot command a vehicle."""
    live = [n for n, e in manifest.nodes.items() if LIVE_PROFILE in e.profiles]
    inputs = tuple(dict.fromkeys(k for n in live for k in manifest.nodes[n].inputs))
    return Role(put=(ALL,), subscribe=inputs, query=inputs, tokens=tuple(live), watch=True,
                under=PLAY_PREFIXES)


def observer_roles(manifest: Manifest) -> dict[str, Role]:
    """The users that follow a flight without being nodes of it, and the play."""
    return {LAUNCHER_USER: launcher_role(manifest), WATCH: watcher_role(),
            PLAY: play_role(manifest)}


def _rule(rule_id: str, messages: list[str], flow: str, keys: Iterable[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages,
            "key_exprs": list(keys)}


def _prefixes(prefix: str | Sequence[str]) -> list[str]:
    """One key prefix, or several: flights sharing one router (services/bench/scale.py), each
    user with the same rights under every prefix."""
    return [prefix] if isinstance(prefix, str) else list(prefix)


def _rules(user: str, role: Role, prefix: str | Sequence[str]) -> list[dict]:
    prefix = role.under or prefix

    def full(keys):
        keys = list(keys)
        return [f"{p}/{k}" for p in _prefixes(prefix) for k in keys]

    live = full(f"{LIVE}/{t}" for t in role.tokens)
    watched = full([f"{LIVE}/*"])
    # Declarations a client is told about, on every key (metadata, no data): zenoh's
    # publisher sends only to subscribers it knows of, and a querier asks the queryables
    # it knows of; a rule on the published key alone would hide the recorder's `**`.
    anything = [ALL]
    wanted = [
        (role.put, "put", ["put"], "ingress"),
        (anything if role.put else (), "subscribers", ["declare_subscriber"], "egress"),
        (role.subscribe, "subscribe", ["declare_subscriber"], "ingress"),
        (role.subscribe, "receive", ["put"], "egress"),
        (role.serve, "serve", ["declare_queryable", "reply"], "ingress"),
        (role.serve, "queried", ["query"], "egress"),
        (role.query, "query", ["query"], "ingress"),
        (role.query, "answered", ["reply"], "egress"),
        (anything if role.query else (), "queryables", ["declare_queryable"], "egress"),
    ]
    # zenoh.ext: each publisher's cache, and the recorder asking it for what it missed
    # (a recovery query is on the subscriber's key expression, ``<prefix>/**/@adv/pub/<zid>/
    # <eid>/**``, and its cache replies with the samples' own keys)
    cached = [f"{k}/{ADV}" for k in role.put]
    recovers = [f"{ALL}/{ADV}"] if ALL in role.subscribe else []
    wanted += [
        (cached, "cache", ["declare_queryable"], "ingress"),
        ([*role.put, *cached], "cache-replies", ["reply"], "ingress"),
        ([f"{ALL}/{ADV}"] if role.put else [], "cache-queried", ["query"], "egress"),
        (recovers, "recover", ["query"], "ingress"),
        (recovers, "recovered", ["reply", "declare_queryable"], "egress"),
    ]
    rules = [_rule(f"{user}:{what}", msgs, flow, full(keys))
             for keys, what, msgs, flow in wanted if keys]
    if live:
        rules.append(_rule(f"{user}:token", ["liveliness_token"], "ingress", live))
    if role.watch:
        rules += [_rule(f"{user}:watch", ["declare_liveliness_subscriber", "liveliness_query"],
                        "ingress", watched),
                  _rule(f"{user}:tokens", ["liveliness_token", "reply"], "egress", watched)]
    return rules


def access_control(users: Mapping[str, Role], prefix: str | Sequence[str]) -> dict:
    """zenoh's ``access_control`` section: one subject, its rules and one policy per user."""
    rules, subjects, policies = [], [], []
    for user, role in users.items():
        mine = _rules(user, role, prefix)
        rules += mine
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"id": user, "rules": [r["id"] for r in mine], "subjects": [user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def router_config(users: Mapping[str, Role], prefix: str | Sequence[str], listen: Iterable[str],
                  dictionary_file: str) -> dict:
    """The router's whole zenoh config (JSON5 is a superset of this JSON)."""
    return {"mode": "router",
            "listen": {"endpoints": list(listen)},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"dictionary_file": dictionary_file}},
                          "shared_memory": SHARED_MEMORY_OFF},
            "access_control": access_control(users, prefix)}


def write_private(path: Path, text: str, mode: int = 0o600) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    os.fchmod(fd, mode)   # an existing file keeps its mode otherwise
    with os.fdopen(fd, "w") as f:
        f.write(text)


def fresh_passwords(users: Iterable[str]) -> dict[str, str]:
    """A new random password per user (URL-safe: never a ':')."""
    return {u: secrets.token_urlsafe(24) for u in users}


def dictionary_text(passwords: Mapping[str, str]) -> str:
    """The router's usrpwd dictionary: ``user:password`` per line."""
    return "".join(f"{u}:{p}\n" for u, p in passwords.items())


@dataclass(frozen=True)
class Credentials:
    """Fresh passwords for a set of users, in ``directory`` (mode 0700, files 0600): the
    router's dictionary ``users.txt`` and one ``<user>.password`` per user."""
    directory: Path
    users: tuple[str, ...]
    file_mode: int = 0o600

    @classmethod
    def fresh(cls, directory: Path, users: Iterable[str],
              file_mode: int = 0o600) -> "Credentials":
        """``file_mode`` 0o644 for docker compose: its secrets are bind mounts that keep the
        host's modes, and the services run as an unprivileged user (the folder, 0700,
        still keeps them from anyone else on the host)."""
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
        users = tuple(users)
        passwords = fresh_passwords(users)
        for user, password in passwords.items():
            write_private(directory / f"{user}{PASSWORD_SUFFIX}", password, file_mode)
        write_private(directory / DICTIONARY, dictionary_text(passwords), file_mode)
        return cls(directory, users, file_mode)

    @classmethod
    def load(cls, directory: Path) -> "Credentials":
        """Credentials written before (``python -m services.access DIR``): the users are
        those with a ``<user>.password`` in ``directory``."""
        users = tuple(sorted(p.name[:-len(PASSWORD_SUFFIX)]
                             for p in Path(directory).glob(f"*{PASSWORD_SUFFIX}")))
        if not users:
            raise ValueError(f"FLATNAV_CREDENTIALS {directory}: no <user>{PASSWORD_SUFFIX} "
                             f"file (write them with python -m services.access)")
        return cls(Path(directory), users)

    @property
    def dictionary(self) -> Path:
        return self.directory / DICTIONARY

    def env(self, user: str) -> dict[str, str]:
        """What a client process needs to connect as ``user`` (services/zenoh_bus.py)."""
        return {"ZENOH_USER": user,
                "ZENOH_PASSWORD_FILE": str(self.directory / f"{user}{PASSWORD_SUFFIX}")}

    def write_router_config(self, users: Mapping[str, Role], prefix: str | Sequence[str],
                            listen: Iterable[str], dictionary_file: str | None = None) -> Path:
        path = self.directory / ROUTER_CONFIG
        conf = router_config(users, prefix, listen, dictionary_file or str(self.dictionary))
        write_private(path, json.dumps(conf, indent=2) + "\n", self.file_mode)
        return path


def main(argv: list[str]) -> int:
    """Write fresh credentials and the router config for every node of the manifest (all
    profiles) and the launcher to DIR: for zenohd (``zenohd -c DIR/router.json5``),
    docker compose's secrets, or ``flatnav run`` joining that router
    (``ZENOH_CONNECT=... FLATNAV_CREDENTIALS=DIR``). ``--dictionary``: the path the
    router will read the dictionary from."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m services.access",
                                description="fresh credentials and the router's config")
    p.add_argument("dir", type=Path, help="where to write them (created, mode 0700)")
    p.add_argument("--prefix", default="flatnav", help="key prefix (default: flatnav)")
    p.add_argument("--listen", default=DEFAULT_LISTEN,
                   help=f"the router's endpoint (default: {DEFAULT_LISTEN})")
    p.add_argument("--dictionary", default=None,
                   help="where the router reads users.txt from (default: DIR/users.txt)")
    p.add_argument("--manifest", default=None, help="dataflow manifest (default: services/dataflow.yml)")
    p.add_argument("--readable", action="store_true",
                   help="files readable by others (mode 0644; the folder stays 0700): for "
                        "docker compose, whose services run as an unprivileged user")
    a = p.parse_args(argv)
    manifest = load_manifest(a.manifest, everything=True)
    users = {**roles(manifest), **observer_roles(manifest)}
    creds = Credentials.fresh(a.dir, users, 0o644 if a.readable else 0o600)
    path = creds.write_router_config(users, a.prefix, [a.listen], a.dictionary)
    print(f"{path}: {len(users)} users ({', '.join(users)})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
