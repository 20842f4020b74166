"""The top-level API: light to import, every advertised name resolves."""

import subprocess
import sys

import pytest

import rugslam


def test_import_rugslam_does_not_load_heavy_libraries():
    code = "import sys, rugslam; print(sorted(m for m in ('gtsam', 'torch', 'open3d') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("name", sorted(rugslam._LAZY))
def test_every_lazy_name_resolves(name):
    assert getattr(rugslam, name).__name__ == name


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        rugslam.nope  # noqa: B018
