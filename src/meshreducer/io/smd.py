"""Valve SMD (StudioMDL Data), GoldSrc and Source flavours: reader and writer.

An SMD is ``version 1`` followed by blocks that each end with ``end``:

- ``nodes``: ``id "name" parent`` per bone (parent -1 for a root);
- ``skeleton``: ``time N`` lines, each followed by ``id tx ty tz rx ry rz`` lines (Euler radians);
- ``triangles``: a material line, then three vertex lines
  ``parent x y z nx ny nz u v`` (GoldSrc) or the same followed by ``count bone weight ...`` (Source);
- ``vertexanimation``: flex frames, skipped with a warning.

Reading is one pass of a numba kernel over the file's bytes (`_scan`): it walks the lines as a small
state machine, parses every number in place, and hands back flat arrays plus an error code and line;
the rest (bone lookup, frame filling, skin links, welding) is numpy. Numbers are the same doubles as
Python's float() of the text: plain decimals of up to 15 digits are exact on the fast path, longer
ones are re-read by numpy's correctly rounded parser.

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
import os
import re
from os import PathLike
from pathlib import Path

import numpy as np

from .._jit import jit
from ..errors import MeshFormatError
from ..geometry import weld_rows
from ..model import Animation, Material, Mesh, Model, Skeleton
from ._atomic import atomic_write, folder_error
from ._common import MAX_COORDINATE, first_huge, to_utf8, utf16_without_bom
from .textures import copy_texture

log = logging.getLogger(__name__)

IMAGE_EXTENSIONS = (".bmp", ".tga", ".png", ".jpg")
SOURCE_MAX_LINKS = 3  # studiomdl keeps at most 3 bones per vertex
MAX_FRAMES = 1_000_000  # a `time` value beyond this span is a broken file, not a long animation
MAX_FRAME_VALUES = 50_000_000  # frames x bones: refuse to allocate gigabytes for one bad `time` line

# Error codes of the scanning kernel; _raise turns them into messages.
E_OK = 0
E_BINARY = 1
E_NO_VERSION = 2
E_BAD_VERSION = 3
E_UNEXPECTED = 4
E_FIELDS = 5  # arg: fields found, arg2: fields expected
E_NUMBER = 6  # arg, arg2: byte span of the bad token
E_INTEGER = 7  # arg, arg2: byte span of the bad token
E_EOF = 8  # arg: block code, arg2: line where the block began
E_SHORT_TRIANGLE = 9  # arg: vertex lines read
E_LINK_COUNT = 10  # arg: link count, arg2: numbers after it
E_NO_TIME = 11
E_BAD_NAME = 12
E_NEGATIVE_WEIGHT = 13  # arg, arg2: byte span of the weight

BLOCK_NAMES = {2: "nodes", 3: "skeleton", 4: "triangles", 6: "vertexanimation"}

# Keywords as byte arrays for the kernel (numba treats global arrays as constants).
_KW_VERSION = np.frombuffer(b"version", dtype=np.uint8)
_KW_NODES = np.frombuffer(b"nodes", dtype=np.uint8)
_KW_SKELETON = np.frombuffer(b"skeleton", dtype=np.uint8)
_KW_TRIANGLES = np.frombuffer(b"triangles", dtype=np.uint8)
_KW_VERTEXANIMATION = np.frombuffer(b"vertexanimation", dtype=np.uint8)
_KW_END = np.frombuffer(b"end", dtype=np.uint8)
_KW_TIME = np.frombuffer(b"time", dtype=np.uint8)

# Powers of ten that float64 holds exactly: m * 10^e (or m / 10^-e) with m < 2^53 is then
# correctly rounded, i.e. the same double as Python's float() of the text.
_POW10 = np.array([10.0**i for i in range(23)])


# ----------------------------------------------------------------------------------------------------
# The scanning kernel. The small helpers of the hot loop are inlined at numba's level ("always"):
# measured 10% faster on the 800-frame animation than leaving it to LLVM.


@jit(inline="always")
def _is_space(c):
    # Space, tab, CR, VT, FF: inside a line every byte below 33 is one of them, because a line
    # holding any other control byte is refused before it is parsed (see `_line_starts`).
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


@jit
def _parse_int(buf, s, e):
    """(value, ok) of a decimal integer token."""
    i = s
    neg = False
    if i < e and (buf[i] == 45 or buf[i] == 43):
        neg = buf[i] == 45
        i += 1
    if i == e or e - i > 18:
        return 0, False
    v = 0
    while i < e:
        d = buf[i] - 48
        if d < 0 or d > 9:
            return 0, False
        v = v * 10 + d
        i += 1
    return (-v if neg else v), True


@jit
def _parse_float(buf, s, e, pow10):
    """(value, ok, exact) of a decimal float token: sign, digits, point, exponent; finite only.

    `exact` is False where m x 10^e could be off by an ulp (over 15 digits, or a large exponent):
    the lines holding them are re-read by numpy's correctly rounded parser (see `_Scan`)."""
    i = s
    neg = False
    if i < e and (buf[i] == 45 or buf[i] == 43):
        neg = buf[i] == 45
        i += 1
    mant = np.int64(0)
    sig = 0
    exp10 = 0
    digits = 0
    while i < e and 48 <= buf[i] <= 57:
        d = buf[i] - 48
        if sig < 19:
            mant = mant * 10 + d
            if mant > 0:
                sig += 1
        else:
            exp10 += 1
        digits += 1
        i += 1
    if i < e and buf[i] == 46:
        i += 1
        while i < e and 48 <= buf[i] <= 57:
            d = buf[i] - 48
            if sig < 19:
                mant = mant * 10 + d
                exp10 -= 1
                if mant > 0:
                    sig += 1
            digits += 1
            i += 1
    if digits == 0:
        return 0.0, False, False
    if i < e and (buf[i] == 101 or buf[i] == 69):
        i += 1
        eneg = False
        if i < e and (buf[i] == 45 or buf[i] == 43):
            eneg = buf[i] == 45
            i += 1
        if i == e:
            return 0.0, False, False
        ev = 0
        while i < e and 48 <= buf[i] <= 57:
            if ev < 100000:
                ev = ev * 10 + (buf[i] - 48)
            i += 1
        exp10 += -ev if eneg else ev
    if i != e:
        return 0.0, False, False
    exact = True
    if mant == 0:
        v = 0.0
    elif mant < 9007199254740992 and -22 <= exp10 <= 22:
        v = float(mant) * pow10[exp10] if exp10 >= 0 else float(mant) / pow10[-exp10]
    elif exp10 < -300:
        exact = False
        v = float(mant) * 1e-300 * 10.0 ** (exp10 + 300)
    else:
        exact = False
        v = float(mant) * 10.0**exp10
    if not np.isfinite(v):
        return 0.0, False, False
    return (-v if neg else v), True, exact


