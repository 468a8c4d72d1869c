"""Fixed-point helpers against numpy's int32/int64 arithmetic and exact rationals; the sine table
against sines computed here in 40-digit decimal arithmetic; table trig against math.sin within its
stated bound."""

from __future__ import annotations

import decimal
import math
from decimal import Decimal
from fractions import Fraction

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from firmware_sim.firmware.fixedpoint import (
    INT32_MAX,
    INT32_MIN,
    SIN_ERROR_BOUND_Q30,
    SIN_TABLE,
    angle_to_turn,
    cos_q30,
    div,
    mul,
    sat16,
    sat32,
    sin_q30,
    wrap32,
    wrap64,
)

SIN_ERROR_BOUND = SIN_ERROR_BOUND_Q30 / 2**30
int32 = st.integers(INT32_MIN, INT32_MAX)
edges = st.sampled_from([INT32_MIN, INT32_MIN + 1, -1, 0, 1, INT32_MAX - 1, INT32_MAX])
i32 = st.one_of(int32, edges)


def decimal_sine_table(bits: int) -> list[int]:
    """round(sin(2πk/2^bits)·2³⁰) by Taylor series in 40-digit decimals, π by Machin's formula: no
    floating point, no libm."""
    with decimal.localcontext() as ctx:
        ctx.prec = 40

        def arctan_inverse(x: int) -> Decimal:  # arctan(1/x) = Σ (−1)^n / ((2n+1) x^(2n+1))
            total, power, n = Decimal(0), Decimal(1) / x, 0
            while power > Decimal(10) ** -45:
                total += (-1) ** n * power / (2 * n + 1)
                power /= x * x
                n += 1
            return total

        pi = 4 * (4 * arctan_inverse(5) - arctan_inverse(239))
        table = []
        for k in range(2**bits + 1):
            x = 2 * pi * k / 2**bits
            x -= 2 * pi * round(x / (2 * pi))  # into [−π, π], where the series converges fast
            term, total, n = x, Decimal(0), 1
            while abs(term) > Decimal(10) ** -45:
                total += term
                term = -term * x * x / ((n + 1) * (n + 2))
                n += 2
            table.append(int((total * 2**30).to_integral_value(rounding=decimal.ROUND_HALF_EVEN)))
        return table


def test_table_is_the_rounded_sine() -> None:
    assert list(SIN_TABLE) == decimal_sine_table(10)
    assert len(SIN_TABLE) == 1025 and SIN_TABLE[256] == 2**30 and SIN_TABLE[1024] == 0


@given(st.integers(-(2**63), 2**63 - 1))
def test_wrap_is_a_c_cast(x: int) -> None:
    assert wrap32(x) == int(np.array(x, dtype=np.int64).astype(np.int32))
    assert wrap64(x) == x


@given(st.integers(-(2**40), 2**40))
def test_saturation(x: int) -> None:
    assert sat32(x) == int(np.clip(x, INT32_MIN, INT32_MAX))
    assert sat16(x) == int(np.clip(x, -(2**15), 2**15 - 1))


@given(i32, i32, st.integers(0, 40))
def test_mul_is_a_64_bit_product_shifted_and_saturated(a: int, b: int, shift: int) -> None:
    product = np.int64(a) * np.int64(b)  # cannot overflow int64 for int32 operands
    expected = int(np.clip(np.right_shift(product, shift), INT32_MIN, INT32_MAX))  # arithmetic shift
    assert mul(a, b, shift) == expected


@given(i32, i32.filter(lambda b: b != 0))
def test_div_truncates_like_c(a: int, b: int) -> None:
    assert div(a, b) == math.trunc(Fraction(a, b))


@given(st.integers(0, 2**32 - 1))
def test_table_sine_within_its_bound(turn: int) -> None:
    angle = 2 * math.pi * turn / 2**32
    assert abs(sin_q30(turn) / 2**30 - math.sin(angle)) <= SIN_ERROR_BOUND
    assert abs(cos_q30(turn) / 2**30 - math.cos(angle)) <= SIN_ERROR_BOUND


@given(st.integers(-(2**31) + 1, 2**31 - 1))
def test_angles_to_turns(angle_q28: int) -> None:
    from firmware_sim.firmware.constants import q

    inv = q(1 / (2 * math.pi), 30)
    angle = angle_q28 / 2**28
    # the constant's rounding adds at most 8 rad × 3e-9 relative to the bound
    assert abs(sin_q30(angle_to_turn(angle_q28, inv)) / 2**30 - math.sin(angle)) <= SIN_ERROR_BOUND + 5e-8


def test_bound_is_tight_enough_to_mean_something() -> None:
    worst = max(
        abs(sin_q30(t) / 2**30 - math.sin(2 * math.pi * t / 2**32)) for t in range(0, 2**32, 2**32 // 100003)
    )
    assert SIN_ERROR_BOUND / 2 < worst <= SIN_ERROR_BOUND  # linear interpolation's h²/8 is reached
