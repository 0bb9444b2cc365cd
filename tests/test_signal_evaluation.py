"""Signals written in place, the held inputs and the delay line: bit for bit the former arrays.

The simulator evaluates signals into preallocated arrays (``Signal._evaluate_into`` /
``_limits_into``, column views of one (L, dim) array) instead of stacking (L, 1)
pieces, and gathers the delayed outputs by slices of its ring. These tests pin that
the values are those of the former formulation exactly (``np.hstack`` of the
channels' evaluations, ``np.where`` windows, index gathers), also at jumps that lie
on the time grid and for user signals (subclasses and callables).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.integrators import (
    _INTEGER_TOL,
    _copy_rows,
    _DelayLine,
    _HeldInputs,
    _rows_times,
    discretise,
)
from eidmrc_toolbox.signals import (
    Constant,
    Ramp,
    Signal,
    Sinusoid,
    Stack,
    Zero,
    as_signal,
    evaluate,
    evaluate_limit,
    evaluate_limits,
)
from eidmrc_toolbox.simulate import eid_mrc_system
from eidmrc_toolbox.studies.robustness import ScaledSignal

DT = 1e-4
GRID = np.arange(0, 30001) * DT  # 0 .. 3 s, the simulator's grid j * dt


@dataclass(frozen=True)
class _Step(Signal):
    """A user subclass with its own one-sided limits: 0 before ``at``, ``level`` after."""

    at: float
    level: float
    dim: int = 1

    def _evaluate(self, t):
        return np.where(t >= self.at, self.level, 0.0)[:, None]

    def _evaluate_left(self, t):
        return np.where(t > self.at, self.level, 0.0)[:, None]


@dataclass(frozen=True)
class _Pair(Signal):
    """A user subclass of dimension 2 that defines only ``_evaluate`` (continuous)."""

    dim: int = 2

    def _evaluate(self, t):
        return np.c_[np.cos(3 * t), t**2]


def _old_evaluate(s: Signal, t: np.ndarray) -> np.ndarray:
    """The former evaluation: Stack = hstack of its channels, built-ins by their formulas."""
    if isinstance(s, Stack):
        return np.hstack([_old_evaluate(c, t) for c in s.channels])
    if isinstance(s, Sinusoid):
        return (s.amplitude * np.sin(s.omega * t + s.phase) + s.offset)[:, None]
    if isinstance(s, Ramp):
        on = (t > s.start) & (t <= s.stop)
        return np.where(on, s.slope * t + s.offset, 0.0)[:, None]
    if isinstance(s, Constant):
        return np.full((t.size, 1), s.value)
    if isinstance(s, Zero):
        return np.zeros((t.size, s.dim))
    if isinstance(s, ScaledSignal):
        return _old_evaluate(s.signal, t) * s.scale
    return s._evaluate(t)


def _old_right(s: Signal, t: np.ndarray) -> np.ndarray:
    if isinstance(s, Stack):
        return np.hstack([_old_right(c, t) for c in s.channels])
    if isinstance(s, Ramp):
        on = (t >= s.start) & (t < s.stop)
        return np.where(on, s.slope * t + s.offset, 0.0)[:, None]
    if isinstance(s, _Step):
        return s._evaluate(t)
    return _old_evaluate(s, t)


def _old_left(s: Signal, t: np.ndarray) -> np.ndarray:
    if isinstance(s, Stack):
        return np.hstack([_old_left(c, t) for c in s.channels])
    if isinstance(s, _Step):
        return s._evaluate_left(t)
    return _old_evaluate(s, t)


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=float).tobytes()


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and _bits(a) == _bits(b)


def _signals() -> dict[str, Signal]:
    ex = f18()
    user = as_signal("reference", lambda t: [math.sin(t), 1.0 if t > 1.0 else 0.0], 2)
    return {
        "f18 inputs": Stack((ex.reference, ex.disturbance)),
        # jumps on the grid (0.5, 1.25, 2.0 s), one between grid points, unbounded ends
        "ramps": Stack(
            (
                Ramp(0.0, 0.5, 1.25, offset=1.0),
                Ramp(2.9, 1.0, 2.0),
                Ramp(-0.6, 0.73333, 2.5, offset=0.1),
                Ramp(1.5, stop=1.5),
                Ramp(-2.0, start=0.25, offset=-3.0),
            )
        ),
        # channels of dimension 1, 2, 3 and nested stacks, user subclasses among them
        "mixed dims": Stack(
            (
                Zero(2),
                Stack((Sinusoid(1.0, 3.0, 0.2, 0.1), Stack((Constant(0.3),)))),
                _Pair(),
                Stack((Ramp(1.0, 0.5, 2.0), _Step(1.0, 2.5), Zero(1))),
                ScaledSignal(Stack((Ramp(2.0, 1.0, 3.0), Sinusoid(0.5, 2.0))), np.r_[2.0, -1.0]),
            )
        ),
        "user callable": user,
        "user step": _Step(0.7, -1.5),
        "sine": Sinusoid(0.5, np.pi),
        "cosine with offset": Sinusoid(2.0, np.pi, phase=np.pi / 2, offset=-0.25),
        "ramp": Ramp(2.9, 1.5, 2.5),
        "zero": Zero(3),
    }


SIGNALS = _signals()


@pytest.mark.parametrize("name", sorted(SIGNALS))
def test_in_place_evaluation_equals_the_former_arrays(name):
    s = SIGNALS[name]
    t = GRID
    old, old_left, old_right = _old_evaluate(s, t), _old_left(s, t), _old_right(s, t)
    assert _same(s._evaluate(t), old)
    assert _same(evaluate(s, t), old) and _same(s(t), old)
    assert _same(evaluate_limit(s, t, "left"), old_left)
    assert _same(evaluate_limit(s, t, "right"), old_right)
    left, right = evaluate_limits(s, t)
    assert _same(left, old_left) and _same(right, old_right)
    # written into column views of wider arrays (strided rows), around garbage
    wide = np.full((t.size, s.dim + 3), np.nan)
    s._evaluate_into(t, wide[:, 1 : 1 + s.dim])
    assert _same(wide[:, 1 : 1 + s.dim], old)
    assert np.isnan(wide[:, 0]).all() and np.isnan(wide[:, 1 + s.dim :]).all()
    lw, rw = np.full_like(wide, np.nan), np.full_like(wide, np.nan)
    s._limits_into(t, lw[:, 2 : 2 + s.dim], rw[:, 2 : 2 + s.dim])
    assert _same(lw[:, 2 : 2 + s.dim], old_left) and _same(rw[:, 2 : 2 + s.dim], old_right)
    assert np.isnan(lw[:, :2]).all() and np.isnan(rw[:, 2 + s.dim :]).all()
    # a scalar time, and times in any order
    assert _same(s(1.25), old[12500])
    shuffled = np.random.default_rng(0).permutation(t[::7])
    assert _same(s._evaluate(shuffled), _old_evaluate(s, shuffled))


def test_jumps_on_the_grid_are_seen_by_both_limits():
    s = SIGNALS["ramps"]
    left, right = evaluate_limits(s, GRID)
    rows = np.flatnonzero(np.any(left != right, axis=1))
    at = {round(float(GRID[r]), 6) for r in rows}
    assert {0.5, 1.25, 1.0, 2.0, 1.5, 0.25} <= at  # the ends that lie on the grid
    assert 0.73333 not in at  # between grid points: no jump seen at a grid time
    r = int(np.flatnonzero(np.isclose(GRID, 1.25))[0])
    assert left[r, 0] == 1.0 and right[r, 0] == 0.0  # on (0.5, 1.25]: g(1.25-) = 1, g(1.25+) = 0
    assert evaluate(s, GRID)[r, 0] == 1.0  # the value is the left limit there


def test_a_signal_without_jumps_gives_one_array_for_both_limits():
    for name in ("f18 inputs", "ramps", "mixed dims"):
        assert SIGNALS[name]._has_jumps()
    for name in ("sine", "zero", "user callable"):
        assert not SIGNALS[name]._has_jumps()
    left, right = evaluate_limits(Stack((Sinusoid(1.0, 2.0), Constant(3.0))), GRID[:10])
    assert left is right


def _old_held(s: Signal, dt: float, n0: int, length: int, G0: np.ndarray, G1: np.ndarray):
    """The former ``_HeldInputs._evaluate``: both limits, g from right with jumps re-evaluated."""
    t = (n0 + np.arange(length + 1)) * dt
    left, right = _old_left(s, t), _old_right(s, t)
    g = right.copy()
    jumps = np.flatnonzero(np.any(left != right, axis=1))
    if jumps.size:
        g[jumps] = _old_evaluate(s, t[jumps])
    c = _rows_times(right[:-1], G0.T, np.empty((length, G0.shape[0])))
    c += _rows_times(left[1:], G1.T, np.empty_like(c))
    return t, g, c


@pytest.mark.parametrize("name", ["f18 inputs", "ramps", "mixed dims", "sine", "user step"])
def test_held_inputs_equal_the_former_evaluation(name):
    s = SIGNALS[name]
    ex = f18()
    system = eid_mrc_system(ex, ex.paper_gains)
    disc = discretise(system, DT, "exponential")
    rng = np.random.default_rng(1)
    G0, G1 = rng.standard_normal((2, 8, s.dim))
    disc = dataclasses.replace(disc, G0=G0, G1=G1)
    system = dataclasses.replace(system, inputs=s)
    n_steps, block = 29000, 5000
    held = _HeldInputs(system, disc, n_steps, block)
    for n0, b in ((0, 5000), (5000, 5000), (12345, 3000), (25000, 4000), (28990, 10)):
        t, g, c = held.block(n0, b)
        t_old, g_old, c_old = _old_held(s, DT, held.start, held.stop - held.start, G0, G1)
        k = n0 - held.start
        assert _same(t, t_old[k : k + b + 1])
        assert _same(g, g_old[k : k + b + 1])
        assert _same(c, c_old[k : k + b])


def _old_fill(line: _DelayLine, n0: int, b: int, slots: np.ndarray) -> None:
    """The former ``_DelayLine.fill`` (index gathers from the ring)."""
    j = n0 + np.arange(b + 1)
    rel = j - line.D
    valid = rel >= -_INTEGER_TOL * line.D
    if not valid.any():
        return
    i0 = j - line.Dc
    vals = line.ring.take(i0, axis=0, mode="wrap")
    if line.frac:
        vals *= 1.0 - line.frac
        vals += line.frac * line.ring.take(i0 + 1, axis=0, mode="wrap")
    vals[~valid] = 0.0
    kd = line.kd
    slots[:, :kd] = vals[:-1]
    if line.start_step is not None and n0 <= line.start_step < n0 + b:
        slots[line.start_step - n0, :kd] = line.ring[0]
    if line.use_end:
        slots[:, kd:] = vals[1:]
        if line.integer:
            slots[np.abs(rel[1:]) <= _INTEGER_TOL * line.D, kd:] = 0.0


@pytest.mark.parametrize(
    ("dt", "method", "paths"),
    [
        (1e-4, "exponential", 1),  # P / dt = 20000, integer
        (3e-4, "exponential", 3),  # 6666.67 steps: interpolated, the step at P split
        (7e-4, "exponential-euler", 2),
        (2e-5, "euler", 1),  # holds y_d[n] only
        (2.5e-2, "exponential", 4),  # 80 steps
    ],
)
@pytest.mark.filterwarnings("ignore::eidmrc_toolbox.errors.StepSizeWarning")
def test_delay_line_fill_equals_the_former_gathers(dt, method, paths):
    ex = f18()
    system = eid_mrc_system(ex, ex.paper_gains)
    disc = discretise(system, dt, method)
    n_steps = 3 * math.ceil(disc.delay_steps) + 7
    line = _DelayLine(system, disc, paths, n_steps)
    block = disc.max_block
    rng = np.random.default_rng(2)
    line.ring[:] = rng.standard_normal(line.ring.shape)
    width = line.rows
    starts = sorted(
        {0, 1, block, math.floor(disc.delay_steps) - 3, math.floor(disc.delay_steps) - 1}
        | {math.floor(disc.delay_steps), round(disc.delay_steps), 2 * block + 5, n_steps - 5}
    )
    for n0 in starts:
        if not 0 <= n0 < n_steps:
            continue
        b = min(block, n_steps - n0)
        new = rng.standard_normal((b, width + 2, paths))
        old = new.copy()
        line.fill(n0, b, new[:, 1 : 1 + width])
        _old_fill(line, n0, b, old[:, 1 : 1 + width])
        assert _same(new, old), (n0, b)
        line.ring[:] = rng.standard_normal(line.ring.shape)  # the ring moves on


@pytest.mark.parametrize(
    ("rows", "cols", "paths"),
    [(20000, (17, 21), 1), (49, (17, 21), 1000), (7, (3, 5), 3), (1, (0, 21), 2), (0, (2, 4), 1)],
)
def test_copy_rows_as_records_equals_a_plain_copy(rows, cols, paths):
    rng = np.random.default_rng(3)
    Z = rng.standard_normal((rows + 1, 21, paths))
    src = rng.standard_normal((rows + 1, cols[1] - cols[0], paths))
    src[0, 0, 0] = -0.0  # bytes, not values: the sign of zero survives
    expected = Z.copy()
    expected[:rows, cols[0] : cols[1]] = src[:rows]
    _copy_rows(Z[:rows, cols[0] : cols[1]], src[:rows])
    assert _same(Z, expected)
    # rows that are not one contiguous run (every other path) take the plain copy
    W = rng.standard_normal((rows + 1, 21, 2 * paths))
    expected = W.copy()
    expected[:rows, cols[0] : cols[1], ::2] = src[:rows]
    _copy_rows(W[:rows, cols[0] : cols[1], ::2], src[:rows])
    assert _same(W, expected)


@pytest.mark.parametrize(
    ("a", "b"),
    [(10, 12), (20, 22), (50, 52), (13, 15), (15, 17), (43, 45), (45, 47), (14, 46), (15, 15)],
)
def test_ramp_stretches_inside_outside_and_at_the_ends(a, b):
    """Stretches wholly inside or outside the window take a shortcut: the same values."""
    t = np.linspace(a, b, 2001)
    for s in (Ramp(2.9, 15.0, 45.0), Ramp(-0.6, 15.0, 45.0, offset=-27.0), Ramp(1.0, stop=45.0)):
        old_left, old_right = _old_left(s, t), _old_right(s, t)
        assert _same(s._evaluate(t), old_left) and _same(s._evaluate_right(t), old_right)
        left, right = np.full((t.size, 3), np.nan), np.full((t.size, 3), np.nan)
        s._limits_into(t, left[:, 1:2], right[:, 1:2])
        assert _same(left[:, 1:2], old_left) and _same(right[:, 1:2], old_right)
        out = np.full((t.size, 2), np.nan)
        s._evaluate_into(t, out[:, :1])
        assert _same(out[:, :1], old_left) and np.isnan(out[:, 1]).all()
    assert _same(Ramp(1.0, 0.0, 1.0)._evaluate(np.empty(0)), np.empty((0, 1)))


@dataclass(frozen=True)
class _ClippedSine(Sinusoid):
    """A user subclass of a built-in that overrides its values: its own ``_evaluate`` counts."""

    def _evaluate(self, t):
        return np.minimum(super()._evaluate(t), 0.25)


@dataclass(frozen=True)
class _LateRamp(Ramp):
    """A Ramp whose right limit is overridden (switches on one step late)."""

    def _evaluate_right(self, t):
        return np.where((t > self.start) & (t < self.stop), self.slope * t + self.offset, 0.0)[
            :, None
        ]


@dataclass(frozen=True)
class _Doubled(Constant):
    def _evaluate(self, t):
        return np.full((t.size, 1), 2 * self.value)


@dataclass(frozen=True)
class _ShiftedRamp(Ramp):
    """A Ramp whose value (and so left limit) is overridden, the right limit is Ramp's."""

    def _evaluate(self, t):
        return super()._evaluate(t) + 1.0


