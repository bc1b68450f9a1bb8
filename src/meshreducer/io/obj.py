"""Wavefront OBJ: read and write indexed triangle meshes with their MTL materials.

Reading takes the whole file at once; two numba passes (`_objscan`) find the statements and parse
every `v`/`vt`/`vn`/`f` in file order (relative indices count the elements read so far). What the
kernels do not read (`mtllib`, `usemtl`, unknown statements) comes back as a few text lines.
Corners are welded by their (v, vt, vn) index triplet: one mesh vertex per distinct triplet, in the
order of the file's `v` indices. A positive index may point at an element defined further down (some
exporters write faces first); it must be within the file's count. N-gons become fans (0, 1, 2), (0, 2, 3), ... as the original
MeshReducer did. Smoothing groups (`s`) are not kept: missing normals are computed smooth (area x
angle weighted, `geometry.vertex_normals`) over corners that share a `v`. Texture coordinates are kept
as written (OBJ's v axis points up the image).

Where files differ from the letter of the format, the reader takes what other readers (trimesh) take:
the values of a `v` after x, y, z (w, vertex colours, "nan" colours included) are not read at all;
empty trailing fields of a face corner are no field (``1//`` is ``1``, ``2/2/`` is ``2/2``); a byte
order mark says the encoding (UTF-8, UTF-16 or UTF-32). What it refuses, it refuses naming the line
and saying which value it could not take; coordinates beyond ±`_common.MAX_COORDINATE` are refused
so that later squares and sums stay finite.

Writing puts the `.mtl` beside the `.obj` (same stem); both go through `atomic_write`. Numbers are
written with Python's shortest round-trip repr, so a round trip keeps every value exactly.
"""

from __future__ import annotations

import contextlib
import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from .._atomic import atomic_write
from ..errors import MeshFormatError
from ..geometry import vertex_normals
from ..model import Material, Mesh, Model
from . import _objscan as scan
from ._common import MAX_COORDINATE, first_huge, to_utf8, utf16_without_bom
from .mtl import (
    decode_text,
    extra_statements,
    format_mtl,
    log_missing_textures,
    read_mtl,
    texture_reference,
)
from .textures import copy_texture, find_file, save_texture_bytes

log = logging.getLogger(__name__)

DEFAULT_MATERIAL = "default"  # the material of faces before any usemtl

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
# Statements of the OBJ specification that carry nothing this program keeps.
_SILENT = {"mg", "lod", "usemap", "maplib", "bevel", "c_interp", "d_interp", "shadow_obj", "trace_obj"}
_DROPPED = {  # geometry that is not triangles: dropped, with one warning
    "l",
    "p",
    "vp",
    "cstype",
    "deg",
    "bmat",
    "step",
    "curv",
    "curv2",
    "surf",
    "parm",
    "trim",
    "hole",
    "scrv",
    "sp",
    "end",
    "con",
    "ctech",
    "stech",
    "call",
    "csh",
}
_ELEMENT = {scan.V: "vertex", scan.VT: "texture coordinate", scan.VN: "normal"}


# ---------------------------------------------------------------------------------------------- reading


def read(path: str | PathLike[str]) -> Model:
    """Read an OBJ file (and the MTL files it names) into a `Model`.

    Anything wrong with the OBJ raises `MeshFormatError` naming the file and the line where the
    statement starts; problems with materials (missing MTL or texture files) are logged warnings.
    """
    path = Path(path)
    data = _read_bytes(path)
    elements = _parse(path, data)
    libraries, uses = _read_other_statements(path, data, elements.others)
    if len(elements.corner_tris) == 0:
        last_line = data.count(b"\n") + (0 if data.endswith(b"\n") else 1)
        raise MeshFormatError("no faces", path, max(last_line, 1))
    materials = _read_libraries(path, libraries)
    material_ids = _material_ids(path, materials, uses, elements.other_tris, len(elements.corner_tris))
    mesh = _weld(elements, material_ids)
    return Model(mesh, materials, None, [], source=path, format="obj", up_axis="y")


