"""Valve SMD (StudioMDL Data), GoldSrc and Source flavours: reader and writer.

An SMD is ``version 1`` followed by blocks that each end with ``end``:

- ``nodes``: ``id "name" parent`` per bone (parent -1 for a root);
- ``skeleton``: ``time N`` lines, each followed by ``id tx ty tz rx ry rz`` lines (Euler radians);
- ``triangles``: a material line, then three vertex lines
  ``parent x y z nx ny nz u v`` (GoldSrc) or the same followed by ``count bone weight ...`` (Source);
- ``vertexanimation``: flex frames, skipped with a warning.

Reading is one pass of a numba kernel over the file's bytes (`_smdscan`): it walks the lines as a
small state machine, parses every number in place, and hands back flat arrays (a `_smdscan.Scan`)
or an error code and line; this module does the rest in numpy (bone lookup, frame filling, skin
links, welding). Numbers are the same doubles as Python's float() of the text: `_numbers` reads the
plain decimals exactly, the lines holding any other are re-read by numpy's correctly rounded parser
(`_reread`). Textures are looked up beside the file, case-insensitively, with studiomdl's image
extensions (`textures.find_file`). The writer is `smd_write`.

Decisions where the format is loose (what studiomdl does, or else the least surprising choice):

- ``//`` anywhere outside quotes, and ``#`` at the start of a word, begin a comment; ``-1.#IND`` is
  therefore a bad number, not -1. Keywords are case-insensitive; blank lines are skipped everywhere.
- Names are decoded as UTF-8, or latin-1 when that fails (exporters write the ANSI code page). A
  byte order mark says the encoding: UTF-8's is skipped, UTF-16/32 text is converted to UTF-8 first.
- Vertex positions and bone translations beyond ±`_common.MAX_COORDINATE` (1e150) are refused with
  their line: later squares and sums of them would overflow.
- Frames are numbered from the smallest ``time`` value. A bone missing from a frame keeps its value
  from the previous frame; a skipped frame number holds the whole previous frame; a bone missing from
  the first frame gets zeros (the identity local transform) and a warning. A bone given twice in one
  frame: the later line wins.
- Skin links: a count of 0, or no list (GoldSrc form), is the parent bone with weight 1; a list
  overrides the parent column. A bone listed twice is merged; weights are kept as read (no limit of 3,
  no 0.05 cut) and rescaled to sum to 1 (a sum of 0 is shared equally); each vertex's links are ordered
  heaviest first (ties by bone index), so slot 0 is the dominant bone. K = the largest link count of
  the file after merging (1 for GoldSrc); unused slots have bone 0 and weight 0. A negative weight is
  an error.
- Corners are welded when position, normal, uv and links (bone indices and weights after merging) are
  all equal (-0.0 equals 0.0); the parent column counts only through the link it implies. Vertices keep
  the order in which the file first uses them. This key reproduces the corpus README's corner counts.
- Node ids need not be contiguous: bones are kept in the order of the ``nodes`` block and every
  reference (parent, skeleton line, vertex parent, link) is looked up by id.
- `Model.format` is "smd-source" when any vertex line has a link list, else "smd-goldsrc" (so also
  for animation files, which have no vertex lines).
"""

from __future__ import annotations

import logging
from os import PathLike
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from ..geometry import weld_rows
from ..model import Animation, Material, Mesh, Model, Skeleton
from . import _smdscan
from ._common import MAX_COORDINATE, first_huge, to_utf8, utf16_without_bom
from ._smdscan import (
    BLOCK_NAMES,
    E_BAD_NAME,
    E_BAD_VERSION,
    E_BINARY,
    E_EOF,
    E_FIELDS,
    E_INTEGER,
    E_LINK_COUNT,
    E_NEGATIVE_WEIGHT,
    E_NO_TIME,
    E_NO_VERSION,
    E_NUMBER,
    E_OK,
    E_SHORT_TRIANGLE,
    E_UNEXPECTED,
    Scan,
    decode,
)
from .smd_write import SOURCE_MAX_LINKS, write
from .textures import IMAGE_EXTENSIONS, find_file

