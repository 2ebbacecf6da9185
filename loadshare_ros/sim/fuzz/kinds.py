"""The kinds of malformed message: their registry and those that apply to any message type
(the bytes themselves, the header, values, arrays). PointCloud2 layouts are ``cloud_kinds``."""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from loadshare_ros.core.pointcloud import FLOAT32, FLOAT64, Field, cloud_dtype
from loadshare_ros.sim.fuzz.messages import (
    INPUT_TYPES,
    INT32_MAX,
    JOINT_STATE,
    POINTCLOUD2,
    POSE_ARRAY,
    POSE_STAMPED,
    TF_MESSAGE,
    UINT32_MAX,
    WITH_QUATERNIONS,
    pose,
    sample,
    serialize,
    type_of,
)

Mutation = Callable[[object, np.random.Generator], bytes]


@dataclasses.dataclass(frozen=True)
class Kind:
    """One kind of malformed message.

    Attributes:
        name: its name in the figures.
        doc: what it does, one line.
        types: the message types it applies to (empty: every type).
        make: ``(valid msg, rng) -> bytes``.
    """

    name: str
    doc: str
    types: tuple[str, ...]
    make: Mutation


KINDS: dict[str, Kind] = {}


def kind(*types: str) -> Callable[[Mutation], Mutation]:
    """Register a kind under its function's name, for ``types`` (none: every type)."""

    def register(fn: Mutation) -> Mutation:
        KINDS[fn.__name__] = Kind(fn.__name__, (fn.__doc__ or "").strip().splitlines()[0], types, fn)
        return fn

    return register


def kinds_for(msgtype: str) -> tuple[str, ...]:
    """The names of the kinds that apply to ``msgtype``, in registration order."""
    return tuple(k.name for k in KINDS.values() if not k.types or msgtype in k.types)


def mutate(name: str, msg, rng: np.random.Generator) -> bytes:
    """The CDR bytes of a malformed variant of ``msg`` of kind ``name`` (``msg`` is unchanged)."""
    return KINDS[name].make(copy.deepcopy(msg), rng)


def choice(rng: np.random.Generator, options: Sequence):
    return options[int(rng.integers(len(options)))]


def _headers(msg) -> list:
    if msg.__msgtype__ == TF_MESSAGE:
        return [t.header for t in msg.transforms]
    return [msg.header]


# -- PointCloud2 helpers (for cloud_kinds, and the cloud's values here)


def cloud_fields(msg) -> list[Field]:
    return [Field(f.name, f.offset, f.datatype, f.count) for f in msg.fields]


def cloud_points(msg, rows: np.ndarray | None = None) -> np.ndarray:
    """(N,) structured view of a copy of a valid cloud's point bytes (row_step without padding),
    all of them or the ``rows`` taken. A view of the bytes, not numpy's copy of the items, which
    leaves the padding between fields uninitialised (the same seed would not give the same bytes)."""
    dtype = cloud_dtype(cloud_fields(msg), msg.point_step, msg.is_bigendian, require=())
    raw = np.frombuffer(msg.data, dtype=np.uint8).reshape(-1, msg.point_step)
    raw = raw[rows] if rows is not None else raw.copy()
    return np.ascontiguousarray(raw).view(dtype).reshape(-1)


# -- any type: the bytes themselves


# Never zero bytes: Fast DDS's reader never acknowledges an empty sample, so the writer's reliable
# stream stalls behind it; a fault of the sender that no node sees (a new writer gets through).
@kind()
def random_bytes(msg, rng):
    """A CDR encapsulation header, then random bytes (most fail to deserialize)."""
    size = int(choice(rng, (0, 1, 3, 8, 16, 64, 1024, 100_000)))
    head = bytes(choice(rng, (b"\x00\x01\x00\x00", b"\x00\x00\x00\x00", b"\x00\x01", b"")))
    return (head + rng.bytes(size)) or b"\x00"


