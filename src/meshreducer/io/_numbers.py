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

from .._jit import jit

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
