"""PointCloud2 <-> numpy for any field layout, and <-> Sweep."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rugslam.errors import BagError
from rugslam.io.bag_reader import open_bag
from rugslam.io.bag_writer import BagWriter
from rugslam.io.messages import header, msg_class
from rugslam.io.pointcloud2 import (
    DATATYPES,
    array_to_pointcloud2,
    pointcloud2_to_array,
    sweep_from_pointcloud2,
    sweep_to_pointcloud2,
)
from rugslam.types import Sweep


@st.composite
def layouts(draw: st.DrawFn) -> np.dtype:
    """A random point layout: 1-6 fields of any datatype and count 1-3, with random padding."""
    names, formats, offsets, offset = [], [], [], 0
    for i in range(draw(st.integers(1, 6))):
        offset += draw(st.integers(0, 5))  # padding before the field, alignment not required
        base = DATATYPES[draw(st.integers(1, 8))]
        count = draw(st.sampled_from([1, 1, 1, 2, 3]))
        names.append(f"f{i}")
        formats.append(base if count == 1 else np.dtype((base, (count,))))
        offsets.append(offset)
        offset += base.itemsize * count
    itemsize = offset + draw(st.integers(0, 8))  # point_step larger than the fields
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": itemsize})


@st.composite
def clouds(draw: st.DrawFn) -> tuple[np.ndarray, int]:
    """(points filled with random bytes, so NaNs and extremes of every type occur; height)."""
    dtype = draw(layouts())
    height = draw(st.integers(1, 3))
    width = draw(st.integers(0, 5))
    raw = draw(st.binary(min_size=dtype.itemsize * height * width, max_size=dtype.itemsize * height * width))
    return np.frombuffer(raw, dtype).copy(), height


def assert_same_bits(a: np.ndarray, b: np.ndarray) -> None:
    """Field by field, byte for byte (NaN payloads included); padding is not compared."""
    assert a.dtype.names == b.dtype.names
    assert a.shape == b.shape
    for name in a.dtype.names:
        assert a.dtype.fields[name][:2] == b.dtype.fields[name][:2]
        assert a[name].tobytes() == b[name].tobytes(), name


@settings(max_examples=150, deadline=None)
@given(cloud=clouds(), bigendian=st.booleans())
def test_array_msg_array_round_trip_is_bit_exact(cloud: tuple[np.ndarray, int], bigendian: bool) -> None:
    points, height = cloud
    msg = array_to_pointcloud2(
        points, 1_700_000_000_123_456_789, "lidar", height=height, is_bigendian=bigendian
    )
    assert (msg.height, msg.width) == (height, len(points) // height)
    assert msg.point_step == points.dtype.itemsize
    assert msg.is_bigendian == bigendian
    assert len(msg.data) == msg.row_step * msg.height
    assert_same_bits(points, pointcloud2_to_array(msg))


@settings(max_examples=30, deadline=None)
@given(cloud=clouds(), pad=st.integers(1, 7))
def test_padded_rows_are_skipped(cloud: tuple[np.ndarray, int], pad: int) -> None:
    """A cloud whose rows end in padding (row_step > width * point_step) decodes to the same points."""
    points, height = cloud
    msg = array_to_pointcloud2(points, 0, "lidar", height=height)
    rows = np.asarray(msg.data).reshape(height, msg.row_step)
    msg.data = np.hstack([rows, np.full((height, pad), 0xAB, np.uint8)]).reshape(-1)
    msg.row_step += pad
    assert_same_bits(points, pointcloud2_to_array(msg))


def test_hand_packed_big_endian_organized_cloud_decodes_to_known_values() -> None:
    """Bytes laid out by hand (struct): x y z float32, pad, intensity float64, ring uint16, t uint32 ns."""
    PointField = msg_class("sensor_msgs/msg/PointField")
    fields = [
        PointField(name="x", offset=0, datatype=7, count=1),
        PointField(name="y", offset=4, datatype=7, count=1),
        PointField(name="z", offset=8, datatype=7, count=1),
        PointField(name="intensity", offset=16, datatype=8, count=1),
        PointField(name="ring", offset=24, datatype=4, count=1),
        PointField(name="t", offset=28, datatype=6, count=1),
    ]
    point_step = 36  # 4 unused bytes at the end of each point
    records = [
        (1.5, -2.0, 0.25, 17.0, 3, 50_000_000),
        (float("nan"), float("nan"), float("nan"), 0.0, 4, 60_000_000),
        (-8.0, 4.5, 100.0, 255.5, 15, 99_000_000),
        (0.0, 1.0, -1.0, 2.0, 0, 0),
    ]
    data = b"".join(struct.pack(">fff4xdHxxI4x", x, y, z, i, ring, t) for x, y, z, i, ring, t in records)
    assert len(data) == 4 * point_step
    msg = msg_class("sensor_msgs/msg/PointCloud2")(
        header=header(5_000_000_000, "os_lidar"),
        height=2,
        width=2,
        fields=fields,
        is_bigendian=True,
        point_step=point_step,
        row_step=2 * point_step,
        data=np.frombuffer(data, np.uint8),
        is_dense=False,
    )
    points = pointcloud2_to_array(msg)
    assert points.shape == (4,)
    assert points.reshape(msg.height, msg.width)[1, 0]["ring"] == 15
    np.testing.assert_array_equal(points["x"], np.array([1.5, np.nan, -8.0, 0.0], np.float32))
    np.testing.assert_array_equal(points["intensity"], [17.0, 0.0, 255.5, 2.0])
    np.testing.assert_array_equal(points["t"], [50_000_000, 60_000_000, 99_000_000, 0])

    sweep = sweep_from_pointcloud2(msg)  # drops the NaN point, t (uint32 ns) -> float32 s
    assert sweep.stamp_ns == 5_000_000_000 and sweep.frame_id == "os_lidar"
    np.testing.assert_array_equal(sweep.xyz, [[1.5, -2.0, 0.25], [-8.0, 4.5, 100.0], [0.0, 1.0, -1.0]])
    np.testing.assert_allclose(sweep.time, [0.05, 0.099, 0.0], rtol=1e-6)
    np.testing.assert_array_equal(sweep.ring, [3, 15, 0])
    assert sweep.xyz.dtype == np.float64 and sweep.time.dtype == np.float32 and sweep.ring.dtype == np.uint16


@pytest.mark.parametrize(
    ("name", "values", "stamp_ns", "expected_s"),
    [
        ("time", np.array([0.0, 0.05], np.float32), 10**18, [0.0, 0.05]),  # Velodyne: s after stamp
        ("offset_time", np.array([0, 2_500_000], np.uint32), 10**18, [0.0, 0.0025]),  # Livox: ns after
        (
            "timestamp",
            np.array([1_600_000_000.0, 1_600_000_000.08]),
            1_600_000_000 * 10**9,
            [0.0, 0.08],
        ),  # Hesai
        ("t", np.array([10**18 + 1_000_000, 10**18 + 3_000_000], np.uint64), 10**18, [0.001, 0.003]),
    ],
)
def test_time_field_units(name: str, values: np.ndarray, stamp_ns: int, expected_s: list[float]) -> None:
    dtype = np.dtype([("x", "f4"), ("y", "f4"), ("z", "f4"), (name, values.dtype)])
    if values.dtype == np.uint64:  # PointCloud2 has no 64-bit integers: such drivers use float64 seconds
        values = values.astype(np.float64) / 1e9
        dtype = np.dtype([("x", "f4"), ("y", "f4"), ("z", "f4"), (name, "f8")])
    points = np.zeros(2, dtype)
    points[name] = values
    sweep = sweep_from_pointcloud2(array_to_pointcloud2(points, stamp_ns, "lidar"))
    assert sweep.time.dtype == np.float32
    np.testing.assert_allclose(sweep.time, expected_s, atol=2e-6)


def test_sweep_round_trip_and_layout() -> None:
    rng = np.random.default_rng(1)
    sweep = Sweep(
        stamp_ns=123_456_789_000,
        xyz=rng.normal(size=(100, 3)).astype(np.float32).astype(np.float64),
        time=np.linspace(0.0, 0.1, 100, dtype=np.float32),
        intensity=rng.uniform(0, 255, 100).astype(np.float32),
        ring=rng.integers(0, 32, 100).astype(np.uint16),
        frame_id="velodyne",
    )
    msg = sweep_to_pointcloud2(sweep)
    assert [(f.name, f.offset, f.datatype) for f in msg.fields] == [
        ("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("ring", 16, 4), ("time", 20, 7)
    ]  # fmt: skip
    assert msg.point_step == 24 and msg.is_dense and not msg.is_bigendian
    back = sweep_from_pointcloud2(msg)
    assert back.stamp_ns == sweep.stamp_ns and back.frame_id == "velodyne"
    for name in ("xyz", "time", "intensity", "ring"):
        np.testing.assert_array_equal(getattr(back, name), getattr(sweep, name))
    bare = sweep_from_pointcloud2(sweep_to_pointcloud2(Sweep(0, sweep.xyz)))
    assert bare.time is None and bare.intensity is None and bare.ring is None


def test_nan_points_make_a_non_dense_cloud() -> None:
    points = np.zeros(3, [("x", "f4"), ("y", "f4"), ("z", "f4")])
    assert array_to_pointcloud2(points, 0, "lidar").is_dense
    points["y"][1] = np.nan
    msg = array_to_pointcloud2(points, 0, "lidar")
    assert not msg.is_dense
    assert np.isnan(pointcloud2_to_array(msg)["y"][1])
    assert len(sweep_from_pointcloud2(msg)) == 2


def test_malformed_clouds_raise_one_line_errors() -> None:
    points = np.zeros(4, [("x", "f4"), ("y", "f4"), ("z", "f4")])
    msg = array_to_pointcloud2(points, 0, "lidar")
    msg.fields[2].datatype = 9
    with pytest.raises(BagError, match="unknown datatype 9"):
        pointcloud2_to_array(msg)
    msg = array_to_pointcloud2(points, 0, "lidar")
    msg.point_step = 10
    with pytest.raises(BagError, match="past point_step"):
        pointcloud2_to_array(msg)
    msg = array_to_pointcloud2(points, 0, "lidar")
    msg.data = msg.data[:-1]
    with pytest.raises(BagError, match="expected 48"):
        pointcloud2_to_array(msg)
    with pytest.raises(BagError, match="no field 'z'"):
        sweep_from_pointcloud2(array_to_pointcloud2(np.zeros(2, [("x", "f4"), ("y", "f4")]), 0, "lidar"))
    with pytest.raises(BagError, match="cannot hold"):
        array_to_pointcloud2(np.zeros(2, [("x", "i8")]), 0, "lidar")
    with pytest.raises(BagError, match="do not form 3 rows"):
        array_to_pointcloud2(points, 0, "lidar", height=3)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cloud=clouds(), bigendian=st.booleans())
def test_round_trip_through_written_bags(
    tmp_path_factory, cloud: tuple[np.ndarray, int], bigendian: bool
) -> None:
    points, height = cloud
    msg = array_to_pointcloud2(points, 2_000_000_000, "lidar", height=height, is_bigendian=bigendian)
    folder = tmp_path_factory.mktemp("pc2")
    for fmt, name in (("mcap", "bag_mcap"), ("sqlite3", "bag_db3"), ("ros1", "cloud.bag")):
        with BagWriter(folder / name, fmt) as bag:
            bag.write_pointcloud2("/points", msg)
        with open_bag(folder / name) as bag:
            ((topic, stamp, back),) = list(bag.messages())
        assert (topic, stamp, back.is_bigendian, back.height) == ("/points", 2_000_000_000, bigendian, height)
        assert_same_bits(points, pointcloud2_to_array(back))
