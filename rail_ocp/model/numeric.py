"""Numeric calls of CasADi functions on NumPy arrays, without CasADi's ``DM`` in between.

Calling a ``casadi.Function`` from Python converts every input to a ``DM`` and every
output back, element by element: about 0.3 us per number on the development machine, so
that the 42 states of the G-scale train on a 6,000-sample output grid (254,000 numbers)
cost 55-85 ms each way, several times the integration itself. A ``FunctionBuffer``
instead hands CasADi pointers into NumPy arrays (0.75 ms for the same call, mapped over
the samples). CasADi stores a matrix column by column, so an ``r``-by-``c`` input is
passed as the C-ordered transpose of its NumPy array.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import casadi as ca
import numpy as np

__all__ = ["call", "call_along"]

BLOCK = 256  # samples per mapped call in call_along

# fun.map(block) of each function call_along has seen, for as long as the function lives:
# building one costs about 2.5 us per sample (0.7 ms for a block), a run calls it several times.
_MAPPED: weakref.WeakKeyDictionary[ca.Function, dict[int, ca.Function]] = weakref.WeakKeyDictionary()


def _mapped(fun: ca.Function, block: int) -> ca.Function:
    """``fun.map(block)``, built once per function and block."""
    per_block = _MAPPED.setdefault(fun, {})
    if block not in per_block:
        per_block[block] = fun.map(block)
    return per_block[block]


def call(
    fun: ca.Function, inputs: dict[int, np.ndarray] | Sequence[np.ndarray], stats: dict | None = None
) -> list[np.ndarray]:
    """Evaluate ``fun`` on NumPy arrays.

    Parameters
    ----------
    fun
        The function; inputs not given are zero, as in a ``casadi.Function`` call.
    inputs
        The inputs by position (a sequence, or a dict for some of them), each of the size of
        the function's input (a vector or a matrix, read column by column).
    stats
        If given, updated with the call's ``stats()`` (an integrator's counters and, with
        its ``record_time`` option, timings).

    Returns
    -------
    list of numpy.ndarray
        Every output as a dense 2-D array of its shape.
    """
    items = inputs.items() if isinstance(inputs, dict) else enumerate(inputs)
    buffer, trigger = fun.buffer()
    keep = []  # the arrays CasADi points into, alive until the call returns
    for i, value in items:
        sp = fun.sparsity_in(i)
        flat = np.asarray(value, dtype=float).reshape(sp.size(), order="F").ravel(order="F")
        data = np.ascontiguousarray(flat if sp.is_dense() else flat[np.array(sp.find(), dtype=int)])
        keep.append(data)
        buffer.set_arg(i, memoryview(data))
    results = []
    for k in range(fun.n_out()):
        sp = fun.sparsity_out(k)
        out = np.empty(sp.nnz())
        buffer.set_res(k, memoryview(out))
        results.append((sp, out))
    trigger()
    if stats is not None:
        stats.update(buffer.stats())
    return [_dense(sp, out) for sp, out in results]


def _dense(sp: ca.Sparsity, nonzeros: np.ndarray) -> np.ndarray:
    """An output's nonzeros, column by column, as a dense array of its shape."""
    rows, cols = sp.size()
    if sp.is_dense():
        return nonzeros.reshape(cols, rows).T
    full = np.zeros(rows * cols)
    full[np.array(sp.find(), dtype=int)] = nonzeros
    return full.reshape(cols, rows).T


def call_along(
    fun: ca.Function, along: Sequence[np.ndarray], shared: Sequence[np.ndarray] = ()
) -> list[np.ndarray]:
    """Evaluate a function of one sample at every column of a trajectory, in one call.

    Parameters
    ----------
    fun
        A function of column-vector (or scalar) inputs: first those that vary along the
        trajectory, then those that do not.
    along
        The varying inputs, each with one column per sample (a 1-D array for a scalar).
    shared
        The inputs that are the same at every sample.

    Returns
    -------
    list of numpy.ndarray
        Every output with one column per sample (a 1-D array for a scalar output).
    """
    cols = [np.atleast_2d(np.asarray(a, dtype=float)) for a in along]
    n = cols[0].shape[1]
    # Building fun.map(n) costs about 2.5 us per sample (50 ms for 6,000), so the samples
    # go through one map of BLOCK in turn, with one buffer. CasADi's data of a block are
    # the samples' data one after the other: each input and output is held as a C array
    # with a row per sample, whose blocks of rows are what CasADi reads and writes. The
    # last block is padded with the last sample; the shared inputs are repeated per sample.
    block = min(n, BLOCK)
    n_pad = -(-n // block) * block
    inputs = []
    for c in cols:
        rows = np.empty((n_pad, c.shape[0]))
        rows[:n] = c.T
        rows[n:] = c[:, -1]
        inputs.append(rows)
    repeated = [np.tile(np.asarray(v, dtype=float).ravel(order="F"), (block, 1)) for v in shared]
    outputs = [np.empty((n_pad, fun.sparsity_out(k).nnz())) for k in range(fun.n_out())]
    buffer, trigger = _mapped(fun, block).buffer()
    for i, rows in enumerate(repeated, start=len(inputs)):
        buffer.set_arg(i, memoryview(rows))
    for start in range(0, n_pad, block):
        for i, rows in enumerate(inputs):
            buffer.set_arg(i, memoryview(rows[start : start + block]))
        for k, rows in enumerate(outputs):
            buffer.set_res(k, memoryview(rows[start : start + block]))
        trigger()
    return [_per_sample(fun.sparsity_out(k), rows[:n]) for k, rows in enumerate(outputs)]


def _per_sample(sp: ca.Sparsity, rows: np.ndarray) -> np.ndarray:
    """One output of :func:`call_along` (a row of nonzeros per sample) as a 1-D array for a
    scalar, else the samples' dense matrices side by side (``fun.map``'s layout)."""
    n, (size1, size2) = rows.shape[0], sp.size()
    if not sp.is_dense():
        full = np.zeros((n, size1 * size2))
        full[:, np.array(sp.find(), dtype=int)] = rows
        rows = full
    if size1 * size2 == 1:
        return rows[:, 0].copy()
    return rows.reshape(n, size2, size1).transpose(2, 0, 1).reshape(size1, n * size2)
