"""Malformed messages of the nodes' input types, for fuzzing them (ROS-free).

Messages are ``rosbags`` message objects of the Jazzy type store (``core.rosbag.typestore``),
published as their CDR bytes: a publisher sends bytes as they are, so a malformed message can be
anything from a wrong value to bytes no deserializer accepts.

A kind of malformation is a small function ``(msg, rng) -> bytes``: it takes a valid message
(left unchanged) and returns the CDR of a malformed variant, drawn with ``rng`` (the same rng
state gives the same bytes). ``KINDS`` holds them by name with the message types they apply to;
``kinds_for(msgtype)`` lists those of one type and ``mutate(kind, msg, rng)`` makes one.

The constructors (``header``, ``pose_stamped``, ``cloud``...) build the valid messages.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from loadshare_ros.core.pointcloud import FLOAT32, FLOAT64, CloudBuffer, Field, cloud_dtype
from loadshare_ros.core.rosbag import typestore

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
INPUT_TYPES = (POINTCLOUD2, POINT_STAMPED, POSE_STAMPED, POSE_ARRAY, WRENCH_STAMPED, JOINT_STATE,
               TF_MESSAGE)
WITH_QUATERNIONS = (POSE_STAMPED, POSE_ARRAY, TF_MESSAGE)
INT32_MAX = 2**31 - 1
UINT32_MAX = 2**32 - 1


def _t(name: str):
    return typestore().types[name]


# ---- constructors ------------------------------------------------------------------------------

def header(frame_id: str, stamp_ns: int):
    """A std_msgs/Header; ``stamp_ns`` [ns since the epoch]."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _t("std_msgs/msg/Header")(stamp=_t("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec),
                                     frame_id=frame_id)


def _vector(v, name: str = "geometry_msgs/msg/Vector3"):
    return _t(name)(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def pose(position, quat):
    q = _t("geometry_msgs/msg/Quaternion")(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]),
                                            w=float(quat[3]))
    return _t("geometry_msgs/msg/Pose")(position=_vector(position, "geometry_msgs/msg/Point"), orientation=q)


def point_stamped(hdr, xyz):
    return _t(POINT_STAMPED)(header=hdr, point=_vector(xyz, "geometry_msgs/msg/Point"))


def pose_stamped(hdr, position, quat):
    return _t(POSE_STAMPED)(header=hdr, pose=pose(position, quat))


def pose_array(hdr, positions, quats):
    return _t(POSE_ARRAY)(header=hdr, poses=[pose(p, q) for p, q in zip(positions, quats)])


def wrench_stamped(hdr, force, torque):
    wrench = _t("geometry_msgs/msg/Wrench")(force=_vector(force), torque=_vector(torque))
    return _t(WRENCH_STAMPED)(header=hdr, wrench=wrench)


def joint_state(hdr, names: Sequence[str], positions):
    empty = np.zeros(0)
    return _t(JOINT_STATE)(header=hdr, name=list(names), position=np.asarray(positions, dtype=float),
                           velocity=empty, effort=empty)


def transform_stamped(hdr, child: str, position, quat):
    q = _t("geometry_msgs/msg/Quaternion")(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]),
                                            w=float(quat[3]))
    tf = _t("geometry_msgs/msg/Transform")(translation=_vector(position), rotation=q)
    return _t("geometry_msgs/msg/TransformStamped")(header=hdr, child_frame_id=child, transform=tf)


def tf_message(transforms: list):
    return _t(TF_MESSAGE)(transforms=list(transforms))


def cloud(hdr, buf: CloudBuffer):
    """A sensor_msgs/PointCloud2 holding ``buf`` (``core.pointcloud``)."""
    pf = _t("sensor_msgs/msg/PointField")
    return _t(POINTCLOUD2)(header=hdr, height=buf.height, width=buf.width,
                           fields=[pf(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                                   for f in buf.fields],
                           is_bigendian=buf.is_bigendian, point_step=buf.point_step, row_step=buf.row_step,
                           data=np.frombuffer(buf.data, dtype=np.uint8), is_dense=buf.is_dense)


def serialize(msg, little_endian: bool = True) -> bytes:
    """The CDR bytes of a message (what a publisher sends)."""
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__, little_endian=little_endian))


def deserialize(data: bytes, msgtype: str):
    return typestore().deserialize_cdr(data, msgtype)


# ---- the kinds ---------------------------------------------------------------------------------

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


def _choice(rng: np.random.Generator, options: Sequence):
    return options[int(rng.integers(len(options)))]


