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

from ..errors import MeshFormatError
from ..geometry import vertex_normals
from ..model import Material, Mesh, Model
from . import _objscan as scan
from ._atomic import atomic_write
from .mtl import decode_text, find_file, format_mtl, log_missing_textures, read_mtl, texture_reference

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
    if data.startswith(b"\xef\xbb\xbf"):  # UTF-8 byte order mark; blanks keep the offsets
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
        byte = data[int(error[2])]
        raise MeshFormatError(f"binary data (byte 0x{byte:02x}), not a text OBJ file", path, int(error[1]))
    floats, corner_v, corner_vt, corner_vn, corner_tris, other_tris, slow_text, slow_slots, error = (
        scan.parse_statements(text, starts, ends, kinds, counts)
    )
    if error[0] != scan.OK:
        raise _statement_error(path, data, error, lines, kinds, counts)
    nv, nvt, nvn = int(counts[scan.V]), int(counts[scan.VT]), int(counts[scan.VN])
    if len(slow_slots):
        _read_slow_numbers(path, floats, slow_text, slow_slots, lines, kinds, nv, nvt)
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


def _statement_error(path, data, error, lines, kinds, counts) -> MeshFormatError:
    code, statement = int(error[0]), int(error[1])
    line = _physical_line(lines, statement)
    token = decode_text(data[int(error[2]) : int(error[3])], f"{path}:{line}")
    kind = int(kinds[statement])
    keyword = {scan.V: "v", scan.VT: "vt", scan.VN: "vn", scan.F: "f"}.get(kind, "?")
    if code == scan.BAD_NUMBER:
        message = f"malformed number {token!r} in a '{keyword}' statement"
    elif code == scan.NOT_FINITE:
        message = f"non-finite number {token!r} in a '{keyword}' statement"
    elif code == scan.TOO_FEW_NUMBERS:
        need = 1 if kind == scan.VT else 3
        message = f"'{keyword}' needs at least {need} number{'s' if need > 1 else ''}, found {int(error[2])}"
    elif code == scan.SHORT_FACE:
        message = f"a face needs at least 3 vertices, found {int(error[2])}"
    elif code == scan.BAD_INDEX:
        message = f"malformed face corner {token!r} (expected v, v/vt, v//vn or v/vt/vn)"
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

    textures = _texture_references(materials, path.parent, copy_textures)
    # The OBJ is written inside the MTL's atomic write: if anything fails, neither file is replaced.
    with contextlib.ExitStack() as stack:
        if materials:
            mtl_file = stack.enter_context(atomic_write(mtl_path, "w", encoding="utf-8", newline="\n"))
            mtl_file.write(format_mtl(materials, textures))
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


def _texture_references(materials: Sequence[Material], folder: Path, copy: bool) -> list[str | None]:
    """What the written MTL calls each material's texture; copies the files when asked."""
    references: list[str | None] = []
    taken: dict[str, Path] = {}
    for material in materials:
        texture = material.texture
        if texture is None or not Path(texture).is_file():
            references.append(material.texture_name)
            continue
        texture = Path(texture)
        if not copy:
            references.append(texture_reference(texture, folder))
            continue
        name = texture.name
        stem, suffix = texture.stem, texture.suffix
        n = 1
        while name.lower() in taken and taken[name.lower()] != texture.resolve():
            name = f"{stem}_{n}{suffix}"
            n += 1
        taken[name.lower()] = texture.resolve()
        target = folder / name
        if not (target.exists() and target.resolve() == texture.resolve()):
            with atomic_write(target, "wb") as out:
                out.write(texture.read_bytes())
        references.append(name)
    return references
