"""Named scenarios: ``<name>.toml`` in this package (package data, so an installed copy
has them) or a path to a TOML file.

A scenario is a TOML document whose tables override the defaults of
:mod:`flatnav.config`. A top-level ``base = "name"`` starts from another
scenario. This module reads files (it is called once, at the entry point).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from flatnav.config import Config, ConfigError, config_from_dict

SCENARIO_DIR = Path(__file__).resolve().parent
DEFAULT_SCENARIO = "paper"


def available() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def scenario_path(spec: str | None = None) -> Path:
    """The absolute TOML path of a scenario name or path (what child processes are given)."""
    return _resolve(spec or DEFAULT_SCENARIO).resolve()


def _resolve(spec: str, relative_to: Path | None = None) -> Path:
    """A scenario name, or a TOML path (a relative ``base`` path is from the including file)."""
    p = Path(spec)
    if relative_to is not None and p.suffix == ".toml" and not p.is_absolute():
        p = relative_to / p
    if p.suffix in (".toml", ".json") or p.is_file():   # a folder of that name is not one
        if not p.is_file():
            raise ConfigError(f"scenario file {spec} does not exist")
        return p
    named = SCENARIO_DIR / f"{spec}.toml"
    if not named.is_file():
        raise ConfigError(f"unknown scenario {spec!r} (available: {', '.join(available())})")
    return named


def _read(path: Path, seen: tuple[Path, ...]) -> dict:
    if path.resolve() in seen:
        raise ConfigError(f"{path}: 'base' chain loops back on itself")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: malformed TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"{path}: base: expected a scenario name or a TOML path")
    return _merge(_read(_resolve(base, path.parent), seen + (path.resolve(),)), data)


def load_scenario(spec: str | None = None) -> tuple[str, Config]:
    """(name, config) of a scenario name, a TOML path, or a JSON file holding a whole
    config (as a recording stores it); ConfigError on any problem."""
    path = _resolve(spec or DEFAULT_SCENARIO)
    if path.suffix == ".json":
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ConfigError(f"{path}: cannot read a JSON config: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a JSON object")
    else:
        data = _read(path, ())
    try:
        return path.stem, config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path.name}: {exc}") from None
