"""Informative assertions at the boundaries between blocs: shapes, dtypes, masks, alignment, finiteness.

Every failed check raises :class:`CheckError` with a message that says where it happened, what was expected
and what came, e.g. ``batch.mask: expected 1 on the first lengths[i] steps of each row and 0 after, got row 3
= [1, 1, 0, 1]``.

The checks run once per batch (after collection, before the update), never inside the per-step acting loop.
They are on by default. Callers guard them with one flag (``if self.checks: ...``), so turning them off
removes the calls altogether. Two switches turn them off:

- the ``check_numerics`` field of :class:`blocs.config.Config` (``--no-checks`` on every experiment command);
- the environment variable ``REINFORCE_BLOCS_CHECKS=0`` (also ``off``, ``false``, ``no``), which wins over the
  config, for library users who never build a config from the command line.
"""
from __future__ import annotations

import collections.abc
import os
from typing import Iterable, Sequence

import numpy as np

ENV_VAR = "REINFORCE_BLOCS_CHECKS"
"""Set to 0, off, false or no to turn every check off."""

_OFF_VALUES = ("0", "off", "false", "no")
_SHOWN = 8
"""Values of an array quoted in a message, at most."""


class CheckError(AssertionError):
    """A contract between blocs is broken; the message says where, what was expected and what came."""

    def __init__(self, where: str, expected: str, got: str):
        super().__init__(f"{where}: expected {expected}, got {got}")
        self.where, self.expected, self.got = where, expected, got


FINITE = "finite values"
"""What :func:`finite` expects: a CheckError with this ``expected`` is a NaN or Inf, not a broken contract."""


def enabled_by_env() -> bool:
    """False when ``REINFORCE_BLOCS_CHECKS`` says off; true when it is unset or says anything else."""
    return os.environ.get(ENV_VAR, "1").strip().lower() not in _OFF_VALUES


def active(requested: bool = True) -> bool:
    """Whether checks run: asked for (the config's ``check_numerics``) and not turned off by the env variable."""
    return bool(requested) and enabled_by_env()


def _fail(where: str, expected: str, got: str) -> None:
    raise CheckError(where, expected, got)


def _shape_text(shape: Sequence) -> str:
    return "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"


def _quote(values) -> str:
    flat = np.asarray(values).ravel()
    text = ", ".join(f"{v:g}" if isinstance(v, (float, np.floating)) else str(v) for v in flat[:_SHOWN].tolist())
    return "[" + text + (", ..." if flat.size > _SHOWN else "") + "]"


# --- numpy arrays ----------------------------------------------------------------------------------------

def array(where: str, value, shape: Sequence | None = None, dtype=None, kind: str | None = None) -> None:
    """``value`` is a numpy array of ``shape`` (None: any size on that axis) and ``dtype`` or dtype ``kind``.

    ``kind`` is a numpy kind letter: ``"f"`` floating, ``"i"`` signed integer, ``"b"`` bool.
    """
    if not isinstance(value, np.ndarray):
        _fail(where, "a numpy array" + (f" of shape {_shape_text(shape)}" if shape is not None else ""),
              f"{type(value).__name__}")
    if shape is not None:
        if value.ndim != len(shape) or any(s is not None and s != v for s, v in zip(shape, value.shape)):
            _fail(where, f"shape {_shape_text(shape)}", f"shape {list(value.shape)}")
    if dtype is not None and value.dtype != np.dtype(dtype):
        _fail(where, f"dtype {np.dtype(dtype)}", f"dtype {value.dtype}")
    if kind is not None and value.dtype.kind != kind:
        names = {"f": "a floating dtype", "i": "a signed integer dtype", "b": "dtype bool"}
        _fail(where, names.get(kind, f"dtype kind {kind!r}"), f"dtype {value.dtype}")


def finite(where: str, value) -> None:
    """No NaN or Inf in ``value``."""
    bad = ~np.isfinite(value)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        _fail(where, FINITE, f"{int(bad.sum())} NaN/Inf value(s), the first at index {first}")