@kind()
def truncated(msg, rng):
    """The valid bytes cut short (by a byte at least): inside the header, a length or the data."""
    data = serialize(msg)
    return data[: int(rng.integers(1, len(data)))]


@kind()
def foreign_type(msg, rng):
    """The bytes of a message of another type on this topic (a publisher's wrong type)."""
    others = [t for t in (*INPUT_TYPES, "std_msgs/msg/String") if t != msg.__msgtype__]
    return serialize(sample(choice(rng, others), rng))


@kind()
def cdr_big_endian(msg, rng):
    """The valid message serialized big-endian (a well-formed but rare encapsulation)."""
    return serialize(msg, little_endian=False)


# -- the header


@kind()
def wrong_frame(msg, rng):
    """frame_id empty, another frame, with a slash, very long, non-ASCII or with a NUL inside."""
    for h in _headers(msg):
        frame = h.frame_id
        h.frame_id = str(
            choice(
                rng,
                (
                    "",
                    "other_frame",
                    "/" + frame,
                    frame + " ",
                    "x" * 10_000,
                    "кадр_камеры",
                    frame[:3] + "\x00" + frame[3:],
                ),
            )
        )
    return serialize(msg)


@kind()
def bad_utf8_frame(msg, rng):
    """frame_id bytes that are not UTF-8."""
    bad = bytes(choice(rng, (b"\xff\xfe", b"\xc3\x28", b"\xed\xa0\x80", b"\x80" * 8)))
    hs = _headers(msg)
    if not hs:  # a TFMessage without transforms has no frame_id
        return serialize(msg)
    placeholder = "~" * len(bad)
    hs[0].frame_id = placeholder
    data = bytearray(serialize(msg))
    at = data.index(placeholder.encode())  # the first header's frame_id comes before any data
    data[at : at + len(bad)] = bad
    return bytes(data)


def _shift(h, ns: int) -> None:
    total = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec + ns
    sec, nanosec = divmod(total, 1_000_000_000)
    h.stamp.sec, h.stamp.nanosec = int(np.clip(sec, -(2**31), INT32_MAX)), int(nanosec)


@kind()
def stamp_backwards(msg, rng):
    """The stamp moved back by a nanosecond up to years, or negative."""
    back = int(choice(rng, (1, 33_000_000, 500_000_000, 2_000_000_000, 3600 * 10**9, 10**18)))
    for h in _headers(msg):
        _shift(h, -back)
    return serialize(msg)


@kind()
def stamp_future(msg, rng):
    """The stamp moved forward by half a second up to the largest one there is."""
    ahead = int(choice(rng, (500_000_000, 10 * 10**9, 10**15, 10**19)))
    for h in _headers(msg):
        _shift(h, ahead)
    return serialize(msg)


@kind()
def bad_nanosec(msg, rng):
    """A nanosec field of a second or more (not normalized)."""
    for h in _headers(msg):
        h.stamp.nanosec = int(choice(rng, (1_000_000_000, 1_999_999_999, UINT32_MAX)))
    return serialize(msg)


# -- values


def _float_slots(obj) -> list[tuple[object, str | int]]:
    """(container, key) of every float of a message but a PointCloud2's data and the headers."""
    slots = []
    if isinstance(obj, np.ndarray):
        return [(obj, i) for i in range(obj.size)] if obj.dtype.kind == "f" else []
    if isinstance(obj, list):
        for item in obj:
            slots += _float_slots(item)
        return slots
    if not dataclasses.is_dataclass(obj) or obj.__msgtype__ in ("std_msgs/msg/Header", POINTCLOUD2):
        return slots
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, float):
            slots.append((obj, f.name))
        else:
            slots += _float_slots(value)
    return slots


