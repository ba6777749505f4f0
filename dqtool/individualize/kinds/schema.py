"""The profile JSON Schema (``schemas/profile.schema.json``) with its kind-dependent parts from :data:`REGISTRY`.

The packaged file is this module's output for the built-in kinds (``tests/test_measurements.py`` checks it); to
regenerate it after adding a kind (from the repository root)::

    python -m dqtool.individualize.kinds.schema > dqtool/individualize/schemas/profile.schema.json
"""

from __future__ import annotations

import copy
import json
import sys
from importlib import resources
from typing import Any

from . import REGISTRY


def packaged_profile_schema() -> dict[str, Any]:
    text = resources.files("dqtool.individualize").joinpath("schemas", "profile.schema.json").read_text("utf-8")
    return json.loads(text)


def profile_schema() -> dict[str, Any]:
    """The profile schema with the kind enum, the kind descriptions and one ``if kind == X then ...`` rule per
    registered kind."""
    schema = copy.deepcopy(packaged_profile_schema())
    kinds = list(REGISTRY.values())
    schema["description"] = (
        "What each measurement name means on one family of rigs: "
        + "; ".join(f"kind {kind.name}: {kind.description}" for kind in kinds)
        + "."
    )
    definition = schema["$defs"]["definition"]
    keys = {key: value for kind in kinds for key, value in kind.site_key_schemas().items()}
    schema["$defs"]["site"]["properties"] = {key: value for key, value in keys.items() if key != "horizontal"} | (
        {"horizontal": {"type": "boolean"}} if "horizontal" in keys else {}
    )
    definition["properties"] = (
        {"kind": {"enum": [kind.name for kind in kinds]}}
        | keys
        | {
            "left": {"$ref": "#/$defs/site"},
            "right": {"$ref": "#/$defs/site"},
        }
    )
    definition["allOf"] = [
        {
            "if": {"properties": {"kind": {"const": kind.name}}, "required": ["kind"]},
            "then": rules[0] if len(rules) == 1 else {"allOf": rules},
        }
        for kind in kinds
        for rules in [kind.schema_rules()]
    ]
    return schema


def render(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    sys.stdout.write(render(profile_schema()))