def mask(where: str, value: np.ndarray, lengths: np.ndarray | None = None) -> None:
    """A padding mask [N, T]: 1 on the first ``lengths[i]`` steps of row i, 0 after; no empty row.

    Without ``lengths`` the row sums stand in for them, so the mask must still be ones then zeros.
    """
    array(where, value, shape=(None, None))
    if not ((value == 0) | (value == 1)).all():
        _fail(where, "only 0 and 1", f"values {_quote(np.unique(value))}")
    row_lengths = value.sum(axis=1).astype(np.int64)
    if lengths is not None:
        if np.shape(lengths) != (value.shape[0],):
            _fail(where, f"one length per row ({value.shape[0]})", f"lengths of shape {list(np.shape(lengths))}")
        if not np.array_equal(row_lengths, lengths):
            i = int(np.nonzero(row_lengths != lengths)[0][0])
            _fail(where, f"lengths[{i}] = {int(lengths[i])} ones in row {i}", f"{int(row_lengths[i])}")
    expected = (np.arange(value.shape[1])[None, :] < row_lengths[:, None])
    if not np.array_equal(value != 0, expected):
        i = int(np.nonzero((value != 0) != expected)[0][0])
        _fail(where, "ones then zeros in each row (real steps first, padding after)", f"row {i} = {_quote(value[i])}")
    if value.shape[0] and row_lengths.min() < 1:
        i = int(np.argmin(row_lengths))
        _fail(where, "at least one real step per row", f"an empty row {i}")


def zero_on_padding(where: str, value: np.ndarray, mask_value: np.ndarray) -> None:
    """``value`` [N, T, ...] is 0 wherever the mask is 0."""
    pad = mask_value == 0
    if value.ndim > pad.ndim:
        pad = pad.reshape(pad.shape + (1,) * (value.ndim - pad.ndim))
        pad = np.broadcast_to(pad, value.shape)
    bad = pad & (value != 0)
    if bad.any():
        bad = np.nonzero(bad)
        at = tuple(int(axis[0]) for axis in bad)
        _fail(where, "0 on padding (where mask is 0)", f"{len(bad[0])} non-zero padded value(s), the first "
              f"{value[at]:g} at index {at}")


def same_leading_shape(where: str, reference: str, arrays: dict, axes: int = 2) -> None:
    """Every array of ``arrays`` has the same first ``axes`` dimensions as ``arrays[reference]`` (alignment)."""
    lead = np.shape(arrays[reference])[:axes]
    for name, value in arrays.items():
        if np.shape(value)[:axes] != lead:
            _fail(f"{where}.{name}", f"leading shape {list(lead)} like {reference}",
                  f"shape {list(np.shape(value))}")


# --- the containers that flow between blocs --------------------------------------------------------------

def padded_batch(batch, where: str = "batch") -> None:
    """The :class:`blocs.batch.PaddedBatch` contract: aligned [N, T] arrays, dtypes (int32 discrete actions or
    float32 continuous ones), mask from lengths, zero rewards on padding, returns equal to the row sums,
    finite numbers."""
    mask(f"{where}.mask", batch.mask, batch.lengths)
    n, t = batch.mask.shape
    array(f"{where}.obs", batch.obs, shape=(n, t, None), dtype=np.float32)
    if getattr(batch.act, "ndim", 0) == 3:  # a Box action space: [N, T, act_dim] float32
        array(f"{where}.act", batch.act, shape=(n, t, None), dtype=np.float32)
        finite(f"{where}.act", batch.act)
    elif getattr(batch.act, "ndim", 0) == 2:  # a Discrete one: [N, T] int32
        array(f"{where}.act", batch.act, shape=(n, t), dtype=np.int32)
    else:
        _fail(f"{where}.act", "shape [N, T] (discrete) or [N, T, act_dim] (continuous)",
              f"shape {list(np.shape(batch.act))}")
    array(f"{where}.rew", batch.rew, shape=(n, t), dtype=np.float64)
    array(f"{where}.mask", batch.mask, shape=(n, t), dtype=np.float32)
    array(f"{where}.lengths", batch.lengths, shape=(n,), dtype=np.int64)
    array(f"{where}.returns", batch.returns, shape=(n,), dtype=np.float64)
    finite(f"{where}.obs", batch.obs)
    finite(f"{where}.rew", batch.rew)
    zero_on_padding(f"{where}.rew", batch.rew, batch.mask)
    if not np.allclose(batch.returns, batch.rew.sum(axis=1)):
        i = int(np.nonzero(~np.isclose(batch.returns, batch.rew.sum(axis=1)))[0][0])
        _fail(f"{where}.returns", f"the sum of each row of rew (row {i}: {batch.rew[i].sum():g})",
              f"{batch.returns[i]:g}")


