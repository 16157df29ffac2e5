"""numpy's PCG64 generator stepped inside compiled (numba) code, output for output.

The generator is a 128-bit linear congruential state (state ← state · M + inc mod 2¹²⁸)
with an XSL-RR output. The state and increment travel as four uint64 words ``pcg`` =
(state lo, state hi, inc lo, inc hi); :func:`mad128` does the 128-bit arithmetic in
one LLVM ``i128`` multiply-add (the CPU's 64 × 64 → 128 multiply), so stepping the
generator costs a few instructions. :func:`advance` jumps it ahead by any count
(O'Neill's ``pcg_advance_lcg_128``): :func:`raw_into` fills a buffer in independent
lanes, each started by a jump, whose steps the CPU overlaps; the outputs are the same
as one generator stepped in order.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from numpy.typing import NDArray

_U32 = np.uint64(0xFFFFFFFF)
MULT_LO = np.uint64(0x4385DF649FCCF645)  # PCG's 128-bit default multiplier, low word
MULT_HI = np.uint64(0x2360ED051FC65DA4)  # and high word
DOUBLE_UNIT = 1.0 / 9007199254740992.0  # 2**-53
FLOAT_UNIT = 1.0 / 16777216.0  # 2**-24
LANES = 4  # independent generator lanes of raw_into


@intrinsic
def mad128(typingctx, a_lo, a_hi, b_lo, b_hi, c_lo, c_hi):  # noqa: ANN001, ANN201, ARG001
    """a · b + c mod 2¹²⁸ of three 128-bit numbers given as (low, high) uint64 words:
    (low, high) of the result."""
    u64 = types.uint64
    sig = types.UniTuple(u64, 2)(u64, u64, u64, u64, u64, u64)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        i64, i128 = ir.IntType(64), ir.IntType(128)
        sixty_four = ir.Constant(i128, 64)

        def join(lo, hi):  # noqa: ANN001, ANN202
            return builder.or_(
                builder.zext(lo, i128), builder.shl(builder.zext(hi, i128), sixty_four)
            )

        a, b, c = join(args[0], args[1]), join(args[2], args[3]), join(args[4], args[5])
        r = builder.add(builder.mul(a, b), c)
        lo = builder.trunc(r, i64)
        hi = builder.trunc(builder.lshr(r, sixty_four), i64)
        return context.make_tuple(builder, signature.return_type, (lo, hi))

    return sig, codegen


@njit(cache=True, inline="always", error_model="numpy")
def output(lo: np.uint64, hi: np.uint64) -> np.uint64:
    """PCG64's XSL-RR output of the state (lo, hi)."""
    word = hi ^ lo
    rot = hi >> np.uint64(58)
    return (word >> rot) | (word << ((np.uint64(64) - rot) & np.uint64(63)))


@njit(cache=True, inline="always", error_model="numpy")
def pcg64_next(pcg: NDArray) -> np.uint64:
    """numpy's ``pcg64_random_r``: step the state in ``pcg``, return the new state's
    output."""
    lo, hi = mad128(pcg[0], pcg[1], MULT_LO, MULT_HI, pcg[2], pcg[3])
    pcg[0], pcg[1] = lo, hi
    return output(lo, hi)


@njit(cache=True, error_model="numpy")
def advance(
    lo: np.uint64, hi: np.uint64, inc_lo: np.uint64, inc_hi: np.uint64, delta: int
) -> tuple:
    """The state (lo, hi) after ``delta`` >= 0 steps, in O(log delta) multiplies."""
    zero, one = np.uint64(0), np.uint64(1)
    acc_m_lo, acc_m_hi, acc_p_lo, acc_p_hi = one, zero, zero, zero
    cur_m_lo, cur_m_hi, cur_p_lo, cur_p_hi = MULT_LO, MULT_HI, inc_lo, inc_hi
    while delta > 0:
        if delta & 1:
            acc_m_lo, acc_m_hi = mad128(acc_m_lo, acc_m_hi, cur_m_lo, cur_m_hi, zero, zero)
            acc_p_lo, acc_p_hi = mad128(acc_p_lo, acc_p_hi, cur_m_lo, cur_m_hi, cur_p_lo, cur_p_hi)
        # cur_plus ← (cur_mult + 1) · cur_plus, then cur_mult ← cur_mult²
        m1_lo, m1_hi = mad128(cur_m_lo, cur_m_hi, one, zero, one, zero)
        cur_p_lo, cur_p_hi = mad128(m1_lo, m1_hi, cur_p_lo, cur_p_hi, zero, zero)
        cur_m_lo, cur_m_hi = mad128(cur_m_lo, cur_m_hi, cur_m_lo, cur_m_hi, zero, zero)
        delta >>= 1
    return mad128(acc_m_lo, acc_m_hi, lo, hi, acc_p_lo, acc_p_hi)


