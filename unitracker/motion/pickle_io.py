"""PHC/GMT-style motion pickles, read without running any code from the file.

Layout: a dict holding one clip, or a dict of clip name -> such a dict, written by ``pickle`` or ``joblib``
(uncompressed, or zlib, gzip, bz2, xz or lzma compressed as ``joblib.dump(..., compress=...)`` writes them):

* ``root_pos [T, 3]``: pelvis position [m], world frame (PHC's ``root_trans_offset`` is taken when it is absent);
* ``root_rot [T, 4]``: pelvis orientation, quaternion **x, y, z, w** (Isaac Gym order);
* ``dof_pos [T, 29]`` or ``[T, 23]`` [rad] (PHC's ``dof`` when absent): the 29 joints of
  :data:`unitracker.robot.JOINT_NAMES`, or the 23 of :data:`unitracker.robot.ACTUATED_JOINT_NAMES` (the 29 without
  the six wrist joints, which are then set to 0), in that order. A file in another joint order cannot be told
  from one in this order: it is the publisher's convention to check;
* ``fps``: the frame rate [Hz].

Other keys (``local_body_pos``, ``link_body_list``, ...) are ignored: bodies come from our FK and velocities from
the poses (:func:`unitracker.motion.io.clip_from_coordinates`). Clips of a dict of clips are named
``<name>/<key>``, where ``<name>`` is the file's stem.

Unpickling runs code named by the file, so the unpickler here resolves only numpy's array, dtype and scalar
reconstructors, joblib's array placeholder (whose bytes it reads itself) and a few containers; anything else
(a torch tensor, a class of the publisher's code) is refused with its name.
"""

from __future__ import annotations

import bz2
import collections
import io
import lzma
import pickle
import zlib
from pathlib import Path

import numpy as np

from unitracker import robot
from unitracker.motion.clip import MotionClip
from unitracker.motion.io import clip_from_coordinates
from unitracker.motion.validate import MotionFileError, ValidationConfig, file_fps

__all__ = ["MAX_UNCOMPRESSED_BYTES", "PICKLE_SUFFIXES", "is_pickle", "load_pickle", "read_pickle_clips"]

PICKLE_SUFFIXES = (".pkl", ".pickle")
"""File names of motion pickles (what tells a compressed pickle from other bytes)."""

MAX_UNCOMPRESSED_BYTES = 1 << 31
"""Largest decompressed pickle [bytes] (2 GiB: hours of motion; a larger one is a damaged or hostile file)."""

_PROTOCOL_MARK = b"\x80"
"""First byte of a pickle of protocol 2 or later (every pickle Python 3 and joblib write by default)."""

_COMPRESSIONS = (
    ((b"x\x01", b"x^", b"x\x9c", b"x\xda"), "zlib", zlib.decompressobj),
    ((b"\x1f\x8b",), "gzip", lambda: zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)),
    ((b"BZh",), "bz2", bz2.BZ2Decompressor),
    ((b"\xfd7zXZ\x00",), "xz", lambda: lzma.LZMADecompressor(format=lzma.FORMAT_XZ)),
    ((b"]\x00\x00",), "lzma", lambda: lzma.LZMADecompressor(format=lzma.FORMAT_ALONE)),
    ((b'\x04"M\x18',), "lz4", None),
)
"""(magic prefixes, name, decompressor factory or ``None`` when unsupported) of joblib's compressions."""

_ROOT_POS_KEYS = ("root_pos", "root_trans_offset")
_ROOT_ROT_KEYS = ("root_rot",)
_DOF_POS_KEYS = ("dof_pos", "dof")
_FPS_KEYS = ("fps",)
_CLIP_KEYS = (_ROOT_POS_KEYS, _ROOT_ROT_KEYS, _DOF_POS_KEYS, _FPS_KEYS)
"""The fields of a clip dict, each with its accepted key names, preferred first."""


def is_pickle(data: bytes, origin: str) -> bool:
    """Whether a motion file's bytes are a pickle: a ``.pkl`` / ``.pickle`` name, or a pickle's first byte."""
    return data[:1] == _PROTOCOL_MARK or Path(origin).suffix.lower() in PICKLE_SUFFIXES


