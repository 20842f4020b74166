"""sensor_msgs/PointCloud2 <-> numpy structured arrays, and <-> :class:`rugslam.types.Sweep`.

A PointCloud2 is a table of ``height * width`` records of ``point_step`` bytes, each row
``row_step`` bytes long; its ``fields`` give each column's name, byte offset, datatype (1..8,
INT8..FLOAT64) and count. That is exactly a numpy structured dtype with explicit offsets and
itemsize, so decoding is one ``np.frombuffer`` whatever the layout (padding, unused bytes,
big-endian data, fields with count > 1).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rugslam.errors import BagError
from rugslam.io.messages import byte_array, header, msg_class, time_to_ns
from rugslam.types import NS_PER_S, Sweep

#: PointField datatype -> numpy type (sensor_msgs/PointField constants).
DATATYPES: dict[int, np.dtype] = {
    1: np.dtype(np.int8),
    2: np.dtype(np.uint8),
    3: np.dtype(np.int16),
    4: np.dtype(np.uint16),
    5: np.dtype(np.int32),
    6: np.dtype(np.uint32),
    7: np.dtype(np.float32),
    8: np.dtype(np.float64),
}
_DATATYPE_OF = {dtype: code for code, dtype in DATATYPES.items()}

#: Per-point time field names used by common drivers (Velodyne, Ouster, Hesai, Livox, ...).
TIME_FIELDS = ("time", "t", "timestamp", "offset_time", "time_offset")
INTENSITY_FIELDS = ("intensity", "i", "reflectivity")
RING_FIELDS = ("ring", "channel", "line")

#: Float times above this are absolute (seconds since the epoch), not offsets in a sweep.
_ABSOLUTE_S = 1e6
#: Integer times above this are absolute nanoseconds since the epoch.
_ABSOLUTE_NS = 1e15


def cloud_dtype(msg: Any) -> np.dtype:
    """The structured dtype of one point of ``msg``, in the message's byte order."""
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype not in DATATYPES:
            raise BagError(f"PointCloud2 field {f.name!r} has unknown datatype {f.datatype} (expected 1..8)")
        base = DATATYPES[f.datatype].newbyteorder(order)
        count = max(int(f.count), 1)  # some drivers write count 0 for scalars
        end = f.offset + base.itemsize * count
        if end > msg.point_step:
            raise BagError(
                f"PointCloud2 field {f.name!r} ends at byte {end}, past point_step {msg.point_step}"
            )
        names.append(f.name)
        formats.append(base if count == 1 else np.dtype((base, (count,))))
        offsets.append(int(f.offset))
    if len(set(names)) != len(names):
        raise BagError(f"PointCloud2 has duplicate field names: {names}")
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)})


def pointcloud2_to_array(msg: Any) -> np.ndarray:
    """Decode a PointCloud2 into a structured array of shape (height * width,), native byte order.

    Organized clouds are flattened row-major: ``arr.reshape(msg.height, msg.width)`` is the
    grid. Field offsets and point_step carry over into the dtype; NaN points stay.
    """
    points = _points_view(msg)
    # one copy: a writable array in native order that does not hold on to the message's buffer
    return points.astype(_native(points.dtype))


def _points_view(msg: Any) -> np.ndarray:
    """The message's points as a read-only structured view of its bytes, in the message's byte
    order (see :func:`pointcloud2_to_array`)."""
    dtype = cloud_dtype(msg)
    height, width = int(msg.height), int(msg.width)
    row_bytes = width * msg.point_step
    if msg.row_step < row_bytes:
        raise BagError(f"PointCloud2 row_step {msg.row_step} < width * point_step = {row_bytes}")
    data = byte_array(msg.data)
    if data.size < height * msg.row_step - (msg.row_step - row_bytes):
        raise BagError(f"PointCloud2 data has {data.size} bytes, expected {height * msg.row_step}")
    if height * width == 0:
        return np.zeros(0, dtype=dtype.newbyteorder("="))
    if msg.row_step == row_bytes:
        rows = data[: height * row_bytes]
    else:  # rows padded at the end: keep the first width * point_step bytes of each
        padded = np.zeros(height * msg.row_step, np.uint8)
        padded[: data.size] = data[: padded.size]
        rows = padded.reshape(height, msg.row_step)[:, :row_bytes].reshape(-1)
    return np.frombuffer(np.ascontiguousarray(rows), dtype=dtype)


