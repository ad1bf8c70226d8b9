"""Reading the upstream BodyGestureDataset (IRI) without trusting its pickles.

Each upstream ``.npy`` is a NumPy object array of shape ``(T, 1)`` whose items are pickled MediaPipe
``NormalizedLandmarkList`` protobuf messages. ``np.load(allow_pickle=True)`` would execute whatever the
pickle names, so :func:`load_landmark_pickle` parses the ``.npy`` header itself and unpickles the payload
with :class:`RestrictedUnpickler`, which resolves only the NumPy array reconstruction globals and the
landmark-list message, and refuses everything else.

The landmark list is not rebuilt with MediaPipe's own class (that would make the importer need the
``pose`` extra): a stand-in records the message's serialized bytes and :func:`decode_landmark_list`
reads them with a small protobuf wire-format reader covering exactly this message.
"""

from __future__ import annotations

import io
import pickle
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib import format as npy_format

N_POSE_LANDMARKS = 33
LANDMARK_LIST_GLOBAL = ("mediapipe.framework.formats.landmark_pb2", "NormalizedLandmarkList")

# The globals an object-array pickle written by NumPy 1.x or 2.x needs, and nothing more.
_NUMPY_GLOBALS: dict[tuple[str, str], Any] = {
    ("numpy.core.multiarray", "_reconstruct"): np._core.multiarray._reconstruct,  # type: ignore[attr-defined]
    ("numpy._core.multiarray", "_reconstruct"): np._core.multiarray._reconstruct,  # type: ignore[attr-defined]
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
}

# File names in the upstream layout: <gesture>_<repetition>_<distance>m_<framing>
CLIP_NAME = re.compile(r"^(?P<gesture>[a-z]+)_(?P<repetition>\d+)_(?P<distance>\d+)m_(?P<framing>upper|full)$")


class UnsafePickleError(pickle.UnpicklingError, ValueError):
    """The pickle names a global outside the allowed set (a ValueError too: it is bad input, like the
    other refusals of a landmark file)."""


class LandmarkListRecord:
    """Stand-in for MediaPipe's ``NormalizedLandmarkList``: keeps the serialized message bytes.

    Protobuf messages pickle as ``cls()`` followed by ``__setstate__({"serialized": bytes})``.
    """

    __slots__ = ("serialized",)

    def __init__(self) -> None:
        self.serialized = b""

    def __setstate__(self, state: object) -> None:
        if not isinstance(state, dict) or not isinstance(state.get("serialized"), bytes):
            raise UnsafePickleError("a NormalizedLandmarkList pickle must carry {'serialized': bytes}")
        self.serialized = state["serialized"]


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler that resolves only NumPy's array reconstruction globals and the landmark list."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _NUMPY_GLOBALS:
            return _NUMPY_GLOBALS[(module, name)]
        if (module, name) == LANDMARK_LIST_GLOBAL:
            return LandmarkListRecord
        raise UnsafePickleError(
            f"refusing to load global {module}.{name}: a landmark file may only reference NumPy array "
            f"reconstruction and {'.'.join(LANDMARK_LIST_GLOBAL)}"
        )