@njit(cache=True, error_model="numpy")
def raw_into(pcg: NDArray, out: NDArray) -> None:
    """The next ``len(out)`` raw 64-bit outputs of the generator ``pcg`` into ``out``
    (uint64), and ``pcg`` stepped past them: :data:`LANES` contiguous quarters, each
    lane started by :func:`advance`, stepped side by side (the rest one by one)."""
    n = out.shape[0]
    inc_lo, inc_hi = pcg[2], pcg[3]
    seg = n // LANES
    lo0, hi0 = pcg[0], pcg[1]
    lo1, hi1 = advance(lo0, hi0, inc_lo, inc_hi, seg)
    lo2, hi2 = advance(lo0, hi0, inc_lo, inc_hi, 2 * seg)
    lo3, hi3 = advance(lo0, hi0, inc_lo, inc_hi, 3 * seg)
    for s in range(seg):
        lo0, hi0 = mad128(lo0, hi0, MULT_LO, MULT_HI, inc_lo, inc_hi)
        lo1, hi1 = mad128(lo1, hi1, MULT_LO, MULT_HI, inc_lo, inc_hi)
        lo2, hi2 = mad128(lo2, hi2, MULT_LO, MULT_HI, inc_lo, inc_hi)
        lo3, hi3 = mad128(lo3, hi3, MULT_LO, MULT_HI, inc_lo, inc_hi)
        out[s] = output(lo0, hi0)
        out[seg + s] = output(lo1, hi1)
        out[2 * seg + s] = output(lo2, hi2)
        out[3 * seg + s] = output(lo3, hi3)
    for q in range(LANES * seg, n):
        lo3, hi3 = mad128(lo3, hi3, MULT_LO, MULT_HI, inc_lo, inc_hi)
        out[q] = output(lo3, hi3)
    pcg[0], pcg[1] = lo3, hi3


@njit(cache=True, inline="always", error_model="numpy")
def to_double(u: np.uint64) -> float:
    """numpy's ``random()`` double of a raw output: (u >> 11) · 2⁻⁵³."""
    return float(u >> np.uint64(11)) * DOUBLE_UNIT


@njit(cache=True, inline="always", error_model="numpy")
def to_float32(word: np.uint64) -> np.float32:
    """numpy's ``random(dtype=float32)`` of a 32-bit word: (w >> 8) · 2⁻²⁴."""
    return np.float32(float(word >> np.uint64(8)) * FLOAT_UNIT)


@njit(cache=True, error_model="numpy")
def uniform(pcg: NDArray, out: NDArray) -> None:
    """numpy's ``random()`` doubles from the generator ``pcg`` into ``out``."""
    for q in range(out.shape[0]):
        out[q] = to_double(pcg64_next(pcg))


@njit(cache=True, error_model="numpy")
def uniform_f32(pcg: NDArray, carry: NDArray, out: NDArray) -> None:
    """numpy's ``random(dtype=float32)`` from the generator ``pcg``: each 64-bit output
    gives its low word, then (buffered in ``carry`` = (has_uint32, uinteger), as the
    generator buffers it) its high word."""
    for q in range(out.shape[0]):
        if carry[0]:
            word = np.uint64(carry[1])
            carry[0] = 0
        else:
            u = pcg64_next(pcg)
            word = u & _U32
            carry[0], carry[1] = 1, np.int64(u >> np.uint64(32))
        out[q] = to_float32(word)
