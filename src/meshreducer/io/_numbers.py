"""Decimal numbers in the text of OBJ and SMD files: the one parser both scanners use.

A number is read exactly when that is cheap: a decimal whose significant digits make an integer m of
at most 2^53 and whose power of ten e is at most 22 in size is one correctly rounded multiplication or
division, m x 10^e or m / 10^-e (Clinger's fast path, "How to read floating point numbers accurately",
1990), so the double is the one Python's float() gives. Anything else (over `MAX_DIGITS` significant
digits, a larger mantissa or exponent) gets an approximation and the status `INEXACT`: the caller
re-reads its text with numpy's correctly rounded strtod (`obj._read_slow_numbers`, `smd._reread`).
Files exporters write (``%f``, ``%.6f``, ``%.15g``, repr) stay on the exact path.

The limits, one set for both formats: `MAX_DIGITS` = 18 digits is the most an int64 holds whatever
they are (10^18 - 1 < 2^63 - 1; the 19th can overflow it). SMD's single-loop `float_token` takes up to
the same 18 digits (with m <= 2^53): measured the same speed as its former 15-digit limit on the
corpus SMDs (their numbers have at most 9 digits), and one rule instead of two.
"""

from __future__ import annotations

import numpy as np

from .._jit import Intrinsic, jit

# Status of a parsed number
EXACT = 0  # the correctly rounded double of the text
INEXACT = 1  # an approximation (may even overflow to inf): re-read the text to get the exact double
MALFORMED = 2  # not a decimal number
NOT_FINITE = 3  # nan, inf or infinity, written as such

MAX_DIGITS = 18  # significant digits accumulated (an int64 holds any 18); more make the number INEXACT
EXACT_INTEGER = 2**53  # integers up to this are exact in float64
POW10 = np.array([10.0**k for k in range(23)])  # the powers of ten float64 holds exactly


@jit
def parse_float(buf, s, e):
    """(value, status) of the number buf[s:e]: sign, digits, point, digits, exponent (see the module
    docstring for the statuses). An `INEXACT` value is m x 10^e in floating point, within a few ulps."""
    i = s
    negative = False
    if i < e and (buf[i] == 45 or buf[i] == 43):
        negative = buf[i] == 45
        i += 1
    if i < e and ((buf[i] | 32) == 105 or (buf[i] | 32) == 110):  # inf, infinity, nan
        while i < e and 97 <= (buf[i] | 32) <= 122:
            i += 1
        return 0.0, (NOT_FINITE if i == e else MALFORMED)
    mantissa = 0
    digits = 0  # significant digits, from the first non-zero one on
    exponent = 0  # value = mantissa x 10^exponent
    start = i
    while i < e and 48 <= buf[i] <= 57:
        if digits < MAX_DIGITS:
            mantissa = mantissa * 10 + (buf[i] - 48)
            if mantissa != 0:
                digits += 1
        else:
            exponent += 1
            digits += 1
        i += 1
    seen = i > start
    if i < e and buf[i] == 46:  # '.'
        i += 1
        start = i
        while i < e and 48 <= buf[i] <= 57:
            if digits < MAX_DIGITS:
                mantissa = mantissa * 10 + (buf[i] - 48)
                exponent -= 1
                if mantissa != 0:
                    digits += 1
            else:
                digits += 1
            i += 1
        seen = seen or i > start
    if not seen:
        return 0.0, MALFORMED
    if i < e and (buf[i] | 32) == 101:  # 'e'
        i += 1
        exp_negative = False
        if i < e and (buf[i] == 45 or buf[i] == 43):
            exp_negative = buf[i] == 45
            i += 1
        if i >= e:
            return 0.0, MALFORMED
        written = 0
        while i < e and 48 <= buf[i] <= 57:
            if written < 100000:
                written = written * 10 + (buf[i] - 48)
            i += 1
        exponent += -written if exp_negative else written
    if i != e:
        return 0.0, MALFORMED
    if mantissa == 0:
        return (-0.0 if negative else 0.0), EXACT
    while mantissa > EXACT_INTEGER and mantissa % 10 == 0:  # trailing zeros: 1.0000000000000000
        mantissa //= 10
        exponent += 1
    if digits > MAX_DIGITS or mantissa > EXACT_INTEGER or exponent < -22 or exponent > 22:
        value = _approximate(mantissa, exponent)
        return (-value if negative else value), INEXACT
    value = float(mantissa)
    value = value * POW10[exponent] if exponent >= 0 else value / POW10[-exponent]
    return (-value if negative else value), EXACT