__all__ = ["IMAGE_EXTENSIONS", "SOURCE_MAX_LINKS", "read", "read_animation", "write"]

log = logging.getLogger(__name__)

MAX_FRAMES = 1_000_000  # a `time` value beyond this span is a broken file, not a long animation
MAX_FRAME_VALUES = 50_000_000  # frames x bones: refuse to allocate gigabytes for one bad `time` line


def _scan_file(path: Path, data: bytes) -> Scan:
    """The scan of an SMD's bytes (see `_read_bytes`); raises the first error it found, with its line.
    The lines holding a number the kernel could only approximate are re-read exactly."""
    sc = _smdscan.scan(path, data)
    if sc.error != E_OK:
        _raise(sc)
    if len(sc.redo):
        _reread(sc)
    return sc


def _reread(sc: Scan) -> None:
    """Re-read the lines with numbers of over 18 digits (or large exponents) with numpy's correctly
    rounded parser, so that every value is the double Python's float() gives. A Python join per such
    line: rare."""
    redo = sc.redo
    kind, row = redo[:, 0], redo[:, 1]
    text = b"\n".join(sc.data[s:e] for s, e in redo[:, 2:].tolist())
    flat = np.fromstring(text, sep=" ")
    vertex = kind == _smdscan.REDO_VERTEX
    nlinks = np.maximum(sc.v_nlinks, 0)
    tokens = np.full(len(kind), 7)  # a skeleton line: bone x y z rx ry rz
    vrow = row[vertex]  # indexed only where there are vertices: an animation SMD has none
    tokens[vertex] = np.where(sc.v_nlinks[vrow] >= 0, 10 + 2 * nlinks[vrow], 9)
    if len(flat) != tokens.sum():  # numpy refused a number the kernel accepted
        raise MeshFormatError("unreadable number", sc.path, None)
    first = np.cumsum(tokens) - tokens
    v_rows, v_first = row[vertex], first[vertex]
    sc.v_val[v_rows] = flat[v_first[:, None] + np.arange(1, 9)]
    link_start = np.cumsum(nlinks) - nlinks
    counts = nlinks[v_rows]
    owner = np.repeat(np.arange(len(v_rows)), counts)
    j = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
    sc.l_weight[link_start[v_rows][owner] + j] = flat[v_first[owner] + 11 + 2 * j]
    s_rows, s_first = row[~vertex], first[~vertex]
    sc.sk_t[s_rows] = flat[s_first[:, None] + np.arange(1, 4)]
    sc.sk_r[s_rows] = flat[s_first[:, None] + np.arange(4, 7)]


def _raise(sc: Scan) -> None:
    path, data, code, line, arg, arg2 = sc.path, sc.data, sc.error, sc.line, sc.arg, sc.arg2

    def token() -> str:
        text = decode(data[arg:arg2])
        return text if len(text) <= 40 else text[:37] + "..."

    if code == E_BINARY:
        encoding = utf16_without_bom(data)
        msg = (
            f"{encoding} text without a byte order mark, which cannot be told from binary data; "
            "save it as UTF-8 (or as UTF-16 with a byte order mark)"
            if encoding is not None
            else "binary data (a control byte), not a text SMD"
        )
    elif code == E_NO_VERSION:
        msg = "not an SMD: expected 'version 1' as the first line"
    elif code == E_BAD_VERSION:
        msg = f"unsupported SMD version {token()!r} (only version 1 exists)"
    elif code == E_UNEXPECTED:
        msg = (
            f"unexpected {token()!r} outside a block (expected nodes, skeleton, triangles or vertexanimation)"
        )
    elif code == E_FIELDS:
        msg = f"line has {arg} fields, expected {arg2}"
    elif code == E_NUMBER:
        t = token()
        kind = (
            "not a finite number"
            if t.lower().lstrip("+-").startswith(("nan", "inf", "1.#"))
            else "bad number"
        )
        msg = f"{kind}: {t!r}"
    elif code == E_INTEGER:
        msg = f"expected an integer, got {token()!r}"
    elif code == E_EOF:
        if data.endswith(b"\n"):
            line -= 1  # the empty "line" after the final newline is not one the user can see
        msg = f"file ends inside the '{BLOCK_NAMES.get(arg, '?')}' block begun at line {arg2} (missing 'end')"
    elif code == E_SHORT_TRIANGLE:
        msg = f"triangle with {arg} vertex line(s) before 'end', expected 3"
    elif code == E_LINK_COUNT:
        msg = f"link count {arg} disagrees with the {arg2} number(s) after it (expected bone/weight pairs)"
    elif code == E_NO_TIME:
        msg = "skeleton bone line before any 'time' line"
    elif code == E_BAD_NAME:
        msg = "node name has no closing quote"
    elif code == E_NEGATIVE_WEIGHT:
        msg = f"negative link weight {token()!r}"
    else:  # pragma: no cover - the kernel only returns the codes above
        msg = f"unreadable SMD (error {code})"
    raise MeshFormatError(msg, path, line)


