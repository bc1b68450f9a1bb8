"""The numba kernels that read the text of an OBJ file: split it into statements, parse the numbers.

Two passes over the bytes. `split_statements` finds the logical lines (a ``\\`` at the end of a line
continues it), the physical line each starts on, its kind (``v``, ``vt``, ``vn``, ``f``, ...) and the
sizes the second pass allocates. `parse_statements` then reads every ``v``/``vt``/``vn``/``f`` in file
order, so relative (negative) indices count the elements read so far, as the format says.

Numbers are read exactly by `_numbers.parse_float` where that is one correctly rounded operation;
the others (`INEXACT`) are copied to a side buffer that numpy's `strtod` reads.
Kernels report errors as a code plus the statement and token where they happened; the caller words them.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit
from ._numbers import INEXACT, MALFORMED, MAX_DIGITS, parse_float

# Statement kinds
BLANK = 0  # empty line or comment
IGNORED = 1  # o, g, s: accepted, nothing to keep
V = 2
VT = 3
VN = 4
F = 5
OTHER = 6  # everything else: the caller reads it as text (mtllib, usemtl, unknown statements)

# Error codes
OK = 0
BINARY = 1  # a control byte: not a text file
BAD_NUMBER = 2
NOT_FINITE = 3
TOO_FEW_NUMBERS = 4
BAD_INDEX = 5  # a face corner not int, int/int, int//int or int/int/int (empty trailing fields allowed)
INDEX_ZERO = 6
V_RANGE = 7
VT_RANGE = 8
VN_RANGE = 9
SHORT_FACE = 10


@jit
def _is_blank(c):
    # space, tab, CR (of CRLF), vertical tab, form feed, and the DOS end-of-file mark Ctrl-Z
    return c == 32 or c == 9 or c == 13 or c == 11 or c == 12 or c == 26


@jit
def _is_control(c):
    return (c < 32 and not (_is_blank(c) or c == 10)) or c == 127


@jit
def _is_space(c):
    """Whitespace inside a statement of the normalised text: a blank or a continued line's newline."""
    return c == 32 or c == 10


@jit
def split_statements(data):
    """Logical lines of `data`: (text, starts, ends, lines, kinds, counts, error).

    `text` is `data` with every blank (tab, CR, ...) and the backslash of a continued line made a
    space, byte for byte, so offsets stay those of the file; `parse_statements` reads it.
    `lines` are 1-based physical line numbers where each statement starts; `counts` holds the number of
    statements per kind, then the face corners and fan triangles; `error` is (code, line, offset).
    """
    n = data.shape[0]
    text = np.empty(n, np.uint8)
    cap = 1
    for i in range(n):
        c = data[i]
        if _is_blank(c):
            c = 32
        elif c == 10:
            cap += 1
            k = i - 1
            if k >= 0 and data[k] == 13:
                k -= 1
            if k >= 0 and data[k] == 92:  # the backslash of a continued line is a blank
                text[k] = 32
        text[i] = c
    starts = np.empty(cap, np.int64)
    ends = np.empty(cap, np.int64)
    lines = np.empty(cap, np.int64)
    kinds = np.empty(cap, np.int8)
    counts = np.zeros(OTHER + 3, np.int64)
    error = np.zeros(3, np.int64)
    line_no = 1
    m = 0
    i = 0
    while i < n or m == 0:
        s = i
        start_line = line_no
        p = i
        while p < n and text[p] == 32:
            p += 1
        q = p
        while q < n and not _is_space(text[q]):
            q += 1
        length = q - p
        kind = OTHER
        if p >= n or text[p] == 10 or text[p] == 35:  # empty, or a comment
            kind = BLANK
        elif length == 1:
            c = data[p]
            if c == 118:  # v
                kind = V
            elif c == 102:  # f
                kind = F
            elif c == 111 or c == 103 or c == 115:  # o g s
                kind = IGNORED
        elif length == 2 and data[p] == 118:
            if data[p + 1] == 116:  # vt
                kind = VT
            elif data[p + 1] == 110:  # vn
                kind = VN
        tokens = 0
        in_token = False
        in_comment = False
        j = p if kind == BLANK else q
        while j < n:
            c = data[j]
            if c == 10:
                if kind == BLANK:  # comments and empty lines are never continued
                    break
                k = j - 1
                if k >= s and data[k] == 13:
                    k -= 1
                if k >= s and data[k] == 92:  # a continued line
                    line_no += 1
                    in_token = False
                    j += 1
                    continue
                break
            if _is_control(c):
                error[0] = BINARY
                error[1] = line_no
                error[2] = j
                return text, starts[:m], ends[:m], lines[:m], kinds[:m], counts, error
            if kind == F and not in_comment:
                if _is_space(text[j]):
                    in_token = False
                elif not in_token:
                    in_token = True
                    if c == 35:
                        in_comment = True
                    else:
                        tokens += 1
            j += 1
        starts[m] = s
        ends[m] = j
        lines[m] = start_line
        kinds[m] = kind
        counts[kind] += 1
        if kind == F:
            counts[OTHER + 1] += tokens
            if tokens > 2:
                counts[OTHER + 2] += tokens - 2
        m += 1
        if j >= n:
            break
        line_no += 1
        i = j + 1
    return text, starts[:m], ends[:m], lines[:m], kinds[:m], counts, error