def _read_bytes(path: Path) -> bytes:
    """The file's bytes, with the few byte-level oddities that the kernels need not know removed."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MeshFormatError(f"cannot read the file: {exc.strerror or exc}", path) from None
    if data.startswith(b"PK\x03\x04"):
        raise MeshFormatError("a zip archive, not an OBJ file", path, 1)
    data, encoding = to_utf8(data)  # UTF-16/32 with a byte order mark become UTF-8
    if encoding == "utf-8":  # UTF-8 byte order mark; blanks keep the offsets
        data = b"   " + data[3:]
    if b"\n" not in data and b"\r" in data:  # classic Mac line ends
        data = data.replace(b"\r", b"\n")
    return data


@dataclass
class _Elements:
    """What the kernels read: the file's v/vt/vn arrays and the face corners as 0-based indices."""

    positions: np.ndarray  # (V, 3)
    uvs: np.ndarray  # (T, 2)
    normals: np.ndarray  # (N, 3)
    corner_v: np.ndarray  # (C,) index into positions
    corner_vt: np.ndarray  # (C,) index into uvs, -1 for none
    corner_vn: np.ndarray  # (C,) index into normals, -1 for none
    corner_tris: np.ndarray  # (M, 3) corner indices, fan order
    other_tris: np.ndarray  # triangle count when each text statement came
    others: tuple[np.ndarray, np.ndarray, np.ndarray]  # (starts, ends, lines) of the text statements


def _parse(path: Path, data: bytes) -> _Elements:
    buffer = np.frombuffer(data, dtype=np.uint8)
    text, starts, ends, lines, kinds, counts, error = scan.split_statements(buffer)
    if error[0] != scan.OK:
        encoding = utf16_without_bom(data)
        if encoding is not None:
            raise MeshFormatError(
                f"{encoding} text without a byte order mark, which cannot be told from binary data; "
                "save it as UTF-8 (or as UTF-16 with a byte order mark)",
                path,
                1,
            )
        byte = data[int(error[2])]
        raise MeshFormatError(f"binary data (byte 0x{byte:02x}), not a text OBJ file", path, int(error[1]))
    floats, corner_v, corner_vt, corner_vn, corner_tris, other_tris, slow_text, slow_slots, error = (
        scan.parse_statements(text, starts, ends, kinds, counts)
    )
    if error[0] != scan.OK:
        raise _statement_error(path, data, error, starts, lines, kinds, counts)
    nv, nvt, nvn = int(counts[scan.V]), int(counts[scan.VT]), int(counts[scan.VN])
    if len(slow_slots):
        _read_slow_numbers(path, floats, slow_text, slow_slots, lines, kinds, nv, nvt)
    huge = first_huge(floats[: nv * 3].reshape(nv, 3))
    if huge >= 0:
        statement = int(np.flatnonzero(kinds == scan.V)[huge])
        row = floats[huge * 3 : huge * 3 + 3]
        value = row[np.argmax(np.abs(row))]
        raise MeshFormatError(
            f"vertex coordinate {value:g} is too large: this reader takes coordinates up to "
            f"±{MAX_COORDINATE:g} (their squares and sums must stay finite)",
            path,
            _physical_line(lines, statement),
        )
    others = np.flatnonzero(kinds == scan.OTHER)
    return _Elements(
        floats[: nv * 3].reshape(nv, 3),
        floats[nv * 3 : nv * 3 + nvt * 2].reshape(nvt, 2),
        floats[nv * 3 + nvt * 2 :].reshape(nvn, 3),
        corner_v,
        corner_vt,
        corner_vn,
        corner_tris,
        other_tris,
        (starts[others], ends[others], lines[others]),
    )