def _read_bytes(path: Path) -> bytes:
    """The file's bytes as the scanner reads them: a UTF-8 byte order mark blanked (the offsets of
    names stay those of the file), UTF-16/32 text with a mark converted to UTF-8."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MeshFormatError(f"cannot read: {exc.strerror or exc}", path) from None
    data, encoding = to_utf8(data)
    if encoding == "utf-8":
        data = b"   " + data[3:]
    return data


def _check_coordinates(sc: Scan, with_vertices: bool) -> None:
    """Refuse vertex positions and bone translations beyond ±MAX_COORDINATE (see `_common`), naming
    the first line that holds one."""
    checks = [(sc.sk_t, sc.sk_line, "bone translation")]
    if with_vertices:
        checks.insert(0, (sc.v_val[:, :3], sc.v_line, "vertex coordinate"))
    for values, lines, what in checks:
        row = first_huge(values)
        if row >= 0:
            value = values[row][np.argmax(np.abs(values[row]))]
            raise MeshFormatError(
                f"{what} {value:g} is too large: this reader takes coordinates up to "
                f"±{MAX_COORDINATE:g} (their squares and sums must stay finite)",
                sc.path,
                int(lines[row]),
            )


def _bone_lookup(sc: Scan) -> tuple[np.ndarray, np.ndarray]:
    """Sorted node ids and, for each, its bone index (order of the nodes block)."""
    order = np.argsort(sc.node_id, kind="stable")
    sorted_ids = sc.node_id[order]
    dup = np.flatnonzero(sorted_ids[1:] == sorted_ids[:-1])
    if len(dup):
        later = max(order[dup[0]], order[dup[0] + 1])
        raise MeshFormatError(
            f"duplicate node id {int(sorted_ids[dup[0]])}", sc.path, int(sc.node_line[later])
        )
    return sorted_ids, order


def _map_ids(sc: Scan, lookup, ids: np.ndarray, lines: np.ndarray, what: str, allow_root: bool = False):
    """Bone indices of node ids; an id not in the nodes block is an error at its line."""
    sorted_ids, order = lookup
    b = len(sorted_ids)
    if b and sorted_ids[0] == 0 and sorted_ids[-1] == b - 1 and (order[:-1] < order[1:]).all():
        out = ids  # ids 0..B-1 in order, as exporters write them: the id is the index
        bad = (ids >= b) | (ids < (-1 if allow_root else 0))
    else:
        pos = np.minimum(np.searchsorted(sorted_ids, ids), max(b - 1, 0))
        found = sorted_ids[pos] == ids if b else np.zeros(len(ids), bool)
        out = np.where(found, order[pos] if b else 0, -1)
        bad = ~found & (ids != -1) if allow_root else ~found  # (~ on a Python bool is deprecated)
    if bad.any():
        i = int(np.argmax(bad))
        raise MeshFormatError(
            f"{what} {int(ids[i])} is not in the nodes block ({b} bones)", sc.path, int(lines[i])
        )
    return out


def _bones(sc: Scan) -> tuple[list[str], np.ndarray, tuple[np.ndarray, np.ndarray]]:
    lookup = _bone_lookup(sc)
    parents = _map_ids(sc, lookup, sc.node_parent, sc.node_line, "parent", allow_root=True)
    self_parent = parents == np.arange(len(parents))
    if self_parent.any():
        i = int(np.argmax(self_parent))
        raise MeshFormatError("node is its own parent", sc.path, int(sc.node_line[i]))
    names = [sc.text(int(s), int(e)) for s, e in sc.node_name]  # per bone: tens of them
    skeleton = Skeleton(names, parents, np.zeros((len(names), 3)), np.zeros((len(names), 3)))
    try:
        skeleton.topological_order()
    except ValueError:
        raise MeshFormatError("the nodes' parents form a cycle", sc.path, int(sc.node_line[0])) from None
    return names, parents.astype(np.int32), lookup


def _frames(sc: Scan, lookup, bone_count: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(F, B, 3) translations and rotations, filled as the module docstring says; None without frames."""
    if len(sc.time_val) == 0:
        return None
    bones = _map_ids(sc, lookup, sc.sk_bone, sc.sk_line, "bone")
    t0 = int(sc.time_val.min())
    span = int(sc.time_val.max()) - t0 + 1
    if span > MAX_FRAMES or span * max(bone_count, 1) > MAX_FRAME_VALUES:
        line = int(sc.time_line[np.argmax(sc.time_val)])
        raise MeshFormatError(
            f"'time' values span {span} frames, more than this reader accepts", sc.path, line
        )
    frame = sc.sk_time - t0
    if len(frame) == span * bone_count and np.array_equal(frame * bone_count + bones, np.arange(len(frame))):
        # Every bone of every frame, in order (what exporters write): the kernel's rows as they are.
        return sc.sk_t.reshape(span, bone_count, 3), sc.sk_r.reshape(span, bone_count, 3)
    known = np.zeros((span, bone_count), dtype=bool)
    known[frame, bones] = True
    source = np.where(known, np.arange(span)[:, None], -1)
    np.maximum.accumulate(source, axis=0, out=source)
    never = source[0] < 0
    if never.any():
        log.warning(
            "%s: %d bone(s) missing from the first frame (e.g. id %d); they get zeros",
            sc.path,
            int(never.sum()),
            int(sc.node_id[int(np.argmax(never))]),
        )
    out = []
    for rows in (sc.sk_t, sc.sk_r):
        values = np.zeros((span, bone_count, 3))
        values[frame, bones] = rows  # a bone listed twice in one frame: the later line wins
        filled = values[np.maximum(source, 0), np.arange(bone_count)[None, :]]
        filled[source < 0] = 0.0
        out.append(filled)
    return out[0], out[1]