def _headers(msg) -> list:
    if msg.__msgtype__ == TF_MESSAGE:
        return [t.header for t in msg.transforms]
    return [msg.header]


# -- any type: the bytes themselves

# Never zero bytes: Fast DDS's reader never acknowledges an empty sample, so the writer's reliable
# stream stalls behind it; a fault of the sender that no node sees (a new writer gets through).
@kind()
def random_bytes(msg, rng):
    """A CDR encapsulation header, then random bytes (most fail to deserialize)."""
    size = int(_choice(rng, (0, 1, 3, 8, 16, 64, 1024, 100_000)))
    head = bytes(_choice(rng, (b"\x00\x01\x00\x00", b"\x00\x00\x00\x00", b"\x00\x01", b"")))
    return (head + rng.bytes(size)) or b"\x00"


@kind()
def truncated(msg, rng):
    """The valid bytes cut short (by a byte at least): inside the header, a length or the data."""
    data = serialize(msg)
    return data[:int(rng.integers(1, len(data)))]


@kind()
def foreign_type(msg, rng):
    """The bytes of a message of another type on this topic (a publisher's wrong type)."""
    others = [t for t in (*INPUT_TYPES, "std_msgs/msg/String") if t != msg.__msgtype__]
    return serialize(sample(_choice(rng, others), rng))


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
        h.frame_id = str(_choice(rng, ("", "other_frame", "/" + frame, frame + " ", "x" * 10_000,
                                       "кадр_камеры", frame[:3] + "\x00" + frame[3:])))
    return serialize(msg)


@kind()
def bad_utf8_frame(msg, rng):
    """frame_id bytes that are not UTF-8."""
    bad = bytes(_choice(rng, (b"\xff\xfe", b"\xc3\x28", b"\xed\xa0\x80", b"\x80" * 8)))
    hs = _headers(msg)
    if not hs:  # a TFMessage without transforms has no frame_id
        return serialize(msg)
    placeholder = "~" * len(bad)
    hs[0].frame_id = placeholder
    data = bytearray(serialize(msg))
    at = data.index(placeholder.encode())  # the first header's frame_id comes before any data
    data[at:at + len(bad)] = bad
    return bytes(data)


def _shift(h, ns: int) -> None:
    total = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec + ns
    sec, nanosec = divmod(total, 1_000_000_000)
    h.stamp.sec, h.stamp.nanosec = int(np.clip(sec, -2**31, INT32_MAX)), int(nanosec)


@kind()
def stamp_backwards(msg, rng):
    """The stamp moved back by a nanosecond up to years, or negative."""
    back = int(_choice(rng, (1, 33_000_000, 500_000_000, 2_000_000_000, 3600 * 10**9, 10**18)))
    for h in _headers(msg):
        _shift(h, -back)
    return serialize(msg)


@kind()
def stamp_future(msg, rng):
    """The stamp moved forward by half a second up to the largest one there is."""
    ahead = int(_choice(rng, (500_000_000, 10 * 10**9, 10**15, 10**19)))
    for h in _headers(msg):
        _shift(h, ahead)
    return serialize(msg)


@kind()
def bad_nanosec(msg, rng):
    """A nanosec field of a second or more (not normalized)."""
    for h in _headers(msg):
        h.stamp.nanosec = int(_choice(rng, (1_000_000_000, 1_999_999_999, UINT32_MAX)))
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
    share = _choice(rng, (0.0, 0.5, 1.0))
    picked = [slots[int(rng.integers(len(slots)))]] if share == 0.0 else \
        [s for s in slots if share == 1.0 or rng.random() < share]
    for obj, key in picked:
        value = float(_choice(rng, values))
        if isinstance(obj, np.ndarray):
            obj.flat[key] = value
        else:
            setattr(obj, key, value)
    return serialize(msg)


