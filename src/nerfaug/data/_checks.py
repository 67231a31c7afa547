"""Small array checks shared by the episode and capture readers; each raises with where/field/found/expected."""

from __future__ import annotations

import numpy as np

from nerfaug.data.errors import DatasetError, bad
from nerfaug.geometry.se3 import validate_T


def check_array(
    x: object, where: str, field: str, ndim: int, kind: str, cls: type[DatasetError] = DatasetError
) -> np.ndarray:
    """x must be an ndarray of rank `ndim` and dtype kind `kind` ('u1' uint8, 'f' float, 'f4' float32)."""
    if not isinstance(x, np.ndarray):
        raise bad(where, field, type(x).__name__, f"a numpy array of rank {ndim}", cls)
    if x.ndim != ndim:
        raise bad(where, field, f"shape {x.shape} (rank {x.ndim})", f"rank {ndim}", cls)
    ok = {"u1": x.dtype == np.uint8, "f4": x.dtype == np.float32,
          "f": np.issubdtype(x.dtype, np.floating)}[kind]
    if not ok:
        want = {"u1": "uint8", "f4": "float32 (use .astype(np.float32))", "f": "a float dtype"}[kind]
        raise bad(where, field, f"dtype {x.dtype}", want, cls)
    return x


def check_finite(x: np.ndarray, where: str, field: str, cls: type[DatasetError] = DatasetError) -> None:
    """Raise naming the first non-finite element (its leading index is the frame)."""
    finite = np.isfinite(x)
    if not finite.all():
        idx = np.unravel_index(int(np.argmin(finite)), x.shape)
        raise bad(where, field, f"{x[idx]} at index {tuple(int(i) for i in idx)} (frame {int(idx[0])})",
                  "finite values (no NaN or inf)", cls)


def check_rigid(
    T: object, where: str, field: str, batched: bool, cls: type[DatasetError] = DatasetError
) -> np.ndarray:
    """T: [N, 4, 4] if batched else [4, 4], finite and rigid; returns float64. Errors say 'frame k'."""
    T = check_array(T, where, field, 3 if batched else 2, "f", cls)
    if T.shape[-2:] != (4, 4):
        raise bad(where, field, f"shape {T.shape}", "[T, 4, 4]" if batched else "[4, 4]", cls)
    try:
        return validate_T(T, f"field '{field}'")
    except ValueError as e:
        msg = str(e)
        if batched:
            msg = msg.replace(": matrix ", ": frame ", 1)
        else:
            msg = msg.replace(": matrix 0 ", " ", 1)
        raise cls(f"{where}: {msg}") from None