def _weld(e: _Elements, material_ids: np.ndarray) -> Mesh:
    """One vertex per distinct (v, vt, vn) triplet, ordered by (v, vt, vn); missing uvs are zeros,
    missing (or zero) normals are computed."""
    remap, triplets = scan.weld_corners(e.corner_v, e.corner_vt, e.corner_vn)
    order = np.lexsort((triplets[:, 2], triplets[:, 1], triplets[:, 0]))
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    triplets = triplets[order]
    triangles = rank[remap][e.corner_tris]

    uvs = np.zeros((len(triplets), 2))
    has_uv = triplets[:, 1] >= 0
    uvs[has_uv] = e.uvs[triplets[has_uv, 1]]
    normals = np.zeros((len(triplets), 3))
    has_normal = triplets[:, 2] >= 0
    normals[has_normal] = e.normals[triplets[has_normal, 2]]
    if e.normals.size and np.abs(e.normals).max() > MAX_COORDINATE:  # a huge 'vn': keep its direction
        big = np.abs(normals).max(axis=1) > MAX_COORDINATE  # without a squared overflow in the norm
        normals[big] /= np.abs(normals[big]).max(axis=1)[:, None]
    length = np.linalg.norm(normals, axis=1)
    usable = has_normal & (length > 0) & np.isfinite(length)
    # unit normals keep the file's values (a round trip must not move them by an ulp); others are scaled
    scale = usable & (np.abs(length - 1.0) > 1e-12)
    normals[scale] /= length[scale, None]
    if not usable.all():
        # smooth over corners that share a position, whatever their uv, so uv seams do not show
        smooth = vertex_normals(e.positions, e.corner_v[e.corner_tris])
        normals[~usable] = smooth[triplets[~usable, 0]]
    return Mesh(e.positions[triplets[:, 0]], normals, uvs, triangles, material_ids)


def _physical_line(lines: np.ndarray, statement: int) -> int:
    return int(lines[statement])


# The values of each statement that are read, and what the reader makes of the rest.
_COLUMNS = {scan.V: ("x", "y", "z"), scan.VT: ("u", "v"), scan.VN: ("x", "y", "z")}
_READ = {
    scan.V: "x, y and z must be numbers; the values after them (w, a vertex colour) are not read",
    scan.VT: "u and v must be numbers; a w after them is not read",
    scan.VN: "x, y and z of a normal must be numbers",
}
_CORNER_FIELDS = ("vertex", "texture coordinate", "normal")


def _column(data: bytes, start: int, token_start: int, kind: int) -> str:
    """Which value of its statement the token at `token_start` is ("the y of a 'v' statement")."""
    before = data[start:token_start].replace(b"\\", b" ").split()
    index = len(before) - 1  # the first word is the keyword
    names = _COLUMNS[kind]
    name = names[index] if 0 <= index < len(names) else f"value {index + 1}"
    return name


def _corner_problem(token: str) -> str:
    """What is wrong with a face corner the kernel refused (the error path only)."""
    fields = token.split("/")
    if len(fields) > 3:
        return f"it has {len(fields)} fields separated by '/'"
    for name, field in zip(_CORNER_FIELDS, fields, strict=False):
        if name == "vertex" and not field:
            return "its vertex index is missing"
        if field and not re.fullmatch(r"[+-]?[0-9]{1,18}", field):
            return f"its {name} index {field!r} is not an integer"
    return "it is not a list of integer indices"


