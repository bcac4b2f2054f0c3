"""The JSON Schema of the Scene Model export (committed as docs/scene_model.schema.json)."""

from __future__ import annotations

import json
from typing import Any

from ._models import SCHEMA_VERSION, SceneModel

SCHEMA_ID = "https://cognitivereality.invalid/scene_model.schema.json"


def scene_model_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``SceneModel.model_dump_json()``."""
    schema = SceneModel.model_json_schema(mode="serialization")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "x-schema-version": SCHEMA_VERSION,
        **schema,
    }


def scene_model_json_schema_text() -> str:
    """The committed file's exact text (sorted keys, 2-space indent, trailing newline)."""
    return json.dumps(scene_model_json_schema(), indent=2, sort_keys=True) + "\n"