def _decompress(data: bytes, origin: str) -> bytes:
    for prefixes, label, factory in _COMPRESSIONS:
        if not data.startswith(prefixes):
            continue
        if factory is None:
            raise MotionFileError(f"{origin}: a {label}-compressed pickle, which needs a package unitracker does not "
                                  "use: decompress it, or write it with joblib's zlib, gzip, bz2 or xz compression")
        decompressor = factory()
        try:
            out = decompressor.decompress(data, MAX_UNCOMPRESSED_BYTES + 1)
        except (zlib.error, lzma.LZMAError, OSError, EOFError, ValueError) as e:
            raise MotionFileError(f"{origin}: corrupt {label}-compressed pickle: {e}") from e
        if len(out) > MAX_UNCOMPRESSED_BYTES:
            raise MotionFileError(f"{origin}: {label}-compressed pickle of more than {MAX_UNCOMPRESSED_BYTES} bytes")
        if not decompressor.eof:
            raise MotionFileError(f"{origin}: {label}-compressed pickle ends early (truncated file?)")
        return out
    return data


class _JoblibArrayHeader:
    """joblib's ``NumpyArrayWrapper``: the shape, dtype and order of an array whose bytes follow it in the stream."""

    def __setstate__(self, state):
        self.state = state


def _encode_latin1(text: str, encoding: str = "latin1") -> bytes:
    """``_codecs.encode`` as protocol-2 pickles use it for bytes, and for nothing else."""
    if encoding not in ("latin1", "latin-1") or not isinstance(text, str):
        raise pickle.UnpicklingError(f"_codecs.encode with {encoding!r} is not how pickle stores bytes")
    return text.encode("latin1")


def _bytearray(data=b"", encoding: str | None = None) -> bytearray:
    """``bytearray`` of bytes or text, as pickles store one; not of a size (``bytearray(10**11)`` fills 100 GB)."""
    if not isinstance(data, (bytes, str)):
        raise pickle.UnpicklingError(f"bytearray of a {type(data).__name__} is not how pickle stores one")
    return bytearray(data, encoding) if isinstance(data, str) else bytearray(data)


def _allowed_globals() -> dict[tuple[str, str], object]:
    """What the file may name: numpy's reconstructors, taken from numpy's own pickles (their module moved from
    ``numpy.core`` to ``numpy._core`` in numpy 2, and files of either kind exist)."""
    numpy_reconstruct = np.ndarray.__reduce__(np.zeros(1))[0]

    def reconstruct(subtype, shape, typecode):
        # numpy writes an empty placeholder (shape (0,)) that __setstate__ fills; a huge one would be allocated.
        if int(np.prod(shape, dtype=np.int64)) * max(np.dtype(typecode).itemsize, 1) > MAX_UNCOMPRESSED_BYTES:
            raise pickle.UnpicklingError(f"array placeholder of shape {shape}")
        return numpy_reconstruct(subtype, shape, typecode)

    scalar = np.float64(0.0).__reduce__()[0]
    frombuffer = np.zeros(1).__reduce_ex__(5)[0]
    allowed = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype,
               ("_codecs", "encode"): _encode_latin1, ("collections", "OrderedDict"): collections.OrderedDict,
               ("joblib.numpy_pickle", "NumpyArrayWrapper"): _JoblibArrayHeader}
    for builtins in ("builtins", "__builtin__"):  # protocols 0-2 write Python 2's module name
        allowed |= {(builtins, "set"): set, (builtins, "frozenset"): frozenset, (builtins, "bytearray"): _bytearray}
    for package in ("numpy.core", "numpy._core"):
        allowed |= {(f"{package}.multiarray", "_reconstruct"): reconstruct,
                    (f"{package}.multiarray", "scalar"): scalar, (f"{package}.numeric", "_frombuffer"): frombuffer}
    return allowed


_ALLOWED_GLOBALS = _allowed_globals()


