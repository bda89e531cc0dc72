"""``jsonable``: plain JSON values, each kind of leaf by its rule (numpy to Python, non-finite
numbers to None, booleans kept as booleans), walked through dicts, lists and tuples."""

from __future__ import annotations

import json
import math
from collections import OrderedDict

import numpy as np

from advisor.jsonable import jsonable


def test_leaves_by_kind():
    assert jsonable(1.5) == 1.5
    assert type(jsonable(1.5)) is float
    assert jsonable(math.inf) is None
    assert jsonable(-math.inf) is None
    assert jsonable(math.nan) is None
    assert jsonable(np.float64(2.5)) == 2.5
    assert type(jsonable(np.float64(2.5))) is float
    assert jsonable(np.float32(np.inf)) is None
    assert jsonable(np.float64(np.nan)) is None
    assert jsonable(7) == 7
    assert type(jsonable(7)) is int
    assert type(jsonable(np.int64(7))) is int
    # a bool stays a bool (Python's bool is an int subclass; JSON's true is not 1)
    assert jsonable(True) is True
    assert jsonable(np.bool_(False)) is False
    assert jsonable("x") == "x"
    assert jsonable(None) is None


def test_containers_are_walked():
    value = {
        "a": (1, np.float64(np.nan), [np.int32(3), {"b": np.inf}]),
        "c": OrderedDict(d=np.bool_(True)),
    }
    out = jsonable(value)
    assert out == {"a": [1, None, [3, {"b": None}]], "c": {"d": True}}
    assert type(out["a"]) is list
    assert type(out["c"]) is dict
    # strict JSON (no NaN or Infinity tokens) round-trips it
    assert json.loads(json.dumps(out, allow_nan=False)) == out