def _set_values(msg, rng, values: Sequence[float]) -> bytes:
    """Some floats of ``msg`` (one, half or all) set to values drawn from ``values``."""
    if msg.__msgtype__ == POINTCLOUD2:
        return _set_cloud_values(msg, rng, values)
    slots = _float_slots(msg)
    if not slots:
        return serialize(msg)
    share = choice(rng, (0.0, 0.5, 1.0))
    picked = (
        [slots[int(rng.integers(len(slots)))]]
        if share == 0.0
        else [s for s in slots if share == 1.0 or rng.random() < share]
    )
    for obj, key in picked:
        value = float(choice(rng, values))
        if isinstance(obj, np.ndarray):
            obj.flat[key] = value
        else:
            setattr(obj, key, value)
    return serialize(msg)


def _set_cloud_values(msg, rng, values: Sequence[float]) -> bytes:
    points = cloud_points(msg)
    names = [f.name for f in msg.fields if f.datatype in (FLOAT32, FLOAT64)]
    if not len(points) or not names:
        return serialize(msg)
    share = float(choice(rng, (0.0, 0.01, 0.5, 1.0)))
    rows = np.flatnonzero(rng.random(len(points)) < share) if share else rng.integers(len(points), size=1)
    with np.errstate(over="ignore"):  # a float64 value beyond float32 becomes inf in a float32 field
        for name in names:
            points[name][rows] = rng.choice(np.asarray(values, dtype=float), size=len(rows))
    msg.data = np.frombuffer(points.tobytes(), dtype=np.uint8)
    return serialize(msg)


@kind()
def nan(msg, rng):
    """NaN in one, half or all of the coordinates (a cloud: in 1 point, 1%, 50% or all)."""
    return _set_values(msg, rng, (np.nan,))


@kind()
def inf(msg, rng):
    """+-inf in one, half or all of the coordinates."""
    return _set_values(msg, rng, (np.inf, -np.inf))


@kind()
def huge(msg, rng):
    """Huge finite values (1e30, float32's and float64's largest) in the coordinates."""
    return _set_values(msg, rng, (1e30, -1e30, 3.4e38, 1e300, -1.7976931348623157e308))


def _quaternions(msg) -> list:
    if msg.__msgtype__ == POSE_STAMPED:
        return [msg.pose.orientation]
    if msg.__msgtype__ == POSE_ARRAY:
        return [p.orientation for p in msg.poses]
    return [t.transform.rotation for t in msg.transforms]


@kind(*WITH_QUATERNIONS)
def zero_quaternion(msg, rng):
    """A zero, tiny or far from unit quaternion (one or all of them)."""
    quats = _quaternions(msg)
    if quats and rng.random() < 0.5:
        quats = [quats[int(rng.integers(len(quats)))]]
    value = choice(
        rng, ((0.0, 0.0, 0.0, 0.0), (1e-200, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1000.0), (0.5, 0.5, 0.0, 0.0))
    )
    for q in quats:
        q.x, q.y, q.z, q.w = value
    return serialize(msg)


# -- arrays


@kind(POSE_ARRAY, JOINT_STATE, POINTCLOUD2, TF_MESSAGE)
def empty(msg, rng):
    """No poses, joints, points or transforms."""
    kind_ = msg.__msgtype__
    if kind_ == POSE_ARRAY:
        msg.poses = []
    elif kind_ == JOINT_STATE:
        msg.name, msg.position = [], np.zeros(0)
    elif kind_ == TF_MESSAGE:
        msg.transforms = []
    else:
        msg.width, msg.row_step, msg.data = 0, 0, np.zeros(0, np.uint8)
    return serialize(msg)


