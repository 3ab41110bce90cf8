"""Machine-readable output is strict JSON: null where a value is missing, never NaN/Infinity."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from appliance.strict_json import dumps, finite_or_none


def _strict(text: str):
    def refuse(word: str):
        raise ValueError(f"not strict JSON: {word}")
    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_become_null_at_any_depth():
    value = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": (2, math.nan),
             "e": np.float32("nan"), "f": np.array([1.5, np.nan]), "g": "NaN", "h": None}
    assert _strict(dumps(value)) == {"a": None, "b": [1.0, None, {"c": None}], "d": [2, None],
                                     "e": None, "f": [1.5, None], "g": "NaN", "h": None}


def test_finite_values_are_kept_as_they_are():
    assert finite_or_none({"x": 1, "y": 2.5, "z": True}) == {"x": 1, "y": 2.5, "z": True}
    assert _strict(dumps({"path": __import__("pathlib").Path("/tmp")})) == {"path": "/tmp"}
    assert _strict(dumps({"n": np.float32(0.5), "a": np.arange(2)})) == {"n": 0.5, "a": [0, 1]}


def test_python_json_would_have_written_nan():
    with pytest.raises(ValueError):
        _strict(json.dumps({"a": math.nan}))


def test_a_json_lines_record_of_an_unmeasured_value_is_strict():
    from appliance.estimator import Result, Status
    from appliance.outputs.jsonl import result_record

    record = result_record("x", 3, Result({"mean_r": math.nan}, Status.NO_DATA, 0.0))
    line = dumps(record, None, separators=(",", ":"))
    assert _strict(line)["values"] == {"mean_r": None}
