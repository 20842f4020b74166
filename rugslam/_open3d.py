"""The one place that imports open3d.

open3d's Linux wheel links against the system library ``libusb-1.0.so.0``, which a fresh
machine does not have. The ``libusb-package`` wheel ships a copy; loading it into the
process with RTLD_GLOBAL before open3d is imported satisfies the dynamic linker without an
apt step. Everything in rugslam does ``from rugslam._open3d import o3d``.
"""

from __future__ import annotations

import ctypes

try:
    import open3d as o3d
except ImportError as first_error:  # pragma: no cover - depends on the machine
    if "libusb" not in str(first_error):
        raise
    import libusb_package

    ctypes.CDLL(str(libusb_package.get_library_path()), mode=ctypes.RTLD_GLOBAL)
    import open3d as o3d

__all__ = ["o3d"]