@kind(POSE_ARRAY, JOINT_STATE, POINTCLOUD2, TF_MESSAGE)
def huge_array(msg, rng):
    """Very many poses, joints, transforms or points (the valid ones repeated, jittered)."""
    kind_ = msg.__msgtype__
    if kind_ == POSE_ARRAY and msg.poses:
        n, base = 1000, msg.poses  # ten times a chair's ranking
        jitter = rng.normal(scale=0.01, size=(n, 3))
        msg.poses = []
        for i in range(n):
            b = base[i % len(base)]
            p = np.array([b.position.x, b.position.y, b.position.z]) + jitter[i]
            o = b.orientation
            msg.poses.append(pose(p, (o.x, o.y, o.z, o.w)))
    elif kind_ == JOINT_STATE:
        n = 10_000
        msg.name = [f"{msg.name[i % len(msg.name)] if msg.name else 'j'}_{i}" for i in range(n)]
        msg.name[n // 2 : n // 2 + len(msg.name)] = list(msg.name)
        msg.position = rng.normal(size=n)
    elif kind_ == TF_MESSAGE and msg.transforms:
        msg.transforms = [copy.deepcopy(msg.transforms[0]) for _ in range(2000)]
        for i, t in enumerate(msg.transforms):
            t.child_frame_id = f"{t.child_frame_id}_{i}"
    elif kind_ == POINTCLOUD2 and msg.width * msg.height:
        n = msg.width * msg.height
        reps = max(1, 600_000 // n)
        msg.height, msg.width = 1, n * reps
        msg.row_step = msg.width * msg.point_step
        msg.data = np.tile(np.asarray(msg.data, dtype=np.uint8), reps)
    return serialize(msg)


@kind(JOINT_STATE, POINTCLOUD2)
def mismatched_lengths(msg, rng):
    """Joint names and positions of different lengths; a cloud's width x height not its data's."""
    if msg.__msgtype__ == JOINT_STATE:
        n = len(msg.name)
        msg.position = (
            msg.position[: int(rng.integers(0, max(n, 1)))]
            if rng.random() < 0.5
            else np.concatenate([msg.position, rng.normal(size=3)])
        )
        if rng.random() < 0.5:
            msg.velocity = np.zeros(n + 2)
        return serialize(msg)
    change = choice(rng, ("width+1", "height+1", "swap"))
    if change == "width+1":
        msg.width += 1
    elif change == "height+1":
        msg.height += 1
    else:  # consistent bytes, but the rows and columns of the image swapped
        msg.height, msg.width = msg.width, msg.height
        msg.row_step = msg.width * msg.point_step
    return serialize(msg)


@kind(JOINT_STATE, POINTCLOUD2, POSE_ARRAY, TF_MESSAGE)
def duplicates(msg, rng):
    """A joint, field, pose or transform twice, with different values."""
    kind_ = msg.__msgtype__
    if kind_ == JOINT_STATE and msg.name:
        msg.name = msg.name + msg.name
        msg.position = np.concatenate([msg.position, msg.position + 1.0])
    elif kind_ == POSE_ARRAY and msg.poses:
        msg.poses = [q for p in msg.poses for q in (p, copy.deepcopy(p))]
    elif kind_ == TF_MESSAGE and msg.transforms:
        twin = copy.deepcopy(msg.transforms[0])
        twin.transform.translation.x += 1.0
        msg.transforms.append(twin)
    elif kind_ == POINTCLOUD2 and msg.fields:
        f = msg.fields[int(rng.integers(len(msg.fields)))]
        field = type_of("sensor_msgs/msg/PointField")
        msg.fields.append(field(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count))
    return serialize(msg)


@kind(JOINT_STATE, POINTCLOUD2)
def wrong_names(msg, rng):
    """Joints of another robot or prefixed names; fields renamed (X, ' x', x_)."""
    if msg.__msgtype__ == JOINT_STATE:
        style = choice(rng, ("prefix", "upper", "other"))
        msg.name = [
            f"robot2/{n}" if style == "prefix" else n.upper() if style == "upper" else f"joint_{i}"
            for i, n in enumerate(msg.name)
        ]
    elif msg.fields:
        f = msg.fields[int(rng.integers(len(msg.fields)))]
        f.name = str(choice(rng, (f.name.upper(), " " + f.name, f.name + "_", "")))
    return serialize(msg)