def array_to_pointcloud2(
    arr: np.ndarray,
    stamp_ns: int,
    frame_id: str,
    height: int = 1,
    is_bigendian: bool = False,
    is_dense: bool | None = None,
) -> Any:
    """Encode a structured array as a sensor_msgs/msg/PointCloud2.

    The layout is the array's dtype: its field offsets and itemsize become the PointFields
    and point_step. ``height`` > 1 makes an organized cloud of ``len(arr) // height``
    columns. ``is_dense`` defaults to "no NaN or inf in any float field".
    """
    arr = np.asarray(arr).reshape(-1)
    if arr.dtype.names is None:
        raise BagError("array_to_pointcloud2 needs a structured array (fields x, y, z, ...)")
    if height < 1 or arr.size % height:
        raise BagError(f"{arr.size} points do not form {height} rows")
    PointField = msg_class("sensor_msgs/msg/PointField")
    fields = []
    for name in arr.dtype.names:
        ftype, offset = arr.dtype.fields[name][:2]
        base, count = (ftype.base, int(np.prod(ftype.shape))) if ftype.shape else (ftype, 1)
        code = _DATATYPE_OF.get(base.newbyteorder("="))
        if code is None:
            raise BagError(f"field {name!r} has type {base}, which PointCloud2 cannot hold")
        fields.append(PointField(name=name, offset=int(offset), datatype=code, count=count))
    dtype = _native(arr.dtype).newbyteorder(">" if is_bigendian else "<")
    # Copy field by field into zeroed memory: astype() would leave padding bytes uninitialised,
    # and identical clouds must serialise to identical bytes (deterministic bags).
    packed = np.zeros(arr.shape, dtype)
    for name in arr.dtype.names:
        packed[name] = arr[name]
    data = np.frombuffer(packed.tobytes(), np.uint8)
    if is_dense is None:
        is_dense = all(
            np.isfinite(arr[n]).all() for n in arr.dtype.names if arr.dtype.fields[n][0].base.kind == "f"
        )
    width = arr.size // height
    return msg_class("sensor_msgs/msg/PointCloud2")(
        header=header(stamp_ns, frame_id),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=bool(is_bigendian),
        point_step=arr.dtype.itemsize,
        row_step=arr.dtype.itemsize * width,
        data=data,
        is_dense=bool(is_dense),
    )


def _native(dtype: np.dtype) -> np.dtype:
    """``dtype`` with every field in native byte order, offsets and itemsize kept."""
    return dtype.newbyteorder("=")


# ---------------------------------------------------------------------------------------
# Sweep <-> PointCloud2


def sweep_from_pointcloud2(msg: Any) -> Sweep:
    """A lidar sweep from a PointCloud2: xyz (float64), per-point time, intensity, ring.

    Points whose x, y or z is not finite (the holes of non-dense clouds) are dropped. The
    time field is the first of :data:`TIME_FIELDS` present and becomes float32 seconds after
    header.stamp: float fields are seconds, integer fields nanoseconds (Ouster ``t``, Livox
    ``offset_time``); values that are plainly absolute (> 1e6 s or > 1e15 ns, as Hesai's
    ``timestamp``) have the header stamp subtracted.
    """
    # each field is read out of the message's bytes once, into an array of its own: no copy of
    # the whole structured cloud first, and the finite test on the contiguous axes (on the rows
    # of the (N, 3) array, numpy's strided reduction cost ten times as much)
    points = _points_view(msg)
    names = points.dtype.names or ()
    missing = [axis for axis in "xyz" if axis not in names]
    if missing:
        raise BagError(f"PointCloud2 has no field {missing[0]!r} (fields: {', '.join(names)})")
    axes = [points[axis].astype(np.float64) for axis in "xyz"]
    keep = np.isfinite(axes[0]) & np.isfinite(axes[1]) & np.isfinite(axes[2])
    xyz = np.stack(axes, axis=1)
    if not keep.all():  # a dense cloud (the usual case) is not copied again
        points, xyz = points[keep], xyz[keep]
    stamp_ns = time_to_ns(msg.header.stamp)

    time_name = _first(names, TIME_FIELDS)
    intensity_name = _first(names, INTENSITY_FIELDS)
    ring_name = _first(names, RING_FIELDS)
    return Sweep(
        stamp_ns=stamp_ns,
        xyz=xyz,
        time=None if time_name is None else _relative_seconds(points[time_name], stamp_ns),
        intensity=None if intensity_name is None else points[intensity_name].astype(np.float32),
        ring=None if ring_name is None else points[ring_name].astype(np.uint16),
        frame_id=msg.header.frame_id,
    )