@jit(inline="always")
def _float_token(buf, i, e, pow10):
    """(value, token end, status) of the number starting at i; status 0: not a number, 1: exact,
    2: approximate (its line is to be re-read, see `_Scan`).

    The fast path takes the plain decimals of up to 15 digits that exporters write in a single loop
    to the end of the token (each loop exit is a mispredicted branch, which costs more than the
    arithmetic); anything else goes to the general parser.
    """
    j = i
    c = buf[j]
    neg = c == 45
    if neg or c == 43:
        j += 1
    mant = np.int64(0)
    dots = 0
    dot_at = -1
    bad = False
    q = j
    while q < e:  # one loop to the end of the token: one mispredicted exit per number
        c = np.int64(buf[q])
        if c <= 32:
            break
        d = c - 48
        is_dot = c == 46
        bad |= (not is_dot) & ((d < 0) | (d > 9))
        dots += is_dot
        if is_dot:
            dot_at = q
        mant = mant if is_dot else mant * 10 + d
        q += 1
    te = q
    digits = te - j - dots
    frac = te - dot_at - 1 if dots else 0
    if not bad and dots <= 1 and 0 < digits <= 15 and frac <= 22:
        v = float(mant) / pow10[frac]
        return (-v if neg else v), te, 1
    v, ok, exact = _parse_float(buf, i, te, pow10)
    return v, te, (0 if not ok else (1 if exact else 2))


@jit(inline="always")
def _int_token(buf, i, e):
    """(value, token end, ok) of the integer starting at i, in one pass over its digits."""
    j = i
    c = buf[j]
    neg = c == 45
    if neg or c == 43:
        j += 1
    v = 0
    nd = 0
    while j < e:
        d = np.int64(buf[j]) - 48
        if d < 0 or d > 9:
            break
        v = v * 10 + d
        nd += 1
        j += 1
    if 0 < nd <= 18 and (j == e or _is_space(buf[j])):
        return (-v if neg else v), j, True
    return 0, _token_end(buf, i, e), False


def _line_starts(data: bytes, buf: np.ndarray) -> tuple[np.ndarray, int, bool]:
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


