"""The malformed messages of loadshare_ros.sim.fuzz (bench/bench_fuzz.py and test/ros/test_fuzz.py
send them to the nodes): every kind of every input type, reproducible, never the valid bytes."""

from __future__ import annotations

import numpy as np
import pytest

from loadshare_ros.core.pointcloud import openni_buffer
from loadshare_ros.sim import fuzz

SAMPLES = {t: fuzz.sample(t, np.random.default_rng(1)) for t in fuzz.INPUT_TYPES}
SAMPLES["organized"] = fuzz.cloud(
    fuzz.header("cam", 1_700_000_000 * 10**9),
    openni_buffer(np.random.default_rng(2).normal(size=(12, 16, 3))),
)


def test_at_least_fifteen_kinds_and_every_input_type_has_a_dozen():
    assert len(fuzz.KINDS) >= 15
    assert all(len(fuzz.kinds_for(t)) >= 12 for t in fuzz.INPUT_TYPES)
    assert len(fuzz.kinds_for(fuzz.POINTCLOUD2)) >= 25


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_every_kind_makes_bytes_reproducibly_and_leaves_the_valid_message_alone(name):
    msg = SAMPLES[name]
    valid = fuzz.serialize(msg)
    changed = 0
    for kind in fuzz.kinds_for(msg.__msgtype__):
        for seed in range(8):
            data = fuzz.mutate(kind, msg, np.random.default_rng(seed))
            assert isinstance(data, bytes) and data  # never empty: see random_bytes
            assert data == fuzz.mutate(kind, msg, np.random.default_rng(seed))
            changed += data != valid
        assert fuzz.serialize(msg) == valid
    assert changed >= 0.8 * 8 * len(fuzz.kinds_for(msg.__msgtype__))


def test_a_big_endian_cloud_holds_the_same_points():
    from loadshare_ros.core.pointcloud import Field, cloud_view, xyz_view

    msg = SAMPLES["organized"]
    data = fuzz.mutate("big_endian_cloud", msg, np.random.default_rng(0))
    swapped = fuzz.deserialize(data, fuzz.POINTCLOUD2)

    def xyz(m):
        fields = [Field(f.name, f.offset, f.datatype, f.count) for f in m.fields]
        return xyz_view(
            cloud_view(fields, m.point_step, m.row_step, m.height, m.width, m.is_bigendian, m.data)
        )

    assert swapped.is_bigendian and not msg.is_bigendian
    np.testing.assert_array_equal(xyz(swapped), xyz(msg))
