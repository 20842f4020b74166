"""SemanticKITTI moving-object label files: round trip, atomic write, wrong lengths."""

from __future__ import annotations

import numpy as np
import pytest

from rugslam.io.labels import (
    MOVING,
    STATIC,
    UNUSED,
    LabelFileError,
    label_path,
    moving_labels,
    read_labels,
    write_labels,
)


def test_round_trip(tmp_path):
    labels = moving_labels(np.array([True, False, False, True]), np.array([True, True, False, True]))
    assert labels.tolist() == [MOVING, STATIC, UNUSED, MOVING]
    path = label_path(tmp_path / "labels", 7)
    assert path.name == "000007.label"
    write_labels(path, labels)
    assert path.stat().st_size == 16
    back = read_labels(path, expected=4)
    assert back.dtype == np.uint32 and back.tolist() == labels.tolist()
    assert np.fromfile(path, "<u4").tolist() == [251, 9, 0, 251]  # little-endian uint32
    assert [p.name for p in path.parent.iterdir()] == ["000007.label"]  # no temporary left


def test_bad_files(tmp_path):
    with pytest.raises(LabelFileError, match="not found"):
        read_labels(tmp_path / "none.label")
    path = tmp_path / "a.label"
    write_labels(path, np.array([9, 9, 9], np.uint32))
    with pytest.raises(LabelFileError, match="3 labels for a cloud of 4 points"):
        read_labels(path, expected=4)
    path.write_bytes(b"\x09\x00\x00")
    with pytest.raises(LabelFileError, match="not a whole number"):
        read_labels(path)
