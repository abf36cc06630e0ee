"""The CRC-64 of OpenIGTLink message bodies, vectorised with numpy for images.

OpenIGTLink protects each body with the ECMA-182 CRC-64 (generator ``0x42F0E1EBA9EA3693``, initial value
0, no reflection, no final XOR: the OpenIGTLink header specification and ``igtl_util.c``), the function
pyigtl builds with ``crcmod.mkCrcFun(0x142F0E1EBA9EA3693, rev=False, initCrc=0, xorOut=0)``. crcmod's
pure-Python fallback (used when its C extension was not built) costs 24 ms per 640x480 grey frame here;
its C extension holds the GIL for the whole buffer (5.6 ms for 1280x720 RGB here, stalling every other
thread of the receiver). :func:`crc64` therefore runs large buffers through numpy, which releases the GIL:

The CRC is linear over GF(2). With ``crc(M) = M(x) x^64 mod P`` (init 0, no final XOR), a message cut
into chunks ``M = C_0 || ... || C_{N-1}`` of ``L`` bytes has ``crc(M) = sum_i crc(C_i) x^(8L(N-1-i))``, and
``crc(C) = sum_j b_j x^(8(L-1-j)+64)``: one table lookup per byte (a table per byte position, gathered with
``numpy.take``) and an XOR reduction per chunk. The chunk CRCs are combined the same way, 32 at a time
(each value's 8 bytes are again positions of a table), until one value is left. Leading zero bytes do not
change a CRC whose initial value is 0, so a short first chunk is padded in front.

Small bodies (transforms, status messages) go through crcmod's C function when it exists, else a
byte-at-a-time table in Python (:func:`numpy_min_bytes` gives the measured crossover); :func:`crc64_path`
says which path a size takes.
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError

__all__ = ["POLY", "crc64", "crc64_path", "numpy_min_bytes"]

#: The ECMA-182 generator polynomial (x^64 implied).
POLY = 0x42F0E1EBA9EA3693
_M64 = (1 << 64) - 1
_L = 128  # bytes per first-level chunk
_B = 32  # values combined per higher level
_ROWS = (1 << 16) // _L  # first-level chunks gathered per block (keeps temporaries in cache)

try:  # crcmod's C extension, built when crcmod was installed with a compiler at hand
    import crcmod
    import crcmod._crcfunext  # noqa: F401

    _crcmod_c = crcmod.mkCrcFun(0x1_0000_0000_0000_0000 | POLY, rev=False, initCrc=0, xorOut=0)
    _HAS_CRCMOD_C = True
except ImportError:
    _HAS_CRCMOD_C = False


def numpy_min_bytes() -> int:
    """Bodies of at least this many bytes take the numpy path. Measured per call here: numpy 10 us at
    512 bytes and 25 us at 8 KiB, crcmod's C loop 1.2 us and 16 us, the Python loop 33 us and 540 us;
    above 16 KiB the C loop's hold on the GIL starts to matter more than its speed."""
    return 16384 if _HAS_CRCMOD_C else 256


def _times_x(a: int, k: int = 1) -> int:
    """``a * x^k mod P`` for a 64-bit polynomial ``a`` (shift and reduce ``k`` times)."""
    for _ in range(k):
        a = ((a << 1) & _M64) ^ POLY if a >> 63 else a << 1
    return a


def _mulmod(a: int, b: int) -> int:
    """``a * b mod P`` (carry-less multiplication of 64-bit polynomials)."""
    r = 0
    while b:
        if b & 1:
            r ^= a
        b >>= 1
        a = _times_x(a)
    return r


def _byte_tables(weights: list[int]) -> np.ndarray:
    """``T[p, v] = v(x) * w_p mod P`` (P positions, 256 byte values) for weights ``w_p = x^e_p mod P``."""
    basis = np.array([[_times_x(w, bit) for bit in range(8)] for w in weights], np.uint64)
    v = np.arange(256)
    table = np.zeros((len(weights), 256), np.uint64)
    for bit in range(8):
        table ^= np.where(((v >> bit) & 1).astype(bool)[None, :], basis[:, bit : bit + 1], np.uint64(0))
    return table


def _first_level_table() -> np.ndarray:
    w, weights = _times_x(1, 64), []
    for _ in range(_L):  # position L-1 weighs x^64; each position before it x^8 more
        weights.append(w)
        w = _times_x(w, 8)
    return _byte_tables(weights[::-1])


_TABLE1 = _first_level_table().ravel()
_OFFSETS1 = (np.arange(_L) * 256).astype(np.intp)
_OFFSETS2 = (np.arange(8 * _B) * 256).astype(np.intp)
_LEVELS: dict[int, np.ndarray] = {}  # stride (bytes) -> flattened table of a combining level


