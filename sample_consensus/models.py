"""
Agent dynamics (A, B) per axis: the double integrator of the paper, and other linear models.

Theorems 1 and 2 of the paper hold for any stabilisable (A, B); only the explicit design
(Algorithm 1) and the node layer are specific to the double integrator.
"""

from __future__ import annotations

import numpy as np

from .dynamics import DOUBLE_INTEGRATOR_A, DOUBLE_INTEGRATOR_B
from .errors import InputError, brief

MODELS = (
    "double_integrator",
    "single_integrator",
    "damped_double_integrator",
    "vehicle",
    "custom",
)


def model_matrices(name: str, damping: float = 0.5, time_constant: float = 0.5, a=None, b=None):
    """
    Return (A, B) of a named model.

    ``damping`` (1/s) for the damped double integrator, ``time_constant`` (s) of the vehicle's
    first-order actuator (state: position, velocity, acceleration), and A, B themselves for
    ``custom``.
    """
    if name == "double_integrator":
        return DOUBLE_INTEGRATOR_A.copy(), DOUBLE_INTEGRATOR_B.copy()
    if name == "single_integrator":
        return np.zeros((1, 1)), np.ones((1, 1))
    if name == "damped_double_integrator":
        return np.array([[0.0, 1.0], [0.0, -damping]]), np.array([[0.0], [1.0]])
    if name == "vehicle":
        if not time_constant > 0:
            raise InputError(f"time_constant: must be > 0 s (got {time_constant})")
        return (np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / time_constant]]),
                np.array([[0.0], [0.0], [1.0 / time_constant]]))
    if name == "custom":
        return check_system(a, b)
    raise InputError(f"model: must be one of {', '.join(MODELS)} (got {brief(name)})")


def check_system(a, b):
    """Check A (n x n) and B (n x m): finite, and (A, B) stabilisable, as consensus needs."""
    try:
        a, b = np.atleast_2d(np.asarray(a, dtype=float)), np.asarray(b, dtype=float)
    except (TypeError, ValueError):
        raise InputError("A, B: must be matrices of numbers") from None
    if b.ndim == 1:
        b = b[:, None]
    n = a.shape[0]
    if a.shape != (n, n) or b.ndim != 2 or b.shape[0] != n or b.shape[1] < 1:
        raise InputError(f"A, B: A must be n x n and B n x m (got {a.shape} and {b.shape})")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError("A, B: must be finite")
    for eigenvalue in np.linalg.eigvals(a):
        if (
            eigenvalue.real >= 0
            and np.linalg.matrix_rank(np.hstack([a - eigenvalue * np.eye(n), b]), tol=1e-9) < n
        ):
            raise InputError(
                f"A, B: not stabilisable (the mode at {eigenvalue:.3g} is uncontrollable)"
            )
    return a, b


def is_double_integrator(a, b) -> bool:
    return np.array_equal(np.asarray(a), DOUBLE_INTEGRATOR_A) and np.array_equal(
        np.asarray(b), DOUBLE_INTEGRATOR_B
    )
