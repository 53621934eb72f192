"""Input checks shared by the math modules: finite float arrays with clear errors."""

from __future__ import annotations

import numpy as np

from ncbf_gym.errors import ConfigError, InputError


def finite_array(name: str, value: object) -> np.ndarray:
    """Return ``value`` as a float64 array, or raise ``InputError`` if it is not finite.

    Args:
        name: The argument's name, used in the message.
        value: A float or array-like of floats.
    """
    if value is None:  # numpy would make it a NaN
        raise InputError(f"{name}=None is not a real number or array of them")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}={value!r} is not a real number or array of them") from exc
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)] if arr.ndim else arr
        raise InputError(f"{name} must be finite; got {np.ravel(bad)[:5].tolist()} in {name}")
    return arr


def nonnegative_array(name: str, value: object) -> np.ndarray:
    """Like :func:`finite_array`, and every element must be >= 0 (speeds [m/s])."""
    arr = finite_array(name, value)
    if np.any(arr < 0):
        bad = arr[arr < 0] if arr.ndim else arr
        raise InputError(
            f"{name} must be >= 0 (speeds cannot be negative); got {np.ravel(bad)[:5].tolist()}"
        )
    return arr


def broadcast(**arrays: np.ndarray) -> list[np.ndarray]:
    """Broadcast named arrays together (read-only views of them), naming their shapes when
    they do not fit.

    ``np.broadcast_to`` rather than ``np.broadcast_arrays``, whose views numpy warns about
    (a ``FutureWarning``) when their writeable flag is read, as numba and
    :func:`flat_broadcast` read it.
    """
    try:
        shape = np.broadcast_shapes(*(np.shape(a) for a in arrays.values()))
        return [np.broadcast_to(a, shape) for a in arrays.values()]
    except ValueError as exc:
        shapes = {k: np.shape(v) for k, v in arrays.items()}
        raise InputError(f"shapes do not broadcast together: {shapes}") from exc


def flat_broadcast(arr: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``arr`` broadcast to ``shape``, as a flat, C-contiguous, writeable float64 array for a
    compiled kernel: ``arr`` itself, flattened, when it is one already, else a copy.

    Never a view made by ``np.broadcast_arrays``: numba reads the writeable flag of an
    array it types, and on such a view numpy warns (a ``FutureWarning``: those views will
    become read-only).
    """
    if arr.shape == shape and arr.dtype == np.float64 and arr.flags.c_contiguous:
        if arr.flags.writeable:  # a read-only one is copied: the kernels take writeable ones
            return arr.reshape(-1)
    return np.array(np.broadcast_to(arr, shape), dtype=np.float64, order="C").reshape(-1)


def choice(kind: str, value: object, valid: tuple) -> object:
    """Return ``value`` if it is one of ``valid``, else raise ``ConfigError`` listing them."""
    if value not in valid:
        raise ConfigError(f"unknown {kind} {value!r}; valid choices are {list(valid)}")
    return value