@jit
def _approximate(mantissa, exponent):
    """mantissa x 10^exponent in floating point (a few ulps off), for `parse_float`'s INEXACT numbers.
    A function of its own: kept out of the parser, which stays small enough for LLVM to inline."""
    if exponent < -300:  # 10^exponent alone would underflow to 0
        return float(mantissa) * 1e-300 * 10.0 ** (exponent + 300)
    return float(mantissa) * 10.0**exponent


@jit(inline="always")
def float_token(buf, i, e):
    """(value, token end, status) of the number starting at i, its token ending at the first byte up
    to 32 (a blank) or at e.

    The plain decimals exporters write (up to `MAX_DIGITS` digits, one point, a mantissa of at most
    2^53) are read in a single loop to the end of the token (each loop exit is a mispredicted branch,
    which costs more than the arithmetic); anything else goes to `parse_float`. Inlined at numba's
    level: 10% faster on the 800-frame goblin animation than leaving it to LLVM.
    """
    j = i
    c = buf[j]
    negative = c == 45
    if negative or c == 43:
        j += 1
    mantissa = np.int64(0)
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
        mantissa = mantissa if is_dot else mantissa * 10 + d
        q += 1
    te = q
    digits = te - j - dots
    fraction = te - dot_at - 1 if dots else 0
    if not bad and dots <= 1 and 0 < digits <= MAX_DIGITS and mantissa <= EXACT_INTEGER and fraction <= 22:
        value = float(mantissa) / POW10[fraction]
        return (-value if negative else value), te, EXACT
    value, status = parse_float(buf, i, te)
    return value, te, status


@jit
def parse_int(buf, s, e):
    """(value, ok) of the decimal integer buf[s:e]: an optional sign and 1 to `MAX_DIGITS` digits."""
    i = s
    negative = False
    if i < e and (buf[i] == 45 or buf[i] == 43):
        negative = buf[i] == 45
        i += 1
    if i == e or e - i > MAX_DIGITS:
        return 0, False
    value = 0
    while i < e:
        d = buf[i] - 48
        if d < 0 or d > 9:
            return 0, False
        value = value * 10 + d
        i += 1
    return (-value if negative else value), True


@jit(inline="always")
def int_token(buf, i, e):
    """(value, token end, ok) of the integer starting at i, its token ending at a blank or e, read in
    one pass over its digits."""
    j = i
    c = buf[j]
    negative = c == 45
    if negative or c == 43:
        j += 1
    value = 0
    n = 0
    while j < e:
        d = np.int64(buf[j]) - 48
        if d < 0 or d > 9:
            break
        value = value * 10 + d
        n += 1
        j += 1
    if 0 < n <= MAX_DIGITS and (j == e or buf[j] <= 32):
        return (-value if negative else value), j, True
    while j < e and buf[j] > 32:
        j += 1
    return 0, j, False


# ----------------------------------------------------------------------------------------------------
# Eight bytes at a time (SWAR: SIMD within a register). A byte loop pays a mispredicted branch where
# each token ends, as token lengths vary; these read a number's bytes as 64-bit words and find its
# end, its point and its digits with bit operations instead (the digit conversion is the one of
# Lemire's fast_float, "Number parsing at a gigabyte per second", 2021). Words are little-endian:
# the byte at the lowest address is the lowest byte, so a number's first digit is its lowest byte.

_ONES = np.uint64(0x0101010101010101)
_HIGH = np.uint64(0x8080808080808080)
_LOW7 = np.uint64(0x7F7F7F7F7F7F7F7F)
_DOTS = np.uint64(0x2E2E2E2E2E2E2E2E)
_U3 = np.uint64(3)
# _BELOW[k]: the k lowest bytes of a word set (k = 0..8)
_BELOW = np.array([(1 << (8 * k)) - 1 for k in range(9)], dtype=np.uint64)
INT_POW10 = np.array([10**k for k in range(19)], dtype=np.int64)


def _load8_python(buf, i):
    return np.uint64(int.from_bytes(bytes(buf[i : i + 8]), "little"))


def _ctz_python(x):
    x = int(x)
    return np.uint64(64 if x == 0 else (x & -x).bit_length() - 1)


