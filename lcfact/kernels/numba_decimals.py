"""The compiled twin (numba) of the COLMAP text readers' bulk number parsing.

numpy turns a 17-digit decimal into a double in about 0.3-0.5 µs whatever the call
(``np.array(tokens, float)``, ``np.loadtxt``, ``np.fromstring``), which makes reading a text
model several times slower than its binary twin. This kernel parses the lines' bytes directly:
each token's significant digits as a 64-bit integer ``w`` and its decimal exponent ``q``, then
``w 10^q`` correctly rounded by the Eisel-Lemire algorithm (D. Lemire, "Number parsing at a
gigabyte per second", Software: Practice and Experience 51(8), 2021; N. Mushtak and D. Lemire,
"Fast number parsing without fallback", 2023: the 128-bit product below always suffices),
the algorithm of Rust's ``core::num::dec2flt`` and of the C++ ``fast_float``. A token this does
not resolve (more than 19 significant digits, a spelling other than ``[+-]digits[.digits][e[+-]
digits]``, such as ``nan`` or ``inf``) marks its line, which Python's ``float`` then parses:
every number is the one ``float(token)`` gives, bit for bit (``tests/test_jit.py`` checks this
on 10^5 tokens chosen to test rounding, ties and subnormals among them, and on the text
fixture). :func:`lcfact.io.colmap.parse.bulk_numbers` picks this or
numpy.
"""

from __future__ import annotations

import math

import numpy as np

from lcfact.kernels.native import helper, kernel
from lcfact.types import F64, I64

SMALLEST_POWER = -342
"""Below 10^-342 every w 10^q rounds to zero."""
LARGEST_POWER = 308
"""Above 10^308 every w 10^q (w > 0) rounds to infinity."""


def _powers_of_five() -> np.ndarray:
    """5^q for q = -342..308, each the 128 most significant bits of its binary expansion (the
    leading bit set), as (high, low) 64-bit words, shape (651, 2): truncated for q >= 0,
    ``floor(2^b / 5^-q) + 1`` (then truncated) for q < 0, as the algorithm's proof requires."""
    rows = []
    for q in range(SMALLEST_POWER, LARGEST_POWER + 1):
        if q < 0:
            p = 5 ** -q
            z = p.bit_length() if p & (p - 1) else p.bit_length() - 1  # smallest z: 2^z >= p
            c = (1 << (z + 127 if q >= -27 else 2 * z + 128)) // p + 1
        else:
            c = 5 ** q
            c <<= max(0, 128 - c.bit_length())
        c >>= max(0, c.bit_length() - 128)
        rows.append((c >> 64, c & ((1 << 64) - 1)))
    return np.array(rows, dtype=np.uint64)


POWERS = _powers_of_five()
TENS = np.array([10.0 ** k for k in range(23)])
"""10^0..10^22: exact doubles."""


@helper(inline=True)
def _multiply(a: np.uint64, b: np.uint64) -> tuple[np.uint64, np.uint64]:
    """The 128-bit product of two 64-bit words: (low, high)."""
    s32 = np.uint64(32)
    m32 = np.uint64(0xFFFFFFFF)
    a_lo, a_hi = a & m32, a >> s32
    b_lo, b_hi = b & m32, b >> s32
    p0 = a_lo * b_lo
    p1 = a_lo * b_hi
    p2 = a_hi * b_lo
    p3 = a_hi * b_hi
    mid = (p0 >> s32) + (p1 & m32) + (p2 & m32)
    low = (p0 & m32) | (mid << s32)
    high = p3 + (p1 >> s32) + (p2 >> s32) + (mid >> s32)
    return low, high


@helper(inline=True)
def _leading_zeros(w: np.uint64) -> int:
    n = 0
    for shift in (32, 16, 8, 4, 2, 1):
        if w >> np.uint64(64 - shift) == np.uint64(0):
            w = w << np.uint64(shift)
            n += shift
    return n


@helper(inline=True)
def _nearest(q: int, w: np.uint64, powers: np.ndarray) -> tuple[bool, float]:
    """The double nearest ``w 10^q`` (ties to even), w > 0; False where the 128-bit product
    cannot decide (never, by Mushtak and Lemire's proof; kept as the fallback Rust's
    implementation keeps)."""
    one = np.uint64(1)
    if w < np.uint64(1 << 53) and -22 <= q <= 22:  # w and 10^|q| exact: one rounding (Clinger)
        return True, float(w) * TENS[q] if q >= 0 else float(w) / TENS[-q]
    if q < SMALLEST_POWER:
        return True, 0.0
    if q > LARGEST_POWER:
        return True, math.inf
    lz = _leading_zeros(w)
    w = w << np.uint64(lz)
    index = q - SMALLEST_POWER
    low, high = _multiply(w, powers[index, 0])
    mask = np.uint64(0x1FF)  # the 64 - (52 + 3) bits below the ones the result needs
    if high & mask == mask:  # they may carry: the next 64 bits of 5^q decide
        _, second = _multiply(w, powers[index, 1])
        low = low + second
        if second > low:
            high = high + one
    if low == np.uint64(0xFFFFFFFFFFFFFFFF) and not -27 <= q <= 55:
        return False, 0.0
    upper = int(high >> np.uint64(63))
    shift = np.uint64(upper + 64 - 52 - 3)
    mantissa = high >> shift
    power2 = (((152170 + 65536) * q) >> 16) + 63 + upper - lz + 1023
    if power2 <= 0:  # subnormal, or zero: mantissa 2^-1074
        if -power2 + 1 >= 64:
            return True, 0.0
        mantissa = mantissa >> np.uint64(-power2 + 1)
        mantissa = (mantissa + (mantissa & one)) >> one
        return True, math.ldexp(float(mantissa), -1074)
    if (low <= one and -4 <= q <= 23 and mantissa & np.uint64(3) == one
            and mantissa << shift == high):  # exactly halfway: round to even, down
        mantissa = mantissa & ~one
    mantissa = (mantissa + (mantissa & one)) >> one
    if mantissa >= (np.uint64(2) << np.uint64(52)):
        mantissa = one << np.uint64(52)
        power2 += 1
    if power2 >= 0x7FF:
        return True, math.inf
    # mantissa (53 bits, the leading one included) 2^(power2 - 1023 - 52): exact
    return True, math.ldexp(float(mantissa), power2 - 1075)