class _RestrictedUnpickler(pickle._Unpickler):
    """The pure-Python unpickler (joblib's array bytes sit between opcodes, so the reader must own the stream),
    resolving only :data:`_ALLOWED_GLOBALS`."""

    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, stream: io.BytesIO, origin: str):
        super().__init__(stream)
        self._stream, self._origin = stream, origin

    def find_class(self, module: str, name: str):
        found = _ALLOWED_GLOBALS.get((module, name))
        if found is None:
            raise MotionFileError(
                f"{self._origin}: the pickle names {module}.{name}; only numpy arrays, numbers, strings, lists and "
                "dicts are read (save tensors as numpy arrays, e.g. tensor.numpy(), and objects as dicts)")
        return found

    def _load_build(self):
        pickle._Unpickler.load_build(self)
        if isinstance(self.stack[-1], _JoblibArrayHeader):
            self.stack[-1] = self._joblib_array(self.stack[-1].state)

    dispatch[pickle.BUILD[0]] = _load_build

    def _refuse_array_constructor(self, depth: int):
        # numpy pickles an array through _reconstruct or _frombuffer and joblib names ndarray only as a value;
        # calling ndarray itself would allocate whatever shape the file says.
        if len(self.stack) >= depth and self.stack[-depth] is np.ndarray:
            raise pickle.UnpicklingError("numpy.ndarray called directly, which no numpy or joblib pickle does")

    def _load_reduce(self):
        self._refuse_array_constructor(2)
        pickle._Unpickler.load_reduce(self)

    def _load_newobj(self):
        self._refuse_array_constructor(2)
        pickle._Unpickler.load_newobj(self)

    def _load_newobj_ex(self):
        self._refuse_array_constructor(3)
        pickle._Unpickler.load_newobj_ex(self)

    dispatch[pickle.REDUCE[0]] = _load_reduce
    dispatch[pickle.NEWOBJ[0]] = _load_newobj
    dispatch[pickle.NEWOBJ_EX[0]] = _load_newobj_ex

    def _joblib_array(self, state) -> np.ndarray:
        """The array whose bytes joblib wrote right after its header (and after an alignment padding, whose
        length is its first byte, since joblib 1.2)."""
        if not isinstance(state, dict) or not {"shape", "dtype"} <= set(state):
            raise pickle.UnpicklingError("joblib array header without shape and dtype")
        dtype = np.dtype(state["dtype"])
        if dtype.hasobject:
            return _RestrictedUnpickler(self._stream, self._origin).load()
        shape = tuple(int(n) for n in state["shape"])
        if state.get("numpy_array_alignment_bytes") is not None:
            padding = self._stream.read(1)
            self._stream.read(padding[0] if padding else 0)
        count = int(np.prod(shape, dtype=np.int64))
        data = self._stream.read(count * dtype.itemsize)
        if len(data) != count * dtype.itemsize:
            raise pickle.UnpicklingError(f"joblib array of shape {shape} ends early")
        array = np.frombuffer(data, dtype=dtype, count=count)
        return array.reshape(shape[::-1]).T if state.get("order") == "F" else array.reshape(shape)


def load_pickle(data: bytes, *, origin: str) -> object:
    """The object a (possibly joblib-compressed) pickle holds, built from numpy arrays and Python built-ins only.

    Raises:
        MotionFileError: naming ``origin``, for a damaged or truncated pickle or one that names anything else.
    """
    data = _decompress(data, origin)
    try:
        return _RestrictedUnpickler(io.BytesIO(data), origin).load()
    except MotionFileError:
        raise
    except Exception as e:  # noqa: BLE001  (a damaged stream fails in the opcode handlers with any type)
        raise MotionFileError(f"{origin}: unreadable pickle (truncated or corrupt?): {type(e).__name__}: {e}") from e


def _field(record: dict, keys: tuple[str, ...], where: str):
    for key in keys:
        if key in record:
            return key, record[key]
    present = sorted(str(k) for k in record)
    raise MotionFileError(f"{where}: clip without {' or '.join(map(repr, keys))} (it has {present[:12]}); expected "
                          "root_pos, root_rot (x, y, z, w), dof_pos and fps")