def _read_varint(data: bytes, pos: int) -> tuple[int, int]:
    result = 0
    shift = 0
    while True:
        if pos >= len(data):
            raise ValueError("truncated protobuf varint")
        byte = data[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise ValueError("protobuf varint too long")


def _iter_fields(data: bytes) -> Any:
    """Yield ``(field_number, wire_type, value)``; value is bytes for length-delimited/fixed fields."""
    pos = 0
    while pos < len(data):
        key, pos = _read_varint(data, pos)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _read_varint(data, pos)
            yield field, wire, value
        elif wire in (1, 5):
            size = 8 if wire == 1 else 4
            if pos + size > len(data):
                raise ValueError("truncated protobuf fixed-width field")
            yield field, wire, data[pos : pos + size]
            pos += size
        elif wire == 2:
            length, pos = _read_varint(data, pos)
            if pos + length > len(data):
                raise ValueError("truncated protobuf length-delimited field")
            yield field, wire, data[pos : pos + length]
            pos += length
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")


def decode_landmark_list(serialized: bytes) -> np.ndarray:
    """Decode a serialized ``NormalizedLandmarkList`` into a float32 ``(n, 4)`` array of x, y, z, visibility.

    Fields absent from a landmark (proto2 optional) decode as 0.
    """
    rows: list[list[float]] = []
    for field, wire, payload in _iter_fields(serialized):
        if field != 1 or wire != 2:
            continue  # unknown fields are skipped, as protobuf does
        values = [0.0, 0.0, 0.0, 0.0]
        for sub_field, sub_wire, sub_payload in _iter_fields(payload):
            if 1 <= sub_field <= 4 and sub_wire == 5:
                values[sub_field - 1] = struct.unpack("<f", sub_payload)[0]
        rows.append(values)
    return np.asarray(rows, dtype=np.float32).reshape(len(rows), 4)


def load_landmark_pickle(path: str | Path) -> np.ndarray:
    """Load one upstream ``.npy`` landmark file safely as a float32 array ``(T, 33, 4)``.

    Raises :class:`UnsafePickleError` when the pickle names any other global, and ``ValueError`` when the
    file is not an object array of 33-landmark lists.
    """
    path = Path(path)
    with path.open("rb") as handle:
        try:
            version = npy_format.read_magic(handle)
        except ValueError as error:
            raise ValueError(f"{path} is not a .npy file: {error}") from None
        read_header = npy_format.read_array_header_1_0 if version == (1, 0) else npy_format.read_array_header_2_0
        try:
            shape, _fortran, dtype = read_header(handle)
            if dtype.hasobject:
                array = RestrictedUnpickler(io.BytesIO(handle.read())).load()
            else:
                array = np.fromfile(handle, dtype=dtype).reshape(shape)
        except UnsafePickleError as error:
            raise UnsafePickleError(f"{path}: {error}") from None
        # What a truncated or corrupt header or pickle raises (EOFError: the data ends mid-way; the
        # others: opcodes or reconstruction arguments that make no sense).
        except (pickle.UnpicklingError, EOFError, ValueError, TypeError, KeyError, IndexError) as error:
            raise ValueError(f"{path} is truncated or corrupt: {str(error) or type(error).__name__}") from None
    return _landmark_array(array, path)


def _landmark_array(array: object, path: Path) -> np.ndarray:
    if not isinstance(array, np.ndarray):
        raise ValueError(f"{path}: expected a NumPy array, got {type(array).__name__}")
    if array.dtype != object:
        if array.ndim == 3 and array.shape[1:] == (N_POSE_LANDMARKS, 4):
            return array.astype(np.float32)
        raise ValueError(f"{path}: expected an object array of landmark lists or (T, 33, 4), got {array.shape}")
    items = array.reshape(-1)
    frames = np.empty((len(items), N_POSE_LANDMARKS, 4), dtype=np.float32)
    for index, item in enumerate(items):
        if not isinstance(item, LandmarkListRecord):
            raise ValueError(f"{path}: item {index} is {type(item).__name__}, not a NormalizedLandmarkList")
        landmarks = decode_landmark_list(item.serialized)
        if landmarks.shape[0] != N_POSE_LANDMARKS:
            raise ValueError(f"{path}: item {index} holds {landmarks.shape[0]} landmarks, expected 33")
        frames[index] = landmarks
    return frames


@dataclass(frozen=True)
class ClipName:
    gesture: str
    repetition: int
    distance_m: int
    framing: str


def parse_clip_name(stem: str) -> ClipName:
    """Parse ``left_2_4m_full`` into its parts; ``ValueError`` for names outside the upstream scheme."""
    match = CLIP_NAME.match(stem)
    if match is None:
        raise ValueError(f"clip name {stem!r} does not follow <gesture>_<repetition>_<distance>m_<framing>")
    return ClipName(
        gesture=match["gesture"],
        repetition=int(match["repetition"]),
        distance_m=int(match["distance"]),
        framing=match["framing"],
    )
