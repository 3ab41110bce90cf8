"""The open-set AUC of the gesture table: novel against correctly recognised known scores."""

import numpy as np
import pytest

from appliance.harness.bench.gesture_loso import novel_rejected, open_set_auc


def _rows(novel, known, subject, wrong=()):
    """Rows (novel, score, nearest right, subject)."""
    return ([(1, s, 0, subject) for s in novel] + [(0, s, 1, subject) for s in known]
            + [(0, s, 0, subject) for s in wrong])


def test_auc_is_the_share_of_novel_known_pairs_ordered_right():
    rows = np.array(_rows([2.0, 3.0], [1.0, 2.5], 1) + _rows([0.5], [1.0, 0.2], 2), float)
    auc = open_set_auc(rows)
    # subject 1: (2 > 1), (2 < 2.5), (3 > 1), (3 > 2.5): 3 of 4; subject 2: 0.5 > 0.2 only: 1 of 2
    assert auc["s1"] == pytest.approx(0.75) and auc["s2"] == pytest.approx(0.5)
    # pooled: novel {2, 3, 0.5} against known {1, 2.5, 1, 0.2}: pairs won 3 + 4 + 1 = 8 of 12
    assert auc["pooled"] == pytest.approx(8 / 12)


def test_ties_count_half_and_wrongly_recognised_known_trials_are_left_out():
    rows = np.array(_rows([1.0], [1.0], 3, wrong=[5.0]), float)
    assert open_set_auc(rows) == {"pooled": pytest.approx(0.5), "s3": pytest.approx(0.5)}


def test_novel_rejected_per_left_out_class_counts_only_its_novel_rows():
    rows = np.array([(1, 1.5, 0, 1), (1, 0.5, 0, 1), (1, 2.0, 0, 1), (0, 3.0, 1, 1)], float)
    labels = np.array(["wave", "wave", "knock", "wave"])  # the last: a known wave, not counted
    assert novel_rejected(rows, labels) == {"knock": 1.0, "wave": 0.5}
