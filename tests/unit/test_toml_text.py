"""The one TOML writer: whatever it writes, ``tomllib`` reads back as the value written."""

from __future__ import annotations

import math
import tomllib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from airframe.toml_text import TomlWriteError, toml_document, toml_value

keys = st.text(min_size=1, max_size=8)
scalars = st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats(allow_nan=False) \
    | st.text(max_size=12)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3)
                      | st.dictionaries(keys, inner, max_size=3), max_leaves=8)


@given(st.dictionaries(keys, values, max_size=5))
def test_a_document_parses_to_the_data_written(data: dict) -> None:
    assert tomllib.loads(toml_document(data)) == data


def test_nan_and_infinities_keep_their_toml_names() -> None:
    back = tomllib.loads(toml_document({"a": math.nan, "b": math.inf, "c": -math.inf}))
    assert math.isnan(back["a"]) and back["b"] == math.inf and back["c"] == -math.inf


def test_a_value_without_a_toml_type_is_named() -> None:
    with pytest.raises(TomlWriteError, match=r"cannot be written as TOML: None \(NoneType\)"):
        toml_value({"x": [1, None]})
