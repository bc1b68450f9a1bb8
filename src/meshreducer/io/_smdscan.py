"""The numba kernel that reads the text of an SMD file: one pass over its lines, as a state machine.

`scan(path, data)` splits the bytes into lines (`line_starts`, numpy), then `_scan` walks them: the
state says what the next non-blank line may be. The vertex and skeleton bone lines (nearly all lines)
are parsed in the driver's loop itself; every other kind of line has a step of its own (`_link_list`,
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
from ._numbers import EXACT, INEXACT, float_token, int_token, parse_int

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
    starts, bad, comments = line_starts(data, buf)
    # A link is two numbers, and numbers are separated by blanks: half the blanks bound the links.
    link_cap = (np.count_nonzero(buf <= 32) - (len(starts) - 2)) // 2 + 1
    status, counts, nodes, skeleton, times, mat_span, triangles, vertices, links, redo = _scan(
        buf, starts, bad, comments, link_cap
    )
    nn, ns, nt, nm, ntri, nv, nl = (int(c) for c in counts)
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
        redo,
    )


def line_starts(data: bytes, buf: np.ndarray) -> tuple[np.ndarray, int, bool]:
    """Offsets where lines start (plus len + 1 as a sentinel), the offset of the first control byte
    that no text file holds (-1 when there is none), and whether a comment ('/' or '#') may occur.
    A few vectorised numpy passes: faster than one scalar loop doing it all."""
    newlines = np.flatnonzero(buf == 10)
    starts = np.empty(len(newlines) + 2, np.int64)
    starts[0] = 0
    starts[1:-1] = newlines + 1
    starts[-1] = len(buf) + 1
    bad = -1
    if ((buf - np.uint8(14)) < 18).any() or (buf < 9).any():  # bytes 14..31 (wrapping), or 0..8
        bad = int(np.flatnonzero((buf < 32) & ((buf - np.uint8(9)) > 4))[0])  # below 9 wraps around
    return starts, bad, b"/" in data or b"#" in data


# ----------------------------------------------------------------------------------------------------
# The lexer. The small helpers of the hot loop are inlined at numba's level ("always"): measured 10%
# faster on the 800-frame animation than leaving it to LLVM.


@jit(inline="always")
def _is_space(c):
    # Space, tab, CR, VT, FF: inside a line every byte below 33 is one of them, because a line
    # holding any other control byte is refused before it is parsed (see `line_starts`).
    return c <= 32


@jit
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


@jit(inline="always")
def _skip_space(buf, i, e):
    while i < e and _is_space(buf[i]):
        i += 1
    return i


@jit(inline="always")
def _token_end(buf, i, e):
    while i < e and not _is_space(buf[i]):
        i += 1
    return i


@jit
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


@jit(inline="always")
def _number(buf, i, e):
    """(value, token end, status) of a number: `float_token`'s, where a value that overflowed is
    MALFORMED, as an SMD may hold no infinity."""
    v, te, status = float_token(buf, i, e)
    if status == INEXACT and not np.isfinite(v):
        status = -1
    return v, te, status


@jit(inline="always")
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

# Steps are inlined at numba's level. Measured on this 2-core machine, alternating with the former
# single-function kernel (thread CPU time, medians): the vertex and bone lines written as steps too
# (inlined) made the goblin animation's scan 15-19% slower and its reference's 4-13%: numba takes and
# drops a reference count for every array an inlined function is passed (the kernel's IR had 55
# NRT_incref calls instead of 11), once per line. As separately compiled kernels they were slower still
# (+9% animation, +31% reference read) and compiled in 36 s instead of 24 s. So those two stay in the
# loop, and only the rarer kinds of line (and a vertex line's link list) are steps.
_step = jit(inline="always")


@_step
def _link_list(buf, i, ce, s, c, nv, nl, nr, l_bone, l_weight, redo):
    """The ``bone weight`` pairs after a link count c (from i) of the vertex line at s (row nv): into
    `l_bone`/`l_weight` from row nl. (code, arg, arg2, redo count)."""
    got = 0  # numbers after the count
    while i < ce:
        if got % 2 == 0:
            b, te, ok = int_token(buf, i, ce)
            if not ok:
                return E_INTEGER, i, te, nr
            if got // 2 < c:
                if nl + got // 2 >= l_bone.shape[0]:  # cannot happen: the capacity is an upper bound
                    return E_LINK_COUNT, c, got, nr
                l_bone[nl + got // 2] = b
        else:
            w, te, status = _number(buf, i, ce)
            if status != EXACT and status != INEXACT:
                return E_NUMBER, i, te, nr
            if w < 0.0:
                return E_NEGATIVE_WEIGHT, i, te, nr
            if got // 2 < c:
                l_weight[nl + got // 2] = w
            if status == INEXACT:
                nr = _mark_redo(redo, nr, REDO_VERTEX, nv, s, ce)
        got += 1
        i = _skip_space(buf, te, ce)
    if c < 0 or got != 2 * c:
        return E_LINK_COUNT, c, got, nr
    return E_OK, 0, 0, nr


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


@jit
def _scan(buf, starts, bad, comments, link_cap):
    """Parse a whole SMD held in `buf` (uint8) into flat arrays (see `Scan`); `starts`, `bad`,
    `comments`: see `line_starts`; `link_cap` bounds the number of links.

    Every output array is allocated up front at a size it cannot outgrow: an array reassigned inside
    the line loop (to grow it) makes LLVM reload it on every access and halves the speed.
    """
    lines = starts.shape[0] - 1
    nodes = (
        np.empty(lines, np.int64),
        np.empty(lines, np.int64),
        np.empty((lines, 2), np.int64),
        np.empty(lines, np.int64),
    )
    skeleton = (
        np.empty(lines, np.int64),
        np.empty(lines, np.int64),
        np.empty((lines, 3), np.float64),
        np.empty((lines, 3), np.float64),
        np.empty(lines, np.int64),
    )
    time_val = np.empty(lines, np.int64)
    time_line = np.empty(lines, np.int64)
    mat_span = np.empty((lines, 2), np.int64)
    tri_mat = np.empty(lines, np.int64)
    tri_line = np.empty(lines, np.int64)
    vertices = (
        np.empty(lines, np.int64),
        np.empty((lines, 8), np.float64),
        np.empty(lines, np.int64),
        np.empty(lines, np.int64),
    )
    links = (np.empty(link_cap, np.int64), np.empty(link_cap, np.float64))
    redo = np.empty((lines, 4), np.int64)  # rare: numbers of over 18 digits or with large exponents
    times = (time_val, time_line)
    triangles = (tri_mat, tri_line)
    v_parent, v_val, v_nlinks, v_line = vertices
    l_bone, l_weight = links
    sk_time, sk_bone, sk_t, sk_r, sk_line = skeleton
    # status: code, line, arg, arg2, version, first vertexanimation line, has_skeleton
    status = np.zeros(7, np.int64)
    nn = ns = nt = nm = ntri = nv = nl = nr = 0  # rows filled (nodes, bone lines, times, ...; see `Scan`)
    cur_time = 0
    have_time = False
    state = BEFORE_VERSION
    corner = 0  # vertex lines read of the current triangle
    block_line = 0
    last_mat = -1
    code = E_OK
    arg = arg2 = 0
    line = 0
    bad_line = lines + 1
    if bad >= 0:
        bad_line = np.searchsorted(starts, bad, side="right")
    while line < lines and code == E_OK:
        pos = starts[line]
        e = starts[line + 1] - 1
        line += 1
        if line == bad_line:
            code = E_BINARY
            break
        ce = _content_end(buf, pos, e) if comments else e
        s = _skip_space(buf, pos, ce)
        if s == ce:
            continue
        # Vertex and skeleton lines (nearly every line) start with a number: parse them straight away.
        c0 = buf[s]
        numeric = 48 <= c0 <= 57 or c0 == 45 or c0 == 43
        if state == VERTEX and numeric:
            # parent x y z nx ny nz u v [count bone weight ...]
            p, te, ok = int_token(buf, s, ce)
            if not ok:
                code, arg, arg2 = E_INTEGER, s, te
                break
            i = _skip_space(buf, te, ce)
            k = 0
            while k < 8 and i < ce:
                v, te, parsed = _number(buf, i, ce)
                if parsed != EXACT and parsed != INEXACT:
                    code, arg, arg2 = E_NUMBER, i, te
                    break
                if parsed == INEXACT:
                    nr = _mark_redo(redo, nr, REDO_VERTEX, nv, s, ce)
                v_val[nv, k] = v
                k += 1
                i = _skip_space(buf, te, ce)
            if code == E_OK and k < 8:
                code, arg, arg2 = E_FIELDS, k + 1, 9
            if code != E_OK:
                break
            v_parent[nv] = p
            v_line[nv] = line
            v_nlinks[nv] = -1
            if i < ce:  # a link list (Source)
                c, te, ok = int_token(buf, i, ce)
                if not ok:
                    code, arg, arg2 = E_INTEGER, i, te
                    break
                code, arg, arg2, nr = _link_list(
                    buf, _skip_space(buf, te, ce), ce, s, c, nv, nl, nr, l_bone, l_weight, redo
                )
                if code != E_OK:
                    break
                v_nlinks[nv] = c
                nl += c
            nv += 1
            corner += 1
            if corner == 3:
                state = MATERIAL
            continue
        if state == SKELETON and numeric:
            # id tx ty tz rx ry rz
            if not have_time:
                code = E_NO_TIME
                break
            bid, te, ok = int_token(buf, s, ce)
            if not ok:
                code, arg, arg2 = E_INTEGER, s, te
                break
            i = _skip_space(buf, te, ce)
            k = 0
            while i < ce:
                if k < 6:
                    v, te, parsed = _number(buf, i, ce)
                    if parsed != EXACT and parsed != INEXACT:
                        code, arg, arg2 = E_NUMBER, i, te
                        break
                    if k < 3:
                        sk_t[ns, k] = v
                    else:
                        sk_r[ns, k - 3] = v
                    if parsed == INEXACT:
                        nr = _mark_redo(redo, nr, REDO_BONE, ns, s, ce)
                else:
                    te = _token_end(buf, i, ce)
                k += 1
                i = _skip_space(buf, te, ce)
            if code == E_OK and k != 6:
                code, arg, arg2 = E_FIELDS, k + 1, 7
            if code != E_OK:
                break
            sk_time[ns] = cur_time
            sk_bone[ns] = bid
            sk_line[ns] = line
            ns += 1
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
            code, arg, arg2 = _node_line(buf, s, t0e, nxt, ce, line, nn, nodes)
            nn += 1
        elif single and _word_is(buf, s, t0e, _KW_END):  # SKELETON, a line not starting with a number
            state = TOP
        elif _word_is(buf, s, t0e, _KW_TIME):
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
    counts = np.array([nn, ns, nt, nm, ntri, nv, nl])
    return (
        status,
        counts,
        nodes,
        skeleton,
        times,
        mat_span,
        triangles,
        vertices,
        links,
        redo[:nr],
    )
