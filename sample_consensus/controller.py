"""The gain and the certificate's coordinates for a config, whatever the agents' model."""

from __future__ import annotations

import numpy as np

from .config import ExperimentConfig
from .design import controller
from .dynamics import AgentLaw
from .errors import InputError


def resolve_controller(config: ExperimentConfig, synthesize_missing: bool = True):
    """
    Return (A, B, K (m x n), T (n x n)) for ``config``.

    Double integrator: Algorithm 1's design, or the given gain, in Algorithm 1's T unless a
    transform is given. Other models: the given gain and transform, or a synthesis (synthesis.py)
    unless ``synthesize_missing`` is false: the nodes ask for K and T in the config instead, so
    that every agent process applies the same gain, without solving a program each.
    """
    a, b = config.system()
    n, m = b.shape
    if config.double_integrator:
        gain, transform = controller(config.region, config.gain)
        if config.transform:
            transform = np.array(config.transform).reshape(2, 2)
        return a, b, np.asarray(gain).reshape(1, 2), transform
    if not config.gain and not synthesize_missing:
        raise InputError(
            f"gain: the nodes need K and T in the config for the {config.model} model, "
            f"e.g. from `sample-consensus synthesize --model {config.model} --json`"
        )
    if not config.gain:
        from .synthesis import synthesize

        result = synthesize(config.region, a, b)
        return a, b, result.gain, result.transform
    if len(config.gain) != m * n:
        raise InputError(
            f"gain: the {config.model} model needs m x n = {m} x {n} entries (got "
            f"{len(config.gain)})"
        )
    if len(config.transform) != n * n:
        raise InputError(
            f"transform: a given gain needs T, n x n = {n} x {n} entries (got "
            f"{len(config.transform)})"
        )
    transform = np.array(config.transform).reshape(n, n)
    if abs(np.linalg.det(transform)) < 1e-12:
        raise InputError("transform: T must be invertible")
    return a, b, np.array(config.gain).reshape(m, n), transform


def agent_law(config: ExperimentConfig) -> tuple[AgentLaw, np.ndarray]:
    """Return the law every agent node applies, and T, for ``config`` (no synthesis)."""
    a, b, gain, transform = resolve_controller(config, synthesize_missing=False)
    return AgentLaw(a, b, gain, config.double_integrator), transform
