"""specs/dataset.schema.json and the library's schema constants say the same thing."""
from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from ndiv_data import constraints
from ndiv_data.io import schema

SPEC = json.loads((Path(__file__).resolve().parents[1] / "specs" / "dataset.schema.json").read_text())


def as_spec(arrays: dict) -> dict:
    return {name: {"dtype": dtype, "rank": rank} for name, (dtype, rank) in arrays.items()}


def test_hdf5_layout_agrees_with_the_library():
    layout = SPEC["x-hdf5"]
    assert tuple(layout["root_attributes"]) == schema.REQUIRED_ATTRS
    assert tuple(layout["json_attributes"]) == schema.JSON_ATTRS
    strip = lambda d: {k: {"dtype": v["dtype"], "rank": v["rank"]} for k, v in d.items()}
    assert strip(layout["arrays"]) == as_spec(schema.ROW_ARRAYS | schema.STATE_ARRAYS)
    assert strip(layout["sparse_arrays"]) == as_spec(schema.SPLIT_ARRAYS)
    assert strip(layout["dense_arrays"]) == as_spec(schema.DENSE_ARRAYS)
    assert SPEC["properties"]["schema"]["const"] == schema.SCHEMA_NAME
    assert schema.SCHEMA_VERSION.startswith("1.")
    assert tuple(layout["optional_root_attributes"]) == schema.OPTIONAL_ATTRS
    assert SPEC["title"] == f"ndiv dataset {schema.SCHEMA_VERSION}"


def test_constraint_families_are_all_specified():
    specified = SPEC["x-hdf5"]["constraint_families"]
    assert set(specified) == set(constraints.FAMILIES), "add the new family to specs/dataset.schema.json and dataset.md"
    for name, cls in constraints.FAMILIES.items():
        fields = [f for f in cls.__dataclass_fields__ if f != "family"]
        assert fields == specified[name]


def test_written_sidecars_follow_the_json_schema(ball_dir):
    for kind in ("sparse", "dense"):
        jsonschema.validate(json.loads((ball_dir / f"{kind}.json").read_text()), SPEC)


def test_a_broken_sidecar_fails_the_json_schema(ball_dir):
    body = json.loads((ball_dir / "sparse.json").read_text())
    body["kind"] = "medium"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(body, SPEC)