def _statement_error(path, data, error, starts, lines, kinds, counts) -> MeshFormatError:
    code, statement = int(error[0]), int(error[1])
    line = _physical_line(lines, statement)
    token = decode_text(data[int(error[2]) : int(error[3])], f"{path}:{line}")
    kind = int(kinds[statement])
    keyword = {scan.V: "v", scan.VT: "vt", scan.VN: "vn", scan.F: "f"}.get(kind, "?")
    if code in (scan.BAD_NUMBER, scan.NOT_FINITE):
        column = _column(data, int(starts[statement]), int(error[2]), kind)
        what = "malformed" if code == scan.BAD_NUMBER else "non-finite"
        message = f"{what} number {token!r} as the {column} of a '{keyword}' statement ({_READ[kind]})"
    elif code == scan.TOO_FEW_NUMBERS:
        need = 1 if kind == scan.VT else 3
        message = f"'{keyword}' needs at least {need} number{'s' if need > 1 else ''}, found {int(error[2])}"
    elif code == scan.SHORT_FACE:
        message = f"a face needs at least 3 vertices, found {int(error[2])}"
    elif code == scan.BAD_INDEX:
        message = (
            f"malformed face corner {token!r}: {_corner_problem(token)} (a corner is v, v/vt, v//vn or "
            "v/vt/vn, 1-based or negative indices; empty trailing fields such as '1//' are allowed)"
        )
    elif code == scan.INDEX_ZERO:
        message = f"face corner {token!r} has index 0 (OBJ indices start at 1; negative ones count back)"
    else:
        element = {scan.V_RANGE: scan.V, scan.VT_RANGE: scan.VT, scan.VN_RANGE: scan.VN}[code]
        total = int(counts[element])
        so_far = int(np.count_nonzero(kinds[:statement] == element))
        name = _ELEMENT[element]
        if total == 0:
            message = f"face corner {token!r} refers to a {name} but the file has none"
        else:
            message = (
                f"face corner {token!r} refers to a {name} out of range "
                f"({so_far} read so far, {total} in the file)"
            )
    return MeshFormatError(message, path, line)


def _read_slow_numbers(path, floats, slow_text, slow_slots, lines, kinds, nv, nvt) -> None:
    """Numbers the kernel's fast path cannot round exactly, read by numpy's strtod in one call."""
    values = np.fromstring(slow_text.tobytes(), dtype=np.float64, sep=" ")
    assert len(values) == len(slow_slots), "the kernel checked the syntax of every number"
    bad = ~np.isfinite(values)
    if bad.any():
        slot = int(slow_slots[np.argmax(bad)])
        if slot < nv * 3:
            kind, index = scan.V, slot // 3
        elif slot < nv * 3 + nvt * 2:
            kind, index = scan.VT, (slot - nv * 3) // 2
        else:
            kind, index = scan.VN, (slot - nv * 3 - nvt * 2) // 3
        statement = int(np.flatnonzero(kinds == kind)[index])
        keyword = {scan.V: "v", scan.VT: "vt", scan.VN: "vn"}[kind]
        raise MeshFormatError(
            f"number out of range (overflows to infinity) in a '{keyword}' statement",
            path,
            _physical_line(lines, statement),
        )
    floats[slow_slots] = values


def _statement_text(data: bytes, start: int, end: int, where: str) -> str:
    raw = re.sub(rb"\\\r?\n", b" ", data[start:end])
    return decode_text(raw, where).strip()


def _read_other_statements(path, data, others):
    """(material libraries named, [(statement number, material name)] in file order) from the text
    statements; warns about statements it ignores, raises on lines that are no OBJ statement at all."""
    starts, ends, lines = others
    libraries: list[tuple[int, str]] = []
    uses: list[tuple[int, str, int]] = []
    warned: set[str] = set()
    for k in range(len(starts)):
        line = int(lines[k])
        text = _statement_text(data, int(starts[k]), int(ends[k]), f"{path}:{line}")
        if not text:
            continue
        keyword, _, rest = text.replace("\t", " ").partition(" ")
        rest = rest.strip()
        if keyword == "usemtl":
            uses.append((k, rest, line))
        elif keyword == "mtllib":
            libraries.append((line, rest))
        elif _IDENTIFIER.fullmatch(keyword) is None:
            shown = text if len(text) <= 40 else text[:37] + "..."
            raise MeshFormatError(f"not an OBJ statement: {shown!r}", path, line)
        elif keyword in _SILENT or keyword in warned:
            continue
        elif keyword in _DROPPED:
            warned.add(keyword)
            log.warning("%s:%d: '%s' statements are not triangles; ignored", path, line, keyword)
        else:
            warned.add(keyword)
            log.warning("%s:%d: unknown statement '%s' ignored", path, line, keyword)
    return libraries, uses


