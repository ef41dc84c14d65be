"""Building blocks for the JSON Schemas of trackrl's JSON channels (draft 2020-12).

Every JSON channel an artifact writes is registered with a schema that names its fields
(:meth:`trackrl_core.artifacts.ArtifactWriter.write` refuses a bare ``{"type": "object"}``), so Foxglove
and :mod:`trackrl.mcap_check` know what a message holds. Each stage keeps its channels' schemas next
to the code that writes them, built from these pieces::

    SUMMARY = obj({"steps": INT, "mean_reward": NUM_OR_NULL}, required=["steps"])
"""

from __future__ import annotations

INT = {"type": "integer"}
NUM = {"type": "number"}
STR = {"type": "string"}
BOOL = {"type": "boolean"}
INT_OR_NULL = {"type": ["integer", "null"]}
NUM_OR_NULL = {"type": ["number", "null"]}
STR_OR_NULL = {"type": ["string", "null"]}
NUM_LIST = {"type": "array", "items": NUM}
INT_LIST = {"type": "array", "items": INT}
STR_LIST = {"type": "array", "items": STR}
NUM_MAP = {"type": "object", "additionalProperties": NUM_OR_NULL}   # {name: number}
ANY_MAP = {"type": "object"}                                        # only as a field, never a channel


def obj(properties: dict, required: list[str] | tuple[str, ...] | None = None, *,
        title: str | None = None) -> dict:
    """An object schema with ``properties``; ``required`` defaults to all of them."""
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "type": "object",
              "properties": properties, "required": list(properties if required is None else required)}
    if title:
        schema["title"] = title
    return schema
