"""Protobuf classes of Foxglove schemas, built from the schema bytes a recording carries.

A recording's ``protobuf`` channels hold their schema as a FileDescriptorSet (what
foxglove-sdk's ``get_schema()`` gives); this turns one into a message class
(google.protobuf) to parse the recorded messages with: the recording reads its camera
back, and the tests check every Foxglove message against the official schemas.
"""

from __future__ import annotations

from functools import lru_cache

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory


@lru_cache(maxsize=None)
def message_class(schema_name: str, descriptor_set: bytes):
    """The class of message ``schema_name`` (e.g. ``foxglove.CompressedImage``) described
    by ``descriptor_set``; KeyError when the set does not define it."""
    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