def weights(value, mask_value: np.ndarray, where: str = "weights") -> None:
    """The weights of log pi(a_t|s_t): a float array shaped like the mask, finite, zero on padding."""
    array(where, value, shape=mask_value.shape, kind="f")
    finite(where, value)
    zero_on_padding(where, value, mask_value)


def trajectories(items: Iterable, obs_dim: int, where: str = "trajectories") -> None:
    """A list of ``(obs[L, obs_dim], act[L], rew[L], terminated, truncated)`` with L >= 1, lengths that agree.

    Each trajectory may be any sequence of those five items (a tuple, a named tuple, a list)."""
    if not isinstance(items, collections.abc.Iterable) or isinstance(items, (str, bytes)):
        _fail(where, "a list of trajectories", "None" if items is None else type(items).__name__)
    items = list(items) if not isinstance(items, list) else items
    if not items:
        _fail(where, "at least one trajectory", "an empty list")
    for i, item in enumerate(items):
        sequence = isinstance(item, collections.abc.Sequence) and not isinstance(item, (str, bytes))
        if not sequence or len(item) != 5:
            _fail(f"{where}[{i}]", "a sequence of 5 items (obs, act, rew, terminated, truncated)",
                  f"{type(item).__name__}" + (f" of length {len(item)}" if sequence else ""))
        obs, act, rew = (np.asarray(x) for x in item[:3])
        if obs.ndim != 2 or obs.shape[1] != obs_dim:
            _fail(f"{where}[{i}].obs", f"shape [L, {obs_dim}]", f"shape {list(obs.shape)}")
        length = obs.shape[0]
        if length < 1:
            _fail(f"{where}[{i}]", "at least one step", "an empty trajectory")
        if act.shape != (length,) or rew.shape != (length,):
            _fail(f"{where}[{i}]", f"act and rew of shape [{length}] like obs",
                  f"act {list(act.shape)}, rew {list(rew.shape)}")
        if act.dtype.kind not in "iu":
            _fail(f"{where}[{i}].act", "integer actions", f"dtype {act.dtype}")
        finite(f"{where}[{i}].obs", obs)
        finite(f"{where}[{i}].rew", rew)


# --- graph tensors (checked once, when the graph is built) -----------------------------------------------

def tensor(where: str, value, shape: Sequence | None = None, dtype=None) -> None:
    """A graph tensor of static ``shape`` (None: any size, or unknown) and ``dtype`` (a ``tf.DType``)."""
    static = getattr(value, "shape", None)
    if static is None or not hasattr(value, "dtype") or not hasattr(value, "graph"):
        _fail(where, "a graph tensor", f"{type(value).__name__}")
    if shape is not None:
        rank = static.rank
        if rank is not None and rank != len(shape):
            _fail(where, f"a tensor of rank {len(shape)} {_shape_text(shape)}", f"rank {rank} {static}")
        if rank is not None:
            for axis, (want, have) in enumerate(zip(shape, static.as_list())):
                if want is not None and have is not None and want != have:
                    _fail(where, f"shape {_shape_text(shape)}", f"{static} (axis {axis})")
    if dtype is not None and value.dtype.base_dtype != dtype:
        _fail(where, f"dtype {dtype.name}", f"dtype {value.dtype.name}")


def attributes(where: str, value, names: Sequence[str], callable_names: Sequence[str] = ()) -> None:
    """``value`` has every attribute of ``names`` and a callable for each of ``callable_names``."""
    missing = [n for n in names if not hasattr(value, n)]
    if missing:
        _fail(where, f"an object with attribute(s) {', '.join(names)}",
              f"{type(value).__name__} without {', '.join(missing)}")
    for n in callable_names:
        if not callable(getattr(value, n, None)):
            _fail(where, f"a method {n}()", f"{type(value).__name__} without a callable {n}")
