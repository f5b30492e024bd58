"""CSV text as Python writes it, from rows or from arrays; no ROS import.

Each float is repr(float), each integer str(int) (format_row). write_table writes an array
as write_rows writes its rows, the floats formatted by compiled code (repr's digits found as
Ryu finds them), so a long run's table is written at array speed, byte for byte the same.
"""
from __future__ import annotations

import os

import numpy as np

from wip_core.dynamics.kernel import njit


def format_row(row) -> str:
    return ",".join(str(v) if isinstance(v, int) else repr(float(v)) for v in row)


def _format_column(values) -> list[str]:
    """format_row's text of one column's values (a list)."""
    if all(type(v) is float for v in values):
        return list(map(float.__repr__, values))
    return [str(v) if isinstance(v, int) else repr(float(v)) for v in values]


def _write_columns(path: str, header, columns: list[list[str]]) -> None:
    with _open_csv(path, header) as fh:
        rows = list(map(",".join, zip(*columns)))
        for k in range(0, len(rows), CHUNK_ROWS):
            fh.write(("\n".join(rows[k:k + CHUNK_ROWS]) + "\n").encode("ascii"))


def _open_csv(path: str, header):
    """Open path for the CSV's bytes (created with its folder) and write the header."""
    folder = os.path.dirname(path)
    if folder:
        os.makedirs(folder, exist_ok=True)
    fh = open(path, "wb")
    fh.write((",".join(header) + "\n").encode("ascii"))
    return fh


CHUNK_ROWS = 16384       # rows joined per write: bounded memory, few system calls


def write_rows(path: str, header, rows) -> None:
    """Write the rows (tuples, format_row's text) under header, creating the file's folder."""
    rows = list(rows)
    if not rows:
        _write_columns(path, header, [[] for _ in header])
        return
    _write_columns(path, header, [_format_column(list(c)) for c in zip(*rows)])