@jit
def _next_token(data, i, end):
    """(start, stop) of the next token at or after i before `end`; (end, end) at the end or at a comment."""
    while i < end and _is_space(data[i]):
        i += 1
    if i >= end or data[i] == 35:
        return end, end
    j = i
    while j < end and not _is_space(data[j]):
        j += 1
    return i, j


@jit
def _read_int(data, i, e):
    """(value, next offset, ok) of a signed decimal integer starting at i and ending at e or a '/'."""
    negative = False
    if i < e and (data[i] == 45 or data[i] == 43):
        negative = data[i] == 45
        i += 1
    start = i
    value = 0
    while i < e and 48 <= data[i] <= 57:
        value = value * 10 + (data[i] - 48)
        i += 1
    ok = start < i <= start + MAX_DIGITS and (i == e or data[i] == 47)
    return (-value if negative else value), i, ok


@jit
def _resolve(index, so_far, total):
    """0-based element of a 1-based or relative (negative) OBJ index; -1 when out of range."""
    if index > 0:
        return index - 1 if index <= total else -1
    r = so_far + index
    return r if r >= 0 else -1


@jit
def _grow(buffer, needed):
    if needed <= buffer.shape[0]:
        return buffer
    bigger = np.empty(max(needed, 2 * buffer.shape[0]), buffer.dtype)
    bigger[: buffer.shape[0]] = buffer
    return bigger