def _split_library_names(path: Path, rest: str) -> list[str]:
    """`mtllib a.mtl b.mtl` names two files, `mtllib my house.mtl` (if it exists) one."""
    if find_file(rest, [path.parent]) is not None:
        return [rest]
    return rest.split()


def _read_libraries(path: Path, libraries: Sequence[tuple[int, str]]) -> list[Material]:
    materials: dict[str, tuple[Material, Path]] = {}  # name -> (material, its library)
    for line, rest in libraries:
        for name in _split_library_names(path, rest):
            found = find_file(name, [path.parent])
            if found is None:
                log.warning("%s:%d: material library %r not found", path, line, name)
                continue
            for material in read_mtl(found, [path.parent]):
                materials[material.name] = (material, found)
    log_missing_textures(path, list(materials.values()))
    return [material for material, _ in materials.values()]


def _material_ids(
    path: Path,
    materials: list[Material],
    uses: Sequence[tuple[int, str, int]],
    other_tris: np.ndarray,
    triangle_count: int,
) -> np.ndarray:
    """Material of every triangle from the `usemtl` statements (and the triangle count at each)."""
    index = {m.name: i for i, m in enumerate(materials)}

    def material(name: str, line: int = 0) -> int:
        if name not in index:
            if name != DEFAULT_MATERIAL:
                log.warning("%s:%d: material %r is defined in no material library", path, line, name)
            index[name] = len(materials)
            materials.append(Material(name))
        return index[name]

    starts: list[int] = []
    ids: list[int] = []
    if not uses or int(other_tris[uses[0][0]]) > 0:
        starts.append(0)
        ids.append(material(DEFAULT_MATERIAL))
    for statement, name, line in uses:
        starts.append(int(other_tris[statement]))
        ids.append(material(name or DEFAULT_MATERIAL, line))
    lengths = np.diff(np.asarray([*starts, triangle_count], dtype=np.int64))
    return np.repeat(np.asarray(ids, dtype=np.int32), lengths)


# ---------------------------------------------------------------------------------------------- writing

_ROWS_PER_CHUNK = 65536  # rows formatted per string operation: bounds the memory of the tuple of numbers


def write(model: Model, path: str | PathLike[str], *, copy_textures: bool = False) -> None:
    """Write `model` as `path` (.obj) plus a .mtl of the same stem beside it.

    Textures are referenced by a path relative to the written file, or, with `copy_textures`, copied
    beside it and referenced by name. A skinned model is written in its reference pose (OBJ has no
    skin). Positions, normals and uvs are each written once per distinct value.
    """
    path = Path(path)
    mesh = model.mesh
    if mesh.triangle_count == 0:
        raise MeshFormatError("cannot write an OBJ without triangles", path)
    for name, array in (("positions", mesh.positions), ("normals", mesh.normals), ("uvs", mesh.uvs)):
        if not np.isfinite(array).all():
            raise MeshFormatError(f"cannot write non-finite {name}", path)
    if mesh.is_skinned:
        log.info("%s: OBJ has no skin; writing the reference pose without bone weights", path)
    mtl_path = path.with_suffix(".mtl")
    materials = list(model.materials)
    if len(materials) and (mesh.material_ids.min() < 0 or mesh.material_ids.max() >= len(materials)):
        raise MeshFormatError("triangles refer to materials the model does not have", path)

    positions, position_of = _unique_rows(mesh.positions)
    normals, normal_of = _unique_rows(mesh.normals)
    with_uvs = bool(np.any(mesh.uvs))
    uvs, uv_of = _unique_rows(mesh.uvs) if with_uvs else (np.zeros((0, 2)), None)

    used = np.bincount(mesh.material_ids, minlength=len(materials)) > 0 if materials else np.zeros(0, bool)
    textures, extras = _texture_references(materials, used, path.parent, copy_textures)
    # The OBJ is written inside the MTL's atomic write: if anything fails, neither file is replaced.
    with contextlib.ExitStack() as stack:
        if materials:
            mtl_file = stack.enter_context(atomic_write(mtl_path, "w", encoding="utf-8", newline="\n"))
            mtl_file.write(format_mtl(materials, textures, extras))
        with atomic_write(path, "wb") as f:
            _write_obj(
                f, mesh, materials, mtl_path.name, positions, position_of, uvs, uv_of, normals, normal_of
            )


