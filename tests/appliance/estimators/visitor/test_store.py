import json

import numpy as np
import pytest

from appliance.errors import InputError
from appliance.estimators.visitor import store


def test_a_file_of_another_feature_is_refused_naming_it(tmp_path):
    path = tmp_path / "old.npz"
    meta = json.dumps({"format": "fieldsense-visitor-1", "names": ["a", "b", "c"]})
    np.savez(path, meta=np.array(meta), features=np.zeros((3, 6608), np.float32), labels=np.arange(3))
    with pytest.raises(InputError, match=r"old\.npz.*fieldsense-visitor-1.*expected 'fieldsense-visitor-2'"):
        store.load(path)


def test_save_then_load_keeps_names_rows_and_labels(tmp_path):
    rows = np.random.default_rng(0).random((6, 13216)).astype(np.float32)
    enrolment = store.EMPTY.add("a", rows[:2]).add("b", rows[2:4]).add("c", rows[4:])
    store.save(enrolment, tmp_path / "v.npz")
    back = store.load(tmp_path / "v.npz")
    assert back.names == ("a", "b", "c") and np.array_equal(back.features, rows)
    assert back.labels.tolist() == [0, 0, 1, 1, 2, 2]