@jit
def parse_statements(data, starts, ends, kinds, counts):
    """Read the v/vt/vn/f statements found by `split_statements`.

    Returns (positions, uvs, normals, corner_v, corner_vt, corner_vn, triangles, other_triangles,
    slow_text, slow_slots, error): corners hold 0-based indices (-1 where the corner has no vt/vn),
    `triangles` index corners (fan order), `other_triangles[k]` is the triangle count when the k-th
    OTHER statement came, `slow_text` holds space-separated numbers the fast path could not read exactly
    and `slow_slots` the flat float slots they belong to (v slots, then vt, then vn), and `error` is
    (code, statement, token start, token end); for TOO_FEW_NUMBERS and SHORT_FACE the third is the count.
    """
    nv = counts[V]
    nvt = counts[VT]
    nvn = counts[VN]
    floats = np.zeros(nv * 3 + nvt * 2 + nvn * 3, np.float64)
    corner_v = np.empty(counts[OTHER + 1], np.int64)
    corner_vt = np.empty(counts[OTHER + 1], np.int64)
    corner_vn = np.empty(counts[OTHER + 1], np.int64)
    triangles = np.empty((counts[OTHER + 2], 3), np.int64)
    other_triangles = np.empty(counts[OTHER], np.int64)
    slow_text = np.empty(256, np.uint8)
    slow_slots = np.empty(16, np.int64)
    n_slow = 0
    slow_len = 0
    error = np.zeros(4, np.int64)
    # int64 from the start, not literal 0s: _parse_corner would be compiled for each (see _jit)
    iv = np.int64(0)
    ivt = np.int64(0)
    ivn = np.int64(0)
    ic = 0
    it = 0
    io = 0
    for li in range(kinds.shape[0]):
        kind = kinds[li]
        if kind <= IGNORED:  # BLANK or IGNORED
            continue
        if kind == OTHER:
            other_triangles[io] = it
            io += 1
            continue
        end = ends[li]
        s, e = _next_token(data, starts[li], end)  # the keyword
        if kind == F:
            first = ic
            s, e = _next_token(data, e, end)
            while s < end:
                code, rv, rt, rn = _parse_corner(data, s, e, iv, ivt, ivn, nv, nvt, nvn)
                if code != OK:
                    error[0] = code
                    error[1] = li
                    error[2] = s
                    error[3] = e
                    break
                corner_v[ic] = rv
                corner_vt[ic] = rt
                corner_vn[ic] = rn
                ic += 1
                s, e = _next_token(data, e, end)
            if error[0] != OK:
                break
            k = ic - first
            if k < 3:
                error[0] = SHORT_FACE
                error[1] = li
                error[2] = k
                break
            for j in range(2, k):
                triangles[it, 0] = first
                triangles[it, 1] = first + j - 1
                triangles[it, 2] = first + j
                it += 1
            continue
        # v (x y z [w] or x y z r g b), vt (u [v [w]]), vn (x y z): the values after the ones kept
        # are not read at all (not even checked: exporters write "nan" vertex colours)
        if kind == V:
            want = 3
            need = 3
            base = iv * 3
        elif kind == VT:
            want = 2
            need = 1
            base = nv * 3 + ivt * 2
        else:
            want = 3
            need = 3
            base = nv * 3 + nvt * 2 + ivn * 3
        found = 0
        s, e = _next_token(data, e, end)
        while s < end:
            value, status = parse_float(data, s, e)
            if status > INEXACT:
                error[0] = BAD_NUMBER if status == MALFORMED else NOT_FINITE
                error[1] = li
                error[2] = s
                error[3] = e
                break
            if status == INEXACT:
                slow_slots = _grow(slow_slots, n_slow + 1)
                slow_slots[n_slow] = base + found
                n_slow += 1
                slow_text = _grow(slow_text, slow_len + (e - s) + 1)
                slow_text[slow_len : slow_len + (e - s)] = data[s:e]
                slow_text[slow_len + (e - s)] = 32
                slow_len += e - s + 1
            else:
                floats[base + found] = value
            found += 1
            if found == want:
                break
            s, e = _next_token(data, e, end)
        if error[0] != OK:
            break
        if found < need:
            error[0] = TOO_FEW_NUMBERS
            error[1] = li
            error[2] = found
            break
        if kind == V:
            iv += 1
        elif kind == VT:
            ivt += 1
        else:
            ivn += 1
    return (
        floats,
        corner_v[:ic],
        corner_vt[:ic],
        corner_vn[:ic],
        triangles[:it],
        other_triangles[:io],
        slow_text[:slow_len],
        slow_slots[:n_slow],
        error,
    )