def _set_cloud_values(msg, rng, values: Sequence[float]) -> bytes:
    points = _points(msg)
    names = [f.name for f in msg.fields if f.datatype in (FLOAT32, FLOAT64)]
    if not len(points) or not names:
        return serialize(msg)
    share = float(_choice(rng, (0.0, 0.01, 0.5, 1.0)))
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
    value = _choice(rng, ((0.0, 0.0, 0.0, 0.0), (1e-200, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1000.0),
                          (0.5, 0.5, 0.0, 0.0)))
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
        msg.name[n // 2:n // 2 + len(msg.name)] = list(msg.name)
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
        msg.position = msg.position[:int(rng.integers(0, max(n, 1)))] if rng.random() < 0.5 else \
            np.concatenate([msg.position, rng.normal(size=3)])
        if rng.random() < 0.5:
            msg.velocity = np.zeros(n + 2)
        return serialize(msg)
    change = _choice(rng, ("width+1", "height+1", "swap"))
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
        msg.fields.append(_t("sensor_msgs/msg/PointField")(name=f.name, offset=f.offset, datatype=f.datatype,
                                                            count=f.count))
    return serialize(msg)


@kind(JOINT_STATE, POINTCLOUD2)
def wrong_names(msg, rng):
    """Joints of another robot or prefixed names; fields renamed (X, ' x', x_)."""
    if msg.__msgtype__ == JOINT_STATE:
        style = _choice(rng, ("prefix", "upper", "other"))
        msg.name = [f"robot2/{n}" if style == "prefix" else n.upper() if style == "upper" else f"joint_{i}"
                    for i, n in enumerate(msg.name)]
    elif msg.fields:
        f = msg.fields[int(rng.integers(len(msg.fields)))]
        f.name = str(_choice(rng, (f.name.upper(), " " + f.name, f.name + "_", "")))
    return serialize(msg)


# -- PointCloud2 layouts

def _fields(msg) -> list[Field]:
    return [Field(f.name, f.offset, f.datatype, f.count) for f in msg.fields]


def _points(msg, rows: np.ndarray | None = None) -> np.ndarray:
    """(N,) structured view of a copy of a valid cloud's point bytes (row_step without padding),
    all of them or the ``rows`` taken. A view of the bytes, not numpy's copy of the items, which
    leaves the padding between fields uninitialised (the same seed would not give the same bytes)."""
    dtype = cloud_dtype(_fields(msg), msg.point_step, msg.is_bigendian, require=())
    raw = np.frombuffer(msg.data, dtype=np.uint8).reshape(-1, msg.point_step)
    raw = raw[rows] if rows is not None else raw.copy()
    return np.ascontiguousarray(raw).view(dtype).reshape(-1)


@kind(POINTCLOUD2)
def truncated_data(msg, rng):
    """The point data cut by a byte up to all of it (the layout unchanged)."""
    n = len(msg.data)
    msg.data = msg.data[:int(rng.integers(0, n))] if n else msg.data
    return serialize(msg)


@kind(POINTCLOUD2)
def wrong_datatype(msg, rng):
    """A field's datatype unknown (0, 9, 255), an integer type, or FLOAT64 over float32 bytes."""
    f = msg.fields[int(rng.integers(len(msg.fields)))]
    f.datatype = int(_choice(rng, (0, 1, 2, 4, 5, 6, 9, 255, FLOAT64 if f.datatype == FLOAT32 else FLOAT32)))
    return serialize(msg)


@kind(POINTCLOUD2)
def wrong_offset(msg, rng):
    """A field's offset beyond the point, overlapping another, or the largest uint32."""
    f = msg.fields[int(rng.integers(len(msg.fields)))]
    f.offset = int(_choice(rng, (msg.point_step, msg.point_step - 1, 2, 1, UINT32_MAX)))
    return serialize(msg)


@kind(POINTCLOUD2)
def wrong_steps(msg, rng):
    """point_step or row_step zero, one short, odd or huge (the data unchanged)."""
    attr = _choice(rng, ("point_step", "row_step"))
    value = getattr(msg, attr)
    setattr(msg, attr, int(_choice(rng, (0, 1, value - 1, value + 1, 3, UINT32_MAX))))
    return serialize(msg)


@kind(POINTCLOUD2)
def zero_size(msg, rng):
    """Height or width zero while the data holds points, or everything zero."""
    change = _choice(rng, ("height", "width", "all"))
    if change == "height":
        msg.height = 0
    elif change == "width":
        msg.width = 0
    else:
        msg.height = msg.width = msg.point_step = msg.row_step = 0
    return serialize(msg)


def _repack(msg, points: np.ndarray, height: int, width: int, row_pad: int) -> None:
    row = points.reshape(height, width).view(np.uint8).reshape(height, -1)
    padded = np.zeros((height, row.shape[1] + row_pad), np.uint8)
    padded[:, :row.shape[1]] = row
    msg.height, msg.width, msg.row_step = height, width, padded.shape[1]
    msg.data = padded.reshape(-1)


@kind(POINTCLOUD2)
def odd_size(msg, rng):
    """Well-formed but odd: one point, a 7 x 13 image, rows padded by 3 bytes, unaligned points."""
    points = _points(msg)
    if not len(points):
        return serialize(msg)
    shape = _choice(rng, ("one", "7x13", "row_padding", "unaligned"))
    if shape == "one":
        _repack(msg, points[:1], 1, 1, 0)
    elif shape == "7x13":
        _repack(msg, _points(msg, rng.integers(len(points), size=91)), 7, 13, 0)
    elif shape == "row_padding":
        width = max(1, min(len(points), msg.width))
        height = len(points) // width
        _repack(msg, points[:height * width], height, width, 3)
    else:  # one more byte per point: float32 fields no longer 4-byte aligned
        step = msg.point_step + 1
        data = np.zeros((len(points), step), np.uint8)
        data[:, :msg.point_step] = points.view(np.uint8).reshape(len(points), -1)
        msg.height, msg.width, msg.point_step, msg.row_step = 1, len(points), step, step * len(points)
        msg.data = data.reshape(-1)
    return serialize(msg)


@kind(POINTCLOUD2)
def missing_field(msg, rng):
    """One of the fields removed, or all of them."""
    if rng.random() < 0.2:
        msg.fields = []
    elif msg.fields:
        del msg.fields[int(rng.integers(len(msg.fields)))]
    return serialize(msg)


@kind(POINTCLOUD2)
def field_count(msg, rng):
    """A field's count zero, three or the largest uint32."""
    f = msg.fields[int(rng.integers(len(msg.fields)))]
    f.count = int(_choice(rng, (0, 3, UINT32_MAX)))
    return serialize(msg)


@kind(POINTCLOUD2)
def endian_flipped(msg, rng):
    """is_bigendian flipped, the data left as it was (every value byte-swapped garbage)."""
    msg.is_bigendian = not msg.is_bigendian
    return serialize(msg)


@kind(POINTCLOUD2)
def big_endian_cloud(msg, rng):
    """A correct big-endian cloud: is_bigendian set and every field's bytes swapped."""
    points = _points(msg)
    swapped = _points(msg)
    dtype = cloud_dtype(_fields(msg), msg.point_step, not msg.is_bigendian, require=())
    swapped = swapped.view(np.uint8).reshape(len(points), -1).view(dtype).reshape(-1)  # the padding kept
    for f in msg.fields:
        swapped[f.name] = points[f.name]
    msg.is_bigendian = not msg.is_bigendian
    msg.data = np.frombuffer(swapped.tobytes(), dtype=np.uint8)
    return serialize(msg)


@kind(POINTCLOUD2)
def random_points(msg, rng):
    """Well-formed, but the points random: a cube of noise, one spot, or a far plane."""
    points = _points(msg)
    names = [f.name for f in msg.fields if f.datatype in (FLOAT32, FLOAT64)]
    shape = _choice(rng, ("noise", "spot", "plane"))
    for i, name in enumerate(names):
        if shape == "noise":
            values = rng.uniform(-5.0, 5.0, len(points))
        elif shape == "spot":
            values = np.full(len(points), 0.5 + 0.1 * i)
        else:
            values = rng.uniform(-50.0, 50.0, len(points)) if i < 2 else np.full(len(points), 80.0)
        points[name] = values
    msg.data = np.frombuffer(points.tobytes(), dtype=np.uint8)
    return serialize(msg)


# ---- samples of each type (the foreign_type kind) ----------------------------------------------

def sample(msgtype: str, rng: np.random.Generator):
    """A small valid message of ``msgtype``, random values."""
    h = header("camera_depth_optical_frame", int(rng.integers(10**18, 2 * 10**18)))
    v = rng.normal(size=7)
    if msgtype == POINTCLOUD2:
        from loadshare_ros.core.pointcloud import xyz_buffer

        return cloud(h, xyz_buffer(rng.normal(size=(10, 3)).astype(np.float32)))
    if msgtype == POINT_STAMPED:
        return point_stamped(h, v[:3])
    if msgtype == POSE_STAMPED:
        return pose_stamped(h, v[:3], v[3:] / np.linalg.norm(v[3:]))
    if msgtype == POSE_ARRAY:
        return pose_array(h, [v[:3], v[:3]], [v[3:], v[3:]])
    if msgtype == WRENCH_STAMPED:
        return wrench_stamped(h, v[:3], v[3:6])
    if msgtype == JOINT_STATE:
        return joint_state(h, [f"panda_joint{i}" for i in range(1, 8)], v)
    if msgtype == TF_MESSAGE:
        return tf_message([transform_stamped(h, "child", v[:3], v[3:])])
    return _t(msgtype)(data="not a " + msgtype)