def _level_table(stride: int) -> np.ndarray:
    """Table of a combining level whose values are CRCs of ``stride``-byte pieces: value ``j`` of a group
    of ``B`` weighs ``x^(8 stride (B-1-j))``, its byte ``b`` (most significant first) ``x^(8(7-b))`` more."""
    table = _LEVELS.get(stride)
    if table is None:
        step, w, weights = _pow_x(8 * stride), 1, []
        for _ in range(_B):  # from the group's last value backwards
            weights.extend(_times_x(w, 8 * (7 - b)) for b in range(7, -1, -1))
            w = _mulmod(w, step)
        table = _byte_tables(weights[::-1]).ravel()
        _LEVELS[stride] = table
    return table


def _pow_x(e: int) -> int:
    """``x^e mod P`` by square and multiply."""
    r, base = 1, 2
    while e:
        if e & 1:
            r = _mulmod(r, base)
        base = _mulmod(base, base)
        e >>= 1
    return r


def _gather_xor(rows: np.ndarray, table: np.ndarray, offsets: np.ndarray, out: np.ndarray) -> None:
    """``out[g] = XOR_p table[offsets[p] + rows[g, p]]``, in blocks of :data:`_ROWS` rows."""
    n = len(rows)
    idx = np.empty((min(_ROWS, n), rows.shape[1]), np.intp)
    vals = np.empty(idx.shape, np.uint64)
    for s in range(0, n, _ROWS):
        part = rows[s : s + _ROWS]
        i, v = idx[: len(part)], vals[: len(part)]
        np.add(part, offsets, out=i)
        np.take(table, i, out=v)
        np.bitwise_xor.reduce(v, axis=1, out=out[s : s + len(part)])


def _crc64_numpy(data) -> int:
    a = np.frombuffer(data, np.uint8)
    if len(a) == 0:
        return 0
    head = len(a) % _L
    rows = a[head:].reshape(-1, _L)
    c = np.empty(len(rows) + (1 if head else 0), np.uint64)
    if head:  # the short first chunk, padded in front with zeros
        first = np.zeros((1, _L), np.uint8)
        first[0, _L - head :] = a[:head]
        _gather_xor(first, _TABLE1, _OFFSETS1, c[:1])
    _gather_xor(rows, _TABLE1, _OFFSETS1, c[1:] if head else c)
    stride = _L
    while len(c) > 1:
        pad = (-len(c)) % _B
        if pad:
            c = np.concatenate([np.zeros(pad, np.uint64), c])
        rows = c.astype(">u8").view(np.uint8).reshape(-1, 8 * _B)
        c = np.empty(len(rows), np.uint64)
        _gather_xor(rows, _level_table(stride), _OFFSETS2, c)
        stride *= _B
    return int(c[0])


def _byte_table() -> list[int]:
    return [_times_x(v << 56, 8) for v in range(256)]


_TABLE0 = _byte_table()


def _crc64_python(data) -> int:
    crc, table = 0, _TABLE0
    for b in bytes(data):
        crc = table[(crc >> 56) ^ b] ^ ((crc << 8) & _M64)
    return crc


def crc64_path(n_bytes: int) -> str:
    """The implementation :func:`crc64` uses for a body of ``n_bytes``: ``"numpy"``, ``"crcmod"`` (the C
    extension) or ``"python"``."""
    if n_bytes >= numpy_min_bytes():
        return "numpy"
    return "crcmod" if _HAS_CRCMOD_C else "python"


def crc64(data, *, path: str | None = None) -> int:
    """The OpenIGTLink CRC-64 (ECMA-182, init 0, no reflection, no final XOR) of ``data``.

    Parameters
    ----------
    data : bytes-like
        A message body (bytes, bytearray, memoryview or a contiguous uint8 array).
    path : {None, "numpy", "crcmod", "python"}
        The implementation; None: :func:`crc64_path` of the size (the others are for tests and
        benchmarks; ``"crcmod"`` needs crcmod's C extension).

    Returns
    -------
    int
        The 64-bit CRC, as the header's ``CRC64`` field carries it.
    """
    n = data.nbytes if isinstance(data, memoryview) else len(data)
    path = crc64_path(n) if path is None else path
    if path == "numpy":
        return _crc64_numpy(data)
    if path == "crcmod" and _HAS_CRCMOD_C:
        return _crcmod_c(bytes(data))
    if path == "python":
        return _crc64_python(data)
    raise InputError(
        f"path must be None, 'numpy', 'python' or (with crcmod's C extension built) 'crcmod'; got {path!r}"
    )
