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
    gain = _given_gain(config, m, n)
    if len(config.transform) != n * n:
        raise InputError(
            f"transform: a given gain needs T, n x n = {n} x {n} entries (got "
            f"{len(config.transform)})"
        )
    transform = np.array(config.transform).reshape(n, n)
    if abs(np.linalg.det(transform)) < 1e-12:
        raise InputError("transform: T must be invertible")
    return a, b, gain, transform


def _given_gain(config: ExperimentConfig, m: int, n: int) -> np.ndarray:
    if len(config.gain) != m * n:
        raise InputError(
            f"gain: the {config.model} model needs m x n = {m} x {n} entries (got "
            f"{len(config.gain)})"
        )
    return np.array(config.gain).reshape(m, n)


def delayed_controller(config: ExperimentConfig):
    """
    Return (A, B, K, T, certificate) for a config with an input delay (delay.py).

    K as ``resolve_controller`` gives it, or a delayed synthesis for models other than the
    double integrator; T ((n + m) square) from the config, or searched for K by the SDP. The
    certificate is for the config's region, delay bound and h_min.
    """
    from .delay import DelayRegion, certify_gain

    a, b = config.system()
    n, m = b.shape
    gain = _delayed_gain(config, a, b)
    transform = None
    if config.transform:
        if len(config.transform) != (n + m) ** 2:
            raise InputError(
                f"transform: with an input delay T is (n + m) square, {(n + m) ** 2} entries "
                f"(got {len(config.transform)})"
            )
        transform = np.array(config.transform).reshape(n + m, n + m)
    transform, certificate = certify_gain(gain, DelayRegion.of(config), a, b, transform)
    return a, b, gain, transform, certificate


def _delayed_gain(config: ExperimentConfig, a, b) -> np.ndarray:
    """K for a config with a delay bound: given, Algorithm 1's, or a delayed synthesis."""
    n, m = b.shape
    if config.gain:
        return _given_gain(config, m, n)
    if config.double_integrator:
        return np.asarray(controller(config.region)[0]).reshape(1, 2)
    from .delay import DelayRegion, synthesize_delayed

    return synthesize_delayed(DelayRegion.of(config), a, b).gain


def agent_law(config: ExperimentConfig, on_robots: bool = False) -> tuple[AgentLaw, np.ndarray]:
    """
    Return the law every agent node applies, and T, for ``config`` (no synthesis).

    A config with an input delay is for agents on robots only (``on_robots``): the delay is the
    robots'; T is then None (the certificate's is ``delayed_controller``'s).
    """
    if config.delayed and not on_robots:
        raise InputError(
            "input_delay: agents that integrate their own model apply u_k at t_k; a delay bound "
            "is for `simulate` and for agents on robots (plant: external), which have one"
        )
    if config.delayed:
        a, b = config.system()
        return AgentLaw(a, b, _delayed_gain(config, a, b), config.double_integrator), None
    a, b, gain, transform = resolve_controller(config, synthesize_missing=False)
    return AgentLaw(a, b, gain, config.double_integrator), transform