def _first(names: tuple[str, ...], candidates: tuple[str, ...]) -> str | None:
    return next((name for name in candidates if name in names), None)


def _relative_seconds(values: np.ndarray, stamp_ns: int) -> np.ndarray:
    """Per-point times in the field's unit -> float32 seconds after ``stamp_ns``."""
    if values.size == 0:
        return np.zeros(0, np.float32)
    if values.dtype.kind == "f":
        # the median: one corrupt value (inf, 3e38) must not make every time look absolute;
        # the max first, as the median (a partial sort) is only needed where some value is large
        with np.errstate(invalid="ignore"):
            largest = np.nanmax(np.abs(np.where(np.isfinite(values), values, 0)))
        if largest > _ABSOLUTE_S:
            seconds = values.astype(np.float64)
            finite = np.abs(seconds[np.isfinite(seconds)])
            if np.median(finite) > _ABSOLUTE_S:
                return (seconds - stamp_ns / NS_PER_S).astype(np.float32)
        return values.astype(np.float32)
    nanoseconds = values.astype(np.int64)
    magnitude = np.abs(nanoseconds)
    if magnitude.max() > _ABSOLUTE_NS and np.median(magnitude) > _ABSOLUTE_NS:
        nanoseconds = nanoseconds - stamp_ns
    return (nanoseconds / NS_PER_S).astype(np.float32)


def sweep_dtype(sweep: Sweep) -> np.dtype:
    """The point layout sweep_to_pointcloud2 writes: x y z intensity (float32), ring (uint16), time.

    Fields the sweep lacks (None) are left out, so a sweep survives the round trip as it was.
    Each field is aligned to its size; point_step is rounded up to 4 bytes.
    """
    layout = [("x", np.float32), ("y", np.float32), ("z", np.float32)]
    if sweep.intensity is not None:
        layout.append(("intensity", np.float32))
    if sweep.ring is not None:
        layout.append(("ring", np.uint16))
    if sweep.time is not None:
        layout.append(("time", np.float32))
    names, formats, offsets, offset = [], [], [], 0
    for name, ftype in layout:
        size = np.dtype(ftype).itemsize
        offset = -(-offset // size) * size
        names.append(name)
        formats.append(ftype)
        offsets.append(offset)
        offset += size
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": -(-offset // 4) * 4})


def sweep_to_pointcloud2(sweep: Sweep) -> Any:
    """Encode a sweep as an unorganized, little-endian PointCloud2 (see :func:`sweep_dtype`)."""
    xyz = np.asarray(sweep.xyz, dtype=np.float64).reshape(-1, 3)
    points = np.zeros(xyz.shape[0], dtype=sweep_dtype(sweep))
    points["x"], points["y"], points["z"] = xyz.T
    for name, values in (("intensity", sweep.intensity), ("ring", sweep.ring), ("time", sweep.time)):
        if values is not None:
            if len(values) != len(points):
                raise BagError(f"sweep has {len(points)} points but {len(values)} {name} values")
            points[name] = values
    return array_to_pointcloud2(points, sweep.stamp_ns, sweep.frame_id)