def _make_load8():
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def load8(typingctx, array, index):
        """The 8 bytes buf[index:index + 8] of a uint8 array as one little-endian uint64 (an unaligned
        load; the caller keeps index + 8 within the array)."""
        if not isinstance(array, types.Array) or not isinstance(index, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            view = context.make_array(signature.args[0])(context, builder, args[0])
            i = context.cast(builder, args[1], signature.args[1], types.intp)
            pointer = cgutils.get_item_pointer(
                context, builder, signature.args[0], view, [i], wraparound=False
            )
            word = builder.bitcast(pointer, ir.IntType(64).as_pointer())
            return builder.load(word, align=1)

        return types.uint64(array, index), codegen

    return load8


def _make_ctz():
    from numba.cpython.unsafe.numbers import trailing_zeros

    return trailing_zeros


load8 = Intrinsic(_make_load8, _load8_python)
ctz = Intrinsic(_make_ctz, _ctz_python)


@jit(inline="always")
def _first_blank(w):
    """Index (0..8, 8 for none) of the first byte <= 32 of word w."""
    x = w & _LOW7
    # 0xA0 - x has its high bit set exactly where x <= 0x20 (no borrow: x < 0x80); bytes >= 0x80 are not
    return np.int64(ctz((np.uint64(0xA0A0A0A0A0A0A0A0) - x) & ~w & _HIGH) >> _U3)


@jit(inline="always")
def first_control(w):
    """Index (0..8, 8 for none) of the first control byte (< 32: a line end, a tab, ...) of word w."""
    x = w & _LOW7
    # 0x9F - x has its high bit set exactly where x < 0x20 (no borrow: x < 0x80); bytes >= 0x80 are not
    return np.int64(ctz((np.uint64(0x9F9F9F9F9F9F9F9F) - x) & ~w & _HIGH) >> _U3)


@jit(inline="always")
def _first_dot(w):
    """Index (0..8, 8 for none) of the first '.' of word w."""
    y = w ^ _DOTS
    # a byte of y is zero exactly where w holds '.': (y & 0x7F) + 0x7F carries into the high bit
    # unless that is so, without carrying into the next byte
    return np.int64(ctz(~(((y & _LOW7) + _LOW7) | y | _LOW7)) >> _U3)


@jit(inline="always")
def _not_digits(w):
    """The high bit of every byte of w that is not an ASCII digit."""
    x = w & _LOW7
    over = (x + np.uint64(0x4646464646464646)) & _HIGH  # x >= 0x3A ('9' + 1)
    under = (np.uint64(0xAFAFAFAFAFAFAFAF) - x) & _HIGH  # x <= 0x2F ('0' - 1)
    return over | under | (w & _HIGH)


@jit(inline="always")
def _eight_digits(w):
    """The value of a word of 8 digit bytes (zero bytes count as the digit 0), first byte first."""
    w = (w & np.uint64(0x0F0F0F0F0F0F0F0F)) * np.uint64(2561) >> np.uint64(8)
    w = (w & np.uint64(0x00FF00FF00FF00FF)) * np.uint64(6553601) >> np.uint64(16)
    return np.int64((w & np.uint64(0x0000FFFF0000FFFF)) * np.uint64(42949672960001) >> np.uint64(32))


@jit(inline="always")
def swar_decimal(buf, i, e):
    """A short decimal from i: [sign] up to 8 digits [. up to 8 digits], ending at a byte <= 32 at
    most at e. (negative, integer part, fraction digits as an integer, fraction length (-1 without a
    point), token end, ok); not ok for any other token (or one within 16 bytes of either end of buf): the caller parses it
    byte by byte."""
    n = buf.shape[0]
    j = i
    c = buf[j]
    negative = c == 45
    if negative or c == 43:
        j += 1
    if j < 8 or j + 17 > n:
        return False, 0, 0, 0, i, False
    w0 = load8(buf, j)
    w1 = load8(buf, j + 8)
    length = _first_blank(w0)
    if length == 8:
        length = 8 + _first_blank(w1)
    dot = _first_dot(w0)
    if dot == 8:
        dot = 8 + _first_dot(w1)
    if dot > length:
        dot = length
    fraction = length - dot - 1 if dot < length else 0
    te = j + length
    if length == 0 or length == 16 or dot > 8 or fraction > 8 or (dot == 0 and fraction == 0) or te > e:
        return False, 0, 0, 0, te, False
    # The integer part: the `dot` bytes before the point are the top bytes of the word ending there.
    wi = load8(buf, j + dot - 8)
    keep = ~_BELOW[8 - dot]
    wf = load8(buf, j + dot + 1) & _BELOW[fraction]
    if (_not_digits(wi) & keep) | (_not_digits(wf) & _BELOW[fraction] & _HIGH):
        return False, 0, 0, 0, te, False
    whole = _eight_digits(wi & keep)
    part = _eight_digits(wf << np.uint64(8 * (8 - fraction))) if fraction else 0
    return negative, whole, part, (fraction if dot < length else -1), te, True
