import json

import numpy as np
import pytest

from heteronav.errors import InputError
from heteronav.io.atomic import atomic_path, write_json


def test_json_is_strict_nan_and_inf_become_null(tmp_path):
    p = write_json(tmp_path / "m.json", {"a": float("nan"), "b": [np.float32(1.5), np.inf], "c": np.arange(2)})
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [1.5, None], "c": [0, 1]}


def test_a_failed_write_leaves_nothing_and_an_unwritable_place_is_an_input_error(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "out.txt") as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="cannot write there"):
        with atomic_path(tmp_path / "file" / "out.txt"):
            pass
