"""Typed node args: what ``args`` of a manifest entry (services/dataflow.yml) may hold.

Each node's struct lives in its folder (``services/<name>/args.py``) and the manifest names
it (``args_type``). The manifest's values are checked against it when the manifest is read,
the command line's (``python -m services.node NAME --<arg> VALUE``) when the service starts,
so a wrong value fails with one line naming the node and the arg, before any bus or
process. A struct may also check one arg against another (``__post_init__``).
"""

from __future__ import annotations

from typing import Any, Mapping, TypeVar

import msgspec

T = TypeVar("T", bound="NodeArgs")


class NodeArgs(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The base of every node's args: immutable, no field it does not declare."""


def typed_args(cls: type[T], values: Mapping[str, Any]) -> T:
    """``values`` as ``cls``; ValueError naming the arg when one is wrong."""
    try:
        return msgspec.convert(dict(values), cls)
    except msgspec.ValidationError as exc:
        raise ValueError(str(exc)) from None


def descriptions(cls: type[NodeArgs]) -> dict[str, str]:
    """Each arg's description (its ``msgspec.Meta``), for a service's ``--help``."""
    schema = msgspec.json.schema(cls)["$defs"][cls.__name__]
    return {k: p["description"] for k, p in schema["properties"].items() if "description" in p}


def as_kwargs(args: NodeArgs) -> dict[str, Any]:
    """The struct as the keyword arguments a node class takes."""
    return msgspec.structs.asdict(args)