@jit
def _scan(buf, starts, bad, comments, link_cap, pow10):
    """Parse a whole SMD held in `buf` (uint8) into flat arrays; see `_Scan` for their meaning.
    `starts`, `bad`, `comments`: see `_line_starts`; `link_cap` bounds the number of links.

    Every output array is allocated up front at a size it cannot outgrow: an array reassigned inside
    the line loop (to grow it) makes LLVM reload it on every access and halves the speed.
    """
    lines = starts.shape[0] - 1

    node_id = np.empty(lines, np.int64)
    node_parent = np.empty(lines, np.int64)
    node_name = np.empty((lines, 2), np.int64)
    node_line = np.empty(lines, np.int64)
    sk_time = np.empty(lines, np.int64)
    sk_bone = np.empty(lines, np.int64)
    sk_t = np.empty((lines, 3), np.float64)
    sk_r = np.empty((lines, 3), np.float64)
    sk_line = np.empty(lines, np.int64)
    time_val = np.empty(lines, np.int64)
    time_line = np.empty(lines, np.int64)
    mat_span = np.empty((lines, 2), np.int64)
    tri_mat = np.empty(lines, np.int64)
    tri_line = np.empty(lines, np.int64)
    v_parent = np.empty(lines, np.int64)
    v_val = np.empty((lines, 8), np.float64)
    v_nlinks = np.empty(lines, np.int64)
    v_line = np.empty(lines, np.int64)
    l_bone = np.empty(link_cap, np.int64)
    l_weight = np.empty(link_cap, np.float64)
    # Lines holding a number the fast parsers could only approximate: kind (0 vertex, 1 skeleton),
    # output row, content span. Rare: only numbers of over 15 digits or with large exponents.
    redo = np.empty((lines, 4), np.int64)
    nr = 0

    counts = np.zeros(8, np.int64)  # nodes, skeleton lines, times, materials, triangles, vertices, links
    # status: code, line (1-based), arg, arg2, version, first vertexanimation line, has_skeleton
    status = np.zeros(7, np.int64)
    nn = 0
    ns = 0
    nt = 0
    nm = 0
    ntri = 0
    nv = 0
    nl = 0
    cur_time = 0
    have_time = False
    state = 0  # 0 before version, 1 top, 2 nodes, 3 skeleton, 4 material line, 5 vertex line, 6 vertexanim
    corner = 0
    block_line = 0
    last_mat = -1
    code = E_OK
    arg = 0
    arg2 = 0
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
        hot = (state == 5 or state == 3) and (48 <= c0 <= 57 or c0 == 45 or c0 == 43)
        t0e = s
        nxt = s
        single = False
        if not hot:
            t0e = _token_end(buf, s, ce)
            nxt = _skip_space(buf, t0e, ce)
            single = nxt == ce  # the line is one word
        if hot and state == 5:
            # parent x y z nx ny nz u v [count bone weight ...]
            p, te, ok = _int_token(buf, s, ce)
            if not ok:
                code = E_INTEGER
                arg = s
                arg2 = te
                break
            i = _skip_space(buf, te, ce)
            k = 0
            while k < 8 and i < ce:
                v, te, ok = _float_token(buf, i, ce, pow10)
                if ok == 0:
                    code = E_NUMBER
                    arg = i
                    arg2 = te
                    break
                if ok == 2 and (nr == 0 or redo[nr - 1, 2] != s):
                    redo[nr, 0] = 0
                    redo[nr, 1] = nv
                    redo[nr, 2] = s
                    redo[nr, 3] = ce
                    nr += 1
                v_val[nv, k] = v
                k += 1
                i = _skip_space(buf, te, ce)
            if code != E_OK:
                break
            if k < 8:
                code = E_FIELDS
                arg = k + 1
                arg2 = 9
                break
            v_parent[nv] = p
            v_line[nv] = line
            v_nlinks[nv] = -1
            if i < ce:
                c, te, ok = _int_token(buf, i, ce)
                if not ok:
                    code = E_INTEGER
                    arg = i
                    arg2 = te
                    break
                i = _skip_space(buf, te, ce)
                got = 0
                while i < ce:
                    if got % 2 == 0:
                        b, te, ok = _int_token(buf, i, ce)
                        if not ok:
                            code = E_INTEGER
                            arg = i
                            arg2 = te
                            break
                        if got // 2 < c:
                            if nl + got // 2 >= link_cap:  # cannot happen: link_cap is an upper bound
                                code = E_LINK_COUNT
                                arg = c
                                arg2 = got
                                break
                            l_bone[nl + got // 2] = b
                    else:
                        w, te, ok = _float_token(buf, i, ce, pow10)
                        if ok == 0:
                            code = E_NUMBER
                            arg = i
                            arg2 = te
                            break
                        if w < 0.0:
                            code = E_NEGATIVE_WEIGHT
                            arg = i
                            arg2 = te
                            break
                        if got // 2 < c:
                            l_weight[nl + got // 2] = w
                        if ok == 2 and (nr == 0 or redo[nr - 1, 2] != s):
                            redo[nr, 0] = 0
                            redo[nr, 1] = nv
                            redo[nr, 2] = s
                            redo[nr, 3] = ce
                            nr += 1
                    got += 1
                    i = _skip_space(buf, te, ce)
                if code != E_OK:
                    break
                if c < 0 or got != 2 * c:
                    code = E_LINK_COUNT
                    arg = c
                    arg2 = got
                    break
                v_nlinks[nv] = c
                nl += c
            nv += 1
            corner += 1
            if corner == 3:
                state = 4
        elif hot and state == 3:
            if not have_time:
                code = E_NO_TIME
                break
            bid, te, ok = _int_token(buf, s, ce)
            if not ok:
                code = E_INTEGER
                arg = s
                arg2 = te
                break
            i = _skip_space(buf, te, ce)
            k = 0
            while i < ce:
                if k < 6:
                    v, te, ok = _float_token(buf, i, ce, pow10)
                    if ok == 0:
                        code = E_NUMBER
                        arg = i
                        arg2 = te
                        break
                    if k < 3:
                        sk_t[ns, k] = v
                    else:
                        sk_r[ns, k - 3] = v
                    if ok == 2 and (nr == 0 or redo[nr - 1, 2] != s):
                        redo[nr, 0] = 1
                        redo[nr, 1] = ns
                        redo[nr, 2] = s
                        redo[nr, 3] = ce
                        nr += 1
                else:
                    te = _token_end(buf, i, ce)
                k += 1
                i = _skip_space(buf, te, ce)
            if code != E_OK:
                break
            if k != 6:
                code = E_FIELDS
                arg = k + 1
                arg2 = 7
                break
            sk_time[ns] = cur_time
            sk_bone[ns] = bid
            sk_line[ns] = line
            ns += 1
        elif state == 0:
            if not _word_is(buf, s, t0e, _KW_VERSION):
                code = E_NO_VERSION
                break
            t1e = _token_end(buf, nxt, ce)
            v, ok = _parse_int(buf, nxt, t1e)
            if not ok or _skip_space(buf, t1e, ce) != ce:
                code = E_BAD_VERSION
                arg = nxt
                arg2 = ce
                break
            status[4] = v
            if v != 1:
                code = E_BAD_VERSION
                arg = nxt
                arg2 = ce
                break
            state = 1
        elif state == 1:
            block_line = line
            if single and _word_is(buf, s, t0e, _KW_NODES):
                state = 2
            elif single and _word_is(buf, s, t0e, _KW_SKELETON):
                state = 3
                status[6] = 1
                have_time = False
            elif single and _word_is(buf, s, t0e, _KW_TRIANGLES):
                state = 4
            elif single and _word_is(buf, s, t0e, _KW_VERTEXANIMATION):
                state = 6
                if status[5] == 0:
                    status[5] = line
            else:
                code = E_UNEXPECTED
                arg = s
                arg2 = t0e
        elif state == 6:
            if single and _word_is(buf, s, t0e, _KW_END):
                state = 1
        elif state == 4 and single and _word_is(buf, s, t0e, _KW_END):
            state = 1
        elif state == 4:
            # A material line: the whole trimmed content, spaces included.
            me = ce
            while _is_space(buf[me - 1]):
                me -= 1
            m = -1
            if last_mat >= 0 and mat_span[last_mat, 1] - mat_span[last_mat, 0] == me - s:
                m = last_mat
                for j in range(me - s):
                    if buf[mat_span[last_mat, 0] + j] != buf[s + j]:
                        m = -1
                        break
            if m < 0:
                for q in range(nm):
                    if mat_span[q, 1] - mat_span[q, 0] != me - s:
                        continue
                    same = True
                    for j in range(me - s):
                        if buf[mat_span[q, 0] + j] != buf[s + j]:
                            same = False
                            break
                    if same:
                        m = q
                        break
            if m < 0:
                m = nm
                mat_span[nm, 0] = s
                mat_span[nm, 1] = me
                nm += 1
            last_mat = m
            tri_mat[ntri] = m
            tri_line[ntri] = line
            ntri += 1
            corner = 0
            state = 5
        elif state == 5:  # a vertex line that does not start with a number
            if single and _word_is(buf, s, t0e, _KW_END):
                code = E_SHORT_TRIANGLE
                arg = corner
                break
            code = E_INTEGER
            arg = s
            arg2 = t0e
            break
        elif state == 2:
            if single and _word_is(buf, s, t0e, _KW_END):
                state = 1
                continue
            bid, ok = _parse_int(buf, s, t0e)
            if not ok:
                code = E_INTEGER
                arg = s
                arg2 = t0e
                break
            i = nxt
            if i < ce and buf[i] == 34:
                q = i + 1
                while q < ce and buf[q] != 34:
                    q += 1
                if q == ce:
                    code = E_BAD_NAME
                    break
                name_s = i + 1
                name_e = q
                i = _skip_space(buf, q + 1, ce)
            else:
                name_s = i
                name_e = _token_end(buf, i, ce)
                i = _skip_space(buf, name_e, ce)
            if name_s == ce:
                code = E_FIELDS
                arg = 1
                arg2 = 3
                break
            te = _token_end(buf, i, ce)
            if i == ce:
                code = E_FIELDS
                arg = 2
                arg2 = 3
                break
            par, ok = _parse_int(buf, i, te)
            if not ok:
                code = E_INTEGER
                arg = i
                arg2 = te
                break
            extra = 0
            i = _skip_space(buf, te, ce)
            while i < ce:
                extra += 1
                i = _skip_space(buf, _token_end(buf, i, ce), ce)
            if extra:
                code = E_FIELDS
                arg = 3 + extra
                arg2 = 3
                break
            node_id[nn] = bid
            node_parent[nn] = par
            node_name[nn, 0] = name_s
            node_name[nn, 1] = name_e
            node_line[nn] = line
            nn += 1
        elif state == 3:  # a skeleton line that does not start with a number
            if single and _word_is(buf, s, t0e, _KW_END):
                state = 1
                continue
            if _word_is(buf, s, t0e, _KW_TIME):
                tv, te, ok = _int_token(buf, nxt, ce) if nxt < ce else (0, ce, False)
                if not ok or _skip_space(buf, te, ce) != ce:
                    code = E_INTEGER
                    arg = nxt
                    arg2 = ce
                    break
                cur_time = tv
                have_time = True
                time_val[nt] = tv
                time_line[nt] = line
                nt += 1
                continue
            code = E_NO_TIME if not have_time else E_INTEGER
            arg = s
            arg2 = t0e
            break
    if code == E_OK:
        if state == 0:
            code = E_NO_VERSION
        elif state != 1:
            code = E_EOF
            arg = 4 if state == 5 else state
            arg2 = block_line
    status[0] = code
    status[1] = line
    status[2] = arg
    status[3] = arg2
    counts[0] = nn
    counts[1] = ns
    counts[2] = nt
    counts[3] = nm
    counts[4] = ntri
    counts[5] = nv
    counts[6] = nl
    return (
        status,
        counts,
        node_id,
        node_parent,
        node_name,
        node_line,
        sk_time,
        sk_bone,
        sk_t,
        sk_r,
        sk_line,
        time_val,
        time_line,
        mat_span,
        tri_mat,
        tri_line,
        v_parent,
        v_val,
        v_nlinks,
        v_line,
        l_bone,
        l_weight,
        redo[:nr],
    )


# ----------------------------------------------------------------------------------------------------
# From the kernel's arrays to the model


class _Scan:
    """The kernel's output, trimmed to the counts it found, with the file's bytes for names.

    Per node: node_id, node_parent (ids as written), node_name (byte span), node_line.
    Per skeleton bone line: sk_time (the `time` above it), sk_bone (id), sk_t / sk_r (3 numbers
    each), sk_line; per `time` line: time_val, time_line.
    Per distinct material: mat_span (byte span, in order of first use); per triangle: tri_mat, tri_line.
    Per vertex line: v_parent (id), v_val (x y z nx ny nz u v), v_nlinks (-1: no list), v_line;
    the links of all vertex lines, in order: l_bone (ids), l_weight.
    Lines are 1-based.
    """

    def __init__(self, path: Path, data: bytes):
        self.path = path
        self.data = data
        buf = np.frombuffer(data, dtype=np.uint8)
        starts, bad, comments = _line_starts(data, buf)
        # A link is two numbers, and numbers are separated by blanks: half the blanks bound the links.
        link_cap = (np.count_nonzero(buf <= 32) - (len(starts) - 2)) // 2 + 1
        out = _scan(buf, starts, bad, comments, link_cap, _POW10)
        status, counts = out[0], out[1]
        if status[0] != E_OK:
            _raise(path, data, status)
        nn, ns, nt, nm, ntri, nv, nl = (int(c) for c in counts[:7])
        self.node_id = out[2][:nn]
        self.node_parent = out[3][:nn]
        self.node_name = out[4][:nn]
        self.node_line = out[5][:nn]
        self.sk_time = out[6][:ns]
        self.sk_bone = out[7][:ns]
        self.sk_t = out[8][:ns]
        self.sk_r = out[9][:ns]
        self.sk_line = out[10][:ns]
        self.time_val = out[11][:nt]
        self.time_line = out[12][:nt]
        self.mat_span = out[13][:nm]
        self.tri_mat = out[14][:ntri]
        self.tri_line = out[15][:ntri]
        self.v_parent = out[16][:nv]
        self.v_val = out[17][:nv]
        self.v_nlinks = out[18][:nv]
        self.v_line = out[19][:nv]
        self.l_bone = out[20][:nl]
        self.l_weight = out[21][:nl]
        if len(out[22]):
            self._reread(out[22])
        self.vertexanimation_line = int(status[5])
        self.has_skeleton = bool(status[6])

    def text(self, s: int, e: int) -> str:
        return _decode(self.data[s:e])

    def _reread(self, redo: np.ndarray) -> None:
        """Re-read the lines with numbers of over 15 digits with numpy's correctly rounded parser, so
        that every value is the double Python's float() gives. A Python join per such line: rare."""
        kind, row = redo[:, 0], redo[:, 1]
        text = b"\n".join(self.data[s:e] for s, e in redo[:, 2:].tolist())
        flat = np.fromstring(text, sep=" ")
        vertex = kind == 0
        nlinks = np.maximum(self.v_nlinks, 0)
        tokens = np.full(len(kind), 7)  # a skeleton line: bone x y z rx ry rz
        vrow = row[vertex]  # indexed only where there are vertices: an animation SMD has none
        tokens[vertex] = np.where(self.v_nlinks[vrow] >= 0, 10 + 2 * nlinks[vrow], 9)
        if len(flat) != tokens.sum():  # numpy refused a number the kernel accepted
            raise MeshFormatError("unreadable number", self.path, None)
        first = np.cumsum(tokens) - tokens
        v_rows, v_first = row[vertex], first[vertex]
        self.v_val[v_rows] = flat[v_first[:, None] + np.arange(1, 9)]
        link_start = np.cumsum(nlinks) - nlinks
        counts = nlinks[v_rows]
        owner = np.repeat(np.arange(len(v_rows)), counts)
        j = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
        self.l_weight[link_start[v_rows][owner] + j] = flat[v_first[owner] + 11 + 2 * j]
        s_rows, s_first = row[~vertex], first[~vertex]
        self.sk_t[s_rows] = flat[s_first[:, None] + np.arange(1, 4)]
        self.sk_r[s_rows] = flat[s_first[:, None] + np.arange(4, 7)]


def _decode(raw: bytes) -> str:
    # Names in real files are often in the exporter's ANSI code page; latin-1 decodes any byte.
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _raise(path: Path, data: bytes, status: np.ndarray) -> None:
    code, line, arg, arg2 = (int(x) for x in status[:4])

    def token() -> str:
        text = _decode(data[arg:arg2])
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


def _check_coordinates(sc: _Scan, with_vertices: bool) -> None:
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


def _bone_lookup(sc: _Scan) -> tuple[np.ndarray, np.ndarray]:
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


def _map_ids(sc: _Scan, lookup, ids: np.ndarray, lines: np.ndarray, what: str, allow_root: bool = False):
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
        bad = ~found & ~((ids == -1) if allow_root else False)
    if bad.any():
        i = int(np.argmax(bad))
        raise MeshFormatError(
            f"{what} {int(ids[i])} is not in the nodes block ({b} bones)", sc.path, int(lines[i])
        )
    return out


def _bones(sc: _Scan) -> tuple[list[str], np.ndarray, tuple[np.ndarray, np.ndarray]]:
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


def _frames(sc: _Scan, lookup, bone_count: int) -> tuple[np.ndarray, np.ndarray] | None:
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


def _links(sc: _Scan, lookup) -> tuple[np.ndarray, np.ndarray]:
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


def _texture_finder(folder: Path):
    """A function name -> existing image path beside the SMD, looked up case-insensitively."""
    try:
        entries = {e.name.lower(): e.name for e in os.scandir(folder) if e.is_file()}
    except OSError:
        entries = {}

    def find(name: str) -> Path | None:
        name = name.replace("\\", "/")
        sub, _, base = name.rpartition("/")
        where = folder / sub if sub else folder
        names = entries
        if sub:
            try:
                names = {e.name.lower(): e.name for e in os.scandir(where) if e.is_file()}
            except OSError:
                return None
        stem, dot, _ = base.rpartition(".")
        candidates = [base] + [base + x for x in IMAGE_EXTENSIONS]
        if dot and stem:
            candidates += [stem + x for x in IMAGE_EXTENSIONS]
        for c in candidates:
            hit = names.get(c.lower())
            if hit is not None:
                return where / hit
        return None

    return find


def _animation(path: Path, names: list[str], parents: np.ndarray, frames: tuple[np.ndarray, np.ndarray]):
    return Animation(path.stem, list(names), parents, frames[0], frames[1], source=path)


def read(path: str | PathLike[str]) -> Model:
    """Read a reference SMD (a model) or an animation SMD (an empty mesh, the skeleton, one animation)."""
    path = Path(path)
    sc = _Scan(path, _read_bytes(path))
    _check_coordinates(sc, with_vertices=True)
    if sc.vertexanimation_line:
        log.warning(
            "%s:%d: 'vertexanimation' block skipped (flex animation is not supported)",
            path,
            sc.vertexanimation_line,
        )
    names, parents, lookup = _bones(sc)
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
    find = _texture_finder(path.parent)
    materials = []
    for s, e in sc.mat_span:  # per material: a handful
        name = sc.text(int(s), int(e))
        materials.append(Material(name, texture=find(name), texture_name=name))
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
    sc = _Scan(path, _read_bytes(path))
    _check_coordinates(sc, with_vertices=False)
    names, parents, lookup = _bones(sc)
    frames = _frames(sc, lookup, len(names))
    if frames is None:
        raise MeshFormatError("no skeleton frames ('skeleton' block with 'time' lines)", path)
    return _animation(path, names, parents, frames)


# ----------------------------------------------------------------------------------------------------
# Writer

_CHUNK = 4096  # rows per %-formatting call: one C-level format over a flat tuple, bounded memory
# 15 significant digits: exact for every value of up to 15 (all that %.6f exporters write), within
# 1e-15 relative otherwise, and short enough for the reader's fast path (no re-read of long tokens).
_F = "%.15g"


def _format_rows(fmt: str, values: np.ndarray) -> list[str]:
    """One string per row of `values` (float64; '%d' fields take integral floats), fmt per row."""
    out: list[str] = []
    rows = values.shape[0]
    for s in range(0, rows, _CHUNK):
        block = values[s : s + _CHUNK]
        template = "\n".join([fmt] * len(block))
        out.extend((template % tuple(block.ravel().tolist())).split("\n"))
    return out


def _bone_name(name: str) -> str:
    """A bone name as a nodes line can hold it: in quotes, on one line."""
    clean = name.replace("\r", " ").replace("\n", " ").replace('"', "'")
    if not clean.strip():
        clean = "default"
    if clean != name:
        log.warning("SMD bone name %r written as %r", name, clean)
    return clean


# What both studiomdl versions do with a material line (GoldSrc's and Source's Grab_Triangles): the
# whole line is the name, spaces included (Valve's own headcrab has "transparent section.bmp"); they
# strip only trailing bytes that are not isgraph() (blanks, control characters) and take a line that
# is exactly "end" for the end of the block. Source's reads lines with fgets into a 64-byte buffer and
# skips a line whose strlen, its newline included, is 64 or more ("Unexpected data ..., need a texture
# name"); GoldSrc's strcpy()s it into a 64-byte buffer, so such a name is no good for either.
_MATERIAL_LINE_LIMIT = 64
_TRAILING = "".join(map(chr, range(33))) + "\x7f"
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f]")  # everything below 32 but the tab, and DEL


def _material_name(name: str) -> str:
    """The material line written for `name`, with a warning for what studiomdl (or a reader of the
    written file) would not take as it is."""
    clean = _CONTROL.sub(" ", name)  # a line break would split the line; other control bytes read as binary
    if clean != name:
        log.warning("SMD material name %r has control characters; written as %r", name, clean)
    stripped = clean.rstrip(_TRAILING)
    if not stripped.strip():
        log.warning("SMD material name %r is empty; written as 'default'", name)
        return "default"
    if stripped != clean:
        log.warning(
            "SMD material name %r ends in blanks, which studiomdl strips; written as %r", name, stripped
        )
    if stripped.lower() == "end":  # the line "end" closes the triangles block
        log.warning("SMD material name %r would end the triangles block; written as %r", name, stripped + "_")
        return stripped + "_"
    size = len(stripped.encode("utf-8")) + 1  # + the line break, as fgets() keeps it
    if size >= _MATERIAL_LINE_LIMIT:
        log.warning(
            "SMD material name %r is too long for studiomdl: a material line of %d bytes or more "
            "(its line break included; this one has %d) is skipped by Source's and overflows GoldSrc's",
            name,
            _MATERIAL_LINE_LIMIT,
            size,
        )
    return stripped


def _nodes_text(names: list[str], parents: np.ndarray) -> str:
    lines = [f'{i} "{_bone_name(n)}" {int(p)}' for i, (n, p) in enumerate(zip(names, parents, strict=True))]
    return "nodes\n" + "".join(x + "\n" for x in lines) + "end\n"


def _skeleton_text(translations: np.ndarray, rotations: np.ndarray) -> str:
    """`skeleton` block: (F, B, 3) arrays as `time 0..F-1`, every bone in every frame."""
    f, b = translations.shape[:2]
    frame = np.empty((f, 1 + 7 * b))
    frame[:, 0] = np.arange(f)
    per_bone = frame[:, 1:].reshape(f, b, 7)
    per_bone[:, :, 0] = np.arange(b)
    per_bone[:, :, 1:4] = translations
    per_bone[:, :, 4:7] = rotations
    fmt = "time %d" + f"\n%d {_F} {_F} {_F} {_F} {_F} {_F}" * b
    return "skeleton\n" + "".join(x + "\n" for x in _format_rows(fmt, frame)) + "end\n"


def _check_finite(path: Path, **arrays: np.ndarray) -> None:
    for what, a in arrays.items():
        if a is not None and not np.isfinite(a).all():
            raise MeshFormatError(f"cannot write non-finite {what}", path)


def _vertex_links(mesh: Mesh, flavor: str, skinned: bool) -> tuple[np.ndarray, np.ndarray]:
    """(N, K') bone ids and weights as written: heaviest first, at most 3 (Source) or 1 (GoldSrc).
    Without a skeleton (`skinned` False) every vertex is on bone 0, the root the writer adds."""
    n = mesh.vertex_count
    if not skinned or mesh.bone_ids is None or mesh.bone_weights is None or mesh.bone_ids.shape[1] == 0:
        return np.zeros((n, 1), np.int64), np.ones((n, 1))
    order = np.argsort(-mesh.bone_weights, axis=1, kind="stable")
    keep = 1 if flavor == "goldsrc" else SOURCE_MAX_LINKS
    order = order[:, :keep]
    ids = np.take_along_axis(mesh.bone_ids, order, axis=1).astype(np.int64)
    ws = np.clip(np.take_along_axis(mesh.bone_weights, order, axis=1), 0.0, None)
    total = ws.sum(axis=1, keepdims=True)
    dead = total[:, 0] <= 0
    ws = np.where(total > 0, ws / np.where(total > 0, total, 1.0), 0.0)
    ws[dead, 0] = 1.0
    return ids, ws


def write(
    model: Model,
    path: str | PathLike[str],
    *,
    flavor: str = "source",
    animation: Animation | str | int | None = None,
    copy_textures: bool = True,
) -> None:
    """Write `model` as an SMD: a reference (nodes, `time 0` pose, triangles) or, with `animation`,
    an animation SMD (nodes and every frame, no triangles). Atomic: a failure keeps any existing file.

    `flavor="source"` writes up to 3 links per vertex (heaviest kept, renormalised), the parent column
    being the heaviest bone; `flavor="goldsrc"` writes the heaviest bone only. A model without a
    skeleton gets one root bone "root" holding every vertex. Numbers get 15 significant digits
    (``%.15g``): a value read from an SMD comes back unchanged, any other within 1e-15 relative.
    Material names are written as they are, spaces included (studiomdl takes the whole line, looks
    ``name`` up, then ``name.bmp``); a warning comes only for what studiomdl does not take as it is
    (`_material_name`): trailing blanks (stripped), an empty name or ``end`` (renamed), a line of 64
    bytes or more. studiomdl takes a material line for the texture's file name, so a material whose
    name does not name its texture (an OBJ's ``House:blinn3SG`` with ``House-diff.png``) is written
    as the texture's file name. With `copy_textures`, the textures of the materials that triangles
    use are put beside the written file (`textures.copy_texture`: identical files are left alone, a
    different file of the same name is never replaced, the copy gets another name), so the SMD and its
    textures make one folder that compiles.
    """
    path = Path(path)
    if flavor not in ("source", "goldsrc"):
        raise ValueError(f"flavor must be 'source' or 'goldsrc', not {flavor!r}")
    skeleton = (
        model.skeleton if model.skeleton is not None and len(model.skeleton) else Skeleton.single_root()
    )
    parts = ["version 1\n"]
    if animation is not None:
        anim = model.animation(animation)
        _check_finite(path, translations=anim.translations, rotations=anim.rotations)
        parts.append(_nodes_text(list(anim.bone_names), anim.parents))
        parts.append(_skeleton_text(anim.translations, anim.rotations))
    else:
        mesh = model.mesh
        _check_finite(
            path,
            positions=mesh.positions,
            normals=mesh.normals,
            uvs=mesh.uvs,
            translations=skeleton.translations,
            rotations=skeleton.rotations,
        )
        links = _checked_links(model, skeleton, flavor, path)
        lines = _material_lines(model, path.parent, copy_textures)
        parts.append(_nodes_text(skeleton.names, skeleton.parents))
        parts.append(_skeleton_text(skeleton.translations[None], skeleton.rotations[None]))
        if mesh.triangle_count:
            parts.append(_triangles_text(model, links, flavor, lines))
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as f:
        f.writelines(parts)


def _names_texture(name: str, texture: str) -> bool:
    """Whether studiomdl (and `read`) would find `texture` from the material line `name`."""
    name, texture = name.replace("\\", "/").rsplit("/", 1)[-1].lower(), texture.lower()
    stem = texture.rsplit(".", 1)[0]
    return name in (texture, stem) or name.rsplit(".", 1)[0] == stem


def _material_line(material: Material) -> str:
    texture = material.texture.name if material.texture is not None else material.texture_name
    if texture:
        texture = texture.replace("\\", "/").rsplit("/", 1)[-1]
        if texture and not _names_texture(material.name, texture):
            return texture
    return material.name


def _material_lines(model: Model, folder: Path, copy: bool) -> list[str]:
    """The material line of each material. With `copy`, the textures of the materials that triangles
    use are first put beside the written file (`textures.copy_texture`: a file of the same content
    already there is used as it is, one of other content is never replaced), and a material line that
    would not find its texture there (as `read` looks textures up) names the copy's file instead."""
    materials = model.materials
    used = np.bincount(model.mesh.material_ids[model.mesh.material_ids >= 0], minlength=len(materials))
    copies: dict[int, Path] = {}
    for i, m in enumerate(materials):
        if not (copy and used[i] and m.texture is not None and m.texture.is_file()):
            continue
        try:
            copies[i] = copy_texture(m.texture, folder)
        except OSError as e:
            if not folder.is_dir():
                raise folder_error(e, folder) from None
            log.warning("could not copy texture %s beside the SMD: %s", m.texture, e.strerror or e)
    find = _texture_finder(folder) if copies else None
    lines = []
    for i, m in enumerate(materials):
        if not used[i]:  # no triangle names it: not written, nothing to warn about
            lines.append(m.name)
            continue
        line = _material_name(_material_line(m))
        copied = copies.get(i)
        if copied is not None and find is not None:
            found = find(line)
            if found is None or not os.path.samefile(found, copied):
                line = _material_name(copied.name)
        lines.append(line)
    return lines


def _checked_links(
    model: Model, skeleton: Skeleton, flavor: str, path: Path
) -> tuple[np.ndarray, np.ndarray]:
    ids, ws = _vertex_links(model.mesh, flavor, model.skeleton is not None and len(model.skeleton) > 0)
    if ids.size and (ids.min() < 0 or ids.max() >= len(skeleton)):
        raise MeshFormatError(
            f"cannot write vertex bone ids outside the skeleton's {len(skeleton)} bones", path
        )
    return ids, ws


def _triangles_text(
    model: Model, links: tuple[np.ndarray, np.ndarray], flavor: str, material_lines: list[str]
) -> str:
    mesh = model.mesh
    ids, ws = links
    n = mesh.vertex_count
    base = np.empty((n, 9))
    base[:, 0] = ids[:, 0]
    base[:, 1:4] = mesh.positions
    base[:, 4:7] = mesh.normals
    base[:, 7:9] = mesh.uvs
    vertex_fmt = "%d" + f" {_F}" * 8
    lines = np.empty(n, dtype=object)
    if flavor == "goldsrc":
        lines[:] = _format_rows(vertex_fmt, base)
    else:
        count = np.maximum((ws > 0).sum(axis=1), 1)
        for c in np.unique(count):  # at most 3 groups: one format per link count
            rows = np.flatnonzero(count == c)
            vals = np.empty((len(rows), 10 + 2 * c))
            vals[:, :9] = base[rows]
            vals[:, 9] = c
            vals[:, 10::2] = ids[rows, :c]
            vals[:, 11::2] = ws[rows, :c]
            lines[rows] = _format_rows(vertex_fmt + " %d" + f" %d {_F}" * int(c), vals)
    names = material_lines or ["default"]
    names_arr = np.array([*names, "default"], dtype=object)
    mat = np.where((mesh.material_ids >= 0) & (mesh.material_ids < len(names)), mesh.material_ids, len(names))
    # grouped by material, in the model's order, so that a reader meets the materials in that order
    order = np.argsort(mat, kind="stable")
    table = np.empty((mesh.triangle_count, 4), dtype=object)
    table[:, 0] = names_arr[mat[order]]
    table[:, 1:] = lines[mesh.triangles[order]]
    return "triangles\n" + "\n".join(table.ravel().tolist()) + "\nend\n"