@helper(inline=True)
def _token(data: np.ndarray, a: int, b: int, powers: np.ndarray) -> tuple[bool, float]:
    """The double that ``data[a:b]`` spells, if it is
    ``[+-]digits[.digits][(e|E)[+-]digits]`` with at most 19 significant digits."""
    negative = data[a] == 45  # '-'
    i = a + (1 if data[a] == 45 or data[a] == 43 else 0)
    w = np.uint64(0)
    digits = 0  # significant digits (after leading zeros)
    any_digit = False
    exponent = 0
    ten = np.uint64(10)
    while i < b and 48 <= data[i] <= 57:
        any_digit = True
        if digits or data[i] != 48:
            w = w * ten + np.uint64(data[i] - 48)
            digits += 1
        i += 1
    if i < b and data[i] == 46:  # '.'
        i += 1
        while i < b and 48 <= data[i] <= 57:
            any_digit = True
            if digits or data[i] != 48:
                w = w * ten + np.uint64(data[i] - 48)
                digits += 1
            exponent -= 1
            i += 1
    if not any_digit or digits > 19:
        return False, 0.0
    if i < b and (data[i] == 101 or data[i] == 69):  # 'e', 'E'
        i += 1
        sign = 1
        if i < b and (data[i] == 45 or data[i] == 43):
            sign = -1 if data[i] == 45 else 1
            i += 1
        if i == b:
            return False, 0.0
        e = 0
        while i < b and 48 <= data[i] <= 57:
            e = e * 10 + int(data[i] - 48)
            if e >= 100000:  # Python's float decides (leading zeros may offset it)
                return False, 0.0
            i += 1
        exponent += sign * e
    if i != b:
        return False, 0.0
    value = 0.0
    if w != np.uint64(0):
        ok, value = _nearest(exponent, w, powers)
        if not ok:
            return False, 0.0
    return True, -value if negative else value


@kernel("u1[:] i8[:] i8[:] i8[:]!", returns="i8", over=1)
def _counts(start: int, stop: int, data: np.ndarray, starts: np.ndarray, ends: np.ndarray,
            counts: np.ndarray) -> int:
    """Tokens of each line (``data[starts[l]:ends[l]]``) into ``counts``; returns how many
    lines have a space before their first token or two spaces in a row."""
    bad = 0
    for line in range(start, stop):
        a, b = starts[line], ends[line]
        n = 0
        gap = True  # at a line's start, or after a space
        for i in range(a, b):
            if data[i] == 32:
                if gap:
                    bad += 1
                    break
                gap = True
            elif gap:
                gap = False
                n += 1
        counts[line] = n
    return bad


@kernel("u1[:] i8[:] i8[:] i8[:] u8[:,:] f8[:]! b1[:]!", over=1)
def _parse(start: int, stop: int, data: np.ndarray, starts: np.ndarray, ends: np.ndarray,
           offsets: np.ndarray, powers: np.ndarray, out: np.ndarray,
           unresolved: np.ndarray) -> None:
    """Each line's tokens into ``out[offsets[l]:offsets[l + 1]]``; ``unresolved[l]`` set
    where a token of line l is not one :func:`_token` reads."""
    for line in range(start, stop):
        a, b = starts[line], ends[line]
        k = offsets[line]
        i = a
        while i < b:
            j = i
            while j < b and data[j] != 32:
                j += 1
            ok, value = _token(data, i, j, powers)
            if not ok:
                unresolved[line] = True
                break
            out[k] = value
            k += 1
            i = j + 1


def numbers(lines: list[str]) -> tuple[F64, I64] | None:
    """The numbers of lines whose tokens are separated by single spaces (one trailing space
    allowed) and their count per line, as :func:`lcfact.io.colmap.parse.bulk_numbers`;
    None where the spacing differs or a token is not a number."""
    if not lines:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    data = np.frombuffer("\n".join(lines).encode("utf-8", "surrogatepass"), dtype=np.uint8)
    breaks = np.flatnonzero(data == 10)
    if len(breaks) != len(lines) - 1:  # a line break inside a line: not one of COLMAP's
        return None
    starts = np.concatenate([[0], breaks + 1]).astype(np.int64)
    ends = np.concatenate([breaks, [len(data)]]).astype(np.int64)
    counts = np.empty(len(starts), dtype=np.int64)
    if _counts(len(starts), data, starts, ends, counts):
        return None
    offsets = np.concatenate([[0], np.cumsum(counts)])
    out = np.empty(int(offsets[-1]), dtype=np.float64)
    unresolved = np.zeros(len(starts), dtype=np.bool_)
    _parse(len(starts), data, starts, ends, offsets, POWERS, out, unresolved)
    for line in np.flatnonzero(unresolved).tolist():
        try:
            out[offsets[line]:offsets[line + 1]] = [float(t) for t in lines[line].split(" ")
                                                    if t]
        except ValueError:
            return None
    return out, counts