def test_user_subclasses_of_built_in_signals_keep_their_own_values():
    t = GRID
    clipped = _ClippedSine(0.5, np.pi)
    late = _LateRamp(2.0, 0.5, 2.0)
    doubled = _Doubled(0.75)
    shifted = _ShiftedRamp(1.0, 1.0, 2.5)
    s = Stack((clipped, late, Stack((doubled, shifted)), Sinusoid(1.0, 2.0)))
    sine = 0.5 * np.sin(np.pi * t)
    window = (t > 1.0) & (t <= 2.5)
    expected_left = np.c_[
        np.minimum(sine, 0.25),
        np.where((t > 0.5) & (t <= 2.0), 2.0 * t, 0.0),
        np.full(t.size, 1.5),
        np.where(window, t, 0.0) + 1.0,
        np.sin(2.0 * t),
    ]
    expected_right = expected_left.copy()
    expected_right[:, 1] = np.where((t > 0.5) & (t < 2.0), 2.0 * t, 0.0)
    expected_right[:, 3] = np.where((t >= 1.0) & (t < 2.5), t, 0.0)  # Ramp's own right limit
    left, right = evaluate_limits(s, t)
    assert _same(left, expected_left) and _same(right, expected_right)
    assert _same(evaluate(s, t), expected_left)
    out, lo, hi = (np.full((t.size, s.dim), np.nan) for _ in range(3))
    s._evaluate_into(t, out)
    s._limits_into(t, lo, hi)
    assert _same(out, expected_left) and _same(lo, expected_left) and _same(hi, expected_right)
    # a subclass is never promised jump-free: its stretches take both limits
    assert late._may_jump_within(t[:10]) and shifted._may_jump_within(t[:10])
    assert not Ramp(1.0, 1.0, 2.5)._may_jump_within(t[:10])