def _links(sc: Scan, lookup) -> tuple[np.ndarray, np.ndarray]:
    """(V, K) bone indices and weights per corner: merged, rescaled, heaviest first."""
    nv = len(sc.v_parent)
    parent = _map_ids(sc, lookup, sc.v_parent, sc.v_line, "vertex parent bone")
    nlinks = np.maximum(sc.v_nlinks, 0)
    owner_links = np.repeat(np.arange(nv), nlinks)
    bone = _map_ids(sc, lookup, sc.l_bone, sc.v_line[owner_links], "link bone")
    if nlinks.max(initial=0) <= 1:  # one bone per vertex (GoldSrc, most Source files): weight 1
        single = parent.copy()
        single[nlinks == 1] = bone
        return single[:, None].astype(np.int32), np.ones((nv, 1))
    implicit = np.flatnonzero(nlinks == 0)  # GoldSrc form or a count of 0: the parent bone, weight 1
    owner = np.concatenate([owner_links, implicit])
    bone = np.concatenate([bone, parent[implicit]])
    weight = np.concatenate([sc.l_weight, np.ones(len(implicit))])

    order = np.lexsort((bone, owner))
    owner, bone, weight = owner[order], bone[order], weight[order]
    first = np.ones(len(owner), dtype=bool)
    first[1:] = (owner[1:] != owner[:-1]) | (bone[1:] != bone[:-1])
    starts = np.flatnonzero(first)
    weight = np.add.reduceat(weight, starts) if len(starts) else weight
    owner, bone = owner[starts], bone[starts]

    count = np.bincount(owner, minlength=nv)
    total = np.bincount(owner, weights=weight, minlength=nv)
    weight = np.where(total[owner] > 0, weight / np.where(total > 0, total, 1.0)[owner], 1.0 / count[owner])
    order = np.lexsort((bone, -weight, owner))
    owner, bone, weight = owner[order], bone[order], weight[order]
    k = int(count.max())
    row_start = np.concatenate([[0], np.cumsum(count)[:-1]])
    slot = np.arange(len(owner)) - row_start[owner]
    ids = np.zeros((nv, k), np.int32)
    ws = np.zeros((nv, k))
    ids[owner, slot] = bone
    ws[owner, slot] = weight
    return ids, ws