@jit
def _parse_corner(data, s, e, iv, ivt, ivn, nv, nvt, nvn):
    """(code, v, vt, vn) of one face corner data[s:e] (v, v/vt, v//vn or v/vt/vn), 0-based, -1 if absent.
    Empty trailing fields are no field: ``1/``, ``1//`` mean ``1`` and ``2/2/`` means ``2/2`` (as
    trimesh and most readers take them)."""
    value, i, ok = _read_int(data, s, e)
    if not ok:
        return BAD_INDEX, -1, -1, -1
    if value == 0:
        return INDEX_ZERO, -1, -1, -1
    rv = _resolve(value, iv, nv)
    if rv < 0:
        return V_RANGE, -1, -1, -1
    rt = -1
    rn = -1
    if i < e:  # at the first slash
        i += 1
        if i < e and data[i] != 47:
            value, i, ok = _read_int(data, i, e)
            if not ok:
                return BAD_INDEX, -1, -1, -1
            if value == 0:
                return INDEX_ZERO, -1, -1, -1
            rt = _resolve(value, ivt, nvt)
            if rt < 0:
                return VT_RANGE, -1, -1, -1
        if i < e:  # at the second slash
            i += 1
            if i < e:
                value, i, ok = _read_int(data, i, e)
                if not ok or i != e:
                    return BAD_INDEX, -1, -1, -1
                if value == 0:
                    return INDEX_ZERO, -1, -1, -1
                rn = _resolve(value, ivn, nvn)
                if rn < 0:
                    return VN_RANGE, -1, -1, -1
    return OK, rv, rt, rn


@jit
def _hash3(a, b, c):
    """A well-mixed hash of three int64 (indices, or the bits of floats whose low bits are often 0)."""
    h = np.uint64(a) * np.uint64(0x9E3779B97F4A7C15)
    h ^= np.uint64(b) * np.uint64(0xC2B2AE3D27D4EB4F)
    h ^= np.uint64(c) * np.uint64(0x165667B19E3779F9)
    h ^= h >> np.uint64(31)
    h *= np.uint64(0xD6E8FEB86659FD93)
    h ^= h >> np.uint64(32)
    return np.int64(h >> np.uint64(1))


@jit
def weld_corners(corner_v, corner_vt, corner_vn):
    """One vertex per distinct (v, vt, vn) triplet: (vertex of each corner, triplets (U, 3)), in order of
    first use. Open-addressing hash table, so the cost is linear in the corners. (Any three int64
    columns work: the writer passes the bits of float rows.)"""
    n = corner_v.shape[0]
    size = 16
    while size < 2 * n:
        size *= 2
    mask = size - 1
    table = np.full(size, -1, np.int64)
    remap = np.empty(n, np.int64)
    unique = np.empty((n, 3), np.int64)
    u = 0
    for i in range(n):
        a = corner_v[i]
        b = corner_vt[i]
        c = corner_vn[i]
        h = _hash3(a, b, c) & mask
        while True:
            k = table[h]
            if k < 0:
                table[h] = u
                unique[u, 0] = a
                unique[u, 1] = b
                unique[u, 2] = c
                remap[i] = u
                u += 1
                break
            if unique[k, 0] == a and unique[k, 1] == b and unique[k, 2] == c:
                remap[i] = k
                break
            h = (h + 1) & mask
    return remap, unique[:u]


@jit
def format_faces(corners, per_corner, skip_middle):
    """The text of `f` lines, one per row of `corners` (1-based indices, `per_corner` per corner, three
    corners a row) as ASCII bytes: ``f a/b/c ...``, or ``f a//c ...`` when `skip_middle` (no uvs)."""
    rows = corners.shape[0]
    width = corners.shape[1]
    # the most digits any index needs, to allocate once
    largest = 1
    for i in range(rows):
        for j in range(width):
            if corners[i, j] > largest:
                largest = corners[i, j]
    digits = 1
    while largest >= 10:
        largest //= 10
        digits += 1
    out = np.empty(rows * (2 + width * (digits + 2)) + 1, np.uint8)
    scratch = np.empty(20, np.uint8)
    n = 0
    for i in range(rows):
        out[n] = 102  # 'f'
        n += 1
        for j in range(width):
            if j % per_corner == 0:
                out[n] = 32
                n += 1
            else:
                out[n] = 47  # '/'
                n += 1
                if skip_middle and j % per_corner == 1:
                    out[n] = 47
                    n += 1
            value = corners[i, j]
            k = 0
            while True:
                scratch[k] = 48 + value % 10
                value //= 10
                k += 1
                if value == 0:
                    break
            for q in range(k):
                out[n] = scratch[k - 1 - q]
                n += 1
        out[n] = 10
        n += 1
    return out[:n]
