"""`core.jsonfile`: every tool's report is strict JSON (no NaN / Infinity tokens), written atomically."""

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dexwarp_rs.core.jsonfile import jsonable, write_json


def _strict_load(text: str):
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_numpy_and_non_finite_values_become_plain_json(tmp_path):
    report = {
        "rate": float("nan"),
        "bounds": (float("-inf"), 1.5),
        "n": np.int64(3),
        "flag": np.bool_(True),
        "x": np.float32(0.25),
        "trace": np.array([[1.0, np.nan], [np.inf, 2.0]]),
        7: {"nested": [np.float64("nan"), "text", None]},
    }
    out = write_json(report, tmp_path / "sub" / "r.json")
    back = _strict_load(out.read_text())
    assert back == {
        "rate": None,
        "bounds": [None, 1.5],
        "n": 3,
        "flag": True,
        "x": 0.25,
        "trace": [[1.0, None], [None, 2.0]],
        "7": {"nested": [None, "text", None]},
    }
    assert type(back["n"]) is int and type(back["flag"]) is bool
    assert list(tmp_path.joinpath("sub").iterdir()) == [out]  # no temporary file left behind


def test_a_failed_write_keeps_the_previous_report(tmp_path):
    path = write_json({"ok": 1}, tmp_path / "r.json")
    with pytest.raises(TypeError):
        write_json({"bad": object()}, path)
    assert _strict_load(path.read_text()) == {"ok": 1}


finite_or_not = st.floats(allow_nan=True, allow_infinity=True)
values = st.recursive(
    st.none() | st.booleans() | st.integers() | finite_or_not | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4),
    max_leaves=20,
)


@given(values)
def test_jsonable_round_trips_finite_values_and_nulls_the_rest(value):
    def expected(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, list):
            return [expected(x) for x in v]
        if isinstance(v, dict):
            return {k: expected(x) for k, x in v.items()}
        return v

    text = json.dumps(jsonable(value), allow_nan=False)
    assert _strict_load(text) == expected(value)