def _weld(
    positions: np.ndarray, normals: np.ndarray, uvs: np.ndarray, ids: np.ndarray, ws: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(first corner of each vertex, vertex of each corner), vertices in order of first use."""
    vertex_of, first = weld_rows(
        np.concatenate([positions, normals, uvs, ids.astype(np.float64), ws], axis=1)
    )
    return first, vertex_of


def _animation(path: Path, names: list[str], parents: np.ndarray, frames: tuple[np.ndarray, np.ndarray]):
    return Animation(path.stem, list(names), parents, frames[0], frames[1], source=path)


def read(path: str | PathLike[str]) -> Model:
    """Read a reference SMD (a model) or an animation SMD (an empty mesh, the skeleton, one animation)."""
    path = Path(path)
    sc = _scan_file(path, _read_bytes(path))
    _check_coordinates(sc, with_vertices=True)
    if sc.vertexanimation_line:
        log.warning(
            "%s:%d: 'vertexanimation' block skipped (flex animation is not supported)",
            path,
            sc.vertexanimation_line,
        )
    names, parents, lookup = _bones(sc)
    if not len(names) and len(sc.tri_mat) == 0:
        raise MeshFormatError(
            "no bones (a 'nodes' block) and no triangles: not an SMD model or animation", path
        )
    frames = _frames(sc, lookup, len(names))
    if frames is None:
        if len(names):
            log.warning("%s: no skeleton frames; the reference pose is all zeros", path)
        skeleton = Skeleton(names, parents, np.zeros((len(names), 3)), np.zeros((len(names), 3)))
    else:
        skeleton = Skeleton(names, parents, frames[0][0].copy(), frames[1][0].copy())
    is_source = bool((sc.v_nlinks >= 0).any())
    fmt = "smd-source" if is_source else "smd-goldsrc"
    if len(sc.tri_mat) == 0:
        animations = [] if frames is None else [_animation(path, names, parents, frames)]
        return Model(Mesh.empty(), [], skeleton, animations, path, fmt, "z")

    ids, ws = _links(sc, lookup)
    val = sc.v_val
    first, corner_vertex = _weld(val[:, 0:3], val[:, 3:6], val[:, 6:8], ids, ws)
    materials = []
    for s, e in sc.mat_span:  # per material: a handful
        name = sc.text(int(s), int(e))
        texture = find_file(name, [path.parent], IMAGE_EXTENSIONS)
        materials.append(Material(name, texture=texture, texture_name=name))
    mesh = Mesh(
        positions=val[first, 0:3],
        normals=val[first, 3:6],
        uvs=val[first, 6:8],
        triangles=corner_vertex.reshape(-1, 3),
        material_ids=sc.tri_mat,
        bone_ids=ids[first],
        bone_weights=ws[first],
    )
    return Model(mesh, materials, skeleton, [], path, fmt, "z")


def read_animation(path: str | PathLike[str]) -> Animation:
    """The skeleton frames of any SMD as an Animation named after the file (a reference gives 1 frame)."""
    path = Path(path)
    sc = _scan_file(path, _read_bytes(path))
    _check_coordinates(sc, with_vertices=False)
    names, parents, lookup = _bones(sc)
    frames = _frames(sc, lookup, len(names))
    if frames is None:
        raise MeshFormatError("no skeleton frames ('skeleton' block with 'time' lines)", path)
    return _animation(path, names, parents, frames)
