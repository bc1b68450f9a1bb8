"""What the OBJ, MTL and SMD readers share: text encodings and the largest coordinate they take.

Encodings. The scanners read UTF-8 (or any ASCII-compatible code page) bytes. A file that starts with
a byte order mark says its encoding: UTF-8's mark is dropped, UTF-16 and UTF-32 text is converted to
UTF-8 first (a copy of the file, made only for such files). UTF-16 without a mark cannot be told from
binary data for sure; `utf16_without_bom` recognises the usual case (ASCII text, every other byte 0)
so that the error can name the encoding.

Coordinates. A model's coordinates are squared and summed downstream: bounding-box diagonals
(sqrt(dx² + dy² + dz²), each d up to twice the largest |x|) and sums of squared distances over up to
millions of surface samples (`metrics`). `MAX_COORDINATE` = 1e150 is sqrt(float64 max) ≈ 1.34e154
divided by a margin of about 10⁴: with |x| <= 1e150 one squared distance is at most 1.2e301, and 14
million of them still sum to less than the float64 maximum (1.8e308), so these figures stay finite. No real
model comes anywhere near it; a file that does is broken (or a stress test) and is refused with its
line rather than read into infinities later.
"""

from __future__ import annotations

import codecs

import numpy as np

MAX_COORDINATE = 1e150

# Longest marks first: UTF-32-LE's mark starts with UTF-16-LE's.
_BOMS: tuple[tuple[bytes, str], ...] = (
    (codecs.BOM_UTF32_LE, "utf-32-le"),
    (codecs.BOM_UTF32_BE, "utf-32-be"),
    (codecs.BOM_UTF8, "utf-8"),
    (codecs.BOM_UTF16_LE, "utf-16-le"),
    (codecs.BOM_UTF16_BE, "utf-16-be"),
)


def byte_order_mark(data: bytes) -> tuple[str, int] | None:
    """(codec, length of the mark) when `data` starts with a byte order mark, else None."""
    if not data or data[0] not in (0x00, 0xEF, 0xFE, 0xFF):  # the common case: one comparison
        return None
    for mark, codec in _BOMS:
        if data.startswith(mark):
            return codec, len(mark)
    return None


def to_utf8(data: bytes) -> tuple[bytes, str | None]:
    """(the bytes to scan, the encoding named by a byte order mark or None). UTF-16/32 text is
    converted to UTF-8 (undecodable units become U+FFFD, which the scanners then report where they
    stand); a UTF-8 mark is left to the caller, which may keep the offsets by blanking it."""
    bom = byte_order_mark(data)
    if bom is None or bom[0] == "utf-8":
        return data, None if bom is None else "utf-8"
    codec, skip = bom
    return data[skip:].decode(codec, errors="replace").encode("utf-8"), codec


def utf16_without_bom(data: bytes) -> str | None:
    """'UTF-16-LE' or 'UTF-16-BE' when `data` looks like UTF-16 text without a byte order mark (of
    its first 4 KB, no 0 byte in one column and mostly 0 bytes in the other), else None."""
    sample = data[:4096]
    sample = sample[: len(sample) // 2 * 2]
    if len(sample) < 4:
        return None
    even, odd = sample[0::2], sample[1::2]
    half = len(even)
    if odd.count(0) >= 0.6 * half and even.count(0) == 0:
        return "UTF-16-LE"
    if even.count(0) >= 0.6 * half and odd.count(0) == 0:
        return "UTF-16-BE"
    return None


def first_huge(values: np.ndarray) -> int:
    """Index of the first row of (N, k) `values` with a coordinate beyond ±`MAX_COORDINATE` (or not a
    number), -1 when there is none. Two reductions over the array; the row search only on failure."""
    if values.size == 0:
        return -1
    with np.errstate(invalid="ignore"):
        if values.max() <= MAX_COORDINATE and values.min() >= -MAX_COORDINATE:
            return -1
        bad = ~(np.abs(values) <= MAX_COORDINATE)
    rows = bad.reshape(len(values), -1).any(axis=1)
    return int(np.argmax(rows)) if rows.any() else -1
