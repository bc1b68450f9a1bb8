"""The glTF document: the container (GLB chunks or JSON text), typed JSON fields that name their JSON
pointer when they are wrong, and the bytes of buffers and buffer views.

Every check raises `MeshFormatError(f"{pointer}: {what}", path)`, e.g.
``goblin.glb: /accessors/3/count: expected an integer >= 1, got -4``. Pointers are RFC 6901 paths into
the JSON (``""`` is the root). `Document.where` holds the pointer of the part being read, so that an
error no check foresaw (the reader's safety net, `Document.guard`) can still say where it happened.
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import json
import logging
import re
import struct
import urllib.parse
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import orjson

from ..errors import MeshFormatError

log = logging.getLogger("meshreducer.io.gltf")

GLB_MAGIC = b"glTF"
GLB_HEADER = struct.Struct("<4sII")  # magic, version, total length
CHUNK_HEADER = struct.Struct("<II")  # chunk length, chunk type
CHUNK_JSON = 0x4E4F534A  # "JSON" little-endian
CHUNK_BIN = 0x004E4942  # "BIN\0"

_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.\-]*):")


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


def describe(value: object) -> str:
    """A JSON value as an error message shows it: short, with its JSON kind."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class Document:
    """The parsed JSON of one glTF file and lazy access to its binary data."""

    def __init__(self, path: Path, root: dict, bin_chunk: memoryview | None):
        self.path = path
        self.folder = path.parent
        self.root = root
        self.bin_chunk = bin_chunk
        self.where = ""
        self.warned: set[str] = set()
        self._sections: dict[str, list] = {}
        self._buffers: dict[int, memoryview] = {}
        self._views: dict[int, tuple[memoryview, int | None]] = {}
        self._words: dict[int, np.ndarray] = {}
        self.accessor_cache: dict[int, Any] = {}
        self.derived: dict[object, Any] = {}  # values computed from accessors (key times), by key

    # --- errors and warnings -------------------------------------------------------------------------

    def fail(self, pointer: str, message: str) -> NoReturn:
        raise MeshFormatError(f"{pointer}: {message}" if pointer else message, self.path)

    def warn_once(self, key: str, message: str, *args: object) -> None:
        """A warning given at most once per file (`key` says which one)."""
        if key not in self.warned:
            self.warned.add(key)
            log.warning("%s: " + message, self.path, *args)

    @contextlib.contextmanager
    def at(self, pointer: str) -> Iterator[None]:
        """Mark `pointer` as the part being read (for `guard`'s message). An error leaves it marked:
        the innermost part is the one `guard` names."""
        outer = self.where
        self.where = pointer
        yield
        self.where = outer

    @contextlib.contextmanager
    def guard(self) -> Iterator[None]:
        """The safety net: an error of a kind a broken file can cause and that no check caught becomes a
        MeshFormatError naming the part being read. Checks name the exact field; this only keeps a
        traceback from reaching the user."""
        try:
            yield
        except MeshFormatError:
            raise
        except (
            IndexError,
            KeyError,
            TypeError,
            ValueError,
            ArithmeticError,
            struct.error,
            RecursionError,
            MemoryError,
        ) as exc:
            log.debug("unforeseen error in %s at %s", self.path, self.where or "/", exc_info=True)
            raise MeshFormatError(
                f"{self.where or '/'}: unreadable ({type(exc).__name__}: {exc})", self.path
            ) from None

    # --- typed fields ----------------------------------------------------------------------------------

    def _field(self, obj: dict, pointer: str, key: str, default: Any) -> Any:
        if key in obj:
            return obj[key]
        if default is REQUIRED:
            self.fail(f"{pointer}/{key}", "missing (required)")
        return default

    def integer(
        self,
        obj: dict,
        pointer: str,
        key: str,
        default: Any = REQUIRED,
        minimum: int = 0,
        maximum: int | None = None,
    ) -> Any:
        value = self._field(obj, pointer, key, default)
        if value is default and default is not REQUIRED:
            return value
        if not _is_int(value) or value < minimum or (maximum is not None and value > maximum):
            bound = f">= {minimum}" if maximum is None else f"in {minimum}..{maximum}"
            self.fail(f"{pointer}/{key}", f"expected an integer {bound}, got {describe(value)}")
        return value

    def number(self, obj: dict, pointer: str, key: str, default: Any = REQUIRED) -> Any:
        value = self._field(obj, pointer, key, default)
        if value is default and default is not REQUIRED:
            return value
        if not _is_number(value) or value != value or abs(value) == float("inf"):
            self.fail(f"{pointer}/{key}", f"expected a finite number, got {describe(value)}")
        return float(value)

    def string(self, obj: dict, pointer: str, key: str, default: Any = REQUIRED) -> Any:
        value = self._field(obj, pointer, key, default)
        if value is default and default is not REQUIRED:
            return value
        if not isinstance(value, str):
            self.fail(f"{pointer}/{key}", f"expected a string, got {describe(value)}")
        return value

    def boolean(self, obj: dict, pointer: str, key: str, default: Any = REQUIRED) -> Any:
        value = self._field(obj, pointer, key, default)
        if value is default and default is not REQUIRED:
            return value
        if not isinstance(value, bool):
            self.fail(f"{pointer}/{key}", f"expected true or false, got {describe(value)}")
        return value

    def object(self, obj: dict, pointer: str, key: str, default: Any = REQUIRED) -> Any:
        value = self._field(obj, pointer, key, default)
        if value is default and default is not REQUIRED:
            return value
        if not isinstance(value, dict):
            self.fail(f"{pointer}/{key}", f"expected an object, got {describe(value)}")
        return value

    def array(self, obj: dict, pointer: str, key: str, default: Any = REQUIRED) -> Any:
        value = self._field(obj, pointer, key, default)
        if value is default and default is not REQUIRED:
            return value
        if not isinstance(value, list):
            self.fail(f"{pointer}/{key}", f"expected an array, got {describe(value)}")
        return value

    def numbers(self, obj: dict, pointer: str, key: str, length: int, default: Any = REQUIRED) -> Any:
        """A fixed-length array of finite numbers (a translation, a colour, a matrix)."""
        value = self._field(obj, pointer, key, default)
        if value is default and default is not REQUIRED:
            return value
        if (
            not isinstance(value, list)
            or len(value) != length
            or not all(_is_number(v) and v == v and abs(v) != float("inf") for v in value)
        ):
            self.fail(
                f"{pointer}/{key}", f"expected an array of {length} finite numbers, got {describe(value)}"
            )
        return [float(v) for v in value]

    def integers(self, obj: dict, pointer: str, key: str, default: Any = REQUIRED) -> Any:
        """An array of integers >= 0 (node children, joints, scene nodes)."""
        value = self.array(obj, pointer, key, default)
        if value is default and default is not REQUIRED:
            return value
        for k, v in enumerate(value):
            if not _is_int(v) or v < 0:
                self.fail(f"{pointer}/{key}/{k}", f"expected an integer >= 0, got {describe(v)}")
        return value

    # --- top-level arrays and references ---------------------------------------------------------------

    def section(self, name: str) -> list:
        """A top-level array (``accessors``, ``nodes``, ...); [] when absent."""
        cached = self._sections.get(name)
        if cached is not None:
            return cached
        value = self.array(self.root, "", name, [])
        self._sections[name] = value
        return value

    def item(self, name: str, index: int) -> dict:
        """Element `index` of a top-level array (the index is already checked), which must be an object."""
        value = self.section(name)[index]
        if not isinstance(value, dict):
            self.fail(f"/{name}/{index}", f"expected an object, got {describe(value)}")
        return value

    def check_index(self, pointer: str, index: int, name: str) -> int:
        n = len(self.section(name))
        if index >= n:
            self.fail(pointer, f"{name} {index} does not exist (the file has {n})")
        return index

    def ref(self, obj: dict, pointer: str, key: str, name: str, default: Any = REQUIRED) -> Any:
        """An index into top-level array `name`, checked to exist."""
        value = self.integer(obj, pointer, key, default)
        if value is default and default is not REQUIRED:
            return value
        return self.check_index(f"{pointer}/{key}", value, name)

    # --- binary data -----------------------------------------------------------------------------------

    def buffer(self, index: int) -> memoryview:
        """The bytes of buffer `index`, exactly byteLength long."""
        cached = self._buffers.get(index)
        if cached is not None:
            return cached
        pointer = f"/buffers/{index}"
        buf = self.item("buffers", index)
        length = self.integer(buf, pointer, "byteLength", minimum=1)
        uri = self.string(buf, pointer, "uri", None)
        if uri is None:
            if index != 0 or self.bin_chunk is None:
                self.fail(pointer, "has no 'uri', and only buffer 0 of a GLB with a BIN chunk may lack one")
            data, source = self.bin_chunk, "GLB BIN chunk"
        else:
            data, source = memoryview(self.uri_bytes(uri, f"{pointer}/uri")), f"file {uri!r}"
            if uri.startswith("data:"):
                source = "data: URI"
        if len(data) < length:
            self.fail(f"{pointer}/byteLength", f"{length} bytes, but the {source} holds only {len(data)}")
        view = data[:length]
        self._buffers[index] = view
        return view

    def words(self, index: int) -> np.ndarray:
        """Buffer `index` as read-only float32 words (its tail of fewer than 4 bytes left out)."""
        cached = self._words.get(index)
        if cached is None:
            data = self.buffer(index).toreadonly()
            cached = np.frombuffer(data, "<f4", len(data) // 4)
            self._words[index] = cached
        return cached

    def buffer_view(self, index: int) -> tuple[memoryview, int | None]:
        """The bytes of buffer view `index` (already checked to exist) and its byteStride (None when
        tightly packed)."""
        cached = self._views.get(index)
        if cached is not None:
            return cached
        bv = self.section("bufferViews")[index]
        if type(bv) is dict:  # the common view, with the fewest checks that make it safe
            buffer, offset, length = bv.get("buffer"), bv.get("byteOffset", 0), bv.get("byteLength")
            stride = bv.get("byteStride")
            if (
                type(buffer) is int
                and 0 <= buffer < len(self.section("buffers"))
                and type(offset) is int
                and type(length) is int
                and offset >= 0
                and length >= 1
                and (stride is None or (type(stride) is int and 4 <= stride <= 252))
            ):
                data = self.buffer(buffer)
                if offset + length <= len(data):
                    out = (data[offset : offset + length], stride)
                    self._views[index] = out
                    return out
        return self._checked_view(index)

    def _checked_view(self, index: int) -> tuple[memoryview, int | None]:
        pointer = f"/bufferViews/{index}"
        bv = self.item("bufferViews", index)
        buffer = self.ref(bv, pointer, "buffer", "buffers")
        offset = self.integer(bv, pointer, "byteOffset", 0)
        length = self.integer(bv, pointer, "byteLength", minimum=1)
        stride = self.integer(bv, pointer, "byteStride", None, minimum=4, maximum=252)
        data = self.buffer(buffer)
        if offset + length > len(data):
            self.fail(
                pointer,
                f"bytes {offset}..{offset + length} lie outside buffer {buffer} ({len(data)} bytes)",
            )
        out = (data[offset : offset + length], stride)
        self._views[index] = out
        return out

    def data_uri(self, uri: str, pointer: str) -> tuple[str, bytes]:
        """(media type, bytes) of a ``data:`` URI."""
        header, comma, payload = uri[5:].partition(",")
        if not comma:
            self.fail(pointer, "data: URI without a ',' before its data")
        media, _, params = header.partition(";")
        if "base64" in [p.strip().lower() for p in params.split(";")]:
            try:
                return media, base64.b64decode("".join(payload.split()), validate=True)
            except (binascii.Error, ValueError) as exc:
                self.fail(pointer, f"data: URI: bad base64 ({exc})")
        return media, urllib.parse.unquote_to_bytes(payload)

    def resolve_uri(self, uri: str, pointer: str) -> Path:
        """The file a relative URI names (percent-decoded, relative to the model's folder)."""
        scheme = _SCHEME.match(uri)
        if scheme and len(scheme.group(1)) > 1:  # one letter is a Windows drive, not a scheme
            self.fail(pointer, f"{describe(uri)}: only relative file paths and data: URIs are read")
        return self.folder / urllib.parse.unquote(uri)

    def uri_bytes(self, uri: str, pointer: str) -> bytes:
        if uri.startswith("data:"):
            return self.data_uri(uri, pointer)[1]
        path = self.resolve_uri(uri, pointer)
        try:
            return path.read_bytes()
        except FileNotFoundError:
            self.fail(pointer, f"file {describe(uri)} not found ({path})")
        except (OSError, ValueError) as exc:  # ValueError: a NUL in the name
            self.fail(pointer, f"cannot read {describe(uri)}: {getattr(exc, 'strerror', None) or exc}")


# --- the container -----------------------------------------------------------------------------------


def _file_bytes(path: Path) -> bytes:
    """The file's bytes (the views of its buffers are read in place)."""
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as exc:
        raise MeshFormatError(f"cannot read: {exc.strerror or exc}", path) from None


def load(path: Path) -> Document:
    """Read a .glb or .gltf file (told apart by content: a GLB starts with 'glTF')."""
    data = _file_bytes(path)
    if data[:4] == GLB_MAGIC:
        json_bytes, bin_chunk = _glb_chunks(path, data)
        return Document(path, _parse_json(path, json_bytes, in_glb=True), bin_chunk)
    if path.suffix.lower() == ".glb" and not data[:64].lstrip(b" \t\r\n\xef\xbb\xbf").startswith(b"{"):
        raise MeshFormatError(f"not a GLB file: it starts with {data[:4]!r}, not b'glTF'", path)
    return Document(path, _parse_json(path, data, in_glb=False), None)


def _glb_chunks(path: Path, data: bytes) -> tuple[bytes, memoryview | None]:
    """The JSON chunk's bytes and the BIN chunk (None without one), every length checked."""

    def fail(message: str) -> NoReturn:
        raise MeshFormatError(message, path)

    if len(data) < GLB_HEADER.size:
        fail(f"GLB header: the file has {len(data)} bytes, the header alone is {GLB_HEADER.size}")
    _, version, length = GLB_HEADER.unpack_from(data)
    if version != 2:
        fail(f"GLB header: version {version}; only version 2 (glTF 2.0) is read")
    if length > len(data):
        fail(f"GLB header: length {length}, but the file has {len(data)} bytes (cut short?)")
    if length < len(data):
        log.warning("%s: GLB header length %d < file size %d; the rest is ignored", path, length, len(data))
    view = memoryview(data)[:length]
    offset = GLB_HEADER.size
    json_bytes: bytes | None = None
    bin_chunk: memoryview | None = None
    index = 0
    while offset < length:
        if offset + CHUNK_HEADER.size > length:
            fail(f"GLB chunk {index} at byte {offset}: its 8-byte header is cut short by the end of the file")
        size, kind = CHUNK_HEADER.unpack_from(data, offset)
        start = offset + CHUNK_HEADER.size
        if start + size > length:
            fail(
                f"GLB chunk {index} at byte {offset}: length {size} runs past the end of the file"
                f" ({length} bytes)"
            )
        if index == 0:
            if kind != CHUNK_JSON:
                fail(f"GLB chunk 0 has type 0x{kind:08x}; the first chunk must be JSON (0x{CHUNK_JSON:08x})")
            json_bytes = bytes(view[start : start + size])
        elif kind == CHUNK_BIN and bin_chunk is None:
            bin_chunk = view[start : start + size]
        # other chunk types are ignored, as the spec asks
        offset = start + size
        index += 1
    if json_bytes is None:
        fail("GLB has no JSON chunk")
    return json_bytes, bin_chunk


def _reject_constant(name: str) -> NoReturn:
    raise ValueError(f"{name} is not a JSON number")


def _parse_json(path: Path, data: bytes, in_glb: bool) -> dict:
    where = "JSON chunk" if in_glb else "JSON"
    # orjson parses the goblin's 34 KB chunk in 0.28 ms against json's 0.91 (best of 5 x 200 calls,
    # 2-core machine, 2026-12-17), a fifth of the whole read. It refuses what json would explain (a
    # broken file, NaN, a lone surrogate) or accept (an integer past 64 bits): those go to json below,
    # so what is read and what an error says stay json's.
    try:
        root = orjson.loads(data[3:] if data[:3] == b"\xef\xbb\xbf" else data)
    except orjson.JSONDecodeError:
        pass
    else:
        if isinstance(root, dict):
            return root
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MeshFormatError(f"{where}: not UTF-8 text (byte {exc.start})", path) from None
    try:
        root = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        line = None if in_glb else exc.lineno
        at = f" (line {exc.lineno}, column {exc.colno})" if in_glb else f" (column {exc.colno})"
        raise MeshFormatError(f"{where}: {exc.msg}{at}", path, line) from None
    except ValueError as exc:  # NaN / Infinity
        raise MeshFormatError(f"{where}: {exc}", path) from None
    except RecursionError:
        raise MeshFormatError(f"{where}: nested too deeply", path) from None
    if not isinstance(root, dict):
        raise MeshFormatError(f"{where}: the top level is {describe(root)}, not an object", path)
    return root
