"""The numba kernel that reads the text of an SMD file: one pass over its lines, as a state machine.

`scan(path, data)` allocates the outputs, then `_scan` walks the lines (finding their ends itself): the
state says what the next non-blank line may be. The vertex and skeleton bone lines (nearly all lines)
are parsed in the driver's loop itself; every other kind of line has a step of its own (
`_time_line`, `_node_line`, `_material_line`, `_block_start`, `_version_line`). Everything is parsed
in place into flat arrays allocated up front. The result is a `Scan`: those arrays trimmed to what
was found, or the first error as a code, a line and two arguments (`smd._raise` words them).

Numbers are parsed by `_numbers.float_token`; the lines holding one it could only approximate are
listed in `Scan.redo` for the caller to re-read exactly (`smd._reread`).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._jit import jit
from ._numbers import (
    EXACT,
    EXACT_INTEGER,
    INEXACT,
    INT_POW10,
    POW10,
    first_control,
    float_token,
    int_token,
    load8,
    parse_int,
    swar_decimal,
)

# Scanner states: what the next non-blank line may be.
BEFORE_VERSION = 0  # nothing read yet: it must be `version 1`
TOP = 1  # between blocks: `nodes`, `skeleton`, `triangles` or `vertexanimation`
NODES = 2  # in `nodes`: `id "name" parent`, or `end`
SKELETON = 3  # in `skeleton`: `time N`, `id tx ty tz rx ry rz`, or `end`
MATERIAL = 4  # in `triangles`, between triangles: a material line (a triangle begins), or `end`
VERTEX = 5  # in `triangles`, inside a triangle: one of its three vertex lines
VERTEXANIMATION = 6  # in `vertexanimation`: every line skipped up to `end`

# Error codes; smd._raise turns them into messages.
E_OK = 0
E_BINARY = 1
E_NO_VERSION = 2
E_BAD_VERSION = 3  # arg, arg2: byte span of the version
E_UNEXPECTED = 4  # arg, arg2: byte span of the word
E_FIELDS = 5  # arg: fields found, arg2: fields expected
E_NUMBER = 6  # arg, arg2: byte span of the bad token
E_INTEGER = 7  # arg, arg2: byte span of the bad token
E_EOF = 8  # arg: the state of the block (MATERIAL for triangles), arg2: line where the block began
E_SHORT_TRIANGLE = 9  # arg: vertex lines read
E_LINK_COUNT = 10  # arg: link count, arg2: numbers after it
E_NO_TIME = 11
E_BAD_NAME = 12
E_NEGATIVE_WEIGHT = 13  # arg, arg2: byte span of the weight
E_ROOM = 14  # the link arrays were too small (never seen by `smd`: `scan` scans again with room)

BLOCK_NAMES = {
    NODES: "nodes",
    SKELETON: "skeleton",
    MATERIAL: "triangles",
    VERTEXANIMATION: "vertexanimation",
}

# Kinds of line in `Scan.redo`
REDO_VERTEX = 0
REDO_BONE = 1

# Keywords as byte arrays for the kernel (numba treats global arrays as constants).
_KW_VERSION = np.frombuffer(b"version", dtype=np.uint8)
_KW_NODES = np.frombuffer(b"nodes", dtype=np.uint8)
_KW_SKELETON = np.frombuffer(b"skeleton", dtype=np.uint8)
_KW_TRIANGLES = np.frombuffer(b"triangles", dtype=np.uint8)
_KW_VERTEXANIMATION = np.frombuffer(b"vertexanimation", dtype=np.uint8)
_KW_END = np.frombuffer(b"end", dtype=np.uint8)
_KW_TIME = np.frombuffer(b"time", dtype=np.uint8)


class Scan(NamedTuple):
    """What `scan` found in one file. Lines are 1-based; ids are as written; spans are byte offsets
    into `data`. Where `error` is not E_OK, only `path`, `data` and the error fields mean anything."""

    path: Path
    data: bytes
    error: int  # E_OK or the first error's code
    line: int  # the line the scan stopped at: the error's line
    arg: int  # the error's details: see the codes
    arg2: int
    vertexanimation_line: int  # the first `vertexanimation` line, 0 for none
    has_skeleton: bool  # a `skeleton` block was read (maybe with no `time` in it)
    # per node
    node_id: np.ndarray
    node_parent: np.ndarray
    node_name: np.ndarray  # (N, 2) span
    node_line: np.ndarray
    # per skeleton bone line
    sk_time: np.ndarray  # the `time` above it
    sk_bone: np.ndarray
    sk_t: np.ndarray  # (S, 3) translation
    sk_r: np.ndarray  # (S, 3) rotation
    sk_line: np.ndarray
    # per `time` line
    time_val: np.ndarray
    time_line: np.ndarray
    # per distinct material, in order of first use
    mat_span: np.ndarray  # (M, 2)
    # per triangle
    tri_mat: np.ndarray
    tri_line: np.ndarray
    # per vertex line
    v_parent: np.ndarray
    v_val: np.ndarray  # (V, 8): x y z nx ny nz u v
    v_nlinks: np.ndarray  # -1: no link list
    v_line: np.ndarray
    # the links of all vertex lines, in order
    l_bone: np.ndarray
    l_weight: np.ndarray
    # lines holding a number only approximated: kind (REDO_*), row in its arrays, content span
    redo: np.ndarray  # (R, 4)

    def text(self, s: int, e: int) -> str:
        return decode(self.data[s:e])


def decode(raw: bytes) -> str:
    # Names in real files are often in the exporter's ANSI code page; latin-1 decodes any byte.
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def scan(path: Path, data: bytes) -> Scan:
    """Scan the bytes of an SMD (see `smd._read_bytes`)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    n = len(buf)
    # Output rows, allocated here (the kernel runs without reference counting, so allocates nothing):
    # one per line, and links for 4 per line. A file with more (the kernel says E_ROOM) is scanned
    # again with room for the most links its bytes can hold (4 bytes each). Rows for every line cost
    # a count of them, but the arrays sized by the file's bytes instead (a vertex line holds at least 18)
    # made the goblin reference's scan 20% slower (4.9 against 4.1 ms, thread CPU time, median of 60
    # alternating in one process, 2-core machine): fresh pages to fault in.
    lines = int(np.count_nonzero(buf == 10)) + 1
    comments = b"/" in data or b"#" in data
    out = _scan_into(buf, comments, _rows(lines, 4 * lines + 16))
    if out[0][0] == E_ROOM:
        out = _scan_into(buf, comments, _rows(lines, n // 4 + 2))
    status, nodes, skeleton, times, mat_span, triangles, vertices, links, redo = out
    nn, ns, nt, nm, ntri, nv, nl, nr = (int(c) for c in status[7:15])
    return Scan(
        path,
        data,
        *(int(x) for x in status[:4]),
        int(status[5]),
        bool(status[6]),
        *(a[:nn] for a in nodes),
        *(a[:ns] for a in skeleton),
        *(a[:nt] for a in times),
        mat_span[:nm],
        *(a[:ntri] for a in triangles),
        *(a[:nv] for a in vertices),
        *(a[:nl] for a in links),
        redo[:nr],
    )


def _rows(lines: int, link: int) -> tuple:
    """Empty output arrays of the kernel: `lines` rows for each kind of line, `link` for links."""
    i8, f8 = np.int64, np.float64
    return (
        (np.empty(lines, i8), np.empty(lines, i8), np.empty((lines, 2), i8), np.empty(lines, i8)),
        (
            np.empty(lines, i8),
            np.empty(lines, i8),
            np.empty((lines, 3), f8),
            np.empty((lines, 3), f8),
            np.empty(lines, i8),
        ),
        (np.empty(lines, i8), np.empty(lines, i8)),
        np.empty((lines, 2), i8),
        (np.empty(lines, i8), np.empty(lines, i8)),
        (np.empty(lines, i8), np.empty((lines, 8), f8), np.empty(lines, i8), np.empty(lines, i8)),
        (np.empty(link, i8), np.empty(link, f8)),
        np.empty((lines, 4), i8),
    )


def _scan_into(buf: np.ndarray, comments: bool, rows: tuple) -> tuple:
    status = np.zeros(15, np.int64)
    _scan(buf, comments, status, *rows)
    return (status, *rows)


# ----------------------------------------------------------------------------------------------------
# The lexer. Only the tiny helpers of the hot loop are inlined at numba's level ("always"); calls
# between separately compiled kernels stay calls (LLVM does not inline them).


# Kernels without reference counting (see `_scan`).
_local = jit(_nrt=False)
_inline = jit(inline="always")


@_inline
def _is_space(c):
    # Space, tab, CR, VT, FF: inside a line every byte below 33 is one of them, because a line
    # holding any other control byte is refused before it is parsed (see `_scan`).
    return c <= 32


@_local
def _content_end(buf, s, e):
    """End of a line's content with any comment cut off."""
    in_quote = False
    i = s
    while i < e:
        c = buf[i]
        if c == 34:
            in_quote = not in_quote
        elif not in_quote:
            if c == 47 and i + 1 < e and buf[i + 1] == 47:
                return i
            if c == 35 and (i == s or _is_space(buf[i - 1])):
                return i
        i += 1
    return e


@_inline
def _skip_space(buf, i, e):
    while i < e and _is_space(buf[i]):
        i += 1
    return i


@_inline
def _token_end(buf, i, e):
    while i < e and not _is_space(buf[i]):
        i += 1
    return i


@_local
def _word_is(buf, s, e, kw):
    """Token [s, e) equals keyword kw, case-insensitively."""
    if e - s != kw.shape[0]:
        return False
    for j in range(e - s):
        c = buf[s + j]
        if 65 <= c <= 90:
            c += 32
        if c != kw[j]:
            return False
    return True


@_local
def _slow_number(buf, i, e):
    """(value, token end, status) of a number `swar_decimal` did not take: `float_token`'s, where a
    value that overflowed is MALFORMED, as an SMD may hold no infinity. A call: rare."""
    v, te, status = float_token(buf, i, e)
    if status == INEXACT and not np.isfinite(v):
        status = -1
    return v, te, status


@_local
def _slow_integer(buf, i, e):
    """`int_token`'s (value, token end, ok) of an integer `swar_decimal` did not take."""
    return int_token(buf, i, e)


@_local
def _mark_redo(redo, nr, kind, row, s, ce):
    """List the line [s, ce) (row `row` of its kind) for an exact re-read, once; the new count."""
    if nr > 0 and redo[nr - 1, 2] == s:
        return nr
    redo[nr, 0] = kind
    redo[nr, 1] = row
    redo[nr, 2] = s
    redo[nr, 3] = ce
    return nr + 1


# ----------------------------------------------------------------------------------------------------
# One step per kind of line: each parses the line [s, ce) (content without comment or blanks around)
# and returns an error code (with its two arguments) first, where it can fail.

# Steps are separate kernels (calls), no longer inlined: the driver runs without reference counting,
# which is what inlining had saved (numba took and dropped a reference to every array passed, once per
# line), and each inlined copy is typed anew on the first compile. First compile of the scanner with
# the vertex and bone lines read in one loop and only the tiny helpers inlined: 15.0-15.7 s process CPU,
# against 21-22 s before (empty NUMBA_CACHE_DIR, this 2-core machine, loaded by other jobs).
_step = _local


@_step
def _time_line(buf, nxt, ce):
    """The number after ``time`` (at nxt): (code, arg, arg2, value)."""
    tv, te, ok = int_token(buf, nxt, ce) if nxt < ce else (0, ce, False)
    if not ok or _skip_space(buf, te, ce) != ce:
        return E_INTEGER, nxt, ce, 0
    return E_OK, 0, 0, tv


@_step
def _node_line(buf, s, t0e, nxt, ce, line, nn, nodes):
    """``id "name" parent`` (or an unquoted name): row nn of `nodes`. (code, arg, arg2)."""
    node_id, node_parent, node_name, node_line = nodes
    bid, ok = parse_int(buf, s, t0e)
    if not ok:
        return E_INTEGER, s, t0e
    i = nxt
    if i < ce and buf[i] == 34:
        q = i + 1
        while q < ce and buf[q] != 34:
            q += 1
        if q == ce:
            return E_BAD_NAME, 0, 0
        name_s = i + 1
        name_e = q
        i = _skip_space(buf, q + 1, ce)
    else:
        name_s = i
        name_e = _token_end(buf, i, ce)
        i = _skip_space(buf, name_e, ce)
    if name_s == ce:
        return E_FIELDS, 1, 3
    te = _token_end(buf, i, ce)
    if i == ce:
        return E_FIELDS, 2, 3
    parent, ok = parse_int(buf, i, te)
    if not ok:
        return E_INTEGER, i, te
    extra = 0
    i = _skip_space(buf, te, ce)
    while i < ce:
        extra += 1
        i = _skip_space(buf, _token_end(buf, i, ce), ce)
    if extra:
        return E_FIELDS, 3 + extra, 3
    node_id[nn] = bid
    node_parent[nn] = parent
    node_name[nn, 0] = name_s
    node_name[nn, 1] = name_e
    node_line[nn] = line
    return E_OK, 0, 0


@_step
def _same_bytes(buf, a, b, n):
    """buf[a:a + n] == buf[b:b + n], without the slices' allocations."""
    for j in range(n):  # noqa: SIM110 - numba compiles no all() of a generator
        if buf[a + j] != buf[b + j]:
            return False
    return True


@_step
def _material_line(buf, s, ce, nm, last, mat_span):
    """A material line: the whole trimmed content, spaces included. Its material's index (the last
    one used, an earlier one of the same bytes, or a new one, row nm of `mat_span`)."""
    me = ce
    while _is_space(buf[me - 1]):
        me -= 1
    n = me - s
    if last >= 0 and mat_span[last, 1] - mat_span[last, 0] == n and _same_bytes(buf, mat_span[last, 0], s, n):
        return last
    for q in range(nm):
        if mat_span[q, 1] - mat_span[q, 0] == n and _same_bytes(buf, mat_span[q, 0], s, n):
            return q
    mat_span[nm, 0] = s
    mat_span[nm, 1] = me
    return nm


@_step
def _block_start(buf, s, t0e, single):
    """The state a block's first line (a word alone on its line) enters; -1 for any other line."""
    if single and _word_is(buf, s, t0e, _KW_NODES):
        return NODES
    if single and _word_is(buf, s, t0e, _KW_SKELETON):
        return SKELETON
    if single and _word_is(buf, s, t0e, _KW_TRIANGLES):
        return MATERIAL
    if single and _word_is(buf, s, t0e, _KW_VERTEXANIMATION):
        return VERTEXANIMATION
    return -1


@_step
def _version_line(buf, s, t0e, nxt, ce):
    """``version 1``: (code, arg, arg2, version)."""
    if not _word_is(buf, s, t0e, _KW_VERSION):
        return E_NO_VERSION, 0, 0, 0
    t1e = _token_end(buf, nxt, ce)
    v, ok = parse_int(buf, nxt, t1e)
    if not ok or _skip_space(buf, t1e, ce) != ce:
        return E_BAD_VERSION, nxt, ce, 0
    if v != 1:
        return E_BAD_VERSION, nxt, ce, v
    return E_OK, 0, 0, v


# ----------------------------------------------------------------------------------------------------
# The driver


@jit(_nrt=False)
def _scan(buf, comments, status, nodes, skeleton, times, mat_span, triangles, vertices, links, redo):
    """Parse a whole SMD held in `buf` (uint8) into the flat arrays given (see `Scan` and `_rows`);
    `comments`: whether a comment ('/' or '#') may occur. `status` receives the error's code, line and
    arguments, the version, the first vertexanimation line, whether a skeleton block was read, and
    the rows filled of each output (see `scan`); the code is E_ROOM when an output was too small.

    Compiled without reference counting: numba takes and drops a reference to every array passed to
    an inlined step, atomically, once per line. The outputs are therefore allocated by the caller, at
    sizes the kernel checks before each row.
    """
    n = buf.shape[0]
    node_id = nodes[0]
    v_parent, v_val, v_nlinks, v_line = vertices
    l_bone, l_weight = links
    sk_time, sk_bone, sk_t, sk_r, sk_line = skeleton
    time_val, time_line = times
    tri_mat, tri_line = triangles
    cap_node, cap_bone, cap_time = node_id.shape[0], sk_time.shape[0], time_val.shape[0]
    cap_tri, cap_vertex, cap_redo = tri_mat.shape[0], v_parent.shape[0], redo.shape[0]
    cap_link = l_bone.shape[0]
    # rows filled (nodes, bone lines, times, ...; see `Scan`); int64 rather than literal 0 (see `_jit`)
    nn = ns = nt = nm = ntri = nv = nl = nr = np.int64(0)
    cur_time = 0
    have_time = False
    state = BEFORE_VERSION
    corner = 0  # vertex lines read of the current triangle
    block_line = 0
    last_mat = np.int64(-1)
    code = E_OK
    arg = arg2 = 0
    line = 0
    nxt_line = np.int64(0)  # where the next line starts; n + 1 after the last one
    while nxt_line <= n and code == E_OK:
        pos = nxt_line
        # The line's end, refusing the control bytes no text file holds (all but tab, LF, VT, FF, CR),
        # 8 bytes at a time up to the next control byte. Byte by byte, the goblin's 1.7 MB animation
        # scanned in 10.1-12.7 ms, now 6.0-6.9 ms (compiled kernels, mean of 200 scans, three
        # alternations, 2026-12-18; the byte loop alone, JIT-compiled: 2.6 ms)
        e = pos
        binary = False
        while e < n:
            if e + 8 <= n:
                k = first_control(load8(buf, e))
                if k == 8:
                    e += 8
                    continue
                e += k
            c = buf[e]
            if c < 32:
                if c == 10:
                    break
                binary |= c < 9 or c > 13
            e += 1
        nxt_line = e + 1
        line += 1
        if binary:
            code = E_BINARY
            break
        ce = _content_end(buf, pos, e) if comments else e
        s = _skip_space(buf, pos, ce)
        if s == ce:
            continue
        # Vertex and skeleton lines (nearly every line) start with a number: parse them straight away.
        c0 = buf[s]
        numeric = 48 <= c0 <= 57 or c0 == 45 or c0 == 43
        if (state == VERTEX or state == SKELETON) and numeric:  # noqa: SIM109 - two compares in numba
            # A vertex line: parent x y z nx ny nz u v [count bone weight ...]; or a skeleton bone
            # line: id tx ty tz rx ry rz. Token t of either is read in one loop with one inlined copy
            # of the number parser (each inlined copy costs seconds of first compile).
            vertex = state == VERTEX
            if not vertex and not have_time:
                code = E_NO_TIME
                break
            if (nv == cap_vertex if vertex else ns == cap_bone) or nr == cap_redo:
                code = E_ROOM
                break
            kind = REDO_VERTEX if vertex else REDO_BONE
            row = nv if vertex else ns
            first = 0  # the parent or bone id
            count = 0  # the link count
            t = 0
            i = s
            while i < ce:
                if not vertex and t >= 7:  # more than 7 fields: counted for the error, not read
                    te = _token_end(buf, i, ce)
                else:
                    negative, whole, part, fraction, te, ok = swar_decimal(buf, i, ce)
                    if t == 0 or (vertex and (t == 9 or (t >= 10 and t % 2 == 0))):  # id, count, link bone
                        if ok and fraction < 0:
                            iv = -whole if negative else whole
                        else:
                            iv, te, ok = _slow_integer(buf, i, ce)
                            if not ok:
                                code, arg, arg2 = E_INTEGER, i, te
                                break
                        if t == 0:
                            first = iv
                        elif t == 9:
                            count = iv
                        elif (t - 10) // 2 < count:
                            if nl + (t - 10) // 2 >= cap_link:
                                code = E_ROOM
                                break
                            l_bone[nl + (t - 10) // 2] = iv
                    else:
                        parsed = EXACT
                        mantissa = whole * INT_POW10[max(fraction, 0)] + part
                        if ok and mantissa <= EXACT_INTEGER:
                            v = float(mantissa) / POW10[max(fraction, 0)]
                            v = -v if negative else v
                        else:
                            v, te, parsed = _slow_number(buf, i, ce)
                            if parsed != EXACT and parsed != INEXACT:
                                code, arg, arg2 = E_NUMBER, i, te
                                break
                        if not vertex:
                            if t <= 3:
                                sk_t[ns, t - 1] = v
                            else:
                                sk_r[ns, t - 4] = v
                        elif t <= 8:
                            v_val[nv, t - 1] = v
                        else:  # a link weight
                            if v < 0.0:
                                code, arg, arg2 = E_NEGATIVE_WEIGHT, i, te
                                break
                            if (t - 11) // 2 < count:
                                l_weight[nl + (t - 11) // 2] = v
                        if parsed == INEXACT:
                            nr = _mark_redo(redo, nr, kind, row, s, ce)
                t += 1
                i = _skip_space(buf, te, ce)
            if code != E_OK:
                break
            if not vertex:
                if t != 7:
                    code, arg, arg2 = E_FIELDS, t, 7
                    break
                sk_time[ns] = cur_time
                sk_bone[ns] = first
                sk_line[ns] = line
                ns += 1
                continue
            if t < 9:
                code, arg, arg2 = E_FIELDS, t, 9
                break
            if t > 9 and (count < 0 or t - 10 != 2 * count):
                code, arg, arg2 = E_LINK_COUNT, count, t - 10
                break
            v_parent[nv] = first
            v_line[nv] = line
            v_nlinks[nv] = count if t > 9 else -1
            if t > 9:
                nl += count
            nv += 1
            corner += 1
            if corner == 3:
                state = MATERIAL
            continue
        t0e = _token_end(buf, s, ce)
        nxt = _skip_space(buf, t0e, ce)
        single = nxt == ce  # the line is one word
        if state == BEFORE_VERSION:
            code, arg, arg2, version = _version_line(buf, s, t0e, nxt, ce)
            status[4] = version
            state = TOP
        elif state == TOP:
            block_line = line
            state = _block_start(buf, s, t0e, single)
            if state == SKELETON:
                status[6] = 1
                have_time = False
            elif state == VERTEXANIMATION and status[5] == 0:
                status[5] = line
            elif state < 0:
                code = E_UNEXPECTED
                arg = s
                arg2 = t0e
        elif state == VERTEXANIMATION:
            if single and _word_is(buf, s, t0e, _KW_END):
                state = TOP
        elif state == MATERIAL:
            if single and _word_is(buf, s, t0e, _KW_END):
                state = TOP
                continue
            if ntri == cap_tri:
                code = E_ROOM
                break
            last_mat = _material_line(buf, s, ce, nm, last_mat, mat_span)
            if last_mat == nm:
                nm += 1
            tri_mat[ntri] = last_mat
            tri_line[ntri] = line
            ntri += 1
            corner = 0
            state = VERTEX
        elif state == VERTEX:  # a vertex line that does not start with a number
            code = E_SHORT_TRIANGLE if single and _word_is(buf, s, t0e, _KW_END) else E_INTEGER
            arg = corner if code == E_SHORT_TRIANGLE else s
            arg2 = 0 if code == E_SHORT_TRIANGLE else t0e
        elif state == NODES:
            if single and _word_is(buf, s, t0e, _KW_END):
                state = TOP
                continue
            if nn == cap_node:
                code = E_ROOM
                break
            code, arg, arg2 = _node_line(buf, s, t0e, nxt, ce, line, nn, nodes)
            nn += 1
        elif single and _word_is(buf, s, t0e, _KW_END):  # SKELETON, a line not starting with a number
            state = TOP
        elif _word_is(buf, s, t0e, _KW_TIME):
            if nt == cap_time:
                code = E_ROOM
                break
            code, arg, arg2, cur_time = _time_line(buf, nxt, ce)
            have_time = True
            time_val[nt] = cur_time
            time_line[nt] = line
            nt += 1
        else:
            code = E_NO_TIME if not have_time else E_INTEGER
            arg = s
            arg2 = t0e
    if code == E_OK:
        if state == BEFORE_VERSION:
            code = E_NO_VERSION
        elif state != TOP:
            code = E_EOF
            arg = MATERIAL if state == VERTEX else state
            arg2 = block_line
    status[0] = code
    status[1] = line
    status[2] = arg
    status[3] = arg2
    status[7] = nn
    status[8] = ns
    status[9] = nt
    status[10] = nm
    status[11] = ntri
    status[12] = nv
    status[13] = nl
    status[14] = nr