def _real_array(value, where: str, key: str, width: tuple[int, ...]) -> np.ndarray:
    """A field as float64 [T, width]; text, booleans, complex, objects and ragged lists are refused."""
    try:
        array = np.asarray(value)
    except ValueError as e:
        raise MotionFileError(f"{where}: {key} is not an array of numbers ({e})") from e
    if array.dtype.kind not in "iuf":
        raise MotionFileError(f"{where}: {key} has dtype {array.dtype}, expected real numbers")
    if array.ndim != 2 or array.shape[1] not in width:
        raise MotionFileError(f"{where}: {key} has shape {array.shape}, expected [frames, "
                              f"{' or '.join(map(str, width))}]")
    return array.astype(np.float64)


def _coordinates(record: dict, where: str) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """``(fps, root_pos [T, 3], root_quat_xyzw [T, 4], joint_pos [T, 29])`` of one clip dict."""
    fields = [_field(record, keys, where) for keys in _CLIP_KEYS]
    (pos_key, pos), (rot_key, rot), (dof_key, dof), (_, fps) = fields
    joint_count, actuated_count = len(robot.JOINT_NAMES), len(robot.ACTUATED_JOINT_NAMES)
    root_pos = _real_array(pos, where, pos_key, (3,))
    root_quat = _real_array(rot, where, rot_key, (4,))
    dof_pos = _real_array(dof, where, dof_key, (joint_count, actuated_count))
    lengths = {pos_key: root_pos.shape[0], rot_key: root_quat.shape[0], dof_key: dof_pos.shape[0]}
    if len(set(lengths.values())) != 1:
        raise MotionFileError(f"{where}: fields of different lengths {lengths} [frames]")
    if dof_pos.shape[1] == actuated_count:
        joint_pos = np.zeros((dof_pos.shape[0], joint_count))
        joint_pos[:, robot.actuated_indices()] = dof_pos  # wrists at 0, as the simulator welds them
    else:
        joint_pos = dof_pos
    return file_fps(fps, origin=where), root_pos, root_quat, joint_pos


def _records(obj, origin: str, name: str, source: str) -> list[tuple[str, str, str, dict]]:
    """``(where, name, source, clip dict)`` of each clip of the unpickled object."""
    clip_keys = {key for keys in _CLIP_KEYS for key in keys}
    if not isinstance(obj, dict) or not obj:
        held = "an empty dict" if isinstance(obj, dict) else f"a {type(obj).__name__}"
        raise MotionFileError(f"{origin}: the pickle holds {held}, expected a dict of one clip (root_pos, root_rot, "
                              "dof_pos, fps) or of named clips")
    if clip_keys & set(obj):
        return [(origin, name, source, obj)]
    if not all(isinstance(v, dict) for v in obj.values()):
        raise MotionFileError(f"{origin}: the pickle's dict has keys {sorted(map(str, obj))[:8]}: neither a clip "
                              "(root_pos, root_rot, dof_pos, fps) nor a dict of named clips")
    return [(f"{origin}:{key}", f"{name}/{key}", f"{source}:{key}", record) for key, record in obj.items()]


def read_pickle_clips(
    data: bytes,
    *,
    origin: str,
    name: str,
    source: str,
    licence: str,
    kinematics=None,
    config: ValidationConfig = ValidationConfig(),
) -> list[MotionClip]:
    """The clips of a PHC/GMT-style pickle (see the module docstring), validated, at 50 Hz.

    Args:
        data: The file's content.
        origin: The file, named in error messages (with the clip's key for a dict of clips).
        name: Name of a single clip; prefix ``<name>/`` of the clips of a dict of clips.
        source: Source tag (``<source>:<key>`` for a dict of clips).
        licence: Licence tag.
        kinematics: A :class:`unitracker.motion.fk.G1Kinematics` (default: a shared one).
        config: Validation bounds.

    Raises:
        MotionFileError: naming the file (and key): unreadable pickle, missing key, wrong shape or joint count,
            non-finite values, a frame rate that is not a positive number.
    """
    clips = []
    for where, clip_name, clip_source, record in _records(load_pickle(data, origin=origin), origin, name, source):
        fps, root_pos, root_quat, joint_pos = _coordinates(record, where)
        clips.append(clip_from_coordinates(fps, root_pos, root_quat, joint_pos, origin=where, name=clip_name,
                                           source=clip_source, licence=licence, kinematics=kinematics, config=config))
    return clips