def _write_obj(f, mesh, materials, mtl_name, positions, position_of, uvs, uv_of, normals, normal_of) -> None:
    order = np.argsort(mesh.material_ids, kind="stable")
    triangles = mesh.triangles[order]
    groups = mesh.material_ids[order]
    starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
    stops = np.r_[starts[1:], len(groups)]
    f.write(b"# written by MeshReducer\n")
    if materials:
        f.write(f"mtllib {mtl_name}\n".encode())
    _write_rows(f, "v %r %r %r\n", positions)
    if uv_of is not None:
        _write_rows(f, "vt %r %r\n", uvs)
    _write_rows(f, "vn %r %r %r\n", normals)
    for start, stop in zip(starts, stops, strict=True):
        if materials:
            f.write(f"usemtl {materials[int(groups[start])].name}\n".encode())
        tris = triangles[start:stop]
        columns = [position_of[tris] + 1]
        if uv_of is not None:
            columns.append(uv_of[tris] + 1)
        columns.append(normal_of[tris] + 1)
        corners = np.ascontiguousarray(np.stack(columns, axis=-1).reshape(len(tris), -1), dtype=np.int64)
        f.write(scan.format_faces(corners, len(columns), uv_of is None).tobytes())


def _unique_rows(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distinct rows in order of first occurrence, index of each input row among them); rows are
    compared bit for bit, by hashing, so the cost is linear."""
    rows = np.zeros((len(values), 3), dtype=np.float64)
    rows[:, : values.shape[1]] = values
    bits = rows.view(np.int64)
    index, unique = scan.weld_corners(bits[:, 0].copy(), bits[:, 1].copy(), bits[:, 2].copy())
    return np.ascontiguousarray(unique).view(np.float64)[:, : values.shape[1]], index


def _write_rows(f, row_format: str, rows: np.ndarray) -> None:
    # One %-format call per chunk: the per-number loop runs inside CPython's formatter, not in Python.
    for start in range(0, len(rows), _ROWS_PER_CHUNK):
        chunk = rows[start : start + _ROWS_PER_CHUNK]
        f.write(((row_format * len(chunk)) % tuple(chunk.ravel().tolist())).encode())


def _texture_references(
    materials: Sequence[Material], used: np.ndarray, folder: Path, copy: bool
) -> tuple[list[str | None], list[list[str]]]:
    """What the written MTL calls each material's texture, and its other statements (`extra_mtl`, with
    the texture files they name referred to the same way). With `copy`, the textures of materials
    that triangles use are copied beside the written file (`textures.copy_texture`); those of unused
    materials are referred to where they are."""
    references: list[str | None] = []
    extras: list[list[str]] = []
    for material, in_use in zip(materials, used, strict=True):

        def refer(texture: Path, in_use: bool = bool(in_use)) -> str:
            if copy and in_use:
                return copy_texture(texture, folder).name
            return texture_reference(texture, folder)

        texture = material.texture
        if texture is None and material.image is not None and in_use:
            # an embedded image (glTF) has no file of its own: it is always written beside the OBJ
            name = material.texture_name or f"{material.name}.png"
            references.append(save_texture_bytes(material.image, name, folder).name)
        elif texture is None or not Path(texture).is_file():
            references.append(material.texture_name)
        else:
            references.append(refer(Path(texture)))
        extras.append(extra_statements(material, refer))
    return references, extras