def write_table(path: str, header, table, int_columns=()) -> None:
    """Write a float array (rows x header) as write_rows writes the same rows.

    The columns int_columns hold integers (written as str(int), the others as repr(float)).
    A column whose bits equal an earlier one's is copied from it, a constant one is formatted
    once; the others are formatted by compiled code (``_csv_chunk``: repr's text, its digits
    found as Ryu finds them), or, with numba's compiler switched off, by repr itself.
    """
    table = np.ascontiguousarray(table, dtype=float)
    if not hasattr(_csv_chunk, "py_func"):
        # numba's compiler is off: its uint64 arithmetic would run value by value.
        write_rows(path, header, _table_rows(table, int_columns))
        return
    n, ncol = table.shape
    bits = table.view(np.uint64)
    int_index = {j: k for k, j in enumerate(int_columns)}
    ints = table[:, list(int_columns)].astype(np.int64)
    kind = np.full(ncol, _FLOAT, np.int64)
    ref = np.zeros(ncol, np.int64)
    width = np.full(ncol, _FLOAT_WIDTH, np.int64)
    texts: list[bytes] = []
    text_off = np.zeros(ncol + 1, np.int64)
    done: dict[tuple, list[int]] = {}
    step = max(1, n // 64)
    for j in range(ncol):
        is_int = j in int_index
        # A sample of the column finds the candidates, compared whole below.
        key = (is_int, bits[::step, j].tobytes())
        same = [i for i in done.get(key, ()) if np.array_equal(bits[:, i], bits[:, j])]
        text = b""
        if same:
            kind[j], ref[j], width[j] = _SAME, same[0], width[same[0]]
        elif n and np.all(bits[:, j] == bits[0, j]):
            v = int(ints[0, int_index[j]]) if is_int else float(table[0, j])
            text = (str(v) if is_int else repr(v)).encode("ascii")
            kind[j], width[j] = _CONST, len(text)
        elif is_int:
            kind[j], ref[j], width[j] = _INT, int_index[j], _INT_WIDTH
        done.setdefault(key, []).append(j)
        texts.append(text)
        text_off[j + 1] = text_off[j] + len(text)
    chars = np.frombuffer(b"".join(texts) or b" ", np.uint8)
    chunk = min(n, CHUNK_ROWS)
    buf = np.empty(chunk * int(width.sum() + ncol), np.uint8)
    with _open_csv(path, header) as fh:
        for r0 in range(0, n, chunk):
            end = _csv_chunk(bits, ints, kind, ref, chars, text_off, r0, min(n, r0 + chunk), buf)
            fh.write(memoryview(buf)[:end])


def _table_rows(table, int_columns) -> list[tuple]:
    cols = [table[:, j].tolist() for j in range(table.shape[1])]
    for j in int_columns:
        cols[j] = table[:, j].astype(np.int64).tolist()
    return list(zip(*cols))


# -- repr(float) compiled ------------------------------------------------------------------------
#
# repr's digits are the shortest that read back to the same float, the nearest of them to it
# (David Gay's dtoa, mode 0); Ryu (Ulf Adams, PLDI 2018) finds the same ones with 64-bit
# integers and a table of powers of five. ``_put_float`` is Ryu's d2s (its 64-bit-only
# multiplication) with repr's layout: fixed notation for a decimal exponent in [-4, 16), else
# d.ddde+XX. test_fastloop.py compares it with repr on random bit patterns and edge values.

_FLOAT, _INT, _SAME, _CONST = 0, 1, 2, 3
_FLOAT_WIDTH = 24                   # '-2.2250738585072014e-308'
_INT_WIDTH = 20                     # '-9223372036854775808'
_POW5_INV_BITS = 125
_POW5_BITS = 125


def _pow5_tables() -> tuple[np.ndarray, np.ndarray]:
    """Ryu's DOUBLE_POW5_INV_SPLIT and DOUBLE_POW5_SPLIT as (low, high) 64-bit halves."""
    low = (1 << 64) - 1
    inv = np.zeros((342, 2), np.uint64)
    for i in range(342):
        p5 = 5 ** i
        v = (1 << (p5.bit_length() - 1 + _POW5_INV_BITS)) // p5 + 1
        inv[i, 0], inv[i, 1] = v & low, v >> 64
    fwd = np.zeros((326, 2), np.uint64)
    for i in range(326):
        p5 = 5 ** i
        shift = p5.bit_length() - _POW5_BITS
        v = p5 >> shift if shift >= 0 else p5 << -shift
        fwd[i, 0], fwd[i, 1] = v & low, v >> 64
    return inv, fwd


_POW5_INV, _POW5 = _pow5_tables()
_POW10 = np.array([10 ** k for k in range(19)], np.int64)
_DIGIT_PAIRS = np.frombuffer("".join(f"{k:02d}" for k in range(100)).encode(), np.uint8)
# Typed constants: numba makes uint64 mixed with an int literal a float.
_U0, _U1, _U2, _U4 = np.uint64(0), np.uint64(1), np.uint64(2), np.uint64(4)
_U32, _M32 = np.uint64(32), np.uint64(0xFFFFFFFF)
_MANT = np.uint64((1 << 52) - 1)
_HIDDEN = np.uint64(1 << 52)


@njit(cache=True)
def _umul128_hi_lo(a, b):
    """(high, low) 64-bit halves of the 128-bit product a*b (uint64)."""
    a_lo, a_hi = a & _M32, a >> _U32
    b_lo, b_hi = b & _M32, b >> _U32
    b00 = a_lo * b_lo
    b01 = a_lo * b_hi
    b10 = a_hi * b_lo
    b11 = a_hi * b_hi
    mid1 = b10 + (b00 >> _U32)
    mid2 = b01 + (mid1 & _M32)
    return b11 + (mid1 >> _U32) + (mid2 >> _U32), ((mid2 & _M32) << _U32) | (b00 & _M32)


@njit(cache=True)
def _mul_shift(m, lo, hi, j):
    """Floor of m * (hi*2^64 + lo) / 2^j for m < 2^55 and 64 < j < 128 (Ryu's mulShift64)."""
    high0, _ = _umul128_hi_lo(m, lo)
    high1, low1 = _umul128_hi_lo(m, hi)
    s = high0 + low1
    if s < high0:
        high1 += _U1
    d = np.uint64(j - 64)
    return np.int64((high1 << (np.uint64(64) - d)) | (s >> d))


@njit(cache=True)
def _pow5_factor(v):
    count = 0
    while v > 0 and v % 5 == 0:
        v //= 5
        count += 1
    return count


@njit(cache=True)
def _pow5_bits(e):
    return ((e * 1217359) >> 19) + 1


@njit(cache=True)
def _shortest(ieee_m, ieee_e):
    """Ryu's d2d: (digits, exponent) with value = digits * 10^exponent, digits shortest."""
    if ieee_e == 0:
        e2 = 1 - 1023 - 52 - 2
        m2 = ieee_m
    else:
        e2 = ieee_e - 1023 - 52 - 2
        m2 = ieee_m | _HIDDEN
    even = (m2 & _U1) == _U0
    mv = np.int64(m2) * 4
    mm_shift = 1 if (ieee_m != _U0 or ieee_e <= 1) else 0
    m4 = m2 * _U4
    vm_tz = False
    vr_tz = False
    if e2 >= 0:
        q = ((e2 * 78913) >> 18) - (1 if e2 > 3 else 0)
        e10 = q
        j = -e2 + q + _POW5_INV_BITS + _pow5_bits(q) - 1
        lo, hi = _POW5_INV[q, 0], _POW5_INV[q, 1]
        vr = _mul_shift(m4, lo, hi, j)
        vp = _mul_shift(m4 + _U2, lo, hi, j)
        vm = _mul_shift(m4 - _U1 - np.uint64(mm_shift), lo, hi, j)
        if q <= 21:
            # At most one of mv, mp, mm is a multiple of 5.
            if mv % 5 == 0:
                vr_tz = _pow5_factor(mv) >= q
            elif even:
                vm_tz = _pow5_factor(mv - 1 - mm_shift) >= q
            elif _pow5_factor(mv + 2) >= q:
                vp -= 1
    else:
        q = ((-e2 * 732923) >> 20) - (1 if -e2 > 1 else 0)
        e10 = q + e2
        i = -e2 - q
        j = q - (_pow5_bits(i) - _POW5_BITS)
        lo, hi = _POW5[i, 0], _POW5[i, 1]
        vr = _mul_shift(m4, lo, hi, j)
        vp = _mul_shift(m4 + _U2, lo, hi, j)
        vm = _mul_shift(m4 - _U1 - np.uint64(mm_shift), lo, hi, j)
        if q <= 1:
            # mv = 4*m2 has at least two trailing zero bits.
            vr_tz = True
            if even:
                vm_tz = mm_shift == 1
            else:
                vp -= 1
        elif q < 63:
            vr_tz = (mv & ((1 << q) - 1)) == 0
    removed = 0
    last = 0
    if vm_tz or vr_tz:
        while vp // 10 > vm // 10:
            vm_tz = vm_tz and vm % 10 == 0
            vr_tz = vr_tz and last == 0
            last = vr % 10
            vr //= 10
            vp //= 10
            vm //= 10
            removed += 1
        if vm_tz:
            while vm % 10 == 0:
                vr_tz = vr_tz and last == 0
                last = vr % 10
                vr //= 10
                vp //= 10
                vm //= 10
                removed += 1
        if vr_tz and last == 5 and vr % 2 == 0:
            last = 4             # exactly halfway: round to even
        up = (vr == vm and (not even or not vm_tz)) or last >= 5
    else:
        up = False
        if vp // 100 > vm // 100:
            # Two digits at once: the most common first step.
            up = vr % 100 >= 50
            vr //= 100
            vp //= 100
            vm //= 100
            removed += 2
        while vp // 10 > vm // 10:
            up = vr % 10 >= 5
            vr //= 10
            vp //= 10
            vm //= 10
            removed += 1
        up = up or vr == vm
    return vr + (1 if up else 0), e10 + removed


@njit(cache=True)
def _put_ascii(buf, pos, text):
    for k in range(len(text)):
        buf[pos + k] = ord(text[k])
    return pos + len(text)


@njit(cache=True)
def _put_float(buf, pos, bits):
    """Write repr(the float of these bits) at buf[pos:]; return the end."""
    ieee_m = bits & _MANT
    ieee_e = np.int64((bits >> np.uint64(52)) & np.uint64(0x7FF))
    negative = (bits >> np.uint64(63)) != _U0
    if ieee_e == 0x7FF and ieee_m != _U0:
        return _put_ascii(buf, pos, "nan")
    if negative:
        buf[pos] = 45
        pos += 1
    if ieee_e == 0x7FF:
        return _put_ascii(buf, pos, "inf")
    if ieee_e == 0 and ieee_m == _U0:
        return _put_ascii(buf, pos, "0.0")
    digits, exp = _shortest(ieee_m, ieee_e)
    n = 17
    while n > 1 and digits < _POW10[n - 1]:
        n -= 1
    point = n + exp               # the value is 0.<digits> * 10^point
    if point <= -4 or point > 16:
        # d[.ddd]e+XX
        end = pos + 1
        if n > 1:
            end += n
            digits = _put_digits(buf, end, digits, n - 1)
            buf[pos + 1] = 46
        buf[pos] = 48 + digits
        buf[end] = 101
        e = point - 1
        buf[end + 1] = 45 if e < 0 else 43
        e = abs(e)
        end += 2
        if e >= 100:
            buf[end] = 48 + e // 100
            end += 1
        _put_digits(buf, end + 2, e, 2)
        return end + 2
    if point <= 0:
        # 0.000ddd
        buf[pos] = 48
        buf[pos + 1] = 46
        for k in range(-point):
            buf[pos + 2 + k] = 48
        end = pos + 2 - point + n
        _put_digits(buf, end, digits, n)
        return end
    if point >= n:
        # ddd000.0
        _put_digits(buf, pos + n, digits, n)
        for k in range(n, point):
            buf[pos + k] = 48
        buf[pos + point] = 46
        buf[pos + point + 1] = 48
        return pos + point + 2
    # dd.ddd
    digits = _put_digits(buf, pos + n + 1, digits, n - point)
    buf[pos + point] = 46
    _put_digits(buf, pos + point, digits, point)
    return pos + n + 1


@njit(cache=True)
def _put_digits(buf, end, v, n):
    """Write the n lowest decimal digits of v (>= 0) to buf[end - n:end]; return the rest."""
    while n >= 2:
        r = v % 100
        v //= 100
        buf[end - 1] = _DIGIT_PAIRS[2 * r + 1]
        buf[end - 2] = _DIGIT_PAIRS[2 * r]
        end -= 2
        n -= 2
    if n:
        buf[end - 1] = 48 + v % 10
        v //= 10
    return v


@njit(cache=True)
def _put_int(buf, pos, v):
    """Write str(v) (an int64) at buf[pos:]; return the end."""
    if v < 0:
        buf[pos] = 45
        pos += 1
        u = np.uint64(-(v + 1)) + _U1       # |v|, also for the most negative int64
    else:
        u = np.uint64(v)
    n = 1
    t = u
    while t >= np.uint64(10):
        t //= np.uint64(10)
        n += 1
    for k in range(n - 1, -1, -1):
        buf[pos + k] = np.uint8(np.uint64(48) + u % np.uint64(10))
        u //= np.uint64(10)
    return pos + n


@njit(cache=True)
def _csv_chunk(bits, ints, kind, ref, text, text_off, r0, r1, buf):
    """Write rows r0..r1-1 of the table as CSV lines into buf; return the bytes written.

    Column j: _FLOAT repr of bits[:, j]; _INT str of ints[:, ref[j]]; _SAME the text of
    column ref[j] < j of the same row; _CONST text[text_off[j]:text_off[j + 1]].
    """
    ncol = kind.size
    start = np.zeros(ncol, np.int64)
    stop = np.zeros(ncol, np.int64)
    pos = 0
    for i in range(r0, r1):
        for j in range(ncol):
            if j:
                buf[pos] = 44
                pos += 1
            first = pos
            k = kind[j]
            if k == _FLOAT:
                pos = _put_float(buf, pos, bits[i, j])
            elif k == _INT:
                pos = _put_int(buf, pos, ints[i, ref[j]])
            elif k == _SAME:
                for c in range(start[ref[j]], stop[ref[j]]):
                    buf[pos] = buf[c]
                    pos += 1
            else:
                for c in range(text_off[j], text_off[j + 1]):
                    buf[pos] = text[c]
                    pos += 1
            start[j] = first
            stop[j] = pos
        buf[pos] = 10
        pos += 1
    return pos
